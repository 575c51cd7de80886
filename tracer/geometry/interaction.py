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


def surface_interaction(scene, features, o, d, hit):
    """Full record of the hit `hit` (PrelimHit) of rays (o, d)."""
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
        b0 = 1.0 - b1 - b2
        pt = b0 * v0 + b1 * v1 + b2 * v2      # more accurate than o + t d
        nt = dr.normalize(dr.cross(v1 - v0, v2 - v0))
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
