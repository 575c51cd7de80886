"""Spheres: device table, intersection, surface interaction.

Table ``scene.sph_f``: 4 words per sphere, (centre.xyz, radius), in
camera-relative coordinates (tracer.scene.build).

Precision (issue 9): a float32 test cannot resolve a huge sphere at its own
surface. f = o - c is already off by u|c| (0.004 for a radius-1e5 wall
centred 1e5 away) and the discriminant by about gamma(5)(|c| + r), so hit
points of smallpt's walls come out ~0.01 off the surface, and rays spawned
outside that bound start visibly far from it. Spheres that float32 cannot
resolve (tolerances.PRECISE_QUADRIC_RATIO) are flagged in the table (their
radius is stored negated) and, with ``precise`` (Features.precise_quadrics,
the default), their quadratic and hit point are computed in float64 inside
the float32 kernel, in a symbolic branch that packets without such a sphere
skip (Mitsuba 3 computes every sphere in float64 in its non-AD CPU variants;
that cost +13% render time on the showcase here). The float32 inputs
convert exactly, and the hit point's error is then the final rounding to
float32, u|p|.
"""
import math

import drjit as dr
import numpy as np

from .. import tolerances as tol
from ..types import T
from . import gather_row, narrow, wide
from .quadratic import quadric_roots

WORDS = 4


def needs_float64(center, extent):
    """(n,) bool: primitives float32 cannot resolve near the camera, from
    camera-relative centres (n, 3) and extents (n,) (tolerances.
    PRECISE_QUADRIC_RATIO; the float64 variant ignores the flag)."""
    c = np.linalg.norm(np.asarray(center, dtype=np.float64).reshape(-1, 3), axis=1)
    e = np.asarray(extent, dtype=np.float64).reshape(-1)
    dist = np.maximum(np.abs(c - e), np.finfo(np.float32).tiny)
    return (c + e) > tol.PRECISE_QUADRIC_RATIO * dist


def table_np(center, radius):
    """(n, 3), (n,) -> (n, 4) rows of the device table: centre, radius, the
    radius negated where the sphere needs the float64 test."""
    r = np.asarray(radius, dtype=np.float64).reshape(-1)
    r = np.where(needs_float64(center, r), -r, r)
    return np.concatenate([np.asarray(center).reshape(-1, 3), r[:, None]], axis=1)


def bounds_np(center, radius):
    r = np.asarray(radius)[:, None]
    return center - r, center + r


def gather(scene, idx, active=True):
    """(centre : Array3f, radius : Float, wide : Bool) of spheres `idx`;
    wide: the sphere is flagged for the float64 test."""
    t = T()
    g = gather_row(scene.sph_f, idx, WORDS, WORDS, active)
    return t.Array3f(g[0], g[1], g[2]), dr.abs(g[3]), g[3] < 0


def _nearest_root(o, d, center, radius, tmax):
    ok, tn, tf = quadric_roots(o - center, d, radius * radius)
    th = dr.select(tn > 0, tn, tf)
    return ok & (th > 0) & (th < tmax), th


def _nearest_root_wide(o, d, center, radius, tmax):
    hit, th = _nearest_root(wide(o), wide(d), wide(center), wide(radius), wide(tmax))
    return hit, narrow(th)


def intersect(o, d, center, radius, tmax, flagged=None, precise=True):
    """Nearest root in (0, tmax) of |o + t d - center| = radius.

    o, d : Array3f rays (d need not be unit); center : Array3f; radius : Float.
    flagged : Bool, spheres that need the float64 test (from :func:`gather`);
    precise : honour the flag (see the module docstring).
    Returns (hit : Bool, t : Float).
    """
    if not precise or flagged is None or T().double:
        return _nearest_root(o, d, center, radius, tmax)
    return dr.if_stmt(args=(o, d, center, radius, tmax), cond=flagged,
                      true_fn=_nearest_root_wide, false_fn=_nearest_root)


def _root_near(o, d, c, r, t_ref):
    """The root of |o + t d - c| = r closest to t_ref (differentiable)."""
    ok, t0, t1 = quadric_roots(o - c, d, r * r)
    return dr.select(dr.abs(t0 - t_ref) < dr.abs(t1 - t_ref), t0, t1)


def _record_wide(o, d, t_hit, c, r, *_):
    """(p, n, p_err) of a hit computed in float64, rounded once to float32."""
    o64, d64, c64, r64 = wide(o), wide(d), wide(c), wide(r)
    n64 = dr.normalize(o64 + wide(t_hit) * d64 - c64)
    p = narrow(c64 + r64 * n64)
    err = narrow(tol.gamma(8, True) * (dr.abs(c64) + r64 * dr.abs(n64))) + \
        tol.unit_roundoff(False) * dr.abs(p)
    return p, narrow(n64), err


def interaction(o, d, t_hit, c, r, flagged=None, precise=True, moving=False):
    """Surface record of hits at distance t_hit of rays (o, d) on spheres (c, r).

    The hit point is re-projected onto the sphere, p = c + r n, which makes
    it independent of t's error. Its error bound (pbrt-v4, Sphere::
    InteractionFromIntersection; ROBUST_NOTES 1): gamma(8)(|c_i| + r|n_i|)
    in the working precision; computed in float64 (`flagged` spheres, with
    `precise`) it is u|p_i| from the final rounding plus the float64 bound.
    moving : o and d carry gradients; t is re-solved differentiably (the
    root nearest t_hit) and p's value stays the precise one while its
    derivative is that of the differentiable expression.
    Returns (p, n, uv, t, p_err).
    """
    t = T()
    dbl = t.double
    n = dr.normalize(o + t_hit * d - c)
    p = c + r * n
    p_err = tol.gamma(8, dbl) * (dr.abs(c) + r * dr.abs(n))
    if precise and flagged is not None and not dbl:
        # a symbolic branch: every hit of any type runs this function's code
        p, n, p_err = dr.if_stmt(args=(o, d, t_hit, c, r, p, n, p_err), cond=flagged,
                                 true_fn=_record_wide, false_fn=lambda *a: a[5:])
    th = t_hit
    if moving:
        th = _root_near(o, d, c, r, dr.detach(t_hit))
        n_ad = dr.normalize(o + th * d - c)
        p_ad = c + r * n_ad
        p = dr.detach(p) + (p_ad - dr.detach(p_ad))
        n = dr.detach(n) + (n_ad - dr.detach(n_ad))
    # longitude/latitude about the world y axis (see tracer.geometry.interaction)
    u = dr.atan2(n.x, n.z) * (0.5 / math.pi) + 0.5
    v = 0.5 + dr.asin(dr.clip(n.y, -1, 1)) * (1.0 / math.pi)
    return p, n, t.Array2f(u, v), th, p_err
