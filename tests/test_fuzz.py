"""Fuzzing: generated and mutated scenes (and corrupt PLY/OBJ/PNG/TIFF/EXR
files) either load and render a finite image at 8x6, or raise
tracer.SceneError naming the JSON path -- never another exception, a hang, a
crash, a NaN/Inf, a memory blow-up or a silently wrong picture.

hypothesis generates the inputs and shrinks a failure to a small one (a
hand-written random loop would report a 4 kB scene); the profile below is
derandomized, so CI runs the same examples every time. The default tier runs
a few hundred examples in well under a minute: only some accepted scenes are
rendered, at 8x6 with one sample, and the structure of the base scenes is
fixed so kernels compile once and are re-used. ``-m slow`` runs > 2000.

A hang fails loudly: each load+render runs under faulthandler's watchdog,
which dumps every thread's stack and exits the process after HANG_SECONDS.
Failures the fuzzer found are kept as ordinary regression tests in
test_parse.py, test_mesh.py, test_texture.py and at the end of this file.
"""
import copy
import faulthandler
import io
import json
import math
import os
import struct
import sys
import warnings
import zlib
from contextlib import contextmanager

import drjit as dr
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import event as _event
from hypothesis import strategies as st
from PIL import Image as PILImage

import tracer
from tracer import SceneError
from tracer.scene import parse_scene_dict
from tracer.scene.files import shorten

from conftest import mat, scene_dict

settings.register_profile(
    "tracer-fuzz", deadline=None, derandomize=True, database=None, print_blob=True,
    suppress_health_check=list(HealthCheck))
PROFILE = settings.get_profile("tracer-fuzz")
HANG_SECONDS = 120            # one load + render of an 8x6 image takes < 1 s once compiled
MAX_MESSAGE = 1000            # characters: messages quote at most a few hundred
RENDER_W, RENDER_H = 8, 6
FILE_LEVEL = ("invalid JSON", "cannot read scene file", "not UTF-8")


def event(name):
    """hypothesis.event, also usable from the plain regression tests below."""
    try:
        _event(name)
    except Exception:      # hypothesis.errors.InvalidArgument outside @given
        pass


@contextmanager
def watchdog(seconds=HANG_SECONDS):
    """Kill the process with a stack dump if the block takes longer (a hang)."""
    faulthandler.dump_traceback_later(seconds, exit=True, file=sys.__stderr__)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


def expect_scene_error(e, file_level_ok=True):
    """The checks on every SceneError: short, printable, with a JSON path
    unless the file as a whole is the problem."""
    msg = str(e)
    assert len(msg) < MAX_MESSAGE, msg[:300]
    msg.encode("utf-8")
    assert isinstance(e.path, str)
    if not e.path:
        assert file_level_ok and (any(w in e.detail for w in FILE_LEVEL) or
                                  e.detail.startswith("expected an object")), msg


def related(a, b):
    """JSON paths a and b are about the same field, shape or light: one is a
    prefix of the other, cut to its first 3 components ("scene.shapes[1]")."""
    pa, pb = a.replace("[", ".[").split(".")[:3], b.replace("[", ".[").split(".")[:3]
    n = min(len(pa), len(pb))
    return pa[:n] == pb[:n]


def host_is_finite_in(scene, dtype):
    """Nothing that reaches the kernel is NaN/Inf after the cast to `dtype`."""
    h = scene.host
    with np.errstate(over="ignore"):
        arrays = [h.tri_v, h.tri_uv, h.tri_n, h.sph_c, h.sph_r, h.cyl_c, h.cyl_a, h.cyl_r, h.cyl_h,
                  h.light_p, h.light_i, np.asarray(scene.desc.background)]
        arrays += list(h.materials.values()) + [img for img, _ in h.texture_images]
        for a in arrays:
            assert np.all(np.isfinite(np.asarray(a, dtype=np.float64).astype(dtype))), a
    assert np.all(h.sph_r.astype(dtype) > 0) and np.all(h.cyl_r.astype(dtype) > 0)
    assert np.all(np.abs(np.linalg.norm(h.cyl_a, axis=1) - 1) < 1e-6)


def render_small(d, scene_dir=None):
    """Render scene dict `d` at 8x6, one sample, at most 3 bounces; check the image."""
    d = copy.deepcopy(d)
    d["camera"]["width"], d["camera"]["height"] = RENDER_W, RENDER_H
    d.pop("sampling", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = tracer.scene_from_dict(d, scene_dir=scene_dir)
    f = s.features.replace(nbounces=min(s.features.nbounces, 3), jitter=False)
    img = tracer.render(s, spp=1, pattern="center", features=f).numpy()
    event("rendered")
    assert img.shape == (RENDER_H, RENDER_W, 3)
    assert np.all(np.isfinite(img)), img
    assert np.all(img >= 0), img.min()
    return img


# --- generated scenes ------------------------------------------------------

coord = st.floats(-4, 4, allow_nan=False)
length = st.floats(0.05, 2)
unit01 = st.floats(0, 1)
vec3 = st.lists(coord, min_size=3, max_size=3)
colour = st.lists(unit01, min_size=3, max_size=3)


@st.composite
def materials(draw):
    m = mat(draw(colour), ka=draw(unit01), kd=draw(unit01), ks=draw(unit01),
            specularexponent=draw(st.floats(0, 200)),
            isreflective=draw(st.booleans()), reflectivity=draw(unit01),
            isrefractive=draw(st.booleans()), refractiveindex=draw(st.floats(1, 2.5)))
    return m


@st.composite
def shapes(draw):
    kind = draw(st.sampled_from(("sphere", "cylinder", "triangle", "plane")))
    m = draw(materials())
    if kind == "sphere":
        return {"type": "sphere", "center": draw(vec3), "radius": draw(length), "material": m}
    if kind == "cylinder":
        return {"type": "cylinder", "center": draw(vec3), "axis": draw(vec3), "radius": draw(length),
                "height": draw(length), "material": m}
    if kind == "triangle":
        return {"type": "triangle", "v0": draw(vec3), "v1": draw(vec3), "v2": draw(vec3), "material": m}
    c, a, b = draw(vec3), draw(length), draw(length)         # an axis-aligned quad
    z = c[2]
    return {"type": "plane", "v0": [c[0] - a, c[1] - b, z], "v1": [c[0] + a, c[1] - b, z],
            "v2": [c[0] + a, c[1] + b, z], "v3": [c[0] - a, c[1] + b, z], "material": m}


@st.composite
def scenes(draw):
    lights = [{"type": "pointlight", "position": draw(vec3), "intensity": draw(colour)}
              for _ in range(draw(st.integers(0, 2)))]
    d = scene_dict(draw(st.lists(shapes(), min_size=1, max_size=4)), lights=lights,
                   mode=draw(st.sampled_from(("binary", "phong", "physical"))),
                   width=RENDER_W, height=RENDER_H, position=(0, 0.5, -6),
                   fov=draw(st.floats(20, 90)), nbounces=draw(st.integers(0, 3)),
                   background=draw(colour))
    if draw(st.booleans()):
        d["camera"].update(type="thinlens", aperture=draw(st.floats(0, 0.2)), focusdistance=6.0)
    return d


# --- mutations ---------------------------------------------------------------

NASTY_FLOATS = [math.nan, math.inf, -math.inf, 1e39, -1e39, 3.5e38, 3.4e38, 1e300, -1e300, 1e200,
                1e-300, 1e-200, 1e-40, 5e-324, 0.0, -0.0, 1e12, 1e13, -2e12, 1e-12, 1e-13, 1e6, 1e7,
                -1.0, 0.5, 180.0, 16384, 16385, 65536, 2**32, 1e20]
nasty_scalar = st.one_of(
    st.sampled_from(NASTY_FLOATS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-2**70, 2**70),
    st.booleans(), st.none(),
    st.text(max_size=8),
    st.sampled_from(["", "k" * 5000, "\ud800", "a\0b", "/dev/zero", "/nonexistent/x.ply", "../" * 40]),
)
nasty_value = st.one_of(
    st.sampled_from(NASTY_FLOATS),           # (listed thrice: drawn most often)
    st.sampled_from(NASTY_FLOATS),
    st.lists(st.sampled_from(NASTY_FLOATS), min_size=3, max_size=3),
    nasty_scalar,
    st.lists(nasty_scalar, max_size=5),
    st.lists(st.sampled_from(NASTY_FLOATS), min_size=2, max_size=3),
    st.dictionaries(st.sampled_from(["type", "x", "radius", "k" * 500]), nasty_scalar, max_size=3),
    st.integers(1, 1200).map(lambda n: json.loads("[" * n + "]" * n)),
)


def leaf_paths(x, prefix=()):
    """Every (path tuple) into the JSON tree, containers included."""
    out = [prefix]
    if isinstance(x, dict):
        for k, v in x.items():
            out += leaf_paths(v, prefix + (k,))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            out += leaf_paths(v, prefix + (i,))
    return out


def json_path(p):
    s = ""
    for k in p:
        s += f"[{k}]" if isinstance(k, int) else (f".{k}" if s else k)
    return s


@st.composite
def mutated(draw):
    """(base, mutated copy, JSON paths of the mutations)."""
    base = draw(scenes())
    d = copy.deepcopy(base)
    paths = [p for p in leaf_paths(d) if p]
    done = []
    for _ in range(draw(st.sampled_from((1, 1, 1, 2)))):
        p = draw(st.sampled_from(paths))
        parent = d
        try:
            for k in p[:-1]:
                parent = parent[k]
            op = draw(st.sampled_from(("replace", "replace", "replace", "delete", "add_key", "scale",
                                       "scale")))
            done.append(json_path(p))
            if op == "replace":
                parent[p[-1]] = draw(nasty_value)
            elif op == "delete":
                del parent[p[-1]]
            elif op == "add_key" and isinstance(parent, dict):
                k = draw(st.sampled_from(["typo", "Radius", "k" * 10**5]))
                parent[k] = 1
                done[-1] = json_path(p[:-1] + (shorten(k, 100),))   # as messages quote it
            elif op == "scale" and isinstance(parent[p[-1]], (int, float)) and \
                    not isinstance(parent[p[-1]], bool):
                parent[p[-1]] = parent[p[-1]] * draw(st.sampled_from([1e-30, 1e-13, 1e13, 1e30, 1e200]))
        except (KeyError, IndexError, TypeError):
            pass            # an earlier mutation changed the tree under this path
    return base, d, done


def check_dict(base, d, mpaths, render):
    try:
        parse_scene_dict(base)
        base_ok = True
    except SceneError:
        base_ok = False
    try:
        with watchdog(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = tracer.scene_from_dict(d)
    except SceneError as e:
        event("SceneError")
        expect_scene_error(e, file_level_ok=False)
        if base_ok and e.path:    # the error is about (the section of) a mutated field
            assert any(related(e.path, m) for m in mpaths) or \
                e.path.startswith("camera"), (e.path, mpaths)
        return None
    event("accepted")
    host_is_finite_in(s, np.float32)
    parse_scene_dict(d, double=True)       # float64's limits are wider: accepted there too
    if render:
        with watchdog():
            render_small(d)
    return s


def _dict_test(n):
    @settings(PROFILE, max_examples=n)
    @given(mutated())
    def run(case):
        base, d, mpaths = case
        check_dict(base, d, mpaths, render=True)
    return run


test01_mutated_scene_dicts = _dict_test(400)
test01_mutated_scene_dicts_slow = pytest.mark.slow(_dict_test(5000))


# --- mutated scene files (the JSON text itself) -----------------------------

@st.composite
def mutated_text(draw):
    d = draw(scenes())
    text = json.dumps(d)
    op = draw(st.sampled_from(("dup", "bigint", "truncate", "flip", "deep", "nonfinite", "bom")))
    if op == "dup":              # repeat a key with another value
        keys = sorted({k for p in leaf_paths(d) for k in p if isinstance(k, str)})
        k = draw(st.sampled_from(keys))
        text = text.replace(f'"{k}": ', f'"{k}": 0, "{k}": ', 1)
    elif op == "bigint":
        n = draw(st.sampled_from([400, 401, 4301, 20000]))
        text = text.replace('"fov": ', '"fov": 1' + "0" * n + ', "x": ', 1)
    elif op == "truncate":
        text = text[:draw(st.integers(0, len(text)))]
    elif op == "flip":
        b = bytearray(text.encode())
        i = draw(st.integers(0, len(b) - 1))
        b[i] = draw(st.integers(0, 255))
        return bytes(b)
    elif op == "deep":
        n = draw(st.integers(500, 100000))
        text = text.replace('"nbounces": ', '"nbounces": ' + "[" * n + "]" * n + ', "y": ', 1)
    elif op == "nonfinite":
        text = text.replace('"fov": ', '"fov": ' + draw(st.sampled_from(["NaN", "Infinity", "-Infinity",
                                                                       "1e400", "-1e39"])) + ', "z": ', 1)
    elif op == "bom":
        return b"\xef\xbb\xbf" + text.encode()
    return text.encode("utf-8", "surrogatepass")


def _text_test(n):
    @settings(PROFILE, max_examples=n)
    @given(mutated_text(), st.integers(0, 3))
    def run(tmp_path_factory, data, r):
        f = tmp_path_factory.mktemp("scene") / "s.json"
        f.write_bytes(data)
        try:
            with watchdog(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = tracer.load_scene(f)
        except SceneError as e:
            event("SceneError")
            expect_scene_error(e)
            assert str(e).startswith(str(f))
            return
        event("accepted")
        host_is_finite_in(s, np.float32)
        if r == 0:
            with watchdog():
                render_small(json.loads(data))
    return run


test02_mutated_scene_files = _text_test(150)
test02_mutated_scene_files_slow = pytest.mark.slow(_text_test(1500))


# --- corrupt meshes and textures ---------------------------------------------

def _ply_ascii():
    return (b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
            b"property float z\nproperty float u\nproperty float v\nelement face 2\n"
            b"property list uchar int vertex_indices\nend_header\n"
            b"-1 -1 0 0 0\n1 -1 0 1 0\n1 1 0 1 1\n-1 1 0 0 1\n3 0 1 2\n3 0 2 3\n")


def _ply_binary():
    import trimesh
    m = trimesh.Trimesh([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], [[0, 1, 2], [0, 2, 3]],
                        process=False)
    return trimesh.exchange.ply.export_ply(m, encoding="binary")


def _obj():
    return (b"# quad\nv -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
            b"vn 0 0 -1\nvn 0 0 -1\nvn 0 0 -1\nvn 0 0 -1\nf 1/1/1 2/2/2 3/3/3\nf 1/1/1 3/3/3 4/4/4\n")


def _image(fmt, mode):
    buf = io.BytesIO()
    a = (np.arange(4 * 4 * 3).reshape(4, 4, 3) * 5).astype(np.uint8)
    if mode == "RGB":
        im = PILImage.fromarray(a)
    elif mode == "I;16":
        im = PILImage.fromarray((a[..., 0].astype(np.uint16) * 250))
    else:
        im = PILImage.fromarray(a[..., 0].astype(np.float32) / 255)
    im.save(buf, format=fmt)
    return buf.getvalue()


def _exr():
    import OpenEXR
    rgb = (np.arange(4 * 4 * 3).reshape(4, 4, 3) / 48).astype(np.float32)
    buf = io.BytesIO()
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(hdr, {"RGB": rgb}) as f:
        f.write(buf)
    return buf.getvalue()


SEEDS = {"ascii.ply": _ply_ascii, "binary.ply": _ply_binary, "quad.obj": _obj,
         "rgb.png": lambda: _image("PNG", "RGB"), "g16.png": lambda: _image("PNG", "I;16"),
         "rgb.tif": lambda: _image("TIFF", "RGB"), "f32.tif": lambda: _image("TIFF", "F"),
         "rgb.exr": _exr}


def _png_fix_crc(b):
    """Recompute every PNG chunk CRC, so that mutations reach the decoder."""
    b = bytearray(b)
    i = 8
    while i + 12 <= len(b):
        n = struct.unpack(">I", b[i:i + 4])[0]
        if i + 12 + n > len(b):
            break
        b[i + 8 + n:i + 12 + n] = struct.pack(">I", zlib.crc32(bytes(b[i + 4:i + 8 + n])))
        i += 12 + n
    return bytes(b)


@st.composite
def corrupt_files(draw):
    name = draw(st.sampled_from(sorted(SEEDS)))
    try:
        b = bytearray(SEEDS[name]())
    except Exception:            # pragma: no cover - a seed writer missing on this machine
        b = bytearray(b"x")
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(("flip", "truncate", "insert", "number", "zero", "header")))
        i = draw(st.integers(0, max(0, len(b) - 1)))
        if op == "flip" and b:
            b[i] = draw(st.integers(0, 255))
        elif op == "truncate":
            del b[i:]
        elif op == "insert":
            b[i:i] = draw(st.sampled_from([b"\xe9", b"\0", b" 1e39", b" nan", b" -5", b"\n",
                                          b"4294967295", b"\xff" * 8]))
        elif op == "number":          # replace a digit run with an extreme number
            j = i
            while j < len(b) and not chr(b[j]).isdigit():
                j += 1
            k = j
            while k < len(b) and chr(b[k]).isdigit():
                k += 1
            b[j:k] = draw(st.sampled_from([b"1e39", b"99999999", b"0", b"nan", b"2147483648",
                                          b"1" + b"0" * 50]))
        elif op == "zero" and b:
            n = draw(st.integers(1, 16))
            b[i:i + n] = b"\0" * len(b[i:i + n])
        elif op == "header" and name.endswith(".png") and len(b) > 24:
            b[16:24] = struct.pack(">II", *draw(st.sampled_from([(13400, 13400), (0, 1), (1, 2**31 - 1),
                                                                  (70000, 3)])))
    b = bytes(b)
    if name.endswith(".png") and draw(st.booleans()):
        b = _png_fix_crc(b)
    return name, b


def _file_test(n):
    @settings(PROFILE, max_examples=n)
    @given(corrupt_files(), st.integers(0, 2))
    def run(tmp_path_factory, case, r):
        name, data = case
        folder = tmp_path_factory.mktemp("files")
        p = folder / name
        p.write_bytes(data)
        if name.endswith((".ply", ".obj")):
            shape = {"type": "trianglemesh", "file": str(p), "material": mat()}
            where = "scene.shapes[0].file"
        else:
            shape = {"type": "plane", "v0": [-1, -1, 0], "v1": [1, -1, 0], "v2": [1, 1, 0],
                     "v3": [-1, 1, 0], "material": mat(texture=str(p))}
            where = "scene.shapes[0].material.texture"
        d = scene_dict([shape], width=RENDER_W, height=RENDER_H)
        try:
            with watchdog(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = tracer.scene_from_dict(d)
        except SceneError as e:
            event(f"SceneError ({name})")
            expect_scene_error(e, file_level_ok=False)
            assert e.path == where, str(e)
            return
        event(f"accepted ({name})")
        host_is_finite_in(s, np.float32)
        if r == 0:
            with watchdog():
                render_small(d)
    return run


test03_corrupt_meshes_and_textures = _file_test(250)
test03_corrupt_meshes_and_textures_slow = pytest.mark.slow(_file_test(2500))


# --- thread count invariance ---------------------------------------------------

def _threads_test(n):
    @settings(PROFILE, max_examples=n)
    @given(scenes())
    def run(d):
        try:
            parse_scene_dict(d)
        except SceneError:
            return
        old = dr.thread_count()
        try:
            imgs = []
            for k in (1, 2, 4):
                dr.set_thread_count(k)
                with watchdog():
                    imgs.append(render_small(d))
        finally:
            dr.set_thread_count(old)
        np.testing.assert_array_equal(imgs[0], imgs[1])
        np.testing.assert_array_equal(imgs[0], imgs[2])
    return run


test04_images_are_identical_on_1_2_4_threads = _threads_test(12)
test04_images_are_identical_on_1_2_4_threads_slow = pytest.mark.slow(_threads_test(150))


# --- values at the limits ------------------------------------------------------

def scaled(d, s, shift, gain):
    """Scene `d` with every position and length times `s`, translated by
    `shift`, and every radiometric value times `gain`."""
    d = copy.deepcopy(d)
    c = d["camera"]
    c["position"] = [x * s + shift for x in c["position"]]
    c["lookAt"] = [x * s + shift for x in c["lookAt"]]
    if "focusdistance" in c:
        c["focusdistance"] *= s
        c["aperture"] *= s
    for l in d["scene"]["lightsources"]:
        l["position"] = [x * s + shift for x in l["position"]]
        l["intensity"] = [x * gain for x in l["intensity"]]
    d["scene"]["backgroundcolor"] = [x * gain for x in d["scene"]["backgroundcolor"]]
    for sh in d["scene"]["shapes"]:
        for k in ("center", "v0", "v1", "v2", "v3"):
            if k in sh:
                sh[k] = [x * s + shift for x in sh[k]]
        for k in ("radius", "height"):
            if k in sh:
                sh[k] *= s
        m = sh["material"]
        for k in ("ka", "kd", "ks"):
            m[k] *= gain
        m["diffusecolor"] = [x * gain for x in m["diffusecolor"]]
        m["specularcolor"] = [x * gain for x in m["specularcolor"]]
    return d


def _limits_test(n):
    @settings(PROFILE, max_examples=n)
    @given(scenes(), st.sampled_from([1e-8, 1e-6, 1e-3, 1.0, 1e3, 1e6, 1e9, 1e11]),
           st.sampled_from([0.0, 1.0, 1e5]), st.sampled_from([1.0, 100.0, 9999.0]))
    def run(d, s, shift, gain):
        d = scaled(d, s, shift * s, gain)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                tracer.scene_from_dict(d)
        except SceneError as e:
            expect_scene_error(e, file_level_ok=False)
            event("SceneError")
            return
        with watchdog():
            render_small(d)                 # finite and >= 0 at any accepted scale and gain
    return run


test05_values_at_the_limits_render_finite = _limits_test(60)
test05_values_at_the_limits_render_finite_slow = pytest.mark.slow(_limits_test(600))


# --- regressions the fuzzer found (kept as plain tests) -------------------------

def test10_pass_size_of_the_memory_estimate_is_renders():
    from tracer import tolerances as tol
    from tracer.renderer.render import PASS_LANES
    assert tol.RENDER_PASS_LANES == PASS_LANES


def test11_tiny_bright_physical_scene_at_the_limits_is_finite():
    # Found at the limits: with float32 lengths down to 1e-12 and radiometric
    # values up to 1e6, I kd cd / (pi d^2) = 1e18 / 3e-23 overflowed to inf.
    # The limits are now 1e-9 and 1e4 (tolerances.validation_limits).
    big = mat((1e4, 1e4, 1e4), ka=1e4, kd=1e4, ks=1e4)
    r = 1.01e-9
    d = scene_dict([{"type": "sphere", "center": [0, 0, 0], "radius": r, "material": big}],
                   lights=[{"position": [0, r, -3 * r], "intensity": [1e4] * 3}], mode="physical",
                   width=RENDER_W, height=RENDER_H, position=(0, 0, -3 * r), background=(1e4,) * 3)
    img = render_small(d)
    assert img.max() > 1e20                 # lit, bright, and finite


def test12_generated_text_mutations_cover_the_parser_paths(tmp_path):
    # One of each text mutation the fuzzer applies, named, so that a failure
    # reads as a test name rather than a hypothesis blob.
    text = json.dumps(scene_dict([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": mat()}]))
    for name, t, path in [
            ("duplicate key", text.replace('"fov": ', '"fov": 0, "fov": ', 1), "camera.fov"),
            ("4301-digit integer", text.replace('"fov": 40.0', '"fov": 1' + "0" * 4301, 1), "camera.fov"),
            ("nested 900 deep", text.replace('"fov": 40.0', '"fov": ' + "[" * 900 + "]" * 900, 1),
             "camera.fov"),
            ("nested 100000 deep", text.replace('"fov": 40.0', '"fov": ' + "[" * 10**5 + "]" * 10**5, 1), ""),
            ("float32 overflow", text.replace('"fov": 40.0', '"fov": 40.0, "exposure": 1e39', 1), None)]:
        f = tmp_path / "s.json"
        f.write_text(t)
        with pytest.raises(SceneError) as e:
            tracer.load_scene(f)
        expect_scene_error(e.value)
        if path is not None:
            assert e.value.path == path, (name, str(e.value))


def test13_cli_reports_special_files_and_bad_names_with_status_2(tmp_path, capsys):
    from tracer.cli import main
    os.mkfifo(tmp_path / "fifo.json")
    for name in ("/dev/zero", str(tmp_path / "fifo.json"), str(tmp_path / "\udcff.json")):
        with watchdog(60):
            assert main(["render", name, "-o", str(tmp_path / "out.png"), "-q"]) == 2
        err = capsys.readouterr().err
        assert "cannot read scene file" in err and len(err) < MAX_MESSAGE
