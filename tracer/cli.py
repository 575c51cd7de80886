"""Command line: ``tracer render SCENE -o OUT [--spp N] [--width W --height H] [--mode M]``,
``tracer compare SCENE -o DIR``, ``tracer study SCENE -o DIR [--budget SECONDS]``."""
import argparse
import sys
import time


def _render(args):
    import tracer
    from tracer.scene import load_scene
    overrides = {k: v for k, v in (("width", args.width), ("height", args.height),
                                   ("rendermode", args.mode), ("nbounces", args.nbounces))
                 if v is not None}
    t0 = time.perf_counter()
    scene = load_scene(args.scene, **overrides)
    t_load = time.perf_counter() - t0
    print(f"loaded {scene} in {t_load:.3f} s (BVH build {scene.host.bvh_seconds:.3f} s)")
    img = tracer.render(scene, spp=args.spp, seed=args.seed, progress=not args.quiet,
                        integrator=args.integrator, min_weight=args.min_weight,
                        time_budget=args.time_budget, target_error=args.target_error)
    out = img.save(args.output)
    s = img.stats
    print(f"rendered {s['width']}x{s['height']} at {s['spp']:g} spp ({s['pattern']}), "
          f"mode {s['mode']}, integrator {s['integrator']}, "
          f"features: {', '.join(s['features']) or 'none'}")
    if s.get("batches"):
        print(f"estimated RMS error of the displayed image: {s['estimated_error']:.4g} "
              f"({s['batches']} batches of {s['samples_per_pass']} samples)")
    elif s["pattern"] == "adaptive":
        print(f"adaptive: {s['spp']:.1f} samples per pixel on average, at most {s['max_spp']}")
    print(f"kernels: {s['kernels_compiled']} compiled, {s['kernel_cache_hits']} cache hits; "
          f"compile {s['compile_seconds']:.3f} s, execute {s['execute_seconds']:.3f} s, "
          f"render wall {s['wall_seconds']:.3f} s")
    print(f"wrote {out}")


def _compare(args):
    from tracer import reference
    from tracer.scene import load_scene
    overrides = {k: v for k, v in (("width", args.width), ("height", args.height)) if v is not None}
    scene = load_scene(args.scene, **overrides)
    if scene.desc.rendermode != "physical":
        print(f"note: {args.scene} is in {scene.desc.rendermode!r} mode; Mitsuba renders radiance, so "
              f"the comparison is meaningful in 'physical' mode only")
    res = reference.compare(scene, spp=args.spp, batches=args.batches, out_dir=args.output)
    print(f"wrote ours.png/.exr, mitsuba.png/.exr, diff.png, side_by_side.png to {args.output}")
    return res


def _study(args):
    import tracer
    rows = tracer.study(args.scene, args.output, budget=args.budget, width=args.width,
                        height=args.height, max_spp=args.max_spp, ref_max_spp=args.ref_max_spp,
                        quiet=args.quiet)
    info = tracer.study.last_info
    ref = info["reference"]
    print(f"{len(rows)} settings in {info['total_seconds']:.1f} s; reference {ref['spp']} spp, "
          f"estimated error {ref['error']:.3g}{' (cached)' if ref['cached'] else ''}")
    print(f"wrote study.csv, pareto.png, report.md to {args.output}")


def main(argv=None):
    from tracer.schema import INTEGRATORS, RENDER_MODES
    from tracer.tolerances import MIN_RAY_WEIGHT
    ap = argparse.ArgumentParser(prog="tracer", description="JIT-compiled Whitted ray tracer")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="render a scene file to an image")
    r.add_argument("scene", help="scene file (.json)")
    r.add_argument("-o", "--output", required=True, help="output image (.png, .exr or .ppm)")
    r.add_argument("--spp", type=int, help="samples per pixel (overrides the scene's sampling)")
    r.add_argument("--seed", type=int, help="random seed of the samples")
    r.add_argument("--width", type=int, help="image width (overrides camera.width)")
    r.add_argument("--height", type=int, help="image height (overrides camera.height)")
    r.add_argument("--mode", choices=RENDER_MODES, help="render mode")
    r.add_argument("--nbounces", type=int, help="max depth of the ray tree")
    r.add_argument("--integrator", choices=INTEGRATORS, default="whitted",
                   help="the Whitted tree (default) or its single-path estimator")
    r.add_argument("--min-weight", type=float, help="do not trace children whose RGB weight "
                   f"is at most this (default {MIN_RAY_WEIGHT:g})")
    r.add_argument("--time-budget", type=float, metavar="SECONDS",
                   help="render progressively until this much time is spent (compile excluded)")
    r.add_argument("--target-error", type=float, metavar="E",
                   help="render progressively until the estimated RMS error of the displayed "
                        "image is below E (--spp then caps the samples)")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=_render)
    c = sub.add_parser("compare", help="render with tracer and Mitsuba 3 and compare")
    c.add_argument("scene", help="scene file (.json), best in physical mode")
    c.add_argument("-o", "--output", required=True, help="output folder")
    c.add_argument("--spp", type=int, default=256, help="samples per pixel of each renderer")
    c.add_argument("--batches", type=int, default=16, help="independent batches (for the z-test)")
    c.add_argument("--width", type=int)
    c.add_argument("--height", type=int)
    c.set_defaults(fn=_compare)
    st = sub.add_parser("study", help="error vs. time over a grid of render settings")
    st.add_argument("scene", help="scene file (.json)")
    st.add_argument("-o", "--output", required=True, help="output folder (study.csv, pareto.png, "
                    "report.md; the reference cache in cache/)")
    st.add_argument("--budget", type=float, metavar="SECONDS",
                    help="bound the study's run time by thinning the grid")
    st.add_argument("--width", type=int, help="image width (default: the scene's, scaled to 320)")
    st.add_argument("--height", type=int, help="image height (give with --width)")
    st.add_argument("--max-spp", type=int, default=1024, help="the spp axis goes 1, 2, 4 .. this")
    st.add_argument("--ref-max-spp", type=int, default=4096,
                    help="the most samples the float64 reference may take")
    st.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    st.set_defaults(fn=_study)
    args = ap.parse_args(argv)
    from tracer.errors import SceneError, TracerSetupError
    try:
        args.fn(args)
    except (SceneError, TracerSetupError, ValueError) as e:
        print(f"tracer: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
