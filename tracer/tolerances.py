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

# The same for the 4-wide BVH's quantised boxes (tracer.accel.wide): a plane's
# distance there is fma(q, 2^e / d, (origin - o) / d), four rounded operations
# (with the reciprocal) where the binary test has three. Its other error, up to
# gamma(2) q 2^e / |d|, is a shift of the plane by a tiny fraction of a
# quantisation step, which the host's margin (wide.PLANE_MARGIN) covers.
WIDE_BOX_WIDEN = 1.0 + 2.0 * gamma(4, False)

# Direction components that are exactly 0 are replaced by this (with their
# sign) in the box test, so 1/d stays finite and (lo - o)/d is never 0*inf = NaN
# when a ray lies in the plane of a box face.
TINY_DIRECTION = 1e-30

# Children of the Whitted tree whose RGB weight falls below this are not traced:
# their contribution is invisible in an 8-bit image (< 1/2500 of full scale),
# and skipping them keeps deep glass/mirror stacks from tracing noise.
MIN_RAY_WEIGHT = 1e-4

# Validation (tracer.schema: scene files, traverse() values and render()
# arguments alike): values beyond these are rejected as user errors.
MAX_RESOLUTION = 16384        # pixels along one image axis
MAX_PIXELS = 2**28            # total pixels of one image
MAX_NBOUNCES = 64             # depth of the ray tree (stack lives in local memory)
MIN_PARALLEL_SINE = 1e-6      # |sin| between up vector and view direction below this: parallel
MIN_TRIANGLE_AREA_REL = 1e-12 # |e1 x e2| / (|e1||e2|) below this: degenerate triangle
PLANE_COPLANAR_REL = 1e-6     # a plane's v3 farther than this x its size from the plane of
                              # v0 v1 v2: not a planar quad (two triangles that fold)
MAX_FOV_DEGREES = 180.0       # vertical fov (open bound): tan(fov / 2) is infinite at 180
MAX_SPECULAR_EXPONENT = 1e6   # Blinn-Phong: near 1 a float32 cosine steps by 2^-24, and
                              # (1 - 2^-24)^1e6 = 0.94, so a sharper lobe is one cosine step
                              # wide and renders alike; a larger value is a typo, not a material
MAX_REFRACTIVE_INDEX = 100.0  # no material exceeds ~4 (germanium); 100 still renders exactly
                              # (the hard case "eta 100"), a larger one is a typo (150 for 1.50)
                              # (lower bound: > 0, any medium, entered with eta, left with 1/eta)
MAX_SPP = 1 << 20             # samples per pixel (scene files, render(), progressive max_spp):
                              # the thin-lens strata permutation (sample * ~sqrt(spp)) % spp is
                              # UInt32 arithmetic, which overflows from spp ~ 2^21.5
MAX_SEED = 2**32 - 1          # the seed is a UInt32 on the device
MAX_BATCH_SPP = 4096          # samples of one progressive batch: the time budget is checked
                              # between batches, so it is kept to within one batch's time
# render(edge_samples=...): samples per pixel of edge length on the screen
# (and edge_samples / 4 lines of each direction per pixel near an edge seen
# through glass); past this a render's edge terms cost more than it does.
MAX_EDGE_DENSITY = 4096.0
DEFAULT_PROGRESSIVE_SPP = 1 << 16   # not a limit: the default cap on the samples of a
                                    # progressive render (render(time_budget=...) without spp)
ADAPTIVE_MIN_SPP = 16          # a time budget adapts from this many affordable spp (tracer.renderer.adaptive)
PROGRESSIVE_GROW_SPP = 32      # a time budget affording this many spp takes batches of 16
ADAPTIVE_FIRST_SPP = 4        # pattern "adaptive": the first pass gives every pixel this many
                              # samples (its error estimate needs a spread), so spp >= this
ADAPTIVE_FLOOR_CONTRAST = 0.1  # pattern "adaptive": the contrast of the feature a pixel whose
                               # samples all agree is assumed to have missed (its error floor)
OPEN_BOUND_MARGIN = 1e-6      # tracer.opt clamps a value that must stay above (below) an open
                              # bound to this far inside it, x max(1, |bound|): a refractive
                              # index stepped to 0 or below becomes 1e-6, which update() accepts

# Files a scene names are regular files read with a size limit: a FIFO would
# block forever and /dev/zero would be read without end (tracer.scene.files).
MAX_SCENE_BYTES = 64 << 20      # a scene JSON: far above any hand-written scene
MAX_MESH_BYTES = 2 << 30        # a PLY/OBJ: ~100M triangles in binary PLY (~19 bytes a face)
MAX_TEXTURE_BYTES = 512 << 20   # an image file (compressed)
MAX_TEXTURE_PIXELS = 1 << 26    # 8192x8192 texels: 768 MiB as float32 RGB on the host,
                                # checked from the header before decoding (a 178M-pixel
                                # PNG "bomb" is a few KiB on disk)
MAX_INT_DIGITS = 400            # integer literals longer than this are read as non-finite
                                # (int() refuses > 4300 digits with a bare ValueError)

# Memory of one render (tracer.render), estimated from its arrays (not
# measured): the accumulation buffer, its copy in row-major order, the output
# tensor and its host copy (3 floats per pixel each), the tile order and its
# inverse on the device and on the host (4 uint32 per pixel), plus one pass
# of at most PASS_LANES lanes holding about 32 float-sized words each (ray,
# pixel and sample indices, radiance; the Whitted stack is local memory per
# SIMD packet, not per lane). A 16384x16384 image needs ~17 GiB: rejected at
# load time with that figure instead of running out of memory mid-render.
MAX_RENDER_BYTES = 8 << 30
RENDER_PIXEL_FLOATS = 4 * 3     # float-sized words per pixel, besides the 4 uint32 of tile order
RENDER_PASS_LANES = 1 << 23     # = tracer.render.PASS_LANES
RENDER_LANE_WORDS = 32          # float-sized words per lane of one pass


def render_bytes(width, height, double):
    """Estimated peak bytes of render() for a width x height image (any spp:
    a pass never exceeds RENDER_PASS_LANES lanes); see MAX_RENDER_BYTES."""
    fb = 8 if double else 4
    n_pix = width * height
    return n_pix * (RENDER_PIXEL_FLOATS * fb + 4 * 4) + RENDER_PASS_LANES * RENDER_LANE_WORDS * fb


class ValidationLimits:
    """Bounds on scene values in one precision (see validation_limits)."""

    def __init__(self, name, max_coord, min_length, max_radiometric):
        self.name = name                        # "float32" / "float64"
        self.max_coord = max_coord              # |coordinate|, |uv|, lengths
        self.min_length = min_length            # radius, height, edges, distances
        self.max_radiometric = max_radiometric  # intensities, colours, k*, texels, exposure


def validation_limits(double):
    """Per-precision bounds that keep the kernel's own arithmetic finite.

    Coordinates: the triangle test (watertight, translate-permute-shear) forms
    edge functions and a determinant that are sums of products of three
    coordinate differences, |difference| <= 2 max|x|, up to 24 such terms:
    24 (2 max|x|)^3 must stay below the float max, so max|x| < (float_max /
    24)^(1/3) / 2 = 1.2e12 in float32 (float_max 3.4e38) and 9e101 in float64
    (1.8e308): round limits 1e12 and 1e100. Past them a coordinate product
    overflows to inf and inf * 0 = NaN, and a 1e20 sphere is invisible.
    Lengths (radius, height, triangle edges, mesh extents): their cubes must
    not underflow (float32's smallest normal is 1.2e-38, float64's 2.2e-308)
    and, for physical mode's 1/dist^2 below, their squares must stay large:
    float32 1e-9 (cube 1e-27, square 1e-18), float64 1e-100 (cube 1e-300).
    Radiometric values (intensities, colours, ka/kd/ks, background, float
    texels, exposure) R: one light at one hit adds I * k * colour = R^3
    (phong) or R^3 / (pi dist^2) (physical), a pixel sums at most
    MAX_NBOUNCES + 1 = 65 hits (ray weights <= 1 outside refraction) over
    n lights. With dist >= min_length: float32 R = 1e4 gives 1e12 / 1e-18 =
    1e30 per light and hit, finite for n < 3.4e38 / (65e30) = 5e6 lights;
    float64 R = 1e30 gives 1e90 / 1e-200 = 1e290, finite for n < 2e16.
    Not covered: a light closer to a surface than min_length (a light on a
    surface), and physical-mode refraction into a medium of lower index,
    whose weight grows by 1/eta^2 per entry.
    """
    if double:
        return ValidationLimits("float64", 1e100, 1e-100, 1e30)
    return ValidationLimits("float32", 1e12, 1e-9, 1e4)


def precision_name(double):
    return "float64" if double else "float32"
