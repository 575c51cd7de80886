"""The compiled part of the SAH BVH build (:mod:`tracer.accel.bvh`): numba
functions, nogil, so the two halves of a large build run in two threads.

In a module of its own so that ``import tracer`` does not import numba
(0.2 s) or load its cached machine code (0.2 s): a scene of at most
2 * MAX_LEAF primitives is built without it (bvh.build_bvh).
"""
import numba
import numpy as np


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
def split_node(c, lo, hi, ids, s, e, box, bins):
    """Binned-SAH split of rows [s, e), or at their middle when no plane
    separates any centroids (all equal). Returns the first right row.
    bins: scratch from :func:`bin_scratch`."""
    mid = _binned_split(c, lo, hi, ids, s, e, box, *bins)
    if mid < 0:
        mid = s + (e - s) // 2
        _bounds(lo, hi, s, mid, box, 0)
        _bounds(lo, hi, mid, e, box, 6)
    return mid


@numba.njit(nogil=True, cache=True)
def bin_scratch(n_bins):
    """Scratch arrays of :func:`_binned_split` (allocated once per build)."""
    return (np.zeros((3, n_bins), dtype=np.int64), np.empty((3, n_bins, 3), dtype=np.float32),
            np.empty((3, n_bins, 3), dtype=np.float32), np.empty(n_bins), np.empty(n_bins, dtype=np.int64))


@numba.njit(nogil=True, cache=True)
def build_rows(c, lo, hi, ids, max_leaf, n_bins, sweep_max, max_depth, node_f, node_u):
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
    bins = bin_scratch(n_bins)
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
            mid = split_node(c, lo, hi, ids, s, e, box, bins)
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
