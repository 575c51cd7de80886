"""Spawning secondary rays without self-intersection."""
import drjit as dr

from .. import tolerances as tol
from ..types import T


def offset_ray_origin(p, n):
    """Move `p` off its surface to the side `n` points to (Wächter & Binder,
    Ray Tracing Gems ch. 6): each coordinate is nudged by a number of ULPs
    proportional to the normal component, so the offset grows with the
    coordinate's magnitude; near the origin, where ULPs are tiny, a small
    absolute offset is used instead."""
    t = T()
    if t.double:
        I, scale = t.Int64, tol.OFFSET_INT_SCALE * 2.0**29   # 52- vs 23-bit mantissa
    else:
        I, scale = t.Int32, tol.OFFSET_INT_SCALE
    out = []
    for k in range(3):
        pk, nk = p[k], n[k]
        of = I(scale * nk)
        bits = dr.reinterpret_array(I, pk)
        moved = dr.reinterpret_array(t.Float, bits + dr.select(pk < 0, -of, of))
        out.append(dr.select(dr.abs(pk) < tol.OFFSET_ORIGIN, pk + tol.OFFSET_FLOAT_SCALE * nk, moved))
    out = t.Array3f(*out)
    # Same value, but differentiable: the spawned origin moves with p (the
    # integer nudge alone would cut the gradient).
    return p + dr.detach(out - p)
