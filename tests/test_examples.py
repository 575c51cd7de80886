"""Every example runs at a tiny size (so none rots) and prints its table."""
import math
import os
import subprocess
import sys

import pytest

from conftest import ROOT, SCENES


def run(script, *args):
    # PYTHONPATH: the examples import this tree's tracer, not an installed one
    # (a script's own folder, not the cwd, comes first on sys.path).
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [ROOT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    r = subprocess.run([sys.executable, os.path.join(ROOT, "examples", script), *args],
                       capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test01_bench_scenes():
    out = run("bench/bench_scenes.py", "--runs", "1", os.path.join(SCENES, "12_textured_chair.json"))
    assert "compile s" in out and "12_textured_chair.json" in out and "texture lookups" in out


def test02_bench_memory():
    out = run("bench/bench_memory.py", "--scene", os.path.join(SCENES, "05_blinn_phong.json"),
              "--width", "32", "--height", "24", "--spp", "1", "4")
    rows = [l for l in out.splitlines() if l.strip().split(" ")[0] in ("1", "4")]
    assert len(rows) == 2 and "peak RSS" in out


def test03_bench_traversal():
    pytest.importorskip("mitsuba")
    out = run("bench/bench_traversal.py", "--quick", "--runs", "1", "--sizes", "10k", "--full")
    rows = [l.split() for l in out.splitlines() if l.startswith("  10k")]
    assert "nothing to measure" in out or (
        "full ratio" in out and len(rows) == 2 and all(len(r) == 15 for r in rows))


def test03b_bench_wide():
    out = run("bench/bench_wide.py", "--quick", "--runs", "1", "--sizes", "10k")
    rows = [l.split() for l in out.splitlines() if l.startswith("  10k")]
    assert "nothing to measure" in out or (len(rows) == 6 and all(len(r) == 8 for r in rows))


def test04_sweep_and_fit():
    out = run("sweep_and_fit.py", "--width", "32", "--steps", "30")
    compiled = [int(l.split()[3]) for l in out.splitlines() if l.startswith("sweep:") and l.split()[1][0].isdigit()]
    assert len(compiled) == 4 and compiled[1:] == [0, 0, 0]      # the sweep re-uses the kernel
    r = float(out.strip().splitlines()[-1].split()[3])
    assert abs(r - 0.8) < 0.05                                   # the fit recovers the reflectivity


def test05_hard_cases():
    out = run("hard_cases.py", "--width", "16", "--height", "12")
    rows = [l for l in out.splitlines() if l.startswith(("smallpt", "one sphere", "eta 100"))]
    assert len(rows) == 3 and all(len(r.split()) >= 4 for r in rows), out


def test06_bench_robustness():
    out = run("bench/bench_robustness.py", "--width", "32", "--height", "24", "--runs", "1",
              "--scene", os.path.join(SCENES, "07_refraction.json"))
    rows = {l.split("  ")[0].strip(): l.split() for l in out.splitlines()[2:] if l.strip()}
    assert set(rows) == {"all on", "precise_quadrics off", "edge_fallback off",
                         "triangle_t_bound off", "all off"}, out
    assert float(rows["all on"][-1]) == 1.0 and all(float(r[-2]) > 0 for r in rows.values())


def test07_bench_features():
    out = run("bench/bench_features.py", "--width", "32", "--height", "24", "--runs", "1")
    rows = [l.split() for l in out.splitlines()[2:] if l.strip()]
    names = [l[:18].strip() for l in out.splitlines()[2:] if l.strip()]
    assert names == ["triangles", "spheres", "cylinders", "shadows, 1 light", "shadows, 4 lights",
                     "specular", "reflection", "refraction", "textures", "textures, dark",
                     "shading normals",
                     "jitter", "thin lens"], out
    assert "same image asserted" in out.splitlines()[0]
    for r in rows:                               # ops off, ops on, ops x, ms off, ms on, time x, diff
        ops_off, ops_on = int(r[-7]), int(r[-6])
        assert ops_on >= ops_off > 0 and float(r[-3]) > 0 and float(r[-1]) <= 1e-3, r


def test08_bench_adaptive():
    out = run("bench/bench_adaptive.py", "--width", "32", "--height", "24", "--spp", "8",
              "--ref-spp", "64", "--runs", "1")
    rows = [l.split() for l in out.splitlines() if l.strip().startswith(("adaptive", "stratified"))]
    assert [r[0] for r in rows] == ["adaptive", "stratified", "stratified", "stratified"]
    assert all(0 <= float(r[2]) < 1 and float(r[3]) > 0 for r in rows)
    # --budgets: both patterns, first and repeated renders, in the budget of 8 stratified spp
    out = run("bench/bench_adaptive.py", "--budgets", "--width", "32", "--height", "24",
              "--spp", "8", "--ref-spp", "64", "--runs", "1")
    rows = [l.split() for l in out.splitlines() if l.strip().startswith("strat 8")]
    assert [(r[3], r[4]) for r in rows] == [("first", "stratified"), ("first", "adaptive"),
                                            ("repeated", "stratified"), ("repeated", "adaptive")]
    assert all(float(r[2]) > 0 and 0 <= float(r[5]) < 1 and float(r[6]) >= 4 for r in rows), out


def test09_bench_sweep():
    out = run("bench/bench_sweep.py", "--width", "16", "--frames", "3", "--runs", "1")
    assert "same image in both modes (asserted)" in out.splitlines()[0]
    rows = {l.split()[0]: l for l in out.splitlines() if l.startswith(("plain ", "frozen "))}
    assert set(rows) == {"plain", "frozen"}, out
    for l in rows.values():
        # frame [range], kernel [range], ratio [range], update, render-kernel, readback, compiled, first
        f = l.split()
        assert float(f[1]) > 0 and float(f[3]) > 0 and float(f[5]) > 0, l
        assert int(f[-2]) == 0, l                    # frames after the first compile nothing


def test10_fit_geometry(tmp_path):
    out = run("fit_geometry.py", "--width", "48", "--steps", "60", "--out", str(tmp_path))
    last = out.strip().splitlines()
    err = float(next(l for l in last if l.startswith("recovered")).split("error ")[1].split()[0])
    start = float(next(l for l in last if l.startswith("recovered")).split("start ")[1].rstrip(")"))
    assert err < 0.25 * start                         # the fit moved the sphere most of the way
    assert "kernels compiled after the first step: 0" in out
    assert (tmp_path / "loss.png").stat().st_size > 1000 and (tmp_path / "final.png").exists()


def test10b_fit_light(tmp_path):
    """A point light's position from its sphere's shadow on a floor
    (shadow-boundary derivatives, tracer.diff.shadow_edges), within 2%."""
    out = run("fit_light.py", "--width", "32", "--out", str(tmp_path))
    line = next(l for l in out.strip().splitlines() if l.startswith("recovered"))
    err = float(line.split("relative error ")[1].split()[0])
    assert err < 0.02, out
    assert "kernels compiled after the first step: 0" in out
    assert (tmp_path / "loss.png").stat().st_size > 1000 and (tmp_path / "final.png").exists()


def test10d_fit_pose(tmp_path):
    """A chair's rotation (14, -22, 11 degrees) and translation recovered
    from the identity, through its silhouettes, creases and shadow: within
    1 degree and 1% of its size (issue 21's bar; at 64x64, 100 steps it
    ended at 0.14 degrees and 0.14%)."""
    out = run("fit_pose.py", "--width", "48", "--steps", "100", "--out", str(tmp_path))
    line = next(l for l in out.strip().splitlines() if l.startswith("rotation error"))
    e_rot = float(line.split("rotation error ")[1].split()[0])
    e_tra = float(line.split("translation error ")[1].split("%")[0])
    assert e_rot < 1.0 and e_tra < 1.0, out
    assert "kernels compiled after the first step: 0" in out
    assert (tmp_path / "loss.png").stat().st_size > 1000 and (tmp_path / "final.png").exists()


def test10e_fit_camera(tmp_path):
    """A camera's position and fov recovered from an image of a known scene
    (every edge moves with the camera): from 0.49 units and 6 degrees away
    to within 0.02 units and 0.3 degrees (at 64x64, 100 steps: 0.0037 and
    0.067; position and fov nearly trade off, a dolly against a zoom, so a
    smaller image converges slower: 0.035 and 0.48 at 48x48)."""
    out = run("fit_camera.py", "--width", "64", "--steps", "100", "--out", str(tmp_path))
    line = next(l for l in out.strip().splitlines() if l.startswith("position error"))
    e_pos = float(line.split("position error ")[1].split()[0])
    e_fov = float(line.split("fov error ")[1].split()[0])
    assert e_pos < 0.02 and e_fov < 0.3, out
    assert "kernels compiled after the first step: 0" in out
    assert (tmp_path / "loss.png").stat().st_size > 1000 and (tmp_path / "final.png").exists()


def test10f_fit_texture(tmp_path):
    """A 32x32 texture recovered from the image of a quad by tracer.opt.Fit's
    recorded steps: the texels' RMS error under a fifth of the start's (at
    64x64, 60 steps it ended at 0.015 from 0.21), every step after the first
    replayed (the example prints "recorded")."""
    out = run("fit_texture.py", "--width", "64", "--texels", "32", "--steps", "60",
              "--out", str(tmp_path))
    line = next(l for l in out.strip().splitlines() if l.startswith("texel RMS error"))
    err = float(line.split()[3])
    start = float(line.split("start ")[1].rstrip(")"))
    assert err < 0.2 * start, out
    assert "(recorded)" in out, out
    assert (tmp_path / "loss.png").stat().st_size > 1000 and (tmp_path / "final.png").exists()


def test10c_fit_glass(tmp_path):
    """A glass sphere's refractive index from the refracted edges of flat
    stripes behind it (tracer.diff.chain_edges), within 2%; without the edge
    terms the same fit ends more than 2% off (at 32x32: 0.6% and 4.0%; the
    example's default 48x48 0.01% and 5%, in 1.6x the time)."""
    def error(*args):
        out = run("fit_glass.py", "--width", "32", "--out", str(tmp_path), *args)
        line = next(l for l in out.strip().splitlines() if l.startswith("recovered"))
        return float(line.split("relative error ")[1].split()[0]), out
    err, out = error()
    assert err < 0.02, out
    assert (tmp_path / "loss.png").stat().st_size > 1000 and (tmp_path / "final.png").exists()
    err, out = error("--no-edges")
    assert err > 0.02, out


def test11_bench_refit():
    out = run("bench/bench_refit.py", "--scene", os.path.join(SCENES, "11_chair.json"),
              "--width", "32", "--height", "24", "--runs", "1")
    rows = [l.split() for l in out.splitlines() if l.startswith(("translate", "rotate"))]
    assert len(rows) == 4 and all(float(r[-2]) > 0 and float(r[-1]) > 0 for r in rows), out


def test12_bench_dask():
    pytest.importorskip("distributed")
    out = run("bench/bench_dask.py", "--scene", os.path.join(SCENES, "06_reflection.json"),
              "--width", "32", "--height", "24", "--frames", "4", "--runs", "1")
    assert "same frames as the local sweep asserted" in out       # the bench asserts it
    rows = {l.split()[0]: l.split() for l in out.splitlines() if l.strip().split(" ")[0] in
            ("local", "1", "2")}
    assert set(rows) == {"local", "1", "2"}, out
    for n in ("1", "2"):                  # start-up, first sweep, compiled, cold, warm, f/s, x, x
        r = rows[n]
        assert len(r) == 9 and float(r[1]) > 0 and float(r[5]) > 0 and int(r[3]) >= int(n)
    assert float(rows["1"][7]) == 1.0 and float(rows["2"][8]) > 0


def test13_bench_render():
    pytest.importorskip("mitsuba")
    out = run("bench/bench_render.py", "--scenes", "glass", "--width", "32", "--height", "24",
              "--spp", "2", "--runs", "1")
    row = next(l.split() for l in out.splitlines() if l.startswith("glass "))
    assert float(row[1]) > 0 and float(row[2]) > 0 and float(row[3]) > 0, out
    stages = [l.split() for l in out.splitlines() if l.startswith(("primary", "+ "))]
    assert len(stages) == 4 and "lane occupancy" in out
    assert int(stages[0][-3].replace(",", "")) == 32 * 24 * 2      # camera rays


def test14_bench_gradients():
    """Every task's rows at a tiny size: ours and Mitsuba's integrators, each
    with a time, a gradient and central differences, or the reason it is n/a."""
    pytest.importorskip("mitsuba")
    out = run("bench/bench_gradients.py", "--width", "32", "--height", "32", "--spp", "2",
              "--runs", "1", "--quick")
    rows = {(f[0], f[2]): f for f in (l.split() for l in out.splitlines())
            if len(f) > 3 and f[1] == "32x32"}
    expect = {"texture": ["ours:singlepath", "mitsuba:prb"],
              "shadow": ["ours:singlepath", "mitsuba:direct_projective", "mitsuba:prb"],
              "glass": ["ours:singlepath", "mitsuba:prb"]}
    if "mesh:" in out:              # the spot cow, or the chair without ../shared/real-assets
        for t in ("translate", "rotate"):
            expect[t] = ["ours:singlepath", "mitsuba:direct_projective", "mitsuba:prb_projective"]
    assert sorted(rows) == sorted((t, r) for t, rs in expect.items() for r in rs), out
    for key, f in rows.items():
        cd = [float(c) for c in f[-2:]] if f[3] == "n/a" else [float(c) for c in f[-3:-1]]
        assert all(math.isfinite(c) for c in cd), f             # every row: central differences
        if f[3] == "n/a":
            continue
        # task size renderer s/step range x-ours first RSS gradient s.e. cd1 cd2 err
        assert len(f) == 13 and float(f[3]) > 0 and float(f[6]) > 0, f
        assert math.isfinite(float(f[8])) and f[7] == "-", f   # (--quick: no RSS processes)
    for task in ("texture", "shadow", "glass"):                # ours differentiates these
        assert rows[(task, "ours:singlepath")][3] != "n/a", out
    assert rows[("glass", "mitsuba:prb")][3] == "n/a"         # Mitsuba cannot
    assert "cosine similarity" in out


def test14b_bench_mesh_steps():
    """A row per real mesh present (or its skip), each with a positive step
    time and a finite gradient."""
    out = run("bench/bench_mesh_steps.py", "--meshes", "spot", "--width", "24", "--steps", "1")
    row = next(l.split() for l in out.splitlines() if l.startswith("spot "))
    if "skipped:" not in row:
        assert int(row[1]) == 5856 and int(row[2]) > 0 and float(row[3]) > 0, out
        assert math.isfinite(float(row[5])) and math.isfinite(float(row[6])), out


def test15_bench_launch_prints_every_workflow():
    """The launch benchmark runs (tiny: one call each) and prints a row per
    workflow: its launch groups (the adaptive passes from ROUNDS), kernels
    launched and times, every number non-negative; the one-render step
    rows of the plain loop and of tracer.opt.Fit (which the bench asserts
    recorded)."""
    import importlib
    rounds = importlib.import_module("tracer.renderer.adaptive").ROUNDS
    out = run("bench/bench_launch.py", "--runs", "1", "--width", "32", "--height", "24")
    rows = {}
    for line in out.strip().splitlines()[2:]:
        tok = line.split()
        rows[" ".join(tok[:-7])] = [float(x) for x in tok[-7:]]
    assert len(rows) == 14, out
    assert {"one-render step (colour) 64x64", "one-render step (colour), Fit 64x64",
            "one-render step (light position), Fit 64x64"} <= set(rows)
    assert all(x >= 0 for r in rows.values() for x in r), out
    assert rows[f"adaptive 16 spp, {rounds + 1} passes"][0] == rounds + 1
    assert rows["progressive, 16 batches"][0] == 16
    assert all(r[1] >= 1 for r in rows.values())          # every call launched kernels
