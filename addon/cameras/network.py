"""One camera-network model for every survey format (COLMAP, Bundler, ...).

Conventions (all float64):
- World frame: the survey's own frame (metres if the survey is scaled), as stored in the file.
- Camera frame: COLMAP's, +x right, +y down, +z forward (the viewing direction).
- Pose: ``x_cam = R @ x_world + t`` (world-to-camera). Camera centre ``C = -R.T @ t``.
- Pixels: COLMAP's, origin at the top-left corner of the top-left pixel, so the centre of
  pixel (column j, row i) is (j + 0.5, i + 0.5); u grows right, v grows down.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import SurveyError
from .models import CameraModel


def check_image_name(name: str, path=None, line=None) -> str:
    """``name`` if it is a relative path that stays inside the image folder (no absolute
    path, drive, UNC or ``..`` component, not empty); else SurveyError naming the survey
    file ``path`` (and ``line``). Every reader checks its names with it, and CameraNetwork
    refuses a view whose name fails it: nothing outside the folder the user gave is read."""
    norm = str(name).replace("\\", "/")
    parts = norm.split("/")
    if not norm.strip() or norm.startswith("/") or (len(norm) > 1 and norm[1] == ":") \
            or ".." in parts or "\x00" in norm:
        raise SurveyError(f"the image name '{name}' points outside the image folder (an "
                          "absolute path, a drive or a '..' component).", path, line,
                          "Image names must be relative paths inside the image folder; fix "
                          "the name in the survey file.")
    return name


def check_pose(R, t, path=None, line=None, name: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Validate a world-to-camera pose and return it as float64 arrays.

    Raises SurveyError for NaN/inf values or a matrix that is not a proper rotation
    (orthonormal to 1e-4, determinant +1).
    """
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    who = f"image '{name}': " if name else ""
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise SurveyError(f"{who}the pose contains NaN or infinite values.", path, line,
                          "Re-export the survey from the reconstruction software.")
    with np.errstate(over="ignore", invalid="ignore"):   # huge entries: err = inf, refused
        err = np.abs(R @ R.T - np.eye(3)).max()
        det = np.linalg.det(R)
    if not err <= 1e-4 or not det >= 0:
        raise SurveyError(
            f"{who}the rotation is not a rotation matrix (|R R^T - I| = {err:.2g}, "
            f"det = {det:.4g}).", path, line,
            "The file is corrupt or not in the expected format; re-export it.")
    return R, t


def quat_to_matrix(qw: float, qx: float, qy: float, qz: float) -> np.ndarray:
    """Hamilton quaternion (w first, as COLMAP stores it) to a 3x3 rotation matrix."""
    q = np.array([qw, qx, qy, qz], dtype=np.float64)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@dataclass
class View:
    """One registered image: its name, intrinsics and world-to-camera pose."""

    name: str
    camera: CameraModel
    R: np.ndarray
    t: np.ndarray
    image_id: int | None = None
    camera_id: int | None = None

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates: -R^T t, summed in a fixed order ((r0 t0 + r1 t1)
        + r2 t2, rows r of R): BLAS's matrix product can round differently with the arrays'
        memory alignment, and every view's centre enters the fusion's weights."""
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64)
        return -((R[0] * t[0] + R[1] * t[1]) + R[2] * t[2])

    label: str = ""

    @property
    def stem(self) -> str:
        """Image file name without folders and extension."""
        base = self.name.replace("\\", "/").rsplit("/", 1)[-1]
        return base.rsplit(".", 1)[0] if "." in base else base

    @property
    def key(self) -> str:
        """The name a user sees (Blender object, reports): the file stem, or, where stems
        collide within the survey (COLMAP rigs: cam1/image0001.jpg, cam2/image0001.jpg),
        the name with its folders joined by '_' (set by CameraNetwork)."""
        return self.label or self.stem

    def cam_to_world(self) -> np.ndarray:
        """4x4 camera-to-world matrix in the COLMAP camera frame (+z forward, +y down)."""
        M = np.eye(4)
        M[:3, :3] = self.R.T
        M[:3, 3] = self.center
        return M

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) to camera-frame points (N, 3)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return points @ self.R.T + self.t

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> (pixels (N, 2), depth (N,)).

        Depth is the camera-frame z in world units. Points with depth <= 0 get NaN pixels.
        The full lens model (distortion included) is applied.
        """
        pc = self.to_camera(points)
        return self.camera.img_from_cam(pc), pc[:, 2]

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) -> (origins (N, 3), unit directions (N, 3)) in world coordinates."""
        d_cam = self.camera.rays(pixels)
        d = d_cam @ self.R  # R.T applied to row vectors
        o = np.broadcast_to(self.center, d.shape).copy()
        return o, d


def unique_cameras(views) -> tuple[list, list[int]]:
    """The distinct camera models of views (by value, in first-use order) and each view's
    index into them: per-camera work (lens tables, pixel rays) is done once."""
    cams, index = [], []
    for v in views:
        for ci, c in enumerate(cams):
            if c == v.camera:
                index.append(ci)
                break
        else:
            cams.append(v.camera)
            index.append(len(cams) - 1)
    return cams, index


@dataclass
class CameraNetwork:
    """A survey: registered views, optional sparse points, and what the reader noticed."""

    views: list[View]
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.uint8))
    source: str = ""
    format: str = ""
    skipped: dict[str, int] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)

    def __post_init__(self):
        self._by_name = {}
        for v in self.views:
            check_image_name(v.name, self.source or None)
            if v.name in self._by_name:
                raise SurveyError(f"the image name '{v.name}' appears twice.", self.source or None,
                                  hint="Each registered image needs a unique name; fix the "
                                       "export or rename the duplicate.")
            self._by_name[v.name] = v
        by_stem: dict[str, list[View]] = {}
        for v in self.views:
            by_stem.setdefault(v.stem.lower(), []).append(v)
        for group in by_stem.values():
            for v in group:
                if len(group) == 1:
                    v.label = v.stem
                else:
                    path = v.name.replace("\\", "/").strip("/")
                    v.label = (path.rsplit(".", 1)[0] if "." in path.rsplit("/", 1)[-1]
                               else path).replace("/", "_")

    def __len__(self) -> int:
        return len(self.views)

    def view(self, name: str) -> View:
        """The view of an image by its survey name or its key (see View.key)."""
        if name in self._by_name:
            return self._by_name[name]
        for v in self.views:
            if v.key == name:
                return v
        raise KeyError(name)

    def project(self, index: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points through view ``index``; see View.project."""
        return self.views[index].project(points)

    def rays(self, index: int, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays of pixels of view ``index``; see View.rays."""
        return self.views[index].rays(pixels)

    def common_size(self) -> tuple[int, int] | None:
        """(width, height) when every view has the same image size, else None."""
        sizes = {(v.camera.width, v.camera.height) for v in self.views}
        return sizes.pop() if len(sizes) == 1 else None
