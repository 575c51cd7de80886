"""Hard cases for the renderer's numerics (examples/hard_cases.py holds the scenes).

Every image case renders in float32 (the default) and in the float64 variant
and must put >= 99 % of its pixels within 2e-3 (largest channel) of the
float64 image of its reference scene; wherever a closed form exists the
float64 image (or AOV, or hit distance) is checked against it too. These
tests are the acceptance criteria of the numerics work: several fail on an
unfixed renderer by design. Do not loosen a threshold to make one pass.
"""
import importlib.util
import math
import os
import time

import numpy as np
import pytest
import trimesh

import tracer
from tracer.accel.traverse import closest_hit

from conftest import COURSEWORK, real_asset

_SPEC = importlib.util.spec_from_file_location(
    "hard_cases", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples",
                               "hard_cases.py"))
hc = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(hc)

W, H = 64, 48                 # most cases: small, still large enough to show each bug
WC, HC = 80, 60               # coursework and showcase scenes (thin features)
MIN_SHARE = 0.99              # share of pixels within hc.ATOL of the reference
PRECISIONS = ("float32", "float64")


# --- helpers ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def cache():
    """Memo of renders, so that each scene renders once per precision in this module."""
    return {}


def images(cache, key, data, scene_dir=None, aov=None):
    """{"float32": img, "float64": img} of `data`, rendered once per key."""
    k = (key, aov)
    if k not in cache:
        cache[k] = hc.render_both(data, scene_dir, aov)
    return cache[k]


def reference(cache, key, data, scene_dir=None):
    """float64 image of the reference scene `data`, rendered once per key."""
    k = (key, "ref64")
    if k not in cache:
        cache[k] = hc.render_image(data, True, scene_dir)
    return cache[k]


def assert_matches(imgs, ref, what, mask=None, min_share=MIN_SHARE):
    """Both precisions put >= min_share of the pixels (of `mask`) within hc.ATOL of ref."""
    shares = {}
    for prec in PRECISIONS:
        a, b = imgs[prec], ref
        if mask is not None:
            a, b = a[mask], b[mask]
        shares[prec] = hc.share_within(a, b)
    bad = {p: s for p, s in shares.items() if not s >= min_share}
    assert not bad, (f"{what}: share of pixels within {hc.ATOL:g} of the reference "
                     f"{', '.join(f'{p} {s:.4f}' for p, s in shares.items())} (need {min_share})")


def assert_finite(imgs, what):
    for prec in PRECISIONS:
        bad = ~np.isfinite(imgs[prec])
        assert not bad.any(), f"{what}: {bad.sum()} NaN/Inf values in the {prec} image"


def invariance(cache, name, data, scale, translate, scene_dir=None):
    """The scene scaled/translated renders the float64 picture of the original."""
    ref = reference(cache, name, data, scene_dir)
    moved = hc.transform_scene(data, scale, translate)
    imgs = images(cache, f"{name} x{scale} +{translate}", moved, scene_dir)
    assert_finite(imgs, name)
    assert_matches(imgs, ref, f"{name} scaled by {scale:g}, translated by {translate}")


TRANSFORMS = [(1e-4, (0, 0, 0)), (1e4, (0, 0, 0)), (1.0, hc.FAR_TRANSLATION)]
TRANSFORM_IDS = ["x1e-4", "x1e4", "translate_1e5"]


def coursework(name, w=WC, h=HC):
    real_asset("coursework-scenes", name)
    return hc.coursework(name, w, h, folder=COURSEWORK)


# --- the coursework and showcase scenes: invariance -------------------------------------

def test01_scene_json_scaled_1e_minus_4_same_image(cache):
    """scene.json (phong) scaled by 1e-4: a fixed epsilon or ULP offset too
    large for a tiny scene (light leaks, lost contacts) changes the picture."""
    invariance(cache, "scene.json", coursework("scene.json"), 1e-4, (0, 0, 0))


def test02_scene_json_scaled_1e4_same_image(cache):
    """scene.json (phong) scaled by 1e4: an offset too small for a big scene
    shows shadow acne on the floor sphere (radius 2.5e5)."""
    invariance(cache, "scene.json", coursework("scene.json"), 1e4, (0, 0, 0))


def test03_scene_json_translated_1e5_same_image(cache):
    """scene.json translated by (1e5, -3e4, 2e5): world-space float32
    coordinates keep only ~1e-2 of resolution there (no camera-relative
    coordinates: blocky geometry, acne)."""
    invariance(cache, "scene.json", coursework("scene.json"), 1.0, hc.FAR_TRANSLATION)


def test04_scene_json_floor_sphere_has_no_shadow_acne(cache):
    """scene.json's floor is a sphere of radius 25.1 centred 25 below: in
    float32 the hit point re-projected from that far centre, or an offset
    smaller than its error, makes the floor shadow itself (acne). float32
    must give the float64 picture of the untransformed scene."""
    data = coursework("scene.json")
    ref = reference(cache, "scene.json", data)
    imgs = images(cache, "scene.json", data)
    shape = hc.render_image(data, True, aov="shape")[..., 0]
    floor = shape == 0
    assert floor.sum() > 0.2 * floor.size                # the floor is in view
    assert_matches(imgs, ref, "scene.json floor sphere", mask=floor)
    assert_matches(imgs, ref, "scene.json")


@pytest.mark.parametrize("scale,translate", TRANSFORMS, ids=TRANSFORM_IDS)
def test05_simple_phong_invariant_under_scale_and_translation(cache, scale, translate):
    """simple_phong.json (phong) scaled by 1e-4 / 1e4 or translated by 1e5:
    same picture (offsets and intersection tests that are not scale-invariant)."""
    invariance(cache, "simple_phong.json", coursework("simple_phong.json"), scale, translate)


@pytest.mark.parametrize("scale,translate", TRANSFORMS, ids=TRANSFORM_IDS)
def test06_mirror_image_invariant_under_scale_and_translation(cache, scale, translate):
    """mirror_image.json (phong) scaled / translated: reflected rays spawned
    with a bad offset re-hit the mirror (speckle) or leak through it."""
    invariance(cache, "mirror_image.json", coursework("mirror_image.json"), scale, translate)


@pytest.mark.parametrize("scale,translate", TRANSFORMS, ids=TRANSFORM_IDS)
def test07_showcase_invariant_under_scale_and_translation(cache, scale, translate):
    """scenes/showcase.json (meshes with transforms, glass, a tiled floor of
    quads, cylinders) scaled / translated: same picture."""
    invariance(cache, "showcase.json", hc.showcase(WC, HC), scale, translate, hc.SCENES)


# --- big and small geometry -------------------------------------------------------------

def test08_smallpt_cornell_box_with_radius_1e5_walls(cache):
    """smallpt's box: walls are spheres of radius 1e5 whose surfaces are seen
    from ~100 away. float32 roots of |o + t d - c|^2 = r^2 lose every digit to
    cancellation (walls at the wrong depth, blotchy shading, acne)."""
    data = hc.smallpt_cornell(W, H)
    imgs = images(cache, "smallpt", data)
    assert_finite(imgs, "smallpt")
    assert_matches(imgs, imgs["float64"], "smallpt (float64 reference)")
    assert imgs["float64"].std() > 0.05                  # the box is lit and seen


@pytest.mark.parametrize("offset", [(1e3, 1.5e3, 1e3), (6e3, -4e3, 7e3)], ids=["at_2e3", "at_1e4"])
def test09_tiny_spheres_far_from_origin_seen_from_close(cache, offset):
    """Spheres of radius 1e-3 and 2e-3 placed 2e3 / 1e4 from the origin, seen
    from 0.01: at 1e4 a float32 ULP (1e-3) is the radius; only camera-relative
    coordinates keep them round. Reference: the same scene at the origin in
    float64, itself checked against the closed form."""
    base = hc.tiny_spheres(W, H)
    ref = reference(cache, "tiny", base)
    assert hc.share_within(ref, hc.analytic_image(base)) >= MIN_SHARE
    imgs = images(cache, f"tiny {offset}", hc.transform_scene(base, 1.0, offset))
    assert_finite(imgs, "tiny spheres")
    assert_matches(imgs, ref, f"tiny spheres translated by {offset}")


def test10_large_sphere_floor_has_no_acne(cache):
    """A sphere of radius 1e4 as the floor under a unit ball: float32 hit
    points carry an error ~1e-3 (the centre is 1e4 away); an offset below that
    lets the floor shadow itself. Closed form: ambient + Blinn-Phong with
    exact shadows."""
    data = hc.big_floor_sphere(W, H)
    imgs = images(cache, "floor sphere", data)
    exact = hc.analytic_image(data)
    assert hc.share_within(imgs["float64"], exact) >= MIN_SHARE
    assert_matches(imgs, exact, "floor sphere r = 1e4 vs closed form")


# --- the camera inside things -------------------------------------------------------------

def test11_camera_inside_diffuse_sphere_depth_is_radius(cache):
    """Camera at the centre of a sphere of radius 2: every primary ray hits at
    depth exactly 2 (a test that rejects hits from inside, or t0 < 0 handling
    that picks the wrong root, misses or finds t = 0); the image is the closed
    form (light inside the sphere too)."""
    data = hc.inside_sphere(W, H, radius=2.0)
    depth = images(cache, "inside sphere", data, aov="depth")
    for prec in PRECISIONS:
        dep = depth[prec][..., 0]
        assert np.all(np.isfinite(dep)), f"{prec}: {np.sum(~np.isfinite(dep))} rays missed"
        np.testing.assert_allclose(dep, 2.0, rtol=1e-5, err_msg=f"{prec} depth")
    imgs = images(cache, "inside sphere", data)
    assert_matches(imgs, hc.analytic_image(data), "camera inside a sphere vs closed form")


def test12_camera_inside_glass_sphere_total_internal_reflection(cache):
    """Camera inside a glass sphere, 0.9 from its centre: rays meet the
    surface past the critical angle and stay inside (F = 1). The inside/outside
    decision must come from the geometry (a camera ray starts in "air" by
    default); every primary ray hits at the chord length."""
    data = hc.inside_glass(W, H)
    depth = images(cache, "inside glass", data, aov="depth")
    o, d = hc.camera_rays(data)
    _, t1 = hc._hit_sphere(o, d, (0, 0, 0), 1.0)
    for prec in PRECISIONS:
        np.testing.assert_allclose(depth[prec][..., 0].ravel(), t1, rtol=1e-4,
                                   err_msg=f"{prec} depth from inside the glass")
    imgs = images(cache, "inside glass", data)
    assert_finite(imgs, "inside glass")
    assert_matches(imgs, imgs["float64"], "inside glass (float64 reference)")


def test13_refraction_at_the_critical_angle_closed_form(cache):
    """Camera inside glass (eta 1.5), nbounces 1, ks 0: a pixel is exactly
    1 - F(theta) (F = 1 past the critical angle, 41.8 degrees), so the image
    sweeps through the critical angle. Catches a sign or eta/1-over-eta
    mix-up, NaN from sqrt(1 - sin^2) < 0 right at the critical angle, and TIR
    that loses energy."""
    data = hc.inside_glass(W, H, nbounces=1)
    exact = hc.inside_glass_expected(data)
    imgs = images(cache, "critical angle", data)
    assert_finite(imgs, "critical angle")
    o, d = hc.camera_rays(data)
    _, t1 = hc._hit_sphere(o, d, (0, 0, 0), 1.0)
    cos_i = np.abs(np.sum((o + t1[:, None] * d) * d, axis=1)).reshape(exact.shape)
    sin_c = 1 / 1.5
    tir = np.sqrt(1 - cos_i ** 2) > sin_c
    assert 0.1 < tir.mean() < 0.9                        # both sides of the critical angle in view
    ex3 = np.repeat(exact[..., None], 3, axis=2)
    assert_matches(imgs, ex3, "1 - F through the critical angle")
    for prec in PRECISIONS:                               # total internal reflection: black
        assert np.all(imgs[prec][tir & (np.sqrt(1 - cos_i ** 2) > sin_c + 0.02)] <= hc.ATOL), prec


# --- grazing and parallel rays -------------------------------------------------------------

def test14_rays_grazing_a_sphere_silhouette(cache):
    """A 0.5-degree view centred on a unit sphere's silhouette: the
    discriminant b^2 - c cancels for grazing rays (float32 speckle: holes in
    the sphere, hits beside it). Closed form per pixel."""
    data = hc.silhouette(W, H)
    imgs = images(cache, "silhouette", data)
    exact = hc.analytic_image(data)
    depth = hc.render_image(data, True, aov="depth")[..., 0]
    seen = np.isfinite(depth).mean()
    assert 0.2 < seen < 0.8                              # the silhouette crosses the view
    assert_matches(imgs, exact, "grazing silhouette vs closed form")


def test15_rays_parallel_to_a_quad_do_not_see_it(cache):
    """The camera lies in a quad's plane (odd height: the middle row of rays
    runs inside that plane): a 0/0 or 0*inf in the slab or triangle test makes
    a speckled line where nothing is. Must equal the scene without the quad."""
    hh = H + 1
    imgs = images(cache, "parallel quad", hc.parallel_quad(W, hh))
    ref = reference(cache, "no quad", hc.parallel_quad(W, hh, with_quad=False))
    assert_finite(imgs, "parallel quad")
    assert_matches(imgs, ref, "quad seen edge-on")
    assert hc.share_within(ref, hc.analytic_image(hc.parallel_quad(W, hh, False))) >= MIN_SHARE


def test16_camera_exactly_on_a_plane_sees_no_t0_hits(cache):
    """The camera sits exactly on a floor quad: primary rays start on it and
    must not hit it at t = 0 (t > 0 strictly, no epsilon that only works at
    unit scale); otherwise the picture is the plane's speckle. Must equal the
    scene without the plane (the light lies in the plane, so it shadows nothing)."""
    hh = H + 1
    data = hc.camera_on_plane(W, hh)
    imgs = images(cache, "camera on plane", data)
    ref = reference(cache, "no plane", hc.camera_on_plane(W, hh, with_plane=False))
    assert_finite(imgs, "camera on plane")
    assert_matches(imgs, ref, "camera on a plane")
    assert hc.share_within(ref, hc.analytic_image(data)) >= MIN_SHARE


# --- closed meshes, needles and slivers ---------------------------------------------------------

def _octahedron():
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                  [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return trimesh.Trimesh(v, f, process=False)


def _mesh_targets(m, s):
    """Vertices, edge midpoints and edge thirds of mesh m scaled by s: (n, 3) float64."""
    v = np.asarray(m.vertices, dtype=np.float64) * s
    e = m.edges_unique
    return np.concatenate([v, 0.5 * (v[e[:, 0]] + v[e[:, 1]]),
                           (2 * v[e[:, 0]] + v[e[:, 1]]) / 3, (v[e[:, 0]] + 2 * v[e[:, 1]]) / 3])


def _closest_t(data, o, d, double, scene_dir=None):
    """Hit distance (inf on a miss) of rays o + t d (numpy (n, 3)) in `data`,
    traced with tracer.accel.traverse.closest_hit in the given precision."""
    with tracer.variant(double=double):
        scene = tracer.scene_from_dict(data, scene_dir=scene_dir)
        O, D = scene.device_rays(o, d)           # world -> the scene's camera-relative frame
        return np.asarray(closest_hit(scene, scene.features, O, D).t.numpy(), dtype=np.float64)


@pytest.mark.parametrize("scale", [1e-4, 1.0, 1e4], ids=["x1e-4", "x1", "x1e4"])
@pytest.mark.parametrize("shape", ["octahedron", "icosahedron"])
def test17_closed_mesh_rays_at_vertices_and_edges_never_leak(tmp_path_factory, shape, scale):
    """A closed octahedron / icosahedron (PLY, scaled by the mesh transform):
    rays from inside aimed exactly at every vertex and at points on every
    shared edge must hit (a non-watertight triangle test lets them slip
    between the two triangles of an edge), no farther than the target."""
    m = _octahedron() if shape == "octahedron" else trimesh.creation.icosahedron()
    path = tmp_path_factory.mktemp("mesh") / f"{shape}.ply"
    m.export(str(path))
    data = hc.scene([{"type": "trianglemesh", "file": str(path), "transform": {"scale": scale},
                      "material": hc.mat()}], [hc.light((0, 0, 0))],
                    position=(0, 0, -4 * scale), look_at=(0, 0, 0), width=8, height=8)
    p = _mesh_targets(m, scale)
    for origin in ((0.0, 0.0, 0.0), (0.1, -0.05, 0.07), (-0.3, 0.2, 0.25)):
        o = np.broadcast_to(np.asarray(origin) * scale, p.shape).copy()
        d = p - o
        dist = np.linalg.norm(d, axis=1)
        d /= dist[:, None]
        for double in (False, True):
            th = _closest_t(data, o, d, double)
            miss = ~np.isfinite(th)
            assert not miss.any(), (f"{'float64' if double else 'float32'}, origin {origin}: "
                                    f"{miss.sum()} of {len(th)} rays slipped through")
            assert np.all(th <= dist * (1 + 1e-4)), "hit beyond the surface"


def _flat_triangle_rays(v0, v1, v2, inside):
    """Rays along +z from z = -1 through points of a triangle in z = 0 given
    by barycentrics (n, 3) `inside`; returns o, d."""
    v = np.array([v0, v1, v2], dtype=np.float64)
    p = inside @ v
    o = p - np.array([0.0, 0.0, 1.0])
    d = np.broadcast_to(np.array([0.0, 0.0, 1.0]), o.shape).copy()
    return o, d


def _bary_grid():
    """Barycentrics inside (all >= 0.1) and outside (one = -0.5) a triangle."""
    g = np.linspace(0.1, 0.8, 8)
    ins = np.array([(a, b, 1 - a - b) for a in g for b in g if 1 - a - b >= 0.1])
    out = np.array([(-0.5, b, 1.5 - b) for b in g] + [(b, -0.5, 1.5 - b) for b in g] +
                   [(b, 1.5 - b, -0.5) for b in g])
    return ins, out


@pytest.mark.parametrize("kind", ["needle", "sliver"])
def test18_needle_and_sliver_triangles_hit_where_expected(kind):
    """Triangles of aspect ratio 1e6: a needle (one edge of 1e-6 against two of
    1) and a sliver (a vertex 1e-6 off the opposite edge of length 2). Rays
    through interior points must hit at t = 1 in both precisions, rays outside
    must miss (an edge test with a float32 tolerance loses the whole triangle
    or widens it a millionfold)."""
    if kind == "needle":
        v = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1e-6, 0.0))
    else:
        v = ((-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1e-6, 0.0))
    data = hc.scene([hc.triangle(*v)], [hc.light((0, 0, -2))], position=(0, 0, -3),
                    look_at=(0, 0, 0), width=8, height=8)
    ins, out = _bary_grid()
    for bary, hit in ((ins, True), (out, False)):
        o, d = _flat_triangle_rays(*v, bary)
        for double in (False, True):
            th = _closest_t(data, o, d, double)
            prec = "float64" if double else "float32"
            if hit:
                assert np.all(np.isfinite(th)), f"{kind} {prec}: {np.sum(~np.isfinite(th))} misses inside"
                np.testing.assert_allclose(th, 1.0, rtol=1e-5, err_msg=f"{kind} {prec}")
            else:
                assert not np.isfinite(th).any(), f"{kind} {prec}: {np.isfinite(th).sum()} hits outside"


# --- contacts and lights on surfaces ----------------------------------------------------------

def test19_sphere_resting_on_plane_no_light_leak_at_contact(cache):
    """A ball resting on a floor quad: the floor right at the contact lies in
    the ball's shadow. Shadow rays spawned with too large an offset start on
    the far side of the ball's bottom and leak light into the contact."""
    data = hc.sphere_on_plane(W, H)
    imgs = images(cache, "sphere on plane", data)
    exact = hc.analytic_image(data)
    assert_matches(imgs, exact, "sphere on plane vs closed form")
    # the floor within 0.5 of the contact that the closed form puts in shadow: ambient only
    o, d = hc.camera_rays(data)
    th = -o[:, 1] / d[:, 1]
    p = o + th[:, None] * d
    near = (np.linalg.norm(p[:, [0, 2]], axis=1) < 0.5) & (th > 0)
    ambient = hc.DEFAULT_KA * np.array(data["scene"]["shapes"][1]["material"]["diffusecolor"])
    dark = (near & np.all(np.abs(exact.reshape(-1, 3) - ambient) < 1e-9, axis=1)).reshape(H, W)
    assert dark.sum() >= 20                              # the contact shadow is in view
    assert_matches(imgs, exact, "contact shadow", mask=dark, min_share=1.0)


def test20_light_exactly_on_a_surface(cache):
    """A light lying exactly on a floor quad lights a ball above it: the shadow
    segment ends on the floor and must stop short of it (the floor must not
    occlude its own light); the floor itself gets n·l = 0 (ambient only)."""
    data = hc.light_on_surface(W, H)
    imgs = images(cache, "light on surface", data)
    assert_finite(imgs, "light on surface")
    exact = hc.analytic_image(data)
    ambient = np.array([hc.DEFAULT_KA * np.array(s["material"]["diffusecolor"])
                        for s in data["scene"]["shapes"]])
    shape = hc.render_image(data, True, aov="shape")[..., 0]
    lit_ball = (shape == 0) & (np.abs(exact - ambient[0]).max(axis=2) > 0.01)
    assert lit_ball.sum() >= 20                          # the light does light the ball
    assert_matches(imgs, exact, "ball lit by a light on the floor", mask=lit_ball)
    assert_matches(imgs, exact, "light on surface vs closed form")


def test21_light_inside_a_sphere_leaves_the_outside_dark(cache):
    """The only light is inside a closed ball: outside, every surface shows
    its ambient term only (the ball occludes the light from the floor, its
    outer surface faces away). A shadow ray that starts inside the ball (offset
    to the wrong side) or a one-sided test leaks light out."""
    data = hc.light_inside_sphere(W, H)
    imgs = images(cache, "light inside sphere", data)
    exact = hc.analytic_image(data)
    shapes = data["scene"]["shapes"]
    amb = np.array([hc.DEFAULT_KA * np.array(s["material"]["diffusecolor"]) for s in shapes])
    shape = hc.render_image(data, True, aov="shape")[..., 0].astype(int)
    bg = np.asarray(data["scene"]["backgroundcolor"])
    expect = np.where((shape >= 0)[..., None], amb[np.clip(shape, 0, None)], bg)
    np.testing.assert_allclose(hc.share_within(exact, expect), 1.0)   # closed form agrees
    assert_matches(imgs, expect, "light inside a sphere: ambient only outside")


def test22_light_at_a_hit_point(cache):
    """A light exactly where the centre pixel's primary ray hits the floor:
    p - x_l = 0 there, so l = 0/0 must not become NaN (the pixel and its
    shadow ray stay finite); the ball it lights and the rest of the floor
    match the closed form."""
    data = hc.light_at_hit_point(W, H)
    imgs = images(cache, "light at hit point", data)
    assert_finite(imgs, "light at hit point")
    exact = hc.analytic_image(data)
    shape = hc.render_image(data, True, aov="shape")[..., 0]
    lit_ball = (shape == 0) & (np.abs(exact - 0.1 * np.array([0.8, 0.5, 0.4])).max(axis=2) > 0.01)
    assert lit_ball.sum() >= 20
    assert_matches(imgs, exact, "ball lit by a light at a hit point", mask=lit_ball)
    assert_matches(imgs, exact, "light at a hit point vs closed form")


# --- dielectrics and exponents -----------------------------------------------------------------

def test23_refractive_index_exactly_one_is_invisible(cache):
    """A glass ball of index exactly 1 and ks 0 has F = 0 and bends nothing:
    the picture equals the wall behind it alone (0/0 in Fresnel at eta = 1,
    or refraction that divides by eta - 1, breaks it)."""
    imgs = images(cache, "eta 1", hc.eta_one(W, H))
    ref = reference(cache, "no glass", hc.eta_one(W, H, with_glass=False))
    assert_finite(imgs, "eta = 1")
    assert_matches(imgs, ref, "eta = 1 ball vs no ball")
    assert hc.share_within(ref, hc.analytic_image(hc.eta_one(W, H, False))) >= MIN_SHARE


def test24_refractive_index_100_matches_fresnel(cache):
    """A ball of index 100 before a white background, nbounces 1, ks 0: each
    pixel on the ball is exactly F(theta) for eta = 100 (~0.96 head on). Catches
    overflow/cancellation in the Fresnel terms and a refracted direction that
    is not unit length."""
    data = hc.eta_sphere(W, H, 100.0)
    imgs = images(cache, "eta 100", data)
    assert_finite(imgs, "eta 100")
    assert_matches(imgs, hc.eta_sphere_expected(data), "eta 100 vs exact Fresnel")


def test25_one_sphere_blinn_phong_closed_form(cache):
    """One sphere under one light: every pixel is the closed-form
    ambient + Blinn-Phong (SCENE_FORMAT.md's formula, ka default 0.1)."""
    data = hc.one_sphere(W, H)
    imgs = images(cache, "one sphere", data)
    assert_matches(imgs, hc.analytic_image(data), "one sphere vs closed form")


def test26_specular_exponent_zero_closed_form(cache):
    """Specular exponent 0: max(0, n·h)^0 = 1 wherever n·l > 0 (pow(0, 0) must
    be 1, and no log(0) * 0 = NaN inside pow)."""
    data = hc.one_sphere(W, H, ks=0.5, specularexponent=0)
    imgs = images(cache, "exp 0", data)
    assert_finite(imgs, "exponent 0")
    assert_matches(imgs, hc.analytic_image(data), "exponent 0 vs closed form")


def test27_specular_exponent_1e6_closed_form(cache):
    """Specular exponent 1e6: the highlight is a point; pow must stay finite
    (no inf * 0) and match the closed form."""
    data = hc.one_sphere(W, H, ks=0.5, specularexponent=1e6)
    imgs = images(cache, "exp 1e6", data)
    assert_finite(imgs, "exponent 1e6")
    assert_matches(imgs, hc.analytic_image(data), "exponent 1e6 vs closed form")


# --- deep trees, camera frames, extreme fields of view --------------------------------------------

def test28_two_facing_mirrors_nbounces_64_finish_and_stay_finite():
    """Two parallel mirrors (reflectivity 0.93: weight 0.93^64 > MIN_RAY_WEIGHT)
    with nbounces 64, the loader's maximum: the ray tree is 64 deep; the render
    must finish within a bounded time (no stack overflow, no unbounded
    loop), stay finite and agree between precisions."""
    data = hc.facing_mirrors(W, H, nbounces=64)
    imgs, secs = {}, {}
    for prec in PRECISIONS:
        t0 = time.perf_counter()
        imgs[prec] = hc.render_image(data, prec == "float64")
        secs[prec] = time.perf_counter() - t0
    assert all(s < 120 for s in secs.values()), f"render took {secs}"
    assert_finite(imgs, "facing mirrors")
    assert_matches(imgs, imgs["float64"], "facing mirrors (float64 reference)")


def test29_up_vector_1e_minus_5_from_view_direction(cache):
    """An up vector 1e-5 rad from the view direction still defines the frame
    exactly (|f x up| = 1e-5 normalises fine in float64 on the host), so the
    scene must render, and render the picture of up = its component across the
    view. 1e-7 rad is below the loader's MIN_PARALLEL_SINE (1e-6): a clear
    SceneError naming camera.upVector, not a NaN frame."""
    imgs = images(cache, "up 1e-5", hc.up_near_view(W, H, 1e-5))
    ref = reference(cache, "one sphere", hc.one_sphere(W, H))
    assert_finite(imgs, "up 1e-5")
    assert_matches(imgs, ref, "up vector 1e-5 from the view direction")
    with pytest.raises(tracer.SceneError, match="upVector"):
        tracer.scene_from_dict(hc.up_near_view(W, H, 1e-7))


def test30_fov_1e_minus_3_degrees(cache):
    """fov 1e-3 degrees aimed at a sphere's silhouette: pixel offsets of ~1e-7
    added to a unit forward vector; float32 must still resolve the pixels (no
    banding: every pixel column the same) and match the closed form."""
    data = hc.narrow_fov(W, H, 1e-3)
    imgs = images(cache, "fov 1e-3", data)
    exact = hc.analytic_image(data)
    assert 0.2 < np.mean(np.isfinite(hc.render_image(data, True, aov="depth"))) < 0.8
    assert_matches(imgs, exact, "fov 1e-3 vs closed form")


def test31_fov_179_degrees(cache):
    """fov 179 degrees: tan(fov/2) = 115, corner rays nearly perpendicular to
    the view; the picture matches the closed form."""
    data = hc.wide_fov(W, H, 179.0)
    imgs = images(cache, "fov 179", data)
    assert_finite(imgs, "fov 179")
    assert_matches(imgs, hc.analytic_image(data), "fov 179 vs closed form")


# --- the loader's limits ----------------------------------------------------------------------

def _limit_cases():
    """Scene dicts with values near the largest and smallest the loader accepts."""
    out = {}
    base = lambda: hc.one_sphere(16, 12)
    d = base(); d["scene"]["shapes"][0]["center"] = [3.0e38, 0.0, 0.0]; out["center_3e38"] = d
    d = base(); d["scene"]["shapes"][0]["radius"] = 3.0e38
    d["camera"]["position"] = [0, 0, -3.3e38]; out["radius_3e38"] = d
    d = base(); d["scene"]["shapes"][0]["radius"] = 1e-38; out["radius_1e-38"] = d
    d = base(); d["scene"]["shapes"][0]["radius"] = 1e-45; out["radius_1e-45"] = d
    d = base(); d["scene"]["shapes"][0]["radius"] = 1e-300; out["radius_1e-300"] = d
    d = base(); d["camera"]["position"] = [1e38, 1e38, 1e38]
    d["camera"]["lookAt"] = [1e38, 1e38, 2e38]; out["camera_at_1e38"] = d
    d = base(); d["camera"]["lookAt"] = [0.0, 0.0, 3.0e38]; out["lookat_3e38"] = d
    d = base(); d["scene"]["lightsources"][0]["position"] = [3.4e38, 3.4e38, 0.0]
    out["light_at_3.4e38"] = d
    d = base(); d["scene"]["lightsources"][0]["intensity"] = [3.0e38, 3.0e38, 3.0e38]
    out["intensity_3e38"] = d
    d = base(); d["scene"]["shapes"][0]["material"]["ks"] = 1.0
    d["scene"]["lightsources"] = [hc.light((2, 2.5, -3), (3e38,) * 3),
                                  hc.light((-2, 2.5, -3), (3e38,) * 3)]
    out["two_lights_3e38"] = d                       # each finite, their sum is not
    d = base(); d["scene"]["shapes"].append(hc.triangle((-3e38, -3e38, 5), (3e38, -3e38, 5),
                                                        (0, 3e38, 5)))
    out["triangle_3e38"] = d
    out["scene_x1e30"] = hc.transform_scene(base(), 1e30)
    out["scene_x1e-30"] = hc.transform_scene(base(), 1e-30)
    return out


LIMIT_CASES = _limit_cases()


@pytest.mark.parametrize("name", list(LIMIT_CASES))
def test32_coordinates_near_loader_limits_give_image_or_scene_error(name):
    """Values near the extremes a float32 scene may hold (|x| ~ 3e38, radii
    down to denormals, whole scenes scaled by 1e30 / 1e-30): the loader either
    rejects them with tracer.SceneError or the render is finite. Never NaN/Inf
    (r^2 overflowing, 1/|d| of an underflowed vector) and never another
    exception."""
    data = LIMIT_CASES[name]
    for double in (False, True):
        prec = "float64" if double else "float32"
        try:
            img = hc.render_image(data, double)
        except tracer.SceneError:
            continue
        except Exception as e:                           # noqa: BLE001 - that is the bug
            pytest.fail(f"{name} {prec}: {type(e).__name__} instead of SceneError: {e}")
        bad = ~np.isfinite(img)
        assert not bad.any(), f"{name} {prec}: {bad.sum()} NaN/Inf values"


# --- the library itself ------------------------------------------------------------------------

def test33_transform_scene_moves_every_position_and_length():
    """transform_scene (the tool of the invariance cases) scales then translates
    camera, lights, every shape kind and the mesh transform, and scales light
    intensity by s^2 in physical mode only: a mistake here would make the
    invariance tests compare different scenes."""
    data = hc.scene([hc.sphere((1, 2, 3), 0.5),
                     {"type": "cylinder", "center": [1, 0, 0], "axis": [0, 1, 0], "radius": 0.2,
                      "height": 0.3, "material": hc.mat()},
                     hc.triangle((0, 0, 1), (1, 0, 1), (0, 1, 1)),
                     hc.quad((0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 0)),
                     {"type": "trianglemesh", "file": "x.ply",
                      "transform": {"scale": 2.0, "translate": [1, 1, 1]}, "material": hc.mat()}],
                    [hc.light((0, 5, 0), (1, 1, 1))], position=(0, 0, -3), look_at=(0, 0, 0))
    data["camera"].update(type="thinlens", aperture=0.1, focusdistance=3.0)
    out = hc.transform_scene(data, 10.0, (1, 2, 3))
    sh = out["scene"]["shapes"]
    assert out["camera"]["position"] == [1, 2, -27] and out["camera"]["lookAt"] == [1, 2, 3]
    assert out["camera"]["aperture"] == pytest.approx(1.0) and out["camera"]["focusdistance"] == 30
    assert out["scene"]["lightsources"][0]["position"] == [1, 52, 3]
    assert out["scene"]["lightsources"][0]["intensity"] == [1, 1, 1]          # phong: no falloff
    assert sh[0]["center"] == [11, 22, 33] and sh[0]["radius"] == 5
    assert sh[1]["center"] == [11, 2, 3] and sh[1]["radius"] == 2 and sh[1]["height"] == 3
    assert sh[1]["axis"] == [0, 1, 0]
    assert sh[2]["v1"] == [11, 2, 13] and sh[3]["v2"] == [11, 2, 13]
    assert sh[4]["transform"] == {"scale": 20.0, "translate": [11, 12, 13]}
    data["rendermode"] = "physical"
    out = hc.transform_scene(data, 10.0)
    assert out["scene"]["lightsources"][0]["intensity"] == [100, 100, 100]
    assert data["scene"]["shapes"][0]["radius"] == 0.5                       # input untouched
