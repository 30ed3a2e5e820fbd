"""A campaign's summary: DIR/campaign.json, DIR/campaign.csv and DIR/campaign.html, one row per
survey: status, time, worker, coverage, temperature range, warnings, error, and (HTML) links to
its viewer, report and messages. Each file is written whole (addon.outputs atomic writes).
Temperatures in degC, times in seconds, coverage as a fraction of the atlas' texels (the CSV
and HTML show percent). No bpy, no Dask.
"""

from __future__ import annotations

import csv
import html
import io
import json
import os

from ..outputs import write_text_atomic
from .survey_task import LOG_NAME

FILES = ("campaign.json", "campaign.csv", "campaign.html")
COLUMNS = ("name", "status", "time_s", "worker", "attempts", "coverage_percent",
           "temperature_min_C", "temperature_max_C", "warnings", "error", "peak_rss_MiB")


def row(res: dict) -> dict:
    """One survey's row (COLUMNS) from its result (addon.campaign.survey_task.run_survey)."""
    s = res.get("summary") or {}
    cov = s.get("coverage")
    return {"name": res["name"], "status": _status(res),
            "time_s": None if res.get("time_s") is None else round(res["time_s"], 2),
            "worker": res.get("worker") or res.get("host") or "",
            "attempts": res.get("attempt"),
            "coverage_percent": None if cov is None else round(100 * cov, 2),
            "temperature_min_C": s.get("temperature_min_C"),
            "temperature_max_C": s.get("temperature_max_C"),
            "warnings": "; ".join(s.get("warnings") or []), "error": res.get("error") or "",
            "peak_rss_MiB": res.get("peak_rss_MiB")}


def document(campaign: str, out: str, results: list[dict], info: dict) -> dict:
    """campaign.json's content: ``info`` (scheduler, dashboard, workers, times) and the
    surveys, with the names of the failed ones."""
    surveys = []
    for res in results:
        s = res.get("summary") or {}
        surveys.append({**row(res), "status": "complete" if res.get("skipped") else
                        res["status"], "skipped": bool(res.get("skipped")),
                        "coverage": s.get("coverage"), "folder": res["name"],
                        "outputs": s.get("outputs") or {}, "log": f"{res['name']}/{LOG_NAME}"})
    failed = [r["name"] for r in results if r["status"] != "complete"]
    return {"campaign": campaign, "out": out, **info, "surveys": surveys,
            "counts": {"surveys": len(results), "complete": len(results) - len(failed),
                       "skipped": sum(bool(r.get("skipped")) for r in results),
                       "failed": len(failed)},
            "failed": failed}


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if r[k] is None else r[k] for k in COLUMNS})
    return buf.getvalue()


def _num(v, fmt: str) -> str:
    return "" if v is None else format(v, fmt)


def _html(doc: dict, out: str) -> str:
    esc = html.escape
    rows = []
    for s in doc["surveys"]:
        links = []
        for key, label in (("viewer", "viewer"), ("report_html", "report"),
                           ("report_pdf", "PDF")):
            rel = (s["outputs"] or {}).get(key)
            if rel and os.path.isfile(os.path.join(out, s["folder"], rel)):
                links.append(f'<a href="{esc(s["folder"])}/{esc(rel)}">{label}</a>')
        links.append(f'<a href="{esc(s["log"])}">messages</a>')
        cls = "ok" if s["status"] == "complete" else "bad"
        rows.append(
            f'<tr class="{cls}"><td>{esc(s["name"])}</td><td>{esc(_status(s))}</td>'
            f'<td>{_num(s["time_s"], ".1f")}</td><td>{esc(str(s["worker"] or ""))}</td>'
            f'<td>{_num(s["coverage_percent"], ".1f")}</td>'
            f'<td>{_num(s["temperature_min_C"], ".2f")}</td>'
            f'<td>{_num(s["temperature_max_C"], ".2f")}</td>'
            f'<td>{esc(s["warnings"])}</td><td>{esc(s["error"])}</td>'
            f'<td>{" · ".join(links)}</td></tr>')
    c = doc["counts"]
    head = ("<tr><th>survey</th><th>status</th><th>time (s)</th><th>worker</th>"
            "<th>coverage (%)</th><th>T min (°C)</th><th>T max (°C)</th><th>warnings</th>"
            "<th>error</th><th>outputs</th></tr>")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Thermal 3D campaign</title>
<style>body{{font:14px sans-serif;margin:2em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:left;vertical-align:top}}
tr.bad td{{background:#fde8e8}}td:nth-child(3),td:nth-child(5),td:nth-child(6),
td:nth-child(7){{text-align:right}}</style></head><body>
<h1>Thermal 3D campaign</h1>
<p>{esc(doc["campaign"])}: {c["surveys"]} surveys, {c["complete"]} complete ({c["skipped"]}
already complete and skipped), {c["failed"]} failed. {esc(doc.get("cluster", ""))};
wall time {_num(doc.get("wall_s"), ".1f")} s; finished {esc(doc.get("finished", ""))}.
T min and max: the range of each survey's texture T (apparent temperature, before any
emissivity correction) over the texels seen.</p>
<table>{head}
{chr(10).join(rows)}
</table></body></html>
"""


def _status(res: dict) -> str:
    """A survey's status as the CSV and the page show it."""
    return "skipped (complete)" if res.get("skipped") else res["status"]


def write(out: str, campaign: str, results: list[dict], info: dict) -> dict:
    """campaign.json, .csv and .html in ``out``; returns campaign.json's content."""
    doc = document(campaign, out, results, info)
    write_text_atomic(os.path.join(out, "campaign.json"),
                      json.dumps(doc, indent=1, allow_nan=False) + "\n")
    write_text_atomic(os.path.join(out, "campaign.csv"), _csv([row(r) for r in results]))
    write_text_atomic(os.path.join(out, "campaign.html"), _html(doc, out))
    return doc
