"""Brute-force intersector: the test oracle for the BVH.

Tests every primitive of the scene against every ray in a symbolic loop over
primitive index, with the same primitive tests as the traversal, so a
disagreement can only come from the BVH build or traversal.
"""
import drjit as dr

from ..geometry import INVALID_REF
from ..geometry.triangle import RayShear
from ..types import T
from .traverse import PrelimHit, TraversalState, intersect_primitive


@dr.syntax
def _brute(scene, features, refs, n_refs, o, d, tmax):
    t = T()
    n = dr.width(o)
    shear = RayShear(o, d) if features.triangles else None
    ray = (o, d, shear)
    # The traversal's start state, walked as one leaf of every primitive. Its
    # fields are unpacked (as in traverse._step): updating the dataclass's
    # attributes inside this symbolic loop and `if` gave wrong hits, negative
    # t among them.
    st = TraversalState.start(n, tmax, False)
    i, t_best, ref_best, b1, b2 = st.pi, st.t_best, st.ref_best, st.b1, st.b2
    while i < n_refs:
        ref = dr.gather(t.UInt32, refs, i)
        hit, th, hb1, hb2 = intersect_primitive(scene, features, ray, ref, t_best, i < n_refs)
        if hit:
            t_best = th
            ref_best = ref
            b1 = hb1
            b2 = hb2
        i += 1
    return t_best, ref_best, b1, b2


def brute_force_intersect(scene, o, d, tmax=None):
    """Closest hit of each ray against every primitive. Returns a PrelimHit."""
    t = T()
    n = dr.width(o)
    if scene.n_prims == 0:
        return PrelimHit.miss(n)
    if tmax is None:
        tmax = dr.full(t.Float, dr.inf, n)
    with dr.suspend_grad():
        th, ref, b1, b2 = _brute(scene, scene.features, scene.prim_refs,
                                 dr.opaque(t.UInt32, scene.n_prims), dr.detach(o), dr.detach(d),
                                 dr.detach(tmax))
    return PrelimHit(dr.select(ref != INVALID_REF, th, dr.inf), ref, b1, b2)
