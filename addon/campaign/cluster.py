"""Running a campaign's surveys on Dask (``dask.distributed``): one task per survey, on a
LocalCluster of worker processes or on an existing cluster, with retries of lost workers.

Sizing (``plan``): a survey's batch uses compiled threads (addon.compute.parallel); W worker
processes each running one survey with T threads use W x T cores. By default W = the number of
cores, at most one per survey and at most the memory / MEMORY_PER_JOB, and T = cores // W
(at least 1), so W x T <= cores. ``--workers N`` sets W; T follows.

Faults: a task whose worker dies (SIGKILL, out of memory, a machine lost) or whose batch
process crashes is submitted again, up to ``retries`` more times, and runs on whichever worker
is free (a LocalCluster's nanny starts a new worker process for the dead one). A survey that
fails on its input (the batch's exit status 2) is not retried. On a LocalCluster the
scheduler's own retries of lost workers are off (``distributed.scheduler.allowed-failures``
0), so ``retries`` counts every attempt; an existing cluster's scheduler may retry a lost
worker's task itself first (its own allowed-failures, default 3).

Dask is imported here at the top: this module is used by scripts/thermal_campaign.py only,
never inside Blender. No bpy.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
import urllib.request
from dataclasses import dataclass

import dask
import psutil
from distributed import Client, LocalCluster, as_completed, get_client, get_worker
from distributed.client import FutureCancelledError
from distributed.scheduler import KilledWorker

from ..outputs import SET_NAMES
from . import resume
from .survey_task import SurveyCrashed, run_survey

#: Memory one survey's batch may need (bytes): measured peaks (bench/bench_campaign.py) are
#: 0.53 GiB for the demo and 3.9 GiB for a building of 200 images, 1.08 M triangles and a
#: 4096² atlas.
MEMORY_PER_JOB = 4 * 2 ** 30


@dataclass
class Plan:
    """How a LocalCluster is sized: ``workers`` processes, each running one survey at a time
    with ``threads`` compiled threads; ``cores`` and ``memory`` (bytes) it was sized for."""
    workers: int
    threads: int
    cores: int
    memory: int

    def describe(self) -> str:
        return (f"{self.workers} worker process(es) x {self.threads} thread(s) per survey on "
                f"{self.cores} core(s), {self.memory / 2 ** 30:.0f} GiB")


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                      # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def plan(n_surveys: int, workers: int | None = None, cores: int | None = None,
         memory: int | None = None) -> Plan:
    """The LocalCluster for ``n_surveys`` surveys (see module): ``workers`` if given, else
    min(cores, n_surveys, memory // MEMORY_PER_JOB), at least 1; threads = cores // workers,
    at least 1."""
    cores = available_cores() if cores is None else max(1, int(cores))
    memory = psutil.virtual_memory().total if memory is None else int(memory)
    if workers is None:
        workers = min(cores, max(1, n_surveys), max(1, memory // MEMORY_PER_JOB))
    workers = max(1, int(workers))
    return Plan(workers, max(1, cores // workers), cores, memory)


def local_client(p: Plan, dashboard: bool = True) -> Client:
    """A Client of a new LocalCluster of ``p.workers`` processes with one task thread each;
    the dashboard (when bokeh is installed) on a free port."""
    with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                          "distributed.worker.daemon": False}):
        has_bokeh = importlib.util.find_spec("bokeh") is not None
        cluster = LocalCluster(n_workers=p.workers, threads_per_worker=1, processes=True,
                               memory_limit=0, host="127.0.0.1",
                               dashboard_address=":0" if dashboard and has_bokeh else None)
    return Client(cluster)


def dashboard_link(client: Client) -> str | None:
    """The Dask dashboard's address, None when the cluster has none that answers (the
    scheduler serves it only with bokeh installed)."""
    try:
        if "dashboard" not in (client.scheduler_info().get("services") or {}):
            return None
        link = client.dashboard_link
        with urllib.request.urlopen(link, timeout=3) as r:
            return link if r.status == 200 else None
    except Exception:                          # noqa: BLE001 - no dashboard is no error
        return None


def threads_here(threads: int | None) -> int:
    """Compiled threads for a survey on this worker: ``threads`` (a LocalCluster's plan),
    else THERMAL3D_JOB_THREADS, else this host's cores over its Dask worker processes."""
    if threads:
        return int(threads)
    env = os.environ.get("THERMAL3D_JOB_THREADS")
    if env and env.isdigit() and int(env) > 0:
        return int(env)
    w = get_worker()
    try:
        here = [i for i in get_client().scheduler_info(n_workers=-1)["workers"].values()
                if i.get("host") == w.ip]
    except Exception:                          # noqa: BLE001 - fall back to one per core
        here = []
    return max(1, available_cores() // max(1, len(here)))


def survey_task(spec: dict) -> dict:
    """The Dask task of one survey: addon.campaign.survey_task.run_survey on this worker."""
    spec = dict(spec, threads=threads_here(spec.get("threads")))
    return run_survey(spec, worker=get_worker().address)


class Progress:
    """A bar over the surveys on ``stream`` (stderr): redrawn in place on a terminal, one
    line per change elsewhere (a log file)."""

    def __init__(self, total: int, stream=None, width: int = 30, done: int = 0):
        self.total, self.width, self.before = total, width, done
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()

    def line(self, done: int, failed: int, pending: int) -> str:
        n = max(1, self.total)
        done += self.before
        fill = int(round(self.width * done / n))
        t = int(time.perf_counter() - self.t0)
        return (f"[{'#' * fill}{'.' * (self.width - fill)}] {done}/{self.total} surveys "
                f"done, {failed} failed, {pending} to go, {t // 60:02d}:{t % 60:02d}")

    def update(self, done: int, failed: int, pending: int) -> None:
        text = self.line(done, failed, pending)
        if self.tty:
            self.stream.write("\r" + text)
            if done + self.before >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        self.stream.write(("\r\x1b[K" if self.tty else "") + text + "\n")
        self.stream.flush()


def _failed(name: str, error: str, attempts: int) -> dict:
    """The result of a survey whose task did not return one (``error``: why)."""
    return {"name": name, "status": "failed", "returncode": None, "time_s": None,
            "worker": "", "host": "", "attempt": attempts, "summary": {}, "error": error}


def run_surveys(client: Client, specs: list[dict], retries: int = 2,
                progress: Progress | None = None) -> list[dict]:
    """Run every spec (addon.campaign.survey_task.run_survey's) as one task; the results in
    the order of ``specs``. A lost worker or crashed batch: the survey again, up to
    ``retries`` more times (see module)."""
    results: dict[str, dict] = {}
    attempts = {s["name"]: 0 for s in specs}
    by_name = {s["name"]: s for s in specs}
    # a retry may replace what a killed attempt left only if the folder held none of the
    # batch's outputs before (else they are the user's, or --resume decided)
    clean = {s["name"]: not any(os.path.lexists(os.path.join(s["out"], n)) for n in SET_NAMES)
             for s in specs}

    def submit(name):
        attempts[name] += 1
        spec = dict(by_name[name], attempt=attempts[name])
        if attempts[name] > 1 and clean[name]:
            spec["overwrite"] = True
        fut = client.submit(survey_task, spec, pure=False,
                            key=f"survey-{name}-{attempts[name]}-{time.time_ns()}")
        futures[fut] = name
        return fut

    futures: dict = {}
    queue = as_completed([submit(s["name"]) for s in specs])
    failed = 0
    if progress:
        progress.update(0, 0, len(specs))
    for fut in queue:
        name = futures.pop(fut)
        try:
            res = fut.result()
        except (KilledWorker, SurveyCrashed, FutureCancelledError, OSError) as e:
            why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            if isinstance(e, KilledWorker):
                why = "its worker died (killed, out of memory or lost)"
            if attempts[name] <= retries:
                if progress:
                    progress.message(f"survey '{name}': attempt {attempts[name]} failed: "
                                     f"{why}; trying again")
                queue.add(submit(name))
                continue
            res = _failed(name, f"lost {attempts[name]} time(s), not retried again: {why}",
                          attempts[name])
        except Exception as e:                 # noqa: BLE001 - one survey's, the rest go on
            why = f"the campaign's task failed: {type(e).__name__}: {e}"
            if "deserializ" in str(e):
                why += (" Start the scheduler and the workers with this checkout on their "
                        "PYTHONPATH (docs/campaign.md, 'On an existing cluster').")
            res = _failed(name, why, attempts[name])
        results[name] = res
        failed += res["status"] != "complete"
        if progress:
            progress.message(_one_line(res))
            progress.update(len(results), failed, len(futures))
    return [results[s["name"]] for s in specs]


def _one_line(res: dict) -> str:
    s = res.get("summary") or {}
    if res["status"] != "complete":
        return f"survey '{res['name']}': FAILED: {res['error'].splitlines()[0]}"
    fig = ""
    if s.get("coverage") is not None:
        fig = (f" (coverage {100 * s['coverage']:.1f} %, {s['temperature_min_C']:.2f} .. "
               f"{s['temperature_max_C']:.2f} degC)")
    return (f"survey '{res['name']}': complete in {res['time_s']:.1f} s on "
            f"{res['worker'] or res['host']}{fig}")


def skipped(spec: dict) -> dict:
    """The result of a survey --resume skips: its record's complete run."""
    done = resume.completed(spec["out"]) or {}
    return {"name": spec["name"], "status": "complete", "skipped": True, "returncode": 0,
            "time_s": done.get("time_s"), "peak_rss_MiB": done.get("peak_rss_MiB"),
            "worker": done.get("worker") or "",
            "host": done.get("host") or "", "attempt": done.get("attempt"), "error": "",
            "summary": done.get("summary") or {}}
