"""Single-path estimator of the Whitted tree: differentiable w.r.t. everything.

The Whitted loop keeps pending rays in local memory, which Dr.Jit cannot
differentiate, so its gradients cover only values that do not change ray
weights. This loop follows one child per hit instead: at a dielectric it
reflects with probability P = kr / (kr + kt) and refracts otherwise,
dividing the weight by the (detached) probability, and it evaluates one
point light picked uniformly (weighted by the number of lights). Its
expectation is exactly the tree's image; its weight is ordinary loop state,
so Dr.Jit differentiates it in forward and reverse mode (DRJIT_NOTES
section 10) w.r.t. reflectivity, refractive index, light positions and
intensities, colours and vertex positions (shading only here: render() adds
the edges, tracer.diff.edges, tracer.diff.shadow_edges and tracer.diff.chain_edges). The
per-hit work is the same trace_and_shade step as the tree's.
"""
import drjit as dr

from ..types import T
from .shading import trace_and_shade
from .whitted import radiance


def radiance_singlepath(scene, features, o, d, rng, active=True):
    """One-path radiance estimate per lane; rng : PCG32 of width(o), whose
    numbers it draws from a copy (rng itself is not advanced)."""
    t = T()
    n = dr.width(o)
    if features.mode == "binary":             # nothing to estimate: the tree's answer
        return radiance(scene, features, o, d, active)
    if not (features.reflection or features.refraction) or features.nbounces == 0:
        # No child ray can follow the first hit: no loop (as in whitted.radiance).
        # As a loop, d and the weight would be loop-invariant state, and
        # Dr.Jit 1.5 traces a body again without those (the body holds the
        # traversal and shading: twice the Python time of the render).
        u_light, _, _ = _two_uniforms(rng.state, rng.inc)
        hit, _, sh = trace_and_shade(scene, features, o, d, active, moving=True,
                                     light=_light_index(scene, u_light))
        return dr.select(hit.valid, sh.contrib, scene.background)
    o, d = t.Array3f(o), t.Array3f(d)
    if scene.carries_gradients():
        # A loop variable is differentiable only if it is at entry: without
        # this the direction's dependence on eta (refraction) was dropped.
        dr.enable_grad(o, d)
    return _path(scene, features, o, d, rng, t.Bool(active) | dr.zeros(t.Bool, n))


def _two_uniforms(state, inc):
    """Two float32 uniforms of the PCG32 (state, inc) and its next state."""
    t = T()
    g = t.PCG32()
    g.state, g.inc = state, inc
    a = t.Float(g.next_float32())
    b = t.Float(g.next_float32())
    return a, b, g.state


def _light_index(scene, u):
    """The light a uniform u picks (each with probability 1 / n_lights)."""
    return dr.minimum(T().UInt32(u * scene.n_lights), max(scene.n_lights - 1, 0))


@dr.syntax
def _path(scene, features, o, d, rng, active):
    t = T()
    n = dr.width(o)
    nb = features.nbounces
    o = t.Array3f(o)                         # current ray origin
    d = t.Array3f(d)                         # current ray direction (unit)
    w = dr.full(t.Array3f, 1.0, n)           # path weight (carries gradients)
    # Depth in the tree (primary = 0); DONE once the path has ended. (A Bool
    # "live" in the state made Dr.Jit 1.5's reverse-mode loop emit invalid
    # LLVM IR: an i8 stored value selected as i1.)
    DONE = nb + 1
    depth = dr.select(active, t.UInt32(0), t.UInt32(DONE))
    L = dr.zeros(t.Array3f, n)               # radiance gathered so far

    # The generator's state is loop state, its increment (a constant) is not:
    # Dr.Jit 1.5 traces a loop body a second time when it finds a
    # loop-invariant state variable, and this body holds the traversal and
    # shading (tracing twice doubled the Python time of every render).
    state, inc = rng.state, rng.inc
    while dr.hint(depth < DONE, label="tracer_singlepath", max_iterations=nb + 1,
                  exclude=[inc]):
        live = depth < DONE
        # --- pick a light, trace, shade ---
        u_light, u_child, state = _two_uniforms(state, inc)
        hit, _, sh = trace_and_shade(scene, features, o, d, live, moving=True,
                                     light=_light_index(scene, u_light))
        L += w * dr.select(hit.valid, sh.contrib, scene.background)

        # --- follow one child (reflected with probability kr / (kr + kt)) ---
        total = sh.kr + sh.kt
        go = live & hit.valid & (depth < nb) & (total > 0)
        p_r = dr.detach(dr.select(total > 0, sh.kr / dr.select(total > 0, total, 1.0), 0.0))
        take_r = u_child < p_r
        k = dr.select(take_r, sh.kr / dr.select(p_r > 0, p_r, 1.0),
                      sh.kt / dr.select(p_r < 1, 1.0 - p_r, 1.0))
        w = dr.select(go, w * k, w)
        o = dr.select(take_r, sh.o_r, sh.o_t)     # not detached: the next hit follows it
        d = dr.select(take_r, sh.d_r, sh.d_t)
        depth = dr.select(go, depth + 1, t.UInt32(DONE))
    return L
