"""Recover a mesh's pose (rotation and translation) from a photo of it.

    .venv/bin/python examples/fit_pose.py [--width 96] [--steps 150] [--spp 8] [--out out/fit_pose]

The inverse-rendering task of Mitsuba 3's "object pose estimation" tutorial,
on the project's own chair (assets/chair.ply, flat-shaded) over a floor
under a point light. The target is rendered with the chair rotated by
TRUE_ROTATE degrees about x, y and z and moved by TRUE_TRANSLATE; the fit
starts it at the identity and follows reverse-mode derivatives of the
image's mean squared error w.r.t. ``scene.shapes[1].transform.rotate`` and
``.translate`` through the single-path integrator, with ``tracer.opt.Adam``
(per-key learning rates: degrees and scene units differ; both decay).
The derivatives include the silhouettes, the creases between the chair's
faces and its shadow on the floor as they move (tracer.diff.edges,
tracer.diff.shadow_edges); a fit without them (``edge_samples=0``) does not
move the outline at all.

Writes target.png, start.png, fit_NNN.png every 25 steps, final.png and
loss.png (matplotlib) to --out; prints the errors: the rotation's (degrees,
largest of the three angles) and the translation's as a fraction of the
chair's size (its bounding-box diagonal).
"""
import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from hard_cases import mat  # noqa: E402  (this folder's one material builder)

TRUE_ROTATE = (14.0, -22.0, 11.0)          # degrees about x, then y, then z
TRUE_TRANSLATE = (0.06, -0.04, 0.08)
CHAIR_SIZE = (0.45 ** 2 * 2 + 0.95 ** 2) ** 0.5     # assets/chair.ply's bounding-box diagonal
KEY_R = "scene.shapes[1].transform.rotate"
KEY_T = "scene.shapes[1].transform.translate"


def scene_data(width, height):
    m = lambda c, **kw: mat(c, **{"ka": 0.15, "ks": 0.2, "specularexponent": 20,
                                  "reflectivity": 0, **kw})
    return {"nbounces": 0, "rendermode": "phong",
            "camera": {"type": "pinhole", "width": width, "height": height,
                       "position": [0.4, 1.1, -2.0], "lookAt": [0, 0.4, 0], "upVector": [0, 1, 0],
                       "fov": 38, "exposure": 1},
            "scene": {"backgroundcolor": [0.1, 0.1, 0.15],
                      "lightsources": [{"type": "pointlight", "position": [-1.2, 2.5, -1.5],
                                        "intensity": [1, 1, 1]}],
                      "shapes": [{"type": "plane", "v0": [-3, -0.3, -3], "v1": [-3, -0.3, 3],
                                  "v2": [3, -0.3, 3], "v3": [3, -0.3, -3],
                                  "material": m((0.7, 0.7, 0.7))},
                                 {"type": "trianglemesh", "file": "assets/chair.ply",
                                  "transform": {"rotate": list(TRUE_ROTATE),
                                                "translate": list(TRUE_TRANSLATE)},
                                  "material": m((0.85, 0.55, 0.3))}]}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=96)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "fit_pose"))
    a = ap.parse_args()
    import drjit as dr
    import numpy as np
    import tracer
    height = max(1, a.width * 3 // 4)
    scene = tracer.scene_from_dict(scene_data(a.width, height), file="fit_pose", scene_dir=ROOT)
    params = tracer.traverse(scene)
    os.makedirs(a.out, exist_ok=True)
    target = tracer.render(scene, spp=64)
    target.save(os.path.join(a.out, "target.png"))
    target = target.tensor.array

    lr = {KEY_R: 1.5, KEY_T: 0.012}
    opt = tracer.opt.Adam(lr=0.01, lr_per_key=lr, beta_1=0.8, beta_2=0.95)
    opt[KEY_R] = [0.0, 0.0, 0.0]
    opt[KEY_T] = [0.0, 0.0, 0.0]
    losses, errors, compiled = [], [], 0
    for step in range(a.steps):
        if step == 1:
            t0 = time.perf_counter()      # the first step compiles the kernels
        params.update(opt)
        img = tracer.render(scene, integrator="singlepath", spp=a.spp, seed=step)
        compiled += img.stats["kernels_compiled"] if step else 0
        if step == 0:
            img.save(os.path.join(a.out, "start.png"))
        elif step % 25 == 0:
            img.save(os.path.join(a.out, f"fit_{step:03d}.png"))
        loss = dr.mean(dr.square(img.tensor.array - target), axis=None)
        dr.backward(loss)
        decay = 0.5 ** (step / 50)
        opt.set_learning_rate({k: v * decay for k, v in lr.items()})
        opt.step()
        rot = np.asarray(opt[KEY_R].numpy(), dtype=np.float64).reshape(-1)
        tra = np.asarray(opt[KEY_T].numpy(), dtype=np.float64).reshape(-1)
        e_rot = float(np.abs(rot - TRUE_ROTATE).max())
        e_tra = float(np.linalg.norm(tra - TRUE_TRANSLATE) / CHAIR_SIZE)
        losses.append(float(loss[0]))
        errors.append(e_rot)
        if step % 25 == 0 or step == a.steps - 1:
            print(f"step {step:3d} loss {losses[-1]:.3e} rotate ({rot[0]:6.2f}, {rot[1]:6.2f}, "
                  f"{rot[2]:6.2f}) translate ({tra[0]:.4f}, {tra[1]:.4f}, {tra[2]:.4f}) "
                  f"errors {e_rot:.2f} deg, {100 * e_tra:.2f}% of the size")
    per_step = (time.perf_counter() - t0) / (a.steps - 1) if a.steps > 1 else float("nan")
    params.update(opt)
    params.detach()
    tracer.render(scene, spp=16).save(os.path.join(a.out, "final.png"))
    tracer.opt.plot_history(os.path.join(a.out, "loss.png"), losses, errors,
                            "largest rotation error (degrees)",
                            "fit_pose: a chair's rotation and translation")
    print(f"kernels compiled after the first step: {compiled}; {per_step:.3f} s per step after it")
    print(f"recovered rotate {tuple(round(float(v), 2) for v in rot)} (true {TRUE_ROTATE}), "
          f"translate {tuple(round(float(v), 4) for v in tra)} (true {TRUE_TRANSLATE})")
    print(f"rotation error {e_rot:.3f} deg, translation error {100 * e_tra:.3f}% of the chair's "
          f"size")
    print(f"wrote target.png, start.png, final.png, loss.png to {a.out}")


if __name__ == "__main__":
    main()
