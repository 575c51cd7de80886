"""Adaptive vs stratified sampling at equal samples and at equal time (issue 10).

Renders a scene (default: the edge-heavy binary scenes/16_thin_cylinders.json)
with pattern="adaptive" at each --spp and with "stratified" at the same and
at 1.5x and 2x the samples; prints each render's RMSE of the displayed image
against a stratified reference and its median wall time (kernels compiled
before timing), so the rows with equal time can be read off.

With --budgets, time-budget renders instead: for each --spp the budget is
the median wall time of a stratified render of that many samples, and
render(time_budget=...) runs with the uniform batches (pattern
"stratified") and with pattern "adaptive", each on a newly loaded scene
(its first time-budget render: the batch rate unknown, its recordings
made anew) and again on the same scene (the rate known); prints the
median RMSE, samples per pixel and wall seconds of --runs renders and
whether it adapted (kernels compiled before timing).

    python examples/bench/bench_adaptive.py [--scene S] [--width 640 --height 480] [--spp 16 64]
    python examples/bench/bench_adaptive.py --budgets --width 320 --height 240 --spp 16 32 64
"""
import argparse
import statistics
import time

import numpy as np

import tracer


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="scenes/16_thin_cylinders.json")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--spp", type=int, nargs="+", default=[16, 64])
    ap.add_argument("--ref-spp", type=int, default=1024)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--budgets", action="store_true",
                    help="time-budget renders in the time of stratified --spp (see above)")
    a = ap.parse_args()
    scene = tracer.load_scene(a.scene, width=a.width, height=a.height)
    ref = tracer.render(scene, spp=a.ref_spp, pattern="stratified", seed=7).display()

    def measure(spp, pattern):
        tracer.render(scene, spp=spp, pattern=pattern, seed=1)          # compile
        times = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            im = tracer.render(scene, spp=spp, pattern=pattern, seed=1)
            times.append(time.perf_counter() - t0)
        return float(np.sqrt(np.mean((im.display() - ref) ** 2))), statistics.median(times)

    if a.budgets:
        return budgets(a, scene, ref, measure)
    print(f"{a.scene} {a.width}x{a.height}; RMSE against {a.ref_spp} stratified spp; "
          f"median wall seconds of {a.runs} renders")
    print(f"{'pattern':>10} {'spp':>5} {'rmse':>8} {'seconds':>8}")
    for spp in a.spp:
        rows = [("adaptive", spp)] + [("stratified", n) for n in (spp, spp * 3 // 2, spp * 2)]
        for pattern, n in rows:
            e, t = measure(n, pattern)
            print(f"{pattern:>10} {n:5d} {e:8.4f} {t:8.3f}")


def budgets(a, scene, ref, measure):
    """--budgets: time-budget renders, first on a newly loaded scene, then repeated."""
    rmse = lambda im: float(np.sqrt(np.mean((im.display() - ref) ** 2)))
    for pattern in ("stratified", "adaptive"):        # compile every kernel once
        tracer.render(scene, time_budget=0.5, pattern=pattern, seed=1)
    print(f"{a.scene} {a.width}x{a.height}; time budgets of a stratified render's median wall "
          f"time; RMSE against {a.ref_spp} stratified spp; medians of {a.runs} renders")
    print(f"{'budget of':>12} {'seconds':>8} {'render':>8} {'pattern':>10} {'rmse':>8} "
          f"{'spp':>7} {'wall s':>7} {'adapted':>7}")
    for spp in a.spp:
        budget = measure(spp, "stratified")[1]
        for first in (True, False):
            for pattern in ("stratified", "adaptive"):
                same = tracer.load_scene(a.scene, width=a.width, height=a.height)
                if not first:
                    tracer.render(same, time_budget=budget, pattern=pattern, seed=1)
                es, ns, ws, adapted = [], [], [], []
                for r in range(a.runs):
                    s = tracer.load_scene(a.scene, width=a.width, height=a.height) if first \
                        else same
                    t0 = time.perf_counter()
                    im = tracer.render(s, time_budget=budget, pattern=pattern, seed=1 + r)
                    ws.append(time.perf_counter() - t0)
                    es.append(rmse(im))
                    ns.append(im.stats["spp"])
                    adapted.append(bool(im.stats.get("adapted")))
                print(f"{f'strat {spp}':>12} {budget:8.3f} {'first' if first else 'repeated':>8} "
                      f"{pattern:>10} {statistics.median(es):8.5f} {statistics.median(ns):7.1f} "
                      f"{statistics.median(ws):7.3f} {sum(adapted):>4}/{a.runs}")


if __name__ == "__main__":
    main()
