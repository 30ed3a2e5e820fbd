"""Measurements on a thermogram (one camera's radiometric image, °C) and their link to the
model. No bpy.

**Pixel convention** (COLMAP's, as addon.cameras.lens, addon.cameras.network and the TIFFs):
a thermogram is an (H, W) array of °C, row 0 at the top as the TIFF stores it, NaN where a
pixel is unusable; a position is (u, v) in pixels, u to the right from the image's left edge,
v down from its top edge; pixel (column j, row i) covers [j, j + 1) x [i, i + 1) and has its
centre at (j + 0.5, i + 0.5).

**Kinds** (``measure``), each given by two positions (u0, v0), (u1, v1) (a spot by one):

* ``spot``: T = the bilinear sample at (u, v) (addon.inspection.validation.sample_bilinear:
  at a pixel centre, that pixel's value); where a bilinear neighbour is NaN or outside the
  image, the pixel under (u, v).
* ``box``: the pixels whose centres lie in the closed rectangle [min u, max u] x [min v, max v].
* ``ellipse``: the ellipse inscribed in that rectangle: the pixels whose centre (x, y) has
  ((x - cu) / ru)² + ((y - cv) / rv)² <= 1 (cu, cv its centre, ru, rv its half sides).
  A box or ellipse that holds no pixel centre (smaller than a pixel) takes the pixel under
  its centre.
* ``line``: a profile of n = ceil(L) + 1 samples (L = its length in px; at least 2), evenly
  spaced from (u0, v0) to (u1, v1) (spacing L / (n - 1) <= 1 px: one sample per pixel of
  length), each a spot sample.

Statistics of an area (box, ellipse) are over its pixels with a finite value (NaN
excluded, and counted): n, n_nan, min, max, mean, std (population, ddof = 0, as the model's
regions), median, and its hot (max) and cold (min) pixels, as pixel centres (ties: the
first in row-major order). A line's are over its finite samples, hot and cold at the
samples. ``hot_cold`` gives the same for the whole image.

**2D -> 3D** (``link_pixel``): the position's ray through the camera's full lens model
(``pixel_ray``: CameraModel.rays, the rays of addon.cameras.lens.pixel_rays at pixel
centres; every model the import supports) is cast onto the mesh (addon.raycast.RayCaster);
the hit, intersected again in float64 with the face Embree found, is the surface point:
its distance from the camera along the ray, its view angle (between the face normal and the
direction to the camera), T_2D (the spot sample) and T_3D (the texture at the point, exactly
as addon.inspection.validation.validate computes T_3D: bilinear in the texture at the
closest surface point, which is the hit itself). The hit is the first surface on the ray by
construction (not occluded from this camera); ``seen`` says whether validation's sighting
test for this camera passes too (view angle, image border, depth test, finite sample) and
``n_views`` how many views the fusion used at that texel (temperature.exr's ``n``).

**3D -> 2D** (``link_point``): a 3D point projected into every camera with the full lens
model and tested for visibility as validation does (back-facing, angle, outside, border,
depth test): per camera that sees it its pixel (u, v), T_2D, distance and angle; the others
by reason.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..errors import SurveyError
from ..outputs import check_new, jsonable, write_text_atomic
from .validation import ValidationParams, sample_bilinear, validate

__all__ = ["KINDS", "Measurement", "spot_value", "area_mask", "area_stats", "hot_cold",
           "line_profile", "measure", "anchor", "pixel_ray", "link_pixel", "link_point",
           "image_uv", "pixel_of_image_uv", "overlay_shapes", "profile_plot", "CSV_COLUMNS",
           "csv_row", "write_csv", "write_profiles_csv", "snap_to_centre", "to_json",
           "check_image"]

KINDS = ("spot", "box", "ellipse", "line")
_NAN = math.nan


@dataclass
class Measurement:
    """One measurement on a thermogram: its kind (KINDS) and its two positions (pixels, the
    module's convention; a spot uses (u0, v0) only)."""

    kind: str
    u0: float
    v0: float
    u1: float = _NAN
    v1: float = _NAN
    name: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown measurement kind {self.kind!r} (one of {KINDS})")
        if self.kind == "spot":
            self.u1, self.v1 = self.u0, self.v0
        vals = (self.u0, self.v0, self.u1, self.v1)
        if not all(math.isfinite(float(x)) for x in vals):
            raise ValueError(f"a {self.kind} needs finite pixel positions, got {vals}")


# ============================================================================ readouts

def _image(T) -> np.ndarray:
    T = np.asarray(T)
    if T.ndim != 2 or T.size == 0:
        raise ValueError(f"a thermogram is an (H, W) array, got shape {T.shape}")
    return T


def spot_value(T, u, v) -> np.ndarray:
    """The spot readout(s) at (u, v) (scalars or arrays, pixels): bilinear, the pixel under
    (u, v) where a neighbour is NaN or outside; NaN outside the image."""
    out = sample_bilinear(_image(T), np.asarray(u, np.float64), np.asarray(v, np.float64),
                          fallback_nearest=True)
    return out


def snap_to_centre(u: float, v: float) -> tuple[float, float]:
    """The centre of the pixel under (u, v)."""
    return math.floor(u) + 0.5, math.floor(v) + 0.5


def area_mask(kind: str, width: int, height: int, u0, v0, u1, v1) -> np.ndarray:
    """(height, width) bool: the pixels of a box or ellipse with corners (u0, v0), (u1, v1)
    (module docstring), the pixel under its centre when it holds no pixel centre."""
    if kind not in ("box", "ellipse"):
        raise ValueError(f"an area is a box or an ellipse, not {kind!r}")
    a, b = sorted((float(u0), float(u1)))
    c, d = sorted((float(v0), float(v1)))
    x = np.arange(width) + 0.5
    y = np.arange(height) + 0.5
    if kind == "box":
        mask = ((y >= c) & (y <= d))[:, None] & ((x >= a) & (x <= b))[None, :]
    else:
        cu, cv, ru, rv = 0.5 * (a + b), 0.5 * (c + d), 0.5 * (b - a), 0.5 * (d - c)
        if ru <= 0 or rv <= 0:
            mask = np.zeros((height, width), bool)
        else:
            mask = (((x - cu) / ru) ** 2)[None, :] + (((y - cv) / rv) ** 2)[:, None] <= 1.0
    if not mask.any():
        j, i = math.floor(0.5 * (a + b)), math.floor(0.5 * (c + d))
        if 0 <= j < width and 0 <= i < height:
            mask[i, j] = True
    return mask


def _extreme(T, mask, which) -> dict:
    vals = np.where(mask & np.isfinite(T), T, np.nan)
    if not np.isfinite(vals).any():
        return {"u": _NAN, "v": _NAN, "T": _NAN, "pixel": None}
    k = int(np.nanargmax(vals) if which == "hot" else np.nanargmin(vals))
    i, j = divmod(k, T.shape[1])
    return {"u": j + 0.5, "v": i + 0.5, "T": float(T[i, j]), "pixel": (j, i)}


def hot_cold(T, mask=None) -> dict:
    """{"hot": {u, v, T, pixel (j, i)}, "cold": {...}}: the finite pixels of the largest and
    the smallest value (of the pixels in ``mask``, default all), as pixel centres; the first
    in row-major order on ties; NaN (pixel None) when there is none."""
    T = np.asarray(_image(T), np.float64)
    m = np.ones(T.shape, bool) if mask is None else np.asarray(mask, bool)
    return {"hot": _extreme(T, m, "hot"), "cold": _extreme(T, m, "cold")}


def _stats(vals: np.ndarray, n_nan: int) -> dict:
    vals = np.asarray(vals, np.float64)
    if vals.size == 0:
        return {"n": 0, "n_nan": int(n_nan), "min": _NAN, "max": _NAN, "mean": _NAN,
                "std": _NAN, "median": _NAN}
    return {"n": int(vals.size), "n_nan": int(n_nan), "min": float(vals.min()),
            "max": float(vals.max()), "mean": float(vals.mean()), "std": float(vals.std()),
            "median": float(np.median(vals))}


def area_stats(T, mask) -> dict:
    """n, n_nan, min, max, mean, std (ddof 0), median (°C) of the finite pixels of T in
    ``mask``, and its hot and cold pixels (``hot_cold``)."""
    T = np.asarray(_image(T), np.float64)
    mask = np.asarray(mask, bool)
    inside = T[mask]
    ok = np.isfinite(inside)
    return {**_stats(inside[ok], int((~ok).sum())), **hot_cold(T, mask)}


def line_profile(T, u0, v0, u1, v1) -> dict:
    """The profile of the line (u0, v0)-(u1, v1): arrays ``distance_px`` (from (u0, v0)),
    ``u``, ``v``, ``T`` (°C, spot samples) of n = max(ceil(L), 1) + 1 samples, and
    ``length_px`` L."""
    T = _image(T)
    L = math.hypot(float(u1) - float(u0), float(v1) - float(v0))
    n = max(math.ceil(L - 1e-9), 1) + 1
    s = np.linspace(0.0, 1.0, n)
    u = float(u0) + s * (float(u1) - float(u0))
    v = float(v0) + s * (float(v1) - float(v0))
    return {"distance_px": s * L, "u": u, "v": v, "T": spot_value(T, u, v), "length_px": L}


def measure(T, m: Measurement) -> dict:
    """The readouts of a measurement on thermogram T (°C, rows top-down):

    * spot: {"T", "u", "v", "pixel": (j, i) under it};
    * box / ellipse: area_stats of its pixels;
    * line: the statistics of its samples (n, n_nan, min, max, mean, std, median), hot and
      cold at the samples ({u, v, T, distance_px}), "length_px" and "profile"
      (line_profile)."""
    T = _image(T)
    H, W = T.shape
    if m.kind == "spot":
        j, i = math.floor(m.u0), math.floor(m.v0)
        return {"T": float(spot_value(T, m.u0, m.v0)), "u": float(m.u0), "v": float(m.v0),
                "pixel": (j, i) if 0 <= j < W and 0 <= i < H else None}
    if m.kind in ("box", "ellipse"):
        return area_stats(T, area_mask(m.kind, W, H, m.u0, m.v0, m.u1, m.v1))
    prof = line_profile(T, m.u0, m.v0, m.u1, m.v1)
    t = prof["T"]
    ok = np.isfinite(t)
    out = _stats(t[ok], int((~ok).sum()))
    for key, pick in (("hot", np.nanargmax), ("cold", np.nanargmin)):
        if ok.any():
            k = int(pick(np.where(ok, t, np.nan)))
            out[key] = {"u": float(prof["u"][k]), "v": float(prof["v"][k]), "T": float(t[k]),
                        "distance_px": float(prof["distance_px"][k])}
        else:
            out[key] = {"u": _NAN, "v": _NAN, "T": _NAN, "distance_px": _NAN}
    out["length_px"] = prof["length_px"]
    out["profile"] = prof
    return out


def anchor(m: Measurement) -> tuple[float, float]:
    """The position a measurement links to the model by: a spot's own, the centre of a box,
    an ellipse or a line."""
    return 0.5 * (m.u0 + m.u1), 0.5 * (m.v0 + m.v1)


# ============================================================================ 2D <-> 3D

def pixel_ray(view, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), unit direction (3,)) in world coordinates of the ray through position
    (u, v) of ``view`` (addon.cameras.network.View), its full lens model undone; the
    direction is NaN where the model has no ray there."""
    o, d = view.rays(np.array([[float(u), float(v)]]))
    return o[0], d[0]


def _refine(o, d, tri) -> float:
    """The float64 distance along unit ray (o, d) to the plane of triangle ``tri`` (3, 3)."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    den = float(d @ n)
    return float((a - o) @ n) / den if den != 0.0 else _NAN


def _one_view(view):
    return SimpleNamespace(views=[view])


def _texel_value(channel, uv) -> float:
    """The value of an atlas channel (H, W) in the texel containing glTF uv (u, v down)."""
    if channel is None or uv is None or not np.all(np.isfinite(uv)):
        return _NAN
    H, W = np.shape(channel)
    j = min(max(int(math.floor(uv[0] * W)), 0), W - 1)
    i = min(max(int(math.floor(uv[1] * H)), 0), H - 1)
    return float(np.asarray(channel)[i, j])


def link_pixel(view, u: float, v: float, image, V, F, caster, atlas=None, texture=None,
               n_channel=None, params: ValidationParams | None = None) -> dict:
    """The surface point a position (u, v) of ``view``'s thermogram ``image`` ((H, W) °C)
    sees, and what the model holds there (module docstring).

    ``V``, ``F``: the mesh (world frame) the ``atlas`` was made from, ``caster`` its
    RayCaster; ``texture``: the atlas' temperatures (°C, rows top-down), ``n_channel`` its
    views-used channel (temperature.exr ``n``); both optional. Returns a dict: status ("ok",
    "no ray": the lens has none there, "no surface": the ray meets no face), u, v, T_2D,
    xyz, face, normal, distance_m (camera centre to the point, along the ray), angle_deg,
    first_surface (True: the first hit), seen (this camera's sighting test as validation
    makes it), reason (why not, else ""), T_3D, dT_3D_2D, uv (glTF), n_views."""
    p = params or ValidationParams()
    T2 = float(spot_value(image, u, v)) if image is not None else _NAN
    out = {"status": "ok", "u": float(u), "v": float(v), "T_2D": T2, "xyz": None,
           "face": -1, "normal": None, "distance_m": _NAN, "angle_deg": _NAN,
           "first_surface": False, "seen": False, "reason": "", "T_3D": _NAN,
           "dT_3D_2D": _NAN, "uv": None, "n_views": _NAN}
    o, d = pixel_ray(view, u, v)
    if not np.all(np.isfinite(d)):
        out.update(status="no ray", reason="the lens model has no ray through this position")
        return out
    t, face, _, _ = caster.intersect(o[None], d[None])
    if face[0] < 0:
        out.update(status="no surface", reason="the ray meets no surface of the mesh")
        return out
    f = int(face[0])
    F = np.asarray(F, np.int64)
    V = np.asarray(V, np.float64)
    t_exact = _refine(o, d, V[F[f]])
    t_hit = t_exact if math.isfinite(t_exact) and t_exact > 0 else float(t[0])
    X = o + t_hit * d
    row = validate({"link": {"xyz": X, "T_obs": None}}, _one_view(view),
                   {view.name: image} if image is not None else {}, V, F, atlas, texture,
                   p, caster).points[0]
    n = np.cross(*(V[F[f]][1:] - V[F[f]][0]))
    n = n / max(float(np.linalg.norm(n)), 1e-300)
    cos = float(-d @ n)
    seen = bool(row["views"])
    why = "" if seen else next(iter(row["rejected"]), "") or row["reason"]
    uv = row["uv"] if row["face"] >= 0 else None
    out.update(xyz=X.tolist(), face=f, normal=n.tolist(), distance_m=float(t_hit),
               angle_deg=math.degrees(math.acos(min(max(cos, -1.0), 1.0))),
               first_surface=True, seen=seen, reason=why, T_3D=float(row["T_3D"]),
               dT_3D_2D=float(row["T_3D"]) - T2, uv=uv, n_views=_texel_value(n_channel, uv))
    return out


def link_point(xyz, network, images, V, F, caster=None, atlas=None, texture=None,
               params: ValidationParams | None = None) -> dict:
    """Where a 3D point falls in every camera of ``network`` that sees it (module
    docstring): {"xyz", "surface_xyz", "mesh_distance_m", "face", "T_3D", "views": [{view,
    image, u, v, T (T_2D), distance_m, angle_deg}] (in the network's order), "rejected":
    {reason: [view keys]}}. ``images``: {view name or key: (H, W) °C} (a view without one is
    "no image") or a list aligned with the views."""
    row = validate({"point": {"xyz": np.asarray(xyz, np.float64), "T_obs": None}}, network,
                   images, V, F, atlas, texture, params or ValidationParams(), caster).points[0]
    return {"xyz": row["xyz"], "surface_xyz": row["surface_xyz"],
            "mesh_distance_m": row["mesh_distance_m"], "face": row["face"],
            "T_3D": row["T_3D"], "views": row["views"], "rejected": row["rejected"]}


# ============================================================================ drawing

def image_uv(u, v, width: int, height: int) -> tuple[float, float]:
    """Blender's image coordinates (0..1, origin at the bottom-left corner, as the Image
    Editor's view) of pixel position (u, v)."""
    return float(u) / width, 1.0 - float(v) / height


def pixel_of_image_uv(x, y, width: int, height: int) -> tuple[float, float]:
    """The pixel position (u, v) of Blender image coordinates (x, y) (image_uv's inverse)."""
    return float(x) * width, (1.0 - float(y)) * height


def _shape_points(kind, u0, v0, u1, v1, segments):
    if kind == "box":
        return [(u0, v0), (u1, v0), (u1, v1), (u0, v1)], True
    if kind == "ellipse":
        cu, cv, ru, rv = 0.5 * (u0 + u1), 0.5 * (v0 + v1), 0.5 * abs(u1 - u0), \
            0.5 * abs(v1 - v0)
        a = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
        return list(zip(cu + ru * np.cos(a), cv + rv * np.sin(a))), True
    if kind == "line":
        return [(u0, v0), (u1, v1)], False
    return [(u0, v0)], False


def _fmt_t(t, units_fn, label) -> str:
    return "no data" if t is None or not math.isfinite(t) else f"{units_fn(t):.2f} {label}"


def overlay_shapes(items, width: int, height: int, segments: int = 48,
                   to_unit=None, unit: str = "°C") -> list[dict]:
    """What the Image Editor overlay draws for a thermogram of width x height px, in
    Blender image coordinates (image_uv): one dict per item with "kind" ("spot", "box",
    "ellipse", "line", "hot", "cold", "point"), "points" (a polyline; a marker's one point),
    "closed", "label" (its name and readout in ``unit``; ``to_unit`` converts °C, default
    none), "label_at" and "active".

    ``items``: dicts with kind, u0, v0, u1, v1, name, and T (spot, marker) or mean, min, max
    (areas, lines), "active" (bool); kinds "hot", "cold" and "point" (a 3D measurement
    point seen by the camera) are markers at (u0, v0). NaN positions are left out."""
    conv = to_unit or (lambda t: t)
    out = []
    for it in items:
        kind = it["kind"]
        u0, v0 = float(it["u0"]), float(it["v0"])
        u1, v1 = float(it.get("u1", u0)), float(it.get("v1", v0))
        if not all(math.isfinite(x) for x in (u0, v0, u1, v1)):
            continue
        pts, closed = _shape_points(kind, u0, v0, u1, v1, segments)
        name = it.get("name", "")
        if kind in ("spot", "hot", "cold", "point"):
            text = _fmt_t(it.get("T"), conv, unit)
            at = (u0, v0)
        else:
            mean, mx = it.get("mean"), it.get("max")
            text = f"mean {_fmt_t(mean, conv, unit)}, max {_fmt_t(mx, conv, unit)}"
            at = (min(u0, u1), min(v0, v1))
        out.append({"kind": kind, "points": [image_uv(a, b, width, height) for a, b in pts],
                    "closed": closed, "label": f"{name}: {text}" if name else text,
                    "label_at": image_uv(*at, width, height),
                    "active": bool(it.get("active", False))})
    return out


def profile_plot(profile: dict, box, to_unit=None, unit: str = "°C") -> dict:
    """A small plot of a line profile in a box (x0, y0, x1, y1) of region pixels (y up):
    {"frame": the box, "curves": [[(x, y), ...], ...] (broken where T is NaN), "labels":
    [((x, y), text)] (the extremes in ``unit`` and the length), "range": (lo, hi) in
    ``unit``}."""
    conv = to_unit or (lambda t: t)
    x0, y0, x1, y1 = (float(b) for b in box)
    s = np.asarray(profile["distance_px"], np.float64)
    T = np.asarray([conv(t) if math.isfinite(t) else _NAN for t in profile["T"]], np.float64)
    ok = np.isfinite(T)
    lo, hi = (float(T[ok].min()), float(T[ok].max())) if ok.any() else (0.0, 1.0)
    if hi - lo < 1e-6:
        lo, hi = lo - 0.5, hi + 0.5
    L = float(profile.get("length_px", s[-1] if len(s) else 1.0)) or 1.0
    px = x0 + s / L * (x1 - x0)
    py = y0 + (T - lo) / (hi - lo) * (y1 - y0)
    curves, run = [], []
    for k in range(len(s)):
        if ok[k]:
            run.append((float(px[k]), float(py[k])))
        elif run:
            curves.append(run)
            run = []
    if run:
        curves.append(run)
    labels = [((x0, y1), f"{hi:.2f} {unit}"), ((x0, y0), f"{lo:.2f} {unit}"),
              ((x1, y0), f"{L:.1f} px")]
    return {"frame": (x0, y0, x1, y1), "curves": curves, "labels": labels, "range": (lo, hi)}


# ============================================================================ CSV

#: Columns of the measurement CSV (one row per measurement); temperatures in °C, a
#: standard deviation in K, pixel positions in the module's convention.
CSV_COLUMNS = ("camera", "image", "name", "kind", "u0", "v0", "u1", "v1", "T_C", "n_pixels",
               "n_nan", "min_C", "max_C", "mean_C", "std_K", "median_C", "hot_u", "hot_v",
               "hot_C", "cold_u", "cold_v", "cold_C", "length_px", "link_u", "link_v",
               "link_status", "x", "y", "z", "face", "distance_m", "angle_deg",
               "first_surface", "seen", "n_views", "T_2D_C", "T_3D_C", "dT_3D_2D_K")


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(v) else repr(round(float(v), 6))
    return v


def csv_row(camera: str, image: str, m: Measurement, readout: dict,
            link: dict | None = None) -> dict:
    """The CSV row (CSV_COLUMNS) of a measurement, its readouts (``measure``) and its 3D
    link (``link_pixel`` of its ``anchor``, or None)."""
    r = readout or {}
    hot, cold = r.get("hot") or {}, r.get("cold") or {}
    row = {"camera": camera, "image": image, "name": m.name, "kind": m.kind, "u0": m.u0,
           "v0": m.v0, "u1": m.u1, "v1": m.v1, "T_C": r.get("T"), "n_pixels": r.get("n"),
           "n_nan": r.get("n_nan"), "min_C": r.get("min"), "max_C": r.get("max"),
           "mean_C": r.get("mean"), "std_K": r.get("std"), "median_C": r.get("median"),
           "hot_u": hot.get("u"), "hot_v": hot.get("v"), "hot_C": hot.get("T"),
           "cold_u": cold.get("u"), "cold_v": cold.get("v"), "cold_C": cold.get("T"),
           "length_px": r.get("length_px")}
    if link:
        xyz = link.get("xyz") or (None, None, None)
        row.update(link_u=link.get("u"), link_v=link.get("v"), link_status=link.get("status"),
                   x=xyz[0], y=xyz[1], z=xyz[2],
                   face=link.get("face") if link.get("face", -1) >= 0 else None,
                   distance_m=link.get("distance_m"), angle_deg=link.get("angle_deg"),
                   first_surface=link.get("first_surface"), seen=link.get("seen"),
                   n_views=link.get("n_views"), T_2D_C=link.get("T_2D"),
                   T_3D_C=link.get("T_3D"), dT_3D_2D_K=link.get("dT_3D_2D"))
    return row


def _csv_text(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def write_csv(path, rows, overwrite: bool = False, hint: str | None = None) -> str:
    """The measurements' CSV (CSV_COLUMNS, empty cells for NaN / no value), written whole or
    not at all; refuses to replace a file unless ``overwrite`` (SurveyError naming it)."""
    kw = {"hint": hint} if hint else {}
    path = check_new(path, overwrite, "the file", **kw)
    write_text_atomic(path, _csv_text(CSV_COLUMNS, rows))
    return path


PROFILE_COLUMNS = ("camera", "name", "sample", "distance_px", "u", "v", "T_C")


def write_profiles_csv(path, profiles, overwrite: bool = False, hint: str | None = None) -> str:
    """The lines' profiles, one row per sample (PROFILE_COLUMNS): ``profiles`` is a list of
    (camera, name, line_profile dict)."""
    kw = {"hint": hint} if hint else {}
    path = check_new(path, overwrite, "the file", **kw)
    rows = []
    for camera, name, prof in profiles:
        for k in range(len(prof["T"])):
            rows.append({"camera": camera, "name": name, "sample": k,
                         "distance_px": float(prof["distance_px"][k]),
                         "u": float(prof["u"][k]), "v": float(prof["v"][k]),
                         "T_C": float(prof["T"][k])})
    write_text_atomic(path, _csv_text(PROFILE_COLUMNS, rows))
    return path


def to_json(obj) -> str:
    """JSON of a readout or link (NaN as null), for keeping it in a .blend."""
    return json.dumps(jsonable(obj), allow_nan=False)


def check_image(T, width: int, height: int, name: str = "") -> np.ndarray:
    """T as float32 (H, W) when it is the camera's size; SurveyError otherwise."""
    T = np.asarray(T)
    if T.shape != (height, width):
        raise SurveyError(f"the thermogram{' of ' + name if name else ''} is "
                          f"{T.shape[1] if T.ndim == 2 else '?'} x "
                          f"{T.shape[0] if T.ndim else '?'} px, the camera "
                          f"{width} x {height} px.",
                          hint="Open the camera's own radiometric image.")
    return T
