"""The Whitted ray tree as one Dr.Jit symbolic loop over a per-lane stack.

Each iteration traces the lane's current ray, adds its weighted local shading
(or the background on a miss) and picks the next ray: it continues with the
reflected child, pushes the refracted one when both are worth tracing, and
pops the stack when the ray has no child. Depth-first order bounds the stack
at ``nbounces`` entries.

Gradients: local memory is not differentiable in Dr.Jit 1.5, so the stack
holds detached (o, d, weight, depth). The radiance sum `L` is loop state and
carries gradients w.r.t. everything that does not change ray weights
(colours, light intensities, ka/kd/ks) in forward mode.
"""
from dataclasses import make_dataclass
import functools

import drjit as dr

from .. import tolerances as tol
from ..accel.traverse import closest_hit
from ..types import T
from .shading import trace_and_shade


@functools.lru_cache(maxsize=None)
def _pending_type(t):
    """Stack entry of one pending ray for the types `t` (a dataclass, so
    dr.alloc_local can build one local array per field)."""
    return make_dataclass("PendingRay", [("o", t.Array3f), ("d", t.Array3f),
                                         ("w", t.Array3f), ("depth", t.UInt32)])


def opaque_min_weight(min_weight):
    """The tree's child cut as an opaque Float (changing it compiles nothing):
    min_weight as given (a number, None for tolerances.MIN_RAY_WEIGHT, or a
    Float already made by this function)."""
    t = T()
    if isinstance(min_weight, t.Float):
        return min_weight
    return dr.opaque(t.Float, tol.MIN_RAY_WEIGHT if min_weight is None else float(min_weight))


def radiance(scene, features, o, d, active=True, min_weight=None, depth=None):
    """Whitted radiance (display values in phong/binary mode) of rays (o, d).

    min_weight : children whose RGB weight is at most this are not traced
    (default tolerances.MIN_RAY_WEIGHT); an opaque value, so changing it
    compiles nothing.
    Returns L, or (L, rays : UInt32 per lane, the rays it traced: camera,
    reflected, refracted and shadow rays) when features.count_rays."""
    t = T()
    n = dr.width(o)
    if features.mode == "binary":
        hit = closest_hit(scene, features, o, d, active=active)
        L = dr.select(hit.valid, t.Array3f(1.0), t.Array3f(0.0))
        return (L, t.UInt32(t.Bool(active) | dr.zeros(t.Bool, n))) if features.count_rays else L
    if not (features.reflection or features.refraction) or features.nbounces == 0:
        hit, _, sh = trace_and_shade(scene, features, o, d, active)
        L = dr.select(hit.valid, sh.contrib, scene.background)
        if features.count_rays:
            return L, t.UInt32(t.Bool(active) | dr.zeros(t.Bool, n)) + sh.n_shadow
        return L
    mw = opaque_min_weight(min_weight)
    depth = dr.zeros(t.UInt32, n) if depth is None else t.UInt32(depth)
    L, rays = _tree(scene, features, _pending_type(t), o, d,
                    t.Bool(active) | dr.zeros(t.Bool, n), mw, depth)
    return (L, rays) if features.count_rays else L


@dr.syntax
def _tree(scene, features, Pending, o, d, active, min_weight, depth):
    t = T()
    n = dr.width(o)
    nb = features.nbounces
    stack = dr.alloc_local(Pending, nb + 1)  # pending rays (detached)
    sp = dr.zeros(t.UInt32, n)               # stack pointer: full width (DRJIT_NOTES bug 1)
    o = t.Array3f(o)                         # current ray origin
    d = t.Array3f(d)                         # current ray direction (unit)
    w = dr.full(t.Array3f, 1.0, n)           # RGB weight of the current ray
    depth = t.UInt32(depth)                  # its depth in the tree (primary = 0)
    L = dr.zeros(t.Array3f, n)               # radiance gathered so far
    live = t.Bool(active)                    # lanes with a ray to trace
    # rays traced (features.count_rays; else None: a count that stays 0 and
    # min_weight are loop-invariant, and Dr.Jit 1.5 traces the body again
    # without loop-invariant state, the traversal and shading in it too)
    rays = dr.zeros(t.UInt32, n) if features.count_rays else None

    while dr.hint(live, label="tracer_whitted", max_iterations=-1 if _grads(scene) else None,
                  exclude=[min_weight]):
        # --- trace and shade the current ray ---
        hit, _, sh = trace_and_shade(scene, features, o, d, live)
        L += w * dr.select(hit.valid, sh.contrib, scene.background)
        if dr.hint(features.count_rays, mode="scalar"):
            rays += 1 + dr.select(hit.valid, sh.n_shadow, 0)

        # --- children worth tracing ---
        can = hit.valid & (depth < nb)
        wr = dr.detach(w * sh.kr)
        wt = dr.detach(w * sh.kt)
        want_r = can & (_hmax(wr) > min_weight)
        want_t = can & (_hmax(wt) > min_weight)
        if want_r & want_t:
            stack[sp] = Pending(o=dr.detach(sh.o_t), d=dr.detach(sh.d_t), w=wt, depth=depth + 1)
            sp += 1
        if want_r | want_t:
            o = dr.detach(dr.select(want_r, sh.o_r, sh.o_t))
            d = dr.detach(dr.select(want_r, sh.d_r, sh.d_t))
            w = dr.select(want_r, wr, wt)
            depth += 1
        else:
            if sp > 0:
                sp -= 1
                top = stack[sp]
                o = top.o
                d = top.d
                w = top.w
                depth = top.depth
            else:
                live = t.Bool(False)
    return L, rays


def _hmax(v):
    """Largest of the three components of an Array3f, per lane."""
    return dr.maximum(dr.maximum(v.x, v.y), v.z)


def _grads(scene):
    return scene.carries_gradients()
