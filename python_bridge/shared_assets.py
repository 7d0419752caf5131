"""Placements that share an asset: the prims of a set that reference (or
load as a payload) the same asset in the same way, whose subtrees are
then the same but for where each placement puts it, so that the asset is
read once and placed many times (SceneReader.visit_shared).

Why: a set as a studio ships it is thousands of placements of tens of
assets (bench f, g, h: 2,500 placements of 50). Reading each placement's
meshes costs about 100 µs of pxr a mesh; reading each asset once costs
that once per asset, and each further placement only its own transform
(ARCHITECTURE.md, "Placements that share an asset").

When two placements share: this module says it from the root layer
stack's specs alone (Sdf, nothing composed), conservatively. A prim P's
key is not None only when:

- no ancestor of P has a spec in the root layer stack that adds an arc
  (references, payload, inherits, specializes, variant sets or
  selections): P's prim index is then the root layer stack's specs at P
  and the arcs those specs add, nothing due to an ancestor;
- P's specs in the root layer stack (the session layer and the stage's
  layers, strongest first) hold no child prim and no variant set, no
  metadata beyond `ALLOWED_INFO` (no inherits, specializes, clips or
  relocates), and no property beyond P's own placement and state
  (`_placement_property`: its transform ops, visibility, purpose, extent,
  primvars and material binding, which the read applies over the asset
  or, for primvars and bindings, reads only for review colours, which
  share nothing: SceneReader.colors);
- those specs add at least one reference or payload;
- no layer of the root layer stack relocates anything.

The key is then, per layer of the root layer stack with a spec at P: the
layer, P's reference and payload list edits (asset path, prim path and
layer offset of each) and its variant selections. Two prims with the
same key compose the same subtree below them: the same arcs to the same
layers, the same variant selections, with the same time offsets, and no
other opinion on anything below them. What lies above them (the set's
groups: visibility, purpose, transforms, clips) differs, and the read
applies it to each placement, as it does to a native instance.

What the subtree holds is checked where it is first read
(SceneReader.shared_items): one with a SkelRoot, a prim that resets the
transform stack or a clip set is read at each placement as before.
"""
from pxr import Sdf

# Metadata a placement's own specs may hold and still share its asset:
# none of them changes what lies below it.
ALLOWED_INFO = frozenset((
    "specifier", "typeName", "references", "payload", "variantSelection", "kind", "active", "instanceable",
    "documentation", "comment", "hidden", "displayName", "customData", "assetInfo", "apiSchemas",
))
# Property names of a placement's own (`_placement_property`).
_PLACEMENT_NAMES = frozenset(("xformOpOrder", "visibility", "purpose", "extent", "extentsHint"))
_PLACEMENT_PREFIXES = ("xformOp:", "primvars:", "material:binding")
# Metadata of an ancestor's spec that makes the prims below it come from
# more than the root layer stack's specs at their own paths.
_ANCESTOR_ARCS = ("references", "payload", "inheritPaths", "specializes", "variantSetNames", "variantSelection")


def _placement_property(name):
    """Whether a property of a placement's spec is the placement's own,
    applied over its asset (or read for review colours only)."""
    return name in _PLACEMENT_NAMES or name.startswith(_PLACEMENT_PREFIXES)


class SharedAssets:
    """The keys of a stage's placements (`key`), from its root layer stack
    (`layers`, strongest first: `Usd.Stage.GetLayerStack()`)."""

    def __init__(self, layers):
        self.layers = list(layers)
        # Relocates move prims between namespaces: nothing is shared then.
        self.enabled = not any(layer.HasRelocates() for layer in self.layers)
        # Ancestor path -> whether its specs add an arc (`_ancestors_plain`).
        self._plain = {Sdf.Path.absoluteRootPath: True}

    def key(self, path):
        """(key, arcs) of the prim at `path` (an Sdf.Path): its key, or None
        when it shares nothing (the module's doc); and whether its specs in
        the root layer stack add an arc (then no prim below it has a key,
        and the caller need not ask)."""
        if not self.enabled:
            return None, False
        parts, arcs, assets, shareable = [], False, False, True
        for layer in self.layers:
            spec = layer.GetPrimAtPath(path)
            if spec is None:
                continue
            info = spec.ListInfoKeys()
            refs, payloads = "references" in info, "payload" in info
            assets = assets or refs or payloads
            arcs = arcs or refs or payloads or bool(spec.variantSets) or any(k in info for k in _ANCESTOR_ARCS)
            if not shareable:
                continue
            if spec.nameChildren or spec.variantSets or not ALLOWED_INFO.issuperset(info) \
                    or not all(_placement_property(name) for name in spec.properties.keys()):
                shareable = False
                continue
            # The list edits as values (Sdf.ReferenceListOp, Sdf.PayloadListOp:
            # every item's asset, prim path and layer offset, hashed and
            # compared in C++).
            selections = tuple(sorted(spec.variantSelections.items())) if "variantSelection" in info else ()
            parts.append((layer.identifier, spec.GetInfo("references") if refs else None,
                          spec.GetInfo("payload") if payloads else None, selections))
        if not (assets and shareable) or not self._ancestors_plain(path.GetParentPath()):
            return None, arcs
        return tuple(parts), True

    def _ancestors_plain(self, path):
        """Whether no spec of the root layer stack at `path` or above adds an
        arc (`_ANCESTOR_ARCS`, or a variant set); cached per path."""
        plain = self._plain.get(path)
        if plain is None:
            plain = self._ancestors_plain(path.GetParentPath()) and not any(
                spec is not None and (spec.variantSets or any(spec.HasInfo(k) for k in _ANCESTOR_ARCS))
                for spec in (layer.GetPrimAtPath(path) for layer in self.layers))
            self._plain[path] = plain
        return plain
