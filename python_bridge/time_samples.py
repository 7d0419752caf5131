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

Cost (`sampled_prims`'s budget): the traversal calls Python once per spec
(about 1.5 µs), in the bridge, before the workers fork; the answer spares
each prim of a chunk four to five calls (about 8 µs of pxr), which the
processes share. A set in its own layers, its shot's samples in a small
layer, pays next to nothing. A flattened shot (the set and its camera in
one layer, about six specs a mesh) would pay more than it saves: 0.2 s
of traversal on a flattened bench (d) against 0.1 s saved on two cores.
So a layer's traversal is first priced, by what listing its time samples
took (`ListAllTimeSamples` visits every spec too, in C++: the traversal
took 2.4 to 7.9 times as long on bench (d), (e) and a flattened (d)), and
when the listings and the traversals would cost more than the answer
spares, the answer is not sought (every prim is asked, as without it).
The price is a measured time, so which way a borderline stage goes may
change from run to run; the read is the same either way (the layer is
the same bytes).
"""
import os
import time

from pxr import Pcp, Sdf

# "0": every attribute is asked whether it varies, as without the answer
# (for a comparison, or should the answer ever be wrong); "1": the answer
# is sought whatever it costs (tests of small stages); unset: when it is
# worth its cost.
VARIABLE = "USDSTEREO_TIME_SAMPLE_SITES"
# A layer's traversal takes at most about this many times what listing its
# time samples took (measured 2.4 to 7.9; the module's doc).
TRAVERSAL_PER_LISTING = 8.0
# Seconds of pxr calls the answer spares per prim of a chunk (four to five
# `ValueMightBeTimeVarying` calls of about 2 µs).
SPARED_PER_PRIM = 8e-6
# The dependencies a site may have: any arc, virtual ones too (a
# specializes or inherits of a class with no spec of its own yet).
_ANY_DEPENDENCY = Pcp.DependencyTypeAnyIncludingVirtual


def sampled_prims(stage, prims, processes):
    """The path strings of the prims of `stage` that may hold an attribute
    animated by time samples (the module's doc), or None: then every prim
    is asked. None when this cannot be told (no Pcp cache to ask), is not
    to be (VARIABLE "0"), or would cost more than it spares the `prims`
    prims of the read's chunks, read by `processes` processes (unless
    VARIABLE is "1")."""
    wanted = os.environ.get(VARIABLE)
    get_cache = getattr(stage, "_GetPcpCache", None)
    if get_cache is None or wanted == "0":
        return None
    cache = get_cache()
    # The wall time the answer may take: what it spares, shared by the processes.
    budget = float("inf") if wanted == "1" else SPARED_PER_PRIM * prims / max(1, processes)
    # What the listings took, and what the traversals would take.
    spent, priced, to_traverse = 0.0, 0.0, []
    for layer in stage.GetUsedLayers():
        start = time.perf_counter()
        sampled = layer.ListAllTimeSamples()
        listing = time.perf_counter() - start
        spent += listing
        # A value clip's layer is in no layer stack (clips are under
        # `clipped` prims, always asked): not traversed.
        stacks = cache.FindAllLayerStacksUsingLayer(layer) if sampled else None
        if stacks:
            priced += TRAVERSAL_PER_LISTING * listing
            to_traverse.append((layer, stacks))
        if spent + priced > budget:
            return None
    found = set()
    for layer, stacks in to_traverse:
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
