"""render() and render_aov(): camera samples -> integrator -> Image.

Samples are traced in passes of at most PASS_LANES rays and accumulated on
the device, so memory does not grow with spp. The seed and sample index are
opaque, so a new seed or the next pass re-uses the compiled kernel.
"""
import math
import time

import drjit as dr
import numpy as np

from ..camera import camera_rays, pinhole_rays
from ..diff import gradients
from ..image import Image
from .. import integrators
from ..integrators.aov import primary_aov
from ..integrators.singlepath import radiance_singlepath
from ..integrators.whitted import radiance
from .. import schema
from .. import tolerances as tol
from ..llvm import check_llvm
from ..sampling import camera_samples, pcg
from . import launch
from .adaptive import (ADAPTIVE_MIN_SPP, ADAPTIVE_MIN_SPP_FIRST, FIRST_SPP, adaptive_sum,
                       budget_sum, samples_per_round)
from .launch import NoStats, frozen_call, tile_inverse_np, tile_order
from ..schema import INTEGRATORS  # noqa: F401  (re-exported)
from ..scene.upload import device_array
from ..types import T

# Rays per pass (a few million lanes; DESIGN.md "Memory"). 8M rather than 4M:
# each pass pays its Python tracing (~15 ms for the showcase's kernel) and a
# launch, and 640x480 at 16 spp (4.9M samples) then takes one pass instead of
# two: 4-6% faster renders (showcase, glass, dragon; paired runs on a 2-core
# AMD EPYC, examples/bench/bench_render.py's setting) for +25 MiB of peak RSS
# (showcase, 640x480 and 1920x1080 at 16 spp).
PASS_LANES = 1 << 23


class KernelStats:
    """Collects Dr.Jit's kernel history over a block: kernels compiled vs
    cache hits, compile and execution seconds.

    Dr.Jit's history keeps every launch's IR; a render of many passes drains
    it after each pass (:meth:`collect`) and keeps one record per distinct
    kernel, so the history does not grow with spp (it did: +1.3 MiB a pass).
    """

    def __enter__(self):
        self._flag = dr.scoped_set_flag(dr.JitFlag.KernelHistory, True)
        self._flag.__enter__()
        dr.kernel_history()                  # drop earlier entries
        self.compiled = self.cache_hits = 0
        self.compile_s = self.execute_s = 0.0
        self.op_count = 0
        self.hashes = []
        self.history = []                    # one record per distinct kernel
        self.t0 = time.perf_counter()
        return self

    def collect(self):
        for k in dr.kernel_history():
            if k["type"] != dr.KernelType.JIT:
                continue
            if k["cache_hit"]:
                self.cache_hits += 1
            else:
                self.compiled += 1
                self.compile_s += (k.get("codegen_time", 0) + k.get("backend_time", 0)) / 1000.0
            self.execute_s += k.get("execution_time", 0) / 1000.0
            self.op_count = max(self.op_count, k.get("operation_count", 0))
            if k["hash"] not in self.hashes:
                self.hashes.append(k["hash"])
                self.history.append(k)

    def __exit__(self, *exc):
        dr.sync_thread()                     # kernels run asynchronously: wait for them
        self.wall = time.perf_counter() - self.t0
        self.collect()
        self._flag.__exit__(*exc)
        return False

    def add_into(self, stats):
        """Adds this block's kernels so far into `stats`, the :meth:`as_dict`
        of a block inside it, and makes its wall time this block's so far."""
        self.collect()
        stats["kernels_compiled"] += self.compiled
        stats["kernel_cache_hits"] += self.cache_hits
        stats["compile_seconds"] += self.compile_s
        stats["execute_seconds"] += self.execute_s
        stats["max_kernel_ops"] = max(stats["max_kernel_ops"], self.op_count)
        stats["kernel_hashes"] = self.hashes + [h for h in stats["kernel_hashes"]
                                                if h not in self.hashes]
        stats["wall_seconds"] = time.perf_counter() - self.t0

    def as_dict(self):
        return {"kernels_compiled": self.compiled, "kernel_cache_hits": self.cache_hits,
                "compile_seconds": self.compile_s, "execute_seconds": self.execute_s,
                "wall_seconds": self.wall, "max_kernel_ops": self.op_count,
                "kernel_hashes": list(self.hashes)}


def _resolve(scene, spp, seed, pattern, features):
    """spp, seed, pattern: the arguments or the scene's "sampling", checked
    by the scene file's rules (tracer.schema; ValueError naming the argument)."""
    s = scene.desc.sampling
    spp = s.spp if spp is None else schema.check_arg("spp", spp)
    pattern = pattern or (s.pattern if spp == s.spp else ("center" if spp == 1 else "stratified"))
    pattern = schema.check_arg("pattern", pattern)
    schema.check_pattern(schema.ArgReader(), pattern, spp, "spp")
    seed = s.seed if seed is None else schema.check_arg("seed", seed)
    feats = features or scene.features.replace(jitter=pattern != "center")
    return spp, seed, pattern, feats


def plan_passes(n_pix, spp, pass_lanes=PASS_LANES):
    """Split n_pix x spp samples into passes of at most `pass_lanes` lanes.

    Returns (pixel_chunk, samples_per_pass): each pass traces `samples_per_pass`
    samples of `pixel_chunk` consecutive pixels. It is a divisor of spp
    (every pass the same shape, one kernel) unless the largest divisor that
    fits is under half of what fits: then the last pass takes the rest (a
    second kernel, once). A prime spp whose samples do not fit one pass
    was 65,537 passes of one sample each before, each traced in Python and
    launched (issue 20: a render that never finished)."""
    if n_pix >= pass_lanes:
        return pass_lanes, 1
    fit = max(1, min(spp, pass_lanes // n_pix))
    k = fit
    while spp % k:
        k -= 1
    return n_pix, (k if 2 * k >= fit else fit)


# render()'s positional parameters after seed before they became keywords
_OLD_POSITIONAL = ("pattern", "features", "progress", "pass_lanes", "integrator", "min_weight",
                   "time_budget", "target_error", "batch_spp", "count_rays", "frozen",
                   "edge_samples")


def render(scene, spp=None, seed=None, *old, integrator="whitted", pattern=None,
           time_budget=None, target_error=None, frozen=False, progress=False,
           count_rays=False, features=None, pass_lanes=PASS_LANES, batch_spp=None,
           min_weight=None, edge_samples=None):
    """Render `scene` (a Scene, or a scene file's path or dict, loaded first) to an
    :class:`Image`.

    spp, seed, pattern override the scene's "sampling" block (default: one
    sample at the pixel centre). The pixel is the mean of its samples (box
    filter). Samples are traced in passes of at most `pass_lanes` rays and
    accumulated, so memory does not grow with spp; every pass has the same
    shape, and the seed and pass offsets are opaque, so one kernel serves all.
    Everything after `seed` is a keyword.
    progress : show a tqdm progress bar over the passes.
    integrator : :class:`tracer.Whitted` (its option min_weight) or
    :class:`tracer.SinglePath` (edge_samples, min_weight), or their names
    with the options as arguments here (the older form, which keeps
    working): "whitted" (the deterministic ray tree; derivatives w.r.t.
    values that do not change ray weights or directions) or "singlepath"
    (one random child per hit and one random light: the same expectation,
    differentiable in both modes w.r.t. the continuous values, the
    visibility changes included: silhouettes, shadow boundaries and edges
    in mirrors and through glass, see `edge_samples`; noisy, use spp > 1;
    tracer.gradients.SUPPORT says what each value gets, and which refuse).
    min_weight : children of the Whitted tree whose RGB weight is at most
    this are not traced (default tolerances.MIN_RAY_WEIGHT; opaque: a sweep
    over it compiles nothing).
    time_budget, target_error : render progressively (see
    :func:`render_progressive`): batches of `batch_spp` samples (default
    4; a time budget that affords 32 spp or more takes batches of 16)
    until the time (seconds, compile time excluded) is spent or the
    estimated RMS error of the displayed image is below target_error; `spp`
    is then the most samples taken (default
    tolerances.DEFAULT_PROGRESSIVE_SPP, 65536).
    count_rays : count the rays traced (camera, reflected, refracted, shadow;
    ``stats["rays"]``; Whitted integrator only; compiles a counting kernel).
    features : a Features record to compile instead of the scene's own (tests
    use ``scene.features.all_on()``).
    frozen : replay a recording of this render (``dr.freeze``) instead of
    tracing it again in Python: for parameter sweeps, where the Python
    tracing costs a frame about as much as a small kernel. The first frozen
    render of a configuration records it; later ones with new parameter
    values or seed replay it (same image, bit for bit). Where a recording
    cannot apply (gradients enabled on scene values, count_rays, progress,
    more pixels than pass_lanes) the render is the plain one;
    ``stats["frozen"]`` says which ran and ``stats["frozen_fallback"]`` why
    not. The adaptive pattern's rounds and a progressive render's batches
    (time_budget/target_error) always replay recordings of their passes,
    frozen or not, where nothing is read back inside them (no gradients, no
    count_rays): ``stats["frozen"]`` says so there too.
    edge_samples : with integrator "singlepath" and geometry or camera
    values carrying gradients (pinhole camera), the derivatives of the
    edges seen by the camera are added by edge sampling (``tracer.diff.edges``):
    this many samples per pixel of edge length on the screen (default
    edges.DEFAULT_EDGE_SAMPLES = 32; both sides shaded at the edge point);
    0 turns the edge terms off (the shading's derivative only). With light positions or geometry carrying gradients the
    point lights' shadow boundaries on surfaces seen directly are added the
    same way (``tracer.diff.shadow_edges``: as many samples per pixel of
    shadow edge on the screen, at least 2048; a ray from the light and two
    primary rays each). With geometry or a refractive index carrying
    gradients the edges seen in mirrors and through glass are added by line
    sampling (``tracer.diff.chain_edges``: edge_samples / 4 lines of each
    direction across each pixel near such an edge). The image is bit for
    bit the same either way.
    """
    if old:
        named = ", ".join(f"{k}={v!r}" for k, v in zip(_OLD_POSITIONAL, old))
        raise TypeError(f"tracer.render takes scene, spp and seed by position and the rest by "
                        f"name: tracer.render(scene, {spp!r}, {seed!r}, {named})")
    scene = as_scene(scene, "tracer.render")
    integrator, min_weight, edge_samples = integrators.resolve(integrator, min_weight,
                                                               edge_samples, "tracer.render")
    if time_budget is not None or target_error is not None:
        img = render_progressive(scene, time_budget, target_error, batch_spp=batch_spp,
                                 max_spp=spp, seed=seed, pattern=pattern, features=features,
                                 progress=progress, pass_lanes=pass_lanes,
                                 integrator=integrator, min_weight=min_weight,
                                 count_rays=count_rays, edge_samples=edge_samples)
        return img
    check_llvm()
    spp, seed, pattern, feats = _resolve(scene, spp, seed, pattern, features)
    _check_options(integrator, pass_lanes, min_weight, count_rays, edge_samples)
    gradients.check(scene, integrator)
    feats = feats.replace(count_rays=bool(count_rays))
    cam = scene.camera
    fallback = None
    if frozen:
        fallback = _freeze_obstacle(scene, pattern, count_rays, progress, pass_lanes)
        if fallback is None:
            return _render_frozen(scene, feats, spp, seed, pattern, integrator, min_weight,
                                  pass_lanes)
    if pattern == "adaptive":
        return _render_adaptive(scene, feats, spp, seed, integrator, min_weight, pass_lanes,
                                count_rays, progress)
    with KernelStats() as ks:
        bar = _progress(progress, spp * cam.width * cam.height)
        acc, n_passes, k, rays = _sample_sum(scene, feats, pattern, spp, seed, integrator,
                                             min_weight, pass_lanes, ks, bar)
        if bar is not None:
            bar.close()
        img_acc = acc * (1.0 / spp) if spp > 1 else acc
        edge_stats = _add_edge_term(scene, feats, integrator, seed, edge_samples, min_weight)
        if edge_stats is not None:
            dr.eval(img_acc)
            img_acc = dr.replace_grad(img_acc, img_acc + edge_stats.pop("term"))
        tensor = _to_image(cam, img_acc)
        ks.collect()
    stats = {"features": feats.names(), "mode": feats.mode, "integrator": integrator,
             "edges": edge_stats, "spp": spp, "pattern": pattern,
             "seed": seed, "width": cam.width, "height": cam.height, "passes": n_passes,
             "samples_per_pass": k, "estimated_error": None, "rays": rays,
             "frozen": False, "frozen_fallback": fallback, **ks.as_dict()}
    img = Image(tensor, feats.mode, cam.exposure_h, stats)
    img.kernel_history = ks.history     # Dr.Jit's records (with IR) of this render's kernels
    return img


def as_scene(scene, where):
    """`scene` as a loaded Scene of the current variant: a Scene, a scene
    file's path (tracer.load_scene) or its dict (tracer.scene_from_dict);
    anything else is a TypeError naming `where` and what it got."""
    import os
    from ..scene import Scene, load_scene, scene_from_dict
    if isinstance(scene, (str, os.PathLike)):
        scene = load_scene(scene)
    elif isinstance(scene, dict):
        scene = scene_from_dict(scene)
    elif not isinstance(scene, Scene):
        raise TypeError(f"{where}: expected a scene (tracer.load_scene(path)), a scene file's "
                        f"path or its dict, got {type(scene).__name__}")
    scene.check_variant(where)
    return scene


def _add_edge_term(scene, feats, integrator, seed, edge_samples, min_weight):
    """The edge terms (tracer.diff.edges, shadow_edges, chain_edges) as {"term":
    Array3f in tile order, stats...}, or None where they do not apply.

    They are the boundary terms of pixel integrals (the box filter): a
    render whose samples sit at the pixel centre (pattern "center", or the
    scene's pixeljitter off) is a point sample of each pixel, whose
    derivative is the interior one (an edge moving across a pixel changes
    it only where it crosses the centre), so it gets none."""
    from ..diff import edges
    density = edges.DEFAULT_EDGE_SAMPLES if edge_samples is None else float(edge_samples)
    # (binary mode too: its image is 1 on every shape, so its derivative is
    # all silhouette; without this term it had none, and backward() raised)
    if feats.mode == "binary" and integrator == "singlepath" and not density > 0 and \
            launch.grad_enabled(launch.device_state(scene)):
        raise ValueError("in binary mode the image is 1 on every shape, so its derivative is "
                         "all in the silhouettes: edge_samples=0 leaves none (use "
                         "edge_samples > 0, the default)")
    if not density > 0 or integrator != "singlepath":
        return None
    if not (feats.jitter and scene.desc.sampling.pixel_jitter):
        return None
    # (a moving camera moves every edge on the screen)
    geometry = dr.grad_enabled(scene.tri_f) or dr.grad_enabled(scene.sph_f) or \
        dr.grad_enabled(scene.cyl_f) or scene.camera.grad_enabled()
    eta = dr.grad_enabled(scene.mat["refractiveindex"])
    if not (geometry or eta or dr.grad_enabled(scene.light_p)):
        return None
    from ..diff import chain_edges
    from ..diff import shadow_edges
    cam = scene.camera
    t0 = time.perf_counter()
    tile_order(cam)
    term, st = None, None
    # Shadow boundaries of point lights on the surfaces seen directly
    # (tracer.diff.shadow_edges): they move with the lights and the
    # occluders. Sampled before the silhouettes, whose sampling reads
    # nothing back: the shadow term reads its receivers back, which waits
    # for every kernel launched before, and after the silhouettes' jumps
    # that was their whole run with the host idle (0.18 s of a 69k-triangle
    # mesh's step); now the silhouettes' host sampling runs while the
    # shadows' kernels do. (The terms add in the same order as before.)
    s_term = None
    if not feats.lens:
        s_term, s_st = shadow_edges.shadow_edge_term(scene, feats, seed, density, min_weight,
                                                     tile_inverse=tile_inverse_np(cam))
    # (with a thin lens the line sampling of tracer.diff.chain_edges takes the
    # edges seen directly too: these two project through a pinhole)
    if geometry and not feats.lens:
        term, st = edges.primary_edge_term(scene, feats, seed, density, min_weight,
                                           tile_inverse=tile_inverse_np(cam))
    if s_term is not None:
        term = s_term if term is None else term + s_term
        st = dict(st or {}, **s_st)
    # edges and shadow boundaries seen in mirrors and through glass, and with
    # a thin lens those seen directly too (tracer.diff.chain_edges): they move with
    # the geometry, the refractive index and the lights
    lines = max(1, math.ceil(density * chain_edges.DEFAULT_LINES /
                             edges.DEFAULT_EDGE_SAMPLES))
    c_term, c_st = chain_edges.chain_edge_term(scene, feats, seed, lines, min_weight,
                                               tile_inverse=tile_inverse_np(cam))
    if c_term is not None:
        term = c_term if term is None else term + c_term
    if c_st is not None:
        st = dict(st or {}, **c_st)
    if term is None:
        if st is None:
            return None
        term = dr.zeros(T().Array3f, cam.width * cam.height)   # found, none kept
    st["term"] = term
    st["seconds"] = time.perf_counter() - t0
    return st


# ---- frozen renders (dr.freeze) ---------------------------------------------

def _freeze_obstacle(scene, pattern, count_rays, progress, pass_lanes):
    """Why a frozen render cannot replace the plain one (None: it can)."""
    cam = scene.camera
    if pattern == "adaptive":
        return "the adaptive pattern picks pixels on the host between rounds"
    if count_rays:
        return "count_rays reads the ray count back after each pass"
    if progress:
        return "a progress bar updates on the host after each pass"
    if cam.width * cam.height > pass_lanes:
        return "more pixels than pass_lanes: passes are scattered into the image"
    if launch.grad_enabled(launch.device_state(scene)):
        return "gradients are enabled on scene values (a frozen function cannot pass them on)"
    return None


def _frame(sc, feats, spp, seed_o, pattern, integrator, min_weight, pass_lanes):
    """The image tensor of a frozen render's body (what render() makes of
    the same samples, edge terms aside)."""
    acc, _, _, _ = _sample_sum(sc, feats, pattern, spp, seed_o, integrator, min_weight,
                               pass_lanes, NoStats(), None)
    return _to_image(sc.camera, acc * (1.0 / spp) if spp > 1 else acc)


def _render_frozen(scene, feats, spp, seed, pattern, integrator, min_weight, pass_lanes):
    t = T()
    cam = scene.camera

    def frame(sc, seed_o):
        return _frame(sc, feats, spp, seed_o, pattern, integrator, min_weight, pass_lanes)
    with KernelStats() as ks:
        key = ("render", feats, spp, pattern, integrator, min_weight, pass_lanes)
        tensor, recorded = frozen_call(scene, key, frame, dr.opaque(t.UInt32, seed))
    chunk, k = plan_passes(cam.width * cam.height, spp, pass_lanes)
    stats = {"features": feats.names(), "mode": feats.mode, "integrator": integrator,
             "spp": spp, "pattern": pattern, "seed": seed, "width": cam.width,
             "height": cam.height, "passes": -(-spp // k), "samples_per_pass": k,
             "estimated_error": None, "rays": None, "frozen": True, "frozen_fallback": None,
             "frozen_recorded": recorded, **ks.as_dict()}
    img = Image(tensor, feats.mode, cam.exposure_h, stats)
    img.kernel_history = ks.history
    return img


def _render_adaptive(scene, feats, spp, seed, integrator, min_weight, pass_lanes, count_rays,
                     progress, time_budget=None, planned_spp=None, spp_seconds=None):
    """pattern="adaptive" (tracer.renderer.adaptive): spp is the average budget per
    pixel; with a time_budget (render_progressive decides), spp is the most
    samples a pixel may get, the rounds are planned for planned_spp and run
    while the time lasts (adaptive.budget_sum; spp_seconds: the uniform
    batches' seconds per sample per pixel, its guess of a round's time)."""
    t = T()
    if integrator != "whitted" or count_rays:
        raise ValueError('pattern "adaptive" drives the Whitted integrator (without count_rays)')
    cam = scene.camera
    mode, exposure = feats.mode, cam.exposure_h
    frozen = not launch.grad_enabled(launch.device_state(scene))          # as adaptive._trace decides
    info = {}
    # the plan of a time budget's rounds, within the most samples a pixel may
    # get (its first pass gave every pixel k > spp samples where it did not)
    planned = spp if time_budget is None else min(max(planned_spp, FIRST_SPP), spp)
    with KernelStats() as ks:
        bar = _progress(progress, spp * cam.width * cam.height)
        if time_budget is None:
            S, count, err = adaptive_sum(scene, feats, spp, seed, min_weight, pass_lanes, ks,
                                         bar, _DISPLAY[mode])
        else:
            S, count, err = budget_sum(scene, feats, time_budget, planned, spp, seed,
                                       min_weight, pass_lanes, ks, bar, _DISPLAY[mode],
                                       spp_seconds=spp_seconds)
            info = {"time_budget": time_budget, "adapted": True, "adaptive_fallback": None}
        if bar is not None:
            bar.close()
        inv_n = device_array(t.Float, 1.0 / count)
        img = S * inv_n
        tensor = t.TensorXf(dr.ravel(img), shape=(cam.height, cam.width, 3))
        dr.eval(tensor)
    stats = {"features": feats.names(), "mode": mode, "integrator": integrator,
             "spp": float(count.mean()), "max_spp": int(count.max()), "pattern": "adaptive",
             # the first pass's samples in every pixel, and a round's in those it refines
             "samples_per_round": samples_per_round(planned),
             "seed": seed, "width": cam.width, "height": cam.height,
             "estimated_error": float(np.sqrt(np.mean(err ** 2))), "rays": None,
             "frozen": frozen, "frozen_fallback": None if frozen else
             "gradients are enabled on scene values (a frozen function cannot pass them on)",
             **info, **ks.as_dict()}
    out = Image(tensor, mode, exposure, stats)
    out.kernel_history = ks.history
    return out


def decorrelated(value_img, grad_img):
    """An image whose values are `value_img`'s and whose derivatives are
    `grad_img`'s (two renders with independent seeds): a loss of it then
    has the gradient f'(A) dB/dθ, without the correlation of one render's
    noise with its own derivative that biases the gradient of, e.g., a
    squared error (TensorXf or Dr.Jit arrays; the value is A's bit for bit)."""
    return dr.detach(value_img) + (grad_img - dr.detach(grad_img))


def step_image(img, seed, decorrelate):
    """The image a gradient step's loss sees, img(s) being a render with seed
    s: img(seed), or with `decorrelate` the :func:`decorrelated` image of
    img(seed * 2) (detached) and img(seed * 2 + 1). The plain and the
    recorded steps of tracer.opt.Fit both take it from here."""
    if not decorrelate:
        return img(seed)
    with dr.suspend_grad():
        first = img(seed * 2)
    return decorrelated(first, img(seed * 2 + 1))


def recorded_gradients(scene, attach, values, loss, args=(), spp=None, seed=None,
                       min_weight=None, pass_lanes=PASS_LANES, decorrelate=False,
                       adjoint=False):
    """loss(image, *args) of a single-path render and its gradients w.r.t.
    `values`, from a dr.freeze recording: the first call with a
    configuration records the render, the loss and its backpropagation
    (which must start inside a recording), later ones replay them with new
    values, seed and args. Used by :class:`tracer.opt.Fit`.

    attach(sc, values) puts the values (gradients enabled) into the scene
    seen through the recording's inputs (tracer.params.recorded_attach);
    values : {key: width-1 Dr.Jit value}; loss : Dr.Jit operations only
    (nothing read back), on the image tensor (H, W, 3) as
    ``render(...).tensor`` and `args` (Dr.Jit values). The image is
    render(scene, spp, seed, integrator="singlepath")'s; no edge term is
    added: with `adjoint` the recording also returns dL/dimage (a Float
    over the tensor's entries, detached), through which the caller
    backpropagates the edge terms it adds outside (:func:`edge_term_image`;
    the image's value is the same with them). decorrelate : the loss gets
    :func:`decorrelated` of two renders (seeds 2 seed and 2 seed + 1).

    Returns ((loss, {key: gradient}, recorded[, adjoint]), None), or (None,
    why a recording cannot apply)."""
    t = T()
    check_llvm()
    spp, seed, pattern, feats = _resolve(scene, spp, seed, None, None)
    _check_options("singlepath", pass_lanes, min_weight)
    why = _freeze_obstacle(scene, pattern, False, False, pass_lanes)
    if why is not None:
        return None, why

    def body(sc, vals, seed_o, a):
        vals = {k: type(v)(v) for k, v in vals.items()}     # leaves to differentiate
        for v in vals.values():
            dr.enable_grad(v)
        attach(sc, vals)
        im = step_image(lambda s: _frame(sc, feats, spp, s, pattern, "singlepath", min_weight,
                                         pass_lanes), seed_o, decorrelate)
        if not adjoint:
            lv = loss(im, *a)
            dr.backward(lv)
            return dr.detach(lv), {k: dr.grad(v) for k, v in vals.items()}
        # the loss of the image as a leaf: its gradient is dL/dimage, which
        # then carries the loss's derivative into the render
        leaf = type(im)(dr.detach(im))
        dr.enable_grad(leaf)
        lv = loss(leaf, *a)
        dr.backward(lv)
        adj = dr.detach(dr.grad(leaf).array)
        dr.backward(dr.sum(im.array * adj))
        return dr.detach(lv), {k: dr.grad(v) for k, v in vals.items()}, adj
    key = ("gradients", feats, spp, pattern, min_weight, pass_lanes, tuple(sorted(values)), loss,
           bool(decorrelate), bool(adjoint))
    try:
        out, recorded = frozen_call(scene, key, body, dict(values),
                                    dr.opaque(t.UInt32, seed), tuple(args))
    except RuntimeError as e:
        chain, c = [], e
        while c is not None:
            chain.append(str(c))
            c = c.__cause__ or c.__context__
        text = " ".join(chain)
        if "not specified as an input variable" in text:
            raise ValueError("the loss reads a Dr.Jit value it was not given (one from a "
                             "closure, such as the target image): pass it to step() after "
                             "the seed and take it as the loss's argument, "
                             "loss(image, target)") from None
        return None, f"the recording failed: {chain[-1][:300]}"
    return (out[0], out[1], recorded) + tuple(out[2:]), None


def edge_term_image(scene, spp, seed, edge_samples=None, min_weight=None):
    """The edge terms of render(scene, spp, seed, integrator="singlepath",
    edge_samples=...) alone, as an (H, W, 3) tensor (0 in value, their
    derivatives w.r.t. the values the scene holds with gradients), or None
    where none applies (tracer.opt.Fit adds them to a recorded step)."""
    spp, seed, _, feats = _resolve(scene, spp, seed, None, None)
    st = _add_edge_term(scene, feats, "singlepath", seed, edge_samples, min_weight)
    return None if st is None else _to_image(scene.camera, st["term"])


def _check_options(integrator, pass_lanes, min_weight, count_rays=False, edge_samples=None):
    """The render options by their rules (tracer.schema); ValueError naming the argument."""
    schema.check_arg("integrator", integrator)
    if edge_samples is not None:
        schema.check_arg("edge_samples", edge_samples)
    if count_rays and integrator != "whitted":
        raise ValueError("count_rays counts the Whitted tree's rays; the single-path "
                         "integrator traces one path of nbounces + 1 rays (plus one shadow ray "
                         "per hit) per sample")
    schema.check_arg("pass_lanes", pass_lanes)
    if min_weight is not None:
        schema.check_arg("min_weight", min_weight)


def _sample_sum(scene, feats, pattern, spp, seed, integrator, min_weight, pass_lanes, ks, bar,
                sample_offset=None):
    """Sum of `spp` samples of every pixel, in tile order (Array3f), traced
    in passes of at most `pass_lanes` lanes. Returns (sum, passes, samples
    per pass, rays traced or None: features.count_rays). sample_offset :
    an opaque UInt32 added to every sample index (a progressive render's
    batch continuing a pixel's sequence), or None."""
    t = T()
    cam = scene.camera
    n_pix = cam.width * cam.height
    chunk, k = plan_passes(n_pix, spp, pass_lanes)
    passes = [(p0, s0) for s0 in range(0, spp, k) for p0 in range(0, n_pix, chunk)]
    order, _ = tile_order(cam)
    acc = dr.zeros(t.Array3f, n_pix)
    seed_o = seed if dr.is_array_v(seed) else dr.opaque(t.UInt32, seed)
    rays = 0 if feats.count_rays else None
    k_full = k
    for p0, s0 in passes:
        m = min(chunk, n_pix - p0)
        k = min(k_full, spp - s0)             # (a shorter last pass: plan_passes)
        lane = dr.arange(t.UInt32, m * k)
        # Samples of one pixel are adjacent lanes: block_sum adds them in a
        # fixed order (deterministic on any thread count).
        seq = lane // k + dr.opaque(t.UInt32, p0) if k > 1 else lane + dr.opaque(t.UInt32, p0)
        pixel = dr.gather(t.UInt32, order, seq)  # lanes walk the image in 4x4 tiles
        sample = (lane % k if k > 1 else dr.zeros(t.UInt32, m)) + dr.opaque(t.UInt32, s0)
        if sample_offset is not None:
            sample = sample + sample_offset
        u, v, lx, ly = camera_samples(pattern, spp, pixel, sample, seed_o, feats.lens,
                                      scene.desc.sampling.pixel_jitter)
        o, d = camera_rays(cam, feats, pixel % cam.width_u, pixel // cam.width_u, u, v, lx, ly)
        if integrator == "whitted":
            L = radiance(scene, feats, o, d, min_weight=min_weight)
            if feats.count_rays:
                L, nr = L
                rays += int(dr.sum(t.UInt64(nr))[0])
        else:
            rng = pcg(m * k, t.UInt64(pixel) * 0x2545F4914F6CDD1D + t.UInt64(seed_o),
                      t.UInt64(sample) * 2 + 0x9E3779B9)
            L = radiance_singlepath(scene, feats, o, d, rng)
        if k > 1:
            # One kernel for all three channels: block_sum evaluates its
            # input, and L[0], L[1], L[2] evaluated one by one were three
            # launches of the whole radiance kernel (each tracing every ray).
            dr.eval(L)
            L = t.Array3f(*(dr.block_sum(L[c], k) for c in range(3)))
        if m == n_pix:
            acc = acc + L
        else:
            # (p0 opaque: a literal compiled the pass anew for every pixel
            # chunk, 1344 kernels at pass_lanes=1 on a 32x21 image)
            dr.scatter_reduce(dr.ReduceOp.Add, acc, L,
                              dr.arange(t.UInt32, m) + dr.opaque(t.UInt32, p0))
        dr.eval(acc)
        ks.collect()
        if bar is not None:
            bar.update(m * k)
    return acc, len(passes), k_full, rays


def _to_image(cam, acc):
    """Tile-order pixel values (Array3f) -> (H, W, 3) TensorXf, evaluated."""
    t = T()
    _, inverse = tile_order(cam)
    acc = dr.gather(t.Array3f, acc, inverse)     # tile order -> row-major pixels
    tensor = t.TensorXf(dr.ravel(acc), shape=(cam.height, cam.width, 3))
    dr.eval(tensor)
    return tensor


def _display(x, mode, exposure):
    """Display values (Image.display, SCENE_FORMAT.md "Display") of linear
    Array3f x; exposure : a Python float or an opaque Float."""
    if mode != "physical":
        return dr.clip(x, 0.0, 1.0)
    y = dr.clip(x * exposure, 0.0, 1.0)
    return dr.select(y <= 0.0031308, 12.92 * y, 1.055 * dr.power(y, 1 / 2.4) - 0.055)


# _display with the mode bound, one function per mode (a frozen recording's
# key holds it: the same object for every render)
_DISPLAY = {m: (lambda x, exposure, m=m: _display(x, m, exposure))
            for m in ("binary", "phong", "physical")}


MAX_PROGRESSIVE_SPP = tol.DEFAULT_PROGRESSIVE_SPP     # max_spp when none is given
MIN_BATCHES = 4          # below this the batch variance is too noisy to stop on


def render_progressive(scene, time_budget=None, target_error=None, batch_spp=None, max_spp=None,
                       seed=None, pattern=None, features=None, progress=False,
                       pass_lanes=PASS_LANES, integrator="whitted", min_weight=None,
                       count_rays=False, edge_samples=None):
    # (integrator: as for render(), an object or a name)
    """Render in batches of `batch_spp` samples (None: BATCH_SPP, and a
    time-budget render of one chain that affords GROW_SPP samples per pixel
    at its first batch's rate goes on in batches of GROW_BATCH_SPP: less
    overhead a sample; thin cylinders 320x240 in the time of 64 stratified
    spp: RMSE 0.0050 in batches of 4, 0.0041 of 16, the fixed render
    0.0045) until `time_budget` seconds
    of rendering (compile time excluded) are spent, the estimated RMS error
    of the displayed image falls below `target_error`, or `max_spp` samples
    (default tolerances.DEFAULT_PROGRESSIVE_SPP, 65536) are taken — whichever comes first.

    pattern "stratified" (the default): the batches walk each pixel's Sobol
    sequence (sampling.sobol_2d, shifted per pixel), batch b taking its
    points b * batch_spp .., so however many batches run, their samples
    together are stratified as one render of that many samples would be
    (batches stratified each on their own, as before, gave 2.2x the error of
    a 64-spp stratified render in the same time: thin cylinders at 320x240).
    With target_error, two such sequences of independent shifts alternate
    (CHAINS): the image is their mean, and its error is estimated from
    their difference, RMS over pixels and channels of (A - B) / 2 on display
    values (unbiased for independent A and B of equal sample counts). With a
    time_budget alone one sequence runs (its error is that of one render of
    all its samples); ``estimated_error`` is then the batch estimate below,
    an upper estimate (the batches of one sequence are not independent:
    together they stratify better than independent batches would).
    pattern "random": every batch has its own seed (independent batches):
    the estimate is the standard error of each pixel's mean over batches
    (batch variance / number of batches) of the display values, RMS over
    pixels and channels. A deterministic pattern ("center") has no variance
    to estimate. ``image.stats["estimated_error"]``; "chains" says which.

    Every batch runs the same kernel (its seed and sample offset are opaque)
    and replays a dr.freeze recording where nothing is read back (no
    count_rays, no gradients). At least MIN_BATCHES batches are taken before
    the error can stop the render. A batch (with two chains, a pair) is
    started only if the time spent so far plus the median batch yet fits
    the budget (the slowest yet, as before, stopped renders on a shared
    machine at half the samples the budget held: one slow batch ruled).
    pattern "adaptive" (time_budget only): the first batch times the rate;
    where the budget affords tracer.renderer.adaptive.ADAPTIVE_MIN_SPP samples per
    pixel or more, the rest of it goes to adaptive rounds
    (adaptive.budget_sum: stats["adapted"]), otherwise the batches go on
    (stats["adaptive_fallback"] says why).
    edge_samples : the edge terms of a single-path render with gradients,
    as in :func:`render` (added once, after the last batch).
    """
    scene = as_scene(scene, "tracer.render_progressive")
    integrator, min_weight, edge_samples = integrators.resolve(
        integrator, min_weight, edge_samples, "tracer.render_progressive")
    check_llvm()
    t = T()
    if time_budget is None and target_error is None:
        raise ValueError("render_progressive needs time_budget or target_error")
    for name, v in (("time_budget", time_budget), ("target_error", target_error)):
        if v is not None:
            schema.check_arg(name, v)
    # (a progress bar's total: the samples of the spp asked for, or none: the
    # default cap's 65536 spp made a 0.5 s budget's bar say 0% and 50 minutes)
    bar_total = max_spp
    max_spp = MAX_PROGRESSIVE_SPP if max_spp is None else schema.check_arg("spp", max_spp)
    pattern = pattern or "stratified"
    pattern_asked = pattern
    if pattern == "center":
        raise ValueError('a progressive render needs random samples: pattern "center" gives '
                         'every batch the same image, so its error cannot be estimated; use '
                         '"stratified" or "random"')
    # pattern "adaptive": the first batch (uniform, as "stratified") times
    # the rate; where the budget affords ADAPTIVE_MIN_SPP samples per pixel
    # the rest of it goes to adaptive rounds, otherwise the batches go on
    adaptive_fallback, want_adaptive = None, pattern == "adaptive"
    if want_adaptive:
        pattern = "stratified"
        if target_error is not None:
            adaptive_fallback = ("a target error needs an estimate that holds: two Sobol chains "
                                 "of uniform samples (the adaptive rounds' is only a guide)")
        elif integrator != "whitted" or count_rays:
            adaptive_fallback = ('pattern "adaptive" drives the Whitted integrator (without '
                                 'count_rays): uniform samples')
        want_adaptive = adaptive_fallback is None
    chains = CHAINS if pattern != "random" and target_error is not None else 1
    # batch_spp None: batches of BATCH_SPP; a time-budget render of one chain
    # that affords GROW_SPP samples per pixel or more at the first batch's
    # rate goes on in batches of GROW_BATCH_SPP (a second kernel, once)
    grow = batch_spp is None and chains == 1 and pattern != "random" and time_budget is not None
    batch_spp = BATCH_SPP if batch_spp is None else schema.check_arg("batch_spp", batch_spp)
    if max_spp < batch_spp * chains:
        raise ValueError(f"spp (the most samples of a progressive render) must be at least "
                         f"batch_spp = {batch_spp}" + (f" x {chains} (a pair of batches, one "
                         "per chain: target_error)" if chains > 1 else "") + f", got {max_spp}")
    _, seed, pattern, feats = _resolve(scene, batch_spp, seed, pattern, features)
    _check_options(integrator, pass_lanes, min_weight, count_rays, edge_samples)
    gradients.check(scene, integrator)
    feats = feats.replace(count_rays=bool(count_rays))
    rays = 0 if count_rays else None
    cam = scene.camera
    n_pix = cam.width * cam.height
    mode, exposure = feats.mode, cam.exposure_h
    # a pixel's Sobol sequence: the adaptive pattern's sampler (tracer.renderer.adaptive)
    sampler = "random" if pattern == "random" else "adaptive"
    # Each batch replays a dr.freeze recording (frozen_call: its kernels
    # without tracing them again; the same image bit for bit) where nothing
    # is read back inside it: no ray count, no gradients.
    frozen = not count_rays and not launch.grad_enabled(launch.device_state(scene))
    exposure_o = dr.opaque(t.Float, exposure)

    def batch(k):
        def body(sc, seed_o, offset_o, exposure_o, total, dsum, sq):
            acc, _, _, _ = _sample_sum(sc, feats, sampler, k, seed_o, integrator,
                                       min_weight, pass_lanes, NoStats(), None, offset_o)
            return _add_batch(acc, k, mode, exposure_o, total, dsum, sq)
        return body
    with KernelStats() as ks:
        # opaque zeros, each channel its own array, as every later batch's
        # inputs are: dr.zeros is one literal, shared by the channels and the
        # sums (dr.eval leaves a literal as it is), so the second batch of each
        # size recorded its passes again (1200x800: 0.17 s and 0.21 s more
        # tracing and uncounted samples on a scene's first time-budget render)
        zeros = lambda: dr.opaque(t.Array3f, 0, n_pix)
        total = [zeros() for _ in range(chains)]   # per chain: sum of the samples (linear)
        taken = [0] * chains                       # per chain: samples per pixel
        sq, dsum = zeros(), zeros()                # sums of (squared) display batch means
        b, b_est, k = 0, 0, batch_spp              # batches; of them in dsum, sq; batch size
        bar = _progress(progress, None if bar_total is None else bar_total * n_pix)
        times, err, t0 = [], float("inf"), time.perf_counter()
        setup_s, first_recorded = 0.0, False       # batches that recorded (see below)
        uncharged = []
        # the samples of the batches that recorded at `rate` seconds a sample
        # per pixel, each at most the time it took
        charge = lambda rate: sum(min(s_rec, k_rec * rate) for s_rec, k_rec in uncharged)
        grown_times, first_times = [], []          # of the batches of each size
        # A batch's time from an earlier time-budget render of this scene
        # (the same kernel and size) decides at once what the first batch
        # would: where the budget affords GROW_SPP, batches of
        # GROW_BATCH_SPP from the start (a first batch of 4 was less
        # efficient: 8 spp of the refraction scene in the time of 16 stratified
        # spp), and pattern "adaptive" goes to the rounds with no batch spent.
        def to_rounds(left, planned, spp_seconds, **stats):
            """The rest of the budget to adaptive rounds planned for `planned` spp
            (spp_seconds: the uniform batches' seconds a sample per pixel)."""
            if bar is not None:
                bar.close()
            img = _render_adaptive(scene, feats, max_spp, seed, integrator, min_weight,
                                   pass_lanes, count_rays, progress,
                                   time_budget=max(left, 0.0), planned_spp=int(planned),
                                   spp_seconds=spp_seconds)
            img.stats.update(stats)
            # the whole call's kernels and time, the uniform batches before
            # the rounds included (the stats were the rounds' alone: a 0.1 s
            # budget's render said 0.075 s of wall time)
            ks.add_into(img.stats)
            keep_rates()
            return img
        rates = scene.__dict__.setdefault("_batch_seconds", {})
        rate_key = (feats, sampler, integrator, min_weight, pass_lanes, n_pix)

        def keep_rates():
            """The batches' times, for the scene's next time-budget render."""
            if grown_times:
                rates[(rate_key, GROW_BATCH_SPP)] = float(np.median(grown_times))
            if first_times:
                rates[(rate_key, batch_spp)] = float(np.median(first_times))
        known = [(kk, rates[(rate_key, kk)]) for kk in (GROW_BATCH_SPP, batch_spp)
                 if (rate_key, kk) in rates] if (grow or want_adaptive) else []
        if known:
            afford = known[0][0] * time_budget / max(known[0][1], 1e-9)
            if want_adaptive and afford >= ADAPTIVE_MIN_SPP:
                return to_rounds(time_budget, afford, known[0][1] / known[0][0],
                                 affordable_spp=afford)
            if want_adaptive:
                adaptive_fallback = _no_adapting(afford, ADAPTIVE_MIN_SPP)
            if grow and afford >= GROW_SPP and max_spp >= GROW_BATCH_SPP:
                k = GROW_BATCH_SPP
            grow = want_adaptive = False
        while sum(taken) + chains * k <= max_spp or \
                (k > batch_spp and sum(taken) + chains * batch_spp <= max_spp):
            if sum(taken) + chains * k > max_spp:
                k = batch_spp              # the last samples to max_spp in the first size
            spent = time.perf_counter() - t0 - ks.compile_s - setup_s
            if uncharged and not first_recorded:
                # the recorded batches' samples at the rate timed so far (charged
                # when a batch of their size is timed; uncounted, a first
                # render's 0.5 s budget ran 1.4 s at 1200x800)
                spent += charge(float(np.median(times)) / (chains * k))
            if time_budget is not None and b > 0 and spent + float(np.median(times)) > time_budget:
                break
            if target_error is not None and b >= MIN_BATCHES and err <= target_error:
                break
            tb = time.perf_counter()
            c0 = ks.compile_s
            recorded = False
            key = ("progressive batch", feats, k, sampler, integrator, min_weight, pass_lanes)
            for c in range(chains):
                if pattern == "random":
                    # one seed per batch (a 32-bit mix of the seed and the batch index)
                    seed_b = (seed * 0x9E3779B1 + (b + 1) * 0x85EBCA77) & 0xFFFFFFFF
                    offset = 0
                else:
                    # one seed per chain; the batch continues the chain's sequence
                    seed_b = (seed * 0x9E3779B1 + (c + 1) * 0x85EBCA77) & 0xFFFFFFFF
                    offset = taken[c]
                if frozen:
                    (total[c], dsum, sq), rec = frozen_call(
                        scene, key, batch(k), dr.opaque(t.UInt32, seed_b),
                        dr.opaque(t.UInt32, offset), exposure_o, total[c], dsum, sq)
                    recorded |= rec
                    if bar is not None:
                        bar.update(k * n_pix)
                else:
                    acc, _, _, nr = _sample_sum(scene, feats, sampler, k, seed_b,
                                                integrator, min_weight, pass_lanes, ks, bar,
                                                dr.opaque(t.UInt32, offset))
                    rays = rays + nr if count_rays else None
                    total[c], dsum, sq = _add_batch(acc, k, mode, exposure, total[c], dsum, sq)
                dr.eval(total[c], dsum, sq)
                ks.collect()
                taken[c] += k
                b += 1
                b_est += 1
            if target_error is not None:           # (else once, after the last batch)
                err = _progressive_error(total, taken, dsum, sq, b_est, mode, exposure_o)
            dr.sync_thread()
            took = time.perf_counter() - tb - (ks.compile_s - c0)
            if recorded:
                # a batch that recorded its passes traced them in Python once,
                # as compiling is done once: its recording is not counted
                # against the budget, nor its time as a batch's but for want
                # of any other; its samples are, once a batch of its size is
                # timed (uncharged: (seconds, samples per pixel); until then
                # at the rate timed so far, when a batch is to start), as the
                # adaptive rounds count theirs: counting its whole time free
                # let a newly loaded scene's 0.1 s budget run 0.18 s at
                # 160x120 (now 0.13 s, tracing the recordings included)
                setup_s += took
                uncharged.append((took, chains * k))
                if not times:
                    times.append(took)
                    first_recorded = True
                continue
            if first_recorded:
                times, first_recorded = [], False
            setup_s -= charge(took / (chains * k))
            uncharged = []
            times.append(took)
            if chains == 1 and time_budget is not None:
                (grown_times if k == GROW_BATCH_SPP else first_times).append(times[-1])
            if want_adaptive or grow:           # (at the first batch timed without recording)
                afford = k * time_budget / max(took, 1e-9)
                if want_adaptive and afford >= ADAPTIVE_MIN_SPP_FIRST:
                    left = time_budget - (time.perf_counter() - t0 - ks.compile_s - setup_s)
                    return to_rounds(left, k * left / took, took / k, first_batch_seconds=took,
                                     affordable_spp=afford)
                if want_adaptive:
                    adaptive_fallback = _no_adapting(afford, ADAPTIVE_MIN_SPP_FIRST, True)
                if grow and afford >= GROW_SPP:
                    # larger batches: less overhead per sample; the batch
                    # estimate restarts with them (batches of one size)
                    k, times, b_est = GROW_BATCH_SPP, [took * GROW_BATCH_SPP / k], 0
                    dsum, sq = zeros(), zeros()
                want_adaptive = grow = False
        if bar is not None:
            bar.close()
        keep_rates()
        if target_error is None:
            err = _progressive_error(total, taken, dsum, sq, b_est, mode, exposure_o)
        img_acc = (total[0] if chains == 1 else total[0] + total[1]) * \
            dr.opaque(t.Float, 1.0 / sum(taken))
        # the edge terms, as a fixed-spp render adds them (they do not depend on spp)
        edge_stats = _add_edge_term(scene, feats, integrator, seed, edge_samples, min_weight)
        if edge_stats is not None:
            dr.eval(img_acc)
            img_acc = dr.replace_grad(img_acc, img_acc + edge_stats.pop("term"))
        tensor = _to_image(cam, img_acc)
    stats = {"features": feats.names(), "mode": mode, "integrator": integrator,
             "edges": edge_stats, "spp": sum(taken), "pattern": pattern_asked, "seed": seed,
             "width": cam.width,
             "height": cam.height, "passes": b, "samples_per_pass": k, "batches": b,
             "chains": chains, "adaptive_fallback": adaptive_fallback,
             "adapted": False if pattern_asked == "adaptive" else None,
             "estimated_error": err if math.isfinite(err) else None, "time_budget": time_budget,
             "target_error": target_error, "rays": rays, "frozen": frozen,
             "frozen_fallback": None if frozen else
             ("count_rays reads the ray count back after each batch" if count_rays else
              "gradients are enabled on scene values (a frozen function cannot pass them on)"),
             **ks.as_dict()}
    img = Image(tensor, mode, exposure, stats)
    img.kernel_history = ks.history
    return img


CHAINS = 2               # a progressive render to a target error: two independent sequences


def _no_adapting(afford, least, first_call=False):
    why = ("tracer.renderer.adaptive.ADAPTIVE_MIN_SPP_FIRST: a scene's first time-budget "
           "render, whose uniform batches' samples the rounds would not keep"
           if first_call else "tracer.renderer.adaptive.ADAPTIVE_MIN_SPP")
    return (f"the budget affords about {afford:.1f} samples per pixel; adaptive sampling "
            f"pays from {least} on ({why}): uniform samples (each pixel's Sobol sequence "
            f"continued)")


BATCH_SPP = 4            # a progressive render's batches (batch_spp=None)
GROW_SPP = tol.PROGRESSIVE_GROW_SPP     # a time budget affording this many spp ..
GROW_BATCH_SPP = 16      # .. goes on in batches of this many (one chain: see render_progressive)


def _progressive_error(total, taken, dsum, sq, b_est, mode, exposure):
    """The estimated error (see render_progressive): with two chains their
    difference, with one the batch estimate over the b_est batches of one
    size in dsum, sq (inf before 2 of them)."""
    if len(total) == 2:
        return _chain_error(total, taken, mode, exposure)
    return _estimated_error(dsum, sq, b_est) if b_est >= 2 else float("inf")


def _chain_error(total, taken, mode, exposure):
    """RMS over pixels and channels of (A - B) / 2, A and B the display
    values of the two chains' means (sample sums `total` of `taken` samples
    each): the RMS error of the display value of their mean, for
    independent chains of equal sample counts."""
    t = T()
    mean = [x * dr.opaque(t.Float, 1.0 / n) for x, n in zip(total, taken)]
    d = _display(mean[0], mode, exposure) - _display(mean[1], mode, exposure)
    ms = dr.mean(d.x * d.x + d.y * d.y + d.z * d.z, axis=None) * (1.0 / 12.0)
    return float(dr.sqrt(ms)[0])


def _add_batch(acc, batch_spp, mode, exposure, total, dsum, sq):
    """A batch's sample sum `acc` added into the progressive sums: into
    `total`, and its mean's display value and square into `dsum` and `sq`."""
    disp = _display(acc * (1.0 / batch_spp), mode, exposure)
    return total + acc, dsum + disp, sq + disp * disp


def _estimated_error(dsum, sq, b):
    """RMS over pixels and channels of the standard error of the pixel mean
    of display values, from b batches: var_batch / b, var_batch the unbiased
    variance of the batch means."""
    t = T()
    inv_b = dr.opaque(t.Float, 1.0 / b)              # opaque: no kernel per batch count
    mean = dsum * inv_b
    var = dr.maximum(sq * inv_b - mean * mean, 0.0) * dr.opaque(t.Float, b / (b - 1))
    ms = dr.mean(var.x + var.y + var.z, axis=None) * dr.opaque(t.Float, 1.0 / (3 * b))
    return float(dr.sqrt(ms)[0])


def _progress(enabled, total):
    if not enabled:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="sample", unit_scale=True, desc="render", smoothing=0.1)


def _centre_rays(scene):
    t = T()
    cam = scene.camera
    n_pix = cam.width * cam.height
    k = dr.arange(t.UInt32, n_pix)
    h = dr.full(t.Float, 0.5, n_pix)
    return pinhole_rays(cam, k % cam.width_u, k // cam.width_u, h, h)


def primary_rays(scene):
    """The rays render_aov traces (one per pixel centre, pinhole, row-major):
    (o, d) as (H*W, 3) float32 numpy arrays."""
    scene = as_scene(scene, "tracer.primary_rays")
    o, d = _centre_rays(scene)
    dr.eval(o, d)
    o_w = np.stack([np.asarray(c.numpy(), dtype=np.float64) for c in o], axis=1) + scene.origin
    return (o_w.astype(np.float32),
            np.stack([np.asarray(c.numpy()) for c in d], axis=1).astype(np.float32))


def save_aov(name_or_array, path, scene=None, name=None):
    """Write an AOV to `path` (tracer.image.write_aov says how each is written).

    name_or_array : an AOV name ("depth", "normal", "uv", "position",
    "shape"), rendered from `scene` by :func:`render_aov`; or an array
    render_aov returned, (H, W, 1) or (H, W, 3), with its AOV `name`.
    ValueError for a wrong AOV, array shape or extension (checked before
    rendering). Returns the path."""
    from ..image import AOV_EXTENSIONS, check_output_path, write_aov
    if not isinstance(name_or_array, str):
        return write_aov(name_or_array, path, name)
    if name is not None and name != name_or_array:
        raise ValueError(f"name {name!r} contradicts the AOV {name_or_array!r} to render")
    name = name_or_array
    if name not in AOV_EXTENSIONS:
        raise ValueError(f"unknown AOV {name!r}; valid: {', '.join(AOV_EXTENSIONS)}")
    if scene is None:
        raise ValueError(f"save_aov({name!r}, ...) renders the AOV and needs scene=")
    check_output_path(path, AOV_EXTENSIONS[name], f"{name} AOV")
    return write_aov(render_aov(scene, name), path, name)


def render_aov(scene, name, features=None):
    """Primary-hit AOV `name` (see tracer.integrators.aov) as an (H, W, C) numpy array.

    One ray per pixel centre. depth and shape have C = 1, the others C = 3.
    """
    scene = as_scene(scene, "tracer.render_aov")
    check_llvm()
    cam = scene.camera
    o, d = _centre_rays(scene)
    ch, valid = primary_aov(scene, features or scene.features, o, d, name)
    dr.eval(ch, valid)
    out = np.stack([np.asarray(c.numpy()) for c in ch], axis=-1).reshape(cam.height, cam.width, len(ch))
    if name == "position":
        # device positions are camera-relative: back to world coordinates,
        # in float64 (a float32 sum would lose what camera-relative kept)
        hit = np.asarray(valid.numpy()).reshape(cam.height, cam.width, 1)
        out = np.where(hit, out.astype(np.float64) + scene.origin, 0.0)
    return out
