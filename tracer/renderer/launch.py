"""Repeated launches: the tile order lanes trace pixels in, and dr.freeze
recordings of a render's passes (frozen renders, progressive batches,
adaptive rounds) replayed without tracing Python again.

Used by tracer.render and tracer.renderer.adaptive (its own module so that neither
imports the other's internals).
"""
import collections
import copy
import functools
import gc

import drjit as dr
import numpy as np

from ..types import T


TILE = 4      # lanes trace 4x4 pixel tiles: 16 lanes (one AVX-512 packet) see nearby rays


@functools.lru_cache(maxsize=8)
def tile_order_np(width, height):
    y, x = np.divmod(np.arange(width * height), width)
    key = np.lexsort((x % TILE, y % TILE, x // TILE, y // TILE))
    return key.astype(np.uint32)


def tile_order(camera):
    """(order, inverse) as UInt32: order[q] is the pixel traced by sequence
    position q (4x4 tiles, row-major within and between tiles); inverse maps
    back. Neighbouring lanes then trace neighbouring pixels, which keeps SIMD
    packets coherent: measured on the dragon, 16-lane efficiency 0.73 -> 0.81
    and closest-hit throughput +13% over row-major lanes.

    Kept on the camera: arrays made anew from numpy on every render gave the
    final kernel a different hash on the first render than on later ones."""
    key = (camera.width, camera.height, T().name)
    cached = getattr(camera, "_tile_order", None)
    if cached is None or cached[0] != key:
        t = T()
        o = tile_order_np(camera.width, camera.height)
        inv = np.argsort(o).astype(np.uint32)
        # Dr.Jit wraps numpy buffers without copying: keep them referenced too.
        order, inverse = t.UInt32(o), t.UInt32(inv)
        dr.make_opaque(order, inverse)
        camera._tile_order = cached = (key, order, inverse, o, inv)
    return cached[1], cached[2]


def tile_inverse_np(camera):
    """The inverse tile order as numpy (pixel -> sequence position)."""
    tile_order(camera)
    return camera._tile_order[4]


FROZEN_PER_SCENE = 64    # frozen functions kept per scene (each holds its recordings' kernels;
                         # a fit keeps one per edge-term stage and width, tracer.diff.replay:
                         # 4-8 without mirrors or glass, ~30 with (a stage per chain vertex))
# Recordings one frozen function keeps: inputs that change in kind make a
# new one (an adaptive round over every pixel, whose pixel list is as wide as
# the image, and the later rounds over fewer; Dr.Jit groups inputs by width)
RECORDINGS = 6


def _leaves(x):
    """The Dr.Jit arrays and textures of a PyTree of dicts, lists and tuples."""
    if isinstance(x, dict):
        return [y for v in x.values() for y in _leaves(v)]
    if isinstance(x, (list, tuple)):
        return [y for v in x for y in _leaves(v)]
    return [x]


def _is_device(v):
    """A Dr.Jit array or texture, or a non-empty dict/list/tuple of them."""
    if isinstance(v, dict):
        v = list(v.values())
    if isinstance(v, (list, tuple)):
        return bool(v) and all(_is_device(x) for x in v)
    return dr.is_array_v(v) or isinstance(v, T().Texture2f)


def grad_enabled(state):
    return any(dr.grad_enabled(a.tensor() if isinstance(a, T().Texture2f) else a)
               for a in _leaves(state))


def device_state(scene):
    """Every Dr.Jit value a render of `scene` reads, as a PyTree of dicts and
    lists: the inputs of its frozen function (each attribute of the scene and
    its camera that holds Dr.Jit arrays or textures, and the tile order). A
    frozen function must not read arrays it was not given (Dr.Jit raises
    "was created before recording was started, but it was not specified as
    an input variable"); params.update() replaces these arrays, and a replay
    reads the ones passed in."""
    cam = scene.camera
    order, inverse = tile_order(cam)
    return {"scene": {k: v for k, v in vars(scene).items() if _is_device(v)},
            "camera": {k: v for k, v in vars(cam).items() if _is_device(v)},
            "order": order, "inverse": inverse}


def _map_tree(fn, v):
    """The PyTree of dicts and lists `v` with fn applied to each leaf."""
    return {k: _map_tree(fn, x) for k, x in v.items()} if isinstance(v, dict) else \
        [_map_tree(fn, x) for x in v] if isinstance(v, list) else fn(v)


def _copy_tree(v):
    return _map_tree(lambda x: x, v)


def detached(state):
    """A device_state with its arrays detached (no gradients), its textures as
    they are."""
    return _map_tree(lambda x: dr.detach(x) if dr.is_array_v(x) else x, state)


def _proxy(scene, state):
    """A shallow copy of `scene` whose device values are those of `state`
    (inside the frozen function: the recording's inputs)."""
    sc = copy.copy(scene)
    for k, v in state["scene"].items():
        setattr(sc, k, _copy_tree(v))
    cam = copy.copy(scene.camera)
    for k, v in state["camera"].items():
        setattr(cam, k, _copy_tree(v))
    cam._tile_order = (scene.camera._tile_order[0], state["order"], state["inverse"], None, None)
    sc.camera = cam
    return sc


def _scene_key(scene, state):
    """What a recording bakes in of the scene: the scene's Python-side counts
    and flags the tracing reads (every int, bool and str attribute), the
    image size, the variant and, to be safe, the width of every input array
    and the shape of every texture: any change records anew. (Float
    attributes are host copies of values the kernel reads from arrays, such
    as the camera's fov_h: a sweep over them must not record anew; the one
    a body reads on the host, the camera's exposure, is passed in opaque.)"""
    cam = scene.camera
    shapes = tuple(tuple(a.tensor().shape) if isinstance(a, T().Texture2f) else dr.width(a)
                   for a in _leaves(state))
    names = tuple((part, tuple(state[part])) for part in ("scene", "camera"))
    scalars = tuple((k, v) for k, v in sorted(vars(scene).items())
                    if isinstance(v, (bool, int, str)))
    return (T().name, cam.width, cam.height, bool(scene.desc.sampling.pixel_jitter), scalars,
            names, shapes)


class NoStats:
    """KernelStats stand-in inside a frozen function (the host reads the
    history outside it)."""

    def collect(self):
        pass


def frozen_call(scene, key, body, *args, state=None):
    """body(sc, *args) run from a dr.freeze recording kept on `scene`.

    The first call with a key records body's kernel launches; later calls
    replay them without tracing Python, with these `args` and the scene's
    current arrays (params.update() replaces them; `sc` is the scene seen
    through the recording's inputs, :func:`_proxy`). key : what body bakes
    in besides what :func:`_scene_key` takes from the scene: the features,
    sample counts, pass layout and any Python number it turns into a literal.
    args : Dr.Jit values that change between calls (opaque scalars, arrays
    of any width). body must read nothing back to the host (test with
    :func:`tracer.render._freeze_obstacle` first) and must not use
    KernelStats (pass NoStats()). At most FROZEN_PER_SCENE recordings are kept per scene, the
    least recently used dropped. Returns (body's outputs, whether this call
    recorded). state : device_state(scene) where the caller has it (the
    scene unchanged since)."""
    if state is None:
        state = device_state(scene)
    # (the widths of the arguments too: a recording replayed with inputs of
    # another width infers its kernels' sizes by a heuristic that Dr.Jit
    # warns can be wrong; each width gets its own recordings instead)
    full = (key, tuple(dr.width(a) for a in _leaves(list(args))), _scene_key(scene, state))
    cache = scene.__dict__.setdefault("_frozen_renders", collections.OrderedDict())
    fn = cache.pop(full, None)
    if fn is None:
        def frame(st, a):
            return body(_proxy(scene, st), *a)
        fn = dr.freeze(frame, warn_after=2 * RECORDINGS, limit=RECORDINGS)
    cache[full] = fn                                      # most recently used last
    while len(cache) > FROZEN_PER_SCENE:
        cache.popitem(last=False)
    recorded = fn.n_recordings
    # No garbage collection while the frozen function runs: a Dr.Jit
    # array freed by the collector during a recording (one that wraps a
    # numpy buffer releases it through a host callback) raised
    # "RecordThreadState::enqueue_host_func(): this function cannot be
    # recorded!" inside a destructor, and the process aborted (Dr.Jit
    # 1.5; seen as a sweep recorded after other scenes became garbage).
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        out = fn(state, tuple(args))
    finally:
        if gc_was_on:
            gc.enable()
    return out, fn.n_recordings > recorded
