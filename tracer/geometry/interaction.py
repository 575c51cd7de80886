"""Preliminary hit -> surface interaction (differentiable w.r.t. scene arrays).

UV conventions, in one place:
* triangle: the per-vertex uv (``uv0 uv1 uv2``, default (0,0), (1,0), (0,1))
  interpolated with barycentrics;
* plane quad: v0->(0,0), v1->(1,0), v2->(1,1), v3->(0,1) (set in scene.build);
* sphere: longitude/latitude about the world y axis through the centre:
  u = atan2(n.x, n.z)/(2 pi) + 1/2 (the seam u = 0/1 faces -z), v = 1/2 + asin(n.y)/pi
  (v = 0 at the bottom pole); poles give u from atan2(0, 0) = 0, never NaN;
* cylinder: u = angle around the axis / (2 pi) in [0, 1), measured in a frame
  built from the axis; v = (z + h) / (2h) along the axis on the body; the caps
  map the disk to the unit square, (x, y)/r * 1/2 + 1/2.
"""
import math

import drjit as dr

from . import CYLINDER, INDEX_MASK, SPHERE, TRIANGLE, TYPE_SHIFT
from .cylinder import PART_BODY, PART_TOP
from ..types import T


class SurfaceInteraction:
    """p : hit point, n : outward geometric normal (unit), ns : shading normal
    (interpolated vertex normals of meshes that have them, else n), uv, t,
    shape id, valid : Bool. Lanes with valid == False hold unspecified values."""

    def __init__(self, p, n, ns, uv, t, shape, valid):
        self.p, self.n, self.ns, self.uv, self.t, self.shape, self.valid = p, n, ns, uv, t, shape, valid


def _frame_u(axis):
    """A unit vector perpendicular to `axis` (Frisvad/Duff et al. branchless frame)."""
    t = T()
    sign = dr.copysign(1.0, axis.z)
    a = -1.0 / (sign + axis.z)
    b = axis.x * axis.y * a
    return t.Array3f(1.0 + sign * axis.x * axis.x * a, sign * b, -sign * axis.x)


def _barycentrics(p, v0, v1, v2):
    """Weights (b1, b2) of v1 and v2 of the point p in the triangle's plane."""
    e1, e2, ep = v1 - v0, v2 - v0, p - v0
    d00, d01, d11 = dr.dot(e1, e1), dr.dot(e1, e2), dr.dot(e2, e2)
    d20, d21 = dr.dot(ep, e1), dr.dot(ep, e2)
    inv = dr.rcp(d00 * d11 - d01 * d01)
    return (d11 * d20 - d01 * d21) * inv, (d00 * d21 - d01 * d20) * inv


def _sphere_root(o, d, c, r, t_ref):
    """The root of |o + t d - c| = r closest to t_ref, as a differentiable expression."""
    f = o - c
    a = dr.squared_norm(d)
    hb = dr.dot(f, d)
    l = f - (hb / a) * d
    disc = dr.maximum(a * (r * r - dr.squared_norm(l)), 0.0)
    q = -(hb + dr.copysign(dr.sqrt(disc), hb))
    t0, t1 = (dr.squared_norm(f) - r * r) / q, q / a
    return dr.select(dr.abs(t0 - t_ref) < dr.abs(t1 - t_ref), t0, t1)


def surface_interaction(scene, features, o, d, hit, moving=False):
    """Full record of the hit `hit` (PrelimHit) of rays (o, d).

    moving : o and d may carry gradients (the single-path loop follows
    refracted and reflected directions differentiably): triangle and sphere hits are
    re-intersected differentiably so the hit point moves with the ray; the
    traversal's values are used otherwise. Cylinders always use the
    traversal's distance (their hit point does not follow the ray)."""
    from ..accel.traverse import gather_cylinder, gather_sphere, gather_triangle
    t = T()
    n_l = dr.width(hit.t)
    valid = hit.valid
    kind = hit.prim_ref >> TYPE_SHIFT
    idx = hit.prim_ref & INDEX_MASK
    p = dr.zeros(t.Array3f, n_l)
    nrm = dr.zeros(t.Array3f, n_l)
    uv = dr.zeros(t.Array2f, n_l)
    shape = dr.full(t.Int32, -1, n_l)
    tt = t.Float(hit.t)
    shading = None                             # (mask, normal) of triangles with vertex normals
    if features.triangles:
        m = valid & (kind == TRIANGLE)
        v0, v1, v2 = gather_triangle(scene, idx, m)
        b1, b2 = hit.b1, hit.b2
        nt = dr.normalize(dr.cross(v1 - v0, v2 - v0))
        if moving:
            # Differentiable re-intersection with the triangle's plane, so the
            # hit point (and its barycentrics) follow the ray's origin and direction.
            t_ad = dr.dot(v0 - o, nt) / dr.dot(d, nt)
            pt = o + t_ad * d
            b1, b2 = _barycentrics(pt, v0, v1, v2)
            b0 = 1.0 - b1 - b2
            tt = dr.select(m, t_ad, tt)
        else:
            b0 = 1.0 - b1 - b2
            pt = b0 * v0 + b1 * v1 + b2 * v2      # more accurate than o + t d
        uvs = [dr.gather(t.Array2f, scene.tri_uv, idx * 3 + k, m) for k in range(3)]
        p = dr.select(m, pt, p)
        nrm = dr.select(m, nt, nrm)
        uv = dr.select(m, b0 * uvs[0] + b1 * uvs[1] + b2 * uvs[2], uv)
        shape = dr.select(m, t.Int32(dr.gather(t.UInt32, scene.tri_shape, idx, m)), shape)
        if features.shading_normals:
            n0, n1, n2 = gather_triangle(scene, idx, m, table=scene.tri_nf)
            ni = b0 * n0 + b1 * n1 + b2 * n2
            has = dr.squared_norm(ni) > 0          # 0: this triangle has no vertex normals
            shading = (m & has, dr.normalize(ni))     # applied once every normal is known
    if features.spheres:
        m = valid & (kind == SPHERE)
        c, r = gather_sphere(scene, idx, m)
        if moving:
            # Differentiable root nearest to the traversal's distance.
            ts = _sphere_root(o, d, c, r, dr.detach(tt))
            tt = dr.select(m, ts, tt)
        ns = dr.normalize(o + tt * d - c)
        p = dr.select(m, c + r * ns, p)       # re-projected onto the sphere
        nrm = dr.select(m, ns, nrm)
        us = dr.atan2(ns.x, ns.z) * (0.5 / math.pi) + 0.5
        vs = 0.5 + dr.asin(dr.clip(ns.y, -1, 1)) * (1.0 / math.pi)
        uv = dr.select(m, t.Array2f(us, vs), uv)
        shape = dr.select(m, t.Int32(dr.gather(t.UInt32, scene.sph_shape, idx, m)), shape)
    if features.cylinders:
        m = valid & (kind == CYLINDER)
        c, a, r, h = gather_cylinder(scene, idx, m)
        pc = o + tt * d
        rel = pc - c
        z = dr.dot(rel, a)
        radial = rel - z * a
        ex = _frame_u(a)
        ey = dr.cross(a, ex)
        body = hit.b1 == PART_BODY
        top = hit.b1 == PART_TOP
        nr = dr.normalize(radial)
        nc = dr.select(top, a, -a)
        # Project the hit exactly onto the part it belongs to.
        p_body = c + z * a + r * nr
        p_cap = c + dr.select(top, h, -h) * a + radial
        x_, y_ = dr.dot(radial, ex), dr.dot(radial, ey)
        u_body = dr.atan2(y_, x_) * (0.5 / math.pi)
        u_body = dr.select(u_body < 0, u_body + 1, u_body)
        uv_body = t.Array2f(u_body, (z + h) / (2 * h))
        uv_cap = t.Array2f(x_ / r * 0.5 + 0.5, y_ / r * 0.5 + 0.5)
        p = dr.select(m, dr.select(body, p_body, p_cap), p)
        nrm = dr.select(m, dr.select(body, nr, nc), nrm)
        uv = dr.select(m, dr.select(body, uv_body, uv_cap), uv)
        shape = dr.select(m, t.Int32(dr.gather(t.UInt32, scene.cyl_shape, idx, m)), shape)
    ns = nrm if shading is None else dr.select(shading[0], shading[1], nrm)
    return SurfaceInteraction(p, nrm, ns, uv, tt, shape, valid)
