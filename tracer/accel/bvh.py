"""Binned-SAH BVH build in numpy, into flat depth-first arrays.

The build is level-synchronous: all nodes of one tree level are binned and
split together with vectorised segment operations, so Python does O(depth)
iterations of numpy work instead of one per node.

Layout (what the traversal kernel reads). Only interior nodes are stored; node
0 is the root and the first child of a node follows it (depth-first). Each
node holds its two children's boxes, so the traversal can test both children
and visit the nearer one first without fetching them:

``node_f : (n_nodes * 12,) float32`` child 0 lo.xyz, hi.xyz, child 1 lo.xyz, hi.xyz
``node_u : (n_nodes * 4,) uint32``   child 0 (offset, count), child 1 (offset, count)

A child with ``count == 0`` is the interior node ``offset``; one with
``count > 0`` is a leaf of the primitives ``prim_order[offset:offset+count]``.
The root is always interior (the traversal starts by expanding node 0): a
root with few primitives is still split in two, and a single primitive is
referenced by both child slots. (An "empty" slot cannot be expressed by a
box: the slab test accepts an inverted box as if it were ordered.)
"""
from dataclasses import dataclass

import numpy as np

N_BINS = 16          # SAH candidate planes per axis: 15
MAX_LEAF = 4         # leaves of 2-4 primitives traverse fastest (DRJIT_NOTES section 9)
MAX_DEPTH = 64       # the traversal's stack size; the builder asserts the tree fits
TRAVERSAL_COST = 1.0 # SAH cost of one node visit relative to one primitive test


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


def _area(lo, hi):
    e = np.maximum(hi - lo, 0.0)
    return 2.0 * (e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0])


def build_bvh(lo, hi, max_leaf=MAX_LEAF, n_bins=N_BINS):
    """Build a BVH over primitive boxes.

    lo, hi : (n, 3) float  primitive bounds (n >= 1)
    Returns a :class:`BVH`.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    n = len(lo)
    assert n >= 1 and lo.shape == (n, 3) and hi.shape == (n, 3)
    cen = 0.5 * (lo + hi)

    # Tree under construction (BFS order): per node its box and, for interior
    # nodes, two child ids; for leaves, a range of the output primitive order.
    box_lo = [lo.min(0)]
    box_hi = [hi.max(0)]
    child = {}                      # interior node id -> (left id, right id)
    leaf = {}                       # leaf node id -> (start, count) in out_order
    out_order = []
    out_len = 0

    # Working set: primitives of the nodes still to split, contiguous per node.
    prims = np.arange(n)
    seg_node = np.array([0])
    seg_count = np.array([n])
    if n == 1:
        leaf[0] = (0, n)
        out_order.append(prims)
        seg_count = seg_count[:0]
        prims = prims[:0]
    levels = 0
    next_id = 1
    while len(seg_count):
        levels += 1
        k = len(seg_count)
        starts = np.concatenate(([0], np.cumsum(seg_count)[:-1]))
        seg = np.repeat(np.arange(k), seg_count)
        c = cen[prims]
        plo, phi = lo[prims], hi[prims]
        cmin = np.minimum.reduceat(c, starts, axis=0)
        cmax = np.maximum.reduceat(c, starts, axis=0)
        ext = cmax - cmin
        scale = np.where(ext > 0, n_bins / np.where(ext > 0, ext, 1.0), 0.0)
        b = ((c - cmin[seg]) * scale[seg]).astype(np.int64)
        np.clip(b, 0, n_bins - 1, out=b)

        best_cost = np.full(k, np.inf)
        best_axis = np.zeros(k, dtype=np.int64)
        best_split = np.zeros(k, dtype=np.int64)
        for a in range(3):
            key = seg * n_bins + b[:, a]
            cnt = np.bincount(key, minlength=k * n_bins).reshape(k, n_bins)
            blo = np.full((k * n_bins, 3), np.inf)
            bhi = np.full((k * n_bins, 3), -np.inf)
            np.minimum.at(blo, key, plo)
            np.maximum.at(bhi, key, phi)
            blo = blo.reshape(k, n_bins, 3)
            bhi = bhi.reshape(k, n_bins, 3)
            # Sweep: left side = bins [0, s], right side = bins [s+1, n_bins).
            lcnt = np.cumsum(cnt, axis=1)[:, :-1]
            rcnt = np.cumsum(cnt[:, ::-1], axis=1)[:, ::-1][:, 1:]
            llo = np.minimum.accumulate(blo, axis=1)[:, :-1]
            lhi = np.maximum.accumulate(bhi, axis=1)[:, :-1]
            rlo = np.minimum.accumulate(blo[:, ::-1], axis=1)[:, ::-1][:, 1:]
            rhi = np.maximum.accumulate(bhi[:, ::-1], axis=1)[:, ::-1][:, 1:]
            with np.errstate(invalid="ignore"):
                cost = lcnt * np.where(lcnt > 0, _area(llo, lhi), 0) + \
                       rcnt * np.where(rcnt > 0, _area(rlo, rhi), 0)
            cost = np.where((lcnt > 0) & (rcnt > 0), cost, np.inf)
            s = np.argmin(cost, axis=1)
            cbest = cost[np.arange(k), s]
            better = cbest < best_cost
            best_cost = np.where(better, cbest, best_cost)
            best_axis = np.where(better, a, best_axis)
            best_split = np.where(better, s, best_split)

        # Partition. Nodes without a valid plane (all centroids in one bin)
        # split at the middle of their primitive list, which bounds leaf size.
        median = ~np.isfinite(best_cost)
        go_right = b[np.arange(len(prims)), best_axis[seg]] > best_split[seg]
        local = np.arange(len(prims)) - starts[seg]
        go_right = np.where(median[seg], local >= seg_count[seg] // 2, go_right)
        order = np.argsort(seg * 2 + go_right, kind="stable")
        prims = prims[order]
        side = go_right[order]
        seg = seg[order]
        n_right = np.bincount(seg, weights=side, minlength=k).astype(np.int64)
        n_left = seg_count - n_right

        # Children: segments (node, left) then (node, right), both non-empty.
        ch_count = np.stack([n_left, n_right], axis=1).reshape(-1)
        ch_start = np.concatenate(([0], np.cumsum(ch_count)[:-1]))
        clo = np.minimum.reduceat(lo[prims], ch_start, axis=0)
        chi = np.maximum.reduceat(hi[prims], ch_start, axis=0)
        ids = next_id + np.arange(2 * k)
        next_id += 2 * k
        box_lo.extend(clo)
        box_hi.extend(chi)
        for j, nid in enumerate(seg_node):
            child[int(nid)] = (int(ids[2 * j]), int(ids[2 * j + 1]))
        is_leaf = ch_count <= max_leaf
        keep = np.zeros(len(prims), dtype=bool)
        for j in np.nonzero(is_leaf)[0]:
            s0, c0 = ch_start[j], ch_count[j]
            leaf[int(ids[j])] = (out_len, int(c0))
            out_order.append(prims[s0:s0 + c0])
            out_len += int(c0)
        keep = np.repeat(~is_leaf, ch_count)
        prims = prims[keep]
        seg_node = ids[~is_leaf]
        seg_count = ch_count[~is_leaf]
        if levels > MAX_DEPTH:
            raise RuntimeError(f"BVH deeper than {MAX_DEPTH} levels; the traversal stack cannot hold it")

    box_lo = np.asarray(box_lo)
    box_hi = np.asarray(box_hi)
    prim_order = np.concatenate(out_order) if out_order else np.zeros(0, np.int64)
    return _flatten(child, leaf, box_lo, box_hi, prim_order, levels)


def _flatten(child, leaf, box_lo, box_hi, prim_order, levels):
    """BFS tree -> depth-first interior-node arrays with child boxes in parents."""
    if 0 in leaf:   # a single primitive: a root whose two slots hold the same leaf
        box = np.concatenate([np.nextafter(box_lo[0].astype(np.float32), -np.inf),
                              np.nextafter(box_hi[0].astype(np.float32), np.inf)])
        node_f = np.concatenate([box, box]).astype(np.float32)
        s, c = leaf[0]
        node_u = np.array([s, c, s, c], dtype=np.uint32)
        return BVH(node_f, node_u, prim_order, depth=1, n_leaves=1)

    interior = []                     # BFS ids in depth-first preorder
    stack = [0]
    while stack:
        nid = stack.pop()
        interior.append(nid)
        l, r = child[nid]
        if r in child:
            stack.append(r)
        if l in child:
            stack.append(l)           # popped next: the first child follows its parent
    new_index = {nid: i for i, nid in enumerate(interior)}
    m = len(interior)
    node_f = np.empty((m, 12), dtype=np.float32)
    node_u = np.empty((m, 4), dtype=np.uint32)
    ids = np.array(interior)
    kids = np.array([child[i] for i in interior])          # (m, 2)
    for k in range(2):
        cid = kids[:, k]
        # Round boxes outwards when narrowing to float32 so they stay conservative.
        node_f[:, 6 * k:6 * k + 3] = np.nextafter(box_lo[cid].astype(np.float32), -np.inf)
        node_f[:, 6 * k + 3:6 * k + 6] = np.nextafter(box_hi[cid].astype(np.float32), np.inf)
        off = np.array([leaf[c][0] if c in leaf else new_index[c] for c in cid])
        cnt = np.array([leaf[c][1] if c in leaf else 0 for c in cid])
        node_u[:, 2 * k] = off
        node_u[:, 2 * k + 1] = cnt
    del ids
    return BVH(node_f.reshape(-1), node_u.reshape(-1), prim_order, depth=levels,
               n_leaves=len(leaf))
