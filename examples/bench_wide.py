"""Binary against 4-wide quantised BVH nodes (tracer.accel.wide), paired in
one process on the same rays and tree.

    .venv/bin/python examples/bench_wide.py [--runs 5] [--sizes 100k,1M] [--schedules auto,packet,persistent]

Meshes and rays as examples/bench_traversal.py (coherent 1024x768 camera
rays in 4x4 tiles, incoherent random rays). For each mesh, ray kind and
schedule the two layouts are timed alternately (binary, wide, binary, ...),
--runs times each; printed: each one's median Mray/s and the median, min
and max of the per-run ratios wide/binary (rays/s). Both must return the
same hits (checked first).
"""
import argparse
import copy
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
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--sizes", default="100k,1M")
    ap.add_argument("--schedules", default="auto,packet,persistent")
    ap.add_argument("--rays", default="coherent,incoherent")
    ap.add_argument("--fold", action="store_true")
    ap.add_argument("--extra", default="", help="variants: Scene attributes set True, a+b,c")
    args = ap.parse_args()
    import drjit as dr
    import trimesh
    import tracer
    from tracer.accel.traverse import closest_hit
    from bench_traversal import meshes, rays
    import tracer.accel.traverse as tr
    ms = [m for m in meshes(False) if m[0] in args.sizes.split(",")]
    tmp = tempfile.mkdtemp()
    print(f"{'mesh':>5} {'rays':>10} {'schedule':>10} {'binary Mray/s':>13} | variant Mray/s "
          f"x(median of per-run ratios to binary) (min-max)")
    for label, V, F in ms:
        path = os.path.join(tmp, f"{label}.ply")
        trimesh.Trimesh(V, F, process=False).export(path)
        s2 = tracer.scene_from_dict({
            "camera": {"width": 8, "height": 8, "position": [0, 0, -5], "lookAt": [0, 0, 0],
                       "upVector": [0, 1, 0], "fov": 40},
            "scene": {"shapes": [{"type": "trianglemesh", "file": path, "material": {}}]}})
        s2.use_node_width(2)
        s4 = copy.copy(s2)
        assert s4.use_node_width(4) == 4
        variants = [("binary", s2), ("wide", s4)]
        if args.fold:
            s4f = copy.copy(s4)
            s4f.wide_fold = True
            variants.append(("wide-fold", s4f))
        for v in args.extra.split(","):
            if v:
                sv = copy.copy(s4)
                for a in v.split("+"):
                    setattr(sv, a, True)
                variants.append((v, sv))
        for kind in args.rays.split(","):
            o, d = rays(V, kind == "coherent")
            O, D = s2.device_rays(o, d)
            dr.eval(O, D)
            for sched in args.schedules.split(","):
                def run(sc):
                    h = closest_hit(sc, sc.features, O, D, schedule=sched)
                    dr.eval(h.t, h.prim_ref, h.b1, h.b2)
                    dr.sync_thread()
                    return h
                ref = run(s2)
                for name, sc in variants[1:]:
                    h = run(sc)
                    for x, y in ((ref.t, h.t), (ref.prim_ref, h.prim_ref), (ref.b1, h.b1)):
                        if not np.array_equal(x.numpy(), y.numpy()):
                            raise SystemExit(f"{label} {kind} {sched}: binary and {name} hits differ")
                ts = [[] for _ in variants]
                for _ in range(args.runs):
                    for k, (_, sc) in enumerate(variants):
                        t0 = time.perf_counter()
                        run(sc)
                        ts[k].append(time.perf_counter() - t0)
                n = len(o)
                line = f"{label:>5} {kind:>10} {sched:>10} {n / statistics.median(ts[0]) / 1e6:>13.2f}"
                for k in range(1, len(variants)):
                    r = [a / b for a, b in zip(ts[0], ts[k])]
                    line += (f" | {variants[k][0]} {n / statistics.median(ts[k]) / 1e6:.2f} Mray/s"
                             f" x{statistics.median(r):.2f} ({min(r):.2f}-{max(r):.2f})")
                print(line, flush=True)

if __name__ == "__main__":
    main()
