"""The edge terms' device stages replayed from dr.freeze recordings.

An edge term samples its edges on the host (numpy) and hands each batch of
samples to a device stage: rays traced, hits shaded, values read back or
kept for the splat. Traced anew in Python, each stage cost a few ms a render
(a traversal's tracing alone ~1-2 ms), and an optimisation step w.r.t. a
light's position or the camera paid that for every stage. A stage that
reads nothing back inside and carries no derivatives (the edge terms trace
their rays detached) runs here through tracer.renderer.launch.frozen_call:
its inputs padded to a bucketed width, so that the sample counts, which
change a little every step, replay a few recordings instead of recording
each step anew (a recording is keyed on its inputs' widths).
"""
import drjit as dr
import numpy as np

from ..renderer import launch
from ..scene.upload import float_array, uint_array
from ..types import T

BUCKET_MIN = 256         # the smallest padded width


def bucket(m):
    """The padded width of a stage of m lanes (at least BUCKET_MIN): m
    rounded up to a multiple of an eighth of the next power of two, four
    widths an octave, so that a fit's sample counts, which move by a few
    percent a step, fall in a few widths, and the padding costs at most a
    quarter of m. (The next power of two cost up to twice m: the 16k-
    triangle bunny's face jumps, 290k lanes, traced 524k, 64 of the step's
    128 ms of kernels.)"""
    m = max(int(m), BUCKET_MIN)
    e = max((m - 1).bit_length() - 3, 0)
    return -(-m >> e) << e


def padded(a, w):
    """Host array `a` (m rows) padded to w rows by repeating its last row
    (zeros where it is empty): the padded lanes trace a real ray, whose
    result is not used."""
    a = np.asarray(a)
    if len(a) >= w:
        return a[:w]
    fill = a[-1:] if len(a) else np.zeros((1,) + a.shape[1:], a.dtype)
    return np.concatenate([a, np.repeat(fill, w - len(a), axis=0)])


def vec3(a, w):
    """An (m, 3) host array as an Array3f padded to w lanes."""
    p = padded(a, w)
    return T().Array3f(*[float_array(p[:, c]) for c in range(3)])


def scalar(a, w):
    """An (m,) host float array as a Float padded to w lanes."""
    return float_array(padded(a, w))


def mask(a, w):
    """An (m,) host bool array as a Bool of w lanes (the padded ones False)."""
    a = np.asarray(a, bool)
    return uint_array(np.concatenate([a, np.zeros(w - len(a), bool)]).astype(np.uint32)) > 0


def index(a, w):
    """An (m,) host integer array as a UInt32 padded to w lanes."""
    return uint_array(padded(np.asarray(a), w))


def head(x, m):
    """The first m lanes of a stage's output (an Array3f), evaluated: fused
    into the kernel that reads it, the slice made that kernel's code depend
    on the order its inputs were created in, which differed between a fit's
    first step and the later ones (two kernels compiled at the second)."""
    t = T()
    y = dr.gather(type(x), x, dr.arange(t.UInt32, m))
    dr.eval(y)
    return y


def state_of(scene):
    """The scene's device state as a stage reads it (detached), for callers
    that run several stages on an unchanged scene (stage(state=...))."""
    return launch.detached(launch.device_state(scene))


def stage(scene, key, body, *args, state=None):
    """body(sc, *args) replayed from a recording kept on `scene`
    (launch.frozen_call) with the scene's arrays detached, or run plainly
    where a recording cannot take the scene (a texture carrying gradients).
    key : what body bakes in (its features and Python constants); state :
    state_of(scene), where the caller has it."""
    state = state_of(scene) if state is None else state
    if launch.grad_enabled(state):
        with dr.suspend_grad():
            return body(scene, *args)
    out, _ = launch.frozen_call(scene, ("edge stage",) + tuple(key), body, *args, state=state)
    return out

