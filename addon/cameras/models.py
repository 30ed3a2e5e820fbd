"""COLMAP camera models in vectorised numpy (no bpy, no pycolmap needed at run time).

Every model pycolmap 4.2.1 knows is implemented with COLMAP's formulas
(``src/colmap/sensor/models.h``) and checked against ``pycolmap.Camera`` in
``tests/test_camera_models.py``.

Conventions (identical to COLMAP):

* Camera frame: +x right, +y down, +z forward (optical axis). Units of camera-frame
  points are arbitrary (only directions matter).
* Pixel coordinates: origin at the top-left *corner* of the top-left pixel, so the
  centre of column ``j``, row ``i`` is ``(j + 0.5, i + 0.5)``; units are pixels.
* Normalised image coordinates ``(u, v)`` are ``(X / Z, Y / Z)`` of the undistorted
  ray (what ``pycolmap.Camera.cam_from_img`` returns).
* Parameter order is pycolmap's ``Camera.params_info`` (see ``MODEL_PARAMS``).

Failed projections / unprojections are NaN rows, never exceptions.

Where this deliberately differs from pycolmap (only outside the forward field):

* DIVISION/SIMPLE_DIVISION: COLMAP has no depth test; for k > 0 it maps points behind
  the camera to a mirrored pixel. Those are NaN here (k < 0 lenses that really see
  behind the camera are projected, as in COLMAP).
* ``cam_from_img`` is NaN (pycolmap: meaningless numbers) where the pixel's ray is not in
  front of the camera: fisheye angle >= 90 deg, FOV ``r * omega >= 90 deg``, DIVISION
  ``1 + k r^2 <= eps``. ``rays`` covers those pixels correctly.
* ``img_from_cam(..., allow_behind=True)`` (not in pycolmap) projects directions past
  90 deg for the fisheye models, FOV and EUCM.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import SurveyError

__all__ = [
    "MODEL_PARAMS",
    "FISHEYE_MODELS",
    "CameraModel",
    "radial_model_from_bundler",
]

_EPS = float(np.finfo(np.float64).eps)

#: model name -> parameter names, in pycolmap order (``Camera.params_info``).
MODEL_PARAMS: dict[str, tuple[str, ...]] = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    "OPENCV_FISHEYE": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"),
    "FULL_OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    "FOV": ("fx", "fy", "cx", "cy", "omega"),
    "SIMPLE_RADIAL_FISHEYE": ("f", "cx", "cy", "k"),
    "RADIAL_FISHEYE": ("f", "cx", "cy", "k1", "k2"),
    "THIN_PRISM_FISHEYE": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4",
                           "sx1", "sy1"),
    "RAD_TAN_THIN_PRISM_FISHEYE": ("fx", "fy", "cx", "cy", "k0", "k1", "k2", "k3", "k4",
                                   "k5", "p0", "p1", "s0", "s1", "s2", "s3"),
    "SIMPLE_DIVISION": ("f", "cx", "cy", "k"),
    "DIVISION": ("fx", "fy", "cx", "cy", "k"),
    "SIMPLE_FISHEYE": ("f", "cx", "cy"),
    "FISHEYE": ("fx", "fy", "cx", "cy"),
    "EUCM": ("fx", "fy", "cx", "cy", "alpha", "beta"),
    "EQUIRECTANGULAR": ("w", "h"),
    # not in COLMAP: Agisoft Metashape's frame camera when its skew (B2), K4, P3 or P4 are
    # used (addon.cameras.metashape); p1, p2 in Metashape's order (P1 with r² + 2x²), see _metashape
    "METASHAPE": ("fx", "fy", "cx", "cy", "skew", "k1", "k2", "k3", "k4", "p1", "p2", "p3",
                  "p4"),
}

#: Models of ours that pycolmap does not have (no to_pycolmap, no COLMAP files).
EXTRA_MODELS = frozenset({"METASHAPE"})

#: Models whose lens maps the off-axis angle theta (not tan theta) to the image.
FISHEYE_MODELS = frozenset({
    "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "OPENCV_FISHEYE", "THIN_PRISM_FISHEYE",
    "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_FISHEYE", "FISHEYE",
})


# --------------------------------------------------------------------------------------
# Distortion functions.  Each takes (extra_params, u, v, jac) and returns (du, dv) or,
# with jac=True, (du, dv, (d du/du, d du/dv, d dv/du, d dv/dv)); (u, v) are normalised
# (pinhole models) or theta-scaled (fisheye models) coordinates, exactly as COLMAP's
# ``Distortion`` templates.

def _poly(coeffs, s):
    """R(s) = sum c_i s^(i+1) and dR/ds, by Horner."""
    r = np.zeros_like(s)
    dr = np.zeros_like(s)
    n = len(coeffs)
    for i in range(n - 1, -1, -1):
        dr = dr * s + (i + 1) * coeffs[i]
        r = (r + coeffs[i]) * s
    return r, dr


def _radial_jac(u, v, rad, drad):
    """Jacobian of (u * R(s), v * R(s)) with s = u^2 + v^2."""
    two_d = 2.0 * drad
    uv = two_d * u * v
    return rad + two_d * u * u, uv, uv, rad + two_d * v * v


def _make_radial(n):
    def dist(extra, u, v, jac=False):
        s = u * u + v * v
        rad, drad = _poly(extra[:n], s)
        du, dv = u * rad, v * rad
        if not jac:
            return du, dv
        return du, dv, _radial_jac(u, v, rad, drad)
    return dist


def _tangential(p1, p2, u, v, jac):
    """COLMAP/OpenCV tangential terms and their Jacobian."""
    uv = u * v
    s = u * u + v * v
    tu = 2.0 * p1 * uv + p2 * (s + 2.0 * u * u)
    tv = 2.0 * p2 * uv + p1 * (s + 2.0 * v * v)
    if not jac:
        return tu, tv, None
    j = (2.0 * p1 * v + 6.0 * p2 * u, 2.0 * p1 * u + 2.0 * p2 * v,
         2.0 * p2 * v + 2.0 * p1 * u, 2.0 * p2 * u + 6.0 * p1 * v)
    return tu, tv, j


def _dist_opencv(extra, u, v, jac=False):
    k1, k2, p1, p2 = extra[:4]
    s = u * u + v * v
    rad, drad = _poly((k1, k2), s)
    tu, tv, tj = _tangential(p1, p2, u, v, jac)
    du, dv = u * rad + tu, v * rad + tv
    if not jac:
        return du, dv
    rj = _radial_jac(u, v, rad, drad)
    return du, dv, tuple(a + b for a, b in zip(rj, tj))


def _dist_full_opencv(extra, u, v, jac=False):
    k1, k2, p1, p2, k3, k4, k5, k6 = extra[:8]
    s = u * u + v * v
    num, dnum = _poly((k1, k2, k3), s)
    den, dden = _poly((k4, k5, k6), s)
    num += 1.0
    den += 1.0
    q = num / den
    rad = q - 1.0
    tu, tv, tj = _tangential(p1, p2, u, v, jac)
    du, dv = u * rad + tu, v * rad + tv
    if not jac:
        return du, dv
    drad = (dnum * den - num * dden) / (den * den)
    rj = _radial_jac(u, v, rad, drad)
    return du, dv, tuple(a + b for a, b in zip(rj, tj))


def _metashape_distort(extra, x, y):
    """Metashape's distortion of normalised (x, y): (x', y') with extra = (skew, K1..K4,
    P1..P4):  x' = x (1 + K1 r² + K2 r⁴ + K3 r⁶ + K4 r⁸) + (P1 (r² + 2x²) + 2 P2 x y)
    (1 + P3 r² + P4 r⁴),  y' = y (...) + (P2 (r² + 2y²) + 2 P1 x y) (1 + P3 r² + P4 r⁴)."""
    k1, k2, k3, k4, p1, p2, p3, p4 = (float(e) for e in extra[1:9])
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * (k3 + r2 * k4)))
    tan = 1.0 + r2 * (p3 + r2 * p4)
    xd = x * rad + (p1 * (r2 + 2.0 * x * x) + 2.0 * p2 * x * y) * tan
    yd = y * rad + (p2 * (r2 + 2.0 * y * y) + 2.0 * p1 * x * y) * tan
    return xd, yd


def _dist_metashape(extra, u, v, jac=False):
    """(x' - x, y' - y) for the iterative undistortion; Jacobian by central differences
    (Newton then still converges to the exact root: the residual is exact)."""
    xd, yd = _metashape_distort(extra, u, v)
    if not jac:
        return xd - u, yd - v
    h = 1e-7 * np.maximum(1.0, np.abs(u) + np.abs(v))
    xa, ya = _metashape_distort(extra, u + h, v)
    xb, yb = _metashape_distort(extra, u - h, v)
    xc, yc = _metashape_distort(extra, u, v + h)
    xe, ye = _metashape_distort(extra, u, v - h)
    inv = 0.5 / h
    return xd - u, yd - v, ((xa - xb) * inv - 1.0, (xc - xe) * inv,
                            (ya - yb) * inv, (yc - ye) * inv - 1.0)


def _dist_thin_prism(extra, u, v, jac=False):
    k1, k2, p1, p2, k3, k4, sx1, sy1 = extra[:8]
    s = u * u + v * v
    rad, drad = _poly((k1, k2, k3, k4), s)
    tu, tv, tj = _tangential(p1, p2, u, v, jac)
    du = u * rad + tu + sx1 * s
    dv = v * rad + tv + sy1 * s
    if not jac:
        return du, dv
    rj = _radial_jac(u, v, rad, drad)
    pj = (2.0 * sx1 * u, 2.0 * sx1 * v, 2.0 * sy1 * u, 2.0 * sy1 * v)
    return du, dv, tuple(a + b + c for a, b, c in zip(rj, tj, pj))


def _dist_rad_tan_thin_prism(extra, u, v, jac=False):
    ks = extra[:6]
    p0, p1, s0, s1, s2, s3 = extra[6:12]
    th2 = u * u + v * v
    rad, drad = _poly(ks, th2)
    th = 1.0 + rad
    x = th * u
    y = th * v
    x2, y2, xy = x * x, y * y, x * y
    r2 = x2 + y2
    r4 = r2 * r2
    xd = x + 2.0 * p1 * xy + p0 * (r2 + 2.0 * x2) + s0 * r2 + s1 * r4
    yd = y + 2.0 * p0 * xy + p1 * (r2 + 2.0 * y2) + s2 * r2 + s3 * r4
    du, dv = xd - u, yd - v
    if not jac:
        return du, dv
    # d(x, y)/d(u, v)
    a00, a01, a10, a11 = _radial_jac(u, v, th, drad)
    # d(xd, yd)/d(x, y)
    gx = 2.0 * (s0 + 2.0 * s1 * r2)
    gy = 2.0 * (s2 + 2.0 * s3 * r2)
    b00 = 1.0 + 2.0 * p1 * y + 6.0 * p0 * x + gx * x
    b01 = 2.0 * p1 * x + 2.0 * p0 * y + gx * y
    b10 = 2.0 * p0 * y + 2.0 * p1 * x + gy * x
    b11 = 1.0 + 2.0 * p0 * x + 6.0 * p1 * y + gy * y
    return du, dv, (b00 * a00 + b01 * a10 - 1.0, b00 * a01 + b01 * a11,
                    b10 * a00 + b11 * a10, b10 * a01 + b11 * a11 - 1.0)


_DISTORTION: dict[str, Callable | None] = {
    "SIMPLE_PINHOLE": None,
    "PINHOLE": None,
    "SIMPLE_RADIAL": _make_radial(1),
    "RADIAL": _make_radial(2),
    "OPENCV": _dist_opencv,
    "FULL_OPENCV": _dist_full_opencv,
    "SIMPLE_RADIAL_FISHEYE": _make_radial(1),
    "RADIAL_FISHEYE": _make_radial(2),
    "OPENCV_FISHEYE": _make_radial(4),
    "THIN_PRISM_FISHEYE": _dist_thin_prism,
    "RAD_TAN_THIN_PRISM_FISHEYE": _dist_rad_tan_thin_prism,
    "SIMPLE_FISHEYE": None,
    "FISHEYE": None,
}

#: The largest image side a camera file may state (px): beyond any camera or panorama
#: stitcher, so a corrupt size is refused instead of allocating its pixels.
MAX_IMAGE_SIDE = 100_000

_N_FOCAL = {m: (1 if p[0] == "f" else 2) for m, p in MODEL_PARAMS.items()}
_N_FOCAL["EQUIRECTANGULAR"] = 0


_CHUNK = 1 << 20


def _iterative_undistortion(dist, extra, u0, v0, max_iter=100):
    """COLMAP's ``IterativeUndistortion``, vectorised.

    Newton on ``x + d(x) = x0`` with the exact Jacobian, trust region
    ``|step| <= max(0.1 |x|, 0.1)``, stop when ``|step|^2 < 1e-10``; points that do not
    stop within ``max_iter`` (100, as COLMAP) come back NaN, as pycolmap reports them.
    """
    n = u0.shape[0]
    if n > _CHUNK:  # bound the temporaries for very large inputs
        parts = [_iterative_undistortion(dist, extra, u0[i:i + _CHUNK], v0[i:i + _CHUNK],
                                         max_iter) for i in range(0, n, _CHUNK)]
        return (np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts]))
    out_u = np.full(n, np.nan)
    out_v = np.full(n, np.nan)
    idx = np.flatnonzero(np.isfinite(u0) & np.isfinite(v0))
    x0, y0 = u0[idx], v0[idx]
    x, y = x0.copy(), y0.copy()
    for _ in range(max_iter):
        if idx.size == 0:
            break
        du, dv, (j00, j01, j10, j11) = dist(extra, x, y, True)
        j00 = j00 + 1.0
        j11 = j11 + 1.0
        e0 = x + du - x0
        e1 = y + dv - y0
        det = j00 * j11 - j01 * j10
        with np.errstate(divide="ignore", invalid="ignore"):
            sx = (j11 * e0 - j01 * e1) / det
            sy = (j00 * e1 - j10 * e0) / det
            radius_sqr = np.maximum((x * x + y * y) * 0.1 * 0.1, 0.1 * 0.1)
            norm_sqr = sx * sx + sy * sy
            scale = np.where(norm_sqr > radius_sqr, np.sqrt(radius_sqr / norm_sqr), 1.0)
        sx = sx * scale
        sy = sy * scale
        x = x - sx
        y = y - sy
        conv = (sx * sx + sy * sy) < 1e-10
        bad = ~(np.isfinite(x) & np.isfinite(y))
        done = conv | bad
        if done.any():
            ok = idx[conv]
            out_u[ok] = x[conv]
            out_v[ok] = y[conv]
            keep = ~done
            idx, x, y, x0, y0 = idx[keep], x[keep], y[keep], x0[keep], y0[keep]
    return out_u, out_v


def _fov_factor_distort(omega, r2):
    """FOV model: distorted = undistorted * factor (COLMAP ``FOVCameraModel::Distortion``)."""
    om2 = omega * omega
    if om2 < 1e-4:
        return om2 * r2 / 3.0 - om2 / 12.0 + 1.0
    t = np.tan(omega / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(r2)
        general = np.arctan(r * 2.0 * t) / (r * omega)
    small = (-2.0 * t * (4.0 * r2 * t * t - 3.0)) / (3.0 * omega)
    return np.where(r2 < 1e-4, small, general)


def _fov_factor_undistort(omega, r2):
    """FOV model: undistorted = distorted * factor (``FOVCameraModel::Undistortion``)."""
    om2 = omega * omega
    if om2 < 1e-4:
        return om2 * r2 / 3.0 - om2 / 12.0 + 1.0
    t = np.tan(omega / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(r2)
        general = np.tan(r * omega) / (r * 2.0 * t)
    small = (omega * (omega * omega * r2 + 3.0)) / (6.0 * t)
    return np.where(r2 < 1e-4, small, general)


def _as_points(a, dim):
    """Coerce to float64 (N, dim); return (array, leading shape)."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1:
        if arr.shape[0] != dim:
            raise ValueError(f"expected {dim} coordinates per point, got shape {arr.shape}")
        return arr.reshape(1, dim), (1,)
    if arr.shape[-1] != dim:
        raise ValueError(f"expected {dim} coordinates per point, got shape {arr.shape}")
    return arr.reshape(-1, dim), arr.shape[:-1]


def _normalise(x, y, z):
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.sqrt(x * x + y * y + z * z)
        return np.stack([x / n, y / n, z / n], axis=-1)


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A COLMAP camera: ``model`` name, image ``width`` x ``height`` (pixels), ``params``.

    ``params`` is a read-only float64 array in pycolmap order (``MODEL_PARAMS[model]``).
    Construction never raises for bad values; call :meth:`validate` on input data.
    """

    model: str
    width: int
    height: int
    params: np.ndarray

    def __post_init__(self):
        model = getattr(self.model, "name", self.model)  # accepts pycolmap.CameraModelId
        object.__setattr__(self, "model", str(model).strip().upper())
        for attr in ("width", "height"):
            val = getattr(self, attr)
            try:
                if float(val).is_integer():
                    object.__setattr__(self, attr, int(val))
            except (TypeError, ValueError):
                pass
        p = np.array(self.params, dtype=np.float64).reshape(-1)
        p.setflags(write=False)
        object.__setattr__(self, "params", p)

    # ------------------------------------------------------------------ identity
    def __eq__(self, other):
        if not isinstance(other, CameraModel):
            return NotImplemented
        return (self.model == other.model and self.width == other.width
                and self.height == other.height
                and self.params.shape == other.params.shape
                and bool(np.all(self.params == other.params)))

    def __hash__(self):
        return hash((self.model, self.width, self.height, self.params.tobytes()))

    def __repr__(self):
        vals = ", ".join(f"{v:.10g}" for v in self.params)
        return f"CameraModel({self.model!r}, {self.width}x{self.height}, [{vals}])"

    # ---------------------------------------------------------------- intrinsics
    @property
    def fx(self) -> float:
        """Focal length in x, pixels (EQUIRECTANGULAR: w / 2pi, pixels per radian)."""
        if self.model == "EQUIRECTANGULAR":
            return float(self.params[0]) / (2.0 * np.pi)
        return float(self.params[0])

    @property
    def fy(self) -> float:
        """Focal length in y, pixels (== fx for SIMPLE_* models; EQUIRECTANGULAR: h / pi)."""
        if self.model == "EQUIRECTANGULAR":
            return float(self.params[1]) / np.pi
        return float(self.params[1] if _N_FOCAL.get(self.model, 2) == 2 else self.params[0])

    @property
    def cx(self) -> float:
        """Principal point x, pixels (EQUIRECTANGULAR: w / 2, the forward azimuth)."""
        if self.model == "EQUIRECTANGULAR":
            return float(self.params[0]) / 2.0
        return float(self.params[_N_FOCAL.get(self.model, 2)])

    @property
    def cy(self) -> float:
        """Principal point y, pixels (EQUIRECTANGULAR: h / 2, the horizon)."""
        if self.model == "EQUIRECTANGULAR":
            return float(self.params[1]) / 2.0
        return float(self.params[_N_FOCAL.get(self.model, 2) + 1])

    @property
    def K(self) -> np.ndarray:
        """3x3 calibration matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (pixels)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def extra_params(self) -> np.ndarray:
        """Distortion parameters (everything after focal length and principal point)."""
        if self.model == "EQUIRECTANGULAR":
            return self.params[:0]
        return self.params[_N_FOCAL.get(self.model, 2) + 2:]

    @property
    def is_fisheye(self) -> bool:
        """True for COLMAP's (perspective) fisheye models, see ``FISHEYE_MODELS``."""
        return self.model in FISHEYE_MODELS

    # ---------------------------------------------------------------- validation
    def validate(self, path=None, line=None, name: str = "") -> None:
        """Raise :class:`SurveyError` (naming ``path``/``line``/camera ``name``) if unusable.

        Checks: known model, parameter count, finite parameters, positive focal lengths
        (EQUIRECTANGULAR: positive w, h), positive integer width/height, and for EUCM
        0 <= alpha <= 1, beta > 0.
        """
        who = f"Camera {name!r}" if name else "Camera"
        if self.model not in MODEL_PARAMS:
            raise SurveyError(
                f"{who} uses unknown camera model {self.model!r}.", path, line,
                hint="Use one of the COLMAP models: " + ", ".join(MODEL_PARAMS) + ".")
        names = MODEL_PARAMS[self.model]
        if self.params.size != len(names):
            raise SurveyError(
                f"{who} ({self.model}) has {self.params.size} parameters but the model "
                f"needs {len(names)} ({', '.join(names)}).", path, line,
                hint="Give exactly these parameters in this order, or choose the matching "
                     "model.")
        bad = [n for n, v in zip(names, self.params) if not np.isfinite(v)]
        if bad:
            raise SurveyError(
                f"{who} ({self.model}) has non-finite parameter(s): {', '.join(bad)}.",
                path, line, hint="Replace NaN/inf with real calibration values "
                                 "(re-run the calibration or re-export the cameras).")
        for attr in ("width", "height"):
            val = getattr(self, attr)
            if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or val <= 0:
                raise SurveyError(
                    f"{who} ({self.model}) has image {attr} {val!r}.", path, line,
                    hint="Image width and height must be positive whole numbers of pixels; "
                         "check the camera file against the images.")
            if val > MAX_IMAGE_SIDE:
                raise SurveyError(
                    f"{who} ({self.model}) has image {attr} {val}, more than any camera "
                    f"makes ({MAX_IMAGE_SIDE} px).", path, line,
                    hint="The file is corrupt or the size is in other units; check the "
                         "camera file against the images.")
        if self.model == "EQUIRECTANGULAR":
            focal = {"w": self.params[0], "h": self.params[1]}
            what = "panorama size"
        else:
            focal = dict(zip(names[:_N_FOCAL[self.model]], self.params))
            what = "focal length"
        for n, v in focal.items():
            if v <= 0:
                raise SurveyError(
                    f"{who} ({self.model}) has {what} {n} = {v:g}, which must be > 0.",
                    path, line, hint=f"Fix the {what} (in pixels) in the camera data.")
        if self.model == "EUCM":
            alpha, beta = self.params[4], self.params[5]
            if not (0.0 <= alpha <= 1.0) or beta <= 0:
                raise SurveyError(
                    f"{who} (EUCM) has alpha = {alpha:g}, beta = {beta:g}.", path, line,
                    hint="EUCM needs 0 <= alpha <= 1 and beta > 0; re-check the calibration.")

    # ---------------------------------------------------------------- projection
    def img_from_cam(self, points_cam, allow_behind: bool = False) -> np.ndarray:
        """Project camera-frame points (N, 3) to pixels (N, 2); failures are NaN rows.

        With the default ``allow_behind=False`` this is pycolmap's
        ``Camera.img_from_cam(points, check_cheirality=True)``: points with ``z < eps``
        are NaN for every model except DIVISION/SIMPLE_DIVISION (no depth test, as in
        COLMAP; but a point whose division-model ray points the other way, i.e. the one
        COLMAP would mirror into the image, is NaN here) and EQUIRECTANGULAR (whole
        sphere). ``allow_behind=True`` additionally projects points more than 90 degrees
        off-axis for the models that can image them (fisheye models, FOV, EUCM) using
        the true off-axis angle; pinhole models still give NaN there.
        """
        pts, lead = _as_points(points_cam, 3)
        u, v, w = pts[:, 0], pts[:, 1], pts[:, 2]
        m = self.model
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if m == "EQUIRECTANGULAR":
                x, y = self._equirect_img_from_cam(u, v, w)
            elif m in ("SIMPLE_DIVISION", "DIVISION"):
                x, y = self._division_img_from_cam(u, v, w)
            elif m == "METASHAPE":
                front = w >= _EPS
                xd, yd = _metashape_distort(self.extra_params, np.where(front, u / w, np.nan),
                                            np.where(front, v / w, np.nan))
                x = self.fx * xd + float(self.params[4]) * yd + self.cx
                y = self.fy * yd + self.cy
            elif m == "EUCM":
                x, y = self._eucm_img_from_cam(u, v, w, allow_behind)
            elif m == "FOV":
                x, y = self._fov_img_from_cam(u, v, w, allow_behind)
            elif m in FISHEYE_MODELS:
                x, y = self._fisheye_img_from_cam(u, v, w, allow_behind)
            elif m in _DISTORTION:
                front = w >= _EPS
                dist = _DISTORTION[m]
                if dist is None:    # same operation order as COLMAP: f * u / w + c
                    x = np.where(front, self.fx * u / w + self.cx, np.nan)
                    y = np.where(front, self.fy * v / w + self.cy, np.nan)
                else:
                    uu = np.where(front, u / w, np.nan)
                    vv = np.where(front, v / w, np.nan)
                    du, dv = dist(self.extra_params, uu, vv)
                    x = self.fx * (uu + du) + self.cx
                    y = self.fy * (vv + dv) + self.cy
            else:
                self.validate()
                raise AssertionError("unreachable")
        return np.stack([x, y], axis=-1).reshape(lead + (2,))

    def _fisheye_img_from_cam(self, u, v, w, allow_behind):
        rho = np.sqrt(u * u + v * v)
        theta = np.arctan2(rho, w)
        near_axis = rho <= _EPS * w        # COLMAP: r = rho / w <= eps -> no atan scaling
        scale = np.where(near_axis, 1.0 / w, theta / rho)
        ok = (w >= _EPS) if not allow_behind else (rho > 0) | (w >= _EPS)
        uu = np.where(ok, u * scale, np.nan)
        vv = np.where(ok, v * scale, np.nan)
        dist = _DISTORTION[self.model]
        if dist is not None:
            du, dv = dist(self.extra_params, uu, vv)
            uu, vv = uu + du, vv + dv
        return self.fx * uu + self.cx, self.fy * vv + self.cy

    def _fov_img_from_cam(self, u, v, w, allow_behind):
        omega = float(self.params[4])
        front = w >= _EPS
        un, vn = u / w, v / w
        factor = _fov_factor_distort(omega, un * un + vn * vn)
        uu = np.where(front, un * factor, np.nan)
        vv = np.where(front, vn * factor, np.nan)
        if allow_behind and omega * omega >= 1e-4:
            # r_d = atan2(2 rho tan(omega/2), w) / omega, valid past 90 degrees.
            omega = abs(omega)
            rho = np.sqrt(u * u + v * v)
            rd = np.arctan2(2.0 * rho * np.tan(omega / 2.0), w) / omega
            back = ~front & (rho > 0)
            uu = np.where(back, u / rho * rd, uu)
            vv = np.where(back, v / rho * rd, vv)
        return self.fx * uu + self.cx, self.fy * vv + self.cy

    def _eucm_img_from_cam(self, u, v, w, allow_behind):
        alpha, beta = float(self.params[4]), float(self.params[5])
        rho2 = beta * (u * u + v * v) + w * w
        rho = np.sqrt(rho2)
        den = alpha * rho + (1.0 - alpha) * w
        ok = (rho2 >= 0) & (den >= _EPS)
        if allow_behind:
            # Injective region of EUCM (Khomutenko et al.): z > -c * d.
            c = alpha / (1.0 - alpha) if alpha <= 0.5 else (1.0 - alpha) / alpha
            ok &= (w >= _EPS) | (w > -c * rho)
        else:
            ok &= w >= _EPS
        x = np.where(ok, self.fx * (u / den) + self.cx, np.nan)
        y = np.where(ok, self.fy * (v / den) + self.cy, np.nan)
        return x, y

    def _division_img_from_cam(self, u, v, w):
        k = float(self.params[-1])
        rho = np.sqrt(u * u + v * v)
        disc_sq = w * w - 4.0 * rho * rho * k
        r = 2.0 / (w + np.sqrt(disc_sq))
        # disc_sq < 0: no solution (COLMAP fails). r <= 0 / inf: the pixel's ray points
        # the opposite way (COLMAP returns that mirrored pixel; we refuse it).
        ok = (disc_sq >= 0) & (r > 0) & np.isfinite(r)
        x = np.where(ok, self.fx * r * u + self.cx, np.nan)
        y = np.where(ok, self.fy * r * v + self.cy, np.nan)
        return x, y

    def _equirect_img_from_cam(self, u, v, w):
        width, height = float(self.params[0]), float(self.params[1])
        horizontal = np.sqrt(u * u + w * w)
        ok = horizontal + np.abs(v) >= _EPS
        theta = np.arctan2(u, w)            # azimuth from +z, +x is +pi/2
        phi = np.arctan2(-v, horizontal)    # elevation, up (-y) positive
        x = (theta / (2.0 * np.pi) + 0.5) * width
        y = (0.5 - phi / np.pi) * height
        return np.where(ok, x, np.nan), np.where(ok, y, np.nan)

    # -------------------------------------------------------------- unprojection
    def _lift(self, px):
        x, y = px[:, 0], px[:, 1]
        return (x - self.cx) / self.fx, (y - self.cy) / self.fy

    def _fisheye_theta_coords(self, px):
        """Undistorted theta-scaled coordinates (|.| = off-axis angle, radians)."""
        uu, vv = self._lift(px)
        dist = _DISTORTION[self.model]
        if dist is not None:
            uu, vv = _iterative_undistortion(dist, self.extra_params, uu, vv)
        return uu, vv

    def cam_from_img(self, pixels) -> np.ndarray:
        """Unproject pixels (N, 2) to normalised coordinates (N, 2) = (X/Z, Y/Z).

        Same values as pycolmap's ``Camera.cam_from_img`` (COLMAP's Newton iteration for
        the distorted models). NaN where pycolmap fails (no convergence, outside the
        model's image) and, unlike pycolmap (which returns meaningless numbers there),
        also where the pixel's ray is not in front of the camera (fisheye theta >= 90
        degrees, DIVISION with 1 + k r^2 <= 0). Use :meth:`rays` for wide fields.
        """
        px, lead = _as_points(pixels, 2)
        m = self.model
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if m == "EQUIRECTANGULAR":
                r = self._equirect_rays(px)
                front = r[:, 2] > _EPS
                u = np.where(front, r[:, 0] / r[:, 2], np.nan)
                v = np.where(front, r[:, 1] / r[:, 2], np.nan)
            elif m in FISHEYE_MODELS:
                uu, vv = self._fisheye_theta_coords(px)
                theta = np.sqrt(uu * uu + vv * vv)
                tct = theta * np.cos(theta)
                scale = np.where(tct > _EPS, np.sin(theta) / tct, 1.0)
                scale = np.where(theta < np.pi / 2, scale, np.nan)
                u, v = uu * scale, vv * scale
            elif m == "FOV":
                uu, vv = self._lift(px)
                factor = _fov_factor_undistort(float(self.params[4]), uu * uu + vv * vv)
                u, v = uu * factor, vv * factor
                if float(self.params[4]) ** 2 >= 1e-4:
                    rd = np.sqrt(uu * uu + vv * vv) * abs(float(self.params[4]))
                    behind = rd >= np.pi / 2
                    u, v = np.where(behind, np.nan, u), np.where(behind, np.nan, v)
            elif m in ("SIMPLE_DIVISION", "DIVISION"):
                uu, vv = self._lift(px)
                den = 1.0 + float(self.params[-1]) * (uu * uu + vv * vv)
                den = np.where(den > _EPS, den, np.nan)
                u, v = uu / den, vv / den
            elif m == "EUCM":
                mx, my, mz = self._eucm_m(px)
                mz = np.where(mz >= _EPS, mz, np.nan)
                u, v = mx / mz, my / mz
            elif m == "METASHAPE":
                yd = (px[:, 1] - self.cy) / self.fy
                xd = (px[:, 0] - self.cx - float(self.params[4]) * yd) / self.fx
                u, v = _iterative_undistortion(_dist_metashape, self.extra_params, xd, yd)
            elif m in _DISTORTION:
                u, v = self._lift(px)
                dist = _DISTORTION[m]
                if dist is not None:
                    u, v = _iterative_undistortion(dist, self.extra_params, u, v)
            else:
                self.validate()
                raise AssertionError("unreachable")
        return np.stack([u, v], axis=-1).reshape(lead + (2,))

    def _eucm_m(self, px):
        """EUCM unprojection (mx, my, mz), NaN outside the valid image disc."""
        alpha, beta = float(self.params[4]), float(self.params[5])
        mx, my = self._lift(px)
        r2 = mx * mx + my * my
        gamma = 1.0 - alpha
        radicand = 1.0 - (alpha - gamma) * beta * r2
        helper_den = alpha * np.sqrt(radicand) + gamma
        ok = (radicand >= 0) & (helper_den >= _EPS)
        mz = (1.0 - alpha * alpha * beta * r2) / helper_den
        return np.where(ok, mx, np.nan), np.where(ok, my, np.nan), np.where(ok, mz, np.nan)

    def _equirect_rays(self, px):
        width, height = float(self.params[0]), float(self.params[1])
        theta = 2.0 * np.pi * (px[:, 0] / width - 0.5)
        phi = np.pi * (0.5 - px[:, 1] / height)
        cos_phi = np.cos(phi)
        return np.stack([cos_phi * np.sin(theta), -np.sin(phi), cos_phi * np.cos(theta)],
                        axis=-1)

    def rays(self, pixels) -> np.ndarray:
        """Unit viewing directions (N, 3) in the camera frame for pixels (N, 2).

        Valid for the whole field of the model, including directions more than 90 degrees
        off-axis (fisheye models, FOV, EUCM, DIVISION with k < 0) and the full sphere for
        EQUIRECTANGULAR; inside the forward hemisphere it equals pycolmap's
        ``cam_ray_from_img``. NaN where the pixel has no ray (failed undistortion,
        outside the EUCM disc, fisheye angle beyond 180 degrees).
        """
        px, lead = _as_points(pixels, 2)
        m = self.model
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if m == "EQUIRECTANGULAR":
                out = self._equirect_rays(px)
            elif m in FISHEYE_MODELS:
                uu, vv = self._fisheye_theta_coords(px)
                theta = np.sqrt(uu * uu + vv * vv)
                s = np.where(theta > _EPS, np.sin(theta) / theta, 1.0)
                s = np.where(theta <= np.pi, s, np.nan)
                out = _normalise(uu * s, vv * s, np.cos(theta))
            elif m == "FOV":
                omega = abs(float(self.params[4]))   # the model is even in omega
                uu, vv = self._lift(px)
                r2 = uu * uu + vv * vv
                factor = _fov_factor_undistort(omega, r2)
                out = _normalise(uu * factor, vv * factor, np.ones_like(uu))
                if omega * omega >= 1e-4:
                    # ray ~ (u sin(r w), v sin(r w), 2 r tan(w/2) cos(r w)): past 90 deg too
                    r = np.sqrt(r2)
                    sw = np.sin(r * omega)
                    wide = _normalise(uu * sw, vv * sw,
                                      2.0 * r * np.tan(omega / 2.0) * np.cos(r * omega))
                    use = (r2 >= 1e-4) & (r * omega <= np.pi)
                    out = np.where(use[:, None], wide, out)
                    out[(r * omega > np.pi)] = np.nan
            elif m in ("SIMPLE_DIVISION", "DIVISION"):
                uu, vv = self._lift(px)
                out = _normalise(uu, vv, 1.0 + float(self.params[-1]) * (uu * uu + vv * vv))
            elif m == "EUCM":
                out = _normalise(*self._eucm_m(px))
            else:
                uv = self.cam_from_img(px)
                out = _normalise(uv[:, 0], uv[:, 1], np.ones(len(uv)))
        return out.reshape(lead + (3,))

    # ------------------------------------------------------------------- pycolmap
    @classmethod
    def from_pycolmap(cls, cam) -> "CameraModel":
        """Build from a ``pycolmap.Camera``."""
        model = cam.model
        name = getattr(model, "name", None) or str(model).split(".")[-1]
        return cls(name, int(cam.width), int(cam.height), np.array(cam.params, dtype=float))

    def to_pycolmap(self, camera_id: int = 1):
        """Return an equivalent ``pycolmap.Camera`` (pycolmap imported lazily)."""
        import pycolmap

        if self.model in EXTRA_MODELS:
            raise SurveyError(f"the {self.model} camera model has no COLMAP equivalent.",
                              hint="Export this camera in its own format, or recalibrate "
                                   "without the terms COLMAP lacks (skew B2, K4, P3, P4).")
        return pycolmap.Camera(model=self.model, width=int(self.width),
                               height=int(self.height),
                               params=np.array(self.params, dtype=np.float64),
                               camera_id=int(camera_id))


def radial_model_from_bundler(f, k1, k2, width, height) -> CameraModel:
    """RADIAL camera from a Bundler ``bundle.out`` camera (f, k1, k2 in pixels / unitless).

    Principal point is the image centre (width / 2, height / 2) in COLMAP pixel
    convention. Bundler's camera looks down -z with +y up: convert poses/points to the
    COLMAP frame (+y down, +z forward) by negating y and z before using this model.
    """
    return CameraModel("RADIAL", int(width), int(height),
                       np.array([f, width / 2.0, height / 2.0, k1, k2], dtype=np.float64))
