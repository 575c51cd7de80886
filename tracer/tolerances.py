"""Every numerical tolerance of the renderer, each with the failure it prevents.

Nothing else in the package hard-codes an epsilon.
"""

# Rounding: every floating-point operation is exact * (1 +- u), u the unit
# roundoff of the precision (2^-24 float32, 2^-53 float64); a chain of n
# operations is off by at most gamma(n) = n u / (1 - n u) relative to the
# magnitudes of its operands (pbrt-v4, util/float.h). Hit points carry such
# bounds (tracer.geometry), and rays leave a surface outside them
# (tracer.geometry.offset), so no absolute epsilon is needed anywhere: the
# bounds scale with the scene (a scene scaled by 1e-4 or 1e4 gets offsets
# scaled alike) and follow its coordinates' magnitude.


def unit_roundoff(double):
    """u of float64 (double=True) or float32."""
    return 2.0**-53 if double else 2.0**-24


def gamma(n, double):
    """gamma(n): the relative error bound of n rounded operations."""
    u = unit_roundoff(double)
    return n * u / (1 - n * u)


def shadow_t_scale(double):
    """Shadow rays to a point light stop at dist * (1 - 32 u): the direction
    and distance to the light are computed from the spawned origin in 3 to 4
    rounded operations (gamma(4) ~ 4u), and 32 u (Mitsuba 3, PR #1962) leaves
    a margin of 8 over that, so that a surface the light sits exactly on
    does not shadow the points it lights (issue 9: "a light exactly on a
    surface")."""
    return 1.0 - 32 * unit_roundoff(double)


# Spheres and cylinders are tested in float64 inside float32 kernels only where
# float32 cannot resolve them (Features.precise_quadrics; measured +13% render
# time on the showcase when every sphere took the float64 path). A float32
# test and its re-projected hit point are off by about gamma(8)(|c| + r), c the
# centre relative to the camera, so relative to the distance D from the camera
# to the surface (D = | |c| - r |) the error is gamma(8) (|c| + r) / D. Above
# this ratio (gamma(8) * 256 ~ 1.2e-4, an eighth of a pixel of a 1920-wide
# image at 60 degrees) the primitive is flagged precise: smallpt's radius-1e5
# walls (ratio ~4000) are; the coursework floor sphere (r = 25.1, ratio ~80)
# and ordinary spheres (ratio < 10) are not.
PRECISE_QUADRIC_RATIO = 256.0

# The slab test widens the far distance of every box by this relative amount
# (pbrt-v4: 1 + 2*gamma(3) for float32) so that rounding in the box test never
# culls a primitive that the exact box test would keep (cracks between nodes).
BOX_WIDEN = 1.0 + 2.0 * gamma(3, False)

# Direction components that are exactly 0 are replaced by this (with their
# sign) in the box test, so 1/d stays finite and (lo - o)/d is never 0*inf = NaN
# when a ray lies in the plane of a box face.
TINY_DIRECTION = 1e-30

# Children of the Whitted tree whose RGB weight falls below this are not traced:
# their contribution is invisible in an 8-bit image (< 1/2500 of full scale),
# and skipping them keeps deep glass/mirror stacks from tracing noise.
MIN_RAY_WEIGHT = 1e-4

# Scene validation: values beyond these are rejected as user errors.
MAX_RESOLUTION = 16384        # pixels along one image axis
MAX_PIXELS = 2**28            # total pixels of one image
MAX_NBOUNCES = 64             # depth of the ray tree (stack lives in local memory)
MIN_DIRECTION_NORM = 1e-12    # a direction vector shorter than this has no direction
MIN_PARALLEL_SINE = 1e-6      # |sin| between up vector and view direction below this: parallel
MIN_TRIANGLE_AREA_REL = 1e-12 # |e1 x e2| / (|e1||e2|) below this: degenerate triangle
