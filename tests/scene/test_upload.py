"""Host arrays -> device arrays (tracer/scene/upload.py)."""
import drjit as dr
import numpy as np
import pytest

import tracer
from tracer.accel.traverse import closest_hit
from tracer.scene.upload import ALIGN, device_array

from conftest import mat, scene_dict


def _jit_hashes():
    return {k["hash"] for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT}


@pytest.mark.parametrize("double", [False, True], ids=["f32", "f64"])
def test01_numpy_buffers_at_any_address_compile_one_kernel(double):
    """Arrays made from numpy buffers at 8 different addresses (slices of one
    buffer, one element apart) are read by one kernel: device_array copies
    them into ALIGN-aligned buffers. Dr.Jit wraps a numpy buffer and loads it
    with packet loads or element by element depending on its address, so a
    kernel had one hash per combination of its inputs' alignments (the
    sphere spawn tests compiled 582 kernels where 35 differ)."""
    with tracer.variant(double=double):
        t = tracer.T()
        base = np.random.default_rng(0).uniform(size=4096 + 8)
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        _jit_hashes()
        values = []
        for off in range(8):
            x = device_array(t.Float, base[off:off + 4096])
            y = device_array(t.Float, base[8 - off:8 - off + 4096])
            z = x * 2.0 + y
            dr.eval(z)
            values.append(z.numpy())
        assert len(_jit_hashes()) == 1
        for off, v in enumerate(values):      # and the values are the buffer's
            want = base[off:off + 4096] * 2 + base[8 - off:8 - off + 4096]
            np.testing.assert_allclose(v, want, rtol=1e-6 if not double else 1e-15)


def test02_device_rays_trace_with_one_kernel_whatever_numpy_allocated():
    """Scene.device_rays takes numpy rays; tracing 6 batches of the same
    size made from differently offset buffers compiles the closest-hit
    kernel once."""
    scene = tracer.scene_from_dict(scene_dict(
        [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": mat((1, 0, 0))}],
        width=8, height=8))
    rng = np.random.default_rng(1)
    o = np.tile([0.0, 0.0, -4.0], (1030, 1)) + rng.uniform(-0.1, 0.1, (1030, 3))
    d = np.tile([0.0, 0.0, 1.0], (1030, 1))
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    _jit_hashes()
    ts = []
    for off in range(6):
        O, D = scene.device_rays(o[off:off + 1024], d[off:off + 1024])
        hit = closest_hit(scene, scene.features, O, D)
        ts.append(np.asarray(hit.t.numpy()))
    assert len(_jit_hashes()) == 1
    assert all(np.all((t > 2.5) & (t < 3.5)) for t in ts)


def test03_device_array_casts_to_the_arrays_type():
    t = tracer.T()
    a = device_array(t.UInt32, np.array([3, 1, 2], np.int64))
    assert list(a.numpy()) == [3, 1, 2]
    assert a.numpy().dtype == np.uint32
    assert ALIGN >= 128                    # 16 doubles: the widest packet


def test04_camera_derivatives_take_no_reduction_per_use(monkeypatch):
    """A reverse-mode step w.r.t. the camera's position and fov. The device
    camera's frame reaches the camera rays and every edge term's projection
    through Camera.frame(n), gathered per lane from one packed array, so the
    backward pass scatter-adds into it inside its kernels: a width-1 value
    used at width n took a reduction launch per use and component (this
    scene: 72 block reductions, now 11; examples/fit_camera.py: 166 and 522
    launches a step, now 15 and 257). The gradient is the same as through the width-1 values
    (float32 sums in another order), and the image bit for bit."""
    s = tracer.scene_from_dict(scene_dict(
        [{"type": "sphere", "center": [0, 0, 0], "radius": 0.5, "material": mat((0.8, 0.3, 0.2))},
         {"type": "triangle", "v0": [-1, -0.4, 0.5], "v1": [1, -0.4, 0.5], "v2": [0, 0.9, 0.6],
          "material": mat((0.2, 0.6, 0.3))}], width=32, height=24))
    plain = tracer.render(s, spp=2, integrator="singlepath").numpy()
    p = tracer.traverse(s)
    opt = tracer.opt.Adam(lr=0.01)
    opt["camera.position"] = np.ravel(p["camera.position"]).tolist()
    opt["camera.fov"] = float(np.ravel(p["camera.fov"])[0])
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    grads = []
    for packed in (True, False):
        if not packed:                 # the width-1 values, as before Camera.frame
            monkeypatch.setattr(type(s.camera), "frame", lambda c, n: (
                c.origin, c.forward, c.right, c.up, c.tan_half))
        p.update(opt)
        img = tracer.render(s, spp=2, integrator="singlepath")
        assert np.array_equal(img.numpy(), plain)
        dr.kernel_history()
        dr.backward(dr.mean(img.tensor.array, axis=None))
        g = [np.ravel(dr.grad(opt[k]).numpy()) for k in ("camera.position", "camera.fov")]
        reductions = sum(k["type"] == dr.KernelType.BlockReduce for k in dr.kernel_history())
        grads.append(np.concatenate(g))
        for k in ("camera.position", "camera.fov"):
            dr.clear_grad(opt[k])
        if packed:
            assert reductions <= 16, reductions
        else:
            assert reductions > 40, reductions
    assert np.all(grads[0] != 0)
    np.testing.assert_allclose(grads[0], grads[1], rtol=1e-3, atol=1e-4 * np.abs(grads[1]).max())
