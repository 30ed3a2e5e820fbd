"""A job's outputs as one set (addon.outputs.StagedOutputs): staged beside the output
folder, moved in whole, never mixed with the last run's, nothing of the user's lost."""

from __future__ import annotations

import hashlib
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from addon.outputs import SET_NAMES, StagedOutputs
from helpers.env import ROOT


def _write(folder, **files):
    for name, text in files.items():
        (folder / name).write_text(text)


def _listing(folder):
    """{name: text} of what ``folder`` holds (None for a folder)."""
    return {p.name: None if p.is_dir() else p.read_text() for p in folder.iterdir()}


def test_a_new_folder_is_the_staging_folder_renamed(tmp_path):
    out = tmp_path / "a" / "job"
    st = StagedOutputs(str(out))
    assert os.path.dirname(st.path) == str(tmp_path / "a") and not out.exists()
    _write(type(out)(st.path), **{"report.json": "new", "model.glb": "g"})
    assert st.final({"x": [os.path.join(st.path, "model.glb"), "other"]}) == \
        {"x": [str(out / "model.glb"), "other"]}
    st.commit()
    st.discard()
    assert _listing(out) == {"report.json": "new", "model.glb": "g"}
    assert sorted(os.listdir(tmp_path / "a")) == ["job"]


def test_an_old_set_is_replaced_whole(tmp_path):
    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old", "viewer.html": "old", "temperature.exr": "old"})
    st = StagedOutputs(str(out))
    _write(type(out)(st.path), **{"report.json": "new", "temperature.exr": "new"})
    st.commit()
    st.discard()
    assert _listing(out) == {"report.json": "new", "temperature.exr": "new"}
    assert sorted(os.listdir(tmp_path)) == ["job"]


def test_the_users_own_files_stay(tmp_path):
    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old", "viewer.html": "old", "notes.txt": "mine"})
    st = StagedOutputs(str(out))
    _write(type(out)(st.path), **{"report.json": "new"})
    st.commit()
    st.discard()
    assert _listing(out) == {"report.json": "new", "notes.txt": "mine"}


def test_a_discarded_set_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old"})
    st = StagedOutputs(str(out))
    _write(type(out)(st.path), **{"report.json": "half"})
    st.discard()
    assert _listing(out) == {"report.json": "old"}
    assert sorted(os.listdir(tmp_path)) == ["job"]
    assert "report.json" in SET_NAMES and "notes.txt" not in SET_NAMES




def test_hidden_files_folders_and_the_folders_mode_stay(tmp_path):
    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old", ".hidden": "mine"})
    os.chmod(out, 0o750)
    for run in ("new", "newer"):
        st = StagedOutputs(str(out))
        _write(type(out)(st.path), **{"report.json": run})
        st.commit()
        st.discard()
        if run == "new":                # a hidden file only, then a folder and a link too
            assert _listing(out) == {"report.json": "new", ".hidden": "mine"}
            (out / "photos").mkdir()
            _write(out / "photos", **{"a.jpg": "mine"})
            os.symlink("photos/a.jpg", out / "link")
    assert _listing(out) == {"report.json": "newer", ".hidden": "mine", "photos": None,
                             "link": "mine"}
    assert os.readlink(out / "link") == "photos/a.jpg"
    assert (out / "photos" / "a.jpg").read_text() == "mine"
    assert oct(out.stat().st_mode & 0o777) == oct(0o750)
    assert sorted(os.listdir(tmp_path)) == ["job"]


def _no_links(*args, **kwargs):
    raise OSError("no hard links on this file system")


@pytest.mark.parametrize("user_file", [False, True])
def test_without_an_atomic_exchange_or_hard_links(tmp_path, monkeypatch, user_file):
    """Where the system cannot exchange two folders (or link files), the set is still
    replaced whole: by two renames, or file by file when the user has files in the folder."""
    from addon import outputs

    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old", "viewer.html": "old"})
    if user_file:
        _write(out, **{"notes.txt": "mine"})
    for fail in ("_exchange", "link"):
        with monkeypatch.context() as m:
            if fail == "link":
                m.setattr(outputs.os, "link", _no_links)
            else:
                m.setattr(outputs, "_exchange", lambda a, b: False)
            st = StagedOutputs(str(out))
            _write(type(out)(st.path), **{"report.json": fail})
            st.commit()
            st.discard()
        assert _listing(out) == {"report.json": fail, **({"notes.txt": "mine"} if user_file
                                                         else {})}
        assert sorted(os.listdir(tmp_path)) == ["job"]


def test_a_file_the_user_adds_during_the_commit_stays(tmp_path, monkeypatch):
    from addon import outputs

    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old", "notes.txt": "mine"})
    exchange = outputs._exchange

    def late(a, b):
        _write(out, **{"late.txt": "mine, saved while the job committed"})
        return exchange(a, b)

    monkeypatch.setattr(outputs, "_exchange", late)
    st = StagedOutputs(str(out))
    _write(type(out)(st.path), **{"report.json": "new"})
    st.commit()
    st.discard()
    assert _listing(out) == {"report.json": "new", "notes.txt": "mine",
                             "late.txt": "mine, saved while the job committed"}


def test_stale_staging_folders_are_removed_live_ones_kept(tmp_path):
    """A killed job's staging folder (no process holds its lock) goes when the next job
    starts; that of a job still running stays."""
    out = tmp_path / "job"
    live = StagedOutputs(str(out))
    dead = tmp_path / ".job.staging-dead"
    dead.mkdir()
    _write(dead, **{"temperature.exr": "half"})
    other = tmp_path / ".other.staging-dead"     # another output's: not this job's business
    other.mkdir()
    st = StagedOutputs(str(out))
    assert not dead.exists() and other.exists() and os.path.isdir(live.path)
    _write(type(out)(st.path), **{"report.json": "new"})
    st.commit()
    live.discard()
    assert sorted(os.listdir(tmp_path)) == [".other.staging-dead", "job"]


# ------------------------------------------------------------------------ killed jobs

#: ``python -c CHILD OUT GEN`` writes set GEN (_set) into a StagedOutputs of OUT, slowly (each
#: file in four chunks, with pauses), says "commit" on stdout and commits. Its
#: file operations (rename, link, remove) are slowed as on a network share, so that a kill can
#: land inside a commit that takes several of them.
CHILD = """
import os, sys, time
from addon import outputs
from test_outputs import _set

for name in ("replace", "rename", "link", "remove", "unlink", "rmdir", "symlink"):
    def slowed(*a, _f=getattr(os, name), **k):
        time.sleep(0.02)
        return _f(*a, **k)
    setattr(os, name, slowed)
out, gen = sys.argv[1], int(sys.argv[2])
stage = outputs.StagedOutputs(out)
try:
    for name, data in _set(gen).items():
        with open(os.path.join(stage.path, name), "wb") as f:
            for k in range(4):
                f.write(data[k * len(data) // 4:(k + 1) * len(data) // 4])
                f.flush()
                time.sleep(0.03)
    print("commit", flush=True)
    stage.commit()
finally:
    stage.discard()
"""


KILLED = -getattr(signal, "SIGKILL", -1)   # the exit status of a killed child (Windows: 1)


def _set(gen: int) -> dict:
    """Set ``gen``, {name: bytes}: 256 kB files, four of SET_NAMES for an odd ``gen``, six for
    an even one (so that an old file left beside a new set shows)."""
    names = SET_NAMES[:4] if gen % 2 else SET_NAMES[:6]
    return {n: hashlib.sha256(f"{gen} {n}".encode()).digest() * 8192 for n in names}


def _start(out, gen: int) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.path.join(ROOT, "tests")]))
    return subprocess.Popen([sys.executable, "-c", CHILD, str(out), str(gen)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _digests(folder) -> dict:
    """{relative path: sha256} of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _set_digests(gen: int) -> dict:
    return {n: hashlib.sha256(b).hexdigest() for n, b in _set(gen).items()}


def test_a_killed_job_leaves_the_old_set_or_the_new_one_whole(tmp_path):
    """A job killed (SIGKILL) at seeded moments, while it writes its set or while it commits
    it over the last complete one (as --overwrite does), twelve times, the last eight with
    files of the user's in the folder: each time the output folder holds the last complete set or
    the new one, every file whole, never a mix; the user's files stay as they were; what a
    killed job leaves is its hidden staging folder beside the output, and the next job removes
    it. Each kill's outcome is in the assertion messages."""
    rng = random.Random(18)
    out = tmp_path / "job"
    child = _start(out, 0)
    assert child.wait(60) == 0, child.stderr.read()
    current, mine = _set_digests(0), {}
    assert _digests(out) == current
    outcomes = []
    for gen in range(1, 13):        # kills timed from the start, then from "commit"
        if gen == 5:
            (out / "notes.txt").write_text("mine")
            (out / ".hidden").write_text("mine too")
            (out / "photos").mkdir()
            (out / "photos" / "a.jpg").write_bytes(b"\xff\xd8 a photo")
            os.utime(out / "notes.txt", ns=(10**18, 10**18))
            mine = _digests(out)
            mine = {k: v for k, v in mine.items() if k not in current}
        child = _start(out, gen)
        if gen % 2:
            time.sleep(rng.uniform(0.0, 1.5))
        else:
            assert child.stdout.readline() == "commit\n", child.stderr.read()
            time.sleep(rng.uniform(0.0, 0.2))
        child.kill()                # SIGKILL
        rc = child.wait(60)
        child.stdout.close()
        child.stderr.close()
        got, new = _digests(out), _set_digests(gen)
        outcomes.append((gen, "new" if got == {**new, **mine} else "old", rc))
        assert got in ({**current, **mine}, {**new, **mine}), (outcomes, sorted(got))
        if got == {**new, **mine}:
            current = new
        if mine:
            assert (out / "notes.txt").stat().st_mtime_ns == 10**18
        others = [p.name for p in tmp_path.iterdir() if p.name != "job"]
        assert all(n.startswith(".job.staging-") for n in others), (outcomes, others)
        assert rc in (0, KILLED), outcomes
    assert {o for _g, o, _rc in outcomes} == {"old", "new"}, outcomes   # before and after
    assert KILLED in {rc for _g, _o, rc in outcomes}, outcomes
    child = _start(out, 13)         # the next job completes and removes what the others left
    assert child.wait(60) == 0, child.stderr.read()
    assert _digests(out) == {**_set_digests(13), **mine}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job"]


# ======================================================= atomic_file: a whole file or none

import contextlib  # noqa: E402
import stat  # noqa: E402

from addon.outputs import atomic_file, write_bytes_atomic, write_text_atomic  # noqa: E402


def _temps(folder, name):
    return [n for n in os.listdir(folder) if n.startswith(f".{name}.") and n.endswith(".tmp")]


def test_atomic_file_replaces_the_file_whole_or_leaves_it(tmp_path):
    path = tmp_path / "report.json"
    path.write_bytes(b"old, complete")
    with pytest.raises(RuntimeError, match="stop"):
        with atomic_file(path) as f:
            f.write(b"new, but half")
            f.flush()
            assert path.read_bytes() == b"old, complete"        # never seen meanwhile
            (tmp,) = _temps(tmp_path, "report.json")             # hidden, beside it
            assert f.name == str(tmp_path / tmp) and len(tmp) == len(".report.json..tmp") + 12
            raise RuntimeError("stop")
    assert path.read_bytes() == b"old, complete"
    assert sorted(os.listdir(tmp_path)) == ["report.json"]
    with atomic_file(str(path)) as f:
        f.write(b"new, complete")
        assert path.read_bytes() == b"old, complete"
    assert path.read_bytes() == b"new, complete"
    assert sorted(os.listdir(tmp_path)) == ["report.json"]
    assert write_bytes_atomic(path, b"\x00\x01") == str(path) and path.read_bytes() == b"\x00\x01"


def test_two_atomic_writers_never_collide(tmp_path):
    path = tmp_path / "a.csv"
    with atomic_file(path) as f, atomic_file(path) as g:
        f.write(b"first")
        g.write(b"second")
        assert len(_temps(tmp_path, "a.csv")) == 2
    assert path.read_bytes() == b"first"            # the last to finish wins, whole
    assert os.listdir(tmp_path) == ["a.csv"]


@pytest.mark.skipif(os.name != "posix", reason="POSIX permission bits")
@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_file_permissions_are_a_plain_opens(tmp_path, umask):
    old = os.umask(umask)
    try:
        with open(tmp_path / "plain", "w") as f:
            f.write("x")
        with atomic_file(tmp_path / "atomic", "w") as f:
            f.write("x")
        mode = stat.S_IMODE(os.stat(tmp_path / "plain").st_mode)
        assert mode == 0o666 & ~umask            # not mkstemp's 0o600
        assert stat.S_IMODE(os.stat(tmp_path / "atomic").st_mode) == mode
        for name in ("plain", "atomic"):           # a replaced file keeps its mode, as open's
            os.chmod(tmp_path / name, 0o640)
        with open(tmp_path / "plain", "w") as f:
            f.write("y")
        with atomic_file(tmp_path / "atomic", "w") as f:
            f.write("y")
        assert stat.S_IMODE(os.stat(tmp_path / "plain").st_mode) == 0o640
        assert stat.S_IMODE(os.stat(tmp_path / "atomic").st_mode) == 0o640
    finally:
        os.umask(old)


def test_atomic_file_text_modes(tmp_path):
    p = tmp_path / "t.txt"
    for kwargs, want in (({"encoding": "utf-8", "newline": "\n"}, "a\nb°\n".encode()),
                         ({"encoding": "utf-8", "newline": "\r\n"}, "a\r\nb°\r\n".encode()),
                         ({"encoding": "utf-8"}, f"a{os.linesep}b°{os.linesep}".encode()),
                         ({"encoding": "latin-1", "newline": ""}, "a\nb°\n".encode("latin-1"))):
        with atomic_file(p, "w", **kwargs) as f:
            f.write("a\nb°\n")
        assert p.read_bytes() == want, kwargs
        with atomic_file(p, "wt", **kwargs) as f:
            f.write("a\nb°\n")
        assert p.read_bytes() == want, kwargs
    with atomic_file(p, "w", encoding="utf-8", newline="") as f:     # as csv wants it
        import csv
        csv.writer(f).writerow(["x", "y"])
    assert p.read_bytes() == b"x,y\r\n"
    assert write_text_atomic(p, "é\n") == str(p) and p.read_bytes() == "é\n".encode()
    with pytest.raises(UnicodeEncodeError):         # an encoding error leaves the old file
        with atomic_file(p, "w", encoding="ascii") as f:
            f.write("°")
    assert p.read_bytes() == "é\n".encode() and os.listdir(tmp_path) == ["t.txt"]
    with pytest.raises(LookupError):                # so does a bad encoding name
        with atomic_file(p, "w", encoding="no-such-codec"):
            pass
    assert os.listdir(tmp_path) == ["t.txt"]


@pytest.mark.parametrize("mode", ["a", "r", "w+", "x", "rb", "ab", "wbw"])
def test_atomic_file_writes_new_files_only(tmp_path, mode):
    with pytest.raises(ValueError, match="mode"):
        with atomic_file(tmp_path / "f", mode):
            pass
    assert os.listdir(tmp_path) == []


def test_atomic_file_errors_name_the_final_file(tmp_path):
    missing = tmp_path / "no" / "f.png"
    with pytest.raises(FileNotFoundError) as e:
        with atomic_file(missing):
            pass
    assert e.value.filename == str(missing)
    (tmp_path / "dir.png").mkdir()              # the move fails: a folder has this name
    with pytest.raises(OSError) as e:
        with atomic_file(tmp_path / "dir.png") as f:
            f.write(b"x")
    assert e.value.filename == str(tmp_path / "dir.png")
    assert os.listdir(tmp_path) == ["dir.png"]


ATOMIC_CHILD = r"""
import hashlib, os, sys, time
from addon import outputs

_replace = os.replace
def slowed(*a, **k):
    time.sleep(0.1)
    return _replace(*a, **k)
os.replace = slowed
path, gen = sys.argv[1], int(sys.argv[2])
block = hashlib.sha256(str(gen).encode()).digest() * 4096            # 128 kB
with outputs.atomic_file(path) as f:
    print("writing", flush=True)
    for k in range(32):                                             # 4 MB in 0.5 s
        f.write(block)
        f.flush()
        time.sleep(0.015)
    print("closing", flush=True)
time.sleep(1.0)                                                     # a job goes on
"""


def _atomic_content(gen: int) -> bytes:
    return hashlib.sha256(str(gen).encode()).digest() * 4096 * 32


def _start_atomic(path, gen: int) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.path.join(ROOT, "tests")]))
    return subprocess.Popen([sys.executable, "-c", ATOMIC_CHILD, str(path), str(gen)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_a_killed_writer_leaves_the_old_file_or_the_new_one_whole(tmp_path):
    """A child writing 4 MB slowly through atomic_file, SIGKILLed at seeded moments while it
    writes (odd runs) or around its close and move (even runs), eight times: each time the
    file holds the last complete content or the new one, never a part; what a killed writer
    leaves besides is its hidden temporary file. Each kill's outcome is in the messages."""
    rng = random.Random(1818)
    path = tmp_path / "points.ply"
    child = _start_atomic(path, 0)
    assert child.wait(60) == 0, child.stderr.read()
    contents = {_atomic_content(0): 0}
    current = 0
    outcomes = []
    for gen in range(1, 9):
        contents[_atomic_content(gen)] = gen
        child = _start_atomic(path, gen)
        assert child.stdout.readline() == "writing\n", child.stderr.read()
        if gen % 2:
            time.sleep(rng.uniform(0.0, 0.45))
        else:
            assert child.stdout.readline() == "closing\n", child.stderr.read()
            time.sleep(rng.uniform(0.0, 0.2))
        child.kill()                # SIGKILL
        rc = child.wait(60)
        child.stdout.close()
        child.stderr.close()
        got = contents.get(path.read_bytes())
        outcomes.append((gen, "new" if got == gen else "old", rc))
        assert got in (current, gen), outcomes          # never a part, never an older one
        current = got
        others = [n for n in os.listdir(tmp_path) if n != "points.ply"]
        assert others == _temps(tmp_path, "points.ply") and len(others) <= gen, outcomes
        assert rc in (0, KILLED), outcomes
    assert KILLED in {rc for _g, _o, rc in outcomes}, outcomes
    assert {o for _g, o, _rc in outcomes} == {"old", "new"}, outcomes   # before and after
    child = _start_atomic(path, 9)
    assert child.wait(60) == 0, child.stderr.read()
    assert path.read_bytes() == _atomic_content(9)


@contextlib.contextmanager
def _direct_file(path, mode="wb", **open_kwargs):
    """What the writers did before atomic_file: open the final path itself."""
    with open(path, mode, **open_kwargs) as f:
        yield f


@contextlib.contextmanager
def _direct_tiff(path, mode="wb", **open_kwargs):
    """The orthophoto's former writes: tifffile.imwrite(path), the world file by open()."""
    if mode == "wb":
        yield os.fspath(path)
    else:
        with open(path, mode, **open_kwargs) as f:
            yield f


def _direct_bytes(path, data):
    with open(path, "wb") as f:
        f.write(data)


def _direct_text(path, text, encoding="utf-8", newline="\n"):
    with open(path, "w", encoding=encoding, newline=newline) as f:
        f.write(text)


def _writers():
    """{family: (modules to shim, write(folder))}: every engine writer that goes through
    atomic_file, with small inputs."""
    import numpy as np

    from addon.cameras import bundler, rig
    from addon.cameras.models import CameraModel
    from addon.cameras.network import CameraNetwork, View
    from addon.delivery import orthophoto, pointcloud, viewer
    from addon.display import palettes
    from addon.formats import png
    from addon.inspection import roi, tasks, validation

    rng = np.random.default_rng(18)
    T = rng.normal(20.0, 3.0, (12, 17)).astype(np.float32)
    T[:2, :3] = np.nan

    def png_(d):
        png.write_png(d / "a.png", rng.integers(0, 256, (9, 11, 3)).astype(np.uint8))

    def ortho_(d):
        o = orthophoto.Ortho(T, {}, np.ones_like(T), np.zeros(T.shape, np.int64),
                             orthophoto.Plane.from_normal((0, 0, 0), (0, -1, 0)), 0.05,
                             (0.0, 17 * 0.05, 0.0, 12 * 0.05))
        orthophoto.write_ortho_tiff(d / "o.tif", o, world_file=True)

    def ply_(d):
        xyz = rng.normal(size=(50, 3))
        f = {"temperature": rng.normal(20, 2, 50)}
        pointcloud.write_ply(d / "b.ply", xyz, f, comments=["test"])
        pointcloud.write_ply(d / "a.ply", xyz, f, binary=False)

    def roi_(d):
        a = rng.uniform(0.5, 1.5, T.size)
        st = [roi.region_stats("r1", T, a, np.arange(T.size) % 2 == 0, above=(21.0,)),
              roi.region_stats("r°2", T, a, np.arange(T.size) < 50, below=(19.0,))]
        roi.write_regions_csv(d / "r.csv", st)
        roi.write_regions_json(d / "r.json", st, {"palette": "iron", "ε": 0.95})
        prof = {"s": np.linspace(0, 1, 5), "xyz": rng.normal(size=(5, 3)),
                "face": np.arange(5), "T": np.array([1.0, np.nan, 2.5, 3.0, 4.0])}
        roi.write_profile_csv(d / "p.csv", prof)

    def validation_(d):
        validation._write(str(d / "v.csv"), "a,b\n1,2\n")
        validation._write(str(d / "v.bin"), b"\x00\x89PNG")

    def tasks_(d):
        tasks.write_json(str(d / "t.json"), {"x": np.float32(1.5), "n": [1, 2]})

    def palettes_(d):
        palettes.RangeLock(12.5, 31.25, "white_hot", True).save(d / "lock.json")

    def rig_(d):
        cam = CameraModel("OPENCV", 640, 512, [720.0, 722.0, 321.0, 254.5, -0.2, 0.05, 3e-4,
                                               1e-4])
        rig.write_rig(d / "rig.json", rig.RigOffset.from_boresight(0.5, -1.25, 2.0,
                                                                    (0.1, 0.0, -0.02)), cam)

    def bundler_(d):
        cam = CameraModel("RADIAL", 640, 512, [700.0, 320.0, 256.0, -0.1, 0.02])
        views = [View(name=f"IR_{i}.tiff", camera=cam, R=np.eye(3), t=np.array([i, 0.0, 5.0]),
                      image_id=i + 1, camera_id=1) for i in range(3)]
        net = CameraNetwork(views, rng.normal(size=(4, 3)),
                            rng.integers(0, 256, (4, 3)).astype(np.uint8))
        bundler.write_bundler(net, d / "bundle.out", d / "list.txt")

    def viewer_(d):
        from helpers.glb import realistic_field, tiny_glb
        viewer.write_viewer(d / "viewer.html", tiny_glb(realistic_field(4, (8, 8))),
                            {"title": "t"}, overwrite=True)  # (a direct write makes it)

    shims = {"atomic_file": _direct_file, "write_bytes_atomic": _direct_bytes,
             "write_text_atomic": _direct_text}
    return {"png": ([png], png_), "orthophoto": ([orthophoto], ortho_),
            "pointcloud": ([pointcloud], ply_), "roi": ([roi], roi_),
            "validation": ([validation], validation_), "tasks": ([tasks], tasks_),
            "palettes": ([palettes], palettes_), "rig": ([rig], rig_),
            "bundler": ([bundler], bundler_), "viewer": ([viewer], viewer_)}, shims


@pytest.mark.parametrize("family", ["png", "orthophoto", "pointcloud", "roi", "validation",
                                    "tasks", "palettes", "rig", "bundler", "viewer"])
def test_the_writers_bytes_are_those_of_a_direct_write(tmp_path, monkeypatch, family):
    """Each engine writer, now through atomic_file, writes the bytes it wrote by opening the
    final file itself (the module's helper swapped back for a plain open() of the path, and
    for the orthophoto tifffile given the path), and leaves no temporary file."""
    writers, shims = _writers()
    modules, write = writers[family]
    (tmp_path / "atomic").mkdir()
    (tmp_path / "direct").mkdir()
    write(tmp_path / "atomic")
    writers, _ = _writers()                          # the same random inputs again
    modules, write = writers[family]
    for m in modules:
        for name, shim in shims.items():
            if hasattr(m, name):
                monkeypatch.setattr(m, name, _direct_tiff if family == "orthophoto"
                                    else shim)
    write(tmp_path / "direct")
    atomic, direct = _digests(tmp_path / "atomic"), _digests(tmp_path / "direct")
    assert atomic == direct and atomic, (atomic, direct)
    assert not [n for n in os.listdir(tmp_path / "atomic") if n.endswith(".tmp")]


def test_a_new_output_folder_has_the_mode_makedirs_gives(tmp_path):
    """A job's new output folder is its staging folder renamed: not mkdtemp's 0o700, but
    0o777 less the umask, like a folder the user makes."""
    from addon.outputs import StagedOutputs

    old = os.umask(0o022)
    try:
        stage = StagedOutputs(str(tmp_path / "out"))
        (tmp_path / "ref").mkdir()
        with open(os.path.join(stage.path, "report.json"), "w") as f:
            f.write("{}")
        stage.commit()
    finally:
        os.umask(old)
    mode = os.stat(tmp_path / "out").st_mode & 0o777
    assert mode == os.stat(tmp_path / "ref").st_mode & 0o777 == 0o755
