"""What a campaign knows of a survey's outputs: the record beside them, and whether they are
complete for the same inputs and options (``--resume``).

``DIR/<name>/campaign-record.json``: {"name", "complete": the run whose outputs are in the
folder, or null: {"fingerprint", "summary", "attempt", "worker", "host", "time_s" (s),
"peak_rss_MiB", "finished"}; "attempt": the last attempt: {"attempt" (1, 2, ...), "status"
("running", "complete", "failed", "crashed"), "digest" (its fingerprint's), "worker",
"host", "worker_pid", "batch_pid", "started", "finished", "time_s", "returncode",
"error"}}.
An attempt that may replace the outputs with those of other inputs or options first drops
"complete"; one that fails (a refusal leaves the outputs as they were) keeps it.

The fingerprint is what the outputs depend on: the batch's arguments (without --out and
--overwrite, which do not change them), the extension's version, and every input file's
size and modification time (ns) (a folder: every file beneath it, by relative path).
Sizes and times, not hashes: a campaign's inputs are thousands of images on shared disks,
and a changed file gets a new time. No bpy, no Dask.
"""

from __future__ import annotations

import hashlib
import json
import os
import tomllib

from ..outputs import write_text_atomic

RECORD_NAME = "campaign-record.json"
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
#: Outputs of the batch that must be there for a survey to count as complete.
REQUIRED_OUTPUTS = ("model.blend",)


def version() -> str:
    """The extension's version (blender_manifest.toml)."""
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        return str(tomllib.load(f).get("version", ""))


def _files(path: str) -> list:
    """[relative path, size, mtime_ns] of ``path`` (a file: itself as "") or of every file
    under it (a folder), sorted; a missing path: []."""
    if os.path.isfile(path):
        st = os.stat(path)
        return [["", st.st_size, st.st_mtime_ns]]
    out = []
    for d, dirs, fs in os.walk(path):
        dirs.sort()
        for f in sorted(fs):
            p = os.path.join(d, f)
            try:
                st = os.stat(p)
            except OSError:
                continue
            out.append([os.path.relpath(p, path), st.st_size, st.st_mtime_ns])
    return out


def options_of(argv: list[str]) -> list[str]:
    """The batch's arguments without --out DIR and --overwrite."""
    out, skip = [], False
    for i, t in enumerate(argv):
        if skip:
            skip = False
            continue
        if t == "--out":
            skip = True
            continue
        if t == "--overwrite" or t.startswith("--out="):
            continue
        out.append(t)
    return out


def fingerprint(argv: list[str], inputs: list[str]) -> dict:
    """{"options", "version", "inputs": {path: files}, "digest"} of a survey (see module)."""
    fp = {"options": options_of(argv), "version": version(),
          "inputs": {p: _files(p) for p in sorted(set(inputs))}}
    fp["digest"] = hashlib.sha256(json.dumps(fp, sort_keys=True).encode()).hexdigest()
    return fp


def record_path(out: str) -> str:
    return os.path.join(out, RECORD_NAME)


def read_record(out: str) -> dict | None:
    """The record in ``out`` (DIR/<name>), None when there is none or it cannot be read."""
    try:
        with open(record_path(out), encoding="utf-8") as f:
            rec = json.load(f)
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def write_record(out: str, record: dict) -> None:
    write_text_atomic(record_path(out), json.dumps(record, indent=1, sort_keys=True) + "\n")


def start_attempt(out: str, name: str, fp: dict, attempt: dict) -> None:
    """Record an attempt beginning (``attempt``: its entry, status "running"); "complete"
    kept only if it is a run of the same fingerprint (else the attempt may replace it)."""
    rec = read_record(out) or {}
    done = rec.get("complete")
    if not (isinstance(done, dict) and (done.get("fingerprint") or {}).get("digest") ==
            fp["digest"]):
        done = None
    write_record(out, {"name": name, "complete": done,
                       "attempt": dict(attempt, status="running", digest=fp["digest"])})


def end_attempt(out: str, name: str, fp: dict, attempt: dict, summary: dict | None = None):
    """Record an attempt's end (``attempt``: its entry, with its status); with status
    "complete", the folder's outputs are now its run (``summary``: resume.summary)."""
    rec = read_record(out) or {}
    done = rec.get("complete")
    if attempt.get("status") == "complete":
        done = {"fingerprint": fp, "summary": summary or {},
                **{k: attempt.get(k) for k in ("attempt", "worker", "host", "time_s",
                                               "peak_rss_MiB", "finished")}}
    write_record(out, {"name": name, "complete": done,
                       "attempt": dict(attempt, digest=fp["digest"])})


def completed(out: str) -> dict | None:
    """The record's "complete" entry (the run whose outputs are in ``out``), or None."""
    done = (read_record(out) or {}).get("complete")
    return done if isinstance(done, dict) else None


def is_complete(out: str, fp: dict) -> bool:
    """Whether ``out`` holds a complete run of the survey whose fingerprint is ``fp``: its
    record's "complete" run has the same digest and the batch's outputs are there."""
    done = completed(out)
    return bool(done and (done.get("fingerprint") or {}).get("digest") == fp["digest"]
                and all(os.path.isfile(os.path.join(out, n)) for n in REQUIRED_OUTPUTS))


def owned(out: str) -> bool:
    """Whether ``out``'s outputs are a campaign's own (it has a record): --resume redoes them
    with --overwrite; files without a record are the user's, never replaced."""
    return read_record(out) is not None


def summary(out: str) -> dict:
    """The survey's figures for the campaign summary, from ``out``/report.json: coverage
    (fraction of the atlas' texels seen), temperature range (degC), the report's warnings
    and the paths of the viewer and the report (relative to ``out``) where they were
    written. {} without a report.json (an import without projection)."""
    try:
        with open(os.path.join(out, "report.json"), encoding="utf-8") as f:
            rep = json.load(f)
    except (OSError, ValueError):
        return {}
    cov = rep.get("coverage") or {}
    links = {k: os.path.relpath(v, out) for k, v in (rep.get("outputs") or {}).items()
             if k in ("viewer", "report_html", "report_pdf", "glb", "blend", "exr")
             and isinstance(v, str)}
    return {"coverage": cov.get("fraction"), "texels": cov.get("texels"),
            "temperature_min_C": cov.get("temperature_min_C"),
            "temperature_max_C": cov.get("temperature_max_C"),
            "warnings": [str(w) for w in rep.get("warnings") or []], "outputs": links}
