"""Campaign files: the TOML read and checked whole, every problem reported with its survey and
key; scripts/thermal_campaign.py exits 2 on a bad file (or an unreachable scheduler) and
writes nothing. Engine: no bpy."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from addon import geometry
from addon.campaign.file import CampaignError, load_campaign
from helpers import surveys, synthetic
from helpers.env import ROOT, python_script_cmd

pytestmark = pytest.mark.engine
SCRIPT = os.path.join(ROOT, "scripts", "thermal_campaign.py")


def _synthetic(folder):
    """A small synthetic survey: COLMAP model, box mesh, uint16 TIFFs."""
    net = surveys.pinhole_network()
    synthetic.write_colmap(net, str(folder / "sparse"))
    V, F = geometry.box_mesh()
    synthetic.write_ply(str(folder / "box.ply"), V, F)
    surveys.write_tiff_images(str(folder / "tir"), net)


@pytest.fixture
def site(tmp_path):
    """tmp_path/campaign/ holding a copy of demo/ and two synthetic surveys."""
    c = tmp_path / "campaign"
    shutil.copytree(os.path.join(ROOT, "demo"), c / "demo")
    for n in ("east", "west"):
        (c / n).mkdir(parents=True)
        _synthetic(c / n)
    (c / "materials.json").write_text('{"Brick": 0.93}')
    return c


GOOD = """
[defaults]
texture_size = 256
palette = "iron"
emissivity = 0.93
reflected-temperature = 12.5
harmonise = "offsets"
alarm = ["dewpoint:20:50"]
viewer = true
materials = "materials.json"

[[survey]]
name = "demo"
cameras = "demo/sparse/0"
images = "demo/tir"
mesh = "demo/mesh.ply"

[[survey]]
name = "east"
cameras = "east/sparse"
images = "east/tir"
mesh = "east/box.ply"
palette = "arctic"
valid_range = [-20, 60]

[[survey]]
name = "west-wing"
cameras = "west/sparse"
mesh = "west/box.ply"
points = true
"""


def test_good_campaign(site, tmp_path):
    path = site / "campaign.toml"
    path.write_text(GOOD)
    out = tmp_path / "out"
    camp = load_campaign(str(path), str(out))
    assert [s.name for s in camp.surveys] == ["demo", "east", "west-wing"]
    demo, east, west = camp.surveys
    a = demo.argv
    assert a[a.index("--cameras") + 1] == str(site / "demo" / "sparse" / "0")
    assert a[a.index("--mesh") + 1] == str(site / "demo" / "mesh.ply")
    assert a[a.index("--images") + 1] == str(site / "demo" / "tir")
    assert a[a.index("--out") + 1] == str(out / "demo") == demo.out
    assert a[a.index("--materials") + 1] == str(site / "materials.json")
    assert a[a.index("--texture-size") + 1] == "256"
    assert a[a.index("--alarm") + 1] == "dewpoint:20:50" and "--viewer" in a
    assert east.argv[east.argv.index("--palette") + 1] == "arctic"      # overrides
    i = east.argv.index("--valid-range")
    assert east.argv[i + 1:i + 3] == ["-20.0", "60.0"]
    assert "--points" in west.argv and "--images" not in west.argv
    # the inputs a resume record follows: every path the survey's arguments name
    assert set(demo.inputs) == {str(site / "demo" / p) for p in ("sparse/0", "mesh.ply",
                                                                 "tir")} | {
        str(site / "materials.json")}
    assert set(west.inputs) == {str(site / "west" / "sparse"), str(site / "west" / "box.ply"),
                                str(site / "materials.json")}
    assert not out.exists()


BAD = """
colour = "red"

[defaults]
emisivity = 0.9
palette = 3
viewer = "yes"

[[survey]]
name = "north/wing"
cameras = "nowhere/sparse"
mesh = "demo/mesh.ply"
images = "demo/tir"
emissivity = 1.5
reflected_temperature = 10
harmonise = "sideways"
texture_size = 2048.5
alarm = ["bogus"]
out = "elsewhere"

[[survey]]
name = "east"
cameras = "east/sparse"
images = "east/tir"
mesh = "east/box.ply"
max-angle = 120
palette = "rainbowz"
texture_size = 256
texture-size = 512

[[survey]]
name = "EAST"
images = "east/tir"

[[survey]]
name = ".."
cameras = "east/sparse"
mesh = "east/box.ply"
max_dt = 1.0

[[survey]]
name = "Campaign.html"
cameras = "east/sparse"
mesh = "east/box.ply"
"""


def test_bad_campaign_reports_every_problem(site, tmp_path):
    path = site / "bad.toml"
    path.write_text(BAD)
    with pytest.raises(CampaignError) as e:
        load_campaign(str(path), str(tmp_path / "out"))
    lines = e.value.problems
    text = "\n".join(lines)

    def has(prefix, key, *words):
        hit = [ln for ln in lines if ln.startswith(f"{prefix}: key '{key}'")
               and all(w in ln for w in words)]
        assert hit, f"no {prefix} / {key} {words} in:\n{text}"

    has("campaign", "colour", "unknown")
    has("defaults", "emisivity", "unknown")
    has("defaults", "palette", "string")
    has("defaults", "viewer", "true or false")
    has("survey 'north/wing'", "name", "path separator")
    has("survey 'north/wing'", "cameras", "does not exist")
    has("survey 'north/wing'", "emissivity", "--emissivity", "1.5")
    has("survey 'north/wing'", "harmonise", "sideways")
    has("survey 'north/wing'", "texture_size", "whole number")
    has("survey 'north/wing'", "alarm", "bogus")
    has("survey 'north/wing'", "out", "campaign")
    has("survey 'east'", "max-angle", "--max-angle")
    has("survey 'east'", "palette", "rainbowz")
    has("survey 'east'", "texture-size", "twice")
    has("survey 'EAST'", "name", "duplicate")
    has("survey 'EAST'", "cameras", "missing")
    has("survey 'EAST'", "mesh", "missing")
    has("survey '..'", "name", "..")
    has("survey '..'", "max_dt", "tandem rig")
    has("survey 'Campaign.html'", "name", "campaign's own files")
    assert all(ln.startswith(("campaign:", "defaults:", "survey ")) for ln in lines)
    assert len(lines) == 20, text
    assert not (tmp_path / "out").exists()


def test_missing_name_and_no_survey(site, tmp_path):
    path = site / "c.toml"
    path.write_text('[[survey]]\ncameras = "east/sparse"\nmesh = "east/box.ply"\n')
    with pytest.raises(CampaignError) as e:
        load_campaign(str(path), str(tmp_path / "out"))
    assert any(ln.startswith("survey #1: key 'name': missing") for ln in e.value.problems)
    path.write_text("[defaults]\npalette = 'iron'\n")
    with pytest.raises(CampaignError, match="no \\[\\[survey\\]\\]"):
        load_campaign(str(path), str(tmp_path / "out"))
    path.write_text("[defaults\n")
    with pytest.raises(CampaignError, match="not valid TOML"):
        load_campaign(str(path), str(tmp_path / "out"))


def _run(*args):
    return subprocess.run(python_script_cmd(SCRIPT, *args), capture_output=True, text=True,
                          timeout=300)


def test_script_exit_codes_and_nothing_written(site, tmp_path):
    good, bad = site / "good.toml", site / "bad.toml"
    good.write_text(GOOD)
    bad.write_text(BAD)
    out = tmp_path / "out"
    r = _run(str(bad), "--out", str(out), "--workers", "2", "--retries", "1")
    assert r.returncode == 2, r.stderr
    assert "survey 'east': key 'palette'" in r.stderr
    assert "survey 'north/wing': key 'cameras'" in r.stderr
    assert not out.exists()
    # a good file, but no scheduler at the address: named, exit 2, nothing written
    r = _run(str(good), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9", "--resume",
             "--retries", "2")
    assert r.returncode == 2, r.stderr
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in r.stderr
    assert not out.exists()
    r = _run(str(good), "--out", str(out), "--workers", "0")
    assert r.returncode == 2 and "--workers" in r.stderr
    assert not out.exists()


def test_the_example_campaign():
    """docs/examples/campaign.toml, as docs/campaign.md tells users to run it, is a good
    file: its two surveys of the demo, with their own options."""
    camp = load_campaign(os.path.join(ROOT, "docs", "examples", "campaign.toml"),
                         os.path.join(ROOT, "out", "campaign"))
    north, south = camp.surveys
    assert (north.name, south.name) == ("north-wing", "south-wing")
    assert north.argv[north.argv.index("--cameras") + 1] == os.path.join(ROOT, "demo",
                                                                           "sparse", "0")
    assert south.argv[south.argv.index("--palette") + 1] == "rainbow"
    assert "--emissivity" in south.argv and "--emissivity" not in north.argv


def test_default_out_beside_the_file(site):
    path = site / "spring.toml"
    path.write_text(GOOD)
    camp = load_campaign(str(path))
    assert camp.surveys[0].out == str(site / "spring-out" / "demo")
    assert not (site / "spring-out").exists()
