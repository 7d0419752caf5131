"""The layers a composed stage uses, for the farm's fingerprint (issue 12).

`usdstereo finalize` must refuse partial results made before any layer of
the shot changed: the root layer, its sublayers, references, payloads and
value clips. pxr knows which layers composition consumed
(`Usd.Stage.GetUsedLayers`); the Rust tool hashes each one's file. A layer
with no file of its own (anonymous, or inside a .usdz package) is hashed
here, from its text.
"""
import os

# CPython's own SHA-256 (`_sha2` from 3.12, `_sha256` before): hashlib
# loads OpenSSL's libcrypto on import, 3.8 MB resident in every bridge, to
# hash a session layer's few bytes. The digest is the same.
try:
    from _sha2 import sha256
except ImportError:
    try:
        from _sha256 import sha256
    except ImportError:
        from hashlib import sha256


def used_layers(stage):
    """[{"path", "sha256"}], one per layer: `path` is the resolved file,
    which the tool hashes (`sha256` null); a layer without a file is named
    by its identifier and hashed here."""
    out = []
    for layer in stage.GetUsedLayers():
        real = layer.realPath
        if not layer.anonymous and real and os.path.isfile(real):
            out.append({"path": os.path.abspath(real), "sha256": None})
            continue
        # An anonymous layer's identifier holds a memory address; its
        # display name (e.g. "shot-session.usda") is stable.
        name = f"anonymous {layer.GetDisplayName()}" if layer.anonymous else layer.identifier
        digest = sha256(layer.ExportToString().encode("utf-8")).hexdigest()
        out.append({"path": name, "sha256": digest})
    return out
