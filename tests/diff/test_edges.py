"""Primary-visibility derivatives by edge sampling (tracer.diff.edges): the
derivative of a silhouette-dominated loss (the sum of the image of a shape
over a black background) agrees with central differences of the Whitted
image, and the edge term leaves the primal image bit for bit unchanged."""
import os
import warnings

import drjit as dr
import numpy as np
import pytest

import tracer

from conftest import ROOT, mat, scene_dict
from gradkit import attach, central, forward, restore, reverse, with_and_without_edges

CLOCK = os.path.join(ROOT, "assets", "clock.ply")
LIGHT = [{"type": "pointlight", "position": [-3, 1, -2], "intensity": [1, 1, 1]}]


def sphere_scene(cx=0.1, **m):
    return tracer.scene_from_dict(scene_dict(
        [{"type": "sphere", "center": [cx, 0.05, 0], "radius": 0.7,
          "material": mat((0.8, 0.6, 0.4), ks=0.0, **m)}], lights=LIGHT, width=64, height=64))


def sphere_at_border():
    """Its right part outside the image: moving it along x moves one visible
    silhouette (the full sphere's d/dx is a near-cancellation of the
    interior and silhouette terms, see test03)."""
    return sphere_scene(cx=1.0)


def triangle_scene():
    return tracer.scene_from_dict(scene_dict(
        [{"type": "triangle", "v0": [-0.8, -0.6, 0.2], "v1": [0.9, -0.5, 0.0], "v2": [0.1, 0.8, 0.3],
          "material": mat((0.3, 0.7, 0.5), ks=0.0)}], lights=LIGHT, width=64, height=64))


def mesh_scene():
    return tracer.scene_from_dict(scene_dict(
        [{"type": "trianglemesh", "file": CLOCK,
          "transform": {"scale": 1.5, "rotate": [20, 30, 0], "translate": [0.1, 0.0, 0.0]},
          "material": mat((0.8, 0.5, 0.3), ks=0.0)}], lights=LIGHT, width=64, height=64))


def plane_scene():
    return tracer.scene_from_dict(scene_dict(
        [{"type": "plane", "v0": [-0.7, -0.6, 0.3], "v1": [0.8, -0.5, 0.3], "v2": [0.7, 0.6, 0.3],
          "v3": [-0.6, 0.5, 0.3], "material": mat((0.7, 0.7, 0.7), ks=0.0)}],
        lights=LIGHT, width=64, height=64))


def binary_scene():
    """The coursework's binary mode (1 on every shape): all of its
    derivative is the silhouettes'."""
    d = scene_dict([{"type": "sphere", "center": [0.1, 0.05, 0], "radius": 0.6,
                     "material": mat((0.8, 0.6, 0.4))},
                    {"type": "trianglemesh", "file": CLOCK,
                     "transform": {"scale": 1.2, "rotate": [20, 30, 0], "translate": [-0.5, 0.4, 0.5]},
                     "material": mat((0.8, 0.5, 0.3))}],
                   lights=LIGHT, width=64, height=64, mode="binary")
    return tracer.scene_from_dict(d)


def cylinder_scene():
    """A tilted capped cylinder: its body's tangent lines and both rims."""
    return tracer.scene_from_dict(scene_dict(
        [{"type": "cylinder", "center": [0.05, 0.0, 0.2], "axis": [0.3, 1, -0.2], "radius": 0.4,
          "height": 0.45, "material": mat((0.3, 0.6, 0.9), ks=0.0)}],
        lights=LIGHT, width=64, height=64, position=(0, 0.9, -3)))


def mirror_triangle_scene():
    """A half-mirror triangle reflecting a sphere beside the camera: its
    outline's jump is shaded with the children (face_jump's Whitted launch,
    which passed its opaque min_weight where a number was taken: a
    TypeError until tests/integrators/test_loops.py met it)."""
    return tracer.scene_from_dict(scene_dict(
        [{"type": "triangle", "v0": [-0.8, -0.6, 0.2], "v1": [0.9, -0.5, 0.2], "v2": [0.1, 0.8, 0.2],
          "material": mat((0.3, 0.7, 0.5), ks=0.0, isreflective=True, reflectivity=0.5)},
         {"type": "sphere", "center": [0.0, 0.0, -6.0], "radius": 1.5,
          "material": mat((0.9, 0.8, 0.2), ks=0.0)}],
        lights=[{"type": "pointlight", "position": [0, 2, -3.5], "intensity": [1, 1, 1]}] + LIGHT,
        width=64, height=64))


CASES = [(sphere_scene, "scene.shapes[0].radius", 0),
         (sphere_at_border, "scene.shapes[0].center", 0),
         (sphere_scene, "scene.shapes[0].center", 2),
         (triangle_scene, "scene.shapes[0].v0", 0),
         (triangle_scene, "scene.shapes[0].v2", 1),
         (plane_scene, "scene.shapes[0].v1", 0),
         (mesh_scene, "scene.shapes[0].transform.translate", 0),
         (mesh_scene, "scene.shapes[0].transform.translate", 1),
         (mesh_scene, "scene.shapes[0].transform.translate", 2),
         (mesh_scene, "scene.shapes[0].transform.rotate", 0),
         (mesh_scene, "scene.shapes[0].transform.scale", 0),
         (sphere_scene, "camera.position", 2),
         (mesh_scene, "camera.position", 2),
         (sphere_at_border, "camera.lookAt", 0),
         (sphere_scene, "camera.fov", 0),
         (binary_scene, "scene.shapes[0].radius", 0),
         (binary_scene, "scene.shapes[1].transform.rotate", 1),
         (binary_scene, "camera.position", 2),
         (cylinder_scene, "scene.shapes[0].radius", 0),
         (cylinder_scene, "scene.shapes[0].height", 0),
         (cylinder_scene, "scene.shapes[0].axis", 0),
         (mirror_triangle_scene, "scene.shapes[0].v0", 0)]


@pytest.mark.parametrize("maker,key,comp", CASES, ids=[f"{m.__name__}-{k.split('.', 1)[1]}-{c}"
                                                       for m, k, c in CASES])
def test01_silhouette_derivatives_match_central_differences(maker, key, comp):
    scene = maker()
    g, img = reverse(scene, key, comp, edge_samples=64)
    if maker is binary_scene:               # no interior: the image is 1 on every shape
        with pytest.raises(ValueError, match="binary mode.*edge_samples > 0"):
            reverse(scene, key, comp, edge_samples=0)
        tracer.traverse(scene).detach()
        interior = 0.0
    else:
        interior, _ = reverse(scene, key, comp, edge_samples=0)
    # (rotations are in degrees: a step of 0.2 moves the outline ~0.1 px)
    per = 180 / np.pi if key.endswith("rotate") else 1.0
    fd = central(scene, key, comp, h=0.2 if per != 1 else 1e-2)
    assert img.stats["edges"]["edge_samples"] > 100
    assert abs(fd) * per > 50
    assert abs(g - fd) <= 0.1 * abs(fd), (g, interior, fd)
    # the interior derivative alone is far off: the silhouette term matters here
    assert abs(interior - fd) > 0.2 * abs(fd), (g, interior, fd)


@pytest.mark.parametrize("maker,key", [(sphere_scene, "scene.shapes[0].center"),
                                       (triangle_scene, "scene.shapes[0].v1"),
                                       (mesh_scene, "scene.shapes[0].transform.translate")])
def test02_primal_image_is_bit_identical(maker, key):
    scene = maker()
    plain, on, off = with_and_without_edges(scene, key)
    assert on.stats["edges"] is not None and off.stats["edges"] is None
    assert np.array_equal(on.numpy(), off.numpy())
    if maker is not mesh_scene:
        # (a mesh whose translation carries gradients renders 1 ulp off in a
        # few pixels with or without the edge term: the single-path kernel
        # with gradient-carrying vertices rounds some hit points differently)
        assert np.array_equal(on.numpy(), plain)


def test03_thin_lens_edges_go_to_line_sampling():
    """Edge sampling projects through a pinhole; with a thin lens the line
    sampling of tracer.diff.chain_edges takes the edges seen directly instead
    (tests/diff/test_chain_edges.py test06 checks its derivatives)."""
    scene = sphere_scene()
    p = tracer.traverse(scene)
    _, base = attach(p, "scene.shapes[0].radius")
    feats = scene.features.replace(lens=True, jitter=True)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        img = tracer.render(scene, integrator="singlepath", spp=4, pattern="stratified",
                            features=feats)
    restore(p, "scene.shapes[0].radius", base)
    assert "edge_samples" not in img.stats["edges"] and img.stats["edges"]["chain_edges"] > 100


def test04_sphere_edge_term_is_the_projected_area_derivative():
    """A flat-coloured sphere (ambient only: no interior derivative): the
    derivative of the image sum is the colour times the derivative of the
    projected silhouette's area (a 20000-gon, differenced with h = 1e-4),
    within 1% for every centre component and the radius. This holds for the
    full sphere's d/dx too, which test01 cannot check against central
    differences of the lit sphere (the interior and silhouette terms nearly
    cancel there, and the interior estimate near grazing hits converges
    slowly: 1534, 1540, 1550 at 16, 64, 256 spp against about 1562)."""
    from tracer.diff import edges
    scene = sphere_scene(ka=1.0, kd=0.0)
    colour = float(tracer.render(scene, spp=1).numpy()[32, 32].sum())
    view = edges.View(scene.camera)
    c0, r0 = np.array(scene.host.sph_c[0], float), float(scene.host.sph_r[0])

    def area(c, r):
        circ = edges.sphere_circle(view, c, r)
        x = view.project(edges.circle_points(circ, np.linspace(0, 2 * np.pi, 20001)))
        return 0.5 * abs(np.sum(x[:-1, 0] * x[1:, 1] - x[1:, 0] * x[:-1, 1]))

    h = 1e-4
    for comp in range(4):
        e = np.zeros(3)
        if comp < 3:
            e[comp] = h
            exact = colour * (area(c0 + e, r0) - area(c0 - e, r0)) / (2 * h)
            g, _ = reverse(scene, "scene.shapes[0].center", comp, edge_samples=64)
        else:
            exact = colour * (area(c0, r0 + h) - area(c0, r0 - h)) / (2 * h)
            g, _ = reverse(scene, "scene.shapes[0].radius", 0, edge_samples=64)
        assert abs(g - exact) <= 0.01 * abs(exact) + 0.5, (comp, g, exact)


def test05_forward_mode_gives_the_reverse_mode_derivative():
    scene = triangle_scene()
    key = "scene.shapes[0].v0"
    g, _ = reverse(scene, key, 0, edge_samples=64)
    fwd = forward(scene, key, (1, 0, 0), edge_samples=64)
    assert abs(fwd - g) <= 1e-3 * abs(g), (fwd, g)


def test06_a_progressive_render_gets_the_edge_term():
    """A time- or error-bounded render with gradients adds the same edge
    terms as a fixed-spp one (before, it silently had the interior only)."""
    scene = sphere_scene()
    key = "scene.shapes[0].radius"
    fixed, _ = reverse(scene, key, 0, spp=16, edge_samples=64)
    p = tracer.traverse(scene)
    x, base = attach(p, key)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        img = tracer.render(scene, integrator="singlepath", target_error=1e-9, spp=16,
                            batch_spp=8, seed=1, edge_samples=64)
    dr.backward(dr.sum(img.tensor.array))
    g = float(dr.grad(x)[0])
    restore(p, key, base)
    assert img.stats["edges"]["edge_samples"] > 100
    fd = central(scene, key, 0)
    assert abs(g - fd) <= 0.1 * abs(fd), (g, fixed, fd)


def test07_point_sampled_pixels_get_no_edge_term():
    """Pattern "center" samples each pixel at one point: an edge moving
    across a pixel changes it only where it crosses the centre, so the
    derivative is the interior one, and no box-filter edge term is added."""
    scene = sphere_scene()
    p = tracer.traverse(scene)
    _, base = attach(p, "scene.shapes[0].radius")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        img = tracer.render(scene, integrator="singlepath", spp=1, pattern="center")
    restore(p, "scene.shapes[0].radius", base)
    assert img.stats["edges"] is None


PLACED_MESH = CLOCK      # (not the chair: its boxes cut through each other)


def placed_scene_data():
    """The project's clock rotated and scaled, a tilted cylinder and a floor
    below both (where shapes cut through each other, the curve of the cut
    is a discontinuity no edge sampling here covers: docs/derivatives.md, "What is
    differentiable")."""
    return scene_dict(
        [{"type": "trianglemesh", "file": PLACED_MESH,
          "transform": {"scale": 1.4, "rotate": [10, 35, -5], "translate": [-0.35, 0.1, 0.2]},
          "material": mat((0.8, 0.5, 0.3), ks=0.2)},
         {"type": "cylinder", "center": [0.5, -0.2, 0.1], "axis": [0.2, 1, -0.1], "radius": 0.22,
          "height": 0.3, "material": mat((0.3, 0.6, 0.9), ks=0.2)},
         {"type": "plane", "v0": [-3, -0.9, -2], "v1": [-3, -0.9, 3], "v2": [3, -0.9, 3],
          "v3": [3, -0.9, -2], "material": mat((0.7, 0.7, 0.7), ks=0.0)}],
        lights=LIGHT, width=48, height=48, position=(0.2, 0.6, -2.6))


# (key, component, power of the scale the derivative carries: d image / d x
# scales as 1/s for a length, not at all for an angle)
PLACED = [("scene.shapes[0].transform.rotate", 1, 0), ("scene.shapes[0].transform.scale", 0, 1),
          ("scene.shapes[1].radius", 0, 1), ("scene.shapes[1].height", 0, 1),
          ("scene.shapes[1].axis", 0, 0), ("camera.position", 0, 1)]
_placed_ref = {}


def placed_derivative(key, comp, scale=1.0, offset=(0.0, 0.0, 0.0)):
    from hard_cases import transform_scene
    scene = tracer.scene_from_dict(transform_scene(placed_scene_data(), scale, offset))
    g, img = reverse(scene, key, comp, spp=16, edge_samples=32, seed=1)
    assert img.stats["edges"]["edge_samples"] > 100
    return g


@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("scale,offset", [(1e-4, 0.0), (1e4, 0.0), (1.0, 1e5)],
                         ids=["x1e-4", "x1e4", "+1e5"])
def test09_rotation_cylinder_and_camera_derivatives_at_any_scale(scale, offset, double):
    """A mesh's rotation and scale, a cylinder's radius, height and axis and
    the camera's position differentiate the same in a scene scaled by 1e-4
    or 1e4 or moved 1e5 from the origin, in float32 and float64, as at unit
    scale in float32
    (once scaled: a length's derivative carries 1/s); the unit-scale
    derivatives themselves are checked against central differences in
    test01 and tests/diff/test_gradient_matrix.py."""
    off = tuple(float(v) for v in np.array([1.0, -0.3, 2.0]) * offset)
    for key, comp, power in PLACED:
        if key not in _placed_ref:
            _placed_ref[key] = placed_derivative(key, comp)
        ref = _placed_ref[key]
        with tracer.variant(double=double):
            g = placed_derivative(key, comp, scale, off) * scale ** power
        assert abs(g - ref) <= 0.05 * abs(ref), (key, g, ref)


def _barycentrics_by_slot(h, side, s):
    """The one-sided barycentrics as first written: a weight per slot,
    accumulated, from each sample's whole triangle (the oracle of test12)."""
    from tracer import tolerances as tol
    from tracer.diff.edges import INSIDE_ERRORS
    m = len(s)
    w = np.zeros((m, 3))
    ar = np.arange(m)
    w[ar, side[1]] += 1.0 - s
    w[ar, side[2]] += s
    V = np.asarray(h.tri_v[np.maximum(side[0], 0)], np.float64)
    A, B, C = V[ar, side[1]], V[ar, side[2]], V[ar, side[3]]
    e = B - A
    height = np.linalg.norm(np.cross(e, C - A), axis=1) / np.maximum(np.linalg.norm(e, axis=1),
                                                                      1e-300)
    bound = tol.gamma(7, tracer.T().double) * np.abs(V).sum(axis=2).max(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inward = np.clip(INSIDE_ERRORS * bound / height, 0.0, 0.5)
    inward = np.where(np.isfinite(inward), inward, 0.5)
    w = (1 - inward)[:, None] * w
    w[ar, side[3]] += inward
    return w[:, 1], w[:, 2]


@pytest.mark.parametrize("n_tri,m", [(50, 4000), (4000, 300)])
def test12_one_sided_barycentrics_are_the_accumulated_ones(n_tri, m):
    """face_jump's one-sided barycentrics, built per slot from three
    gathered vertices, are those of the weight-per-slot accumulation over
    the whole triangle bit for bit: on triangles of every scale (some
    degenerate, with repeated vertices), samples with distinct slots in any
    order, repeated slots and no triangle (row -1, slots 0), at s = 0, 1
    and between; with fewer and with more triangles than samples."""
    import types
    from tracer.diff.edges import _barycentrics
    rng = np.random.default_rng(n_tri)
    tv = rng.normal(size=(n_tri, 3, 3)) * 10.0 ** rng.integers(-4, 5, size=(n_tri, 1, 1))
    tv[::7, 1] = tv[::7, 0]                              # degenerate: a repeated vertex
    h = types.SimpleNamespace(tri_v=tv)
    row = rng.integers(-1, n_tri, m)
    perm = np.array([rng.permutation(3) for _ in range(m)])
    rep = rng.random(m) < 0.1                            # some slots repeated
    perm[rep, 1] = perm[rep, 0]
    perm[row < 0] = 0
    s = rng.random(m)
    s[::11], s[5::11] = 0.0, 1.0
    side = [row, perm[:, 0], perm[:, 1], perm[:, 2]]
    for mine, theirs in zip(_barycentrics(h, side, s), _barycentrics_by_slot(h, side, s)):
        assert np.array_equal(mine.view(np.uint64), theirs.view(np.uint64))


def test13_vertex_ids_weld_equal_positions_only(monkeypatch):
    """triangle_edges welds half-edges by vertex ids from a hash of their
    positions' bits: equal rows get one id, different rows different ids
    (-0.0 and 0.0 too, as the byte sort it replaced had them), also where
    every hash collides (the check falls back to sorting the bytes)."""
    from tracer.diff import edges
    rng = np.random.default_rng(5)
    P = rng.normal(size=(500, 3)) * 10.0 ** rng.integers(-4, 5, size=(500, 1))
    P = P[rng.integers(0, 500, 3000)]                 # each row ~6 times
    P[:5] = [0.0, 1.0, 2.0]
    P[5:8] = [-0.0, 1.0, 2.0]
    key = np.ascontiguousarray(P).view(np.dtype((np.void, 24))).ravel()
    truth = np.unique(key, return_inverse=True)[1].reshape(-1)

    def same_classes(ids):
        # one id per class and one class per id
        return len(np.unique(ids)) == len(np.unique(truth)) and \
            len(np.unique(np.stack([ids, truth], 1), axis=0)) == len(np.unique(truth))
    assert same_classes(edges._vertex_ids(P))
    assert edges._vertex_ids(P)[0] != edges._vertex_ids(P)[5]
    monkeypatch.setattr(edges, "_HASH", np.zeros(3, np.uint64))    # every hash the same
    assert same_classes(edges._vertex_ids(P))


def faceted_ball(subdivisions=2):
    """A flat-shaded icosphere (a PLY without normals), rotated and scaled
    unevenly, lit: every interior edge a crease between two faces."""
    import tempfile
    import trimesh
    path = os.path.join(tempfile.mkdtemp(), "faceted_ball.ply")
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(path)
    return tracer.scene_from_dict(scene_dict(
        [{"type": "trianglemesh", "file": path,
          "transform": {"scale": [0.8, 0.6, 0.7], "rotate": [15, 25, -10]},
          "material": mat((0.8, 0.5, 0.3), ks=0.3)}], lights=LIGHT, width=48, height=48))


def test14_light_positions_from_the_host_are_the_devices():
    """The shadow and crease terms read the lights' positions from the
    host's copy where no Dr.Jit value set them (a device read waits for
    every kernel launched before it): the same numbers as the device array,
    and a Dr.Jit value set through traverse() is read from the device."""
    from tracer.diff import edges
    scene = faceted_ball(1)
    key = "scene.lightsources[0].position"
    device = lambda: np.stack([np.asarray(dr.detach(scene.light_p)[k].numpy(), np.float64)
                               for k in range(3)], 1)
    p = tracer.traverse(scene)
    p[key] = [0.123456789, 1.5, -2.0]
    p.update()
    assert scene.light_p_on_host
    assert np.array_equal(edges.light_positions(scene), device())
    t = tracer.T()
    p[key] = t.Array3f(0.3, 1.1, -1.7)
    p.update()
    assert not scene.light_p_on_host
    assert np.array_equal(edges.light_positions(scene), device())
    np.testing.assert_allclose(edges.light_positions(scene)[0] + scene.host.origin,
                               [0.3, 1.1, -1.7], rtol=1e-6)


def test15_kept_edge_groups_follow_the_mesh():
    """triangle_edges keeps its view-independent grouping on the host scene
    for the positions it was found for: after the mesh turns, its edges are
    those found afresh, not those of the kept grouping."""
    from tracer.diff import edges
    scene = faceted_ball(1)
    view = edges.View(scene.camera)
    first = edges.triangle_edges(scene, view, None, mates=True)
    p = tracer.traverse(scene)
    p["scene.shapes[0].transform.rotate"] = [40, -30, 25]
    p.update()
    kept = edges.triangle_edges(scene, view, None, mates=True)
    scene.host._edge_groups_kept.clear()
    fresh = edges.triangle_edges(scene, view, None, mates=True)
    assert all(np.array_equal(x, y) for x, y in zip(kept, fresh))
    assert not all(np.array_equal(x, y) for x, y in zip(first, kept) if x.shape == y.shape) or \
        len(first[0]) != len(kept[0])
