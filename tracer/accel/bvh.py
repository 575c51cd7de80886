"""SAH BVH build, compiled with numba, into flat depth-first arrays.

The build is a top-down, depth-first loop over nodes (binned SAH for large
nodes, an exact SAH sweep for small ones, see :func:`build_bvh`) that
partitions the primitives in place and writes each node where the traversal
reads it; large builds run their two root halves in two threads. Refitting
(:func:`refit`) is numpy, one step per tree level.

Layout (what the traversal kernel reads). Only interior nodes are stored; node
0 is the root and the first child of a node follows it (depth-first). Each
node holds its two children's boxes, so the traversal can test both children
and visit the nearer one first without fetching them:

``node_f : (n_nodes * 12,) float32`` child 0 lo.xyz, hi.xyz, child 1 lo.xyz, hi.xyz
``node_u : (n_nodes * 4,) uint32``   child 0 (offset, count), child 1 (offset, count)

A child with ``count == 0`` is the interior node ``offset``; one with
``count > 0`` is a leaf of the primitives ``prim_order[offset:offset+count]``.
The traversal reads these as 64-byte records (:func:`device_nodes`).
The root is always interior (the traversal starts by expanding node 0): a
root with few primitives is still split in two, and a single primitive is
referenced by both child slots. (An "empty" slot cannot be expressed by a
box: the slab test accepts an inverted box as if it were ordered.)
"""
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

N_BINS = 16          # SAH candidate planes per axis: 15
# Leaves of at most 3 primitives (DRJIT_NOTES section 9: 2-4 traverse
# fastest). 3 rather than 4 since the packet row gathers: full 640x480 16 spp
# renders, paired, Zen 5 EPYC, same images: showcase 0.89x (two runs),
# glass 0.99x, thin cylinders, dragon and skull 1.00x; traversal of the 100k
# and 1M meshes within 2% either way. (2: showcase 0.89x, glass 0.94x, but
# the dragon and skull 1.02-1.03x.)
MAX_LEAF = 3
MAX_DEPTH = 64       # the traversal's stack size; the builder asserts the tree fits
SWEEP_MAX = 16       # nodes of at most this many primitives split by an exact SAH sweep
PARALLEL_MIN = 200_000  # builds at least this large split the root and build both halves in threads


@dataclass
class BVH:
    node_f: np.ndarray      # (n_nodes*12,) float32
    node_u: np.ndarray      # (n_nodes*4,) uint32
    prim_order: np.ndarray  # (n_prims,) int64: primitive index for each leaf slot
    depth: int              # number of interior levels on the longest root-leaf path
    n_leaves: int

    @property
    def n_nodes(self):
        return len(self.node_u) // 4


LEAF_BIT = 1 << 31     # device child reference of a leaf: LEAF_BIT | offset << 3 | count
LEAF_SHIFT = 3         # counts 1..MAX_LEAF fit in the low 3 bits
NODE_WORDS = 16        # device node record: one 64-byte cache line
assert MAX_LEAF < (1 << LEAF_SHIFT)


def device_nodes(bvh):
    """(n_nodes * 16,) uint32: the traversal's node records.

    Words 0-11 are the two child boxes (``node_f``'s float32 bit patterns),
    words 12-13 the two children's references, 14-15 unused: 64 bytes, so
    a node read touches one cache line (the 12 + 2 words in two arrays touched
    about 1.75). A reference is the interior child's node index, or for a leaf
    LEAF_BIT | offset << 3 | count, so a popped stack entry needs no lookup.
    """
    off = bvh.node_u[0::2].astype(np.uint64)
    cnt = bvh.node_u[1::2].astype(np.uint64)
    if off.max(initial=0) >= 1 << (31 - LEAF_SHIFT):
        raise ValueError(f"BVH too large for 32-bit child references "
                         f"(more than {1 << (31 - LEAF_SHIFT)} primitives or nodes)")
    ref = np.where(cnt > 0, np.uint64(LEAF_BIT) | (off << np.uint64(LEAF_SHIFT)) | cnt, off)
    rows = np.zeros((bvh.n_nodes, NODE_WORDS), dtype=np.uint32)
    rows[:, :12] = bvh.node_f.astype(np.float32).reshape(-1, 12).view(np.uint32)
    rows[:, 12:14] = ref.astype(np.uint32).reshape(-1, 2)
    return rows.reshape(-1)


def box_area(lo, hi):
    e = np.maximum(hi - lo, 0.0)
    return 2.0 * (e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0])


def root_box(bvh):
    """(lo, hi) of the root: the union of its children's boxes (float32, as
    the tree stores them)."""
    nf = np.asarray(bvh.node_f, np.float32).reshape(-1, 12)[0]
    return np.minimum(nf[0:3], nf[6:9]), np.maximum(nf[3:6], nf[9:12])


def sah_cost(bvh):
    """The tree's SAH cost: expected node visits plus primitive tests of a
    ray through the root box, each child weighted by its area over the
    root's (interior: 1 node, leaf: its primitives), plus 1 for the root."""
    nf = bvh.node_f.reshape(-1, 12).astype(np.float64)
    nu = bvh.node_u.reshape(-1, 4)
    root = box_area(*(x.astype(np.float64) for x in root_box(bvh)))
    cost = 1.0
    for k in range(2):
        a = box_area(nf[:, 6 * k:6 * k + 3], nf[:, 6 * k + 3:6 * k + 6]) / root
        cost += np.sum(a * np.maximum(nu[:, 2 * k + 1], 1))
    return float(cost)


def _check_depth(levels):
    if levels > MAX_DEPTH:
        raise RuntimeError(f"BVH deeper than {MAX_DEPTH} levels; the traversal stack cannot hold it")


def _rows(lo, hi):
    """Primitive boxes (n, 3) float -> the builder's working rows: centroids,
    lo, hi as (n, 3) float32 and the primitive ids (n,) int64, which the
    build permutes together in place. float64 scenes may exceed float32's
    range (|x| <= 1e100): such boxes become infinite, which is conservative
    (they contain everything); _finish rounds node boxes outwards."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    n = len(lo)
    assert n >= 1 and lo.shape == (n, 3) and hi.shape == (n, 3)
    with np.errstate(over="ignore"):
        return ((0.5 * (lo + hi)).astype(np.float32), lo.astype(np.float32),
                hi.astype(np.float32), np.arange(n, dtype=np.int64))


def build_bvh(lo, hi, max_leaf=MAX_LEAF, n_bins=N_BINS, threads=None, sweep_max=SWEEP_MAX):
    """Build a BVH over primitive boxes.

    lo, hi : (n, 3) float  primitive bounds (n >= 1)
    Top-down and depth-first, compiled with numba (:func:`build_rows`):
    nodes of more than `sweep_max` primitives split by binned SAH (`n_bins`
    bins on each axis, over all their primitives), smaller ones by an exact
    SAH sweep over every axis; nodes of at most `max_leaf` become leaves.
    Large inputs (``PARALLEL_MIN``) are split at the root and the two halves
    built in two threads (the compiled code releases the GIL), then joined
    under a new root (:func:`_build_split`). Returns a :class:`BVH`.

    Measured (2 cores shared with another engineer's tests; four sessions,
    medians of 5-7 builds each and the range over all, side by side in one
    process with the level-by-level numpy build this replaced; SAH cost by
    :func:`sah_cost`): 100k dragon 0.33-0.35 s -> 0.061-0.067 s
    (0.059-0.114), SAH 45.70 -> 45.17; 1M (ten dragons, two threads)
    2.99-4.20 s (2.41-7.74) -> 0.48-0.98 s (0.39-1.38), SAH 70.56 -> 67.34.
    The sweep below 16 primitives gives the same SAH cost as binning
    there (45.17 / 67.35) but builds the 100k dragon in 0.064 s instead of
    0.080 (no per-node bin reset); 32 bins: SAH 44.73 / 66.85 at +10% build
    time; binning a strided sample of 4096-8192 rows in larger nodes: 0.89x
    CPU time at 1M but SAH 67.50 there, not kept. Reproduce: ``examples/bench/bench_traversal.py --sizes 100k,1M`` (build
    time and SAH columns). The first call of a new install compiles for
    6.5-7.7 s; numba caches the machine code (``cache=True``), the set-up
    fills that cache (:func:`compile_builder`) and later processes load it
    in 0.2 s.
    """
    c, lo, hi, ids = _rows(lo, hi)
    threads = min(2, os.cpu_count() or 1) if threads is None else threads
    if threads > 1 and len(ids) >= PARALLEL_MIN:
        return _build_split(c, lo, hi, ids, max_leaf, n_bins, sweep_max)
    return _build_part(c, lo, hi, ids, max_leaf, n_bins, sweep_max)


def compile_builder():
    """Compile the builder (:mod:`tracer.accel.sah`) into numba's on-disk
    cache (``cache=True``: the ``__pycache__`` beside that module, or
    ``NUMBA_CACHE_DIR``) by building a tree over a few boxes: every compiled function is reached from
    :func:`build_rows`, with the one signature :func:`_rows` gives them.
    .ci/setup.sh calls it, so the first render of a new install loads the
    machine code (~0.2 s) instead of compiling it (~7 s on the 2-core Zen 5
    EPYC, ``examples/bench/bench_build.py``). Returns the seconds it took."""
    import time
    t0 = time.perf_counter()
    lo = np.random.default_rng(0).random((64, 3))
    build_bvh(lo, lo + 0.05, threads=1)
    return time.perf_counter() - t0


def _build_part(c, lo, hi, ids, max_leaf, n_bins, sweep_max):
    """One BVH over working rows (see :func:`_rows`; permuted in place)."""
    n = len(ids)
    if n == 1:      # a root whose two slots hold the same one-primitive leaf
        box = np.concatenate([lo[0], hi[0]])
        return _finish(np.concatenate([box, box]).reshape(1, 12),
                       np.array([[0, 1, 0, 1]], dtype=np.uint32), ids, depth=1, n_leaves=1)
    if n <= 2 * max_leaf:
        # a root of two leaves, split at the median centroid of the widest
        # axis: the compiled builder (its import and cache load, 0.4 s of a
        # CLI run) is not needed for a handful of primitives
        axis = int(np.argmax(c.max(0) - c.min(0)))
        order = np.argsort(c[:, axis], kind="stable")
        half = n // 2
        parts = (order[:half], order[half:])
        box = np.concatenate([np.concatenate([lo[p].min(0), hi[p].max(0)]) for p in parts])
        return _finish(box.reshape(1, 12).astype(np.float32),
                       np.array([[0, half, half, n - half]], dtype=np.uint32),
                       ids[order], depth=1, n_leaves=2)
    node_f = np.empty((n - 1, 12), dtype=np.float32)   # n - 1 interior nodes at most
    node_u = np.empty((n - 1, 4), dtype=np.uint32)
    from .sah import build_rows
    n_nodes, n_leaves, depth = build_rows(c, lo, hi, ids, max_leaf, n_bins, sweep_max,
                                           MAX_DEPTH, node_f, node_u)
    _check_depth(depth)
    return _finish(node_f[:n_nodes], node_u[:n_nodes], ids, depth, n_leaves)


def _finish(node_f, node_u, prim_order, depth, n_leaves):
    """Node arrays (m, 12) float32 and (m, 4) uint32 -> a BVH, child boxes
    rounded outwards by one float32 step (conservative for the float64
    input that the float32 rows rounded to nearest)."""
    f = node_f.reshape(-1, 2, 2, 3)
    f[:, :, 0] = np.nextafter(f[:, :, 0], np.float32(-np.inf))
    f[:, :, 1] = np.nextafter(f[:, :, 1], np.float32(np.inf))
    return BVH(node_f.reshape(-1), node_u.reshape(-1), prim_order, depth=depth, n_leaves=n_leaves)


def _root_split(lo, hi, n_bins):
    """Binned-SAH split of one node's primitives -> (left indices, right
    indices), each in the order the threaded build sees them."""
    from .sah import bin_scratch, split_node
    c, lo, hi, ids = _rows(lo, hi)
    m = split_node(c, lo, hi, ids, 0, len(ids), np.empty(12, np.float32), bin_scratch(n_bins))
    return ids[:m], ids[m:]


def _build_split(c, lo, hi, ids, max_leaf, n_bins, sweep_max):
    """Root split by binned SAH; both halves built concurrently, then joined.

    Measured on 1M triangles (10 dragons, 2 cores; two rounds of 5 builds
    each, alternating): one thread medians 0.86 / 0.87 s (0.74-1.30), two
    0.49 / 0.80 s (0.45-1.03): the machine's other load took the second
    core in the second round.
    """
    from .sah import bin_scratch, split_node
    m = split_node(c, lo, hi, ids, 0, len(ids), np.empty(12, np.float32), bin_scratch(n_bins))

    def build(part):
        return _build_part(c[part], lo[part], hi[part], ids[part], max_leaf, n_bins, sweep_max)
    with ThreadPoolExecutor(2) as pool:
        left, right = pool.map(build, (slice(0, m), slice(m, len(ids))))
    return _join(left, right)


def _join(a, b):
    """Two BVHs over disjoint primitive sets (prim_order: global ids) -> one
    BVH with a new root whose children are the two (their nodes follow it
    depth-first; b's leaves index after a's)."""
    def root_box(t):             # the union of the subtree root's two child boxes
        f = t.node_f[:12].reshape(2, 6)
        return np.concatenate([f[:, :3].min(0), f[:, 3:].max(0)])
    root_f = np.concatenate([root_box(a), root_box(b)]).astype(np.float32)
    root_u = np.array([1, 0, 1 + a.n_nodes, 0], dtype=np.uint32)

    def shifted(t, node_shift, prim_shift):
        u = t.node_u.reshape(-1, 2).astype(np.int64)
        u[:, 0] += np.where(u[:, 1] == 0, node_shift, prim_shift)
        return u.astype(np.uint32).reshape(-1)

    depth = 1 + max(a.depth, b.depth)
    _check_depth(depth)
    return BVH(np.concatenate([root_f, a.node_f, b.node_f]),
               np.concatenate([root_u, shifted(a, 1, 0), shifted(b, 1 + a.n_nodes, len(a.prim_order))]),
               np.concatenate([a.prim_order, b.prim_order]), depth=depth,
               n_leaves=a.n_leaves + b.n_leaves)



def node_levels(bvh):
    """Interior nodes level by level from the root: a list of index arrays
    (node 0 first). Cached on the BVH (the layout never changes after the
    build; :func:`refit` walks it bottom-up)."""
    lv = getattr(bvh, "_levels", None)
    if lv is None:
        u = bvh.node_u.reshape(-1, 4).astype(np.int64)
        lv, frontier = [], np.array([0])
        while len(frontier):
            lv.append(frontier)
            kids = [u[frontier, 2 * k][u[frontier, 2 * k + 1] == 0] for k in range(2)]
            frontier = np.concatenate(kids)
        bvh._levels = lv
    return lv


def refit(bvh, lo, hi):
    """The BVH with the same nodes and leaves over moved primitives.

    lo, hi : (n_prims, 3) float  new primitive bounds, indexed like the
    build's input (``bvh.prim_order`` maps leaf slots to them).
    Only the boxes change (``node_u`` and ``prim_order`` are shared with
    `bvh`), so the traversal kernel and the device layout stay the same; a
    primitive that moved far makes its ancestors' boxes large, so the tree
    gets slower (not wrong) as geometry drifts from the build: rebuild then.
    Leaf boxes are rounded outwards to float32 like the build's; interior
    boxes are unions of float32 boxes, which is exact. Returns a new BVH.
    """
    return refit_slots(bvh, np.asarray(lo, dtype=np.float64)[bvh.prim_order],
                       np.asarray(hi, dtype=np.float64)[bvh.prim_order])


def refit_slots(bvh, lo, hi):
    """:func:`refit` with the bounds given per leaf slot (lo[k] bounds the
    primitive of slot k)."""
    f32 = lambda a, d: np.nextafter(a.astype(np.float32), d)
    u = bvh.node_u.reshape(-1, 4).astype(np.int64)
    f = bvh.node_f.reshape(-1, 12).copy()
    starts, leaves = _leaf_plan(bvh)
    np_err = np.seterr(over="ignore")        # float64 scenes: boxes beyond float32 become inf
    blo = np.minimum.reduceat(lo, starts, axis=0)
    bhi = np.maximum.reduceat(hi, starts, axis=0)
    for k, (m, j) in enumerate(leaves):
        f[m, 6 * k:6 * k + 3] = f32(blo[j], -np.inf)
        f[m, 6 * k + 3:6 * k + 6] = f32(bhi[j], np.inf)
    np.seterr(**np_err)
    # Interior children bottom-up: a child's box is the union of its two boxes.
    for lv in reversed(node_levels(bvh)):
        for k in range(2):
            sel = lv[u[lv, 2 * k + 1] == 0]
            c = u[sel, 2 * k]
            f[sel, 6 * k:6 * k + 3] = np.minimum(f[c, 0:3], f[c, 6:9])
            f[sel, 6 * k + 3:6 * k + 6] = np.maximum(f[c, 3:6], f[c, 9:12])
    out = BVH(f.reshape(-1), bvh.node_u, bvh.prim_order, depth=bvh.depth, n_leaves=bvh.n_leaves)
    out._levels, out._leaves = node_levels(bvh), _leaf_plan(bvh)
    return out


def _leaf_plan(bvh):
    """(starts, [(mask, index) per child slot]): the leaves' first prim slots,
    sorted, and for each child slot k the nodes whose child k is a leaf with
    the index of its start. A leaf covers prim slots [offset, offset +
    count); the leaves tile the slots (a one-primitive root references one
    leaf from both slots), so one reduceat over the starts gives every box.
    Cached on the BVH like :func:`node_levels`."""
    plan = getattr(bvh, "_leaves", None)
    if plan is None:
        u = bvh.node_u.reshape(-1, 4).astype(np.int64)
        off, cnt = u[:, 0::2], u[:, 1::2]
        leaf = cnt > 0
        starts = np.unique(off[leaf])
        plan = (starts, [(leaf[:, k], np.searchsorted(starts, off[leaf[:, k], k]))
                         for k in range(2)])
        bvh._leaves = plan
    return plan
