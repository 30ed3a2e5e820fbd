"""Control points from CSV: id, x, y, z (+ optional accuracy and T_obs columns).

Headers as real surveys write them are recognised, e.g.
``Point ID,Easting (X)(m),Northing (Y)(m),Height (Z)(m),Accuracy (m)``; without a header the
columns are id, x, y, z[, T_obs]. Coordinates in the survey's frame (metres), T_obs in °C.
"""

from __future__ import annotations

import csv
import io

import numpy as np

from ..errors import SurveyError
from ..inputs import read_text


def _col(header, *keys):
    for i, h in enumerate(header):
        hl = h.lower()
        if any(k in hl for k in keys):
            return i
    return None


def read_control(path: str) -> dict[str, dict]:
    """{id: {"xyz": (3,) float64, "accuracy": float | None, "T_obs": float | None}}."""
    text = read_text(path, "the control point file", "Give a CSV with id, x, y, z columns.")
    rows = [r for r in csv.reader(io.StringIO(text, newline=""))
            if r and any(c.strip() for c in r)]
    if not rows:
        raise SurveyError("the control point file is empty.", path,
                          hint="Give a CSV with id, x, y, z columns.")
    head = [c.strip() for c in rows[0]]
    try:
        float(head[1])
        header, body, start = None, rows, 1
    except (ValueError, IndexError):
        header, body, start = head, rows[1:], 2
    if header:
        ix = _col(header, "(x)", "easting", "x (", "x[") or 1
        iy = _col(header, "(y)", "northing", "y (", "y[") or 2
        iz = _col(header, "(z)", "height", "elev", "z (", "z[") or 3
        ia = _col(header, "accuracy")
        it = _col(header, "t_obs", "tobs", "temperature")
    else:
        ix, iy, iz, ia, it = 1, 2, 3, None, (4 if len(rows[0]) > 4 else None)
    out, lines = {}, {}
    for k, r in enumerate(body, start):
        pid = r[0].strip()
        if not pid:
            raise SurveyError("this row has no point id.", path, k,
                              hint="Give every control point an id in the first column.")
        if pid in lines:
            raise SurveyError(f"the point id '{pid}' appears twice (lines {lines[pid]} and "
                              f"{k}).", path, k, hint="Give each control point its own id, or "
                                                      "remove the duplicate row.")
        lines[pid] = k
        try:
            xyz = np.array([float(r[ix]), float(r[iy]), float(r[iz])])
            acc = float(r[ia]) if ia is not None and ia < len(r) and r[ia].strip() else None
            tob = float(r[it]) if it is not None and it < len(r) and r[it].strip() else None
        except (ValueError, IndexError):
            raise SurveyError("this row is not id, x, y, z numbers.", path, k,
                              hint="Fix the row or remove it.") from None
        if not np.all(np.isfinite(xyz)):
            raise SurveyError("this row has NaN or infinite coordinates.", path, k)
        out[pid] = {"xyz": xyz, "accuracy": acc, "T_obs": tob}
    return out
