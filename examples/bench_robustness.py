"""What each numerical-robustness technique costs in render time (issue 9).

Renders a scene (default: the showcase) with every technique on, with each
switchable one off in turn, and with all of them off, alternating the
variants within each round so that the machine's drift hits them alike.
Prints the median execution time of each variant and its ratio to "all
on" (median of the per-round ratios). Techniques that cost no kernel time
are not in the table: camera-relative coordinates are applied once at load,
and spawning outside the error bound replaced an offset of similar cost.

    python examples/bench_robustness.py [--scene scenes/showcase.json] [--runs 7]
"""
import argparse
import statistics

import tracer

TECHNIQUES = ("precise_quadrics", "edge_fallback", "triangle_t_bound")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="scenes/showcase.json")
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=640)
    ap.add_argument("--spp", type=int, default=1)
    ap.add_argument("--runs", type=int, default=7)
    a = ap.parse_args()
    scene = tracer.load_scene(a.scene, width=a.width, height=a.height)
    on = scene.features
    variants = {"all on": on, **{f"{k} off": on.replace(**{k: False}) for k in TECHNIQUES},
                "all off": on.replace(**{k: False for k in TECHNIQUES})}
    for f in variants.values():                   # compile (and warm) every kernel first
        tracer.render(scene, spp=a.spp, features=f)
    times = {k: [] for k in variants}
    for _ in range(a.runs):
        for k, f in variants.items():
            times[k].append(tracer.render(scene, spp=a.spp, features=f).stats["execute_seconds"])
    base = times["all on"]
    print(f"{a.scene} {a.width}x{a.height}, {a.spp} spp, {a.runs} rounds (medians; ratio = "
          f"median of per-round ratios to 'all on')")
    print(f"{'variant':24s} {'seconds':>9s} {'ratio':>7s}")
    for k, ts in times.items():
        ratio = statistics.median(t / b for t, b in zip(ts, base))
        print(f"{k:24s} {statistics.median(ts):9.4f} {ratio:7.3f}")


if __name__ == "__main__":
    main()
