"""Inspection tasks on a projected texture, shared by the batch script and the operators.

- Radiometric correction per texel: each face's emissivity (from its material, a preset name
  or a number), a reflected temperature, broadband or 8-14 µm band model, optional Fresnel
  view-angle emissivity from each texel's best view angle. Non-destructive: the apparent T is
  kept, the corrected T is derived (channel ``T_corrected``), the settings are recorded.
- Regions of interest from a JSON file: by faces, by material, or grown from a seed point
  over a temperature range; statistics from addon.inspection.roi.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np

from ..errors import SurveyError
from ..inputs import read_text
from ..outputs import atomic_file, check_new
from ..radiometry import emissivity as em
from ..radiometry.materials import PRESETS, emissivity_of
from . import roi


def load_material_map(path: str) -> dict[str, float]:
    """Material name -> emissivity from JSON ({"Brick": 0.9, "Glass": "glass (normal)"}) or
    CSV (material,emissivity rows); values are numbers in (0, 1] or preset names."""
    text = read_text(path, "the materials file",
                     "Give a JSON or CSV file: material name -> emissivity.")
    if path.lower().endswith(".json"):
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as e:
            raise SurveyError(f"not valid JSON ({e.msg}).", path, e.lineno,
                              'Write {"material name": 0.93, ...}.') from None
        items = list(raw.items()) if isinstance(raw, dict) else []
    else:
        items = [tuple(r[:2]) for r in csv.reader(text.splitlines()) if len(r) >= 2
                 and r[0].strip() and not r[0].lower().startswith(("material", "#"))]
    out = {}
    for k, (name, value) in enumerate(items, 1):
        out[str(name).strip()] = _emissivity_value(value, path, k)
    if not out:
        raise SurveyError("no material -> emissivity entries found.", path,
                          hint='Write {"Brick": 0.9} (JSON) or "Brick,0.9" lines (CSV).')
    return out


def _emissivity_value(value, path, k) -> float:
    try:
        eps = float(value)
    except (TypeError, ValueError):
        try:
            return emissivity_of(str(value))
        except KeyError:
            raise SurveyError(f"entry {k}: '{value}' is neither a number nor a preset "
                              "material.", path,
                              hint="Presets: " + ", ".join(sorted(PRESETS)) + ".") from None
    if not 0.0 < eps <= 1.0:
        raise SurveyError(f"entry {k}: emissivity {eps} is not in (0, 1].", path,
                          hint="Emissivities lie between 0 and 1.")
    return eps


def face_emissivity(n_faces: int, face_materials, material_map: dict | None,
                    default: float) -> np.ndarray:
    """(F,) emissivity per face: its material's entry in material_map, else ``default``."""
    eps = np.full(n_faces, float(default))
    if material_map and face_materials is not None:
        names = np.asarray(face_materials, dtype=object)
        for name, value in material_map.items():
            eps[names == name] = value
    return eps


def correct_texels(T, face, angle_deg, face_eps, reflected_C, model="band",
                   image_emissivity=1.0, image_reflected_C=None, view_angle=False,
                   distance_m=None, humidity_percent=None, atmosphere_C=None,
                   angle_model="fresnel"):
    """Object temperature per texel (°C). ``face_eps`` (F,) normal emissivities; with
    ``view_angle`` each texel's emissivity follows the Fresnel model (or, with
    ``angle_model="glass-table"``, the IEC glass table) at its best view angle;
    with ``humidity_percent`` and ``atmosphere_C`` the FLIR atmospheric transmission over each
    texel's camera distance ``distance_m`` (m) is corrected too."""
    eps = np.asarray(face_eps, dtype=np.float64)[face]
    if view_angle:
        a = np.where(np.isfinite(angle_deg), angle_deg, 0.0)
        if angle_model == "glass-table":  # IEC TS 62446-3: replaces the normal emissivity
            eps = em.table_emissivity(a, em.GLASS_IEC_62446_3)
        else:
            eps = em.fresnel_emissivity(eps, a)
    tau = 1.0
    if humidity_percent is not None and atmosphere_C is not None:
        d = np.where(np.isfinite(distance_m), distance_m, 0.0)
        tau = em.atmospheric_transmission(d, humidity_percent, atmosphere_C)
    return em.correct(np.asarray(T, np.float64), eps, reflected_C, model=model,
                      image_emissivity=image_emissivity, image_reflected_C=image_reflected_C,
                      tau=tau, atmosphere_C=atmosphere_C)


def load_rois(path: str) -> dict:
    """{"regions": [...], "above": [...], "below": [...]} from a JSON file; each region has a
    "name" and one of "faces" (face indices), "material" (name), or "range" [lo, hi] with
    "seed" [x, y, z] (a surface point)."""
    text = read_text(path, "the regions file",
                     'Write {"regions": [{"name": "wall", "faces": [0, 1, 2]}]}.')
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as e:
        raise SurveyError(f"not valid JSON ({e.msg}).", path, e.lineno,
                          'Write {"regions": [{"name": "wall", "faces": [0, 1, 2]}]}.') from None
    regions = raw.get("regions") if isinstance(raw, dict) else None
    if not regions:
        raise SurveyError("no regions in the file.", path, hint=_ROI_HINT)
    if not isinstance(regions, list):
        raise SurveyError('"regions" must be a list of regions.', path, hint=_ROI_HINT)
    for k, r in enumerate(regions, 1):
        _check_region(r, k, path)
    limits = {}
    for key in ("above", "below"):
        vals = raw.get(key, [])
        if not isinstance(vals, list) or not all(_is_number(v) for v in vals):
            raise SurveyError(f'"{key}" must be a list of temperatures (°C).', path,
                              hint=f'E.g. "{key}": [25, 30].')
        limits[key] = [float(v) for v in vals]
    return {"regions": regions, **limits}


_ROI_HINT = 'Write {"regions": [{"name": "wall", "faces": [0, 1, 2]}]}.'


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_region(r, k: int, path: str) -> None:
    """SurveyError unless region k is {"name": text, and exactly one of "faces" (face
    indices >= 0), "material" (a name) or "range" [lo, hi] °C with "seed" [x, y, z]}."""
    if not isinstance(r, dict):
        raise SurveyError(f"region {k} is {json.dumps(r)[:40]}, not an object.", path,
                          hint=_ROI_HINT)
    name = r.get("name")
    if not isinstance(name, str) or not name.strip():
        raise SurveyError(f"region {k} needs a name (text).", path, hint=_ROI_HINT)
    kinds = [key for key in ("faces", "material", "range") if key in r]
    if len(kinds) != 1:
        raise SurveyError(f"region {k} ('{name}') needs exactly one of faces, material or "
                          f"range (+ seed), not {', '.join(kinds) or 'none'}.", path,
                          hint=_ROI_HINT)
    who = f"region {k} ('{name}')"
    if "faces" in r:
        f = r["faces"]
        if not isinstance(f, list) or not f or not all(
                isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in f):
            raise SurveyError(f"{who}: faces must be a list of face indices (whole numbers "
                              ">= 0).", path, hint=_ROI_HINT)
    elif "material" in r:
        if not isinstance(r["material"], str) or not r["material"]:
            raise SurveyError(f"{who}: material must be a material's name.", path,
                              hint='E.g. "material": "Brick".')
    else:
        rng, seed = r["range"], r.get("seed")
        if not (isinstance(rng, list) and len(rng) == 2 and all(map(_is_number, rng))
                and rng[0] < rng[1]):
            raise SurveyError(f"{who}: range must be [low, high] in °C, low < high.", path,
                              hint='E.g. "range": [18.5, 22], "seed": [1.2, 0.0, 2.5].')
        if seed is None:
            raise SurveyError(f"{who} has a range but no seed point.", path,
                              hint='Add "seed": [x, y, z], a point on the surface.')
        if not (isinstance(seed, list) and len(seed) == 3 and all(map(_is_number, seed))):
            raise SurveyError(f"{who}: seed must be [x, y, z] in the survey's frame.", path,
                              hint='E.g. "seed": [1.2, 0.0, 2.5].')


def check_rois(spec: dict, n_faces: int, face_materials=None, path: str = "") -> None:
    """SurveyError for a region of a load_rois() spec that this mesh cannot have: a face
    index beyond its n_faces faces, a material no face has (asked before the job)."""
    names = None
    for k, r in enumerate(spec["regions"], 1):
        who = f"region {k} ('{r['name']}')"
        if "faces" in r and max(r["faces"]) >= n_faces:
            raise SurveyError(f"{who} lists face {max(r['faces'])}, but the mesh has "
                              f"{n_faces} faces (0 to {n_faces - 1}).", path,
                              hint="Give the face indices of the mesh the survey is "
                                   "projected onto.")
        if "material" in r:
            if names is None:
                names = sorted({m for m in (face_materials or []) if m})
            if r["material"] not in names:
                raise SurveyError(
                    f"{who} selects material '{r['material']}', which no face has.", path,
                    hint=(f"The mesh's materials: {', '.join(names[:20])}." if names else
                          "The mesh has no materials: select the region by faces or range."))


def compute_rois(spec: dict, atlas, surface, T, face_materials=None, path: str = "",
                 bands=(), alarms=()) -> list:
    """RegionStats for every region of a load_rois() spec, on texel temperatures T (K,);
    with the area and share of each isotherm band and alarm in each region."""
    areas = roi.texel_areas(atlas, surface)
    graph = None
    out = []
    for r in spec["regions"]:
        if "faces" in r:
            mask = roi.region_from_faces(surface, np.asarray(r["faces"], np.int64))
        elif "material" in r:
            if face_materials is None:
                raise SurveyError(f"region '{r['name']}' selects material '{r['material']}', "
                                  "but the mesh has no materials.", path)
            faces = np.flatnonzero(np.asarray(face_materials, dtype=object) == r["material"])
            mask = roi.region_from_faces(surface, faces)
        else:
            if graph is None:
                graph = roi.surface_graph(atlas, surface)
            k = roi.seed_texel(surface, r["seed"])
            lo, hi = r["range"]
            mask = roi.grow_region(atlas, surface, T, k, lo, hi, graph=graph)
        out.append(roi.region_stats(r["name"], T, areas, mask, above=spec["above"],
                                    below=spec["below"], bands=bands, alarms=alarms))
    return out


def write_json(path: str, data: dict, overwrite: bool = False) -> str:
    check_new(path, overwrite, folder=False)
    with atomic_file(path, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, default=float)
    return path
