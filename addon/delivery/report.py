"""The survey report: one document of a thermal survey (report.html and report.pdf). No bpy.

``compose`` builds a :class:`Document` from a job's report.json (as a dict), the files beside
it (``files_in``: the orthophoto, the validation plot, temperature.exr's header), the camera
network and the views the front end rendered of the model (Blender's Cycles: a PNG per view);
``render_html`` turns it into one self-contained HTML page (every image a data URI, styles
inline, a Content-Security-Policy that allows nothing from the network) and
``report_pdf.render_pdf`` into a PDF (A4 or US Letter); ``write_report`` writes both. Both
come from the same Document, so they hold the same numbers, formatted once here.

What it holds, in the order of FLIR Thermal Studio's reports (a title block, the images with
their parameters, measurement tables): the survey and its cameras, the dates, the
parameters and corrections applied with their sources, coverage, the rendered views with the
legend, the orthophoto, regions, profiles, isotherms and alarms, image measurements, the
radiometric validation, the fusion formula and the texture's provenance channels, warnings
and the files. A section whose data the job did not make is left out. Temperatures are °C
(as in report.json and rois.csv; the legend is drawn in the display unit).
"""

from __future__ import annotations

import base64
import csv
import datetime
import html
import json
import math
import os
from dataclasses import dataclass, field

import cv2
import numpy as np

from .. import __version__
from ..display import colorbar
from ..display.palettes import IsothermBand, parse_colour
from ..errors import SurveyError
from ..formats import exr as exr_files
from ..formats.png import encode_png
from ..images import exif as exif_files
from ..outputs import check_new, write_bytes_atomic
from . import report_pdf

#: the files a report writes
FILES = ("report.html", "report.pdf")
#: page sizes (mm): A4 by default, US Letter
PAGES = report_pdf.PAGES

#: what each channel of temperature.exr holds (docs/fusion.md, "Outputs")
CHANNELS = {
    "T": "°C, the fused apparent temperature; NaN where no image saw the surface",
    "n": "views fused at the texel",
    "std": "°C, weighted spread of those views about T",
    "best": "index of the best view into the header's thermal3d:images, -1 for none",
    "angle": "degrees between the surface normal and the direction to the best view",
    "gsd": "metres of surface per pixel in the best view",
    "distance": "metres from the best view's camera",
    "T_corrected": "°C, the object temperature after the emissivity / reflected "
                   "temperature correction",
    "Y": "for image viewers: T where known, -273.15 elsewhere (no NaN)",
    "A": "for image viewers: 1 where T is known, 0 elsewhere",
}

#: the tests a view passes before its sample enters a texel (docs/fusion.md)
VIEW_TESTS = ("the view angle from the surface normal is below the maximum angle",
              "the texel projects inside the image by at least the border margin",
              "not occluded: its distance is within the depth map's, plus 1 % and 2 GSD / "
              "cos(angle)",
              "at least the edge margin from any depth discontinuity (a relative jump over "
              "3 %, or sky)",
              "all four pixels of the bilinear sample are usable (valid range, masks)")

FORMULA_TERMS = (("theta_k", "angle between the surface normal and the direction to view k"),
                 ("g_k", "line-of-sight ground sampling distance of view k: distance / "
                         "sqrt(fx fy), metres per pixel"),
                 ("g_ref", "the survey's median g (a constant: only ratios matter)"),
                 ("b_k, e_k", "pixel distance beyond the margins to the image border / to a "
                              "depth edge; B, E the ramp lengths"))


# ------------------------------------------------------------------------------ document

@dataclass
class Text:
    """A paragraph: "p" text, a "note" (smaller), a "formula" (monospaced, as written) or
    an "h2" heading within a section."""

    text: str
    kind: str = "p"


@dataclass
class Fields:
    """Label-value rows (a title block, parameters)."""

    rows: list
    key: str = ""


@dataclass
class Table:
    """A table with a header row; cells are the text shown. The first column is a label, the
    others are right-aligned where ``numeric``."""

    header: list
    rows: list
    key: str = ""
    caption: str = ""
    numeric: bool = True


@dataclass
class Figure:
    """A PNG image (RGB, flattened on white) with its caption; ``width``: its share of the
    text width."""

    png: bytes
    caption: str
    key: str = ""
    width: float = 1.0
    size: tuple = (0, 0)

    def __post_init__(self):
        if not self.size[0]:
            img = decode_image(self.png)
            self.size = (int(img.shape[1]), int(img.shape[0]))


@dataclass
class Section:
    key: str
    title: str
    blocks: list = field(default_factory=list)


@dataclass
class Document:
    title: str
    subtitle: str
    header: list                     # the title block: (label, value)
    sections: list
    created: str
    software: str = f"Thermal 3D {__version__}"


@dataclass
class View:
    """A rendered view of the model (the front end's render): the PNG file, what it shows
    ("overall", or "camera" and the camera's image name)."""

    path: str
    kind: str = "overall"
    camera: str = ""
    samples: int = 0
    engine: str = ""


# ------------------------------------------------------------------------------ numbers

def num(v, fmt: str = ".2f", unit: str = "") -> str:
    """``v`` formatted (``fmt`` "d": rounded to an integer), "–" for None, NaN and
    infinities; text as it is."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float, np.integer, np.floating)):
        if not math.isfinite(float(v)):
            return "–"
        s = format(int(round(float(v))), fmt) if fmt.endswith("d") else format(float(v), fmt)
        return f"{s} {unit}" if unit else s
    return str(v)


def temp(v) -> str:
    return num(v, ".2f", "°C")


def pct(share, digits: int = 1) -> str:
    return "–" if share is None or not math.isfinite(float(share)) else \
        f"{float(share) * 100:.{digits}f} %"


def _span(lo, hi, unit="°C") -> str:
    return f"{num(lo)} to {num(hi)} {unit}" if lo is not None and hi is not None else "–"


def _text(v) -> str:
    """A record's value as text: numbers with up to 6 significant digits, lists and dicts as
    compact JSON, None as "–"."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "–" if not math.isfinite(v) else f"{v:.6g}"
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v, ensure_ascii=False, separators=(", ", ": "))
    return str(v)


# ------------------------------------------------------------------------------ inputs

#: file key -> its name in a job's output folder
JOB_FILES = {"exr": "temperature.exr", "colourbar": "colourbar.png", "ortho_png": "ortho.png",
             "validation_png": "validation.png", "validation_json": "validation.json",
             "rois_csv": "rois.csv"}


def files_in(folder: str) -> dict:
    """{key: path} of a job's files that exist in ``folder`` (JOB_FILES)."""
    out = {}
    for key, name in JOB_FILES.items():
        p = os.path.join(folder, name)
        if os.path.isfile(p):
            out[key] = p
    return out


def image_metadata(report: dict) -> dict:
    """{image key: {"make", "model", "capture_time", "size": (w, h), ...}} from the EXIF of
    the images report.json lists (their "file"); images that cannot be read give {}."""
    out = {}
    for key, e in (report.get("images") or {}).items():
        path = e.get("file") or ""
        meta = {}
        try:
            if path.lower().endswith((".jpg", ".jpeg")):
                jm = exif_files.read_jpeg_metadata(path)
                meta = jm.exif.summary()
                if jm.size:
                    meta["size"] = tuple(jm.size)
            elif path and os.path.isfile(path):
                ex = exif_files.read_tiff_exif(path)
                meta = ex.summary()
                w, h = ex.ifd0.get(256), ex.ifd0.get(257)
                if w is not None and h is not None:
                    meta["size"] = (int(_first(w.value())), int(_first(h.value())))
        except (OSError, ValueError, TypeError):
            meta = {}
        out[key] = meta
    return out


def _first(v):
    return v[0] if isinstance(v, (list, tuple)) else v


def exr_header(path: str | None) -> dict:
    """temperature.exr's header (channels and attributes), {} when it cannot be read."""
    if not path:
        return {}
    try:
        return exr_files.read_exr_header(path)
    except SurveyError:
        return {}


def camera_groups(network) -> list[dict]:
    """The network's cameras grouped by intrinsics: [{"model", "width", "height", "fx",
    "fy", "cx", "cy", "params", "hfov_deg", "vfov_deg", "images"}], most images first."""
    groups = {}
    for v in getattr(network, "views", []) or []:
        c = v.camera
        key = (c.model, int(c.width), int(c.height), tuple(np.round(c.params, 6)))
        g = groups.setdefault(key, {"model": c.model, "width": int(c.width),
                                    "height": int(c.height), "fx": float(c.fx),
                                    "fy": float(c.fy), "cx": float(c.cx), "cy": float(c.cy),
                                    "params": [float(p) for p in c.params], "images": 0})
        g["images"] += 1
    for g in groups.values():
        g["hfov_deg"] = math.degrees(2 * math.atan(g["width"] / (2 * g["fx"])))
        g["vfov_deg"] = math.degrees(2 * math.atan(g["height"] / (2 * g["fy"])))
    return sorted(groups.values(), key=lambda g: -g["images"])


# ------------------------------------------------------------------------------ figures

def decode_image(data: bytes) -> np.ndarray:
    """(H, W[, C]) uint8 pixels of a PNG, RGB(A) order (OpenCV's decoder: Blender's renders
    use the Paeth filter, which addon.formats.png decodes row by row in Python)."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SurveyError("an image of the report is not a readable PNG.")
    if img.dtype != np.uint8:
        img = (img >> 8).astype(np.uint8) if img.dtype == np.uint16 else img.astype(np.uint8)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = img[..., [2, 1, 0, 3][:img.shape[2]]]
    return np.ascontiguousarray(img)


def flatten_png(data: bytes, background=(255, 255, 255)) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a PNG, its alpha composited over ``background``."""
    img = decode_image(data)
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[2] in (1, 2):
        img = np.concatenate([img[..., :1]] * 3 + ([img[..., 1:2]] if img.shape[2] == 2
                                                   else []), axis=2)
    if img.shape[2] == 4:
        a = img[..., 3:4].astype(np.float32) / 255.0
        rgb = img[..., :3].astype(np.float32) * a + np.asarray(background, np.float32) * (1 - a)
        return np.round(rgb).astype(np.uint8)
    return np.ascontiguousarray(img[..., :3])


def legend_kwargs(report: dict) -> dict:
    """colorbar.legend_image's rules from report.json alone: the display unit, the colours
    below and above the range, the isotherm bands (the alarms need their rules: the front
    ends pass ColourRules.legend_kwargs())."""
    d = report.get("display") or {}
    iso = report.get("isotherms") or {}
    return {"units": d.get("units", "C"),
            "below": parse_colour(d["below"]) if d.get("below") else None,
            "above": parse_colour(d["above"]) if d.get("above") else None,
            "bands": [IsothermBand.from_dict(b) for b in iso.get("bands") or []],
            "rest": iso.get("rest", "palette")}


def legend_for(report: dict, height: int, rules: dict | None = None) -> np.ndarray:
    """(height, w, 3) the legend of report.json's display (palette, range; ``rules``: the
    bands, alarms and unit as the display draws them, default legend_kwargs), as
    colourbar.png draws it (400 px tall), scaled to ``height`` pixels."""
    d = report.get("display") or {}
    lo, hi = d.get("range_C") or report.get("display_range_C") or (0.0, 1.0)
    kw = legend_kwargs(report) if rules is None else rules
    img = colorbar.legend_image(lo, hi, d.get("palette", "iron"), 120, 400,
                                reverse=bool(d.get("reverse")), **kw)[..., :3]
    f = max(int(height), 60) / img.shape[0]
    return cv2.resize(img, (max(1, int(round(img.shape[1] * f))), max(int(height), 60)),
                      interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)


def view_with_legend(render: np.ndarray, legend: np.ndarray, gap: int = 12) -> np.ndarray:
    """The render and the legend side by side (the legend as tall as the render), on white."""
    H = render.shape[0]
    if legend.shape[0] != H:
        f = H / legend.shape[0]
        legend = cv2.resize(legend, (max(1, int(round(legend.shape[1] * f))), H),
                            interpolation=cv2.INTER_LINEAR)
    white = np.full((H, gap, 3), 255, np.uint8)
    return np.concatenate([render, white, legend], axis=1)


def _figure_of(path: str | None, caption: str, key: str, width: float = 1.0):
    if not path or not os.path.isfile(path):
        return None
    with open(path, "rb") as f:
        data = f.read()
    rgb = flatten_png(data)
    return Figure(encode_png(rgb, level=6), caption, key, width, (rgb.shape[1], rgb.shape[0]))


# ------------------------------------------------------------------------------ compose

def compose(report: dict, files: dict | None = None, views=(), network=None,
            name: str = "", created: str | None = None, title: str = "Thermal survey report",
            metadata: dict | None = None, legend: dict | None = None) -> Document:
    """The report of a job: ``report`` is its report.json (a dict; the Blender operator's
    copy carries the scene's regions, display, measurements and profiles), ``files`` its
    files (``files_in``), ``views`` the rendered views (View), ``network`` the survey's
    CameraNetwork (lenses), ``name`` the survey's name, ``created`` the report's date
    (default: now, ISO 8601), ``metadata`` the images' EXIF (default: image_metadata),
    ``legend`` the legend's rules beside the views (ColourRules.legend_kwargs() of what the
    model shows; default legend_kwargs: without the alarms)."""
    files = dict(files or {})
    created = created or datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    meta = image_metadata(report) if metadata is None else metadata
    header = exr_header(files.get("exr"))
    sections = [s for s in (
        _summary(report, meta),
        _views(report, views, legend),
        _survey(report, network, meta),
        _parameters(report),
        _harmonisation(report),
        _coverage(report),
        _orthophoto(report, files),
        _regions(report),
        _rules(report),
        _profiles(report),
        _measurements(report),
        _validation(report, files),
        _texture(report, header),
        _warnings(report),
        _files(report),
    ) if s is not None]
    head = [("Survey", name or "–"), ("Survey date", _survey_date(report, meta)),
            ("Report date", created),
            ("Cameras", getattr(network, "source", "") or _cameras_source(report)),
            ("Images", _images_line(report)),
            ("Temperatures", "object temperatures (emissivity-corrected)"
             if report.get("radiometric_correction") else "apparent temperatures (as the "
                                                          "images give them)"),
            ("Software", report.get("software") or f"Thermal 3D {__version__}")]
    return Document(title, name, head, sections, created)


def _cameras_source(report) -> str:
    v = (report.get("validation") or {}).get("parameters") or {}
    return v.get("cameras") or "–"


def _images(report) -> dict:
    return report.get("images") or {}


def _images_line(report) -> str:
    im = _images(report)
    used = sum(1 for e in im.values() if (e.get("used") or 0) > 0)
    return f"{used} of {len(im)} images used" if im else "–"


def _survey_date(report, meta) -> str:
    if report.get("survey_date"):
        return str(report["survey_date"])
    times = sorted(m["capture_time"] for m in meta.values() if m.get("capture_time"))
    if times:
        return times[0] if times[0] == times[-1] else f"{times[0]} to {times[-1]}"
    return "not recorded in the images"


def _summary(report, meta) -> Section:
    cov = report.get("coverage") or {}
    d = report.get("display") or {}
    rows = [("Images used", _images_line(report)),
            ("Surface seen (coverage)", pct(cov.get("fraction"), 2)),
            ("Texels seen", f"{num(cov.get('texels_seen'), 'd')} of {num(cov.get('texels'), 'd')}"),
            ("Surface area", num(cov.get("area_m2"), ".2f", "m²")),
            ("Temperature range (T)", _span(cov.get("temperature_min_C"),
                                            cov.get("temperature_max_C"))),
            ("Display", f"{d.get('palette', '–')}{' (reversed)' if d.get('reverse') else ''}, "
                        f"{_span(*(d.get('range_C') or (None, None)))} "
                        f"({d.get('range_mode', '–')})"),
            ("Fusion", (report.get("fusion") or {}).get("mode", "–")),
            ("Radiometric correction", _correction_line(report.get("radiometric_correction"))),
            ("Harmonisation", _harmonisation_line(report.get("harmonisation")))]
    v = report.get("validation")
    if v:
        s = (v.get("statistics") or {}).get("T_3D vs T_obs") or {}
        rows.append(("Validation (T_3D vs T_obs)",
                     f"bias {num(s.get('bias'), '+.3f')} °C, RMSE {num(s.get('rmse'), '.3f')} "
                     f"°C, n {num(s.get('n'), 'd')}"))
    for a in report.get("alarms") or []:
        rows.append((f"Alarm: {a.get('name')}", f"{num(a.get('area_m2'), '.2f', 'm²')} "
                                                f"({pct(a.get('share'))})"))
    n_warn = len(report.get("warnings") or [])
    rows.append(("Warnings", f"{n_warn} (see Warnings)" if n_warn else "none"))
    return Section("summary", "Summary", [Fields(rows, "summary")])


def _correction_line(c) -> str:
    if not c:
        return "none (apparent temperatures)"
    eps = "per material" if c.get("materials") else f"ε {num(c.get('emissivity'), '.3g')}"
    parts = [f"{c.get('model', 'band')} model", eps,
             f"reflected {temp(c.get('reflected_C'))}"]
    if c.get("view_angle_fresnel"):
        parts.append(f"view angle ({c.get('view_angle_model')})")
    if c.get("atmosphere"):
        parts.append(f"atmosphere {num(c['atmosphere'].get('humidity_percent'), '.0f')} % RH, "
                     f"{temp(c['atmosphere'].get('atmosphere_C'))}")
    return ", ".join(parts)


def _harmonisation_line(h) -> str:
    if not h:
        return "none (the images' values as measured)"
    return (f"{h.get('mode')} ({h.get('model', '')}), level: {h.get('anchor', '–')}; spread "
            f"{num(h.get('spread_rms_before_K'), '.3f')} -> "
            f"{num(h.get('spread_rms_after_K'), '.3f')} K rms")


def _views(report, views, legend=None) -> Section | None:
    views = [v for v in views if v and os.path.isfile(v.path)]
    if not views:
        return None
    d = report.get("display") or {}
    blocks = []
    for i, v in enumerate(views, 1):
        with open(v.path, "rb") as f:
            render = flatten_png(f.read())
        img = view_with_legend(render, legend_for(report, render.shape[0], legend))
        what = "overall view framing the model" if v.kind == "overall" else \
            f"from survey camera {v.camera}"
        blocks.append(Figure(encode_png(img, level=6),
                             f"View {i}: {what}; palette {d.get('palette', '–')}, "
                             f"{_span(*(d.get('range_C') or (None, None)))}"
                             f"{'; ' + v.engine if v.engine else ''}", f"view{i}"))
    blocks.append(Text("Rendered with Blender from the model's thermal texture (the palette "
                       "unlit, Standard view transform): the colours are the legend's, not a "
                       "screenshot. Grey: no image saw the surface.", "note"))
    return Section("views", "Views of the model", blocks)


def _survey(report, network, meta) -> Section:
    im = _images(report)
    blocks = []
    makes = {}
    for m in meta.values():
        k = " ".join(x for x in (m.get("make"), m.get("model")) if x)
        if k:
            makes[k] = makes.get(k, 0) + 1
    sizes = {}
    for g in camera_groups(network):
        sizes[f"{g['width']} x {g['height']} px"] = sizes.get(
            f"{g['width']} x {g['height']} px", 0) + g["images"]
    if not sizes:
        for m in meta.values():
            if m.get("size"):
                k = f"{m['size'][0]} x {m['size'][1]} px"
                sizes[k] = sizes.get(k, 0) + 1
    rows = [("Images", f"{len(im)} radiometric images ({_images_line(report)})"),
            ("Image size", "; ".join(f"{k} ({n})" for k, n in sizes.items()) or "–"),
            ("Camera (from the images)", "; ".join(f"{k} ({n} images)" for k, n in
                                                   makes.items()) or "not recorded in the "
                                                                     "images"),
            ("Network", getattr(network, "source", "") or "–"),
            ("Network format", getattr(network, "format", "") or "–"),
            ("Survey date", _survey_date(report, meta))]
    times = sorted(m["capture_time"] for m in meta.values() if m.get("capture_time"))
    if len(times) > 1:
        rows.append(("Capture times", f"{times[0]} to {times[-1]}"))
    blocks.append(Fields(rows, "survey"))
    groups = camera_groups(network)
    if groups:
        blocks.append(Table(["camera model", "images", "size (px)", "fx (px)", "fy (px)",
                             "cx (px)", "cy (px)", "field of view", "parameters"],
                            [[g["model"], str(g["images"]), f"{g['width']} x {g['height']}",
                              num(g["fx"], ".1f"), num(g["fy"], ".1f"), num(g["cx"], ".1f"),
                              num(g["cy"], ".1f"),
                              f"{g['hfov_deg']:.1f}° x {g['vfov_deg']:.1f}°",
                              ", ".join(f"{p:.6g}" for p in g["params"])]
                             for g in groups], "lenses",
                            "Lenses: intrinsics as the camera network gives them (COLMAP "
                            "parameter order)."))
    units = {}
    for e in im.values():
        k = (e.get("units"), e.get("units_source"), e.get("units_rule"), e.get("scale"),
             e.get("offset"))
        units.setdefault(k, []).append(e)
    blocks.append(Table(["units", "images", "decided by", "rule", "°C = raw x scale + offset",
                         "detail (first image)"],
                        [[str(k[0]), str(len(es)), str(k[1] or "–"), str(k[2] or "–"),
                          f"{_text(k[3])} x raw + {_text(k[4])}",
                          str(es[0].get("units_detail") or "–")]
                         for k, es in units.items()], "units",
                        "Radiometric units: how each image's values became °C (decided per "
                        "image before projection)."))
    blocks.append(Table(["image", "capture time", "units", "valid range (°C)", "texels used",
                         "rejected", "offset (K)"],
                        [[k, meta.get(k, {}).get("capture_time") or "–", str(e.get("units")),
                          _span(*(e.get("valid_range_C") or (None, None)), unit=""),
                          num(e.get("used"), "d"),
                          num(sum((e.get("rejected") or {}).values()), "d"),
                          num((e.get("harmonisation") or {}).get("offset_K"), "+.3f")]
                         for k, e in im.items()], "images",
                        "Images: the texels each one contributed to and those it was not "
                        "used for (reasons under Coverage)."))
    return Section("survey", "Survey and cameras", blocks)


def _parameters(report) -> Section:
    fu = report.get("fusion") or {}
    at = report.get("atlas") or {}
    blocks = [Fields([("Fusion mode", fu.get("mode", "–")),
                      ("Reference GSD g_ref", num(fu.get("g_ref_m_per_px"), ".4f", "m/px")),
                      ("Atlas", f"{at.get('width', '–')} x {at.get('height', '–')} texels, "
                                f"{num((at.get('texel_size_m') or 0) * 1000, '.1f')} mm per "
                                f"texel (median GSD "
                                f"{num((at.get('median_gsd_m') or 0) * 1000, '.1f')} mm/px)"),
                      ("Tiles", num(at.get("tiles"), "d"))], "fusion")]
    par = fu.get("parameters") or {}
    if par:
        blocks.append(Table(["projection parameter", "value"],
                            [[k, _text(v)] for k, v in par.items()], "projection",
                            "Projection parameters (also in temperature.exr's header).",
                            numeric=False))
    c = report.get("radiometric_correction")
    if c:
        blocks.append(Table(["correction", "value"], [[k, _text(v)] for k, v in c.items()
                                                      if k != "atmosphere"], "correction",
                            "Emissivity and reflected temperature correction as applied, "
                            "from its record (report.json radiometric_correction, "
                            "temperature.exr thermal3d:correction): the object temperature "
                            "T_corrected from the apparent T, with "
                            + ("each material's emissivity (materials)" if c.get("materials")
                               else "the emissivity given")
                            + " and the images' own emissivity and reflected temperature "
                              "(image_emissivity, image_reflected_C; T stays as measured).",
                            numeric=False))
    else:
        blocks.append(Text("No emissivity correction: the temperatures are apparent "
                           "temperatures, as the images give them (emissivity and reflected "
                           "temperature of the camera's own settings)."))
    d = report.get("display") or {}
    blocks.append(Fields([("Palette", f"{d.get('palette', '–')}"
                                      f"{' (reversed)' if d.get('reverse') else ''}"),
                          ("Display range", _span(*(d.get("range_C") or (None, None)))),
                          ("Range mode", str(d.get("range_mode", "–"))),
                          ("Legend unit", str(d.get("units_label") or d.get("units") or "°C"))],
                         "display"))
    return Section("parameters", "Parameters and corrections", blocks)


def _harmonisation(report) -> Section | None:
    h = report.get("harmonisation")
    if not h:
        return None
    rows = [("Mode", f"{h.get('mode')}: {h.get('model', '')}"),
            ("Level", str(h.get("anchor", "–"))),
            ("Pivot", temp(h.get("pivot_C"))),
            ("Texels sampled", num(h.get("texels"), "d")),
            ("Views' spread before / after", f"{num(h.get('spread_rms_before_K'), '.3f')} / "
                                             f"{num(h.get('spread_rms_after_K'), '.3f')} K rms"),
            ("Robust sigma", num(h.get("robust_sigma_K"), ".3f", "K"))]
    blocks = [Fields(rows, "harmonisation")]
    imgs = h.get("images") or {}
    has_gain = any("gain" in e for e in imgs.values())
    blocks.append(Table(["image", "offset (K)", "± (K, 1σ)"] + (["gain"] if has_gain else [])
                        + ["samples"],
                        [[k, num(e.get("offset_K"), "+.3f"), num(e.get("offset_std_K"), ".3f")]
                         + ([num(e.get("gain"), ".4f")] if has_gain else [])
                         + [num(e.get("samples"), "d")] for k, e in imgs.items()],
                        "offsets", "Per-image corrections applied before fusion, estimated "
                                   "from where the images overlap (docs/fusion.md)."))
    ap = h.get("anchor_points")
    if ap:
        blocks.append(Text(f"Level anchored to {ap.get('points')} control points with T_obs: "
                           f"shift {num(ap.get('shift_K'), '+.3f')} K."))
    return Section("harmonisation", "Harmonisation", blocks)


REASONS = ("angle", "outside image", "image border", "occluded", "depth edge", "masked pixel",
           "beyond max views")


def _coverage(report) -> Section:
    cov = report.get("coverage") or {}
    rows = [("Texels", num(cov.get("texels"), "d")),
            ("Texels seen", num(cov.get("texels_seen"), "d")),
            ("Coverage", pct(cov.get("fraction"), 2)),
            ("Surface area", num(cov.get("area_m2"), ".2f", "m²")),
            ("Mean views per texel", num(cov.get("mean_views_per_texel"), ".2f")),
            ("Median best view angle", num(cov.get("median_best_angle_deg"), ".1f", "°")),
            ("Temperature min", temp(cov.get("temperature_min_C"))),
            ("Temperature max", temp(cov.get("temperature_max_C")))]
    blocks = [Fields(rows, "coverage")]
    im = _images(report)
    reasons = [r for r in REASONS if any((e.get("rejected") or {}).get(r) for e in im.values())]
    if im:
        blocks.append(Table(["image", "candidates", "used"] + reasons,
                            [[k, num(e.get("candidates"), "d"), num(e.get("used"), "d")]
                             + [num((e.get("rejected") or {}).get(r), "d") for r in reasons]
                             for k, e in im.items()], "use",
                            "Texels per image: candidates (texels on faces the image faces), "
                            "used, and why the others were not."))
    return Section("coverage", "Coverage", blocks)


def _orthophoto(report, files) -> Section | None:
    o = report.get("orthophoto")
    if not o:
        return None
    fig = _figure_of(files.get("ortho_png"), "Orthophoto (ortho.png): palette, scale bar "
                                             "and legend", "ortho")
    pl = o.get("plane") or {}
    rows = [("Pixel size", num(o.get("pixel_mm"), ".1f", "mm")),
            ("Size", f"{o.get('width')} x {o.get('height')} px"),
            ("With data", pct(o.get("coverage"))),
            ("Temperature range", _span(o.get("temperature_min_C"), o.get("temperature_max_C"))),
            ("Plane origin", _text([round(x, 4) for x in pl.get("origin", [])])),
            ("Plane normal", _text([round(x, 4) for x in pl.get("normal", [])])),
            ("Plane fit rms", num(pl.get("rms_m"), ".4f", "m"))]
    return Section("orthophoto", "Orthophoto", ([fig] if fig else []) + [Fields(rows, "ortho")])


def _regions(report) -> Section | None:
    rois = report.get("rois")
    if not rois:
        return None
    above = sorted({k for r in rois for k in (r.get("share_above") or {})}, key=float)
    below = sorted({k for r in rois for k in (r.get("share_below") or {})}, key=float)
    header = (["region", "area (m²)", "seen (m²)", "min (°C)", "max (°C)", "mean (°C)",
               "median (°C)", "std (K)"] + [f"> {k} °C" for k in above]
              + [f"< {k} °C" for k in below])
    rows = [[r.get("name", ""), num(r.get("area_m2")), num(r.get("area_seen_m2")),
             num(r.get("min")), num(r.get("max")), num(r.get("mean")), num(r.get("median")),
             num(r.get("std"))] + [pct((r.get("share_above") or {}).get(k)) for k in above]
            + [pct((r.get("share_below") or {}).get(k)) for k in below] for r in rois]
    blocks = [Table(header, rows, "regions", "Regions of interest: area on the 3D surface, "
                                             "area-weighted statistics of the texels with a "
                                             "temperature (rois.csv).")]
    rules = [(kind, n) for kind in ("isotherms", "alarms")
             for n in sorted({n for r in rois for n in (r.get(kind) or {})})]
    if rules:
        blocks.append(Table(["region"] + [f"{n} (m², share)" for _, n in rules],
                            [[r.get("name", "")] + [
                                f"{num(((r.get(k) or {}).get(n) or {}).get('area_m2'))} "
                                f"({pct(((r.get(k) or {}).get(n) or {}).get('share'))})"
                                for k, n in rules] for r in rois], "region_rules",
                            "Isotherm bands and alarms per region: area and share of the "
                            "region's area seen."))
    if len(rois) > 1 and all(r.get("mean") is not None for r in rois):
        ref = rois[0]
        blocks.append(Text("ΔT of the region means to " + ref.get("name", "") + ": " + "; ".join(
            f"{r.get('name')} {num(r['mean'] - ref['mean'], '+.2f')} K" for r in rois[1:])))
    return Section("regions", "Regions of interest", blocks)


def _rules(report) -> Section | None:
    iso = (report.get("isotherms") or {}).get("bands") or []
    alarms = report.get("alarms") or []
    if not iso and not alarms:
        return None
    blocks = []
    if iso:
        blocks.append(Table(["band", "kind", "low (°C)", "high (°C)", "colour", "area (m²)",
                             "share"],
                            [[b.get("name", ""), b.get("kind", ""), num(b.get("low_C")),
                              num(b.get("high_C")), b.get("colour", ""), num(b.get("area_m2")),
                              pct(b.get("share"))] for b in iso], "isotherms",
                            "Isotherm bands (later bands over earlier ones; the rest "
                            f"{(report.get('isotherms') or {}).get('rest', 'palette')}); "
                            "shares of the textured area with a temperature."))
    for a in alarms:
        par = a.get("parameters") or {}
        rows = [("Kind", str(a.get("kind"))), ("Definition", str(a.get("definition", "–")))]
        rows += [(k, _text(v)) for k, v in par.items()]
        for k, label in (("dew_point_C", "Dew point"), ("limit_C", "Limit temperature"),
                         ("mould_limit_C", "Mould limit (80 % surface RH)")):
            if a.get(k) is not None:
                rows.append((label, temp(a[k])))
        if a.get("formula"):
            rows.append(("Formula", str(a["formula"])))
        con = a.get("constants") or {}
        if con.get("source"):
            rows.append(("Constants", f"{con.get('name', '')}: {con['source']}"))
        rows += [("Colour", str(a.get("colour", "–"))),
                 ("Area", num(a.get("area_m2"), ".2f", "m²")),
                 ("Share of the surface with a temperature", pct(a.get("share"))),
                 ("That surface", num(a.get("share_of_m2"), ".2f", "m²"))]
        blocks.append(Text(f"Alarm: {a.get('name', '')}", "h2"))
        blocks.append(Fields(rows, f"alarm:{a.get('name', '')}"))
    return Section("alarms", "Isotherms and alarms", blocks)


def _profiles(report) -> Section | None:
    profs = report.get("profiles") or []
    blocks = []
    for i, p in enumerate(profs, 1):
        fig = _figure_of(p.get("png"), f"Profile {i}: {p.get('name', '')}", f"profile{i}")
        if fig:
            blocks.append(fig)
        T = _profile_values(p.get("csv"))
        if T is not None:
            blocks.append(Fields([("Samples", str(len(T))),
                                  ("Length", num(p.get("length_m"), ".2f", "m")),
                                  ("Min / mean / max", f"{num(np.nanmin(T))} / "
                                                       f"{num(np.nanmean(T))} / "
                                                       f"{num(np.nanmax(T))} °C")
                                  if np.isfinite(T).any() else ("Min / mean / max", "–"),
                                  ("File", str(p.get("csv")))], f"profile{i}"))
    return Section("profiles", "Profiles", blocks) if blocks else None


def _profile_values(path):
    if not path or not os.path.isfile(path):
        return None
    with open(path, newline="", encoding="utf-8") as f:
        return np.array([float(r["T_C"]) if r.get("T_C") else np.nan
                         for r in csv.DictReader(f)], np.float64)


def _measurements(report) -> Section | None:
    pts = report.get("measurements") or []
    mk = report.get("markers")
    thermo = report.get("image_measurements") or []
    if not pts and not mk and not thermo:
        return None
    blocks = []
    if thermo:
        blocks.append(Table(
            ["measurement", "camera", "kind", "T_2D (°C)", "min (°C)", "max (°C)",
             "std (K)", "T_3D (°C)", "ΔT 3D−2D (K)", "angle (°)", "distance (m)"],
            [[r.get("name", ""), str(r.get("camera", "")), str(r.get("kind", "")).lower(),
              num(r.get("T_C") if r.get("T_C") is not None else r.get("mean_C")),
              num(r.get("min_C")), num(r.get("max_C")), num(r.get("std_K")),
              num(r.get("T_3D_C")), num(r.get("dT_3D_2D_K")), num(r.get("angle_deg"), ".1f"),
              num(r.get("distance_m"))] for r in thermo], "image_measurements",
            "Measurements on the thermograms (spot: T; box, ellipse, line: mean, min, max, "
            "std of the pixels), each linked to the model through its camera's lens: T_3D "
            "is the texture where the spot's (area's centre's) ray meets the surface."))
    if pts:
        blocks.append(Table(["point", "T (°C)", "views", "spread (K)", "best image",
                             "angle (°)", "x", "y", "z"],
                            [[p.get("name", ""), num(p.get("T")), num(p.get("views"), "d"),
                              num(p.get("spread")), str(p.get("best") or "–"),
                              num(p.get("angle"), ".1f")]
                             + [num(x, ".3f") for x in (p.get("xyz") or [None] * 3)]
                             for p in pts], "points",
                            "Measurement points on the thermal surface (Thermal Probe)."))
    if mk:
        blocks.append(Fields([("Image measurements of markers", num(mk.get("count"), "d")),
                              ("Reprojection RMS", num(mk.get("rms_px"), ".2f", "px"))],
                             "markers"))
        per = mk.get("per_marker") or {}
        if per:
            blocks.append(Table(["marker", "RMS (px)", "measurements"],
                                [[k, num(v.get("rms_px")), num(v.get("count"), "d")]
                                 for k, v in per.items()], "markers",
                                "Markers measured in the images, reprojected with the "
                                "cameras."))
    return Section("measurements", "Image measurements", blocks)


def _validation(report, files) -> Section | None:
    v = report.get("validation")
    if not v:
        return None
    sm = dict(v.get("summary") or {})
    blocks = [Text(f"Control points: {sm.pop('points', '–')} ("
                   + ", ".join(f"{k}: {n}" for k, n in sm.items())
                   + f"). Texture validated: {v.get('texture', '–')}. Residual = y - x, x "
                     "the reference; °C.")]
    cols = ("bias", "rmse", "sd", "mae", "max_abs", "r2", "slope", "intercept")
    for label, st in (("", v.get("statistics") or {}),
                      (" (corrected texture)",
                       ((v.get("corrected") or {}).get("statistics") or {}))):
        if not st:
            continue
        blocks.append(Table(["pair (y vs x)", "n", "bias", "RMSE", "SD", "MAE", "max |y-x|",
                             "R²", "slope", "intercept"],
                            [[k, num(s.get("n"), "d")] + [
                                num(s.get(c), ".4f" if c in ("r2", "slope") else ".3f")
                                for c in cols] for k, s in st.items()],
                            "validation" + ("_corrected" if label else ""),
                            f"Statistics{label}: bias = mean(y - x), RMSE = sqrt(mean((y - "
                            "x)²)), R² of the least-squares line."))
    fig = _figure_of(files.get("validation_png"), "Validation scatter plots (validation.png)",
                     "validation")
    if fig:
        blocks.append(fig)
    pts = v.get("points") or []
    if pts:
        blocks.append(Table(["id", "T_obs", "T_2D", "T_3D", "T_3D - T_obs", "view", "views",
                             "angle (°)", "status"],
                            [[str(p.get("id")), num(p.get("T_obs")), num(p.get("T_2D")),
                              num(p.get("T_3D")), num(p.get("dT_3D_obs"), "+.3f"),
                              str(p.get("view") or "–"), num(p.get("n_views"), "d"),
                              num(p.get("angle_deg"), ".1f"), str(p.get("status", ""))]
                             for p in pts], "control_points", "Control points (validation.csv)."))
    return Section("validation", "Radiometric validation", blocks)


def _texture(report, header) -> Section:
    fu = report.get("fusion") or {}
    formula = fu.get("formula") or header.get("thermal3d:formula") or ""
    blocks = [Text("Each texel's temperature is fused from the views that see it. A view is "
                   "used at a texel when: " + "; ".join(VIEW_TESTS) + ".")]
    if formula:
        blocks.append(Text(formula, "formula"))
    blocks.append(Table(["term", "meaning"], [list(t) for t in FORMULA_TERMS], "terms",
                        numeric=False))
    blocks.append(Text("No step changes a measured value's level unless harmonisation was "
                       "asked for: no seam levelling, colour balancing or histogram work."))
    chans = list(header.get("channels") or [])
    if not chans:
        chans = [c for c in CHANNELS if c not in ("T_corrected",)] + (
            ["T_corrected"] if report.get("radiometric_correction") else [])
    order = list(CHANNELS) + sorted(set(chans) - set(CHANNELS))
    blocks.append(Table(["channel", "holds"],
                        [[c, CHANNELS.get(c, "–")] for c in order if c in chans],
                        "channels", "temperature.exr's channels: the temperature and its "
                                    "provenance per texel (float32, lossless)"
                        + ("" if header else " (the EXR was not read; its usual channels)")
                        + ".", numeric=False))
    keep = {k: v for k, v in header.items() if str(k).startswith("thermal3d:")
            and k not in ("thermal3d:images", "thermal3d:formula")}
    if keep:
        blocks.append(Table(["header attribute", "value"],
                            [[k, _clip(str(v))] for k, v in keep.items()], "exr_header",
                            numeric=False))
    return Section("texture", "Fusion formula and provenance", blocks)


def _clip(s: str, n: int = 600) -> str:
    return s if len(s) <= n else s[:n] + " …"


def _warnings(report) -> Section | None:
    w = report.get("warnings") or []
    if not w:
        return None
    return Section("warnings", "Warnings", [Text(f"{i}. {x}") for i, x in enumerate(w, 1)])


def _files(report) -> Section | None:
    outs = report.get("outputs") or {}
    if not outs:
        return None
    return Section("files", "Files", [Table(["output", "file"],
                                            [[k, str(v)] for k, v in outs.items()],
                                            "outputs", numeric=False)])


# ------------------------------------------------------------------------------ HTML

#: nothing from anywhere but the page itself: images are data URIs, styles inline
CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
CSS = """
body{font-family:"DejaVu Sans",Verdana,Arial,sans-serif;font-size:10.5pt;color:#111;
max-width:190mm;margin:0 auto;padding:12mm 10mm;line-height:1.35}
header.title{border-bottom:2px solid #c0392b;margin-bottom:1em}
h1{font-size:20pt;margin:0 0 .2em}h3{font-size:11pt;margin:1em 0 .3em}
h2{font-size:14pt;margin:1.4em 0 .4em;border-bottom:1px solid #bbb;page-break-after:avoid}
p.sub{font-size:13pt;margin:0 0 .6em;color:#444}
table{border-collapse:collapse;margin:.5em 0 1em;font-size:9pt}
td,th{border:1px solid #bbb;padding:2px 5px;vertical-align:top}
th{background:#eee;text-align:left}table.num td{text-align:right}
table.num td:first-child{text-align:left}table.fields td:first-child{font-weight:bold;
background:#f6f6f6;width:38%}table.fields td{text-align:left}
caption{caption-side:bottom;text-align:left;font-size:8.5pt;color:#444;padding-top:2px}
figure{margin:.6em 0 1.2em;page-break-inside:avoid}figure img{max-width:100%;height:auto;
display:block}figcaption{font-size:8.5pt;color:#444}
pre{font-family:"DejaVu Sans Mono",Consolas,monospace;font-size:8.5pt;white-space:pre-wrap;
background:#f6f6f6;padding:6px;border:1px solid #ddd}p.note{font-size:8.5pt;color:#444}
nav ol{columns:2;font-size:9pt}footer{margin-top:2em;font-size:8pt;color:#666;
border-top:1px solid #bbb}tr{page-break-inside:avoid}
"""


def _e(s) -> str:
    return html.escape(str(s), quote=True)


def _html_block(b) -> str:
    if isinstance(b, Text):
        if b.kind == "formula":
            return f"<pre>{_e(b.text)}</pre>"
        if b.kind == "h2":
            return f"<h3>{_e(b.text)}</h3>"
        return f'<p{" class=note" if b.kind == "note" else ""}>{_e(b.text)}</p>'
    if isinstance(b, Fields):
        rows = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in b.rows)
        return f'<table class="fields" data-key="{_e(b.key)}">{rows}</table>'
    if isinstance(b, Table):
        head = "".join(f"<th>{_e(h)}</th>" for h in b.header)
        rows = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>"
                       for r in b.rows)
        cap = f"<caption>{_e(b.caption)}</caption>" if b.caption else ""
        cls = ' class="num"' if b.numeric else ""
        return (f'<table{cls} data-key="{_e(b.key)}">{cap}<thead><tr>{head}</tr></thead>'
                f"<tbody>{rows}</tbody></table>")
    if isinstance(b, Figure):
        src = "data:image/png;base64," + base64.b64encode(b.png).decode("ascii")
        w = f"{b.width * 100:.0f}%"
        return (f'<figure data-key="{_e(b.key)}"><img src="{src}" alt="{_e(b.caption)}" '
                f'width="{b.size[0]}" height="{b.size[1]}" style="width:{w}">'
                f"<figcaption>{_e(b.caption)}</figcaption></figure>")
    raise TypeError(f"unknown block {type(b).__name__}")


def render_html(doc: Document, page: str = "a4") -> str:
    """The report as one self-contained HTML page (nothing loaded from anywhere: the images
    are data URIs and the Content-Security-Policy allows no other source)."""
    w, h = PAGES[page]
    head = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in doc.header)
    nav = "".join(f'<li><a href="#{_e(s.key)}">{_e(s.title)}</a></li>' for s in doc.sections)
    body = "".join(f'<section id="{_e(s.key)}"><h2>{i}. {_e(s.title)}</h2>'
                   + "".join(_html_block(b) for b in s.blocks) + "</section>"
                   for i, s in enumerate(doc.sections, 1))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{CSP}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="{_e(doc.software)}">
<title>{_e(doc.title)}{' – ' + _e(doc.subtitle) if doc.subtitle else ''}</title>
<style>@page{{size:{w:g}mm {h:g}mm;margin:14mm}}{CSS}</style></head><body>
<header class="title"><h1>{_e(doc.title)}</h1><p class="sub">{_e(doc.subtitle)}</p>
<table class="fields" data-key="title">{head}</table></header>
<nav><ol>{nav}</ol></nav>
{body}
<footer>{_e(doc.software)} · report of {_e(doc.created)} · temperatures in °C</footer>
</body></html>
"""


# ------------------------------------------------------------------------------ writing

def write_report(out_dir: str, doc: Document, page: str = "a4", overwrite: bool = False,
                 hint: str | None = None) -> dict:
    """report.html and report.pdf of ``doc`` in ``out_dir`` (A4 or "letter" pages); neither
    replaces a file unless ``overwrite`` (SurveyError naming it, asked before anything is
    written). Returns {"html": path, "pdf": path, "pdf_bytes": size, "html_bytes": size}."""
    if page not in PAGES:
        raise SurveyError(f"unknown page size '{page}'.", hint="Choose a4 or letter.")
    paths = {"html": os.path.join(out_dir, "report.html"),
             "pdf": os.path.join(out_dir, "report.pdf")}
    for p in paths.values():
        if hint:
            check_new(p, overwrite, "the report", hint=hint)
        else:
            check_new(p, overwrite, "the report")
    text = render_html(doc, page).encode("utf-8")
    pdf = report_pdf.render_pdf(doc, page)
    try:
        write_bytes_atomic(paths["pdf"], pdf)
        write_bytes_atomic(paths["html"], text)
    except OSError as e:
        raise SurveyError(f"cannot write the report ({e.strerror or e}).", e.filename,
                          hint="Check that the folder exists and is writable.") from None
    return {**paths, "pdf_bytes": len(pdf), "html_bytes": len(text)}
