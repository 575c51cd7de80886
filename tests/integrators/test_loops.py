"""Each symbolic loop's body is traced once per render.

Dr.Jit 1.5 traces a loop body a second time when, after the first trace, it
finds loop-invariant state ("re-recording loop ... to eliminate k/n redundant
loop state variables", at LogLevel.Debug), and @dr.syntax makes every
variable a loop reads part of its state. The traversal sits inside the
shading and integrator loops, so each redundant variable doubled the Python
time of all the loops inside it (a fit step of examples/fit_camera.py:
141-173 -> 86-89 ms). These renders read Dr.Jit's log and fail on any
re-trace; with derivatives, only the lights loop may re-trace (it keeps the
hit's values in its state: as values read from outside, Dr.Jit 1.5 drops
their forward-mode derivatives) and Dr.Jit's backward replay of the
single-path loop.

(Written with a test on the showcase, whose camera derivative met a
TypeError in face_jump: tests/diff/test_edges.py's half-mirror triangle
now checks that derivative.)"""
import os

import drjit as dr
import numpy as np
import pytest

import tracer
from tracer.accel import traverse
from tracer.accel.traverse import closest_hit

from conftest import SCENES, mat, scene_dict

RETRACE = "re-recording loop"


def traced_log(capfd, fn):
    """What Dr.Jit logs at LogLevel.Debug (to stdout) while fn() runs."""
    capfd.readouterr()
    dr.set_log_level(dr.LogLevel.Debug)
    try:
        fn()
    finally:
        dr.set_log_level(dr.LogLevel.Warn)
    return capfd.readouterr().out


@pytest.mark.parametrize("bvh", [True, False])
@pytest.mark.parametrize("integrator", ["whitted", "singlepath"])
@pytest.mark.parametrize("name", ["showcase.json", "05_blinn_phong.json", "06_reflection.json",
                                  "07_refraction.json"])
def test01_renders_trace_each_loop_once(capfd, monkeypatch, name, integrator, bvh):
    """Through the BVH and, for the scenes of at most traverse.UNROLL_MAX
    primitives, without it (bvh=False: the default there; with it forced,
    their traversal loops are checked too)."""
    s = tracer.load_scene(os.path.join(SCENES, name), width=24, height=18)
    if bvh:
        monkeypatch.setattr(traverse, "UNROLL_MAX", 0)
    elif not traverse.unrolls(s):
        pytest.skip("traced through its BVH either way")
    log = traced_log(capfd, lambda: tracer.render(s, spp=2, integrator=integrator).numpy())
    assert "jit_eval" in log              # the log was read
    if bvh:
        assert "jit_var_loop" in log      # the loops were traced
    assert RETRACE not in log, [l for l in log.splitlines() if RETRACE in l]


def test02_with_derivatives_only_the_lights_loop_retraces(capfd):
    """A reverse-mode step w.r.t. the camera (edge terms: their walks and
    jumps trace the traversal too, and the shadow boundaries) and a colour,
    on a sphere over a floor."""
    s = tracer.scene_from_dict(scene_dict(
        [{"type": "sphere", "center": [0, 0, 0], "radius": 0.5, "material": mat((0.8, 0.3, 0.2))},
         {"type": "plane", "v0": [-2, -0.5, -2], "v1": [-2, -0.5, 2], "v2": [2, -0.5, 2],
          "v3": [2, -0.5, -2], "material": mat((0.7, 0.7, 0.7))}], width=24, height=18))
    p = tracer.traverse(s)
    opt = tracer.opt.Adam(lr=0.01)
    opt["camera.position"] = np.ravel(p["camera.position"]).tolist()
    opt["scene.shapes[0].material.diffusecolor"] = p["scene.shapes[0].material.diffusecolor"]
    p.update(opt)

    def step():
        img = tracer.render(s, spp=2, integrator="singlepath")
        dr.backward(dr.mean(img.tensor.array, axis=None))
        dr.eval(dr.grad(opt["camera.position"]))
        assert img.stats["edges"]["edge_samples"] > 0
    log = traced_log(capfd, step)
    assert "jit_var_loop" in log
    retraced = {l.split('"')[1] for l in log.splitlines() if RETRACE in l}
    # (and Dr.Jit's own replay of the single-path loop in the backward pass,
    # whose state it makes itself)
    assert retraced <= {"tracer_lights", "tracer_singlepath [ad, bwd, replay]"}, retraced
    assert np.all(np.isfinite(dr.grad(opt["camera.position"]).numpy()))


@pytest.mark.parametrize("coherent", [False, True])
def test03_top_level_traversals_trace_once(capfd, rng, coherent):
    """The persistent schedule (random directions) and the while-while
    packet step (coherent rays: its two inner loops) at top level, above
    PERSISTENT_MIN rays; both give the plain packet schedule's hits."""
    s = tracer.load_scene(os.path.join(SCENES, "showcase.json"), width=24, height=18)
    t = tracer.T()
    n = 70000
    cam = s.camera
    if coherent:                 # a fan of rays from the camera across the image
        x = t.Float(np.linspace(-0.5, 0.5, n))
        D = dr.normalize(cam.forward + x * cam.right + 0.2 * x * cam.up)
    else:
        d = rng.normal(size=(3, n))
        D = t.Array3f(*(t.Float(x) for x in d / np.linalg.norm(d, axis=0)))
    o = cam.origin + dr.zeros(t.Array3f, n)
    hits = {}

    def trace():
        hits["h"] = closest_hit(s, s.features, o, D)
        dr.eval(hits["h"].t)
    log = traced_log(capfd, trace)
    assert "jit_var_loop" in log
    assert ("tracer_traverse_persistent" in log) is not coherent
    assert RETRACE not in log, [l for l in log.splitlines() if RETRACE in l]
    packet = closest_hit(s, s.features, o, D, schedule="packet")
    assert np.array_equal(hits["h"].t.numpy(), packet.t.numpy())
    assert np.array_equal(hits["h"].prim_ref.numpy(), packet.prim_ref.numpy())
    assert 0 < np.isfinite(packet.t.numpy()).sum() < n
