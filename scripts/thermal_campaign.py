"""Thermal 3D campaign: many surveys of one TOML file, each a thermal_batch.py job, on Dask.

    .venv/bin/python scripts/thermal_campaign.py CAMPAIGN.toml --out DIR [--workers N]
        [--scheduler ADDRESS] [--resume] [--retries K]
    blender -b --python scripts/thermal_campaign.py -- CAMPAIGN.toml --out DIR [...]

The campaign file (docs/campaign.md) is checked whole first: every problem is printed on
stderr, one line each naming the survey and the key, with exit status 2, and nothing runs.
Then every survey runs as one task, the batch on that survey alone (same outputs, under
DIR/<name>/), on a LocalCluster of worker processes (--workers, default sized to the cores
and memory) or on an existing Dask cluster (--scheduler tcp://host:8786). A worker lost
mid-survey: the survey again on another (--retries, default 2); a survey refused for its
input: recorded, the others go on. --resume skips the surveys whose outputs are complete for
the same inputs and options. Progress on stderr; DIR/campaign.json, campaign.csv and
campaign.html summarise. Exit status 0 when every survey is complete, 2 when any failed.
The project's .venv Python (with Dask) runs each survey's batch with its bpy wheel; inside
Blender (Dask borrowed from .venv) the batches run with that Blender.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXIT_FAILED = 2


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number >= 1")
    return n


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number >= 0")
    return n


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="thermal_campaign.py",
        description="Run the surveys of a campaign file (docs/campaign.md) on Dask, each as "
                    "the batch (thermal_batch.py) on that survey alone, writing DIR/<name>/. "
                    "Exit status 2 when the file is bad (nothing runs) or any survey failed.")
    ap.add_argument("campaign", metavar="CAMPAIGN.toml",
                    help="[defaults] + one [[survey]] table per survey; paths relative to it")
    ap.add_argument("--out", required=True,
                    help="output folder: each survey writes DIR/<name>/; the summary "
                         "DIR/campaign.json, .csv, .html")
    ap.add_argument("--workers", type=_positive, metavar="N",
                    help="worker processes of the local cluster, one survey each at a time "
                         "(default: one per core, at most one per survey and per 4 GiB); "
                         "each survey gets cores // N compiled threads")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on an existing Dask cluster (tcp://host:8786) instead of a "
                         "local one; its workers need this checkout and its .venv at the "
                         "same path, and the inputs and DIR on a shared disk")
    ap.add_argument("--resume", action="store_true",
                    help="skip the surveys whose outputs in DIR are complete for the same "
                         "inputs and options; redo the rest")
    ap.add_argument("--retries", type=_count, default=2, metavar="K",
                    help="times a survey whose worker was lost (or whose batch crashed) is "
                         "tried again (default 2); a survey refused for its input is not")
    return ap


def _ensure_dask() -> None:
    """Make Dask importable: inside Blender (which has no Dask) borrow the checkout's .venv,
    as thermal_batch.py does for its dependencies."""
    if importlib.util.find_spec("distributed") is not None:
        return
    venv = os.path.join(ROOT, ".venv", "lib", f"python{sys.version_info[0]}."
                        f"{sys.version_info[1]}", "site-packages")
    if os.path.isdir(venv):
        sys.path.append(venv)              # appended: Blender's own numpy keeps precedence
    if importlib.util.find_spec("distributed") is None:
        raise SystemExit("thermal_campaign: error: Dask (distributed) is not importable. Run "
                         "the README's setup command so that .venv exists, and run this with "
                         ".venv/bin/python.")


def _blender() -> str | None:
    """The Blender executable when this runs inside Blender (`blender -b --python`): the
    surveys' batches then run with it too."""
    bpy = sys.modules.get("bpy")
    return (getattr(bpy.app, "binary_path", "") or None) if bpy is not None else None


def _script_args() -> list[str] | None:
    """Arguments after '--' under `blender -b --python`; None: sys.argv's own."""
    return sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else None


def _say(msg: str) -> None:
    print(f"[thermal3d campaign] {msg}", file=sys.stderr, flush=True)


def _specs(campaign, args, resume):
    """(specs to run, results of the surveys --resume skips)."""
    from addon.campaign.cluster import skipped

    specs, done = [], []
    for s in campaign.surveys:
        fp = resume.fingerprint(s.argv, s.inputs)
        spec = {"name": s.name, "argv": s.argv, "out": s.out, "inputs": s.inputs,
                "fingerprint": fp, "overwrite": False, "threads": None, "blender": _blender()}
        if args.resume and resume.is_complete(s.out, fp):
            done.append(skipped(spec))
            continue
        spec["overwrite"] = bool(args.resume and resume.owned(s.out))
        specs.append(spec)
    return specs, done


def _made(out: str) -> bool:
    """Whether the output folder exists or could be made (else the message is printed)."""
    try:
        os.makedirs(out, exist_ok=True)
        return True
    except OSError as e:
        print(f"thermal_campaign: error: {out}: {e.strerror or e}. Choose an --out folder "
              "you may write.", file=sys.stderr)
        return False


def main(argv=None) -> int:
    args = parser().parse_args(_script_args() if argv is None else argv)
    _ensure_dask()
    sys.path.insert(0, ROOT)
    from addon.campaign import resume, summary
    from addon.campaign.file import CampaignError, load_campaign

    t0 = time.perf_counter()
    try:
        campaign = load_campaign(args.campaign, args.out)
    except CampaignError as e:
        print(f"thermal_campaign: error: {e}", file=sys.stderr)
        return EXIT_FAILED
    specs, done = _specs(campaign, args, resume)
    if done:
        _say(f"--resume: {len(done)} survey(s) already complete, skipped: "
             f"{', '.join(r['name'] for r in done)}")
    from addon.campaign import cluster

    info = {"scheduler": args.scheduler or "local", "retries": args.retries,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    results = {r["name"]: r for r in done}
    if specs:
        client = None
        try:
            if args.scheduler:
                if args.workers:
                    _say("--workers sizes a local cluster: ignored with --scheduler (the "
                         "cluster's workers run the surveys)")
                try:
                    client = cluster.Client(args.scheduler, timeout="10s")
                except (OSError, TimeoutError, ValueError) as e:
                    print(f"thermal_campaign: error: cannot reach the Dask scheduler at "
                          f"{args.scheduler}: {e}. Start it (dask scheduler) and its workers "
                          "(docs/campaign.md), or leave out --scheduler for a local cluster.",
                          file=sys.stderr)
                    return EXIT_FAILED
                n = len(client.scheduler_info(n_workers=-1)["workers"])
                info["cluster"] = f"Dask cluster {args.scheduler}, {n} worker(s) at start"
            else:
                p = cluster.plan(len(specs), args.workers)
                if args.workers and args.workers > p.cores:
                    _say(f"--workers {args.workers} is more than the {p.cores} cores: each "
                         "survey gets 1 thread and the surveys share the cores")
                for s in specs:
                    s["threads"] = p.threads
                client = cluster.local_client(p)
                info["cluster"] = f"local cluster: {p.describe()}"
                info["workers"] = p.workers
                info["threads_per_survey"] = p.threads
            _say(info["cluster"])
            if not _made(campaign.out):
                return EXIT_FAILED
            link = cluster.dashboard_link(client)
            info["dashboard"] = link
            _say(f"dashboard: {link}" if link else "dashboard: none (install bokeh for the "
                 "Dask dashboard)")
            prog = cluster.Progress(len(campaign.surveys), done=len(done))
            for r in cluster.run_surveys(client, specs, retries=args.retries, progress=prog):
                results[r["name"]] = r
        finally:
            if client is not None:
                local = client.cluster
                client.close()
                if local is not None:
                    local.close()
    if not specs and not _made(campaign.out):
        return EXIT_FAILED
    ordered = [results[s.name] for s in campaign.surveys]
    for r in ordered:
        if r["status"] != "complete" and "already exists" in r["error"] and \
                resume.owned(os.path.join(campaign.out, r["name"])):
            r["error"] += (" (outputs of an earlier campaign run: --resume skips the "
                           "complete surveys and redoes the rest)")
    info.update(finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                wall_s=time.perf_counter() - t0)
    doc = summary.write(campaign.out, campaign.path, ordered, info)
    c = doc["counts"]
    _say(f"{c['complete']} of {c['surveys']} surveys complete ({c['skipped']} skipped as "
         f"complete), {c['failed']} failed, {info['wall_s']:.1f} s; summary: "
         f"{os.path.join(campaign.out, 'campaign.html')}")
    for r in ordered:
        if r["status"] != "complete":
            print(f"thermal_campaign: survey '{r['name']}' failed: {r['error']}",
                  file=sys.stderr)
    return EXIT_FAILED if c["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
