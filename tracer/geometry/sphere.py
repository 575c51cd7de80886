"""Ray/sphere intersection without catastrophic cancellation (Haines et al.,
Ray Tracing Gems ch. 7): the discriminant is formed from the distance of the
centre to the ray, and the two roots from the q-form, so neither a large
sphere nor a distant ray loses the small root to cancellation."""
import drjit as dr
import numpy as np


def intersect_sphere(o, d, center, radius, tmax):
    """Nearest root in (0, tmax) of |o + t d - center| = radius.

    o, d : Array3f rays (d need not be unit); center : Array3f; radius : Float.
    Returns (hit : Bool, t : Float).
    """
    f = o - center
    a = dr.squared_norm(d)
    hb = dr.dot(f, d)                              # half of b in a t^2 + b t + c
    l = f - (hb / a) * d                           # centre-to-ray vector
    disc = a * (radius * radius - dr.squared_norm(l))
    c = dr.squared_norm(f) - radius * radius
    q = -(hb + dr.copysign(dr.sqrt(dr.maximum(disc, 0)), hb))
    t0 = c / q
    t1 = q / a
    tn = dr.minimum(t0, t1)
    tf = dr.maximum(t0, t1)
    t = dr.select(tn > 0, tn, tf)
    hit = (disc >= 0) & (q != 0) & (t > 0) & (t < tmax)
    return hit, t


def sphere_bounds_np(center, radius):
    r = np.asarray(radius)[:, None]
    return center - r, center + r
