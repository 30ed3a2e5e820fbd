"""One survey of a campaign: scripts/thermal_batch.py run as its own process, as a user runs it
alone, so that its outputs are the batch's bits (the compiled kernels give the same bits on
any number of threads: addon.compute.parallel).

``run_survey(spec)`` is the work of one campaign task (the Dask task in addon.campaign.cluster
calls it on a worker). It needs no Dask and no bpy: the batch process imports Blender.

In the survey's folder DIR/<name>/, besides the batch's outputs (written as one set by the
batch, addon.outputs.StagedOutputs), it keeps:

- ``campaign.log``: the batch's messages, every attempt appended under a header line;
- ``campaign-record.json`` (addon.campaign.resume): the attempt recorded "running" when the
  batch starts (with the worker's and the batch's process ids), and how it ended.

The batch process ends with the worker that started it: on Linux the kernel kills it when the
worker dies (PR_SET_PDEATHSIG), elsewhere it exits when its stdin, a pipe from the worker,
closes. A batch that ends with status 2 failed on bad input (its message is returned, not
raised: a retry would fail the same way); one that crashes or is killed raises SurveyCrashed,
which the campaign retries.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

from . import resume

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BATCH = os.path.join(ROOT, "scripts", "thermal_batch.py")
LOG_NAME = "campaign.log"
EXIT_BAD_INPUT = 2
#: Environment variables that set the compiled libraries' thread counts.
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                    "MKL_NUM_THREADS")

# Run in the batch process before the script: on Linux, ask the kernel for SIGKILL when the
# worker ends (PR_SET_PDEATHSIG; and end now if it already has); everywhere, exit when stdin
# (the worker's pipe) closes.
_WATCH = """import os, runpy, sys, threading
if sys.platform.startswith("linux"):
    import ctypes, ctypes.util
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    libc.prctl(1, 9)
    if os.getppid() != int(os.environ.get("THERMAL3D_WORKER_PID", "0")):
        os._exit(137)
def _watch():
    try:
        while os.read(0, 65536):
            pass
    except OSError:
        pass
    os._exit(137)
threading.Thread(target=_watch, daemon=True).start()
"""


def batch_command(argv: list[str], blender: str | None = None) -> list[str]:
    """The command line of the batch on ``argv``, as a user runs it: ``python
    scripts/thermal_batch.py ARGS`` (this Python: the bpy wheel's), or with ``blender`` (a
    Blender executable: a campaign started in Blender) ``blender -b --python-exit-code 1
    --python-expr ... -- ARGS``; the watch (above) first."""
    if blender:
        run = f"runpy.run_path({BATCH!r}, run_name='__main__')\n"
        return [blender, "-b", "--python-exit-code", "1", "--python-expr", _WATCH + run,
                "--", *argv]
    run = "sys.argv = sys.argv[1:]\nrunpy.run_path(sys.argv[0], run_name='__main__')\n"
    return [sys.executable, "-c", _WATCH + run, BATCH, *argv]


class SurveyCrashed(RuntimeError):
    """The batch process of a survey crashed or was killed (not a refusal of its input):
    the campaign tries it again, on whichever worker is free."""


def _wait(proc) -> tuple[int, float | None]:
    """(exit status as Popen gives it, the process's peak resident memory in MiB or None
    where the system does not report it)."""
    if not hasattr(os, "wait4"):                # pragma: no cover - Windows
        return proc.wait(), None
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    scale = 1 if sys.platform == "darwin" else 1024        # ru_maxrss: bytes on macOS, else KiB
    return proc.returncode, round(usage.ru_maxrss * scale / 2 ** 20, 1)


def _error_lines(text: str) -> str:
    """The batch's error message (its "thermal_batch: error:" lines), else its last lines."""
    lines = text.rstrip().splitlines()
    for i, line in enumerate(lines):
        if "thermal_batch: error:" in line:
            return "\n".join(lines[i:]).split("thermal_batch: error:", 1)[1].strip()
    return "\n".join(lines[-5:]).strip()


def run_survey(spec: dict, worker: str = "") -> dict:
    """Run one survey: ``spec`` = {"name", "argv" (the batch's arguments, writing --out
    DIR/<name>), "out" (DIR/<name>), "inputs" (the input paths), "threads" (compiled threads
    for the batch), "attempt" (1, 2, ...), "fingerprint" (addon.campaign.resume.fingerprint),
    "overwrite" (pass --overwrite: the campaign's own earlier outputs are redone), "blender"
    (optional: a Blender executable to run the batch with, see batch_command)};
    ``worker``: the worker's name for the record.

    Returns {"name", "status": "complete" | "failed", "returncode", "time_s" (s, wall
    clock), "peak_rss_MiB" (the batch's peak resident memory), "worker", "host", "attempt",
    "error" (the batch's message, "" when complete), "summary" (addon.campaign.resume.summary
    of report.json)}. Raises SurveyCrashed when the batch neither finished nor refused its
    input (killed, crashed)."""
    out = spec["out"]
    os.makedirs(out, exist_ok=True)
    argv = list(spec["argv"]) + (["--overwrite"] if spec.get("overwrite") else [])
    env = dict(os.environ)
    env.update({k: str(int(spec.get("threads") or 1)) for k in THREAD_VARIABLES})
    env["PYTHONUNBUFFERED"] = "1"
    env["THERMAL3D_WORKER_PID"] = str(os.getpid())
    host = socket.gethostname()
    name, fp = spec["name"], spec["fingerprint"]
    record = {"attempt": spec.get("attempt", 1), "worker": worker, "host": host,
              "worker_pid": os.getpid(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    log_path = os.path.join(out, LOG_NAME)
    t0 = time.perf_counter()
    with open(log_path, "ab") as log:
        log.write(f"=== attempt {record['attempt']} on {worker or host} (pid {os.getpid()}, "
                  f"{env['NUMBA_NUM_THREADS']} threads) at {record['started']}: "
                  f"{spec.get('blender') or sys.executable} {BATCH} {' '.join(argv)}\n"
                  .encode())
        log.flush()
        start = log.tell()
        proc = subprocess.Popen(batch_command(argv, spec.get("blender")),
                                stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT,
                                env=env)
        record["batch_pid"] = proc.pid
        resume.start_attempt(out, name, fp, record)
        rc, peak = _wait(proc)
        proc.stdin.close()
    elapsed = time.perf_counter() - t0
    with open(log_path, "rb") as f:
        f.seek(start)
        text = f.read().decode("utf-8", "replace")
    if rc not in (0, EXIT_BAD_INPUT):
        why = f"killed by signal {-rc}" if rc < 0 else f"exit status {rc}"
        resume.end_attempt(out, name, fp, dict(record, status="crashed", returncode=rc,
                                               time_s=elapsed, error=why))
        raise SurveyCrashed(f"survey '{spec['name']}': the batch process ended with {why} "
                            f"after {elapsed:.1f} s on {worker or host}; its messages: "
                            f"{log_path}\n{_error_lines(text)}")
    status = "complete" if rc == 0 else "failed"
    summary = resume.summary(out) if rc == 0 else {}
    error = "" if rc == 0 else _error_lines(text)
    result = {"name": spec["name"], "status": status, "returncode": rc, "time_s": elapsed,
              "peak_rss_MiB": peak,
              "worker": worker, "host": host, "attempt": record["attempt"], "error": error,
              "summary": summary}
    resume.end_attempt(out, name, fp, dict(record, status=status, returncode=rc,
                                           time_s=elapsed, error=error, peak_rss_MiB=peak,
                                           finished=time.strftime("%Y-%m-%dT%H:%M:%S%z")),
                       summary)
    return result

