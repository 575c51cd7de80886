"""Watertight ray/triangle intersection (Woop, Benthin, Wald 2013).

The ray is translated to the origin, its dominant direction axis is permuted
to z and the triangle is sheared so the ray becomes +z; the hit test is then
three 2D edge functions that are exact in sign for shared edges, so a ray can
never slip between two triangles that share an edge (no cracks in meshes).
"""
import drjit as dr
import numpy as np

from ..types import T


class RayShear:
    """Per-ray constants of the watertight test, computed once before traversal."""

    def __init__(self, o, d):
        t = T()
        ad = dr.abs(d)
        # kz: axis of the largest |d| component; kx, ky the other two, swapped
        # when d[kz] < 0 to keep the triangle's winding (and hence signs) intact.
        kz = dr.select((ad.x >= ad.y) & (ad.x >= ad.z), t.UInt32(0),
                       dr.select(ad.y >= ad.z, t.UInt32(1), t.UInt32(2)))
        kx = dr.select(kz == 2, t.UInt32(0), kz + 1)
        ky = dr.select(kx == 2, t.UInt32(0), kx + 1)
        dz = self._pick(d, kz)
        swap = dz < 0
        kx, ky = dr.select(swap, ky, kx), dr.select(swap, kx, ky)
        self.kx, self.ky, self.kz = kx, ky, kz
        self.o = o
        self.sx = self._pick(d, kx) / dz
        self.sy = self._pick(d, ky) / dz
        self.sz = 1.0 / dz

    FIELDS = ("o", "kx", "ky", "kz", "sx", "sy", "sz")

    def fields(self):
        """The per-ray constants as a tuple (to carry them as loop state)."""
        return tuple(getattr(self, k) for k in self.FIELDS)

    @classmethod
    def from_fields(cls, *values):
        s = cls.__new__(cls)
        for k, v in zip(cls.FIELDS, values):
            setattr(s, k, v)
        return s

    @staticmethod
    def _pick(v, k):
        return dr.select(k == 0, v.x, dr.select(k == 1, v.y, v.z))


def intersect_triangle(sh, v0, v1, v2, tmax):
    """Watertight test of one triangle per lane.

    sh : RayShear of the rays; v0, v1, v2 : Array3f vertices; tmax : Float.
    Returns (hit : Bool, t : Float, b1 : Float, b2 : Float), b1/b2 being the
    barycentric weights of v1 and v2. Lanes that miss hold unspecified t/b.
    """
    a = v0 - sh.o
    b = v1 - sh.o
    c = v2 - sh.o
    pick = RayShear._pick
    az, bz, cz = pick(a, sh.kz), pick(b, sh.kz), pick(c, sh.kz)
    ax = pick(a, sh.kx) - sh.sx * az
    ay = pick(a, sh.ky) - sh.sy * az
    bx = pick(b, sh.kx) - sh.sx * bz
    by = pick(b, sh.ky) - sh.sy * bz
    cx = pick(c, sh.kx) - sh.sx * cz
    cy = pick(c, sh.ky) - sh.sy * cz
    # Scaled barycentrics: signed 2D edge functions.
    u = cx * by - cy * bx
    v = ax * cy - ay * cx
    w = bx * ay - by * ax
    # Inside when all three have one sign (zero counts for both: edges are shared).
    hit = ~(((u < 0) | (v < 0) | (w < 0)) & ((u > 0) | (v > 0) | (w > 0)))
    det = u + v + w
    hit &= det != 0
    az, bz, cz = az * sh.sz, bz * sh.sz, cz * sh.sz
    tt = u * az + v * bz + w * cz
    # Depth test without dividing: sign of det decides the direction of the inequalities.
    pos = det > 0
    hit &= dr.select(pos, (tt > 0) & (tt < tmax * det), (tt < 0) & (tt > tmax * det))
    inv = dr.rcp(det)
    return hit, tt * inv, v * inv, w * inv


def triangle_bounds_np(v0, v1, v2):
    """(n, 3) x3 -> lo, hi : (n, 3) boxes."""
    return np.minimum(np.minimum(v0, v1), v2), np.maximum(np.maximum(v0, v1), v2)
