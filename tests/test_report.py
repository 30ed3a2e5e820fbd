"""The survey report (report.html, report.pdf): its numbers are those of report.json and
rois.csv, every figure is a real image, the HTML is self-contained and renders in headless
Chromium, the PDF's pages render with pdftoppm on A4 or Letter; the batch's --report on the
demo-sized synthetic survey (12 cameras of 320 x 256) and Inspect > Deliver > Survey Report.

Chromium and pdftoppm come from scripts/setup_web_tests.sh; without them those tests FAIL
(saying so) unless THERMAL3D_SKIP_WEB_TESTS=1 skips them on purpose.
"""

from __future__ import annotations

import base64
import csv
import html.parser
import io
import json
import os
import re
import shutil
import subprocess
import time

import cv2
import numpy as np
import pytest

from addon.errors import SurveyError
from helpers.env import ROOT, python_script_cmd
from helpers.synthetic_thermal import smooth_points, write_survey

SETUP = "scripts/setup_web_tests.sh"
SKIP_ENV = "THERMAL3D_SKIP_WEB_TESTS"
A4_PT, LETTER_PT = (595.28, 841.89), (612.0, 792.0)


# ---------------------------------------------------------------------------- reading back

class _Tables(html.parser.HTMLParser):
    """The tables of a report page by their data-key: rows of cell texts; the images'
    sources; every href/src; the section ids."""

    def __init__(self):
        super().__init__()
        self.tables, self.images, self.links, self.sections = {}, [], [], []
        self._table = self._row = self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for k in ("href", "src"):
            if k in a:
                self.links.append(a[k])
        if tag == "table":
            self._table = self.tables.setdefault(a.get("data-key", ""), [])
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "img":
            self.images.append(a)
        elif tag == "section":
            self.sections.append(a.get("id"))

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self._table.append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def read_html(path) -> _Tables:
    p = _Tables()
    with open(path, encoding="utf-8") as f:
        p.feed(f.read())
    return p


def fields(page: _Tables, key: str) -> dict:
    return {r[0]: r[1] for r in page.tables[key]}


def table(page: _Tables, key: str) -> list[dict]:
    head, *rows = page.tables[key]
    return [dict(zip(head, r)) for r in rows]


NUM = re.compile(r"[-+]?\d+(?:\.\d+)?")


def nums(text: str) -> list[float]:
    return [float(x) for x in NUM.findall(text)]


def pdf_text(path) -> str:
    from pypdf import PdfReader

    return "\n".join(p.extract_text() for p in PdfReader(str(path)).pages)


def check_numbers(page: _Tables, text: str, rep: dict, rois_csv: str | None = None) -> None:
    """The HTML's and the PDF's numbers are report.json's (and rois.csv's), to the digits
    shown: coverage, the temperature range, the region means, the validation's bias."""
    cov = rep["coverage"]
    s = fields(page, "summary")
    assert nums(s["Surface seen (coverage)"])[0] == pytest.approx(cov["fraction"] * 100,
                                                                  abs=0.005)
    lo, hi = nums(s["Temperature range (T)"])
    assert lo == pytest.approx(cov["temperature_min_C"], abs=0.005)
    assert hi == pytest.approx(cov["temperature_max_C"], abs=0.005)
    c = fields(page, "coverage")
    assert int(c["Texels seen"]) == cov["texels_seen"] and int(c["Texels"]) == cov["texels"]
    for line in (f"Surface seen (coverage) {cov['fraction'] * 100:.2f} %",
                 f"{cov['temperature_min_C']:.2f} to {cov['temperature_max_C']:.2f} °C"):
        assert line in text, line
    if rep.get("rois"):
        rows = {r["region"]: r for r in table(page, "regions")}
        truth = {r["name"]: r for r in rep["rois"]}
        if rois_csv:
            with open(rois_csv, newline="", encoding="utf-8") as f:
                csv_rows = {r["name"]: r for r in csv.DictReader(f)}
            assert set(csv_rows) == set(truth)
            for k, r in csv_rows.items():
                assert float(r["mean_C"]) == pytest.approx(truth[k]["mean"], abs=1e-9)
        assert set(rows) == set(truth)
        for k, r in rows.items():
            for col, key in (("mean (°C)", "mean"), ("min (°C)", "min"), ("max (°C)", "max"),
                             ("area (m²)", "area_m2"), ("std (K)", "std")):
                assert float(r[col]) == pytest.approx(truth[k][key], abs=0.005), (k, col)
            line = " ".join([k] + [f"{truth[k][x]:.2f}" for x in (
                "area_m2", "area_seen_m2", "min", "max", "mean", "median", "std")])
            assert line in text, line
    if rep.get("validation"):
        st = rep["validation"]["statistics"]
        rows = {r["pair (y vs x)"]: r for r in table(page, "validation")}
        for pair, s in st.items():
            assert float(rows[pair]["bias"]) == pytest.approx(s["bias"], abs=0.0005)
            assert float(rows[pair]["RMSE"]) == pytest.approx(s["rmse"], abs=0.0005)
            assert f"{pair} {s['n']} {s['bias']:.3f} {s['rmse']:.3f}" in text, pair
    for a in rep.get("alarms") or []:
        got = fields(page, f"alarm:{a['name']}")
        assert nums(got["Area"])[0] == pytest.approx(a["area_m2"], abs=0.005)


def decoded_images(page: _Tables) -> list[np.ndarray]:
    """Every <img> of the page decoded from its data URI (all of them are PNG data URIs)."""
    out = []
    for a in page.images:
        src = a["src"]
        assert src.startswith("data:image/png;base64,"), src[:60]
        data = base64.b64decode(src.split(",", 1)[1])
        assert len(data) > 0
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.size > 0
        assert (int(a["width"]), int(a["height"])) == (img.shape[1], img.shape[0])
        out.append(img)
    return out


def assert_not_uniform(img: np.ndarray, what: str) -> None:
    colours = np.unique(img.reshape(-1, img.shape[-1] if img.ndim == 3 else 1), axis=0)
    assert len(colours) > 16, (what, len(colours))


# ---------------------------------------------------------------------------- tools

def _tool(name: str, env: str | None = None) -> str:
    path = os.environ.get(env, "") if env else ""
    path = path or (f"/usr/bin/{name}" if os.access(f"/usr/bin/{name}", os.X_OK)
                    else shutil.which(name) or "")
    if not path or not os.access(path, os.X_OK):
        if os.environ.get(SKIP_ENV) == "1":
            pytest.skip(f"{name} is missing; skipped because {SKIP_ENV}=1")
        pytest.fail(f"{name} is missing: run {SETUP} first (idempotent), or set {SKIP_ENV}=1 "
                    "to skip these tests explicitly.", pytrace=False)
    return path


def render_pdf_pages(pdf, out_dir) -> list[np.ndarray]:
    """Every page of ``pdf`` rendered by pdftoppm at 40 dpi: [(H, W, 3) uint8]."""
    exe = _tool("pdftoppm")
    r = subprocess.run([exe, "-r", "40", "-png", str(pdf), os.path.join(str(out_dir), "page")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "Error" not in r.stderr, r.stderr
    files = sorted(f for f in os.listdir(out_dir) if f.startswith("page"))
    return [cv2.imread(os.path.join(str(out_dir), f)) for f in files]


def screenshot_html(path, out_png) -> np.ndarray:
    """The page rendered by headless Chromium (no network: every host resolves nowhere)."""
    exe = _tool("chromium", "THERMAL3D_CHROMIUM")
    r = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        "--host-resolver-rules=MAP * ~NOTFOUND", "--window-size=1000,3000",
                        f"--screenshot={out_png}", "file://" + os.path.abspath(path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    img = cv2.imread(str(out_png))
    assert img is not None
    return img


def pdf_pages(path):
    from pypdf import PdfReader

    return PdfReader(str(path)).pages


# ---------------------------------------------------------------------------- engine

@pytest.fixture(scope="module")
def engine_job(tmp_path_factory):
    """The pipeline (no Blender) on a small synthetic survey, with regions, an emissivity
    correction, a band, an alarm, an orthophoto and the validation: its output folder,
    report.json (dict) and network."""
    from addon import pipeline
    from addon.background import drain
    from addon.inspection import alarms, validation_job
    from addon.texturing.job import TexturingOptions

    base = tmp_path_factory.mktemp("report_engine")
    s = write_survey(str(base / "survey"), n_views=8, width=160, height=128, supersample=1,
                     seed=3, ground=False)
    scene, net = s["scene"], s["network"]
    out = base / "job"
    out.mkdir()
    rois = {"regions": [{"name": "south wall", "faces": np.flatnonzero(scene.side == 0).tolist()},
                        {"name": "roof", "faces": np.flatnonzero(scene.side == 4).tolist()}],
            "above": [20.0], "below": [12.0]}
    opts = pipeline.JobOptions(
        texturing=TexturingOptions(texel_size=0.08),
        correction=pipeline.Correction(reflected_C=5.0, emissivity=0.93),
        display=pipeline.Display(bands=[alarms.parse_isotherm("20::red")],
                                 alarms=[alarms.parse_alarm("dewpoint:20:60")]),
        rois=rois, deliverables=pipeline.Deliverables(ortho=True, ortho_pixel_mm=50.0,
                                                      report=True))
    job = drain(pipeline.job_steps(net, scene.vertices, scene.faces, s["colmap_celsius"], opts,
                                   exr_path=str(out / "temperature.exr")))
    done = pipeline.deliver(job, scene.vertices, scene.faces, net, str(out), opts, None, "mesh")
    files = pipeline.write_files(job, str(out), opts)
    points = {f"P{n + 1}": {"xyz": p, "T_obs": float(scene.temperature(p[None])[0])}
              for n, (p, _) in enumerate(smooth_points(n_per_side=2, seed=4).values())}
    res = job.texturing
    val = validation_job.run(points, net, res.images, scene.vertices, scene.faces, res.atlas,
                             res.channels["T"], str(out), {"fusion": "weighted"})
    extra = {"validation": val, "outputs": {"exr": str(out / "temperature.exr"),
                                            "colourbar": files["colourbar"]}}
    for key, entry in done.items():
        extra["outputs"][key] = entry.pop("path")
        extra[key] = entry
    rep = json.loads(json.dumps(pipeline.report(job, opts, extra), default=float))
    return {"out": out, "report": rep, "network": net, "survey": s}


def _gradient_view(path) -> str:
    y, x = np.mgrid[0:240, 0:320]
    img = np.zeros((240, 320, 4), np.uint8)
    img[..., 0], img[..., 1], img[..., 3] = x * 255 // 319, y * 255 // 239, 255
    img[100:140, 140:180, 3] = 0                                # a transparent hole
    cv2.imwrite(str(path), img[..., [2, 1, 0, 3]])
    return str(path)


@pytest.mark.engine
def test_engine_report_numbers_and_figures(engine_job, tmp_path):
    """compose + write_report from the pipeline's report.json: the numbers of report.json
    and rois.csv in both files, every figure a decodable, non-uniform PNG, the A4 pages."""
    from addon.delivery import report as R

    rep, out = engine_job["report"], engine_job["out"]
    view = R.View(_gradient_view(tmp_path / "view.png"), "camera", "TIR_0001")
    doc = R.compose(rep, R.files_in(str(out)), [view], engine_job["network"], name="synthetic")
    t = time.perf_counter()
    res = R.write_report(str(tmp_path), doc)
    took = time.perf_counter() - t
    page = read_html(res["html"])
    text = pdf_text(res["pdf"])
    check_numbers(page, text, rep, str(out / "rois.csv"))
    imgs = decoded_images(page)
    # the view (with its legend), the orthophoto, the validation plot
    assert len(imgs) == 3
    for img, a in zip(imgs, page.images):
        assert_not_uniform(img, a["alt"])
    view_img = imgs[0]
    assert view_img.shape[0] == 240 and view_img.shape[1] > 320      # the legend beside it
    assert (view_img[120, 160] == 255).all()                        # transparency on white
    assert {"summary", "views", "survey", "parameters", "coverage", "orthophoto", "regions",
            "alarms", "validation", "texture", "files"} <= set(page.sections)
    assert "harmonisation" not in page.sections and "profiles" not in page.sections
    pages = pdf_pages(res["pdf"])
    assert [round(float(x), 2) for x in pages[0].mediabox[2:]] == list(A4_PT)
    assert sum(len(p.images) for p in pages) == 3
    assert res["pdf_bytes"] == os.path.getsize(res["pdf"]) and took < 30


@pytest.mark.engine
def test_letter_pages_and_no_overwrite(engine_job, tmp_path):
    from addon.delivery import report as R

    doc = R.compose(engine_job["report"], R.files_in(str(engine_job["out"])),
                    network=engine_job["network"])
    res = R.write_report(str(tmp_path), doc, "letter")
    pages = pdf_pages(res["pdf"])
    assert all([round(float(x), 2) for x in p.mediabox[2:]] == list(LETTER_PT) for p in pages)
    assert "size:215.9mm 279.4mm" in open(res["html"], encoding="utf-8").read()
    before = open(res["pdf"], "rb").read()
    os.remove(res["html"])
    with pytest.raises(SurveyError, match="already exists"):
        R.write_report(str(tmp_path), doc, "a4")
    assert open(res["pdf"], "rb").read() == before and not os.path.exists(res["html"])
    R.write_report(str(tmp_path), doc, "a4", overwrite=True)
    assert [round(float(x), 2) for x in pdf_pages(res["pdf"])[0].mediabox[2:]] == list(A4_PT)
    with pytest.raises(SurveyError, match="page size"):
        R.write_report(str(tmp_path), doc, "a3", overwrite=True)


@pytest.mark.engine
def test_sections_of_what_the_job_made(engine_job, tmp_path):
    """A job without regions, validation, orthophoto or alarms has no such sections; one with
    harmonisation, markers and measurement points has them; the survey date and camera come
    from the images' EXIF when report.json has none."""
    from addon.delivery import report as R

    rep = {k: v for k, v in engine_job["report"].items()
           if k not in ("rois", "validation", "orthophoto", "alarms", "isotherms")}
    page = _page_of(R.compose(rep, {}, network=engine_job["network"]), tmp_path / "a")
    assert not {"regions", "validation", "orthophoto", "alarms", "views", "measurements",
                "harmonisation"} & set(page.sections)
    keys = list(rep["images"])
    rep["harmonisation"] = {"mode": "offsets", "model": "T' = T + offset", "anchor": "mean",
                            "images": {k: {"offset_K": 0.25 * i, "offset_std_K": 0.01,
                                           "samples": 100} for i, k in enumerate(keys)}}
    rep["markers"] = {"rms_px": 0.61, "count": 12, "per_marker": {"M1": {"rms_px": 0.6,
                                                                         "count": 12}}}
    rep["measurements"] = [{"name": "P1 17.20 °C", "T": 17.2, "views": 3, "spread": 0.1,
                            "best": keys[0], "angle": 12.0, "xyz": [0.0, -4.0, 2.0]}]
    meta = {k: {} for k in keys}
    meta[keys[0]] = {"make": "Workswell", "model": "WIRIS Pro", "capture_time":
                     "2024:01:10 22:18:41"}
    meta[keys[1]] = {"make": "Workswell", "model": "WIRIS Pro", "capture_time":
                     "2024:01:10 22:24:55"}
    page = _page_of(R.compose(rep, {}, network=engine_job["network"], metadata=meta),
                    tmp_path / "b")
    assert {"harmonisation", "measurements"} <= set(page.sections)
    offsets = {r["image"]: float(r["offset (K)"]) for r in table(page, "offsets")}
    assert offsets[keys[3]] == pytest.approx(0.75)
    assert table(page, "points")[0]["T (°C)"] == "17.20"
    assert "image_measurements" not in page.tables
    # the thermogram measurements (Image Editor), each with its 3D link
    rep["image_measurements"] = [
        {"name": "Sp1", "camera": "TIR_0001", "kind": "SPOT", "T_C": 16.4, "T_3D_C": 16.5,
         "dT_3D_2D_K": 0.1, "angle_deg": 21.0, "distance_m": 7.25},
        {"name": "Bx1", "camera": "TIR_0002", "kind": "BOX", "T_C": None, "mean_C": 15.2,
         "min_C": 12.0, "max_C": 18.5, "std_K": 1.3, "T_3D_C": None}]
    page = _page_of(R.compose(rep, {}, network=engine_job["network"], metadata=meta),
                    tmp_path / "c")
    im = table(page, "image_measurements")
    assert [r["measurement"] for r in im] == ["Sp1", "Bx1"]
    assert (im[0]["T_2D (°C)"], im[0]["T_3D (°C)"], im[0]["distance (m)"]) == (
        "16.40", "16.50", "7.25")
    assert (im[1]["T_2D (°C)"], im[1]["max (°C)"], im[1]["std (K)"], im[1]["T_3D (°C)"]) == (
        "15.20", "18.50", "1.30", "–")
    head = fields(page, "title")
    assert head["Survey date"] == "2024:01:10 22:18:41 to 2024:01:10 22:24:55"
    assert "Workswell WIRIS Pro (2 images)" in fields(page, "survey")["Camera (from the images)"]


def _page_of(doc, folder) -> _Tables:
    from addon.delivery import report as R

    os.makedirs(folder)
    return read_html(R.write_report(str(folder), doc)["html"])


@pytest.mark.engine
def test_pdf_text_without_glyphs_is_spelled_out():
    from addon.delivery import report_pdf

    report_pdf.register_fonts()
    assert report_pdf.pdf_text("ΔT ≤ 2 °C, θ < 75°, ε 0.93, σ") == "∆T ≤ 2 °C, theta < 75°, " \
                                                                 "eps 0.93, sigma"
    assert report_pdf.pdf_text("x → y", mono=True) == "x -> y"


# ---------------------------------------------------------------------------- the batch

@pytest.fixture(scope="module")
def batch_job(tmp_path_factory):
    """The batch with --report on the demo-sized synthetic survey (12 cameras, 320 x 256),
    with regions, control points with T_obs, an orthophoto, harmonisation, an emissivity
    correction, a band and an alarm."""
    base = tmp_path_factory.mktemp("report_batch")
    s = write_survey(str(base / "survey"), n_views=12, width=320, height=256, supersample=2,
                     seed=3, ground=False)
    scene = s["scene"]
    (base / "rois.json").write_text(json.dumps(
        {"regions": [{"name": "south wall", "faces": np.flatnonzero(scene.side == 0).tolist()},
                     {"name": "roof", "faces": np.flatnonzero(scene.side == 4).tolist()}],
         "above": [20], "below": [12]}))
    with open(base / "control.csv", "w", encoding="utf-8") as f:
        f.write("id,x,y,z,T_obs\n")
        for n, (p, _) in enumerate(smooth_points(n_per_side=3, seed=4).values()):
            f.write(f"P{n + 1},{p[0]:.4f},{p[1]:.4f},{p[2]:.4f},"
                    f"{float(scene.temperature(p[None])[0]):.3f}\n")
    out = base / "job"
    cmd = python_script_cmd(
        os.path.join(ROOT, "scripts", "thermal_batch.py"), "--cameras", s["sparse"],
        "--images", s["colmap_ck"], "--mesh", s["mesh"], "--out", str(out),
        "--roi", str(base / "rois.json"), "--control", str(base / "control.csv"), "--ortho",
        "--ortho-pixel", "40", "--harmonise", "offsets", "--emissivity", "0.93",
        "--reflected-temperature", "5", "--isotherm", "20::red", "--alarm", "dewpoint:20:60",
        "--palette", "iron", "--report")
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    took = time.perf_counter() - t
    assert r.returncode == 0, r.stderr[-3000:]
    return {"out": out, "report": json.loads((out / "report.json").read_text()), "cmd": cmd,
            "stderr": r.stderr, "seconds": took}


@pytest.mark.blender
def test_batch_report_files_and_record(batch_job):
    out, rep = batch_job["out"], batch_job["report"]
    sr = rep["survey_report"]
    assert sr["html"] == str(out / "report.html") and sr["pdf"] == str(out / "report.pdf")
    assert rep["outputs"]["report_html"] == sr["html"] and sr["page"] == "a4"
    assert [v["kind"] for v in sr["views"]] == ["overall", "camera", "camera"]
    assert sr["render"]["engine"] == "CYCLES" and sr["render"]["view_transform"] == "Standard"
    assert sr["pdf_bytes"] == os.path.getsize(out / "report.pdf") < 8_000_000
    assert rep["timings_s"]["survey report"] == pytest.approx(sum(sr["timings_s"].values()))
    print(f"\nsurvey report: {sum(sr['timings_s'].values()):.1f} s "
          f"({sr['timings_s']['render views']:.1f} s rendering 3 views), PDF "
          f"{sr['pdf_bytes'] / 1e6:.2f} MB, HTML {sr['html_bytes'] / 1e6:.2f} MB; "
          f"job {batch_job['seconds']:.1f} s")
    assert "wrote " + str(out / "report.html") in batch_job["stderr"]
    # a second run refuses before writing anything
    before = (out / "report.pdf").read_bytes()
    r = subprocess.run(batch_job["cmd"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 2 and "already exists" in r.stderr
    assert (out / "report.pdf").read_bytes() == before


@pytest.mark.blender
def test_batch_report_numbers(batch_job):
    out = batch_job["out"]
    page = read_html(out / "report.html")
    check_numbers(page, pdf_text(out / "report.pdf"), batch_job["report"],
                  str(out / "rois.csv"))
    lenses = table(page, "lenses")
    assert lenses[0]["images"] == "12" and lenses[0]["size (px)"] == "320 x 256"
    assert len(table(page, "offsets")) == 12                 # harmonisation per image


@pytest.mark.blender
def test_batch_report_figures_are_renders_in_the_legend_colours(batch_job):
    """Every figure decodes and is not uniform; the rendered views show palette colours of
    the legend beside them (the Standard view transform), not a tone-mapped image."""
    from addon.display.palettes import palette_lut

    out = batch_job["out"]
    page = read_html(out / "report.html")
    imgs = decoded_images(page)
    keys = [a["alt"] for a in page.images]
    assert len(imgs) == 5, keys        # 3 views, the orthophoto, the validation plot
    for img, k in zip(imgs, keys):
        assert_not_uniform(img, k)
    lut = palette_lut("iron", 256).astype(np.int64)
    band, alarm = np.array([255, 0, 0]), np.array([0, 128, 255])
    for img in imgs[:3]:
        rgb = img[..., ::-1].astype(np.int64)[:, :int(img.shape[1] * 0.8)]
        px = rgb[(rgb != 255).any(-1)].reshape(-1, 3)[::7]
        d = np.abs(px[:, None, :] - np.vstack([lut, band, alarm])[None]).max(-1).min(1)
        assert np.mean(d <= 6) > 0.8, np.percentile(d, [50, 80, 95])
    for p in pdf_pages(out / "report.pdf"):
        for im in p.images:
            assert len(im.data) > 0


@pytest.mark.blender
def test_batch_report_html_is_offline_and_renders_in_chromium(batch_job, tmp_path):
    out = batch_job["out"]
    text = (out / "report.html").read_text(encoding="utf-8")
    page = read_html(out / "report.html")
    assert all(link.startswith(("data:", "#")) for link in page.links), \
        [x[:60] for x in page.links if not x.startswith(("data:", "#"))]
    assert "default-src 'none'" in text and "<script" not in text and "<link" not in text
    assert not re.search(r"url\(|@import|https?://", text.split("<body>", 1)[0])
    shot = screenshot_html(out / "report.html", tmp_path / "shot.png")
    assert_not_uniform(shot, "screenshot")
    red = (shot[..., 2] > 200) & (shot[..., 1] < 60) & (shot[..., 0] < 60)
    assert red.sum() > 1000                       # the views' isotherm band, on screen


@pytest.mark.blender
def test_batch_report_pdf_pages_render(batch_job, tmp_path):
    out = batch_job["out"]
    pages = render_pdf_pages(out / "report.pdf", tmp_path)
    assert len(pages) == len(pdf_pages(out / "report.pdf")) >= 5
    for i, img in enumerate(pages):
        assert img is not None and img.shape[0] > img.shape[1]           # portrait
        assert_not_uniform(img, f"page {i + 1}")
    h, w = pages[0].shape[:2]
    assert abs(h / w - 297 / 210) < 0.01                                # A4


# ---------------------------------------------------------------------------- Blender

@pytest.fixture(scope="module")
def small_survey(tmp_path_factory):
    return write_survey(str(tmp_path_factory.mktemp("report_op")), n_views=8, width=160,
                        height=128, supersample=1, seed=3, ground=False)


def test_survey_report_operator(blank, small_survey, tmp_path):
    """Inspect > Deliver > Survey Report on a projected object with a region, measurement
    points and a line profile: the files in the chosen folder (Letter pages), the scene's
    region, points and profile in them, the scene's render settings as they were, never
    replaced without Overwrite."""
    from helpers.blender_scene import import_survey

    bpy = blank
    _, coll = import_survey(bpy, small_survey)
    assert bpy.ops.thermal3d.project(survey=coll, image_dir=small_survey["colmap_celsius"],
                                     output_dir=str(tmp_path / "job")) == {"FINISHED"}
    obj = next(o for o in bpy.data.objects if o.name.endswith(" thermal"))
    bpy.context.view_layer.objects.active = obj
    scene = bpy.context.scene
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.object.mode_set(mode="OBJECT")
    assert bpy.ops.thermal3d.roi_add(source="SELECTED", name="all faces") == {"FINISHED"}
    assert bpy.ops.thermal3d.measure_point(location=(0.0, -4.0, 3.0)) == {"FINISHED"}
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.thermal3d.measure_point(location=(3.0, -4.0, 3.0)) == {"FINISHED"}
    bpy.context.view_layer.objects.active = obj
    for o in scene.objects:
        o.select_set("thermal3d_probe" in o)
    profile = tmp_path / "profile.csv"
    assert bpy.ops.thermal3d.profile(filepath=str(profile)) == {"FINISHED"}
    before = (scene.render.engine, scene.render.resolution_x, scene.camera,
              scene.view_settings.view_transform, scene.render.filepath)
    folder = tmp_path / "report"
    assert bpy.ops.thermal3d.survey_report(output_dir=str(folder), page="letter", cameras=1,
                                           width=320, samples=2) == {"FINISHED"}
    assert before == (scene.render.engine, scene.render.resolution_x, scene.camera,
                      scene.view_settings.view_transform, scene.render.filepath)
    page = read_html(folder / "report.html")
    region = json.loads(scene.thermal3d_regions[0].stats_json)
    row = table(page, "regions")[0]
    assert row["region"] == "all faces"
    assert float(row["mean (°C)"]) == pytest.approx(region["mean"], abs=0.005)
    pts = table(page, "points")
    assert len(pts) == 2 and all(p["T (°C)"] != "–" for p in pts)
    with open(profile, newline="", encoding="utf-8") as f:
        T = np.array([float(r["T_C"]) for r in csv.DictReader(f) if r["T_C"]])
    prof = fields(page, "profile1")
    assert nums(prof["Min / mean / max"]) == pytest.approx([T.min(), T.mean(), T.max()],
                                                           abs=0.005)
    assert any(a["alt"].startswith("Profile 1") for a in page.images)
    assert len([a for a in page.images if a["alt"].startswith("View")]) == 2
    for img, a in zip(decoded_images(page), page.images):
        assert_not_uniform(img, a["alt"])
    pages = pdf_pages(folder / "report.pdf")
    assert [round(float(x), 2) for x in pages[0].mediabox[2:]] == list(LETTER_PT)
    text = pdf_text(folder / "report.pdf")
    assert "all faces" in text and f"{region['mean']:.2f}" in text
    # never replaced without Overwrite
    old = (folder / "report.pdf").read_bytes()
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.thermal3d.survey_report(output_dir=str(folder), cameras=0, overall=False)
    assert (folder / "report.pdf").read_bytes() == old
    assert bpy.ops.thermal3d.survey_report(output_dir=str(folder), cameras=0, overall=True,
                                           width=200, samples=1, overwrite=True) == {"FINISHED"}
    assert (folder / "report.pdf").read_bytes() != old
    assert io.BytesIO((folder / "report.pdf").read_bytes()).read(5) == b"%PDF-"
