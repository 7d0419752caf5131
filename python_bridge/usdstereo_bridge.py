"""The pxr side of usdstereo: reads composed stages and authors layers.

Run by the Rust tool as one subprocess per invocation (through
`start_bridge.py`); it speaks the protocol in PROTOCOL.md on the pipes it
was given as stdin/stdout (moved to private file descriptors at start-up,
so nothing printed can corrupt them).
Composition (references, payloads, variants, instancing, time samples) is
USD's job, done here by pxr; every computation on the result is the Rust
tool's. This file knows no stereo math: it finds
the rig's prims, reads values by name, and writes whatever layer
description it is given.

Every failure becomes one `error` message whose text names the file, prim
or attribute; a Python traceback never reaches the user.
"""
import itertools
import os
import sys
import time
import traceback
from collections import namedtuple

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import composition  # noqa: E402
import protocol  # noqa: E402
from layers_used import used_layers  # noqa: E402

# Run as the bridge, as a script (start_bridge.py claims them itself and
# imports this module): the protocol moves to its own file descriptors
# before pxr loads (protocol.claim_stdio); imported for anything else, the
# module leaves stdio alone.
PROTOCOL_STREAMS = protocol.claim_stdio() if __name__ == "__main__" else None

from pxr import Gf, Plug, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt  # noqa: E402

# UsdShade and UsdRender (with UsdLux, which they load) add 6 MB to the
# bridge: they are imported by the review requests that use them.

import drawn  # noqa: E402
import parts  # noqa: E402
import shared_assets  # noqa: E402
import skinning  # noqa: E402
import time_samples  # noqa: E402
import workers  # noqa: E402

GENERATED_KEY = "usdstereo:generated"
STEREO_ATTRS = {
    "interaxial": "stereo:interaxial",
    "convergence_distance": "stereo:convergenceDistance",
    "screen_width": "stereo:screenWidth",
    "max_positive_parallax": "stereo:maxPositiveParallax",
    "max_negative_parallax": "stereo:maxNegativeParallax",
}
# Batches of mesh data are flushed at about this size, so memory stays flat.
BATCH_BYTES = 16 << 20
# A mesh read on every frame with at least this many points (on the first
# frame) is read by forked workers too (`workers.in_order`): below it,
# a fork costs more than the frames' decoding.
PARALLEL_MIN_POINTS = 20_000
# A `meshes` batch of small meshes is sent at about this size: the tool holds
# a few replies ahead of its decoding (plus their decoded copies), so the
# bytes in flight on both sides are a few of these, not of BATCH_BYTES.
MESH_BATCH_BYTES = 2 << 20
# The XformCaches (one per frame) are emptied once they hold this many
# transforms, an animated one counting once per frame (it fills every
# frame's cache): they keep every prim they were asked about (about 0.4 kB
# each, 100 MB on 250,000 prims; 60 MB for bench h's 250 moving assets
# when animated ones counted once), while the pass needs only the current
# prim's ancestors, cached again on the next ask. 8192 cost bench h, read
# in parts, 13 MB more than this (237 against 224 MB, bridge and worker);
# 256 saved 1 MB more.
XFORM_CACHE_PRIMS = 1024
# Placements of shared assets (SceneReader.visit_shared) waiting to be sent
# at most, about: a thousandth of bench h's, a few MB when they move.
SHARED_PLACEMENTS_BATCH = 2048
# `_emit_mesh`'s mark for a mesh whose per-frame points follow its batch.
STREAMED = object()
_END = object()
# A mesh's arrays, in the order of its data tuple (points, counts, indices, holes).
MESH_BLOCKS = ("points", "counts", "indices", "holes")
# Each with the batch's list of its per-mesh lengths (SceneReader._new_batch).
MESH_BLOCK_FIELDS = tuple((name, "n_" + name) for name in MESH_BLOCKS)
NO_HOLES = np.zeros(0, dtype=np.int32)
NO_HOLES.flags.writeable = False
# A mesh of at least this many faces, every one a triangle and none a hole,
# is sent without its faceVertexCounts (`face_counts_len` 0, PROTOCOL.md):
# a fifth of an FX cache frame's bytes, and the tool's checks of them. (On
# small meshes, finding out costs about what it saves.)
TRIANGLES_WITHOUT_COUNTS_MIN_FACES = 4096
NO_COUNTS = NO_HOLES


def _owned(frame):
    """A frame (None or a tuple of arrays) whose views of a worker's slot
    (`workers.is_borrowed`) are copied."""
    if frame is None:
        return None
    return tuple(a.copy() if workers.is_borrowed(a) else a for a in frame)


def _joined(arrays):
    """The arrays one after another (the only one as it is, no copy)."""
    if len(arrays) == 1:
        return arrays[0]
    return np.concatenate(arrays) if arrays else np.zeros(0)


class MeshPointsChunks:
    """Sends one mesh's per-frame points as `mesh_points` messages of about
    BATCH_BYTES each (consecutive frames): filled frame by frame (`add`),
    or given whole blocks of frames (`send`)."""

    def __init__(self, out, mesh, n_points):
        self.out, self.mesh = out, mesh
        self.block = np.empty((max(1, BATCH_BYTES // max(1, 12 * n_points)), n_points, 3), dtype=np.float32)
        self.filled = self.first = 0

    def add(self, points):
        self.block[self.filled] = points
        self.filled += 1
        if self.filled == len(self.block):
            self.flush()

    def flush(self):
        if self.filled:
            self._message(self.block[:self.filled])
            self.filled = 0

    def send(self, frames):
        """Sends `frames` ([c, n, 3], the next c frames) as they are, after
        what `add` has filled."""
        self.flush()
        self._message(frames)

    def _message(self, frames):
        w = protocol.Writer()
        w.send(self.out, {"type": "mesh_points", "mesh": self.mesh, "first_frame": self.first,
                          "points": w.blob(frames, "f32")})
        self.first += len(frames)

    def close(self):
        self.flush()


class BridgeError(Exception):
    """A user-facing failure: `kind` per PROTOCOL.md and a one-line message."""

    def __init__(self, kind, message):
        super().__init__(message)
        self.kind = kind
        self.message = message

    def __reduce__(self):
        # A forked worker's failure travels to the bridge pickled (workers.py).
        return (BridgeError, (self.kind, self.message))


# ---------------------------------------------------------------- reading


def open_stage(path, load=Usd.Stage.LoadAll, mask=None):
    """The composed stage at `path` (`load`: its payloads loaded, or none
    for a read in parts; `mask`: only the prims a read in parts composes
    first), or a BridgeError saying why it cannot be."""
    if not os.path.exists(path):
        raise BridgeError("stage", f"{path}: no such file")
    if os.path.isdir(path):
        raise BridgeError("stage", f"{path}: is a folder, not a USD stage")
    if not os.access(path, os.R_OK):
        raise BridgeError("stage", f"{path}: cannot be read (permission denied)")
    try:
        stage = composition.open_with_options(path, load, mask)
    except Tf.ErrorException as e:
        raise BridgeError("stage", f"{path}: not a readable USD stage ({_first_line(e)})")
    if stage is None:
        raise BridgeError("stage", f"{path}: not a readable USD stage")
    _check_composition(stage, path)
    return stage


def open_in_parts(path, processes, camera=None):
    """The stage at `path` opened for a read in parts by `processes`
    processes, and its `parts.Layout`; the whole stage and None when it is
    not to be cut. A set of references is cut by population masks, found
    from prim indices before anything is populated (`parts.open_masked`);
    a set of payloads by its payload prims, on the stage opened with none
    loaded (`parts.cut`). The indices' layer stays open for the stage, so
    it is not read twice."""
    try:
        indices = composition.prim_indices(path) if os.path.isfile(path) and os.access(path, os.R_OK) else None
    except Tf.ErrorException:
        indices = None  # not a readable layer: `open_stage` says so, as a whole read would
    layout = parts.open_masked(indices, processes, camera) if indices is not None else None
    if layout is not None:
        return open_stage(path, Usd.Stage.LoadAll, layout.mask), layout
    stage = open_stage(path, Usd.Stage.LoadNone)
    return stage, parts.cut(stage, processes, camera)


def _check_composition(stage, what):
    """A composition error stops the read only with `--strict` (today's
    one line); otherwise it is reported, sorted, in `stage_info`. A
    `--variant` that names no variant of the stage is an error."""
    failure = composition.strict_failure(stage)
    if failure:
        raise BridgeError("stage", f"{what}: {failure}")
    try:
        composition.check_variants(stage)
    except composition.OptionsError as e:
        raise BridgeError("stage", str(e))


def stage_options(out, request):
    """The session's resolution options (composition.configure)."""
    try:
        composition.configure(request.get("asset_paths") or [], request.get("variants") or [], request.get("strict"))
    except composition.OptionsError as e:
        raise BridgeError("request", str(e))
    protocol.send(out, {"type": "done"})


def _first_line(e):
    """The useful line of a pxr error: its quoted message, without the C++
    function and file it came from."""
    for line in str(e).strip().splitlines():
        line = line.strip()
        if " : '" in line:
            line = line.split(" : '", 1)[1].rstrip("'")
        if line and not line.startswith("Error in"):
            return line.rstrip(".").strip()
    return type(e).__name__


def frame_list(stage, path, frames):
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    authored = stage.HasAuthoredTimeCodeRange()
    if frames is None:
        a, b = (start, end) if authored else (start, start)
        if b < a:
            raise BridgeError("frames", f"{path}: endTimeCode {_fmt(b)} is before startTimeCode {_fmt(a)}; fix the stage or give --frames")
    else:
        a, b = frames
        if b < a:
            raise BridgeError("frames", f"--frames {_fmt(a)}:{_fmt(b)} is reversed (the first frame must not be after the last)")
        if authored and (a < start or b > end):
            raise BridgeError(
                "frames",
                f"--frames {_fmt(a)}:{_fmt(b)} is outside the stage's frame range {_fmt(start)}:{_fmt(end)} ({path})",
            )
    n = int(np.floor(b - a + 1e-9)) + 1
    if n > 1_000_000:
        raise BridgeError("frames", f"frame range {_fmt(a)}:{_fmt(b)} has {n} frames; at most 1000000 are supported")
    return [a + i for i in range(n)]


def _fmt(v):
    return str(int(v)) if float(v).is_integer() else str(v)


def is_generated(prim):
    # The key holds a ':' and GetCustomDataByKey reads ':' as a key path
    # (a nested dictionary), so look the flat key up in the whole dictionary
    # (only on the prims that have any: most have none; customData has no
    # fallback, so HasAuthoredMetadata is HasCustomData, at half the cost).
    return prim.HasAuthoredMetadata("customData") and bool(prim.GetCustomData().get(GENERATED_KEY))


def _has_stereo_attrs(prim):
    if prim.HasAPI("StereoCameraAPI") if _schema_registered() else False:
        return True
    if "StereoCameraAPI" in (prim.GetMetadata("apiSchemas").GetAddedOrExplicitItems() if prim.HasMetadata("apiSchemas") else []):
        return True
    return any(prim.GetAttribute(n).HasAuthoredValue() for n in ("stereo:interaxial", "stereo:convergenceDistance"))


_SCHEMA = None


def _schema_registered():
    global _SCHEMA
    if _SCHEMA is None:
        _SCHEMA = bool(Usd.SchemaRegistry.GetTypeFromSchemaTypeName("StereoCameraAPI"))
    return _SCHEMA


def _role(prim):
    a = UsdGeom.Camera(prim).GetStereoRoleAttr()
    return a.Get() if a and a.HasAuthoredValue() else "mono"


def find_rig(stage, path, camera):
    """Returns ("api", camera_prim) or ("pair", parent, left, right)."""
    if camera is not None:
        if not Sdf.Path.IsValidPathString(camera) or not Sdf.Path(camera).IsAbsolutePath():
            raise BridgeError("camera", f"--camera {camera}: not an absolute prim path")
        prim = stage.GetPrimAtPath(camera)
        if not prim or not prim.IsActive():
            raise BridgeError("camera", f"{path}: no prim at {camera}")
        if prim.IsA(UsdGeom.Camera) and _has_stereo_attrs(prim):
            return ("api", prim)
        if prim.IsA(UsdGeom.Camera) and _role(prim) in ("left", "right"):
            prim = prim.GetParent()
        pair = _pair_under(prim)
        if pair:
            return ("pair", prim) + pair
        if not prim.IsA(UsdGeom.Camera) and _has_stereo_attrs(prim):
            raise BridgeError("camera", f"{camera}: StereoCameraAPI is on a {prim.GetTypeName() or 'typeless'} prim; it applies to Camera prims only")
        raise BridgeError(
            "camera",
            f"{camera}: not a stereo camera (a Camera with stereo:interaxial and stereo:convergenceDistance, "
            "or the parent of a stereoRole left/right camera pair)",
        )
    return RigSearch.of(stage).result(path)


class RigSearch:
    """`find_rig`'s search of a stage without `--camera`, a prim at a time:
    `visit` every prim of `Usd.PrimRange.Stage` (default predicate), then
    `result`. In one process `SceneReader.plan_stage` visits them in its
    own walk, so a read of the geometry walks the stage once, not twice
    (0.55 s of bench e's 250,000 prims); with workers one of them walks
    (`SearchAside`)."""

    __slots__ = ("found", "role_parents", "camera_types")

    def __init__(self):
        self.found, self.role_parents, self.camera_types = [], set(), {}

    @staticmethod
    def of(stage):
        """The search of every prim of `stage`."""
        search = RigSearch()
        for prim in Usd.PrimRange.Stage(stage, Usd.PrimDefaultPredicate):
            search.visit(prim)
        return search

    def paths(self):
        """What was found, with prim paths (what crosses from a worker)."""
        return [(what, prim.GetPath().pathString) for what, prim in self.found]

    @staticmethod
    def from_paths(stage, found):
        """The search whose `paths()` were `found`, on `stage`."""
        search = RigSearch()
        search.found = [(what, stage.GetPrimAtPath(path)) for what, path in found]
        return search

    def visit(self, prim, info=None, name=None):
        """`info`, `name`: the prim's type info and type name, when its
        caller has them."""
        # Per prim only its type info (its type, cached per type name, and
        # off cameras its applied API schemas, authored or not registered:
        # 3.3 µs a prim against 5.2 for the type name and an apiSchemas
        # lookup, bench e's 250,000 prims). Generated prims (and all below
        # them) are left out in `result`, for the few prims found.
        if info is None:
            info = prim.GetPrimTypeInfo()
            name = info.GetTypeName()
        is_camera = self.camera_types.get(name)
        if is_camera is None:
            is_camera = self.camera_types[name] = prim.IsA(UsdGeom.Camera)
        if is_camera:
            if _has_stereo_attrs(prim):
                self.found.append(("api", prim))
            if _role(prim) in ("left", "right"):
                parent = prim.GetParent()
                if parent.GetPath() not in self.role_parents:
                    self.role_parents.add(parent.GetPath())
                    self.found.append(("pair", parent))
        elif "StereoCameraAPI" in info.GetAppliedAPISchemas():
            self.found.append(("misapplied", prim))

    def result(self, path):
        """("api", camera_prim) or ("pair", parent, left, right): the one
        stereo camera found; a BridgeError when there is none, several, or
        a StereoCameraAPI on a prim that is not a Camera."""
        api, pairs = [], []
        for what, prim in self.found:
            if _under_generated(prim):
                continue
            if what == "api":
                api.append(prim)
            elif what == "misapplied":
                raise BridgeError("camera", f"{prim.GetPath()}: StereoCameraAPI is on a {prim.GetTypeName() or 'typeless'} prim; it applies to Camera prims only")
            else:
                pair = _pair_under(prim)
                if pair and not (prim.IsA(UsdGeom.Camera) and _has_stereo_attrs(prim)):
                    pairs.append((prim,) + pair)
        candidates = [("api", p) for p in api] + [("pair",) + p for p in pairs]
        if not candidates:
            raise BridgeError(
                "camera",
                f"{path}: no stereo camera (no Camera with stereo:interaxial/stereo:convergenceDistance "
                "and no stereoRole left/right camera pair)",
            )
        if len(candidates) > 1:
            names = ", ".join(str(c[1].GetPath()) for c in candidates)
            raise BridgeError("camera", f"{path}: several stereo cameras ({names}); choose one with --camera")
        return candidates[0]


class SearchAside:
    """The rig search of a stage whose read is shared with workers: a forked
    worker searches the stage (`RigSearch.of`) while this process plans its
    read (`SceneReader.plan_stage(search_aside=...)`), so the plan asks for
    no type info and no applied schemas per prim (2 to 3 µs of the plan's
    serial 5 to 8 µs a prim). The worker is forked once the plan has met
    `FORK_PRIMS` prims: a smaller stage is searched here, after its plan,
    in less time than a fork costs."""

    FORK_PRIMS = 2000

    def __init__(self, stage):
        self.stage, self.pending = stage, None

    def start(self):
        stage = self.stage
        self.pending = workers.InBackground(lambda: RigSearch.of(stage).paths())

    def result(self, path):
        """`RigSearch.result` of the whole stage's search."""
        if self.pending is None:
            return RigSearch.of(self.stage).result(path)
        return RigSearch.from_paths(self.stage, self.pending.result()).result(path)

    def close(self):
        """Ends the worker, if one was started (once `result` is known, or
        when the plan failed)."""
        if self.pending is not None:
            self.pending.close()


def _under_generated(prim):
    """Whether prim or an ancestor is the tool's own (is_generated)."""
    while prim and not prim.IsPseudoRoot():
        if is_generated(prim):
            return True
        prim = prim.GetParent()
    return False


def _pair_under(prim):
    if prim.IsPseudoRoot():
        return None
    left = [c for c in prim.GetChildren() if c.IsA(UsdGeom.Camera) and not is_generated(c) and _role(c) == "left"]
    right = [c for c in prim.GetChildren() if c.IsA(UsdGeom.Camera) and not is_generated(c) and _role(c) == "right"]
    if len(left) == 1 and len(right) == 1:
        return (left[0], right[0])
    if left or right:
        if len(left) > 1 or len(right) > 1:
            raise BridgeError("camera", f"{prim.GetPath()}: has {len(left)} left and {len(right)} right stereoRole cameras; expected one of each")
    return None


def camera_samples(w, prim, times):
    cam = UsdGeom.Camera(prim)
    n = len(times)
    out = {k: np.zeros(n) for k in (
        "focal_length", "horizontal_aperture", "vertical_aperture",
        "horizontal_aperture_offset", "vertical_aperture_offset", "near", "far")}
    mats = np.zeros((n, 16))
    proj_list = []
    # The attributes as authored, not GfCamera (which cannot hold an
    # infinite clipping range): the tool validates every value and names it.
    attrs = {
        "focal_length": cam.GetFocalLengthAttr(),
        "horizontal_aperture": cam.GetHorizontalApertureAttr(),
        "vertical_aperture": cam.GetVerticalApertureAttr(),
        "horizontal_aperture_offset": cam.GetHorizontalApertureOffsetAttr(),
        "vertical_aperture_offset": cam.GetVerticalApertureOffsetAttr(),
    }
    for key, attr in attrs.items():
        out[key][:] = _floats(attr, times, prim, attr.GetName())
    for i, rng in enumerate(_values(cam.GetClippingRangeAttr(), times)):
        if rng is None or len(rng) != 2:
            raise BridgeError("camera", f"{prim.GetPath()}: clippingRange is not a pair of numbers ({rng!r})")
        out["near"][i], out["far"][i] = float(rng[0]), float(rng[1])
    for proj in _values(cam.GetProjectionAttr(), times):
        proj_list.append("orthographic" if proj == UsdGeom.Tokens.orthographic else "perspective")
    for i, t in enumerate(times):
        mats[i] = np.asarray(prim_world(prim, t)).reshape(16)
    d = {k: w.blob(v, "f64") for k, v in out.items()}
    d["path"] = str(prim.GetPath())
    d["projection"] = proj_list
    d["local_to_world"] = w.blob(mats, "f64")
    return d


def prim_world(prim, t):
    return UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(t)) if prim.IsA(UsdGeom.Xformable) \
        else Gf.Matrix4d(1)


def stereo_attributes(w, prim, times):
    d = {"path": str(prim.GetPath())}
    for key, name in STEREO_ATTRS.items():
        attr = prim.GetAttribute(name)
        if attr and attr.HasAuthoredValue():
            d[key] = w.blob(_floats(attr, times, prim, name), "f64")
        else:
            d[key] = None
    for key, name in (("convergence_mode", "stereo:convergenceMode"), ("pivot", "stereo:pivot")):
        attr = prim.GetAttribute(name)
        d[key] = str(attr.Get()) if attr and attr.HasAuthoredValue() else None
    return d


def _values(attr, times):
    """`attr`'s value on each of `times`: read once when pxr says it cannot
    vary (ValueMightBeTimeVarying false: certainly constant; most of a
    rig's attributes), else on every frame (a 240-frame rig's dozen
    attributes read per frame cost 40 ms before any geometry is read)."""
    if not attr.ValueMightBeTimeVarying():
        return [attr.Get(Usd.TimeCode(times[0]))] * len(times)
    return [attr.Get(Usd.TimeCode(t)) for t in times]


def _floats(attr, times, prim, name):
    """`_values` of a number attribute, as floats; a value that is not a
    number is a BridgeError naming it."""
    out = []
    for v in _values(attr, times):
        try:
            out.append(float(v))
        except (TypeError, ValueError):
            raise BridgeError("camera", f"{prim.GetPath()}: {name} is not a number ({v!r})")
    return np.array(out, dtype=np.float64)


def read_rig(w, stage, path, camera, times):
    """The `rig` message of the stage's stereo camera and the rig's prims
    (which the geometry read leaves out)."""
    return rig_message(w, find_rig(stage, path, camera), times)


def rig_message(w, found, times):
    """`read_rig` for a camera `find_rig` found."""
    if found[0] == "api":
        prim = found[1]
        return {"type": "rig", "kind": "api", "camera": camera_samples(w, prim, times),
                "attributes": stereo_attributes(w, prim, times)}, [str(prim.GetPath())]
    _, parent, left, right = found
    mats = np.array([np.asarray(prim_world(parent, t)).reshape(16) for t in times])
    return {"type": "rig", "kind": "pair", "parent": str(parent.GetPath()),
            "parent_to_world": w.blob(mats, "f64"),
            "left": camera_samples(w, left, times), "right": camera_samples(w, right, times),
            "attributes": stereo_attributes(w, parent, times)}, [str(parent.GetPath())]


def _parent_path(path):
    """The parent of an absolute prim path string ("/" for "/" itself)."""
    return path[:path.rindex("/")] or "/"


# What the traversal asks of a prim's type (SceneReader.kind).
PrimKind = namedtuple("PrimKind", "imageable xformable gprim mesh point_instancer skel_root")
# A plain gprim in SceneReader.plan_stage's chunks: its opinions are read
# by the chunk's reader, from its parent's state; `path`, its path string.
Unit = namedtuple("Unit", "prim kind parent_state path")
# The plan's entry for a unit (a plain gprim) and each prim below it:
# nothing there is planned (SceneReader.plan_stage).
BELOW_UNIT = (None, False, True)


class Pending:
    """A prim of the plan that only groups others (an Xform, a Scope, a
    typeless prim: no gprim, instance, point instancer or SkelRoot) whose
    state is not read by the plan: `parent` is its parent's plan entry
    ((state, under a SkelRoot, pruned), never under one) or Pending. The
    reader of a chunk whose units lie below it reads it, once per process
    (`SceneReader.pending_state`, kept in `resolved`): an asset's
    transform prims (a Maya export has one above every mesh) are then read
    on every core, not in the plan's one walk."""

    __slots__ = ("prim", "kind", "parent", "resolved")

    def __init__(self, prim, kind, parent):
        self.prim, self.kind, self.parent, self.resolved = prim, kind, parent, None


# What SceneReader._filter says the pass does with a prim.
VISIT, PASS, PRUNE = "visit", "pass", "prune"
HIDDEN_PURPOSES = (UsdGeom.Tokens.guide, UsdGeom.Tokens.proxy)
# Plain gprims per chunk of SceneReader.read_stage: enough that a chunk's
# pickle and replay cost little beside its reading, few enough that the
# processes share a stage of a few thousand meshes (a stage of fewer than
# two chunks is read by this process alone).
SHARD_UNITS = 256


class Chunk:
    """A chunk of `SceneReader.plan_stage`: up to SHARD_UNITS units, held
    as runs of consecutive siblings (first prim, kind, parent's state,
    count), the units made again when the chunk is read (`__iter__`).

    Why runs: a Usd.Prim and its Unit held per gprim cost 214 bytes of
    Python objects, 53 MB for the plan of 250,000 small meshes, kept while
    the whole stage is read and shared with the forked workers, which copy
    the pages they touch; a stage's gprims mostly come as long runs of
    siblings (a group of props), so a chunk holds a few runs. Walking a run
    costs a `GetFilteredNextSibling` per unit (1.7 µs), with the predicate
    the plan's `Usd.PrimRange` walks with, so it meets the same prims."""

    __slots__ = ("runs", "units", "below")

    def __init__(self):
        # `below`: the prims of the units below which something may draw
        # (`SceneReader.plan_stage`; rare), each with whether the bridge
        # must read it (True: something below is a job of its own or not
        # a mesh) or its chunk's reader may (False: meshes only).
        self.runs, self.units, self.below = [], 0, {}

    def below_of(self, prim):
        """`below` of the unit of `prim`: None when nothing below it may draw."""
        return self.below.get(prim) if self.below else None

    def add(self, prim, kind, parent_state, follows):
        """Appends the unit of `prim`; `follows`: it is the next sibling,
        under the predicate, of the unit added last."""
        runs = self.runs
        if follows and runs:
            last = runs[-1]
            if last[1] is kind and last[2] is parent_state:
                runs[-1] = (last[0], kind, parent_state, last[3] + 1)
                self.units += 1
                return
        runs.append((prim, kind, parent_state, 1))
        self.units += 1

    def __len__(self):
        return self.units

    def __iter__(self):
        for first, kind, parent, count in self.runs:
            prim = first
            path = first.GetPath().pathString
            # A sibling's path is its name below the run's parent: a name
            # is one pxr call, a path string two (1.2 against 2.6 µs).
            above = path[:path.rindex("/") + 1]
            for k in range(count):
                if k:
                    prim = prim.GetFilteredNextSibling(Usd.PrimDefaultPredicate)
                    path = above + prim.GetName()
                # A Unit's fields, as a plain tuple (a namedtuple is made
                # by a Python call: 0.4 µs a unit).
                yield prim, kind, parent, path

    def unit(self, k):
        """The chunk's unit `k` (counted from 0), a `Unit`."""
        return Unit._make(next(itertools.islice(iter(self), k, None)))


class Captured:
    """What `SceneReader.read_units` read in a chunk, in arrays (a chunk
    crosses a pipe: a few large arrays pickle at memory speed, thousands of
    small ones at a few µs each). `records`, in order: a batch of meshes
    (`SceneReader._new_batch`'s, its blocks joined), a shape (its dict), or
    the index in the chunk of a unit left to the bridge (`ReadAlone`); the
    meshes' and shapes' ids count from 0 in that order. `placements`: a
    `Placements` (tuples while the chunk is read). `stats`: the counters it
    added."""

    __slots__ = ("records", "placements", "stats")

    def __init__(self):
        self.records, self.placements, self.stats = [], [], {}

    def take_batch(self, reader):
        """Moves the reader's pending meshes into `records`."""
        batch = reader.batch
        if batch["paths"]:
            for name in MESH_BLOCKS:
                batch[name] = _joined(batch[name])
            self.records.append(batch)
            reader._new_batch()

    def finish(self, reader):
        self.take_batch(reader)
        self.placements = Placements.of(self.placements)


class ReadAlone(Exception):
    """A gprim a chunk cannot capture (SceneReader.read_alone)."""


class Placements:
    """Placements in arrays, as a `placements` message carries them: the
    mesh ids [n], the first frame's transforms [n,16], the animated ones
    [(index, [F,16])], the visibility where not always visible
    [(index, [F] bool)] and the labels."""

    __slots__ = ("mesh", "static", "animated", "visibility", "labels")

    def __init__(self, mesh, static, animated, visibility, labels):
        self.mesh, self.static, self.animated, self.visibility, self.labels = mesh, static, animated, visibility, labels

    @staticmethod
    def of(items):
        """From (mesh id, transform Track, visibility Track, label) items."""
        n = len(items)
        mesh = np.zeros(n, dtype=np.int64)
        static = np.zeros((n, 16))
        animated, visibility, labels = [], [], []
        # One array per animated Track, however many placements share it
        # (the meshes of an animated asset share its transform): packed
        # for the pipe, and sent, once (`workers._pack`, `protocol.Writer`).
        frames_of = {}
        for j, (m, xf, vis, label) in enumerate(items):
            mesh[j] = m
            labels.append(label)
            if xf.animated():
                frames = frames_of.get(id(xf))
                if frames is None:
                    frames = frames_of[id(xf)] = xf.frames.reshape(-1, 16)
                animated.append((j, frames))
                static[j] = xf.frames[0].reshape(16)
            else:
                static[j] = xf.static.reshape(16)
            if vis.frames is not None and not np.all(vis.frames):
                visibility.append((j, np.asarray(vis.frames, dtype=bool)))
        return Placements(mesh, static, animated, visibility, labels)

    @staticmethod
    def joined(blocks):
        if len(blocks) == 1:
            return blocks[0]
        out = Placements(np.concatenate([b.mesh for b in blocks]), np.concatenate([b.static for b in blocks]), [], [], [])
        offset = 0
        for b in blocks:
            out.animated.extend((offset + j, a) for j, a in b.animated)
            out.visibility.extend((offset + j, v) for j, v in b.visibility)
            out.labels.extend(b.labels)
            offset += len(b.labels)
        return out

    def with_ids(self, ids):
        """The same placements, their mesh ids (0, 1, ...) replaced by
        `ids[id]`."""
        return Placements(ids[self.mesh] if len(self.mesh) else self.mesh, self.static, self.animated, self.visibility,
                          self.labels)


class Track:
    """A per-frame value that is usually constant: `static` or `frames`."""

    __slots__ = ("static", "frames")

    def __init__(self, static=None, frames=None):
        self.static, self.frames = static, frames

    def at(self, i):
        return self.static if self.frames is None else self.frames[i]

    def animated(self):
        return self.frames is not None


def compose(a, b):
    """Row-vector matrices: `a` then `b` (a is more local). Per frame, one
    numpy product over all frames (the same products, frame by frame, as
    a loop over them: 2.5 µs a frame in Python, 1.5 s for the 250 moving
    assets of bench h when they are instances)."""
    if not a.animated() and not b.animated():
        return Track(a.static @ b.static)
    return Track(frames=np.matmul(a.frames if a.animated() else a.static, b.frames if b.animated() else b.static))


def composed_with(b):
    """`compose(a, b)` for each `a` asked, once per distinct Track `a`: the
    meshes of a prototype with no ops of their own share their parent's
    Track, so an animated instance's meshes share one placed Track
    (sent once, `Placements.of`)."""
    done = {}

    def with_b(a):
        c = done.get(id(a))
        if c is None:
            # `a` is held by the prototype's items, so its id stays its own.
            c = done[id(a)] = compose(a, b)
        return c
    return with_b


def both(a, b):
    """Visible on the frames both visibility Tracks are (one pass of numpy:
    an FX cache has a placement per frame, each with a Track per frame)."""
    if a.frames is None and b.frames is None:
        return Track(a.static and b.static)
    n = len(a.frames) if a.frames is not None else len(b.frames)

    def frames(t):
        return np.full(n, bool(t.static)) if t.frames is None else np.asarray(t.frames, dtype=bool)
    return Track(frames=frames(a) & frames(b))


def _any_varies(attrs):
    """Whether any of `attrs` (Usd.Attributes, or None for one not
    authored) may vary over time."""
    for a in attrs:
        if a is not None and a.ValueMightBeTimeVarying():
            return True
    return False


# Transform ops whose value type cannot hold a spline (vectors, a
# quaternion, a matrix: Ts splines are scalar double, float and half
# only); rotateX, rotateY, rotateZ and any op type not listed may.
_OPS_WITHOUT_SPLINES = frozenset(("translate", "scale", "orient", "transform", "rotateXYZ", "rotateXZY",
                                  "rotateYXZ", "rotateYZX", "rotateZXY", "rotateZYX"))


def _may_hold_spline(op_name):
    """Whether the transform op attribute `op_name` ("xformOp:TYPE[:SUFFIX]")
    is of a type a spline may animate."""
    return op_name.split(":", 2)[1] not in _OPS_WITHOUT_SPLINES


def _mesh_attributes(prim, names):
    """A mesh's points, faceVertexCounts, faceVertexIndices and holeIndices
    attributes, None where `names` (its authored properties) has none: the
    schema's fallbacks, no points or topology (nothing drawn), no holes.
    Spelled out, not a loop over the names: this runs once per mesh of a
    set, and in Python 3.11 each comprehension is a call."""
    attribute = prim.GetAttribute
    return (attribute("points") if "points" in names else None,
            attribute("faceVertexCounts") if "faceVertexCounts" in names else None,
            attribute("faceVertexIndices") if "faceVertexIndices" in names else None,
            attribute("holeIndices") if "holeIndices" in names else None)


def _visible_anywhere(v):
    return bool(v.static) if v.frames is None else bool(np.any(v.frames))


class SceneReader:
    """Walks the composed stage and streams meshes, shapes and placements."""

    def __init__(self, stage, times, out, exclude):
        self.stage, self.times, self.out = stage, times, out
        self.exclude = set(exclude)
        self.time_codes = [Usd.TimeCode(t) for t in times]
        self.caches = [UsdGeom.XformCache(t) for t in self.time_codes]
        self.cached_transforms = 0
        # (parent path, root path) and the Track `placed_transform` found
        # for it last (shared, never modified).
        self.parent_transform = (None, None)
        self.kinds = {}
        self.prototypes = {}
        self.mesh_count = 0
        self.batch = None
        self.shapes = []
        self.placements = []
        self.stats = {"meshes": 0, "shapes": 0, "placements": 0, "prototypes": 0}
        self.include_generated = False
        # Review colours (display_color) cost a primvar and a material
        # lookup per gprim; a run that draws nothing asks for none (grey).
        self.colors = True
        self.skinning = skinning.SkinnedPrims(times)
        self.skel_roots = False  # skinned prims lie under a SkelRoot met first
        self.deforming_prototypes = {}  # prototype path -> UsdSkel deforms some of it
        # The stage's placements not yet sent, in order, and how many were
        # sent; meshes emitted for a gprim outside any prototype have exactly one.
        self.placed, self.placed_sent = [], 0
        self.placing_once = False
        self.capture = None  # a Captured while read_units reads a chunk
        # No prim of a stage without prototypes is an instance: the walks
        # ask none (0.8 µs a prim).
        self.has_instances = bool(stage.GetPrototypes())
        # A read in parts: composes the block of a prim a worker left to
        # this process (`replay`).
        self.load_for = None
        # Placements that share an asset (shared_assets.py): the keys, a
        # `SharedAssets`, when the read shares any (`read_scene`); the keys
        # the plan has met; its shared jobs (path -> key); and per key the
        # items of its asset relative to a placement, or None where it
        # cannot share (`shared_items`).
        self.sharing = None
        self.shared_seen = set()
        self.shared_jobs = {}
        self.shared_relative = {}
        # The stage prims that may hold an attribute animated by time
        # samples (time_samples.py), found for a whole read (`read_stage`;
        # None: not known), and the same while the reader of a chunk reads
        # a unit's own prim and the prims that only group above it (plain
        # stage prims, no instance proxy, none under value clips), None
        # otherwise: where it does not hold a prim, the prim's transform
        # ops, visibility and mesh arrays are not asked whether they vary.
        self.sampled_prims = None
        self.samples_known = None
        self._new_batch()

    def display_color(self, prim):
        return display_color(prim) if self.colors else list(GREY)

    def _in_excluded(self, prim):
        path = prim.GetPath()
        return any(path.HasPrefix(Sdf.Path(e)) for e in self.exclude)

    # -- the state a prim hands its children (one pre-order pass)

    def kind(self, prim, name=None):
        """What the traversal needs of a prim's type, cached per type name
        (IsA depends on the type name and the stage's fallback types only);
        `name`: the type name, when the caller has it."""
        if name is None:
            name = prim.GetTypeName()
        k = self.kinds.get(name)
        if k is None:
            k = PrimKind(*(prim.IsA(s) for s in (UsdGeom.Imageable, UsdGeom.Xformable, UsdGeom.Gprim, UsdGeom.Mesh,
                                                  UsdGeom.PointInstancer, UsdSkel.Root)))
            self.kinds[name] = k
        return k

    def inherited_state(self, prim, parent, names, clipped, sampled=True):
        """`prim`'s state, (purpose, visibility Track, transform varies,
        under value clips), from its parent's and its own opinions
        (`names`, `opinion_names`): the nearest authored purpose among
        Imageable prims (itself first), as UsdGeomImageable.ComputePurpose;
        visible where it and every Imageable ancestor are not invisible, as
        ComputeVisibility; its transform varies if its own or an ancestor's
        may. Opinions not authored are the schema fallbacks, never read.
        `sampled` False: no attribute of the prim is animated by time
        samples or clips (`samples_known`), so only a scalar op, which a
        spline may animate, is asked whether it varies."""
        purpose, vis, varies, _ = parent
        if "purpose" in names:
            attr = prim.GetAttribute("purpose")
            if attr.HasAuthoredValue():
                purpose = attr.Get()
        if "visibility" in names and _visible_anywhere(vis):
            attr = prim.GetAttribute("visibility")
            if sampled and attr.ValueMightBeTimeVarying():
                vis = both(vis, Track(frames=np.array([attr.Get(t) != UsdGeom.Tokens.invisible for t in self.time_codes])))
            elif attr.Get(self.time_codes[0]) == UsdGeom.Tokens.invisible:
                vis = Track(False)
        if not varies:
            # TransformMightBeTimeVarying (the ops in xformOpOrder) only when
            # an authored op may vary at all: most prims have none. A clip
            # may animate an op whose attribute no layer of the prim holds.
            # Without an xformOpOrder among its opinions a prim has no ops
            # (the attribute has no fallback), so its names are not scanned
            # (a production mesh has a dozen, none an op).
            if clipped:
                varies = prim.IsA(UsdGeom.Xformable) and UsdGeom.Xformable(prim).TransformMightBeTimeVarying()
            elif "xformOpOrder" in names:
                varies = self.own_ops_vary(prim, names, sampled)
        return purpose, vis, varies, clipped

    @staticmethod
    def own_ops_vary(prim, names, sampled):
        """Whether the transform ops of `prim` (not under value clips; its
        `names` hold an xformOpOrder) may vary: TransformMightBeTimeVarying,
        asked only when an authored op may vary at all (`sampled`: as in
        `inherited_state`)."""
        for n in names:
            if n.startswith("xformOp:") and (sampled or _may_hold_spline(n)) \
                    and prim.GetAttribute(n).ValueMightBeTimeVarying():
                return UsdGeom.Xformable(prim).TransformMightBeTimeVarying()
        return False

    def state_above(self, root, in_prototype):
        """The state `root`'s parent hands it: on the stage, the pseudo-root's;
        in a prototype, visible and not moving from the prototype root down
        (what is above a point instancer's prototype, such as a hidden
        container, does not hide it) with the purpose authored above it,
        and under value clips when a point instancer's prototype has a clip
        set authored above it (its prims are stage prims; pxr resolves no
        clips authored above an instance inside its prototype)."""
        purpose, clipped = UsdGeom.Tokens.default_, False
        if in_prototype:
            p = root.GetParent()
            while p and not p.IsPseudoRoot():
                if self.kind(p).imageable:
                    attr = p.GetAttribute("purpose")
                    if attr.HasAuthoredValue():
                        purpose = attr.Get()
                        break
                p = p.GetParent()
            p = root.GetParent()
            while p and not p.IsPseudoRoot() and not clipped:
                clipped = p.HasAuthoredMetadata("clips")
                p = p.GetParent()
        return purpose, Track(True), False, clipped

    def transform_varies(self, prim, root):
        """Whether prim's transform relative to `root` (None: world) may vary:
        its own or an ancestor's below `root` (for prims met outside the
        pass, such as a skeleton)."""
        p = prim
        while p and not p.IsPseudoRoot() and p != root:
            if self.kind(p).xformable and UsdGeom.Xformable(p).TransformMightBeTimeVarying():
                return True
            p = p.GetParent()
        return False

    # -- tracks

    def placed_transform(self, prim, path, root, varies, names):
        """`transform` of a prim the pass visits (`path`: its path string,
        `names`: its `opinion_names`). A prim with no xformOpOrder among its
        opinions has no transform ops of its own (UsdGeomXformable's ops are
        those its xformOpOrder names, and it has no fallback), so it lies
        where its parent does: the parent's transform is computed once and
        shared by the run of siblings that follows (a production asset's
        meshes carry no ops of their own; an XformCache query costs about
        20 µs a prim, a fifth of reading a small mesh)."""
        if "xformOpOrder" in names:
            return self.transform(prim, root, varies)
        parent = _parent_path(path)
        key = (parent, None if root is None else root.GetPath().pathString)
        if self.parent_transform[0] != key:
            up = prim.GetParent()
            at_root = up.IsPseudoRoot() if root is None else up == root
            # Relative to the root, the root itself does not move.
            xf = Track(np.identity(4)) if at_root else self.transform(up, root, varies)
            self.parent_transform = (key, xf)
        return self.parent_transform[1]

    def transform(self, prim, root, varies=None):
        """prim's transform relative to `root` (None: world), per frame if it
        varies (`varies` as the pass found it, else looked up)."""
        if varies is None:
            varies = self.transform_varies(prim, root)
        # An animated transform fills every frame's cache, a static one the
        # first frame's only.
        self.cached_transforms += len(self.caches) if varies else 1
        if self.cached_transforms >= XFORM_CACHE_PRIMS:
            self.cached_transforms = 0
            for cache in self.caches:
                cache.Clear()

        if not varies:
            cache = self.caches[0]
            matrix = cache.GetLocalToWorldTransform(prim) if root is None else cache.ComputeRelativeTransform(prim, root)[0]
            return Track(np.array(matrix, dtype=np.float64))
        if root is None:
            matrices = [cache.GetLocalToWorldTransform(prim) for cache in self.caches]
        else:
            matrices = [cache.ComputeRelativeTransform(prim, root)[0] for cache in self.caches]
        # One conversion of the frames' Gf matrices, not one a frame.
        return Track(frames=np.array(matrices, dtype=np.float64))

    # -- traversal

    @staticmethod
    def opinion_names(prim, clipped):
        """The names of `prim`'s properties that may hold opinions: those
        authored in its layers; under value clips (`clipped`), every
        property it has, builtin ones too, since a clip's values need no
        spec in the prim's own layers (an FX cache's clips often bring
        its points and topology alone)."""
        return prim.GetPropertyNames() if clipped else prim.GetAuthoredPropertyNames()

    def _filter(self, prim, path, kind, parent, root_path):
        """`prim`'s state from its parent's and its own opinions, what the
        pass does with it: VISIT (it may draw), PASS (it does not draw; its
        children may) or PRUNE (neither it nor its children), and the
        names of its properties that may hold opinions (`opinion_names`;
        none for a prim that is not Imageable). `root_path` is the
        prototype's root, None on the stage. A clip set authored on a prim
        (its `clips` metadata) puts it and its descendants under value
        clips."""
        clipped = parent[3] or prim.HasAuthoredMetadata("clips")
        names = self.opinion_names(prim, clipped) if kind.imageable else ()
        if names:
            state = self.inherited_state(prim, parent, names, clipped, clipped or self.may_be_sampled(path))
        else:
            state = parent if clipped == parent[3] else parent[:3] + (clipped,)
        if path == root_path and state[2]:
            state = state[:2] + (False,) + state[3:]  # transforms are relative to the root: its own ops do not count
        if self.include_generated:
            # Review renders: the tool's own geometry (floating windows)
            # counts, even below the rig prim; nothing else there does.
            if path in self.exclude or (not is_generated(prim) and self._in_excluded(prim)):
                return state, PASS, names
        elif path in self.exclude or is_generated(prim):
            return state, PRUNE, names
        if not kind.imageable:
            return state, PASS, names
        purpose, vis = state[0], state[1]
        if purpose in HIDDEN_PURPOSES or not _visible_anywhere(vis):
            return state, PRUNE, names
        return state, VISIT, names

    def collect(self, root, in_prototype, items=None, root_state=None, frame_root=None):
        """Items (mesh id, transform Track relative to root, visibility Track,
        label suffix) of every drawable gprim under `root`, appended to
        `items` or to a new list. One Usd.PrimRange pass: each prim's
        purpose, visibility and transform variability come from its
        parent's (a stack of the ancestors' states) and its own authored
        opinions. The stage itself is read by `read_stage`, which finds
        the same items.

        `in_prototype`: `root` is a prototype's root (an instance's or a
        point instancer's), transforms and labels relative to it. A point
        instancer's prototype is made of stage prims, which UsdSkel skins:
        one that is an instance holding a SkelRoot (`deforms_inside`) is
        walked through instance proxies, not read as its shared prototype.

        With `root_state` (`expand_instance`), `root` is an instance
        already visited with that state: its descendants are walked as
        instance proxies, relative to `frame_root` (None: on the stage,
        world transforms)."""
        items = [] if items is None else items
        predicate = Usd.PrimDefaultPredicate
        if root_state is None and in_prototype and root.IsInstance():
            if not (self.on_stage(root) and self.deforms_inside(root)):
                return self.prototype_items(root.GetPrototype())
            predicate = Usd.TraverseInstanceProxies(predicate)
        root_path = root.GetPath().pathString
        frame = frame_root if root_state is not None else (root if in_prototype else None)
        frame_path = frame.GetPath().pathString if frame is not None else None
        if root_state is None:
            stack = [(_parent_path(root_path), self.state_above(root, in_prototype))]
            it = iter(Usd.PrimRange(root, predicate))
        else:
            stack = [(root_path, root_state)]
            it = iter(Usd.PrimRange(root, Usd.TraverseInstanceProxies(predicate)))
            next(it)  # the instance itself
        for prim in it:
            path = prim.GetPath().pathString
            parent = _parent_path(path)
            while stack[-1][0] != parent:
                stack.pop()
            kind = self.kind(prim)
            state, verdict, names = self._filter(prim, path, kind, stack[-1][1], frame_path)
            stack.append((path, state))
            suffix = path[len(frame_path):] if frame is not None else path
            if verdict is PRUNE or (verdict is VISIT and self.visit(prim, path, kind, state, names, frame, suffix, items)):
                it.PruneChildren()
        return items

    @staticmethod
    def on_stage(prim):
        """Whether `prim` is a stage prim or an instance proxy, not a prim
        of an instance's prototype: UsdSkel binds only on the stage, so
        only there is anything skinned."""
        return not prim.IsInPrototype()

    def visit(self, prim, path, kind, state, names, root, suffix, items):
        """Appends the items a prim the pass visits draws (itself, its
        instance's prototype, its point instancer's instances) to `items`;
        `root` is the prototype's root prim, None on the stage, and
        `suffix` the label of `prim` (its path below the root). True when
        its children are not to be visited (they were drawn through it)."""
        _, vis, varies, _ = state
        if root is None and self.shared_jobs and path in self.shared_jobs:
            self.visit_shared(prim, path, state, names, items)
            return True
        if kind.point_instancer:
            items.extend(self.instancer_items(prim, root, vis, suffix, varies))
            return True
        if prim.IsInstance() and prim != root:
            if (root is None or self.on_stage(root)) and self.deforms_inside(prim):
                self.expand_instance(prim, state, items, root)
                return True
            placed = composed_with(self.placed_transform(prim, path, root, varies, names))
            for mesh, rel, v, sub in self.prototype_items(prim.GetPrototype()):
                items.append((mesh, placed(rel), both(v, vis), suffix + sub))
            return True
        if kind.gprim:
            self.visit_gprim(prim, path, kind, state, names, root, suffix, items)
        elif kind.skel_root and (root is None or self.on_stage(root)):
            self.skinning.add_root(prim)
            self.skel_roots = True
        return False

    def visit_shared(self, prim, path, state, names, items):
        """`visit` for a placement whose asset an earlier one shares (the
        plan's `shared_jobs`): the asset's items relative to a placement
        (`shared_items`), each placed by this one's transform and seen where
        both it and the item are visible, as an instance's are. Where the
        asset cannot share, or this placement is under value clips or holds
        a prim the read leaves out (the rig's), its subtree is walked from
        its state as any other's is."""
        _, vis, varies, clipped = state
        relative = None if clipped or any(e.startswith(path + "/") for e in self.exclude) \
            else self.shared_items(self.shared_jobs[path], prim)
        if relative is None:
            self.collect(prim, False, items, root_state=state)
            return
        placed = composed_with(self.placed_transform(prim, path, None, varies, names))
        for mesh, rel, v, sub in relative:
            items.append((mesh, placed(rel), both(v, vis), path + sub))
        self.stats["shared_placements"] = self.stats.get("shared_placements", 0) + 1
        # Its placements add no mesh to the batch, which flushes by its
        # meshes' bytes: sent by their count instead, so that no more than
        # a batch of them waits here (an animated one holds its frames).
        if items is self.placed and len(items) >= SHARED_PLACEMENTS_BATCH:
            self.flush_batch()

    def shared_items(self, key, prim):
        """The items (mesh id, transform relative to the placement,
        visibility, label below it) of the asset of the placements of `key`,
        read once, below `prim` (one of them), as from a placement visible,
        not moving and of the default purpose: what the placement's own
        state does is applied by `visit_shared`. None, for every placement
        of the key, when the asset cannot share: it holds a SkelRoot (UsdSkel
        binds per placement), a clip set, or a prim that resets the transform
        stack (its place does not follow the placement's)."""
        if key in self.shared_relative:
            return self.shared_relative[key]
        relative = None
        below = iter(Usd.PrimRange(prim, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
        next(below)  # the placement itself: its own transform is its own
        if not any(self.kind(p).skel_root or p.HasAuthoredMetadata("clips")
                   or (self.kind(p).xformable and UsdGeom.Xformable(p).GetResetXformStack()) for p in below):
            neutral = self.state_above(self.stage.GetPseudoRoot(), False)
            relative = self.collect(prim, False, [], root_state=neutral, frame_root=prim)
            self.stats["shared_assets"] = self.stats.get("shared_assets", 0) + 1
        self.shared_relative[key] = relative
        return relative

    def deforms_inside(self, instance):
        """Whether UsdSkel deforms anything of `instance` (it is a SkelRoot,
        or its prototype holds one, through nested instances): its
        prototype cannot be read once for every instance, since UsdSkel
        skins only on the stage (through instance proxies), and a shared
        prototype would draw the bind pose."""
        return self.kind(instance).skel_root or self.prototype_deforms(instance.GetPrototype())

    def prototype_deforms(self, proto):
        """Whether a prototype holds a SkelRoot, itself or in the prototype
        of a nested instance, cached per prototype: each prototype's own
        prims are walked once, never an expanded (proxy) subtree, which on
        a set of nested instances would be the whole set."""
        key = proto.GetPath()
        found = self.deforming_prototypes.get(key)
        if found is None:
            found = self.deforming_prototypes[key] = any(
                self.kind(p).skel_root or (p.IsInstance() and self.prototype_deforms(p.GetPrototype()))
                for p in Usd.PrimRange(proto, Usd.PrimDefaultPredicate))
        return found

    def expand_instance(self, instance, state, items, root=None):
        """Appends the items of an instance UsdSkel deforms (`deforms_inside`),
        read as instance proxies like any other prims, relative to `root`
        (a point instancer's prototype root; None: on the stage): each such
        instance is skinned and read on its own (labels are proxy paths)."""
        if self.kind(instance).skel_root:
            self.skinning.add_root(instance)
            self.skel_roots = True
        self.collect(instance, root is not None, items, root_state=state, frame_root=root)

    def visit_gprim(self, prim, path, kind, state, names, root, suffix, items):
        """`visit` for a gprim (what a chunk's unit is)."""
        _, vis, varies, _ = state
        # One gprim may draw several meshes (one per topology over the
        # range), each on its own frames, or travel with its skeleton
        # instead of its own transform (UsdSkel).
        own = None
        for mesh, xf, frames in self.add_gprim(prim, root, path, names, kind.mesh):
            if xf is None:
                own = own or self.placed_transform(prim, path, root, varies, names)
            items.append((mesh, xf if xf is not None else own, vis if frames is None else both(vis, frames), suffix))

    def read_stage(self, jobs=None):
        """The stage's items, appended to `self.placed` (sent as batches
        flush): those `collect` finds, in its order.

        `jobs`: the stage's `plan_stage`, when made already.

        A gprim's own opinions, geometry and transform cost about 100 µs
        of pxr per mesh, on one core (pxr holds the GIL), so the pass is
        split to run on every core. `plan_stage` walks the stage once and
        lists its jobs: a run of up to SHARD_UNITS plain gprims (no
        instance, none under a SkelRoot) is a chunk; anything else that
        draws (an instance, a point instancer, a skinned character) is a job
        of its own. Chunks are read by this process and forked workers,
        each taking the next when it is free (`workers.in_order`), into a
        `Captured` record of the meshes and placements found, which this
        process replays; it does
        the other jobs itself, in the walk's order, and reads in its place
        a unit a chunk left to it (one read on more than one frame, whose
        frames stream: `read_alone`). So the meshes, their ids and the
        bytes sent are the same whatever the number of cores."""
        if self.include_generated:
            self.collect(self.stage.GetPseudoRoot(), False, self.placed)
            return
        if jobs is None:
            jobs = self.plan_stage()
        chunks = [j for j in jobs if isinstance(j, Chunk)]
        protocol.send(self.out, {"type": "expect", "gprims": sum(map(len, chunks)) + len(jobs) - len(chunks)})
        if chunks:
            # Before the workers fork, who share it.
            self.sampled_prims = time_samples.sampled_prims(self.stage, sum(map(len, chunks)), workers.processes())
            if self.sampled_prims is not None:
                self.stats["time_sampled_prims"] = len(self.sampled_prims)
        captured = workers.in_order(lambda k: self.read_units(chunks[k]), len(chunks))
        try:
            for job in jobs:
                if isinstance(job, Chunk):
                    self.replay(next(captured), job)
                else:
                    prim, path, kind, state, names = job
                    self.visit(prim, path, kind, state, names, None, path, self.placed)
        finally:
            captured.close()

    def plan_stage(self, search=None, search_aside=None):
        """One Usd.PrimRange pass (pre- and post-visits) over the stage: the
        jobs of `read_stage`. A chunk is a `Chunk` of units (prim, kind, its
        parent's state); a job of its own is (prim, path, kind, state,
        authored names), its filters passed. A plain gprim's own opinions
        and path are left to the chunk's reader, and nothing below it is
        planned: the walk asks each prim below it only its type, and a
        unit below which something may draw (an Imageable prim or an
        instance: a gprim below a gprim, a point instancer, a camera) is
        put in its chunk's `below` (`read_unit` reads what is below it).
        A production mesh's children are its GeomSubsets, which draw
        nothing: 2 µs each in the walk, against 5 for a prim the plan
        reads. A prim that only groups others (an Xform, a Scope) is not
        read either: it is `Pending`, read by the readers of the chunks
        below it, or by the plan where a job of its own is met below it.
        So the plan does not prune a hidden group; its gprims are units the
        readers pass over.

        `search`, a `RigSearch`, visits every prim `find_rig`'s walk would:
        the walk then goes on below what it prunes (hidden subtrees, a
        point instancer's prototypes, a unit's descendants), planning
        nothing there. A `SearchAside` is started once the walk has met its
        FORK_PRIMS prims."""
        root = self.stage.GetPseudoRoot()
        return self._plan([(root, (self.state_above(root, False), False, False))], search, search_aside)

    def plan_roots(self, paths, search=None):
        """`plan_stage`'s jobs of the subtrees at `paths` alone (prim paths in
        the walk's order, none below another or below a prim that draws: a
        block of a read in parts, parts.py), each walked from its prim with
        its ancestors' states as the whole walk has them (`entry_above`). A
        run of sibling units ends where one root's subtree does. A root
        the whole walk does not reach plans nothing: no prim on the stage,
        or it or an ancestor left out by the walk's predicate (inactive,
        undefined, abstract). Roots that share an ancestor share its
        `Pending`, as in the whole walk, so its state is read once."""
        starts, above = [], {}
        for path in paths:
            prim = self.stage.GetPrimAtPath(path)
            entry = self.entry_above(prim, above) if prim and Usd.PrimDefaultPredicate(prim) else None
            if entry is not None:
                starts.append((prim, entry))
        return self._plan(starts, search, None)

    def entry_above(self, prim, above=None):
        """The walk's stack entry of `prim`'s parent, when nothing above
        `prim` draws (its ancestors only group): each ancestor `Pending`,
        from the pseudo-root down, as `plan_stage` leaves them; None when
        an ancestor fails the walk's predicate. `above`: the entries made
        so far, by the path of the prim they are the entry of."""
        above = {} if above is None else above
        parent = prim.GetParent()
        key = parent.GetPath()
        if key not in above:
            if parent.IsPseudoRoot():
                above[key] = (self.state_above(parent, False), False, False)
            elif not Usd.PrimDefaultPredicate(parent):
                above[key] = None
            else:
                up = self.entry_above(parent, above)
                above[key] = None if up is None else Pending(parent, self.kind(parent), up)
        return above[key]

    def forget_transforms(self):
        """Empties the frames' XformCaches: a read in parts composes another
        block, and the prims the caches hold may be gone."""
        self.cached_transforms = 0
        for cache in self.caches:
            cache.Clear()

    def _plan(self, starts, search, search_aside):
        """`plan_stage`'s walk from each (prim, the stack entry of its
        parent) of `starts` in turn, one list of jobs."""
        jobs, chunk = [], Chunk()
        kinds = self.kinds
        has_instances = self.has_instances
        fork_at = search_aside.FORK_PRIMS if search_aside is not None else -1
        for start, entry in starts:
            chunk, fork_at = self._plan_from(start, entry, search, search_aside, jobs, chunk, kinds, has_instances, fork_at)
        if chunk:
            jobs.append(chunk)
        return jobs

    def _plan_from(self, root, entry, search, search_aside, jobs, chunk, kinds, has_instances, fork_at):
        """The walk of `_plan` below one start; the chunk it leaves open and
        the prims left before the search aside starts."""
        # The depth of the last unit met, while nothing but its descendants
        # has been met since: a unit met next at that depth is its next
        # sibling.
        last_unit = None
        # Per open prim, ancestors first: (state, under a SkelRoot, pruned);
        # a prim that only groups, its state not read yet, as Pending (read
        # when a job of its own is met below it); a unit and each prim below
        # it as BELOW_UNIT.
        stack = [entry]
        # The chunk of the last unit met, and its prim, which the prims
        # below it (met next) belong to.
        unit_chunk = unit_prim = None
        # Placements that share an asset (`sharing`, None when nothing is
        # shared): the keys met so far, and the depth of the open prim with
        # arcs below which no prim has a key.
        sharing, shared_seen, arcs_at = self.sharing, self.shared_seen, None
        it = iter(Usd.PrimRange.PreAndPostVisit(root, Usd.PrimDefaultPredicate))
        # Looked up once: the loop runs two to three times a prim.
        post_visit, push, pop = it.IsPostVisit, stack.append, stack.pop
        for prim in it:
            if post_visit():
                pop()
                continue
            fork_at -= 1
            if fork_at == 0:
                search_aside.start()
            if search is None:
                name = prim.GetTypeName()
            else:
                # One type info for both (its type name too).
                info = prim.GetPrimTypeInfo()
                name = info.GetTypeName()
                search.visit(prim, info, name)
            top = stack[-1]
            kind = kinds.get(name) or self.kind(prim, name)
            instance = has_instances and prim.IsInstance()
            if top is BELOW_UNIT:
                if kind.imageable or instance:
                    alone = instance or kind.point_instancer or kind.skel_root or (kind.gprim and not kind.mesh)
                    unit_chunk.below[unit_prim] = unit_chunk.below.get(unit_prim, False) or alone
                push(top)
                continue
            depth = len(stack)
            groups = not (kind.gprim or kind.point_instancer or kind.skel_root or instance)
            # A placement whose asset an earlier one shares (shared_assets)
            # is a job of its own, like an instance.
            shared = False
            if arcs_at is not None and depth <= arcs_at:
                arcs_at = None
            if sharing is not None and groups and (top.__class__ is Pending or not (top[1] or top[2])):
                if arcs_at is None:
                    # Below a prim with arcs nothing shares: not looked up.
                    key, arcs = sharing.key(prim.GetPath())
                    if arcs:
                        arcs_at = depth
                    if key is not None:
                        shared = key in shared_seen
                        shared_seen.add(key)
            if top.__class__ is Pending:
                # Below a prim that only groups: a plain gprim or another
                # grouping prim waits for the readers; anything else has
                # the states above it read now.
                if (kind.gprim and not instance or groups) and not shared:
                    parent_state, under_skel, pruned = top, False, False
                else:
                    # Its state (and its Pending ancestors') read now, never
                    # under a SkelRoot.
                    parent_state, pruned = self.pending_state(top)
                    under_skel = False
                    top = stack[-1] = (parent_state, False, pruned)
            else:
                parent_state, under_skel, pruned = top
            if pruned:
                push(top)
                if search is None:
                    it.PruneChildren()
                continue
            if kind.gprim and not under_skel and not instance:
                chunk.add(prim, kind, parent_state, last_unit == depth)
                last_unit = depth
                unit_chunk, unit_prim = chunk, prim
                push(BELOW_UNIT)
                if chunk.units == SHARD_UNITS:
                    jobs.append(chunk)
                    chunk = Chunk()
                continue
            if last_unit is not None and depth <= last_unit:
                last_unit = None  # the last unit's next sibling is not a unit
            if groups and not under_skel and not shared:
                push(Pending(prim, kind, top))
                continue
            path = prim.GetPath().pathString
            state, verdict, names = self._filter(prim, path, kind, parent_state, None)
            own_job = verdict is VISIT and (not groups or shared)
            # Nothing below is planned: hidden, or read with the job (a
            # point instancer's prototypes, an instance's prototype, a
            # shared asset).
            closed = verdict is PRUNE or (own_job and (kind.point_instancer or instance or shared))
            push((state, under_skel or kind.skel_root, closed))
            if closed and search is None:
                it.PruneChildren()
            if own_job:
                if chunk:
                    jobs.append(chunk)
                    chunk = Chunk()
                if shared:
                    self.shared_jobs[path] = key
                jobs.append((prim, path, kind, state, names))
        return chunk, fork_at

    @staticmethod
    def without(jobs, paths):
        """`jobs` without what lies at or below the prims `paths` (the rig's,
        left out as `_filter` leaves out `exclude`, when the rig was found
        by the same walk). A run of a chunk is siblings, so its first prim
        says for all of them."""
        roots = [Sdf.Path(p) for p in paths]

        def under(prim):
            path = prim.GetPath()
            return any(path.HasPrefix(r) for r in roots)
        kept = []
        for job in jobs:
            if isinstance(job, Chunk):
                runs = [run for run in job.runs if not under(run[0])]
                if len(runs) < len(job.runs):
                    below = job.below
                    job = Chunk()
                    job.runs, job.units, job.below = runs, sum(run[3] for run in runs), below
                if job.units:
                    kept.append(job)
            elif not under(job[0]):
                kept.append(job)
        return kept

    @staticmethod
    def by_block(jobs, layout):
        """`jobs` (`plan_stage`'s) as (block, job) in the same order, each
        chunk cut where its runs pass from one block of `layout` to another
        (block None: the skeleton's, parts.py). A run of a chunk is
        siblings, so its first prim says for all of them, unless they are
        roots themselves (`_runs_by_block`)."""
        out = []
        for job in jobs:
            if not isinstance(job, Chunk):
                out.append((layout.block_of(job[0].GetPath()), job))
                continue
            piece, piece_block = None, None
            for part_block, run in SceneReader._runs_by_block(job.runs, layout):
                if piece is None or part_block != piece_block:
                    piece, piece_block = Chunk(), part_block
                    piece.below = job.below
                    out.append((part_block, piece))
                piece.runs.append(run)
                piece.units += run[3]
        return out

    @staticmethod
    def _runs_by_block(runs, layout):
        """(block, run) of each run, a run of roots (gprims a masked set
        references, each a root of its own) cut where its roots' blocks
        change; any other run lies below one root, or none."""
        for run in runs:
            first, kind, parent, count = run
            block = layout.block_of(first.GetPath())
            if count == 1 or first.GetPath() not in layout.block_of_root:
                yield block, run
                continue
            start, n, prim = first, 0, first
            for k in range(count):
                if k:
                    prim = prim.GetFilteredNextSibling(Usd.PrimDefaultPredicate)
                    here = layout.block_of(prim.GetPath())
                    if here != block:
                        yield block, (start, kind, parent, n)
                        start, n, block = prim, 0, here
                n += 1
            yield block, (start, kind, parent, n)

    def unit_at(self, path):
        """The `Unit` of the plain gprim at `path` as `plan_stage` would make
        it: its ancestors, prims that only group (a unit lies below no
        gprim, instance, point instancer or SkelRoot), as `Pending` from
        the pseudo-root down."""
        prim = self.stage.GetPrimAtPath(path)
        return Unit(prim, self.kind(prim), self.entry_above(prim), prim.GetPath().pathString)

    def read_units(self, units):
        """Reads a chunk of plain gprims (`plan_stage`) into a `Captured`:
        the meshes and shapes they draw, with ids counted from 0, and their
        placements."""
        saved = self.mesh_count, self.stats, self.batch
        captured = self.capture = Captured()
        self.mesh_count, self.stats = 0, captured.stats
        self._new_batch()
        try:
            for k, unit in enumerate(units):
                try:
                    self.read_unit(unit, captured.placements, units.below_of(unit[0]))
                except ReadAlone:
                    # Nothing of it was captured: the bridge reads it when
                    # it replays the chunk, streaming its frames.
                    captured.take_batch(self)
                    captured.records.append(k)
            captured.finish(self)
            return captured
        finally:
            self.capture = None
            self.mesh_count, self.stats, self.batch = saved

    def pending_state(self, entry):
        """(state, pruned) of a `Pending` prim, its own opinions read over its
        parent's state (its Pending ancestors' read first); once."""
        if entry.resolved is None:
            parent = entry.parent
            if isinstance(parent, Pending):
                parent_state, pruned = self.pending_state(parent)
            else:
                parent_state, _, pruned = parent
            if pruned:
                entry.resolved = (parent_state, True)
            else:
                prim = entry.prim
                state, verdict, _ = self._filter(prim, prim.GetPath().pathString, entry.kind, parent_state, None)
                entry.resolved = (state, verdict is PRUNE)
        return entry.resolved

    def read_unit(self, unit, items, below=None):
        """One unit of a chunk: its opinions, what it draws, then, when
        `below` is not None (the plan met a prim below it that may draw:
        rare), what its descendants draw, walked as the plan would have
        (`collect` from the unit's state, in the walk's order). A chunk
        leaves to the bridge (ReadAlone, before anything of it is captured)
        a unit with a job of its own or a gprim that is not a mesh below it
        (`below` True: a point instancer, an instance, a skinned character,
        a shape or curves, which the bridge alone reads); one with meshes
        only below it is read here, and left to the bridge, what it
        captured taken back, if one of them must stream its frames."""
        prim, kind, parent, path = unit
        self.samples_known = self.sampled_prims
        try:
            if parent.__class__ is Pending:
                parent, pruned = parent.resolved or self.pending_state(parent)
                if pruned:
                    return
            # The short lane, while no SkelRoot was met (a skinned mesh is
            # read otherwise) and no generated prim is wanted (a review's).
            if below is None and kind.mesh and not self.skel_roots and not self.include_generated \
                    and self._read_plain_mesh(prim, path, parent, items):
                return
            state, verdict, names = self._filter(prim, path, kind, parent, None)
            if verdict is PRUNE:
                return
            if below:
                self.read_alone()
            if below is None:
                if verdict is VISIT:
                    if state[3]:
                        self.samples_known = None  # under value clips
                    self.visit_gprim(prim, path, kind, state, names, None, path, items)
                return
        finally:
            self.samples_known = None
        # Below it, instance proxies may be met: pxr is asked about each prim.
        mark = self.capture_mark(items) if self.capture is not None else None
        try:
            if verdict is VISIT:
                self.visit_gprim(prim, path, kind, state, names, None, path, items)
            if below is not None:
                self.collect(prim, False, items, root_state=state)
        except ReadAlone:
            if mark is not None:
                self.capture_rollback(items, mark)
            raise

    def _read_plain_mesh(self, prim, path, parent, items):
        """`read_unit` of a mesh with nothing below it whose own opinions
        only shape and place it, as `_filter` and `visit_gprim` would read
        it (the same calls, without their layers: a set's meshes are
        nearly all such, and the layers cost about a tenth of their read);
        False, nothing read, for any other: under value clips, or with its
        own purpose, visibility, orientation or holes, or animated points
        or topology (the general path reads those)."""
        if parent[3] or prim.HasAuthoredMetadata("clips"):
            return False
        names = prim.GetAuthoredPropertyNames()
        if "purpose" in names or "visibility" in names or "orientation" in names or "holeIndices" in names:
            return False
        purpose, vis, varies, _ = parent
        if path in self.exclude or is_generated(prim) or purpose in HIDDEN_PURPOSES or not _visible_anywhere(vis):
            return True  # pruned, as `_filter` prunes it
        attrs = _mesh_attributes(prim, names)
        if self._mesh_varies(path, attrs):
            return False
        if not varies and "xformOpOrder" in names:
            varies = self.own_ops_vary(prim, names, self.may_be_sampled(path))
        self.placing_once = True
        data = self._static_mesh(attrs)
        if data is not None:
            mesh = self._emit_mesh(path, self.display_color(prim), False, data, None)
            items.append((mesh, self.placed_transform(prim, path, None, varies, names), vis, path))
        return True

    def capture_mark(self, items):
        """Where a chunk's capture stands (`items`: its placements): what
        `capture_rollback` goes back to. Meshes only (a shape would have
        moved the batch into the records)."""
        batch = self.batch
        return (len(items), self.mesh_count, dict(self.stats), batch["bytes"],
                {name: len(v) for name, v in batch.items() if isinstance(v, list)})

    def capture_rollback(self, items, mark):
        """Takes back what was captured since `capture_mark`."""
        n_items, self.mesh_count, stats, batch_bytes, lengths = mark
        del items[n_items:]
        self.stats.clear()
        self.stats.update(stats)
        self.batch["bytes"] = batch_bytes
        for name, n in lengths.items():
            del self.batch[name][n:]

    def read_alone(self):
        """Raises ReadAlone while a chunk is captured: called by the readers
        of gprims read on more than one frame (an FX cache, animated points
        or curves), which stream their frames and so cannot be held whole
        in a chunk."""
        if self.capture is not None:
            raise ReadAlone()

    def replay(self, captured, units):
        """Sends what `read_units` captured of `units` as if it were read
        here: each mesh and shape takes the next id, and its placements
        that id; a unit it left (ReadAlone) is read here, in its place."""
        ids = []  # the id of each captured mesh and shape, in order
        for record in captured.records:
            if isinstance(record, int):
                unit = units.unit(record)
                self.read_unit(unit, self.placed, units.below_of(unit.prim))
            elif isinstance(record, tuple):
                # ("alone", path, below): a unit a worker of a read in parts
                # left, in a block this process composes now (PartReader).
                _, unit_path, below = record
                self.load_for(unit_path)
                self.read_unit(self.unit_at(unit_path), self.placed, below)
                self.stats["parts_units_left"] = self.stats.get("parts_units_left", 0) + 1
            elif "paths" in record:
                first = self.add_batch(record)
                ids.extend(range(first, first + len(record["paths"])))
            else:
                ids.append(self._emit_shape(record))
        self.placed.append(captured.placements.with_ids(np.asarray(ids, dtype=np.int64)))
        # Sent with their placements: a reader then has every placement of
        # the meshes it holds, and may detect them and let them go.
        if self.batch["bytes"] > MESH_BATCH_BYTES:
            self.flush_batch()
        for k, n in captured.stats.items():
            self.stats[k] = self.stats.get(k, 0) + n

    def prototype_items(self, proto):
        key = str(proto.GetPath())
        if key not in self.prototypes:
            self.prototypes[key] = self.collect(proto, True)
            self.stats["prototypes"] += 1
        return self.prototypes[key]

    def instancer_items(self, pi_prim, rel_root, vis, label, varies):
        pi = UsdGeom.PointInstancer(pi_prim)
        targets = pi.GetPrototypesRel().GetForwardedTargets()
        protos = []
        for t in targets:
            p = self.stage.GetPrimAtPath(t)
            if not p:
                raise BridgeError("geometry", f"{pi_prim.GetPath()}: prototype {t} does not exist")
            protos.append(self.collect(p, True))
        varies = any(a.ValueMightBeTimeVarying() for a in (
            pi.GetProtoIndicesAttr(), pi.GetPositionsAttr(), pi.GetOrientationsAttr(), pi.GetScalesAttr(),
            pi.GetInvisibleIdsAttr(), pi.GetOrientationsfAttr() if hasattr(pi, "GetOrientationsfAttr") else pi.GetOrientationsAttr()))
        frames = range(len(self.times)) if varies else [0]
        # The first frame's (protoIndices, transforms, mask); when the
        # instances move, every frame's transforms and masks by instance,
        # written as each frame is read (an instance's Tracks are views of
        # them): [instances, frames, 4, 4] and [instances, frames].
        first = moving = shown = None
        for i in frames:
            t = Usd.TimeCode(self.times[i])
            xf = pi.ComputeInstanceTransformsAtTime(t, t, UsdGeom.PointInstancer.IncludeProtoXform,
                                                    UsdGeom.PointInstancer.IgnoreMask)
            idx = pi.GetProtoIndicesAttr().Get(t)
            idx = np.asarray(idx if idx is not None else [], dtype=np.int64)
            mats = np.asarray(xf, dtype=np.float64).reshape(-1, 4, 4) if xf is not None and len(xf) else np.zeros((0, 4, 4))
            if len(mats) != len(idx):
                raise BridgeError("geometry", f"{pi_prim.GetPath()}: protoIndices has {len(idx)} entries but the instance transforms {len(mats)} (positions must match)")
            if len(idx) and (idx.min() < 0 or idx.max() >= len(protos)):
                raise BridgeError("geometry", f"{pi_prim.GetPath()}: protoIndices refers to prototype {int(idx.max() if idx.max() >= len(protos) else idx.min())} but there are {len(protos)}")
            mask = pi.ComputeMaskAtTime(t)
            mask = np.ones(len(idx), bool) if mask is None or len(mask) == 0 else np.asarray(mask, bool)
            if first is None:
                first = (idx, mats, mask)
                if varies:
                    moving = np.empty((len(idx), len(frames), 4, 4))
                    shown = np.empty((len(idx), len(frames)), dtype=bool)
            elif len(idx) != len(first[0]):
                raise BridgeError("geometry", f"{pi_prim.GetPath()}: the number of instances changes over the frame range (not supported)")
            elif not np.array_equal(idx, first[0]):
                raise BridgeError("geometry", f"{pi_prim.GetPath()}: protoIndices change over the frame range (not supported)")
            if varies:
                moving[:, i], shown[:, i] = mats, mask
        idx0 = first[0]
        pi_xf = self.transform(pi_prim, rel_root, varies)
        items = []
        for j in range(len(idx0)):
            if varies:
                inst = Track(frames=moving[j])
                inst_vis = Track(frames=shown[j])
            else:
                inst = Track(first[1][j])
                inst_vis = Track(bool(first[2][j]))
            v = both(inst_vis, vis)
            if not _visible_anywhere(v):
                continue
            placed = composed_with(compose(inst, pi_xf))
            for mesh, rel, pv, _sub in protos[idx0[j]]:
                items.append((mesh, placed(rel), both(pv, v), f"{label}[{j}]"))
        return items

    # -- geometry

    def add_gprim(self, prim, root, path, names, is_mesh):
        """The meshes a gprim draws, as [(mesh id, transform Track or None
        for the prim's own, frames Track or None for every frame)]; `root`
        is the prototype's root prim (None on the stage), `names` the
        names of its properties that may hold opinions (`opinion_names`),
        `is_mesh` whether it is a Mesh.

        A skinned prim (UsdSkel) is drawn in its skeleton's space: its
        deformed points, or its own geometry moved by its rigid skinning
        transform, then the Skeleton prim's transform (to the world, or to
        the root of the point instancer's prototype it is in). A prim of an
        instance's prototype is never skinned (UsdSkel binds nothing
        there; each instance that holds a SkelRoot is expanded instead)."""
        self.placing_once = root is None
        if self.skel_roots and (root is None or self.on_stage(root)) and self.skinning.is_skinned(prim):
            deformed = self.skinning.deform(prim)
            if deformed is not None:
                skel_to_root = self.transform(self.skinning.skeleton_prim(prim), root)
                kind, value = deformed
                self.stats["skinned"] = self.stats.get("skinned", 0) + 1
                if kind == "rigid":
                    rigid = Track(value) if value.ndim == 2 else Track(frames=value)
                    return ((m, compose(rigid, skel_to_root), f) for m, _, f in self.add_geometry(prim, path, None, names, is_mesh))
                return ((m, skel_to_root, f) for m, _, f in self.add_geometry(prim, path, value, names, is_mesh))
        return self.add_geometry(prim, path, None, names, is_mesh)

    def add_geometry(self, prim, path, points, names, is_mesh):
        """`points` replaces the prim's own points (skinned: one [n,3] array
        or a `skinning.SkinnedFrames`)."""
        if is_mesh:
            return self.add_mesh(prim, path, points, names)
        if isinstance(points, skinning.SkinnedFrames):
            points = list(points)  # curves and points are re-meshed per frame anyway
        if drawn.draws_as_triangles(prim):
            return self.add_drawn(prim, path, points)
        return self.add_shape(prim, path)

    def _per_frame(self, attrs, points):
        """The frame indices to read a gprim on: all of them when any of
        `attrs` or the given points vary, else the first only."""
        if points is not None and (isinstance(points, list) or points.ndim == 3):
            return list(range(len(self.times)))
        if _any_varies([a for a in attrs if a]):  # some may not exist (drawn.varying_attributes)
            return list(range(len(self.times)))
        return [0]

    @staticmethod
    def _points_at(points, i):
        if points is None:
            return None
        if isinstance(points, list) or points.ndim == 3:
            return points[i]
        return points

    def add_mesh(self, prim, path, points, names):
        # Only the attributes in `names` (authored) are read; the others are
        # the schema's fallbacks: no points or topology (nothing drawn), no
        # holes, right-handed.
        attrs = _mesh_attributes(prim, names)
        left_handed = "orientation" in names and prim.GetAttribute("orientation").Get() == UsdGeom.Tokens.leftHanded
        color = self.display_color(prim)
        if points is None and not self._mesh_varies(path, attrs):
            # Static (most meshes): each attribute read once, straight into
            # the batch (the layers of the general case below cost a fifth
            # of a plain mesh's read).
            data = self._static_mesh(attrs)
            return [] if data is None else [(self._emit_mesh(path, color, left_handed, data, None), None, None)]

        def topology(i):
            t = self.time_codes[i]
            counts = attrs[1].Get(t) if attrs[1] else None
            indices = attrs[2].Get(t) if attrs[2] else None
            if counts is None or indices is None or len(counts) == 0:
                return None
            holes = attrs[3].Get(t) if attrs[3] else None
            return (np.asarray(counts, dtype=np.int32), np.asarray(indices, dtype=np.int32),
                    NO_HOLES if holes is None else np.asarray(holes, dtype=np.int32))

        def frame(pts, topo):
            if pts is None or topo is None or len(pts) == 0:
                return None
            return (np.asarray(pts, dtype=np.float32).reshape(-1, 3),) + topo
        if isinstance(points, skinning.SkinnedFrames):
            if points.shape is not None and not _any_varies(attrs[1:]):
                # Skinned points over a fixed topology: the topology is read
                # once and the points streamed frame by frame.
                topo = topology(0)
                if topo is None:
                    return []
                return self.emit_streamed(path, color, left_handed, topo, points)
            skinned = iter(points)
            return self.emit_frames(path, color, left_handed,
                                    (frame(next(skinned), topology(i)) for i in range(len(self.times))))
        frames = self._per_frame(attrs, points)
        if len(frames) > 1:
            self.read_alone()
        # The first frame's points, read once: they also say whether the
        # mesh is big enough for the workers.
        first = attrs[0].Get(self.time_codes[frames[0]]) if points is None and attrs[0] else None

        def read(k):
            i = frames[k]
            if points is not None:
                return frame(points, topology(i))
            return frame(first if k == 0 else attrs[0].Get(self.time_codes[i]) if attrs[0] else None, topology(i))
        if len(frames) > 1 and len(first or []) >= PARALLEL_MIN_POINTS:
            # A big mesh read on every frame (an FX cache): pxr decodes each
            # frame on one core, so forked workers read frames too.
            return self.emit_frames(path, color, left_handed, workers.in_order(read, len(frames), borrowed=True))
        return self.emit_frames(path, color, left_handed, (read(k) for k in range(len(frames))))

    def may_be_sampled(self, path):
        """Whether time samples may animate an attribute of the prim at
        `path`: unless `samples_known` holds an answer that leaves it out
        (the reader of a chunk's unit leaves it None for a prim under value
        clips)."""
        known = self.samples_known
        return known is None or path in known

    def _mesh_varies(self, path, attrs):
        """Whether a mesh's `attrs` (`_mesh_attributes`) may vary. Arrays: no
        spline animates them, so where no time sample may (`may_be_sampled`),
        they do not."""
        return self.may_be_sampled(path) and _any_varies(attrs)

    def _static_mesh(self, attrs):
        """A static mesh's (points, counts, indices, holes) arrays from its
        `attrs` (as `_mesh_varies`), read on the first frame; None when it
        draws nothing (no points or topology)."""
        pts, counts, indices, holes = attrs
        if pts is None or counts is None or indices is None:
            return None
        t = self.time_codes[0]
        pts, counts, indices = pts.Get(t), counts.Get(t), indices.Get(t)
        if pts is None or counts is None or indices is None or len(counts) == 0 or len(pts) == 0:
            return None
        holes = None if holes is None else holes.Get(t)
        return (np.asarray(pts, dtype=np.float32).reshape(-1, 3), np.asarray(counts, dtype=np.int32),
                np.asarray(indices, dtype=np.int32), NO_HOLES if holes is None else np.asarray(holes, dtype=np.int32))

    def add_drawn(self, prim, path, points=None):
        """Curves, points and NURBS, as the closed triangle meshes of
        `drawn` (tubes, spheres, control hulls)."""
        def read(i):
            t = Usd.TimeCode(self.times[i])
            got = drawn.triangles(prim, t, self._points_at(points, i))
            if got is None:
                return None
            pts, tris = got
            return (pts, np.full(len(tris), 3, dtype=np.int32), tris.reshape(-1).astype(np.int32), np.zeros(0, np.int32))
        frames = self._per_frame(drawn.varying_attributes(prim), points)
        if len(frames) > 1:
            self.read_alone()
        self.stats["drawn"] = self.stats.get("drawn", 0) + 1
        return self.emit_frames(path, self.display_color(prim), False, (read(i) for i in frames))

    def emit_streamed(self, path, color, left_handed, topo, frames):
        """A mesh of fixed topology and point count whose points are
        skinned frame by frame (a `skinning.SkinnedFrames`): static when no
        frame differs from the first, else sent as one mesh whose per-frame
        points follow in `mesh_points` messages, block by block as they are
        skinned (in parallel, `SkinnedFrames.blocks`), so neither side ever
        holds more than a few blocks beyond the frames.

        A generator: it yields the mesh before its frames are sent, so its
        caller places it first, and the placement travels with the mesh's
        batch (`flush_batch`), ahead of the frames: the tool detects each
        block of frames as it arrives and keeps none of them."""
        first = frames.frame(0)
        if len(first) == 0:
            return
        first = first.copy()
        same, moved = 1, None
        while same < len(frames):
            p = frames.frame(same)
            if not (p.shape == first.shape and np.array_equal(p, first)):
                moved = p
                break
            same += 1
        if moved is None:
            yield (self._emit_mesh(path, color, left_handed, (first,) + topo, None), None, None)
            return
        if moved.shape != first.shape:
            raise BridgeError("geometry", f"{path}: the skinned point count changes over the frame range")
        mid = self._emit_mesh(path, color, left_handed, (first,) + topo, STREAMED)
        yield (mid, None, None)
        self.flush_batch()
        chunk = MeshPointsChunks(self.out, mid, first.shape[0])
        for _ in range(same):
            chunk.add(first)
        chunk.add(moved)
        for block in frames.blocks(same + 1, len(chunk.block)):
            chunk.send(block)
        chunk.close()

    def emit_frames(self, path, color, left_handed, frames):
        """Sends the meshes of a gprim read on one frame (static) or on every
        frame: `frames` yields, in frame order, (points, counts, indices,
        holes) or None when it draws nothing then. Constant topology is one
        mesh (its points per frame only if they move); a topology or point
        count that changes gives one static mesh per run of identical
        frames, drawn on those frames only. Frames are consumed one at a
        time: once the topology has changed, only the previous frame is
        kept (an FX cache is never held whole).

        `frames` may be borrowed (`workers.in_order(..., borrowed=True)`):
        a frame computed by a worker is a read-only view of its shared
        slot, valid while the next frame is read (the slot is reused two
        of that worker's frames later). So a frame kept longer is copied
        (`_owned`): in `held` here, in a pending batch by `_emit_mesh`; the
        previous frame, compared with the current one, is not."""
        def same_topology(f):
            return f is not None and f[0].shape == first[0].shape and all(np.array_equal(a, b) for a, b in zip(f[1:], first[1:]))
        frames = iter(frames)
        first = _owned(next(frames))
        held = [first]  # frames with the first frame's topology, in order
        if first is None:
            changed = next(frames, _END)
            if changed is _END:
                return
        else:
            changed = None
            for f in frames:
                if not same_topology(f):
                    changed = f
                    break
                held.append(_owned(f))
        if changed is None:
            if len(held) == 1 or all(np.array_equal(f[0], first[0]) for f in held[1:]):
                yield (self._emit_mesh(path, color, left_handed, first, None), None, None)
            else:
                yield (self._emit_mesh(path, color, left_handed, first, np.stack([f[0] for f in held])), None, None)
            return
        # The topology changes: one static mesh per run of identical frames,
        # each handed on as soon as its run ends (its placement is then
        # complete and can be sent before the next frames are read).
        self.stats["topology_changes"] = self.stats.get("topology_changes", 0) + 1
        n = len(self.times)
        run, prev = None, None

        def later():
            yield from enumerate(held)
            if changed is not _END:
                yield len(held), changed
                yield from enumerate(frames, len(held) + 1)
        for i, f in later():
            if f is not None and run is not None and f[0].shape == prev[0].shape \
                    and all(np.array_equal(a, b) for a, b in zip(f, prev)):
                run[i] = True
                continue
            if run is not None:
                yield (mid, None, Track(frames=run))
            run, prev = None, None
            if f is None:
                continue
            run = np.zeros(n, dtype=bool)
            run[i] = True
            prev = f
            mid = self._emit_mesh(path, color, left_handed, f, None)
        if run is not None:
            yield (mid, None, Track(frames=run))

    def _emit_mesh(self, path, color, left_handed, data, animated):
        """Adds one mesh to the pending batch and returns its id. `animated`
        is its [F,n,3] points, STREAMED when `mesh_points` chunks follow the
        batch, or None (static)."""
        # Mesh ids are the order of arrival: shapes read before this mesh
        # must be sent before it (a shape flushes pending meshes likewise).
        pts, counts, indices, holes = data
        if len(counts) >= TRIANGLES_WITHOUT_COUNTS_MIN_FACES and len(indices) == 3 * len(counts) and len(holes) == 0 \
                and counts.min() >= 3:
            # Counts of at least 3 adding up to 3 per face are all 3.
            counts = NO_COUNTS
            data = (pts, counts, indices, holes)
        size = pts.nbytes + 4 * (len(counts) + len(indices))
        # A big mesh (a frame of an FX cache) travels in a batch of its own:
        # its arrays are sent as they are, not copied into a joined one.
        # (While a chunk is captured, its meshes stay in its batch.)
        capturing = self.capture is not None
        big = not capturing and size >= BATCH_BYTES // 8
        if not capturing and (self.shapes or (big and self.batch["paths"])):
            self.flush_batch()
        if not big and not capturing:
            # It waits in the batch: a frame lent by a worker's slot
            # (`workers.in_order(..., borrowed=True)`) would not last. (A
            # chunk's meshes are read on one frame, never lent.)
            pts, counts, indices, holes = _owned(data)
        b = self.batch
        b["paths"].append(path)
        b["colors"].append(color)
        b["left_handed"].append(left_handed)
        b["placed_once"].append(self.placing_once)
        # MESH_BLOCK_FIELDS, spelled out (once per mesh of a set).
        b["points"].append(pts)
        b["n_points"].append(len(pts))
        b["counts"].append(counts)
        b["n_counts"].append(len(counts))
        b["indices"].append(indices)
        b["n_indices"].append(len(indices))
        b["holes"].append(holes)
        b["n_holes"].append(len(holes))
        b["bytes"] += size
        if animated is STREAMED:
            assert not capturing, "a streamed mesh is read by the bridge itself"
            b["streamed"].append(len(b["paths"]) - 1)
        elif animated is not None:
            b["animated"].append((len(b["paths"]) - 1, animated))
            b["bytes"] += animated.nbytes
        self.stats["meshes"] = self.stats.get("meshes", 0) + 1
        mid = self.mesh_count
        self.mesh_count += 1
        if (big or b["bytes"] > MESH_BATCH_BYTES) and not capturing:
            self.flush_batch()
        return mid

    SHAPE_ATTRIBUTES = ("size", "radius", "radiusTop", "radiusBottom", "height", "width", "length", "axis")

    def add_shape(self, prim, path):
        """An implicit shape; animated parameters give one shape per distinct
        set of parameters, drawn on the frames that have it."""
        attrs = [prim.GetAttribute(n) for n in self.SHAPE_ATTRIBUTES]
        frames = self._per_frame(attrs, None)
        params = [self.shape_params(prim, Usd.TimeCode(self.times[i])) for i in frames]
        if params[0] is None:
            return []  # volumes and other gprims that are not surfaces
        color = self.display_color(prim)
        groups = {}
        for i, p in enumerate(params):
            groups.setdefault(tuple(sorted(p.items())), []).append(i)
        out = []
        for key, on in groups.items():
            shape = dict(key)
            shape["path"] = path
            shape["display_color"] = color
            mid = self._emit_shape(shape)
            if len(groups) == 1:
                out.append((mid, None, None))
            else:
                mask = np.zeros(len(self.times), dtype=bool)
                mask[on] = True
                out.append((mid, None, Track(frames=mask)))
        return out

    def _emit_shape(self, shape):
        """Adds one shape after the pending meshes and returns its id."""
        if self.capture is not None:
            self.capture.take_batch(self)
            self.capture.records.append(shape)
        else:
            self.flush_batch()
            self.shapes.append(shape)
            self.stats["shapes"] += 1  # a captured one is counted when replayed
        self.mesh_count += 1
        return self.mesh_count - 1

    def shape_params(self, prim, t):
        def get(name):
            a = prim.GetAttribute(name)
            v = a.Get(t) if a else None
            return float(v) if v is not None else None

        def axis():
            a = prim.GetAttribute("axis")
            return str(a.Get(t)) if a and a.Get(t) else "Z"
        tn = prim.GetTypeName()
        if prim.IsA(UsdGeom.Cube):
            return {"type": "Cube", "size": get("size")}
        if prim.IsA(UsdGeom.Sphere):
            return {"type": "Sphere", "radius": get("radius")}
        if prim.IsA(UsdGeom.Cone):
            return {"type": "Cone", "radius": get("radius"), "height": get("height"), "axis": axis()}
        if tn in ("Cylinder_1", "Capsule_1"):
            kind = "Cylinder" if tn == "Cylinder_1" else "Capsule"
            return {"type": kind, "radius_bottom": get("radiusBottom"), "radius_top": get("radiusTop"),
                    "height": get("height"), "axis": axis()}
        if prim.IsA(UsdGeom.Cylinder) or prim.IsA(UsdGeom.Capsule):
            r = get("radius")
            return {"type": "Cylinder" if prim.IsA(UsdGeom.Cylinder) else "Capsule",
                    "radius_bottom": r, "radius_top": r, "height": get("height"), "axis": axis()}
        if tn == "Plane":
            return {"type": "Plane", "width": get("width"), "length": get("length"), "axis": axis()}
        return None

    def _new_batch(self):
        """The pending meshes: per mesh, its path, colour, handedness, whether
        it is placed once and its arrays' lengths (`n_points`, ...); its
        arrays in blocks (`points`, ...: one per mesh, or one per chunk a
        worker read, `Captured.take_batch`), joined when sent."""
        self.batch = {"paths": [], "left_handed": [], "placed_once": [], "animated": [], "streamed": [],
                      "colors": [], "bytes": 0}
        for name, length in MESH_BLOCK_FIELDS:
            self.batch[name], self.batch[length] = [], []

    def add_batch(self, batch):
        """Appends a captured chunk's meshes (`Captured.take_batch`) to the
        pending ones, as `_emit_mesh` would one by one; returns the first id.
        The caller sends the batch when it is full (`replay`, once the
        chunk's placements are in)."""
        if self.shapes:
            self.flush_batch()
        b = self.batch
        offset = len(b["paths"])
        for name in ("paths", "left_handed", "placed_once", "colors") + tuple(length for _, length in MESH_BLOCK_FIELDS):
            b[name].extend(batch[name])
        for name in MESH_BLOCKS:
            b[name].append(batch[name])
        b["animated"].extend((offset + i, a) for i, a in batch["animated"])
        b["bytes"] += batch["bytes"]
        first = self.mesh_count
        self.mesh_count += len(batch["paths"])
        return first

    def flush_batch(self):
        """Sends pending meshes (and shapes), keeping mesh ids in order."""
        b = self.batch
        if b["paths"]:
            w = protocol.Writer()
            header = {
                "type": "meshes",
                "paths": b["paths"],
                "left_handed": b["left_handed"],
                "point_counts": w.blob(b["n_points"], "u32"),
                "points": w.blob(_joined(b["points"]), "f32"),
                "face_counts_len": w.blob(b["n_counts"], "u32"),
                "face_counts": w.blob(_joined(b["counts"]), "i32"),
                "indices_len": w.blob(b["n_indices"], "u32"),
                "indices": w.blob(_joined(b["indices"]), "i32"),
                "holes_len": w.blob(b["n_holes"], "u32"),
                "holes": w.blob(_joined(b["holes"]), "i32"),
                "animated": [{"mesh": i, "points": w.blob(a, "f32")} for i, a in b["animated"]],
                "streamed": b["streamed"],
                "placed_once": b["placed_once"],
                "display_colors": w.blob(np.asarray(b["colors"], dtype=np.float32).reshape(-1, 3), "f32"),
            }
            w.send(self.out, header)
            self._new_batch()
        if self.shapes:
            protocol.send(self.out, {"type": "shapes", "shapes": self.shapes})
            self.shapes = []
        # The stage's placements found so far follow the meshes they draw,
        # so the tool can finish with a mesh drawn once as soon as it has it.
        if self.placed:
            self.placed_sent += self.send_placements(self.placed)
            del self.placed[:]  # the same list collect appends to

    def send_placements(self, items):
        """Sends placements: (mesh id, transform Track, visibility Track,
        label) items and `Placements` blocks, in order, as one message;
        returns how many."""
        blocks, loose = [], []
        for item in items:
            if isinstance(item, Placements):
                if loose:
                    blocks.append(Placements.of(loose))
                    loose = []
                blocks.append(item)
            else:
                loose.append(item)
        if loose or not blocks:
            blocks.append(Placements.of(loose))
        p = Placements.joined(blocks)
        w = protocol.Writer()
        w.send(self.out, {"type": "placements", "labels": p.labels, "mesh": w.blob(p.mesh, "u32"),
                          "static_to_world": w.blob(p.static, "f64"),
                          "animated": [{"placement": j, "to_world": w.blob(a, "f64")} for j, a in p.animated],
                          "visibility": [{"placement": j, "visible": w.blob(v.astype(np.uint8), "u8")}
                                         for j, v in p.visibility]})
        self.stats["placements"] += len(p.labels)
        return len(p.labels)

    def run(self, jobs=None):
        """Reads the stage (its `plan_stage` jobs, when planned already) and
        sends the last batches."""
        self.read_stage(jobs)
        self.flush_batch()
        if not self.placed_sent:
            self.send_placements([])


# ---------------------------------------------------------------- review


GREY = [0.6, 0.6, 0.6]


def display_color(prim):
    """The colour a simple review render gives a gprim: its displayColor
    primvar (inherited too; the mean when it is not constant), else the
    diffuseColor of its bound UsdPreviewSurface, else grey."""
    from pxr import UsdShade
    try:
        pv = UsdGeom.PrimvarsAPI(prim).FindPrimvarWithInheritance("displayColor")
        if pv and pv.HasAuthoredValue():
            v = pv.Get(Usd.TimeCode.EarliestTime())
            if v is not None and len(v):
                a = np.asarray(v, dtype=np.float64).reshape(-1, 3)
                if np.all(np.isfinite(a)):
                    return [float(x) for x in np.clip(a.mean(axis=0), 0.0, 1.0)]
        material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
        if material:
            source = material.ComputeSurfaceSource()
            shader = source[0] if source else None
            if shader:
                inp = shader.GetInput("diffuseColor")
                if inp:
                    v = inp.Get()
                    if v is None and shader.GetIdAttr().Get() == "UsdPreviewSurface" and not inp.HasConnectedSource():
                        v = (0.18, 0.18, 0.18)  # the schema's fallback
                    if v is not None and len(v) == 3 and all(np.isfinite(list(v))):
                        return [float(min(max(x, 0.0), 1.0)) for x in v]
    except Tf.ErrorException:
        pass
    return list(GREY)


def compose_with_layers(base, path, layers):
    """The shot with extra layers over it (strongest first), through an
    anonymous root layer that carries the shot's own stage metadata."""
    for l in layers:
        if not os.path.isfile(l):
            raise BridgeError("stage", f"{l}: no such layer file")
    shot = base.GetRootLayer()
    root = Sdf.Layer.CreateAnonymous("review.usda")
    root.subLayerPaths = [os.path.abspath(l) for l in layers] + [shot.realPath or os.path.abspath(path)]
    for key in ("upAxis", "metersPerUnit"):
        if shot.pseudoRoot.HasInfo(key):
            root.pseudoRoot.SetInfo(key, shot.pseudoRoot.GetInfo(key))
    if shot.HasStartTimeCode():
        root.startTimeCode = shot.startTimeCode
    if shot.HasEndTimeCode():
        root.endTimeCode = shot.endTimeCode
    if shot.HasTimeCodesPerSecond():
        root.timeCodesPerSecond = shot.timeCodesPerSecond
    if shot.HasFramesPerSecond():
        root.framesPerSecond = shot.framesPerSecond
    try:
        stage = composition.open_with_options(root)
    except Tf.ErrorException as e:
        raise BridgeError("stage", f"{layers[0]}: cannot be composed over {path} ({_first_line(e)})")
    _check_composition(stage, f"{path} with {', '.join(layers)}")
    return stage


def render_settings(out, request):
    """The stage's render resolution: the RenderSettings prim named by the
    stage's renderSettingsPrimPath, else the first one found."""
    from pxr import UsdRender
    path = request["stage"]
    stage = open_stage(path)
    settings = UsdRender.Settings.GetStageRenderSettings(stage)
    if not settings:
        for prim in stage.Traverse():
            if prim.IsA(UsdRender.Settings):
                settings = UsdRender.Settings(prim)
                break
    msg = {"type": "render_settings", "path": None, "resolution": None, "pixel_aspect_ratio": 1.0}
    if settings:
        res = settings.GetResolutionAttr().Get()
        par = settings.GetPixelAspectRatioAttr().Get()
        msg["path"] = str(settings.GetPrim().GetPath())
        if res is not None:
            w, h = int(res[0]), int(res[1])
            if w <= 0 or h <= 0:
                raise BridgeError("stage", f"{settings.GetPrim().GetPath()}: resolution ({w}, {h}) must be positive")
            msg["resolution"] = [w, h]
        if par is not None and np.isfinite(par) and par > 0:
            msg["pixel_aspect_ratio"] = float(par)
    protocol.send(out, msg)
    protocol.send(out, {"type": "done"})


# The last stage read and its reader, kept until the next read_scene (or
# the bridge's exit, which skips tearing them down): freeing a stage of
# 25,000 meshes takes about 0.05 s, which the tool would wait for before
# its next request (writing the layer).
_LAST_READ = []


def _gprims(jobs):
    """What `read_stage`'s "expect" counts of `jobs`: each chunk's units and
    each job of its own."""
    return sum(len(j) if isinstance(j, Chunk) else 1 for j in jobs)


class PartReader:
    """A worker's share of a read in parts (parts.py), as the items of a
    `workers.InSequence`: the worker's blocks in turn, each composed alone
    beside the prims outside the set (`parts.Layout.show`), planned and
    read, one item per chunk (`{"block": k, "captured": Captured}`) and one
    when the block is done (`{"block": k, "end": True, "handback", "rig",
    "composition", "used_layers"}`); after its last block, `{"end_of_share":
    True}` for every item asked. A chunk at a time, so that what travels
    and what the bridge copies out is a chunk's, not a block's.

    The worker is forked by the bridge's zygote, so it has none of the
    bridge's stage: this object is pickled to it, and its first item opens
    the stage at `path` as the bridge did (the session's search paths,
    `asset_paths`; no payload loaded, or masked to the prims outside the
    set, widened).

    A worker reads what a chunk captures only. A block with a job of its
    own (an instance, a point instancer, a SkelRoot, a gprim under one) is
    handed back, before any of its chunks: the bridge composes and reads
    it itself. A unit a chunk leaves (`ReadAlone`) goes back as a record of
    its path, read by the bridge where the chunk is replayed. Without a
    camera given, what the block's walk finds of a stereo camera goes back
    too (`rig`, with the block handed back): the bridge then settles the
    rig as the whole stage's search would."""

    # How many items a worker may be asked for: its items end with
    # `end_of_share`, which the bridge stops at.
    ITEMS = 1 << 62
    # Items a worker computes ahead of the bridge: more than a block's
    # chunks (bench h's blocks of 78 placements are 4), so that it reads
    # its next block while the bridge reads its own.
    SLOTS = 16

    def __init__(self, path, layout, who, times, colors, search):
        self.path, self.layout, self.who, self.times = path, layout, who, times
        self.colors, self.search = colors, search
        self.asset_paths = list(composition.OPTIONS.asset_paths)
        self.blocks = layout.blocks_of(who)
        self.items = None

    def __getstate__(self):
        # What crosses to the worker: the description of its share, not
        # what it computes from it.
        state = dict(self.__dict__)
        state["items"] = None
        return state

    def __call__(self, _):
        if self.items is None:
            self.items = self._items()
        return next(self.items, {"end_of_share": True})

    def _items(self):
        composition.configure(self.asset_paths, [], False)
        layout = self.layout
        if layout.mask is not None:
            stage = open_stage(self.path, Usd.Stage.LoadAll, layout.mask)
        else:
            stage = open_stage(self.path, Usd.Stage.LoadNone)
        # Nothing of the rig lies in a worker's blocks (read_in_parts).
        reader = SceneReader(stage, self.times, None, [])
        reader.colors = self.colors
        for k in self.blocks:
            # The materials its review colours look up.
            layout.show(stage, k, self.colors)
            reader.forget_transforms()
            search = RigSearch() if self.search else None
            jobs = reader.plan_roots(layout.blocks[k], search)
            end = {"block": k, "end": True, "rig": search.paths() if search is not None else [], "handback": False}
            if end["rig"] or any(not isinstance(j, Chunk) for j in jobs):
                end["handback"] = True
                jobs = []
            for chunk in jobs:
                captured = reader.read_units(chunk)
                for n, record in enumerate(captured.records):
                    if isinstance(record, int):
                        unit = chunk.unit(record)
                        captured.records[n] = ("alone", unit.path, chunk.below_of(unit.prim))
                yield {"block": k, "captured": captured}
            end.update(composition=composition.sort_errors(stage), used_layers=used_layers(stage))
            yield end


class NotCut(Exception):
    """`read_in_parts` cannot settle the rig on the prims outside the set
    (no stereo camera there, or several): the stage is read whole."""


def _job_path(job):
    """The path of a plan's job: its prim's, or its chunk's first unit's."""
    return job.runs[0][0].GetPath() if isinstance(job, Chunk) else job[0].GetPath()


def read_in_parts(out, stage, layout, path, times, camera, colors, info, w):
    """`read_scene`'s read of a stage cut by `layout` (parts.py; `stage`
    opened with no payload loaded, or masked to the prims outside the set).

    The prims outside the set are planned once; the rig is the camera
    given, or the one stereo camera found among them (else `NotCut`,
    before anything is sent). The zygote forks the workers
    (`PartReader`); each block is then composed alone by the process whose
    it is, beside the prims outside the set, read, and let go of
    (`parts.Layout.show`), so that no process holds more than a block of
    the set at a time. The bridge sends `info`, the rig and an estimate of
    the gprims (its first block's, per root, for every root), then every
    job in the walk's order: the prims outside the set, its own blocks,
    and each worker's block replayed as it comes (or read here, when the
    worker hands it back). Meshes, ids and placements are those one
    process reading the whole stage sends. The composition errors and
    used layers of all the blocks come last, merged (`composition`
    message). The reader, once done."""
    layout.widen(stage)
    # The workers start now, while the bridge plans what lies outside the
    # set and reads the rig: their blocks hold none of the rig's prims
    # (the camera given lies outside the set, or the one found there).
    sequences = []
    try:
        for who in range(1, layout.processes):
            part = PartReader(path, layout, who, times, colors, camera is None)
            sequences.append(workers.InSequence(part, PartReader.ITEMS, PartReader.SLOTS))
        return _read_in_parts(out, stage, layout, path, times, camera, colors, info, w, sequences)
    finally:
        for s in sequences:
            s.close()


def _read_in_parts(out, stage, layout, path, times, camera, colors, info, w, sequences):
    """`read_in_parts` once its workers are started (`sequences`)."""
    reader = SceneReader(stage, times, out, [])
    reader.colors = colors
    search = RigSearch() if camera is None else None
    skeleton = reader.plan_stage(search)
    if camera is not None:
        rig, rig_prims = read_rig(w, stage, path, camera, times)
    else:
        try:
            found = search.result(path)
        except BridgeError:
            raise NotCut() from None
        rig, rig_prims = rig_message(w, found, times)
    reader.exclude = set(rig_prims)
    skeleton = [job for block, job in reader.by_block(reader.without(skeleton, rig_prims), layout) if block is None]
    errors, layers = [composition.sort_errors(stage)], used_layers(stage)

    settled = []

    def settle_rig(found_in_block):
        # A stereo camera inside the set: the whole stage's search says
        # what the read is (several cameras, most often: an error). Asked
        # once: it searched every block.
        if found_in_block and camera is None and not settled:
            find_rig(open_stage(path), path, None)
            settled.append(True)

    def plan_block(k):
        # A block's plan walks its roots only, so the mask need not be
        # widened for it; a job of its own (a point instancer's
        # prototypes, a skeleton elsewhere) may need what its prims
        # target, and review colours the materials: widened then.
        layout.show(stage, k, colors)
        reader.forget_transforms()
        block_search = RigSearch() if camera is None else None
        jobs = reader.without(reader.plan_roots(layout.blocks[k], block_search), rig_prims)
        settle_rig(block_search.paths() if block_search is not None else [])
        if not colors and any(not isinstance(job, Chunk) for job in jobs):
            layout.widen_shown(stage)
        return jobs

    def read_block(k, jobs=None):
        if jobs is None:
            jobs = plan_block(k)
        errors.append(composition.sort_errors(stage))
        layers.extend(used_layers(stage))
        run_jobs(jobs)

    def run_jobs(jobs):
        for job in jobs:
            if isinstance(job, Chunk):
                reader.replay(reader.read_units(job), job)
            else:
                prim, job_path, kind, state, names = job
                reader.visit(prim, job_path, kind, state, names, None, job_path, reader.placed)

    def load_for(prim_path):
        # A unit a worker's chunk left: its block composed here.
        block = layout.block_of(Sdf.Path(prim_path))
        if block is not None and block != layout.shown:
            layout.show(stage, block, colors)
            reader.forget_transforms()
    reader.load_for = load_for

    # The bridge's first block (block 0 is always its own) is planned
    # before anything is sent: its gprims per root stand for every
    # root's in `expect`, which sizes the tool's lists once.
    first_jobs = plan_block(0)
    roots = sum(len(block) for block in layout.blocks)
    gprims = _gprims(skeleton) + -(-_gprims(first_jobs) * roots // max(1, len(layout.blocks[0])))
    if layout.mask is not None:
        # The default prim may have no prim outside the set (one of its
        # roots, or above them only): looked up on the stage as it now
        # is, and among the roots.
        default_prim = stage.GetDefaultPrim()
        name = stage.GetRootLayer().defaultPrim
        info["default_prim"] = (default_prim.GetName() if default_prim else
                                name if name and Sdf.Path.absoluteRootPath.AppendChild(name) in layout.block_of_root else None)
    protocol.send(out, info)
    w.send(out, rig)
    protocol.send(out, {"type": "expect", "gprims": gprims})
    # The jobs outside the set and each block, in the walk's order.
    order = [(layout.place(_job_path(job)), job) for job in skeleton]
    order += [(layout.position[block[0]], k) for k, block in enumerate(layout.blocks)]
    order.sort(key=lambda entry: entry[0])  # stable: the jobs outside the set keep the walk's order
    handed_back = 0
    for n in range(len(order)):
        # Each job let go of once read.
        job, order[n] = order[n][1], None
        if not isinstance(job, int):
            run_jobs([job])
            continue
        k = job
        owner = layout.owner(k)
        if owner == 0:
            read_block(k, first_jobs if k == 0 else None)
            first_jobs = None
            continue
        # The worker's items of block k: its chunks, then its end.
        item = sequences[owner - 1].next()
        while "captured" in item:
            reader.replay(item["captured"], None)
            item = sequences[owner - 1].next()
        if item.get("block") != k or "end" not in item:
            raise workers.WorkerFailed(f"a worker of the bridge sent {sorted(item)} for block {k}")
        settle_rig(item["rig"])
        if item["handback"]:
            handed_back += 1
            read_block(k)
            continue
        errors.append(item["composition"])
        layers.extend(item["used_layers"])
    if handed_back:
        reader.stats["parts_handed_back"] = handed_back
    reader.flush_batch()
    if not reader.placed_sent:
        reader.send_placements([])
    unique = {}
    for used in layers:
        unique.setdefault(used["path"], used)
    protocol.send(out, {"type": "composition", "composition": composition.merge_errors(errors),
                        "used_layers": list(unique.values())})
    return reader


# "0": no placements share their asset (shared_assets.py), every one read
# on its own (for a comparison, or should the key ever be wrong).
SHARED_ASSETS_VARIABLE = "USDSTEREO_SHARED_ASSETS"


def _shares_enough(stage, layout):
    """Whether a set a read in parts would cut (`layout`, on `stage` as
    `open_in_parts` opened it) is read whole, its placements sharing their
    assets (`shared_assets`): when at least half of its prims with a key
    repeat an earlier one's. They are the roots of `layout` and the prims
    of the set's skeleton that may have a key, which are those a whole
    read's plan asks about. A set of few repeats is read in parts, each
    placement on its own: a whole read would hold the whole stage while
    reading most of it (ARCHITECTURE.md, "Placements that share an
    asset")."""
    sharing = shared_assets.SharedAssets(stage.GetLayerStack())
    keys = []
    it = iter(Usd.PrimRange(stage.GetPseudoRoot(), parts.SKELETON_PREDICATE))
    for prim in it:
        key, arcs = sharing.key(prim.GetPath())
        if key is not None:
            keys.append(key)
        if arcs:
            it.PruneChildren()  # nothing below a prim with arcs has a key
    if layout.mask is not None:
        # A masked stage holds none of its roots.
        keys.extend(key for key in (sharing.key(p)[0] for block in layout.blocks for p in block) if key is not None)
    repeats = len(keys) - len(set(keys))
    return repeats > 0 and 2 * repeats >= len(keys)


def read_scene(out, request):
    _LAST_READ.clear()
    t_start = time.perf_counter()
    path = request["stage"]
    # A set is composed in parts (parts.py) when nothing asks
    # for the whole stage before its read: no layers composed over it, no
    # --strict or --variant (both ask every prim), and geometry read.
    cuttable = (request.get("geometry", True) is not False and not request.get("layers")
                and not request.get("include_generated") and not composition.OPTIONS.strict
                and not composition.OPTIONS.variants)
    in_parts = cuttable and workers.processes() > 1 and workers.Zygote.running() is not None
    colors = request.get("display_colors", True) is not False
    # Review colours follow material bindings and primvars that a placement
    # and its ancestors hand down: a read with them shares no asset.
    sharing = not colors and not request.get("include_generated") and os.environ.get(SHARED_ASSETS_VARIABLE) != "0"
    if cuttable and (in_parts or sharing):
        # One process finds the cut as two would, to share (or not) as
        # they do: a set they would cut shares only if enough of its
        # placements repeat (the same bytes whatever their number). A
        # stage not cut comes back whole.
        stage, layout = open_in_parts(path, workers.processes() if in_parts else 2, request.get("camera"))
        if layout is not None and sharing:
            sharing = _shares_enough(stage, layout)
        if layout is not None and (sharing or not in_parts):
            stage, layout = open_stage(path), None
    else:
        stage, layout = open_stage(path), None
    # The shot's own default prim (before any layers are composed over it):
    # every layer the tool writes names it too.
    default_prim = stage.GetDefaultPrim()
    if request.get("layers"):
        stage = compose_with_layers(stage, path, request["layers"])
    times = frame_list(stage, path, request.get("frames"))
    info = {
        "type": "stage_info",
        "stage": path,
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": UsdGeom.GetStageMetersPerUnit(stage),
        "start_time_code": stage.GetStartTimeCode(),
        "end_time_code": stage.GetEndTimeCode(),
        "time_codes_per_second": stage.GetTimeCodesPerSecond(),
        "frames_per_second": stage.GetFramesPerSecond(),
        "default_prim": default_prim.GetName() if default_prim else None,
        "frames": times,
        "composition": composition.sort_errors(stage),
        "used_layers": used_layers(stage),
    }
    w = protocol.Writer()
    camera = request.get("camera")
    if request.get("geometry", True) is False:
        # Stage info and rig only (usdstereo finalize).
        rig, _ = read_rig(w, stage, path, camera, times)
        protocol.send(out, info)
        w.send(out, rig)
        protocol.send(out, {"type": "done", "stats": {"geometry": False, "seconds": time.perf_counter() - t_start}})
        return
    shared_before = protocol.shared_blobs_sent()

    def read():
        nonlocal stage, layout
        if layout is not None:
            try:
                return read_in_parts(out, stage, layout, path, times, camera, colors, info, w)
            except NotCut:
                # Nothing was sent: the whole stage is read as one process
                # reads it, and stage_info says what it composes.
                stage, layout = open_stage(path), None
                default_prim = stage.GetDefaultPrim()
                info.update(composition=composition.sort_errors(stage), used_layers=used_layers(stage),
                            default_prim=default_prim.GetName() if default_prim else None)
        reader = SceneReader(stage, times, out, [])
        reader.include_generated = bool(request.get("include_generated"))
        reader.colors = colors
        if sharing:
            reader.sharing = shared_assets.SharedAssets(stage.GetLayerStack())
        # The rig comes before any geometry. Without --camera it is searched
        # for in the walk that plans the read (one walk of the stage, not
        # two), and what lies below it is left out of the plan.
        jobs = None
        if camera is None and not reader.include_generated:
            if workers.processes() > 1:
                aside = SearchAside(stage)
                try:
                    jobs = reader.plan_stage(search_aside=aside)
                    found = aside.result(path)
                finally:
                    aside.close()
            else:
                search = RigSearch()
                jobs = reader.plan_stage(search)
                found = search.result(path)
            rig, rig_prims = rig_message(w, found, times)
            jobs = reader.without(jobs, rig_prims)
        else:
            rig, rig_prims = read_rig(w, stage, path, camera, times)
        reader.exclude = set(rig_prims)
        protocol.send(out, info)
        w.send(out, rig)
        reader.run(jobs)
        return reader
    try:
        reader = workers.in_own_arena(read)
    except drawn.BadGeometry as e:
        raise BridgeError("geometry", f"{path}: {e}") from None
    reader.stats["seconds"] = time.perf_counter() - t_start
    if layout is not None:
        reader.stats["parts"] = len(layout.blocks)
    if protocol.shared_blobs_sent() > shared_before:
        reader.stats["shared_blobs"] = protocol.shared_blobs_sent() - shared_before
    protocol.send(out, {"type": "done", "stats": reader.stats})
    _LAST_READ.extend((stage, reader))


# ---------------------------------------------------------------- writing


_VALUE_TYPES = {}


def _value_type(type_name, what):
    """Sdf's value type name for `type_name`, its Python class, whether it
    is an array and whether its scalar is a float (looked up once per run)."""
    found = _VALUE_TYPES.get(type_name)
    if found is None:
        vtn = Sdf.ValueTypeNames.Find(type_name)
        if not vtn:
            raise BridgeError("request", f"{what}: unknown value type {type_name}")
        floating = vtn.scalarType in (Sdf.ValueTypeNames.Float, Sdf.ValueTypeNames.Double, Sdf.ValueTypeNames.Half)
        found = _VALUE_TYPES[type_name] = (vtn, vtn.type.pythonClass, vtn.isArray, floating)
    return found


def _value(type_name, value, blobs, what):
    """Turns a protocol value into what Sdf expects for `type_name`."""
    _, cls, is_array, floating = _value_type(type_name, what)
    if "json" in value:
        v = value["json"]
        if isinstance(v, str) and v in ("inf", "-inf", "nan") and floating:
            v = float(v)
        if is_array and cls is not None:
            return cls(v) if not (v and isinstance(v[0], list)) else cls([tuple(x) for x in v])
        if cls is not None and isinstance(v, list):
            return cls(*v)
        return v
    if is_array:
        # FromNumpy copies the data into the Vt array: the blob is read
        # in place (a copy first cost 13,000 copies on a city's layer).
        return cls.FromNumpy(protocol.array(value, blobs, copy=False))
    a = protocol.array(value, blobs)  # a fresh, aligned, C-ordered copy
    if type_name.startswith("matrix4"):
        return Gf.Matrix4d(*[float(x) for x in a.reshape(16)])
    if a.ndim == 0 or a.size == 1:
        return a.reshape(()).item()
    return cls(*a.reshape(-1).tolist())


def author_layer(layer, desc, blobs):
    """Authors the layer description `desc` into `layer`, in one Sdf change
    block. Paths go to Sdf as strings (it parses them once), value types
    are looked up once per run: the per-attribute work is Sdf's own."""
    md = desc["metadata"]
    layer.comment = md.get("comment") or ""
    varying, uniform = Sdf.VariabilityVarying, Sdf.VariabilityUniform
    with Sdf.ChangeBlock():
        prims = desc["prims"]
        for p in prims:
            spec = Sdf.CreatePrimInLayer(layer, p["path"])
            spec.specifier = Sdf.SpecifierDef if p["specifier"] == "def" else Sdf.SpecifierOver
            if p.get("type"):
                spec.typeName = p["type"]
            if p.get("kind"):
                spec.kind = p["kind"]
            if p.get("apiSchemas"):
                spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=p["apiSchemas"]))
            if p.get("customData"):
                spec.SetInfo("customData", _plain(p["customData"]))
            for vset, name in sorted((p.get("variantSelections") or {}).items()):
                spec.variantSelections[vset] = name
            for a in p.get("attributes", []):
                what = f"{p['path']}.{a['name']}"
                attr = Sdf.AttributeSpec(spec, a["name"], _value_type(a["type"], what)[0], uniform if a.get("uniform") else varying)
                if attr is None:
                    raise BridgeError("write", f"{what}: cannot be created")
                if a.get("default") is not None:
                    attr.default = _value(a["type"], a["default"], blobs, what)
                s = a.get("samples")
                if s:
                    for t, v in zip(s["times"], s["values"]):
                        layer.SetTimeSample(attr.path, float(t), _value(a["type"], v, blobs, what))
                if a.get("connection"):
                    attr.connectionPathList.explicitItems = [a["connection"]]
                if a.get("metadata"):
                    for k, v in sorted(a["metadata"].items()):
                        attr.SetInfo(k, v)
            for r in p.get("relationships", []):
                rel = Sdf.RelationshipSpec(spec, r["name"], custom=False)
                rel.targetPathList.explicitItems = r["targets"]
    layer.startTimeCode = md["startTimeCode"]
    layer.endTimeCode = md["endTimeCode"]
    layer.timeCodesPerSecond = md["timeCodesPerSecond"]
    layer.framesPerSecond = md["framesPerSecond"]
    if md.get("defaultPrim"):
        layer.defaultPrim = md["defaultPrim"]
    if md.get("subLayers"):
        layer.subLayerPaths = list(md["subLayers"])
    root = layer.pseudoRoot
    root.SetInfo("upAxis", md["upAxis"])
    root.SetInfo("metersPerUnit", float(md["metersPerUnit"]))
    layer.customLayerData = _plain(md.get("customLayerData") or {})


def _plain(v):
    """JSON → values Sdf dictionaries accept (floats stay floats)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        if v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return Vt.DoubleArray([float(x) for x in v])
        if v and all(isinstance(x, str) for x in v):
            return Vt.StringArray(v)
        return [_plain(x) for x in v]
    return v


def _running(pid):
    """True while `pid` is a live process. A zombie (killed, not yet reaped,
    as orphans stay in containers without an init) is not running."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _remove_stale_temporaries(folder, name, ext):
    """A run killed while saving (SIGKILL leaves no chance to clean up)
    leaves `.NAME.tmp-PID.ext`; the next write to NAME removes those whose
    process is gone."""
    prefix = f".{name}.tmp-"
    for entry in os.listdir(folder):
        if not (entry.startswith(prefix) and entry.endswith(ext)):
            continue
        pid = entry[len(prefix):len(entry) - len(ext)]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        if _running(int(pid)):
            continue  # another writer's file
        try:
            os.unlink(os.path.join(folder, entry))
        except OSError:
            pass


def _umask():
    """The process umask, read without changing it (/proc), else by the
    set-and-restore idiom (the bridge is single-threaded)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_layer(out, request, blobs):
    path = os.path.abspath(request["path"])
    folder = os.path.dirname(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".usda", ".usdc", ".usd"):
        raise BridgeError("write", f"{request['path']}: the output must end in .usda, .usdc or .usd")
    if not os.path.isdir(folder):
        raise BridgeError("write", f"{request['path']}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise BridgeError("write", f"{request['path']}: the folder {folder} is not writable")
    if os.path.isdir(path):
        raise BridgeError("write", f"{request['path']}: is a folder")
    _remove_stale_temporaries(folder, os.path.basename(path), ext)
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp-{os.getpid()}{ext}")
    try:
        layer = Sdf.Layer.CreateNew(tmp, args={"format": "usda" if ext == ".usda" else "usdc"})
        if layer is None:
            raise BridgeError("write", f"{request['path']}: cannot create a layer there")
        author_layer(layer, request["layer"], blobs)
        if not layer.Save():
            raise BridgeError("write", f"{request['path']}: saving failed")
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        # A layer gets the mode every other output gets, 0666 less the umask
        # (0644 by default), whatever a pxr version's save leaves.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except Tf.ErrorException as e:
        raise BridgeError("write", f"{request['path']}: {_first_line(e)}")
    except OSError as e:
        raise BridgeError("write", f"{request['path']}: {e.strerror or e}")
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    protocol.send(out, {"type": "done"})


# ---------------------------------------------------------------- validation


def _jsonable(v):
    """Sdf dictionary values as JSON (arrays as lists, tokens as strings)."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)) or hasattr(v, "__len__") and not isinstance(v, str):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and (v != v or v in (float("inf"), float("-inf"))):
        return str(v)
    if isinstance(v, (bool, int, float, str)) or v is None:
        return v
    return str(v)


def layer_info(out, request):
    path = request["path"]
    if not os.path.isfile(path):
        raise BridgeError("stage", f"{path}: no such file")
    layer = Sdf.Layer.FindOrOpen(path)
    if layer is None:
        raise BridgeError("stage", f"{path}: not a readable USD layer")
    protocol.send(out, {"type": "layer_info", "custom_layer_data": _jsonable(dict(layer.customLayerData)),
                        "root_prims": [str(p.path) for p in layer.rootPrims]})
    protocol.send(out, {"type": "done"})


def validate(out, request):
    from pxr import UsdValidation
    layers = request["layers"]
    root = Sdf.Layer.CreateAnonymous(".usda")
    root.subLayerPaths = [os.path.abspath(p) for p in layers]
    stage = Usd.Stage.Open(root)
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    errors, warnings = [], []
    for e in ctx.Validate(stage):
        text = e.GetMessage() if hasattr(e, "GetMessage") else str(e)
        sites = ", ".join(str(s.GetPrim().GetPath()) for s in e.GetSites() if s.IsPrim()) if hasattr(e, "GetSites") else ""
        name = str(e.GetName()) if hasattr(e, "GetName") else ""
        entry = f"{name}: {text}" + (f" ({sites})" if sites else "")
        if e.GetType() == UsdValidation.ValidationErrorType.Error:
            errors.append(entry)
        else:
            warnings.append(entry)
    protocol.send(out, {"type": "validation", "errors": errors, "warnings": warnings})
    protocol.send(out, {"type": "done"})


# ---------------------------------------------------------------- main loop


def main(streams):
    """Answers requests on `streams` (requests, replies) until the tool
    quits; the exit code."""
    # pxr and numpy never write to the protocol stream: it is not fd 1.
    inp, out = streams
    # Before anything of pxr runs beyond its import: the zygote's workers
    # compose, which a fork of a process that has composed must not
    # (workers.Zygote).
    workers.Zygote.start(keep_out=streams)
    shared = protocol.SharedBlobs.offer()
    protocol.send(out, {"type": "hello", "protocol": protocol.VERSION, "usd_version": list(Usd.GetVersion()),
                        "schema_registered": _schema_registered(),
                        "shared_blobs": shared.hello() if shared else None})
    while True:
        try:
            msg = protocol.receive(inp)
        except protocol.ProtocolError as e:
            protocol.send(out, {"type": "error", "kind": "request", "message": f"bad request frame: {e}"})
            return 2
        if msg is None:
            return 0
        header, blobs = msg
        kind = header.get("type")
        try:
            if kind == "quit":
                return 0
            if kind == "read_scene":
                read_scene(out, header)
            elif kind == "write_layer":
                write_layer(out, header, blobs)
            elif kind == "render_settings":
                render_settings(out, header)
            elif kind == "validate":
                validate(out, header)
            elif kind == "layer_info":
                layer_info(out, header)
            elif kind == "stage_options":
                stage_options(out, header)
            elif kind == "shared_blobs":
                if shared is None:
                    raise BridgeError("request", "shared_blobs: this bridge offered none")
                shared.accept()
                protocol.share_blobs(shared)
                protocol.send(out, {"type": "done"})
            elif kind == "world_bounds":
                __import__("bounds").world_bounds(out, header, sys.modules[__name__])
            else:
                raise BridgeError("request", f"unknown request {kind!r}")
        except BridgeError as e:
            protocol.send(out, {"type": "error", "kind": e.kind, "message": e.message})
        except workers.SettingError as e:
            protocol.send(out, {"type": "error", "kind": "request", "message": str(e)})
        except drawn.BadGeometry as e:
            protocol.send(out, {"type": "error", "kind": "geometry", "message": str(e)})
        except Tf.ErrorException as e:
            protocol.send(out, {"type": "error", "kind": "stage", "message": _first_line(e)})
        except Exception as e:  # a bug here must still be one line for the user
            traceback.print_exc(file=sys.stderr)
            protocol.send(out, {"type": "error", "kind": "internal",
                                "message": f"internal bridge error: {type(e).__name__}: {e}"})


def serve(streams):
    """Runs the bridge on `streams` and ends the process (it never returns).

    Everything the bridge owes is written and flushed by then (each message
    is flushed as sent, each layer saved before its reply, each worker
    waited for): exiting without the interpreter's teardown spares the
    tool, which waits for the bridge to end, freeing the stage and every
    pxr registry (about 0.07 s on a set of 25,000 meshes)."""
    try:
        code = main(streams)
    except (BrokenPipeError, KeyboardInterrupt):
        code = 1
    for stream in (streams[1], sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError):
            code = code or 1
    os._exit(code)


if __name__ == "__main__":
    serve(PROTOCOL_STREAMS)
