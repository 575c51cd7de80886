"""tracer.opt: Adam and SGD over traverse() keys converge on known minima,
keep every value in its key's range (so params.update accepts each step),
honour per-key learning rates, reset a key's state when it is re-assigned,
and compile no kernel after the first steps of a render fit."""
import os
import warnings

import drjit as dr
import drjit.opt
import numpy as np
import pytest

import tracer
from conftest import ROOT, mat, scene_dict

POS = "scene.lightsources[0].position"
INTENSITY = "scene.lightsources[0].intensity"
KD = "scene.shapes[0].material.kd"
REFL = "scene.shapes[0].material.reflectivity"
ETA = "scene.shapes[0].material.refractiveindex"
COLOR = "scene.shapes[0].material.diffusecolor"
RADIUS = "scene.shapes[0].radius"
TEXTURE = "scene.shapes[0].material.texture"


def sphere_scene(width=24, height=16, **material):
    shapes = [{"type": "sphere", "center": [0, 0, 0.5], "radius": 0.8,
               "material": mat((0.8, 0.6, 0.4), ks=0.0, **material)},
              {"type": "plane", "v0": [-3, -0.8, -2], "v1": [3, -0.8, -2], "v2": [3, -0.8, 4],
               "v3": [-3, -0.8, 4], "material": mat((0.7, 0.7, 0.7), ks=0.0)}]
    return tracer.scene_from_dict(scene_dict(shapes, width=width, height=height, nbounces=2,
                                             lights=[{"type": "pointlight", "position": [1, 2, -2],
                                                      "intensity": [1, 1, 1]}]), file="test_opt")


def quadratic(opt, p_min, kd_min):
    t = tracer.T()
    return dr.squared_norm(opt[POS] - t.Array3f(*p_min)) + 3 * dr.square(opt[KD] - kd_min)


def as_np(v):
    return np.asarray(v.numpy(), dtype=np.float64).reshape(-1)


def jit_compiles(fn):
    """(how many JIT kernels fn compiled, their hashes) from Dr.Jit's kernel
    history (the hashes too: a kernel loaded from the on-disk cache is a
    cache hit, but a value baked in as a literal would change its hash)."""
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()
        fn()
        dr.sync_thread()
        h = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    return sum(1 for k in h if not k["cache_hit"]), tuple(k["hash"] for k in h)


@pytest.mark.parametrize("make", [lambda: tracer.opt.Adam(lr=0.05),
                                  lambda: tracer.opt.SGD(lr=0.05, momentum=0.8)],
                         ids=["adam", "sgd_momentum"])
def test01_quadratic_converges(make):
    opt = make()
    opt[POS] = (1.0, 2.0, -1.0)                  # as params returns it: a tuple
    opt[KD] = 0.2
    p_min, kd_min = (0.3, -0.2, 0.5), 0.7
    for it in range(300):
        dr.backward(quadratic(opt, p_min, kd_min))
        opt.step()
        if it == 150 and isinstance(opt, tracer.opt.Adam):
            opt.set_learning_rate(0.005)         # Adam's steps are ~lr: a smaller one to settle
    assert np.allclose(as_np(opt[POS]), p_min, atol=2e-3)
    assert abs(as_np(opt[KD])[0] - kd_min) < 2e-3
    assert dr.grad_enabled(opt[POS]) and type(opt[POS]) is tracer.T().Array3f


def test02_clamped_to_the_rules_range_and_update_accepts():
    scene = sphere_scene(isreflective=True, reflectivity=0.9, isrefractive=True,
                         refractiveindex=0.05)
    params = tracer.traverse(scene)
    opt = tracer.opt.SGD(lr=1.0)
    for k in (REFL, ETA, COLOR, RADIUS, KD):
        opt[k] = params[k]
    for _ in range(3):
        # every gradient pushes its value out of range: reflectivity up, the
        # rest down (a step of 1 per unit gradient)
        loss = -opt[REFL] + opt[ETA] + dr.sum(opt[COLOR]) + 5 * opt[RADIUS] + opt[KD]
        dr.backward(loss)
        opt.step()
        params.update(opt)                       # no SceneError
    assert as_np(opt[REFL])[0] == 1.0
    assert 0 < as_np(opt[ETA])[0] <= 1e-5
    assert np.all(as_np(opt[COLOR]) == 0) and as_np(opt[KD])[0] == 0
    r = as_np(opt[RADIUS])[0]
    assert 0 < r <= 1e-5
    assert params[RADIUS] is opt[RADIUS] and abs(scene.desc.shapes[0].params["radius"] - r) < 1e-12
    img = tracer.render(scene, integrator="singlepath", spp=1, seed=0)
    assert np.all(np.isfinite(img.numpy()))


def test03_texture_values_are_clamped_too():
    scene = sphere_scene()
    params = tracer.traverse(scene)
    opt = tracer.opt.Adam(lr=1.0)
    opt[TEXTURE] = np.full((4, 8, 3), 0.5, np.float32)
    dr.backward(dr.sum(opt[TEXTURE].array))
    opt.step()
    assert opt[TEXTURE].shape == (4, 8, 3) and np.all(opt[TEXTURE].numpy() == 0)
    params.update(opt)


def test04_per_key_learning_rates():
    opt = tracer.opt.Adam(lr=0.1, lr_per_key={KD: 0.0})
    opt[POS] = [1.0, 1.0, 1.0]
    opt[KD] = 0.2
    for _ in range(5):
        dr.backward(quadratic(opt, (0, 0, 0), 0.7))
        opt.step()
    assert as_np(opt[KD])[0] == np.float32(0.2)                   # lr 0: stays put
    assert np.all(as_np(opt[POS]) < 0.6)                          # the default lr moved it
    opt[KD] = 0.3                                                 # re-assigned: its lr stays 0
    opt.set_learning_rate({POS: 0})
    before = as_np(opt[POS])
    dr.backward(quadratic(opt, (0, 0, 0), 0.7))
    opt.step()
    assert np.array_equal(as_np(opt[POS]), before) and as_np(opt[KD])[0] == np.float32(0.3)
    opt.set_learning_rate({KD: None})                             # back to the default 0.1
    dr.backward(quadratic(opt, (0, 0, 0), 0.7))
    opt.step()
    assert abs(as_np(opt[KD])[0] - 0.4) < 1e-4                    # Adam's first step: lr
    with pytest.raises(KeyError, match="scene.shapes\\[3\\]"):
        opt.set_learning_rate({"scene.shapes[3].material.kd": 0.1})
    with pytest.raises(ValueError):
        tracer.opt.SGD(lr=-1)


def test05_reassigning_a_key_resets_its_state():
    opt = tracer.opt.Adam(lr=0.05)
    opt[KD] = 0.2
    opt[POS] = [0.0, 0.0, 0.0]
    for _ in range(40):
        dr.backward(quadratic(opt, (0.5, 0.5, 0.5), 0.7))
        opt.step()
    # Adam's first step from fresh moments is lr * sign(g), whatever the
    # gradient's size: so re-assigned at 5, kd moves to 5 - lr exactly
    opt[KD] = 5.0
    dr.backward(quadratic(opt, (0.5, 0.5, 0.5), 0.7))
    opt.step()
    assert abs(as_np(opt[KD])[0] - 4.95) < 1e-5
    assert len(opt) == 2 and KD in opt and set(opt.keys()) == {KD, POS}
    del opt[POS]
    assert POS not in opt and len(opt) == 1


def test06_no_gradient_stays_put_and_warns_once():
    opt = tracer.opt.Adam(lr=0.1)
    opt[KD] = 0.2
    opt[REFL] = 0.5                       # not in the loss
    with pytest.warns(RuntimeWarning, match="reflectivity got no gradient"):
        dr.backward(dr.square(opt[KD] - 0.7))
        opt.step()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dr.backward(dr.square(opt[KD] - 0.7))
        opt.step()
    assert as_np(opt[REFL])[0] == 0.5 and as_np(opt[KD])[0] > 0.35
    # a non-finite gradient component counts as 0 (warned), the finite ones step
    opt[POS] = [0.0, 0.0, 0.0]
    t = tracer.T()
    with pytest.warns(RuntimeWarning, match="non-finite"):
        dr.backward(dr.sum(opt[POS] * t.Array3f(1.0, float("nan"), 1.0)))
        opt.step()
    p = as_np(opt[POS])
    assert abs(p[0] + 0.1) < 1e-5 and p[1] == 0 and abs(p[2] + 0.1) < 1e-5


def test07_bad_keys_and_values():
    params = tracer.traverse(sphere_scene())
    opt = tracer.opt.Adam(lr=0.1)
    with pytest.raises(KeyError, match="kdd"):
        opt["scene.shapes[0].material.kdd"] = 0.5           # no scene file has this value
    with pytest.raises(TypeError, match="camera.exposure.*displayed image"):
        opt["camera.exposure"] = 1.0                         # display only: no derivative
    opt["camera.fov"] = 40.0                                  # the camera's values fit (issue 21)
    with pytest.raises(TypeError, match="isreflective"):
        opt["scene.shapes[0].material.isreflective"] = True
    with pytest.raises(tracer.SceneError, match="reflectivity"):
        opt[REFL] = 1.5                                       # checked by the scene file's rule
    with pytest.raises(ValueError, match="width 2"):
        opt[KD] = tracer.T().Float(0.1, 0.2)
    opt["scene.shapes[7].material.kd"] = 0.5                 # a valid name, but this scene has 2 shapes
    opt[KD] = 0.4
    with pytest.raises(KeyError, match=r"scene\.shapes\[7\]\.material\.kd"):
        params.update(opt)
    assert params[KD] == 0.9                                  # nothing was set


def test08_render_fit_recovers_kd_without_recompiling():
    scene = sphere_scene()
    params = tracer.traverse(scene)
    true_kd = 0.7
    params[KD] = true_kd
    params.update()
    target = tracer.render(scene, integrator="singlepath", spp=32, seed=1000).tensor
    opt = tracer.opt.Adam(lr=0.05)
    opt[KD] = 0.3
    render_compiles, other_compiles, hashes = [], [], []
    for it in range(20):
        n_update, h_update = jit_compiles(lambda: params.update(opt))
        img = tracer.render(scene, integrator="singlepath", spp=8, seed=it)

        def backward_and_step():
            dr.backward(dr.mean(dr.square(img.tensor.array - target.array)))
            opt.step()
        n_step, h_step = jit_compiles(backward_and_step)
        opt.set_learning_rate(0.05 * 0.92 ** (it + 1))      # a new rate compiles nothing either
        render_compiles.append(img.stats["kernels_compiled"])
        other_compiles.append(n_update + n_step)
        hashes.append((h_update, tuple(img.stats["kernel_hashes"]), h_step))
    # from the second iteration on: no compile, the same kernels (update, render, backward + step)
    assert all(n == 0 for n in render_compiles[1:]), render_compiles
    assert all(n == 0 for n in other_compiles[1:]), other_compiles
    assert len(set(hashes[1:])) == 1
    kd = as_np(opt[KD])[0]
    assert abs(kd - true_kd) < 0.05 * true_kd, kd


def test09_a_mesh_scale_and_the_camera_step_like_any_vector():
    """Issue 21 made a mesh's scale and the camera's values differentiable;
    the optimizer steps them (a scale given as one number becomes a
    3-vector) and params.update(opt) applies the step."""
    sc = tracer.load_scene(os.path.join(ROOT, "scenes", "11_chair.json"), width=16, height=12)
    p = tracer.traverse(sc)
    key = next(k for k in p.keys() if k.endswith("transform.scale"))
    opt = tracer.opt.SGD(lr=0.1)
    opt[key] = 1.0
    opt["camera.fov"] = p["camera.fov"]
    t = tracer.T()
    dr.set_grad(opt[key], t.Array3f(1.0, -1.0, 0.5))
    dr.set_grad(opt["camera.fov"], t.Float(2.0))
    opt.step()
    p.update(opt)
    value = lambda k: np.asarray(dr.detach(p[k]).numpy(), np.float64).ravel()
    assert value(key) == pytest.approx([0.9, 1.1, 0.95], abs=1e-6)
    assert value("camera.fov") == pytest.approx([45.0 - 0.2], abs=1e-5)
    p.detach()
    assert p[key] == pytest.approx((0.9, 1.1, 0.95), abs=1e-6)      # plain again


def _fit_run(scene, keys, start, target, steps, recorded, loss=None, decorrelate=False):
    """Losses and final values of tracer.opt.Fit on `scene` from `start`
    ({key: value}); recorded=False forces the plain loop (the one the
    class's docstring says a recorded step equals)."""
    import tracer.params as P
    opt = tracer.opt.Adam(lr=0.05)
    for k in keys:
        opt[k] = start[k]
    loss = loss or (lambda img, ref: dr.mean(dr.square(img.array - ref.array), axis=None))
    fit = tracer.opt.Fit(scene, opt, loss, spp=4, decorrelate=decorrelate)
    attach = P.recorded_attach
    if not recorded:
        P.recorded_attach = lambda k: (None, "forced plain")
    try:
        losses, compiled = [], []
        for it in range(steps):
            n, _ = jit_compiles(lambda: losses.append(float(fit.step(it, target)[0])))
            compiled.append(n)
    finally:
        P.recorded_attach = attach
    return losses, {k: as_np(opt[k]) for k in keys}, fit, compiled


@pytest.mark.parametrize("keys", [[COLOR, INTENSITY], [KD, "scene.backgroundcolor"]],
                         ids=["colour+intensity", "kd+background"])
def test10_a_recorded_fit_steps_as_the_plain_loop(keys):
    """tracer.opt.Fit replays a recording of render + loss + backward for
    shading values: the same losses (up to a reduction's order of sums) and
    the same values after 8 steps as the plain loop, nothing compiled after
    the first step, and the scene holds the values after finish()."""
    scene = sphere_scene()
    p = tracer.traverse(scene)
    target = tracer.render(scene, integrator="singlepath", spp=16, seed=99).tensor
    start = {COLOR: (0.3, 0.5, 0.9), INTENSITY: (0.6, 0.7, 0.8), KD: 0.3,
             "scene.backgroundcolor": (0.2, 0.1, 0.3)}
    rec = _fit_run(scene, keys, start, target, 8, True)
    plain = _fit_run(sphere_scene(), keys, start, target, 8, False)
    assert rec[2].recorded and rec[2].reason is None
    assert not plain[2].recorded
    assert rec[0] == pytest.approx(plain[0], rel=1e-4)
    assert rec[0][-1] < 0.5 * rec[0][0]                   # it fits
    for k in keys:
        assert rec[1][k] == pytest.approx(plain[1][k], abs=1e-5), k
    assert all(n == 0 for n in rec[3][1:]), rec[3]
    rec[2].finish()
    assert np.asarray(p[keys[0]], dtype=np.float64).reshape(-1) == \
        pytest.approx(rec[1][keys[0]], abs=1e-6)
    assert not dr.grad_enabled(scene.mat["kd"]) and not dr.grad_enabled(scene.background)


def test10a_a_light_position_fit_replays_the_shading_and_adds_the_shadow_edges():
    """A light's position: Fit replays the render, the loss and the
    shading's backpropagation, returning dL/dimage, and traces the shadow
    boundaries' edge term, backpropagated with it: the plain loop's losses
    and values after 8 steps (the sums in another order), nothing compiled
    after the first step; with decorrelate too (the edge term that of the
    second render, which carries the derivatives)."""
    from fit_light import scene_data           # examples/: a sphere's shadow on a floor
    key = "scene.lightsources[0].position"
    make = lambda: tracer.scene_from_dict(scene_data(24, 24), file="fit_light")
    scene = make()
    p = tracer.traverse(scene)
    target = tracer.render(scene, integrator="singlepath", spp=16, seed=99).tensor
    start = {key: tuple(np.asarray(p[key], np.float64) + [0.3, -0.2, 0.25])}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")      # (the light's derivative: what each part covers)
        rec = _fit_run(scene, [key], start, target, 8, True)
        plain = _fit_run(make(), [key], start, target, 8, False)
        dec = _fit_run(make(), [key], start, target, 4, True, decorrelate=True)
        dec_plain = _fit_run(make(), [key], start, target, 4, False, decorrelate=True)
    assert rec[2].recorded and rec[2].reason is None
    assert not plain[2].recorded
    assert rec[0] == pytest.approx(plain[0], rel=1e-5)
    assert rec[1][key] == pytest.approx(plain[1][key], abs=1e-5)
    assert rec[0][-1] < 0.7 * rec[0][0]                   # it fits
    assert all(n == 0 for n in rec[3][1:]), rec[3]
    assert dec[2].recorded and not dec_plain[2].recorded
    assert dec[0] == pytest.approx(dec_plain[0], rel=1e-5)
    assert dec[1][key] == pytest.approx(dec_plain[1][key], abs=1e-5)


def test10b_a_texture_fit_is_recorded_too():
    """A texture's texels: Fit replays the recording (looked up by gathers,
    tracer.scene.upload.TexelLookup, which gives Texture2f's values bit for
    bit) with the plain loop's losses and texels; the lookup itself checked
    bit for bit against Texture2f at positions beyond [0, 1] (repeat)."""
    from tracer.scene.upload import TexelLookup
    rng = np.random.default_rng(4)
    for double in (False, True):
        with tracer.variant(double=double):
            t = tracer.T()
            img = t.TensorXf(rng.random((5, 7, 3)).astype(np.float64 if double else np.float32))
            tex = t.Texture2f(img, filter_mode=dr.FilterMode.Linear,
                              wrap_mode=dr.WrapMode.Repeat)
            pos = t.Array2f(t.Float(rng.uniform(-2, 3, 4000)), t.Float(rng.uniform(-2, 3, 4000)))
            a, b = tex.eval(pos), TexelLookup(img).eval(pos)
            assert all(np.array_equal(a[c].numpy(), b[c].numpy()) for c in range(3)), double
    true = np.clip(rng.random((4, 6, 3)), 0.1, 0.9).astype(np.float32)
    scene = sphere_scene()
    p = tracer.traverse(scene)
    p[TEXTURE] = true
    p.update()
    target = tracer.render(scene, integrator="singlepath", spp=16, seed=7).tensor
    start = {TEXTURE: np.full((4, 6, 3), 0.5, np.float32)}
    rec = _fit_run(scene, [TEXTURE], start, target, 6, True)
    scene2 = sphere_scene()
    tracer.traverse(scene2).update({TEXTURE: true})
    plain = _fit_run(scene2, [TEXTURE], start, target, 6, False)
    assert rec[2].recorded and not plain[2].recorded
    assert rec[0] == pytest.approx(plain[0], rel=1e-4)
    assert rec[0][-1] < rec[0][0]
    assert np.allclose(rec[1][TEXTURE], plain[1][TEXTURE], atol=1e-5)
    assert all(n == 0 for n in rec[3][1:]), rec[3]


def test10c_a_recorded_fit_in_float64():
    """The same in the float64 variant: recorded, the plain loop's losses."""
    with tracer.variant(double=True):
        scene = sphere_scene()
        target = tracer.render(scene, integrator="singlepath", spp=16, seed=99).tensor
        start = {COLOR: (0.3, 0.5, 0.9)}
        rec = _fit_run(scene, [COLOR], start, target, 4, True)
        plain = _fit_run(sphere_scene(), [COLOR], start, target, 4, False)
    assert rec[2].recorded and not plain[2].recorded
    assert rec[0] == pytest.approx(plain[0], rel=1e-9)
    assert rec[1][COLOR] == pytest.approx(plain[1][COLOR], abs=1e-12)


def test10d_decorrelated_steps():
    """decorrelate=True: the loss sees render 2 seed's values (the loss is
    that image's squared error, bit for bit) and render 2 seed + 1's
    derivatives; recorded and plain steps agree."""
    scene = sphere_scene()
    target = tracer.render(scene, integrator="singlepath", spp=16, seed=99).tensor
    start = {COLOR: (0.3, 0.5, 0.9)}
    mse = lambda img, ref: dr.mean(dr.square(img.array - ref.array), axis=None)
    run = lambda recorded, decorrelate: _fit_run(sphere_scene(), [COLOR], start, target, 4,
                                                 recorded, mse, decorrelate)
    rec, plain = run(True, True), run(False, True)
    assert rec[2].recorded and not plain[2].recorded
    assert rec[0] == pytest.approx(plain[0], rel=1e-4)
    assert rec[1][COLOR] == pytest.approx(plain[1][COLOR], abs=1e-5)
    # the first step's loss: the squared error of the render with seed 0 (2 x 0)
    sc = sphere_scene()
    tracer.traverse(sc).update({COLOR: start[COLOR]})
    img0 = tracer.render(sc, integrator="singlepath", spp=4, seed=0).tensor
    assert rec[0][0] == pytest.approx(float(mse(img0, target)[0]), rel=1e-6)
    # and not the same steps as one render a step
    one = run(True, False)
    assert not np.allclose(one[1][COLOR], rec[1][COLOR])
    with pytest.raises(TypeError, match="decorrelate"):
        tracer.opt.Fit(scene, tracer.opt.Adam(lr=0.1), mse, decorrelate=1)


def test11_values_with_edge_terms_take_the_plain_loop():
    """A radius or a refractive index (silhouettes, edges seen through glass:
    sampled on the host, between the device stages) cannot be recorded: Fit
    says why and takes the plain loop, whose step still moves the value
    (a light's position is recorded, its shadow edges added: test10a); bad
    arguments are refused."""
    scene = sphere_scene()
    target = tracer.render(scene, integrator="singlepath", spp=8, seed=5).tensor
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        losses, vals, fit, _ = _fit_run(scene, [RADIUS], {RADIUS: 0.7}, target, 2, True)
    assert not fit.recorded and "edge terms" in fit.reason and RADIUS in fit.reason
    assert not np.allclose(vals[RADIUS], [0.7])
    # a scene still holding an earlier fit's gradients: the plain loop, and
    # the reason names params.detach()
    held = sphere_scene()
    tracer.traverse(held).update({RADIUS: fit.opt[RADIUS]})
    # (two steps: the reason stays, though the plain loop's own update
    # leaves gradients in the scene too)
    _, _, fit2, _ = _fit_run(held, [COLOR], {COLOR: (0.3, 0.5, 0.9)}, target, 2, True)
    assert not fit2.recorded and "params.detach()" in fit2.reason
    from tracer.params import recorded_attach
    attach, why = recorded_attach([COLOR, ETA])
    assert attach is None and ETA in why and "edge terms" in why
    assert recorded_attach([RADIUS])[0] is None and recorded_attach([COLOR, TEXTURE])[1] is None
    # a loss that reads a Dr.Jit value from a closure: an error saying how to pass it
    opt = tracer.opt.Adam(lr=0.05)
    opt[COLOR] = (0.3, 0.5, 0.9)
    closure = tracer.opt.Fit(sphere_scene(), opt,
                             lambda img: dr.mean(dr.square(img.array - target.array), axis=None))
    with pytest.raises(ValueError, match="closure.*pass it to step"):
        closure.step(0)
    with pytest.raises(TypeError, match="optimizer"):
        tracer.opt.Fit(scene, drjit.opt.Adam(lr=0.1), lambda img: dr.mean(img.array))
    with pytest.raises(TypeError, match="loss"):
        tracer.opt.Fit(scene, tracer.opt.Adam(lr=0.1), 3.0)
    with pytest.raises(ValueError, match="spp"):
        tracer.opt.Fit(scene, tracer.opt.Adam(lr=0.1), lambda img: dr.mean(img.array), spp=0)
