"""Renders to a time budget or an error target (tracer.render_progressive),
and the ray-weight cutoff as a render option."""
import numpy as np
import pytest

import tracer

from conftest import SCENES


@pytest.fixture(scope="module")
def showcase():
    return tracer.load_scene(f"{SCENES}/showcase.json", width=48, height=32)


@pytest.fixture(scope="module")
def reference(showcase):
    """The showcase at 1024 stratified samples: its own error (~0.002) is a
    fifth of the smallest error the tests compare with it."""
    return tracer.render(showcase, spp=1024, pattern="stratified", seed=99).display()


@pytest.mark.parametrize("target", [0.02, 0.008])
def test01_estimated_error_is_honest(showcase, reference, target):
    """The estimate (standard error of the pixel means over independent
    batches, RMS over pixels and channels) must be within a factor 1.5 of
    the true RMS error against the reference, and the render must stop at
    the target: catches a variance of samples instead of batch means, a
    missing 1/b, or an estimate on linear instead of display values."""
    im = tracer.render(showcase, target_error=target, seed=3)
    est = im.stats["estimated_error"]
    true = float(np.sqrt(np.mean((im.display() - reference) ** 2)))
    assert 1 / 1.5 <= est / true <= 1.5, (est, true)
    assert est <= target and im.stats["batches"] >= 4
    assert im.stats["spp"] == im.stats["batches"] * im.stats["samples_per_pass"]


def test02_time_budget_is_kept_and_no_batch_recompiles(showcase):
    """A 1.5 s budget: the render stops within 1.25x the budget plus compile
    time, and takes many batches on two kernels: a first render takes a
    batch of 4 samples, then (the budget affords 32 spp many times over)
    batches of 16; a later one knows the rate and takes 16 from the start;
    it compiles nothing."""
    showcase.__dict__.pop("_batch_seconds", None)             # no rate known yet
    first = tracer.render(showcase, time_budget=0.3).stats      # compiles
    # one batch of 4 (two where the first recorded its passes: that one is
    # not timed, as compiling is not), then batches of 16
    assert first["samples_per_pass"] == 16 and first["spp"] % 16 in (4, 8)
    tracer.render(showcase, time_budget=0.3)     # (with a cold kernel cache: every kernel made)
    im = tracer.render(showcase, time_budget=1.5)
    s = im.stats
    assert s["wall_seconds"] <= 1.25 * 1.5 + s["compile_seconds"], s
    assert s["kernels_compiled"] == 0 and s["batches"] >= 8
    assert s["samples_per_pass"] == 16 and s["spp"] == 16 * s["batches"]
    assert s["wall_seconds"] >= 0.5 * 1.5                     # it used the budget
    fixed = tracer.render(showcase, time_budget=0.3, batch_spp=4).stats
    assert fixed["samples_per_pass"] == 4 and fixed["spp"] == 4 * fixed["batches"]


def test02b_each_batch_size_records_once(showcase):
    """A scene's first time-budget render records each batch size's passes
    once: its first batch's sums are opaque zeros, one array a channel, as
    every later batch's are (dr.zeros is one literal shared by them all, and
    the second batch of each size recorded again: its tracing and its
    samples went uncounted, a 0.5 s budget at 1200x800 took 0.62-0.78 s)."""
    showcase.__dict__.pop("_batch_seconds", None)
    showcase.__dict__.pop("_frozen_renders", None)
    s = tracer.render(showcase, time_budget=0.3).stats
    assert s["frozen"] and s["batches"] >= 3 and s["samples_per_pass"] == 16
    recordings = [f.n_recordings for f in showcase._frozen_renders.values()]
    assert recordings == [1, 1], recordings         # the batches of 4, then of 16


def test02c_a_time_budgets_progress_bar_has_no_total(showcase, capsys):
    """Its bar counts samples without a total (the default cap of 65536
    spp made a 0.5 s budget's bar say 0% and an hour to go); with spp
    given, that is its total."""
    tracer.render(showcase, time_budget=0.05, progress=True)
    err = capsys.readouterr().err
    assert "sample" in err and "%" not in err, err
    tracer.render(showcase, time_budget=60, spp=16, progress=True)
    err = capsys.readouterr().err
    assert "100%" in err, err


def test03_more_time_gives_less_error(showcase, reference):
    a = tracer.render(showcase, spp=8, target_error=1e-9, seed=1)      # stops at spp = 8
    b = tracer.render(showcase, spp=128, target_error=1e-9, seed=1)
    assert a.stats["spp"] == 8 and b.stats["spp"] == 128
    err = lambda im: np.sqrt(np.mean((im.display() - reference) ** 2))
    assert err(b) < 0.5 * err(a)
    assert b.stats["estimated_error"] < 0.5 * a.stats["estimated_error"]


def test04_bad_progressive_options_are_errors(showcase):
    with pytest.raises(ValueError, match="center"):
        tracer.render(showcase, target_error=0.01, pattern="center")
    for kw in ({"time_budget": 0}, {"time_budget": float("inf")}, {"target_error": -1},
               {"target_error": "small"}, {"target_error": 0.1, "batch_spp": 0}):
        with pytest.raises(ValueError):
            tracer.render(showcase, **kw)
    assert tracer.render(showcase, spp=4).stats["estimated_error"] is None


def test05_min_weight_is_an_opaque_render_option(showcase):
    """The ray-weight cutoff changes which children are traced (the mirror
    and glass balls change), and sweeping it compiles nothing."""
    a = tracer.render(showcase, min_weight=1e-4).numpy()
    b = tracer.render(showcase, min_weight=0.5)
    c = tracer.render(showcase, min_weight=1e-6)
    assert b.stats["kernels_compiled"] == 0 and c.stats["kernels_compiled"] == 0
    assert np.abs(a - b.numpy()).max() > 0.05
    assert np.abs(a - c.numpy()).max() < 2e-3
    with pytest.raises(ValueError, match="min_weight"):
        tracer.render(showcase, min_weight=1.5)


def test06_rays_traced_are_counted():
    """count_rays: one camera ray per sample plus one shadow ray per hit and
    light facing it (n.l > 0), checked against the AOVs in numpy; a mirror
    adds its reflected rays; the image is unchanged by counting."""
    from conftest import mat, scene_dict
    light = [{"type": "pointlight", "position": [1, 2, -2], "intensity": [1, 1, 1]}]
    s = tracer.scene_from_dict(scene_dict([{"type": "sphere", "center": [0, 0, 0], "radius": 1,
                                            "material": mat()}], light))
    im = tracer.render(s, count_rays=True)
    pos, nrm = tracer.render_aov(s, "position"), tracer.render_aov(s, "normal")
    hit = np.isfinite(tracer.render_aov(s, "depth")[..., 0])
    facing = hit & (np.sum(nrm * (np.array([1, 2, -2]) - pos), axis=-1) > 0)
    assert im.stats["rays"] == 31 * 31 + facing.sum()
    assert np.array_equal(im.numpy(), tracer.render(s).numpy())
    m = tracer.scene_from_dict(scene_dict([{"type": "sphere", "center": [0, 0, 0], "radius": 1,
                                            "material": mat(isreflective=True, reflectivity=0.5)},
                                           {"type": "sphere", "center": [0, 0, -5], "radius": 1,
                                            "material": mat()}], light))
    mirror = tracer.render(m, count_rays=True).stats["rays"]
    assert mirror >= tracer.render(m, count_rays=True, min_weight=0.9).stats["rays"] + hit.sum()
    with pytest.raises(ValueError, match="count_rays"):
        tracer.render(s, count_rays=True, integrator="singlepath")


@pytest.mark.parametrize("pass_lanes", [None, 48 * 32 * 2])      # one pass; two a batch
def test07_batches_replay_a_recording_with_the_plain_image(showcase, monkeypatch, pass_lanes):
    """Each batch replays a dr.freeze recording of its passes: a second
    render records nothing, and its image is the one traced in Python
    batch by batch without a recording, bit for bit."""
    import importlib
    launch = importlib.import_module("tracer.renderer.launch")
    kw = dict(spp=24, target_error=1e-9, seed=5, **({} if pass_lanes is None else
                                                     {"pass_lanes": pass_lanes}))
    showcase.__dict__.pop("_frozen_renders", None)
    a = tracer.render(showcase, **kw)
    rec = [f.n_recordings for f in showcase._frozen_renders.values()]
    b = tracer.render(showcase, **kw)
    assert a.stats["frozen"] and a.stats["batches"] == 6
    assert [f.n_recordings for f in showcase._frozen_renders.values()] == rec
    monkeypatch.setattr(launch, "grad_enabled", lambda state: True)   # no recording
    plain = tracer.render(showcase, **kw)
    assert not plain.stats["frozen"] and plain.stats["frozen_fallback"]
    assert np.array_equal(a.numpy(), plain.numpy()) and np.array_equal(b.numpy(), plain.numpy())
    assert a.stats["estimated_error"] == plain.stats["estimated_error"]


@pytest.fixture(scope="module")
def thin():
    """The binary thin-cylinder scene (edges everywhere) and a 2048-spp reference."""
    s = tracer.load_scene(f"{SCENES}/16_thin_cylinders.json", width=64, height=48)
    return s, tracer.render(s, spp=2048, pattern="stratified", seed=99).display()


def test08_batches_of_one_sequence_stratify_like_one_render(thin):
    """A time-budget render's batches continue each pixel's Sobol sequence:
    16 batches of 4 samples are together as good as one stratified render
    of 64 (measured 0.0078-0.0087 vs 0.0101-0.0103); batches each
    stratified on their own, as before, or independent random batches gave
    ~2.4x (0.025). With a target error two independent sequences run and
    their difference estimates the error (within 1.5x of the true one)."""
    s, ref = thin
    rm = lambda im: float(np.sqrt(np.mean((im.display() - ref) ** 2)))
    fixed = rm(tracer.render(s, spp=64, pattern="stratified", seed=1))
    prog = tracer.render(s, spp=64, time_budget=60, seed=1)       # stops at spp = 64
    rand = tracer.render(s, spp=64, time_budget=60, seed=1, pattern="random")
    assert prog.stats["spp"] == 64 and prog.stats["chains"] == 1 and rand.stats["chains"] == 1
    assert rm(prog) <= 1.1 * fixed and rm(rand) > 1.5 * rm(prog)
    two = tracer.render(s, spp=64, target_error=1e-9, seed=1)
    assert two.stats["chains"] == 2 and two.stats["spp"] == 64
    assert 1 / 1.5 <= two.stats["estimated_error"] / rm(two) <= 1.5
    assert rm(two) <= 1.3 * fixed       # two sequences of 32: a little worse than one of 64


def test09_adaptive_time_budget_adapts_only_where_it_pays(thin):
    """pattern "adaptive" with a time budget: the first (uniform) batch
    times the rate; a budget affording ADAPTIVE_MIN_SPP samples per pixel
    goes to adaptive rounds (uneven sample counts, the time kept), a
    smaller one goes on with uniform batches and says so: a budget of
    1e-4 s is one batch, the uniform render's bit for bit."""
    from tracer.renderer.adaptive import ADAPTIVE_MIN_SPP
    s, ref = thin
    tracer.render(s, time_budget=0.5, pattern="adaptive", seed=2)            # compile
    big = tracer.render(s, time_budget=0.5, pattern="adaptive", seed=2).stats
    assert big["adapted"] and big["adaptive_fallback"] is None
    # uneven counts: every pixel got the first pass's k samples, some pixels
    # a round's k more, not all of them (how many rounds fit depends on the
    # machine's speed: 1.5x the mean, asserted before, failed on a busy
    # machine where one round fitted, 4096 against a mean of 2942)
    # (and none where the first pass took the budget: in a cold test run
    # beside another worker the first pass, planned at the rate of an
    # earlier render of the scene, 4096 spp, ran 0.5 s and no round fitted)
    k = big["samples_per_round"]
    assert big["affordable_spp"] >= ADAPTIVE_MIN_SPP
    if big["max_spp"] > k:                 # a round ran: the counts are uneven
        assert big["max_spp"] >= 2 * k and k < big["spp"] < big["max_spp"]
    else:   # none fitted: the first pass took a third of the budget or more (a round
        # starts if the time spent and its guess, at most half the first pass's, fit)
        assert big["spp"] == k and big["wall_seconds"] - big["compile_seconds"] >= 0.5 / 3
    assert big["wall_seconds"] <= 1.25 * 0.5 + big["compile_seconds"] and big["spp"] > 16
    tiny = tracer.render(s, time_budget=1e-4, pattern="adaptive", seed=2)
    assert tiny.stats["adapted"] is False and "affords about" in tiny.stats["adaptive_fallback"]
    uniform = tracer.render(s, time_budget=1e-4, pattern="stratified", seed=2)
    assert tiny.stats["spp"] == uniform.stats["spp"] == 4
    assert np.array_equal(tiny.numpy(), uniform.numpy())
    te = tracer.render(s, target_error=0.05, pattern="adaptive", seed=2).stats
    assert te["chains"] == 2 and "target error" in te["adaptive_fallback"]
