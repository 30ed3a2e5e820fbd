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
