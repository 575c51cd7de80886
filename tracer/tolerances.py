"""Every numerical tolerance of the renderer, each with the failure it prevents.

Nothing else in the package hard-codes an epsilon.
"""

# Secondary-ray origins are moved off the surface by integer ULP steps of the
# hit point along the geometric normal (Wächter & Binder, Ray Tracing Gems
# ch. 6), so the offset scales with the coordinates' magnitude: a fixed
# epsilon breaks as soon as a scene is scaled up (acne) or down (leaks).
OFFSET_INT_SCALE = 256.0          # ULP steps per unit normal component (float32)
OFFSET_FLOAT_SCALE = 1.0 / 65536  # absolute offset near the origin, where ULPs are tiny
OFFSET_ORIGIN = 1.0 / 32          # |p| below this uses the absolute offset

# The slab test widens the far distance of every box by this relative amount
# (pbrt-v4: 1 + 2*gamma(3) for float32) so that rounding in the box test never
# culls a primitive that the exact box test would keep (cracks between nodes).
BOX_WIDEN = 1.0 + 2.0 * (3 * 2.0**-24) / (1 - 3 * 2.0**-24)

# Direction components that are exactly 0 are replaced by this (with their
# sign) in the box test, so 1/d stays finite and (lo - o)/d is never 0*inf = NaN
# when a ray lies in the plane of a box face.
TINY_DIRECTION = 1e-30

# Children of the Whitted tree whose RGB weight falls below this are not traced:
# their contribution is invisible in an 8-bit image (< 1/2500 of full scale),
# and skipping them keeps deep glass/mirror stacks from tracing noise.
MIN_RAY_WEIGHT = 1e-4

# Shadow rays stop this fraction short of the light so that a light placed
# exactly on a surface still lights it (the surface does not occlude itself).
SHADOW_T_SCALE = 1.0 - 1e-5

# Scene validation: values beyond these are rejected as user errors.
MAX_RESOLUTION = 16384        # pixels along one image axis
MAX_PIXELS = 2**28            # total pixels of one image
MAX_NBOUNCES = 64             # depth of the ray tree (stack lives in local memory)
MIN_DIRECTION_NORM = 1e-12    # a direction vector shorter than this has no direction
MIN_PARALLEL_SINE = 1e-6      # |sin| between up vector and view direction below this: parallel
MIN_TRIANGLE_AREA_REL = 1e-12 # |e1 x e2| / (|e1||e2|) below this: degenerate triangle
