"""Parameter sweeps re-use the compiled kernel; gradients fit a parameter.

    .venv/bin/python examples/sweep_and_fit.py [--scene scenes/06_reflection.json] [--width 96]
                                               [--steps 40] [--out out/sweep]

1. Sweep: renders the scene for several light intensities and mirror
   reflectivities, printing kernels compiled per render (0 after the first).
2. Fit: hides the mirror sphere's reflectivity, then recovers it from a
   target image by gradient descent on the mean squared error, with
   reverse-mode derivatives through the single-path estimator (sign-gradient
   descent with a decaying step).
"""
import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=os.path.join(ROOT, "scenes", "06_reflection.json"))
    ap.add_argument("--width", type=int, default=96)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--out", default=None, help="folder for the sweep images (optional)")
    args = ap.parse_args()
    import drjit as dr
    import tracer
    height = max(1, args.width * 3 // 4)
    scene = tracer.load_scene(args.scene, width=args.width, height=height)
    params = tracer.traverse(scene)
    light = "scene.lightsources[0].intensity"
    refl = "scene.shapes[0].material.reflectivity"

    print("sweep: intensity reflectivity kernels_compiled mean")
    for k, (i, r) in enumerate([(0.4, 0.2), (0.8, 0.5), (1.2, 0.8), (1.6, 1.0)]):
        params[light] = [i, i, i]
        params[refl] = r
        params.update()
        img = tracer.render(scene)
        print(f"sweep: {i:9.2f} {r:12.2f} {img.stats['kernels_compiled']:16d} {img.numpy().mean():.4f}")
        if args.out:
            img.save(os.path.join(args.out, f"sweep_{k}.png"))

    t = tracer.T()
    params[light] = [0.8, 0.8, 0.8]
    params[refl] = 0.8
    params.update()
    target = tracer.render(scene, spp=16, integrator="singlepath", seed=1).tensor
    r = 0.2
    for step in range(args.steps):
        x = t.Float(r)
        dr.enable_grad(x)
        params[refl] = x
        params.update()
        img = tracer.render(scene, spp=4, integrator="singlepath", seed=100 + step)
        loss = dr.mean(dr.square(img.tensor.array - target.array))
        dr.backward(loss)
        g = float(dr.grad(x)[0])
        # sign-gradient descent with a decaying step: robust to the gradient's scale
        r = min(1.0, max(0.0, r - 0.1 * 0.9 ** step * (1 if g > 0 else -1)))
        if step % 10 == 0 or step == args.steps - 1:
            print(f"fit: step {step:3d} reflectivity {r:.4f} loss {float(loss[0]):.3e}")
    print(f"fit: recovered reflectivity {r:.3f} (true 0.800)")


if __name__ == "__main__":
    main()
