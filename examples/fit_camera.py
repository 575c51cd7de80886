"""Recover a camera's position and field of view from an image of a known scene.

    .venv/bin/python examples/fit_camera.py [--width 96] [--steps 120] [--spp 8] [--out out/fit_camera]

Camera calibration by inverse rendering: the scene (a textured floor, two
spheres, a cylinder and the project's chair under a point light) is known;
the photo is rendered from TRUE_POSITION with TRUE_FOV (degrees, vertical).
The fit starts the camera elsewhere, looking at the same point, and follows
reverse-mode derivatives of the image's mean squared error w.r.t.
``camera.position`` and ``camera.fov`` through the single-path integrator,
with ``tracer.opt.Adam``. Every edge moves on the screen when the camera
does, and tracer.diff.edges differentiates them all (triangles, sphere outlines,
the cylinder's tangent lines and rims) besides the shading.

Writes target.png, start.png, fit_NNN.png every 20 steps, final.png and
loss.png to --out; prints the recovered values and their errors.
"""
import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from hard_cases import mat  # noqa: E402  (this folder's one material builder)

TRUE_POSITION = (0.35, 1.05, -2.4)
TRUE_FOV = 40.0
START_POSITION = (0.05, 1.3, -2.1)
START_FOV = 46.0
KEY_P, KEY_F = "camera.position", "camera.fov"


def scene_data(width, height):
    m = lambda c, **kw: mat(c, **{"ka": 0.15, "ks": 0.3, "specularexponent": 20,
                                  "reflectivity": 0, **kw})
    return {"nbounces": 0, "rendermode": "phong",
            "camera": {"type": "pinhole", "width": width, "height": height,
                       "position": list(START_POSITION), "lookAt": [0, 0.3, 0.4],
                       "upVector": [0, 1, 0], "fov": START_FOV, "exposure": 1},
            "scene": {"backgroundcolor": [0.1, 0.1, 0.15],
                      "lightsources": [{"type": "pointlight", "position": [-1.5, 3.0, -1.5],
                                        "intensity": [1, 1, 1]}],
                      "shapes": [{"type": "plane", "v0": [-3, -0.3, -3], "v1": [-3, -0.3, 4],
                                  "v2": [3, -0.3, 4], "v3": [3, -0.3, -3],
                                  "material": m((0.8, 0.8, 0.8), texture="assets/checker.png")},
                                 {"type": "sphere", "center": [-0.7, 0.05, 0.6], "radius": 0.35,
                                  "material": m((0.8, 0.25, 0.2))},
                                 {"type": "sphere", "center": [0.75, -0.05, 0.9], "radius": 0.25,
                                  "material": m((0.2, 0.5, 0.85))},
                                 {"type": "cylinder", "center": [0.6, 0.1, -0.1], "axis": [0, 1, 0],
                                  "radius": 0.12, "height": 0.4, "material": m((0.3, 0.75, 0.35))},
                                 {"type": "trianglemesh", "file": "assets/chair.ply",
                                  "transform": {"rotate": [0, 25, 0], "translate": [0, -0.3, 0.5]},
                                  "material": m((0.85, 0.55, 0.3))}]}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=96)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "fit_camera"))
    a = ap.parse_args()
    import drjit as dr
    import numpy as np
    import tracer
    height = max(1, a.width * 3 // 4)
    scene = tracer.scene_from_dict(scene_data(a.width, height), file="fit_camera", scene_dir=ROOT)
    params = tracer.traverse(scene)
    os.makedirs(a.out, exist_ok=True)
    params[KEY_P], params[KEY_F] = list(TRUE_POSITION), TRUE_FOV
    params.update()
    target = tracer.render(scene, spp=64)
    target.save(os.path.join(a.out, "target.png"))
    target = target.tensor.array
    params[KEY_P], params[KEY_F] = list(START_POSITION), START_FOV
    params.update()

    lr = {KEY_P: 0.02, KEY_F: 0.4}
    opt = tracer.opt.Adam(lr=0.01, lr_per_key=lr, beta_1=0.8, beta_2=0.95)
    opt[KEY_P] = list(START_POSITION)
    opt[KEY_F] = START_FOV
    losses, errors, compiled = [], [], 0
    for step in range(a.steps):
        if step == 1:
            t0 = time.perf_counter()      # the first step compiles the kernels
        params.update(opt)
        img = tracer.render(scene, integrator="singlepath", spp=a.spp, seed=step)
        compiled += img.stats["kernels_compiled"] if step else 0
        if step == 0:
            img.save(os.path.join(a.out, "start.png"))
        elif step % 20 == 0:
            img.save(os.path.join(a.out, f"fit_{step:03d}.png"))
        loss = dr.mean(dr.square(img.tensor.array - target), axis=None)
        dr.backward(loss)
        decay = 0.5 ** (step / 40)
        opt.set_learning_rate({k: v * decay for k, v in lr.items()})
        opt.step()
        pos = np.asarray(opt[KEY_P].numpy(), dtype=np.float64).reshape(-1)
        fov = float(np.asarray(opt[KEY_F].numpy()).reshape(-1)[0])
        e_pos = float(np.linalg.norm(pos - TRUE_POSITION))
        losses.append(float(loss[0]))
        errors.append(e_pos)
        if step % 20 == 0 or step == a.steps - 1:
            print(f"step {step:3d} loss {losses[-1]:.3e} position ({pos[0]:.4f}, {pos[1]:.4f}, "
                  f"{pos[2]:.4f}) fov {fov:.3f}  errors {e_pos:.4f}, {abs(fov - TRUE_FOV):.3f} deg")
    per_step = (time.perf_counter() - t0) / (a.steps - 1) if a.steps > 1 else float("nan")
    params.update(opt)
    params.detach()
    tracer.render(scene, spp=16).save(os.path.join(a.out, "final.png"))
    tracer.opt.plot_history(os.path.join(a.out, "loss.png"), losses, errors,
                            "distance to the true position",
                            "fit_camera: camera position and fov")
    print(f"kernels compiled after the first step: {compiled}; {per_step:.3f} s per step after it")
    print(f"recovered position {tuple(round(float(v), 4) for v in pos)} (true {TRUE_POSITION}), "
          f"fov {fov:.3f} (true {TRUE_FOV})")
    print(f"position error {e_pos:.4f} (start {np.linalg.norm(np.subtract(START_POSITION, TRUE_POSITION)):.4f}), "
          f"fov error {abs(fov - TRUE_FOV):.3f} deg (start {abs(START_FOV - TRUE_FOV):.1f})")
    print(f"wrote target.png, start.png, final.png, loss.png to {a.out}")


if __name__ == "__main__":
    main()
