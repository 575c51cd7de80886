"""tracer: a JIT-compiled, differentiable Whitted ray tracer on Dr.Jit.

    import tracer
    scene = tracer.load_scene("scenes/showcase.json")
    image = tracer.render(scene)
    image.save("out/showcase.png")
"""
import os as _os

try:
    from importlib.metadata import PackageNotFoundError as _NotFound, version as _version
    __version__ = _version("tracer")
except _NotFound:             # run from a checkout that was never installed
    __version__ = "unknown (not installed)"

from .llvm import find_libllvm as _find_libllvm

# Dr.Jit picks the newest libLLVM it finds; pin it explicitly to one >= 16
# before drjit is imported so an old default LLVM can never be chosen.
if "DRJIT_LIBLLVM_PATH" not in _os.environ:
    _lib = _find_libllvm()
    if _lib:
        _os.environ["DRJIT_LIBLLVM_PATH"] = _lib

from .errors import SceneError, TracerSetupError, VariantError
from .types import T, set_variant, variant
from .scene import Features, Scene, load_scene, scene_from_dict

__all__ = ["SceneError", "TracerSetupError", "VariantError", "T", "set_variant", "variant", "Features", "Scene",
           "load_scene", "scene_from_dict"]

from .integrators import SinglePath, Whitted

__all__ += ["SinglePath", "Whitted"]

from .image import Image, load_image
from .renderer.render import primary_rays, render, render_aov, render_progressive, save_aov

__all__ += ["Image", "load_image", "save_aov", "primary_rays", "render", "render_aov",
            "render_progressive"]

from .params import SceneParameters, traverse

__all__ += ["SceneParameters", "traverse"]

from .workflows.study import study

__all__ += ["study"]

from .workflows.sweep import Sweep, sweep

__all__ += ["Sweep", "sweep"]

from .workflows.explore import explore

__all__ += ["explore"]

from . import opt
from .workflows import reference   # Mitsuba 3 as the reference (mitsuba is imported on first use)
from .diff import gradients         # tracer.gradients.SUPPORT: what each value's derivative gets

__all__ += ["opt", "reference", "gradients"]
