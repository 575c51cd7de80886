"""Scene parameters for sweeps and derivatives, in the spirit of mi.traverse.

    params = tracer.traverse(scene)
    params["scene.lightsources[0].intensity"] = [1.0, 0.9, 0.8]
    params["scene.shapes[0].material.diffusecolor"] = tracer.T().Array3f(0.2, 0.4, 0.8)
    params.update()          # values reach the device; the next render re-uses the kernel

Keys are the JSON paths of the scene file. Plain numbers and lists are
validated like the scene file; Dr.Jit arrays (e.g. with gradients enabled)
are scattered into the device tables so derivatives flow into the render.
Camera values take Dr.Jit values too (position, lookAt, upVector, fov, a thin
lens's aperture and focusdistance); exposure is a plain number (tracer.gradients
says why).
Geometry (sphere centre and radius, cylinder, triangle and plane vertices,
a mesh's transform) and textures are parameters too
(:mod:`tracer.scene.geoparams`): the BVH is refit on the host and the tables
uploaded again, so the kernel stays the same.
A change that needs code the kernel lacks (say, making a material
refractive in a scene without glass) updates ``scene.features`` and so
compiles a new kernel on the next render.

Shapes and lights with a ``"name"`` in the scene file have alias keys:
``params["shapes.floor.material.kd"]`` is ``scene.shapes[i].material.kd``
of the shape named "floor", ``params["lights.key.intensity"]`` that of a
light; both spellings work wherever a key is taken. ``print(params)``
shows every key with its type, value and the integrators that
differentiate it (:meth:`SceneParameters.differentiable`).
"""
import dataclasses
import numbers
import os
import re
import types

import drjit as dr
import numpy as np

from . import schema
from .errors import SceneError
from .diff import gradients
from .scene import geoparams
from .scene.build import MATERIAL_COLORS, MATERIAL_FLAGS, MATERIAL_SCALARS
from .scene.upload import TexelLookup, float_array, vec3_array
from .types import T



VALUE_CHARS = 36     # the value column of print(params) is cut to this many characters


class SceneParameters:
    """The parameters of a scene (``tracer.traverse``): a mapping from keys
    (the scene file's JSON paths, or a named shape's or light's alias) to
    current values. Set values, then :meth:`update` to apply them."""

    def __init__(self, scene):
        scene.check_variant("tracer.traverse")
        self.scene = scene
        self._pending = {}
        d = scene.desc
        keys = ["camera.position", "camera.lookAt", "camera.upVector", "camera.fov",
                "camera.exposure"] + \
            (["camera.aperture", "camera.focusdistance"] if d.camera.type == "thinlens" else []) + \
            ["scene.backgroundcolor"]
        for i in range(len(d.lights)):
            keys += [f"scene.lightsources[{i}].position", f"scene.lightsources[{i}].intensity"]
        for i in range(len(d.shapes)):
            keys += [f"scene.shapes[{i}].material.{k}"
                     for k in MATERIAL_SCALARS + MATERIAL_COLORS + MATERIAL_FLAGS]
        keys += geoparams.keys(d) + geoparams.texture_keys(d)
        self._keys = keys
        self._key_set = set(keys)
        # aliases: "shapes.<name>" -> "scene.shapes[i]", "lights.<name>" -> "scene.lightsources[i]"
        self._names = {"shapes": {s.name: i for i, s in enumerate(d.shapes) if s.name},
                       "lights": {l.name: i for i, l in enumerate(d.lights) if l.name}}
        self.last_update = {}    # what the last update did to the BVH: {"bvh": "refit", "seconds": s}
        # key -> Dr.Jit value last set (kept for AD), held by the scene, so
        # that every traverse() of it sees them (detach() drops them)
        held = scene.__dict__.setdefault("_ad_params", types.SimpleNamespace(values={}))
        self._dr = held.values

    # --- the mapping ---

    def keys(self, names=False):
        """The canonical keys (``scene.shapes[i]...``), in a fixed order;
        names=True gives a named shape's or light's keys by its alias
        (``shapes.floor.material.kd``), the same values in the same order."""
        if not names:
            return list(self._keys)
        by = {("shapes", i): n for n, i in self._names["shapes"].items()}
        by.update({("lights", i): n for n, i in self._names["lights"].items()})

        def alias(k):
            m = re.fullmatch(r"scene\.(shapes|lightsources)\[(\d+)\]\.(.+)", k)
            if not m:
                return k
            kind = "shapes" if m.group(1) == "shapes" else "lights"
            n = by.get((kind, int(m.group(2))))
            return k if n is None else f"{kind}.{n}.{m.group(3)}"
        return [alias(k) for k in self._keys]

    def values(self):
        return [self[k] for k in self._keys]

    def items(self):
        return [(k, self[k]) for k in self._keys]

    def __len__(self):
        return len(self._keys)

    def __contains__(self, key):
        try:
            self.canonical(key)
        except KeyError:
            return False
        return True

    def __iter__(self):
        return iter(self._keys)

    def canonical(self, key):
        """The canonical key of `key` (a canonical key, or an alias
        ``shapes.<name>.…`` / ``lights.<name>.…``); KeyError naming what
        is unknown (and the names there are) otherwise."""
        if not isinstance(key, str):
            raise KeyError(f"scene parameter keys are strings, got {type(key).__name__} {key!r}")
        m = re.fullmatch(r"(shapes|lights)\.([^.\[\]]+)\.(.+)", key)
        if m:
            kind, name, rest = m.groups()
            names = self._names[kind]
            what = "shape" if kind == "shapes" else "light"
            if name not in names:
                listed = ", ".join(names) if names else \
                    f"none (a {what} gets one from its 'name' key in the scene file)"
                hint = f"; by index: scene.{'shapes' if kind == 'shapes' else 'lightsources'}" \
                       f"[{name}].{rest}" if name.isdigit() else ""
                raise KeyError(f"unknown {what} name {name!r} in {key!r}; the {what}s' names: "
                               f"{listed}{hint}")
            key = (f"scene.shapes[{names[name]}]." if kind == "shapes" else
                   f"scene.lightsources[{names[name]}].") + rest
        self._check_key(key)
        return key

    def _check_key(self, key):
        if key not in self._key_set:
            near = [k for k in self._keys if k.split(".")[-1] == key.split(".")[-1]][:3]
            raise KeyError(f"unknown scene parameter {key!r}" +
                           (f"; similar: {', '.join(near)}" if near else ""))
        return key

    def __getitem__(self, key):
        key = self.canonical(key)
        if key in self._pending:
            return self._pending[key]
        if key in self._dr:
            return self._dr[key]
        h = self.scene.host
        d = self.scene.desc
        c = self.scene.camera
        cam = {"camera.position": c.position_h, "camera.lookAt": c.look_at_h,
               "camera.upVector": c.up_h, "camera.fov": c.fov_h, "camera.exposure": c.exposure_h,
               "camera.aperture": c.aperture_h, "camera.focusdistance": c.focus_distance_h}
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
                return tuple(float(x) for x in h.light_p[int(m.group(1))] + h.origin)
            return tuple(float(x) for x in h.light_i[int(m.group(1))])
        m = re.fullmatch(r"scene\.shapes\[(\d+)\]\.material\.(\w+)", key)
        v = h.materials[m.group(2)][int(m.group(1))]
        return tuple(float(x) for x in v) if np.ndim(v) else \
            (bool(v) if m.group(2) in MATERIAL_FLAGS else float(v))

    def __setitem__(self, key, value):
        self._pending[self.canonical(key)] = value

    # --- what a person reads ---

    def differentiable(self, key):
        """{integrator: "yes" | "interior" | "silhouettes" | "shadows" | "refracted edges"}
        for the integrators that differentiate `key` (tracer.gradients.SUPPORT:
        "interior" is the derivative of the shading inside surfaces, without
        silhouettes and edges; "silhouettes" adds the edges the camera sees
        directly and in mirrors or through glass, "shadows" the shadow
        boundaries on the surfaces it sees directly, "refracted edges" the
        edges seen through glass); {} where no integrator does (the camera,
        the flags, cylinder values, a mesh's scale and rotation, uvs)."""
        key = self.canonical(key)
        g = _geometry_key(key)
        typ = self.scene.desc.shapes[g[0]].type if g else None
        st = gradients.SUPPORT[gradients.kind_of(key, typ)]
        return {k: v for k, v in st.items() if not v.startswith("no")}

    def _type_name(self, key):
        g = _geometry_key(key)
        if g and g[1] == geoparams.TEXTURE:
            return "texture"
        rule = schema.RULES[schema.rule_name(key)]
        return {"vector": f"vec{rule.n}", "number": "float", "integer": "int", "boolean": "bool",
                "direction": "unit vec3", "scale": "scale"}.get(rule.type, rule.type)

    def __str__(self):
        rows = [("key", "type", "value", "differentiable")]
        for k in self._keys:
            d = self.differentiable(k)
            diff = ", ".join(x if st == "yes" else f"{x} ({st})" for x, st in d.items()) or "-"
            rows.append((k, self._type_name(k), _short(self[k]), diff))
        w = [max(len(r[c]) for r in rows) for c in range(3)]
        lines = [f"{r[0]:<{w[0]}}  {r[1]:<{w[1]}}  {r[2]:<{w[2]}}  {r[3]}".rstrip() for r in rows]
        lines.insert(1, "  ".join("-" * x for x in w + [len("differentiable")]))
        names = [f"shapes.{n} = scene.shapes[{i}]" for n, i in self._names["shapes"].items()] + \
                [f"lights.{n} = scene.lightsources[{i}]" for n, i in self._names["lights"].items()]
        head = f"{len(self)} parameters of {self.scene.desc.file}"
        if self._pending:
            head += f" ({len(self._pending)} set, not yet applied: call update())"
        out = [head] + (["names: " + ", ".join(names)] if names else []) + lines
        return "\n".join(out)

    def __repr__(self):
        return f"SceneParameters({self.scene.desc.file!r}: {len(self)} parameters)"

    # --- applying values ---

    def _validate(self, key, value):
        """Plain values -> Python floats/tuples, checked by the scene file's
        rule for the key's last name (tracer.schema) with the loader's
        limits. Dr.Jit values pass through once checked to be one value
        (width 1) that converts to the key's device type."""
        if not dr.is_array_v(value):
            return schema.check(_reader(), key, value)
        if key == "camera.exposure":
            from .diff.gradients import EXPOSURE
            raise SceneError(_reader().file, key, "takes a plain number, not a Dr.Jit array: " +
                             EXPOSURE[4:])
        field = key.rsplit(".", 1)[1]
        if field in MATERIAL_FLAGS:
            raise SceneError(_reader().file, key, f"{field} takes true or false, not a Dr.Jit "
                                                 f"array (it selects the code compiled)")
        if dr.width(value) != 1:
            raise SceneError(_reader().file, key, f"expected one value (a width-1 Dr.Jit array), "
                                                 f"got width {dr.width(value)}")
        vec = key == "scene.backgroundcolor" or "lightsources" in key or \
            field in MATERIAL_COLORS + ("position", "lookAt", "upVector")
        typ = T().Array3f if vec else T().Float
        try:
            typ(value)
        except (TypeError, RuntimeError) as e:
            raise SceneError(_reader().file, key, f"expected a Dr.Jit value convertible to "
                                                 f"{typ.__name__}, got {type(value).__name__} "
                                                 f"({e})") from None
        return value

    def detach(self):
        """Replace every Dr.Jit value set on the scene (a fit's, an
        optimizer's) by its plain value: the scene then carries no
        gradients, renders with any integrator, compiles its plain kernels,
        and shows the same image. Returns self."""
        for k, v in list(self._dr.items()):
            if k.endswith("." + geoparams.TEXTURE):
                self[k] = np.asarray(dr.detach(v).numpy(), dtype=np.float32)
            else:
                self[k] = geoparams.plain_value(k, v)
        self.update()
        return self

    def update(self, values=None, rebuild_bvh=False):
        """Apply the values set since the last update, all or nothing: every
        value is checked first (SceneError naming the key on a bad one), and
        then all are applied. After a rejected update every parameter keeps
        its value and nothing stays pending (set the values again).

        values : a mapping {key: value} set first, e.g. a tracer.opt optimizer
        (``params.update(opt)``); KeyError naming an unknown key, before any is set.

        rebuild_bvh : after a geometry change, build the BVH anew instead of
        refitting its boxes (the default; refit keeps the tree, which gets
        slower, never wrong, as shapes move far from where it was built;
        ``last_update`` says which was done and how long it took)."""
        values = dict((values or {}).items())
        for k in values:
            self.canonical(k)             # (an alias is a key too: "lights.key.intensity")
        for k, v in values.items():
            self[k] = v
        sc = self.scene
        sc.check_variant("tracer.SceneParameters.update")
        pending, self._pending = self._pending, {}     # also when a value is rejected
        plan = self._check_all(pending)
        self._apply(plan, rebuild_bvh)

    def _check_all(self, pending):
        """Every pending value checked and converted, nothing changed: a dict
        of what _apply needs. Raises SceneError naming the key."""
        sc = self.scene
        geo = {_geometry_key(k): v for k, v in pending.items() if _geometry_key(k)}
        tex = {i: v for (i, f), v in geo.items() if f == geoparams.TEXTURE}
        geo = {k: v for k, v in geo.items() if k[1] != geoparams.TEXTURE}
        vals = {k: self._validate(k, v) for k, v in pending.items() if not _geometry_key(k)}
        shapes = geoparams.new_shapes(sc, geo)
        rows = geoparams.new_rows(sc, shapes) if shapes else {}
        tex = {i: (geoparams.load_texture_value(f"scene.shapes[{i}].{geoparams.TEXTURE}", v), v)
               for i, v in tex.items()}
        camera = None
        if any(k.startswith("camera.") for k in vals):
            c = sc.camera
            # a Dr.Jit value's own (detached) value is checked like a plain one
            cam = {k: (geoparams.plain_value(k, v) if dr.is_array_v(v) else v)
                   for k, v in vals.items() if k.startswith("camera.")}
            for k, v in cam.items():
                if dr.is_array_v(vals[k]):
                    schema.check(_reader(), k, v)
            get = cam.get
            camera = (get("camera.position", c.position_h), get("camera.lookAt", c.look_at_h),
                      get("camera.upVector", c.up_h), get("camera.fov", c.fov_h),
                      get("camera.exposure", c.exposure_h), get("camera.aperture", c.aperture_h),
                      get("camera.focusdistance", c.focus_distance_h))
            schema.check_view(_reader(), *camera[:3])
        return {"geo": geo, "shapes": shapes, "rows": rows, "tex": tex, "vals": vals,
                "camera": camera}

    def _apply(self, plan, rebuild_bvh):
        sc = self.scene
        geo, shapes, tex, vals = plan["geo"], plan["shapes"], plan["tex"], plan["vals"]
        if shapes:
            self.last_update = geoparams.apply(sc, shapes, rebuild=rebuild_bvh, rows=plan["rows"])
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
        if plan["camera"] is not None:
            for k, v in vals.items():
                if k.startswith("camera."):
                    self._store_dr(k, v)
            sc.camera.set(*plan["camera"])
            sc.camera.attach({k.split(".", 1)[1]: v for k, v in self._dr.items()
                              if k.startswith("camera.")})
            if d.camera.type == "thinlens":
                # (features.lens follows: a scene loaded at aperture 0 compiled
                # the pinhole, which ignored a later aperture and its derivative)
                d = dataclasses.replace(d, camera=dataclasses.replace(
                    d.camera, aperture=sc.camera.aperture_h,
                    focus_distance=sc.camera.focus_distance_h))
        shapes = list(d.shapes)
        dirty = set()
        for k, v in vals.items():
            if k.startswith("camera."):
                continue
            if k == "scene.backgroundcolor":
                # (kept like the others, so that detach() finds it)
                if self._store_dr(k, v):
                    sc.background = T().Array3f(v)
                else:
                    d = dataclasses.replace(d, background=v)
                    sc.background = vec3_array([v])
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
        if not self._store_dr(key, v):
            host_arr[i] = v

    def _store_dr(self, key, v):
        """Keep a Dr.Jit value of `key` (True), or drop the one kept (False)."""
        if dr.is_array_v(v):
            self._dr[key] = v
            return True
        self._dr.pop(key, None)
        return False

    def _upload(self, field):
        """Re-create one device table from the host copy, then scatter the
        Dr.Jit values of its entries into it (keeping their gradients)."""
        sc, h, t = self.scene, self.scene.host, T()
        if field in ("light_p", "light_i"):
            arr = vec3_array(getattr(h, field))
            name = "position" if field == "light_p" else "intensity"
            pat = re.compile(r"scene\.lightsources\[(\d+)\]\." + name + "$")
        else:
            vec = field in MATERIAL_COLORS
            arr = vec3_array(h.materials[field]) if vec else float_array(h.materials[field])
            pat = re.compile(r"scene\.shapes\[(\d+)\]\.material\." + field + "$")
        for k, v in self._dr.items():
            m = pat.match(k)
            if m:
                v = relative_value(sc, k, type(arr)(v))     # (a light's position: camera-relative)
                dr.scatter(arr, v, t.UInt32(int(m.group(1))))
        if field in ("light_p", "light_i"):
            setattr(sc, field, arr)
            if field == "light_p":     # (where none came from a Dr.Jit value: edges.light_positions)
                sc.light_p_on_host = not any(pat.match(k) for k in self._dr)
        else:
            sc.mat[field] = arr


def _short(v):
    """A value as print(params) shows it, at most VALUE_CHARS characters."""
    if v is None:
        s = "none"
    elif dr.is_array_v(v):
        a = np.asarray(dr.detach(v).numpy(), dtype=np.float64).reshape(-1)
        grad = ", grad" if dr.grad_enabled(v) else ""
        s = f"{_short(tuple(a) if len(a) > 1 else float(a[0]))} ({type(v).__name__}{grad})" \
            if a.size <= 4 else f"{type(v).__name__} of shape {tuple(getattr(v, 'shape', a.shape))}{grad}"
    elif isinstance(v, np.ndarray) and v.ndim == 3:
        s = f"{v.shape[1]}x{v.shape[0]} image"
    elif isinstance(v, (str, os.PathLike)):
        s = os.path.basename(os.fspath(v))
    elif isinstance(v, (bool, np.bool_)):
        s = "true" if v else "false"
    elif isinstance(v, (tuple, list, np.ndarray)):
        s = "[" + ", ".join(_short(x) for x in v) + "]"
    elif isinstance(v, numbers.Real):
        s = f"{float(v):.4g}"
    else:
        s = schema.show(v)
    return s if len(s) <= VALUE_CHARS else s[:VALUE_CHARS - 3] + "..."


def _geometry_key(key):
    """(shape index, field) of a geometry or texture key, else None."""
    m = re.fullmatch(r"scene\.shapes\[(\d+)\]\.(\w+(?:\.\w+)?)", key)
    if m and not (m.group(2).startswith("material.") and m.group(2) != geoparams.TEXTURE):
        return int(m.group(1)), m.group(2)
    return None


# Values a recorded gradient step (tracer.opt.Fit) puts into the device
# tables inside its recording: those whose derivative is the shading's alone
# (no edge term: edges are sampled on the host), and textures (looked up by
# gathers from the values, tracer.scene.upload.TexelLookup: a recording
# cannot build a Texture2f).
_RECORDED_MATERIAL = MATERIAL_COLORS + tuple(f for f in MATERIAL_SCALARS if f != "refractiveindex")


def recorded_attach(keys):
    """(attach, reason): attach(sc, values) puts each key's Dr.Jit value
    (``values[key]``, gradients enabled) into scene `sc`'s device tables
    with device operations only (a select per table entry), as
    ``update()`` would with that value (a light's position relative to the
    scene's origin, as the device holds it: :func:`relative_value`); or
    (None, why not) for the first key a recording cannot take. keys :
    canonical keys."""
    where = {}
    for k in keys:
        if k == "scene.backgroundcolor":
            where[k] = ("background", None)
            continue
        m = re.fullmatch(r"scene\.lightsources\[(\d+)\]\.(intensity|position)", k)
        if m:
            # (a position's shadow boundaries: tracer.opt.Fit adds their
            # edge term outside the recording, recorded_edge_keys)
            where[k] = ("light_i" if m.group(2) == "intensity" else "light_p", int(m.group(1)))
            continue
        m = re.fullmatch(r"scene\.shapes\[(\d+)\]\.material\.(\w+)", k)
        if m and m.group(2) in _RECORDED_MATERIAL:
            where[k] = (m.group(2), int(m.group(1)))
            continue
        if m and m.group(2) == geoparams.TEXTURE.split(".")[-1]:
            where[k] = ("texture", int(m.group(1)))
            continue
        return None, (f"{k}: its derivative has edge terms, whose edges are sampled on the "
                      f"host, which a recording cannot do")

    def attach(sc, values):
        t = T()
        for k, (field, i) in where.items():
            if field == "background":
                sc.background = t.Array3f(values[k])
                continue
            if field == "texture":        # the shape's slot (update() bound one)
                slot = int(sc.host.materials["texture"][i])
                sc.textures = list(sc.textures)
                sc.textures[slot] = TexelLookup(values[k])
                continue
            table = getattr(sc, field) if field in ("light_i", "light_p") else sc.mat[field]
            new = dr.select(dr.arange(t.UInt32, dr.width(table)) == i, type(table)(values[k]),
                            table)
            if field in ("light_i", "light_p"):
                setattr(sc, field, new)
            else:
                sc.mat[field] = new
    return attach, None


_LIGHT_POSITION = re.compile(r"scene\.lightsources\[\d+\]\.position")


def relative_value(scene, key, v):
    """A Dr.Jit value of canonical `key` as the device tables hold it: a
    light's position less the scene's origin (update() and a recording's
    attach both take it so), any other as it is."""
    return v - vec3_array([scene.host.origin]) if _LIGHT_POSITION.fullmatch(key) else v


def recorded_edge_keys(keys):
    """The canonical keys among `keys` that recorded_attach takes but whose
    derivative has an edge term besides the shading's (a light's position:
    its shadow boundaries), which tracer.opt.Fit adds outside the recording."""
    return [k for k in keys if _LIGHT_POSITION.fullmatch(k)]


def _reader():
    """The Reader of traverse() values: the loader's limits in the current
    precision, errors of file "<parameters>" with the key as the path."""
    return schema.Reader("<parameters>", double=T().double)


def traverse(scene):
    """The parameters of `scene` (a SceneParameters)."""
    return SceneParameters(scene)
