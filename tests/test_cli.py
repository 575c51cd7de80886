"""The command line and the LLVM guard."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import tracer
from tracer import llvm

from conftest import ROOT, SCENES


def run(*args):
    return subprocess.run([sys.executable, "-m", "tracer", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test01_render_prints_what_it_did_and_writes_the_image(tmp_path):
    out = tmp_path / "x.png"
    r = run("render", os.path.join(SCENES, "05_blinn_phong.json"), "-o", str(out),
            "--width", "40", "--height", "30", "-q")
    assert r.returncode == 0, r.stderr
    assert out.exists()
    assert "rendered 40x30 at 1 spp" in r.stdout
    assert "compile" in r.stdout and "execute" in r.stdout
    assert "shadows" in r.stdout            # features compiled in


def test01b_singlepath_integrator_from_the_command_line(tmp_path):
    out = tmp_path / "sp.png"
    r = run("render", os.path.join(SCENES, "07_refraction.json"), "-o", str(out), "--width", "32",
            "--height", "24", "--spp", "4", "--integrator", "singlepath", "-q")
    assert r.returncode == 0, r.stderr
    assert "integrator singlepath" in r.stdout and out.exists()


def test02_bad_scene_exits_2_with_the_field(tmp_path):
    r = run("render", os.path.join(SCENES, "05_blinn_phong.json"), "-o", str(tmp_path / "y.png"),
            "--width", "0")
    assert r.returncode == 2
    assert "camera.width" in r.stderr and "Traceback" not in r.stderr


def test03_llvm_guard_names_the_fix(monkeypatch):
    import drjit as dr
    monkeypatch.setattr(llvm, "_checked", False)
    monkeypatch.setattr(dr.detail, "llvm_version", lambda: (15, 0, 7))
    with pytest.raises(tracer.TracerSetupError, match="libllvm19"):
        llvm.check_llvm()
    monkeypatch.setattr(dr.detail, "llvm_version", lambda: (19, 1, 7))
    llvm.check_llvm()                       # a good version passes


def test04_find_libllvm_picks_16_or_newer():
    p = llvm.find_libllvm()
    if p is None:
        pytest.skip("no libLLVM >= 16 on the usual paths")
    import re
    assert int(re.search(r"libLLVM[-.](?:so\.)?(\d+)", os.path.basename(p)).group(1)) >= 16


def test05_compare_command_writes_the_images(tmp_path):
    pytest.importorskip("mitsuba")
    scene = os.path.join(ROOT, "tests", "references", "scenes", "spheres.json")
    r = run("compare", scene, "-o", str(tmp_path), "--spp", "16", "--batches", "4",
            "--width", "32", "--height", "24")
    assert r.returncode == 0, r.stderr
    assert "mean |error|" in r.stdout and "z-test pass" in r.stdout
    assert (tmp_path / "side_by_side.png").exists() and (tmp_path / "diff.png").exists()
    q = run("compare", scene, "-o", str(tmp_path / "q"), "--spp", "8", "--batches", "2",
            "--width", "16", "--height", "12", "-q")
    assert q.returncode == 0 and q.stdout == "", q.stdout + q.stderr
    assert (tmp_path / "q" / "side_by_side.png").exists()


def test06_sweep_writes_frames_sheet_gif_csv_and_prints_a_summary(tmp_path):
    r = run("sweep", os.path.join(SCENES, "06_reflection.json"), "-o", str(tmp_path),
            "--set", "scene.shapes[0].material.reflectivity=0.2,0.8",
            "--set", "scene.lightsources[0].intensity=[1,1,1],[1,0.5,0.5]", "--grid",
            "--width", "40", "--height", "30", "-q")
    assert r.returncode == 0, r.stderr
    assert "swept 4 frames" in r.stdout and "kernels compiled:" in r.stdout
    assert "frame_0000.png .. frame_0003.png (4 frames), sheet.png, sweep.gif, sweep.csv" in r.stdout
    for name in ("frame_0003.png", "sheet.png", "sweep.gif", "sweep.csv"):
        assert (tmp_path / name).exists()
    lines = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(lines) == 5 and '"[1.0, 0.5, 0.5]"' in lines[2]


@pytest.mark.parametrize("setting, message", [
    ("scene.shapes[0].material.reflectivity=0.2,2", "scene.shapes[0].material.reflectivity: "
     "frame 1: expected a number >= 0 and <= 1, got 2"),
    ("scene.shapes[0].material.reflectivity=0.2,x", "--set scene.shapes[0].material.reflectivity: "
     "cannot read the values '0.2,x'"),
    ("reflectivity", "--set 'reflectivity': expected KEY=V1,V2"),
    ("scene.shapes[5].material.kd=0.5", "unknown scene parameter 'scene.shapes[5].material.kd'"),
])
def test07_sweep_bad_setting_exits_2_naming_the_key(tmp_path, setting, message):
    r = run("sweep", os.path.join(SCENES, "06_reflection.json"), "-o", str(tmp_path),
            "--set", setting, "--width", "8", "--height", "6", "-q")
    assert r.returncode == 2 and message in r.stderr, r.stderr


def test07b_sweep_lists_of_two_lengths_name_the_flag(tmp_path):
    """Two --set of different lengths: the error names --grid (the API's
    message said grid=True)."""
    r = run("sweep", os.path.join(SCENES, "06_reflection.json"), "-o", str(tmp_path),
            "--set", "scene.shapes[0].material.reflectivity=0.2,0.5,0.8",
            "--set", "scene.lightsources[0].intensity=[1,1,1],[1,0.5,0.5]",
            "--width", "8", "--height", "6", "-q")
    assert r.returncode == 2 and "--grid" in r.stderr and "grid=True" not in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "sheet.png").exists()


SCENE = os.path.join(SCENES, "05_blinn_phong.json")


@pytest.fixture
def no_render(monkeypatch):
    """tracer.render replaced by a failure: what is checked before rendering never gets there."""
    def fail(*a, **k):
        raise AssertionError("rendered before the output was checked")
    monkeypatch.setattr(tracer, "render", fail)


@pytest.mark.parametrize("out, message", [
    ("x.jpg", "unknown image extension '.jpg' (use .png, .exr or .ppm)"),
    ("x", "unknown image extension '(none)'"),
    ("adir", "it is a directory"),
    ("afile/x.png", "afile' is a file, not a folder"),
])
def test08_render_checks_the_output_before_rendering(tmp_path, capsys, no_render, out, message):
    from tracer.cli import main
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("")
    assert main(["render", SCENE, "-o", str(tmp_path / out), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tracer: error: cannot save") and message in err, err


def test09_a_failed_write_ends_as_an_error_not_a_traceback(tmp_path, capsys, monkeypatch):
    import errno
    from tracer.cli import main

    def full(self, path):
        raise OSError(errno.ENOSPC, "No space left on device", os.fspath(path))
    monkeypatch.setattr(tracer.Image, "save", full)
    out = tmp_path / "x.png"
    assert main(["render", SCENE, "-o", str(out), "--width", "8", "--height", "6", "-q"]) == 2
    err = capsys.readouterr().err
    assert err == f"tracer: error: {out}: No space left on device\n"


def test10_bad_arguments_exit_2_with_tracer_error(capsys):
    from tracer.cli import main
    with pytest.raises(SystemExit) as e:
        main(["render", SCENE, "-o", "x.png", "--spp", "many"])
    assert e.value.code == 2
    assert "tracer: error: argument --spp: invalid int value: 'many'" in capsys.readouterr().err
    assert main(["render", SCENE, "-o", "x.png", "--spp", "0", "--width", "8", "--height", "6"]) == 2
    assert "tracer: error: spp must be an integer >= 1" in capsys.readouterr().err


def test11_version_and_defaults_in_help():
    from importlib.metadata import version
    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"tracer {version('tracer')}"
    assert tracer.__version__ == version("tracer")
    h = " ".join(run("compare", "--help").stdout.split())     # unwrapped
    assert "(default: 256)" in h and "(default: 16)" in h and "--mode" in h
    h = " ".join(run("render", "--help").stdout.split())
    assert "(default: whitted)" in h and "(default: None)" not in h


@pytest.mark.parametrize("spp, batches, message", [
    (16, 1, "batches must be an integer >= 2"),
    (16, 0, "batches must be an integer >= 2"),
    (8, 32, "spp must be >= batches (at least one sample per batch), got spp 8 with 32 batches"),
    (0, 4, "spp must be an integer >= 1"),
])
def test12_compare_refuses_batches_and_spp_it_cannot_render(tmp_path, capsys, spp, batches, message):
    from tracer.cli import main
    assert main(["compare", SCENE, "-o", str(tmp_path), "--spp", str(spp),
                 "--batches", str(batches), "--width", "8", "--height", "6"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tracer: error: ") and message in err and "Traceback" not in err


def test13_compare_reports_the_spp_it_rendered_the_times_and_the_background_caveat(
        tmp_path, capsys, monkeypatch):
    """Both renderers faked (no Mitsuba needed): what the command passes them and prints."""
    from tracer import reference
    from tracer.cli import main
    calls = []

    def fake(name):
        def render(scene, spp, batches, seed):
            calls.append((name, spp, batches, scene.desc.rendermode))
            h, w = scene.camera.height, scene.camera.width
            return np.full((h, w, 3), 0.5), np.full((h, w, 3), 0.01)
        return render
    monkeypatch.setattr(reference, "render_ours", fake("ours"))
    monkeypatch.setattr(reference, "render_mitsuba", fake("mitsuba"))
    scene = tmp_path / "bg.json"
    data = json.load(open(SCENE))
    data["scene"]["backgroundcolor"] = [0.1, 0.1, 0.1]
    scene.write_text(json.dumps(data))
    assert main(["compare", str(scene), "-o", str(tmp_path / "out"), "--spp", "50",
                 "--batches", "4", "--width", "8", "--height", "6", "--mode", "physical"]) == 0
    out = capsys.readouterr().out
    assert calls == [("ours", 48, 4, "physical"), ("mitsuba", 48, 4, "physical")]
    assert "--spp 50 is not a multiple of --batches 4; rendering 48 spp (4 batches of 12)" in out
    assert "is not black; Mitsuba gets it as a constant emitter" in out
    assert "no z-test: the images differ by design in a non-black background" in out
    assert "'physical' mode only" not in out                  # --mode physical took effect
    assert "render time: tracer" in out and "Mitsuba" in out
    assert (tmp_path / "out" / "side_by_side.png").exists()
    data["scene"]["backgroundcolor"] = [0, 0, 0]                # comparable: the z-test is shown
    scene.write_text(json.dumps(data))
    for mode, z in (("physical", True), ("phong", False)):
        assert main(["compare", str(scene), "-o", str(tmp_path / mode), "--spp", "48",
                     "--batches", "4", "--width", "8", "--height", "6", "--mode", mode]) == 0
        out = capsys.readouterr().out
        assert ("z-test pass 100.00% of pixels" in out and "48 spp in 4 batches of 12 each" in out) \
            == z, out
        assert ("no z-test: the images differ by design in 'phong' mode" in out) != z, out


def test13_a_width_alone_keeps_the_aspect(tmp_path):
    """--width alone had kept the file's height (the showcase at --width 480
    came out 480x640, its view cropped); now the height follows the aspect
    (960x640 -> 480x320), and --height alone the width."""
    from PIL import Image as PILImage
    show = os.path.join(SCENES, "showcase.json")
    r = run("render", show, "-o", str(tmp_path / "w.png"), "--width", "48", "--spp", "1", "-q")
    assert r.returncode == 0, r.stderr
    assert PILImage.open(tmp_path / "w.png").size == (48, 32)
    r = run("render", show, "-o", str(tmp_path / "h.png"), "--height", "16", "--spp", "1", "-q")
    assert r.returncode == 0 and PILImage.open(tmp_path / "h.png").size == (24, 16), r.stderr


def test14_pattern_and_one_batch_budgets(tmp_path, capsys):
    """--pattern picks where the samples fall (the scene's sampling.pattern
    otherwise): adaptive says its average and most samples a pixel got. A
    time budget that fits one batch has no error estimate: the command
    says so (it ended in a TypeError formatting None)."""
    from tracer.cli import main
    out = str(tmp_path / "a.png")
    scene = os.path.join(SCENES, "07_refraction.json")
    assert main(["render", scene, "-o", out, "--width", "32", "--height", "24", "--spp", "16",
                 "--pattern", "adaptive", "-q"]) in (0, None)
    text = capsys.readouterr().out
    assert "at 16 spp (adaptive)" in text and "adaptive: 16.0 samples per pixel on average, " \
        "at most" in text
    assert main(["render", scene, "-o", out, "--width", "32", "--height", "24",
                 "--time-budget", "1e-6", "-q"]) in (0, None)
    assert "none (one batch: no spread to estimate it from)" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["render", scene, "-o", out, "--pattern", "jittered"])
    assert "invalid choice: 'jittered'" in capsys.readouterr().err
