"""BVH build and traversal against the brute-force oracle."""
import os
import subprocess
import sys

import numpy as np
import pytest

import tracer
from tracer.accel.brute import brute_force_intersect
import tracer.accel.bvh as bvh_mod
import tracer.accel.traverse as traverse_mod
from tracer.accel.bvh import LEAF_BIT, LEAF_SHIFT, build_bvh, device_nodes, sah_cost
from tracer.accel.traverse import any_hit, closest_hit
from tracer.geometry import INDEX_MASK, TYPE_SHIFT

from conftest import ROOT, mat, scene_dict


def random_scene(rng, n_sph=25, n_cyl=15, n_tri=150, n_quad=10):
    shapes = []
    for _ in range(n_sph):
        shapes.append({"type": "sphere", "center": rng.uniform(-2, 2, 3).tolist(),
                       "radius": float(rng.uniform(0.05, 0.4)), "material": mat()})
    for _ in range(n_cyl):
        shapes.append({"type": "cylinder", "center": rng.uniform(-2, 2, 3).tolist(),
                       "axis": rng.normal(size=3).tolist(), "radius": float(rng.uniform(0.05, 0.3)),
                       "height": float(rng.uniform(0.05, 0.5)), "material": mat()})
    for _ in range(n_tri):
        c = rng.uniform(-2, 2, 3)
        v = c + rng.normal(scale=0.3, size=(3, 3))
        shapes.append({"type": "triangle", "v0": v[0].tolist(), "v1": v[1].tolist(),
                       "v2": v[2].tolist(), "material": mat()})
    for _ in range(n_quad):
        c = rng.uniform(-2, 2, 3)
        a, b = rng.normal(scale=0.4, size=3), rng.normal(scale=0.4, size=3)
        shapes.append({"type": "plane", "v0": (c - a - b).tolist(), "v1": (c + a - b).tolist(),
                       "v2": (c + a + b).tolist(), "v3": (c - a + b).tolist(), "material": mat()})
    order = rng.permutation(len(shapes))
    return tracer.scene_from_dict(scene_dict([shapes[i] for i in order]))


def random_rays(rng, n, scene):
    """n random world-space rays in the scene's device coordinates."""
    o = rng.uniform(-2.5, 2.5, (n, 3))
    d = rng.normal(size=(n, 3))
    return scene.device_rays(o, d / np.linalg.norm(d, axis=1)[:, None])


def shape_of(scene, ref):
    h = scene.host
    ref = ref.astype(np.int64)
    kind, idx = ref >> TYPE_SHIFT, ref & INDEX_MASK
    out = np.full(len(ref), -1)
    for k, table in ((0, h.tri_shape), (1, h.sph_shape), (2, h.cyl_shape)):
        m = (kind == k) & (ref != 0xFFFFFFFF)
        out[m] = table[idx[m]]
    return out


@pytest.mark.parametrize("seed,schedule", [(1, "packet"), (2, "persistent")])
def test01_bvh_equals_brute_force_on_random_rays(seed, schedule):
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    o, d = random_rays(rng, 60_000, scene)                      # 2 seeds: 120k rays in all
    a = closest_hit(scene, scene.features, o, d, schedule=schedule)
    b = brute_force_intersect(scene, o, d)
    ta, tb = a.t.numpy(), b.t.numpy()
    sa, sb = shape_of(scene, a.prim_ref.numpy()), shape_of(scene, b.prim_ref.numpy())
    assert np.isfinite(ta).sum() > 10_000                 # the rays do hit things
    np.testing.assert_array_equal(np.isfinite(ta), np.isfinite(tb))
    np.testing.assert_array_equal(sa, sb)
    hit = np.isfinite(tb)
    assert np.max(np.abs(ta[hit] - tb[hit]) / tb[hit]) <= 1e-6


def test02_any_hit_agrees_with_closest_hit_distance(rng):
    scene = random_scene(rng, n_tri=60)
    o, d = random_rays(rng, 20_000, scene)
    t = tracer.T()
    tb = brute_force_intersect(scene, o, d).t.numpy()
    for tmax in (0.3, 1.0, 3.0):
        occluded = any_hit(scene, scene.features, o, d, t.Float(np.full(len(tb), tmax, np.float32)))
        np.testing.assert_array_equal(occluded.numpy(), tb < tmax)


def test01b_schedules_agree_with_mask_and_tmax(rng):
    """The persistent schedule (rays from a queue) gives the packet schedule's
    hits bit for bit, also for inactive lanes and a finite tmax."""
    scene = random_scene(rng)
    o, d = random_rays(rng, 70_000, scene)
    t = tracer.T()
    active = t.Bool(rng.random(70_000) < 0.8)
    tmax = t.Float(rng.uniform(0.5, 4.0, 70_000).astype(np.float32))
    a = closest_hit(scene, scene.features, o, d, tmax, active, schedule="packet")
    b = closest_hit(scene, scene.features, o, d, tmax, active, schedule="persistent")
    for x, y in ((a.t, b.t), (a.prim_ref, b.prim_ref), (a.b1, b.b1), (a.b2, b.b2)):
        np.testing.assert_array_equal(x.numpy(), y.numpy())
    act = active.numpy()
    assert np.isfinite(a.t.numpy()[act]).sum() > 5000 and not np.isfinite(a.t.numpy()[~act]).any()
    with pytest.raises(ValueError, match="schedule"):
        closest_hit(scene, scene.features, o, d, schedule="fast")


@pytest.mark.parametrize("kind", ["triangles", "spheres"])
def test01d_persistent_schedule_on_single_type_scenes(rng, kind):
    """Triangle-only scenes take the direct (leaf-order) path and keep no ray
    direction in the persistent loop, sphere-only ones keep no shear: same
    hits as the brute force."""
    if kind == "triangles":
        scene = random_scene(rng, n_sph=0, n_cyl=0, n_tri=400, n_quad=0)
        assert scene.tri_leaf_order and not (scene.features.spheres or scene.features.cylinders)
    else:
        scene = random_scene(rng, n_sph=60, n_cyl=0, n_tri=0, n_quad=0)
        assert not scene.features.triangles
    o, d = random_rays(rng, 70_000, scene)
    a = closest_hit(scene, scene.features, o, d, schedule="persistent")
    b = brute_force_intersect(scene, o, d)
    ta, tb = a.t.numpy(), b.t.numpy()
    assert np.isfinite(tb).sum() > 5000
    np.testing.assert_array_equal(np.isfinite(ta), np.isfinite(tb))
    np.testing.assert_array_equal(shape_of(scene, a.prim_ref.numpy()), shape_of(scene, b.prim_ref.numpy()))


def test01c_auto_schedule_follows_ray_coherence(rng):
    t = tracer.T()
    n = 70_000
    _, d_random = random_rays(rng, n, random_scene(rng, 1, 0, 0, 0))
    ang = np.linspace(-0.3, 0.3, n)
    d_camera = t.Array3f(t.Float(np.sin(ang).astype(np.float32)), t.Float(np.zeros(n, np.float32)),
                         t.Float(np.cos(ang).astype(np.float32)))
    assert traverse_mod._schedule("auto", d_random, n) == "persistent"
    assert traverse_mod._schedule("auto", d_camera, n) == "packet"
    assert traverse_mod._schedule("auto", d_random, 1000) == "packet"      # small batch
    assert traverse_mod._schedule("persistent", d_camera, n) == "persistent"


def test01d_coherent_rays_use_while_while_step_with_the_same_hits(rng):
    # auto traces a large coherent batch with _step_while_while: same hits as
    # the packet schedule's _step and as brute force (spheres, cylinders and
    # triangles, so the prim_refs indirection and every type's test run)
    t = tracer.T()
    scene = random_scene(rng)
    n = 70_000
    a = np.linspace(-0.6, 0.6, n)
    o = np.tile([0.0, 0.0, -3.0], (n, 1))
    d = np.stack([np.sin(a), 0.3 * np.cos(7 * a), np.cos(a)], axis=1)
    O, D = scene.device_rays(o, d / np.linalg.norm(d, axis=1)[:, None])
    assert traverse_mod._plan("auto", D, n) == ("packet", traverse_mod._step_while_while)
    h = closest_hit(scene, scene.features, O, D)
    p = closest_hit(scene, scene.features, O, D, schedule="packet")
    b = brute_force_intersect(scene, O, D)
    assert np.isfinite(h.t.numpy()).sum() > n // 10
    for x, y in ((h, p), (h, b)):
        assert np.array_equal(x.t.numpy(), y.t.numpy())
        assert np.array_equal(x.prim_ref.numpy(), y.prim_ref.numpy())
        assert np.array_equal(x.b1.numpy(), y.b1.numpy())


@pytest.mark.parametrize("seed", range(6))
def test01f_small_scenes_traced_without_the_bvh_give_its_hits(seed, monkeypatch):
    """Scenes of at most UNROLL_MAX primitives are traced without their BVH
    (each primitive in turn behind the root's box): closest_hit's auto
    schedule gives the BVH's hits bit for bit (t, primitive, barycentrics),
    with inactive lanes and a finite tmax, and any_hit its occlusion, on
    1-8 primitives of every type (a quad is two triangles); a scene of
    more than UNROLL_MAX takes the BVH."""
    rng = np.random.default_rng(100 + seed)
    n_sph, n_cyl, n_quad = (int(x) for x in rng.integers(0, 3, 3))
    n_quad = min(n_quad, 1)
    n_tri = int(rng.integers(0 if n_sph + n_cyl + n_quad else 1,
                             8 - n_sph - 2 * n_cyl - 2 * n_quad + 1))     # (a cylinder counts twice)
    scene = random_scene(rng, n_sph, n_cyl, n_tri, n_quad)
    assert traverse_mod.unrolls(scene) and scene.n_prims == n_sph + n_cyl + n_tri + 2 * n_quad
    n = 20_000
    t = tracer.T()
    # rays from around the root's box through random points of it
    lo, hi = (np.array([c.numpy()[0] for c in b]) for b in (scene.root_lo, scene.root_hi))
    o = rng.uniform(lo - 1, hi + 1, (n, 3))
    d = rng.uniform(lo, hi, (n, 3)) - o
    d /= np.linalg.norm(d, axis=1)[:, None]
    o, d = (t.Array3f(*(t.Float(x[:, k].astype(np.float32)) for k in range(3))) for x in (o, d))
    active = t.Bool(rng.random(n) < 0.9)
    tmax = t.Float(rng.uniform(0.5, 6.0, n).astype(np.float32))
    a = closest_hit(scene, scene.features, o, d, tmax, active)
    b = closest_hit(scene, scene.features, o, d, tmax, active, schedule="packet")   # the BVH
    assert np.isfinite(b.t.numpy()).sum() > 200                 # the rays do hit things
    for x, y in ((a.t, b.t), (a.prim_ref, b.prim_ref), (a.b1, b.b1), (a.b2, b.b2)):
        assert np.array_equal(x.numpy(), y.numpy())
    occluded = any_hit(scene, scene.features, o, d, tmax, active).numpy()
    monkeypatch.setattr(traverse_mod, "UNROLL_MAX", 0)
    assert not traverse_mod.unrolls(scene)
    assert np.array_equal(occluded, any_hit(scene, scene.features, o, d, tmax, active).numpy())
    assert occluded.any()
    monkeypatch.undo()
    scene = random_scene(rng, 0, 5, 0, 0)             # 5 cylinders: 10 > UNROLL_MAX
    assert not traverse_mod.unrolls(scene)


def test01e_wide_and_binary_layouts_give_the_same_hits(rng):
    """The 4-wide quantised layout (tracer.accel.wide) finds the binary
    layout's hits bit for bit: both schedules, mask and tmax, any-hit."""
    scene = random_scene(rng)
    o, d = random_rays(rng, 70_000, scene)
    t = tracer.T()
    active = t.Bool(rng.random(70_000) < 0.9)
    tmax = t.Float(rng.uniform(0.5, 6.0, 70_000).astype(np.float32))
    out = {}
    for width in (2, 4):
        assert scene.use_node_width(width) == width
        out[width] = [closest_hit(scene, scene.features, o, d, tmax, active, schedule=s)
                      for s in ("packet", "persistent")]
        out[width].append(any_hit(scene, scene.features, o, d, tmax, active))
    for a, b in zip(out[2][:2], out[4][:2]):
        for x, y in ((a.t, b.t), (a.prim_ref, b.prim_ref), (a.b1, b.b1), (a.b2, b.b2)):
            np.testing.assert_array_equal(x.numpy(), y.numpy())
    np.testing.assert_array_equal(out[2][2].numpy(), out[4][2].numpy())
    assert np.isfinite(out[4][0].t.numpy()).sum() > 10_000


def test03_build_covers_every_primitive_once_and_boxes_contain_children(rng, monkeypatch):
    lo = rng.uniform(-1, 1, (5000, 3))
    hi = lo + rng.uniform(0, 0.1, (5000, 3))
    check_tree(build_bvh(lo, hi), lo, hi, rng)
    # the two-thread build (root split, halves joined) on the same input
    monkeypatch.setattr(bvh_mod, "PARALLEL_MIN", 1000)
    b = build_bvh(lo, hi, threads=2)
    assert b.n_nodes == 1 + sum(build_bvh(lo[p], hi[p], threads=1).n_nodes
                                for p in bvh_mod._root_split(lo, hi, bvh_mod.N_BINS))
    check_tree(b, lo, hi, rng)


@pytest.mark.parametrize("n", [1, 2, 7, 5000])
def test03e_refit_keeps_the_tree_and_bounds_moved_primitives(rng, n):
    lo = rng.uniform(-1, 1, (n, 3))
    hi = lo + rng.uniform(0, 0.1, (n, 3))
    b = build_bvh(lo, hi)
    same = bvh_mod.refit(b, lo, hi)
    assert np.array_equal(same.node_f, b.node_f)          # the build's boxes, exactly
    shift = rng.normal(scale=0.5, size=(n, 3))
    moved = bvh_mod.refit(b, lo + shift, hi + shift)
    assert moved.node_u is b.node_u and moved.prim_order is b.prim_order
    check_tree(moved, lo + shift, hi + shift, rng)
    if n > 2:
        assert not np.array_equal(moved.node_f, b.node_f)


def check_tree(b, lo, hi, rng):
    """Every primitive in exactly one leaf, child boxes contain their
    primitives, leaves of at most 4, an interior first child right after
    its parent (depth-first)."""
    n = len(lo)
    assert sorted(b.prim_order.tolist()) == list(range(n))
    nf = b.node_f.reshape(-1, 12)
    nu = b.node_u.reshape(-1, 4)
    first = np.flatnonzero(nu[:, 1] == 0)
    assert np.array_equal(nu[first, 0], first + 1)

    def prims_under(off, cnt):
        if cnt:
            return b.prim_order[off:off + cnt]
        return np.concatenate([prims_under(nu[off, 0], nu[off, 1]), prims_under(nu[off, 2], nu[off, 3])])

    for node in rng.choice(b.n_nodes, min(50, b.n_nodes), replace=False):
        for k in range(2):
            p = prims_under(nu[node, 2 * k], nu[node, 2 * k + 1])
            assert np.all(lo[p] >= nf[node, 6 * k:6 * k + 3] - 1e-7)
            assert np.all(hi[p] <= nf[node, 6 * k + 3:6 * k + 6] + 1e-7)
    leaf_sizes = [c for i in range(b.n_nodes) for c in (nu[i, 1], nu[i, 3]) if c]
    assert max(leaf_sizes) <= 4


def test03b_tree_costs_no_more_than_the_numpy_build(rng):
    """The tree's SAH cost (node visits plus primitive tests, by area) is at
    most the 177.44 that the earlier level-by-level numpy build (binned SAH
    on samples, Morton median and exact sweeps below) gave on this input,
    and the exact sweep of small nodes costs no more than binning them."""
    c = rng.uniform(-1, 1, (20000, 3)) * [1, 0.3, 0.6]
    lo, hi = c - rng.uniform(0, 0.05, (20000, 3)), c + rng.uniform(0, 0.05, (20000, 3))
    cost = {}
    for m in (1, 16):
        b = build_bvh(lo, hi, sweep_max=m)
        check_tree(b, lo, hi, rng)
        cost[m] = sah_cost(b)
    assert cost[16] <= cost[1] and cost[16] < 177.44


def test03c_device_node_records_decode_to_the_tree(rng):
    lo = rng.uniform(-1, 1, (3000, 3))
    b = build_bvh(lo, lo + 0.05)
    rec = device_nodes(b).reshape(-1, 16)
    np.testing.assert_array_equal(rec[:, :12].view(np.float32), b.node_f.reshape(-1, 12))
    nu = b.node_u.reshape(-1, 2)
    ref = rec[:, 12:14].reshape(-1).astype(np.int64)
    leaf = (ref & LEAF_BIT) != 0
    np.testing.assert_array_equal(leaf, nu[:, 1] > 0)
    np.testing.assert_array_equal(np.where(leaf, (ref & ~LEAF_BIT) >> LEAF_SHIFT, ref), nu[:, 0])
    np.testing.assert_array_equal(np.where(leaf, ref & 7, 0), nu[:, 1])


@pytest.mark.parametrize("n,offset,flat", [(1, 0.0, False), (7, 0.0, False), (5000, 0.0, False),
                                           (5000, 1e6, False), (3000, 0.5, True)])
def test03f_wide_records_contain_the_binary_boxes(rng, n, offset, flat):
    """Every primitive sits in exactly one leaf of the collapsed tree (the
    one-primitive root references its leaf twice), each decoded child box
    contains its primitives (far from the origin too, and for a flat axis),
    and records survive a refit."""
    from tracer.accel.wide import decode4, device_nodes4
    lo = rng.uniform(-1, 1, (n, 3)) + offset
    hi = lo + rng.uniform(0, 0.05, (n, 3))
    if flat:
        lo[:, 2] = hi[:, 2] = offset
    b = build_bvh(lo, hi)
    for tree, l, h in ((b, lo, hi), (bvh_mod.refit(b, lo + 0.3 * lo[::-1], hi + 0.3 * lo[::-1]),
                                     lo + 0.3 * lo[::-1], hi + 0.3 * lo[::-1])):
        blo, bhi, ref = decode4(device_nodes4(tree))
        seen = np.zeros(n, int)
        stack, depth = [(0, 1)], 0
        while stack:
            node, level = stack.pop()
            depth = max(depth, level)
            for c in range(4):
                r = int(ref[node, c])
                if r == 0:
                    continue
                if r & LEAF_BIT:
                    off, cnt = (r & ~LEAF_BIT) >> LEAF_SHIFT, r & 7
                    p = tree.prim_order[off:off + cnt]
                    seen[p] += 1
                    assert np.all(l[p] >= blo[node, c]) and np.all(h[p] <= bhi[node, c])
                else:
                    stack.append((r, level + 1))
        assert np.all(seen == (2 if n == 1 else 1))
        assert depth <= tree.depth


def test03g_wide_layout_refuses_boxes_it_cannot_quantise():
    from tracer.accel.wide import device_nodes4
    lo = np.array([[0.0, 0, 0], [-1e300, 0, 0], [2, 2, 2]])   # float32: -inf
    b = build_bvh(lo, lo + 1)
    assert device_nodes4(b) is None


def test04_single_primitive_and_identical_centroids():
    b = build_bvh(np.zeros((1, 3)), np.ones((1, 3)))
    assert b.n_nodes == 1 and list(b.prim_order) == [0]
    # 100 identical boxes: no SAH plane exists; the build must still terminate with small leaves.
    b = build_bvh(np.zeros((100, 3)), np.ones((100, 3)))
    assert sorted(b.prim_order.tolist()) == list(range(100))
    nu = b.node_u.reshape(-1, 4)
    assert max(c for i in range(b.n_nodes) for c in (nu[i, 1], nu[i, 3])) <= 4


@pytest.mark.parametrize("n", [2, 3, 5, 6])
def test04b_a_handful_of_primitives_is_built_without_the_compiled_builder(rng, n):
    """At most 2 * MAX_LEAF primitives: a root of two leaves split at the
    median centroid of the widest axis, and the numba builder is neither
    imported nor loaded (0.4 s of a CLI run)."""
    lo = rng.uniform(-1, 1, (n, 3))
    hi = lo + rng.uniform(0, 0.1, (n, 3))
    b = build_bvh(lo, hi)
    check_tree(b, lo, hi, rng)
    assert b.n_nodes == 1 and b.n_leaves == 2
    nu = b.node_u.reshape(-1, 4)
    assert (nu[0, 1], nu[0, 3]) == (n // 2, n - n // 2)
    c = 0.5 * (lo + hi)
    axis = np.argmax(c.max(0) - c.min(0))
    left, right = b.prim_order[:n // 2], b.prim_order[n // 2:]
    assert c[left, axis].max() <= c[right, axis].min()


def test04c_a_small_scene_renders_without_importing_numba():
    code = ("import sys, tracer; tracer.render(tracer.load_scene('scenes/02_sphere.json', "
            "width=8)); print('numba' in sys.modules)")
    root = ROOT
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[-1] == "False"


@pytest.mark.parametrize("double", [False, True], ids=["f32", "f64"])
@pytest.mark.parametrize("case", range(6), ids=["x1e-4", "x1", "x1e4", "t1e3", "t1e5", "far1e5"])
def test01g_small_scenes_without_the_bvh_at_any_scale(case, double, monkeypatch):
    """The unrolled path and the BVH give the same hits at scales 1e-4..1e4
    and 1e3..1e5 from the origin (camera moved along, or left behind), in
    float32 and float64: a sphere, a cylinder, a triangle and a quad (5
    primitives, a cylinder counting twice: 6) hit by rays from the camera,
    closest hits and occlusion bit for bit."""
    import geomkit as gk
    scale, trans, along = gk.CASES[case]
    w = lambda p: gk.world(p, scale, trans).tolist()
    m = mat()
    shapes = [{"type": "sphere", "center": w([-0.6, 0.2, 0.5]), "radius": 0.4 * scale,
               "material": m},
              {"type": "cylinder", "center": w([0.5, -0.1, 0.8]), "axis": [0.3, 1.0, 0.2],
               "radius": 0.25 * scale, "height": 0.8 * scale, "material": m},
              {"type": "triangle", "v0": w([-0.3, -0.6, 0.2]), "v1": w([0.4, -0.5, 0.4]),
               "v2": w([0.0, 0.3, 0.3]), "material": m},
              {"type": "plane", "v0": w([-2, -0.8, -1]), "v1": w([-2, -0.8, 3]),
               "v2": w([2, -0.8, 3]), "v3": w([2, -0.8, -1]), "material": m}]
    rng = np.random.default_rng(case)
    with tracer.variant(double=double):
        scene = gk.load(shapes, gk.camera_of(scale, trans, along))
        assert traverse_mod.unrolls(scene)
        n = 20_000
        cam = gk.camera_of(scale, trans, along)
        # towards points of the unit frame's [-1, 1] x [-0.9, 0.6] x {0.4}
        aim = gk.world(np.stack([rng.uniform(-1, 1, n), rng.uniform(-0.9, 0.6, n),
                                 np.full(n, 0.4)], axis=1), scale, trans)
        d = aim - cam
        o, D = scene.device_rays(np.tile(cam, (n, 1)), d / np.linalg.norm(d, axis=1)[:, None])
        t = tracer.T()
        tmax = t.Float(np.linalg.norm(d, axis=1) * rng.uniform(0.5, 1.5, n))
        a = closest_hit(scene, scene.features, o, D)
        b = closest_hit(scene, scene.features, o, D, schedule="packet")            # the BVH
        kinds = set((b.prim_ref.numpy()[np.isfinite(b.t.numpy())].astype(np.int64) >> TYPE_SHIFT))
        assert kinds == {0, 1, 2}, kinds                   # every type is hit
        for x, y in ((a.t, b.t), (a.prim_ref, b.prim_ref), (a.b1, b.b1), (a.b2, b.b2)):
            assert np.array_equal(x.numpy(), y.numpy())
        occluded = any_hit(scene, scene.features, o, D, tmax).numpy()
        monkeypatch.setattr(traverse_mod, "UNROLL_MAX", 0)
        assert np.array_equal(occluded, any_hit(scene, scene.features, o, D, tmax).numpy())
        assert 0 < occluded.sum() < n


@pytest.mark.parametrize("name", ["06_reflection.json", "07_refraction.json", "13_thinlens.json",
                                  "09_textured_plane.json"])
def test01h_small_scenes_render_the_bvh_images(name, monkeypatch):
    """A render of a small scene without its BVH is the one through it bit
    for bit: mirrors, glass, a thin lens and textures, shadows (any-hit)
    and the Whitted tree, stratified and single-path."""
    from conftest import SCENES
    s = tracer.load_scene(os.path.join(SCENES, name), width=32, height=24)
    assert traverse_mod.unrolls(s)
    unrolled = [tracer.render(s, spp=4, pattern="stratified").numpy(),
                tracer.render(s, spp=2, integrator="singlepath", seed=3).numpy()]
    monkeypatch.setattr(traverse_mod, "UNROLL_MAX", 0)
    s = tracer.load_scene(os.path.join(SCENES, name), width=32, height=24)
    bvh = [tracer.render(s, spp=4, pattern="stratified").numpy(),
           tracer.render(s, spp=2, integrator="singlepath", seed=3).numpy()]
    for a, b in zip(unrolled, bvh):
        assert np.array_equal(a, b)
        assert a.std() > 0.01                       # a picture, not a flat field
