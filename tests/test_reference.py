"""Mitsuba 3 as the independent reference.

Geometry (deterministic): our primary-hit AOVs against Mitsuba's
ray_intersect (Embree) on the same rays, for every scene of scenes/ and the
coursework. Radiance (statistical): physical mode against Mitsuba's path
tracer on scenes where Whitted and path tracing agree (no diffuse surface
sees another lit diffuse surface), by a per-pixel two-sample test on batch
means, Šidák-corrected alpha = 0.01; references stored in tests/references/
(regenerate: tests/references/make_references.py).
"""
import glob
import os

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")

import tracer                                                   # noqa: E402
from tracer import reference                                    # noqa: E402

from conftest import COURSEWORK, REAL, ROOT, SCENES             # noqa: E402

GEOMETRY_SCENES = sorted(glob.glob(os.path.join(SCENES, "*.json"))) + \
    sorted(glob.glob(os.path.join(COURSEWORK, "*.json")))
REF_DIR = os.path.join(ROOT, "tests", "references")
REF_SCENES = sorted(glob.glob(os.path.join(REF_DIR, "scenes", "*.json")))

# Thresholds of the radiance tier, next to the scenes they test.
PASS_RATE = 0.995          # fraction of pixels whose test passes
OUR_SPP, OUR_BATCHES = 256, 32


def load_small(path, w=64, h=48):
    if "shared/real-assets" in open(path).read() and not os.path.isdir(REAL):
        pytest.skip("needs ../shared/real-assets")
    return tracer.load_scene(path, width=w, height=h)


def _float64_aovs(path, w=64, h=48):
    """Our depth (n,) and normal (n, 3) AOVs of the scene in the float64 variant."""
    with tracer.variant(double=True):
        s = load_small(path, w, h)
        return (tracer.render_aov(s, "depth")[..., 0].reshape(-1),
                tracer.render_aov(s, "normal").reshape(-1, 3))


@pytest.mark.parametrize("path", GEOMETRY_SCENES, ids=[os.path.basename(p) for p in GEOMETRY_SCENES])
def test01_geometry_matches_mitsuba_ray_intersect(path):
    s = load_small(path)
    o, d = tracer.primary_rays(s)
    ref = reference.intersect(s, o, d)
    shape = tracer.render_aov(s, "shape")[..., 0].reshape(-1)
    depth = tracer.render_aov(s, "depth")[..., 0].reshape(-1)
    normal = tracer.render_aov(s, "normal").reshape(-1, 3)
    uv = tracer.render_aov(s, "uv").reshape(-1, 3)[:, :2]
    agree = shape == ref["shape"]
    assert agree.mean() >= 0.999, f"shape/hit disagree on {100 * (1 - agree.mean()):.2f}% of pixels"
    both = agree & (shape >= 0)
    if not both.any():
        assert np.all(shape == -1)
        return
    rel = np.abs(depth[both] - ref["depth"][both]) / ref["depth"][both]
    n_off = np.abs(normal[both] - ref["normal"][both]).max(axis=1)
    far = (rel > 1e-4) | (n_off > 2e-3)
    if far.any():
        # Mitsuba 3.9.1's float32 cylinder test loses precision on thin
        # cylinders (scenes/16_thin_cylinders.json: depth 1.7e-4 relative
        # off, normals up to 0.13, while ours are within 6e-7 of a float64
        # render): where the two disagree, ours must agree with float64 and
        # Mitsuba must not.
        d64, n64 = (a[both] for a in _float64_aovs(path))
        ours = np.maximum(np.abs(depth[both] - d64) / d64 * 1e4,
                          np.abs(normal[both] - n64).max(axis=1) / 2e-3)
        theirs = np.maximum(np.abs(ref["depth"][both] - d64) / d64 * 1e4,
                            np.abs(ref["normal"][both] - n64).max(axis=1) / 2e-3)
        assert np.all(ours[far] <= 0.1) and np.all(theirs[far] > 1), (ours[far].max(),)
    # uv: compare where both use the same parameterisation (triangles, quads, meshes)
    tri_shapes = {i for i, sh in enumerate(s.desc.shapes) if sh.type in ("triangle", "plane", "trianglemesh")}
    m = both & np.isin(shape, list(tri_shapes))
    if m.any():
        # A ray through an edge shared by two triangles of one mesh may pick
        # either; at a UV seam their uvs differ, so allow that on 0.5% of pixels.
        uv_ok = np.abs(uv[m] - ref["uv"][m]).max(axis=1) <= 1e-4
        assert uv_ok.mean() >= 0.995, f"uv disagrees on {np.sum(~uv_ok)} of {m.sum()} pixels"


def test02_shape_identities_survive_conversion():
    s = load_small(os.path.join(SCENES, "showcase.json"))
    ms, index = reference.load(s)
    # every JSON shape appears, a capped cylinder as three Mitsuba shapes
    assert sorted(set(index.values())) == list(range(len(s.desc.shapes)))
    n_cyl = sum(sh.type == "cylinder" for sh in s.desc.shapes)
    assert len(index) == len(s.desc.shapes) + 2 * n_cyl


@pytest.fixture(scope="module")
def radiance_results():
    return {}


@pytest.mark.parametrize("path", REF_SCENES, ids=[os.path.basename(p) for p in REF_SCENES])
def test03_physical_radiance_matches_mitsuba_path_tracer(path):
    name = os.path.splitext(os.path.basename(path))[0]
    ref = np.load(os.path.join(REF_DIR, name + ".npz"))
    s = tracer.load_scene(path)
    assert s.desc.rendermode == "physical" and max(s.desc.background) == 0
    ours, se = reference.render_ours(s, spp=OUR_SPP, batches=OUR_BATCHES, seed=11)
    dof = min(OUR_BATCHES, int(ref["batches"])) - 1
    ok, alpha_1, z = reference.z_test(ours, se, ref["mean"], ref["se"], dof=dof)
    err = np.abs(ours - ref["mean"])
    print(f"\n{name}: pass {100 * ok.mean():.2f}% (alpha/pixel {alpha_1:.1e}), "
          f"mean |error| {err.mean():.2e}, max {err.max():.2e}")
    assert ok.mean() >= PASS_RATE
    assert err.mean() < 1e-3 * max(1.0, float(ref["mean"].max()) * 10)


def test04_the_test_rejects_a_wrong_image():
    """The statistical test has power: a 3% brighter light fails it."""
    path = os.path.join(REF_DIR, "scenes", "spheres.json")
    ref = np.load(os.path.join(REF_DIR, "spheres.npz"))
    s = tracer.load_scene(path)
    p = tracer.traverse(s)
    p["scene.lightsources[0].intensity"] = [x * 1.03 for x in p["scene.lightsources[0].intensity"]]
    p.update()
    ours, se = reference.render_ours(s, spp=OUR_SPP, batches=OUR_BATCHES, seed=11)
    ok, _, _ = reference.z_test(ours, se, ref["mean"], ref["se"], dof=OUR_BATCHES - 1)
    assert ok.mean() < PASS_RATE


def test05_compare_writes_images_and_reports(tmp_path):
    s = tracer.load_scene(os.path.join(REF_DIR, "scenes", "textured_sphere.json"))
    res = reference.compare(s, spp=32, batches=4, out_dir=str(tmp_path), quiet=True)
    for f in ("ours.png", "mitsuba.png", "ours.exr", "mitsuba.exr", "diff.png", "side_by_side.png"):
        assert (tmp_path / f).exists(), f
    assert 0 <= res["mean_abs_error"] < 0.01 and res["pass_rate"] > 0.9


def test06_t_critical_values():
    assert reference.t_critical(0.05, 10) == pytest.approx(2.228, abs=1e-3)
    assert reference.t_critical(0.01, 30) == pytest.approx(2.750, abs=1e-3)
    assert reference.t_critical(0.05, 1) == pytest.approx(12.706, abs=1e-2)


@pytest.mark.slow
@pytest.mark.parametrize("path", REF_SCENES, ids=[os.path.basename(p) for p in REF_SCENES])
def test07_slow_full_resolution_live_mitsuba(path):
    s = tracer.load_scene(path, width=320, height=240)
    res = reference.compare(s, spp=512, batches=32, quiet=True)
    assert res["pass_rate"] >= PASS_RATE
