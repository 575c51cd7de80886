import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "scenes")
REAL = os.path.normpath(os.path.join(ROOT, "..", "shared", "real-assets"))
COURSEWORK = os.path.join(REAL, "coursework-scenes")


def real_asset(*parts):
    """Path of a file in ../shared/real-assets, skipping the test when absent."""
    p = os.path.join(REAL, *parts)
    if not os.path.exists(p):
        pytest.skip(f"real asset not present: {p}")
    return p


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# One definition of the complete test material, in the hard-case library
# (examples/hard_cases.py: a program, so it cannot import from tests/).
sys.path.insert(0, os.path.join(ROOT, "examples"))
from hard_cases import mat  # noqa: E402,F401


def scene_dict(shapes, lights=None, mode="phong", width=31, height=31, position=(0, 0, -3),
               look_at=(0, 0, 0), fov=40.0, nbounces=8, background=(0.0, 0.0, 0.0)):
    return {"nbounces": nbounces, "rendermode": mode,
            "camera": {"type": "pinhole", "width": width, "height": height,
                       "position": list(position), "lookAt": list(look_at),
                       "upVector": [0, 1, 0], "fov": fov, "exposure": 1.0},
            "scene": {"backgroundcolor": list(background),
                      "lightsources": lights if lights is not None else
                      [{"type": "pointlight", "position": [1, 2, -2], "intensity": [1, 1, 1]}],
                      "shapes": shapes}}


def render_with(path, values, width, height, spp):
    """The Image of scene file `path` at width x height with traverse()
    `values` set (plain, or as the explorer's query text) by the plain API:
    load, traverse, set, update, render. The explorer tests' reference."""
    import tracer
    from tracer.workflows.explore import parse_value
    s = tracer.load_scene(path, width=width, height=height)
    p = tracer.traverse(s)
    for k, v in values.items():
        p[k] = parse_value(v, k) if isinstance(v, str) else v
    p.update()
    return tracer.render(s, spp=spp)


# TRACER_COMPILE_LOG=file.csv: one row per test of the kernels it compiled
# (not found in memory or in the on-disk cache) and their LLVM seconds —
# what a run with empty caches spends where (run with HOME set to an empty
# folder for a cold cache; TRACER_COMPILE_IR=folder keeps their IR). Dr.Jit's kernel history is read through a
# wrapper, since renders drain it for their own stats.
if os.environ.get("TRACER_COMPILE_LOG"):
    import drjit as _dr

    _seen = []
    _history = _dr.kernel_history

    def _recording_history(*a, **k):
        h = _history(*a, **k)
        _seen.extend(h)
        return h

    _dr.kernel_history = _recording_history
    _dr.set_flag(_dr.JitFlag.KernelHistory, True)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _recording_history()
        _seen.clear()
        yield
        _recording_history()
        new = [k for k in _seen if not k.get("cache_hit") and not k.get("cache_disk")
               and k.get("type") == _dr.KernelType.JIT]
        disk = sum(1 for k in _seen if k.get("cache_disk"))
        ir_dir = os.environ.get("TRACER_COMPILE_IR")      # and their IR, one file each
        if ir_dir:
            os.makedirs(ir_dir, exist_ok=True)
            for k in new:
                with open(os.path.join(ir_dir, k["hash"] + ".ll"), "w") as f:
                    f.write(f"; {item.nodeid} {k['backend_time'] + k['codegen_time']:.1f} ms\n")
                    ir = k.get("ir", "")
                    f.write(ir.getvalue() if hasattr(ir, "getvalue") else str(ir))
        with open(os.environ["TRACER_COMPILE_LOG"], "a") as f:
            f.write(f"{item.nodeid},{len(new)},{disk},"
                    f"{sum(k['backend_time'] + k['codegen_time'] for k in new) / 1e3:.3f},"
                    f"{' '.join(k['hash'][:8] for k in new)}\n")
