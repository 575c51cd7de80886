"""Primitive intersection (preliminary hits) and surface interactions.

A preliminary hit is ``(t, prim_ref, b1, b2)``: distance along the ray, the
packed primitive reference (type in the top two bits, index below) and two
primitive-specific numbers (triangle barycentrics of v1 and v2; for
cylinders b1 says which part was hit). :mod:`.interaction` turns it into the
full surface record.
"""
TRIANGLE, SPHERE, CYLINDER = 0, 1, 2
TYPE_SHIFT = 30
INDEX_MASK = (1 << TYPE_SHIFT) - 1
INVALID_REF = 0xFFFFFFFF


def pack_ref(kind, index):
    return (kind << TYPE_SHIFT) | index
