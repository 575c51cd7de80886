"""Recover a point light's position from a target image by gradient descent.

    .venv/bin/python examples/fit_light.py [--width 64] [--steps 120] [--out out/fit_light]

A sphere above a diffuse floor, lit by one point light: the sphere casts a
hard shadow. The target is rendered with the light at its true position;
the fit starts it elsewhere and follows reverse-mode derivatives of the
image's mean squared error (unbiased: two
renders with independent seeds) w.r.t. ``scene.lightsources[0].position``
through the single-path integrator (``tracer.opt.Adam``, its step halved
every 30 steps). The derivatives include the moving shadow boundary on the
floor (edge sampling, tracer.diff.shadow_edges), not only the shading inside
the surfaces: the shadow's place is what fixes the light's position.
Along the line from the occluder to the light the shadow hardly moves (the
floor's shading alone tells the distance), so the fit approaches the truth
slowly along that line: 120 steps recover it to about 0.5% at 32x32.
Writes target.png, start.png, final.png and loss.png (matplotlib) to
--out, and prints the recovered position and its relative error.
"""
import argparse
import os
import sys
import time
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from hard_cases import mat  # noqa: E402  (this folder's one material builder)

TRUE = (0.5, 1.2, -0.3)
START = (0.1, 1.5, 0.1)


def scene_data(width, height):
    m = lambda c: mat(c, ka=0.1, ks=0.0, specularexponent=1, reflectivity=0)
    return {"nbounces": 0, "rendermode": "phong",
            "camera": {"type": "pinhole", "width": width, "height": height,
                       "position": [0, 0.8, -3], "lookAt": [0, -0.4, 0.3], "upVector": [0, 1, 0],
                       "fov": 40, "exposure": 1},
            "scene": {"backgroundcolor": [0, 0, 0],
                      "lightsources": [{"type": "pointlight", "position": list(TRUE),
                                        "intensity": [1, 1, 1]}],
                      "shapes": [{"type": "plane", "v0": [-3, -0.7, -3], "v1": [3, -0.7, -3],
                                  "v2": [3, -0.7, 4], "v3": [-3, -0.7, 4],
                                  "material": m((0.8, 0.8, 0.8))},
                                 {"type": "sphere", "center": [0, 0, 0.3], "radius": 0.35,
                                  "material": m((0.2, 0.2, 0.8))}]}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--lr", type=float, default=0.05)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "fit_light"))
    a = ap.parse_args()
    import drjit as dr
    import numpy as np
    import tracer
    warnings.simplefilter("ignore")       # (the note on what is differentiated, once)
    scene = tracer.scene_from_dict(scene_data(a.width, a.width), file="fit_light")
    params = tracer.traverse(scene)
    key = "scene.lightsources[0].position"
    os.makedirs(a.out, exist_ok=True)
    target = tracer.render(scene, spp=256, pattern="stratified")   # (its own noise would bias the fit)
    target.save(os.path.join(a.out, "target.png"))
    target = target.tensor.array
    opt = tracer.opt.Adam(lr=a.lr)
    opt[key] = START
    losses, errors, compiled = [], [], 0
    t0 = time.perf_counter()
    for step in range(a.steps):
        if step == 1:
            t0 = time.perf_counter()      # the first step compiles the kernels
        params.update(opt)
        # two renders with independent seeds: the gradient of the MSE as
        # 2 (A - target) dB/dθ is unbiased (the square of one noisy render
        # would add the derivative of its variance, which pulls the fit off)
        with dr.suspend_grad():
            A = tracer.render(scene, integrator="singlepath", spp=a.spp, seed=2 * step)
        img = tracer.render(scene, integrator="singlepath", spp=a.spp, seed=2 * step + 1)
        compiled += img.stats["kernels_compiled"] + A.stats["kernels_compiled"] if step else 0
        if step == 0:
            img.save(os.path.join(a.out, "start.png"))
        diff = dr.detach(A.tensor.array) - target
        loss = dr.mean(dr.square(diff), axis=None)
        dr.backward(dr.mean(2.0 * diff * img.tensor.array, axis=None))
        opt.set_learning_rate(a.lr * 0.5 ** (step / 30))     # halve the step every 30 steps
        opt.step()
        x = np.asarray(opt[key].numpy(), dtype=np.float64).reshape(-1)
        losses.append(float(loss[0]))
        errors.append(float(np.linalg.norm(x - TRUE) / np.linalg.norm(TRUE)))
        if step % 10 == 0 or step == a.steps - 1:
            print(f"step {step:3d} loss {losses[-1]:.3e} light ({x[0]:.4f}, {x[1]:.4f}, "
                  f"{x[2]:.4f}) relative error {errors[-1]:.4f}")
    per_step = (time.perf_counter() - t0) / max(1, a.steps - 1)
    params[key] = x.tolist()
    params.update()
    tracer.render(scene, spp=16, pattern="stratified").save(os.path.join(a.out, "final.png"))
    tracer.opt.plot_history(os.path.join(a.out, "loss.png"), losses, errors,
                            "|light - true| / |true|",
                            "fit_light: point-light position by gradient descent")
    print(f"kernels compiled after the first step: {compiled}; {per_step:.3f} s per step after it")
    print(f"recovered light {tuple(round(float(v), 4) for v in x)} (true {TRUE}), relative "
          f"error {errors[-1]:.4f} (start "
          f"{np.linalg.norm(np.subtract(START, TRUE)) / np.linalg.norm(TRUE):.4f})")
    print(f"wrote target.png, start.png, final.png, loss.png to {a.out}")


if __name__ == "__main__":
    main()
