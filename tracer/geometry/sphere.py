"""Spheres: device table, intersection, surface interaction.

Table ``scene.sph_f``: 4 words per sphere, (centre.xyz, radius), in
camera-relative coordinates (tracer.scene.build).

Precision (issue 9): a float32 test cannot resolve a huge sphere at its own
surface. f = o - c is already off by u|c| (0.004 for a radius-1e5 wall
centred 1e5 away) and the discriminant by about gamma(5)(|c| + r), so hit
points of smallpt's walls come out ~0.01 off the surface, and rays spawned
outside that bound start visibly far from it. With ``precise`` (the default:
Features.precise_quadrics) the quadratic and the hit point are computed in
float64 inside the float32 kernel (Mitsuba 3 does the same in its non-AD CPU
variants): the float32 inputs convert exactly, and the hit point's error is
then the final rounding to float32, u|p|. The alternatives measured for the
issue (closest-approach shift, a Newton step in float32) did not reach that
(see README, "Numerical robustness", for their cost and error).
"""
import math

import drjit as dr
import numpy as np

from .. import tolerances as tol
from ..types import T
from . import gather_row, narrow, wide
from .quadratic import quadric_roots

WORDS = 4


def table_np(center, radius):
    """(n, 3), (n,) -> (n, 4) rows of the device table."""
    return np.concatenate([np.asarray(center).reshape(-1, 3),
                           np.asarray(radius).reshape(-1, 1)], axis=1)


def bounds_np(center, radius):
    r = np.asarray(radius)[:, None]
    return center - r, center + r


def gather(scene, idx, active=True):
    """(centre : Array3f, radius : Float) of spheres `idx`."""
    t = T()
    g = gather_row(scene.sph_f, idx, WORDS, WORDS, active)
    return t.Array3f(g[0], g[1], g[2]), g[3]


def intersect(o, d, center, radius, tmax, precise=True):
    """Nearest root in (0, tmax) of |o + t d - center| = radius.

    o, d : Array3f rays (d need not be unit); center : Array3f; radius : Float.
    precise : solve in float64 (see the module docstring).
    Returns (hit : Bool, t : Float).
    """
    if precise:
        o, d, center, radius = wide(o), wide(d), wide(center), wide(radius)
    ok, tn, tf = quadric_roots(o - center, d, radius * radius)
    th = dr.select(tn > 0, tn, tf)
    th = narrow(th) if precise else th
    hit = ok & (th > 0) & (th < tmax)
    return hit, th


def _root_near(o, d, c, r, t_ref):
    """The root of |o + t d - c| = r closest to t_ref (differentiable)."""
    ok, t0, t1 = quadric_roots(o - c, d, r * r)
    return dr.select(dr.abs(t0 - t_ref) < dr.abs(t1 - t_ref), t0, t1)


def interaction(o, d, t_hit, c, r, precise=True, moving=False):
    """Surface record of hits at distance t_hit of rays (o, d) on spheres (c, r).

    The hit point is re-projected onto the sphere, p = c + r n, which makes
    it independent of t's error. Its error bound (pbrt-v4, Sphere::
    InteractionFromIntersection; ROBUST_NOTES 1): gamma(8)(|c_i| + r|n_i|)
    in the working precision; computed in float64 it is u|p_i| from the
    final rounding plus the float64 bound.
    moving : o and d carry gradients; t is re-solved differentiably (the
    root nearest t_hit) and p's value stays the precise one while its
    derivative is that of the differentiable expression.
    Returns (p, n, uv, t, p_err).
    """
    t = T()
    dbl = t.double
    if precise:
        o64, d64, c64, r64 = wide(o), wide(d), wide(c), wide(r)
        n64 = dr.normalize(o64 + wide(t_hit) * d64 - c64)
        p = narrow(c64 + r64 * n64)
        n = narrow(n64)
        err64 = tol.gamma(8, True) * (dr.abs(c64) + r64 * dr.abs(n64))
        p_err = narrow(err64) + tol.unit_roundoff(dbl) * dr.abs(p)
    else:
        n = dr.normalize(o + t_hit * d - c)
        p = c + r * n
        p_err = tol.gamma(8, dbl) * (dr.abs(c) + r * dr.abs(n))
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
