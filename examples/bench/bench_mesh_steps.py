"""Reverse-mode gradient steps w.r.t. a placed real mesh's translation.

For each mesh of ../shared/real-assets (rotated, scaled unevenly, over a
floor that takes its shadow, one point light), times --steps reverse-mode
steps of the single-path integrator w.r.t. the mesh's translation (edge
terms at their default density: silhouettes, creases, shadow boundaries)
and prints per mesh: triangles, edge samples of a step, the median wall
seconds of a step (the first, which compiles, left out; the kernels'
execution time in the second column), and the gradient's mean and spread
over the steps' seeds (what the time buys). Meshes absent from
../shared/real-assets are skipped. To compare two commits, run it in each
(alternately, a few times: the machine's speed drifts).

    python examples/bench/bench_mesh_steps.py [--meshes bunny bunny_full spot blub] [--width 64] [--spp 4] [--steps 6]
"""
import argparse
import os
import statistics
import sys
import time
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
REAL = os.path.normpath(os.path.join(ROOT, "..", "shared", "real-assets"))

# name -> (file under real-assets, scale): each about a unit across
MESHES = {"bunny": ("bunny/bun_zipper_res2.ply", 8.0),
          "bunny_full": ("bunny/bun_zipper.ply", 8.0),
          "spot": ("spot/spot_triangulated.ply", 0.6),
          "blub": ("blub/blub_triangulated.obj", 0.55)}
KEY = "scene.shapes[0].transform.translate"


def material(colour, ks=0.2):
    return {"ka": 0.1, "kd": 0.8, "ks": ks, "specularexponent": 20, "diffusecolor": list(colour),
            "specularcolor": [1, 1, 1], "isreflective": False, "reflectivity": 0.0,
            "isrefractive": False, "refractiveindex": 1.0}


def scene_data(path, scale, width):
    """The mesh about the origin, turned and scaled unevenly, on a floor."""
    return {"nbounces": 1, "rendermode": "phong",
            "camera": {"type": "pinhole", "width": width, "height": width,
                       "position": [0.3, 0.5, 2.6], "lookAt": [0, -0.1, 0], "upVector": [0, 1, 0],
                       "fov": 40.0, "exposure": 1.0},
            "scene": {"backgroundcolor": [0.1, 0.1, 0.15],
                      "lightsources": [{"type": "pointlight", "position": [2, 3, 3],
                                        "intensity": [1, 1, 1]}],
                      "shapes": [{"type": "trianglemesh", "file": path,
                                  "transform": {"scale": [scale, 1.05 * scale, 0.95 * scale],
                                                "rotate": [-10, 40, 5], "translate": [0, 0, 0]},
                                  "material": material((0.9, 0.6, 0.3))},
                                 {"type": "plane", "v0": [-3, -0.6, -3], "v1": [-3, -0.6, 3],
                                  "v2": [3, -0.6, 3], "v3": [3, -0.6, -3],
                                  "material": material((0.7, 0.7, 0.7), ks=0.0)}]}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="+", default=list(MESHES), choices=list(MESHES))
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--steps", type=int, default=6, help="timed steps (after one that compiles)")
    a = ap.parse_args()
    import drjit as dr
    import numpy as np
    import tracer
    t = tracer.T()
    print(f"reverse-mode steps w.r.t. {KEY}, {a.width}x{a.width}, {a.spp} spp, single-path "
          f"with edge terms; medians of {a.steps} steps after the first")
    print(f"{'mesh':12s} {'triangles':>9s} {'edge samples':>12s} {'wall s/step':>11s} "
          f"{'kernels s':>9s} {'gradient x':>11s} {'spread':>9s}")
    for name in a.meshes:
        rel, scale = MESHES[name]
        path = os.path.join(REAL, rel)
        if not os.path.exists(path):
            print(f"{name:12s} skipped: {path} absent")
            continue
        scene = tracer.scene_from_dict(scene_data(path, scale, a.width), file=f"bench_{name}")
        p = tracer.traverse(scene)
        walls, kernels, grads, samples = [], [], [], 0
        for step in range(a.steps + 1):
            t0 = time.perf_counter()
            x = t.Array3f(0.0, 0.0, 0.0)
            dr.enable_grad(x)
            p[KEY] = x
            p.update()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")        # (what the edge terms cover)
                img = tracer.render(scene, integrator="singlepath", spp=a.spp, seed=step)
            dr.backward(dr.mean(img.tensor.array, axis=None))
            g = float(dr.grad(x)[0][0])
            wall = time.perf_counter() - t0
            if step:
                walls.append(wall)
                kernels.append(img.stats["execute_seconds"])
                grads.append(g)
                samples = img.stats["edges"]["edge_samples"]
        print(f"{name:12s} {len(scene.host.tri_v) - 2:9d} {samples:12d} "
              f"{statistics.median(walls):11.3f} {statistics.median(kernels):9.3f} "
              f"{np.mean(grads):11.5f} {np.std(grads):9.5f}")


if __name__ == "__main__":
    main()
