"""What each repeated launch costs on top of its kernels, per workflow.

    .venv/bin/python examples/bench/bench_launch.py [--runs 5] [--width 320] [--height 240]

For every workflow a call is repeated --runs times after a first call that
compiles or records (reported apart); the medians of the call's wall time
and of its kernels' execution time (Dr.Jit's kernel history) give the
overhead, wall - kernel, which is divided by the call's launch groups
(render passes, progressive batches, adaptive rounds, sweep frames,
optimisation steps; each group is one or more kernels launched together)
for the overhead per launch. "kernels" is how many kernels a call launches.

Workflows (scenes from scenes/ at --width x --height unless said):
* render: the showcase at 1 spp, plain and frozen=True (one pass).
* sweep frame: the showcase at 256x256 with its 25 spp, a light's intensity
  and a colour changed each frame (params.update() + render, frozen=True,
  tracer.sweep's default) against the plain render.
* progressive: 07_refraction.json, render(target_error=1e-9, spp=64,
  batch_spp=4): 16 batches, each a replayed recording.
* adaptive: 16_thin_cylinders.json (binary), 16 spp: a first pass and the
  rounds (tracer.renderer.adaptive.ROUNDS), each a replayed recording.
* optimisation step: the fit_light scene (examples/fit_light.py) at 64x64,
  singlepath 8 spp, a step of two renders, the loss, backward() and Adam:
  w.r.t. a colour (no edge terms) and the light's position (shadow edges).
  Not frozen: a recording cannot pass gradients on (Dr.Jit's dr.freeze:
  backpropagation must start inside it, and the edge terms sample edges on
  the host), so each step traces its renders in Python.
* one-render step: the same scene, the colour, one render a step and the
  loss against the target: the plain loop (params.update, render,
  backward, opt.step) and tracer.opt.Fit, which replays a recording of the
  render, the loss and its backpropagation (values without edge terms).
* texture step: a 64x64 texture on the sphere at 128x128, 16 spp, the same
  two ways.
"""
import argparse
import os
import statistics
import sys
import time
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "examples"))        # fit_light.scene_data


def measure(call, runs):
    """(first call's wall s, median wall s, median kernel s, kernels a call).
    call(r) returns the Images it rendered: each render collects its own
    kernels (image.stats), the rest (backward(), the optimiser) are
    collected around the call."""
    import importlib
    KernelStats = importlib.import_module("tracer.renderer.render").KernelStats
    out = []
    for r in range(runs + 1):
        with KernelStats() as ks:
            t0 = time.perf_counter()
            images = call(r)
            wall = time.perf_counter() - t0
            ks.collect()
        st = [im.stats for im in images]
        out.append((wall, ks.execute_s + sum(s["execute_seconds"] for s in st),
                    ks.compiled + ks.cache_hits +
                    sum(s["kernels_compiled"] + s["kernel_cache_hits"] for s in st)))
    rest = out[1:]
    return (out[0][0], statistics.median(w for w, _, _ in rest),
            statistics.median(k for _, k, _ in rest), statistics.median(n for _, _, n in rest))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    a = ap.parse_args()
    import drjit as dr
    import numpy as np
    import tracer
    import importlib
    A = importlib.import_module("tracer.renderer.adaptive")
    from fit_light import scene_data
    warnings.simplefilter("ignore")
    scn = lambda name, w=a.width, h=a.height: tracer.load_scene(
        os.path.join(ROOT, "scenes", name), width=w, height=h)
    rows = []

    show = scn("showcase.json")
    for frozen in (False, True):
        rows.append((f"render, 1 spp{', frozen' if frozen else ''}", 1,
                     measure(lambda r: [tracer.render(show, spp=1, frozen=frozen)], a.runs)))

    sweep = scn("showcase.json", 256, 256)
    p = tracer.traverse(sweep)
    light, colour = "scene.lightsources[0].intensity", "scene.shapes[36].material.diffusecolor"
    base = p[light]

    def frame(r, frozen):
        p[light] = [(0.6 + 0.1 * r) * c for c in base]
        p[colour] = [0.2 + 0.05 * r, 0.4, 0.8 - 0.05 * r]
        p.update()
        im = tracer.render(sweep, frozen=frozen)
        im.numpy()
        return [im]
    for frozen in (False, True):
        rows.append((f"sweep frame 256x256{', frozen' if frozen else ''}", 1,
                     measure(lambda r: frame(r, frozen), a.runs)))

    glass = scn("07_refraction.json")
    im = tracer.render(glass, target_error=1e-9, spp=64, batch_spp=4)
    rows.append(("progressive, 16 batches", im.stats["batches"],
                 measure(lambda r: [tracer.render(glass, target_error=1e-9, spp=64,
                                                  batch_spp=4, seed=r)], a.runs)))

    thin = scn("16_thin_cylinders.json")
    rows.append((f"adaptive 16 spp, {A.ROUNDS + 1} passes", A.ROUNDS + 1,
                 measure(lambda r: [tracer.render(thin, spp=16, pattern="adaptive", seed=r)],
                         a.runs)))

    for key, what in (("scene.shapes[1].material.diffusecolor", "colour"),
                      ("scene.lightsources[0].position", "light position")):
        fit = tracer.scene_from_dict(scene_data(64, 64), file="fit_light")
        params = tracer.traverse(fit)
        target = tracer.render(fit, spp=64, pattern="stratified").tensor.array
        opt = tracer.opt.Adam(lr=0.01)
        opt[key] = params[key]

        def step(r):
            params.update(opt)
            with dr.suspend_grad():
                A = tracer.render(fit, integrator="singlepath", spp=8, seed=2 * r)
            img = tracer.render(fit, integrator="singlepath", spp=8, seed=2 * r + 1)
            diff = dr.detach(A.tensor.array) - target
            dr.backward(dr.mean(2.0 * diff * img.tensor.array, axis=None))
            opt.step()
            dr.eval(opt[key])
            return [A, img]
        rows.append((f"optimisation step ({what}) 64x64", 1, measure(step, a.runs)))

    # one render a step (the loss against the target): the plain loop and
    # tracer.opt.Fit, which replays a recording of render + loss + backward;
    # the sphere's colour and the light's position at 64x64, 8 spp, and a 64x64 texture on it at
    # 128x128, 16 spp: (row name, key, size, spp, true value or None, start)
    loss = lambda img, ref: dr.mean(dr.square(img.array - ref.array), axis=None)
    texels = np.random.default_rng(0).random((64, 64, 3)).astype(np.float32)
    cases = [("one-render step (colour)", "scene.shapes[1].material.diffusecolor", 64, 8, None,
              None),
             # (Fit replays the shading part and traces the shadow edges)
             ("one-render step (light position)", "scene.lightsources[0].position", 64, 8, None,
              None),
             ("texture step", "scene.shapes[1].material.texture", 128, 16, texels,
              np.full((64, 64, 3), 0.5, np.float32))]
    for name, key, size, spp, true, start in cases:
        for recorded in (False, True):
            fit = tracer.scene_from_dict(scene_data(size, size), file="fit_light")
            params = tracer.traverse(fit)
            if true is not None:
                params[key] = true
                params.update()
            target = tracer.render(fit, spp=64, pattern="stratified").tensor
            opt = tracer.opt.Adam(lr=0.01)
            opt[key] = params[key] if start is None else start
            fitter = tracer.opt.Fit(fit, opt, loss, spp=spp)

            def step(r):
                if recorded:
                    fitter.step(r, target)
                else:
                    params.update(opt)
                    img = tracer.render(fit, integrator="singlepath", spp=spp, seed=r)
                    dr.backward(loss(img.tensor, target))
                    opt.step()
                dr.eval(opt[key])
                return []
            rows.append((f"{name}{', Fit' if recorded else ''} {size}x{size}", 1,
                         measure(step, a.runs)))
            assert fitter.recorded or not recorded, fitter.reason    # Fit replayed its recording

    print(f"medians of {a.runs} calls after the first; {a.width}x{a.height} unless said; "
          f"seconds and milliseconds")
    print(f"{'workflow':>44} {'groups':>6} {'kernels':>7} {'first s':>8} {'wall ms':>8} "
          f"{'kernel ms':>9} {'wall/kernel':>11} {'overhead/group ms':>17}")
    for name, groups, (first, wall, kern, n) in rows:
        print(f"{name:>44} {groups:6d} {n:7.0f} {first:8.3f} {wall * 1e3:8.1f} {kern * 1e3:9.1f} "
              f"{wall / max(kern, 1e-9):11.2f} {(wall - kern) / groups * 1e3:17.2f}")


if __name__ == "__main__":
    main()
