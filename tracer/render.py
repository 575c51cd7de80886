"""render() and render_aov(): camera samples -> integrator -> Image.

Samples are traced in passes of at most PASS_LANES rays and accumulated on
the device, so memory does not grow with spp. The seed and sample index are
opaque, so a new seed or the next pass re-uses the compiled kernel.
"""
import math
import time

import drjit as dr
import numpy as np

from .camera import pinhole_rays
from .image import Image
from .integrators.aov import primary_aov
from .integrators.whitted import radiance
from .llvm import check_llvm
from .types import T

PASS_LANES = 1 << 22     # rays per pass (a few million lanes; DESIGN.md "Memory")
PATTERNS = ("center", "random", "stratified")


class KernelStats:
    """Collects Dr.Jit's kernel history over a block: kernels compiled vs
    cache hits, compile and execution seconds."""

    def __enter__(self):
        self._flag = dr.scoped_set_flag(dr.JitFlag.KernelHistory, True)
        self._flag.__enter__()
        dr.kernel_history()                  # drop earlier entries
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        dr.sync_thread()                     # kernels run asynchronously: wait for them
        self.wall = time.perf_counter() - self.t0
        h = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
        self._flag.__exit__(*exc)
        self.compiled = sum(1 for k in h if not k["cache_hit"])
        self.cache_hits = sum(1 for k in h if k["cache_hit"])
        self.compile_s = sum(k.get("codegen_time", 0) + k.get("backend_time", 0)
                             for k in h if not k["cache_hit"]) / 1000.0
        self.execute_s = sum(k.get("execution_time", 0) for k in h) / 1000.0
        self.op_count = max((k.get("operation_count", 0) for k in h), default=0)
        self.hashes = [k["hash"] for k in h]
        self.history = h
        return False

    def as_dict(self):
        return {"kernels_compiled": self.compiled, "kernel_cache_hits": self.cache_hits,
                "compile_seconds": self.compile_s, "execute_seconds": self.execute_s,
                "wall_seconds": self.wall, "max_kernel_ops": self.op_count,
                "kernel_hashes": self.hashes}


def _pixel_grid(camera, first, count):
    t = T()
    k = dr.arange(t.UInt32, count) + first
    return k % camera.width, k // camera.width


def _strata(spp):
    """Grid (nx, ny) of strata per pixel for `spp` samples: the most square
    factorisation nx * ny = spp (spp prime: spp x 1 strips)."""
    ny = int(math.isqrt(spp))
    while spp % ny:
        ny -= 1
    return spp // ny, ny


def _sample_offsets(pattern, spp, sample, seed, pixel, n):
    """Offsets (u, v) in the pixel for sample index `sample` (opaque UInt32)."""
    t = T()
    if pattern == "center":
        h = dr.full(t.Float, 0.5, n)
        return h, h
    rng = t.PCG32(size=n, initstate=t.UInt64(pixel) * 0x9E3779B97F4A7C15 + t.UInt64(seed),
                  initseq=t.UInt64(sample) + 1)
    u, v = t.Float(rng.next_float32()), t.Float(rng.next_float32())
    if pattern == "random":
        return u, v
    nx, ny = _strata(spp)
    sx = t.Float(sample % nx)
    sy = t.Float(sample // nx)
    return (sx + u) / nx, (sy + v) / ny


def _resolve(scene, spp, seed, pattern, features):
    s = scene.desc.sampling
    spp = s.spp if spp is None else int(spp)
    if spp < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    pattern = pattern or (s.pattern if spp == s.spp else ("center" if spp == 1 else "stratified"))
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    if pattern == "center" and spp > 1:
        pattern = "stratified"
    seed = s.seed if seed is None else int(seed)
    feats = features or scene.features.replace(jitter=pattern != "center")
    return spp, seed, pattern, feats


def render(scene, spp=None, seed=None, pattern=None, features=None, progress=False):
    """Render `scene` to an :class:`Image`.

    spp, seed, pattern override the scene's "sampling" block (default: one
    sample at the pixel centre). features : a Features record to compile
    instead of the scene's own (tests use ``scene.features.all_on()``).
    """
    check_llvm()
    t = T()
    spp, seed, pattern, feats = _resolve(scene, spp, seed, pattern, features)
    cam = scene.camera
    n_pix = cam.width * cam.height
    with KernelStats() as ks:
        acc = None
        seed_o = dr.opaque(t.UInt32, seed & 0xFFFFFFFF)
        for s in _passes(spp, progress):
            i, j = _pixel_grid(cam, 0, n_pix)
            u, v = _sample_offsets(pattern, spp, dr.opaque(t.UInt32, s), seed_o,
                                   dr.arange(t.UInt32, n_pix), n_pix)
            o, d = pinhole_rays(cam, i, j, u, v)
            L = radiance(scene, feats, o, d)
            acc = L if acc is None else acc + L
            dr.eval(acc)
        if spp > 1:
            acc = acc * (1.0 / spp)
        tensor = t.TensorXf(dr.ravel(acc), shape=(cam.height, cam.width, 3))
        dr.eval(tensor)
    stats = {"features": feats.names(), "mode": feats.mode, "spp": spp, "pattern": pattern,
             "seed": seed, "width": cam.width, "height": cam.height, **ks.as_dict()}
    img = Image(tensor, feats.mode, cam.exposure_h, stats)
    img.kernel_history = ks.history     # Dr.Jit's records (with IR) of this render's kernels
    return img


def _passes(spp, progress):
    it = range(spp)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, unit="spp", desc="render")
    return it


def render_aov(scene, name, features=None):
    """Primary-hit AOV `name` (see tracer.integrators.aov) as an (H, W, C) numpy array.

    One ray per pixel centre. depth and shape have C = 1, the others C = 3.
    """
    check_llvm()
    t = T()
    cam = scene.camera
    n_pix = cam.width * cam.height
    i, j = _pixel_grid(cam, 0, n_pix)
    h = dr.full(t.Float, 0.5, n_pix)
    o, d = pinhole_rays(cam, i, j, h, h)
    ch = primary_aov(scene, features or scene.features, o, d, name)
    dr.eval(ch)
    return np.stack([np.asarray(c.numpy()) for c in ch], axis=-1).reshape(cam.height, cam.width, len(ch))
