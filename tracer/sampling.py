"""Camera samples: pixel offsets and lens positions, per (pixel, sample index).

Patterns (SCENE_FORMAT.md "sampling"):
* ``center``: one sample at the pixel centre (lens centre);
* ``random``: uniform in the pixel (and on the lens);
* ``stratified``: the pixel is cut into an nx x ny grid, nx * ny = spp, the
  most square factorisation (16 -> 4x4, 12 -> 4x3, 8 -> 4x2; a prime spp
  gives spp x 1 strips), with one uniform offset in each stratum. The lens is
  stratified the same way, but its stratum order is permuted independently
  (an affine permutation with a random per-pixel offset), so that n^2 samples
  resolve both the pixel and the lens instead of pairing them up.

Random numbers come from a PCG32 per lane seeded by (pixel, seed) with the
sample index as its stream, so the same seed gives the same *samples* on any
thread count and pass layout, and the seed is an opaque value (no
recompilation). The same seed gives the same *image*, bit for bit, on any
thread count, and on any pass layout with the same number of samples per
pass (render's stats["samples_per_pass"]). A layout with another number of
samples per pass (a smaller `pass_lanes`) groups a pixel's float sum
differently, ((a + b) + c vs a + (b + c)), which can change a pixel by an
ULP or so. That is left as it is, and said here, rather than fixed: a sum
that is the same for every grouping would need a fixed summation tree over
all spp samples (or exact accumulation), costing a pass per sample or extra
precision on every pass for a difference far below what an 8-bit image shows.
"""
import math

import drjit as dr

from .schema import PATTERNS  # noqa: F401  (one list: the scene file's = render()'s; adaptive: tracer.renderer.adaptive)
from .types import T


def strata(spp):
    """Grid (nx, ny) of strata for `spp` samples (nx * ny = spp, nx >= ny)."""
    ny = int(math.isqrt(spp))
    while spp % ny:
        ny -= 1
    return spp // ny, ny


def _coprime_step(spp):
    """A multiplier coprime with spp, near sqrt(spp)+1: i -> (a i + c) mod spp
    is then a permutation that does not keep neighbouring strata together."""
    a = int(math.isqrt(spp)) + 1
    while math.gcd(a, spp) != 1:
        a += 1
    return a % spp if spp > 1 else 0


def concentric_disk(u, v):
    """Shirley-Chiu concentric map of [0,1)^2 to the unit disk (area-preserving)."""
    a = 2.0 * u - 1.0
    b = 2.0 * v - 1.0
    use_a = dr.abs(a) > dr.abs(b)
    r = dr.select(use_a, a, b)
    safe_a = dr.select(a == 0, 1.0, a)
    safe_b = dr.select(b == 0, 1.0, b)
    phi = dr.select(use_a, (math.pi / 4) * (b / safe_a), (math.pi / 2) - (math.pi / 4) * (a / safe_b))
    zero = (a == 0) & (b == 0)
    return (dr.select(zero, 0.0, r * dr.cos(phi)), dr.select(zero, 0.0, r * dr.sin(phi)))


def pcg(n, state, seq):
    """PCG32 seeded exactly by (state, seq) per lane. (The constructor would add
    arange(n) to both, tying the numbers to the lane instead of the sample.)"""
    rng = T().PCG32(size=n)
    rng.seed(state, seq)
    return rng


def _reverse_bits(x):
    """32-bit reversal of UInt32 x (swap halves, bytes, nibbles, pairs, bits)."""
    x = (x << 16) | (x >> 16)
    x = ((x & 0x00FF00FF) << 8) | ((x & 0xFF00FF00) >> 8)
    x = ((x & 0x0F0F0F0F) << 4) | ((x & 0xF0F0F0F0) >> 4)
    x = ((x & 0x33333333) << 2) | ((x & 0xCCCCCCCC) >> 2)
    return ((x & 0x55555555) << 1) | ((x & 0xAAAAAAAA) >> 1)


def sobol_2d(index, shift_u, shift_v):
    """Point `index` of the first two Sobol dimensions, digitally shifted
    (XOR with per-pixel random bits): the first 4^k points of any pixel are
    stratified in every 2^a x 2^b grid of 4^k cells, however many were taken
    before, so a pixel can get more samples later and stay stratified
    (adaptive sampling). index, shift_u, shift_v : UInt32. Returns (u, v)."""
    t = T()
    u = _reverse_bits(index)                     # dimension 0: van der Corput
    v = dr.zeros(t.UInt32, dr.width(index))      # dimension 1: Pascal-matrix generator
    i, c = t.UInt32(index), 1 << 31
    for _ in range(32):
        v = dr.select((i & 1) != 0, v ^ c, v)
        i = i >> 1
        c = c ^ (c >> 1)
    scale = 2.0**-32
    return t.Float(t.Float64(u ^ shift_u) * scale), t.Float(t.Float64(v ^ shift_v) * scale)


def camera_samples(pattern, spp, pixel, sample, seed, lens, pixel_jitter=True):
    """Pixel offsets (u, v) in [0,1)^2 and, if `lens`, unit-disk lens points.
    pixel_jitter=False keeps (u, v) at the pixel centre and samples the lens only.

    pixel, sample : UInt32 per lane; seed : opaque UInt32. Returns
    (u, v, lx, ly), lx = ly = None without a lens.
    """
    t = T()
    n = dr.width(pixel)
    if pattern == "center":
        h = dr.full(t.Float, 0.5, n)
        z = dr.zeros(t.Float, n)
        return h, h, (z if lens else None), (z if lens else None)
    rng = pcg(n, t.UInt64(pixel) * 0x9E3779B97F4A7C15 + t.UInt64(seed), t.UInt64(sample) * 2 + 1)
    nxt = lambda: t.Float(rng.next_float32())
    u, v = nxt(), nxt()
    lu = lv = None
    if lens:
        lu, lv = nxt(), nxt()
    if pattern == "adaptive":
        # the pixel's sample-th Sobol point, shifted by bits fixed per pixel
        srng = pcg(n, t.UInt64(pixel) * 0x9E3779B97F4A7C15 + t.UInt64(seed),
                   dr.full(t.UInt64, 0x6A09E667, n))
        u, v = sobol_2d(sample, srng.next_uint32(), srng.next_uint32())
        u, v = dr.minimum(u, 1.0 - 2.0**-24), dr.minimum(v, 1.0 - 2.0**-24)
    if pattern == "stratified":
        nx, ny = strata(spp)
        u = (t.Float(sample % nx) + u) / nx
        v = (t.Float(sample // nx) + v) / ny
        if lens:
            # Independent permutation of the lens strata: q = (a s + c) mod spp, with
            # c random per pixel (same for all of its samples: one stream per pixel).
            prng = pcg(n, t.UInt64(pixel) * 0x9E3779B97F4A7C15 + t.UInt64(seed),
                        dr.full(t.UInt64, 0xDA3E39CB, n))
            c = prng.next_uint32_bounded(spp)
            q = (sample * _coprime_step(spp) + c) % spp
            lu = (t.Float(q % nx) + lu) / nx
            lv = (t.Float(q // nx) + lv) / ny
    if not pixel_jitter:
        u = v = dr.full(t.Float, 0.5, n)
    if lens:
        lx, ly = concentric_disk(lu, lv)
        return u, v, lx, ly
    return u, v, None, None
