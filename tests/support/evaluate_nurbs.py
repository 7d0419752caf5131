#!/usr/bin/env python3
"""Writes a copy of a shot whose NurbsPatch and NurbsCurves prims are
replaced by their evaluated surfaces and curves (Cox-de Boor basis
functions, rational weights honoured): a patch becomes a dense Mesh, a curve
a dense linear BasisCurves of the same widths. A test compares the tool's
control-hull answer with the reference's on this copy.

    evaluate_nurbs.py STAGE OUT [--samples N]
"""
import argparse
import shutil

import numpy as np

from pxr import Sdf, Usd, UsdGeom, Vt


def basis(knots, order, t):
    """All B-spline basis functions of `order` at parameters t: [len(t), n]."""
    knots = np.asarray(knots, float)
    n = len(knots) - order
    t = np.asarray(t, float)
    # Degree 0, with the last non-empty span closed at the end.
    last = np.max(np.nonzero(knots[:-1] < knots[1:])[0])
    b = np.zeros((len(t), len(knots) - 1))
    for i in range(len(knots) - 1):
        if knots[i] < knots[i + 1]:
            b[:, i] = (t >= knots[i]) & ((t < knots[i + 1]) | ((i == last) & (t == knots[i + 1])))
    for k in range(1, order):
        nb = np.zeros((len(t), len(knots) - 1 - k))
        for i in range(len(knots) - 1 - k):
            d1, d2 = knots[i + k] - knots[i], knots[i + k + 1] - knots[i + 1]
            if d1 > 0:
                nb[:, i] += (t - knots[i]) / d1 * b[:, i]
            if d2 > 0:
                nb[:, i] += (knots[i + k + 1] - t) / d2 * b[:, i + 1]
        b = nb
    return b[:, :n]


def params(knots, order, count, samples):
    lo, hi = knots[order - 1], knots[count]
    return np.linspace(lo, hi, samples)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("stage")
    ap.add_argument("out")
    ap.add_argument("--samples", type=int, default=96)
    a = ap.parse_args()
    shutil.copyfile(a.stage, a.out)
    stage = Usd.Stage.Open(a.out)
    layer = stage.GetRootLayer()
    done = 0
    for prim in list(stage.Traverse()):
        path = prim.GetPath()
        if prim.IsA(UsdGeom.NurbsPatch):
            p = UsdGeom.NurbsPatch(prim)
            nu, nv = p.GetUVertexCountAttr().Get(), p.GetVVertexCountAttr().Get()
            uo, vo = p.GetUOrderAttr().Get(), p.GetVOrderAttr().Get()
            uk, vk = list(p.GetUKnotsAttr().Get()), list(p.GetVKnotsAttr().Get())
            ctrl = np.asarray(p.GetPointsAttr().Get(), float).reshape(nv, nu, 3)
            w = p.GetPointWeightsAttr().Get()
            w = np.ones((nv, nu)) if not w else np.asarray(w, float).reshape(nv, nu)
            bu = basis(uk, uo, params(uk, uo, nu, a.samples))
            bv = basis(vk, vo, params(vk, vo, nv, a.samples))
            num = np.einsum("ai,bj,jik->bak", bu, bv, ctrl * w[:, :, None])
            den = np.einsum("ai,bj,ji->ba", bu, bv, w)
            grid = (num / den[:, :, None]).reshape(-1, 3)
            s = a.samples
            idx = []
            for j in range(s - 1):
                for i in range(s - 1):
                    idx += [j * s + i, j * s + i + 1, (j + 1) * s + i + 1, (j + 1) * s + i]
            stage.RemovePrim(path)
            m = UsdGeom.Mesh.Define(stage, path)
            m.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(grid.astype(np.float32)))
            m.GetFaceVertexCountsAttr().Set([4] * ((s - 1) * (s - 1)))
            m.GetFaceVertexIndicesAttr().Set(idx)
            m.GetDoubleSidedAttr().Set(True)
            done += 1
        elif prim.IsA(UsdGeom.NurbsCurves):
            c = UsdGeom.NurbsCurves(prim)
            counts = list(c.GetCurveVertexCountsAttr().Get())
            orders = list(c.GetOrderAttr().Get())
            knots = list(c.GetKnotsAttr().Get())
            pts = np.asarray(c.GetPointsAttr().Get(), float)
            widths = list(c.GetWidthsAttr().Get() or [1.0])
            out, at, kat = [], 0, 0
            for n, o in zip(counts, orders):
                k = knots[kat:kat + n + o]
                b = basis(k, o, params(k, o, n, a.samples * 4))
                out.append(b @ pts[at:at + n])
                at += n
                kat += n + o
            stage.RemovePrim(path)
            bc = UsdGeom.BasisCurves.Define(stage, path)
            bc.GetTypeAttr().Set("linear")
            bc.GetCurveVertexCountsAttr().Set([len(o) for o in out])
            bc.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(np.vstack(out).astype(np.float32)))
            bc.GetWidthsAttr().Set([max(widths)])
            bc.SetWidthsInterpolation("constant")
            done += 1
    layer.Save()
    print(done)


if __name__ == "__main__":
    main()
