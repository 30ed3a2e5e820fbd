"""Running campaigns on Dask (scripts/thermal_campaign.py): a LocalCluster of two worker
processes runs three surveys, one worker is killed with SIGKILL while it fuses, the survey is
retried and the campaign goes on; the good surveys' outputs are the bits of serial batch runs,
the bad one is reported by name with exit status 2, and --resume redoes nothing complete.

The bad survey's mesh is a truncated PLY: a mesh that is missing outright is refused by the
campaign file's check before anything runs (tests/test_campaign_file.py); one that goes
missing after the check is refused by the batch on the worker (test_mesh_missing_at_run_time).
Needs bpy: every survey is a thermal_batch.py process."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from addon.campaign import resume, survey_task
from addon.campaign.file import load_campaign
from helpers.env import ROOT

pytestmark = pytest.mark.blender
SCRIPT = os.path.join(ROOT, "scripts", "thermal_campaign.py")
BATCH = os.path.join(ROOT, "scripts", "thermal_batch.py")
DEMO = os.path.join(ROOT, "demo")
#: Outputs that are the same bits whatever the folder and the time of the run (model.blend
#: and a report's PDF carry their save times; report.json its timings and paths: compared
#: apart from those).
SAME_BITS = ("temperature.exr", "model.glb", "colourbar.png", "viewer.html")

CAMPAIGN = """
[defaults]
viewer = true

[[survey]]
name = "north"
cameras = "demo/sparse/0"
images = "demo/tir"
mesh = "demo/mesh.ply"

[[survey]]
name = "south"                 # fine texels: its fusion lasts long enough to be killed in
cameras = "demo/sparse/0"
images = "demo/tir"
mesh = "demo/mesh.ply"
texel_size = {texel}
palette = "rainbow"

[[survey]]
name = "annex"
cameras = "demo/sparse/0"
images = "demo/tir"
mesh = "truncated.ply"
"""


def _python() -> str:
    """The project's Python with Dask (inside a Blender executable: the checkout's .venv)."""
    if "bpy" in sys.modules and sys.modules["bpy"].app.binary_path:
        return os.path.join(ROOT, ".venv", "bin", "python")
    return sys.executable


def _campaign(base, texel=0.01):
    path = base / "campaign.toml"
    path.write_text(CAMPAIGN.format(texel=texel))
    return path


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie nobody reaped has ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _wait_for(path, text, timeout=300.0):
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        if os.path.exists(path) and text in open(path, errors="replace").read():
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} did not appear in {path} within {timeout} s")


def _run(base, *extra):
    log = base / f"run-{time.time_ns()}.log"
    with open(log, "w") as f:
        rc = subprocess.run([_python(), SCRIPT, str(base / "campaign.toml"), "--out",
                             str(base / "out"), "--workers", "2", *extra], stderr=f,
                            stdout=f, timeout=900).returncode
    return rc, log.read_text()


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The campaign run once, a worker SIGKILLed while 'south' fuses."""
    base = tmp_path_factory.mktemp("campaign")
    shutil.copytree(DEMO, base / "demo")
    (base / "truncated.ply").write_bytes(open(os.path.join(DEMO, "mesh.ply"), "rb")
                                         .read()[:300])
    _campaign(base)
    out = base / "out"
    err = open(base / "first.log", "w")
    proc = subprocess.Popen([_python(), SCRIPT, str(base / "campaign.toml"), "--out", str(out),
                             "--workers", "2"], stdout=err, stderr=err)
    try:
        _wait_for(out / "south" / "campaign.log", "projection")     # fusing now
        rec = resume.read_record(str(out / "south"))["attempt"]
        assert rec["status"] == "running" and rec["attempt"] == 1
        os.kill(rec["worker_pid"], signal.SIGKILL)
        t = time.monotonic()
        while _alive(rec["batch_pid"]) and time.monotonic() - t < 10:
            time.sleep(0.05)
        batch_gone_s = time.monotonic() - t
        rc = proc.wait(timeout=900)
    finally:
        if proc.poll() is None:
            proc.kill()
        err.close()
    return {"base": base, "out": out, "rc": rc, "stderr": (base / "first.log").read_text(),
            "killed": rec, "batch_gone_s": batch_gone_s}


def test_exit_status_and_bad_survey_reported(site):
    assert site["rc"] == 2, site["stderr"]
    assert "thermal_campaign: survey 'annex' failed:" in site["stderr"]
    assert "truncated.ply: the file ends inside its" in site["stderr"]
    assert "2 of 3 surveys complete" in site["stderr"]
    doc = json.loads((site["out"] / "campaign.json").read_text())
    assert doc["failed"] == ["annex"] and doc["counts"] == {
        "surveys": 3, "complete": 2, "skipped": 0, "failed": 1}
    assert doc["workers"] == 2 and 1 <= doc["workers"] * doc["threads_per_survey"] <= max(
        2, os.cpu_count())
    by = {s["name"]: s for s in doc["surveys"]}
    assert by["annex"]["status"] == "failed" and by["annex"]["attempts"] == 1  # not retried
    for name in ("north", "south"):
        s = by[name]
        rep = json.loads((site["out"] / name / "report.json").read_text())
        assert s["status"] == "complete" and s["error"] == ""
        assert s["coverage"] == rep["coverage"]["fraction"] > 0.9
        assert s["temperature_min_C"] == rep["coverage"]["temperature_min_C"]
        assert s["temperature_max_C"] == rep["coverage"]["temperature_max_C"]
        assert s["worker"].startswith("tcp://127.0.0.1:") and s["time_s"] > 0
        assert 100 < s["peak_rss_MiB"] < 8000                  # the batch process, measured
    csv = (site["out"] / "campaign.csv").read_text().splitlines()
    assert csv[0].split(",")[:3] == ["name", "status", "time_s"]
    assert [r.split(",")[:2] for r in csv[1:]] == [["north", "complete"],
                                                   ["south", "complete"],
                                                   ["annex", "failed"]]
    page = (site["out"] / "campaign.html").read_text()
    assert 'href="north/viewer.html"' in page and 'href="south/viewer.html"' in page
    assert 'href="annex/viewer.html"' not in page and 'href="annex/campaign.log"' in page


def test_killed_worker_retried_on_another(site):
    killed = site["killed"]
    assert site["batch_gone_s"] < 10, "the batch outlived its killed worker"
    rec = resume.read_record(str(site["out"] / "south"))
    assert rec["complete"]["attempt"] == 2 and rec["complete"]["worker"] != killed["worker"]
    rec = rec["attempt"]
    assert rec["status"] == "complete" and rec["attempt"] == 2
    assert rec["worker"] != killed["worker"] and rec["worker_pid"] != killed["worker_pid"]
    assert "survey 'south': attempt 1 failed: its worker died" in site["stderr"]
    log = (site["out"] / "south" / "campaign.log").read_text()
    assert log.count("=== attempt ") == 2
    assert not [n for n in os.listdir(site["out"]) if ".staging-" in n]


def test_outputs_are_the_serial_batch_runs(site):
    camp = load_campaign(str(site["base"] / "campaign.toml"), str(site["out"]))
    for s in camp.surveys[:2]:
        ref = site["base"] / "serial" / s.name
        argv = list(s.argv)
        argv[argv.index("--out") + 1] = str(ref)
        r = subprocess.run([_python(), BATCH, *argv], capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stderr
        got = site["out"] / s.name
        for name in SAME_BITS:
            assert (got / name).read_bytes() == (ref / name).read_bytes(), (s.name, name)
        a, b = (json.loads((d / "report.json").read_text().replace(str(d), "OUT"))
                for d in (got, ref))
        for d in (a, b):
            d.pop("timings_s")
        assert a == b
        extra = {"campaign.log", "campaign-record.json"}
        assert set(os.listdir(got)) == set(os.listdir(ref)) | extra


def test_rerun_without_resume_overwrites_nothing(site):
    before = {p: p.stat().st_mtime_ns for p in (site["out"] / "north").iterdir()
              if p.name not in ("campaign.log", "campaign-record.json")}
    rc, text = _run(site["base"])
    assert rc == 2
    assert "survey 'north' failed: " in text and "already exists" in text and \
        "--resume" in text
    assert {p: p.stat().st_mtime_ns for p in before} == before


def test_resume_redoes_nothing_complete(site):
    out = site["out"]
    files = {p: p.stat().st_mtime_ns for n in ("north", "south") for p in (out / n).iterdir()
             if p.name != "campaign.log"}
    rc, text = _run(site["base"], "--resume")
    assert rc == 2                                  # annex still fails, and says so
    assert "--resume: 2 survey(s) already complete, skipped: north, south" in text
    assert {p: p.stat().st_mtime_ns for p in files} == files
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["counts"]["skipped"] == 2 and doc["failed"] == ["annex"]
    # an option changed: that survey alone is redone (its own outputs, replaced whole)
    _campaign(site["base"], texel=0.02)
    rc, text = _run(site["base"], "--resume")
    assert rc == 2 and "skipped: north" in text and "survey 'south': complete" in text
    assert (out / "north" / "model.glb").stat().st_mtime_ns == files[out / "north" /
                                                                      "model.glb"]
    rep = json.loads((out / "south" / "report.json").read_text())
    assert rep["atlas"]["texel_size_m"] == pytest.approx(0.02)


def test_mesh_missing_at_run_time(tmp_path):
    """A mesh gone after the campaign's check: the batch on the worker refuses it (status 2),
    named; failed, not crashed (so not retried)."""
    out = tmp_path / "out" / "gone"
    argv = ["--cameras", os.path.join(DEMO, "sparse", "0"), "--images",
            os.path.join(DEMO, "tir"), "--mesh", str(tmp_path / "gone.ply"), "--out", str(out)]
    fp = resume.fingerprint(argv, [])
    res = survey_task.run_survey({"name": "gone", "argv": argv, "out": str(out),
                                  "fingerprint": fp, "threads": 1})
    assert res["status"] == "failed" and res["returncode"] == 2
    assert str(tmp_path / "gone.ply") in res["error"]
    rec = resume.read_record(str(out))
    assert rec["complete"] is None
    assert rec["attempt"]["status"] == "failed" and rec["attempt"]["error"] == res["error"]
    assert not resume.is_complete(str(out), fp)


def test_existing_cluster(tmp_path):
    """--scheduler: a scheduler and a worker started as docs/campaign.md says (the checkout on
    their PYTHONPATH: without it the scheduler cannot read the task; one Dask thread,
    THERMAL3D_JOB_THREADS); the survey runs there, with the threads the worker's environment
    gives it."""
    dask = os.path.join(os.path.dirname(_python()), "dask")
    info = tmp_path / "scheduler.json"
    env = dict(os.environ, PYTHONPATH=ROOT, THERMAL3D_JOB_THREADS="1")
    logs = open(tmp_path / "cluster.log", "w")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(info)],
                              stdout=logs, stderr=logs, env=dict(os.environ, PYTHONPATH=ROOT))]
    try:
        _wait_for(info, "address", timeout=60)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(info),
                                       "--nworkers", "1", "--nthreads", "1", "--memory-limit",
                                       "0", "--no-dashboard"], stdout=logs, stderr=logs,
                                      env=env, cwd=str(tmp_path)))
        (tmp_path / "c.toml").write_text(
            f'[[survey]]\nname = "one"\ncameras = "{DEMO}/sparse/0"\nimages = "{DEMO}/tir"\n'
            f'mesh = "{DEMO}/mesh.ply"\n')
        r = subprocess.run([_python(), SCRIPT, str(tmp_path / "c.toml"), "--out",
                            str(tmp_path / "out"), "--scheduler", address],
                           capture_output=True, text=True, timeout=600)
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            p.wait(timeout=60)
        logs.close()
    assert r.returncode == 0, r.stderr
    assert f"Dask cluster {address}, " in r.stderr
    doc = json.loads((tmp_path / "out" / "campaign.json").read_text())
    assert doc["scheduler"] == address and doc["counts"]["complete"] == 1
    assert doc["surveys"][0]["worker"].startswith("tcp://127.0.0.1:")
    assert doc["surveys"][0]["worker"] != address
    head = (tmp_path / "out" / "one" / "campaign.log").read_text().splitlines()[0]
    assert ", 1 threads) at " in head
    rep = json.loads((tmp_path / "out" / "one" / "report.json").read_text())
    assert rep["coverage"]["fraction"] == doc["surveys"][0]["coverage"] > 0.9


FAKE_BLENDER = """#!{python}
# `blender -b --python-exit-code 1 --python-expr EXPR -- ARGS` as Blender runs it: EXPR with
# sys.argv = [blender, ..., '--', ARGS] (here with the bpy wheel)
import sys
a = sys.argv
assert a[1:4] == ["-b", "--python-exit-code", "1"] and a[4] == "--python-expr", a
expr = a[5]
sys.argv = [a[0], "-b", "--"] + a[a.index("--") + 1:]
exec(compile(expr, "<python-expr>", "exec"), {{"__name__": "__main__"}})
"""


def test_batch_run_by_blender(site, tmp_path):
    """A campaign started in Blender runs each survey's batch with that Blender (`blender -b
    ... -- ARGS`, here a stand-in that runs Blender's command line on the bpy wheel): the
    same bits as the campaign's own run of that survey."""
    fake = tmp_path / "blender"
    fake.write_text(FAKE_BLENDER.format(python=_python()))
    fake.chmod(0o755)
    camp = load_campaign(str(site["base"] / "campaign.toml"), str(tmp_path / "out"))
    s = camp.surveys[0]
    assert s.name == "north"
    res = survey_task.run_survey({"name": s.name, "argv": s.argv, "out": s.out, "threads": 2,
                                  "fingerprint": resume.fingerprint(s.argv, s.inputs),
                                  "blender": str(fake)})
    assert res["status"] == "complete", res["error"]
    head = open(os.path.join(s.out, "campaign.log")).readline()
    assert f": {fake} {BATCH} --cameras " in head
    for name in SAME_BITS:
        assert open(os.path.join(s.out, name), "rb").read() == \
            (site["out"] / "north" / name).read_bytes(), name
