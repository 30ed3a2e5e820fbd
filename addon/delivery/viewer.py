"""A self-contained HTML viewer for a Thermal 3D GLB (no bpy).

``write_viewer(path, glb_bytes)`` writes one HTML file holding everything it needs: the GLB
(base64), three.js with GLTFLoader and OrbitControls (``viewer/three-bundle.min.js``, MIT,
its licence text inlined), the viewer script (``viewer/viewer.js``) and the palettes. It works
offline from ``file://`` and from any static web host. The page shows the model coloured from
its temperature data texture with a chosen palette and range, the legend, and the temperature
under the cursor (raycast -> TEXCOORD_0 -> texel -> °C, decoded as in ``docs/gltf.md``).

For scripting and tests the page exposes ``window.thermal3d`` once ``window.thermal3d.ready``
is true: ``camera``, ``scene``, ``renderer``, ``controls``, ``meshes``, ``meta`` (the GLB's
``asset.extras.thermal3d``), ``temperatureAtTexel(row, col)``, ``temperatureAtUV(u, v)``,
``probeAt(clientX, clientY)``, ``showProbeAt(clientX, clientY)``, ``project(x, y, z)``
(client pixel of a glTF-frame point), ``setPalette(name, reverse)``, ``setRange(lo, hi)``,
``render()``, ``lastProbe``; the readout element ``#t3d-readout`` carries
``data-temperature`` (full precision), ``data-row`` and ``data-col``.
"""

from __future__ import annotations

import base64
import json
import os
import re

from ..display.palettes import PALETTES, palette_lut
from ..errors import SurveyError
from ..formats import gltf as gltf_data
from ..outputs import atomic_file, check_new

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "viewer")
BUNDLE = os.path.join(HERE, "three-bundle.min.js")
SCRIPT = os.path.join(HERE, "viewer.js")
TEMPLATE = os.path.join(HERE, "template.html")
LICENCE = os.path.join(HERE, "LICENSE-three.txt")

_TOKEN = re.compile(r"%%THERMAL3D_([A-Z_]+)%%")


def _read(path: str) -> str:
    with open(path, encoding="utf-8") as f:
        return f.read()


def _script_safe(js: str, what: str) -> str:
    """JavaScript that can sit inside <script>...</script> unchanged."""
    if re.search(r"</script|<!--", js, re.IGNORECASE):
        raise ValueError(f"{what} contains '</script' or '<!--' and cannot be inlined")
    return js


def _json_for_html(obj) -> str:
    """JSON that is safe inside a <script type="application/json"> element."""
    text = json.dumps(obj, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    return (text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
            .replace("\u2028", "\\u2028").replace("\u2029", "\\u2029"))


def _html_text(s: str) -> str:
    return (str(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))


def palette_tables() -> dict[str, str]:
    """Every palette as 256 sRGB entries in hex (``rrggbb`` x 256), as the viewer takes them."""
    return {name: palette_lut(name, 256).tobytes().hex() for name in PALETTES}


def viewer_html(glb_bytes: bytes, metadata: dict | None = None, title: str | None = None) -> str:
    """The viewer page for ``glb_bytes`` (a Thermal 3D GLB with ``asset.extras.thermal3d``).

    ``metadata``: optional extra facts shown in the page's Model box (key -> value, e.g. the
    site or the report's coverage); the temperatures and their decoding always come from the
    GLB itself. ValueError when the GLB is not a Thermal 3D GLB.
    """
    glb_bytes = bytes(glb_bytes)
    gltf, _ = gltf_data.parse_glb(glb_bytes)
    try:
        meta = gltf_data.glb_metadata(gltf)
        meta["temperature"]["scale"], meta["display"]["range_degC"]
    except (KeyError, TypeError):
        raise ValueError("the GLB has no Thermal 3D metadata (asset.extras.thermal3d): "
                         "export it with Thermal 3D") from None
    info = dict(metadata or {})
    title = title or info.pop("title", None) or "Thermal 3D model"
    licence = _read(LICENCE).replace("*/", "* /")
    bundle = "/*! three.js licence (applies to the bundle below):\n" + licence + "\n*/\n" + \
        _script_safe(_read(BUNDLE), "three-bundle.min.js")
    parts = {
        "TITLE": _html_text(title),
        "CONFIG": _json_for_html({"palettes": palette_tables(), "info": info,
                                  "format": gltf_data.FORMAT, "version": gltf_data.VERSION}),
        "GLB": base64.b64encode(glb_bytes).decode("ascii"),
        "THREE_BUNDLE": bundle,
        "VIEWER_JS": _script_safe(_read(SCRIPT), "viewer.js"),
    }
    return _TOKEN.sub(lambda m: parts[m.group(1)], _read(TEMPLATE))


def write_viewer(path: str | os.PathLike, glb_bytes: bytes, metadata: dict | None = None, *,
                 overwrite: bool = False, title: str | None = None) -> str:
    """Write the self-contained viewer HTML for ``glb_bytes`` at ``path``; returns the path.

    Never replaces an existing file unless ``overwrite=True`` (SurveyError naming the file).
    """
    path = check_new(path, overwrite, "the viewer file")
    try:
        html = viewer_html(glb_bytes, metadata, title)
    except ValueError as e:
        raise SurveyError(f"cannot make a viewer: {e}.", path) from None
    try:
        with atomic_file(path, "w", encoding="utf-8", newline="\n") as f:
            f.write(html)
            if not overwrite and os.path.exists(path):
                raise SurveyError("the viewer file already exists.", path,
                                  hint="Choose another name, or allow overwriting.")
    except OSError as e:
        raise SurveyError(f"cannot write the viewer: {e.strerror or e}.", path,
                          hint="Check that the folder exists and is writable.") from None
    return path
