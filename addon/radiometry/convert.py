"""Radiometric images converted for other tools: °C TIFFs, and 8-bit JPEGs to align. No bpy.

Every image the projection can read (:func:`addon.radiometry.rasters.read_radiometric`: TIFFs
by the units rules, Workswell WIRIS by its camera rule, FLIR R-JPEGs, DJI R-JPEGs with DJI's
SDK) becomes, under its own stem, in the output folder DIR:

* ``DIR/<stem>.tiff`` (``tiff``): float32 °C, NaN where unusable, one strip, uncompressed;
  GDAL metadata (tag 42112) with the band's unit as GDAL writes it (``degC``: this reader
  reads the file back as °C from it, no rule needed), nodata NaN (tag 42113) and the
  conversion's record (source
  file, units rule, scale, offset, where the rule came from, camera, capture time), the same
  record as JSON in the ImageDescription, and the source's EXIF (Make, Model, capture time,
  focal length and focal-plane resolution, GPS, XMP) in the TIFF's own Exif and GPS IFDs;
* ``DIR/sfm/<stem>.jpg`` (``sfm``): 8-bit grey for COLMAP or Metashape to align: the °C image
  mapped to 0-255 by its 1st-99th percentile, NaN to 0, then contrast-limited adaptive
  histogram equalisation (OpenCV CLAHE, clip limit 2, 8 x 8 tiles), NaN pixels 0 again;
  with the source's EXIF in an APP1 segment (a JPEG source's segment copied as it is, its
  pixel dimensions and focal-plane resolution made the image's; a TIFF source's IFDs written
  as an Exif block) and its XMP. Same stems, so the cameras an alignment of the JPEGs
  produces find their radiometric files (addon.images.files.match_radiometric:
  ``<stem>.jpg`` -> ``DIR/<stem>.tiff``).

:func:`convert_many` checks everything before it writes anything: the options, that no two
inputs share a stem, that no output would replace its own source, and that no output exists
(unless ``overwrite``). Then each image is converted on its own: one that cannot be read is
reported (its SurveyError names it) and the others are converted. Each file is written whole
or not at all (addon.outputs.atomic_file).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from .. import __version__
from ..errors import SurveyError
from ..images import exif as exiflib
from ..outputs import check_new, jsonable, write_bytes_atomic
from .rasters import read_radiometric, user_interpretation

CONVERTER = f"Thermal 3D {__version__} (addon.radiometry.convert)"
#: the band unit written in the GDAL metadata (UNITTYPE): rasters.read_radiometric reads °C
UNIT_TYPE = "degC"
#: CLAHE of the alignment JPEGs
CLAHE_CLIP = 2.0
CLAHE_TILES = (8, 8)
SFM_PERCENTILES = (1.0, 99.0)
JPEG_QUALITY = 95
SFM_FOLDER = "sfm"
#: what a folder's files must end with to be converted (files named one by one are all tried)
FOLDER_EXTS = (".tif", ".tiff", ".jpg", ".jpeg")
OVERWRITE_HINT = "Choose another output folder or pass --overwrite."


@dataclass
class Conversion:
    """What :func:`convert_many` did."""

    out_dir: str
    records: list[dict] = field(default_factory=list)      # one per converted image
    failed: list[SurveyError] = field(default_factory=list)  # one per image not converted
    skipped: list[str] = field(default_factory=list)       # folder entries that are no image

    @property
    def n_inputs(self) -> int:
        return len(self.records) + len(self.failed)

    def failed_names(self) -> list[str]:
        return [os.path.basename(e.path) if e.path else str(e) for e in self.failed]

    def summary(self) -> str:
        """One line: how many were converted into what, which failed."""
        n_tiff = sum(1 for r in self.records if r.get("tiff"))
        n_sfm = sum(1 for r in self.records if r.get("sfm"))
        line = (f"converted {len(self.records)} of {self.n_inputs} images into {self.out_dir}"
                f" ({n_tiff} °C TIFFs, {n_sfm} SfM JPEGs)")
        if self.failed:
            line += f"; {len(self.failed)} failed: " + ", ".join(self.failed_names())
        if self.skipped:
            n = len(self.skipped)
            line += f"; {n} file{'s' if n != 1 else ''} in the folders skipped (not .tif, " \
                    f".tiff, .jpg or .jpeg)"
        return line


def output_paths(path, out_dir, tiff: bool = True, sfm: bool = False) -> dict[str, str]:
    """{"tiff": DIR/<stem>.tiff, "sfm": DIR/sfm/<stem>.jpg}, those asked for."""
    stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    out = {}
    if tiff:
        out["tiff"] = os.path.join(out_dir, stem + ".tiff")
    if sfm:
        out["sfm"] = os.path.join(out_dir, SFM_FOLDER, stem + ".jpg")
    return out


def expand_inputs(inputs) -> tuple[list[str], list[str]]:
    """(files to convert, folder entries skipped): a folder gives its files that end in
    FOLDER_EXTS (not its sub-folders or hidden files), in name order; a file is taken as it
    is (also one that does not exist: it is reported by name when read). Each file once."""
    files, skipped, seen = [], [], set()

    def take(p):
        key = os.path.normcase(os.path.realpath(p))
        if key not in seen:
            seen.add(key)
            files.append(p)

    for item in map(os.fspath, inputs):
        if not os.path.isdir(item):
            take(item)
            continue
        for name in sorted(os.listdir(item)):
            p = os.path.join(item, name)
            if name.startswith(".") or not os.path.isfile(p):
                continue
            if name.lower().endswith(FOLDER_EXTS):
                take(p)
            else:
                skipped.append(p)
    return files, skipped


def check_outputs(files, out_dir, tiff: bool = True, sfm: bool = False,
                  overwrite: bool = False, hint: str = OVERWRITE_HINT) -> dict[str, dict]:
    """{input: its output paths} once it is known that writing them is safe: SurveyError
    when the output folder is a file, when two inputs share a stem (case-insensitively: one
    output would replace the other; and a case-insensitive match finds either), when an
    output would be one of the inputs, or, without ``overwrite``, when any output exists
    (the first named, with how many)."""
    out_dir = os.fspath(out_dir)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise SurveyError("the output folder is a file.", out_dir,
                          hint="Give a folder (it is made when it does not exist).")
    plan, stems = {}, {}
    for p in files:
        stem = os.path.splitext(os.path.basename(p))[0].lower()
        if stem in stems:
            raise SurveyError(f"two inputs have the stem '{stem}': {stems[stem]} and {p}; "
                              f"their outputs would be the same files.", p,
                              hint="Rename one, or convert them into different folders.")
        stems[stem] = p
        plan[p] = output_paths(p, out_dir, tiff, sfm)
    sources = {os.path.normcase(os.path.realpath(p)): p for p in files}
    existing = []
    for p, outs in plan.items():
        for o in outs.values():
            src = sources.get(os.path.normcase(os.path.realpath(o)))
            if src is not None:
                raise SurveyError("an output would replace its own source image.", src,
                                  hint="Choose an output folder that is not the input folder.")
            if os.path.lexists(o):
                existing.append(o)
    if existing and not overwrite:
        more = f" ({len(existing)} of the outputs exist; nothing was written)" \
            if len(existing) > 1 else " (nothing was written)"
        raise SurveyError(f"the output already exists{more}.", existing[0], hint=hint)
    return plan


def sfm_image(celsius: np.ndarray) -> tuple[np.ndarray, dict]:
    """(uint8 image, how it was made) for alignment: the °C image mapped to 0-255 by its
    SFM_PERCENTILES of the usable pixels, NaN to 0, then CLAHE (CLAHE_CLIP, CLAHE_TILES);
    the NaN pixels are 0 in the result too."""
    import cv2

    c = np.asarray(celsius, np.float32)
    ok = np.isfinite(c)
    lin = np.zeros(c.shape, np.uint8)
    lo = hi = None
    if ok.any():
        lo, hi = (float(v) for v in np.percentile(c[ok], SFM_PERCENTILES))
        if hi > lo:
            lin[ok] = np.clip(np.rint((c[ok] - lo) * (255.0 / (hi - lo))), 0, 255)
    out = cv2.createCLAHE(clipLimit=CLAHE_CLIP, tileGridSize=CLAHE_TILES).apply(lin)
    out[~ok] = 0
    return out, {"method": "linear 1-99 % then CLAHE (OpenCV)", "range_C": [lo, hi],
                 "clip_limit": CLAHE_CLIP, "tiles": list(CLAHE_TILES), "nan": 0}


def _interpretation(interp) -> dict:
    out = {"units": interp.units, "scale": interp.scale, "offset": interp.offset,
           "source": interp.source, "detail": interp.detail, "rule": interp.rule}
    for extra in ("label", "parameters"):
        v = getattr(interp, extra, None)
        if v is not None:
            out[extra] = v
    return out


@dataclass
class _Source:
    exif: exiflib.Exif
    jpeg_block: bytes | None = None   # a JPEG's APP1 Exif block, as it is
    kind: str = ""                    # "jpeg", "tiff" or ""
    size: tuple[int, int] | None = None   # the source picture's (width, height)


def _source_metadata(path: str) -> _Source:
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError:
        return _Source(exiflib.Exif(note="not readable"))
    if head[:2] == b"\xff\xd8":
        meta = exiflib.read_jpeg_metadata(path)
        return _Source(meta.exif, meta.exif_block, "jpeg", meta.size)
    if head in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        exif = exiflib.read_tiff_exif(path)
        w, h = exif.ifd0.get(256), exif.ifd0.get(257)
        size = (int(w.value()), int(h.value())) if w is not None and h is not None and \
            w.count == 1 and h.count == 1 else None
        return _Source(exif, None, "tiff", size)
    return _Source(exiflib.Exif(note="no EXIF"))


def _gdal_xml(record: dict) -> str:
    """GDAL's metadata XML: the band's unit and description, and the record's items. No item
    is named SCALE, OFFSET or a unit at the dataset level (they would be read as such)."""
    interp, cam = record["interpretation"], record.get("camera", {})
    items = [("UNITTYPE", UNIT_TYPE, ' sample="0" role="unittype"'),
             ("DESCRIPTION", "temperature", ' sample="0" role="description"')]
    for name, value in (
            ("SOURCE_FILE", record["source_name"]), ("UNITS_RULE", interp["units"]),
            ("UNITS_SCALE", repr(float(interp["scale"]))),
            ("UNITS_OFFSET", repr(float(interp["offset"]))),
            ("UNITS_SOURCE", interp["source"]), ("UNITS_DETAIL", interp["detail"]),
            ("UNITS_CAMERA_RULE", json.dumps(jsonable(interp["rule"]), ensure_ascii=False)
             if interp.get("rule") else None),
            ("CAMERA_MAKE", cam.get("make")), ("CAMERA_MODEL", cam.get("model")),
            ("CAPTURE_TIME", cam.get("capture_time")), ("CONVERTER", CONVERTER)):
        if value is not None:
            items.append((f"THERMAL3D_{name}", str(value), ""))
    body = "".join(f"  <Item name={quoteattr(n)}{attrs}>{escape(v)}</Item>\n"
                   for n, v, attrs in items)
    return "<GDALMetadata>\n" + body + "</GDALMetadata>"


def _ascii(text: str) -> bytes:
    """XML/JSON text as ASCII (non-ASCII characters as XML character references)."""
    return text.encode("ascii", "xmlcharrefreplace")


def tiff_bytes(celsius: np.ndarray, exif: exiflib.Exif, record: dict,
               source_size: tuple[int, int] | None = None) -> bytes:
    """The °C TIFF: float32 little-endian, one strip, the record in the GDAL metadata and as
    JSON in the ImageDescription, nodata NaN, the source's EXIF and XMP (exiflib.output_ifds;
    ``source_size``: the source picture's size)."""
    h, w = celsius.shape
    ifd0, sub, gps = exiflib.output_ifds(exif, w, h, source_size)
    desc = json.dumps({"thermal3d": jsonable(record)}, ensure_ascii=True, sort_keys=True)
    gdal = _ascii(_gdal_xml(record)) + b"\x00"
    ifd0.update({
        256: exiflib.long_entry(256, w), 257: exiflib.long_entry(257, h),
        258: exiflib.short_entry(258, 32), 259: exiflib.short_entry(259, 1),
        262: exiflib.short_entry(262, 1), 270: exiflib.ascii_entry(270, desc),
        277: exiflib.short_entry(277, 1), 278: exiflib.long_entry(278, h),
        282: exiflib.rational_entry(282, (1, 1)), 283: exiflib.rational_entry(283, (1, 1)),
        284: exiflib.short_entry(284, 1), 296: exiflib.short_entry(296, 1),
        339: exiflib.short_entry(339, 3),
        42112: exiflib.Entry(42112, exiflib.ASCII, len(gdal), gdal),
        42113: exiflib.ascii_entry(42113, "nan")})
    if exif.xmp:
        ifd0[exiflib.TAG_XMP] = exiflib.Entry(exiflib.TAG_XMP, 1, len(exif.xmp), exif.xmp)
    pixels = np.ascontiguousarray(celsius, dtype="<f4").tobytes()
    return exiflib.tiff_structure(ifd0, sub, gps, pixels)


def sfm_bytes(image: np.ndarray, exif: exiflib.Exif, jpeg_block: bytes | None = None,
              source_size: tuple[int, int] | None = None) -> bytes:
    """The alignment JPEG of a uint8 image with the source's EXIF and XMP: a JPEG source's
    APP1 Exif block ``jpeg_block`` as it is (exiflib.fit_block), else one written from
    ``exif``'s IFDs."""
    import cv2

    ok, enc = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise SurveyError("OpenCV could not encode the JPEG.")
    h, w = image.shape
    if jpeg_block is not None:
        block = exiflib.fit_block(jpeg_block, w, h, source_size)
    else:
        block = exiflib.exif_block(*exiflib.output_ifds(exif, w, h, source_size))
    return exiflib.jpeg_with_metadata(enc.tobytes(), block, exif.xmp)


def convert_image(path, out_dir, tiff: bool = True, sfm: bool = False, units: str | None = None,
                  scale: float | None = None, offset: float | None = None,
                  dji_sdk: str | None = None, overwrite: bool = False) -> dict:
    """Convert one radiometric image into ``out_dir`` (made if missing): ``<stem>.tiff``
    (``tiff``) and ``sfm/<stem>.jpg`` (``sfm``); returns its record (source, outputs,
    interpretation, masked pixel counts, °C range, camera and capture time, EXIF kept).
    SurveyError naming the file when it cannot be read as temperatures, or when an output
    exists and not ``overwrite``; nothing is written then."""
    path = os.fspath(path)
    out_dir = os.fspath(out_dir)
    outs = output_paths(path, out_dir, tiff, sfm)
    for o in outs.values():
        check_new(o, overwrite, folder=False)
    im = read_radiometric(path, units=units, scale=scale, offset=offset, dji_sdk=dji_sdk or None)
    src = _source_metadata(path)
    exif = src.exif
    w, h = im.size
    rng = im.range_c()
    record = {"source": os.path.abspath(path), "source_name": os.path.basename(path),
              "size": [w, h], "units": "°C", "nodata": "NaN",
              "interpretation": _interpretation(im.interpretation), "masked": im.n_masked,
              "range_C": list(rng) if rng else None, "camera": exif.summary(),
              "exif": {"from": src.kind or None, "ifd0": len(exif.ifd0), "exif": len(exif.exif),
                       "gps": len(exif.gps), "xmp": bool(exif.xmp),
                       "note": exif.note or None},
              "converter": CONVERTER}
    if src.size and tuple(src.size) != (w, h):
        record["exif"]["source_picture_size"] = list(src.size)   # focal-plane res. scaled
    data = {}
    if tiff:
        meta = {k: v for k, v in record.items() if k not in ("source", "exif")}
        data["tiff"] = tiff_bytes(im.celsius, exif, meta, src.size)
    if sfm:
        image, how = sfm_image(im.celsius)
        record["sfm_image"] = how
        data["sfm"] = sfm_bytes(image, exif, src.jpeg_block, src.size)
        record["exif"]["sfm_exif"] = "copied from the JPEG" if src.jpeg_block is not None else \
            "written from the TIFF's IFDs"
    os.makedirs(out_dir, exist_ok=True)
    if sfm:
        os.makedirs(os.path.dirname(outs["sfm"]), exist_ok=True)
    for key, blob in data.items():
        write_bytes_atomic(outs[key], blob)
    record.update({k: os.path.abspath(outs.get(k)) if k in outs else None
                   for k in ("tiff", "sfm")})
    return record


def convert_many(inputs, out_dir, tiff: bool = True, sfm: bool = False,
                 units: str | None = None, scale: float | None = None,
                 offset: float | None = None, dji_sdk: str | None = None,
                 overwrite: bool = False, log=None, hint: str = OVERWRITE_HINT) -> Conversion:
    """Convert files and folders (:func:`expand_inputs`) into ``out_dir``.

    Everything is checked before anything is written (SurveyError, nothing written): the
    units options, the SDK folder, that there is an image, that outputs are safe to write
    (:func:`check_outputs`; ``hint`` says how to allow replacing). Then each image is
    converted (:func:`convert_image`); one that fails goes into ``failed`` (its SurveyError
    names the file) and the rest are converted. ``log(line)`` hears one line per image."""
    if not (tiff or sfm):
        tiff = True
    user_interpretation(units, scale, offset)
    if dji_sdk and not os.path.isdir(dji_sdk):
        raise SurveyError("the DJI Thermal SDK folder does not exist.", dji_sdk,
                          hint="Give the folder DJI's Thermal SDK was unpacked into.")
    files, skipped = expand_inputs(inputs)
    result = Conversion(out_dir=os.path.abspath(out_dir), skipped=skipped)
    if not files:
        inputs = [os.fspath(i) for i in inputs]
        raise SurveyError("there is no image to convert" + (
            " (no .tif, .tiff, .jpg or .jpeg file in the folder)" if skipped or any(
                os.path.isdir(i) for i in inputs) else "") + ".",
            inputs[0] if len(inputs) == 1 else None,
            hint="Give radiometric TIFFs or R-JPEGs, or folders that hold them.")
    check_outputs(files, out_dir, tiff, sfm, overwrite, hint=hint)
    for p in files:
        try:
            rec = convert_image(p, out_dir, tiff, sfm, units, scale, offset, dji_sdk, overwrite)
        except SurveyError as e:
            if e.path is None:
                e = SurveyError(e.message, p, e.line, e.hint)
            result.failed.append(e)
            if log:
                log(f"failed: {e}")
            continue
        result.records.append(rec)
        if log:
            i = rec["interpretation"]
            log(f"{rec['source_name']}: {i['units']} ({i['source']}) -> "
                + ", ".join(os.path.relpath(rec[k], result.out_dir) for k in ("tiff", "sfm")
                            if rec[k]))
    return result
