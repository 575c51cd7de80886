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
