"""The small types namespace every kernel is written against.

Kernels never import Dr.Jit array types directly; they call :func:`T` and use
``T().Float``, ``T().Array3f`` and so on, so that switching to float64 or to
the CUDA backend is one call to :func:`set_variant`. AD-enabled types are used
throughout: with no gradient enabled they cost nothing.
"""
import contextlib
import importlib

import drjit as dr


class Types:
    """Plain class on purpose: a dataclass would be a PyTree, and @dr.syntax
    loops would try to carry it (and the classes it holds) as loop state."""

    def __init__(self, **kw):
        self.__dict__.update(kw)

    backend: str            # "llvm" or "cuda"
    double: bool            # float64 instead of float32
    Float: type
    Float32: type
    Float64: type
    UInt32: type
    Int32: type
    UInt64: type
    Int64: type
    Bool: type
    Array2f: type
    Array3f: type
    Array4f: type
    Array4u: type
    TensorXf: type
    Texture2f: type
    PCG32: type

    @property
    def jit_backend(self):
        return dr.JitBackend.LLVM if self.backend == "llvm" else dr.JitBackend.CUDA

    @property
    def name(self):
        return f"{self.backend}_ad_{'double' if self.double else 'single'}"


def _make(backend, double):
    m = importlib.import_module(f"drjit.{backend}.ad")
    f = "64" if double else ""
    return Types(
        backend=backend, double=double,
        Float=m.Float64 if double else m.Float,
        Float32=m.Float, Float64=m.Float64,
        UInt32=m.UInt32, Int32=m.Int32, UInt64=m.UInt64, Int64=m.Int64,
        Bool=m.Bool,
        Array2f=getattr(m, f"Array2f{f}"), Array3f=getattr(m, f"Array3f{f}"),
        Array4f=getattr(m, f"Array4f{f}"), Array4u=m.Array4u, Array2u=m.Array2u,
        TensorXf=getattr(m, f"TensorXf{f}"),
        Texture2f=getattr(m, f"Texture2f{f}"),
        PCG32=m.PCG32,
    )


_current = None


def set_variant(backend="llvm", double=False):
    """Select the backend ("llvm" or "cuda") and precision of all kernels.

    Scenes loaded before the switch keep their arrays (``scene.types``);
    load them again: render(), render_aov(), traverse() and
    SceneParameters.update() of such a scene raise tracer.VariantError.
    """
    global _current
    if backend not in ("llvm", "cuda"):
        raise ValueError(f"backend must be 'llvm' or 'cuda', got {backend!r}")
    if not dr.has_backend(dr.JitBackend.LLVM if backend == "llvm" else dr.JitBackend.CUDA):
        raise RuntimeError(f"Dr.Jit backend {backend!r} is not available on this machine")
    _current = _make(backend, bool(double))
    return _current


@contextlib.contextmanager
def variant(backend="llvm", double=False):
    """``with tracer.variant(double=True) as t:`` — the variant for a block
    (its types namespace as `t`), the previous one restored afterwards, also
    on an exception. Scenes must be loaded and rendered inside the block."""
    global _current
    prev = T()
    try:
        yield set_variant(backend, double)
    finally:
        _current = prev


def T():
    """The types of the current variant (LLVM, float32 by default)."""
    global _current
    if _current is None:
        _current = _make("llvm", False)
    return _current
