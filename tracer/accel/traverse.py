"""BVH traversal: closest hit and any hit, as one Dr.Jit symbolic loop each.

Each loop iteration does one unit of work per lane, so the loop body stays
small (DRJIT_NOTES section 9): either it tests one primitive of the current
leaf, or it tests both child boxes of the current node (children's boxes are
stored in the parent), descends into the nearer child and pushes the farther
one, or it pops the stack. Traversal never carries gradients; it returns only
the preliminary hit (t, prim_ref, b1, b2).
"""
import drjit as dr

from .. import tolerances as tol
from ..geometry import CYLINDER, INDEX_MASK, INVALID_REF, SPHERE, TRIANGLE, TYPE_SHIFT
from ..geometry.cylinder import intersect_cylinder
from ..geometry.sphere import intersect_sphere
from ..geometry.triangle import RayShear, intersect_triangle
from ..types import T
from .bvh import LEAF_BIT, LEAF_SHIFT, MAX_DEPTH, NODE_WORDS

COUNT_MASK = (1 << LEAF_SHIFT) - 1
OFFSET_MASK = (1 << (31 - LEAF_SHIFT)) - 1


class PrelimHit:
    """Preliminary hit: t (inf on a miss), prim_ref (INVALID_REF on a miss), b1, b2."""

    def __init__(self, t, prim_ref, b1, b2):
        self.t, self.prim_ref, self.b1, self.b2 = t, prim_ref, b1, b2

    @property
    def valid(self):
        return self.prim_ref != INVALID_REF

    @classmethod
    def miss(cls, n):
        """n lanes that hit nothing (a scene without primitives)."""
        t = T()
        return cls(dr.full(t.Float, dr.inf, n), dr.full(t.UInt32, INVALID_REF, n),
                   dr.zeros(t.Float, n), dr.zeros(t.Float, n))


def gather_row(table, idx, stride, count, active=True, dtype=None):
    """Words 0..count-1 of row `idx` of a flat table with `stride` words per
    row, as `count` separate gathers (of `dtype`, default Float).

    Separate gathers, not ``dr.gather(Array4f, ...)``: Dr.Jit's packet gather
    (16 vector loads and a transpose per 4 words) measured 5-11% slower in
    the traversal on this AVX-512 CPU than the hardware gathers
    (examples/bench_traversal.py, 100k dragon), and it is used or not
    depending on the source buffer's alignment, which made the kernel (and
    its hash) depend on where numpy happened to allocate the scene arrays.
    """
    t = T()
    base = idx * stride
    return [dr.gather(dtype or t.Float, table, base + k, active) for k in range(count)]


def gather_triangle(scene, idx, active=True, table=None):
    """Three Array3f of triangle `idx` from a 9-floats-per-triangle table
    (default: vertices; scene.tri_nf: vertex normals)."""
    t = T()
    g = gather_row(scene.tri_f if table is None else table, idx, 9, 9, active)
    return t.Array3f(g[0], g[1], g[2]), t.Array3f(g[3], g[4], g[5]), t.Array3f(g[6], g[7], g[8])


def gather_sphere(scene, idx, active=True):
    t = T()
    g = gather_row(scene.sph_f, idx, 4, 4, active)
    return t.Array3f(g[0], g[1], g[2]), g[3]


def gather_cylinder(scene, idx, active=True):
    t = T()
    g = gather_row(scene.cyl_f, idx, 8, 8, active)
    return t.Array3f(g[0], g[1], g[2]), t.Array3f(g[4], g[5], g[6]), g[3], g[7]


def intersect_primitive(scene, features, ray, ref, tmax, active):
    """Test the primitive `ref` per lane. Returns (hit, t, b1, b2).

    Only the primitive types in `features` are compiled; with several types,
    each one's test runs in a symbolic `if` so a packet of lanes that all hold
    triangles skips the sphere code.
    """
    t = T()
    o, d, shear = ray
    kind = ref >> TYPE_SHIFT
    idx = ref & INDEX_MASK
    tests = []
    if features.triangles:
        def tri(idx, tmax, active):
            v0, v1, v2 = gather_triangle(scene, idx, active)
            return intersect_triangle(shear, v0, v1, v2, tmax)
        tests.append((TRIANGLE, tri))
    if features.spheres:
        def sph(idx, tmax, active):
            c, r = gather_sphere(scene, idx, active)
            hit, th = intersect_sphere(o, d, c, r, tmax)
            return hit, th, dr.zeros(t.Float, dr.width(th)), dr.zeros(t.Float, dr.width(th))
        tests.append((SPHERE, sph))
    if features.cylinders:
        def cyl(idx, tmax, active):
            c, a, r, h = gather_cylinder(scene, idx, active)
            hit, th, part = intersect_cylinder(o, d, c, a, r, h, tmax)
            return hit, th, part, dr.zeros(t.Float, dr.width(th))
        tests.append((CYLINDER, cyl))
    if len(tests) == 1:
        return tests[0][1](idx, tmax, active)

    # One symbolic `if` per type, in sequence (nesting them inside each
    # other's false branch made LLVM reject the module inside nested loops).
    z = dr.zeros(t.Float, dr.width(tmax))
    res = (dr.zeros(t.Bool, dr.width(tmax)), z, z, z)
    for k, fn in tests:
        res = dr.if_stmt(args=(idx, tmax, active) + res, cond=kind == k,
                         true_fn=lambda i, tm, a, *_r, _fn=fn: _fn(i, tm, a),
                         false_fn=lambda i, tm, a, *r: r)
    return res


def _box_test(lo, hi, o, inv_d, tmax):
    """Slab test of one box per lane (inv_d has no infinities, see _traverse).
    The far distance is widened by BOX_WIDEN so rounding never culls a
    primitive. Returns (hit, t_near)."""
    t0 = (lo - o) * inv_d
    t1 = (hi - o) * inv_d
    tn = dr.fmin(t0, t1)
    tf = dr.fmax(t0, t1)
    t_near = dr.fmax(dr.fmax(tn.x, tn.y), dr.fmax(tn.z, 0))
    t_far = dr.fmin(dr.fmin(tf.x, tf.y), dr.fmin(tf.z, tmax)) * tol.BOX_WIDEN
    return t_near <= t_far, t_near


@dr.syntax
def _traverse(scene, features, o, d, tmax, any_hit: bool, active):
    t = T()
    n = dr.width(o)
    shear = RayShear(o, d) if features.triangles else None
    ray = (o, d, shear)
    # Zero direction components become a tiny value of the same sign: 1/0 = inf
    # would give 0*inf = NaN for a ray in a slab's plane (found by the
    # watertightness test: rays from the origin along the axes missed boxes).
    inv_d = dr.rcp(dr.select(d == 0, dr.copysign(tol.TINY_DIRECTION, d), d))
    # Scenes of triangles only store them in leaf order: no prim_refs indirection.
    direct = scene.tri_leaf_order and not (features.spheres or features.cylinders)

    stack = dr.alloc_local(t.UInt32, MAX_DEPTH + 1)  # child references still to visit
    sp = dr.zeros(t.UInt32, n)                       # stack pointer: full width (DRJIT_NOTES bug 1)
    node = dr.zeros(t.UInt32, n)                     # interior node to expand next
    has_node = t.Bool(active) | dr.zeros(t.Bool, n)  # True: expand `node`; False: pop
    pi = dr.zeros(t.UInt32, n)                       # cursor in the current leaf
    pe = dr.zeros(t.UInt32, n)                       # end of the current leaf
    t_best = t.Float(tmax) + dr.zeros(t.Float, n)    # closest hit so far (or tmax)
    ref_best = dr.full(t.UInt32, INVALID_REF, n)     # its primitive
    b1 = dr.zeros(t.Float, n)
    b2 = dr.zeros(t.Float, n)
    live = t.Bool(active) | dr.zeros(t.Bool, n)      # lanes still traversing

    while dr.hint(live, label="tracer_traverse"):
        if pi < pe:
            # --- one primitive of the current leaf ---
            if dr.hint(direct, mode="scalar"):
                ref = pi                         # triangle table is in leaf order
            else:
                ref = dr.gather(t.UInt32, scene.prim_refs, pi)
            hit, th, hb1, hb2 = intersect_primitive(scene, features, ray, ref, t_best, live)
            if hit:
                t_best = th
                ref_best = ref
                b1 = hb1
                b2 = hb2
                if dr.hint(any_hit, mode="scalar"):
                    live = t.Bool(False)
            pi += 1
        else:
            go = t.Bool(False)
            child = t.UInt32(0)
            if has_node:
                # --- both children of `node`: visit the nearer, push the farther ---
                w = gather_row(scene.node_u, node, NODE_WORDS, 14, dtype=t.UInt32)  # 64-byte record
                g = [t.Float(dr.reinterpret_array(t.Float32, x)) for x in w[:12]]
                h0, tn0 = _box_test(t.Array3f(g[0], g[1], g[2]), t.Array3f(g[3], g[4], g[5]),
                                    o, inv_d, t_best)
                h1, tn1 = _box_test(t.Array3f(g[6], g[7], g[8]), t.Array3f(g[9], g[10], g[11]),
                                    o, inv_d, t_best)
                ref0, ref1 = w[12], w[13]
                first1 = (h1 & ~h0) | (h0 & h1 & (tn1 < tn0))
                if h0 & h1:
                    stack[sp] = dr.select(first1, ref0, ref1)
                    sp += 1
                go = h0 | h1
                child = dr.select(first1, ref1, ref0)
            if ~go:
                if sp > 0:
                    sp -= 1
                    child = stack[sp]
                    go = t.Bool(True)
                else:
                    live = t.Bool(False)
            if go:
                # a child reference (bvh.device_nodes): interior node index,
                # or LEAF_BIT | offset << LEAF_SHIFT | count
                has_node = (child & LEAF_BIT) == 0
                node = child
                first = (child >> LEAF_SHIFT) & OFFSET_MASK
                pi = dr.select(has_node, pi, first)
                pe = dr.select(has_node, pe, first + (child & COUNT_MASK))
    return t_best, ref_best, b1, b2


def closest_hit(scene, features, o, d, tmax=None, active=True):
    """Nearest hit of rays (o, d) in (0, tmax). Returns a PrelimHit."""
    t = T()
    n = dr.width(o)
    if scene.n_prims == 0:
        return PrelimHit.miss(n)
    if tmax is None:
        tmax = dr.full(t.Float, dr.inf, n)
    with dr.suspend_grad():
        th, ref, b1, b2 = _traverse(scene, features, dr.detach(o), dr.detach(d),
                                    dr.detach(tmax), False, active)
    th = dr.select(ref != INVALID_REF, th, dr.inf)
    return PrelimHit(th, ref, b1, b2)


def any_hit(scene, features, o, d, tmax, active=True):
    """True where some primitive lies in (0, tmax) along (o, d) (shadow rays)."""
    t = T()
    if scene.n_prims == 0:
        return dr.zeros(t.Bool, dr.width(o))
    with dr.suspend_grad():
        _, ref, _, _ = _traverse(scene, features, dr.detach(o), dr.detach(d),
                                 dr.detach(tmax), True, active)
    return ref != INVALID_REF
