"""JSON scene file -> validated :class:`SceneDesc` (SCENE_FORMAT.md).

Every problem raises :class:`tracer.SceneError` naming the file, the JSON path
of the field and what would be valid. Unknown keys are errors too: a typo such
as ``"diffusecolour"`` would otherwise silently render the default colour; so
are duplicate keys (JSON keeps the last one silently).

Numbers are checked against the precision the scene will be rendered in
(``double``): coordinates, lengths and radiometric values each have bounds
(:func:`tracer.tolerances.validation_limits`) that keep the kernel's own
arithmetic from overflowing or underflowing. Messages quote at most a few
hundred characters of what they reject (:func:`tracer.scene.files.shorten`).
"""
import json
import math
import os

import numpy as np

from .. import tolerances as tol
from ..errors import SceneError
from .desc import (CameraDesc, LightDesc, MaterialDesc, SamplingDesc,
                   SceneDesc, ShapeDesc)
from .files import file_problem, read_bounded, shorten

RENDER_MODES = ("binary", "phong", "physical")
SHAPE_TYPES = ("sphere", "cylinder", "triangle", "plane", "trianglemesh")
PATTERNS = ("center", "random", "stratified", "adaptive")
PROJECT_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class _NonFinite:
    """Stands for NaN/Infinity, which Python's json accepts, until validation
    reports them with their JSON path."""

    def __init__(self, text):
        self.text = text

    def __repr__(self):
        return self.text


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


SHOW_CHARS = 60      # a rejected value is quoted with at most this many characters
SHOW_DEPTH = 4       # and this many levels of nested lists/objects


def _show(v, depth=0):
    """`v` as JSON, cut short: bounded in length and in nesting (a value nested
    1000 deep would exhaust the stack of json.dumps)."""
    if isinstance(v, _NonFinite):
        return v.text
    if depth > SHOW_DEPTH and isinstance(v, (list, dict)):
        return "[...]" if isinstance(v, list) else "{...}"
    if isinstance(v, (list, dict)):
        items = (f"{_show(str(k), depth + 1)}: {_show(x, depth + 1)}" for k, x in v.items()) \
            if isinstance(v, dict) else (_show(x, depth + 1) for x in v)
        parts, n = [], 0
        for part in items:
            parts.append(part)
            n += len(part) + 2
            if n > SHOW_CHARS:
                parts.append("...")
                break
        s = ("{%s}" if isinstance(v, dict) else "[%s]") % ", ".join(parts)
    elif isinstance(v, str):
        s = json.dumps(v[:SHOW_CHARS + 1])
    elif isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10 ** tol.MAX_INT_DIGITS:
        s = f"an integer of more than {tol.MAX_INT_DIGITS} digits"
    else:
        try:
            s = json.dumps(v)
        except (TypeError, ValueError):
            s = repr(v)
    return s if len(s) <= SHOW_CHARS else s[:SHOW_CHARS - 3] + "..."


def _key(path, k):
    k = shorten(k, 100)
    return f"{path}.{k}" if path else k


class _Reader:
    """Typed accessors that raise SceneError with the JSON path."""

    def __init__(self, file, double=False):
        self.file = file
        self.double = bool(double)
        self.lim = tol.validation_limits(double)

    def fail(self, path, msg):
        raise SceneError(self.file, path, msg)

    def obj(self, v, path):
        if not isinstance(v, dict):
            self.fail(path, f"expected an object {{...}}, got {_show(v)}")
        return v

    def keys(self, d, path, allowed, required=()):
        for k in getattr(d, "duplicates", ()):
            self.fail(_key(path, k), "duplicate key (JSON would silently keep the last one)")
        for k in required:
            if k not in d:
                self.fail(_key(path, k), "missing required key")
        for k in d:
            if k not in allowed:
                self.fail(_key(path, k),
                          f"unknown key; valid keys here: {', '.join(sorted(allowed))}")

    def _limit(self, what):
        hint = "" if self.double else "; use tracer.set_variant('llvm', double=True) for larger scenes"
        return f" ({self.lim.name} {what}){hint}"

    def kind(self, v, path, kind):
        """Check the precision's bound of a kind of value: "coord" (|x| <=
        max_coord), "length" (min_length <= x <= max_coord) or "radiometric"
        (x <= max_radiometric)."""
        L = self.lim
        if kind == "coord" and abs(v) > L.max_coord:
            self.fail(path, f"expected |x| <= {L.max_coord:g}{self._limit('coordinates')}, got {_show(v)}")
        if kind == "length":
            if v > L.max_coord:
                self.fail(path, f"expected a length <= {L.max_coord:g}{self._limit('coordinates')}, "
                                f"got {_show(v)}")
            if v < L.min_length:
                self.fail(path, f"expected a length >= {L.min_length:g} ({L.name} lengths: a "
                                f"shorter one underflows when cubed), got {_show(v)}")
        if kind == "radiometric" and v > L.max_radiometric:
            self.fail(path, f"expected a value <= {L.max_radiometric:g}"
                            f"{self._limit('radiometric values')}, got {_show(v)}")
        return v

    def number(self, v, path, lo=None, hi=None, lo_open=False, hi_open=False, integer=False,
               kind=None):
        what = "an integer" if integer else "a number"
        rng = ""
        if lo is not None:
            rng += f" {'>' if lo_open else '>='} {lo:g}"
        if hi is not None:
            rng += f"{' and' if lo is not None else ''} {'<' if hi_open else '<='} {hi:g}"
        if isinstance(v, _NonFinite):
            self.fail(path, f"expected {what}{rng}, got {v.text} (only finite numbers are valid)")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(path, f"expected {what}{rng}, got {_show(v)}")
        if integer and not (isinstance(v, int) or float(v).is_integer()):
            self.fail(path, f"expected {what}{rng}, got {_show(v)}")
        try:
            finite = math.isfinite(v)
        except OverflowError:          # an int too large for a float
            finite = False
        if not finite:
            self.fail(path, f"expected a finite number{rng}, got {_show(v)}")
        bad = ((lo is not None and (v <= lo if lo_open else v < lo)) or
               (hi is not None and (v >= hi if hi_open else v > hi)))
        if bad:
            self.fail(path, f"expected {what}{rng}, got {_show(v)}")
        v = int(v) if integer else float(v)
        if not integer and not math.isfinite(v):     # an int beyond the float range
            self.fail(path, f"expected a finite number{rng}, got {_show(v)}")
        return self.kind(v, path, kind) if kind else v

    def vec(self, v, path, n=3, lo=None, kind=None):
        if not isinstance(v, list) or len(v) != n:
            self.fail(path, f"expected a list of {n} numbers, got {_show(v)}")
        return tuple(self.number(x, f"{path}[{i}]", lo=lo, kind=kind) for i, x in enumerate(v))

    def direction(self, v, path):
        """A unit vector from a non-zero 3-vector, normalised without overflow
        or underflow: scaled by its largest component first (|1e300| squared
        is inf; |1e-200| squared is 0)."""
        d = self.vec(v, path)
        u = unit(d)
        if u is None:          # any other length has a direction
            self.fail(path, f"expected a non-zero vector, got {_show(v)}")
        return u

    def boolean(self, v, path):
        # The coursework writes true/false; 0/1 are accepted as the same.
        if isinstance(v, bool):
            return v
        if isinstance(v, int) and v in (0, 1):
            return bool(v)
        self.fail(path, f"expected true or false, got {_show(v)}")

    def choice(self, v, path, choices):
        if not isinstance(v, str) or v not in choices:
            self.fail(path, f"expected one of {', '.join(map(repr, choices))}, got {_show(v)}")
        return v

    def string(self, v, path):
        if not isinstance(v, str) or not v:
            self.fail(path, f"expected a non-empty string, got {_show(v)}")
        return v


def _sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a):
    """|a| without overflow or underflow (math.hypot scales internally)."""
    return math.hypot(*a)




def unit(a):
    """a / |a| computed safely (scaled by the largest |component| first), or
    None for the zero vector."""
    m = max(abs(x) for x in a)
    if m == 0:
        return None
    s = tuple(x / m for x in a)
    n = math.sqrt(sum(x * x for x in s))     # in [1, sqrt(3)]
    return tuple(x / n for x in s)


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


def _material(r, m, path, scene_dir):
    r.obj(m, path)
    allowed = ("ka", "kd", "ks", "specularexponent", "diffusecolor", "specularcolor",
               "isreflective", "reflectivity", "isrefractive", "refractiveindex", "texture")
    r.keys(m, path, allowed)
    d = MaterialDesc()
    kw = {}
    for k in ("ka", "kd", "ks"):
        if k in m:
            kw[k] = r.number(m[k], f"{path}.{k}", lo=0, kind="radiometric")
    if "specularexponent" in m:
        kw["specularexponent"] = r.number(m["specularexponent"], f"{path}.specularexponent", lo=0, hi=1e6)
    for k in ("diffusecolor", "specularcolor"):
        if k in m:
            kw[k] = r.vec(m[k], f"{path}.{k}", lo=0, kind="radiometric")
    for k in ("isreflective", "isrefractive"):
        if k in m:
            kw[k] = r.boolean(m[k], f"{path}.{k}")
    if "reflectivity" in m:
        kw["reflectivity"] = r.number(m["reflectivity"], f"{path}.reflectivity", lo=0, hi=1)
    if "refractiveindex" in m:
        kw["refractiveindex"] = r.number(m["refractiveindex"], f"{path}.refractiveindex",
                                         lo=0, lo_open=True, hi=100)
    if "texture" in m:
        rel = r.string(m["texture"], f"{path}.texture")
        found, tried = resolve_path(rel, scene_dir)
        if found is None:
            _not_found(r, f"{path}.texture", "texture", tried)
        kw["texture"] = found
    return MaterialDesc(**{**d.__dict__, **kw})


def _shape(r, s, path, scene_dir):
    r.obj(s, path)
    if "type" not in s:
        r.fail(f"{path}.type", f"missing required key; expected one of {', '.join(SHAPE_TYPES)}")
    typ = r.choice(s["type"], f"{path}.type", SHAPE_TYPES)
    geo = {"sphere": ("center", "radius"),
           "cylinder": ("center", "axis", "radius", "height"),
           "triangle": ("v0", "v1", "v2"),
           "plane": ("v0", "v1", "v2", "v3"),
           "trianglemesh": ("file",)}[typ]
    optional = {"triangle": ("uv0", "uv1", "uv2"), "trianglemesh": ("transform",)}.get(typ, ())
    r.keys(s, path, ("type", "material") + geo + optional, required=geo + ("material",))
    p = {}
    if typ == "sphere":
        p["center"] = r.vec(s["center"], f"{path}.center", kind="coord")
        p["radius"] = r.number(s["radius"], f"{path}.radius", lo=0, lo_open=True, kind="length")
    elif typ == "cylinder":
        p["center"] = r.vec(s["center"], f"{path}.center", kind="coord")
        p["axis"] = r.direction(s["axis"], f"{path}.axis")
        p["radius"] = r.number(s["radius"], f"{path}.radius", lo=0, lo_open=True, kind="length")
        p["height"] = r.number(s["height"], f"{path}.height", lo=0, lo_open=True, kind="length")
    elif typ in ("triangle", "plane"):
        for k in geo:
            p[k] = r.vec(s[k], f"{path}.{k}", kind="coord")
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
            if dist > 1e-6 * size:
                r.fail(f"{path}.v3", f"plane vertices are not coplanar (v3 is {dist:.3g} off "
                                     f"the plane of v0, v1, v2)")
            n2 = _cross(_sub(p["v2"], p["v0"]), _sub(p["v3"], p["v0"]))
            if sum(a * b for a, b in zip(nrm, n2)) <= 0:
                r.fail(path, "plane vertices must go around the quad (v0, v1, v2, v3 "
                             "counter-clockwise seen from the front); this quad folds over")
        for k, dflt in (("uv0", (0.0, 0.0)), ("uv1", (1.0, 0.0)), ("uv2", (0.0, 1.0))):
            if typ == "triangle":
                p[k] = r.vec(s[k], f"{path}.{k}", n=2, kind="coord") if k in s else dflt
    elif typ == "trianglemesh":
        rel = r.string(s["file"], f"{path}.file")
        found, tried = resolve_path(rel, scene_dir)
        if found is None:
            _not_found(r, f"{path}.file", "mesh", tried)
        p["file"] = found
        p["transform"] = _transform(r, s.get("transform", {}), f"{path}.transform")
    mat = _material(r, s["material"], f"{path}.material", scene_dir)
    return ShapeDesc(type=typ, params=p, material=mat, path=path)


def _transform(r, t, path):
    r.obj(t, path)
    r.keys(t, path, ("scale", "rotate", "translate"))
    out = {"scale": (1.0, 1.0, 1.0), "rotate": (0.0, 0.0, 0.0), "translate": (0.0, 0.0, 0.0)}
    if "scale" in t:
        s = t["scale"]
        if isinstance(s, list):
            out["scale"] = r.vec(s, f"{path}.scale", kind="coord")
        else:
            v = r.number(s, f"{path}.scale", kind="coord")
            out["scale"] = (v, v, v)
        # (the mesh's extent after the transform is checked against the
        # length limit when it is loaded)
        if any(x == 0 for x in out["scale"]):
            r.fail(f"{path}.scale", f"scale must be non-zero, got {_show(t['scale'])}")
    if "rotate" in t:
        out["rotate"] = r.vec(t["rotate"], f"{path}.rotate", kind="coord")
    if "translate" in t:
        out["translate"] = r.vec(t["translate"], f"{path}.translate", kind="coord")
    return out


def _camera(r, c):
    path = "camera"
    r.obj(c, path)
    req = ("width", "height", "position", "lookAt", "upVector", "fov")
    r.keys(c, path, ("type", "exposure", "aperture", "focusdistance") + req, required=req)
    typ = r.choice(c.get("type", "pinhole"), "camera.type", ("pinhole", "thinlens"))
    w = r.number(c["width"], "camera.width", lo=1, hi=tol.MAX_RESOLUTION, integer=True)
    h = r.number(c["height"], "camera.height", lo=1, hi=tol.MAX_RESOLUTION, integer=True)
    if w * h > tol.MAX_PIXELS:
        r.fail("camera.width", f"{w}x{h} pixels is more than the {tol.MAX_PIXELS} tracer accepts")
    need = tol.render_bytes(w, h, r.double)
    if need > tol.MAX_RENDER_BYTES:
        r.fail("camera.width", f"a {w}x{h} image needs about {need / 2**30:.1f} GiB to render "
                               f"({r.lim.name}: accumulation buffer, output and one pass), more than "
                               f"the {tol.MAX_RENDER_BYTES / 2**30:g} GiB tracer allows; render it smaller")
    pos = r.vec(c["position"], "camera.position", kind="coord")
    look = r.vec(c["lookAt"], "camera.lookAt", kind="coord")
    fwd = _sub(look, pos)
    # The view direction must be resolvable: at least the length limit, and
    # more than the rounding of the camera's own coordinates (gamma(4)|pos|).
    if norm(fwd) < max(r.lim.min_length, tol.gamma(4, r.double) * norm(pos)):
        r.fail("camera.lookAt", "lookAt is a point to look at and must differ from camera.position "
                                f"(by at least {r.lim.min_length:g}, {r.lim.name})")
    up = r.direction(c["upVector"], "camera.upVector")      # unit
    sine = norm(_cross(unit(fwd), up))
    if sine < tol.MIN_PARALLEL_SINE:
        r.fail("camera.upVector", "upVector is parallel to the view direction (lookAt - position)")
    fov = r.number(c["fov"], "camera.fov", lo=0, hi=180, lo_open=True, hi_open=True)
    kw = dict(type=typ, width=w, height=h, position=pos, look_at=look, up=up, fov=fov)
    if "exposure" in c:
        kw["exposure"] = r.number(c["exposure"], "camera.exposure", lo=0, lo_open=True,
                                  kind="radiometric")
    if typ == "thinlens":
        kw["aperture"] = r.number(c.get("aperture", 0.0), "camera.aperture", lo=0, kind="coord")
        kw["focus_distance"] = r.number(c.get("focusdistance", norm(fwd)), "camera.focusdistance",
                                        lo=0, lo_open=True, kind="length")
    else:
        for k in ("aperture", "focusdistance"):
            if k in c:
                r.fail(f"camera.{k}", 'only valid with "type": "thinlens"')
    return CameraDesc(**kw)


def _sampling(r, s):
    r.obj(s, "sampling")
    r.keys(s, "sampling", ("spp", "pattern", "seed", "pixeljitter"))
    spp = r.number(s.get("spp", 1), "sampling.spp", lo=1, hi=65536, integer=True)
    pattern = r.choice(s.get("pattern", "center" if spp == 1 else "stratified"),
                       "sampling.pattern", PATTERNS)
    if pattern == "center" and spp != 1:
        r.fail("sampling.spp", 'pattern "center" takes exactly one sample per pixel')
    if pattern == "adaptive" and spp < 4:
        # tracer.adaptive.FIRST_SPP (not imported: this module stays free of Dr.Jit)
        r.fail("sampling.spp", 'pattern "adaptive" needs spp >= 4 (its first pass)')
    seed = r.number(s.get("seed", 0), "sampling.seed", lo=0, hi=2**32 - 1, integer=True)
    jitter = r.boolean(s.get("pixeljitter", True), "sampling.pixeljitter")
    return SamplingDesc(spp=spp, pattern=pattern, seed=seed, pixel_jitter=jitter)


def parse_scene_dict(data, file="<dict>", scene_dir=None, double=False):
    """Validate an already-decoded scene (a dict as json.load returns it) for
    rendering in float64 (`double`) or float32."""
    r = _Reader(file, double)
    scene_dir = scene_dir or os.getcwd()
    r.obj(data, "")
    r.keys(data, "", ("nbounces", "rendermode", "camera", "scene", "sampling"),
           required=("camera", "scene"))
    nb = r.number(data.get("nbounces", 8), "nbounces", lo=0, hi=tol.MAX_NBOUNCES, integer=True)
    mode = r.choice(data.get("rendermode", "phong"), "rendermode", RENDER_MODES)
    cam = _camera(r, data["camera"])
    samp = _sampling(r, data.get("sampling", {}))
    sc = r.obj(data["scene"], "scene")
    r.keys(sc, "scene", ("backgroundcolor", "lightsources", "shapes"))
    bg = r.vec(sc.get("backgroundcolor", [0.0, 0.0, 0.0]), "scene.backgroundcolor", lo=0,
               kind="radiometric")
    lights_js = sc.get("lightsources", [])
    if not isinstance(lights_js, list):
        r.fail("scene.lightsources", f"expected a list, got {_show(lights_js)}")
    lights = []
    for i, l in enumerate(lights_js):
        p = f"scene.lightsources[{i}]"
        r.obj(l, p)
        r.keys(l, p, ("type", "position", "intensity"), required=("position", "intensity"))
        r.choice(l.get("type", "pointlight"), f"{p}.type", ("pointlight",))
        lights.append(LightDesc(position=r.vec(l["position"], f"{p}.position", kind="coord"),
                                intensity=r.vec(l["intensity"], f"{p}.intensity", lo=0,
                                                kind="radiometric")))
    shapes_js = sc.get("shapes", [])
    if not isinstance(shapes_js, list):
        r.fail("scene.shapes", f"expected a list, got {_show(shapes_js)}")
    shapes = tuple(_shape(r, s, f"scene.shapes[{i}]", scene_dir) for i, s in enumerate(shapes_js))
    return SceneDesc(file=str(file), nbounces=nb, rendermode=mode, camera=cam, sampling=samp,
                     background=bg, lights=tuple(lights), shapes=shapes)


def apply_overrides(data, overrides, file):
    """Put width/height/rendermode/nbounces overrides into a decoded scene dict."""
    allowed = {"width": ("camera", "width"), "height": ("camera", "height"),
               "rendermode": (None, "rendermode"), "nbounces": (None, "nbounces")}
    for k, v in overrides.items():
        if k not in allowed:
            raise TypeError(f"unknown scene override {k!r}; valid: {', '.join(allowed)}")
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
