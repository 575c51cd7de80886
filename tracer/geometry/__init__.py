"""Primitives: intersection (preliminary hits), surface interaction, and the
device-table layout of each primitive type, one module per type.

A preliminary hit is ``(t, prim_ref, b1, b2)``: distance along the ray, the
packed primitive reference (type in the top two bits, index below) and two
primitive-specific numbers (triangle barycentrics of v1 and v2; for
cylinders b1 says which part was hit). Each primitive module turns its hits
into a surface record with a conservative bound on the hit point's absolute
error (:mod:`.interaction` dispatches over the types, :mod:`.offset` spawns
rays outside that bound).
"""
import drjit as dr

from ..types import T

TRIANGLE, SPHERE, CYLINDER = 0, 1, 2
TYPE_SHIFT = 30
INDEX_MASK = (1 << TYPE_SHIFT) - 1
INVALID_REF = 0xFFFFFFFF


def pack_ref(kind, index):
    return (kind << TYPE_SHIFT) | index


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


def wide(x):
    """`x` (a Float or Array3f of the working precision) as float64: the
    precise quadric tests of a float32 kernel compute in float64 (exact
    conversion); in the float64 variant this is the identity."""
    t = T()
    if t.double:
        return x
    return (dr.float64_array_t(type(x)))(x)


def narrow(x):
    """A float64 value of :func:`wide` back in the working precision (one rounding)."""
    t = T()
    if t.double:
        return x
    return (dr.float32_array_t(type(x)))(x)
