"""tracer.schema: one rule per value, applied alike by every entry point.

A value that more than one entry point takes (a scene file, traverse() +
update(), render() arguments) is rejected with the same explanation through
each, and the same boundary value is accepted through each; no module that
checks values keeps a limit of its own (they are named in tracer.tolerances).
"""
import ast
import copy
import os

import pytest

import tracer
from tracer import SceneError, schema
from tracer import tolerances as tol
from tracer.renderer.render import _check_options, _resolve

from conftest import ROOT, mat, scene_dict


def base():
    return scene_dict([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": mat()}],
                      width=8, height=8)


def _set(d, path, value):
    keys = path.split("/")
    for k in keys[:-1]:
        d = d[int(k)] if k.isdigit() else d.setdefault(k, {})
    d[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value


def via_file(path, value):
    """The SceneError of a scene whose field `path` (a/b/0/c) is `value`, or None."""
    d = copy.deepcopy(base())
    _set(d, path, value)
    try:
        tracer.scene_from_dict(d)
    except SceneError as e:
        assert e.file == "<dict>"
        return e
    return None


def via_traverse(key, value):
    """The SceneError of traverse()[key] = value; update(), or None."""
    p = tracer.traverse(tracer.scene_from_dict(base()))
    p[key] = value
    try:
        p.update()
    except SceneError as e:
        assert e.file == "<parameters>"
        return e
    return None


# (scene-file path, traverse key, bad values, good boundary values); float32 limits
# (coordinates 1e12, radiometric 1e4)
FILE_AND_TRAVERSE = [
    ("camera/fov", "camera.fov", [0, 180, -1, True, "40", float("nan")], [1e-3, 179.9]),
    ("camera/exposure", "camera.exposure", [0, -1, 1.5e4], [1e-30, 1e4]),
    ("camera/position", "camera.position", [[0, 0], [0, 0, -1.5e12]], [[0, 0, -1e12]]),
    ("camera/lookAt", "camera.lookAt", [[0, 0, -3], [0, 1, 1e13]], [[0, 0, -2]]),
    ("camera/upVector", "camera.upVector", [[0, 0, 0], [0, 0, 1], [0, 0, -1e-9]],
     [[0, 1e-30, 0], [1, 1, 0]]),
    ("scene/backgroundcolor", "scene.backgroundcolor", [[-1, 0, 0], [0, 2e4, 0]],
     [[0, 0, 0], [1e4, 1e4, 1e4]]),
    ("scene/lightsources/0/intensity", "scene.lightsources[0].intensity",
     [[1, 1, -1], [1.1e4, 1, 1], [1, 1]], [[0, 0, 0], [1e4, 0, 0]]),
    ("scene/lightsources/0/position", "scene.lightsources[0].position",
     [[2e12, 0, 0], ["x", 0, 0]], [[1e12, 0, 0]]),
    *[(f"scene/shapes/0/material/{k}", f"scene.shapes[0].material.{k}", [-0.1, 1.1e4, None],
       [0, 1e4]) for k in ("ka", "kd", "ks")],
    ("scene/shapes/0/material/specularexponent", "scene.shapes[0].material.specularexponent",
     [-1, tol.MAX_SPECULAR_EXPONENT * 1.001], [0, tol.MAX_SPECULAR_EXPONENT]),
    ("scene/shapes/0/material/reflectivity", "scene.shapes[0].material.reflectivity",
     [-0.01, 1.01], [0, 1]),
    # drifted: traverse() rejected what a scene file accepts (>= 1e-6 against > 0)
    ("scene/shapes/0/material/refractiveindex", "scene.shapes[0].material.refractiveindex",
     [0, -1.5, tol.MAX_REFRACTIVE_INDEX + 0.5], [1e-7, 0.5, tol.MAX_REFRACTIVE_INDEX]),
    *[(f"scene/shapes/0/material/{k}", f"scene.shapes[0].material.{k}",
       [[1, -1, 0], [0.5, 0.5], [2e4, 0, 0]], [[0, 0, 0], [1e4, 1, 1]])
      for k in ("diffusecolor", "specularcolor")],
    *[(f"scene/shapes/0/material/{k}", f"scene.shapes[0].material.{k}", ["yes", 2, 0.5],
       [0, 1, True, False]) for k in ("isreflective", "isrefractive")],
]


@pytest.mark.parametrize("path,key,bad,good", FILE_AND_TRAVERSE, ids=[c[1] for c in FILE_AND_TRAVERSE])
def test01_scene_file_and_traverse_share_each_rule(path, key, bad, good):
    for v in bad:
        ef, et = via_file(path, v), via_traverse(key, v)
        assert ef is not None and et is not None, (key, v, ef, et)
        # the same field (a component's path for a vector) and the same explanation
        assert ef.path == et.path and ef.path.startswith(key), (ef.path, et.path)
        assert ef.detail == et.detail, (str(ef), str(et))
    for v in good:
        assert via_file(path, v) is None, (key, v, str(via_file(path, v)))
        assert via_traverse(key, v) is None, (key, v, str(via_traverse(key, v)))


def _render_error(**kw):
    """The ValueError of the render() argument checks (no rendering), or None."""
    s = tracer.scene_from_dict(base())
    try:
        if "time_budget" in kw:
            tracer.render(s, **kw)            # raises before rendering, or renders 8x8
        else:
            _resolve(s, kw.get("spp"), kw.get("seed"), kw.get("pattern"), None)
    except ValueError as e:
        assert not isinstance(e, SceneError)
        return str(e)
    return None


def _explanation(e):
    """The file's explanation as render() words it: the same rule, with a
    rejected value quoted as Python writes it (True, None: JSON's true, null)."""
    d = schema.python_words(e.detail)
    return d[len("expected "):] if d.startswith("expected ") else d


# (sampling block of the scene file = render() arguments, the JSON path an error names)
FILE_AND_RENDER_BAD = [
    ({"spp": 0}, "sampling.spp"),
    ({"spp": tol.MAX_SPP + 1}, "sampling.spp"),           # drifted: 65536 in the file, 2^20 in render()
    ({"spp": 2.5}, "sampling.spp"),                       # render() truncated it to 2
    ({"spp": "4"}, "sampling.spp"),
    ({"spp": True}, "sampling.spp"),
    ({"seed": -1}, "sampling.seed"),
    ({"seed": tol.MAX_SEED + 1}, "sampling.seed"),
    ({"seed": 0.5}, "sampling.seed"),                     # render() truncated it to 0
    ({"spp": 4, "pattern": "sobol"}, "sampling.pattern"),
    ({"spp": 4, "pattern": 3}, "sampling.pattern"),
    ({"spp": 4, "pattern": "center"}, "sampling.spp"),
    ({"spp": tol.ADAPTIVE_FIRST_SPP - 1, "pattern": "adaptive"}, "sampling.spp"),
]
FILE_AND_RENDER_GOOD = [{"spp": 1}, {"spp": tol.MAX_SPP}, {"seed": 0}, {"seed": tol.MAX_SEED},
                        {"spp": 3, "pattern": "random"}, {"spp": 1, "pattern": "center"},
                        {"spp": tol.ADAPTIVE_FIRST_SPP, "pattern": "adaptive"}]


@pytest.mark.parametrize("sampling,path", FILE_AND_RENDER_BAD,
                         ids=[str(c[0]) for c in FILE_AND_RENDER_BAD])
def test02_scene_file_and_render_share_the_sampling_rules(sampling, path):
    d = copy.deepcopy(base())
    d["sampling"] = dict(sampling)
    with pytest.raises(SceneError) as e:
        tracer.scene_from_dict(d)
    assert e.value.path == path, str(e.value)
    msg = _render_error(**sampling)
    assert msg is not None, sampling
    arg = path.split(".")[-1]
    # "spp must be an integer >= 1 ..." for "sampling.spp: expected an integer >= 1 ..."
    assert msg.startswith(arg) and _explanation(e.value) in msg, (msg, str(e.value))


@pytest.mark.parametrize("sampling", FILE_AND_RENDER_GOOD, ids=str)
def test03_scene_file_and_render_accept_the_same_boundaries(sampling):
    d = copy.deepcopy(base())
    d["sampling"] = dict(sampling)
    tracer.scene_from_dict(d)
    assert _render_error(**sampling) is None


def test04_progressive_spp_has_the_same_bound():
    d = copy.deepcopy(base())
    d["sampling"] = {"spp": tol.MAX_SPP + 1}
    with pytest.raises(SceneError) as e:
        tracer.scene_from_dict(d)
    msg = _render_error(time_budget=1.0, spp=tol.MAX_SPP + 1)
    assert msg is not None and _explanation(e.value) in msg, msg


def test05_render_only_options_are_rules_of_the_table():
    bad = [("min_weight", 1), ("min_weight", -0.1), ("min_weight", "0.1"), ("pass_lanes", 0),
           ("pass_lanes", True), ("batch_spp", tol.MAX_BATCH_SPP + 1), ("batch_spp", 0),
           ("time_budget", 0), ("time_budget", float("inf")), ("target_error", -1),
           ("target_error", "small"), ("integrator", "path"), ("edge_samples", -1),
           ("edge_samples", float("nan")), ("edge_samples", "many"),
           ("edge_samples", tol.MAX_EDGE_DENSITY * 2)]
    for name, v in bad:
        with pytest.raises(ValueError, match=f"^{name} must be"):
            schema.check_arg(name, v)
    for name, v in [("min_weight", 0), ("min_weight", 0.999), ("pass_lanes", 1),
                    ("batch_spp", tol.MAX_BATCH_SPP), ("time_budget", 1e-3), ("integrator", "singlepath"),
                    ("edge_samples", 0), ("edge_samples", 64)]:
        schema.check_arg(name, v)
    _check_options("whitted", 1, 0.0)
    with pytest.raises(ValueError, match="^min_weight must be a number >= 0 and < 1, got 1$"):
        _check_options("whitted", 1, 1)
    with pytest.raises(ValueError, match="^edge_samples must be"):
        _check_options("singlepath", 1, None, edge_samples=-3)


# (scene-file shape, field, bad value): geometry keys checked by their scene-file name
GEOMETRY = [
    ({"type": "sphere", "center": [0, 0, 0], "radius": 1}, "radius", 0),
    ({"type": "sphere", "center": [0, 0, 0], "radius": 1}, "radius", 1e-10),     # float32 min length
    ({"type": "sphere", "center": [0, 0, 0], "radius": 1}, "center", [0, 0, 2e12]),
    ({"type": "cylinder", "center": [0, 0, 0], "axis": [0, 1, 0], "radius": 1, "height": 1},
     "height", -1),
    ({"type": "cylinder", "center": [0, 0, 0], "axis": [0, 1, 0], "radius": 1, "height": 1},
     "axis", [0, 0, 0]),
    ({"type": "triangle", "v0": [0, 0, 0], "v1": [1, 0, 0], "v2": [0, 1, 0]}, "v1", [1, 0]),
    ({"type": "triangle", "v0": [0, 0, 0], "v1": [1, 0, 0], "v2": [0, 1, 0], "uv0": [0, 0]}, "uv0",
     [0, 0, 0]),
]


@pytest.mark.parametrize("shape,field,bad", GEOMETRY, ids=[f"{g[1]}={g[2]}" for g in GEOMETRY])
def test06_geometry_fields_are_checked_by_their_scene_file_name(shape, field, bad):
    """What params' geometry keys use: schema.check(reader, key, value)."""
    d = scene_dict([{**shape, field: bad, "material": mat()}], width=8, height=8)
    with pytest.raises(SceneError) as ef:
        tracer.scene_from_dict(d)
    key = f"scene.shapes[0].{field}"
    with pytest.raises(SceneError) as et:
        schema.check(schema.Reader("<parameters>"), key, bad)
    assert ef.value.path == et.value.path and ef.value.detail == et.value.detail, \
        (str(ef.value), str(et.value))
    assert schema.check(schema.Reader("<parameters>"), key, shape[field]) is not None


def test07_a_name_that_means_two_things_is_told_apart_by_its_parent():
    assert schema.rule_name("camera.height") == "camera.height"          # pixels
    assert schema.rule_name("scene.shapes[3].height") == "height"        # a cylinder's half length
    assert schema.rule_name("scene.shapes[0].transform.scale") == "scale"
    r = schema.Reader("<parameters>")
    assert schema.check(r, "camera.height", 10.0) == 10
    assert schema.check(r, "scene.shapes[3].height", 0.25) == 0.25
    with pytest.raises(SceneError, match="integer"):
        schema.check(r, "camera.height", 0.25)
    assert schema.check(r, "scene.shapes[0].transform.scale", 2) == (2.0, 2.0, 2.0)
    with pytest.raises(SceneError, match="non-zero"):
        schema.check(r, "scene.shapes[0].transform.scale", [1, 0, 1])
    assert set(schema.RULES) >= {"spp", "seed", "fov", "exposure", "refractiveindex", "nbounces",
                                 "min_weight", "batch_spp", "time_budget", "radius", "v0", "uv2"}


# --- no limit outside tolerances.py -------------------------------------------------------------

CHECKING_MODULES = ("tracer/scene/parse.py", "tracer/params.py", "tracer/renderer/render.py",
                    "tracer/renderer/adaptive.py", "tracer/sampling.py")
# every limit of the schema, and the drifted spellings of them (2**32 was "seed < 2**32")
LIMIT_NAMES = ("MAX_SPP", "MAX_SEED", "MAX_BATCH_SPP", "DEFAULT_PROGRESSIVE_SPP", "MAX_FOV_DEGREES",
               "MAX_SPECULAR_EXPONENT", "MAX_REFRACTIVE_INDEX", "MAX_RESOLUTION", "MAX_PIXELS",
               "MAX_NBOUNCES", "MIN_PARALLEL_SINE", "PLANE_COPLANAR_REL", "MIN_TRIANGLE_AREA_REL")
FORBIDDEN = {getattr(tol, n): n for n in LIMIT_NAMES} | {2**32: "MAX_SEED + 1"}


def _constants(tree, src=None):
    """(value, line) of every maximal constant numeric expression (1 << 20, 2**32 - 1, 1e-6).
    With `src`, hexadecimal literals (hash constants and bit masks such as
    0xFFFFFFFF) are left out: they are bit patterns, not limits."""
    out = []
    # (a literal's first characters from its line: ast.get_source_segment
    # splits the whole source at every call, 3.5 s for this test)
    lines = src.splitlines() if src is not None else None

    def const(node):
        if isinstance(node, ast.Constant):
            if lines is not None and \
                    lines[node.lineno - 1][node.col_offset:node.col_offset + 2].lower() == "0x":
                return False
            return isinstance(node.value, (int, float)) and not isinstance(node.value, bool)
        if isinstance(node, ast.BinOp):
            return const(node.left) and const(node.right)
        if isinstance(node, ast.UnaryOp):
            return const(node.operand)
        return False

    def walk(node):
        if const(node):
            out.append((eval(compile(ast.Expression(node), "<const>", "eval")), node.lineno))
            return
        for child in ast.iter_child_nodes(node):
            walk(child)
    walk(tree)
    return out


def test08_no_limit_literal_outside_tolerances():
    assert 65536 in FORBIDDEN and 1 << 20 in FORBIDDEN and 1e-6 in FORBIDDEN and 180 in FORBIDDEN
    found = []
    for rel in CHECKING_MODULES:
        src = open(os.path.join(ROOT, rel)).read()
        found += [f"{rel}:{line}: {v!r} (tolerances.{FORBIDDEN[v]})"
                  for v, line in _constants(ast.parse(src), src) if v in FORBIDDEN]
    assert not found, "limits written out instead of named:\n" + "\n".join(found)


def test09_the_schema_takes_every_limit_from_tolerances():
    """Every bound of a rule is 0, 1 (non-negative, a fraction) or a named
    constant of tolerances, and the rule table's source has no other number."""
    src = open(os.path.join(ROOT, "tracer/schema.py")).read()
    named = {n: v for n, v in vars(tol).items() if n.isupper()}
    for name, rule in schema.RULES.items():
        for b in (rule.lo, rule.hi):
            if b in (None, 0, 1):
                continue
            hits = [n for n, v in named.items() if v == b and f"tol.{n}" in src]
            assert hits, f"{name}: bound {b!r} is not a named constant of tolerances"
    tree = ast.parse(src)
    table = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and getattr(n.targets[0], "id", "") == "RULES")
    # counts (a vector's length, v0..v3) and the definitional bounds only
    assert {v for v, _ in _constants(table)} <= {0, 1, 2, 3, 4}


def test09_a_python_argument_is_quoted_as_python_writes_it():
    """integrator=None was reported as "got null" (JSON's word); None is
    now the default integrator (as in Mitsuba), and a bad value is quoted
    as Python writes it."""
    s = tracer.scene_from_dict(base())
    with pytest.raises(ValueError, match="integrator must be one of .*, got 'path'$"):
        tracer.render(s, integrator="path")
    with pytest.raises(ValueError, match="min_weight must be .*, got True$"):
        tracer.render(s, min_weight=True)
    assert tracer.render(s, integrator=None).stats["integrator"] == "whitted"
    d = copy.deepcopy(base())
    d["scene"]["shapes"][0]["material"]["isrefractive"] = 2
    with pytest.raises(SceneError, match=r"expected true or false \(or 0 or 1\), got 2"):
        tracer.scene_from_dict(d)
