"""Adaptive supersampling (tracer.renderer.adaptive, pattern="adaptive")."""
import time

import drjit as dr
import numpy as np
import pytest

import tracer
from tracer.renderer.adaptive import samples_per_round

from conftest import SCENES, mat, scene_dict


@pytest.fixture(scope="module")
def thin_scene():
    """Binary mode, 40 thin cylinders (radius 0.005-0.03, a few pixels at
    most): edge-heavy, where samples disagree only near silhouettes."""
    rng = np.random.default_rng(5)
    shapes = []
    for _ in range(40):
        c = rng.uniform(-1.5, 1.5, 3)
        c[2] = rng.uniform(0, 2)
        shapes.append({"type": "cylinder", "center": c.tolist(), "axis": rng.normal(size=3).tolist(),
                       "radius": float(rng.uniform(0.005, 0.03)),
                       "height": float(rng.uniform(0.3, 1.0)), "material": mat()})
    s = tracer.scene_from_dict(scene_dict(shapes, mode="binary", width=96, height=72,
                                          position=(0, 0, -4)))
    ref = tracer.render(s, spp=1024, pattern="stratified", seed=7).display()
    return s, ref


def rmse(im, ref):
    return float(np.sqrt(np.mean((im.display() - ref) ** 2)))


@pytest.mark.parametrize("spp", [16, 64])
def test01_adaptive_beats_stratified_at_equal_samples(thin_scene, spp):
    """The same average number of samples, spent where neighbouring samples
    disagree, gives a smaller error than uniform stratification (measured
    here: 16 spp 0.017 vs 0.024, 64 spp ~0.005 vs 0.008); catches a
    selection that ignores the error (it would tie) or loses samples."""
    s, ref = thin_scene
    a = tracer.render(s, spp=spp, pattern="adaptive", seed=1)
    b = tracer.render(s, spp=spp, pattern="stratified", seed=1)
    assert rmse(a, ref) < 0.85 * rmse(b, ref), (rmse(a, ref), rmse(b, ref))
    assert abs(a.stats["spp"] - spp) <= 0.05 * spp            # the budget is spent
    assert a.stats["max_spp"] > 2 * spp                        # unevenly


def test02_one_kernel_for_every_round(thin_scene):
    """The rounds reuse one kernel: a second render compiles nothing, and
    the 5 passes of one render ran at most two tracing kernels (the first
    pass over every pixel traces enough rays for the traversal to take its
    persistent schedule, tracer.accel.traverse.PERSISTENT_MIN, the rounds
    fewer: 96x72 at k = 16; the other kernels are the small error and
    division ones)."""
    s, _ = thin_scene
    tracer.render(s, spp=32, pattern="adaptive", seed=2)
    im = tracer.render(s, spp=32, pattern="adaptive", seed=3)
    assert im.stats["kernels_compiled"] == 0
    big = [k for k in im.kernel_history if k.get("operation_count", 0) > 500]
    assert 1 <= len(big) <= 2, [k.get("operation_count") for k in im.kernel_history]


def test03_flat_image_stays_near_the_floor():
    """A scene whose pixels all agree (nothing in view) gets its budget
    spread out, never NaN, and the background exactly."""
    s = tracer.scene_from_dict(scene_dict([], background=(0.2, 0.3, 0.4), width=16, height=12))
    im = tracer.render(s, spp=16, pattern="adaptive")
    np.testing.assert_allclose(im.numpy(), np.broadcast_to([0.2, 0.3, 0.4], (12, 16, 3)), rtol=1e-6)
    assert np.isfinite(im.stats["estimated_error"])


def test04_samples_per_round_and_bad_options():
    assert [samples_per_round(n) for n in (4, 12, 13, 16, 64, 1024)] == [4, 4, 8, 8, 32, 512]
    s = tracer.scene_from_dict(scene_dict([], width=8, height=8))
    with pytest.raises(ValueError, match="adaptive"):
        tracer.render(s, spp=2, pattern="adaptive")
    with pytest.raises(ValueError, match="adaptive"):
        tracer.render(s, spp=16, pattern="adaptive", integrator="singlepath")


def test05_scene_file_adaptive_needs_four_samples():
    from tracer.renderer.adaptive import FIRST_SPP
    from tracer import tolerances
    assert FIRST_SPP == tolerances.ADAPTIVE_FIRST_SPP == 4     # the schema's rule (spp=2 fails below)
    data = scene_dict([], width=8, height=8)
    data["sampling"] = {"spp": 2, "pattern": "adaptive"}
    with pytest.raises(tracer.SceneError, match=r"sampling\.spp.*adaptive"):
        tracer.scene_from_dict(data)
    data["sampling"] = {"spp": 8, "pattern": "adaptive"}
    assert tracer.render(tracer.scene_from_dict(data)).stats["pattern"] == "adaptive"


def test09_rounds_replay_one_recording_with_the_plain_image(thin_scene, monkeypatch):
    """Every round's pass replays a dr.freeze recording: later renders
    record nothing new, and the image is the one traced in Python without a
    recording, bit for bit (the padded entries are not added)."""
    import importlib
    launch = importlib.import_module("tracer.renderer.launch")
    s, _ = thin_scene
    s.__dict__.pop("_frozen_renders", None)
    first = tracer.render(s, spp=16, pattern="adaptive", seed=3).numpy()
    rec = [f.n_recordings for f in s._frozen_renders.values()]
    again = tracer.render(s, spp=16, pattern="adaptive", seed=3).numpy()
    third = tracer.render(s, spp=16, pattern="adaptive", seed=4).numpy()     # a new seed: opaque
    # one recording for the first round (as wide as the image), one for the
    # rest (padded to one width), none after (a numpy buffer's alignment in
    # the key made rounds record anew at random)
    assert rec == [1, 1]
    assert [f.n_recordings for f in s._frozen_renders.values()] == [1, 1]
    monkeypatch.setattr(launch, "grad_enabled", lambda state: True)   # no recording
    plain = tracer.render(s, spp=16, pattern="adaptive", seed=3).numpy()
    assert np.array_equal(first, plain) and np.array_equal(again, plain)
    assert not np.array_equal(third, plain)


@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (5, 1), (7, 3), (48, 32)])
def test10_dilation_is_the_3x3_maximum_with_the_border_repeated(shape):
    from tracer.renderer.adaptive import _dilate
    w, h = shape
    e = np.random.default_rng(w * 100 + h).random(w * h)
    p = np.pad(e.reshape(h, w), 1, mode="edge")
    brute = np.max([p[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)], axis=0)
    assert np.array_equal(_dilate(e, w, h), brute.reshape(-1))


@pytest.mark.parametrize("values", [0, 3, 1000])
def test11_the_largest_errors_are_chosen_ties_by_the_lowest_pixel(values):
    """The rounds refine the m pixels of largest error; among equal errors
    (the floor of flat pixels: many) the lowest pixel indices. Against a
    stable sort, for few and many distinct values and every m."""
    from tracer.renderer.adaptive import _largest
    rng = np.random.default_rng(values)
    n = 500
    e = rng.integers(0, values, n) * 0.25 if values else np.full(n, 0.5)
    e[rng.integers(0, n, 20)] = -1.0              # full pixels (never chosen before others)
    for m in (1, 7, 250, 499, 500, 600):
        want = np.zeros(n, dtype=bool)
        want[np.argsort(-e, kind="stable")[:m]] = True
        got = _largest(e, m)
        assert got.dtype == bool and np.count_nonzero(got) == min(m, n)
        assert np.array_equal(got, want), m


def test12_each_pixels_error_travels_with_its_sums(thin_scene, monkeypatch):
    """The error a round selects by is updated in the kernel that adds the
    traced pixels' new samples: after a render it equals the error computed
    afresh from every pixel's sums and count, bit for bit, and the device's
    counts the host's; catches a pixel whose sums changed and whose error
    did not (a padded entry, a stale one) or a count counted twice."""
    import importlib
    A = importlib.import_module("tracer.renderer.adaptive")
    states = []

    class Kept(A._State):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            states.append(self)
    monkeypatch.setattr(A, "_State", Kept)
    s, _ = thin_scene
    im = tracer.render(s, spp=24, pattern="adaptive", seed=5)
    (st,) = states
    assert np.array_equal(st.N.numpy(), st.count.astype(np.float32))
    assert st.count.max() > st.count.min()                   # rounds refined some pixels
    fresh = A._pixel_error(st.D, st.Q, dr.detach(type(st.N)(st.count.astype(np.float32))))
    assert np.array_equal(st.error(), fresh.numpy())
    assert im.stats["estimated_error"] == float(np.sqrt(np.mean(st.error().astype(np.float64) ** 2)))


def test13_smooth_shading_ranks_pixels_by_their_spread():
    """Phong shading with glass (scenes/07_refraction.json): the pixels'
    spreads differ by orders of magnitude, and the rounds follow them.
    With a floor of full contrast (tolerances.ADAPTIVE_FLOOR_CONTRAST = 1)
    every pixel's estimate sat at the floor, the rounds refined the pixels
    in turn and adaptive 16 spp tied stratified 16 (320x240: 0.0017 both);
    at c = 0.1 it beats stratified at twice its samples (320x240: 0.0008
    against 32 spp's 0.0011; here at 80x60: 0.0017 against 0.0024, and
    c = 1 0.0039, stratified 16 0.0040)."""
    s = tracer.load_scene(f"{SCENES}/07_refraction.json", width=80, height=60)
    ref = tracer.render(s, spp=1024, pattern="stratified", seed=7).display()
    a = tracer.render(s, spp=16, pattern="adaptive", seed=1)
    b = tracer.render(s, spp=32, pattern="stratified", seed=1)
    assert rmse(a, ref) < 0.85 * rmse(b, ref), (rmse(a, ref), rmse(b, ref))
    assert abs(a.stats["spp"] - 16) <= 0.05 * 16 and a.stats["max_spp"] > 32


@pytest.mark.parametrize("size", [(1, 1), (2, 1), (3, 2)])
def test14_small_images_spend_their_budget_and_keep_their_cap(size):
    """A round that would refine no pixel passes its share on, the last
    takes the nearest whole number of pixels: a 1x1 image at 16 spp got its
    first pass's 8 samples and stopped. A time budget's first pass and
    rounds keep to the spp given as the most a pixel may get (a 1x1 image
    with spp=16 got 1024), and its rounds past the plan refine at least one
    pixel (they refined none on images of fewer pixels than rounds: a 0.5 s
    budget ended at once at the first pass's samples)."""
    w, h = size
    s = tracer.load_scene(f"{SCENES}/07_refraction.json", width=w, height=h)
    im = tracer.render(s, spp=16, pattern="adaptive", seed=3)
    assert im.stats["spp"] == 16 and np.isfinite(im.numpy()).all()
    # (budgets far above what the renders need: on a busy machine a first
    # call's recording and first pass took most of 0.05 s)
    for cap in (16, 17):
        capped = tracer.render(s, spp=cap, time_budget=5.0, pattern="adaptive", seed=3).stats
        assert capped["adapted"] and capped["max_spp"] <= cap and capped["spp"] == 16
    tracer.render(s, time_budget=0.5, pattern="adaptive", seed=3)
    free = tracer.render(s, time_budget=0.5, pattern="adaptive", seed=3).stats
    assert free["adapted"] and free["spp"] > 2 * free["samples_per_round"], free


def test15_a_recording_does_not_count_against_the_time_budget(monkeypatch):
    """A pass that records its dr.freeze recording traces the Whitted kernel
    in Python once (as compiling is done once): neither render_progressive's
    uniform batches nor the adaptive rounds count that against the budget
    (the samples such a pass takes they do, at the uniform rate). A
    recording made slow (0.25 s) here ended a 0.3 s budget's adaptive
    render at its first pass (spp = its samples per round) on a newly
    loaded scene; now the rounds run after it, and the render still ends
    near the budget (recordings and compiling aside)."""
    import tracer.renderer.launch as launch
    import tracer.renderer.render as R
    s = tracer.load_scene(f"{SCENES}/07_refraction.json", width=48, height=36)
    tracer.render(s, time_budget=0.5, pattern="adaptive", seed=1)          # compile
    real = launch.frozen_call

    def slow(*a, **k):
        out, rec = real(*a, **k)
        if rec:
            dr.sync_thread()
            time.sleep(0.25)
        return out, rec
    monkeypatch.setattr(launch, "frozen_call", slow)
    monkeypatch.setattr(R, "frozen_call", slow)
    fresh = tracer.load_scene(f"{SCENES}/07_refraction.json", width=48, height=36)
    t0 = time.perf_counter()
    st = tracer.render(fresh, time_budget=0.3, pattern="adaptive", seed=1).stats
    wall = time.perf_counter() - t0
    assert st["adapted"], st["adaptive_fallback"]
    assert st["max_spp"] > st["samples_per_round"] and st["spp"] > st["samples_per_round"], st
    # the budget ended it (not the most samples a pixel may get), and in
    # bounded time: 2.6 s in a fresh clone's cold run (four recordings
    # slowed by 0.25 s, their tracing, 0.54 s of compiling), 0.6 s warm
    assert st["max_spp"] < 1 << 16, st
    assert wall < 0.3 + 8 * 0.25 + 2.0 + st["compile_seconds"], wall
