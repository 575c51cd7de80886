"""The edge terms' device stages replayed from recordings (tracer.diff.replay):
the same jumps bit for bit as traced in Python, one recording per stage and
bucketed width however the sample counts move, and no kernel compiled after
a fit's first step."""
import drjit as dr
import numpy as np
import pytest

import tracer
from tracer.diff import chain_edges, edges, replay, shadow_edges

from conftest import mat, scene_dict


def test01_bucket_rounds_up_to_four_widths_an_octave():
    assert replay.bucket(1) == replay.BUCKET_MIN
    assert replay.bucket(replay.BUCKET_MIN + 1) == replay.BUCKET_MIN + replay.BUCKET_MIN // 4
    widths = set()
    for m in list(range(1, 5000, 7)) + [13191, 70000, 290662, 1 << 21]:
        w = replay.bucket(m)
        assert m <= w and (w <= replay.BUCKET_MIN or w <= 1.25 * m), (m, w)
        widths.add(w)
        top = 1 << (w - 1).bit_length()          # w is k/8 of the next power of two, k = 5..8
        assert w % (top // 8) == 0 and w > top // 2, (m, w)
    # four widths an octave: 256, then 4 each in (256, 512] .. (2048, 4096]
    assert len([w for w in widths if w <= 5000]) == 1 + 4 * 4, sorted(widths)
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


def _glass_scene():
    # a glass sphere over stripes: the chain edges' walks (a stage per vertex)
    stripes = [{"type": "plane", "v0": [x, -1, 1.5], "v1": [x, 1, 1.5], "v2": [x + 0.25, 1, 1.5],
                "v3": [x + 0.25, -1, 1.5], "material": mat(((x + 1) % 1, 0.4, 0.6))}
               for x in (-1.0, -0.5, 0.0, 0.5)]
    return tracer.scene_from_dict(scene_dict(
        [{"type": "sphere", "center": [0, 0, 0], "radius": 0.5,
          "material": mat((1, 1, 1), kd=0.0, ks=0.0, isrefractive=True, refractiveindex=1.4)}]
        + stripes, width=32, height=32, nbounces=3))


JUMPS = ((edges, "face_jump"), (edges, "jump_across"), (shadow_edges, "shadow_jump"))


def _steps(monkeypatch, plain, n=3, make=None, keys=("camera.position",
                                                     "scene.lightsources[0].position"),
           jumps=JUMPS):
    """n reverse-mode steps w.r.t. the camera and the light (seeds 0..n-1:
    the sample counts change); returns each step's jumps (face_jump,
    jump_across, shadow_jump) as numpy, the scene and what each compiled."""
    if plain:              # every stage traced in Python, as before tracer.diff.replay
        monkeypatch.setattr(replay, "stage",
                            lambda sc, key, body, *args, state=None: body(sc, *args))
    got = []
    for mod, name in jumps:
        fn = getattr(mod, name)

        def wrapped(*a, _fn=fn, _name=name, **k):
            j = _fn(*a, **k)
            got.append((_name, np.array([j[c].numpy() for c in range(3)])))
            return j
        monkeypatch.setattr(mod, name, wrapped)
    s = (make or _scene)()
    p = tracer.traverse(s)
    # (lr 0: the values stay put, opaque after the first step as in a fit;
    # moved, they would differ in their last digits from run to run, since
    # the backward pass adds its gradients with atomics in thread order)
    opt = tracer.opt.Adam(lr=0.0)
    for k in keys:
        v = np.ravel(p[k])
        opt[k] = v.tolist() if len(v) > 1 else float(v[0])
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


def test03_the_chain_walks_replay_the_traced_jumps_too(monkeypatch):
    kw = dict(make=_glass_scene, keys=("scene.shapes[0].material.refractiveindex",),
              jumps=((chain_edges, "_jump"),))
    traced, _, _ = _steps(monkeypatch, plain=True, **kw)
    replayed, s, compiled = _steps(monkeypatch, plain=False, **kw)
    assert len(traced) == len(replayed) == 3
    for (_, a), (_, b) in zip(traced, replayed):
        assert a.shape == b.shape and np.any(a != 0)
        assert np.array_equal(a, b)
    walks = [fn for k, fn in s._frozen_renders.items() if k[0][:2] == ("edge stage", "chain walk")]
    assert len(walks) >= 4 and all(fn.n_recordings == 1 for fn in walks)
    assert compiled[1:] == [0] * (len(compiled) - 1), compiled
