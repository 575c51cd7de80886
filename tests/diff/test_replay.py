"""The edge terms' device stages replayed from recordings (tracer.diff.replay):
the same jumps bit for bit as traced in Python, one recording per stage and
bucketed width however the sample counts move, and no kernel compiled after
a fit's first step."""
import drjit as dr
import numpy as np
import pytest

import tracer
from tracer.diff import edges, replay, shadow_edges

from conftest import mat, scene_dict


def test01_bucket_is_the_next_power_of_two():
    assert replay.bucket(1) == replay.BUCKET_MIN
    assert replay.bucket(replay.BUCKET_MIN + 1) == 2 * replay.BUCKET_MIN
    for m in (300, 1000, 1024, 1025, 13191, 70000):
        w = replay.bucket(m)
        assert w >= m and w & (w - 1) == 0 and w < 2 * max(m, replay.BUCKET_MIN)
    p = replay.padded(np.arange(6).reshape(3, 2), 5)
    assert p.shape == (5, 2) and np.array_equal(p[3:], [[4, 5], [4, 5]])


def _scene():
    # a mirror-free scene with every kind of jump: a triangle (face_jump), a
    # sphere (jump_across) and the shadows both cast on a floor
    return tracer.scene_from_dict(scene_dict(
        [{"type": "sphere", "center": [-0.4, 0.0, 0.2], "radius": 0.35,
          "material": mat((0.8, 0.3, 0.2))},
         {"type": "triangle", "v0": [0.1, -0.3, 0.0], "v1": [0.8, -0.3, 0.1], "v2": [0.4, 0.5, 0.0],
          "material": mat((0.2, 0.6, 0.3))},
         {"type": "plane", "v0": [-2, -0.5, -2], "v1": [-2, -0.5, 2], "v2": [2, -0.5, 2],
          "v3": [2, -0.5, -2], "material": mat((0.7, 0.7, 0.7))}],
        lights=[{"type": "pointlight", "position": [0.5, 2.0, -1.5], "intensity": [1, 1, 1]}],
        width=40, height=30))


def _steps(monkeypatch, plain, n=3):
    """n reverse-mode steps w.r.t. the camera and the light; returns each
    step's jumps (face_jump, jump_across, shadow_jump) as numpy, and the scene."""
    if plain:              # every stage traced in Python, as before tracer.diff.replay
        monkeypatch.setattr(replay, "stage", lambda sc, key, body, *args: body(sc, *args))
    got = []
    for mod, name in ((edges, "face_jump"), (edges, "jump_across"), (shadow_edges, "shadow_jump")):
        fn = getattr(mod, name)

        def wrapped(*a, _fn=fn, _name=name, **k):
            j = _fn(*a, **k)
            got.append((_name, np.array([j[c].numpy() for c in range(3)])))
            return j
        monkeypatch.setattr(mod, name, wrapped)
    s = _scene()
    p = tracer.traverse(s)
    opt = tracer.opt.Adam(lr=0.02)
    opt["camera.position"] = np.ravel(p["camera.position"]).tolist()
    opt["scene.lightsources[0].position"] = [0.5, 2.0, -1.5]
    compiled = []
    for step in range(n):
        p.update(opt)
        img = tracer.render(s, spp=2, integrator="singlepath", seed=step)
        compiled.append(img.stats["kernels_compiled"])
        dr.backward(dr.mean(dr.square(img.tensor.array), axis=None))
        opt.step()
    monkeypatch.undo()
    return got, s, compiled


def test02_replayed_stages_give_the_traced_jumps_bit_for_bit(monkeypatch):
    traced, _, _ = _steps(monkeypatch, plain=True)
    replayed, s, compiled = _steps(monkeypatch, plain=False)
    assert [n for n, _ in traced] == [n for n, _ in replayed]
    assert {n for n, _ in traced} == {"face_jump", "jump_across", "shadow_jump"}
    for (name, a), (_, b) in zip(traced, replayed):
        assert a.shape == b.shape and np.any(a != 0), name
        assert np.array_equal(a, b), name
    # one recording per stage and width, kept on the scene, none after the first step
    stages = {k: fn for k, fn in s._frozen_renders.items() if k[0][0] == "edge stage"}
    assert {k[0][1] for k in stages} >= {"face jump", "jump across", "shadow receivers",
                                         "shadow jump"}
    assert all(fn.n_recordings == 1 for fn in stages.values())
    assert compiled[1:] == [0] * (len(compiled) - 1), compiled
