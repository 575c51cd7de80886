"""Preliminary hit -> surface interaction (differentiable w.r.t. scene arrays).

Dispatches over the primitive types a scene has (each type's module holds
its own record: :func:`.triangle.interaction`, :func:`.sphere.interaction`,
:func:`.cylinder.interaction`). UV conventions, in one place:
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
import drjit as dr

from . import CYLINDER, INDEX_MASK, SPHERE, TRIANGLE, TYPE_SHIFT
from . import cylinder, sphere, triangle
from ..types import T


class SurfaceInteraction:
    """p : hit point, n : outward geometric normal (unit), ns : shading normal
    (interpolated vertex normals of meshes that have them, else n), uv, t,
    shape id, valid : Bool, p_err : Array3f, a conservative bound on the
    absolute error of each coordinate of p (rays leave the surface outside
    it, :mod:`tracer.geometry.offset`). Lanes with valid == False hold
    unspecified values."""

    def __init__(self, p, n, ns, uv, t, shape, valid, p_err):
        self.p, self.n, self.ns, self.uv, self.t = p, n, ns, uv, t
        self.shape, self.valid, self.p_err = shape, valid, p_err


def surface_interaction(scene, features, o, d, hit, moving=False):
    """Full record of the hit `hit` (PrelimHit) of rays (o, d).

    moving : o and d may carry gradients (the single-path loop follows
    refracted and reflected directions differentiably): triangle, sphere and
    cylinder hits are re-intersected differentiably so the hit point moves
    with the ray and the surface; the traversal's values are used otherwise."""
    t = T()
    n_l = dr.width(hit.t)
    valid = hit.valid
    kind = hit.prim_ref >> TYPE_SHIFT
    idx = hit.prim_ref & INDEX_MASK
    p = dr.zeros(t.Array3f, n_l)
    nrm = dr.zeros(t.Array3f, n_l)
    uv = dr.zeros(t.Array2f, n_l)
    err = dr.zeros(t.Array3f, n_l)
    shape = dr.full(t.Int32, -1, n_l)
    tt = t.Float(hit.t)
    shading = None                             # (mask, normal) of triangles with vertex normals
    if features.triangles:
        m = valid & (kind == TRIANGLE)
        v0, v1, v2 = triangle.gather(scene, idx, m)
        pt, nt, th, b0, b1, b2, et = triangle.interaction(o, d, tt, hit.b1, hit.b2,
                                                          v0, v1, v2, moving)
        uvs = [dr.gather(t.Array2f, scene.tri_uv, idx * 3 + k, m) for k in range(3)]
        p, nrm, err, tt = dr.select(m, pt, p), dr.select(m, nt, nrm), dr.select(m, et, err), \
            dr.select(m, th, tt)
        uv = dr.select(m, b0 * uvs[0] + b1 * uvs[1] + b2 * uvs[2], uv)
        shape = dr.select(m, t.Int32(dr.gather(t.UInt32, scene.tri_shape, idx, m)), shape)
        if features.shading_normals:
            n0, n1, n2 = triangle.gather(scene, idx, m, table=scene.tri_nf)
            ni = b0 * n0 + b1 * n1 + b2 * n2
            has = dr.squared_norm(ni) > 0          # 0: this triangle has no vertex normals
            shading = (m & has, dr.normalize(ni))     # applied once every normal is known
    if features.spheres:
        m = valid & (kind == SPHERE)
        c, r, flagged = sphere.gather(scene, idx, m)
        ps, ns_, uvs, th, es = sphere.interaction(o, d, tt, c, r, flagged,
                                                  features.precise_quadrics, moving)
        p, nrm, uv, err, tt = dr.select(m, ps, p), dr.select(m, ns_, nrm), dr.select(m, uvs, uv), \
            dr.select(m, es, err), dr.select(m, th, tt)
        shape = dr.select(m, t.Int32(dr.gather(t.UInt32, scene.sph_shape, idx, m)), shape)
    if features.cylinders:
        m = valid & (kind == CYLINDER)
        c, a, r, h, flagged = cylinder.gather(scene, idx, m)
        pc, nc, uvc, th, ec = cylinder.interaction(o, d, tt, hit.b1, c, a, r, h, flagged,
                                                   features.precise_quadrics, moving)
        p, nrm, uv, err, tt = dr.select(m, pc, p), dr.select(m, nc, nrm), dr.select(m, uvc, uv), \
            dr.select(m, ec, err), dr.select(m, th, tt)
        shape = dr.select(m, t.Int32(dr.gather(t.UInt32, scene.cyl_shape, idx, m)), shape)
    ns = nrm if shading is None else dr.select(shading[0], shading[1], nrm)
    return SurfaceInteraction(p, nrm, ns, uv, tt, shape, valid, err)
