"""Scene parameters for sweeps and derivatives, in the spirit of mi.traverse.

    params = tracer.traverse(scene)
    params["scene.lightsources[0].intensity"] = [1.0, 0.9, 0.8]
    params["scene.shapes[0].material.diffusecolor"] = tracer.T().Array3f(0.2, 0.4, 0.8)
    params.update()          # values reach the device; the next render re-uses the kernel

Keys are the JSON paths of the scene file. Plain numbers and lists are
validated like the scene file; Dr.Jit arrays (e.g. with gradients enabled)
are scattered into the device tables so derivatives flow into the render.
Camera values are plain numbers only (no derivatives through the camera).
Geometry (sphere centre and radius, cylinder, triangle and plane vertices,
a mesh's transform) and textures are parameters too
(:mod:`tracer.scene.geoparams`): the BVH is refit on the host and the tables
uploaded again, so the kernel stays the same.
A change that needs code the kernel lacks (say, making a material
refractive in a scene without glass) updates ``scene.features`` and so
compiles a new kernel on the next render.
"""
import dataclasses
import re

import drjit as dr
import numpy as np

from . import schema
from .scene import geoparams
from .scene.build import MATERIAL_COLORS, MATERIAL_FLAGS, MATERIAL_SCALARS
from .scene.upload import _float, _vec3
from .types import T


class SceneParameters:
    def __init__(self, scene):
        scene.check_variant("tracer.traverse")
        self.scene = scene
        self._pending = {}
        d = scene.desc
        keys = ["camera.position", "camera.lookAt", "camera.upVector", "camera.fov",
                "camera.exposure", "scene.backgroundcolor"]
        for i in range(len(d.lights)):
            keys += [f"scene.lightsources[{i}].position", f"scene.lightsources[{i}].intensity"]
        for i in range(len(d.shapes)):
            keys += [f"scene.shapes[{i}].material.{k}"
                     for k in MATERIAL_SCALARS + MATERIAL_COLORS + MATERIAL_FLAGS]
        keys += geoparams.keys(d) + geoparams.texture_keys(d)
        self._keys = keys
        self.last_update = {}    # what the last update did to the BVH: {"bvh": "refit", "seconds": s}
        self._dr = {}            # key -> Dr.Jit value last set (kept for AD)

    def keys(self):
        return list(self._keys)

    def __contains__(self, key):
        return key in self._keys

    def __iter__(self):
        return iter(self._keys)

    def _check_key(self, key):
        if key not in self._keys:
            near = [k for k in self._keys if k.split(".")[-1] == key.split(".")[-1]][:3]
            raise KeyError(f"unknown scene parameter {key!r}" +
                           (f"; similar: {', '.join(near)}" if near else ""))

    def __getitem__(self, key):
        self._check_key(key)
        if key in self._pending:
            return self._pending[key]
        if key in self._dr:
            return self._dr[key]
        h = self.scene.host
        d = self.scene.desc
        c = self.scene.camera
        cam = {"camera.position": c.position_h, "camera.lookAt": c.look_at_h,
               "camera.upVector": c.up_h, "camera.fov": c.fov_h, "camera.exposure": c.exposure_h}
        if key in cam:
            return cam[key]
        if key == "scene.backgroundcolor":
            return tuple(d.background)
        g = _geometry_key(key)
        if g:
            i, f = g
            return geoparams.get_texture(self.scene, i) if f == geoparams.TEXTURE else \
                geoparams.get(self.scene, i, f)
        m = re.fullmatch(r"scene\.lightsources\[(\d+)\]\.(\w+)", key)
        if m:
            if m.group(2) == "position":          # host positions are camera-relative
                return tuple(h.light_p[int(m.group(1))] + h.origin)
            return tuple(h.light_i[int(m.group(1))])
        m = re.fullmatch(r"scene\.shapes\[(\d+)\]\.material\.(\w+)", key)
        v = h.materials[m.group(2)][int(m.group(1))]
        return tuple(v) if np.ndim(v) else (bool(v) if m.group(2) in MATERIAL_FLAGS else float(v))

    def __setitem__(self, key, value):
        self._check_key(key)
        self._pending[key] = value

    def _validate(self, key, value):
        """Plain values -> Python floats/tuples, checked by the scene file's
        rule for the key's last name (tracer.schema) with the loader's
        limits; Dr.Jit values pass through."""
        if dr.is_array_v(value):
            if "camera." in key:
                raise TypeError(f"{key}: camera parameters take plain numbers, not Dr.Jit arrays")
            return value
        return schema.check(_reader(), key, value)

    def update(self, rebuild_bvh=False):
        """Apply the values set since the last update. Raises SceneError on bad values
        (nothing is applied then).

        rebuild_bvh : after a geometry change, build the BVH anew instead of
        refitting its boxes (the default; refit keeps the tree, which gets
        slower, never wrong, as shapes move far from where it was built;
        ``last_update`` says which was done and how long it took)."""
        sc = self.scene
        sc.check_variant("tracer.SceneParameters.update")
        geo = {_geometry_key(k): v for k, v in self._pending.items() if _geometry_key(k)}
        tex = {i: v for (i, f), v in geo.items() if f == geoparams.TEXTURE}
        geo = {k: v for k, v in geo.items() if k[1] != geoparams.TEXTURE}
        vals = {k: self._validate(k, v) for k, v in self._pending.items() if not _geometry_key(k)}
        shapes = geoparams.new_shapes(sc, geo)
        tex = {i: (geoparams.load_texture_value(f"scene.shapes[{i}].{geoparams.TEXTURE}", v), v)
               for i, v in tex.items()}
        self._pending = {}
        if shapes:
            self.last_update = geoparams.apply(sc, shapes, rebuild=rebuild_bvh)
            for (i, f), v in geo.items():
                key = f"scene.shapes[{i}].{f}"
                if dr.is_array_v(v):
                    self._dr[key] = v
                else:
                    self._dr.pop(key, None)
            sc.desc = dataclasses.replace(sc.desc, shapes=tuple(
                shapes.get(i, s) for i, s in enumerate(sc.desc.shapes)))
            geoparams.attach_gradients(sc, {_geometry_key(k): v for k, v in self._dr.items()
                                            if _geometry_key(k)})
        if tex:
            mats = {i: geoparams.set_texture(sc, i, v, source=src) for i, (v, src) in tex.items()}
            sc.desc = dataclasses.replace(sc.desc, shapes=tuple(
                dataclasses.replace(s, material=mats[i]) if i in mats else s
                for i, s in enumerate(sc.desc.shapes)))
            self._upload("texture")
        h, d = sc.host, sc.desc
        cam_keys = [k for k in vals if k.startswith("camera.")]
        if cam_keys:
            c = sc.camera
            get = lambda k, dflt: vals.get(k, dflt)
            pos, look, up = get("camera.position", c.position_h), get("camera.lookAt", c.look_at_h), \
                get("camera.upVector", c.up_h)
            schema.check_view(_reader(), pos, look, up)
            c.set(pos, look, up, get("camera.fov", c.fov_h), get("camera.exposure", c.exposure_h))
        shapes = list(d.shapes)
        dirty = set()
        for k, v in vals.items():
            if k == "scene.backgroundcolor":
                if dr.is_array_v(v):
                    sc.background = T().Array3f(v)
                else:
                    d = dataclasses.replace(d, background=v)
                    sc.background = _vec3([v])
                continue
            m = re.fullmatch(r"scene\.lightsources\[(\d+)\]\.(\w+)", k)
            if m:
                i, f = int(m.group(1)), m.group(2)
                dirty.add("light_p" if f == "position" else "light_i")
                if f == "position" and not dr.is_array_v(v):
                    v = tuple(np.asarray(v, dtype=np.float64) - h.origin)
                self._store(k, v, h.light_p if f == "position" else h.light_i, i)
                continue
            m = re.fullmatch(r"scene\.shapes\[(\d+)\]\.material\.(\w+)", k)
            if m:
                i, f = int(m.group(1)), m.group(2)
                dirty.add(f)
                self._store(k, v, h.materials[f], i)
                if not dr.is_array_v(v):
                    shapes[i] = dataclasses.replace(
                        shapes[i], material=dataclasses.replace(shapes[i].material, **{f: v}))
        sc.desc = dataclasses.replace(d, shapes=tuple(shapes))
        for f in dirty:
            self._upload(f)
        sc.features = sc.derive_features()

    def _store(self, key, v, host_arr, i):
        if dr.is_array_v(v):
            self._dr[key] = v
        else:
            self._dr.pop(key, None)
            host_arr[i] = v

    def _upload(self, field):
        """Re-create one device table from the host copy, then scatter the
        Dr.Jit values of its entries into it (keeping their gradients)."""
        sc, h, t = self.scene, self.scene.host, T()
        if field in ("light_p", "light_i"):
            arr = _vec3(getattr(h, field))
            name = "position" if field == "light_p" else "intensity"
            pat = re.compile(r"scene\.lightsources\[(\d+)\]\." + name + "$")
        else:
            vec = field in MATERIAL_COLORS
            arr = _vec3(h.materials[field]) if vec else _float(h.materials[field])
            pat = re.compile(r"scene\.shapes\[(\d+)\]\.material\." + field + "$")
        for k, v in self._dr.items():
            m = pat.match(k)
            if m:
                typ = type(arr)
                v = typ(v)
                if field == "light_p":     # world -> camera-relative (in float64 for the origin)
                    v = v - _vec3([h.origin])
                dr.scatter(arr, v, t.UInt32(int(m.group(1))))
        if field in ("light_p", "light_i"):
            setattr(sc, field, arr)
        else:
            sc.mat[field] = arr


def _geometry_key(key):
    """(shape index, field) of a geometry or texture key, else None."""
    m = re.fullmatch(r"scene\.shapes\[(\d+)\]\.(\w+(?:\.\w+)?)", key)
    if m and not (m.group(2).startswith("material.") and m.group(2) != geoparams.TEXTURE):
        return int(m.group(1)), m.group(2)
    return None


def _reader():
    """The Reader of traverse() values: the loader's limits in the current
    precision, errors of file "<parameters>" with the key as the path."""
    return schema.Reader("<parameters>", double=T().double)


def traverse(scene):
    """The parameters of `scene` (a SceneParameters)."""
    return SceneParameters(scene)
