"""Command line: ``tracer render SCENE -o OUT [--spp N] [--width W --height H] [--mode M]``,
``tracer compare SCENE -o DIR``, ``tracer study SCENE -o DIR [--budget SECONDS]``,
``tracer sweep SCENE -o DIR --set KEY=V1,V2,... [--set ...] [--grid]``,
``tracer serve SCENE [--port N] [--host H]``, ``tracer --version``.

Every error a user can cause (bad arguments, a bad scene, an output path
that cannot be written, a full disk) ends as ``tracer: error: ...`` on
stderr with exit status 2; outputs are checked before anything is rendered.
"""
import argparse
import json
import os
import sys
import time


def version():
    """tracer.__version__: the installed package's version (importlib.metadata)."""
    import tracer
    return tracer.__version__


class _Help(argparse.HelpFormatter):
    """Help with each option's default appended, where it has one (not None
    or False) and its help does not already say it."""

    def _get_help_string(self, action):
        h = action.help or ""
        if "%(default)" not in h and "default" not in h and action.option_strings and \
                action.default not in (None, False, argparse.SUPPRESS):
            h += " (default: %(default)s)"
        return h


class _Parser(argparse.ArgumentParser):
    """argparse, with errors as ``tracer: error: ...`` (after the usage line)."""

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(2, f"tracer: error: {message}\n")


def _check_folder(path):
    from tracer.image import check_folder
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"-o {path!r}: it is a file; the output here is a folder")
    check_folder(path, f"-o {path!r}")


def _render(args):
    import tracer
    from tracer.image import check_output_path
    from tracer.scene import load_scene
    check_output_path(args.output)            # before the render, not after
    overrides = {k: v for k, v in (*_size(args), ("rendermode", args.mode),
                                   ("nbounces", args.nbounces)) if v is not None}
    t0 = time.perf_counter()
    scene = load_scene(args.scene, **overrides)
    t_load = time.perf_counter() - t0
    print(f"loaded {scene} in {t_load:.3f} s (BVH build {scene.host.bvh_seconds:.3f} s)")
    img = tracer.render(scene, spp=args.spp, seed=args.seed, pattern=args.pattern,
                        progress=not args.quiet, integrator=args.integrator,
                        min_weight=args.min_weight, time_budget=args.time_budget,
                        target_error=args.target_error)
    out = img.save(args.output)
    s = img.stats
    print(f"rendered {s['width']}x{s['height']} at {s['spp']:g} spp ({s['pattern']}), "
          f"mode {s['mode']}, integrator {s['integrator']}, "
          f"features: {', '.join(s['features']) or 'none'}")
    if s.get("batches"):
        e = s["estimated_error"]
        print("estimated RMS error of the displayed image: "
              f"{'none (one batch: no spread to estimate it from)' if e is None else f'{e:.4g}'} "
              f"({s['batches']} batches of {s['samples_per_pass']} samples)")
    if s["pattern"] == "adaptive" and "max_spp" in s:
        print(f"adaptive: {s['spp']:.1f} samples per pixel on average, at most {s['max_spp']}")
    if s.get("adaptive_fallback"):
        print(f"not adaptive: {s['adaptive_fallback']}")
    print(f"kernels: {s['kernels_compiled']} compiled, {s['kernel_cache_hits']} cache hits; "
          f"compile {s['compile_seconds']:.3f} s, execute {s['execute_seconds']:.3f} s, "
          f"render wall {s['wall_seconds']:.3f} s")
    print(f"wrote {out}")


def _size(args):
    """(("width", w), ("height", h)) of --width/--height: one of them alone
    keeps the scene's aspect (tracer.scene.image_size)."""
    w, h = args.width, args.height
    if (w is None) != (h is None):
        from tracer.scene import image_size
        w, h = image_size(args.scene, w, h)
    return (("width", w), ("height", h))


def _compare(args):
    from tracer import reference
    from tracer.scene import load_scene
    _check_folder(args.output)
    per, actual = reference.check_batches(args.spp, args.batches)
    overrides = {k: v for k, v in (*_size(args), ("rendermode", args.mode)) if v is not None}
    scene = load_scene(args.scene, **overrides)
    say = (lambda *a: None) if args.quiet else print
    if actual != args.spp:
        say(f"note: --spp {args.spp} is not a multiple of --batches {args.batches}; rendering "
              f"{actual} spp ({args.batches} batches of {per})")
    if scene.desc.rendermode != "physical":
        say(f"note: {args.scene} is in {scene.desc.rendermode!r} mode; Mitsuba renders radiance, so "
              f"the comparison is meaningful in 'physical' mode only (try --mode physical)")
    if any(c > 0 for c in scene.desc.background):
        say(f"note: the background {list(scene.desc.background)} is not black; Mitsuba gets it as "
              f"a constant emitter, which also lights diffuse surfaces (Whitted shading does not), "
              f"so the images differ by design; compare with a black background")
    res = reference.compare(scene, spp=actual, batches=args.batches, out_dir=args.output,
                            quiet=args.quiet)
    say(f"wrote ours.png/.exr, mitsuba.png/.exr, diff.png, side_by_side.png to {args.output}")
    return res


def _serve(args):
    from tracer.workflows.serve import start
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be 0..65535, got {args.port}")

    def ready(server):
        print(f"tracer: serving {args.scene} at {server.url} (Ctrl-C stops)", flush=True)
    try:
        start(args.scene, port=args.port, host=args.host, keys=args.key, spp=args.spp,
              integrator=args.integrator, on_ready=ready)
    except KeyError as e:
        raise ValueError(f"--key: {e.args[0]}") from None


def _study(args):
    import tracer
    _check_folder(args.output)
    rows = tracer.study(args.scene, args.output, budget=args.budget, width=args.width,
                        height=args.height, max_spp=args.max_spp, ref_max_spp=args.ref_max_spp,
                        quiet=args.quiet, clock=args.clock)
    info = rows.info
    ref = info["reference"]
    print(f"{len(rows)} settings in {info['total_seconds']:.1f} s; reference {ref['spp']} spp, "
          f"estimated error {ref['error']:.3g}{' (cached)' if ref['cached'] else ''}")
    print(f"wrote study.csv, pareto.png, report.md to {args.output}")


def parse_set(text):
    """``KEY=V1,V2,...`` -> (KEY, [V1, V2, ...]); the values are JSON
    (``kd=0.2,0.8``, ``intensity=[1,0,0],[0,1,0]``, ``isrefractive=true,false``)."""
    key, eq, vals = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise ValueError(f"--set {text!r}: expected KEY=V1,V2,... (e.g. camera.fov=30,45,60)")
    try:
        values = json.loads("[" + vals + "]")
    except json.JSONDecodeError as e:
        raise ValueError(f"--set {key}: cannot read the values {vals!r} as JSON values separated "
                         f"by commas (e.g. 0.2,0.8 or [1,0,0],[0,1,0] or true,false): "
                         f"{e.msg} at character {e.pos}") from None
    if not values:
        raise ValueError(f"--set {key}: no values given")
    return key, values


def _sweep(args):
    import tracer
    from tracer.errors import TracerSetupError
    from tracer.scene import load_scene
    changes = {}
    for text in args.set:
        k, v = parse_set(text)
        if k in changes:
            raise ValueError(f"--set {k}: given twice; list all its values in one --set")
        changes[k] = v
    _check_folder(args.output)
    overrides = {k: v for k, v in _size(args) if v is not None}
    t0 = time.perf_counter()
    scene = load_scene(args.scene, **overrides)
    client = None
    if args.scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            raise TracerSetupError('--scheduler needs Dask: pip install -e ".[dask]"') from None
        client = Client(args.scheduler)
    try:
        sw = tracer.sweep(scene, changes, spp=args.spp, seed=args.seed, grid=args.grid,
                          client=client, progress=not args.quiet)
    except ValueError as e:
        # the API's words for its options are the command line's flags here
        raise ValueError(str(e).replace("grid=True", "--grid")) from None
    finally:
        if client is not None:
            client.close()
    paths = sw.save(args.output)
    total = time.perf_counter() - t0
    rows = sw.table
    groups = len({r["group"] for r in rows})
    print(f"swept {len(rows)} frames of {args.scene} ({groups} kernel group"
          f"{'s' if groups != 1 else ''}); varying: {', '.join(sw.varying) or 'nothing'}")
    print(f"kernels compiled: {sum(r['kernels_compiled'] for r in rows)} "
          f"(per frame: {' '.join(str(r['kernels_compiled']) for r in rows)})")
    print(f"render wall {sum(r['wall_seconds'] for r in rows):.3f} s, execute "
          f"{sum(r['execute_seconds'] for r in rows):.3f} s, compile "
          f"{sum(r['compile_seconds'] for r in rows):.3f} s; sweep {sw.seconds:.3f} s, "
          f"total with load and files {total:.3f} s")
    names = [os.path.basename(p) for p in paths]
    frames = [n for n in names if n.startswith("frame_")]
    rest = [n for n in names if not n.startswith("frame_")]
    print(f"wrote {args.output}: {frames[0]}" + (f" .. {frames[-1]}" if len(frames) > 1 else "")
          + f" ({len(frames)} frames), " + ", ".join(rest))


def parser():
    """The argparse parser of the command line; ``parser().commands`` maps
    each subcommand's name to its parser (docs/cli.md is made from them)."""
    from tracer.schema import INTEGRATORS, PATTERNS, RENDER_MODES
    from tracer.tolerances import MIN_RAY_WEIGHT
    ap = _Parser(prog="tracer", description="JIT-compiled Whitted ray tracer", formatter_class=_Help)
    ap.add_argument("--version", action="version", version=f"tracer {version()}")
    sub = ap.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    r = sub.add_parser("render", help="render a scene file to an image", formatter_class=_Help)
    r.add_argument("scene", help="scene file (.json)")
    r.add_argument("-o", "--output", required=True, help="output image (.png, .exr or .ppm)")
    r.add_argument("--spp", type=int, help="samples per pixel (default: the scene's sampling.spp, "
                   "1 if absent)")
    r.add_argument("--seed", type=int, help="random seed of the samples (default: the scene's "
                   "sampling.seed, 0 if absent)")
    r.add_argument("--pattern", choices=PATTERNS, help="where in the pixel the samples fall; "
                   "adaptive: more where the estimated error is largest (default: the scene's "
                   "sampling.pattern, else center at 1 spp and stratified above)")
    r.add_argument("--width", type=int, help="image width (overrides camera.width; alone, the "
                   "height follows the scene's aspect)")
    r.add_argument("--height", type=int, help="image height (overrides camera.height)")
    r.add_argument("--mode", choices=RENDER_MODES, help="render mode (default: the scene's "
                   "rendermode)")
    r.add_argument("--nbounces", type=int, help="max depth of the ray tree (default: the scene's "
                   "nbounces, 8 if absent)")
    r.add_argument("--integrator", choices=INTEGRATORS, default="whitted",
                   help="the Whitted tree or its single-path estimator")
    r.add_argument("--min-weight", type=float, help="do not trace children whose RGB weight "
                   f"is at most this (default {MIN_RAY_WEIGHT:g})")
    r.add_argument("--time-budget", type=float, metavar="SECONDS",
                   help="render progressively until this much time is spent (compile excluded)")
    r.add_argument("--target-error", type=float, metavar="E",
                   help="render progressively until the estimated RMS error of the displayed "
                        "image is below E (--spp then caps the samples)")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=_render)
    c = sub.add_parser("compare", help="render with tracer and Mitsuba 3 and compare",
                       formatter_class=_Help)
    c.add_argument("scene", help="scene file (.json), best in physical mode")
    c.add_argument("-o", "--output", required=True, help="output folder")
    c.add_argument("--spp", type=int, default=256, help="samples per pixel of each renderer, "
                   "at least --batches; rounded down to a multiple of it")
    c.add_argument("--batches", type=int, default=16, help="independent batches (for the z-test), "
                   "at least 2")
    c.add_argument("--width", type=int, help="image width (overrides camera.width; alone, the "
                   "height follows the scene's aspect)")
    c.add_argument("--height", type=int, help="image height (overrides camera.height)")
    c.add_argument("--mode", choices=RENDER_MODES, help="render mode (overrides rendermode; "
                   "Mitsuba's images are 'physical')")
    c.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors "
                   "(the images are written all the same)")
    c.set_defaults(fn=_compare)
    st = sub.add_parser("study", help="error vs. time over a grid of render settings",
                        formatter_class=_Help)
    st.add_argument("scene", help="scene file (.json)")
    st.add_argument("-o", "--output", required=True, help="output folder (study.csv, pareto.png, "
                    "report.md; the reference cache in cache/)")
    st.add_argument("--budget", type=float, metavar="SECONDS",
                    help="bound the study's run time by thinning the grid")
    st.add_argument("--width", type=int, help="image width (default: the scene's, scaled to 320; "
                    "alone, the height follows the scene's aspect)")
    st.add_argument("--height", type=int, help="image height (alone, the width follows the "
                    "scene's aspect)")
    st.add_argument("--clock", choices=("wall", "kernel"), default="wall",
                    help="the time of the front, knee, plot and report: the wall time of a warm "
                    "call (what you wait for) or kernel execution only")
    st.add_argument("--max-spp", type=int, default=1024, help="the spp axis goes 1, 2, 4 .. this")
    st.add_argument("--ref-max-spp", type=int, default=4096,
                    help="the most samples the float64 reference may take")
    st.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    st.set_defaults(fn=_study)
    sw = sub.add_parser("sweep", help="render a scene for a list (or grid) of parameter values",
                        formatter_class=_Help)
    sw.add_argument("scene", help="scene file (.json)")
    sw.add_argument("-o", "--output", required=True, help="output folder (frame_0000.png .., "
                    "sheet.png, sweep.gif, sweep.csv)")
    sw.add_argument("--set", action="append", required=True, metavar="KEY=V1,V2,...",
                    help="a parameter (a key of tracer.traverse, or camera.width, camera.height, "
                         "nbounces, rendermode) and its values, JSON, comma-separated: "
                         "scene.shapes[0].material.kd=0.2,0.8 or "
                         "scene.lightsources[0].intensity=[1,0,0],[0,1,0]; repeat for more keys "
                         "(zipped, or every combination with --grid)")
    sw.add_argument("--grid", action="store_true", help="every combination of the --set values")
    sw.add_argument("--spp", type=int, help="samples per pixel")
    sw.add_argument("--seed", type=int, help="random seed of the samples")
    sw.add_argument("--width", type=int, help="image width (overrides camera.width)")
    sw.add_argument("--height", type=int, help="image height (overrides camera.height)")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="render on a Dask cluster, e.g. "
                    "tcp://scheduler:8786 (needs the dask extra)")
    sw.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(fn=_sweep)
    sv = sub.add_parser("serve", help="the explorer as a web page (and an HTTP interface)",
                        formatter_class=_Help)
    sv.add_argument("scene", help="scene file (.json)")
    sv.add_argument("--port", type=int, default=8000, help="TCP port (0: any free one)")
    sv.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every "
                    "interface; anyone who reaches it can render and read the scene)")
    sv.add_argument("--spp", type=int, help="samples per pixel of a full frame (default: the "
                    "scene's)")
    sv.add_argument("--integrator", choices=INTEGRATORS, default="whitted", help="integrator")
    sv.add_argument("--key", action="append", metavar="KEY", help="offer a control for this key "
                    "only (repeat; default: every continuous key)")
    sv.set_defaults(fn=_serve)
    ap.commands = dict(sub.choices)
    return ap


def main(argv=None):
    ap = parser()
    args = ap.parse_args(argv)
    from tracer.errors import SceneError, TracerSetupError, VariantError
    try:
        args.fn(args)
    except (SceneError, TracerSetupError, VariantError, ValueError) as e:
        print(f"tracer: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:                      # writing an output: a full disk, a vanished folder
        where = f"{e.filename}: " if e.filename else ""
        print(f"tracer: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
