#!/usr/bin/env python3
"""Writes a copy of a shot whose catmullClark meshes are replaced by their
Catmull-Clark refinement (closed meshes without creases), so a test can
compare the tool's cage-based answer with a mesh close to the limit surface.

    refine_subdiv.py STAGE OUT [--levels N]

Each level: a face point per face (the centroid), an edge point per edge
(mean of its two ends and the two adjacent face points), and each vertex
moved to (F + 2R + (n - 3) P) / n (F: mean of adjacent face points, R: mean
of adjacent edge midpoints, n: valence), then every face is split into
quads.
"""
import argparse
import shutil

import numpy as np

from pxr import Usd, UsdGeom, Vt


def refine(points, counts, indices):
    points = np.asarray(points, float)
    faces, at = [], 0
    for c in counts:
        faces.append(list(indices[at:at + c]))
        at += c
    face_pts = np.array([points[f].mean(axis=0) for f in faces])
    edges = {}
    for fi, f in enumerate(faces):
        for k in range(len(f)):
            e = tuple(sorted((f[k], f[(k + 1) % len(f)])))
            edges.setdefault(e, []).append(fi)
    edge_index = {e: i for i, e in enumerate(edges)}
    edge_pts = np.array([(points[a] + points[b] + face_pts[fs].sum(axis=0)) / (2 + len(fs)) for (a, b), fs in edges.items()])
    n_v = len(points)
    adj_faces = [[] for _ in range(n_v)]
    adj_edges = [[] for _ in range(n_v)]
    for fi, f in enumerate(faces):
        for v in f:
            adj_faces[v].append(fi)
    for (a, b) in edges:
        adj_edges[a].append((a, b))
        adj_edges[b].append((a, b))
    new_v = np.empty_like(points)
    for v in range(n_v):
        n = len(adj_faces[v])
        F = face_pts[adj_faces[v]].mean(axis=0)
        R = np.mean([(points[a] + points[b]) / 2 for a, b in adj_edges[v]], axis=0)
        new_v[v] = (F + 2 * R + (n - 3) * points[v]) / n
    out_pts = np.vstack([new_v, face_pts, edge_pts])
    f0, e0 = n_v, n_v + len(faces)
    quads = []
    for fi, f in enumerate(faces):
        m = len(f)
        for k in range(m):
            prev_e = edge_index[tuple(sorted((f[k - 1], f[k])))]
            next_e = edge_index[tuple(sorted((f[k], f[(k + 1) % m])))]
            quads += [f[k], e0 + next_e, f0 + fi, e0 + prev_e]
    return out_pts, [4] * (len(quads) // 4), quads


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("stage")
    ap.add_argument("out")
    ap.add_argument("--levels", type=int, default=5)
    a = ap.parse_args()
    shutil.copyfile(a.stage, a.out)
    stage = Usd.Stage.Open(a.out)
    refined = 0
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        m = UsdGeom.Mesh(prim)
        if m.GetSubdivisionSchemeAttr().Get() != UsdGeom.Tokens.catmullClark:
            continue
        pts = m.GetPointsAttr().Get()
        counts = list(m.GetFaceVertexCountsAttr().Get())
        idx = list(m.GetFaceVertexIndicesAttr().Get())
        for _ in range(a.levels):
            pts, counts, idx = refine(pts, counts, idx)
        m.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(np.asarray(pts, np.float32)))
        m.GetFaceVertexCountsAttr().Set(counts)
        m.GetFaceVertexIndicesAttr().Set(idx)
        m.GetSubdivisionSchemeAttr().Set(UsdGeom.Tokens.none)
        refined += 1
    stage.GetRootLayer().Save()
    print(refined)


if __name__ == "__main__":
    main()
