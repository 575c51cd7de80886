"""Adaptive supersampling (Whitted 1980: more rays only where neighbouring
samples disagree): ``render(scene, spp=N, pattern="adaptive")``.

A first pass traces k samples in every pixel (samples_per_round). The pixel's
estimated error is the standard error of its mean display value from the
spread of its own samples (and its 3x3 neighbourhood's: Whitted's
criterion). The remaining budget, (N - k) samples per pixel on average,
goes out in ROUNDS rounds: each round gives k more
samples to the pixels with the largest estimated
error, traced as a compacted list of pixel indices. A pixel's samples are
the points of its own (digitally shifted) Sobol sequence, taken in order,
so however many rounds it gets they stay stratified. Every round, the first
included, runs the same kernel: the list's length is not part of the kernel
and the seed is opaque. The image is the per-pixel mean of all its samples;
``stats["spp"]`` is the average samples per pixel, ``stats["max_spp"]`` the
most any pixel got, ``stats["estimated_error"]`` the RMS of the per-pixel
estimates (from within-pixel spread, so it ranks pixels well but is only a
guide to the image's error; render_progressive's batch estimate is the
calibrated one).
"""
import time

import drjit as dr
import numpy as np

from . import launch
from .. import tolerances as tol
from ..camera import camera_rays
from ..integrators.whitted import radiance
from ..sampling import camera_samples
from ..scene.upload import device_array
from ..types import T

FIRST_SPP = tol.ADAPTIVE_FIRST_SPP   # the fewest samples a pixel gets (spp must be at least this)
# Rounds the remaining budget is split into. The rounds replay a recorded
# pass, but each still costs its host work (the error estimate read back,
# the selection: 1-6 ms) and, with fewer samples per round, less coherent
# lanes: 4 rounds instead of 8 (paired, 320x240, wall time): thin cylinders
# 16 spp 0.0095 in 0.084 s (8 rounds: 0.0089 in 0.127 s; stratified 24
# 0.0095 in 0.078 s), 64 spp 0.0023 in 0.239 s (0.0024 in 0.295 s;
# stratified 96 0.0034 in 0.248 s); refraction 64 spp 0.0005 in 0.41 s
# (0.51 s; stratified 64 0.0006 in 0.36 s, 96 0.0005 in 0.56 s). 2 rounds
# lost the thin cylinders' 64 spp (0.0033). With the floor of contrast 0.1
# (_pixel_error) 4 rounds still did best, RMSE at 16 spp with 2/4/6/8 rounds
# at 320x240 in about the same time: refraction 0.0012/0.0008/0.0011/0.0009,
# thin cylinders 0.0095/0.0066/0.0087/0.0072, the chair 0.0017/0.0012/
# 0.0015/0.0013 (at 64 spp alike; 6 rounds start from k = 4 samples at 16 spp).
ROUNDS = 4


def samples_per_round(spp):
    """k: the first pass gives every pixel k samples, each round k more to
    the selected pixels. The smallest power-of-two multiple of FIRST_SPP
    with k + ROUNDS k / 2 >= spp (the budget is spent with at most half the
    pixels refined per round); one block size, hence one kernel, for the
    whole render."""
    k = FIRST_SPP
    while k + ROUNDS * k // 2 < spp:
        k *= 2
    return k


def adaptive_sum(scene, feats, spp, seed, min_weight, pass_lanes, ks, bar, display):
    """Per-pixel (sum of samples : Array3f, sample count : numpy (n_pix,),
    per-pixel standard error : numpy (n_pix,)), row-major pixels.
    display : (linear Array3f, exposure) -> display values (render._display
    with the mode bound; the exposure is passed opaque, so a recording
    follows a change of it)."""
    st = _State(scene)
    k = samples_per_round(spp)
    st.trace(feats, st.order_np, k, seed, min_weight, pass_lanes, display, ks, bar)
    st.refine(feats, k, (spp - k) * st.n_pix, ROUNDS, seed, min_weight, pass_lanes, display,
              ks, bar)
    return st.S, st.count, st.error().astype(np.float64)


# A time-budget render with pattern "adaptive" adapts only where the budget
# affords at least this many samples per pixel (at the rate of its first
# uniform batch): below it, uniform samples (each pixel's Sobol sequence
# continued: render_progressive) gave as small an error in the same wall
# time. Measured (examples/bench/bench_adaptive.py's scenes, single runs,
# 320x240, docs/scenes.md): in the time of 16, 32, 64 and 128 stratified spp
# adaptive had 0.55-0.85x the uniform batches' RMSE on the refraction
# scene, the chair, the thin cylinders and the showcase, at 640x480 in the
# time of 16 it was level on the thin cylinders; in the time of 4 and 8 the
# two were level (0.98-1.02x). (It was 128 while the error floor assumed a
# missed feature of full contrast: the rounds then allocated uniformly.)
ADAPTIVE_MIN_SPP = tol.ADAPTIVE_MIN_SPP
# The same, for a scene object's first time-budget render (no batch rate
# measured before: render_progressive times its uniform batches first). Its
# rounds do not keep those batches' samples, which the budget counts (the
# recording batch's too, less its tracing), so it adapts from 3x the
# samples. On newly loaded scenes at 320x240 (medians of 3, RMSE adaptive vs
# the uniform batches in the same budget), adapting from 16: in the time of
# stratified 32 spp the rounds lost on the refraction scene, the chair, the
# thin cylinders and the showcase (1.0-2.3x), in that of 64 they won on all
# four (0.79-0.87x); the first batch's rate afforded 28-31 spp at 32.
ADAPTIVE_MIN_SPP_FIRST = 3 * tol.ADAPTIVE_MIN_SPP


def budget_sum(scene, feats, time_budget, spp, max_spp, seed, min_weight, pass_lanes, ks, bar,
               display, spp_seconds=None):
    """pattern "adaptive" to a time budget: :func:`adaptive_sum` planned for
    `spp` samples per pixel (what the budget affords at the uniform rate,
    render_progressive measures it), whose rounds run while the slowest
    round yet still fits the budget (compile time excluded), and go on
    refining past the plan while time is left (at most max_spp samples in
    a pixel). Returns (S, count, per-pixel error).

    A pass that records its dr.freeze recording (the first of a scene
    object, a round of a new width) traces the Whitted kernel in Python
    once, as compiling is done once: its recording is not counted against
    the budget, as render_progressive does not count its recording batch
    (it was: on a newly loaded scene the recording took most of a 0.05 s
    budget, and the render ended at its first pass's 4 spp where the
    uniform batches got 20), but its samples are, at the uniform batches'
    rate spp_seconds (seconds per sample per pixel over the image): not
    counting the whole pass, a first pass of 128 spp, let a 0.3 s budget
    run 0.61 s."""
    st = _State(scene, spp_seconds)
    t0, c0 = time.perf_counter(), ks.compile_s
    deadline = (t0, time_budget, c0)
    k = samples_per_round(spp)
    st.trace(feats, st.order_np, k, seed, min_weight, pass_lanes, display, ks, bar)
    dr.sync_thread()
    first = time.perf_counter() - t0 - (ks.compile_s - c0) - st.setup_s
    budget = max(spp - k, k) * st.n_pix
    # a round's time, until one is measured: the first pass's, for its share of pixels
    guess = first * min(1.0, budget / (ROUNDS * k) / st.n_pix)
    st.refine(feats, k, budget, ROUNDS, seed, min_weight, pass_lanes, display, ks, bar,
              deadline=deadline, slowest=guess, max_spp=max_spp)
    return st.S, st.count, st.error().astype(np.float64)


class _State:
    """The running sums of an adaptive render: S (linear), D (display) and
    Q (squared display) per pixel (Array3f, row-major), the sample counts
    (numpy, and on the device as N, a Float), each pixel's estimated error
    E (Float, updated with the sums, :func:`_trace`) and the tile order."""

    def __init__(self, scene, spp_seconds=None):
        t = T()
        self.scene = scene
        cam = scene.camera
        self.width, self.height = cam.width, cam.height
        self.n_pix = n_pix = cam.width * cam.height
        order, _ = launch.tile_order(cam)
        # what the rounds' recordings read (the scene does not change during a render)
        self.state = launch.device_state(scene)
        self.frozen = not launch.grad_enabled(self.state)
        self.order_np = np.asarray(order.numpy(), dtype=np.uint32)
        self.S = dr.zeros(t.Array3f, n_pix)              # sum of linear samples
        self.D = dr.zeros(t.Array3f, n_pix)              # sum of display values
        self.Q = dr.zeros(t.Array3f, n_pix)              # sum of squared display values
        self.N = dr.zeros(t.Float, n_pix)                # samples (as count)
        self.E = dr.zeros(t.Float, n_pix)                # estimated error (_pixel_error)
        self.count = np.zeros(n_pix, dtype=np.int64)
        self.setup_s = 0.0     # seconds of recording, not of sampling (budget_sum)
        self.spp_seconds = spp_seconds  # the uniform rate: seconds a sample per pixel (budget_sum)

    def trace(self, feats, pixels, k, seed, min_weight, pass_lanes, display, ks, bar, width=None):
        """k more samples of `pixels` (tile order) into the sums. Returns
        whether a pass recorded its recording (its tracing then went to
        setup_s)."""
        sums = (self.S, self.D, self.Q, self.N, self.E)
        tb, cb = time.perf_counter(), ks.compile_s
        (self.S, self.D, self.Q, self.N, self.E), recorded = _trace(
            self.scene, feats, pixels, self.count[pixels], k, seed, min_weight, pass_lanes, sums,
            display, ks, self.state, self.frozen, width=width or len(pixels))
        if recorded:           # (its recording: the pass less its samples at the uniform rate)
            dr.sync_thread()
            took = time.perf_counter() - tb - (ks.compile_s - cb)
            work = (self.spp_seconds or 0.0) * k * len(pixels) / self.n_pix
            self.setup_s += max(0.0, took - work)
        self.count[pixels] += k
        if bar is not None:
            bar.update(len(pixels) * k)
        ks.collect()          # (after the host work above: the kernels run meanwhile)
        return recorded

    def error(self):
        """Each pixel's estimated error, :func:`_pixel_error` (numpy, the
        variant's precision: the selection sorts and compares it as it is,
        float32 twice as fast)."""
        return np.asarray(self.E.numpy())

    def refine(self, feats, k, budget, rounds, seed, min_weight, pass_lanes, display, ks, bar,
               deadline=None, slowest=0.0, max_spp=None):
        """Rounds of k more samples to the pixels of largest estimated error,
        `budget` samples in all over `rounds` rounds (each refines budget //
        (rounds left * k) pixels); with a deadline (t0, seconds, compile
        seconds at t0) a round starts only if the slowest round yet still
        fits (:func:`_fits`), and rounds of the same size go on after the
        planned ones while one fits (no pixel past max_spp samples)."""
        # The rounds refine budget // (rounds left * k) pixels each, which
        # differs by one pixel at most from round to round: their pixel
        # lists are padded to one width (`pad`), so every round replays one
        # recording (tracer.renderer.launch.frozen_call; a list of another width
        # made Dr.Jit record the pass again).
        # A round that would refine no pixel passes its share on to the next
        # and the last round takes the nearest whole number of pixels to what
        # is left: a small image spends its budget (a 1x1 image at 16 spp
        # stopped at its first pass's 8 samples; a time budget's rounds past
        # the plan refined pad - 1 = 0 pixels of it and ended at once).
        n_pix = self.n_pix
        pad = min(n_pix, budget // (rounds * k) + 1)
        r = 0
        while True:
            r += 1
            if r < rounds:
                m = min(n_pix, budget // ((rounds - r + 1) * k))
                if m <= 0:
                    continue
            elif r == rounds:
                m = min(n_pix, (budget + k // 2) // k)
            elif deadline is None:
                break
            else:                          # past the plan, while time is left
                m = max(pad - 1, 1)
            if m <= 0 or (deadline is not None and not _fits(deadline, slowest, ks,
                                                             self.setup_s)):
                break
            if max_spp is not None:        # only pixels that may take k more samples
                m = min(m, np.count_nonzero(self.count + k <= max_spp))
                if m == 0:
                    break
            # Whitted's criterion: neighbouring samples disagree. A pixel's own
            # spread misses a thin object that none of its samples hit, so each
            # pixel takes the largest estimate of its 3x3 neighbourhood.
            tb, cb = time.perf_counter(), ks.compile_s
            err = _dilate(self.error(), self.width, self.height)
            if max_spp is not None:
                err[self.count + k > max_spp] = -1.0       # full: never chosen
            chosen = _largest(err, m)
            # in tile order (coherent lanes)
            pixels = self.order_np[np.flatnonzero(chosen[self.order_np])]
            budget -= len(pixels) * k
            recorded = self.trace(feats, pixels, k, seed, min_weight, pass_lanes, display, ks,
                                  bar, max(pad, len(pixels)))
            if deadline is not None:
                dr.sync_thread()
                if not recorded:           # (a round that recorded: not a round's time)
                    slowest = max(slowest, time.perf_counter() - tb - (ks.compile_s - cb))


def _largest(err, m):
    """Boolean mask of the m largest errors; among equal errors at the
    threshold, the lowest pixel indices. The m-th largest comes from a sort
    of the values: numpy's partition (and argpartition) slow down
    tenfold where many pixels share a value, as the floor values of flat
    pixels do (76,800 values, 70% equal: partition 2.9 ms, argpartition
    5.2 ms, sort 0.28 ms; all distinct: sort 0.6 ms; 307,200: 1.2 and 3.0 ms)."""
    n = len(err)
    if m >= n:
        return np.ones(n, dtype=bool)
    thr = np.sort(err)[n - m]
    chosen = err > thr
    tied = np.flatnonzero(err == thr)
    chosen[tied[:m - np.count_nonzero(chosen)]] = True
    return chosen


def _fits(deadline, slowest, ks, setup_s=0.0):
    """Whether one more round of `slowest` seconds fits the deadline
    (t0, budget, compile seconds at t0): the compile time since t0 and the
    setup_s seconds of passes that recorded are not counted."""
    t0, budget, c0 = deadline
    return time.perf_counter() - t0 - (ks.compile_s - c0) - setup_s + slowest <= budget


def _dilate(err, width, height):
    """3x3 maximum filter of the (height, width) error image (the border
    repeated), flattened: a maximum over each row's neighbours, then over
    each column's (the same maxima as the nine shifted images, in four
    passes: 640x480 5.0 -> ~1.5 ms a round)."""
    e = err.reshape(height, width)
    h = e.copy()
    np.maximum(h[:, 1:], e[:, :-1], out=h[:, 1:])
    np.maximum(h[:, :-1], e[:, 1:], out=h[:, :-1])
    v = h.copy()
    np.maximum(v[1:], h[:-1], out=v[1:])
    np.maximum(v[:-1], h[1:], out=v[:-1])
    return v.reshape(-1)


def _pixel_error(D, Q, n):
    """Standard error of each pixel's mean display value from its sums D and
    Q (Array3f) of n samples (Float), mean over channels of the variance:
    sqrt(var / n) with the unbiased sample variance (Float)."""
    d, q = D / n, Q / n
    v = dr.maximum(q - d * d, 0.0)
    var = (v.x + v.y + v.z) * (1.0 / 3.0) * n / dr.maximum(n - 1, 1)
    # n samples that all agree do not prove the pixel flat: something of
    # contrast c covering 1/(n+2) of it (Laplace's rule of succession)
    # would most likely have been missed. That floor keeps every pixel in
    # the running, with less weight the more samples it has. At full
    # contrast (c = 1) the floor, 0.37 at 4 samples, was above the spread
    # of nearly every pixel with an edge in it, so every pixel's estimate
    # sat at its floor and the rounds refined the pixels in turn (a
    # uniform allocation plus the rounds' cost); c = 0.1 ranks the pixels
    # by their spread and keeps flat ones last (bench_adaptive.py, 320x240,
    # RMSE at 16 spp, c = 1 -> 0.1: refraction 0.0017 -> 0.0008, the chair
    # 0.0023 -> 0.0012, the showcase 0.0039 -> 0.0022, thin cylinders
    # 0.0095 -> 0.0066; c = 0.17 did as well or slightly worse).
    p = 1.0 / (n + 2)
    c2 = tol.ADAPTIVE_FLOOR_CONTRAST ** 2
    return dr.sqrt(dr.maximum(var, c2 * p * (1 - p)) / n)


def _trace(scene, feats, pixels, first, k, seed, min_weight, pass_lanes, sums, display, ks,
           state, frozen, width=None):
    """Samples first .. first + k - 1 (numpy, per pixel) of the pixels
    `pixels` (numpy uint32, unique): the pixel's own Sobol sequence
    (sampling.sobol_2d), so its samples stay stratified however many rounds
    it gets; added into the sums (S, D, Q, N, E: _State's), each pixel's
    error E computed anew from its new sums, in the same kernel (a kernel
    over every pixel and an upload of the counts a round before); in passes
    of at most pass_lanes lanes. Returns (the new sums, their kernels
    launched, not waited for; whether a pass recorded its recording).

    display : (linear Array3f, exposure) -> display values. Each pass
    replays one dr.freeze recording (launch.frozen_call: a round costs its
    kernel and a few ms, not the tracing of the Whitted kernel in Python)
    unless the scene's values carry gradients; the same image bit for bit
    either way. width : the pixel list is padded to this many entries (the
    last pixel repeated; its padded lanes are traced but not added), so
    that lists of nearly the same length replay one recording. state :
    launch.device_state(scene); frozen : whether the passes replay a
    recording (no gradients on the scene: not launch.grad_enabled(state)),
    both kept by the caller for the whole render."""
    t = T()
    cam = scene.camera
    seed_o = dr.opaque(t.UInt32, seed)
    exposure_o = dr.opaque(t.Float, cam.exposure_h)
    step = max(1, pass_lanes // k)
    n = len(pixels)
    if width is not None and width > n and width <= step:
        pixels = np.concatenate([pixels, np.full(width - n, pixels[-1], dtype=pixels.dtype)])
        first = np.concatenate([first, np.full(width - n, first[-1], dtype=first.dtype)])
    body = _pass_body(feats, k, min_weight, display)
    recorded = False
    for p0 in range(0, len(pixels), step):
        # (aligned uploads: a wrapped buffer's alignment is part of a
        # recording's key, and varied with where numpy allocated it, so
        # rounds were recorded anew at random; see upload.device_array)
        pix = device_array(t.UInt32, pixels[p0:p0 + step])
        base = device_array(t.UInt32, first[p0:p0 + step])
        args = (pix, base, seed_o, exposure_o)
        if frozen:
            out, rec = launch.frozen_call(scene, ("adaptive pass", feats, k, min_weight, display),
                                          body, *args, state=state)
            recorded |= rec
        else:
            out = body(scene, *args)
        # into the sums of the pixels counted (not the padding): the pixels
        # are unique, so a gather, an add and a scatter give scatter_reduce's
        # sums bit for bit (S[p] + x)
        # (the count and k opaque: a literal compiled this small kernel anew
        # for every image size, round size and k)
        m = dr.width(pix)
        counted = dr.arange(t.UInt32, m) < dr.opaque(t.UInt32, max(0, min(step, n - p0)))
        S, D, Q, N, E = sums
        new = []
        for i, acc in enumerate((S, D, Q)):
            x = dr.gather(t.Array3f, acc, pix, counted) + out[i]
            dr.scatter(acc, x, pix, counted)
            new.append(x)
        n_new = dr.gather(t.Float, N, pix, counted) + dr.opaque(t.Float, k)
        dr.scatter(N, n_new, pix, counted)
        dr.scatter(E, _pixel_error(new[1], new[2], n_new), pix, counted)
        dr.eval(S, D, Q, N, E)
        sums = (S, D, Q, N, E)
    return sums, recorded


def _pass_body(feats, k, min_weight, display):
    """One pass of :func:`_trace`: (scene, pixels, first samples, seed,
    exposure) -> the sums over each pixel's k samples of the linear values,
    display values and their squares (three Array3f, one entry per pixel).
    It reads nothing back, and carries no image-sized state: the running
    sums outside it made Dr.Jit record it anew whenever they came from
    another recording."""
    def body(sc, pix, base, seed_o, exposure_o):
        t = T()
        cam = sc.camera
        m = dr.width(pix)
        lane = dr.arange(t.UInt32, m * k)
        pixel = dr.gather(t.UInt32, pix, lane // k)
        sample = dr.gather(t.UInt32, base, lane // k) + lane % k
        u, v, lx, ly = camera_samples("adaptive", k, pixel, sample, seed_o, feats.lens,
                                      sc.desc.sampling.pixel_jitter)
        o, d = camera_rays(cam, feats, pixel % cam.width_u, pixel // cam.width_u, u, v, lx, ly)
        L = radiance(sc, feats, o, d, min_weight=min_weight)
        disp = display(L, exposure_o)
        xs = (L, disp, disp * disp)
        dr.eval(xs)     # one kernel: block_sum of each channel alone re-ran the radiance kernel
        return tuple(t.Array3f(*(dr.block_sum(x[c], k) for c in range(3))) for x in xs)
    return body
