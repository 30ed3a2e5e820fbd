"""Fuzzing every reader of user files with mutated copies of valid ones (seeded, bounded):
each either reads the file or refuses it with a SurveyError naming it; never another
exception. Mutations: byte flips, truncations, inserted and deleted bytes, duplicated and
dropped lines, numbers replaced by nan, huge or negative values."""

from __future__ import annotations

import json
import os
import random
import shutil
import time

import numpy as np
import pytest

from addon.cameras.bundler import read_bundler
from addon.cameras.colmap import read_colmap
from addon.cameras.control import read_control
from addon.cameras.metashape import read_metashape
from addon.cameras.models import CameraModel
from addon.cameras.rig import read_rig, read_times_csv
from addon.errors import SurveyError
from addon.formats.mesh_files import check_mesh_file
from addon.inspection.tasks import load_material_map, load_rois
from addon.inspection.validation import read_observations
from addon.radiometry.rasters import read_radiometric
from helpers.synthetic import ring_network, write_colmap, write_ply

CASES = 300                  # mutations per file (seeded: the same cases on every run)
TIME_LIMIT_S = 60.0          # the whole of one reader's cases
TOKENS = [b"nan", b"inf", b"-1", b"0", b"1e308", b"99999999999", b"-0", b"", b"\x00", b"\xff"]


def _mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    kind = rng.randrange(7)
    if not b:
        return bytes(rng.randrange(256) for _ in range(8))
    i = rng.randrange(len(b))
    if kind == 0:                                           # flip bytes
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
    elif kind == 1:                                         # truncate
        del b[rng.randrange(len(b)):]
    elif kind == 2:                                         # insert
        b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
    elif kind == 3:                                         # delete
        del b[i:i + rng.randint(1, 16)]
    elif kind == 4:                                         # a number becomes a token
        text = bytes(b)
        spots = [k for k in range(len(text) - 1) if 48 <= text[k] <= 57]
        if spots:
            k = rng.choice(spots)
            j = k
            while j < len(text) and (48 <= text[j] <= 57 or text[j] in b".-e"):
                j += 1
            b[k:j] = rng.choice(TOKENS)
    else:                                                   # lines duplicated or dropped
        lines = bytes(b).split(b"\n")
        k = rng.randrange(len(lines))
        if kind == 5:
            lines.insert(k, lines[k])
        else:
            del lines[k]
        b = bytearray(b"\n".join(lines))
    return bytes(b)


def _fuzz(reader, files: dict, tmp_path, seed: int):
    """Mutates each of ``files`` ({name: path}) in turn in a copy of their folder and calls
    ``reader(folder)``; returns how many cases read fine and how many were refused."""
    rng = random.Random(seed)
    src = os.path.dirname(next(iter(files.values())))
    ok = refused = 0
    t0 = time.perf_counter()
    for case in range(CASES):
        work = tmp_path / f"case{case}"
        shutil.copytree(src, work)
        name = rng.choice(sorted(files))
        p = work / name
        p.write_bytes(_mutate(p.read_bytes(), rng))
        try:
            reader(str(work), str(p))
            ok += 1
        except SurveyError as e:
            assert e.path is not None and str(work) in e.path, (case, name, str(e))
            refused += 1
        except Exception as e:          # noqa: BLE001 - the point of the test
            pytest.fail(f"case {case}: {name} mutated -> {type(e).__name__}: {e}")
        shutil.rmtree(work)
        assert time.perf_counter() - t0 < TIME_LIMIT_S, f"slower than {TIME_LIMIT_S} s"
    assert refused > 0                  # the mutations do reach the checks
    return ok, refused


@pytest.fixture(scope="module")
def colmap_models(tmp_path_factory):
    base = tmp_path_factory.mktemp("models")
    net = ring_network(CameraModel("OPENCV", 320, 256, [300.0, 301.0, 160.0, 128.0, -0.05,
                                                        0.01, 0.001, -0.001]), n=5)
    return {ext: write_colmap(net, str(base / ext), binary=ext == "bin")
            for ext in ("bin", "txt")}


@pytest.mark.parametrize("ext", ["bin", "txt"])
def test_colmap(colmap_models, tmp_path, ext):
    d = colmap_models[ext]
    files = {n: os.path.join(d, n) for n in os.listdir(d)}
    _fuzz(lambda folder, _p: read_colmap(folder), files, tmp_path, seed=1 if ext == "bin" else 2)


def test_bundler(tmp_path):
    d = tmp_path / "src"
    d.mkdir()
    lines = ["# Bundle file v0.3", "3 2"]
    for i in range(3):
        lines += ["500 0.01 -0.001", "1 0 0", "0 1 0", "0 0 1", f"{-i} 0 -5"]
    lines += ["0.1 0.2 0.3", "255 0 10", "2 0 5 1.5 -2.5 1 7 3.25 4.0",
              "-0.1 0 0.5", "1 2 3", "1 2 3 -1 2.5"]
    (d / "bundle.out").write_text("\n".join(lines) + "\n")
    (d / "list.txt").write_text("a.png\nb.png\nc.png\n")
    files = {n: str(d / n) for n in ("bundle.out", "list.txt")}
    _fuzz(lambda folder, _p: read_bundler(os.path.join(folder, "bundle.out"),
                                          image_size=(640, 512)), files, tmp_path / "w", 3)


def test_metashape(tmp_path):
    d = tmp_path / "src"
    d.mkdir()
    (d / "cams.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<document version="1.2.0"><chunk label="c">'
        '<sensors><sensor id="0" label="s0" type="frame"><resolution width="640" '
        'height="512"/><calibration type="frame" class="adjusted"><resolution width="640" '
        'height="512"/><f>773.7</f><cx>1.5</cx><cy>-2</cy><k1>-0.1</k1></calibration>'
        '</sensor></sensors><cameras><camera id="0" sensor_id="0" label="img0"><transform>'
        "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</transform></camera></cameras><markers><marker "
        'id="0" label="P1"><reference x="1" y="2" z="3" enabled="true"/></marker></markers>'
        '<frames><frame id="0"><markers><marker marker_id="0"><location camera_id="0" '
        'pinned="true" x="100.5" y="200.25"/></marker></markers></frame></frames>'
        "</chunk></document>\n")
    _fuzz(lambda folder, p: read_metashape(p), {"cams.xml": str(d / "cams.xml")},
          tmp_path / "w", 4)


@pytest.mark.parametrize("ext", ["ply", "ply-ascii", "obj"])
def test_meshes(tmp_path, ext):
    d = tmp_path / "src"
    d.mkdir()
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [0, 1, 4]])
    if ext == "ply":
        write_ply(str(d / "m.ply"), V, F)
        name = "m.ply"
    elif ext == "ply-ascii":
        head = ["ply", "format ascii 1.0", "element vertex 5", "property float x",
                "property float y", "property float z", "element face 3",
                "property list uchar int vertex_indices", "end_header"]
        (d / "m.ply").write_text("\n".join(head + [" ".join(map(str, v)) for v in V]
                                           + ["3 " + " ".join(map(str, f)) for f in F]) + "\n")
        name = "m.ply"
    else:
        (d / "m.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V)
                                 + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
        name = "m.obj"
    _fuzz(lambda folder, p: check_mesh_file(p), {name: str(d / name)}, tmp_path / "w",
          5 + len(ext))


TEXT_FILES = {
    "control": (read_control, "c.csv", "id,x,y,z,T_obs\nP1,1.5,2,3,20.5\nP2,4,5,6,\n"),
    "observations": (read_observations, "o.csv", "Point ID,T_obs (degC)\nP1,10.5\nP2,11\n"),
    "times": (read_times_csv, "t.csv", "name,time\nimg1,1.0\nimg2,2023-05-01 12:00:01.5\n"),
    "materials": (load_material_map, "m.csv", "material,emissivity\nBrick,0.93\nGlass,0.9\n"),
    "materials-json": (load_material_map, "m.json", json.dumps({"Brick": 0.93,
                                                                "Glass": "glass (normal)"})),
    "rois": (load_rois, "r.json", json.dumps({"regions": [
        {"name": "a", "faces": [0, 1, 2]}, {"name": "b", "material": "Brick"},
        {"name": "c", "range": [10, 20], "seed": [0, 0, 1]}], "above": [25]})),
    "rig": (read_rig, "rig.json", json.dumps({"lever_arm_m": [0.01, -0.02, 0.0],
                                              "boresight_deg": {"roll": 0.1, "pitch": 0.2,
                                                                "yaw": -0.3}})),
}


@pytest.mark.parametrize("kind", sorted(TEXT_FILES))
def test_text_files(tmp_path, kind):
    reader, name, text = TEXT_FILES[kind]
    d = tmp_path / "src"
    d.mkdir()
    (d / name).write_text(text)
    reader(str(d / name))                                       # the original reads
    _fuzz(lambda folder, p: reader(p), {name: str(d / name)}, tmp_path / "w",
          sum(map(ord, kind)))


def test_radiometric_tiffs(tmp_path):
    import tifffile

    d = tmp_path / "src"
    d.mkdir()
    raw = (np.random.default_rng(0).normal(29300, 300, (32, 40))).astype(np.uint16)
    tifffile.imwrite(d / "t.tif", raw, metadata=None)
    _fuzz(lambda folder, p: read_radiometric(p, expected_size=(40, 32)),
          {"t.tif": str(d / "t.tif")}, tmp_path / "w", 11)
