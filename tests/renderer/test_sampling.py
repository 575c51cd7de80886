"""Distributed ray tracing: sampling patterns, determinism, thin lens, passes, memory."""
import math
import os
import subprocess
import sys

import drjit as dr
import numpy as np
import pytest

import tracer
from tracer.sampling import strata

from conftest import ROOT, mat, scene_dict


@pytest.fixture(scope="module")
def edges():
    """Edge-heavy binary scene: thin slanted triangles and small spheres."""
    shapes = []
    for k in range(7):
        x = -1.2 + 0.4 * k
        shapes.append({"type": "triangle", "v0": [x, -1, 0], "v1": [x + 0.05, -1, 0],
                       "v2": [x + 0.3, 1, 0], "material": mat()})
    for k in range(5):
        shapes.append({"type": "sphere", "center": [-1 + 0.5 * k, 0.6 * (-1) ** k, -0.2],
                       "radius": 0.12, "material": mat()})
    return tracer.scene_from_dict(scene_dict(shapes, mode="binary", width=48, height=32, fov=50))


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def test01_strata_factorisation():
    assert strata(16) == (4, 4) and strata(12) == (4, 3) and strata(8) == (4, 2)
    assert strata(7) == (7, 1) and strata(1) == (1, 1)


def test02_stratified_beats_random_and_both_converge(edges):
    ref = tracer.render(edges, spp=1024, pattern="stratified", seed=99).numpy()
    strat = tracer.render(edges, spp=16, pattern="stratified", seed=1).numpy()
    rand = tracer.render(edges, spp=16, pattern="random", seed=1).numpy()
    e_s, e_r = rmse(strat, ref), rmse(rand, ref)
    print(f"\n16 spp RMSE vs 1024-spp reference: stratified {e_s:.4f}, random {e_r:.4f}")
    assert e_s < 0.8 * e_r
    hi_s = tracer.render(edges, spp=256, pattern="stratified", seed=2).numpy()
    hi_r = tracer.render(edges, spp=256, pattern="random", seed=3).numpy()
    assert abs(hi_s.mean() - hi_r.mean()) < 2e-3 and rmse(hi_s, hi_r) < 0.03
    assert np.all((ref >= 0) & (ref <= 1)) and 0.05 < ref.mean() < 0.95


def test03_same_seed_same_bits_on_any_thread_count_new_seed_new_noise(edges):
    a = tracer.render(edges, spp=8, pattern="random", seed=5)
    b = tracer.render(edges, spp=8, pattern="random", seed=5)
    n = dr.thread_count()
    try:
        dr.set_thread_count(1)
        c = tracer.render(edges, spp=8, pattern="random", seed=5)
    finally:
        dr.set_thread_count(n)
    np.testing.assert_array_equal(a.numpy(), b.numpy())
    np.testing.assert_array_equal(a.numpy(), c.numpy())
    d = tracer.render(edges, spp=8, pattern="random", seed=6)
    assert np.abs(a.numpy() - d.numpy()).max() > 0.1
    assert d.stats["kernel_hashes"] == a.stats["kernel_hashes"]     # a new seed compiles nothing
    assert d.stats["kernels_compiled"] == 0


def test04_passes_do_not_change_the_image(edges):
    one = tracer.render(edges, spp=16, seed=4)
    many = tracer.render(edges, spp=16, seed=4, pass_lanes=1000)       # pixel chunks, 1 sample each
    assert many.stats["passes"] > 16 and one.stats["passes"] == 1
    np.testing.assert_allclose(one.numpy(), many.numpy(), atol=1e-6)
    # the pixel chunks' passes share a kernel (the full chunks', the last
    # chunk's and the image's gather: a literal chunk offset compiled each
    # chunk's pass anew, 1344 kernels at pass_lanes=1 on a 32x21 image)
    assert len(set(many.stats["kernel_hashes"])) <= 3, many.stats["kernel_hashes"]


def test05_bad_sampling_arguments(edges):
    with pytest.raises(ValueError, match="center"):
        tracer.render(edges, spp=4, pattern="center")
    with pytest.raises(ValueError, match="spp"):
        tracer.render(edges, spp=0)
    with pytest.raises(ValueError, match="pattern"):
        tracer.render(edges, spp=4, pattern="sobol")


def lens_scene(aperture, z_sphere, focus=4.0, camera="thinlens", r=0.05, size=64):
    d = scene_dict([{"type": "sphere", "center": [0, 0, z_sphere], "radius": r,
                     "material": mat((1, 1, 1), ka=1.0, kd=0.0, ks=0.0)}],
                   lights=[], width=size, height=size, fov=20, position=(0, 0, 0), look_at=(0, 0, 1))
    d["camera"]["type"] = camera
    if camera == "thinlens":
        d["camera"]["aperture"] = aperture
        d["camera"]["focusdistance"] = focus
    return tracer.scene_from_dict(d)


def spread(img):
    """Per-axis variance (pixels^2) of the image intensity about its centroid."""
    w = img[..., 0]
    y, x = np.mgrid[0:w.shape[0], 0:w.shape[1]] + 0.5
    m = w.sum()
    cx, cy = (w * x).sum() / m, (w * y).sum() / m
    return ((w * (x - cx) ** 2).sum() / m + (w * (y - cy) ** 2).sum() / m) / 2


def test06_aperture_zero_is_the_pinhole_image():
    a = tracer.render(lens_scene(0.0, 6.0), spp=16, seed=1).numpy()
    b = tracer.render(lens_scene(0.0, 6.0, camera="pinhole"), spp=16, seed=1).numpy()
    np.testing.assert_array_equal(a, b)


def test07_focal_plane_stays_sharp_and_defocus_matches_the_circle_of_confusion():
    A, F, fov, size, r = 0.2, 4.0, 20.0, 64, 0.05
    px_per_unit_at = lambda z: (size / 2) / (z * math.tan(math.radians(fov) / 2))
    pin = spread(tracer.render(lens_scene(0.0, F, camera="pinhole"), spp=256, seed=2).numpy())
    sharp = spread(tracer.render(lens_scene(A, F), spp=256, seed=2).numpy())
    # A disk of radius R (pixels) has per-axis variance R^2 / 4.
    assert pin == pytest.approx((r * px_per_unit_at(F)) ** 2 / 4, rel=0.1)
    assert sharp == pytest.approx(pin, rel=0.05)            # on the focal plane: no blur
    for z in (2.0, 8.0):
        # Thin lens: rays through a point at depth z spread over a disk of radius
        # A |1 - F/z| on the focal plane, i.e. A |1 - F/z| * px_per_unit_at(F) pixels.
        r_coc = A * abs(1 - F / z) * px_per_unit_at(F)
        r_img = r * px_per_unit_at(z)
        got = spread(tracer.render(lens_scene(A, z), spp=256, seed=3).numpy())
        want = r_img ** 2 / 4 + r_coc ** 2 / 4
        assert got == pytest.approx(want, rel=0.1), (z, got, want)
        assert got > 2 * (r_img ** 2 / 4)                    # visibly blurred


def test08_lens_and_pixel_strata_are_decorrelated():
    """With n^2 stratified samples the lens is sampled evenly for every pixel:
    the mean of the lens positions over a pixel's samples is ~0."""
    from tracer.sampling import camera_samples
    t = tracer.T()
    spp = 25
    pixel = dr.repeat(dr.arange(t.UInt32, 200), spp)
    sample = dr.tile(dr.arange(t.UInt32, spp), 200)
    u, v, lx, ly = camera_samples("stratified", spp, pixel, sample, dr.opaque(t.UInt32, 0), True)
    lx = lx.numpy().reshape(200, spp)
    u = u.numpy().reshape(200, spp)
    assert np.abs(lx.mean(1)).max() < 0.25
    # pixel strata and lens strata are not paired up: their correlation is small
    corr = np.mean([np.corrcoef(u[i], lx[i])[0, 1] for i in range(200)])
    assert abs(corr) < 0.15


@pytest.mark.parametrize("spp_lo,spp_hi", [(4, 256)])
def test09_peak_memory_does_not_grow_with_spp(tmp_path, spp_lo, spp_hi):
    """Peak RSS of a render at 256 spp is within 1.5x of one at 4 spp (each in
    its own process). Measures memory, not time."""
    code = ("import resource, sys, tracer; s = tracer.load_scene(sys.argv[1], width=320, height=240);"
            "tracer.render(s, spp=int(sys.argv[2]), pass_lanes=1 << 20);"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
    scene = os.path.join(ROOT, "scenes", "05_blinn_phong.json")
    rss = {}
    for spp in (spp_lo, spp_hi):
        r = subprocess.run([sys.executable, "-c", code, scene, str(spp)], capture_output=True,
                           text=True, timeout=600, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        rss[spp] = int(r.stdout.split()[-1])
    print(f"\npeak RSS: {spp_lo} spp {rss[spp_lo] / 1024:.0f} MiB, {spp_hi} spp {rss[spp_hi] / 1024:.0f} MiB")
    assert rss[spp_hi] < 1.5 * rss[spp_lo]


def test09_pass_layout_changes_the_image_only_through_the_grouping_of_sums(edges):
    """sampling.py's claim: bit for bit with the same samples per pass; within an
    ULP or so (float32) otherwise."""
    a = tracer.render(edges, spp=16, seed=4, pass_lanes=1000)          # chunks of 1000 pixels
    b = tracer.render(edges, spp=16, seed=4, pass_lanes=512)           # chunks of 512 pixels
    assert a.stats["samples_per_pass"] == b.stats["samples_per_pass"] == 1
    assert a.stats["passes"] != b.stats["passes"]
    np.testing.assert_array_equal(a.numpy(), b.numpy())
    one = tracer.render(edges, spp=16, seed=4)                         # 1 pass of 16 samples
    again = tracer.render(edges, spp=16, seed=4, pass_lanes=1 << 30)
    assert one.stats["samples_per_pass"] == 16
    np.testing.assert_array_equal(one.numpy(), again.numpy())
    np.testing.assert_allclose(a.numpy(), one.numpy(), rtol=4e-7 * 16, atol=1e-7)
