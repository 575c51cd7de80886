"""tracer.traverse: a table a person can read, named aliases, all-or-nothing updates."""
import drjit as dr
import numpy as np
import pytest

import tracer
from tracer.scene.geoparams import DIFFERENTIABLE

from conftest import scene_dict

FLOOR = {"type": "plane", "name": "floor", "v0": [-3, -1, -3], "v1": [-3, -1, 3],
         "v2": [3, -1, 3], "v3": [3, -1, -3], "material": {"diffusecolor": [0.8, 0.8, 0.8]}}
BALL = {"type": "sphere", "name": "ball", "center": [0, 0, 0], "radius": 0.8,
        "material": {"ks": 0.5, "specularexponent": 20, "isreflective": True, "reflectivity": 0.5}}


def named_scene(width=16, height=12, background=(0.2, 0.3, 0.4)):
    d = scene_dict([BALL, FLOOR, {"type": "cylinder", "center": [1.5, 0, 0.5], "axis": [0, 1, 0],
                                  "radius": 0.3, "height": 0.5, "material": {}}],
                   width=width, height=height, background=background)
    d["scene"]["lightsources"][0]["name"] = "key"
    d["scene"]["lightsources"].append({"position": [-2, 3, -1], "intensity": [0.5, 0.5, 0.5]})
    return tracer.scene_from_dict(d)


def test01_print_shows_key_type_value_and_integrators():
    p = tracer.traverse(named_scene())
    text = str(p)
    lines = {ln.split()[0]: ln for ln in text.splitlines()[4:]}
    assert len(p) == len(p.keys()) == len(lines) and len(p) > 30
    assert lines["camera.fov"].split()[1:] == ["float", "40", "singlepath", "(silhouettes)"]
    assert lines["camera.exposure"].split()[1:] == ["float", "1", "-"]
    assert lines["scene.shapes[0].material.kd"].split()[1:] == \
        ["float", "1", "whitted,", "singlepath"]
    assert lines["scene.shapes[0].material.reflectivity"].split()[1:] == ["float", "0.5", "singlepath"]
    assert lines["scene.shapes[0].material.isreflective"].split()[1:] == ["bool", "true", "-"]
    assert lines["scene.shapes[1].material.diffusecolor"].split()[1:] == \
        ["vec3", "[0.8,", "0.8,", "0.8]", "whitted,", "singlepath"]
    assert lines["scene.lightsources[0].position"].endswith(
        "  whitted (interior), singlepath (shadows)")
    assert lines["scene.shapes[2].center"].endswith("  singlepath (silhouettes)")  # a cylinder's
    assert lines["scene.shapes[0].center"].endswith("  singlepath (silhouettes)")   # a sphere's
    assert "names: shapes.ball = scene.shapes[0], shapes.floor = scene.shapes[1], " \
           "lights.key = scene.lightsources[0]" in text
    # every geometry key says what geoparams.DIFFERENTIABLE says
    for k in p.keys():
        for i, s in enumerate(p.scene.desc.shapes):
            for f in ("center", "radius", "axis", "height", "v0", "v1", "v2", "v3"):
                if k == f"scene.shapes[{i}].{f}":
                    assert tuple(p.differentiable(k)) == (("singlepath",) if f in
                                                          DIFFERENTIABLE.get(s.type, ()) else ())
    assert [k for k, _ in p.items()] == p.keys() and len(p.values()) == len(p)
    assert p.values()[p.keys().index("camera.fov")] == 40.0
    t = tracer.T()
    c = t.Array3f(0.1, 0.2, 0.3)
    dr.enable_grad(c)
    p["lights.key.intensity"] = c
    assert "[0.1, 0.2, 0.3] (Array3f, grad)" in str(p) and "1 set, not yet applied" in str(p)


@pytest.mark.parametrize("key, integrators", [
    ("scene.shapes[0].material.specularexponent", ("whitted", "singlepath")),
    ("scene.backgroundcolor", ("whitted", "singlepath")),
    ("lights.key.intensity", ("whitted", "singlepath")),
    ("scene.shapes[0].material.reflectivity", ("singlepath",)),
])
def test02_what_the_table_calls_differentiable_matches_central_differences(key, integrators):
    sc = named_scene()
    p = tracer.traverse(sc)
    t = tracer.T()
    assert tuple(p.differentiable(key)) == integrators
    v0 = p[key]
    for integ in integrators:
        x = t.Float(v0) if np.ndim(v0) == 0 else t.Array3f(*v0)
        dr.enable_grad(x)
        p[key] = x
        p.update()
        img = tracer.render(sc, integrator=integ, spp=4)
        dr.set_grad(x, 1.0)
        g = float(dr.forward_to(img.tensor).numpy().sum())
        f = []
        for sgn in (1, -1):
            p[key] = (np.asarray(v0) + sgn * 1e-2).tolist()
            p.update()
            f.append(float(tracer.render(sc, integrator=integ, spp=4).numpy().sum()))
        fd = (f[0] - f[1]) / 2e-2
        assert abs(fd) > 1e-2, (integ, fd)                  # the image does depend on it
        assert g == pytest.approx(fd, rel=1e-2), (integ, g, fd)


def test03_names_are_aliases_wherever_a_key_is_taken():
    sc = named_scene()
    p = tracer.traverse(sc)
    assert p["shapes.floor.material.diffusecolor"] == p["scene.shapes[1].material.diffusecolor"]
    assert "shapes.floor.v0" in p and "lights.key.position" in p and "shapes.flor.v0" not in p
    p["shapes.floor.material.diffusecolor"] = [0.1, 0.2, 0.3]
    p["lights.key.intensity"] = [2, 2, 2]
    p["shapes.ball.center"] = [0, 0.1, 0]
    assert p["scene.shapes[1].material.diffusecolor"] == [0.1, 0.2, 0.3]    # pending, either name
    p.update()
    assert sc.desc.shapes[1].material.diffusecolor == (0.1, 0.2, 0.3)
    assert tuple(p["scene.lightsources[0].intensity"]) == (2, 2, 2)
    assert p["scene.shapes[0].center"] == (0, 0.1, 0)
    assert all(k.startswith(("camera.", "scene.")) for k in p.keys())     # canonical only
    with pytest.raises(KeyError, match=r"unknown shape name 'flor' in 'shapes.flor.v0'; "
                                       r"the shapes' names: ball, floor"):
        p["shapes.flor.v0"]
    with pytest.raises(KeyError, match=r"the lights' names: key"):
        p["lights.fill.intensity"] = [1, 1, 1]
    with pytest.raises(KeyError, match=r"by index: scene.shapes\[2\].center"):
        p["shapes.2.center"]
    with pytest.raises(KeyError, match=r"unknown scene parameter 'scene.shapes\[0\].v0'"):
        p["shapes.ball.v0"]                                  # a sphere has no v0
    bare = tracer.traverse(tracer.scene_from_dict(scene_dict([BALL | {"name": "x"}])))
    with pytest.raises(KeyError, match=r"the lights' names: none \(a light gets one from its 'name' key"):
        bare["lights.key.intensity"]


@pytest.mark.parametrize("where, name, message", [
    ("shape", 3, "expected a name of letters, digits"),
    ("shape", "my floor", "expected a name of letters, digits"),
    ("shape", "42", "not all digits"),
    ("shape", "", "expected a name"),
    ("light", "a.b", "expected a name"),
    ("shapes twice", "floor", "scene.shapes[1].name: 'floor' is already the name of "
                              "scene.shapes[0]; shape names must be unique"),
    ("lights twice", "key", "scene.lightsources[1].name: 'key' is already the name of "
                            "scene.lightsources[0]; light names must be unique"),
])
def test04_names_are_checked_when_the_scene_loads(where, name, message):
    d = scene_dict([dict(FLOOR, name="floor"), dict(BALL, name="ball")])
    lights = d["scene"]["lightsources"]
    lights.append({"position": [0, 3, 0], "intensity": [1, 1, 1]})
    if where == "shape":
        d["scene"]["shapes"][1]["name"] = name
    elif where == "light":
        lights[1]["name"] = name
    elif where == "shapes twice":
        d["scene"]["shapes"][1]["name"] = name
    else:
        lights[0]["name"] = lights[1]["name"] = name
    with pytest.raises(tracer.SceneError, match=message.replace("[", r"\[").replace("]", r"\]")):
        tracer.scene_from_dict(d)
    d["scene"]["shapes"][1]["name"] = "ball"
    lights[0]["name"], lights[1]["name"] = "floor", "fill"   # a light may share a shape's name
    assert tracer.scene_from_dict(d).desc.lights[1].name == "fill"


def test05_a_rejected_update_changes_nothing_and_leaves_nothing_pending():
    sc = named_scene()
    p = tracer.traverse(sc)
    before = dict(p.items())
    img0 = tracer.render(sc).numpy()
    p["shapes.floor.material.kd"] = 0.5                      # fine
    p["scene.shapes[0].material.reflectivity"] = 2.0         # out of [0, 1]
    with pytest.raises(tracer.SceneError, match=r"reflectivity: expected a number >= 0 and <= 1"):
        p.update()
    assert p["shapes.floor.material.kd"] == 1.0 and sc.desc.shapes[1].material.kd == 1.0
    p["shapes.ball.material.ks"] = 0.25                      # the next update is clean
    p.update()
    assert p["shapes.ball.material.ks"] == 0.25
    assert p["scene.shapes[0].material.reflectivity"] == 0.5 and p["shapes.floor.material.kd"] == 1.0
    p["shapes.ball.material.ks"] = 0.5
    p.update()
    np.testing.assert_array_equal(tracer.render(sc).numpy(), img0)
    assert {k: v for k, v in p.items() if not k.endswith("texture")} == \
        {k: v for k, v in before.items() if not k.endswith("texture")}


@pytest.mark.parametrize("bad", ["view", "width", "type"])
def test06_geometry_and_materials_are_not_half_applied(bad):
    """Geometry used to be applied (host tables, BVH, upload) before the
    camera was checked, and Dr.Jit values were converted only when uploaded."""
    sc = named_scene()
    p = tracer.traverse(sc)
    img0 = tracer.render(sc).numpy()
    host_c = sc.host.sph_c.copy()
    p["shapes.ball.center"] = [0.3, 0.2, 0.1]
    p["shapes.floor.material.diffusecolor"] = [0.1, 0.1, 0.9]
    t = tracer.T()
    if bad == "view":
        p["camera.lookAt"] = list(p["camera.position"])      # looks at itself
        match = "camera.lookAt"
    elif bad == "width":
        p["shapes.ball.material.kd"] = t.Float([0.2, 0.3])    # two values for one
        match = "width-1"
    else:
        p["shapes.ball.material.kd"] = t.Array3f(0.2, 0.3, 0.4)   # kd is one number
        match = "convertible to Float"
    with pytest.raises(tracer.SceneError, match=match):
        p.update()
    np.testing.assert_array_equal(sc.host.sph_c, host_c)
    assert p["shapes.ball.center"] == (0.0, 0.0, 0.0)
    assert sc.desc.shapes[1].material.diffusecolor == (0.8, 0.8, 0.8)
    np.testing.assert_array_equal(tracer.render(sc).numpy(), img0)


def test09_aliases_in_update_keys_and_the_optimiser():
    """A named shape's or light's alias is a key in params.update({...})
    (it was a KeyError), in params.keys(names=True), and in tracer.opt
    (it said no scene file value is called "center")."""
    sc = named_scene()
    p = tracer.traverse(sc)
    p.update({"lights.key.intensity": [0.3, 0.2, 0.1]})
    assert p["scene.lightsources[0].intensity"] == (0.3, 0.2, 0.1)
    names = p.keys(names=True)
    assert len(names) == len(p.keys()) and "shapes.ball.center" in names
    assert "lights.key.intensity" in names and "scene.shapes[2].center" in names   # unnamed
    assert "scene.shapes[0].center" not in names
    assert [p[k] for k in names] == [p[k] for k in p.keys()]
    opt = tracer.opt.Adam(lr=0.1)
    opt["shapes.ball.center"] = (0.1, 0.2, 0.3)
    p.update(opt)
    held = p["scene.shapes[0].center"]                    # the optimiser's Dr.Jit value
    assert dr.is_array_v(held) and np.allclose(np.ravel(np.array(held)), (0.1, 0.2, 0.3))
    with pytest.raises(KeyError, match="the shapes' names: ball, floor"):
        p.update({"shapes.bal.center": [0, 0, 0]})
