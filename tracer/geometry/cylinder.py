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


def frame_np(a):
    """Unit u, v completing the unit axis a (host)."""
    x = np.zeros(3)
    x[int(np.argmin(np.abs(a)))] = 1.0
    u = x - (x @ a) * a
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def silhouette_pieces(h, k, li, L, segments, arcs):
    """A capped cylinder's candidate silhouette as seen from the light L:
    the body's two tangent lines (segments pieces each; none when the
    light is within the radius of the axis) and both cap rims (arcs
    arcs each: a rim is a crease, a silhouette where only one of its two
    faces sees the light; elsewhere a sample's jump is 0 by itself)."""
    c, a = np.asarray(h.cyl_c[k], np.float64), np.asarray(h.cyl_a[k], np.float64)
    r, hh = abs(float(h.cyl_r[k])), float(h.cyl_h[k])
    geo = dict(c=c, a=a, r=r, h=hh, L=np.asarray(L, np.float64))
    pieces = []
    q = L - c
    qp = q - (q @ a) * a
    if np.linalg.norm(qp) > r * (1 + 1e-9):
        z = np.linspace(-hh, hh, segments + 1)
        for sign in (-1.0, 1.0):
            pieces.append(dict(light=li, kind="cyl", cyl=np.full(segments, k), geo=geo,
                               sign=np.full(segments, sign), z0=z[:-1], dz=np.diff(z),
                               len=np.diff(z)))
    u, v = frame_np(a)
    phi = np.linspace(0.0, 2 * math.pi, arcs + 1)
    for cap in (-1.0, 1.0):
        pieces.append(dict(light=li, kind="rim", cyl=np.full(arcs, k), geo=geo,
                           cap=np.full(arcs, cap), phi0=phi[:-1], dphi=np.diff(phi),
                           u=u, v=v, len=np.full(arcs, r * 2 * math.pi / arcs)))
    return pieces


def body_line(c, a, r, L, sign, z, xp=np):
    """Points of a cylinder body's tangent line as seen from L (numpy rows,
    or Dr.Jit arrays: the device version carries the light's gradients)."""
    if xp is np:
        dot, cross, col = (lambda x, y: np.einsum("ij,ij->i", x, y)), np.cross, \
            (lambda s: np.asarray(s)[:, None])
    else:
        dot, cross, col = dr.dot, dr.cross, (lambda s: s)
    q = L - c
    qp = q - col(dot(q, a)) * a
    rho = xp.sqrt(dot(qp, qp))
    w = qp / col(rho)
    w2 = cross(a, w)
    ca = r / rho
    sa = xp.sqrt(xp.maximum(1.0 - ca * ca, 0.0))
    return c + col(z) * a + col(r * ca) * w + col(sign * r * sa) * w2


def rim_points(pc, e, phi):
    """Points (n, 3) at angles phi on the cap rims of rim pieces `pc` (from
    silhouette_pieces; e: piece indices), and their unit radial directions."""
    g = pc["geo"]
    radial = np.cos(phi)[:, None] * pc["u"] + np.sin(phi)[:, None] * pc["v"]
    return g["c"] + (pc["cap"][e] * g["h"])[:, None] * g["a"] + g["r"] * radial, radial


def silhouette_samples(pc, e, f, clear):
    """Host records of samples (piece indices e, fractions f) on a cylinder
    piece list `pc`: the point, its unit tangent, and what the device needs
    to rebuild it."""
    g = pc["geo"]
    L = g["L"]
    n = len(e)
    c, a = np.repeat(g["c"][None], n, 0), np.repeat(g["a"][None], n, 0)
    if pc["kind"] == "cyl":
        z = pc["z0"][e] + f * pc["dz"][e]
        P = body_line(c, a, g["r"], np.repeat(L[None], n, 0), pc["sign"][e], z)
        # outward, off the body: the grazing ray past it must not hit it again
        out = P - c - (np.einsum("ij,ij->i", P - c, a))[:, None] * a
        return dict(cyl=pc["cyl"][e], sign=pc["sign"][e], z=z, e=P, tau=a,
                    out=clear * out, inside=c, silhouette=np.ones(n, bool))
    phi = pc["phi0"][e] + f * pc["dphi"][e]
    P, radial = rim_points(pc, e, phi)
    tau = -np.sin(phi)[:, None] * pc["u"] + np.cos(phi)[:, None] * pc["v"]
    out = clear * (g["r"] * radial + (pc["cap"][e] * g["r"])[:, None] * a)
    # a rim point is a silhouette where exactly one of its two faces (the cap,
    # the body) faces the light
    to_l = L - P
    cap_lit = np.einsum("ij,ij->i", to_l, pc["cap"][e][:, None] * a) > 0
    body_lit = np.einsum("ij,ij->i", to_l, radial) > 0
    return dict(cyl=pc["cyl"][e], e=P, tau=tau, out=out, inside=c,
                silhouette=cap_lit != body_lit, phi=phi, cap=pc["cap"][e],
                u0=np.repeat(pc["u"][None], n, 0))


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


def interaction(o, d, t_hit, part, c, a, r, h, flagged=None, precise=True, moving=False):
    """Surface record of hits (t_hit, part) of rays (o, d) on cylinders.

    The hit is projected exactly onto its part: the body point is
    c + z a + r n (pbrt-v4 re-projects likewise), error gamma(8)(|c_i| +
    |z a_i| + r |n_i|); a cap point is c +- h a + radial, error
    gamma(6)(|c_i| + h |a_i| + r). In float64 (precise) the bound is the
    final rounding u|p_i| plus those bounds with float64's gamma (`flagged`
    cylinders with `precise`; once per hit, so a select of both).
    uv: u = angle around the axis / (2 pi) in [0, 1) in a frame built from
    the axis, v = (z + h) / (2h) on the body; caps map the disk to the unit
    square, (x, y)/r * 1/2 + 1/2.
    moving : o, d or the cylinder's values carry gradients: t is re-solved
    differentiably on the part hit (one Newton step of the body's quadratic
    from the traversal's t, which at a root gives the implicit derivative
    -f_theta / f_t exactly; a cap's plane in closed form), and p, n, uv keep
    their precise values with the derivatives of the re-solved hit.
    Returns (p, n, uv, t, p_err).
    """
    t = T()
    args = (o, d, t_hit, part, c, a, r, h)
    p, n, uv, p_err = _record(*args, t.double)
    if precise and flagged is not None and not t.double:
        # a symbolic branch: every hit of any type runs this function's code
        p, n, uv, p_err = dr.if_stmt(args=args + (p, n, uv, p_err), cond=flagged,
                                     true_fn=_record_wide, false_fn=lambda *a: a[8:])
    th = t_hit
    if moving:
        th = _t_on_part(o, d, dr.detach(t_hit), part, c, a, r, h)
        p2, n2, uv2, _ = _record(o, d, th, part, c, a, r, h, t.double)
        p = dr.detach(p) + (p2 - dr.detach(p2))
        n = dr.detach(n) + (n2 - dr.detach(n2))
        uv = dr.detach(uv) + (uv2 - dr.detach(uv2))
    return p, n, t.Array2f(uv.x, uv.y), th, p_err


def _t_on_part(o, d, t0, part, c, a, r, h):
    """The hit distance on the part hit, differentiable in the ray and the
    cylinder (value t0 up to rounding)."""
    rel = o - c
    ro = rel - dr.dot(rel, a) * a                 # in the plane normal to the axis
    dd = d - dr.dot(d, a) * a
    q = ro + t0 * dd
    f = dr.dot(q, q) - r * r
    fp = 2.0 * dr.dot(dd, q)
    t_body = t0 - f / dr.select(fp != 0, fp, 1.0)
    cap = c + dr.select(part == PART_TOP, h, -h) * a
    den = dr.dot(d, a)
    t_cap = dr.dot(cap - o, a) / dr.select(den != 0, den, 1.0)
    return dr.select(part == PART_BODY, t_body, t_cap)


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
