#!/usr/bin/env python3
"""The pxr floor of `usdstereo city` (issue 16 item 3): the least any writer
of the city's layer must do with pxr, timed beside `usdstereo city` in the
same run (bench/run.py, scene a).

    .venv/bin/python bench/city_floor.py prepare CITY_LAYER DESCRIPTION
    .venv/bin/python bench/city_floor.py SHOT DESCRIPTION OUT_LAYER

`prepare` (not timed) reads a layer `usdstereo city` wrote and saves what it
holds as plain data (DESCRIPTION, a pickle): every prim spec (specifier,
type, kind, API schemas, customData), its attributes (type, variability,
default, connection, metadata) with every array as a numpy array, as the
bridge receives them from the tool, its relationships, and the layer
metadata.

The timed run (its process's wall time is the floor, as bench/pxr_floor.py's
is for annotate) starts Python, imports pxr, opens and composes SHOT (the
city reads the shot's rig), loads DESCRIPTION, and authors the same prims
and the same mesh data with Sdf in one `Sdf.ChangeBlock` into a new layer
of OUT_LAYER's format, then saves it. Prints one JSON line: prims,
attributes and the seconds of each step.
"""
import json
import pickle
import sys
import time

import numpy as np
from pxr import Sdf, Usd, Vt


def _plain(value):
    """An Sdf value as plain data: arrays as numpy, the rest as pxr gives it."""
    if type(value).__module__ == "pxr.Vt" and type(value).__name__.endswith("Array"):
        return ("array", type(value).__name__, np.array(value))
    return ("value", _plain_dict(value) if isinstance(value, dict) else value)


def _plain_dict(d):
    """A metadata dictionary as plain data (Vt arrays tagged, see _vt)."""
    return {k: _plain_dict(v) if isinstance(v, dict) else _plain(v) for k, v in d.items()}


def _vt(plain):
    """The Sdf value of `_plain`'s data: arrays from numpy without copies."""
    if plain[0] == "array":
        return getattr(Vt, plain[1]).FromNumpy(plain[2])
    return _sdf_dict(plain[1]) if isinstance(plain[1], dict) else plain[1]


def _sdf_dict(d):
    return {k: _sdf_dict(v) if isinstance(v, dict) else _vt(v) for k, v in d.items()}


def prepare(city_layer, description):
    layer = Sdf.Layer.FindOrOpen(city_layer)
    prims = []

    def walk(spec):
        for child in spec.nameChildren:
            attributes = []
            for a in child.attributes:
                md = {k: a.GetInfo(k) for k in a.ListInfoKeys() if k in ("interpolation",)}
                attributes.append({
                    "name": a.name, "type": str(a.typeName), "uniform": a.variability == Sdf.VariabilityUniform,
                    "default": _plain(a.default) if a.HasDefaultValue() else None,
                    "connections": [str(p) for p in a.connectionPathList.explicitItems], "metadata": md,
                })
            relationships = [{"name": r.name, "targets": [str(p) for p in r.targetPathList.explicitItems]} for r in child.relationships]
            schemas = child.GetInfo("apiSchemas")
            prims.append({
                "path": str(child.path), "def": child.specifier == Sdf.SpecifierDef, "type": child.typeName, "kind": child.kind,
                "apiSchemas": list(schemas.prependedItems) if child.HasInfo("apiSchemas") else [],
                "customData": _plain_dict(dict(child.customData)) if child.HasInfo("customData") else None,
                "attributes": attributes, "relationships": relationships,
            })
            walk(child)

    walk(layer.pseudoRoot)
    root = layer.pseudoRoot
    metadata = {
        "startTimeCode": layer.startTimeCode, "endTimeCode": layer.endTimeCode, "timeCodesPerSecond": layer.timeCodesPerSecond,
        "framesPerSecond": layer.framesPerSecond, "defaultPrim": layer.defaultPrim, "upAxis": root.GetInfo("upAxis"),
        "metersPerUnit": root.GetInfo("metersPerUnit"), "customLayerData": _plain_dict(dict(layer.customLayerData)), "comment": layer.comment,
    }
    with open(description, "wb") as f:
        pickle.dump({"prims": prims, "metadata": metadata}, f, protocol=pickle.HIGHEST_PROTOCOL)
    return 0


def author(shot, description, out):
    t0 = time.perf_counter()
    stage = Usd.Stage.Open(shot)
    t_open = time.perf_counter()
    with open(description, "rb") as f:
        desc = pickle.load(f)
    t_load = time.perf_counter()
    fmt = "usda" if out.endswith(".usda") else "usdc"
    layer = Sdf.Layer.CreateNew(out, args={"format": fmt})
    attributes = 0
    with Sdf.ChangeBlock():
        for p in desc["prims"]:
            spec = Sdf.CreatePrimInLayer(layer, p["path"])
            spec.specifier = Sdf.SpecifierDef if p["def"] else Sdf.SpecifierOver
            if p["type"]:
                spec.typeName = p["type"]
            if p["kind"]:
                spec.kind = p["kind"]
            if p["apiSchemas"]:
                spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=p["apiSchemas"]))
            if p["customData"]:
                spec.SetInfo("customData", _sdf_dict(p["customData"]))
            for a in p["attributes"]:
                var = Sdf.VariabilityUniform if a["uniform"] else Sdf.VariabilityVarying
                attr = Sdf.AttributeSpec(spec, a["name"], Sdf.ValueTypeNames.Find(a["type"]), var)
                if a["default"] is not None:
                    attr.default = _vt(a["default"])
                if a["connections"]:
                    attr.connectionPathList.explicitItems = a["connections"]
                for k, v in a["metadata"].items():
                    attr.SetInfo(k, v)
                attributes += 1
            for r in p["relationships"]:
                rel = Sdf.RelationshipSpec(spec, r["name"], custom=False)
                rel.targetPathList.explicitItems = r["targets"]
        md = desc["metadata"]
        layer.comment = md["comment"]
        layer.startTimeCode, layer.endTimeCode = md["startTimeCode"], md["endTimeCode"]
        layer.timeCodesPerSecond, layer.framesPerSecond = md["timeCodesPerSecond"], md["framesPerSecond"]
        layer.defaultPrim = md["defaultPrim"]
        layer.pseudoRoot.SetInfo("upAxis", md["upAxis"])
        layer.pseudoRoot.SetInfo("metersPerUnit", md["metersPerUnit"])
        layer.customLayerData = _sdf_dict(md["customLayerData"])
    t_author = time.perf_counter()
    layer.Save()
    t_end = time.perf_counter()
    print(json.dumps({"prims": len(desc["prims"]), "attributes": attributes, "open_s": t_open - t0, "load_s": t_load - t_open,
                      "author_s": t_author - t_load, "save_s": t_end - t_author, "total_s": t_end - t0}))
    return 0


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "prepare":
        return prepare(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 4:
        return author(*sys.argv[1:])
    raise SystemExit(__doc__)


if __name__ == "__main__":
    sys.exit(main())
