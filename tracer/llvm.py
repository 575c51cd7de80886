"""LLVM guard and target: Dr.Jit 1.5 aborts the process inside LLVM 15, so
tracer checks the libLLVM that Dr.Jit loaded before any kernel runs and
raises a clear error naming the fix instead; and on AVX2 CPUs without
AVX-512 it lets LLVM use the hardware gather instructions
(:func:`enable_fast_gather`)."""
import ctypes
import glob
import os
import re

from .errors import TracerSetupError

MIN_LLVM = 16
FIX = ("install libLLVM >= 16, e.g. `sudo apt-get install libllvm19` (Debian/Ubuntu), "
       "or point DRJIT_LIBLLVM_PATH at a libLLVM.so of version >= 16")
_checked = False


def find_libllvm():
    """Newest libLLVM >= 16 on the usual library paths, or None."""
    best = None
    for p in glob.glob("/usr/lib/*/libLLVM*.so*") + glob.glob("/usr/lib/llvm-*/lib/libLLVM*.so*") + \
            glob.glob("/usr/local/lib/libLLVM*.so*") + glob.glob("/opt/homebrew/opt/llvm/lib/libLLVM*.dylib"):
        m = re.search(r"libLLVM[-.](?:so\.)?(\d+)", os.path.basename(p))
        if m and int(m.group(1)) >= MIN_LLVM and (best is None or int(m.group(1)) > best[0]):
            best = (int(m.group(1)), p)
    return best[1] if best else None


def check_llvm():
    """Raise TracerSetupError unless Dr.Jit's LLVM backend runs on LLVM >= 16."""
    global _checked
    if _checked:
        return
    import drjit as dr
    from .types import T
    if T().backend != "llvm":
        _checked = True
        return
    if not dr.has_backend(dr.JitBackend.LLVM):
        raise TracerSetupError(f"Dr.Jit could not load libLLVM; {FIX}")
    ver = dr.detail.llvm_version()
    if ver[0] < MIN_LLVM:
        raise TracerSetupError(
            f"Dr.Jit loaded LLVM {'.'.join(map(str, ver))}, which crashes Dr.Jit 1.5 "
            f"(LLVM >= {MIN_LLVM} is needed); {FIX}")
    enable_fast_gather()
    _checked = True


GATHER_ENV = "TRACER_LLVM_GATHER"    # "0": leave Dr.Jit's LLVM target as it found it


def _core_function(lib, name, restype, argtypes=()):
    """Function `name` of libdrjit-core (exported with C++ linkage in the 1.5
    wheels, so looked up by its mangled name too), or None."""
    mangled = {"jit_llvm_target_cpu": "_Z19jit_llvm_target_cpuv",
               "jit_llvm_target_features": "_Z24jit_llvm_target_featuresv",
               "jit_llvm_vector_width": "_Z21jit_llvm_vector_widthv",
               "jit_llvm_set_target": "_Z19jit_llvm_set_targetPKcS0_j"}[name]
    for sym in (name, mangled):
        fn = getattr(lib, sym, None)
        if fn is not None:
            fn.restype, fn.argtypes = restype, list(argtypes)
            return fn
    return None


SET_TARGET_ARGS = (ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint32)


def _core_lib():
    """libdrjit-core (ctypes), or None."""
    import drjit as dr
    try:
        return ctypes.CDLL(os.path.join(os.path.dirname(dr.__file__), "libdrjit-core.so"))
    except OSError:
        return None


def llvm_target():
    """(cpu, features, vector width) of Dr.Jit's LLVM backend, or None where
    libdrjit-core's target functions cannot be reached."""
    lib = _core_lib()
    if lib is None:
        return None
    fns = [_core_function(lib, "jit_llvm_target_cpu", ctypes.c_char_p),
           _core_function(lib, "jit_llvm_target_features", ctypes.c_char_p),
           _core_function(lib, "jit_llvm_vector_width", ctypes.c_uint32)]
    if None in fns:
        return None
    cpu, feats, width = (f() for f in fns)
    return (cpu or b"").decode(), (feats or b"").decode(), int(width)


def fast_gather_applies(features):
    """Whether LLVM target `features` (a comma list) are an AVX2 CPU without
    AVX-512: the CPUs whose masked gathers +fast-gather changes."""
    flags = set(features.split(","))
    return "+avx2" in flags and "+avx512f" not in flags


def set_fast_gather(on):
    """Set Dr.Jit's LLVM target to its CPU and features with (`on`) or
    without +fast-gather, keeping the vector width. Returns False where the
    target functions cannot be reached."""
    target = llvm_target()
    set_target = _core_function(_core_lib(), "jit_llvm_set_target", None, SET_TARGET_ARGS) \
        if target is not None else None
    if set_target is None:
        return False
    cpu, feats, width = target
    plain = ",".join(f for f in feats.split(",") if f != "+fast-gather")
    set_target(cpu.encode(), (plain + (",+fast-gather" if on else "")).encode(), width)
    return True


def enable_fast_gather():
    """On an AVX2 CPU without AVX-512, add LLVM's ``+fast-gather`` to Dr.Jit's
    target (jit_llvm_set_target, the documented way to change it). LLVM's
    cost model for such CPUs (AMD Zen 1-3: target "znver3" here) assumes
    slow gathers and lowers every masked gather to a branch per lane; the
    traversal and the shader are made of masked gathers. Measured on a
    2-core AMD EPYC (Zen 3), LLVM 19, paired runs: 100k dragon camera rays
    12.5 -> 15.2 Mray/s, incoherent rays 1.95 -> 2.4-2.8 Mray/s; full
    640x480 16 spp renders 1.3-1.7x faster (examples/bench/bench_render.py). The
    images are the same (a gather's values do not depend on how it is
    lowered). The target is the process's: Mitsuba kernels compiled in the
    same process get it too. Set TRACER_LLVM_GATHER=0 to leave it alone.
    Returns True where it changed the target."""
    if os.environ.get(GATHER_ENV, "1") == "0":
        return False
    target = llvm_target()
    if target is None or not fast_gather_applies(target[1]) or \
            "+fast-gather" in target[1].split(","):
        return False
    return set_fast_gather(True)
