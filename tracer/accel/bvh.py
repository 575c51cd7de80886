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

import numba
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


def _area(lo, hi):
    e = np.maximum(hi - lo, 0.0)
    return 2.0 * (e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0])


def sah_cost(bvh):
    """The tree's SAH cost: expected node visits plus primitive tests of a
    ray through the root box, each child weighted by its area over the
    root's (interior: 1 node, leaf: its primitives), plus 1 for the root."""
    nf = bvh.node_f.reshape(-1, 12).astype(np.float64)
    nu = bvh.node_u.reshape(-1, 4)
    root = _area(np.minimum(nf[0, 0:3], nf[0, 6:9]), np.maximum(nf[0, 3:6], nf[0, 9:12]))
    cost = 1.0
    for k in range(2):
        a = _area(nf[:, 6 * k:6 * k + 3], nf[:, 6 * k + 3:6 * k + 6]) / root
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
    Top-down and depth-first, compiled with numba (:func:`_build_rows`):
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
    CPU time at 1M but SAH 67.50 there, not kept. Reproduce: ``examples/bench_traversal.py --sizes 100k,1M`` (build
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
    """Compile the builder into numba's on-disk cache (``cache=True``: the
    ``__pycache__`` beside this module, or ``NUMBA_CACHE_DIR``) by building
    a tree over a few boxes: every compiled function is reached from
    :func:`_build_rows`, with the one signature :func:`_rows` gives them.
    .ci/setup.sh calls it, so the first render of a new install loads the
    machine code (~0.2 s) instead of compiling it (~7 s on the 2-core Zen 5
    EPYC, ``examples/bench_build.py``). Returns the seconds it took."""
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
    node_f = np.empty((n - 1, 12), dtype=np.float32)   # n - 1 interior nodes at most
    node_u = np.empty((n - 1, 4), dtype=np.uint32)
    n_nodes, n_leaves, depth = _build_rows(c, lo, hi, ids, max_leaf, n_bins, sweep_max,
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
    c, lo, hi, ids = _rows(lo, hi)
    m = _split_node(c, lo, hi, ids, 0, len(ids), np.empty(12, np.float32), _bin_scratch(n_bins))
    return ids[:m], ids[m:]


def _build_split(c, lo, hi, ids, max_leaf, n_bins, sweep_max):
    """Root split by binned SAH; both halves built concurrently, then joined.

    Measured on 1M triangles (10 dragons, 2 cores; two rounds of 5 builds
    each, alternating): one thread medians 0.86 / 0.87 s (0.74-1.30), two
    0.49 / 0.80 s (0.45-1.03): the machine's other load took the second
    core in the second round.
    """
    m = _split_node(c, lo, hi, ids, 0, len(ids), np.empty(12, np.float32), _bin_scratch(n_bins))

    def build(part):
        return _build_part(c[part], lo[part], hi[part], ids[part], max_leaf, n_bins, sweep_max)
    with ThreadPoolExecutor(2) as pool:
        left, right = pool.map(build, (slice(0, m), slice(m, len(ids))))
    return _join(left, right)


# --- compiled builder (numba; nogil, so the two halves of _build_split run in parallel) ---

@numba.njit(nogil=True, cache=True)
def _box_area(lo0, lo1, lo2, hi0, hi1, hi2):
    e0, e1, e2 = max(hi0 - lo0, 0.0), max(hi1 - lo1, 0.0), max(hi2 - lo2, 0.0)
    return 2.0 * (e0 * e1 + e1 * e2 + e2 * e0)


@numba.njit(nogil=True, cache=True)
def _bounds(lo, hi, s, e, box, at):
    """box[at:at+6] = the union of the boxes lo, hi of rows [s, e) (one pass,
    six independent running extrema: 2.3x faster than one axis at a time)."""
    l0 = l1 = l2 = np.float32(np.inf)
    h0 = h1 = h2 = np.float32(-np.inf)
    for i in range(s, e):
        l0, l1, l2 = min(l0, lo[i, 0]), min(l1, lo[i, 1]), min(l2, lo[i, 2])
        h0, h1, h2 = max(h0, hi[i, 0]), max(h1, hi[i, 1]), max(h2, hi[i, 2])
    box[at], box[at + 1], box[at + 2], box[at + 3], box[at + 4], box[at + 5] = l0, l1, l2, h0, h1, h2


@numba.njit(nogil=True, cache=True)
def _swap(c, lo, hi, ids, i, j):
    for k in range(3):
        c[i, k], c[j, k] = c[j, k], c[i, k]
        lo[i, k], lo[j, k] = lo[j, k], lo[i, k]
        hi[i, k], hi[j, k] = hi[j, k], hi[i, k]
    ids[i], ids[j] = ids[j], ids[i]


@numba.njit(nogil=True, cache=True)
def _bin(x, cmin, scale, last):
    """Bin (0..last) of centroid coordinate x, the same in the binning and
    the partition (both call this); a NaN coordinate goes to bin 0."""
    t = (x - cmin) * scale
    if t >= last:
        return last
    if t > 0:
        return int(t)
    return 0


@numba.njit(nogil=True, cache=True)
def _binned_split(c, lo, hi, ids, s, e, box, cnt, blo, bhi, r_area, r_cnt):
    """Binned SAH over rows [s, e): the cheapest of the n_bins - 1 planes
    per axis. Partitions the rows in place and returns the first right row,
    with the two sides' boxes in box[0:6], box[6:12]; -1 (rows untouched)
    when every centroid falls in one bin on every axis. Scratch: cnt (3,
    n_bins) int64, blo and bhi (3, n_bins, 3) float32, r_area (n_bins,),
    r_cnt (n_bins,) int64."""
    n_bins = cnt.shape[1]
    cb = np.empty(6, dtype=np.float32)
    _bounds(c, c, s, e, cb, 0)                # centroid bounds
    cmin = np.empty(3)
    scale = np.zeros(3)
    for k in range(3):
        cmin[k] = cb[k]
        ext = np.float64(cb[3 + k]) - cb[k]
        if ext > 0 and ext < np.inf:          # skip flat axes (and inf extents)
            scale[k] = n_bins / ext
    last = n_bins - 1
    cnt[:] = 0
    blo[:] = np.inf
    bhi[:] = -np.inf
    for i in range(s, e):
        for a in range(3):
            if scale[a] > 0:
                j = _bin(c[i, a], cmin[a], scale[a], last)
                cnt[a, j] += 1
                for k in range(3):
                    blo[a, j, k] = min(blo[a, j, k], lo[i, k])
                    bhi[a, j, k] = max(hi[i, k], bhi[a, j, k])
    # Sweep each axis: right side = bins [j+1, n_bins) accumulated from the
    # end, then left side = bins [0, j] from the start.
    best, best_a, best_j = np.inf, -1, -1
    for a in range(3):
        if scale[a] == 0:
            continue
        l0, l1, l2, h0, h1, h2 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
        m = 0
        for j in range(last, 0, -1):
            l0, l1, l2 = min(l0, blo[a, j, 0]), min(l1, blo[a, j, 1]), min(l2, blo[a, j, 2])
            h0, h1, h2 = max(h0, bhi[a, j, 0]), max(h1, bhi[a, j, 1]), max(h2, bhi[a, j, 2])
            m += cnt[a, j]
            r_area[j], r_cnt[j] = _box_area(l0, l1, l2, h0, h1, h2), m
        l0, l1, l2, h0, h1, h2 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
        m = 0
        for j in range(last):
            l0, l1, l2 = min(l0, blo[a, j, 0]), min(l1, blo[a, j, 1]), min(l2, blo[a, j, 2])
            h0, h1, h2 = max(h0, bhi[a, j, 0]), max(h1, bhi[a, j, 1]), max(h2, bhi[a, j, 2])
            m += cnt[a, j]
            if m > 0 and r_cnt[j + 1] > 0:
                cost = m * _box_area(l0, l1, l2, h0, h1, h2) + r_cnt[j + 1] * r_area[j + 1]
                if cost < best:
                    best, best_a, best_j = cost, a, j
    if best_a < 0:
        return -1
    # The two sides' boxes are unions of their bins' boxes (every row was binned).
    for k in range(3):
        box[k], box[3 + k], box[6 + k], box[9 + k] = np.inf, -np.inf, np.inf, -np.inf
        for j in range(n_bins):
            side = 0 if j <= best_j else 6
            box[side + k] = min(box[side + k], blo[best_a, j, k])
            box[side + 3 + k] = max(box[side + 3 + k], bhi[best_a, j, k])
    i, j = s, e - 1
    while i <= j:
        if _bin(c[i, best_a], cmin[best_a], scale[best_a], last) <= best_j:
            i += 1
        else:
            _swap(c, lo, hi, ids, i, j)
            j -= 1
    return i


@numba.njit(nogil=True, cache=True)
def _sweep_split(c, lo, hi, ids, s, e, box, order, r_area, tmp_f, tmp_i):
    """Exact SAH over rows [s, e) (2 <= e - s <= len(r_area)): every split
    between neighbours in centroid order on each axis is costed. Leaves the
    rows sorted along the best axis and returns the first right row, with
    the two sides' boxes in box[0:6], box[6:12]. order (3, P), r_area (P,),
    tmp_f (P, 9), tmp_i (P,): scratch."""
    m = e - s
    best, best_a, best_p = np.inf, 0, 0
    for a in range(3):
        for i in range(m):                    # stable insertion sort by centroid
            v = c[s + i, a]
            j = i
            while j > 0 and c[s + order[a, j - 1], a] > v:
                order[a, j] = order[a, j - 1]
                j -= 1
            order[a, j] = i
        l0, l1, l2, h0, h1, h2 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
        for i in range(m - 1, 0, -1):         # r_area[i]: sorted rows [i, m)
            r = s + order[a, i]
            l0, l1, l2 = min(l0, lo[r, 0]), min(l1, lo[r, 1]), min(l2, lo[r, 2])
            h0, h1, h2 = max(h0, hi[r, 0]), max(h1, hi[r, 1]), max(h2, hi[r, 2])
            r_area[i] = _box_area(l0, l1, l2, h0, h1, h2)
        l0, l1, l2, h0, h1, h2 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
        for i in range(m - 1):                # split after sorted position i
            r = s + order[a, i]
            l0, l1, l2 = min(l0, lo[r, 0]), min(l1, lo[r, 1]), min(l2, lo[r, 2])
            h0, h1, h2 = max(h0, hi[r, 0]), max(h1, hi[r, 1]), max(h2, hi[r, 2])
            cost = (i + 1) * _box_area(l0, l1, l2, h0, h1, h2) + (m - 1 - i) * r_area[i + 1]
            if cost < best:
                best, best_a, best_p = cost, a, i
    for i in range(m):                        # rows in the best axis' order
        r = s + order[best_a, i]
        for k in range(3):
            tmp_f[i, k], tmp_f[i, 3 + k], tmp_f[i, 6 + k] = c[r, k], lo[r, k], hi[r, k]
        tmp_i[i] = ids[r]
    for i in range(m):
        for k in range(3):
            c[s + i, k], lo[s + i, k], hi[s + i, k] = tmp_f[i, k], tmp_f[i, 3 + k], tmp_f[i, 6 + k]
        ids[s + i] = tmp_i[i]
    mid = s + best_p + 1
    _bounds(lo, hi, s, mid, box, 0)
    _bounds(lo, hi, mid, e, box, 6)
    return mid


@numba.njit(nogil=True, cache=True)
def _split_node(c, lo, hi, ids, s, e, box, bins):
    """Binned-SAH split of rows [s, e), or at their middle when no plane
    separates any centroids (all equal). Returns the first right row.
    bins: scratch from :func:`_bin_scratch`."""
    mid = _binned_split(c, lo, hi, ids, s, e, box, *bins)
    if mid < 0:
        mid = s + (e - s) // 2
        _bounds(lo, hi, s, mid, box, 0)
        _bounds(lo, hi, mid, e, box, 6)
    return mid


@numba.njit(nogil=True, cache=True)
def _bin_scratch(n_bins):
    """Scratch arrays of :func:`_binned_split` (allocated once per build)."""
    return (np.zeros((3, n_bins), dtype=np.int64), np.empty((3, n_bins, 3), dtype=np.float32),
            np.empty((3, n_bins, 3), dtype=np.float32), np.empty(n_bins), np.empty(n_bins, dtype=np.int64))


@numba.njit(nogil=True, cache=True)
def _build_rows(c, lo, hi, ids, max_leaf, n_bins, sweep_max, max_depth, node_f, node_u):
    """Depth-first build over rows (n >= 2; permuted in place) into node_f
    (n-1, 12) and node_u (n-1, 4) (the module's layout; leaf offsets are row
    positions). A node is numbered when it is taken from the stack and its
    first child is taken next, so the first child follows its parent.
    Returns (nodes, leaves, depth); depth > max_depth means the build
    stopped there (the tree does not fit the traversal stack)."""
    stack = np.empty((max_depth + 2, 5), dtype=np.int64)    # start, end, parent, slot, depth
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4] = 0, len(ids), -1, 0, 1
    top = 1
    box = np.empty(12, dtype=np.float32)
    bins = _bin_scratch(n_bins)
    order = np.empty((3, sweep_max), dtype=np.int64)
    r_area = np.empty(sweep_max)
    tmp_f = np.empty((sweep_max, 9), dtype=np.float32)
    tmp_i = np.empty(sweep_max, dtype=np.int64)
    n_nodes, n_leaves, depth = 0, 0, 0
    while top > 0:
        top -= 1
        s, e, parent, slot, d = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4]
        if d > max_depth:
            return n_nodes, n_leaves, d
        node = n_nodes
        n_nodes += 1
        depth = max(depth, d)
        if parent >= 0:
            node_u[parent, 2 * slot], node_u[parent, 2 * slot + 1] = node, 0
        if e - s <= sweep_max:
            mid = _sweep_split(c, lo, hi, ids, s, e, box, order, r_area, tmp_f, tmp_i)
        else:
            mid = _split_node(c, lo, hi, ids, s, e, box, bins)
        node_f[node] = box
        for k in (1, 0):                      # push the second child first: the first is taken next
            cs, ce = (s, mid) if k == 0 else (mid, e)
            if ce - cs <= max_leaf:
                node_u[node, 2 * k], node_u[node, 2 * k + 1] = cs, ce - cs
                n_leaves += 1
            else:
                stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4] = cs, ce, node, k, d + 1
                top += 1
    return n_nodes, n_leaves, depth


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
