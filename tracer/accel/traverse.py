"""BVH traversal: closest hit and any hit as a Dr.Jit symbolic loop.

Each loop iteration does one unit of work per lane (:func:`_step`), so the
loop body stays small (DRJIT_NOTES section 9): either it tests one primitive
of the current leaf, or it tests the child boxes of the current node
(children's boxes are stored in the parent: two in the binary layout, four
quantised ones in the 4-wide layout of tracer.accel.wide, the default),
descends into the nearest hit child and pushes the others, or it pops the
stack. Two schedules drive it:
packet (:func:`_traverse`, lane i traces ray i: coherent rays, and anything
traced inside another symbolic loop) and persistent
(:func:`_traverse_persistent`, lanes take rays from a queue: large top-level
batches of incoherent rays); :func:`closest_hit` chooses, and for large
top-level batches of coherent rays runs the packet loop with
:func:`_step_while_while` (node steps and leaf tests in separate inner
loops) instead of :func:`_step`. Traversal never
carries gradients; it returns only the preliminary hit (t, prim_ref, b1, b2).
"""
import dataclasses
from dataclasses import dataclass

import drjit as dr

from .. import tolerances as tol
from ..geometry import CYLINDER, INDEX_MASK, INVALID_REF, SPHERE, TRIANGLE, TYPE_SHIFT, gather_row
from ..geometry import cylinder, sphere, triangle
from ..geometry.triangle import RayShear
from ..types import T
from .bvh import LEAF_BIT, LEAF_SHIFT, MAX_DEPTH, NODE_WORDS
from .wide import WIDE_STACK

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


def _tests(scene, features, ray):
    """{primitive type: test(idx, tmax, active) -> (hit, t, b1, b2)} for the
    types in `features`."""
    t = T()
    o, d, shear = ray
    tests = {}
    if features.triangles:
        def tri(idx, tmax, active):
            v0, v1, v2 = triangle.gather(scene, idx, active)
            return triangle.intersect(shear, v0, v1, v2, tmax, features.edge_fallback,
                                     features.triangle_t_bound)
        tests[TRIANGLE] = tri
    if features.spheres:
        def sph(idx, tmax, active):
            c, r, flagged = sphere.gather(scene, idx, active)
            hit, th = sphere.intersect(o, d, c, r, tmax, flagged, features.precise_quadrics)
            return hit, th, dr.zeros(t.Float, dr.width(th)), dr.zeros(t.Float, dr.width(th))
        tests[SPHERE] = sph
    if features.cylinders:
        def cyl(idx, tmax, active):
            c, a, r, h, flagged = cylinder.gather(scene, idx, active)
            hit, th, part = cylinder.intersect(o, d, c, a, r, h, tmax, flagged,
                                               features.precise_quadrics)
            return hit, th, part, dr.zeros(t.Float, dr.width(th))
        tests[CYLINDER] = cyl
    return tests


def intersect_primitive(scene, features, ray, ref, tmax, active):
    """Test the primitive `ref` per lane. Returns (hit, t, b1, b2).

    Only the primitive types in `features` are compiled; with several types,
    each one's test runs in a symbolic `if` so a packet of lanes that all hold
    triangles skips the sphere code.
    """
    t = T()
    kind = ref >> TYPE_SHIFT
    idx = ref & INDEX_MASK
    tests = list(_tests(scene, features, ray).items())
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


def _min(a, b):
    # a < b ? a : b is exactly x86's MINPS (one instruction); dr.fmin is
    # llvm.minnum, whose NaN rules cost a compare and a blend more (+5%
    # coherent, +3% incoherent rays/s, 100k dragon). The box test never sees
    # a NaN: inv_d is finite (_inv_dir) and so are the boxes.
    return dr.select(a < b, a, b)


def _max(a, b):
    return dr.select(a > b, a, b)


def _box_test(lo, hi, o, inv_d, tmax):
    """Slab test of one box per lane (inv_d has no infinities, see _inv_dir).
    Returns (hit, t_near) (:func:`_slab_span`)."""
    t0 = (lo - o) * inv_d
    t1 = (hi - o) * inv_d
    return _slab_span(_min(t0, t1), _max(t0, t1), tmax)


def _slab_span(tn, tf, tmax, widen=tol.BOX_WIDEN):
    """Per-axis entry and exit distances (Array3f) -> (hit, t_near) of the
    box they bound along the ray within [0, tmax]. The far distance is
    widened by `widen` so rounding never culls a primitive."""
    t_near = _max(_max(tn.x, tn.y), _max(tn.z, 0))
    t_far = _min(_min(tf.x, tf.y), _min(tf.z, tmax)) * widen
    return t_near <= t_far, t_near


def _node_words(scene, node):
    """Words 0-13 of node record `node` (bvh.device_nodes: 12 box floats, 2
    child references; the wide records alike) as UInt32, read as 64-bit
    words: the record's 8 in one packet gather (gather_row), or, with
    TRACER_PACKET_GATHER=0, 7 hardware gathers (half the instructions of 14
    32-bit ones; on the Intel machine that was 1.12x on coherent camera
    rays, 1.01x incoherent, 100k dragon)."""
    t = T()
    w = gather_row(scene.node_w, node, NODE_WORDS // 2, 7, dtype=t.UInt64)
    return [t.UInt32(x & 0xFFFFFFFF) if half == 0 else t.UInt32(x >> 32)
            for x in w for half in range(2)]


def _inv_dir(d):
    # Zero direction components become a tiny value of the same sign: 1/0 = inf
    # would give 0*inf = NaN for a ray in a slab's plane (found by the
    # watertightness test: rays from the origin along the axes missed boxes).
    return dr.rcp(dr.select(d == 0, dr.copysign(tol.TINY_DIRECTION, d), d))


@dataclass
class TraversalState:
    """One ray's traversal state per lane: the loop state of both schedules
    (and of the brute-force oracle, which walks all primitives as one leaf).
    A Dr.Jit PyTree, so it can be carried by symbolic loops and ifs. Symbolic
    code unpacks it into local variables (fields()) and builds a new one at
    the end: updating its attributes in place inside the @dr.syntax step
    hung the traversal (lanes never finished) and gave the oracle wrong hits
    (Dr.Jit 1.5)."""
    sp: object          # UInt32 stack pointer (full width: DRJIT_NOTES bug 1)
    node: object        # UInt32 interior node to expand next
    has_node: object    # Bool, True: expand `node`; False: pop
    pi: object          # UInt32 cursor in the current leaf
    pe: object          # UInt32 end of the current leaf
    t_best: object      # Float, closest hit so far (or tmax)
    ref_best: object    # UInt32, its primitive (INVALID_REF: none yet)
    b1: object          # Float, its barycentrics (triangles) or part (cylinders)
    b2: object

    @classmethod
    def start(cls, n, tmax, active):
        """n lanes at the root with no hit closer than tmax; lanes where
        `active` is False have no node and finish at their first step."""
        t = T()
        return cls(sp=dr.zeros(t.UInt32, n), node=dr.zeros(t.UInt32, n),
                   has_node=t.Bool(active) | dr.zeros(t.Bool, n),
                   pi=dr.zeros(t.UInt32, n), pe=dr.zeros(t.UInt32, n),
                   t_best=t.Float(tmax) + dr.zeros(t.Float, n),
                   ref_best=dr.full(t.UInt32, INVALID_REF, n),
                   b1=dr.zeros(t.Float, n), b2=dr.zeros(t.Float, n))

    def fields(self):
        """The fields in declaration order (as the constructor takes them)."""
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self))


@dr.syntax
def _step(scene, features, ray, inv_d, stack, st, active, any_hit: bool):
    """One unit of traversal work per lane: one primitive of the current
    leaf, or both children of the current node (visit the nearer, push the
    farther) and, where neither is hit, a pop. ray : (o, d, RayShear or
    None), inv_d : _inv_dir(d), stack : the lanes' dr.Local of child
    references, st : their TraversalState. Returns (done, st): done where
    the lane has finished its ray."""
    t = T()
    o = ray[0]
    sp, node, has_node, pi, pe, t_best, ref_best, b1, b2 = st.fields()
    # Scenes of triangles only store them in leaf order: no prim_refs indirection.
    direct = scene.tri_leaf_order and not (features.spheres or features.cylinders)
    done = dr.zeros(t.Bool, dr.width(pi))
    if pi < pe:
        # --- one primitive of the current leaf ---
        hit, t_best, ref_best, b1, b2 = _leaf_test(scene, features, ray, direct, pi, t_best,
                                                   ref_best, b1, b2, active)
        if dr.hint(any_hit, mode="scalar"):
            done |= hit
        pi += 1
    else:
        go, child, sp, exhausted = _next_child(scene, node, has_node, o, inv_d, t_best, stack, sp)
        done |= exhausted
        if go:
            # a child reference (bvh.device_nodes): interior node index,
            # or LEAF_BIT | offset << LEAF_SHIFT | count
            has_node = (child & LEAF_BIT) == 0
            node = child
            first = (child >> LEAF_SHIFT) & OFFSET_MASK
            pi = dr.select(has_node, pi, first)
            pe = dr.select(has_node, pe, first + (child & COUNT_MASK))
    return done, TraversalState(sp, node, has_node, pi, pe, t_best, ref_best, b1, b2)


@dr.syntax
def _leaf_test(scene, features, ray, direct, pi, t_best, ref_best, b1, b2, active):
    """Test leaf slot `pi`'s primitive; where it is hit closer than t_best,
    it becomes the best hit. direct: the triangle table is in leaf order
    (slot = triangle). Returns (hit, t_best, ref_best, b1, b2)."""
    t = T()
    if dr.hint(direct, mode="scalar"):
        ref = t.UInt32(pi)                   # triangle table is in leaf order
    else:
        ref = dr.gather(t.UInt32, scene.prim_refs, pi)
    hit, th, hb1, hb2 = intersect_primitive(scene, features, ray, ref, t_best, active)
    if hit:
        t_best = th
        ref_best = ref
        b1 = hb1
        b2 = hb2
    return hit, t_best, ref_best, b1, b2


@dr.syntax
def _next_child(scene, node, has_node, o, inv_d, t_best, stack, sp):
    """Where `has_node`: test the children of `node` (two, or four in the
    wide layout: scene.node_width), push the farther hit ones and go to the
    nearest; where none is hit (or there is no node), pop the stack.
    Returns (go : a child reference to visit, child, sp, exhausted : the
    stack was empty, the ray is done)."""
    t = T()
    go = t.Bool(False)
    child = t.UInt32(0)
    exhausted = t.Bool(False)
    if has_node:
        if dr.hint(scene.node_width == 4, mode="scalar"):
            go, child, sp = _children4(scene, node, o, inv_d, t_best, stack, sp)
        else:
            go, child, sp = _children2(scene, node, o, inv_d, t_best, stack, sp)
    if ~go:
        if sp > 0:
            sp -= 1
            child = stack[sp]
            go = t.Bool(True)
        else:
            exhausted = t.Bool(True)
    return go, child, sp, exhausted


@dr.syntax
def _children2(scene, node, o, inv_d, t_best, stack, sp):
    """Both children of binary node `node`: visit the nearer hit one, push
    the farther. Returns (go : some child is hit, child : the nearer, sp)."""
    t = T()
    w = _node_words(scene, node)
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
    return h0 | h1, dr.select(first1, ref1, ref0), sp





def _children4(scene, node, o, inv_d, t_best, stack, sp):
    """The four children of wide node `node` (tracer.accel.wide records):
    slab-test their quantised boxes, sort the four by t_near (misses and
    empty slots last) with a 5-comparator network, go to the nearest and
    push the other hit ones far to near (each written unconditionally, sp
    advanced only for hits: a symbolic `if` around the pushes measured no
    faster). Per axis only the planes the ray enters by (lo where the
    direction is positive) and leaves by are decoded, which for ordered
    boxes gives _box_test's min/max. A plane origin + q * 2^e is at
    distance q * (2^e / d) + (origin - o) / d: one fma per plane with
    per-node constants (3-4% faster than decoding the plane first, 100k
    dragon); its rounding is covered by the host's margin
    (wide.PLANE_MARGIN) and WIDE_BOX_WIDEN. Returns (go, child, sp)."""
    t = T()
    w = _node_words(scene, node)
    base = [(t.Float(dr.reinterpret_array(t.Float32, w[a])) - o[a]) * inv_d[a] for a in range(3)]
    step = [t.Float(dr.reinterpret_array(t.Float32, ((w[3] >> (8 * a)) & 0xFF) << 23)) * inv_d[a]
            for a in range(3)]
    pos = [inv_d[a] >= 0 for a in range(3)]
    w_in = [dr.select(pos[a], w[4 + a], w[7 + a]) for a in range(3)]     # plane words per axis
    w_out = [dr.select(pos[a], w[7 + a], w[4 + a]) for a in range(3)]

    def dist(word, c, a):    # distance to child c's plane (byte c of `word`) along axis a
        return dr.fma(t.Float((word >> (8 * c)) & 0xFF), step[a], base[a])
    key, ref = [], []
    for c in range(4):
        hit, tn = _slab_span(t.Array3f(*(dist(w_in[a], c, a) for a in range(3))),
                             t.Array3f(*(dist(w_out[a], c, a) for a in range(3))), t_best,
                             tol.WIDE_BOX_WIDEN)
        key.append(dr.select(hit & (w[10 + c] != 0), tn, dr.inf))
        ref.append(w[10 + c])
    for i, j in ((0, 1), (2, 3), (0, 2), (1, 3), (1, 2)):
        swap = key[j] < key[i]
        key[i], key[j] = dr.select(swap, key[j], key[i]), dr.select(swap, key[i], key[j])
        ref[i], ref[j] = dr.select(swap, ref[j], ref[i]), dr.select(swap, ref[i], ref[j])
    for c in (3, 2, 1):
        stack[sp] = ref[c]
        sp += dr.select(key[c] < dr.inf, t.UInt32(1), t.UInt32(0))
    return key[0] < dr.inf, ref[0], sp


@dr.syntax
def _step_while_while(scene, features, ray, inv_d, stack, st, active, any_hit: bool):
    """_step's work as "while-while" (Aila-Laine 2009): an inner loop steps
    nodes (and pops) until the lane holds a leaf or has finished, so a
    packet's lanes run it together; then an inner loop tests all primitives
    of the leaf. An iteration of either inner loop pays only one kind of
    work, where _step's iteration pays both whenever a packet mixes node
    and leaf lanes. Same visit order and hits as _step. Measured on the 100k
    dragon, packet schedule, paired runs in one process: coherent camera
    rays 1.05x (medians of five runs 1.01-1.08), incoherent rays 0.97-1.0x
    (the packet idles until its last lane reaches a leaf), and 0.78x in the
    persistent schedule; so closest_hit uses it only for rays it found
    coherent."""
    t = T()
    o = ray[0]
    sp, node, has_node, pi, pe, t_best, ref_best, b1, b2 = st.fields()
    direct = scene.tri_leaf_order and not (features.spheres or features.cylinders)
    done = dr.zeros(t.Bool, dr.width(pi))
    searching = t.Bool(active) & (pi >= pe)
    # (the read-only values out of both inner loops' state: see _traverse)
    while dr.hint(searching, exclude=[o, inv_d, t_best]):
        go, child, sp, exhausted = _next_child(scene, node, has_node, o, inv_d, t_best, stack, sp)
        done |= exhausted
        has_node = go & ((child & LEAF_BIT) == 0)
        node = child
        first = (child >> LEAF_SHIFT) & OFFSET_MASK
        leaf = go & ~has_node
        pi = dr.select(leaf, first, pi)
        pe = dr.select(leaf, first + (child & COUNT_MASK), pe)
        searching = ~done & ~leaf
    if dr.hint(any_hit, mode="scalar"):
        while dr.hint(pi < pe, exclude=[ray, active]):
            hit, t_best, ref_best, b1, b2 = _leaf_test(scene, features, ray, direct, pi, t_best,
                                                       ref_best, b1, b2, active)
            done |= hit
            pe = dr.select(hit, pi + 1, pe)
            pi += 1
    else:
        while dr.hint(pi < pe, exclude=[ray, active, done, pe]):
            _, t_best, ref_best, b1, b2 = _leaf_test(scene, features, ray, direct, pi, t_best,
                                                     ref_best, b1, b2, active)
            pi += 1
    return done, TraversalState(sp, node, has_node, pi, pe, t_best, ref_best, b1, b2)


def _stack_size(scene):
    """Traversal stack entries: one per level (binary), three (wide)."""
    return WIDE_STACK if scene.node_width == 4 else MAX_DEPTH + 1


@dr.syntax
def _traverse(scene, features, o, d, tmax, any_hit: bool, active, step=_step):
    """Packet schedule: lane i traces ray i until it is done (each
    iteration one `step`: _step or _step_while_while)."""
    t = T()
    n = dr.width(o)
    ray = (o, d, RayShear(o, d) if features.triangles else None)
    inv_d = _inv_dir(d)
    stack = dr.alloc_local(t.UInt32, _stack_size(scene))  # child references still to visit
    st = TraversalState.start(n, tmax, active)       # traversal state of each lane's ray
    live = t.Bool(active) | dr.zeros(t.Bool, n)      # lanes still traversing

    # (ray and inv_d are read-only: as loop state, Dr.Jit 1.5 found them
    # loop-invariant after tracing the body and traced it a second time
    # without them, "re-recording loop ... to eliminate 9/20 redundant loop
    # state variables"; the traversal is detached, so no AD state is lost)
    while dr.hint(live, label="tracer_traverse", exclude=[ray, inv_d]):
        done, st = step(scene, features, ray, inv_d, stack, st, live, any_hit)
        live &= ~done
    return st.t_best, st.ref_best, st.b1, st.b2


PERSISTENT_LANES = 4096   # lanes of the persistent kernel
PERSISTENT_MIN = 65536    # smaller batches use the packet schedule
REFILL_EVERY = 8          # waiting lanes fetch rays every 8th iteration (a power of two)


def _fetch(features, O, D, TMAX, rid):
    """Ray `rid` (where rid < n) for the persistent loop: (ok, o, d, the
    shear constants but o, 1/d, its TraversalState at the root). Like the
    packet loop, d is kept only where spheres or cylinders need it and the
    shear only for triangles (fewer loop variables)."""
    t = T()
    # the ray count opaque: as a literal it made a kernel per batch size (the
    # edge terms' walks, whose sizes change every fit step, compiled each time)
    ok = rid < dr.opaque(t.UInt32, dr.width(O))
    o = dr.gather(t.Array3f, O, rid, ok)
    d = dr.gather(t.Array3f, D, rid, ok)
    keep_d = features.spheres or features.cylinders
    shear = RayShear(o, d).fields()[1:] if features.triangles else ()
    st = TraversalState.start(dr.width(rid), dr.gather(t.Float, TMAX, rid, ok), ok)
    return ok, o, d if keep_d else None, shear, _inv_dir(d), st


@dr.syntax
def _traverse_persistent(scene, features, O, D, TMAX, any_hit: bool):
    """Persistent schedule: PERSISTENT_LANES lanes take rays from a shared
    queue (dr.scatter_inc), write each finished ray's hit to the output
    arrays and take the next, so no lane idles until its packet's slowest
    ray is done. Waiting lanes are refilled together every REFILL_EVERY
    iterations (refilling as soon as a lane finished ran the refill code in
    ~40% of iterations: 3.9 vs 4.6 Mray/s, 100k dragon, incoherent rays).
    """
    t = T()
    n = dr.width(O)
    W = PERSISTENT_LANES
    out = (dr.zeros(t.Float, n), dr.zeros(t.UInt32, n), dr.zeros(t.Float, n), dr.zeros(t.Float, n))
    dr.eval(out)
    queue = dr.opaque(t.UInt32, W, 1)          # next ray to hand out (rays 0..W-1 go first)

    rid = dr.arange(t.UInt32, W)
    ok, o, d, shear, inv_d, st = _fetch(features, O, D, TMAX, rid)
    stack = dr.alloc_local(t.UInt32, _stack_size(scene))
    busy = t.Bool(ok)                           # tracing ray `rid` (else waiting for one)
    live = t.Bool(ok)                           # the queue still had a ray for this lane
    k = dr.zeros(t.UInt32, W)                   # iteration count (the same in every lane)

    # (the ray tables are read-only and out/queue are written by scatters:
    # as loop state Dr.Jit 1.5 traced the body twice, see _traverse)
    while dr.hint(live, label="tracer_traverse_persistent", exclude=[O, D, TMAX, out, queue]):
        k += 1
        if dr.hint(busy, exclude=[out]):
            ray = (o, d, RayShear.from_fields(o, *shear) if shear else None)
            done, st = _step(scene, features, ray, inv_d, stack, st, busy, any_hit)
            if dr.hint(done, exclude=[out]):
                for a, v in zip(out, (st.t_best, st.ref_best, st.b1, st.b2)):
                    dr.scatter(a, v, rid)
                busy = t.Bool(False)
        if dr.hint(~busy & ((k & (REFILL_EVERY - 1)) == 0), exclude=[O, D, TMAX, queue]):
            rid = dr.scatter_inc(queue, t.UInt32(0))
            ok, o, d, shear, inv_d, st = _fetch(features, O, D, TMAX, rid)
            busy = t.Bool(ok)
            live = t.Bool(ok)
    dr.eval(out)
    return out


def _coherent(d):
    """True when neighbouring rays (in lane order) point alike: the mean
    cosine between ray i and ray i+1 over a strided sample of lanes exceeds
    0.9 (camera rays: > 0.99; random directions: ~0). Synchronises."""
    t = T()
    n = dr.width(d)
    m = min(n - 1, 4096)
    i = dr.arange(t.UInt32, m) * dr.opaque(t.UInt32, (n - 1) // m)   # (a literal: a kernel per n)
    a, b = dr.gather(t.Array3f, d, i), dr.gather(t.Array3f, d, i + 1)
    cos = dr.dot(a, b) * dr.rsqrt(dr.squared_norm(a) * dr.squared_norm(b))
    return dr.mean(cos)[0] > 0.9


def _schedule(schedule, d, n):
    # Inside a symbolic loop (the Whitted kernel) a separate kernel cannot
    # be launched: the packet loop is the only choice (_plan).
    return _plan(schedule, d, n)[0]


def _plan(schedule, d, n):
    """(schedule, packet step) for closest_hit: the packet loop steps with
    _step_while_while where auto found the rays coherent, else _step."""
    s = _schedule_checked(schedule)
    if dr.flag(dr.JitFlag.SymbolicScope):
        return "packet", _step
    if s == "auto":
        if n < PERSISTENT_MIN:
            return "packet", _step
        if dr.flag(dr.JitFlag.FreezingScope):
            # A dr.freeze recording cannot read values back (_coherent
            # does): the rays a frozen render traces at top level are its
            # camera rays, coherent. (Every schedule gives the same hits.)
            return "packet", _step_while_while
        return ("packet", _step_while_while) if _coherent(d) else ("persistent", _step)
    return s, _step


def _schedule_checked(schedule):
    if schedule not in ("auto", "packet", "persistent"):
        raise ValueError(f"closest_hit(): schedule must be 'auto', 'packet' or 'persistent', "
                         f"not {schedule!r}")
    return schedule


# Scenes of at most this many primitives (a cylinder counting as two) are
# traced without the BVH: each primitive's test in turn, straight-line
# code, behind one test of the root's box (Scene.root_lo/hi). The traversal
# loop takes an iteration per node and per primitive, each with the loop's
# own work, and inside the Whitted loop it is a loop in a loop: 640x480, 16
# spp, the refraction scene's kernels 0.21 -> 0.09 s, the coursework scenes'
# 1.4-1.9x faster, the same images bit for bit. On scattered small spheres,
# triangles and cylinders (320x240) 4 primitives were 1.4-2.2x faster
# without the BVH, 8 spheres or triangles 1.0-1.8x, 12 0.8-1.0x, 8
# cylinders 0.8x (docs/performance.md).
UNROLL_MAX = 8


def unrolls(scene):
    """Whether `scene` is traced without its BVH (:data:`UNROLL_MAX`)."""
    if not 0 < scene.n_prims <= UNROLL_MAX:
        return False
    kinds = scene.host.prim_refs >> TYPE_SHIFT
    return scene.n_prims + int((kinds == CYLINDER).sum()) <= UNROLL_MAX


@dr.syntax
def _unrolled(scene, features, o, d, tmax, any_hit: bool, active):
    """The closest (or any) hit against every primitive of a small scene,
    tested in the BVH's leaf order with the traversal's tests, where the
    ray meets the BVH's root box. Returns (t, ref, b1, b2): the BVH's hits,
    except where two primitives are hit at exactly the same distance (the
    first in leaf order wins, the BVH's nearest-child order may visit the
    other first; no such ray in the 23 scenes compared)."""
    t = T()
    n = dr.width(o, d)
    ray = (o, d, RayShear(o, d) if features.triangles else None)
    tests = _tests(scene, features, ray)
    st = TraversalState.start(n, tmax, active)
    t_best, ref_best, b1, b2 = st.t_best, st.ref_best, st.b1, st.b2
    live = st.has_node
    inside, _ = _box_test(scene.root_lo, scene.root_hi, o, _inv_dir(d), t_best)
    if live & inside:
        # (a primitive of a type the features leave out is not tested)
        for ref in [r for r in scene.host.prim_refs.tolist() if r >> TYPE_SHIFT in tests]:
            hit, th, hb1, hb2 = tests[ref >> TYPE_SHIFT](t.UInt32(ref & INDEX_MASK), t_best,
                                                       live)
            hit &= live
            t_best = dr.select(hit, th, t_best)
            ref_best = dr.select(hit, t.UInt32(ref), ref_best)
            b1 = dr.select(hit, hb1, b1)
            b2 = dr.select(hit, hb2, b2)
            if dr.hint(any_hit, mode="scalar"):
                live &= ~hit
    return t_best, ref_best, b1, b2


def closest_hit(scene, features, o, d, tmax=None, active=True, schedule="auto"):
    """Nearest hit of rays (o, d) in (0, tmax). Returns a PrelimHit.

    schedule: "packet" (lane i traces ray i: best for coherent rays, whose
    16-lane packets visit the same nodes), "persistent" (lanes take rays
    from a queue: best for incoherent rays; a kernel of its own, so only at
    top level) or "auto": every primitive in turn without the BVH in scenes
    of at most UNROLL_MAX primitives (:func:`unrolls`), else the packet
    schedule inside symbolic code and for batches below PERSISTENT_MIN
    rays, else persistent unless neighbouring directions agree
    (:func:`_coherent`). All give the same hits.
    """
    t = T()
    n = dr.width(o, d)
    if scene.n_prims == 0:
        return PrelimHit.miss(n)
    if tmax is None:
        tmax = dr.full(t.Float, dr.inf, n)
    with dr.suspend_grad():
        o, d, tmax = dr.detach(o), dr.detach(d), dr.detach(tmax)
        sched, step = ("unrolled", None) if schedule == "auto" and unrolls(scene) else \
            _plan(schedule, d, n)
        if sched == "unrolled":
            th, ref, b1, b2 = _unrolled(scene, features, o, d, tmax, False, active)
        elif sched == "persistent":
            # inactive rays get tmax = -1: the root's boxes reject them
            O = t.Array3f(o) + dr.zeros(t.Array3f, n)
            D = t.Array3f(d) + dr.zeros(t.Array3f, n)
            TM = dr.select(active, tmax, -1.0) + dr.zeros(t.Float, n)
            dr.eval(O, D, TM)
            th, ref, b1, b2 = _traverse_persistent(scene, features, O, D, TM, False)
        else:
            th, ref, b1, b2 = _traverse(scene, features, o, d, tmax, False, active, step)
    th = dr.select(ref != INVALID_REF, th, dr.inf)
    return PrelimHit(th, ref, b1, b2)


def any_hit(scene, features, o, d, tmax, active=True):
    """True where some primitive lies in (0, tmax) along (o, d) (shadow rays)."""
    t = T()
    if scene.n_prims == 0:
        return dr.zeros(t.Bool, dr.width(o))
    with dr.suspend_grad():
        trace = _unrolled if unrolls(scene) else _traverse
        _, ref, _, _ = trace(scene, features, dr.detach(o), dr.detach(d), dr.detach(tmax), True,
                             active)
    return ref != INVALID_REF
