"""The parts of a campaign run that need no cluster and no Blender: the LocalCluster's sizing,
the resume records' fingerprints, the summary files and the progress bar. Engine."""

from __future__ import annotations

import csv
import io
import json
import os

import pytest

from addon.campaign import cluster, resume
from addon.campaign import summary as campaign_summary

pytestmark = pytest.mark.engine
GiB = 2 ** 30


@pytest.mark.parametrize("surveys,workers,cores,memory,want", [
    (8, None, 2, 24 * GiB, (2, 1)),        # one per core
    (8, None, 16, 64 * GiB, (8, 2)),       # one per survey; the cores shared among them
    (3, None, 16, 8 * GiB, (2, 8)),        # memory: 4 GiB per survey
    (1, None, 16, 64 * GiB, (1, 16)),      # one survey: all threads to it
    (8, 3, 16, 64 * GiB, (3, 5)),          # --workers 3: cores // 3 threads each
    (8, 4, 2, 64 * GiB, (4, 1)),           # more workers than cores: 1 thread each
])
def test_plan(surveys, workers, cores, memory, want):
    p = cluster.plan(surveys, workers, cores=cores, memory=memory)
    assert (p.workers, p.threads) == want
    if p.workers <= cores:
        assert p.workers * p.threads <= cores
    assert f"{p.workers} worker process(es) x {p.threads} thread(s)" in p.describe()


def _tree(tmp_path):
    (tmp_path / "tir").mkdir()
    for i in range(3):
        (tmp_path / "tir" / f"{i}.tif").write_bytes(b"x" * (i + 1))
    (tmp_path / "mesh.ply").write_bytes(b"ply")
    return [str(tmp_path / "tir"), str(tmp_path / "mesh.ply")]


def test_fingerprint_follows_inputs_and_options(tmp_path):
    inputs = _tree(tmp_path)
    argv = ["--cameras", "c", "--out", "/a/b", "--palette", "iron"]
    fp = resume.fingerprint(argv, inputs)
    assert fp["options"] == ["--cameras", "c", "--palette", "iron"]
    assert [r[0] for r in fp["inputs"][inputs[0]]] == ["0.tif", "1.tif", "2.tif"]
    assert fp["inputs"][inputs[1]][0][:2] == ["", 3]
    # --out and --overwrite change nothing in the outputs
    same = resume.fingerprint(["--cameras", "c", "--out", "/x", "--palette", "iron",
                               "--overwrite"], inputs)
    assert same["digest"] == fp["digest"]
    assert resume.fingerprint(argv[:-1] + ["arctic"], inputs)["digest"] != fp["digest"]
    img = tmp_path / "tir" / "1.tif"
    st = img.stat()
    os.utime(img, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert resume.fingerprint(argv, inputs)["digest"] != fp["digest"]       # touched
    fp = resume.fingerprint(argv, inputs)
    (tmp_path / "tir" / "3.tif").write_bytes(b"new")
    assert resume.fingerprint(argv, inputs)["digest"] != fp["digest"]       # one more


def test_complete_needs_the_same_fingerprint_and_the_outputs(tmp_path):
    inputs = _tree(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    fp, other = (resume.fingerprint([o], inputs) for o in ("--x", "--y"))
    assert not resume.owned(str(out)) and not resume.is_complete(str(out), fp)
    resume.start_attempt(str(out), "s", fp, {"attempt": 1})
    assert resume.owned(str(out)) and not resume.is_complete(str(out), fp)
    resume.end_attempt(str(out), "s", fp, {"attempt": 1, "status": "complete"}, {"t": 1})
    assert not resume.is_complete(str(out), fp)           # no model.blend
    (out / "model.blend").write_bytes(b"BLENDER")
    assert resume.is_complete(str(out), fp) and not resume.is_complete(str(out), other)
    assert resume.completed(str(out))["summary"] == {"t": 1}
    # a failed attempt of the same survey (the batch refused: outputs as they were) keeps it
    resume.start_attempt(str(out), "s", fp, {"attempt": 1})
    resume.end_attempt(str(out), "s", fp, {"attempt": 1, "status": "failed"})
    assert resume.is_complete(str(out), fp)
    assert resume.read_record(str(out))["attempt"]["status"] == "failed"
    # an attempt with other options may replace the outputs: not complete from its start
    resume.start_attempt(str(out), "s", other, {"attempt": 1})
    assert not resume.is_complete(str(out), fp) and resume.completed(str(out)) is None
    resume.end_attempt(str(out), "s", other, {"attempt": 1, "status": "crashed"})
    assert not resume.is_complete(str(out), fp) and not resume.is_complete(str(out), other)
    (out / resume.RECORD_NAME).write_text("{not json")
    assert resume.read_record(str(out)) is None and not resume.is_complete(str(out), fp)


def test_summary_of_a_report(tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    (out / "report.json").write_text(json.dumps({
        "coverage": {"fraction": 0.75, "texels": 100, "temperature_min_C": -2.5,
                     "temperature_max_C": 18.25},
        "warnings": ["images disagree by 1.3 K"],
        "outputs": {"viewer": str(out / "viewer.html"), "exr": str(out / "temperature.exr"),
                    "colourbar": str(out / "colourbar.png")}}))
    s = resume.summary(str(out))
    assert s == {"coverage": 0.75, "texels": 100, "temperature_min_C": -2.5,
                 "temperature_max_C": 18.25, "warnings": ["images disagree by 1.3 K"],
                 "outputs": {"viewer": "viewer.html", "exr": "temperature.exr"}}
    assert resume.summary(str(tmp_path)) == {}


def _results(out):
    (out / "a").mkdir(parents=True)
    (out / "a" / "viewer.html").write_text("<html>")
    return [
        {"name": "a", "status": "complete", "time_s": 12.345, "worker": "tcp://h:1",
         "attempt": 2, "error": "", "summary": {
             "coverage": 0.9581, "temperature_min_C": 1.5, "temperature_max_C": 20.0,
             "warnings": ["w1", "w2"], "outputs": {"viewer": "viewer.html",
                                                   "report_html": "report.html"}}},
        {"name": "b <&>", "status": "failed", "time_s": 1.0, "worker": "tcp://h:2",
         "attempt": 1, "error": "/x/mesh.ply: the file ends inside its 3 vertex records",
         "summary": {}},
        {"name": "c", "status": "complete", "skipped": True, "time_s": 5.0, "worker": "",
         "host": "node7", "attempt": 1, "error": "", "summary": {"coverage": 1.0}},
    ]


def test_campaign_files(tmp_path):
    out = tmp_path / "out"
    res = _results(out)
    doc = campaign_summary.write(str(out), "/c.toml", res, {"cluster": "local", "wall_s": 3.0})
    back = json.loads((out / "campaign.json").read_text())
    assert back == doc
    assert doc["counts"] == {"surveys": 3, "complete": 2, "skipped": 1, "failed": 1}
    assert doc["failed"] == ["b <&>"]
    a, b, c = doc["surveys"]
    assert (a["coverage_percent"], a["time_s"], a["attempts"]) == (95.81, 12.35, 2)
    assert a["warnings"] == "w1; w2" and a["log"] == "a/campaign.log"
    assert c["status"] == "complete" and c["skipped"] and c["worker"] == "node7"
    rows = list(csv.DictReader(io.StringIO((out / "campaign.csv").read_text())))
    assert [r["status"] for r in rows] == ["complete", "failed", "skipped (complete)"]
    assert rows[1]["error"].startswith("/x/mesh.ply") and rows[1]["coverage_percent"] == ""
    assert tuple(rows[0]) == campaign_summary.COLUMNS
    page = (out / "campaign.html").read_text()
    assert 'href="a/viewer.html"' in page
    assert 'href="a/report.html"' not in page            # not written: no dead link
    assert "b &lt;&amp;&gt;" in page and "b <&>" not in page
    assert page.count('class="bad"') == 1


def test_progress_bar():
    buf = io.StringIO()
    p = cluster.Progress(4, stream=buf, width=8, done=1)
    p.update(1, 1, 2)
    line = buf.getvalue().splitlines()[0]
    assert line.startswith("[####....] 2/4 surveys done, 1 failed, 2 to go, 00:0")
    p.message("survey 'x': complete")
    assert buf.getvalue().splitlines()[1] == "survey 'x': complete"


def test_threads_on_an_existing_cluster():
    """A survey on a worker of an existing cluster: THERMAL3D_JOB_THREADS, else the host's
    cores over its Dask worker processes (two here)."""
    client = cluster.local_client(cluster.plan(2, 2, cores=2), dashboard=False)
    try:
        want = max(1, cluster.available_cores() // 2)
        assert client.submit(cluster.threads_here, None, pure=False).result() == want
        assert client.submit(cluster.threads_here, 3, pure=False).result() == 3
        client.run(lambda: os.environ.update(THERMAL3D_JOB_THREADS="5"))   # in the workers
        assert client.submit(cluster.threads_here, None, pure=False).result() == 5
    finally:
        client.close()
        client.cluster.close()
