"""Camera rays (SCENE_FORMAT.md conventions).

Pixel (col i, row j), row 0 at the top, with sample offset (u, v) in the
pixel, looks along ``f + x right + y up`` where
``x = (2(i+u)/W - 1) tan(fov/2) W/H`` and ``y = (1 - 2(j+v)/H) tan(fov/2)``.
"""
import drjit as dr

from .types import T


def pinhole_rays(camera, i, j, u, v):
    """Rays through pixels (i, j) (UInt32) at offsets (u, v) in [0, 1)^2 (Float).

    Returns (o : Array3f, d : Array3f unit)."""
    t = T()
    # (the size from opaque device values: one kernel for every resolution;
    # times 1 / W, as the literal W was compiled, tracer.scene.upload.Camera)
    origin, forward, right, up, tan_half = camera.frame(dr.width(i, j, u, v))
    x = (2.0 * (t.Float(i) + u) * camera.inv_width - 1.0) * tan_half * camera.aspect
    y = (1.0 - 2.0 * (t.Float(j) + v) * camera.inv_height) * tan_half
    d = dr.normalize(forward + x * right + y * up)
    o = origin + dr.zeros(t.Array3f, dr.width(d))
    return o, d


def camera_rays(camera, features, i, j, u, v, lx=None, ly=None):
    """Pinhole rays, or thin-lens rays when `features.lens`: from the lens point
    origin + aperture (lx right + ly up) ((lx, ly) in the unit disk) through the
    point where the pinhole ray meets the focal plane, the plane normal to the
    view direction at focusdistance. Aperture 0 compiles the pinhole path, so
    it gives the pinhole image exactly."""
    o, d = pinhole_rays(camera, i, j, u, v)
    if not features.lens:
        return o, d
    focal = o + d * (camera.focus_distance / dr.dot(d, camera.forward))
    lens_p = o + camera.aperture * (lx * camera.right + ly * camera.up)
    return lens_p, dr.normalize(focal - lens_p)
