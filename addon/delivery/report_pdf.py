"""The survey report as a PDF (ReportLab's platypus; no bpy): the Document of
addon.delivery.report laid out on A4 or US Letter pages, with a title block, numbered
sections (also the PDF's outline), tables whose header repeats on every page they run over,
the figures at the text width, and a footer "page N of M". Text is set in Bitstream Vera
(shipped with ReportLab, so the PDF looks the same everywhere), embedded; the few characters
Vera lacks (Greek letters other than µ, Ω, π) are spelled out.
"""

from __future__ import annotations

import io
import os
import unicodedata
from xml.sax.saxutils import escape

import reportlab
from reportlab import rl_config
from reportlab.lib import colors
from reportlab.lib.styles import ParagraphStyle
from reportlab.lib.units import mm
from reportlab.pdfbase import pdfmetrics
from reportlab.pdfbase.ttfonts import TTFont
from reportlab.pdfgen import canvas as pdf_canvas
from reportlab.platypus import (
    BaseDocTemplate,
    Frame,
    Image,
    KeepTogether,
    PageTemplate,
    Paragraph,
    Spacer,
    Table,
    TableStyle,
)

#: page sizes (mm)
PAGES = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
MARGIN = 15 * mm
FONT, BOLD, ITALIC, MONO = "T3DVera", "T3DVera-Bold", "T3DVera-Italic", "Courier"
ACCENT = colors.HexColor("#c0392b")

#: characters Vera has no glyph for, and what is set instead
SUBSTITUTES = {"Δ": "∆", "Σ": "∑", "μ": "µ", "θ": "theta", "ε": "eps", "σ": "sigma",
               "λ": "lambda", "→": "->", "←": "<-", "τ": "tau", "α": "alpha", "β": "beta",
               "γ": "gamma", "ρ": "rho", "φ": "phi", "ω": "omega", "η": "eta", "κ": "kappa",
               "\u2009": " ", "\u202f": " "}

_glyphs: set = set()

# images as binary Flate streams: ReportLab's default ASCII85 text encoding of them runs in
# pure Python without its optional C accelerator (seconds per rendered view) and is 25 %
# larger
rl_config.useA85 = 0


def register_fonts() -> None:
    """Vera (regular, bold, italic) registered once, and the characters it covers."""
    if _glyphs:
        return
    folder = os.path.join(os.path.dirname(reportlab.__file__), "fonts")
    for name, file in ((FONT, "Vera.ttf"), (BOLD, "VeraBd.ttf"), (ITALIC, "VeraIt.ttf")):
        font = TTFont(name, os.path.join(folder, file))
        pdfmetrics.registerFont(font)
        if name == FONT:
            _glyphs.update(chr(c) for c in font.face.charToGlyph)
    pdfmetrics.registerFontFamily(FONT, normal=FONT, bold=BOLD, italic=ITALIC,
                                  boldItalic=BOLD)


def pdf_text(s: str, mono: bool = False) -> str:
    """``s`` with what the font cannot show replaced (SUBSTITUTES, else the letter without
    its accent, else '?'); Courier (``mono``) shows Windows-1252 only."""
    out = []
    for ch in str(s):
        ok = (ch in _glyphs) if not mono else _cp1252(ch)
        if ok or ch in "\n\t":
            out.append(ch)
            continue
        sub = SUBSTITUTES.get(ch)
        if sub is None:
            base = unicodedata.normalize("NFKD", ch)[:1]
            sub = base if base and base != ch and base in _glyphs else "?"
        out.append(sub)
    return "".join(out)


def _cp1252(ch: str) -> bool:
    try:
        ch.encode("cp1252")
        return True
    except UnicodeEncodeError:
        return False


def _styles() -> dict:
    base = dict(fontName=FONT, fontSize=9, leading=11.5)
    return {
        "title": ParagraphStyle("title", fontName=BOLD, fontSize=20, leading=24,
                                spaceAfter=2 * mm),
        "subtitle": ParagraphStyle("subtitle", fontName=FONT, fontSize=13, leading=16,
                                   textColor=colors.HexColor("#444444"), spaceAfter=4 * mm),
        "h1": ParagraphStyle("h1", fontName=BOLD, fontSize=13, leading=16, spaceBefore=5 * mm,
                             spaceAfter=2 * mm, textColor=colors.black, keepWithNext=1),
        "h2": ParagraphStyle("h2", fontName=BOLD, fontSize=10, leading=13, spaceBefore=2 * mm,
                             spaceAfter=1 * mm, keepWithNext=1),
        "p": ParagraphStyle("p", spaceAfter=2 * mm, **base),
        "note": ParagraphStyle("note", fontName=FONT, fontSize=7.5, leading=9.5,
                               textColor=colors.HexColor("#444444"), spaceAfter=2 * mm),
        "formula": ParagraphStyle("formula", fontName=MONO, fontSize=7.5, leading=9.5,
                                  backColor=colors.HexColor("#f4f4f4"), borderPadding=3,
                                  spaceBefore=1 * mm, spaceAfter=3 * mm),
        "cell": ParagraphStyle("cell", fontName=FONT, fontSize=7.5, leading=9),
        "cell_r": ParagraphStyle("cell_r", fontName=FONT, fontSize=7.5, leading=9,
                                 alignment=2),
        "head": ParagraphStyle("head", fontName=BOLD, fontSize=7.5, leading=9),
        "label": ParagraphStyle("label", fontName=BOLD, fontSize=8.5, leading=10.5),
        "value": ParagraphStyle("value", fontName=FONT, fontSize=8.5, leading=10.5),
        "caption": ParagraphStyle("caption", fontName=ITALIC, fontSize=7.5, leading=9,
                                  textColor=colors.HexColor("#444444"), spaceAfter=3 * mm),
    }


def _para(text, style) -> Paragraph:
    mono = style.fontName == MONO
    return Paragraph(escape(pdf_text(text, mono)).replace("\n", "<br/>"), style)


def _widths(rows, styles, avail: float) -> list[float]:
    """Column widths that fit ``avail``: each column its natural width where all fit, else
    at least its longest word, the rest shared by what the columns would need more."""
    n = max(len(r) for r in rows)
    pad = 6.0
    nat, least = [pad + 10] * n, [pad + 10] * n
    for r, style in zip(rows, styles):
        for i, c in enumerate(r):
            t = pdf_text(c)
            w = pdfmetrics.stringWidth(t, style.fontName, style.fontSize) + pad
            nat[i] = max(nat[i], min(w, 90 * mm))
            word = max((pdfmetrics.stringWidth(x, style.fontName, style.fontSize)
                        for x in t.split()), default=0.0) + pad
            least[i] = max(least[i], min(word, 60 * mm))
    if sum(nat) <= avail:
        return nat
    if sum(least) >= avail:
        return [avail * x / sum(least) for x in least]
    extra = avail - sum(least)
    need = [a - b for a, b in zip(nat, least)]
    return [b + extra * d / sum(need) for b, d in zip(least, need)]


_GRID = [("GRID", (0, 0), (-1, -1), 0.4, colors.HexColor("#bbbbbb")),
         ("VALIGN", (0, 0), (-1, -1), "TOP"),
         ("TOPPADDING", (0, 0), (-1, -1), 1.5), ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5),
         ("LEFTPADDING", (0, 0), (-1, -1), 3), ("RIGHTPADDING", (0, 0), (-1, -1), 3)]


def _table(block, st, avail):
    header = [_para(h, st["head"]) for h in block.header]
    body = [[_para(c, st["cell_r"] if block.numeric and i else st["cell"])
             for i, c in enumerate(r)] for r in block.rows]
    widths = _widths([block.header] + block.rows, [st["head"]] + [st["cell"]] * len(block.rows),
                     avail)
    t = Table([header] + body, colWidths=widths, repeatRows=1, hAlign="LEFT")
    t.setStyle(TableStyle(_GRID + [("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eeeeee"))]
                          + [("BACKGROUND", (0, i), (-1, i), colors.HexColor("#fafafa"))
                             for i in range(2, len(body) + 1, 2)]))
    out = [t]
    if block.caption:
        out.append(_para(block.caption, st["caption"]))
    else:
        out.append(Spacer(1, 3 * mm))
    return out


def _fields(rows, st, avail):
    rows = [[_para(k, st["label"]), _para(v, st["value"])] for k, v in rows]
    t = Table(rows, colWidths=[avail * 0.36, avail * 0.64], hAlign="LEFT")
    t.setStyle(TableStyle(_GRID + [("BACKGROUND", (0, 0), (0, -1),
                                    colors.HexColor("#f4f4f4"))]))
    return [t, Spacer(1, 3 * mm)]


def _figure(block, st, avail, max_h):
    w_px, h_px = block.size
    w = avail * block.width
    h = w * h_px / w_px
    if h > max_h:
        w, h = w * max_h / h, max_h
    img = Image(io.BytesIO(block.png), width=w, height=h)
    img.hAlign = "LEFT"
    return [KeepTogether([img, Spacer(1, 1 * mm), _para(block.caption, st["caption"])])]


def _block(b, st, avail, max_h) -> list:
    kind = type(b).__name__
    if kind == "Text":
        return [_para(b.text, st.get(b.kind, st["p"]))]
    if kind == "Fields":
        return _fields(b.rows, st, avail)
    if kind == "Table":
        return _table(b, st, avail)
    if kind == "Figure":
        return _figure(b, st, avail, max_h)
    raise TypeError(f"unknown block {kind}")


class _Heading(Paragraph):
    """A section heading that is also an entry of the PDF's outline."""

    def __init__(self, text, style, key):
        super().__init__(escape(pdf_text(text)), style)
        self.outline = (pdf_text(text), key)


class _Doc(BaseDocTemplate):
    def afterFlowable(self, flowable):
        if isinstance(flowable, _Heading):
            title, key = flowable.outline
            self.canv.bookmarkPage(key)
            self.canv.addOutlineEntry(title, key, level=0)


def _canvas_class(footer_left: str):
    """A canvas that writes "page N of M" (and ``footer_left``) once it knows M."""

    class NumberedCanvas(pdf_canvas.Canvas):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.pages = []

        def showPage(self):
            self.pages.append(dict(self.__dict__))
            self._startPage()

        def save(self):
            total = len(self.pages)
            for state in self.pages:
                self.__dict__.update(state)
                w, _ = self._pagesize
                self.setFont(FONT, 7.5)
                self.setFillColor(colors.HexColor("#555555"))
                self.drawString(MARGIN, 9 * mm, footer_left)
                self.drawRightString(w - MARGIN, 9 * mm, f"page {self._pageNumber} of {total}")
                self.setStrokeColor(ACCENT)
                self.setLineWidth(0.6)
                self.line(MARGIN, 12 * mm, w - MARGIN, 12 * mm)
                super().showPage()
            super().save()

    return NumberedCanvas


def render_pdf(doc, page: str = "a4") -> bytes:
    """The PDF of a report Document (addon.delivery.report) on ``page`` ("a4", "letter")."""
    register_fonts()
    w, h = (x * mm for x in PAGES[page])
    st = _styles()
    buf = io.BytesIO()
    title = pdf_text(doc.title + (f" – {doc.subtitle}" if doc.subtitle else ""))
    d = _Doc(buf, pagesize=(w, h), leftMargin=MARGIN, rightMargin=MARGIN, topMargin=MARGIN,
             bottomMargin=18 * mm, title=title, author=doc.software, creator=doc.software,
             subject="Thermal survey report", invariant=1)
    frame = Frame(d.leftMargin, d.bottomMargin, d.width, d.height, id="body")
    d.addPageTemplates([PageTemplate("page", [frame])])
    avail, max_h = d.width, d.height * 0.62
    story = [_para(doc.title, st["title"]), _para(doc.subtitle or "", st["subtitle"])]
    story += _fields(doc.header, st, avail)
    story.append(Table([[""]], colWidths=[avail], rowHeights=[1.2],
                       style=[("LINEABOVE", (0, 0), (-1, 0), 1.2, ACCENT)]))
    for i, s in enumerate(doc.sections, 1):
        story.append(_Heading(f"{i}. {s.title}", st["h1"], s.key))
        for b in s.blocks:
            story += _block(b, st, avail, max_h)
    d.build(story, canvasmaker=_canvas_class(pdf_text(f"{title} · {doc.created}")))
    return buf.getvalue()
