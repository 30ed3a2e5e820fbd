"""Thermal palettes: control points (sRGB 0-255 at positions 0..1) and colour mapping.

Iron(bow) control points from docs/radiometry.md (index of 256 -> sRGB). Colour
mapping works in °C: values in [vmin, vmax] map linearly onto the palette; NaN (no data) maps
to a neutral grey.

Palettes and where they come from
---------------------------------
* ``iron``: control points of docs/radiometry.md (exact at indices 0, 32, ..., 224, 255).
* ``rainbow``: HSV-like hue sweep at full saturation and value, hue 240° (blue) -> 0° (red)
  through cyan, green and yellow; linear sRGB interpolation between the 60° stops is exactly a
  linear hue ramp.
* ``white-hot`` (black -> white) and ``black-hot`` (white -> black): grey ramps.
* ``arctic`` and ``lava``: control points chosen to follow the look of the FLIR palettes of the
  same names (FLIR publishes no official table): arctic runs dark blue -> blues -> gold ->
  pale yellow, lava runs black -> blue -> teal -> red -> orange -> yellow -> white.
* ``inferno``, ``magma``, ``viridis``: the published 256-entry tables of matplotlib's perceptual
  colormaps (Stéfan van der Walt & Nathaniel Smith, BIDS, CC0), embedded in full as hex sRGB
  (each float component * 255, rounded), so the 256-entry LUT is exact (max deviation 0.5 level).
* ``turbo``: Google's published 256-entry Turbo table (Anton Mikhailov 2019, Apache-2.0),
  embedded in full as hex sRGB like the perceptual maps.

Every palette can be reversed: ``palette_lut(name, n, reverse=True)``.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import SurveyError
from ..outputs import atomic_file

NO_DATA_RGB = (128, 128, 128)


def _hex_table(*chunks: str) -> list[tuple[float, tuple[int, int, int]]]:
    s = "".join(chunks)
    cols = [tuple(int(s[i + k:i + k + 2], 16) for k in (0, 2, 4)) for i in range(0, len(s), 6)]
    n = len(cols)
    return [(i / (n - 1), c) for i, c in enumerate(cols)]


def _points(pairs) -> list[tuple[float, tuple[int, int, int]]]:
    return [(float(p), tuple(int(v) for v in c)) for p, c in pairs]


_MAGMA = _hex_table(
    "00000401000501010601010802010902020b02020d03030f03031204041405041606051806051a07061c"
    "08071e0907200a08220b09240c09260d0a290e0b2b100b2d110c2f120d31130d34140e36150e38160f3b"
    "180f3d19103f1a10421c10441d11471e114920114b21114e22115024125325125527125829115a2a115c"
    "2c115f2d11612f116331116533106734106936106b38106c390f6e3b0f703d0f713f0f72400f74420f75"
    "440f764510774710784910784a10794c117a4e117b4f127b51127c52137c54137d56147d57157e59157e"
    "5a167e5c167f5d177f5f187f601880621980641a80651a80671b80681c816a1c816b1d816d1d816e1e81"
    "701f81721f817320817521817621817822817922827b23827c23827e2482802582812581832681842681"
    "8627818827818928818b29818c29818e2a81902a81912b81932b80942c80962c80982d80992d809b2e7f"
    "9c2e7f9e2f7fa02f7fa1307ea3307ea5317ea6317da8327daa337dab337cad347cae347bb0357bb2357b"
    "b3367ab5367ab73779b83779ba3878bc3978bd3977bf3a77c03a76c23b75c43c75c53c74c73d73c83e73"
    "ca3e72cc3f71cd4071cf4070d0416fd2426fd3436ed5446dd6456cd8456cd9466bdb476adc4869de4968"
    "df4a68e04c67e24d66e34e65e44f64e55064e75263e85362e95462ea5661eb5760ec5860ed5a5fee5b5e"
    "ef5d5ef05f5ef1605df2625df2645cf3655cf4675cf4695cf56b5cf66c5cf66e5cf7705cf7725cf8745c"
    "f8765cf9785df9795df97b5dfa7d5efa7f5efa815ffb835ffb8560fb8761fc8961fc8a62fc8c63fc8e64"
    "fc9065fd9266fd9467fd9668fd9869fd9a6afd9b6bfe9d6cfe9f6dfea16efea36ffea571fea772fea973"
    "feaa74feac76feae77feb078feb27afeb47bfeb67cfeb77efeb97ffebb81febd82febf84fec185fec287"
    "fec488fec68afec88cfeca8dfecc8ffecd90fecf92fed194fed395fed597fed799fed89afdda9cfddc9e"
    "fddea0fde0a1fde2a3fde3a5fde5a7fde7a9fde9aafdebacfcecaefceeb0fcf0b2fcf2b4fcf4b6fcf6b8"
    "fcf7b9fcf9bbfcfbbdfcfdbf"
)
_INFERNO = _hex_table(
    "00000401000501010601010802010a02020c02020e03021004031204031405041706041907051b08051d"
    "09061f0a07220b07240c08260d08290e092b10092d110a30120a32140b34150b37160b39180c3c190c3e"
    "1b0c411c0c431e0c451f0c48210c4a230c4c240c4f260c51280b53290b552b0b572d0b592f0a5b310a5c"
    "320a5e340a5f3609613809623909633b09643d09653e0966400a67420a68440a68450a69470b6a490b6a"
    "4a0c6b4c0c6b4d0d6c4f0d6c510e6c520e6d540f6d550f6d57106e59106e5a116e5c126e5d126e5f136e"
    "61136e62146e64156e65156e67166e69166e6a176e6c186e6d186e6f196e71196e721a6e741a6e751b6e"
    "771c6d781c6d7a1d6d7c1d6d7d1e6d7f1e6c801f6c82206c84206b85216b87216b88226a8a226a8c2369"
    "8d23698f24699025689225689326679526679727669827669a28659b29649d29649f2a63a02a63a22b62"
    "a32c61a52c60a62d60a82e5fa92e5eab2f5ead305dae305cb0315bb1325ab3325ab43359b63458b73557"
    "b93556ba3655bc3754bd3853bf3952c03a51c13a50c33b4fc43c4ec63d4dc73e4cc83f4bca404acb4149"
    "cc4248ce4347cf4446d04545d24644d34743d44842d54a41d74b3fd84c3ed94d3dda4e3cdb503bdd513a"
    "de5238df5337e05536e15635e25734e35933e45a31e55c30e65d2fe75e2ee8602de9612bea632aeb6429"
    "eb6628ec6726ed6925ee6a24ef6c23ef6e21f06f20f1711ff1731df2741cf3761bf37819f47918f57b17"
    "f57d15f67e14f68013f78212f78410f8850ff8870ef8890cf98b0bf98c0af98e09fa9008fa9207fa9407"
    "fb9606fb9706fb9906fb9b06fb9d07fc9f07fca108fca309fca50afca60cfca80dfcaa0ffcac11fcae12"
    "fcb014fcb216fcb418fbb61afbb81dfbba1ffbbc21fbbe23fac026fac228fac42afac62df9c72ff9c932"
    "f9cb35f8cd37f8cf3af7d13df7d340f6d543f6d746f5d949f5db4cf4dd4ff4df53f4e156f3e35af3e55d"
    "f2e661f2e865f2ea69f1ec6df1ed71f1ef75f1f179f2f27df2f482f3f586f3f68af4f88ef5f992f6fa96"
    "f8fb9af9fc9dfafda1fcffa4"
)
_VIRIDIS = _hex_table(
    "44015444025645045745055946075a46085c460a5d460b5e470d60470e61471063471164471365481467"
    "48166848176948186a481a6c481b6d481c6e481d6f481f70482071482173482374482475482576482677"
    "482878482979472a7a472c7a472d7b472e7c472f7d46307e46327e46337f463480453581453781453882"
    "443983443a83443b84433d84433e85423f854240864241864142874144874045884046883f47883f4889"
    "3e49893e4a893e4c8a3d4d8a3d4e8a3c4f8a3c508b3b518b3b528b3a538b3a548c39558c39568c38588c"
    "38598c375a8c375b8d365c8d365d8d355e8d355f8d34608d34618d33628d33638d32648e32658e31668e"
    "31678e31688e30698e306a8e2f6b8e2f6c8e2e6d8e2e6e8e2e6f8e2d708e2d718e2c718e2c728e2c738e"
    "2b748e2b758e2a768e2a778e2a788e29798e297a8e297b8e287c8e287d8e277e8e277f8e27808e26818e"
    "26828e26828e25838e25848e25858e24868e24878e23888e23898e238a8d228b8d228c8d228d8d218e8d"
    "218f8d21908d21918c20928c20928c20938c1f948c1f958b1f968b1f978b1f988b1f998a1f9a8a1e9b8a"
    "1e9c891e9d891f9e891f9f881fa0881fa1881fa1871fa28720a38620a48621a58521a68522a78522a884"
    "23a98324aa8325ab8225ac8226ad8127ad8128ae8029af7f2ab07f2cb17e2db27d2eb37c2fb47c31b57b"
    "32b67a34b67935b77937b87838b9773aba763bbb753dbc743fbc7340bd7242be7144bf7046c06f48c16e"
    "4ac16d4cc26c4ec36b50c46a52c56954c56856c66758c7655ac8645cc8635ec96260ca6063cb5f65cb5e"
    "67cc5c69cd5b6ccd5a6ece5870cf5773d05675d05477d1537ad1517cd2507fd34e81d34d84d44b86d549"
    "89d5488bd6468ed64590d74393d74195d84098d83e9bd93c9dd93ba0da39a2da37a5db36a8db34aadc32"
    "addc30b0dd2fb2dd2db5de2bb8de29bade28bddf26c0df25c2df23c5e021c8e020cae11fcde11dd0e11c"
    "d2e21bd5e21ad8e219dae319dde318dfe318e2e418e5e419e7e419eae51aece51befe51cf1e51df4e61e"
    "f6e620f8e621fbe723fde725"
)
_TURBO = _hex_table(
    "30123b32154333184a341b51351e5836215f37246638276d392a733a2d793b2f803c32863d358b3e3891"
    "3f3b973f3e9c4040a24143a74146ac4249b1424bb5434eba4451bf4454c34456c74559cb455ccf455ed3"
    "4661d64664da4666dd4669e0466be3476ee64771e94773eb4776ee4778f0477bf2467df44680f64682f8"
    "4685fa4687fb458afc458cfd448ffe4391fe4294ff4196ff4099ff3e9bfe3d9efe3ba0fd3aa3fc38a5fb"
    "37a8fa35abf833adf731aff52fb2f42eb4f22cb7f02ab9ee28bceb27bee925c0e723c3e422c5e220c7df"
    "1fc9dd1ecbda1ccdd81bd0d51ad2d21ad4d019d5cd18d7ca18d9c818dbc518ddc218dec018e0bd19e2bb"
    "19e3b91ae4b61ce6b41de7b21fe9af20eaac22ebaa25eca727eea42aefa12cf09e2ff19b32f29835f394"
    "38f4913cf58e3ff68a43f78746f8844af8804ef97d52fa7a55fa7659fb735dfc6f61fc6c65fd6969fd66"
    "6dfe6271fe5f75fe5c79fe597dff5680ff5384ff5188ff4e8bff4b8fff4992ff4796fe4499fe429cfe40"
    "9ffd3fa1fd3da4fc3ca7fc3aa9fb39acfb38affa37b1f936b4f836b7f735b9f635bcf534bef434c1f334"
    "c3f134c6f034c8ef34cbed34cdec34d0ea34d2e935d4e735d7e535d9e436dbe236dde037dfdf37e1dd37"
    "e3db38e5d938e7d739e9d539ebd339ecd13aeecf3aefcd3af1cb3af2c93af4c73af5c53af6c33af7c13a"
    "f8be39f9bc39faba39fbb838fbb637fcb336fcb136fdae35fdac34fea933fea732fea431fea130fe9e2f"
    "fe9b2dfe992cfe962bfe932afe9029fd8d27fd8a26fc8725fc8423fb8122fb7e21fa7b1ff9781ef9751d"
    "f8721cf76f1af66c19f56918f46617f36315f26014f15d13f05b12ef5811ed5510ec530feb500eea4e0d"
    "e84b0ce7490ce5470be4450ae2430ae14109df3f08dd3d08dc3b07da3907d83706d63506d43305d23105"
    "d02f05ce2d04cc2b04ca2a04c82803c52603c32503c12302be2102bc2002b91e02b71d02b41b01b21a01"
    "af1801ac1701a91601a71401a41301a112019e10019b0f01980e01950d01920b018e0a018b0902880802"
    "8507028106027e05027a0403"
)

#: palette name -> list of (position 0..1, (r, g, b) sRGB 0..255)
PALETTES: dict[str, list[tuple[float, tuple[int, int, int]]]] = {
    "iron": [(i / 255.0, c) for i, c in [
        (0, (0, 0, 4)), (32, (55, 0, 143)), (64, (145, 0, 156)), (96, (200, 16, 135)),
        (128, (231, 71, 20)), (160, (245, 124, 0)), (192, (254, 182, 0)),
        (224, (255, 231, 59)), (255, (255, 255, 251))]],
    "rainbow": _points([
        (0 / 4, (0, 0, 255)), (1 / 4, (0, 255, 255)), (2 / 4, (0, 255, 0)),
        (3 / 4, (255, 255, 0)), (4 / 4, (255, 0, 0))]),
    "white-hot": _points([(0.0, (0, 0, 0)), (1.0, (255, 255, 255))]),
    "black-hot": _points([(0.0, (255, 255, 255)), (1.0, (0, 0, 0))]),
    # FLIR-style look, no official table: see module docstring.
    "arctic": _points([
        (0.00, (8, 10, 40)), (0.20, (20, 36, 118)), (0.40, (36, 90, 190)),
        (0.55, (90, 150, 222)), (0.65, (196, 118, 62)), (0.80, (238, 160, 30)),
        (0.92, (255, 212, 64)), (1.00, (255, 250, 205))]),
    "lava": _points([
        (0.00, (0, 0, 0)), (0.15, (20, 30, 95)), (0.30, (16, 100, 112)),
        (0.45, (110, 32, 64)), (0.60, (196, 30, 20)), (0.75, (242, 104, 10)),
        (0.90, (255, 204, 52)), (1.00, (255, 255, 255))]),
    "inferno": _INFERNO,
    "magma": _MAGMA,
    "turbo": _TURBO,
    "viridis": _VIRIDIS,
}


def palette_name(name: str) -> str:
    """The PALETTES key of a palette name as a user may write it ("Black Hot", "black_hot");
    ValueError naming the choices for an unknown one."""
    key = str(name).strip().lower().replace("_", "-").replace(" ", "-")
    if key not in PALETTES:
        raise ValueError(f"unknown palette {name!r}; choose one of {sorted(PALETTES)}")
    return key


def palette_lut(name: str = "iron", n: int = 256, reverse: bool = False) -> np.ndarray:
    """(n, 3) uint8 sRGB lookup table, interpolated linearly in sRGB between control points.

    Names are case-insensitive and accept ``_`` for ``-`` (``white_hot`` == ``white-hot``).
    """
    key = palette_name(name)
    pos = np.array([p for p, _ in PALETTES[key]])
    rgb = np.array([c for _, c in PALETTES[key]], dtype=np.float64)
    x = np.linspace(0.0, 1.0, n)
    lut = np.stack([np.interp(x, pos, rgb[:, k]) for k in range(3)], axis=1)
    if reverse:
        lut = lut[::-1]
    return np.round(lut).astype(np.uint8)


def colorize(T: np.ndarray, vmin: float, vmax: float, name: str = "iron",
             reverse: bool = False) -> np.ndarray:
    """(..., 3) uint8 sRGB for temperatures T (°C); NaN -> NO_DATA_RGB; clamped at the ends."""
    lut = palette_lut(name, 256, reverse)
    T = np.asarray(T, dtype=np.float64)
    x = (T - vmin) / max(vmax - vmin, 1e-12)
    i = np.clip(np.round(np.nan_to_num(x, nan=0.0) * 255), 0, 255).astype(np.int64)
    out = lut[i]
    out[~np.isfinite(T)] = NO_DATA_RGB
    return out


def _rgb(c, what: str) -> np.ndarray:
    a = np.asarray(c, dtype=np.float64).reshape(-1)
    if a.size != 3 or not np.all(np.isfinite(a)) or a.min() < 0 or a.max() > 255:
        raise ValueError(f"{what} must be an (r, g, b) colour with components 0..255, got {c!r}")
    return np.round(a).astype(np.uint8)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luma of sRGB values (..., 3) -> (...) float 0..255."""
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb[..., 0] * 0.2126 + rgb[..., 1] * 0.7152 + rgb[..., 2] * 0.0722


#: Named colours a user may give for an isotherm band or an alarm (sRGB 0..255); ``#RRGGBB``
#: is accepted too (parse_colour).
COLOUR_NAMES: dict[str, tuple[int, int, int]] = {
    "red": (255, 0, 0), "green": (0, 255, 0), "blue": (0, 0, 255), "cyan": (0, 255, 255),
    "magenta": (255, 0, 255), "yellow": (255, 255, 0), "white": (255, 255, 255),
    "black": (0, 0, 0), "grey": (128, 128, 128), "gray": (128, 128, 128),
    "orange": (255, 128, 0), "purple": (128, 0, 255), "pink": (255, 105, 180),
    "lime": (128, 255, 0), "azure": (0, 128, 255), "brown": (139, 69, 19),
}

#: The most isotherm bands the Blender material evaluates live (one node chain each); the
#: batch refuses more, so that model.blend shows what the GLB and the legend show.
MAX_BANDS = 8
#: Band kinds: T in [low, high], T >= low, T <= high (all inclusive).
BAND_KINDS = ("between", "above", "below")


def parse_colour(text) -> tuple[int, int, int]:
    """(r, g, b) 0..255 of a colour name (COLOUR_NAMES, case-insensitive) or ``#RRGGBB``;
    ValueError naming the choices otherwise."""
    t = str(text).strip().lower()
    if t in COLOUR_NAMES:
        return COLOUR_NAMES[t]
    if re.fullmatch(r"#[0-9a-f]{6}", t):
        return tuple(int(t[i:i + 2], 16) for i in (1, 3, 5))
    raise ValueError(f"'{text}' is not a colour: give #RRGGBB or one of "
                     + ", ".join(sorted(k for k in COLOUR_NAMES if k != "gray")))


def colour_hex(rgb) -> str:
    """``#rrggbb`` of an (r, g, b) 0..255 colour."""
    r, g, b = (int(v) for v in _rgb(rgb, "colour"))
    return f"#{r:02x}{g:02x}{b:02x}"


@dataclass
class IsothermBand:
    """One isotherm band: ``kind`` "between" (low <= T <= high), "above" (T >= low) or
    "below" (T <= high), temperatures in °C, bounds inclusive; ``colour`` (r, g, b) 0..255.
    A "between" band given its bounds the wrong way round takes them in order."""

    kind: str
    low: float | None = None
    high: float | None = None
    colour: tuple = (0, 255, 255)
    name: str = ""

    def __post_init__(self):
        self.kind = str(self.kind).strip().lower()
        if self.kind not in BAND_KINDS:
            raise ValueError(f"isotherm kind must be one of {', '.join(BAND_KINDS)}, got "
                             f"{self.kind!r}")
        need = {"between": ("low", "high"), "above": ("low",), "below": ("high",)}[self.kind]
        for k in ("low", "high"):
            v = getattr(self, k)
            if k not in need:
                setattr(self, k, None)
                continue
            try:
                v = float(v)
            except (TypeError, ValueError):
                v = float("nan")
            if not math.isfinite(v) or v <= -273.15:
                raise ValueError(f"an isotherm '{self.kind}' band needs a finite {k} "
                                 f"temperature above -273.15 °C, got {getattr(self, k)!r}")
            setattr(self, k, v)
        if self.kind == "between" and self.high < self.low:
            self.low, self.high = self.high, self.low
        self.colour = tuple(int(c) for c in _rgb(self.colour, "isotherm colour"))
        if not self.name:
            self.name = self.label()

    def label(self) -> str:
        """"15-20 °C", "above 25 °C", "below 10 °C"."""
        if self.kind == "between":
            return f"{self.low:g}-{self.high:g} °C"
        if self.kind == "above":
            return f"above {self.low:g} °C"
        return f"below {self.high:g} °C"

    def interval(self) -> tuple[float, float]:
        """(lo, hi) °C of the band, -inf / inf for an open end."""
        return (-math.inf if self.low is None else self.low,
                math.inf if self.high is None else self.high)

    def mask(self, T) -> np.ndarray:
        """bool mask of the finite temperatures in the band."""
        T = np.asarray(T, dtype=np.float64)
        lo, hi = self.interval()
        with np.errstate(invalid="ignore"):
            return np.isfinite(T) & (T >= lo) & (T <= hi)

    def as_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "low_C": self.low, "high_C": self.high,
                "colour": colour_hex(self.colour)}

    @classmethod
    def from_dict(cls, d) -> "IsothermBand":
        if isinstance(d, IsothermBand):
            return d
        if not isinstance(d, dict):
            raise ValueError(f"an isotherm band must be a mapping, got {d!r}")
        colour = d.get("colour", d.get("color", (0, 255, 255)))
        if isinstance(colour, str):
            colour = parse_colour(colour)
        return cls(d.get("kind", "between"), d.get("low_C", d.get("low")),
                   d.get("high_C", d.get("high")), colour, d.get("name", ""))


def _rest(rest) -> str:
    rest = "palette" if rest is None else str(rest).lower()
    if rest == "gray":
        rest = "grey"
    if rest not in ("grey", "palette"):
        raise ValueError(f"isotherm rest must be 'grey' or 'palette', got {rest!r}")
    return rest


def grey_of(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8: each colour's Rec. 709 luma (on the sRGB values) as a grey."""
    g = np.round(luminance(rgb)).clip(0, 255).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=-1)


def apply_rules(out: np.ndarray, T, vmin: float, vmax: float, below=None, above=None,
                bands=(), rest=None, alarms=()) -> np.ndarray:
    """The colour rules of colorize_ex on palette colours ``out`` (..., 3) uint8 of the
    temperatures T (modified in place and returned); the legend and the viewport colour bar
    apply them to their own bars."""
    T = np.asarray(T, dtype=np.float64)
    finite = np.isfinite(T)
    bands = [IsothermBand.from_dict(b) for b in (bands or ())]
    if bands and _rest(rest) == "grey":
        out[...] = grey_of(out)
    inband = np.zeros(T.shape, dtype=bool)
    masks = []
    for b in bands:
        m = b.mask(T)
        masks.append((m, np.asarray(b.colour, np.uint8)))
        inband |= m
    with np.errstate(invalid="ignore"):
        if below is not None:
            out[finite & (T < vmin) & ~inband] = _rgb(below, "below")
        if above is not None:
            out[finite & (T > vmax) & ~inband] = _rgb(above, "above")
    for m, c in masks:                     # later bands over earlier ones
        out[m] = c
    for a in alarms or ():                 # alarms over the bands, later over earlier
        m = np.asarray(a.mask(T), dtype=bool) & finite
        out[m] = _rgb(a.colour, "alarm colour")
    return out


def colorize_ex(T: np.ndarray, vmin: float, vmax: float, name: str = "iron",
                reverse: bool = False, below=None, above=None, isotherm=None, *,
                bands=None, rest=None, alarms=None) -> np.ndarray:
    """(..., 3) uint8 sRGB for temperatures T (°C) with out-of-range colours, isotherm bands
    and alarms.

    * ``below`` / ``above``: (r, g, b) for T < vmin / T > vmax; None clamps to the end colours.
    * ``bands``: IsothermBand (or their as_dict()) list: T in a band gets its colour; with
      ``rest="grey"`` every other temperature is drawn grey (the luminance of its palette
      colour), with ``rest="palette"`` (default) in the palette. ``below``/``above`` still
      mark out-of-range values outside every band.
    * ``isotherm=(lo, hi, rgb, rest)``: one "between" band (the single isotherm of earlier
      versions; not together with ``bands``).
    * ``alarms``: objects with ``mask(T)`` (bool) and ``colour`` (addon.inspection.alarms:
      dew point, f_Rsi): where the mask holds, their colour.
    * Precedence: NaN/inf (-> NO_DATA_RGB) > alarms (later over earlier) > bands (later over
      earlier) > below/above > palette / rest.
    """
    T = np.asarray(T, dtype=np.float64)
    vmin, vmax = float(vmin), float(vmax)
    if not (math.isfinite(vmin) and math.isfinite(vmax)) or vmax < vmin:
        raise ValueError(f"bad colour range {vmin!r}..{vmax!r}: need finite vmin <= vmax")
    if isotherm is not None:
        if bands:
            raise ValueError("give either isotherm (one band) or bands, not both")
        try:
            lo, hi, colour, rest = isotherm
        except (TypeError, ValueError):
            raise ValueError("isotherm must be (lo, hi, (r, g, b), 'grey' | 'palette')") from None
        bands = [IsothermBand("between", lo, hi, colour)]
    rest = _rest(rest)
    out = colorize(T, vmin, vmax, name, reverse)
    apply_rules(out, T, vmin, vmax, below, above, bands, rest, alarms)
    out[~np.isfinite(T)] = NO_DATA_RGB
    return out


# ---------------------------------------------------------------------------------------------
# Ranges (°C)

def _ensure_span(lo: float, hi: float) -> tuple[float, float]:
    if hi <= lo:
        hi = lo + 1e-3
    return float(lo), float(hi)


def percentile_range(T: np.ndarray, low: float = 2.0, high: float = 98.0) -> tuple[float, float]:
    """The automatic display range: (vmin, vmax) °C, the ``low`` and ``high`` percentiles
    (default 2-98 %) of the finite values; (0, 1) when there are none, and vmax a millikelvin
    above vmin when they coincide."""
    if not (0.0 <= low <= high <= 100.0):
        raise ValueError(f"percentiles must satisfy 0 <= lo <= hi <= 100, got {low}, {high}")
    v = np.asarray(T)[np.isfinite(T)]
    if v.size == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(v, [low, high])
    if hi <= lo:
        hi = lo + 1e-3
    return float(lo), float(hi)


def range_from_mask(T: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """Range of a region of interest: (min, max) of the finite T where ``mask`` is true."""
    T = np.asarray(T, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != T.shape:
        raise ValueError(f"region mask shape {mask.shape} does not match the image {T.shape}")
    v = T[mask & np.isfinite(T)]
    if v.size == 0:
        raise ValueError("the region of interest holds no valid temperatures; "
                         "draw it over measured pixels")
    return _ensure_span(v.min(), v.max())


def range_mean_of_images(images: list[np.ndarray]) -> tuple[float, float]:
    """Mean of the per-image minima and of the per-image maxima (NaN ignored; empty images
    skipped)."""
    limits = []
    for im in images:
        v = np.asarray(im, dtype=np.float64)
        v = v[np.isfinite(v)]
        if v.size:
            limits.append((v.min(), v.max()))
    if not limits:
        raise ValueError("no image holds valid temperatures; cannot derive a colour range")
    return range_mean_of_limits(limits)


def range_mean_of_limits(limits) -> tuple[float, float]:
    """The "images" display range: the mean of the images' minima and the mean of their
    maxima, from each image's (min, max) °C (what report.json's "valid_range_C" holds)."""
    return _ensure_span(float(np.mean([a for a, _ in limits])),
                        float(np.mean([b for _, b in limits])))


@dataclass
class RangeLock:
    """A locked colour range kept across models and sessions (small JSON file).

    ``units`` is always ``"degC"`` (texels are °C).
    """

    vmin: float
    vmax: float
    palette: str = "iron"
    reverse: bool = False
    units: str = "degC"

    def __post_init__(self):
        self.vmin, self.vmax = float(self.vmin), float(self.vmax)
        if not (math.isfinite(self.vmin) and math.isfinite(self.vmax)) or self.vmax <= self.vmin:
            raise ValueError(f"locked range needs finite vmin < vmax, got {self.vmin}..{self.vmax}")
        self.palette = palette_name(self.palette)
        self.reverse = bool(self.reverse)
        if self.units != "degC":
            raise ValueError(f"locked range units must be 'degC', got {self.units!r}")

    @property
    def range(self) -> tuple[float, float]:
        return self.vmin, self.vmax

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "RangeLock":
        if not isinstance(d, dict) or "vmin" not in d or "vmax" not in d:
            raise ValueError("a range lock needs at least 'vmin' and 'vmax'")
        known = {"vmin", "vmax", "palette", "reverse", "units"}
        return cls(**{k: v for k, v in d.items() if k in known})

    @classmethod
    def from_json(cls, text: str) -> "RangeLock":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"range lock is not valid JSON: {e}") from None
        return cls.from_dict(d)

    def save(self, path: str | os.PathLike) -> None:
        with atomic_file(path, "w", encoding="utf-8") as f:
            f.write(self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> "RangeLock":
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
            return cls.from_json(text)
        except OSError as e:
            raise SurveyError(f"cannot read range lock: {e.strerror or e}", path,
                              hint="check the path or save a new lock") from None
        except (ValueError, TypeError) as e:
            raise SurveyError(f"invalid range lock: {e}", path,
                              hint="save the lock again from the Thermal panel") from None

    def colorize(self, T: np.ndarray, **kwargs) -> np.ndarray:
        """colorize_ex with this lock's range, palette and direction."""
        return colorize_ex(T, self.vmin, self.vmax, self.palette, self.reverse, **kwargs)
