"""JSON scene file -> validated :class:`SceneDesc` (SCENE_FORMAT.md).

Every problem raises :class:`tracer.SceneError` naming the file, the JSON path
of the field and what would be valid. Unknown keys are errors too: a typo such
as ``"diffusecolour"`` would otherwise silently render the default colour; so
are duplicate keys (JSON keeps the last one silently).

Each value is checked by its rule in :mod:`tracer.schema` (the same rules
check ``traverse()`` values and ``render()`` arguments), against the
precision the scene will be rendered in (``double``): coordinates, lengths
and radiometric values each have bounds
(:func:`tracer.tolerances.validation_limits`) that keep the kernel's own
arithmetic from overflowing or underflowing. This module adds what needs
the whole file: required and unknown keys, resolving file names, and the
shape of triangles and planes. Messages quote at most a few
hundred characters of what they reject (:func:`tracer.scene.files.shorten`).
"""
import json
import math
import numbers
import os

import numpy as np

from .. import schema as S
from .. import tolerances as tol
from ..errors import SceneError
from ..schema import PATTERNS, RENDER_MODES, SHAPE_TYPES  # noqa: F401  (re-exported)
from ..schema import NonFinite as _NonFinite
from ..schema import Reader
from ..schema import cross as _cross, norm, show as _show, sub as _sub
from .desc import (CameraDesc, LightDesc, MaterialDesc, SamplingDesc,
                   SceneDesc, ShapeDesc)
from .files import file_problem, read_bounded, shorten

PROJECT_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class _Object(dict):
    """A decoded JSON object; `duplicates` lists the keys it had more than once."""
    duplicates = ()


def _object_pairs(pairs):
    d = _Object(pairs)
    if len(d) != len(pairs):
        seen, dups = set(), []
        for k, _ in pairs:
            if k in seen and k not in dups:
                dups.append(k)
            seen.add(k)
        d.duplicates = dups
    return d


def _parse_int(text):
    # int() refuses more than 4300 digits with a ValueError that has no JSON
    # path; such a literal is far outside every valid range anyway.
    if len(text) > tol.MAX_INT_DIGITS:
        return _NonFinite(shorten(text, 40))
    return int(text)


def triangle_is_degenerate_np(l1, l2, l3, area2, min_length):
    """(n,) bool from edge lengths l1 = |v1 - v0|, l2 = |v2 - v0|, l3 = |v2 - v1|
    and area2 = |e1 x e2| (twice the area): True where the triangle has
    (numerically) no area: collinear or repeated vertices (the sine of the
    angle at v0 below MIN_TRIANGLE_AREA_REL), or a size the triangle test
    cannot resolve in this precision: the longest edge below min_length, or
    twice the area below min_length^2 (the edge functions are products of
    two such lengths and t multiplies them by a third; their cube must not
    underflow). A needle of aspect 1e6 has one edge far below min_length
    and is still fine."""
    l1, l2, l3, area2 = (np.asarray(x, dtype=np.float64) for x in (l1, l2, l3, area2))
    with np.errstate(invalid="ignore", divide="ignore", under="ignore"):
        longest = np.maximum(np.maximum(l1, l2), l3)
        sine = area2 / (l1 * l2)
        return ~((longest > min_length) & (area2 > min_length * min_length) & (l1 > 0) & (l2 > 0)
                 & (sine >= tol.MIN_TRIANGLE_AREA_REL))


def triangle_is_degenerate(v0, v1, v2, min_length=0.0):
    """True if one triangle is degenerate (see triangle_is_degenerate_np)."""
    e1, e2 = _sub(v1, v0), _sub(v2, v0)
    return bool(triangle_is_degenerate_np(norm(e1), norm(e2), norm(_sub(v2, v1)),
                                          norm(_cross(e1, e2)), min_length))


def resolve_path(rel, scene_dir, root=PROJECT_ROOT):
    """A path from a scene file: absolute as is; relative against the scene
    file's folder first, then the project root. Only regular files count
    (symlinks followed). Returns (found or None, [(candidate, reason why not
    usable), ...] of the candidates tried)."""
    if os.path.isabs(rel):
        cands = [rel]
    else:
        cands = [os.path.normpath(os.path.join(scene_dir, rel)), os.path.normpath(os.path.join(root, rel))]
    tried = []
    for p in cands:
        why = file_problem(p)
        if why is None:
            return p, tried
        tried.append((p, why))
    return None, tried


def _not_found(r, path, what, tried):
    missing = all(why.startswith("no such file") for _, why in tried)
    listed = "; ".join(f"{shorten(p)} ({why})" for p, why in tried)
    r.fail(path, f"{what} file {'not found' if missing else 'not usable'}: tried {listed}")


def _check(r, d, path, k, default=None):
    """d[k] (or `default` where absent) checked by the schema's rule for `k`."""
    return S.check(r, _key(path, k), d[k] if k in d else default)


def _key(path, k):
    return f"{path}.{k}" if path else k


MATERIAL_KEYS = ("ka", "kd", "ks", "specularexponent", "diffusecolor", "specularcolor",
                 "isreflective", "reflectivity", "isrefractive", "refractiveindex", "texture")


def _material(r, m, path, scene_dir):
    r.obj(m, path)
    r.keys(m, path, MATERIAL_KEYS)
    d = MaterialDesc()
    kw = {k: _check(r, m, path, k) for k in MATERIAL_KEYS if k in m and k != "texture"}
    if "texture" in m:
        rel = _check(r, m, path, "texture")
        found, tried = resolve_path(rel, scene_dir)
        if found is None:
            _not_found(r, f"{path}.texture", "texture", tried)
        kw["texture"] = found
    return MaterialDesc(**{**d.__dict__, **kw})


def parse_shape(r, s, path, scene_dir):
    r.obj(s, path)
    if "type" not in s:
        r.fail(f"{path}.type", f"missing required key; expected one of {', '.join(SHAPE_TYPES)}")
    typ = S.check(r, f"{path}.type", s["type"], name="shapes.type")
    geo = {"sphere": ("center", "radius"),
           "cylinder": ("center", "axis", "radius", "height"),
           "triangle": ("v0", "v1", "v2"),
           "plane": ("v0", "v1", "v2", "v3"),
           "trianglemesh": ("file",)}[typ]
    optional = {"triangle": ("uv0", "uv1", "uv2"), "trianglemesh": ("transform",)}.get(typ, ())
    # (a shape without "material" takes every material default, as one with
    # "material": {} does)
    r.keys(s, path, ("type", "name", "material") + geo + optional, required=geo)
    p = {k: _check(r, s, path, k) for k in geo if k != "file"}
    if typ in ("triangle", "plane"):
        tris = [("v0", "v1", "v2")] if typ == "triangle" else [("v0", "v1", "v2"), ("v0", "v2", "v3")]
        for t in tris:
            if triangle_is_degenerate(*(p[k] for k in t), min_length=r.lim.min_length):
                r.fail(path, f"degenerate {typ}: vertices {', '.join(t)} are collinear or repeated "
                             f"(or smaller than the {r.lim.name} limit: longest edge "
                             f"{r.lim.min_length:g}, area {r.lim.min_length ** 2 / 2:g})")
        if typ == "plane":
            nrm = _cross(_sub(p["v1"], p["v0"]), _sub(p["v2"], p["v0"]))
            size = max(norm(_sub(p[k], p["v0"])) for k in ("v1", "v2", "v3"))
            dist = abs(sum(a * b for a, b in zip(nrm, _sub(p["v3"], p["v0"])))) / norm(nrm)
            if dist > tol.PLANE_COPLANAR_REL * size:
                r.fail(f"{path}.v3", f"plane vertices are not coplanar (v3 is {dist:.3g} off "
                                     f"the plane of v0, v1, v2)")
            n2 = _cross(_sub(p["v2"], p["v0"]), _sub(p["v3"], p["v0"]))
            if sum(a * b for a, b in zip(nrm, n2)) <= 0:
                r.fail(path, "plane vertices must go around the quad (v0, v1, v2, v3 "
                             "counter-clockwise seen from the front); this quad folds over")
        if typ == "triangle":
            for k, dflt in (("uv0", (0.0, 0.0)), ("uv1", (1.0, 0.0)), ("uv2", (0.0, 1.0))):
                p[k] = _check(r, s, path, k) if k in s else dflt
    elif typ == "trianglemesh":
        rel = _check(r, s, path, "file")
        found, tried = resolve_path(rel, scene_dir)
        if found is None:
            _not_found(r, f"{path}.file", "mesh", tried)
        p["file"] = found
        p["transform"] = _transform(r, s.get("transform", {}), f"{path}.transform")
    mat = _material(r, s.get("material", {}), f"{path}.material", scene_dir)
    name = _check(r, s, path, "name") if "name" in s else None
    return ShapeDesc(type=typ, params=p, material=mat, path=path, name=name)


def _transform(r, t, path):
    r.obj(t, path)
    r.keys(t, path, ("scale", "rotate", "translate"))
    # (the mesh's extent after the transform is checked against the length
    # limit when it is loaded)
    return {k: _check(r, t, path, k, dflt) for k, dflt in
            (("scale", 1.0), ("rotate", (0.0, 0.0, 0.0)), ("translate", (0.0, 0.0, 0.0)))}


def _camera(r, c):
    path = "camera"
    r.obj(c, path)
    req = ("width", "height", "position", "lookAt", "upVector", "fov")
    r.keys(c, path, ("type", "exposure", "aperture", "focusdistance") + req, required=req)
    typ = _check(r, c, path, "type", "pinhole")
    w, h = _check(r, c, path, "width"), _check(r, c, path, "height")
    if w * h > tol.MAX_PIXELS:
        r.fail("camera.width", f"{w}x{h} pixels is more than the {tol.MAX_PIXELS} tracer accepts")
    need = tol.render_bytes(w, h, r.double)
    if need > tol.MAX_RENDER_BYTES:
        r.fail("camera.width", f"a {w}x{h} image needs about {need / 2**30:.1f} GiB to render "
                               f"({r.lim.name}: accumulation buffer, output and one pass), more than "
                               f"the {tol.MAX_RENDER_BYTES / 2**30:g} GiB tracer allows; render it smaller")
    pos, look = _check(r, c, path, "position"), _check(r, c, path, "lookAt")
    up = _check(r, c, path, "upVector")      # unit
    fwd = S.check_view(r, pos, look, up)
    kw = dict(type=typ, width=w, height=h, position=pos, look_at=look, up=up,
              fov=_check(r, c, path, "fov"))
    if "exposure" in c:
        kw["exposure"] = _check(r, c, path, "exposure")
    if typ == "thinlens":
        kw["aperture"] = _check(r, c, path, "aperture", 0.0)
        kw["focus_distance"] = _check(r, c, path, "focusdistance", norm(fwd))
    else:
        for k in ("aperture", "focusdistance"):
            if k in c:
                r.fail(f"camera.{k}", 'only valid with "type": "thinlens"')
    return CameraDesc(**kw)


def _sampling(r, s):
    path = "sampling"
    r.obj(s, path)
    r.keys(s, path, ("spp", "pattern", "seed", "pixeljitter"))
    spp = _check(r, s, path, "spp", 1)
    pattern = _check(r, s, path, "pattern", "center" if spp == 1 else "stratified")
    S.check_pattern(r, pattern, spp, "sampling.spp")
    seed = _check(r, s, path, "seed", 0)
    jitter = _check(r, s, path, "pixeljitter", True)
    return SamplingDesc(spp=spp, pattern=pattern, seed=seed, pixel_jitter=jitter)


def parse_scene_dict(data, file="<dict>", scene_dir=None, double=False):
    """Validate an already-decoded scene (a dict as json.load returns it) for
    rendering in float64 (`double`) or float32."""
    r = Reader(file, double)
    scene_dir = scene_dir or os.getcwd()
    r.obj(data, "")
    r.keys(data, "", ("nbounces", "rendermode", "camera", "scene", "sampling"),
           required=("camera", "scene"))
    nb = _check(r, data, "", "nbounces", 8)
    mode = _check(r, data, "", "rendermode", "phong")
    cam = _camera(r, data["camera"])
    samp = _sampling(r, data.get("sampling", {}))
    sc = r.obj(data["scene"], "scene")
    r.keys(sc, "scene", ("backgroundcolor", "lightsources", "shapes"))
    bg = _check(r, sc, "scene", "backgroundcolor", [0.0, 0.0, 0.0])
    lights_js = sc.get("lightsources", [])
    if not isinstance(lights_js, list):
        r.fail("scene.lightsources", f"expected a list, got {_show(lights_js)}")
    lights = []
    for i, l in enumerate(lights_js):
        p = f"scene.lightsources[{i}]"
        r.obj(l, p)
        r.keys(l, p, ("type", "name", "position", "intensity"), required=("position", "intensity"))
        _check(r, l, p, "type", "pointlight")
        lights.append(LightDesc(position=_check(r, l, p, "position"),
                                intensity=_check(r, l, p, "intensity"),
                                name=_check(r, l, p, "name") if "name" in l else None))
    shapes_js = sc.get("shapes", [])
    if not isinstance(shapes_js, list):
        r.fail("scene.shapes", f"expected a list, got {_show(shapes_js)}")
    shapes = tuple(parse_shape(r, s, f"scene.shapes[{i}]", scene_dir) for i, s in enumerate(shapes_js))
    _unique_names(r, lights, "scene.lightsources", "light")
    _unique_names(r, shapes, "scene.shapes", "shape")
    return SceneDesc(file=str(file), nbounces=nb, rendermode=mode, camera=cam, sampling=samp,
                     background=bg, lights=tuple(lights), shapes=shapes)


def _unique_names(r, items, path, what):
    """Each "name" once among the shapes (or the lights): traverse() keys use them."""
    seen = {}
    for i, x in enumerate(items):
        if x.name is None:
            continue
        if x.name in seen:
            r.fail(f"{path}[{i}].name", f"{x.name!r} is already the name of {path}[{seen[x.name]}]; "
                                        f"{what} names must be unique")
        seen[x.name] = i


def keep_aspect(file_width, file_height, width=None, height=None):
    """(width, height): the ones given, and for one given alone the other by
    the file's aspect (a width alone must not keep the file's height: the
    view would be cropped, load_scene(p, width=32) of a 1200x800 scene was
    32x800); the file's where neither is given. A value that is not a
    positive number is left as it is (validation reports it; numpy's
    integers and integral floats pass it, as they pass validation)."""
    pos = lambda v: isinstance(v, numbers.Real) and not isinstance(v, bool) and \
        math.isfinite(v) and v > 0
    if pos(file_width) and pos(file_height):
        if height is None and pos(width):
            height = max(1, round(file_height * width / file_width))
        elif width is None and pos(height):
            width = max(1, round(file_width * height / file_height))
    return (file_width if width is None else width), (file_height if height is None else height)


def apply_overrides(data, overrides, file):
    """Put width/height/rendermode/nbounces overrides into a decoded scene dict
    (a width or height alone keeps the file's aspect: :func:`keep_aspect`)."""
    allowed = {"width": ("camera", "width"), "height": ("camera", "height"),
               "rendermode": (None, "rendermode"), "nbounces": (None, "nbounces")}
    for k in overrides:
        if k not in allowed:
            raise TypeError(f"unknown scene override {k!r}; valid: {', '.join(allowed)}")
    overrides = dict(overrides)
    cam = data.get("camera")
    if isinstance(cam, dict) and ("width" in overrides) != ("height" in overrides):
        overrides["width"], overrides["height"] = keep_aspect(
            cam.get("width"), cam.get("height"), overrides.get("width"), overrides.get("height"))
    for k, v in overrides.items():
        sect, key = allowed[k]
        if sect is None:
            data[key] = v
        elif isinstance(data.get(sect), dict):
            data[sect][key] = v
    return data


def decode_json(text):
    """json.loads as the parser needs it: NaN/Infinity and integer literals of
    more than MAX_INT_DIGITS digits kept for validation to report, objects as
    _Object (which remembers duplicate keys)."""
    return json.loads(text, parse_constant=_NonFinite, parse_int=_parse_int,
                      object_pairs_hook=_object_pairs)


def parse_scene_file(path, overrides=None, double=False):
    """Read and validate a scene file (a regular file of at most
    MAX_SCENE_BYTES) for float64 (`double`) or float32. Raises SceneError on
    any problem."""
    path = os.fspath(path)
    raw, why = read_bounded(path, tol.MAX_SCENE_BYTES, "scene file")
    if raw is None:
        raise SceneError(shorten(path), "", f"cannot read scene file: {why}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(path, "", f"not UTF-8 text (byte {e.start})") from None
    try:
        data = decode_json(text)
    except json.JSONDecodeError as e:
        raise SceneError(path, "", f"invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise SceneError(path, "", "invalid JSON: nested too deeply") from None
    if overrides and isinstance(data, dict):
        apply_overrides(data, overrides, path)
    return parse_scene_dict(data, file=path, scene_dir=os.path.dirname(os.path.abspath(path)),
                            double=double)
