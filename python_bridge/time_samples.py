"""Which prims of a composed stage may hold an attribute that time samples
animate: the stage prims whose composition takes in a prim spec that has
a property of more than one time sample, in any layer the stage uses.

Why: a chunk of plain gprims asks pxr, for every mesh, whether each of
its points and topology attributes and each of its transform ops may vary
(`Usd.Attribute.ValueMightBeTimeVarying`: about 2 µs a call, a tenth of
a small mesh's read). On a set, the layers that hold time samples are the
shot's few (its camera, its animated props), and the set's own layers hold
none: the question has the same answer, no, for nearly every prim. So
the answer is found once, from those layers alone, and pxr is asked only
about the prims it names.

How (`sampled_prims`): each layer the stage uses (`GetUsedLayers`) that
holds a time sample at all (`ListAllTimeSamples`) is traversed once in
Sdf; each prim spec with a property of more than one sample is a site,
and the stage's Pcp cache says which prim indices take that site in
(`FindSiteDependencies`, over every layer stack that uses the layer:
references, inherits, specializes, variants and relocates included).

What it does not cover, so the caller still asks pxr (SceneReader):
- value clips, which animate attributes no layer of the prim holds: a
  prim under a clip set is always asked;
- splines, which no time-sample listing shows: only attributes whose value
  type cannot hold one are answered here (arrays, vectors, quaternions,
  matrices, tokens; Ts splines are scalar `double`, `float` and `half`
  only), so a scalar transform op (`rotateX`) is always asked;
- prims in a prototype, and instance proxies: their values come from the
  index of the prototype's source instance, whose path is neither; only
  stage prims that are not instance proxies are answered here;
- a stage whose population changes after the answer (a read in parts
  composes its blocks one by one): the answer is for the stage as it is.

One sample, or a stronger layer's default, gives a value that does not
vary, so a property of one sample is not a site: the strongest opinion
(at most one sample, or a default) decides the value, and a weaker layer's
samples are never read past it. A Maya export often writes every
attribute as one sample at its first frame.

Cost: the traversal calls Python once per spec, about 1.5 µs. A spec of
a layer with time samples costs that once; the shortcut saves about 8 µs
per mesh. A flattened shot (the set and its camera in one layer, about six
specs per mesh) pays about what it saves.
"""
import os

from pxr import Pcp, Sdf

# "0": every attribute is asked whether it varies, as before (for a
# comparison, or should the answer ever be wrong).
VARIABLE = "USDSTEREO_TIME_SAMPLE_SITES"
# The dependencies a site may have: any arc, virtual ones too (a
# specializes or inherits of a class with no spec of its own yet).
_ANY_DEPENDENCY = Pcp.DependencyTypeAnyIncludingVirtual


def sampled_prims(stage):
    """The path strings of the prims of `stage` that may hold an attribute
    animated by time samples (the module's doc), or None when this cannot
    be told (no Pcp cache to ask) or is not to be (VARIABLE is "0"): then
    every prim is asked."""
    get_cache = getattr(stage, "_GetPcpCache", None)
    if get_cache is None or os.environ.get(VARIABLE) == "0":
        return None
    cache = get_cache()
    found = set()
    for layer in stage.GetUsedLayers():
        if not layer.ListAllTimeSamples():
            continue
        # A value clip's layer is in no layer stack (clips are under
        # `clipped` prims, always asked): not traversed.
        stacks = cache.FindAllLayerStacksUsingLayer(layer)
        if not stacks:
            continue
        sites = sampled_sites(layer)
        for stack in stacks:
            for site in sites:
                for dependency in cache.FindSiteDependencies(stack, site, _ANY_DEPENDENCY, False, False, False):
                    found.add(dependency.indexPath.pathString)
    return found


def sampled_sites(layer):
    """The paths of the prim specs (variant selections kept: `/A{v=a}`) of
    `layer` with a property of more than one time sample."""
    sites = set()
    samples = layer.GetNumTimeSamplesForPath

    def visit(path):
        if path.IsPropertyPath() and samples(path) > 1:
            sites.add(path.GetPrimOrPrimVariantSelectionPath())
    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    return sites
