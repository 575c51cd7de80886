"""Primary-hit AOVs: what the camera ray hits, for checking geometry.

depth : distance along the unit primary ray (inf on a miss)
normal : outward geometric normal (0 on a miss)
uv : surface uv (0 on a miss), third channel 0
position : hit point (0 on a miss); camera-relative in the kernel, world
    coordinates (float64) from tracer.render_aov
shape : index of the shape in the JSON ``shapes`` list (-1 on a miss)
"""
import drjit as dr

from ..types import T
from .shading import trace

AOVS = ("depth", "normal", "uv", "position", "shape")


def primary_aov(scene, features, o, d, name):
    """AOV `name` of rays (o, d): returns (a list of 1 or 3 Float channels,
    Bool hit mask)."""
    t = T()
    if name not in AOVS:
        raise ValueError(f"unknown AOV {name!r}; valid: {', '.join(AOVS)}")
    hit, si = trace(scene, features, o, d)
    v = hit.valid
    zero = t.Float(0.0)
    if name == "depth":
        return [dr.select(v, si.t, dr.inf)], v
    if name == "shape":
        return [t.Float(dr.select(v, si.shape, -1))], v
    if name == "normal":
        return [dr.select(v, si.n[k], zero) for k in range(3)], v
    if name == "position":
        return [dr.select(v, si.p[k], zero) for k in range(3)], v
    return [dr.select(v, si.uv.x, zero), dr.select(v, si.uv.y, zero),
            dr.zeros(t.Float, dr.width(o))], v
