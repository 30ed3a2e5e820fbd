"""Display previews of survey images, for Blender camera backgrounds.

A Blender camera is a pinhole with the survey camera's fx, fy, cx, cy; it cannot distort. So
that a photo lines up with the model when looking through its camera, the preview is
resampled onto that pinhole: output pixel centre (j + 0.5, i + 0.5) -> normalised
((u - cx)/fx, (v - cy)/fy, 1) -> the lens model's pixel in the photo. Radiometric rasters
(float or 16-bit) are stretched over their 2-98 % range to 8-bit grey. Previews are for
looking only: measurements never pass through here.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import SurveyError
from ..images.size import MAX_PIXELS, image_size
from .models import CameraModel


def needs_resampling(camera: CameraModel) -> bool:
    """True when the lens model differs from the pinhole Blender shows (any distortion)."""
    return camera.model not in ("SIMPLE_PINHOLE", "PINHOLE") and (
        camera.model == "EQUIRECTANGULAR" or camera.is_fisheye
        or bool(np.any(camera.extra_params != 0)))


def pinhole_maps(camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps (float32, H x W) from the camera's pinhole view into its photo.

    cv2 addresses pixel centres at integers, COLMAP at +0.5: the maps are in cv2's terms.
    Pixels whose ray the lens cannot image are NaN -> mapped outside the photo (black).
    """
    W, H = camera.width, camera.height
    j, i = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    x = (j - camera.cx) / camera.fx
    y = (i - camera.cy) / camera.fy
    pts = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=1)
    uv = camera.img_from_cam(pts).reshape(H, W, 2) - 0.5
    uv = np.where(np.isfinite(uv), uv, -1e6)
    return uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32)


def stretch_to_8bit(a: np.ndarray, low: float = 2.0, high: float = 98.0) -> np.ndarray:
    """Grey uint8 from a single-band raster, its [low, high] percentiles mapped to 0..255;
    NaN/inf pixels are black."""
    a = np.asarray(a, dtype=np.float32)
    finite = np.isfinite(a)
    if not finite.any():
        return np.zeros(a.shape, np.uint8)
    lo, hi = np.percentile(a[finite], [low, high])
    g = (a - lo) / max(float(hi - lo), 1e-6)
    g = np.where(finite, np.clip(g, 0.0, 1.0), 0.0)
    return np.round(g * 255.0).astype(np.uint8)


def read_preview(path: str) -> np.ndarray:
    """An 8-bit preview (H x W grey, or H x W x 3 RGB) of the image file at path; rows top-down.
    """
    ext = os.path.splitext(path)[1].lower()
    try:
        if ext in (".tif", ".tiff"):
            import tifffile

            a = tifffile.imread(path)
        else:
            import cv2

            a = cv2.imread(path, cv2.IMREAD_UNCHANGED)
            if a is None:
                raise OSError("not an image OpenCV can read")
            if a.ndim == 3:
                a = a[..., 2::-1] if a.shape[2] >= 3 else a[..., 0]
    except (OSError, ValueError) as e:
        raise SurveyError(f"cannot read the image ({e}).", path,
                          hint="Check that the file is a complete image, or copy it again.") \
            from None
    if a.ndim == 3 and a.shape[2] in (3, 4) and a.dtype == np.uint8:
        return np.ascontiguousarray(a[..., :3])
    if a.ndim == 3:
        a = a[..., 0] if a.shape[2] <= 4 else a[0]
    if a.dtype == np.uint8:
        return a
    return stretch_to_8bit(a)


def camera_preview(path: str, camera: CameraModel) -> np.ndarray:
    """The photo at path as an 8-bit preview on the camera's Blender pinhole (rows top-down).
    Raises SurveyError when the file's size is not the camera's: asked of the file's header
    first, so that a file claiming a huge size is never decoded."""
    w, h = image_size(path)
    if (w, h) == (camera.width, camera.height):
        if w * h > MAX_PIXELS:
            raise SurveyError(f"the image claims {w} x {h} pixels, too many for a camera "
                              "background.", path, hint="Use the survey's own images.")
        img = read_preview(path)
        h, w = img.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise SurveyError(f"the image is {w} x {h} pixels, its camera expects "
                          f"{camera.width} x {camera.height}.", path,
                          hint="Use the images the survey was computed from (not resized "
                               "copies), or the right image folder.")
    if not needs_resampling(camera):
        return img
    import cv2

    mx, my = pinhole_maps(camera)
    return cv2.remap(img, mx, my, interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)
