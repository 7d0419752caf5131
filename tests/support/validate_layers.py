"""Runs pxr's UsdValidation (every registered validator) on what usdstereo
wrote, for tests/integration/hardening.rs.

    validate_layers.py [--stage STAGE]... [--over SHOT LAYER...]

`--stage` validates a stage file as it is (an `annotate --review` stage).
`--over SHOT LAYER...` validates each LAYER opened on its own (as usdview,
usdchecker and asset resolvers open it: it must name a defaultPrim it
holds) and composed over SHOT: an anonymous
root layer whose subLayers are [LAYER, SHOT] and which carries the shot's
upAxis, metersPerUnit, defaultPrim and time codes, so the anonymous root's
own metadata never counts against the layer. Prints JSON {"errors": [..],
"warnings": [..]}, each entry prefixed by what was validated.
"""
import json
import os
import sys

from pxr import Sdf, Usd, UsdValidation


def issues(stage, what):
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    errors, warnings = [], []
    for e in ctx.Validate(stage):
        sites = ", ".join(str(s.GetPrim().GetPath()) for s in e.GetSites() if s.IsPrim())
        entry = f"{what}: {e.GetName()}: {e.GetMessage()}" + (f" ({sites})" if sites else "")
        (errors if e.GetType() == UsdValidation.ValidationErrorType.Error else warnings).append(entry)
    return errors, warnings


def over(shot_path, layer_path):
    shot = Sdf.Layer.FindOrOpen(shot_path)
    root = Sdf.Layer.CreateAnonymous("over.usda")
    root.subLayerPaths = [os.path.abspath(layer_path), os.path.abspath(shot_path)]
    for key in ("upAxis", "metersPerUnit"):
        if shot.pseudoRoot.HasInfo(key):
            root.pseudoRoot.SetInfo(key, shot.pseudoRoot.GetInfo(key))
    if shot.defaultPrim:
        root.defaultPrim = shot.defaultPrim
    else:
        # The shot's first root prim, as the review stage names it.
        kids = shot.rootPrims
        if kids:
            root.defaultPrim = kids[0].name
    for a in ("startTimeCode", "endTimeCode", "timeCodesPerSecond", "framesPerSecond"):
        if getattr(shot, "Has" + a[0].upper() + a[1:])():
            setattr(root, a, getattr(shot, a))
    return Usd.Stage.Open(root)


def main(argv):
    errors, warnings = [], []
    i = 0
    while i < len(argv):
        if argv[i] == "--stage":
            e, w = issues(Usd.Stage.Open(argv[i + 1]), os.path.basename(argv[i + 1]))
            errors += e
            warnings += w
            i += 2
        elif argv[i] == "--over":
            shot = argv[i + 1]
            i += 2
            while i < len(argv) and not argv[i].startswith("--"):
                for stage, what in ((Usd.Stage.Open(argv[i]), f"{os.path.basename(argv[i])} alone"),
                                    (over(shot, argv[i]), f"{os.path.basename(argv[i])} over {os.path.basename(shot)}")):
                    e, w = issues(stage, what)
                    errors += e
                    warnings += w
                i += 1
        else:
            sys.exit(f"validate_layers.py: unknown argument {argv[i]}")
    json.dump({"errors": errors, "warnings": warnings}, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main(sys.argv[1:])
