"""LLVM guard: Dr.Jit 1.5 aborts the process inside LLVM 15, so tracer checks
the libLLVM that Dr.Jit loaded before any kernel runs and raises a clear error
naming the fix instead."""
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
    _checked = True
