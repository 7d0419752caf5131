#!/usr/bin/env python3
"""Checks the bridge's two reads of a stage against each other: its plan
and chunks (`SceneReader.read_stage`: forked workers when there are
cores, a chunk's captures, what is left to the bridge) against one
`Usd.PrimRange` pass (`SceneReader.collect` from the pseudo-root, which
a review render uses). Both must send the same meshes, shapes and
placements, in the same order: a capture the bridge takes back and reads
again (a mesh below a mesh that streams its frames) sends nothing twice.

    check_read_paths.py SHOT [--parts N]

With `--parts N` the first read is a read in parts by N processes
(`read_in_parts`, python_bridge/parts.py: the stage opened with no
payload loaded, or masked to the prims outside the set, each process
composing its own blocks one at a time), against the one pass over the
whole stage; it says so in "parts" (the blocks; null when the stage was
not cut).

A mesh is compared by its path and how its points move (not at all, per
frame in its batch, or streamed frame by frame), a placement by its
label and transform.

Prints {"meshes": N, "shapes": N, "placements": N, "equal": bool,
"first_difference": [what, index, chunked, one pass] or null,
"animated_placements": N, "animated_blobs": N}: what each read sent: the
meshes and shapes in order (their paths: their ids are that order) and
the placements (label and transform, sorted); and how many of the
chunked read's placements are animated and in how many blobs their
transforms came (a transform placements share is sent once)."""
import hashlib
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python_bridge"))

import protocol  # noqa: E402
import usdstereo_bridge as bridge  # noqa: E402
from pxr import Usd  # noqa: E402

SENT = []
# Per animated placement: (its placements message, its blob).
ANIMATED = []
PLACEMENT_MESSAGES = [0]
_send = protocol.Writer.send


def recording_send(self, out, message):
    """What a read sends, as the names it carries."""
    kind = message.get("type")
    if kind == "meshes":
        # Each mesh with how its points move: not ("static"), per frame in
        # its batch (their hash), or in the `mesh_points` that follow it.
        moving = {a["mesh"]: a["points"]["blob"] for a in message["animated"]}
        streamed = set(message["streamed"])
        for j, path in enumerate(message["paths"]):
            motion = "streamed" if j in streamed else \
                hashlib.sha1(self.blobs[moving[j]].tobytes()).hexdigest() if j in moving else "static"
            SENT.append(("mesh", (path, motion)))
    elif kind == "shapes":
        SENT.extend(("shape", s["path"]) for s in message["shapes"])
    elif kind == "placements":
        static = self.blobs[message["static_to_world"]["blob"]]
        moving = {a["placement"]: a["to_world"]["blob"] for a in message["animated"]}
        for j, label in enumerate(message["labels"]):
            if j in moving:
                ANIMATED.append((PLACEMENT_MESSAGES[0], moving[j]))
                xf = self.blobs[moving[j]]
            else:
                xf = static[j]
            SENT.append(("placement", (label, hashlib.sha1(xf.tobytes()).hexdigest())))
        PLACEMENT_MESSAGES[0] += 1
    return _send(self, out, message)


def read(stage, times, one_pass):
    SENT.clear()
    ANIMATED.clear()
    with open(os.devnull, "wb") as out:
        reader = bridge.SceneReader(stage, times, out, [])
        reader.colors = False
        if one_pass:
            reader.collect(stage.GetPseudoRoot(), False, reader.placed)
            reader.flush_batch()
            reader.send_placements(reader.placed)
        else:
            reader.run()
    return list(SENT)


def read_in_parts(path, times, processes):
    """What a read in parts of the stage at `path` sends, and its layout's
    block count (None: not cut, nothing read)."""
    SENT.clear()
    ANIMATED.clear()
    stage, layout = bridge.open_in_parts(path, processes)
    if layout is None:
        return [], None
    with open(os.devnull, "wb") as out:
        info = {"type": "stage_info"}
        try:
            bridge.read_in_parts(out, stage, layout, path, times, None, False, info, protocol.Writer())
        except bridge.NotCut:
            return [], None  # the rig is not outside the set: read whole
    return list(SENT), len(layout.blocks)


def main():
    if "--parts" in sys.argv:
        # The bridge starts its zygote before it composes anything; so does
        # this check (workers.Zygote).
        bridge.workers.Zygote.start()
    stage = Usd.Stage.Open(sys.argv[1])
    times = [float(t) for t in range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)]
    protocol.Writer.send = recording_send
    blocks = None
    if "--parts" in sys.argv:
        sent, blocks = read_in_parts(sys.argv[1], times, int(sys.argv[sys.argv.index("--parts") + 1]))
        chunked = split(sent)
        animated_placements, animated_blobs = len(ANIMATED), len(set(ANIMATED))
    # The meshes and shapes in order (their ids are that order); the
    # placements as a set with their counts: the chunked read sends a
    # chunk's placements after its meshes, the one pass all at the end,
    # and a unit the bridge read for a chunk has its placements sent
    # before the chunk's others (mesh ids, not placement order, are what
    # the tool goes by).
    else:
        chunked = split(read(stage, times, False))
        animated_placements, animated_blobs = len(ANIMATED), len(set(ANIMATED))
    one_pass = split(read(stage, times, True))
    first = None
    for name in ("geometry", "placements"):
        a, b = chunked[name], one_pass[name]
        k = next((k for k, (x, y) in enumerate(zip(a, b)) if x != y), None)
        if k is None and len(a) != len(b):
            k = min(len(a), len(b))
        if k is not None and first is None:
            first = [name, k, a[k] if k < len(a) else None, b[k] if k < len(b) else None]
    print(json.dumps({
        "meshes": sum(kind == "mesh" for kind, _ in chunked["geometry"]),
        "shapes": sum(kind == "shape" for kind, _ in chunked["geometry"]),
        "placements": len(chunked["placements"]),
        "equal": chunked == one_pass,
        "first_difference": first,
        "animated_placements": animated_placements,
        "animated_blobs": animated_blobs,
        "parts": blocks,
    }))


def split(sent):
    return {"geometry": [s for s in sent if s[0] != "placement"], "placements": sorted(s[1] for s in sent if s[0] == "placement")}


if __name__ == "__main__":
    main()
