"""Ray/capped-cylinder intersection: the body is an infinite cylinder (q-form
roots as for spheres, in the plane normal to the axis) clipped to
|z| <= height, closed by two disks at center +- height*axis."""
import drjit as dr
import numpy as np

PART_BODY, PART_TOP, PART_BOTTOM = 0, 1, 2


def intersect_cylinder(o, d, center, axis, radius, height, tmax):
    """Nearest hit in (0, tmax) of the closed cylinder spanning center +- height*axis.

    axis : unit Array3f. Returns (hit : Bool, t : Float, part : Float), part
    being PART_BODY, PART_TOP (+axis cap) or PART_BOTTOM.
    """
    f = o - center
    fa = dr.dot(f, axis)
    da = dr.dot(d, axis)
    fp = f - fa * axis                              # components normal to the axis
    dp = d - da * axis
    a = dr.squared_norm(dp)
    hb = dr.dot(fp, dp)
    r2 = radius * radius
    l = fp - (hb / a) * dp
    disc = a * (r2 - dr.squared_norm(l))
    c = dr.squared_norm(fp) - r2
    q = -(hb + dr.copysign(dr.sqrt(dr.maximum(disc, 0)), hb))
    body_ok = (disc >= 0) & (a > 0) & (q != 0)      # a == 0: ray parallel to the axis
    t_best = dr.full(type(tmax), dr.inf, dr.width(tmax))
    part = dr.zeros(type(tmax), dr.width(tmax))
    for t in (c / q, q / a):
        z = fa + t * da
        ok = body_ok & (t > 0) & (t < tmax) & (dr.abs(z) <= height) & (t < t_best)
        t_best = dr.select(ok, t, t_best)
        part = dr.select(ok, PART_BODY, part)
    for sgn, pid in ((1.0, PART_TOP), (-1.0, PART_BOTTOM)):
        t = (sgn * height - fa) / da
        ok = (da != 0) & (t > 0) & (t < tmax) & (t < t_best) & \
             (dr.squared_norm(fp + t * dp) <= r2)
        t_best = dr.select(ok, t, t_best)
        part = dr.select(ok, pid, part)
    return t_best < tmax, t_best, part


def cylinder_bounds_np(center, axis, radius, height):
    """Exact box of each capped cylinder: per axis h|a_i| + r sqrt(1 - a_i^2)."""
    axis = np.asarray(axis)
    e = np.abs(axis) * np.asarray(height)[:, None] + \
        np.asarray(radius)[:, None] * np.sqrt(np.maximum(0.0, 1.0 - axis * axis))
    return center - e, center + e
