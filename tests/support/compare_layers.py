"""Compares two layers value for value through pxr: layer metadata, every
spec, every field of every spec and every time sample of every attribute.
Prints JSON: {"equal", "differences": [first 20], "specs", "attributes",
"time_samples"}.

    compare_layers.py A B
"""
import json
import math
import sys

from pxr import Sdf


def same(a, b):
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    try:
        return bool(a == b)
    except Exception:
        return str(a) == str(b)


def specs(layer):
    paths = []
    layer.Traverse(Sdf.Path.absoluteRootPath, paths.append)
    return {str(p): p for p in paths}


def main():
    a_path, b_path = sys.argv[1:3]
    a, b = Sdf.Layer.FindOrOpen(a_path), Sdf.Layer.FindOrOpen(b_path)
    diffs = []
    counts = {"specs": 0, "attributes": 0, "time_samples": 0}

    def diff(text):
        if len(diffs) < 20:
            diffs.append(text)

    for key in ("startTimeCode", "endTimeCode", "timeCodesPerSecond", "framesPerSecond", "comment", "defaultPrim"):
        if not same(getattr(a, key), getattr(b, key)):
            diff(f"layer {key}: {getattr(a, key)!r} vs {getattr(b, key)!r}")
    if dict(a.customLayerData) != dict(b.customLayerData):
        diff(f"customLayerData: {dict(a.customLayerData)} vs {dict(b.customLayerData)}")
    sa, sb = specs(a), specs(b)
    for p in sorted(set(sa) ^ set(sb)):
        diff(f"{p}: only in {'A' if p in sa else 'B'}")
    for name in sorted(set(sa) & set(sb)):
        path = sa[name]
        counts["specs"] += 1
        spec_a, spec_b = a.GetObjectAtPath(path), b.GetObjectAtPath(path)
        if spec_a is None or spec_b is None:
            # Target and connection paths are visited but are not specs.
            if (spec_a is None) != (spec_b is None):
                diff(f"{name}: a spec in only one layer")
            continue
        keys_a, keys_b = set(spec_a.ListInfoKeys()), set(spec_b.ListInfoKeys())
        for k in sorted(keys_a ^ keys_b):
            diff(f"{name}: field {k} only in {'A' if k in keys_a else 'B'}")
        for k in sorted(keys_a & keys_b):
            va, vb = spec_a.GetInfo(k), spec_b.GetInfo(k)
            if not same(va, vb):
                diff(f"{name}: {k}: {va!r} vs {vb!r}")
        if isinstance(spec_a, Sdf.AttributeSpec):
            counts["attributes"] += 1
            ta, tb = a.ListTimeSamplesForPath(path), b.ListTimeSamplesForPath(path)
            if list(ta) != list(tb):
                diff(f"{name}: time samples at {list(ta)[:5]}... vs {list(tb)[:5]}...")
                continue
            for t in ta:
                counts["time_samples"] += 1
                va, vb = a.QueryTimeSample(path, t), b.QueryTimeSample(path, t)
                if not same(va, vb):
                    diff(f"{name} @ {t}: {va!r} vs {vb!r}")
    print(json.dumps({"equal": not diffs, "differences": diffs, **counts}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
