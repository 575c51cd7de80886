"""The command line and the LLVM guard."""
import os
import subprocess
import sys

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
    assert "Traceback" not in r.stderr and not (tmp_path / "sheet.png").exists()
