"""SAH BVH build in numpy, into flat depth-first arrays.

The build is level-synchronous: all nodes of one tree level are split
together with vectorised segment operations (binned SAH for large nodes, an
exact SAH sweep for small ones, see :func:`build_bvh`), so Python does
O(depth) iterations of numpy work instead of one per node; large builds run
their two root halves in two threads.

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
MAX_LEAF = 4         # leaves of 2-4 primitives traverse fastest (DRJIT_NOTES section 9)
MAX_DEPTH = 64       # the traversal's stack size; the builder asserts the tree fits
SAH_SAMPLES = 1024   # primitives binned per node at most (a strided sample of larger nodes)
SAH_MIN = 16         # nodes of more primitives split by binned SAH ...
SWEEP_MAX = 16       # ... of at most this many by an exact SAH sweep, in between at the Morton median
SWEEP_MAX_LARGE = 8  # the same for builds of PARALLEL_MIN primitives or more (keeps 1M under 3 s)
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


def _split_areas(lo, hi):
    """Boxes (k, m, 3) in sweep order (bins or sorted primitives; empty ones
    inverted) -> surface areas (k, m-1) of the union of boxes [0, s] and of
    boxes [s+1, m) for each split s. Empty unions give NaN or 0."""
    with np.errstate(invalid="ignore"):
        left = _area(np.minimum.accumulate(lo, axis=1)[:, :-1],
                     np.maximum.accumulate(hi, axis=1)[:, :-1])
        right = _area(np.minimum.accumulate(lo[:, ::-1], axis=1)[:, ::-1][:, 1:],
                      np.maximum.accumulate(hi[:, ::-1], axis=1)[:, ::-1][:, 1:])
    return left, right


def _starts(counts):
    """Start offsets of consecutive segments of the given sizes."""
    return np.concatenate(([0], np.cumsum(counts)[:-1]))


def _check_depth(levels):
    if levels > MAX_DEPTH:
        raise RuntimeError(f"BVH deeper than {MAX_DEPTH} levels; the traversal stack cannot hold it")


def _part1by2(x):
    """Spread the low 10 bits of x (uint64) to every third bit (magic-number expansion)."""
    x &= np.uint64(0x3FF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x030000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x0300F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x030C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x09249249)
    return x


def _morton(c):
    """30-bit Morton codes of points c (n, 3), quantised to their bounding box."""
    lo, hi = c.min(0), c.max(0)
    q = ((c - lo) / np.where(hi > lo, hi - lo, 1.0) * 1023.0).astype(np.uint64)
    return (_part1by2(q[:, 0]) << np.uint64(2)) | (_part1by2(q[:, 1]) << np.uint64(1)) | _part1by2(q[:, 2])


def build_bvh(lo, hi, max_leaf=MAX_LEAF, n_bins=N_BINS, sah_min=SAH_MIN, threads=None,
              sweep_max=None):
    """Build a BVH over primitive boxes.

    lo, hi : (n, 3) float  primitive bounds (n >= 1)
    Nodes with more than `sah_min` primitives are split by binned SAH; nodes
    of at most `sweep_max` (default SWEEP_MAX, SWEEP_MAX_LARGE for large
    builds) by an exact SAH sweep along their longest axis
    (:func:`_sweep_partition`); any in between at the middle of their
    primitives in Morton order (the primitives are Morton-sorted once and
    every partition is stable, so each node's list stays in Morton order), an
    LBVH-style split that costs no binning. Measured (SAH cost of the tree;
    build time, 2 cores): 100k dragon: median splits below 16 primitives
    51.5 (0.27-0.30 s), sweep up to 8: 47.4 (same time), up to 16: 45.7
    (0.36 s); 1M: 76.5 (2.8-2.9 s), 70.6 (2.8-2.9 s), 68.4 (3.2-3.3 s).
    Large inputs (``PARALLEL_MIN``) are split at the root by binned SAH and
    the two halves built in two threads (numpy releases the GIL in its bulk
    array operations), then joined under a new root (:func:`_build_split`).
    Returns a :class:`BVH`.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    n = len(lo)
    assert n >= 1 and lo.shape == (n, 3) and hi.shape == (n, 3)
    threads = min(2, os.cpu_count() or 1) if threads is None else threads
    if sweep_max is None:
        sweep_max = SWEEP_MAX if n < PARALLEL_MIN else SWEEP_MAX_LARGE
    if threads > 1 and n >= PARALLEL_MIN:
        return _build_split(lo, hi, max_leaf, n_bins, sah_min, sweep_max)
    cen = 0.5 * (lo + hi)
    cap = 2 * n + 1                         # nodes of a binary tree with n leaves, at most
    box_lo = np.empty((cap, 3), dtype=np.float32)
    box_hi = np.empty((cap, 3), dtype=np.float32)
    left = np.full(cap, -1, dtype=np.int64)    # interior node -> first child id (second = +1)
    leaf_start = np.full(cap, -1, dtype=np.int64)
    leaf_count = np.zeros(cap, dtype=np.int64)
    # float64 scenes may exceed float32's range (|x| <= 1e100): such boxes
    # become infinite, which is conservative (they contain everything)
    np_err = np.seterr(over="ignore")
    box_lo[0], box_hi[0] = lo.min(0), hi.max(0)
    out_order = np.empty(n, dtype=np.int64)
    out_len = 0

    # Working set, kept in the current order (contiguous per node) and permuted
    # along with the primitives, so no level gathers through an index array.
    # float32: half the memory traffic; _flatten rounds node boxes outwards.
    prims = np.argsort(_morton(cen))        # any order among equal codes will do
    w_c = cen[prims].astype(np.float32)
    w_lo = lo[prims].astype(np.float32)
    w_hi = hi[prims].astype(np.float32)
    np.seterr(**np_err)
    seg_node = np.array([0])
    seg_count = np.array([n])
    if n == 1:
        leaf_start[0], leaf_count[0] = 0, 1
        out_order[:] = 0
        seg_count = seg_count[:0]
    levels = 0
    next_id = 1
    while len(seg_count):
        levels += 1
        _check_depth(levels)
        k = len(seg_count)
        starts = _starts(seg_count)
        seg = np.repeat(np.arange(k, dtype=np.int32), seg_count)
        local = np.arange(len(prims)) - np.repeat(starts, seg_count)
        go_right = local >= np.repeat(seg_count // 2, seg_count)     # median split
        big = seg_count > sah_min
        if big.all():
            go_right = _sah_partition(w_c, w_lo, w_hi, seg_count, n_bins, go_right)
        elif big.any():
            sel = np.flatnonzero(np.repeat(big, seg_count))
            go_right[sel] = _sah_partition(w_c.take(sel, 0), w_lo.take(sel, 0), w_hi.take(sel, 0),
                                           seg_count[big], n_bins, go_right[sel])
        small = (seg_count <= sweep_max) & (seg_count > max_leaf)
        if small.any():
            sel = np.flatnonzero(np.repeat(small, seg_count))
            go_right[sel] = _sweep_partition(w_c.take(sel, 0), w_lo.take(sel, 0), w_hi.take(sel, 0),
                                             seg_count[small])
        dest, n_left = _stable_partition(go_right, seg, starts, seg_count, k)
        order = np.empty_like(dest)
        order[dest] = np.arange(len(dest))        # gather indices: take() beats scatter
        prims, w_c, w_lo, w_hi = (a.take(order, 0) for a in (prims, w_c, w_lo, w_hi))
        n_right = seg_count - n_left

        # Children: segments (node, left) then (node, right), both non-empty.
        ch_count = np.stack([n_left, n_right], axis=1).reshape(-1)
        ch_start = _starts(ch_count)
        ids = next_id + np.arange(2 * k)
        next_id += 2 * k
        box_lo[ids] = np.minimum.reduceat(w_lo, ch_start, axis=0)
        box_hi[ids] = np.maximum.reduceat(w_hi, ch_start, axis=0)
        left[seg_node] = ids[0::2]
        is_leaf = ch_count <= max_leaf
        in_leaf = np.repeat(is_leaf, ch_count)
        lc = ch_count[is_leaf]
        leaf_start[ids[is_leaf]] = out_len + _starts(lc)
        leaf_count[ids[is_leaf]] = lc
        out_order[out_len:out_len + lc.sum()] = prims[in_leaf]
        out_len += int(lc.sum())
        if in_leaf.any():
            sel = np.flatnonzero(~in_leaf)
            prims, w_c, w_lo, w_hi = (a.take(sel, 0) for a in (prims, w_c, w_lo, w_hi))
        seg_node = ids[~is_leaf]
        seg_count = ch_count[~is_leaf]

    m = next_id
    return _flatten(left[:m], leaf_start[:m], leaf_count[:m], box_lo[:m], box_hi[:m],
                    out_order, levels)


def _root_split(lo, hi, n_bins):
    """Binned-SAH split of one node's primitives -> (left indices, right indices)."""
    n = len(lo)
    c = 0.5 * (lo + hi)
    right = _sah_partition(c.astype(np.float32), lo.astype(np.float32), hi.astype(np.float32),
                           np.array([n]), n_bins, np.zeros(n, dtype=bool))
    if right.all() or not right.any():       # no SAH plane separates anything: Morton median
        right = np.zeros(n, dtype=bool)
        right[np.argsort(_morton(c), kind="stable")[n // 2:]] = True
    return np.flatnonzero(~right), np.flatnonzero(right)


def _build_split(lo, hi, max_leaf, n_bins, sah_min, sweep_max):
    """Root split by binned SAH; both halves built concurrently, then joined.

    Measured on 1M triangles (10 dragons, 2 cores, medians of 4 alternating
    runs): serial 4.2-4.6 s, two halves 2.6-2.8 s, four quarters 3.1 s and
    eight 3.6 s (each extra level is a serial SAH split over all primitives).
    """
    parts = _root_split(lo, hi, n_bins)

    def build(idx):
        t = build_bvh(lo[idx], hi[idx], max_leaf, n_bins, sah_min, threads=1, sweep_max=sweep_max)
        t.prim_order = idx[t.prim_order]              # subset -> global primitive ids
        return t
    with ThreadPoolExecutor(2) as pool:
        left, right = pool.map(build, parts)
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


def _stable_partition(go_right, seg, starts, seg_count, k):
    """Destinations that put, within each segment, the primitives going left
    first, then those going right, each in their previous order (O(n), no sort).
    Returns (dest, n_left per segment)."""
    gl = (~go_right).astype(np.int64)
    n_left = np.add.reduceat(gl, starts)          # segments are never empty
    cl = np.cumsum(gl) - gl                       # exclusive prefix count of lefts
    rank_l = cl - np.repeat(cl[starts], seg_count)
    cr = np.arange(len(gl)) - cl                  # exclusive prefix count of rights
    rank_r = cr - np.repeat(cr[starts], seg_count)
    dest = np.where(gl == 1, np.repeat(starts, seg_count) + rank_l,
                    np.repeat(starts + n_left, seg_count) + rank_r)
    return dest, n_left


def _sweep_partition(c, lo, hi, seg_count):
    """Exact SAH partition of small nodes (contiguous segments of `seg_count`
    primitives, centroids c, boxes lo, hi) along each node's longest centroid
    axis: every split between neighbours in centroid order is costed, all
    nodes at once in arrays padded to the largest node. Returns go_right."""
    k = len(seg_count)
    P = int(seg_count.max())
    starts = _starts(seg_count)
    j = np.arange(P)
    valid = j[None, :] < seg_count[:, None]
    idx = np.where(valid, starts[:, None] + j[None, :], 0)
    ext = np.maximum.reduceat(c, starts, axis=0) - np.minimum.reduceat(c, starts, axis=0)
    axis = np.argmax(ext, axis=1)
    order = np.argsort(np.where(valid, c[idx, axis[:, None]], np.inf), axis=1, kind="stable")
    sidx = np.take_along_axis(idx, order, 1)
    sval = np.take_along_axis(valid, order, 1)[..., None]
    slo = np.where(sval, lo[sidx], np.inf)             # padding: empty boxes
    shi = np.where(sval, hi[sidx], -np.inf)
    n_left = np.arange(1, P)[None, :]                   # split after sorted position i
    n_right = seg_count[:, None] - n_left
    left, right = _split_areas(slo, shi)
    cost = n_left * left + n_right * np.where(n_right > 0, right, 0)
    pos = np.argmin(np.where(n_right > 0, cost, np.inf), axis=1)
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.broadcast_to(j, order.shape), 1)
    return (rank > pos[:, None])[valid]


def _sah_partition(c, lo, hi, seg_count, n_bins, fallback):
    """Binned-SAH partition of primitives with centroids c and boxes lo, hi
    ((m, 3) float32, contiguous per node; node sizes `seg_count`). Returns
    go_right (bool per primitive); nodes where no plane separates anything
    (all centroids in one bin) keep `fallback`."""
    k = len(seg_count)
    starts = _starts(seg_count)
    seg = np.repeat(np.arange(k, dtype=np.int32), seg_count)
    cmin = np.minimum.reduceat(c, starts, axis=0)
    cmax = np.maximum.reduceat(c, starts, axis=0)
    ext = cmax - cmin
    scale = np.where(ext > 0, n_bins / np.where(ext > 0, ext, 1.0), 0.0).astype(np.float32)
    # Large nodes bin an evenly strided sample of at most SAH_SAMPLES primitives:
    # the cost estimate hardly changes, and the top levels stop dominating the build.
    stride = np.maximum(1, seg_count // SAH_SAMPLES)
    if np.any(stride > 1):
        local = np.arange(len(c)) - np.repeat(starts, seg_count)
        sub = np.flatnonzero(local % np.repeat(stride, seg_count) == 0)
        cs, los, his, segs = c.take(sub, 0), lo.take(sub, 0), hi.take(sub, 0), seg.take(sub)
    else:
        cs, los, his, segs = c, lo, hi, seg
    n_s = np.bincount(segs, minlength=k)
    b = ((cs - np.repeat(cmin, n_s, axis=0)) * np.repeat(scale, n_s, axis=0)).astype(np.int32)
    np.clip(b, 0, n_bins - 1, out=b)
    b = np.ascontiguousarray(b.T)                 # (3, m): one contiguous row per axis
    segb = segs * np.int32(n_bins)
    plo = [np.ascontiguousarray(los[:, j]) for j in range(3)]
    phi = [np.ascontiguousarray(his[:, j]) for j in range(3)]
    best_cost = np.full(k, np.inf)
    best_axis = np.zeros(k, dtype=np.int64)
    best_split = np.zeros(k, dtype=np.int64)
    for a in range(3):
        key = segb + b[a]
        cnt = np.bincount(key, minlength=k * n_bins).reshape(k, n_bins)
        blo = np.full((3, k * n_bins), np.inf, dtype=np.float32)
        bhi = np.full((3, k * n_bins), -np.inf, dtype=np.float32)
        for j in range(3):                  # 1-D ufunc.at takes numpy's fast path
            np.minimum.at(blo[j], key, plo[j])
            np.maximum.at(bhi[j], key, phi[j])
        blo = blo.reshape(3, k, n_bins).transpose(1, 2, 0)
        bhi = bhi.reshape(3, k, n_bins).transpose(1, 2, 0)
        # Sweep: left side = bins [0, s], right side = bins [s+1, n_bins).
        lcnt = np.cumsum(cnt, axis=1)[:, :-1]
        rcnt = np.cumsum(cnt[:, ::-1], axis=1)[:, ::-1][:, 1:]
        la, ra = _split_areas(blo, bhi)
        cost = lcnt * np.where(lcnt > 0, la, 0) + rcnt * np.where(rcnt > 0, ra, 0)
        cost = np.where((lcnt > 0) & (rcnt > 0), cost, np.inf)
        s = np.argmin(cost, axis=1)
        cbest = cost[np.arange(k), s]
        better = cbest < best_cost
        best_cost = np.where(better, cbest, best_cost)
        best_axis = np.where(better, a, best_axis)
        best_split = np.where(better, s, best_split)
    # Partition every primitive by the chosen plane (bin index along the best axis).
    ok = np.repeat(np.isfinite(best_cost), seg_count)
    ax = np.repeat(best_axis, seg_count)
    cax = np.take_along_axis(c, ax[:, None], axis=1)[:, 0]
    bin_ax = ((cax - np.repeat(cmin[np.arange(k), best_axis], seg_count)) *
              np.repeat(scale[np.arange(k), best_axis], seg_count)).astype(np.int32)
    right = np.clip(bin_ax, 0, n_bins - 1) > np.repeat(best_split, seg_count)
    return np.where(ok, right, fallback)


def _flatten(left, leaf_start, leaf_count, box_lo, box_hi, prim_order, levels):
    """BFS tree -> depth-first interior-node arrays with child boxes in parents.

    Depth-first (preorder) indices are computed without a Python loop over
    nodes: subtree sizes bottom-up, then index(left child) = index(parent) + 1
    and index(right child) = index(parent) + 1 + interior nodes under the left.
    """
    f32 = lambda a, d: np.nextafter(a.astype(np.float32), d)   # round outwards: conservative
    if leaf_count[0] > 0:   # a single primitive: a root whose two slots hold the same leaf
        box = np.concatenate([f32(box_lo[0], -np.inf), f32(box_hi[0], np.inf)])
        s, c = leaf_start[0], leaf_count[0]
        return BVH(np.concatenate([box, box]).astype(np.float32),
                   np.array([s, c, s, c], dtype=np.uint32), prim_order, depth=1, n_leaves=1)
    m = len(left)
    interior = left >= 0
    size = interior.astype(np.int64)              # interior nodes in each subtree
    ids = np.nonzero(interior)[0]
    # Interior nodes level by level from the root (one numpy step per level).
    frontier = np.array([0])
    level_nodes = []
    while len(frontier):
        level_nodes.append(frontier)
        kids = np.concatenate([left[frontier], left[frontier] + 1])
        frontier = kids[interior[kids]]
    for lv in reversed(level_nodes):
        l, r = left[lv], left[lv] + 1
        size[lv] = 1 + size[l] * interior[l] + size[r] * interior[r]
    pre = np.zeros(m, dtype=np.int64)
    for lv in level_nodes:
        l, r = left[lv], left[lv] + 1
        pre[l] = pre[lv] + 1
        pre[r] = pre[lv] + 1 + size[l] * interior[l]
    n_int = int(interior.sum())
    node_f = np.empty((n_int, 12), dtype=np.float32)
    node_u = np.empty((n_int, 4), dtype=np.uint32)
    src = ids
    dst = pre[ids]
    for k in range(2):
        cid = left[src] + k
        node_f[dst, 6 * k:6 * k + 3] = f32(box_lo[cid], -np.inf)
        node_f[dst, 6 * k + 3:6 * k + 6] = f32(box_hi[cid], np.inf)
        is_leaf = leaf_count[cid] > 0
        node_u[dst, 2 * k] = np.where(is_leaf, leaf_start[cid], pre[cid])
        node_u[dst, 2 * k + 1] = np.where(is_leaf, leaf_count[cid], 0)
    return BVH(node_f.reshape(-1), node_u.reshape(-1), prim_order, depth=len(level_nodes),
               n_leaves=int((leaf_count > 0).sum()))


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
