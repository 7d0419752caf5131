#!/usr/bin/env python3
"""The pxr floor of issue 16: the least any reader of a stage must do with
pxr, timed beside `usdstereo annotate` in the same run (bench/run.py).

    .venv/bin/python bench/pxr_floor.py STAGE OUT_LAYER

Opens and composes STAGE, walks it once with Usd.PrimRange, reads every
mesh's points and topology once (the default time) into numpy arrays, and
writes a layer of one prim to OUT_LAYER. Prints one JSON line: meshes,
points, triangles and the seconds of each step.
"""
import json
import sys
import time

import numpy as np
from pxr import Sdf, Usd, UsdGeom


def read_meshes(prims):
    """The floor's read: every mesh among `prims` (a Usd.PrimRange), its
    points and topology into numpy once; (meshes, points, triangles)."""
    meshes = points = triangles = 0
    for prim in prims:
        if not prim.IsA(UsdGeom.Mesh):
            continue
        mesh = UsdGeom.Mesh(prim)
        p = np.array(mesh.GetPointsAttr().Get(), dtype=np.float32)
        counts = np.array(mesh.GetFaceVertexCountsAttr().Get(), dtype=np.int32)
        indices = np.array(mesh.GetFaceVertexIndicesAttr().Get(), dtype=np.int32)
        meshes += 1
        points += len(p)
        triangles += int(np.sum(counts - 2)) if len(indices) else 0
    return meshes, points, triangles


def main():
    stage_path, out = sys.argv[1], sys.argv[2]
    t0 = time.perf_counter()
    stage = Usd.Stage.Open(stage_path)
    t_open = time.perf_counter()
    meshes, points, triangles = read_meshes(Usd.PrimRange.Stage(stage, Usd.PrimDefaultPredicate))
    t_read = time.perf_counter()
    layer = Sdf.Layer.CreateNew(out)
    Sdf.CreatePrimInLayer(layer, "/World").specifier = Sdf.SpecifierOver
    layer.Save()
    t_end = time.perf_counter()
    print(json.dumps({"meshes": meshes, "points": points, "triangles": triangles, "open_s": t_open - t0,
                      "read_s": t_read - t_open, "write_s": t_end - t_read, "total_s": t_end - t0}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
