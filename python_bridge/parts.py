"""A set composed in parts: its roots (payload prims, or the placements a
set references) cut into blocks, each block composed, planned, read and
let go of by one process only (the bridge or one of its workers), one
block at a time.

Why: the pxr floor holds the whole composed stage at once; on sets of
many small prims composition is most of its memory. A process that
composes one block beside the prims outside the set holds the prims of
that block only (measured on bench h: 127 MB against 173 MB for the
whole stage, in one process), and several processes split the time. A
worker that shares the bridge's composed stage would also copy each page
either process writes (docs/PLATFORM.md, "Forked workers and the heap"):
these workers compose their own, forked by the bridge's zygote
(workers.Zygote), since a fork of a process that has composed can hang
in its own first composition (docs/PLATFORM.md, "A forked child must not
compose"). See ARCHITECTURE.md, "Composing a set in parts".

This module knows the stage, not the read. Before the fork it finds the
cut, composing nothing of the set, and says which process owns each root
and where each block lies in the walk's order. `SceneReader`
(usdstereo_bridge.py) plans and reads the blocks. There are two cuts:

- By masks (`open_masked`), for a set of references: from prim indices
  alone, the stage's prims level by level down to the first level of
  enough roots. The stage is opened masked to the roots without
  references (`Layout.mask`, widened once to what they target); a block
  is composed by setting the mask to that and the block's roots
  (`Layout.show`).
- By payloads (`cut`), for a set of payloads: the stage opened with none
  loaded, its skeleton (every prim it has so) walked once. A block is
  composed by loading its payloads, unloading the last block's.

The walk's order is that of `Usd.PrimRange` over the whole stage: a
root's subtree comes where the root is. A block is a run of up to
`block_roots` roots that follow each other in that order with only
grouping prims between them. A prim outside the roots that draws or is a
camera ends a block and is always the bridge's: a gprim, an instance, a
point instancer, a SkelRoot. So is a root without references. The rig
and everything outside the roots are then read as one process reads
them. Blocks are dealt in turn to the processes, block k to process
k mod P (0: the bridge), so that all of them read at once while the
bridge sends each block in the walk's order.

A stage is not cut (`open_masked` returns None; `cut` loads it all and
returns None; or `read_in_parts` raises NotCut before it sends anything):
- when it has fewer than MIN_BLOCKS blocks of roots;
- for masks, when fewer than half the roots have references, or a root
  has a payload;
- for payloads, when a payload prim is instanceable or itself draws, or
  a payload lies below something that draws;
- when the camera given lies below a root;
- without a camera given, when the prims outside the set do not hold
  exactly one stereo camera (`read_in_parts`). A stereo camera a block's
  walk then finds inside the set has the whole stage's search say what
  the read is (most often: several cameras, an error).
"""
from pxr import Sdf, Usd, UsdGeom, UsdSkel

# Roots per block at least: small enough that the processes take turns
# often (a process waits at most a block for another), large enough that
# a block's hand-over costs little beside its reading.
BLOCK_ROOTS = 32
# Blocks per process, about, on a set of more roots (`block_roots`): each
# block composed costs a fixed part (the change processing of a load or a
# mask): 0.86 s for bench h's 2,500 payloads in blocks of 32 against 0.69 s
# in blocks of 128, measured in one process. Fewer, larger blocks leave a
# process idle longer at the end of the read (the blocks are dealt before
# it, not claimed), and a process holds one block at a time: 16 gave
# bench g and h 2 to 3 % less time than 8 (one round each, alternating).
BLOCKS_PER_PROCESS = 16


def block_roots(roots, processes):
    """The roots per block of a set of `roots` roots read by `processes`
    processes: BLOCKS_PER_PROCESS blocks each, of BLOCK_ROOTS roots at
    least."""
    return max(BLOCK_ROOTS, roots // (BLOCKS_PER_PROCESS * max(1, processes)))


# Fewer blocks than this: the stage is composed whole and read as before.
MIN_BLOCKS = 4
# The skeleton walk's predicate: the default one without `IsLoaded`, so
# that it meets a payload prim that is not loaded (and prunes there).
SKELETON_PREDICATE = Usd.PrimIsActive & Usd.PrimIsDefined & ~Usd.PrimIsAbstract
# The schemas of a prim that draws or is a rig's, which ends a block.
_DRAWS = (UsdGeom.Gprim, UsdGeom.PointInstancer, UsdSkel.Root, UsdGeom.Camera)
_DRAW_TYPE_NAMES = ("Gprim", "PointInstancer", "SkelRoot", "Camera")
# Levels below the pseudo-root a cut by masks looks down.
MASK_DEPTH = 6


class Layout:
    """Where a stage's parts are read: `blocks` (each a list of part root
    paths, payload prims or the roots of a masked set, in the walk's
    order), `processes`, and each root's and each drawing skeleton prim's
    place in the walk (`position`). `mask`: the population mask of this
    process's stage when the set is cut by masks (None: by payloads)."""

    __slots__ = ("blocks", "processes", "position", "block_of_root", "mask", "shown")

    def __init__(self, blocks, processes, position, mask=None):
        self.blocks, self.processes, self.position, self.mask = blocks, processes, position, mask
        self.block_of_root = {p: k for k, block in enumerate(blocks) for p in block}
        # The block this process's stage has composed (`show`), if any.
        self.shown = None

    def __getstate__(self):
        # Sent to a worker the zygote forks (workers.InSequence): pxr's
        # paths and masks do not pickle, their strings do.
        return ([[p.pathString for p in block] for block in self.blocks], self.processes,
                {p.pathString: at for p, at in self.position.items()},
                None if self.mask is None else [p.pathString for p in self.mask.GetPaths()])

    def __setstate__(self, state):
        blocks, processes, position, mask = state
        self.__init__([[Sdf.Path(p) for p in block] for block in blocks], processes,
                      {Sdf.Path(p): at for p, at in position.items()},
                      None if mask is None else Usd.StagePopulationMask([Sdf.Path(p) for p in mask]))

    def show(self, stage, block, widen):
        """Composes `block` on this process's `stage` (opened as
        `read_in_parts` opens it: no payload loaded, or masked to `mask`),
        and lets go of the block it composed before: loads the block's
        payloads and unloads the last one's, or sets the stage's mask to
        `mask` and the block's roots (`widen`: grown by what their prims
        target, `Usd.Stage.ExpandPopulationMask`). So a process holds the
        prims of one block at a time beside those outside the set. Nothing
        when `block` is the one shown."""
        if block == self.shown:
            return
        roots = self.blocks[block]
        if self.mask is None:
            stage.LoadAndUnload(roots, self.blocks[self.shown] if self.shown is not None else [])
        else:
            stage.SetPopulationMask(self.mask.GetUnion(Usd.StagePopulationMask(roots)))
            if widen:
                self.widen_shown(stage)
        self.shown = block

    def widen_shown(self, stage):
        """The masked stage with the block shown grown by what its prims
        target (`Usd.Stage.ExpandPopulationMask`), until the next `show`;
        nothing for payloads."""
        if self.mask is not None:
            stage.ExpandPopulationMask()

    def widen(self, stage):
        """The masked stage outside the set (nothing shown yet) with every
        prim its relationships target added (`Usd.Stage.ExpandPopulationMask`:
        a point instancer's prototypes, a skeleton, a material elsewhere in
        the set), which `mask` then holds for every block; nothing for
        payloads, whose stage holds every prim outside them."""
        if self.mask is not None:
            stage.ExpandPopulationMask()
            self.mask = stage.GetPopulationMask()

    def owner(self, block):
        """The process that reads `block`: 0 the bridge, 1.. its workers."""
        return block % self.processes

    def blocks_of(self, process):
        """The blocks `process` reads, in order."""
        return [k for k in range(len(self.blocks)) if self.owner(k) == process]

    def block_of(self, path):
        """The block of the root at or above `path` (an Sdf.Path), or None
        for a prim outside the roots (the skeleton's)."""
        while path != Sdf.Path.absoluteRootPath and not path.isEmpty:
            k = self.block_of_root.get(path)
            if k is not None:
                return k
            path = path.GetParentPath()
        return None

    def place(self, path):
        """The walk position that orders a job at `path`: its root's, or,
        outside the roots, its own or its nearest listed ancestor's (a
        prim that draws there is listed: `cut`, `open_masked`)."""
        while path != Sdf.Path.absoluteRootPath and not path.isEmpty:
            at = self.position.get(path)
            if at is not None:
                return at
            path = path.GetParentPath()
        return -1


def open_masked(prim_indices, processes, camera=None):
    """The `Layout` of a set of references cut by population masks (its
    `mask`: the prims every process composes first), or None when it is
    not to be cut so. The cut is found without composing the set: from
    prim indices (`prim_indices`, a Pcp.Cache), the pseudo-root's
    children, then theirs, each prim without arcs of its own replaced by
    its children, until MIN_BLOCKS blocks' worth of roots are met (at most
    MASK_DEPTH levels). Then the roots' own specs, in the root layer stack,
    say which have references: at least half of them must (a set's
    placements of assets), and none a payload (a set of payloads is cut by
    them, `cut`). Roots without references, and instanceable ones, are the
    bridge's (in the first mask); a root that draws needs no more care than
    any prim below a root: only the process whose mask holds it composes
    it, and a worker hands back what a chunk cannot capture."""
    want = MIN_BLOCKS * BLOCK_ROOTS
    frontier = [Sdf.Path.absoluteRootPath]
    for _ in range(MASK_DEPTH):
        if len(frontier) >= want:
            break
        grown, changed = [], False
        for path in frontier:
            index, _ = prim_indices.ComputePrimIndex(path)
            # A prim that draws (or is a camera, or instanceable) is a root
            # of the bridge's, never opened up: what it draws is one job.
            stack = index.primStack
            type_name = next((spec.typeName for spec in stack if spec.typeName), "")
            leaf = len(index.rootNode.children) or _draws_type(type_name) or any(
                spec.HasInfo("instanceable") and spec.instanceable for spec in stack)
            names = [] if leaf else index.ComputePrimChildNames()[0]
            if names:
                grown.extend(path.AppendChild(n) for n in names)
                changed = True
            else:
                grown.append(path)
        frontier = grown
        if not changed:
            break
    if processes < 2 or len(frontier) < want:
        return None
    layers = prim_indices.layerStack.layers

    def own_specs(path):
        """(has references, has a payload, instanceable) by the root layer
        stack's specs of `path`."""
        refs = payload = instanceable = False
        for layer in layers:
            spec = layer.GetPrimAtPath(path)
            if spec:
                refs = refs or spec.HasInfo("references")
                payload = payload or spec.HasInfo("payload")
                instanceable = instanceable or (spec.HasInfo("instanceable") and spec.instanceable)
        return refs, payload, instanceable
    # A few first: a set of plain prims (no references) is told at once.
    head = [own_specs(p) for p in frontier[:2 * want]]
    if 2 * sum(r for r, _, _ in head) < len(head):
        return None
    specs = head + [own_specs(p) for p in frontier[2 * want:]]
    if any(payload for _, payload, _ in specs) or 2 * sum(r for r, _, _ in specs) < len(specs):
        return None
    blocks, position, current, first = [], {}, None, []
    size = block_roots(sum(refs and not instanceable for refs, _, instanceable in specs), processes)
    for path, (refs, _, instanceable) in zip(frontier, specs):
        position[path] = len(position)
        if not refs or instanceable:
            first.append(path)
            current = None  # what follows starts a new block
            continue
        if current is None or len(current) == size:
            current = []
            blocks.append(current)
        current.append(path)
    if len(blocks) < MIN_BLOCKS:
        return None
    found = Layout(blocks, processes, position, Usd.StagePopulationMask(first))
    if camera is not None and found.block_of(Sdf.Path(camera)) is not None:
        return None
    return found


def _draws_type(type_name):
    """Whether a prim of `type_name` draws or is a camera (`_DRAWS`)."""
    if not type_name:
        return False
    t = Usd.SchemaRegistry.GetTypeFromName(type_name)
    return any(t.IsA(Usd.SchemaRegistry.GetTypeFromName(n)) for n in _DRAW_TYPE_NAMES)


def cut(stage, processes, camera=None):
    """The `Layout` of `stage` (opened with `Usd.Stage.LoadNone`) for
    `processes` processes; else, when it is not to be cut (see the
    module's doc), None and every payload loaded, as the stage would have
    opened with `Usd.Stage.LoadAll`. `camera`: the path of the camera the
    user named."""
    loadable = stage.FindLoadable()
    found = None
    if processes >= 2 and len(loadable) >= MIN_BLOCKS * BLOCK_ROOTS:
        found = _layout(stage, processes, camera, block_roots(len(loadable), processes))
    if found is None and loadable:
        stage.Load()
    return found


def _layout(stage, processes, camera, size):
    """`cut`'s walk of the skeleton, in blocks of `size` roots at most: the
    Layout, or None (the module's doc)."""
    blocks, position, current = [], {}, None
    # Depth of the shallowest open prim that draws (None: none is open).
    drawing_at = None
    it = iter(Usd.PrimRange.PreAndPostVisit(stage.GetPseudoRoot(), SKELETON_PREDICATE))
    depth = 0
    for prim in it:
        if it.IsPostVisit():
            depth -= 1
            if drawing_at is not None and depth < drawing_at:
                drawing_at = None
            continue
        depth += 1
        path = prim.GetPath()
        if prim.HasAuthoredPayloads():
            if drawing_at is not None or prim.IsInstanceable() or any(prim.IsA(s) for s in _DRAWS):
                return None
            if current is None or len(current) == size:
                current = []
                blocks.append(current)
            current.append(path)
            position[path] = len(position)
            it.PruneChildren()
            continue
        if prim.IsInstance() or any(prim.IsA(s) for s in _DRAWS):
            position[path] = len(position)
            current = None  # what follows starts a new block
            if drawing_at is None:
                drawing_at = depth
    if len(blocks) < MIN_BLOCKS:
        return None
    found = Layout(blocks, processes, position)
    if camera is not None and found.block_of(Sdf.Path(camera)) is not None:
        return None
    return found
