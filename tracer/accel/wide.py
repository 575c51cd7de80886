"""4-wide BVH with quantised child boxes, collapsed from the binary BVH.

The binary tree of :func:`tracer.accel.bvh.build_bvh` is collapsed top-down
(:func:`collapse`): a wide node starts with a binary node's two children and
repeatedly replaces its interior child of largest surface area by that
child's two children (Embree's rule) until it has four children or only
leaves. Leaves are the binary tree's leaves (same child references).

Device record (:func:`device_nodes4`), 16 uint32 words, one 64-byte line,
read like the binary record with 7 64-bit gathers but holding 4 boxes:

``0-2``   origin.xyz: float32, the union of the children's boxes' lower corner
``3``     exponent bytes ex | ey << 8 | ez << 16: the axis' scale is 2^(e-127)
``4-9``   planes lo.x, lo.y, lo.z, hi.x, hi.y, hi.z: byte c of a word is child c's
          quantised plane q (0-255); the plane is origin + q * scale
``10-13`` child references (as the binary record's; 0: no child, as the root
          is never a child)

The host moves each plane q outwards until the decoded box (float32
origin + q * scale, exact with a power-of-two scale but for one rounding)
contains its child's box with a margin of PLANE_MARGIN steps (or q = 0,
the origin itself), so the traversal tests boxes that contain the binary
tree's: the same hits, only more boxes pass. The margin covers the
kernel's folded distance fma(q, scale / d, (origin - o) / d), whose
rounding moves a plane by at most ~2^-23 q steps (tolerances.WIDE_BOX_WIDEN).
"""
import weakref

import numpy as np

from .bvh import LEAF_BIT, LEAF_SHIFT, NODE_WORDS, box_area

WIDE_STACK = 121         # traversal stack of the wide layout: 3 pushes per level
WIDE_MAX_DEPTH = (WIDE_STACK - 1) // 3
E_MIN = 27               # smallest stored exponent byte (2^-100): no denormal scales
E_MAX = 127 + 28         # largest: 2^28 / TINY_DIRECTION stays finite in float32
PLANE_MARGIN = 2.0**-10  # decoded planes lie this many steps outside the box, at least


def collapse(bvh):
    """Binary BVH -> wide-node topology: a list of levels from the root, each
    (slots : (k, 4) int64 binary child ids 2 * node + side, -1 for none),
    the wide nodes in breadth-first order, each node's interior children
    consecutive in the next level. :func:`device_nodes4` collapses a tree
    once and keeps the plan for its refits (:func:`_topology`)."""
    f = bvh.node_f.reshape(-1, 2, 6)
    u = bvh.node_u.reshape(-1, 2, 2).astype(np.int64)
    interior = u[:, :, 1] == 0                      # per binary child id (node, side)
    area = np.where(interior, box_area(f[:, :, :3].astype(np.float64), f[:, :, 3:].astype(np.float64)),
                    -1.0).reshape(-1)
    interior = interior.reshape(-1)
    target = u[:, :, 0].reshape(-1)                 # interior child's binary node index
    levels = []
    frontier = np.array([0])
    while len(frontier):
        k = len(frontier)
        slots = np.full((k, 4), -1, dtype=np.int64)
        slots[:, 0], slots[:, 1] = 2 * frontier, 2 * frontier + 1
        rows = np.arange(k)
        for free in (2, 3):                         # expand the largest interior child
            a = np.where(slots >= 0, area[np.maximum(slots, 0)], -1.0)
            j = np.argmax(a, axis=1)
            sel = a[rows, j] >= 0
            c = target[slots[rows[sel], j[sel]]]
            slots[rows[sel], j[sel]] = 2 * c
            slots[rows[sel], free] = 2 * c + 1
        levels.append(slots)
        inner = (slots >= 0) & interior[np.maximum(slots, 0)]
        frontier = target[slots[inner]]             # row-major: each node's children together
    return levels


def device_nodes4(bvh):
    """(n_wide * 16,) uint32: the wide traversal's node records (module doc),
    or None where the layout cannot hold the tree (a box that is not finite
    in float32 or wider than 255 * 2^28, or deeper than WIDE_MAX_DEPTH wide
    levels)."""
    topo = _topology(bvh)
    f = bvh.node_f.reshape(-1, 6).astype(np.float32)          # per binary child id
    if topo is None or not np.all(np.isfinite(f)):
        return None
    s, valid, ref, pre = topo
    n = len(s)
    lo = np.where(valid[..., None], f[s, :3], np.inf).astype(np.float32)    # (n, 4, 3)
    hi = np.where(valid[..., None], f[s, 3:], -np.inf).astype(np.float32)
    origin = lo.min(1)
    top = hi.max(1)
    ext = top.astype(np.float64) - origin.astype(np.float64)               # (n, 3)
    with np.errstate(divide="ignore"):
        e = np.ceil(np.log2(np.where(ext > 0, ext / 255.0, 1.0)))
    eb = np.clip(e + 127, E_MIN, E_MAX + 1).astype(np.int64)
    vm = valid[..., None]
    lo64, hi64 = lo.astype(np.float64), hi.astype(np.float64)
    o = origin[:, None, :]
    for _ in range(8):          # widen the scale of axes whose planes do not fit in a byte
        if eb.max() > E_MAX:
            return None
        scale = (eb.astype(np.uint32) << np.uint32(23)).view(np.float32)[:, None, :]   # (n, 1, 3)
        m = PLANE_MARGIN * scale.astype(np.float64)
        lo_q = np.clip(np.where(vm, np.floor((lo64 - o - m) / scale), 0), 0, 255).astype(np.float32)
        hi_q = np.clip(np.where(vm, np.ceil((hi64 - o + m) / scale), 0), 0, 256).astype(np.float32)
        for _ in range(4):      # the float32 decode; move planes outwards where it falls short
            bad_lo = vm & (lo_q > 0) & ((o + lo_q * scale).astype(np.float64) > lo64 - m)
            bad_hi = vm & ((o + hi_q * scale).astype(np.float64) < hi64 + m)
            if not (bad_lo.any() or bad_hi.any()):
                break
            lo_q = lo_q - bad_lo
            hi_q = hi_q + bad_hi
        over = (hi_q > 255) | bad_hi
        if not over.any():
            break
        eb = eb + over.any(1)
    else:
        raise AssertionError("wide BVH quantisation did not converge")
    rec = np.zeros((n, NODE_WORDS), dtype=np.uint32)
    rec[:, 0:3] = origin.view(np.uint32)
    rec[:, 3] = (eb[:, 0] | (eb[:, 1] << 8) | (eb[:, 2] << 16)).astype(np.uint32)
    shift = (8 * np.arange(4, dtype=np.uint32))[None, :]
    for a in range(3):
        rec[:, 4 + a] = np.bitwise_or.reduce(lo_q[:, :, a].astype(np.uint32) << shift, axis=1)
        rec[:, 7 + a] = np.bitwise_or.reduce(hi_q[:, :, a].astype(np.uint32) << shift, axis=1)
    rec[:, 10:14] = ref
    out = np.empty_like(rec)
    out[pre] = rec                  # depth first (_topology)
    return out.reshape(-1)


_TOPOLOGY = {}   # id(node_u) -> (weak reference to node_u, _topology's result)


def _topology(bvh):
    """The collapsed tree's shape: (s : (n, 4) binary child id of each wide
    child slot, valid : (n, 4) bool, ref : (n, 4) uint32 child references,
    pre : (n,) each breadth-first node's record index), or None where it is
    deeper than WIDE_MAX_DEPTH. Cached per binary tree shape (``node_u``,
    which a refit shares), so a refit re-quantises the boxes under the plan
    collapsed at the build (as a refit keeps the binary tree)."""
    key = id(bvh.node_u)
    hit = _TOPOLOGY.get(key)
    if hit is not None and hit[0]() is bvh.node_u:
        return hit[1]
    levels = collapse(bvh)
    topo = None
    if len(levels) <= WIDE_MAX_DEPTH:
        u = bvh.node_u.reshape(-1, 2).astype(np.int64)
        slots = np.concatenate(levels)
        n = len(slots)
        valid = slots >= 0
        s = np.maximum(slots, 0)
        # breadth-first index of every interior child (row-major) ...
        interior = valid & (u[s, 1] == 0)
        ref = np.zeros((n, 4), dtype=np.uint64)
        ref[interior] = 1 + np.arange(int(interior.sum()), dtype=np.uint64)
        leaf = valid & ~interior
        if u[s[leaf], 0].max(initial=0) >= 1 << (31 - LEAF_SHIFT):
            raise ValueError("BVH too large for 32-bit child references")
        ref[leaf] = (np.uint64(LEAF_BIT) | (u[s[leaf], 0].astype(np.uint64) << np.uint64(LEAF_SHIFT))
                     | u[s[leaf], 1].astype(np.uint64))
        # ... and the records in depth-first order (the first interior child
        # follows its parent), as the binary nodes: against breadth first
        # (each node's children together) 1.01x (100k dragon) and 1.03-1.04x
        # (1M, incoherent rays), same hits.
        pre = _preorder(interior, [len(lv) for lv in levels])
        ref = np.where(interior, pre[np.minimum(ref, n - 1).astype(np.int64)], ref).astype(np.uint32)
        topo = (s, valid, ref, pre)
    _TOPOLOGY[key] = (weakref.ref(bvh.node_u, lambda _, k=key: _TOPOLOGY.pop(k, None)), topo)
    return topo


def _preorder(interior, level_sizes):
    """Depth-first (preorder) index of each breadth-first wide node, from
    the (n, 4) mask of interior children (breadth-first, row-major)."""
    n = len(interior)
    parent = np.repeat(np.arange(n), interior.sum(1))       # parent of nodes 1..n-1
    parent = np.concatenate(([0], parent))
    starts = np.concatenate(([0], np.cumsum(level_sizes)))
    size = np.ones(n, dtype=np.int64)
    for a, b in zip(starts[-2:0:-1], starts[-1:1:-1]):       # levels bottom-up, not the root
        np.add.at(size, parent[a:b], size[a:b])
    pre = np.zeros(n, dtype=np.int64)
    for a, b in zip(starts[1:-1], starts[2:]):
        ids = np.arange(a, b)
        s = size[ids]
        cs = np.cumsum(s) - s                                # exclusive, over the level
        first = np.r_[True, parent[ids][1:] != parent[ids][:-1]]
        group = np.maximum.accumulate(np.where(first, np.arange(len(ids)), 0))
        pre[ids] = pre[parent[ids]] + 1 + cs - cs[group]
    return pre


def decode4(rec):
    """Records -> (lo, hi : (n, 4, 3) float32 boxes as the kernel decodes
    them, ref : (n, 4) uint32). For tests."""
    rec = rec.reshape(-1, NODE_WORDS)
    origin = rec[:, 0:3].view(np.float32)[:, None, :]
    eb = (rec[:, 3:4] >> (8 * np.arange(3, dtype=np.uint32))) & 0xFF
    scale = (eb << np.uint32(23)).view(np.float32)[:, None, :]
    q = (rec[:, 4:10, None] >> (8 * np.arange(4, dtype=np.uint32))[None, None, :]) & 0xFF  # (n, 6, 4)
    q = q.transpose(0, 2, 1).astype(np.float32)
    return origin + q[..., :3] * scale, origin + q[..., 3:] * scale, rec[:, 10:14]
