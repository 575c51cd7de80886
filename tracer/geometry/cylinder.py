"""Capped cylinders: device table, intersection, surface interaction.

The body is an infinite cylinder (the stable quadratic of
:mod:`.quadratic`, in the plane normal to the axis) clipped to |z| <= height,
closed by two disks at center +- height*axis.

Table ``scene.cyl_f``: 8 words per cylinder, (centre.xyz, radius,
axis.xyz (unit), half height), in camera-relative coordinates; the radius
is stored negated for cylinders that need the float64 test, computed then
(with ``precise``) as for spheres (:mod:`.sphere`).
"""
import math

import drjit as dr
import numpy as np

from .. import tolerances as tol
from ..types import T
from . import gather_row, narrow, wide
from .quadratic import quadric_roots
from .sphere import needs_float64

WORDS = 8
PART_BODY, PART_TOP, PART_BOTTOM = 0, 1, 2


def table_np(center, axis, radius, height):
    r = np.asarray(radius, dtype=np.float64).reshape(-1)
    h = np.asarray(height, dtype=np.float64).reshape(-1)
    r = np.where(needs_float64(center, np.hypot(r, h)), -r, r)
    return np.concatenate([np.asarray(center).reshape(-1, 3), r[:, None],
                           np.asarray(axis).reshape(-1, 3), h[:, None]], axis=1)


def bounds_np(center, axis, radius, height):
    """Exact box of each capped cylinder: per axis h|a_i| + r sqrt(1 - a_i^2)."""
    axis = np.asarray(axis)
    e = np.abs(axis) * np.asarray(height)[:, None] + \
        np.asarray(radius)[:, None] * np.sqrt(np.maximum(0.0, 1.0 - axis * axis))
    return center - e, center + e


def gather(scene, idx, active=True):
    """(centre, axis, radius, half height, flagged) of cylinders `idx`
    (flagged: needs the float64 test)."""
    t = T()
    g = gather_row(scene.cyl_f, idx, WORDS, WORDS, active)
    return t.Array3f(g[0], g[1], g[2]), t.Array3f(g[4], g[5], g[6]), dr.abs(g[3]), g[7], g[3] < 0


def intersect(o, d, center, axis, radius, height, tmax, flagged=None, precise=True):
    """Nearest hit in (0, tmax) of the closed cylinder spanning center +- height*axis.

    axis : unit Array3f; flagged, precise: as for spheres (:func:`.sphere.intersect`).
    Returns (hit : Bool, t : Float, part : Float), part being PART_BODY,
    PART_TOP (+axis cap) or PART_BOTTOM.
    """
    args = (o, d, center, axis, radius, height, tmax)
    if not precise or flagged is None or T().double:
        return _nearest(*args)
    return dr.if_stmt(args=args, cond=flagged, true_fn=_nearest_wide, false_fn=_nearest)


def _nearest_wide(*args):
    hit, th, part = _nearest(*(wide(x) for x in args))
    return hit, narrow(th), narrow(part)


def _nearest(o, d, center, axis, radius, height, tmax):
    t = T()
    n_l = dr.width(tmax)
    f = o - center
    fa = dr.dot(f, axis)
    da = dr.dot(d, axis)
    fp = f - fa * axis                              # components normal to the axis
    dp = d - da * axis
    r2 = radius * radius
    ok, tn, tf = quadric_roots(fp, dp, r2)          # a == 0: ray parallel to the axis
    t_best = dr.full(type(tmax), dr.inf, n_l)
    part = dr.zeros(type(tmax), n_l)
    for th in (tn, tf):
        z = fa + th * da
        hit = ok & (th > 0) & (th < tmax) & (dr.abs(z) <= height) & (th < t_best)
        t_best = dr.select(hit, th, t_best)
        part = dr.select(hit, PART_BODY, part)
    for sgn, pid in ((1.0, PART_TOP), (-1.0, PART_BOTTOM)):
        th = (sgn * height - fa) / da
        hit = (da != 0) & (th > 0) & (th < tmax) & (th < t_best) & \
            (dr.squared_norm(fp + th * dp) <= r2)
        t_best = dr.select(hit, th, t_best)
        part = dr.select(hit, pid, part)
    return t_best < tmax, t_best, part


def _frame_u(axis):
    """A unit vector perpendicular to `axis` (Frisvad/Duff et al. branchless frame)."""
    sign = dr.copysign(1.0, axis.z)
    a = -1.0 / (sign + axis.z)
    b = axis.x * axis.y * a
    return type(axis)(1.0 + sign * axis.x * axis.x * a, sign * b, -sign * axis.x)


def interaction(o, d, t_hit, part, c, a, r, h, flagged=None, precise=True):
    """Surface record of hits (t_hit, part) of rays (o, d) on cylinders.

    The hit is projected exactly onto its part: the body point is
    c + z a + r n (pbrt-v4 re-projects likewise), error gamma(8)(|c_i| +
    |z a_i| + r |n_i|); a cap point is c +- h a + radial, error
    gamma(6)(|c_i| + h |a_i| + r). In float64 (precise) the bound is the
    final rounding u|p_i| plus those bounds with float64's gamma (`flagged`
    cylinders with `precise`; once per hit, so a select of both).
    uv: u = angle around the axis / (2 pi) in [0, 1) in a frame built from
    the axis, v = (z + h) / (2h) on the body; caps map the disk to the unit
    square, (x, y)/r * 1/2 + 1/2. Returns (p, n, uv, p_err).
    """
    t = T()
    args = (o, d, t_hit, part, c, a, r, h)
    p, n, uv, p_err = _record(*args, t.double)
    if precise and flagged is not None and not t.double:
        # a symbolic branch: every hit of any type runs this function's code
        p, n, uv, p_err = dr.if_stmt(args=args + (p, n, uv, p_err), cond=flagged,
                                     true_fn=_record_wide, false_fn=lambda *a: a[8:])
    return p, n, t.Array2f(uv.x, uv.y), p_err


def _record_wide(*args):
    """_record in float64, rounded once to float32 (its bound gains u|p|)."""
    p, n, uv, e = _record(*(wide(x) for x in args[:8]), True)
    p = narrow(p)
    return p, narrow(n), narrow(uv), narrow(e) + tol.unit_roundoff(False) * dr.abs(p)


def _record(o, d, t_hit, part, c, a, r, h, dbl):
    """(p, n, uv as an Array3 with z = 0, p_err) in the precision of the inputs."""
    rel = o + t_hit * d - c
    z = dr.dot(rel, a)
    radial = rel - z * a
    ex = _frame_u(a)
    ey = dr.cross(a, ex)
    body = part == PART_BODY
    top = part == PART_TOP
    nr = dr.normalize(radial)
    nc = dr.select(top, a, -a)
    p_body = c + z * a + r * nr
    p_cap = c + dr.select(top, h, -h) * a + radial
    x_, y_ = dr.dot(radial, ex), dr.dot(radial, ey)
    u_body = dr.atan2(y_, x_) * (0.5 / math.pi)
    u_body = dr.select(u_body < 0, u_body + 1, u_body)
    uv_body = type(ex)(u_body, (z + h) / (2 * h), 0)
    uv_cap = type(ex)(x_ / r * 0.5 + 0.5, y_ / r * 0.5 + 0.5, 0)
    g8, g6 = tol.gamma(8, dbl), tol.gamma(6, dbl)
    err_body = g8 * (dr.abs(c) + dr.abs(z * a) + r * dr.abs(nr))
    err_cap = g6 * (dr.abs(c) + h * dr.abs(a) + r)
    p = dr.select(body, p_body, p_cap)
    n = dr.select(body, nr, nc)
    uv = dr.select(body, uv_body, uv_cap)
    p_err = dr.select(body, err_body, err_cap)
    return p, n, uv, p_err
