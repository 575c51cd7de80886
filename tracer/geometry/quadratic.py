"""The stable quadratic of the sphere and cylinder tests, in one place.

|f + t d|^2 = r^2 (f: ray origin minus centre, both projected onto the plane
normal to the axis for a cylinder) is solved without catastrophic
cancellation (Haines et al., Ray Tracing Gems ch. 7): the discriminant is
formed from the centre's distance to the ray, r^2 - |f - (f.d/|d|^2) d|^2,
not from b^2 - 4ac, and the roots from the q-form (c/q and q/a), so neither
a large sphere nor a distant ray loses the small root to cancellation.
"""
import drjit as dr


def quadric_roots(f, d, r2):
    """Roots of |f + t d|^2 = r^2 per lane, in the precision of the inputs.

    f, d : Array3 (d need not be unit); r2 : Float, r^2.
    Returns (ok : Bool, t_near, t_far): ok where real roots exist (and d
    has a component in the solved plane); t_near <= t_far where ok.
    """
    a = dr.squared_norm(d)
    hb = dr.dot(f, d)                              # half of b in a t^2 + b t + c
    l = f - (hb / a) * d                           # centre-to-ray vector
    disc = a * (r2 - dr.squared_norm(l))
    c = dr.squared_norm(f) - r2
    q = -(hb + dr.copysign(dr.sqrt(dr.maximum(disc, 0)), hb))
    t0 = c / q
    t1 = q / a
    ok = (disc >= 0) & (a > 0) & (q != 0)
    return ok, dr.minimum(t0, t1), dr.maximum(t0, t1)
