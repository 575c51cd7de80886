"""Recover a glass sphere's refractive index from a target image whose only
signal is in the edges seen through the glass.

    .venv/bin/python examples/fit_glass.py [--width 48] [--steps 60] [--out out/fit_glass]

A glass sphere in front of six flat-coloured stripes (ambient colour only:
kd = ks = 0, so a stripe looks the same wherever a ray meets it). The
sphere shows the stripes refracted, inverted and magnified; changing the
refractive index moves those refracted stripe edges, and that is nearly
all the image says about it (the interior derivative, Fresnel weights
only, is small and of the wrong sign here). The target is rendered at the
true index; the fit starts elsewhere and follows reverse-mode derivatives
of the mean squared error through the single-path integrator, which adds
the moving refracted edges by line sampling (tracer.diff.chain_edges)
(``tracer.opt.Adam``). ``--no-edges`` runs the same fit with the edge terms
off (``edge_samples=0``), to see what they buy.
Writes target.png, start.png, final.png and loss.png (matplotlib) to
--out, and prints the recovered index and its relative error.
"""
import argparse
import os
import sys
import time
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from hard_cases import mat  # noqa: E402  (this folder's one material builder)

TRUE = 1.5
START = 1.3
KEY = "scene.shapes[0].material.refractiveindex"
COLOURS = [(0.9, 0.2, 0.2), (0.95, 0.95, 0.9), (0.2, 0.3, 0.9), (0.2, 0.8, 0.3),
           (0.9, 0.8, 0.2), (0.1, 0.1, 0.1)]


def material(colour, **kw):
    """Ambient colour only (kd = ks = 0): the same wherever a ray meets it."""
    return mat(colour, **{"ka": 1.0, "kd": 0.0, "ks": 0.0, "specularexponent": 1,
                          "reflectivity": 0, **kw})


def scene_data(width, height, eta=TRUE, stripes=6, depth=2.0, span=4.0):
    """The glass sphere (radius 0.7 at the origin) and `stripes` flat quads
    at z = depth, seen from z = -3."""
    shapes = [{"type": "sphere", "center": [0, 0, 0], "radius": 0.7,
               "material": material((0, 0, 0), ka=0.0, isrefractive=True,
                                    refractiveindex=eta)}]
    for i in range(stripes):
        x0, x1 = -span / 2 + i * span / stripes, -span / 2 + (i + 1) * span / stripes
        shapes.append({"type": "plane", "v0": [x0, -2, depth], "v1": [x1, -2, depth],
                       "v2": [x1, 2, depth], "v3": [x0, 2, depth],
                       "material": material(COLOURS[i % len(COLOURS)])})
    return {"nbounces": 4, "rendermode": "phong",
            "camera": {"type": "pinhole", "width": width, "height": height,
                       "position": [0, 0, -3], "lookAt": [0, 0, 0], "upVector": [0, 1, 0],
                       "fov": 40, "exposure": 1},
            "scene": {"backgroundcolor": [0, 0, 0],
                      "lightsources": [{"type": "pointlight", "position": [0, 0.3, 1.2],
                                        "intensity": [1, 1, 1]}],
                      "shapes": shapes}}


def fit(scene, target, steps, spp, lr, edges=True, log=None):
    """Adam on the refractive index from START. Returns (indices, losses,
    seconds per step after the first)."""
    import drjit as dr
    import tracer
    params = tracer.traverse(scene)
    opt = tracer.opt.Adam(lr=lr)
    opt[KEY] = START
    etas, losses = [], []
    t0 = time.perf_counter()
    for step in range(steps):
        if step == 1:
            t0 = time.perf_counter()      # the first step compiles the kernels
        params.update(opt)
        # two renders with independent seeds: an unbiased MSE gradient
        with dr.suspend_grad():
            A = tracer.render(scene, integrator="singlepath", spp=spp, seed=2 * step)
        img = tracer.render(scene, integrator="singlepath", spp=spp, seed=2 * step + 1,
                            edge_samples=None if edges else 0)
        diff = dr.detach(A.tensor.array) - target
        losses.append(float(dr.mean(dr.square(diff), axis=None)[0]))
        dr.backward(dr.mean(2.0 * diff * img.tensor.array, axis=None))
        opt.set_learning_rate(lr * 0.5 ** (step / 20))       # halve the step every 20 steps
        opt.step()
        etas.append(float(opt[KEY][0]))
        if log and (step % 10 == 0 or step == steps - 1):
            log(f"step {step:3d} loss {losses[-1]:.3e} index {etas[-1]:.4f}")
    params[KEY] = etas[-1]
    params.update()
    return etas, losses, (time.perf_counter() - t0) / max(1, steps - 1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=48)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--lr", type=float, default=0.03)
    ap.add_argument("--no-edges", action="store_true", help="the fit without the edge terms")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "fit_glass"))
    a = ap.parse_args()
    import tracer
    warnings.simplefilter("ignore")       # (the note on what is differentiated, once)
    scene = tracer.scene_from_dict(scene_data(a.width, a.width), file="fit_glass")
    os.makedirs(a.out, exist_ok=True)
    target = tracer.render(scene, spp=256, pattern="stratified")
    target.save(os.path.join(a.out, "target.png"))
    params = tracer.traverse(scene)
    params[KEY] = START
    params.update()
    tracer.render(scene, spp=16, pattern="stratified").save(os.path.join(a.out, "start.png"))
    etas, losses, per_step = fit(scene, target.tensor.array, a.steps, a.spp, a.lr,
                                 edges=not a.no_edges, log=print)
    tracer.render(scene, spp=16, pattern="stratified").save(os.path.join(a.out, "final.png"))
    errors = [abs(e - TRUE) / TRUE for e in etas]
    tracer.opt.plot_history(os.path.join(a.out, "loss.png"), losses, errors,
                            "|index - true| / true",
                            "fit_glass: refractive index by gradient descent")
    print(f"{per_step:.3f} s per step after the first")
    print(f"recovered index {etas[-1]:.4f} (true {TRUE}, start {START}), relative error "
          f"{errors[-1]:.4f}")
    print(f"wrote target.png, start.png, final.png, loss.png to {a.out}")


if __name__ == "__main__":
    main()
