"""Triangles: device table, watertight intersection, surface interaction.

The test is Woop, Benthin and Wald's (JCGT 2013) as pbrt-v4 implements it:
the ray is translated to the origin, its dominant direction axis is
permuted to z and the triangle is sheared so the ray becomes +z; the hit
test is then three 2D edge functions that are exact in sign for shared
edges, so a ray can never slip between two triangles that share an edge.
Two additions make it hold at every scale (issue 9):
* where an edge function rounds to exactly 0 in float32, all three are
  recomputed in float64 from the float32 sheared coordinates (a product of
  two float32 values is exact in float64, so the sign is exact: a ray
  through a vertex or along an edge is decided like its neighbours);
* a hit is kept only where t exceeds a conservative bound on t's rounding
  error (pbrt-v4's delta_t, then a tighter per-vertex bound), so a ray
  starting exactly on the stored triangle's plane, a camera exactly on a
  plane for instance, never hits it at a t that only rounding made
  positive. (An origin that is merely rounded near the plane lies in front
  of or behind it for real; rays spawned from hits are pushed out of the
  error box instead, tracer.geometry.offset.)

Tables: ``scene.tri_f`` a row of STRIDE = 16 words per triangle, v0, v1,
v2 in the first 9 and zeros after (a 64-byte row is one packet gather,
:func:`tracer.geometry.gather_row`), ``scene.tri_nf``
the vertex normals alike (0 where the mesh has none), ``scene.tri_uv`` 6
words (uv0, uv1, uv2), ``scene.tri_shape`` the shape id.
"""
import drjit as dr
import numpy as np

from .. import tolerances as tol
from ..types import T
from . import gather_row

WORDS = 9       # words of a triangle row in use (v0, v1, v2)
STRIDE = 16     # words per row: 64 bytes, read with one packet gather


def table_np(v):
    """(n, 3, 3) vertices (or vertex normals) -> (n, STRIDE) rows, zero-padded."""
    v = np.asarray(v).reshape(-1, WORDS)
    return np.concatenate([v, np.zeros((len(v), STRIDE - WORDS), v.dtype)], axis=1)


def bounds_np(v0, v1, v2):
    """(n, 3) x3 -> lo, hi : (n, 3) boxes."""
    return np.minimum(np.minimum(v0, v1), v2), np.maximum(np.maximum(v0, v1), v2)


def gather(scene, idx, active=True, table=None):
    """Three Array3f of triangles `idx` (default: vertices; scene.tri_nf:
    vertex normals)."""
    t = T()
    g = gather_row(scene.tri_f if table is None else table, idx, STRIDE, WORDS, active)
    return t.Array3f(g[0], g[1], g[2]), t.Array3f(g[3], g[4], g[5]), t.Array3f(g[6], g[7], g[8])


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


def _edges_f64(ax, ay, bx, by, cx, cy):
    """The three edge functions in float64 (exact products of float32 inputs)."""
    W = lambda x: T().Float64(x)
    ax, ay, bx, by, cx, cy = (W(x) for x in (ax, ay, bx, by, cx, cy))
    return cx * by - cy * bx, ax * cy - ay * cx, bx * ay - by * ax


def _abs_max3(a, b, c):
    return dr.maximum(dr.maximum(dr.abs(a), dr.abs(b)), dr.abs(c))


def intersect(sh, v0, v1, v2, tmax, fallback=True, t_bound=True):
    """Watertight test of one triangle per lane.

    sh : RayShear of the rays; v0, v1, v2 : Array3f vertices; tmax : Float.
    fallback : recompute edge functions that are exactly 0 in float64 (a
    no-op in the float64 variant); t_bound : keep only hits beyond the
    conservative bound on t's rounding error (else t > 0).
    Returns (hit : Bool, t : Float, b1 : Float, b2 : Float), b1/b2 being the
    barycentric weights of v1 and v2. Lanes that miss hold unspecified t/b.
    """
    t = T()
    dbl = t.double
    a = v0 - sh.o
    b = v1 - sh.o
    c = v2 - sh.o
    pick = RayShear._pick
    az, bz, cz = pick(a, sh.kz), pick(b, sh.kz), pick(c, sh.kz)
    ax0, ay0 = pick(a, sh.kx), pick(a, sh.ky)       # before the shear (for the t bound)
    bx0, by0 = pick(b, sh.kx), pick(b, sh.ky)
    cx0, cy0 = pick(c, sh.kx), pick(c, sh.ky)
    ax = ax0 - sh.sx * az
    ay = ay0 - sh.sy * az
    bx = bx0 - sh.sx * bz
    by = by0 - sh.sy * bz
    cx = cx0 - sh.sx * cz
    cy = cy0 - sh.sy * cz
    # Scaled barycentrics: signed 2D edge functions.
    u = cx * by - cy * bx
    v = ax * cy - ay * cx
    w = bx * ay - by * ax
    if fallback and not dbl:
        # pbrt-v4: where an edge function is exactly 0, recompute all three in
        # float64, in a symbolic branch that packets without such a lane skip.
        zero = (u == 0) | (v == 0) | (w == 0)
        u, v, w = dr.if_stmt(args=(ax, ay, bx, by, cx, cy, u, v, w), cond=zero,
                             true_fn=lambda *a: tuple(t.Float(e) for e in _edges_f64(*a[:6])),
                             false_fn=lambda *a: a[6:])
    # Inside when all three have one sign (zero counts for both: edges are shared).
    hit = ~(((u < 0) | (v < 0) | (w < 0)) & ((u > 0) | (v > 0) | (w > 0)))
    det = u + v + w
    hit &= det != 0
    az, bz, cz = az * sh.sz, bz * sh.sz, cz * sh.sz
    tt = u * az + v * bz + w * cz
    # Depth test without dividing: sign of det decides the direction of the inequalities.
    pos = det > 0
    hit &= dr.select(pos, tt < tmax * det, tt > tmax * det)
    tt_s = dr.select(pos, tt, -tt)                  # |det| t
    # Conservative t > 0: t must exceed a bound on its own rounding error.
    # pbrt-v4's delta_t (IntersectTriangle) is cheap but uses the largest
    # coordinates for every term, which rejects true hits on needle and
    # sliver triangles (aspect 1e6: a bound of ~1.8 at t = 1). So it is a
    # first stage: hits beyond it are kept; the few lanes inside it get the
    # tighter per-vertex bound of _t_error (which never exceeds pbrt's).
    # Both are scaled by |det|, like tt, and run in symbolic branches: only
    # for packets with a candidate hit (most tests in a traversal miss).
    # Without t_bound: plain t > 0.
    if t_bound:
        ok = dr.if_stmt(args=(hit, tt_s, (ax0, ay0, bx0, by0, cx0, cy0), (ax, ay, bx, by, cx, cy),
                              (az, bz, cz), sh.sx, sh.sy, u, v, w),
                        cond=hit,
                        true_fn=lambda *a: _t_beyond_error(*a[1:], dbl=dbl),
                        false_fn=lambda h, *_: dr.zeros(type(h), dr.width(h)))
    else:
        ok = tt_s > 0
    hit &= ok
    inv = dr.rcp(det)
    return hit, tt * inv, v * inv, w * inv


def _t_beyond_error(tt_s, p0, p, z, sx, sy, u, v, w, dbl):
    """tt_s (= |det| t) beyond the rounding bound: pbrt-v4's, else _t_error's."""
    ax, ay, bx, by, cx, cy = p
    az, bz, cz = z
    max_z = _abs_max3(az, bz, cz)
    max_x = _abs_max3(ax, bx, cx)
    max_y = _abs_max3(ay, by, cy)
    max_e = _abs_max3(u, v, w)
    g = lambda n: tol.gamma(n, dbl)
    delta_z = g(3) * max_z
    delta_x = g(5) * (max_x + max_z)
    delta_y = g(5) * (max_y + max_z)
    delta_e = 2 * (g(2) * max_x * max_y + delta_y * max_x + delta_x * max_y)
    delta_t = 3 * (g(3) * max_e * max_z + delta_e * max_z + delta_z * max_e)
    far = tt_s > delta_t
    near = ~far & (tt_s > 0)
    ok_near = dr.if_stmt(
        args=(near, tt_s, p0, p, z, sx, sy, u, v, w), cond=near,
        true_fn=lambda nr, tts, *a: tts > _t_error(*a, dbl),
        false_fn=lambda nr, *_: dr.zeros(type(nr), dr.width(nr)))
    return far | ok_near


def _t_error(p0, p, z, sx, sy, u, v, w, dbl):
    """Bound on the rounding error of tt = u az + v bz + w cz (scaled by
    |det|, like tt) from the magnitudes of each vertex's own terms: sheared
    coordinates x = x0 - sx z are off by gamma(4)(|x0| + |sx z|) (with the
    rounding of v - o), an edge function x1 y2 - y1 x2 by gamma(2)(|x1 y2| +
    |y1 x2|) plus its inputs' errors times their partners, and the sum by
    gamma(6) of its terms plus the edge errors times |z|."""
    g = lambda n: tol.gamma(n, dbl)
    ax0, ay0, bx0, by0, cx0, cy0 = p0
    ax, ay, bx, by, cx, cy = p
    az, bz, cz = z
    e = lambda x0, s, zz: g(4) * (dr.abs(x0) + dr.abs(s * zz))
    dax, day, dbx, dby = e(ax0, sx, az), e(ay0, sy, az), e(bx0, sx, bz), e(by0, sy, bz)
    dcx, dcy = e(cx0, sx, cz), e(cy0, sy, cz)

    def edge(x1, y1, x2, y2, dx1, dy1, dx2, dy2):   # error of x1 y2 - y1 x2
        return g(2) * (dr.abs(x1 * y2) + dr.abs(y1 * x2)) + dr.abs(y2) * dx1 + \
            dr.abs(x1) * dy2 + dr.abs(x2) * dy1 + dr.abs(y1) * dx2
    du = edge(cx, cy, bx, by, dcx, dcy, dbx, dby)
    dv = edge(ax, ay, cx, cy, dax, day, dcx, dcy)
    dw = edge(bx, by, ax, ay, dbx, dby, dax, day)
    az, bz, cz = dr.abs(az), dr.abs(bz), dr.abs(cz)
    return g(6) * (dr.abs(u) * az + dr.abs(v) * bz + dr.abs(w) * cz) + du * az + dv * bz + dw * cz


def barycentrics(p, v0, v1, v2):
    """Weights (b1, b2) of v1 and v2 of the point p in the triangle's plane."""
    e1, e2, ep = v1 - v0, v2 - v0, p - v0
    d00, d01, d11 = dr.dot(e1, e1), dr.dot(e1, e2), dr.dot(e2, e2)
    d20, d21 = dr.dot(ep, e1), dr.dot(ep, e2)
    inv = dr.rcp(d00 * d11 - d01 * d01)
    return (d11 * d20 - d01 * d21) * inv, (d00 * d21 - d01 * d20) * inv


def interaction(o, d, t_hit, b1, b2, v0, v1, v2, moving=False):
    """Hit point, unit normal, barycentrics and error bound of triangle hits.

    p = b0 v0 + b1 v1 + b2 v2 (more accurate than o + t d), with error
    gamma(7) sum_j |b_j v_j| (pbrt-v4, Triangle::InteractionFromIntersection).
    moving : o and d carry gradients: the hit is re-intersected with the
    triangle's plane differentiably so p and its barycentrics follow the
    ray; its bound then also covers o + t d, gamma(3)(|o| + |t d|).
    Returns (p, n, t, b0, b1, b2, p_err).
    """
    dbl = T().double
    n = dr.normalize(dr.cross(v1 - v0, v2 - v0))
    th = t_hit
    if moving:
        th = dr.dot(v0 - o, n) / dr.dot(d, n)
        p = o + th * d
        b1, b2 = barycentrics(p, v0, v1, v2)
    b0 = 1.0 - b1 - b2
    if not moving:
        p = b0 * v0 + b1 * v1 + b2 * v2
    p_err = tol.gamma(7, dbl) * (dr.abs(b0 * v0) + dr.abs(b1 * v1) + dr.abs(b2 * v2))
    if moving:
        p_err = dr.maximum(p_err, tol.gamma(3, dbl) * (dr.abs(dr.detach(o)) +
                                                      dr.abs(dr.detach(th * d))))
    return p, n, th, b0, b1, b2, p_err
