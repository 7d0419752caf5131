"""How a shot composes as studios deliver it: resolution options for the
session, and composition errors sorted by what they can hide.

A shot from a studio rarely composes without an error on a machine that is
not the studio's: a look file not synced to a farm node, a MaterialX file
the pip build of usd-core cannot open, a resolver URI that only resolves
inside the facility. A stereo check must not refuse such a shot when nothing
it needs is missing, and must say so loudly when geometry may be. So every
composition error is sorted:

- a *note* when the prim it happened on (or an ancestor) is a look (a
  material, shader or node graph), a light or render settings, when the
  asset is a format that holds looks only (MaterialX, OSL), or when the
  prim's composed subtree holds only such prims: nothing drawn can be
  missing;
- a *warning* otherwise: a missing sublayer, or a reference or payload on a
  prim that is or may be a model (an Xform or other transformable, a gprim,
  a prim with a kind, a prim whose composed subtree is empty or holds
  anything drawable). Unknown is a warning: the safe side.

The session options (`stage_options` in PROTOCOL.md) are set once per
bridge and apply to every stage it opens: search paths for the default
resolver, variant selections authored on the stage's session layer, and
strict mode (any composition error is a `stage` error, today's one line).

This module knows nothing of stereo and nothing of the protocol's framing.
"""
import os
import re

from pxr import Ar, Pcp, Sdf, Usd, UsdGeom

NOTE = "note"
WARNING = "warning"

# Asset formats that can only hold looks (no geometry): a reference to one of
# these that does not resolve hides no model, whatever prim it is on.
LOOK_ONLY_EXTENSIONS = (".mtlx", ".osl", ".oso")

# The asset named in a pxr composition error's message: the first @...@.
_ASSET_RE = re.compile(r"@([^@]*)@")
# The kind of arc in "Could not open asset @a@ for reference introduced by".
_ARC_RE = re.compile(r"\bfor (reference|payload)\b")


class Options:
    """The session's resolution options (one bridge = one tool run)."""

    def __init__(self):
        self.asset_paths = []
        self.variants = []  # (prim path, variant set, variant name, as given)
        self.strict = False


OPTIONS = Options()


class OptionsError(Exception):
    """A session option or a variant selection that cannot be applied; the
    message is one line naming the flag and the prim."""


def configure(asset_paths, variants, strict):
    """Sets the session options. Search paths go to the default resolver
    (searched before PXR_AR_DEFAULT_SEARCH_PATH's, in the order given)."""
    for d in asset_paths:
        if not os.path.isdir(d):
            raise OptionsError(f"--asset-path {d}: no such folder")
    parsed = []
    for v in variants:
        prim, vset, name = v["prim"], v["set"], v["name"]
        if not Sdf.Path.IsValidPathString(prim) or not Sdf.Path(prim).IsAbsolutePath() or not Sdf.Path(prim).IsPrimPath():
            raise OptionsError(f"--variant {_spec(prim, vset, name)}: {prim} is not an absolute prim path")
        parsed.append((prim, vset, name))
    OPTIONS.asset_paths = [os.path.abspath(d) for d in asset_paths]
    OPTIONS.variants = parsed
    OPTIONS.strict = bool(strict)
    env = [p for p in os.environ.get("PXR_AR_DEFAULT_SEARCH_PATH", "").split(os.pathsep) if p]
    Ar.DefaultResolver.SetDefaultSearchPath(OPTIONS.asset_paths + env)


def _spec(prim, vset, name):
    return f"{prim}:{vset}={name}"


def session_layer():
    """An anonymous session layer holding the `--variant` selections (the
    strongest opinions, so they win over every authored selection)."""
    layer = Sdf.Layer.CreateAnonymous("usdstereo-session.usda")
    for prim, vset, name in OPTIONS.variants:
        spec = Sdf.CreatePrimInLayer(layer, Sdf.Path(prim))
        spec.specifier = Sdf.SpecifierOver
        spec.variantSelections[vset] = name
    return layer


def open_with_options(root, load=Usd.Stage.LoadAll, mask=None):
    """`Usd.Stage.Open` of a path or root layer with the session's variant
    selections; payloads loaded (`load`: `Usd.Stage.LoadNone` for none, as
    a read in parts opens it, parts.py; `mask`: a Usd.StagePopulationMask,
    the prims a read in parts composes first). A path opens as
    `Usd.Stage.Open(path)` does (pxr has no path-and-session-layer
    overload): its layer, with the resolver's default context for it; None
    if it is not a layer."""
    if isinstance(root, str):
        layer = Sdf.Layer.FindOrOpen(root)
        if layer is None:
            return None
        context = Ar.GetResolver().CreateDefaultContextForAsset(root)
        if mask is not None:
            return Usd.Stage.OpenMasked(layer, session_layer(), context, mask, load)
        return Usd.Stage.Open(layer, session_layer(), context, load)
    return Usd.Stage.Open(root, session_layer(), load)


def prim_indices(path):
    """A `Pcp.Cache` of the stage at `path` as `open_with_options` composes
    it (its layer, a session layer and the default context), or None if
    it is not a layer: prim indices composed without a stage (parts.py
    cuts a set by them before anything of it is populated)."""
    layer = Sdf.Layer.FindOrOpen(path)
    if layer is None:
        return None
    context = Ar.GetResolver().CreateDefaultContextForAsset(path)
    return Pcp.Cache(Pcp.LayerStackIdentifier(layer, session_layer(), context), usd=True)


def check_variants(stage):
    """Each `--variant` names a prim of the composed stage, a variant set it
    has and one of that set's variants."""
    for prim_path, vset, name in OPTIONS.variants:
        what = f"--variant {_spec(prim_path, vset, name)}"
        prim = stage.GetPrimAtPath(prim_path)
        # The selection's own `over` makes a prim that nothing defines.
        if not prim or not prim.IsDefined():
            raise OptionsError(f"{what}: no prim at {prim_path}")
        sets = prim.GetVariantSets()
        if not sets.HasVariantSet(vset):
            have = ", ".join(sets.GetNames()) or "none"
            raise OptionsError(f"{what}: {prim_path} has no variant set {vset} (its variant sets: {have})")
        names = sets.GetVariantSet(vset).GetVariantNames()
        if name not in names:
            raise OptionsError(f"{what}: variant set {vset} of {prim_path} has no variant {name} (its variants: {', '.join(names) or 'none'})")


# ------------------------------------------------------------------ sorting


def _is_look(prim):
    """A prim that holds nothing drawn: a look, a light, render settings.
    (Their schema modules load here, on a composition error only: they add
    6 MB to every bridge otherwise.)"""
    from pxr import UsdLux, UsdRender, UsdShade
    if prim.IsA(UsdShade.Material) or prim.IsA(UsdShade.Shader) or prim.IsA(UsdShade.NodeGraph):
        return True
    if prim.IsA(UsdLux.BoundableLightBase) or prim.IsA(UsdLux.NonboundableLightBase) or prim.HasAPI(UsdLux.LightAPI):
        return True
    if prim.IsA(UsdLux.LightFilter):
        return True
    return prim.IsA(UsdRender.SettingsBase) or prim.IsA(UsdRender.Var) or prim.IsA(UsdRender.Pass)


def _may_be_model(prim):
    """A prim that is or may be a model: transformable (an Xform, a gprim,
    a point instancer), or with a kind."""
    return prim.IsA(UsdGeom.Xformable) or bool(Usd.ModelAPI(prim).GetKind())


def _under_look(prim):
    p = prim
    while p and not p.IsPseudoRoot():
        if _is_look(p):
            return True
        p = p.GetParent()
    return False


def _subtree_holds_only_looks(prim):
    """True when the prim's composed subtree is not empty and every prim in
    it is a look, or a container (Scope, typeless) of looks only."""
    found_look = False
    it = iter(Usd.PrimRange(prim, Usd.PrimAllPrimsPredicate))
    next(it)  # the prim itself
    for p in it:
        if _is_look(p):
            found_look = True
            it.PruneChildren()
        elif _may_be_model(p) or p.IsA(UsdGeom.Imageable) and not p.IsA(UsdGeom.Scope):
            return False
    return found_look


def classify(stage, prim_path, asset):
    """NOTE or WARNING for an error at `prim_path` (stage namespace) about
    `asset`, by what the prim's subtree can hide."""
    if prim_path == "/" or not prim_path:
        return WARNING  # a sublayer: anything may be in it
    if os.path.splitext(asset.split("[", 1)[0])[1].lower() in LOOK_ONLY_EXTENSIONS:
        return NOTE
    prim = stage.GetPrimAtPath(prim_path)
    if not prim:
        return WARNING
    if _under_look(prim):
        return NOTE
    if _may_be_model(prim):
        return WARNING
    return NOTE if _subtree_holds_only_looks(prim) else WARNING


def _message(error):
    """The first line of a pxr composition error, as today's one line."""
    return str(error).strip().splitlines()[0].rstrip(".").replace("; skipping", "")


def _arc(error, message):
    if error.errorType == Pcp.ErrorType_InvalidSublayerPath:
        return "sublayer"
    m = _ARC_RE.search(message)
    return m.group(1) if m else str(error.errorType).rsplit("_", 1)[-1]


def sort_errors(stage):
    """Every composition error of `stage` as {"severity", "prim", "asset",
    "arc", "message"}, deduplicated and in a stable order (warnings first,
    then by prim and asset)."""
    seen, issues = set(), []
    for e in stage.GetCompositionErrors():
        message = _message(e)
        m = _ASSET_RE.search(message)
        asset = m.group(1) if m else ""
        prim = str(e.rootSite.path) if e.rootSite and e.rootSite.path else "/"
        arc = _arc(e, message)
        key = (prim, asset, arc)
        if key in seen:
            continue
        seen.add(key)
        issues.append({"severity": classify(stage, prim, asset), "prim": prim, "asset": asset, "arc": arc, "message": message})
    issues.sort(key=lambda i: (i["severity"] != WARNING, i["prim"], i["asset"], i["arc"]))
    return issues


def merge_errors(lists):
    """One list of `sort_errors` lists, each of a part of the same stage
    (parts.py): deduplicated and in `sort_errors`' order, so that the
    parts together give what the whole stage gives."""
    seen, issues = set(), []
    for issue in (i for errors in lists for i in errors):
        key = (issue["prim"], issue["asset"], issue["arc"])
        if key not in seen:
            seen.add(key)
            issues.append(issue)
    issues.sort(key=lambda i: (i["severity"] != WARNING, i["prim"], i["asset"], i["arc"]))
    return issues


def strict_failure(stage):
    """With `--strict`, the one line a composition error gives (the first
    error and how many more), else None."""
    if not OPTIONS.strict:
        return None
    errors = stage.GetCompositionErrors()
    if not errors:
        return None
    more = f" (and {len(errors) - 1} more composition errors)" if len(errors) > 1 else ""
    return _message(errors[0]) + more
