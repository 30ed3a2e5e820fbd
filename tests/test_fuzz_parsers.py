"""Fuzzing every reader of user files with mutated copies of valid ones (seeded, bounded):
each either reads the file or refuses it with a SurveyError naming it; never another
exception. Mutations: byte flips, truncations, inserted and deleted bytes, duplicated and
dropped lines, numbers replaced by nan, huge or negative values.

Every case is also held to what a reader of a hostile file must not do: take memory out of
proportion to the file's real size (a header that claims 2**40 elements), write anything
(the input's folder and the working directory are as they were; no file opened for writing,
renamed, removed, made), or read anything outside the input's folder (Python's own imports
aside). What C code allocates or opens (pycolmap, OpenCV, expat) is not seen: the checks the
readers make before handing a file to it are what is tested there."""

from __future__ import annotations

import functools
import json
import os
import random
import shutil
import struct
import sys
import time
import tracemalloc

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
#: The most a reader may allocate for one input (peak, Python objects and numpy arrays alike,
#: as tracemalloc sees them): MEMORY_BASE + MEMORY_PER_BYTE x the size of the input's files.
#: Measured (after a first call on the unmutated file has done the imports): at most 0.03 MiB
#: in any case, at most 50 x the size for files over 500 bytes (a COLMAP text model: 10 x;
#: binary: 21 x; Metashape XML: 47 x). The base leaves a hundredfold margin for other numpy and
#: tifffile versions; the factor covers a text file held as Python objects (an ASCII "0 0 0"
#: line, 6 bytes, is three floats and a list: about 150 bytes). A reader that allocates what a
#: header claims before checking that the file holds it is far beyond it: 2**40 vertices, or
#: even 2**18 float64 xyz (6 MiB), for a file of a few kB. Not seen: what C code allocates
#: (pycolmap, OpenCV's TIFF decoder, expat); the checks before they run bound it.
MEMORY_BASE = 4 << 20
MEMORY_PER_BYTE = 200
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


#: audit events recorded while a reader runs: those that read a path, those that change one
READ_EVENTS = {"open", "os.listdir", "os.scandir"}
CHANGE_EVENTS = {"os.mkdir", "os.rename", "os.remove", "os.rmdir", "os.truncate", "os.chmod",
                 "os.chown", "os.utime", "os.link", "os.symlink", "shutil.copyfile",
                 "shutil.copytree", "shutil.rmtree", "shutil.move", "tempfile.mkstemp",
                 "tempfile.mkdtemp"}
TWO_PATHS = {"os.rename", "os.link", "os.symlink", "shutil.copyfile", "shutil.copytree",
             "shutil.move"}
WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
ADDON = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "addon")
_events: list | None = None         # the events of the reader under way; None: none runs
_hooked = False


def _audit(event, args):
    if _events is not None and (event in READ_EVENTS or event in CHANGE_EVENTS):
        _events.append((event, args))


@functools.lru_cache(maxsize=1)
def _code_roots() -> tuple:
    """Python's, site-packages' and the addon's own code, as given and as real paths."""
    roots = (sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix, ADDON)
    return tuple({os.path.abspath(r) for r in roots} | {os.path.realpath(r) for r in roots})


def _inside(path: str, folders) -> bool:
    return any(path == f or path.startswith(f + os.sep) for f in folders)


def _trespasses(events, folder: str) -> list:
    """What the events did that a reader of ``folder`` must not: ``(event, paths)`` for each
    path read outside the folder and for each change (a file opened for writing, renamed,
    removed, made) anywhere; imports aside (reading and writing Python's and the addon's code,
    a stale .pyc being rewritten; the listing of a folder on sys.path)."""
    allowed = {os.path.abspath(folder), os.path.realpath(folder)}
    on_path = None
    bad = []
    for event, args in events:
        given = args[:2] if event in TWO_PATHS else args[:1]
        if event in ("os.listdir", "os.scandir") and (not args or args[0] is None):
            given = [os.curdir]
        paths = [os.path.abspath(os.fsdecode(p)) for p in given
                 if p is not None and not isinstance(p, int)]
        if not paths or all(_inside(p, _code_roots()) for p in paths):
            continue
        if event in ("os.listdir", "os.scandir"):
            on_path = on_path or {os.path.abspath(p or os.curdir) for p in sys.path}
            if paths[0] in on_path:
                continue
        writes = event in CHANGE_EVENTS or (event == "open" and (
            (isinstance(args[1], str) and bool(set(args[1]) & set("wax+")))
            or (isinstance(args[2], int) and bool(args[2] & WRITE_FLAGS))))
        if writes or not all(_inside(p, allowed) for p in paths):
            bad.append((event, paths))
    return bad


def _tree(folder: str, tree=None, rel="") -> dict:
    """Every entry under ``folder`` and the folder itself: {relative path: (mode, size,
    mtime in ns)}."""
    if tree is None:
        st = os.lstat(folder)
        tree = {".": (st.st_mode, st.st_size, st.st_mtime_ns)}
    with os.scandir(folder) as it:
        for e in it:
            st = e.stat(follow_symlinks=False)
            tree[rel + e.name] = (st.st_mode, st.st_size, st.st_mtime_ns)
            if e.is_dir(follow_symlinks=False):
                _tree(e.path, tree, rel + e.name + "/")
    return tree


def _watched(reader, folder: str, path: str):
    """``reader(folder, path)`` watched: (the exception it raised or None, its peak allocation
    in bytes, the audit events it raised)."""
    global _events, _hooked
    if not _hooked:
        sys.addaudithook(_audit)        # once: a hook cannot be removed
        _hooked = True
    was_tracing = tracemalloc.is_tracing()
    if was_tracing:                     # (python -X tracemalloc): measure above what is held
        tracemalloc.reset_peak()
    else:
        tracemalloc.start()
    held = tracemalloc.get_traced_memory()[0]
    _events = events = []
    error = None
    try:
        reader(folder, path)
    except Exception as e:              # noqa: BLE001 - judged by the caller
        error = e
    finally:
        _events = None
        peak = tracemalloc.get_traced_memory()[1] - held
        if not was_tracing:
            tracemalloc.stop()
    return error, peak, events


def _check_case(reader, work: str, path: str, cwd: str, label) -> bool:
    """One case: the reader reads ``path`` in ``work`` (True) or refuses it with a
    SurveyError naming it (False); within the memory bound for the size of ``work``'s files;
    changing nothing (the folder holding ``work``, and ``cwd``, as they were; nothing opened
    for writing, made, renamed or removed) and reading nothing outside ``work``."""
    size = sum(e.stat().st_size for e in os.scandir(work) if e.is_file())
    before = _tree(os.path.dirname(work)), _tree(cwd)
    error, peak, events = _watched(reader, work, path)
    if error is not None and not isinstance(error, SurveyError):
        pytest.fail(f"{label}: {type(error).__name__}: {error}")
    if error is not None:
        assert error.path is not None and work in error.path, (label, str(error))
    bound = MEMORY_BASE + MEMORY_PER_BYTE * size
    assert peak <= bound, f"{label}: {peak / 2**20:.1f} MiB at peak for {size} bytes of input"
    assert (_tree(os.path.dirname(work)), _tree(cwd)) == before, f"{label}: wrote something"
    bad = _trespasses(events, work)
    assert not bad, f"{label}: read outside the input or changed files: {bad[:5]}"
    return error is None


def _fuzz(reader, files: dict, tmp_path, seed: int):
    """Mutates each of ``files`` ({name: path}) in turn in a copy of their folder and calls
    ``reader(folder, path)`` (with the working directory an empty folder of its own); returns
    how many cases read fine and how many were refused."""
    rng = random.Random(seed)
    src = os.path.dirname(next(iter(files.values())))
    cases, cwd = tmp_path / "fuzz", tmp_path / "fuzz-cwd"
    cases.mkdir(parents=True)
    cwd.mkdir()
    ok = refused = 0
    t0 = time.perf_counter()
    here = os.getcwd()
    os.chdir(cwd)
    try:
        first = str(files[sorted(files)[0]])
        reader(src, first)              # the original reads (and imports what readers need)
        assert _check_case(reader, src, first, str(cwd), "original")
        for case in range(CASES):
            work = cases / f"case{case}"
            shutil.copytree(src, work)
            name = rng.choice(sorted(files))
            p = work / name
            p.write_bytes(_mutate(p.read_bytes(), rng))
            if _check_case(reader, str(work), str(p), str(cwd), (case, name)):
                ok += 1
            else:
                refused += 1
            shutil.rmtree(work)
            assert time.perf_counter() - t0 < TIME_LIMIT_S, f"slower than {TIME_LIMIT_S} s"
    finally:
        os.chdir(here)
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


def _gltf_mesh(V, F) -> tuple[dict, bytes]:
    """(glTF document, buffer) of one indexed triangle list: float32 positions, uint32 indices."""
    pos, idx = np.asarray(V, "<f4").tobytes(), np.asarray(F, "<u4").tobytes()
    return {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}], "buffers": [{"byteLength": len(pos) + len(idx)}],
            "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                            {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx)}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(V),
                           "type": "VEC3"},
                          {"bufferView": 1, "componentType": 5125, "count": F.size,
                           "type": "SCALAR"}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}]}, \
        pos + idx


def _glb(doc: dict, blob: bytes) -> bytes:
    j = json.dumps(doc).encode()
    j += b" " * (-len(j) % 4)
    body = struct.pack("<I4s", len(j), b"JSON") + j + struct.pack("<I4s", len(blob), b"BIN\0") \
        + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


@pytest.mark.parametrize("ext", ["ply", "ply-ascii", "obj", "gltf", "glb"])
def test_meshes(tmp_path, ext):
    d = tmp_path / "src"
    d.mkdir()
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [0, 1, 4]])
    names = None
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
    elif ext == "obj":
        (d / "m.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V)
                                 + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
        name = "m.obj"
    elif ext == "gltf":                 # the buffer in a file beside it: both are mutated
        doc, blob = _gltf_mesh(V, F)
        doc["buffers"][0]["uri"] = "m.bin"
        (d / "m.gltf").write_text(json.dumps(doc, indent=1))
        (d / "m.bin").write_bytes(blob)
        name, names = "m.gltf", ("m.gltf", "m.bin")
    else:
        (d / "m.glb").write_bytes(_glb(*_gltf_mesh(V, F)))
        name = "m.glb"
    files = {n: str(d / n) for n in names or (name,)}
    _fuzz(lambda folder, p: check_mesh_file(os.path.join(folder, name)), files,
          tmp_path / "w", 5 + len(ext))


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


# ----------------------------------------------------------- hostile files, and the checks

def _ply(count_type="uchar", index_type="int", faces=b"", n_vert=3, n_face=1) -> bytes:
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n_vert}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {n_face}\n"
            f"property list {count_type} {index_type} vertex_indices\nend_header\n")
    return head.encode() + np.eye(3, dtype="<f4").tobytes() + faces


def _patched(data: bytes, offset: int, fmt: str, value) -> bytes:
    return data[:offset] + struct.pack(fmt, value) + data[offset + struct.calcsize(fmt):]


def _laughs() -> bytes:
    ents = "".join(f'<!ENTITY e{i + 1} "{f"&e{i};" * 10}">' for i in range(9))
    return (f'<?xml version="1.0"?>\n<!DOCTYPE d [<!ENTITY e0 "ha">{ents}]>\n'
            '<document version="1.2.0"><chunk label="&e9;"/></document>\n').encode()


def _tiff(width: int, height: int) -> bytes:
    """A 40 x 32 uint16 TIFF whose header claims ``width`` x ``height`` pixels."""
    import io

    import tifffile

    f = io.BytesIO()
    tifffile.imwrite(f, np.zeros((32, 40), np.uint16), metadata=None)
    data = f.getvalue()
    with tifffile.TiffFile(io.BytesIO(data)) as tif:
        tags = tif.pages[0].tags
        w, h = tags["ImageWidth"].valueoffset, tags["ImageLength"].valueoffset
    return _patched(_patched(data, w, "<I", width), h, "<I", height)


GLTF_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
MESH = (lambda folder, p: check_mesh_file(p))
HOSTILE = {   # name: (file name, its bytes (from the valid COLMAP model's files), reader)
    # a binary PLY's face list counts: negative, 2**32 - 1 and 2**30 with int/uint counts,
    # NaN and inf with float ones, NaN indices (numpy's ValueError and OverflowError before)
    "ply-count-negative": ("m.ply", lambda m: _ply("int", faces=struct.pack("<4i", -1, 0, 1,
                                                                            2)), MESH),
    "ply-count-2^32": ("m.ply", lambda m: _ply("uint", faces=struct.pack("<I3i", 2**32 - 1,
                                                                         0, 1, 2)), MESH),
    "ply-count-2^30": ("m.ply", lambda m: _ply("int", faces=struct.pack("<4i", 2**30, 0, 1,
                                                                        2)), MESH),
    "ply-count-nan": ("m.ply", lambda m: _ply("float", faces=struct.pack("<f3i", np.nan, 0, 1,
                                                                         2)), MESH),
    "ply-count-inf": ("m.ply", lambda m: _ply("double", faces=struct.pack("<d3i", np.inf, 0, 1,
                                                                          2)), MESH),
    "ply-index-nan": ("m.ply", lambda m: _ply(index_type="float", faces=struct.pack(
        "<B3f", 3, 0, 1, np.nan)), MESH),
    "ply-vertices-2^40": ("m.ply", lambda m: _ply(n_vert=2**40), MESH),
    "ply-faces-2^40": ("m.ply", lambda m: _ply(faces=struct.pack("<B3i", 3, 0, 1, 2),
                                               n_face=2**40), MESH),
    "ply-ascii-vertices-2^40": ("m.ply", lambda m: (
        "ply\nformat ascii 1.0\nelement vertex 1099511627776\nproperty float x\nproperty "
        "float y\nproperty float z\nend_header\n0 0 0\n").encode(), MESH),
    "obj-face-2^40": ("m.obj", lambda m: b"v 0 0 0\nf 1 1 1099511627776\n", MESH),
    "glb-accessor-2^40": ("m.glb", lambda m: _glb(*_gltf_mesh(GLTF_V, np.array([[0, 1, 2]])))
                          .replace(b'"count": 3, "type": "VEC3"',
                                   b'"count": 1099511627776, "type": "VEC3"'), MESH),
    "colmap-points-2^40": ("points3D.bin", lambda m: _patched(m["points3D.bin"], 0, "<Q",
                                                              2**40), None),
    "colmap-track-2^40": ("points3D.bin", lambda m: _patched(m["points3D.bin"], 51, "<Q",
                                                             2**40), None),
    "colmap-cameras-2^40": ("cameras.bin", lambda m: _patched(m["cameras.bin"], 0, "<Q",
                                                              2**40), None),
    "colmap-images-2^40": ("images.bin", lambda m: _patched(m["images.bin"], 0, "<Q", 2**40),
                           None),
    "bundler-2^40": ("bundle.out", lambda m: b"# Bundle file v0.3\n1099511627776 "
                     b"1099511627776\n500 0 0\n1 0 0\n0 1 0\n0 0 1\n0 0 -5\n",
                     lambda folder, p: read_bundler(p, image_size=(640, 512))),
    # an entity expanding to 10**9 characters; a DTD and an entity in other files
    "xml-billion-laughs": ("cams.xml", lambda m: _laughs(), lambda f, p: read_metashape(p)),
    "xml-external-entity": ("cams.xml", lambda m: (
        '<?xml version="1.0"?>\n<!DOCTYPE d [<!ENTITY x SYSTEM "../outside.txt">]>\n'
        '<document version="1.2.0"><chunk label="&x;"/></document>\n').encode(),
        lambda f, p: read_metashape(p)),
    "xml-external-dtd": ("cams.xml", lambda m: (
        '<?xml version="1.0"?>\n<!DOCTYPE document SYSTEM "../outside.txt">\n'
        '<document version="1.2.0"><chunk label="c"/></document>\n').encode(),
        lambda f, p: read_metashape(p)),
    "gltf-buffer-outside": ("m.gltf", lambda m: json.dumps(dict(
        _gltf_mesh(GLTF_V, np.array([[0, 1, 2]]))[0], buffers=[
            {"byteLength": 48, "uri": "../outside.txt"}])).encode(), MESH),
    "tiff-65535^2": ("t.tif", lambda m: _tiff(65535, 65535),
                     lambda f, p: read_radiometric(p)),
    "tiff-2^32-1-wide": ("t.tif", lambda m: _tiff(2**32 - 1, 1),
                         lambda f, p: read_radiometric(p)),
}


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_hostile_files_are_refused_within_the_bounds(colmap_models, tmp_path, kind):
    """Files made to claim far more than they hold, or to reach outside their folder: each is
    refused with a SurveyError naming it, within the memory bound, writing nothing and
    reading nothing but its own folder (a file beside that folder is there to be read)."""
    name, make, reader = HOSTILE[kind]
    d = colmap_models["bin"]
    model = {n: open(os.path.join(d, n), "rb").read() for n in os.listdir(d)}
    work, cwd = tmp_path / "in", tmp_path / "cwd"
    work.mkdir()
    cwd.mkdir()
    (tmp_path / "outside.txt").write_text("1 2 3\n")
    if reader is None:                  # a COLMAP model with one file made hostile
        for n, data in model.items():
            (work / n).write_bytes(data)
        reader = (lambda folder, p: read_colmap(folder))
    (work / name).write_bytes(make(model))
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with pytest.raises(SurveyError):    # once unwatched: what it imports is not counted
            reader(str(work), str(work / name))
        assert _check_case(reader, str(work), str(work / name), str(cwd), kind) is False
    finally:
        os.chdir(here)


WROTE = "wrote something|changed files"
MISDEEDS = {   # what a reader must not do, and what the checks say when one does
    "allocates what a header claims": (lambda w, p: np.empty(2**20 * 3), "MiB at peak"),
    "builds a list as long as claimed": (lambda w, p: [0.0] * 2**20, "MiB at peak"),
    "writes beside the input": (lambda w, p: open(os.path.join(os.path.dirname(w), "x"),
                                                  "w").close(), WROTE),
    "writes a file and removes it": (lambda w, p: (open(p + ".tmp", "w").close(),
                                                   os.remove(p + ".tmp")), WROTE),
    "writes into the working directory": (lambda w, p: open("cache", "wb").close(),
                                          WROTE),
    "touches the input": (lambda w, p: os.utime(p), WROTE),
    "reads outside its folder": (lambda w, p: open(os.path.join(w, "..", "outside.txt"))
                                 .close(), "read outside"),
    "lists the folder above": (lambda w, p: os.listdir(os.path.dirname(w)), "read outside"),
    "raises another exception": (lambda w, p: int("x"), "ValueError"),
}


@pytest.mark.parametrize("misdeed", sorted(MISDEEDS))
def test_the_checks_catch_a_reader_that_oversteps(tmp_path, misdeed):
    reader, words = MISDEEDS[misdeed]
    work, cwd = tmp_path / "in", tmp_path / "cwd"
    work.mkdir()
    cwd.mkdir()
    (work / "f.txt").write_text("1 2 3\n")
    (tmp_path / "outside.txt").write_text("1 2 3\n")
    assert _check_case(lambda w, p: None, str(work), str(work / "f.txt"), str(cwd), "ok")
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with pytest.raises((AssertionError, pytest.fail.Exception), match=words):
            _check_case(reader, str(work), str(work / "f.txt"), str(cwd), misdeed)
    finally:
        os.chdir(here)
