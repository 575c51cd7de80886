"""Scene loading: every coursework scene loads; every malformed input raises a
SceneError naming the file and the JSON path of the field."""
import copy
import json
import os

import numpy as np
import pytest

import tracer
from tracer import SceneError

from conftest import COURSEWORK, mat, real_asset, scene_dict


@pytest.mark.parametrize("name", ["simple_phong.json", "mirror_image.json", "scene.json"])
def test01_coursework_scenes_load_unchanged(name):
    s = tracer.load_scene(real_asset("coursework-scenes", name))
    raw = json.load(open(os.path.join(COURSEWORK, name)))
    assert s.n_shapes == len(raw["scene"]["shapes"])
    assert s.desc.rendermode == raw["rendermode"]
    assert (s.desc.camera.width, s.desc.camera.height) == (1200, 800)
    assert s.n_lights == len(raw["scene"]["lightsources"])


def base():
    return scene_dict([
        {"type": "sphere", "center": [0, 0, 0], "radius": 0.5, "material": mat()},
        {"type": "cylinder", "center": [1, 0, 0], "axis": [0, 1, 0], "radius": 0.2, "height": 0.3,
         "material": mat()},
        {"type": "triangle", "v0": [0, 0, 1], "v1": [1, 0, 1], "v2": [0, 1, 1], "material": mat()},
        {"type": "plane", "v0": [-1, -1, 2], "v1": [1, -1, 2], "v2": [1, 1, 2], "v3": [-1, 1, 2],
         "material": mat()},
    ])


def edit(fn):
    d = copy.deepcopy(base())
    fn(d)
    return d


def setp(path, value):
    def f(d):
        keys = path.split("/")
        for k in keys[:-1]:
            d = d[int(k)] if k.isdigit() else d[k]
        last = keys[-1]
        if value is DELETE:
            del d[last]
        else:
            d[int(last) if last.isdigit() else last] = value
    return f


DELETE = object()

# (name, edit, expected JSON path in the message, a word of the explanation)
CASES = [
    ("missing camera", setp("camera", DELETE), "camera", "missing"),
    ("missing width", setp("camera/width", DELETE), "camera.width", "missing"),
    ("width wrong type", setp("camera/width", "800"), "camera.width", "integer"),
    ("zero resolution", setp("camera/height", 0), "camera.height", ">= 1"),
    ("huge resolution", setp("camera/width", 10 ** 6), "camera.width", "<= 16384"),
    ("fractional width", setp("camera/width", 10.5), "camera.width", "integer"),
    ("fov zero", setp("camera/fov", 0), "camera.fov", "> 0"),
    ("fov 180", setp("camera/fov", 180), "camera.fov", "< 180"),
    ("zero up vector", setp("camera/upVector", [0, 0, 0]), "camera.upVector", "non-zero"),
    ("up parallel to view", setp("camera/upVector", [0, 0, 1]), "camera.upVector", "parallel"),
    ("lookAt equals position", setp("camera/lookAt", [0, 0, -3]), "camera.lookAt", "differ"),
    ("vector of 2", setp("camera/position", [0, 0]), "camera.position", "list of 3"),
    ("unknown camera type", setp("camera/type", "fisheye"), "camera.type", "pinhole"),
    ("negative radius", setp("scene/shapes/0/radius", -1), "scene.shapes[0].radius", "> 0"),
    ("zero radius", setp("scene/shapes/0/radius", 0), "scene.shapes[0].radius", "> 0"),
    ("zero-length axis", setp("scene/shapes/1/axis", [0, 0, 0]), "scene.shapes[1].axis", "non-zero"),
    ("zero height", setp("scene/shapes/1/height", 0.0), "scene.shapes[1].height", "> 0"),
    ("unknown shape type", setp("scene/shapes/0/type", "torus"), "scene.shapes[0].type", "sphere"),
    ("missing shape type", setp("scene/shapes/0/type", DELETE), "scene.shapes[0].type", "missing"),
    ("degenerate triangle", setp("scene/shapes/2/v2", [2, 0, 1]), "scene.shapes[2]", "degenerate"),
    ("repeated vertex", setp("scene/shapes/2/v1", [0, 0, 1]), "scene.shapes[2]", "degenerate"),
    ("non-planar quad", setp("scene/shapes/3/v3", [-1, 1, 2.5]), "scene.shapes[3].v3", "coplanar"),
    ("bow-tie quad", setp("scene/shapes/3/v3", [1, 1, 2]), "scene.shapes[3]", "degenerate"),
    ("negative kd", setp("scene/shapes/0/material/kd", -0.1), "scene.shapes[0].material.kd", ">= 0"),
    ("string kd", setp("scene/shapes/0/material/kd", "abc"), "scene.shapes[0].material.kd", '"abc"'),
    ("reflectivity > 1", setp("scene/shapes/0/material/reflectivity", 2),
     "scene.shapes[0].material.reflectivity", "<= 1"),
    ("zero refractive index", setp("scene/shapes/0/material/refractiveindex", 0),
     "scene.shapes[0].material.refractiveindex", "> 0"),
    ("bool as string", setp("scene/shapes/0/material/isreflective", "yes"),
     "scene.shapes[0].material.isreflective", "true or false"),
    ("typo in material key", setp("scene/shapes/0/material/diffusecolour", [1, 0, 0]),
     "scene.shapes[0].material.diffusecolour", "unknown key"),
    ("material not an object", setp("scene/shapes/0/material", 3), "scene.shapes[0].material",
     "object"),
    ("negative colour", setp("scene/shapes/0/material/diffusecolor", [1, -1, 0]),
     "scene.shapes[0].material.diffusecolor[1]", ">= 0"),
    ("negative intensity", setp("scene/lightsources/0/intensity", [1, 1, -1]),
     "scene.lightsources[0].intensity[2]", ">= 0"),
    ("unknown light type", setp("scene/lightsources/0/type", "spotlight"),
     "scene.lightsources[0].type", "pointlight"),
    ("shapes not a list", setp("scene/shapes", {}), "scene.shapes", "list"),
    ("negative nbounces", setp("nbounces", -1), "nbounces", ">= 0"),
    ("unknown rendermode", setp("rendermode", "toon"), "rendermode", "phong"),
    ("boolean number", setp("camera/fov", True), "camera.fov", "number"),
    ("missing texture file", setp("scene/shapes/0/material/texture", "nope.png"),
     "scene.shapes[0].material.texture", "not found"),
    ("bad sampling pattern", setp("sampling", {"pattern": "sobol"}), "sampling.pattern", "stratified"),
    ("aperture on pinhole", setp("camera/aperture", 0.1), "camera.aperture", "thinlens"),
]


@pytest.mark.parametrize("name,fn,path,word", CASES, ids=[c[0] for c in CASES])
def test02_malformed_field_names_file_and_path(tmp_path, name, fn, path, word):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(edit(fn)))
    with pytest.raises(SceneError) as e:
        tracer.load_scene(f)
    msg = str(e.value)
    assert msg.startswith(str(f) + ": "), msg
    assert f": {path}: " in msg, msg
    assert word in msg, msg
    assert e.value.path == path


@pytest.mark.parametrize("text,word", [
    ('{"camera": ', "invalid JSON at line 1"),
    ('{"nbounces": 8,}', "invalid JSON"),
    ("", "invalid JSON"),
    ("\xff\xfe", "not UTF-8"),
])
def test03_unparsable_file(tmp_path, text, word):
    f = tmp_path / "bad.json"
    f.write_bytes(text.encode("latin-1"))
    with pytest.raises(SceneError, match=word):
        tracer.load_scene(f)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e400"])
def test04_non_finite_numbers_are_rejected_with_their_path(tmp_path, literal):
    text = json.dumps(base()).replace('"radius": 0.5', f'"radius": {literal}')
    f = tmp_path / "nan.json"
    f.write_text(text)
    with pytest.raises(SceneError) as e:
        tracer.load_scene(f)
    assert e.value.path == "scene.shapes[0].radius"
    assert "finite" in str(e.value) or "> 0" in str(e.value)


def test05_missing_file_and_top_level_not_object(tmp_path):
    with pytest.raises(SceneError, match="cannot read scene file"):
        tracer.load_scene(tmp_path / "absent.json")
    f = tmp_path / "list.json"
    f.write_text("[1, 2]")
    with pytest.raises(SceneError, match="expected an object"):
        tracer.load_scene(f)


def test06_huge_integer_does_not_crash(tmp_path):
    f = tmp_path / "big.json"
    f.write_text(json.dumps(base()).replace('"radius": 0.5', '"radius": 1' + "0" * 400))
    with pytest.raises(SceneError) as e:
        tracer.load_scene(f)
    assert e.value.path == "scene.shapes[0].radius"


def test07_defaults_and_overrides():
    d = base()
    del d["nbounces"]
    del d["rendermode"]
    s = tracer.scene_from_dict(d)
    assert s.desc.nbounces == 8 and s.desc.rendermode == "phong"
    assert s.desc.shapes[0].material.ka == 0.1   # SCENE_FORMAT.md default
    assert s.host.cyl_a.shape == (1, 3)


# --- regressions found by tests/test_fuzz.py (and the item 6) ---

def _fails(d, path, *words, double=False):
    with pytest.raises(SceneError) as e:
        tracer.scene.parse_scene_dict(d, double=double)
    assert e.value.path == path, str(e.value)
    for w in words:
        assert w in str(e.value), str(e.value)
    assert len(str(e.value)) < 1000
    str(e.value).encode("utf-8")          # printable: no lone surrogate left in it
    return e.value


F32_CASES = [   # finite in float64, overflowing (or underflowing) in float32's kernel
    ("ks", setp("scene/shapes/0/material/ks", 1e39), "scene.shapes[0].material.ks", "<= 10000"),
    ("colour", setp("scene/shapes/0/material/diffusecolor", [1, 1e39, 1]),
     "scene.shapes[0].material.diffusecolor[1]", "<= 10000"),
    ("uv", setp("scene/shapes/2/uv0", [1e39, 0]), "scene.shapes[2].uv0[0]", "|x| <= 1e+12"),
    ("intensity", setp("scene/lightsources/0/intensity", [1e39, 1, 1]),
     "scene.lightsources[0].intensity[0]", "<= 10000"),
    ("background", setp("scene/backgroundcolor", [0, 0, 4e38]), "scene.backgroundcolor[2]", "<= 10000"),
    ("light position", setp("scene/lightsources/0/position", [0, 1e13, 0]),
     "scene.lightsources[0].position[1]", "|x| <= 1e+12"),
    ("camera position", setp("camera/position", [0, 0, -1e20]), "camera.position[2]", "|x| <= 1e+12"),
    ("huge sphere", setp("scene/shapes/0/radius", 1e20), "scene.shapes[0].radius", "<= 1e+12"),
    ("tiny sphere", setp("scene/shapes/0/radius", 1e-20), "scene.shapes[0].radius", ">= 1e-09"),
    ("tiny cylinder", setp("scene/shapes/1/height", 1e-30), "scene.shapes[1].height", ">= 1e-09"),
    ("exposure", setp("camera/exposure", 1e35), "camera.exposure", "<= 10000"),
    ("tiny triangle", setp("scene/shapes/2", {"type": "triangle", "v0": [0, 0, 0], "v1": [1e-13, 0, 0],
                                               "v2": [0, 1e-13, 0], "material": mat()}),
     "scene.shapes[2]", "degenerate"),
]


@pytest.mark.parametrize("name,fn,path,word", F32_CASES, ids=[c[0] for c in F32_CASES])
def test08_values_beyond_float32_limits_are_rejected(name, fn, path, word):
    e = _fails(edit(fn), path, word, "float32")
    if "<=" in word:
        assert "double=True" in str(e)
    # float64 has room for the coordinates and lengths; radiometric values of
    # 1e39 exceed its limit (1e30) too
    if "10000" in word:
        _fails(edit(fn), path, "<= 1e+30", "float64", double=True)
    elif name not in ("tiny triangle", "tiny sphere", "tiny cylinder"):
        tracer.scene.parse_scene_dict(edit(fn), double=True)


def test09_vectors_normalise_without_overflow_or_underflow():
    d = edit(setp("camera/upVector", [0, 1e300, 0]))
    d["scene"]["shapes"][1]["axis"] = [0, 1e200, 0]
    desc = tracer.scene.parse_scene_dict(d)
    assert desc.camera.up == (0.0, 1.0, 0.0)
    assert desc.shapes[1].params["axis"] == (0.0, 1.0, 0.0)
    d["scene"]["shapes"][1]["axis"] = [3e-200, 4e-200, 0]
    desc = tracer.scene.parse_scene_dict(d)
    assert desc.shapes[1].params["axis"][0] == pytest.approx(0.6)    # tiny but not zero
    img1 = tracer.render(tracer.scene_from_dict(edit(setp("camera/upVector", [0, 1e300, 0])))).numpy()
    img2 = tracer.render(tracer.scene_from_dict(base())).numpy()
    np.testing.assert_array_equal(img1, img2)


def _tex_scene(p):
    return edit(setp("scene/shapes/0/material/texture", str(p)))


def _mesh_scene(p):
    return edit(setp("scene/shapes/2", {"type": "trianglemesh", "file": str(p), "material": mat()}))


def _bad_names(tmp_path):
    (tmp_path / "dangling").symlink_to(tmp_path / "absent.png")
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    os.mkfifo(tmp_path / "fifo")
    os.mkdir(tmp_path / "dir")
    return [(str(tmp_path / "absent.ply"), "no such file"), (str(tmp_path / "dangling"), "no such file"),
            (str(tmp_path / "loop"), "loop"), (str(tmp_path / "a\0b"), "NUL"),
            (str(tmp_path) + "/\ud800.png", "surrogate"),
            (str(tmp_path) + "/\udcff.png", "no such file"), ("/" + "x" * 5000, "too long"),
            (str(tmp_path / "fifo"), "FIFO"), (str(tmp_path / "dir"), "directory"),
            ("/dev/zero", "character device")]


def test10_unusable_files_are_scene_errors_not_oserrors_or_hangs(tmp_path):
    for name, word in _bad_names(tmp_path):
        _fails(_tex_scene(name), "scene.shapes[0].material.texture", word)
        _fails(_mesh_scene(name), "scene.shapes[2].file", word)
        with pytest.raises(SceneError, match="cannot read scene file") as e:
            tracer.load_scene(name)
        assert len(str(e.value)) < 1000
    # also relative names, resolved against the scene's folder
    f = tmp_path / "s.json"
    f.write_text(json.dumps(_tex_scene("fifo")))
    with pytest.raises(SceneError, match="FIFO"):
        tracer.load_scene(f)


def test11_reads_are_bounded(tmp_path):
    from tracer.scene.files import read_bounded
    p = tmp_path / "big.json"
    p.write_bytes(b" " * 1000)
    assert read_bounded(str(p), 999, "scene file")[0] is None
    assert read_bounded(str(p), 1000, "scene file")[0] == b" " * 1000
    assert "more than the 10 bytes" in read_bounded("/dev/zero", 10, "x")[1] or \
        "not a regular file" in read_bounded("/dev/zero", 10, "x")[1]


def test12_image_too_large_to_render_is_rejected_up_front():
    d = edit(setp("camera/width", 16384))
    d["camera"]["height"] = 16384
    e = _fails(d, "camera.width", "GiB", "render it smaller")
    assert "needs about" in str(e)
    tracer.scene.parse_scene_dict(edit(setp("camera/width", 4096)))     # 4096x31 is fine


def test13_json_oddities_name_their_path(tmp_path):
    f = tmp_path / "s.json"
    text = json.dumps(base())
    cases = [
        (text.replace('"radius": 0.5', '"radius": 1' + "0" * 5000), "scene.shapes[0].radius", "finite"),
        (text.replace('"kd": 0.9', '"kd": 0.9, "kd": 0.1', 1), "scene.shapes[0].material.kd", "duplicate"),
        (text.replace('"nbounces": 8', '"nbounces": 8, "nbounces": 2'), "nbounces", "duplicate"),
        (text.replace('"radius": 0.5', '"radius": ' + "[" * 900 + "]" * 900), "scene.shapes[0].radius",
         "number"),
        (text.replace('"kd": 0.9', '"' + "k" * 10**6 + '": 0.9', 1), None, "unknown key"),
        (text.replace('"kd": 0.9', '"kd": "' + "k" * 10**6 + '"', 1), "scene.shapes[0].material.kd",
         "number"),
    ]
    for t, path, word in cases:
        f.write_text(t)
        with pytest.raises(SceneError) as e:
            tracer.load_scene(f)
        assert len(str(e.value)) < 1000, len(str(e.value))
        assert word in str(e.value)
        if path:
            assert e.value.path == path


def test14_parameters_are_checked_against_the_loaders_limits():
    """tracer.traverse values reach the kernel too: the same precision-aware
    limits as the scene file apply (a float32 intensity of 1e30 overflowed to
    inf in the image; a light at 1e13 overflows the triangle test)."""
    import tracer
    from conftest import mat, scene_dict
    s = tracer.scene_from_dict(scene_dict([{"type": "sphere", "center": [0, 0, 0], "radius": 1,
                                            "material": mat()}]))
    for key, value, what in (("scene.lightsources[0].intensity", [1e30, 1, 1], "radiometric"),
                             ("scene.lightsources[0].position", [1e13, 0, 0], "coordinates"),
                             ("scene.shapes[0].material.ks", 1e6, "radiometric")):
        p = tracer.traverse(s)
        p[key] = value
        with pytest.raises(tracer.SceneError, match=f"float32 {what}"):
            p.update()


def test_a_shape_without_a_material_takes_the_defaults():
    """The documented material defaults apply to a shape that has no
    "material" at all, as to one with "material": {} (it was an error)."""
    from conftest import scene_dict
    without = scene_dict([{"type": "sphere", "center": [0, 0, 0], "radius": 0.8}])
    empty = scene_dict([{"type": "sphere", "center": [0, 0, 0], "radius": 0.8, "material": {}}])
    a, b = tracer.scene_from_dict(without), tracer.scene_from_dict(empty)
    assert a.desc.shapes[0].material == b.desc.shapes[0].material
    assert np.array_equal(tracer.render(a).numpy(), tracer.render(b).numpy())


@pytest.mark.parametrize("kw,size", [({"width": 60}, (60, 40)), ({"height": 20}, (30, 20)),
                                     ({"width": np.int64(60)}, (60, 40)),
                                     ({"width": 60, "height": 7}, (60, 7)), ({}, (300, 200))])
def test15_a_width_or_height_alone_keeps_the_files_aspect(tmp_path, kw, size):
    """load_scene(p, width=w) of a 300x200 scene is w x 2w/3, as the CLI's
    --width is (a width alone kept the file's height: load_scene(p,
    width=32) of the coursework's 1200x800 scene rendered 32x800, the view
    cropped); both given, both are taken; a bad one is still reported."""
    p = tmp_path / "s.json"
    p.write_text(json.dumps({"camera": {"type": "pinhole", "width": 300, "height": 200,
                                        "position": [0, 0, -3], "lookAt": [0, 0, 0],
                                        "upVector": [0, 1, 0], "fov": 45.0},
                             "scene": {"backgroundcolor": [0, 0, 0], "lightsources": [],
                                       "shapes": []}}))
    cam = tracer.load_scene(str(p), **kw).camera
    assert (cam.width, cam.height) == size
    with pytest.raises(tracer.SceneError, match="camera.width"):
        tracer.load_scene(str(p), width=0)
