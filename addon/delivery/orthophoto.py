"""Thermal orthophotos of façades: the temperature texture resampled on a regular grid in a
plane, written as a float32 TIFF (°C, NaN = no data) and a colour PNG with scale bar and
legend. No bpy.

Conventions
-----------
- World units are metres, temperatures °C; pixel sizes are metres (``0.005`` = 5 mm).
- A ``Plane`` has an ``origin``, a unit ``normal`` pointing to the viewer (out of the
  façade, toward the cameras), and in-plane unit axes ``u`` (horizontal: perpendicular to
  world up +Z; left to right as seen from the side the normal points to) and ``v`` (up the
  plane); ``u x v = normal``. For a plane within ``HORIZONTAL_DEG`` of horizontal (roof,
  floor), ``u`` is the points' first principal axis (else world X in the plane), signed to
  point along +X (else +Y). Plane coordinates of a point X: ``s = (X - origin) . u``,
  ``t = (X - origin) . v``, depth ``d = (X - origin) . normal`` (> 0 in front).
- The orthophoto looks at the plane from the normal's side: columns run along +u (left to
  right), rows run down (-v), row 0 at the top. Pixel (row i, col j) has its centre at
  ``corner + (j + 0.5) col_step + (i + 0.5) row_step`` with ``col_step = p u`` and
  ``row_step = -p v``; ``corner`` is the world position of the top-left corner of the
  top-left pixel, on the plane.
- Each pixel centre casts one ray along -normal from in front of the plane (Embree,
  ``addon.raycast``); the first hit on the mesh (either side of a face) gives the value,
  its UV interpolated with the hit's barycentrics and the texture sampled as in
  ``addon.delivery.pointcloud.sample_texture`` (T bilinear over finite texels; n, std from the
  nearest seen texel). With ``max_depth`` only surface within +-max_depth of the plane counts (rays
  start at +max_depth, so things farther in front, e.g. trees, are not seen); pixels without such a
  hit are NaN.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..display.colorbar import legend_image, put_text, text_size
from ..display.palettes import colorize, percentile_range
from ..errors import SurveyError
from ..formats.png import write_png
from ..outputs import atomic_file, check_new
from ..raycast import RayCaster
from .pointcloud import corner_uv, sample_texture, texture_channels, uv_at

__all__ = [
    "Plane", "fit_plane", "plane_from_faces", "dominant_facade", "Ortho", "orthophoto",
    "write_ortho_tiff", "scale_bar_length", "ortho_png_image", "write_ortho_png", "HORIZONTAL_DEG",
]

UP = np.array([0.0, 0.0, 1.0])
HORIZONTAL_DEG = 1.0          # planes closer than this to horizontal use a principal axis
MAX_PIXELS = 100_000_000      # default refusal limit of one orthophoto (400 MB float32)
_ROWS_RAYS = 1 << 20          # rays cast at once


# =================================================================================== planes

def _unit(x, what="vector") -> np.ndarray:
    x = np.asarray(x, np.float64).reshape(3)
    n = float(np.linalg.norm(x))
    if not (math.isfinite(n) and n > 0):
        raise SurveyError(f"the plane's {what} {x.tolist()} has no direction.",
                          hint="Give a non-zero normal (e.g. 0 -1 0 for a façade facing -Y).")
    return x / n


@dataclass
class Plane:
    """A façade plane (see the module docstring for the axes); ``rms`` is the RMS distance
    (m) of the fitted points or surface from it (NaN for a given plane)."""

    origin: np.ndarray
    normal: np.ndarray
    u: np.ndarray
    v: np.ndarray
    rms: float = float("nan")

    @classmethod
    def from_normal(cls, origin, normal, up=UP, principal=None, rms=float("nan")) -> "Plane":
        """The plane through ``origin`` with unit ``normal`` (toward the viewer) and the axes
        of the convention; ``principal``: in-plane direction for near-horizontal planes."""
        n = _unit(normal, "normal")
        up = _unit(up, "up direction")
        u = np.cross(up, n)
        if np.linalg.norm(u) < math.sin(math.radians(HORIZONTAL_DEG)):
            cand = [principal] if principal is not None else []
            for c in cand + [np.array([1.0, 0, 0]), np.array([0, 1.0, 0])]:
                u = np.asarray(c, np.float64) - np.dot(c, n) * n
                if np.linalg.norm(u) > 0.1:
                    break
            k = 0 if abs(u[0]) > 1e-9 * np.linalg.norm(u) else 1
            u = u if u[k] >= 0 else -u
        u = u / np.linalg.norm(u)
        v = np.cross(n, u)
        return cls(np.asarray(origin, np.float64).reshape(3).copy(), n, u, v / np.linalg.norm(v),
                   float(rms))

    def coords(self, P) -> np.ndarray:
        """(N, 3) plane coordinates (s, t, d) of world points P (m)."""
        r = np.asarray(P, np.float64).reshape(-1, 3) - self.origin
        return np.stack([r @ self.u, r @ self.v, r @ self.normal], axis=1)

    def world(self, s, t, d=0.0) -> np.ndarray:
        """World points of plane coordinates (broadcast arrays) -> (..., 3)."""
        s, t, d = np.broadcast_arrays(*(np.asarray(x, np.float64) for x in (s, t, d)))
        return (self.origin + s[..., None] * self.u + t[..., None] * self.v
                + d[..., None] * self.normal)

    def as_dict(self) -> dict:
        return {"origin": self.origin.tolist(), "normal": self.normal.tolist(),
                "u": self.u.tolist(), "v": self.v.tolist(),
                "rms_m": None if not math.isfinite(self.rms) else self.rms}


def _orient(n, origin, toward, fallback=None):
    if toward is not None:
        T = np.asarray(toward, np.float64).reshape(-1, 3)
        side = float(np.dot(T.mean(axis=0) - origin, n))
        return n if side >= 0 else -n
    if fallback is not None and float(np.dot(fallback, n)) < 0:
        return -n
    if fallback is None:                     # deterministic: largest component positive
        return n if n[int(np.argmax(np.abs(n)))] >= 0 else -n
    return n


def _from_moments(mean, cov, toward, fallback, up, origin_shift) -> Plane:
    w, e = np.linalg.eigh(cov)
    n = e[:, 0]
    origin = mean + origin_shift
    n = _orient(n, origin, toward, fallback)
    return Plane.from_normal(origin, n, up, principal=e[:, 2], rms=math.sqrt(max(w[0], 0.0)))


def fit_plane(points, weights=None, toward=None, up=UP) -> Plane:
    """Least-squares plane of points (N, 3) m (optionally weighted): through their centroid,
    normal = smallest principal axis. The normal is turned toward ``toward`` (a point or
    points, e.g. the camera centres; their mean decides); without it the sign is only
    deterministic (largest normal component positive). ``rms``: RMS point distance (m)."""
    P = np.asarray(points, np.float64).reshape(-1, 3)
    if len(P) < 3 or not np.all(np.isfinite(P)):
        raise SurveyError(f"a plane needs at least 3 finite points, got {len(P)}.",
                          hint="Select at least one face of the façade.")
    w = np.ones(len(P)) if weights is None else np.asarray(weights, np.float64).reshape(-1)
    shift = P.mean(axis=0)
    Q = P - shift
    m = (w[:, None] * Q).sum(axis=0) / w.sum()
    R = Q - m
    cov = (w[:, None] * R).T @ R / w.sum()
    return _from_moments(m, cov, toward, None, up, shift)


def _select(faces, n_faces) -> np.ndarray:
    if faces is None:
        return np.arange(n_faces)
    f = np.asarray(faces)
    if f.dtype == bool:
        if f.shape != (n_faces,):
            raise SurveyError(f"the face mask has {f.size} entries for {n_faces} faces.",
                              hint="Pass one True/False per face, or face indices.")
        return np.flatnonzero(f)
    f = f.astype(np.int64).reshape(-1)
    if len(f) and (f.min() < 0 or f.max() >= n_faces):
        raise SurveyError(f"face indices {f.min()}..{f.max()} outside the mesh's {n_faces} "
                          "faces.", hint="Select faces of this mesh.")
    return f


def plane_from_faces(V, F, faces=None, toward=None, up=UP) -> Plane:
    """Area-weighted plane of the faces (all, a bool mask or indices): the exact least-squares
    plane of the triangles' surface (second moments of each triangle). The normal points to
    ``toward`` when given, else to the side most of the selected area faces (winding).
    ``rms``: RMS distance of the surface from the plane (m)."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    sel = _select(faces, len(F))
    if len(sel) == 0:
        raise SurveyError("no faces are selected for the façade plane.",
                          hint="Select the faces of the façade (or give the plane).")
    tri = V[F[sel]]
    shift = tri.reshape(-1, 3).mean(axis=0)
    tri = tri - shift
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    A = float(area.sum())
    if not A > 0:
        raise SurveyError("the selected faces have no area.",
                          hint="Select faces of the façade, not degenerate triangles.")
    c = tri.mean(axis=1)
    m = (area[:, None] * c).sum(axis=0) / A
    S = np.einsum("f,fki,fkj->ij", area, tri, tri) + 9 * np.einsum("f,fi,fj->ij", area, c, c)
    cov = S / (12 * A) - np.outer(m, m)
    return _from_moments(m, cov, toward, cr.sum(axis=0), up, shift)


def dominant_facade(V, F, toward, angle_deg: float = 20.0, depth: float = 0.5) -> np.ndarray:
    """(F,) bool: the faces of the largest planar surface the cameras see, the façade an
    orthophoto is made of when nobody chose one. Faces are weighted by area times the
    number of cameras ``toward`` ((N, 3) centres; None: area alone) in front of them, binned
    by normal direction; the faces within ``angle_deg`` of the heaviest bin's mean normal
    are then cut to those within ``depth`` m of the heaviest offset along it: a wall, not
    the whole building."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    tri = V[F]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    ok = area > 0
    n = np.zeros_like(cr)
    n[ok] = cr[ok] / (2 * area[ok, None])
    cen = tri.mean(axis=1)
    weight = area.copy()                            # area x cameras in front of the face
    if toward is not None and len(toward):
        eyes = np.asarray(toward, np.float64).reshape(-1, 3)
        for i in range(0, len(F), 65536):
            sl = slice(i, i + 65536)
            front = (n[sl] @ eyes.T - np.einsum("ij,ij->i", n[sl], cen[sl])[:, None]) > 0
            weight[sl] *= front.sum(axis=1)
    seen = ok & (weight > 0)
    if not seen.any():
        return ok
    # direction bins: the dominant axis and the two others quantised (a cube map, 8 x 8)
    ax = np.abs(n).argmax(axis=1)
    sign = np.take_along_axis(n, ax[:, None], 1)[:, 0] > 0
    uv = np.stack([n[np.arange(len(n)), (ax + 1) % 3], n[np.arange(len(n)), (ax + 2) % 3]], 1)
    q = np.clip(((uv + 1) * 4).astype(np.int64), 0, 7)
    key = ((ax * 2 + sign) * 8 + q[:, 0]) * 8 + q[:, 1]
    best = np.bincount(key[seen], weights=weight[seen], minlength=6 * 64).argmax()
    m = (area[seen & (key == best), None] * n[seen & (key == best)]).sum(axis=0)
    m /= np.linalg.norm(m)
    close = seen & (n @ m >= np.cos(np.radians(angle_deg)))
    d = cen @ m
    step = depth / 2
    lo = d[close].min()
    hist = np.bincount(((d[close] - lo) / step).astype(np.int64), weights=weight[close])
    peak = lo + (hist.argmax() + 0.5) * step
    return close & (np.abs(d - peak) <= depth)


# ============================================================================== orthophoto

@dataclass
class Ortho:
    """An orthophoto: ``T`` (H, W) float32 °C (NaN = no data), every sampled texture channel
    in ``channels`` (float32; n = 0 where nothing was hit), ``depth`` (H, W) float32 m of the
    hit in front of the plane (NaN = no hit), ``face`` (H, W) int64 (-1), on the grid of
    ``plane`` with ``pixel_size`` m; ``extent`` = (s0, s1, t0, t1) plane coordinates (m) of the
    grid's edges (column 0 starts at s0, row 0 at t1)."""

    T: np.ndarray
    channels: dict
    depth: np.ndarray
    face: np.ndarray
    plane: Plane
    pixel_size: float
    extent: tuple
    max_depth: float | None = None
    info: dict = field(default_factory=dict)

    @property
    def height(self) -> int:
        return int(self.T.shape[0])

    @property
    def width(self) -> int:
        return int(self.T.shape[1])

    @property
    def corner(self) -> np.ndarray:
        """World position of the top-left corner of the top-left pixel (on the plane)."""
        return self.plane.world(self.extent[0], self.extent[3])

    @property
    def col_step(self) -> np.ndarray:
        return self.pixel_size * self.plane.u

    @property
    def row_step(self) -> np.ndarray:
        return -self.pixel_size * self.plane.v

    def pixel_to_world(self, x, y, depth=0.0) -> np.ndarray:
        """World points of continuous pixel coordinates (x along columns, y along rows; the
        centre of pixel (row i, col j) is (j + 0.5, i + 0.5)) at ``depth`` m in front."""
        x, y, d = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (x, y, depth)))
        return (self.corner + x[..., None] * self.col_step + y[..., None] * self.row_step
                + d[..., None] * self.plane.normal)

    def pixel_centre(self, rows, cols) -> np.ndarray:
        """World points (on the plane) of the centres of pixels (rows, cols)."""
        return self.pixel_to_world(np.asarray(cols) + 0.5, np.asarray(rows) + 0.5)

    def world_to_pixel(self, P) -> np.ndarray:
        """(N, 3) continuous (x, y, depth) of world points: pixel coordinates as in
        ``pixel_to_world`` and the depth in front of the plane (m)."""
        s, t, d = self.plane.coords(P).T
        return np.stack([(s - self.extent[0]) / self.pixel_size,
                         (self.extent[3] - t) / self.pixel_size, d], axis=1)

    def geo_dict(self) -> dict:
        """The pixel grid in world coordinates (JSON-able)."""
        return {"corner_world": self.corner.tolist(), "col_step_world": self.col_step.tolist(),
                "row_step_world": self.row_step.tolist(),
                "pixel_centre": "world = corner + (col + 0.5) col_step + (row + 0.5) row_step",
                "extent_plane_m": [float(x) for x in self.extent],
                "width": self.width, "height": self.height, "pixel_size_m": self.pixel_size}


def _default_extent(st, d, F, sel, max_depth, p):
    tri_ok = np.ones(len(sel), bool)
    if max_depth is not None:
        tri_ok = (np.abs(d[F[sel]]) <= max_depth).any(axis=1)
    idx = np.unique(F[sel[tri_ok]])
    if len(idx) == 0:
        within = f" within {max_depth:g} m of the plane" if max_depth is not None else ""
        raise SurveyError(f"no selected face lies{within}, so the orthophoto has no extent.",
                          hint="Check the plane (origin, normal) and the face selection, or "
                               "give a larger depth or the extent.")
    lo, hi = st[idx].min(axis=0), st[idx].max(axis=0)
    s0 = math.floor(lo[0] / p + 1e-9) * p
    s1 = math.ceil(hi[0] / p - 1e-9) * p
    t0 = math.floor(lo[1] / p + 1e-9) * p
    t1 = math.ceil(hi[1] / p - 1e-9) * p
    return s0, max(s1, s0 + p), t0, max(t1, t0 + p)


def orthophoto(V, F, uv_corners, channels, plane: Plane, pixel_size: float, extent=None,
               max_depth: float | None = None, faces=None, max_pixels: int = MAX_PIXELS,
               caster=None) -> Ortho:
    """Resample the temperature texture of mesh (V, F) onto ``plane`` (see the module
    docstring).

    ``uv_corners``: (F, 3, 2) glTF UVs or the Atlas; ``channels``: {'T', 'n', 'std', ...}
    (H, W) texture images, rows top-down (or the T image alone). ``pixel_size`` m.
    ``extent`` (s0, s1, t0, t1) plane coordinates (m) of the grid; default: the bounding
    rectangle of ``faces`` (all faces, a bool mask or indices), of those with a vertex within
    ``max_depth`` of the plane, snapped outward to multiples of the pixel size. Refuses grids
    over ``max_pixels``. ``caster``: an ``addon.raycast.RayCaster`` of (V, F) to reuse.
    """
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    uvc = corner_uv(uv_corners, len(F))
    ch, _, _ = texture_channels(channels)
    p = float(pixel_size)
    if not (math.isfinite(p) and p > 0):
        raise SurveyError(f"the pixel size {pixel_size!r} is not a positive length.",
                          hint="Give the orthophoto pixel size, e.g. --ortho-pixel 5 (mm).")
    if max_depth is not None and not float(max_depth) > 0:
        raise SurveyError(f"the depth range {max_depth!r} is not a positive length.",
                          hint="Give the depth around the plane in metres, e.g. 0.5.")
    sd = plane.coords(V)
    if extent is None:
        s0, s1, t0, t1 = _default_extent(sd[:, :2], sd[:, 2], F, _select(faces, len(F)),
                                         max_depth, p)
    else:
        s0, s1, t0, t1 = (float(x) for x in extent)
        if not (s1 > s0 and t1 > t0):
            raise SurveyError(f"the extent {tuple(extent)} is empty (need s0 < s1, t0 < t1).",
                              hint="Give the extent as left, right, bottom, top in metres "
                                   "on the plane.")
    W = max(1, math.ceil((s1 - s0) / p - 1e-9))
    H = max(1, math.ceil((t1 - t0) / p - 1e-9))
    if W * H > max_pixels:
        raise SurveyError(f"an orthophoto of {(s1 - s0):.3g} x {(t1 - t0):.3g} m at "
                          f"{p * 1000:g} mm per pixel has {W} x {H} pixels, more than "
                          f"{max_pixels}.", hint="Use a larger pixel size, a smaller extent "
                                                 "or a depth limit.")
    s1, t0 = s0 + W * p, t1 - H * p
    if max_depth is None:
        size = float(np.ptp(V, axis=0).max()) if len(V) else 1.0
        front = float(sd[:, 2].max()) + 0.01 * size + p
        t_max = np.inf
    else:
        front = float(max_depth)
        t_max = 2.0 * front
    caster = caster or RayCaster(V, F)
    out = {k: np.full((H, W), 0.0 if k == "n" else np.nan, np.float32) for k in ch}
    depth = np.full((H, W), np.nan, np.float32)
    face = np.full((H, W), -1, np.int64)
    s = s0 + (np.arange(W) + 0.5) * p
    step = max(1, _ROWS_RAYS // W)
    for r0 in range(0, H, step):
        rows = np.arange(r0, min(H, r0 + step))
        t = t1 - (rows + 0.5) * p
        o = plane.world(s[None, :], t[:, None], front).reshape(-1, 3)
        th, fh, bu, bv = caster.intersect(o, np.broadcast_to(-plane.normal, o.shape))
        hit = np.flatnonzero((fh >= 0) & (th <= t_max))
        if not len(hit):
            continue
        ii, jj = rows[hit // W], hit % W
        face[ii, jj] = fh[hit]
        depth[ii, jj] = front - th[hit]
        smp = sample_texture(ch, uv_at(uvc, fh[hit], np.stack([bu[hit], bv[hit]], axis=1)))
        for k, val in smp.items():
            out[k][ii, jj] = val
    info = {"hits": int((face >= 0).sum()), "pixels": W * H,
            "faces_seen": int(len(np.unique(face[face >= 0])))}
    return Ortho(out["T"], out, depth, face, plane, p, (s0, s1, t0, t1),
                 None if max_depth is None else float(max_depth), info)


# ==================================================================================== TIFF

def _meta(ortho: Ortho) -> dict:
    T = ortho.T
    ok = np.isfinite(T)
    return {"software": f"Thermal 3D {__version__}", "kind": "thermal orthophoto",
            "units": "degC", "nodata": "NaN", "pixel_size_m": ortho.pixel_size,
            "plane": ortho.plane.as_dict(), "grid": ortho.geo_dict(),
            "max_depth_m": ortho.max_depth,
            "view": "from the side the plane normal points to; columns along +u (left to "
                    "right), rows along -v (top down)",
            "temperature_min_C": float(T[ok].min()) if ok.any() else None,
            "temperature_max_C": float(T[ok].max()) if ok.any() else None,
            "coverage": float(ok.mean()) if T.size else 0.0}


def write_ortho_tiff(path, ortho: Ortho, overwrite: bool = False,
                     world_file: bool = False) -> str:
    """Single-band float32 TIFF of ``ortho.T`` (°C, NaN nodata: GDAL_NODATA tag 42113 =
    'nan'), zlib-compressed, resolution tags in pixels per cm, and an ImageDescription JSON
    with units, pixel size, plane and the pixel grid in world coordinates (``_meta``).
    ``world_file``: also a ``.tfw`` beside it mapping pixels to *plane* coordinates (s, t) m,
    not map coordinates. Refuses to replace an existing file unless ``overwrite``."""
    import tifffile

    path = check_new(path, overwrite, "the file")
    tfw = os.path.splitext(path)[0] + ".tfw"
    if world_file:
        check_new(tfw, overwrite, "the file")
    res = 1.0 / (ortho.pixel_size * 100.0)
    try:
        with atomic_file(path) as f:
            tifffile.imwrite(f, np.ascontiguousarray(ortho.T, np.float32),
                             photometric="minisblack", compression="zlib", metadata=None,
                             description=json.dumps(_meta(ortho), allow_nan=False),
                             resolution=(res, res), resolutionunit="CENTIMETER",
                             software="Thermal 3D", extratags=[(42113, "s", 0, "nan", True)])
    except OSError as e:
        raise SurveyError(f"cannot write the orthophoto: {e.strerror or e}.", path,
                          hint="Check that the folder is writable and has space.") from None
    if world_file:
        p = ortho.pixel_size
        s0, _, _, t1 = ortho.extent
        with atomic_file(tfw, "w", encoding="ascii") as f:
            f.write("\n".join(repr(float(x)) for x in (p, 0.0, 0.0, -p, s0 + p / 2,
                                                         t1 - p / 2)) + "\n")
    return path


# ===================================================================================== PNG

def scale_bar_length(width_m: float, fraction: float = 0.25) -> tuple[float, str]:
    """A round scale bar length (m) of 1, 2 or 5 x 10^k, the longest not over ``fraction``
    of ``width_m``, and its label ('1 m', '50 cm', '5 mm')."""
    target = max(float(width_m) * fraction, 1e-6)
    e = math.floor(math.log10(target))
    L = max(m * 10.0 ** e for m in (1, 2, 5) if m * 10.0 ** e <= target * (1 + 1e-9))
    L = float(f"{L:.6g}")
    if L >= 1:
        label = f"{L:g} m"
    elif L >= 0.01 - 1e-12:
        label = f"{L * 100:.6g} cm"
    else:
        label = f"{L * 1000:.6g} mm"
    return L, label


def ortho_png_image(ortho: Ortho, palette: str = "iron", vmin: float | None = None,
                    vmax: float | None = None, nodata: str = "transparent",
                    title: str | None = None, reverse: bool = False, legend: bool = True,
                    scale_bar: bool = True) -> tuple[np.ndarray, dict]:
    """(RGBA uint8 image, layout info) of the orthophoto PNG: the colour-mapped temperatures
    (``addon.display.palettes``; clamped to vmin..vmax, default the 2-98 % percentiles) with no
    data ``transparent`` or ``grey``; a scale bar under it (a round length; its black bar is exactly
    round(length / pixel size) pixels long) and the colour legend
    (``addon.display.colorbar.legend_image``) to its right, on white."""
    T = ortho.T
    if vmin is None or vmax is None:
        lo, hi = percentile_range(T)
        vmin = lo if vmin is None else vmin
        vmax = hi if vmax is None else vmax
    vmin, vmax = float(vmin), float(vmax)
    if vmax <= vmin:
        vmax = vmin + 1e-3
    if nodata not in ("transparent", "grey", "gray"):
        raise ValueError(f"nodata must be 'transparent' or 'grey', got {nodata!r}")
    H, W = T.shape
    pad = 12
    fs = float(np.clip(W / 1500.0, 0.5, 1.5))
    th = max(1, int(round(fs * 2)))
    bar_h = max(6, int(round(8 * fs)))
    band = (bar_h + text_size("0 m", fs, th)[1] + 3 * pad) if scale_bar else 0
    lw, lh = (max(120, int(130 * fs)), max(H, 240)) if legend else (0, 0)
    Wc = pad + W + (pad + lw if legend else 0) + pad
    Hc = pad + max(H, lh) + band + pad
    img = np.full((Hc, Wc, 4), 255, np.uint8)
    rgb = colorize(T, vmin, vmax, palette, reverse)
    known = np.isfinite(T)
    img[pad:pad + H, pad:pad + W, :3] = rgb
    if nodata == "transparent":
        img[pad:pad + H, pad:pad + W, 3] = np.where(known, 255, 0)
    info = {"vmin": vmin, "vmax": vmax, "palette": palette,
            "image_box": (pad, pad, pad + W, pad + H)}
    if legend:
        leg = legend_image(vmin, vmax, palette, width=lw, height=lh, units="°C", title=title,
                           reverse=reverse)
        x0 = pad + W + pad
        img[pad:pad + lh, x0:x0 + lw] = leg
        info["legend_box"] = (x0, pad, x0 + lw, pad + lh)
    if scale_bar:
        L, label = scale_bar_length(W * ortho.pixel_size)
        n = int(round(L / ortho.pixel_size))
        x0, y0 = pad, pad + max(H, lh) + pad
        img[y0:y0 + bar_h, x0:x0 + n] = (0, 0, 0, 255)
        tw, tht = text_size(label, fs, th)
        put_text(img, label, (x0, y0 + bar_h + pad // 2 + tht), fs, (0, 0, 0, 255), th)
        info["scale_bar"] = {"length_m": L, "pixels": n, "label": label,
                             "box": (x0, y0, x0 + n, y0 + bar_h)}
    return img, info


def write_ortho_png(path, ortho: Ortho, palette: str = "iron", vmin: float | None = None,
                    vmax: float | None = None, overwrite: bool = False, **kwargs) -> dict:
    """Write ``ortho_png_image(ortho, palette, vmin, vmax, **kwargs)`` as an RGBA PNG (refuses
    to replace a file unless ``overwrite``). Returns its layout info with "path"."""
    path = check_new(path, overwrite, "the file")

    img, info = ortho_png_image(ortho, palette, vmin, vmax, **kwargs)
    write_png(path, img, what="the orthophoto PNG")
    info["path"] = path
    return info
