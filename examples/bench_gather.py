"""LLVM's gather instructions on or off (tracer.llvm.enable_fast_gather), side by side.

    .venv/bin/python examples/bench_gather.py [--runs 7]

On an AVX2 CPU without AVX-512 (AMD Zen 1-3), LLVM's cost model lowers a
masked gather to a branch per lane unless the target has "+fast-gather";
tracer adds it (TRACER_LLVM_GATHER=0 leaves the target alone). This
script switches Dr.Jit's target between the two in one process,
alternating, and times the same work with each: closest-hit traversal of
the 100k dragon (camera and incoherent rays, bench_traversal's), and full
renders (tracer.render, 320x240, 4 spp) of the showcase, the dragon and the
glass scene. Each row gives Mray/s or seconds with and without, and the
speed-up: the median of the per-run ratios (adjacent runs), with its range.
It checks that both targets give bit-identical hits and images.
"""
import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "examples"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    a = ap.parse_args()
    import drjit as dr
    import tracer
    from tracer import llvm
    from tracer.accel.traverse import closest_hit
    import bench_traversal as bt

    os.environ[llvm.GATHER_ENV] = "0"        # tracer must not change the target by itself here
    cpu, feats, width = llvm.llvm_target()
    flags = set(feats.split(","))
    if "+avx2" not in flags or "+avx512f" in flags:
        print(f"target {cpu}: not an AVX2 CPU without AVX-512; tracer leaves its target alone")
        return
    lib = llvm._core_lib()
    set_target = llvm._core_function(lib, "jit_llvm_set_target", None, llvm.SET_TARGET_ARGS)
    plain = feats.replace(",+fast-gather", "")
    targets = {"with": plain + ",+fast-gather", "without": plain}

    def use(which):
        set_target(cpu.encode(), targets[which].encode(), width)

    work = []
    ms = [m for m in bt.meshes(True) if m[0] == "100k"]
    if ms:
        _, V, F = ms[0]
        scene = bt.mesh_scene(V, F, os.path.join(tempfile.mkdtemp(), "m.ply"))
        for coherent in (True, False):
            o, d = bt.rays(V, coherent, (1024, 768))
            O, D = scene.device_rays(o, d)
            dr.eval(O, D)

            def trace(O=O, D=D):
                h = closest_hit(scene, scene.features, O, D)
                dr.eval(h.t, h.prim_ref, h.b1, h.b2)
                dr.sync_thread()
                return np.concatenate([h.t.numpy(), h.prim_ref.numpy().view(np.float32)])
            work.append((f"100k dragon, {'camera' if coherent else 'incoherent'} rays", len(o), trace))
    else:
        print("(../shared/real-assets absent: traversal rows skipped)")
    for name in ("showcase", "dragon", "07_refraction"):
        sc = tracer.load_scene(os.path.join(ROOT, "scenes", f"{name}.json"), width=320, height=240)

        def render(sc=sc):
            img = tracer.render(sc, spp=4, seed=1)
            return np.asarray(img.numpy())
        work.append((f"render {name}, 320x240, 4 spp", None, render))

    print(f"target {cpu}, vector width {width}; medians of {a.runs} alternating runs")
    print(f"{'work':<36} {'with':>10} {'without':>10} {'speed-up':>9} {'range':>11}  same")
    for label, n, fn in work:
        out, times = {}, {"with": [], "without": []}
        for which in ("with", "without"):          # compile, warm up, keep the result
            use(which)
            fn()
            out[which] = fn()
        for _ in range(a.runs):
            for which in ("with", "without"):
                use(which)
                t0 = time.perf_counter()
                fn()
                times[which].append(time.perf_counter() - t0)
        r = [b / w for w, b in zip(times["with"], times["without"])]
        same = np.array_equal(out["with"], out["without"], equal_nan=True)
        tw, tb = statistics.median(times["with"]), statistics.median(times["without"])
        fmt = (lambda s: f"{n / s / 1e6:7.2f} Mr/s") if n else (lambda s: f"{s:8.3f} s")
        print(f"{label:<36} {fmt(tw):>10} {fmt(tb):>10} {statistics.median(r):>9.2f} "
              f"{min(r):>5.2f}-{max(r):<5.2f}  {'yes' if same else 'NO'}")
    use("with")


if __name__ == "__main__":
    main()
