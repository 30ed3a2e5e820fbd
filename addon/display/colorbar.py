"""Colour bar geometry for the viewport and legend images for exports (pure numpy / cv2).

* ``nice_ticks`` / ``format_label``: tick values on 1-2-5 steps and their text.
* ``colorbar_geometry``: rectangles in region pixels, origin bottom-left (as Blender's region
  drawing uses), so a draw handler only draws what it returns.
* ``legend_image`` / ``write_legend_png``: an RGBA legend (bar, ticks, labels, units) drawn
  with cv2. cv2's Hershey fonts are ASCII only: the degree sign is drawn as a small circle,
  any other non-ASCII character becomes ``?``. Its labels are in a display unit (°C, K or
  °F, addon.display.units: the values are converted, the range stays °C) and its bar shows
  the isotherm bands and alarms the model shows (palettes.apply_rules).
"""

from __future__ import annotations

import math
import os

import cv2
import numpy as np

from ..formats.png import write_png
from ..outputs import check_new
from .palettes import apply_rules, palette_lut
from .units import from_celsius, unit_label

_EPS = 1e-9


def nice_ticks(vmin: float, vmax: float, max_ticks: int = 7) -> list[float]:
    """Tick values on a 1-2-5 step inside [vmin, vmax] (at most ``max_ticks``, at least one).

    Equal bounds give ``[vmin]``; non-finite bounds give ``[]``.
    """
    vmin, vmax = float(vmin), float(vmax)
    if not (math.isfinite(vmin) and math.isfinite(vmax)):
        return []
    if vmin > vmax:
        vmin, vmax = vmax, vmin
    span = vmax - vmin
    if span <= max(abs(vmin), abs(vmax), 1.0) * 1e-12:
        return [_clean(vmin)]
    max_ticks = max(int(max_ticks), 2)
    step = _tick_step(vmin, vmax, max_ticks)
    tol = step * 1e-6
    k0 = math.ceil((vmin - tol) / step)
    k1 = math.floor((vmax + tol) / step)
    d = _decimals(step)
    ticks = [_clean(round(k * step, d + 2)) for k in range(k0, k1 + 1)]
    return ticks or [_clean(vmin)]


def _tick_step(vmin: float, vmax: float, max_ticks: int) -> float:
    span = vmax - vmin
    e = math.floor(math.log10(span / max_ticks)) - 1
    while True:
        for m in (1, 2, 5):
            step = m * 10.0 ** e
            tol = step * 1e-6
            n = math.floor((vmax + tol) / step) - math.ceil((vmin - tol) / step) + 1
            if n <= max_ticks:
                return step
        e += 1


def _clean(v: float) -> float:
    v = float(v)
    return 0.0 if v == 0 else v


def _decimals(step: float) -> int:
    if not (math.isfinite(step) and step > 0):
        return 1
    for d in range(0, 12):
        if abs(round(step, d) - step) <= step * 1e-6:
            return d
    return 12


def format_label(value: float, step: float) -> str:
    """Text for a tick ``value`` with just enough decimals for ``step`` (no unit)."""
    value = float(value)
    if not math.isfinite(value):
        return str(value)
    d = _decimals(float(step))
    s = f"{value:.{d}f}"
    if s.startswith("-") and float(s) == 0:
        s = s[1:]
    return s


def tick_step(ticks: list[float]) -> float:
    if len(ticks) >= 2:
        return min(abs(b - a) for a, b in zip(ticks, ticks[1:]))
    if ticks:
        v = abs(ticks[0])
        return 10.0 ** math.floor(math.log10(v)) if v > 0 else 1.0
    return 1.0


def colorbar_geometry(region_w: float, region_h: float, position: str = "right",
                      length: float = 0.6, thickness: float = 16, margin: float = 20, *,
                      vmin: float = 0.0, vmax: float = 1.0, ticks: list[float] | None = None,
                      max_ticks: int = 7, tick_length: float = 6, label_gap: float = 4) -> dict:
    """Where to draw a colour bar in a region of ``region_w`` x ``region_h`` pixels.

    Coordinates are pixels with the origin at the bottom-left. ``position`` is ``right``,
    ``left``, ``top`` or ``bottom``; ``length`` is the bar's length as a fraction of the region's
    height (vertical bars) or width (horizontal bars). ``vmin`` maps to the bottom (vertical) or
    left (horizontal) end of the bar, ``vmax`` to the other, linearly. Ticks default to
    ``nice_ticks(vmin, vmax, max_ticks)``; ticks outside the range are dropped.

    Returns a dict::

        bar:         (x0, y0, x1, y1) the bar rectangle
        orientation: "vertical" | "horizontal"
        values:      tick values drawn
        ticks:       [(x0, y0, x1, y1)] one line segment per tick, outside the bar, on the
                     region's interior side
        labels:      [(x, y)] anchor of each tick's label
        texts:       [str] label text (no unit)
        align:       horizontal alignment of the labels at their anchor: left|center|right
        valign:      vertical alignment: bottom|center|top
        title:       (x, y) anchor for a title / unit line, with title_align, title_valign
    """
    if position not in ("right", "left", "top", "bottom"):
        raise ValueError("colour bar position must be right, left, top or bottom, got "
                         f"{position!r}")
    W, H = float(region_w), float(region_h)
    if W <= 0 or H <= 0:
        raise ValueError(f"region size must be positive, got {region_w} x {region_h}")
    vmin, vmax = float(vmin), float(vmax)
    if ticks is None:
        ticks = nice_ticks(vmin, vmax, max_ticks)
    lo_v, hi_v = min(vmin, vmax), max(vmin, vmax)
    tol = (hi_v - lo_v) * 1e-9
    values = [float(t) for t in ticks if lo_v - tol <= float(t) <= hi_v + tol]
    texts = [format_label(v, tick_step(values)) for v in values]
    length = min(max(float(length), 0.0), 1.0)
    vertical = position in ("right", "left")
    along = H if vertical else W
    across = W if vertical else H
    m = min(max(float(margin), 0.0), across / 4, along / 4)
    th = min(max(float(thickness), 1.0), across / 4)
    tl = min(max(float(tick_length), 0.0), across / 8)
    gap = min(max(float(label_gap), 0.0), across / 8)
    blen = min(length * along, along - 2 * m)
    a0 = (along - blen) / 2.0
    a1 = a0 + blen

    def frac(v):
        if vmax == vmin:
            return 0.5
        return (v - vmin) / (vmax - vmin)

    out: dict = {"orientation": "vertical" if vertical else "horizontal", "values": values,
                 "texts": texts}
    tick_rects, anchors = [], []
    if vertical:
        if position == "right":
            x1 = W - m
            x0 = x1 - th
            tx0, tx1 = x0 - tl, x0
            lx, align = tx0 - gap, "right"
        else:
            x0 = m
            x1 = x0 + th
            tx0, tx1 = x1, x1 + tl
            lx, align = tx1 + gap, "left"
        out["bar"] = (x0, a0, x1, a1)
        for v in values:
            y = a0 + frac(v) * blen
            tick_rects.append((tx0, y, tx1, y))
            anchors.append((lx, y))
        out.update(align=align, valign="center",
                   title=((x0 + x1) / 2.0, min(a1 + gap, H)), title_align="center",
                   title_valign="bottom")
    else:
        if position == "bottom":
            y0 = m
            y1 = y0 + th
            ty0, ty1 = y1, y1 + tl
            ly, valign = ty1 + gap, "bottom"
        else:
            y1 = H - m
            y0 = y1 - th
            ty0, ty1 = y0 - tl, y0
            ly, valign = ty0 - gap, "top"
        out["bar"] = (a0, y0, a1, y1)
        for v in values:
            x = a0 + frac(v) * blen
            tick_rects.append((x, ty0, x, ty1))
            anchors.append((x, ly))
        out.update(align="center", valign=valign,
                   title=(max(a0 - gap, 0.0), (y0 + y1) / 2.0), title_align="right",
                   title_valign="center")
    out["ticks"] = tick_rects
    out["labels"] = anchors
    return out


# ---------------------------------------------------------------------------------------------
# Legend image

_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _segments(text: str) -> list[str]:
    """Split text into ASCII runs and '°' markers; other non-ASCII characters become '?'."""
    parts, cur = [], ""
    for ch in text:
        if ch == "°":
            if cur:
                parts.append(cur)
                cur = ""
            parts.append("°")
        else:
            cur += ch if ord(ch) < 128 else "?"
    if cur:
        parts.append(cur)
    return parts


def text_size(text: str, scale: float, thick: int) -> tuple[int, int]:
    w, h = 0, 0
    for seg in _segments(text):
        if seg == "°":
            w += _degree_width(scale)
        else:
            (sw, sh), _ = cv2.getTextSize(seg, _FONT, scale, thick)
            w += sw
            h = max(h, sh)
    if h == 0:
        h = cv2.getTextSize("0", _FONT, scale, thick)[0][1]
    return w, h


def _degree_width(scale: float) -> int:
    return max(int(round(9 * scale)), 4)


def put_text(img: np.ndarray, text: str, org: tuple[int, int], scale: float, colour,
              thick: int) -> None:
    """cv2.putText with a drawn degree sign; ``org`` is the bottom-left of the text."""
    x, y = org
    _, h = text_size(text, scale, thick)
    for seg in _segments(text):
        if seg == "°":
            dw = _degree_width(scale)
            r = max(int(round(dw * 0.3)), 1)
            cv2.circle(img, (x + dw // 2, y - h + r), r, colour, max(thick - 1, 1), cv2.LINE_AA)
            x += dw
        else:
            cv2.putText(img, seg, (x, y), _FONT, scale, colour, thick, cv2.LINE_AA)
            x += cv2.getTextSize(seg, _FONT, scale, thick)[0][0]


def legend_layout(width: int, height: int, title: str | None = None, units: str = "°C",
                  below=None, above=None) -> dict:
    """Pixel layout of ``legend_image`` (image coordinates, origin top-left, inclusive-exclusive).

    Returns ``bar`` (x0, y0, x1, y1) with vmax at y0 (top) and vmin at y1 (bottom), plus
    ``above_box`` / ``below_box`` rectangles (or None) and the header height.
    """
    width, height = int(width), int(height)
    pad = max(4, min(width, height) // 20)
    line_h = max(12, min(24, width // 6))
    header = pad + line_h * (int(bool(title)) + int(bool(units)))
    bar_w = max(6, min(width // 4, 30))
    x0 = pad
    x1 = min(x0 + bar_w, width)
    box = bar_w if (above is not None or below is not None) else 0
    gap = 3 if box else 0
    y0 = header + pad + (box + gap if above is not None else 0)
    y1 = height - pad - (box + gap if below is not None else 0)
    if y1 - y0 < 8:
        raise ValueError(f"legend {width} x {height} is too small for a colour bar")
    above_box = (x0, y0 - gap - box, x1, y0 - gap) if above is not None else None
    below_box = (x0, y1 + gap, x1, y1 + gap + box) if below is not None else None
    return {"pad": pad, "line_h": line_h, "header": header, "bar": (x0, y0, x1, y1),
            "above_box": above_box, "below_box": below_box}


def legend_ticks(vmin: float, vmax: float, units: str | None = "°C",
                 max_ticks: int = 7) -> tuple[list[float], list[str], list[float]]:
    """The legend's ticks for the range vmin..vmax (°C) labelled in ``units``: (values in
    the unit, on a 1-2-5 step of the unit; their texts; their places on the bar, 0 at vmin
    and 1 at vmax)."""
    if units:
        dmin, dmax = from_celsius(vmin, units), from_celsius(vmax, units)
    else:
        dmin, dmax = float(vmin), float(vmax)
    ticks = nice_ticks(dmin, dmax, max_ticks)
    step = tick_step(ticks)
    fracs = [0.5 if dmax == dmin else (t - dmin) / (dmax - dmin) for t in ticks]
    return ticks, [format_label(t, step) for t in ticks], fracs


def legend_image(vmin: float, vmax: float, palette: str = "iron", width: int = 120,
                 height: int = 600, units: str | None = "°C", title: str | None = None,
                 reverse: bool = False, below=None, above=None, *, max_ticks: int = 7,
                 background=(255, 255, 255, 255), foreground=(0, 0, 0, 255),
                 bands=None, rest=None, alarms=None) -> np.ndarray:
    """(height, width, 4) uint8 RGBA legend: colour bar (vmax at the top), ticks, labels, units.

    ``vmin`` / ``vmax`` are °C; ``units`` ("°C", "K", "°F", or "C", "K", "F"; None or "": no
    unit line, °C values) is the unit of the labels: tick values are chosen and written in
    it, at their places on the same bar. ``below`` / ``above`` (r, g, b) add swatches under /
    over the bar for out-of-range colours. ``bands``, ``rest``, ``alarms``: the isotherm
    bands and alarms of palettes.colorize_ex, drawn on the bar where their temperatures are.
    Pass ``background=(0, 0, 0, 0)`` for a transparent legend.
    """
    width, height = int(width), int(height)
    if width < 40 or height < 60:
        raise ValueError(f"legend size {width} x {height} is too small (need at least 40 x 60)")
    vmin, vmax = float(vmin), float(vmax)
    if not (math.isfinite(vmin) and math.isfinite(vmax)) or vmax < vmin:
        raise ValueError(f"bad legend range {vmin!r}..{vmax!r}: need finite vmin <= vmax")
    bg = tuple(int(c) for c in background)
    fg = tuple(int(c) for c in foreground)
    label = unit_label(units) if units else None
    img = np.empty((height, width, 4), np.uint8)
    img[:] = bg
    L = legend_layout(width, height, title, label, below, above)
    x0, y0, x1, y1 = L["bar"]
    n = y1 - y0
    lut = palette_lut(palette, 256, reverse)
    # row r (0 = top) shows the value at the centre of that pixel row
    frac = 1.0 - (np.arange(n) + 0.5) / n
    idx = np.clip(np.round(frac * 255), 0, 255).astype(np.int64)
    colours = lut[idx]
    if bands or alarms:
        apply_rules(colours, vmin + frac * (vmax - vmin), vmin, vmax, bands=bands, rest=rest,
                    alarms=alarms)
    img[y0:y1, x0:x1, :3] = colours[:, None, :]
    img[y0:y1, x0:x1, 3] = 255
    for box, c in ((L["above_box"], above), (L["below_box"], below)):
        if box is not None:
            bx0, by0, bx1, by1 = box
            img[by0:by1, bx0:bx1, :3] = np.asarray(c, dtype=np.uint8)
            img[by0:by1, bx0:bx1, 3] = 255
            cv2.rectangle(img, (bx0, by0), (bx1 - 1, by1 - 1), fg, 1)
    cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), fg, 1)

    ticks, texts, fracs = legend_ticks(vmin, vmax, units, max_ticks)
    tick_len = max(3, (x1 - x0) // 4)
    lx = x1 + tick_len + 3
    avail = width - lx - 2
    scale, thick = 0.5, 1
    longest = max(texts, key=len) if texts else "0"
    while scale > 0.25 and text_size(longest, scale, thick)[0] > avail:
        scale -= 0.025
    for f, s in zip(fracs, texts):
        y = int(round(y1 - f * n))
        y = min(max(y, y0), y1 - 1)
        cv2.line(img, (x1, y), (x1 + tick_len - 1, y), fg, 1)
        _, th = text_size(s, scale, thick)
        put_text(img, s, (lx, y + th // 2), scale, fg, thick)
    # header: title then units
    hs = 0.5
    y = L["pad"]
    for line in (title, label):
        if not line:
            continue
        s = hs
        while s > 0.25 and text_size(line, s, 1)[0] > width - 2 * L["pad"]:
            s -= 0.025
        y += L["line_h"]
        put_text(img, line, (L["pad"], y - 3), s, fg, 1)
    return img


def write_legend_png(path: str | os.PathLike, vmin: float, vmax: float, palette: str = "iron",
                     *, overwrite: bool = False, **kwargs) -> str:
    """Render ``legend_image(vmin, vmax, palette, **kwargs)`` to a PNG; returns the path.

    Refuses to replace an existing file unless ``overwrite=True`` (SurveyError naming it).
    """
    path = check_new(path, overwrite, "the legend file", folder=False)
    return write_png(path, legend_image(vmin, vmax, palette, **kwargs), what="the legend")
