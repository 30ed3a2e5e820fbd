"""scripts/build_extension.py: pins per Python (environment markers), which bundled wheels
Blender's installer takes into which Python, and the checks that stop a build whose wheels
would not serve every supported Blender."""

from __future__ import annotations

import os
import sys

import pytest

from helpers.env import ROOT

sys.path.insert(0, os.path.join(ROOT, "scripts"))
import build_extension as be  # noqa: E402


def test_requirements_pin_every_package_for_both_pythons():
    names = {}
    for py in be.PYTHONS:
        pins = be.requirements(python=py)
        got = [p.split("==")[0].lower() for p in pins]
        assert len(got) == len(set(got)), (py, pins)        # one pin per package
        names[py] = dict(p.lower().split("==") for p in pins)
    assert set(names["3.11"]) == set(names["3.13"]) == {
        "pycolmap", "opencv-python-headless", "xatlas", "openexr", "tifffile", "embreex",
        "numba", "llvmlite", "reportlab", "pillow"}
    assert names["3.11"]["numba"] == "0.61.2" and names["3.13"]["numba"] == "0.68.1"


def test_markers():
    assert be.marker_admits('python_version == "3.11"', "3.11")
    assert not be.marker_admits('python_version == "3.11"', "3.13")
    assert be.marker_admits('python_version >= "3.12" and python_version < "3.14"', "3.13")
    assert not be.marker_admits("python_version >= '3.12'", "3.11")
    with pytest.raises(be.BuildError, match="not understood"):
        be.marker_admits('sys_platform == "linux"', "3.11")


def test_requirement_lines_must_be_exact_pins(tmp_path):
    p = tmp_path / "requirements.txt"
    p.write_text("numba>=0.61\n")
    with pytest.raises(be.BuildError, match="not one exact pin"):
        be.requirements(str(p))


@pytest.mark.parametrize("wheel, into", [
    ("numba-0.61.2-cp311-cp311-manylinux2014_x86_64.whl", {"3.11"}),
    ("numba-0.68.1-cp313-cp313-win_amd64.whl", {"3.13"}),
    ("opencv_python_headless-4.11.0.86-cp37-abi3-win_amd64.whl", {"3.11", "3.13"}),
    ("tifffile-2026.3.3-py3-none-any.whl", {"3.11", "3.13"}),
    ("x-1.0-cp312-abi3-win_amd64.whl", {"3.13"}),
    ("x-1.0-cp314-cp314-win_amd64.whl", set()),
])
def test_which_python_takes_a_wheel(wheel, into):
    """As Blender's installer (bl_pkg) decides: the same version, or abi3 of an older one."""
    assert {py for py in be.PYTHONS if be.installs_into(wheel, py)} == into


def test_two_abi3_versions_of_one_package_are_refused(tmp_path, monkeypatch):
    """Two abi3 wheels of one package (a pin per Python) would both install into 3.13."""
    d = tmp_path / "linux-x64"
    d.mkdir()
    for f in ("cv-4.11-cp37-abi3-manylinux_2_17_x86_64.whl",
              "cv-4.12-cp37-abi3-manylinux_2_17_x86_64.whl"):
        (d / f).write_bytes(b"")
    req = tmp_path / "requirements.txt"
    req.write_text('cv==4.11; python_version == "3.11"\ncv==4.12; python_version == "3.13"\n')
    monkeypatch.setattr(be, "_wheel_dir", lambda platform: str(d))
    real = be.requirements
    monkeypatch.setattr(be, "requirements", lambda path=None, python=None: real(str(req), python))
    with pytest.raises(be.BuildError, match="would also install"):
        be.platform_wheels("linux-x64")


def test_manifest_lists_every_platforms_wheels_for_both_pythons():
    text = open(os.path.join(ROOT, "blender_manifest.toml"), encoding="utf-8").read()
    listed = [w.strip().strip('",') for w in text.split("wheels = [", 1)[1].split("]", 1)[0]
              .splitlines() if w.strip()]
    for platform in be.manifest_platforms(text):
        mine = [os.path.basename(w) for w in listed if w.startswith(f"./wheels/{platform}/")]
        for py in be.PYTHONS:
            pins = be.requirements(python=py)
            taken = [w for w in mine if be.installs_into(w, py)]
            names = sorted(w.split("-")[0].lower().replace("_", "-") for w in taken)
            assert names == sorted(p.split("==")[0].lower().replace("_", "-") for p in pins), \
                (platform, py, taken)
            for pin in pins:
                name, version = pin.split("==")
                assert any(w.split("-")[1] == version and
                           w.split("-")[0].lower() == name.lower().replace("-", "_")
                           for w in taken), (platform, py, pin)
