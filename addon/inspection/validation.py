"""Radiometric validation against control points, as in the Thermitage validation. No bpy.

For every control point X (survey frame, metres) with an observed temperature T_obs (°C,
e.g. an infrared thermometer reading on a marker):

* **Surface**: the closest point X_s of the mesh (exact point-triangle distance), its face
  and that face's unit normal n (winding-defined, outward for a consistently wound mesh).
  A point farther than ``max_mesh_distance`` from the mesh is reported as "off mesh" and
  gets no T_2D / T_3D.
* **T_2D** (the image value): X is projected into every view with the full lens model
  (pixels in the COLMAP convention: pixel (column j, row i) has its centre at
  (j + 0.5, i + 0.5)). A view sees X when the direction to its camera C makes an angle
  θ < ``max_angle`` with n (θ >= 90°: back-facing), X lies inside the image at least
  ``border_margin`` px from its border, the ray from C towards X (Embree) first hits the
  mesh no nearer than ``|X - C| - tol`` with
  ``tol = depth_tol + depth_tol_rel·|X - C| + d_mesh / max(cos θ, 0.1)`` (d_mesh = distance
  of X to the mesh), and the sample is finite. Of those views the one with the smallest θ
  (the most perpendicular; ties: the nearest) gives T_2D = the bilinear sample of its °C
  image at X's pixel (``sample_bilinear``: all four pixels must be finite, as in
  addon.texturing.projection), with the image, pixel (u, v), distance |X - C| (m) and θ (degrees).
* **T_3D** (the model value): X_s's barycentric coordinates in its face interpolate the atlas UVs
  (glTF: v down), ``(u·W, v·H)`` are texel coordinates with texel (j, i) centred at (j + 0.5, i +
  0.5) (rows top-down, as addon.texturing.atlas), and T_3D is the bilinear sample of the temperature
  texture there (what a renderer shows; chart gutters are filled by
  addon.texturing.atlas.gutter_fill); where a bilinear neighbour is NaN the texel under X_s is used;
  NaN when that is NaN too ("texel not covered").
* **Residuals** (°C): dT_2D_obs = T_2D - T_obs, dT_3D_obs = T_3D - T_obs,
  dT_3D_2D = T_3D - T_2D.

Statistics for each pair (x = reference, y = other; ``pair_stats``), over the points where
both are finite: n, bias = mean(y - x), RMSE = sqrt(mean((y - x)²)), SD = sample standard
deviation of y - x, MAE, max |y - x|, Pearson r, R² = r² (the coefficient of determination
of the least-squares line y = a + b·x, which is what Thermitage reports; it ignores a
constant offset, see bias), slope b and intercept a. r, R² are NaN when x or y does not vary;
with n = 2 points R² is 1 by construction.

Outputs (``write_report``): validation.json, validation.csv, validation.png (scatter plots
drawn with cv2) and validation.html (self-contained, the PNG embedded as base64).
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
import os
import re
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from ..delivery import pointcloud as _pointcloud
from ..display.colorbar import format_label, nice_ticks, put_text, text_size, tick_step
from ..errors import SurveyError
from ..formats.png import encode_png, rgb_of_bgr
from ..inputs import read_text
from ..outputs import OVERWRITE_HINT, check_new, jsonable, write_bytes_atomic
from ..raycast import RayCaster

__all__ = ["ValidationParams", "ValidationResult", "read_observations", "merge_observations",
           "closest_points", "sample_bilinear", "validate", "pair_stats", "statistics",
           "scatter_image", "scatter_png", "refuse_existing", "write_report",
           "OVERWRITE_HINT", "PAIRS", "REASONS", "FILES"]

#: (reference x, other y) pairs, as in the Thermitage validation
PAIRS = (("T_obs", "T_2D"), ("T_obs", "T_3D"), ("T_2D", "T_3D"))
RESIDUALS = {"dT_2D_obs": ("T_obs", "T_2D"), "dT_3D_obs": ("T_obs", "T_3D"),
             "dT_3D_2D": ("T_2D", "T_3D")}
#: why a view does not give T_2D for a point, in the order the tests are made
REASONS = ("no image", "back-facing", "angle", "outside image", "image border", "occluded",
           "masked pixel")
FILES = ("validation.json", "validation.csv", "validation.png", "validation.html")


def pair_key(x: str, y: str) -> str:
    return f"{y} vs {x}"


@dataclass
class ValidationParams:
    """Settings (metres, pixels, degrees)."""

    max_mesh_distance: float = 0.05   # m; farther from the mesh: "off mesh"
    max_angle: float = 90.0           # deg between the normal and the direction to the camera
    border_margin: float = 2.0        # px from the image border
    depth_tol: float = 0.02           # m, occlusion test (see the module docstring)
    depth_tol_rel: float = 0.002      # of the camera distance

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class ValidationResult:
    """``points``: one dict per control point (see ``validate``); ``stats``: {pair_key:
    pair_stats dict}; ``params``: the ValidationParams used, as a dict."""

    points: list
    stats: dict
    params: dict
    summary: dict = field(default_factory=dict)


# ============================================================================ observations

def _norm_header(h: str) -> str:
    """'T_obs (degC)' -> 't_obs', 'Point ID' -> 'point id'."""
    return re.sub(r"\s*[\(\[].*?[\)\]]", "", h).strip().lower()


def read_observations(path: str) -> dict[str, dict]:
    """A CSV of per-point temperatures keyed by its first column (id): {id: {"T_obs": °C,
    ... every other numeric column under its header without units, e.g. "T_2D", "T_3D"},
    "_line": line number}. Headers are recognised like ``Point ID,T_obs (degC),T_2D (degC)``;
    a column whose header contains t_obs / tobs / observed / measured is "T_obs". Empty
    cells are NaN."""
    text = read_text(path, "the temperature observation file",
                     "Give a CSV with id and T_obs columns.")
    rows = [r for r in csv.reader(io.StringIO(text, newline=""))
            if r and any(c.strip() for c in r)]
    hint = "Give a CSV with a header row: id, T_obs (degC)[, more columns]."
    if len(rows) < 2:
        raise SurveyError("the observation file has no header and data rows.", path, hint=hint)
    names = []
    for h in rows[0][1:]:
        n = _norm_header(h)
        if any(k in n for k in ("t_obs", "tobs", "observed", "measured")):
            names.append("T_obs")
        else:
            m = re.fullmatch(r"t[ _]?(2d|3d)", n)
            names.append(f"T_{m.group(1).upper()}" if m else h.strip())
    if "T_obs" not in names:
        raise SurveyError(f"no T_obs column among {rows[0][1:]}.", path, 1, hint=hint)
    out = {}
    for line, r in enumerate(rows[1:], 2):
        pid = r[0].strip()
        if pid in out:
            raise SurveyError(f"the point id '{pid}' appears twice.", path, line,
                              hint="Give each observation its own id.")
        entry = {"_line": line}
        for name, cell in zip(names, r[1:]):
            c = cell.strip()
            try:
                entry[name] = float(c) if c else math.nan
            except ValueError:
                if name == "T_obs":
                    raise SurveyError(f"T_obs '{c}' is not a number.", path, line,
                                      hint="Write temperatures in °C as plain numbers.") \
                        from None
        out[pid] = entry
    return out


_SEPARATORS = "_- "


def _match_control(oid: str, control) -> tuple[list, bool]:
    """Control ids that the observation id ``oid`` names (``merge_observations``): the
    exact id, else the ids equal to it but for case, else the longest control id that is a
    prefix of it (case-insensitively) ending on a separator ('_', '-', ' '); among ids equal
    but for case the one written as in ``oid`` wins. Returns (candidates, prefix) where
    more than one candidate is an ambiguity."""
    if oid in control:
        return [oid], False
    low = oid.lower()
    best, n = [], -1
    for k in control:
        kl = k.lower()
        if len(kl) >= n and low.startswith(kl) and (len(kl) == len(low)
                                                    or low[len(kl)] in _SEPARATORS):
            best, n = ([k] if len(kl) > n else best + [k]), len(kl)
    if len(best) > 1:
        same = [k for k in best if oid.startswith(k)]
        best = same if len(same) == 1 else best
    return best, n < len(low)


def merge_observations(control: dict, path: str) -> dict:
    """Control points (``addon.cameras.control.read_control``) with T_obs (and the file's other
    numeric columns, under "observed") from a second CSV keyed by id (``read_observations``).

    Ids match exactly, else case-insensitively, else by the longest control id that is a
    prefix of the observation id followed by '_', '-' or a space ("P4_rubber" -> "P4",
    "GCP_1_brick" -> "GCP_1" rather than "GCP"; also case-insensitive). Where control ids
    differ only in case, the one written as in the observation id is taken. The
    observation id is kept as "obs_id". SurveyError (file and line) for an id that matches
    no control point, matches several (ambiguous) or a control point matched twice. Returns
    a new dict; unmatched control points keep theirs.
    """
    obs = read_observations(path)
    out = {k: dict(v) for k, v in control.items()}
    taken = {}
    for oid, entry in obs.items():
        cand, prefix = _match_control(oid, control)
        if not cand:
            raise SurveyError(f"the observation '{oid}' matches no control point id "
                              f"({', '.join(list(control)[:12])}).", path, entry["_line"],
                              hint="Use the ids of the coordinates file, or ids that start "
                                   "with them followed by '_', '-' or a space (P4_rubber "
                                   "for P4).")
        if len(cand) > 1:
            how = "starts with" if prefix else "equals"
            raise SurveyError(f"the observation '{oid}' is ambiguous: it {how} the control "
                              f"point ids {', '.join(repr(k) for k in cand)} but for case.",
                              path, entry["_line"],
                              hint="Write the observation id with the exact case of its "
                                   "control point id.")
        key = cand[0]
        if key in taken:
            raise SurveyError(f"the observations '{taken[key]}' and '{oid}' both match the "
                              f"control point '{key}'.", path, entry["_line"],
                              hint="Give each observation the id of its own control point.")
        taken[key] = oid
        out[key]["T_obs"] = entry.get("T_obs", math.nan)
        out[key]["obs_id"] = oid
        out[key]["observed"] = {k: v for k, v in entry.items() if k not in ("_line", "T_obs")}
    return out


# ============================================================================ geometry

def closest_points(V: np.ndarray, F: np.ndarray, P: np.ndarray):
    """Closest mesh points to points P (N, 3): (points (N, 3), face (N,) int64, barycentric
    (N, 3) in that face, distance (N,) metres). Exact: ``addon.delivery.pointcloud.closest_points``
    (grid-accelerated), with its barycentrics (b1, b2) as (1 - b1 - b2, b1, b2)."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    P = np.asarray(P, np.float64).reshape(-1, 3)
    face, b12, dist = _pointcloud.closest_points(V, F, P)
    bary = np.column_stack([1.0 - b12.sum(axis=1), b12])
    found = face >= 0
    bary[~found] = np.nan
    pts = np.full((len(P), 3), np.nan)
    if found.any():
        t = V[F[face[found]]]
        pts[found] = (t[:, 0] + b12[found, :1] * (t[:, 1] - t[:, 0])
                      + b12[found, 1:] * (t[:, 2] - t[:, 0]))
    return pts, face, bary, dist


def _face_normals(V, F):
    t = np.asarray(V, np.float64)[np.asarray(F, np.int64)]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(ln > 0, ln, 1.0)


def sample_bilinear(img: np.ndarray, u, v, fallback_nearest: bool = False) -> np.ndarray:
    """Bilinear samples of img (H, W) at pixel / texel coordinates (u right, v down) whose
    cell (column j, row i) has its centre at (j + 0.5, i + 0.5) (COLMAP pixels, atlas
    texels). NaN where one of the four cells is NaN or outside; with ``fallback_nearest``
    the cell containing (u, v) is used there instead (NaN if it is NaN or outside)."""
    img = np.asarray(img, np.float64)
    H, W = img.shape
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    ok_uv = np.isfinite(u) & np.isfinite(v)
    x, y = np.where(ok_uv, u, -10.0) - 0.5, np.where(ok_uv, v, -10.0) - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    inside = (x0 >= 0) & (y0 >= 0) & (x0 + 1 < W) & (y0 + 1 < H)
    xa, ya = np.clip(x0, 0, max(W - 2, 0)), np.clip(y0, 0, max(H - 2, 0))
    xb, yb = np.minimum(xa + 1, W - 1), np.minimum(ya + 1, H - 1)
    out = (img[ya, xa] * (1 - fx) * (1 - fy) + img[ya, xb] * fx * (1 - fy)
           + img[yb, xa] * (1 - fx) * fy + img[yb, xb] * fx * fy)
    out = np.where(inside, out, np.nan)
    if fallback_nearest:
        j, i = np.floor(x + 0.5).astype(np.int64), np.floor(y + 0.5).astype(np.int64)
        cell = (j >= 0) & (i >= 0) & (j < W) & (i < H)
        near = np.where(cell, img[np.clip(i, 0, H - 1), np.clip(j, 0, W - 1)], np.nan)
        out = np.where(np.isfinite(out), out, near)
    return out


def _image_for(images, k, view):
    if isinstance(images, dict):
        img = images.get(view.name, images.get(view.key))
    else:
        img = images[k]
    if img is None:
        return None
    img = np.asarray(img)
    if img.shape != (view.camera.height, view.camera.width):
        raise ValueError(f"image of view '{view.key}' is {img.shape}, the camera is "
                         f"{view.camera.height} x {view.camera.width} (H x W)")
    return img


def _nan_if_none(v):
    return math.nan if v is None else float(v)


# ============================================================================ validation

def validate(points: dict, network, images, V: np.ndarray, F: np.ndarray, atlas=None,
             texture: np.ndarray | None = None, params: ValidationParams | None = None,
             caster=None) -> ValidationResult:
    """T_2D, T_3D and residuals per control point, and statistics (module docstring).

    ``points``: {id: {"xyz": (3,) m, "T_obs": °C or None, ...}} (``read_control``,
    ``merge_observations``). ``network``: CameraNetwork (or any object with ``views``).
    ``images``: (H, W) °C arrays (NaN = unusable), a list aligned with ``network.views``
    (None for a view without image) or a dict keyed by view name or key. ``V``, ``F``: the
    mesh (survey frame, metres) the atlas was made from (same face order). ``atlas``
    (addon.texturing.atlas.Atlas) and ``texture`` ((atlas.height, atlas.width) °C, rows top-down):
    optional; without them T_3D is NaN ("no texture"). ``caster``: a RayCaster of (V, F)
    to reuse.

    Each point's dict: id, obs_id (the observation id T_obs came from,
    ``merge_observations``; None when it was not merged), observed (that file's other
    numeric columns, {} if none), xyz, T_obs, mesh_distance_m, face, surface_xyz, normal, T_2D,
    view (key), image (name), u, v (px), distance_m, angle_deg, n_views, views (every view
    that sees it: view, u, v, distance_m, angle_deg, T), rejected ({reason: [view keys]}),
    T_3D, uv (glTF), texel (x, y texel coordinates), dT_2D_obs, dT_3D_obs, dT_3D_2D,
    status ("ok" when T_obs, T_2D and T_3D are all known, else "off mesh", "not seen" or
    "incomplete") and reason (text, "" when ok).
    """
    p = params or ValidationParams()
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    views = list(network.views)
    _check_inputs(len(F), atlas, texture, images, len(views))
    if caster is None:
        caster = RayCaster(V, F)
    ids = list(points)
    X = np.array([np.asarray(points[i]["xyz"], np.float64) for i in ids]).reshape(-1, 3)
    Xs, face, bary, dmesh = closest_points(V, F, X) if len(ids) else (
        np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))
    surface = _Surface(X, Xs, face, _face_normals(V, F)[np.maximum(face, 0)], dmesh,
                       dmesh <= p.max_mesh_distance)
    seen, rejected = _sightings(surface, views, images, caster, p)
    T3, uvs = _texture_values(surface, bary, atlas, texture)
    rows = []
    for i, pid in enumerate(ids):
        row = _point_row(points[pid], pid, i, surface, seen[i], rejected[i], (T3[i], uvs[i]),
                         atlas)
        _set_status(row, bool(surface.on[i]), atlas is not None and texture is not None, p)
        rows.append(row)
    summary = {"points": len(rows), **{s: sum(r["status"] == s for r in rows)
                                       for s in ("ok", "incomplete", "not seen", "off mesh")}}
    return ValidationResult(rows, statistics(rows), p.as_dict(), summary)


#: The control points on the mesh: given xyz (n, 3), closest surface points (n, 3), their
#: faces (n,), face normals (n, 3), distances to the mesh (n,) m, and within
#: max_mesh_distance (n,) bool.
_Surface = namedtuple("_Surface", "X Xs face normal dmesh on")


def _check_inputs(n_faces, atlas, texture, images, n_views) -> None:
    """validate's argument checks: the atlas made from this mesh, the texture its size, one
    image per view."""
    if atlas is not None and len(atlas.faces) != n_faces:
        raise ValueError(f"the atlas has {len(atlas.faces)} faces, the mesh {n_faces}: give "
                         "the mesh the atlas was made from")
    if texture is not None and atlas is not None and \
            np.shape(texture)[:2] != (atlas.height, atlas.width):
        raise ValueError(f"texture {np.shape(texture)} does not match the atlas "
                         f"{atlas.height} x {atlas.width}")
    if not isinstance(images, dict) and len(images) != n_views:
        raise ValueError(f"{len(images)} images for {n_views} views: give one per view "
                         "(None where there is none) or a dict keyed by view name")


def _sightings(surface, views, images, caster, p):
    """Per point: the views that see it ([{view, image, u, v, distance_m, angle_deg, T}])
    and the others by reason ({reason: [view keys]}); points off the mesh are in none."""
    n = len(surface.X)
    seen = [[] for _ in range(n)]
    rejected = [{r: [] for r in REASONS} for _ in range(n)]
    idx_on = np.flatnonzero(surface.on)
    if len(idx_on) == 0:
        return seen, rejected
    cos_max = math.cos(math.radians(p.max_angle))
    Xi = surface.X[idx_on]
    for k, view in enumerate(views):
        img = _image_for(images, k, view)
        if img is None:
            for i in idx_on:
                rejected[i]["no image"].append(view.key)
            continue
        d = view.center - Xi
        dist = np.linalg.norm(d, axis=1)
        cos = np.einsum("ij,ij->i", d, surface.normal[idx_on]) / np.maximum(dist, 1e-12)
        px, depth = view.project(Xi)
        u, v = px[:, 0], px[:, 1]
        W, H = view.camera.width, view.camera.height
        with np.errstate(invalid="ignore"):
            inside = np.isfinite(u) & np.isfinite(v) & (depth > 0) & (u >= 0) & (v >= 0) \
                & (u < W) & (v < H)
            border = np.minimum(np.minimum(u, W - u), np.minimum(v, H - v)) >= p.border_margin
        t_hit = caster.intersect(view.center[None, :], -d / dist[:, None])[0]
        tol = (p.depth_tol + p.depth_tol_rel * dist
               + surface.dmesh[idx_on] / np.maximum(cos, 0.1))
        visible = t_hit >= dist - tol
        T = sample_bilinear(img, np.where(inside, u, np.nan), np.where(inside, v, np.nan))
        for n, i in enumerate(idx_on):
            reason = ("back-facing" if cos[n] <= 0 else "angle" if cos[n] <= cos_max
                      else "outside image" if not inside[n] else "image border"
                      if not border[n] else "occluded" if not visible[n] else "masked pixel"
                      if not np.isfinite(T[n]) else None)
            if reason:
                rejected[i][reason].append(view.key)
                continue
            seen[i].append({"view": view.key, "image": view.name, "u": float(u[n]),
                            "v": float(v[n]), "distance_m": float(dist[n]),
                            "angle_deg": math.degrees(math.acos(min(cos[n], 1.0))),
                            "T": float(T[n])})
    return seen, rejected


def _texture_values(surface, bary, atlas, texture):
    """T_3D (n,) °C (bilinear in the texture at the closest surface point) and the glTF uv
    (n, 2) of the points on the mesh; NaN elsewhere or without atlas and texture."""
    n = len(surface.X)
    T3 = np.full(n, np.nan)
    uvs = np.full((n, 2), np.nan)
    idx_on = np.flatnonzero(surface.on)
    if atlas is not None and texture is not None and len(idx_on):
        tex = np.asarray(texture, np.float64)
        uv = np.einsum("ij,ijk->ik", bary[idx_on],
                       atlas.uv[atlas.faces[surface.face[idx_on]]])
        uvs[idx_on] = uv
        x, y = uv[:, 0] * atlas.width, uv[:, 1] * atlas.height
        T3[idx_on] = sample_bilinear(tex, x, y, fallback_nearest=True)
    return T3, uvs


def _point_row(pt, pid, i, surface, seen, rejected, t3_uv, atlas) -> dict:
    """Point i's row (validate's docstring) but its status and reason: T_2D from the view
    that sees it most squarely (then nearest), the residuals."""
    T3, uv = t3_uv
    best = min(seen, key=lambda s: (s["angle_deg"], s["distance_m"])) if seen else None
    row = {"id": pid, "obs_id": pt.get("obs_id"),
           "observed": dict(pt.get("observed") or {}), "xyz": surface.X[i].tolist(),
           "T_obs": _nan_if_none(pt.get("T_obs")),
           "mesh_distance_m": float(surface.dmesh[i]), "face": int(surface.face[i]),
           "surface_xyz": surface.Xs[i].tolist(), "normal": surface.normal[i].tolist(),
           "T_2D": best["T"] if best else math.nan,
           "view": best["view"] if best else None, "image": best["image"] if best else None,
           "u": best["u"] if best else math.nan, "v": best["v"] if best else math.nan,
           "distance_m": best["distance_m"] if best else math.nan,
           "angle_deg": best["angle_deg"] if best else math.nan,
           "n_views": len(seen), "views": seen,
           "rejected": {r: v for r, v in rejected.items() if v},
           "T_3D": float(T3), "uv": uv.tolist(),
           "texel": (uv * ((atlas.width, atlas.height) if atlas is not None
                           else (np.nan, np.nan))).tolist()}
    for name, (a, b) in RESIDUALS.items():
        row[name] = row[b] - row[a]
    return row


def _set_status(row: dict, on: bool, textured: bool, p) -> None:
    """row["status"] ("ok", "off mesh", "not seen", "incomplete") and row["reason"]."""
    why = []
    if not on:
        why.append(f"off mesh: {row['mesh_distance_m']:.3f} m from the surface "
                   f"(> {p.max_mesh_distance} m)")
    else:
        if row["view"] is None:
            rej = ", ".join(f"{r}: {len(v)}" for r, v in row["rejected"].items())
            why.append(f"not seen by any view ({rej or 'no views'})")
        if not textured:
            why.append("no texture")
        elif not np.isfinite(row["T_3D"]):
            why.append("texel not covered")
    if not np.isfinite(row["T_obs"]):
        why.append("no T_obs")
    row["status"] = ("ok" if not why else "off mesh" if not on else
                     "not seen" if row["view"] is None else "incomplete")
    row["reason"] = "; ".join(why)


# ============================================================================ statistics

def pair_stats(x, y) -> dict:
    """Agreement of y with the reference x (°C arrays; pairs with a NaN are left out).

    n; bias = mean(y - x); rmse = sqrt(mean((y - x)²)); sd = std(y - x, ddof=1) (NaN for
    n < 2); mae = mean|y - x|; max_abs = max|y - x|; r = Pearson correlation; r2 = r², the
    coefficient of determination 1 - SS_res/SS_tot of the least-squares line y = intercept +
    slope·x (Thermitage's R²); r, r2 NaN when x or y is constant, slope/intercept NaN when x
    is. Every value is a float (NaN when undefined, e.g. n = 0); n = 2 gives r2 = 1.
    """
    x = np.asarray(x, np.float64).ravel()
    y = np.asarray(y, np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = len(x)
    nan = math.nan
    out = {"n": n, "bias": nan, "rmse": nan, "sd": nan, "mae": nan, "max_abs": nan,
           "r": nan, "r2": nan, "slope": nan, "intercept": nan}
    if n == 0:
        return out
    d = y - x
    out.update(bias=float(d.mean()), rmse=float(np.sqrt(np.mean(d * d))),
               mae=float(np.abs(d).mean()), max_abs=float(np.abs(d).max()))
    if n >= 2:
        out["sd"] = float(d.std(ddof=1))
        xc, yc = x - x.mean(), y - y.mean()
        sxx, syy, sxy = float(xc @ xc), float(yc @ yc), float(xc @ yc)
        scale = max(float(np.abs(x).max()), float(np.abs(y).max()), 1.0) ** 2 * n * 1e-24
        if sxx > scale:
            out["slope"] = sxy / sxx
            out["intercept"] = float(y.mean() - out["slope"] * x.mean())
            if syy > scale:
                out["r"] = float(np.clip(sxy / math.sqrt(sxx * syy), -1.0, 1.0))
                out["r2"] = out["r"] ** 2
    return out


def statistics(rows: list) -> dict:
    """{pair_key(x, y): {"x": x, "y": y, **pair_stats}} for the PAIRS over rows (dicts with
    "T_obs", "T_2D", "T_3D")."""
    out = {}
    for a, b in PAIRS:
        xs = [_nan_if_none(r.get(a)) for r in rows]
        ys = [_nan_if_none(r.get(b)) for r in rows]
        out[pair_key(a, b)] = {"x": a, "y": b, **pair_stats(xs, ys)}
    return out


# ============================================================================ scatter plot

_COLOURS = ((40, 90, 220), (40, 150, 40), (200, 90, 20))   # BGR: red-ish, green, blue


def scatter_image(stats: dict, rows: list, panel: int = 440) -> np.ndarray:
    """(panel + 80, 3·panel, 3) uint8 BGR image: one scatter panel per pair (x = reference),
    equal °C ranges on both axes, tick labels in °C, the 1:1 line, the least-squares line,
    a legend and n, bias, RMSE, R² and the fit above each plot."""
    import cv2


    Wp = int(panel)
    H = Wp + 80
    img = np.full((H, 3 * Wp, 3), 255, np.uint8)
    grey, black = (150, 150, 150), (0, 0, 0)

    def num(v, f=".2f"):
        return format(v, f) if v is not None and math.isfinite(v) else "n/a"

    for k, (a, b) in enumerate(PAIRS):
        st = stats.get(pair_key(a, b), {})
        col = _COLOURS[k]
        x = np.array([_nan_if_none(r.get(a)) for r in rows])
        y = np.array([_nan_if_none(r.get(b)) for r in rows])
        ok = np.isfinite(x) & np.isfinite(y)
        x0 = k * Wp
        L, R, T = x0 + 70, x0 + Wp - 20, 96
        B = T + (R - L)                                   # square plot box
        put_text(img, f"{b} vs {a}", (L, 22), 0.6, black, 1)
        put_text(img, f"n = {st.get('n', 0)},  bias = {num(st.get('bias'))} °C,  RMSE = "
                       f"{num(st.get('rmse'))} °C", (L, 42), 0.4, black, 1)
        a0, b0 = st.get("intercept", math.nan), st.get("slope", math.nan)
        fit = (f"y = {b0:.3f} x {'-' if a0 < 0 else '+'} {abs(a0):.2f}"
               if math.isfinite(b0) else "n/a")
        put_text(img, f"R^2 = {num(st.get('r2'), '.3f')},  fit: {fit}", (L, 60), 0.4,
                  black, 1)
        cv2.circle(img, (L + 4, 76), 4, col, -1, cv2.LINE_AA)
        put_text(img, "points", (L + 14, 80), 0.4, black, 1)
        cv2.line(img, (L + 80, 76), (L + 100, 76), grey, 1, cv2.LINE_AA)
        put_text(img, "1:1", (L + 106, 80), 0.4, black, 1)
        cv2.line(img, (L + 150, 76), (L + 170, 76), col, 2, cv2.LINE_AA)
        put_text(img, "least squares", (L + 176, 80), 0.4, black, 1)
        vals = np.concatenate([x[ok], y[ok]])
        lo, hi = (float(vals.min()), float(vals.max())) if len(vals) else (0.0, 1.0)
        pad = max(0.08 * (hi - lo), 0.25)
        lo, hi = lo - pad, hi + pad
        ticks = nice_ticks(lo, hi, 6)
        step = tick_step(ticks)

        def px(v):
            return int(round(L + (v - lo) / (hi - lo) * (R - L)))

        def py(v):
            return int(round(B - (v - lo) / (hi - lo) * (B - T)))

        for t in ticks:
            cv2.line(img, (px(t), T), (px(t), B), (235, 235, 235), 1)
            cv2.line(img, (L, py(t)), (R, py(t)), (235, 235, 235), 1)
            lab = format_label(t, step)
            w, h = text_size(lab, 0.4, 1)
            put_text(img, lab, (px(t) - w // 2, B + 8 + h), 0.4, black, 1)
            put_text(img, lab, (L - 8 - w, py(t) + h // 2), 0.4, black, 1)
            cv2.line(img, (px(t), B), (px(t), B + 4), black, 1)
            cv2.line(img, (L - 4, py(t)), (L, py(t)), black, 1)
        cv2.rectangle(img, (L, T), (R, B), black, 1)
        lab = f"{a} (°C)"
        w, _ = text_size(lab, 0.5, 1)
        put_text(img, lab, ((L + R - w) // 2, B + 44), 0.5, black, 1)
        ylab = np.full((24, 160, 3), 255, np.uint8)
        put_text(ylab, f"{b} (°C)", (4, 17), 0.5, black, 1)
        ylab = cv2.rotate(ylab, cv2.ROTATE_90_COUNTERCLOCKWISE)
        yc = (T + B) // 2 - 80
        img[yc:yc + 160, x0 + 4:x0 + 28] = np.minimum(img[yc:yc + 160, x0 + 4:x0 + 28], ylab)
        cv2.line(img, (px(lo), py(lo)), (px(hi), py(hi)), grey, 1, cv2.LINE_AA)
        if math.isfinite(st.get("slope", math.nan)):
            ya, yb = st["intercept"] + st["slope"] * lo, st["intercept"] + st["slope"] * hi
            ok_line, p1, p2 = cv2.clipLine((L, T, R - L + 1, B - T + 1), (px(lo), py(ya)),
                                           (px(hi), py(yb)))
            if ok_line:
                cv2.line(img, p1, p2, col, 2, cv2.LINE_AA)
        for xv, yv in zip(x[ok], y[ok]):
            cv2.circle(img, (px(xv), py(yv)), 4, col, -1, cv2.LINE_AA)
            cv2.circle(img, (px(xv), py(yv)), 4, black, 1, cv2.LINE_AA)
    return img


def _png_bytes(stats, rows) -> bytes:
    return encode_png(rgb_of_bgr(scatter_image(stats, rows)))




def refuse_existing(out_dir: str, overwrite: bool = False, hint: str = OVERWRITE_HINT):
    """SurveyError (naming the file, with ``hint``) when one of the report FILES exists in
    out_dir and not ``overwrite``: what ``write_report`` checks first, for callers that
    want to refuse before validating."""
    for f in FILES:
        check_new(os.path.join(os.fspath(out_dir), f), overwrite, hint=hint, folder=False)


def _write(path, data: bytes | str):
    try:
        write_bytes_atomic(path, data.encode("utf-8") if isinstance(data, str) else data)
    except OSError as e:
        raise SurveyError(f"cannot write the file ({e.strerror or e}).", path,
                          hint="Check that the folder exists and is writable.") from None


def scatter_png(path: str, stats: dict, rows: list, overwrite: bool = False,
                hint: str = OVERWRITE_HINT) -> str:
    """Write ``scatter_image(stats, rows)`` as a PNG; refuses to replace a file unless
    ``overwrite`` (SurveyError naming it, with ``hint``). Returns the path."""
    path = os.fspath(path)
    check_new(path, overwrite, hint=hint, folder=False)
    _write(path, _png_bytes(stats, rows))
    return path


# ============================================================================ report

CSV_COLUMNS = ("id", "obs_id", "x", "y", "z", "T_obs", "T_2D", "T_3D", "dT_2D_obs", "dT_3D_obs",
               "dT_3D_2D", "view", "u", "v", "distance_m", "angle_deg", "n_views",
               "mesh_distance_m", "status", "reason")


def _csv_text(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in rows:
        vals = dict(r, x=r["xyz"][0], y=r["xyz"][1], z=r["xyz"][2])
        out = []
        for c in CSV_COLUMNS:
            v = vals.get(c)
            if isinstance(v, float):
                v = "" if not math.isfinite(v) else repr(round(v, 6))
            out.append("" if v is None else v)
        w.writerow(out)
    return buf.getvalue()


def _fmt(v, f=".2f"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (float, np.floating)):
        return format(v, f)
    return html.escape(str(v))


def _html(result: ValidationResult, parameters: dict, png: bytes) -> str:
    e = html.escape
    stat_rows = "".join(
        f"<tr><td>{e(k)}</td><td>{s['n']}</td>" + "".join(
            f"<td>{_fmt(s[c], '.3f' if c in ('r', 'r2', 'slope') else '.2f')}</td>"
            for c in ("bias", "rmse", "sd", "mae", "max_abs", "r", "r2", "slope",
                      "intercept")) + "</tr>"
        for k, s in result.stats.items())
    pt_rows = "".join(
        "<tr>" + "".join(f"<td>{_fmt(r.get(c), '.1f' if c in ('u', 'v', 'angle_deg') else '.2f')}"
                         "</td>" for c in ("id", "T_obs", "T_2D", "T_3D", "dT_2D_obs",
                                           "dT_3D_obs", "dT_3D_2D", "view", "u", "v",
                                           "distance_m", "angle_deg", "n_views",
                                           "mesh_distance_m", "status", "reason")) + "</tr>"
        for r in result.points)
    par = {**{f"validation.{k}": v for k, v in result.params.items()},
           **(parameters or {})}
    par_rows = "".join(
        f"<tr><td>{e(str(k))}</td><td>"
        f"{e(v if isinstance(v, str) else json.dumps(jsonable(v)))}</td></tr>"
        for k, v in par.items())
    sm = dict(result.summary)
    summ = f"{sm.pop('points', len(result.points))} (" + ", ".join(
        f"{k}: {v}" for k, v in sm.items()) + ")"
    b64 = base64.b64encode(png).decode("ascii")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Thermal 3D radiometric validation</title>
<style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #bbb;padding:2px 6px;text-align:right}}td:first-child{{text-align:left}}
th{{background:#eee}}</style></head><body>
<h1>Radiometric validation</h1>
<p>Control points: {e(summ)}. Temperatures in °C; residual = y − x (x = reference).</p>
<h2 id="statistics">Statistics</h2>
<table><tr><th>pair (y vs x)</th><th>n</th><th>bias</th><th>RMSE</th><th>SD</th><th>MAE</th>
<th>max |y−x|</th><th>r</th><th>R²</th><th>slope</th><th>intercept</th></tr>{stat_rows}</table>
<p>bias = mean(y − x); RMSE = √mean((y − x)²); SD = sample standard deviation of y − x;
R² = r² (squared Pearson correlation = coefficient of determination of the least-squares line
y = intercept + slope·x); pairs with a missing value are left out.</p>
<img alt="scatter plots" src="data:image/png;base64,{b64}">
<h2 id="points">Control points</h2>
<table><tr><th>id</th><th>T_obs</th><th>T_2D</th><th>T_3D</th><th>T_2D−T_obs</th>
<th>T_3D−T_obs</th><th>T_3D−T_2D</th><th>view</th><th>u (px)</th><th>v (px)</th>
<th>distance (m)</th><th>angle (°)</th><th>views</th><th>to mesh (m)</th><th>status</th>
<th>reason</th></tr>{pt_rows}</table>
<p>T_2D: bilinear sample of the most perpendicular view that sees the point (pixel centres
at +0.5, COLMAP); T_3D: bilinear texel sample at the closest mesh point; angle between the
surface normal and the direction to the camera.</p>
<h2 id="parameters">Parameters</h2>
<table><tr><th>parameter</th><th>value</th></tr>{par_rows}</table>
</body></html>
"""


def write_report(out_dir: str, result: ValidationResult, parameters: dict | None = None,
                 overwrite: bool = False, hint: str = OVERWRITE_HINT) -> dict:
    """Write validation.json (points, stats, summary, parameters), validation.csv (one row
    per point, the observation id beside the id, empty cells for NaN), validation.png
    (``scatter_image``) and validation.html (self-contained) into out_dir (created if
    needed). ``parameters``: what produced the temperatures (fusion mode, emissivity
    settings, ...), written into the JSON and HTML.
    Refuses, before writing anything, when one of the files exists and not ``overwrite``
    (SurveyError naming it; ``hint`` says what to do: by default "... pass --overwrite",
    the Blender operator passes its own). Returns {"json", "csv", "png", "html": path}."""
    out_dir = os.fspath(out_dir)
    paths = {f.rsplit(".", 1)[1]: os.path.join(out_dir, f) for f in FILES}
    refuse_existing(out_dir, overwrite, hint)
    os.makedirs(out_dir, exist_ok=True)
    png = _png_bytes(result.stats, result.points)
    doc = {"units": "degC", "summary": result.summary, "statistics": result.stats,
           "points": result.points, "validation_parameters": result.params,
           "parameters": parameters or {},
           "definitions": {"residual": "y - x, x = reference of the pair",
                           "bias": "mean(y - x)", "rmse": "sqrt(mean((y - x)^2))",
                           "sd": "sample standard deviation of y - x",
                           "r2": "squared Pearson correlation = coefficient of determination "
                                 "of the least-squares line y = intercept + slope * x",
                           "T_2D": "bilinear sample (pixel centres at +0.5) of the most "
                                   "perpendicular view that sees the point",
                           "T_3D": "bilinear texel sample at the closest mesh point"}}
    _write(paths["json"], json.dumps(jsonable(doc), indent=1, allow_nan=False))
    _write(paths["csv"], _csv_text(result.points))
    _write(paths["png"], png)
    _write(paths["html"], _html(result, parameters or {}, png))
    return paths
