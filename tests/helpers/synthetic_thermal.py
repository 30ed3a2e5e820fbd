"""Synthetic radiometric thermal survey with a known surface temperature field.

The truth the projection engine is measured against: a building with windows, thermal
bridges and a slab band (sharp edges) over a smooth field, a cold free-standing wall in front
of one facade (occlusion), a ground plane, distorted thermal cameras around it, and images
rendered by integrating the field over each pixel's footprint.

Run it (from the repository root)::

    python -c "from helpers.synthetic_thermal import write_survey; write_survey('out/synthetic')"

which writes (``write_survey`` returns these paths in a dict, with the scene and networks)::

    out/synthetic/mesh.ply                       the mesh (binary PLY, metres)
    out/synthetic/colmap/sparse/0/               COLMAP binary model, one OPENCV camera,
                                                 a few hundred sparse points on the surface
    out/synthetic/colmap/tir_celsius/TIR_0001.tiff   float32 degrees Celsius
    out/synthetic/colmap/tir_ck/TIR_0001.tiff        uint16 centikelvin, round((T + 273.15) * 100)
    out/synthetic/bundler/bundle.out, list.txt   Bundler v0.3 twin: same poses, RADIAL camera
                                                 with a centred principal point
    out/synthetic/bundler/tir_celsius/*.tiff     its own renders (float32 degrees Celsius)
    out/synthetic/bundler/tir_ck/*.tiff          ... and as uint16 centikelvin

Conventions: world frame in metres, +z up, the ground at z = 0; temperatures in degrees
Celsius (float64 from the field, float32 in images); cameras, poses and pixels as in
``addon.cameras.network`` (COLMAP: pixel (column j, row i) covers [j, j+1) x [i, i+1), its centre is
(j + 0.5, i + 0.5); image arrays are (H, W), row 0 at the top).

Scene (``make_scene``):

* building (part 0): box x in [-6, 6], y in [-4, 4], z in [0, 6] (12 x 8 x 6 m), no bottom;
* occluder (part 1): free-standing wall x in [-1.5, 1.5], y in [-5.9, -5.5], z in [0, 4]
  (3 x 0.4 x 4 m), 1.5 m in front of the -y facade, no bottom;
* ground (part 2, optional): z = 0, x in [-18, 18], y in [-15, 15] (passes under both).

Every box face is an irregular triangulation: grid lines at jittered positions (shared by
adjacent faces, so the mesh has no T-junctions), interior vertices jittered in the face plane
and a random diagonal per quad. Winding is counter-clockwise seen from outside.

Field (``ThermalScene.temperature``, degrees Celsius; x, y, z in metres):

* building walls: ``S = 16 + 0.45 z + 1.6 sin(2 pi x / 9.5 + 0.4) + 1.2 sin(2 pi y / 6.5
  + 1.1) + 0.7 sin(2 pi (x - 0.6 y + 0.8 z) / 7.3)``, plus hard-edged features:
  windows +5 (1.2 m x 1.4 m, two floors at z in [1.0, 2.4] and [3.7, 5.1]; centres
  x = -4.5, -1.5, 1.5, 4.5 on the +-y facades, y = -2, 2 on the +-x facades), a slab band
  +2 at z in [3.0, 3.25] on every facade, vertical thermal bridges +3 (0.3 m wide) at
  x in [2.85, 3.15] on the -y facade and y in [-0.15, 0.15] on the +x facade;
* roof: ``S - 3`` (a sharp step at the eaves);
* occluder: ``8.5 + 0.3 z + 0.4 sin(2 pi x / 4)`` (about 8 degrees colder than the facade
  behind it);
* ground: ``12 + 1.2 sin(2 pi x / 17 + 0.2) + 0.9 cos(2 pi y / 13)``.

Rendering (``render``): a microbolometer-like pixel integrates radiance over its footprint;
here each pixel averages the temperature at the first hits of s x s rays through points
spread uniformly in the pixel square, full lens model included; rays that hit nothing see
``sky`` (default -40), so silhouettes are mixed pixels and open sky is exactly ``sky``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from addon.cameras.bundler import write_bundler
from addon.cameras.models import CameraModel
from addon.cameras.network import CameraNetwork, View
from addon.raycast import RayCaster
from helpers import synthetic

BUILDING, OCCLUDER, GROUND = 0, 1, 2
#: sides (ThermalScene.side): building walls -y, +y, +x, -x, roof; occluder; ground
SIDE_MY, SIDE_PY, SIDE_PX, SIDE_MX, SIDE_ROOF, SIDE_OCC, SIDE_GROUND = range(7)

BUILDING_BOX = ((-6.0, 6.0), (-4.0, 4.0), (0.0, 6.0))
OCCLUDER_BOX = ((-1.5, 1.5), (-5.9, -5.5), (0.0, 4.0))
GROUND_RECT = ((-18.0, 18.0), (-15.0, 15.0))

WINDOW_Z = ((1.0, 2.4), (3.7, 5.1))
WINDOW_W = 1.2
WINDOW_DT = 5.0
WINDOWS_X = (-4.5, -1.5, 1.5, 4.5)    # centres along x on the -y / +y facades
WINDOWS_Y = (-2.0, 2.0)               # centres along y on the +x / -x facades
SLAB_Z, SLAB_DT = (3.0, 3.25), 2.0
BRIDGE_DT = 3.0
BRIDGES = {SIDE_MY: (2.85, 3.15), SIDE_PX: (-0.15, 0.15)}  # side -> interval along the facade
ROOF_DT = -3.0

CK_OFFSET = 273.15


# --------------------------------------------------------------------------- geometry

def _axis_lines(lo: float, hi: float, n: int, rng) -> np.ndarray:
    """n + 1 grid positions from lo to hi, the interior ones jittered by up to 25 %."""
    g = np.linspace(lo, hi, n + 1)
    h = (hi - lo) / n
    g[1:-1] += rng.uniform(-0.25, 0.25, n - 1) * h
    return g


def _grid_face(origin, e_u, e_v, gu, gv, rng, jitter=0.2):
    """A planar face: vertices at origin + e_u * gu[i] + e_v * gv[j] (unit axes e_u, e_v with
    e_u x e_v = outward normal), interior vertices jittered in the plane, one random diagonal
    per quad. Returns (V (N,3), F (M,3)) with counter-clockwise winding seen from outside."""
    nu, nv = len(gu), len(gv)
    U, W = np.meshgrid(gu, gv)               # (nv, nu)
    U, W = U.copy(), W.copy()
    hu = np.diff(gu).min()
    hv = np.diff(gv).min()
    inner = np.zeros_like(U, dtype=bool)
    inner[1:-1, 1:-1] = True
    U[inner] += rng.uniform(-jitter, jitter, inner.sum()) * hu
    W[inner] += rng.uniform(-jitter, jitter, inner.sum()) * hv
    V = origin + U.reshape(-1, 1) * e_u + W.reshape(-1, 1) * e_v
    j, i = np.meshgrid(np.arange(nv - 1), np.arange(nu - 1), indexing="ij")
    a = (j * nu + i).ravel()
    b, c, d = a + 1, a + nu + 1, a + nu          # quad a-b-c-d counter-clockwise
    flip = rng.random(len(a)) < 0.5
    t1 = np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(flip[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    return V, np.concatenate([t1, t2])


def irregular_box(bounds, divisions, rng, with_bottom=False):
    """Closed box (optionally without bottom) from irregular grid faces; returns
    (V, F, side) where side numbers the faces -y, +y, +x, -x, top (, bottom = 5)."""
    (x0, x1), (y0, y1), (z0, z1) = bounds
    nx, ny, nz = divisions
    gx = _axis_lines(x0, x1, nx, rng)
    gy = _axis_lines(y0, y1, ny, rng)
    gz = _axis_lines(z0, z1, nz, rng)
    ex, ey, ez = np.eye(3)
    faces = [  # origin, e_u, e_v, gu, gv  (e_u x e_v outward)
        (np.array([0, y0, 0.0]), ex, ez, gx, gz),                  # -y
        (np.array([0, y1, 0.0]), -ex, ez, -gx[::-1], gz),          # +y
        (np.array([x1, 0, 0.0]), ey, ez, gy, gz),                  # +x
        (np.array([x0, 0, 0.0]), -ey, ez, -gy[::-1], gz),          # -x
        (np.array([0, 0, z1]), ex, ey, gx, gy),                    # top
    ]
    if with_bottom:
        faces.append((np.array([0, 0, z0]), ex, -ey, gx, -gy[::-1]))
    Vs, Fs, S = [], [], []
    base = 0
    for k, (o, eu, ev, gu, gv) in enumerate(faces):
        V, F = _grid_face(o, eu, ev, gu, gv, rng)
        Vs.append(V)
        Fs.append(F + base)
        S.append(np.full(len(F), k))
        base += len(V)
    V = np.concatenate(Vs)
    F = np.concatenate(Fs)
    # merge the (unjittered, shared) edge vertices
    _, first, inverse = np.unique(np.round(V, 9), axis=0, return_index=True,
                                  return_inverse=True)
    order = np.argsort(first)
    remap = np.empty_like(order)
    remap[order] = np.arange(len(order))
    return V[first[order]], remap[inverse.ravel()][F], np.concatenate(S)


@dataclass
class ThermalScene:
    """Triangle mesh (metres) with an analytic surface temperature field (degrees Celsius).

    ``part`` per face: 0 building, 1 occluder, 2 ground. ``side`` per face: 0..3 the
    building's -y, +y, +x, -x walls, 4 its roof, 5 occluder, 6 ground (SIDE_* constants).
    """

    vertices: np.ndarray   # (N, 3) float64
    faces: np.ndarray      # (M, 3) int64, outward (counter-clockwise) winding
    part: np.ndarray       # (M,) int
    side: np.ndarray = field(default=None)   # (M,) int
    seed: int = 0

    def __post_init__(self):
        if self.side is None:
            c = self.vertices[self.faces].mean(axis=1)
            self.side = _classify(c)

    @property
    def normals(self) -> np.ndarray:
        """Unit face normals (M, 3), outward."""
        t = self.vertices[self.faces]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def temperature(self, xyz: np.ndarray, face: np.ndarray | None = None) -> np.ndarray:
        """The analytic field at surface points ``xyz`` (N, 3) metres -> (N,) degrees Celsius
        (float64). ``face`` (N,) names the face each point lies on (which part / side's
        formula applies); without it the side is the nearest surface of the scene."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if face is None:
            side = _classify(xyz)
        else:
            side = self.side[np.asarray(face, dtype=np.int64).reshape(-1)]
        return field_temperature(xyz, side)


def _classify(xyz: np.ndarray) -> np.ndarray:
    """Side of the scene surface nearest to each point (N, 3) -> (N,) SIDE_* codes."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]

    def box_dist(b):
        """Distances to the 5 faces (-y, +y, +x, -x, top) of box b, each clamped in-plane."""
        (x0, x1), (y0, y1), (z0, z1) = b
        cx = np.clip(x, x0, x1)
        cy = np.clip(y, y0, y1)
        cz = np.clip(z, z0, z1)
        return np.stack([
            np.hypot(np.hypot(x - cx, y - y0), z - cz),
            np.hypot(np.hypot(x - cx, y - y1), z - cz),
            np.hypot(np.hypot(x - x1, y - cy), z - cz),
            np.hypot(np.hypot(x - x0, y - cy), z - cz),
            np.hypot(np.hypot(x - cx, y - cy), z - z1)], axis=1)

    db = box_dist(BUILDING_BOX)
    do = box_dist(OCCLUDER_BOX).min(axis=1)
    (gx0, gx1), (gy0, gy1) = GROUND_RECT
    dg = np.hypot(np.hypot(x - np.clip(x, gx0, gx1), y - np.clip(y, gy0, gy1)), z)
    d = np.concatenate([db, do[:, None], dg[:, None]], axis=1)
    # on the wall/ground junction (z = 0) the wall wins, as a face id would decide
    d[:, SIDE_GROUND] += 1e-9
    return np.argmin(d, axis=1)


def _in(a, lo, hi):
    return (a >= lo) & (a < hi)


def smooth_building(xyz: np.ndarray) -> np.ndarray:
    """The smooth part S(x, y, z) of the building's field, degrees Celsius."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    tp = 2.0 * np.pi
    return (16.0 + 0.45 * z + 1.6 * np.sin(tp * x / 9.5 + 0.4)
            + 1.2 * np.sin(tp * y / 6.5 + 1.1) + 0.7 * np.sin(tp * (x - 0.6 * y + 0.8 * z) / 7.3))


def feature_mask(xyz: np.ndarray, side: np.ndarray) -> dict[str, np.ndarray]:
    """Boolean masks (N,) of the hard-edged features: 'window', 'slab', 'bridge'."""
    x, z = xyz[:, 0], xyz[:, 2]
    y = xyz[:, 1]
    side = np.asarray(side)
    along = np.where((side == SIDE_MY) | (side == SIDE_PY), x, y)
    wall = side <= SIDE_MX
    xwall = (side == SIDE_MY) | (side == SIDE_PY)
    in_floor = np.zeros(len(xyz), bool)
    for z0, z1 in WINDOW_Z:
        in_floor |= _in(z, z0, z1)
    win = np.zeros(len(xyz), bool)
    for c in WINDOWS_X:
        win |= xwall & _in(along, c - WINDOW_W / 2, c + WINDOW_W / 2)
    for c in WINDOWS_Y:
        win |= wall & ~xwall & _in(along, c - WINDOW_W / 2, c + WINDOW_W / 2)
    win &= in_floor
    slab = wall & _in(z, *SLAB_Z)
    bridge = np.zeros(len(xyz), bool)
    for s, (a0, a1) in BRIDGES.items():
        bridge |= (side == s) & _in(along, a0, a1)
    return {"window": win, "slab": slab, "bridge": bridge}


def field_temperature(xyz: np.ndarray, side: np.ndarray) -> np.ndarray:
    """The field (degrees Celsius, float64) at points (N, 3) on the given sides (N,)."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    side = np.asarray(side).reshape(-1)
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    tp = 2.0 * np.pi
    T = smooth_building(xyz)
    m = feature_mask(xyz, side)
    T = T + WINDOW_DT * m["window"] + SLAB_DT * m["slab"] + BRIDGE_DT * m["bridge"]
    T = np.where(side == SIDE_ROOF, T + ROOF_DT, T)
    T_occ = 8.5 + 0.3 * z + 0.4 * np.sin(tp * x / 4.0)
    T_gnd = 12.0 + 1.2 * np.sin(tp * x / 17.0 + 0.2) + 0.9 * np.cos(tp * y / 13.0)
    T = np.where(side == SIDE_OCC, T_occ, T)
    return np.where(side == SIDE_GROUND, T_gnd, T)


def make_scene(seed: int = 0, ground: bool = True) -> ThermalScene:
    """The building, the occluder and (``ground``) the ground plane; deterministic for a seed
    (only the triangulation depends on it, never the field)."""
    rng = np.random.default_rng(seed)
    Vb, Fb, Sb = irregular_box(BUILDING_BOX, (10, 7, 5), rng)
    Vo, Fo, So = irregular_box(OCCLUDER_BOX, (3, 1, 4), rng)
    Vs, Fs = [Vb, Vo], [Fb, Fo + len(Vb)]
    part = [np.full(len(Fb), BUILDING), np.full(len(Fo), OCCLUDER)]
    side = [Sb, np.full(len(Fo), SIDE_OCC)]
    if ground:
        (x0, x1), (y0, y1) = GROUND_RECT
        Vg, Fg = _grid_face(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]),
                            _axis_lines(x0, x1, 12, rng), _axis_lines(y0, y1, 10, rng), rng)
        Vs.append(Vg)
        Fs.append(Fg + len(Vb) + len(Vo))
        part.append(np.full(len(Fg), GROUND))
        side.append(np.full(len(Fg), SIDE_GROUND))
    return ThermalScene(np.concatenate(Vs).astype(np.float64),
                        np.concatenate(Fs).astype(np.int64),
                        np.concatenate(part).astype(np.int64),
                        np.concatenate(side).astype(np.int64), seed=seed)


# --------------------------------------------------------------------------- cameras

def thermal_camera(kind: str = "opencv", width: int = 320, height: int = 256) -> CameraModel:
    """A thermal camera of about 52 x 42 degrees field of view.

    ``opencv``: OPENCV with fx != fy (1 %), principal point off centre (+2 % of the width,
    -2.5 % of the height) and k1, k2, p1, p2 != 0. ``radial``: RADIAL (f, W/2, H/2, k1, k2),
    what Bundler can store. Intrinsics in pixels, scaled with the image width.
    """
    f = 1.03 * width
    k1, k2 = -0.13, 0.06
    if kind == "opencv":
        return CameraModel("OPENCV", width, height, np.array(
            [f, 1.01 * f, width / 2 + 0.02 * width, height / 2 - 0.025 * height,
             k1, k2, 8e-4, -6e-4]))
    if kind == "radial":
        return CameraModel("RADIAL", width, height,
                           np.array([f, width / 2, height / 2, k1, k2]))
    raise ValueError(f"unknown thermal camera kind {kind!r} (use 'opencv' or 'radial')")


def survey_network(camera: CameraModel, scene: ThermalScene | None = None, n_views: int = 16,
                   seed: int = 0) -> CameraNetwork:
    """Views on two rings around the building, all looking at it.

    Views 1, 3, 5, ... : low ring (camera ~3 m high, ~18 m from the building centre); views
    2, 4, ... : high ring (~12.5 m high, ~15 m out); all 17-19 m from their aim point near
    the building centre. Every wall, the roof and the part of the -y facade behind the
    occluder (seen obliquely past it) are seen by several views at < 75 degrees. Azimuths
    start at -90 deg: view 1 faces the -y facade and the occluder square on; with 16 views,
    views 3 and 15 look past the occluder at ~55 degrees. Names ``TIR_0001.JPG`` ...; small
    random azimuth, radius, height, aim and roll
    jitter from ``seed``. ``scene`` is accepted for symmetry (the layout is fixed).
    """
    rng = np.random.default_rng(seed + 1000)
    views = []
    step = 2 * np.pi / n_views
    for i in range(n_views):
        a = -np.pi / 2 + step * i + rng.uniform(-0.1, 0.1) * step
        high = i % 2 == 1
        r = (15.0 if high else 18.0) + rng.uniform(-1.0, 1.0)
        h = (12.5 if high else 3.0) + rng.uniform(-0.5, 0.5)
        # (math's cos and sin, not numpy's: numpy uses SIMD versions on some CPUs)
        c = np.array([r * math.cos(a), r * math.sin(a), h])
        target = np.array([0.0, 0.0, 2.5 if high else 3.0]) + rng.normal(0, 0.3, 3)
        R = _look_at_exact(c, target)
        roll = rng.normal(0, 0.04)
        Rz = np.array([[math.cos(roll), -math.sin(roll), 0], [math.sin(roll), math.cos(roll), 0],
                       [0, 0, 1]])
        R = _matmul_exact(Rz, R)
        t = -_matmul_exact(R, c.reshape(3, 1)).reshape(3)
        views.append(View(f"TIR_{i + 1:04d}.JPG", camera, R, t, image_id=i + 1,
                          camera_id=1))
    return CameraNetwork(views, format="synthetic")


def _matmul_exact(A, B) -> np.ndarray:
    """A @ B by plain float64 products and sums in a fixed order: the same bits on every
    CPU (numpy's @ goes to BLAS, whose kernels differ between CPUs in their last bits, and
    the bundled demo must regenerate identically)."""
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    return np.array([[_sum_ordered(float(A[i, k]) * float(B[k, j]) for k in range(A.shape[1]))
                      for j in range(B.shape[1])] for i in range(A.shape[0])])


def _sum_ordered(values) -> float:
    """Left-to-right float sum (no pairwise or SIMD reordering)."""
    s = 0.0
    for v in values:
        s += v
    return s


def _look_at_exact(center, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """synthetic.look_at's rotation, in plain float arithmetic (see _matmul_exact)."""
    c = [float(x) for x in center]
    z = [float(t) - ci for t, ci in zip(target, c)]

    def unit(v):
        n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        return [v[0] / n, v[1] / n, v[2] / n]

    def cross(a, b):
        return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0]]

    z = unit(z)
    x = unit(cross(z, [float(u) for u in up]))
    y = cross(z, x)
    return np.array([x, y, z], dtype=np.float64)


# --------------------------------------------------------------------------- rendering

def footprint_samples(width: int, height: int, supersample: int = 3,
                      rows: slice | None = None) -> np.ndarray:
    """Sub-pixel sample points (pixels, COLMAP convention): (h, W, s*s, 2) with s x s points
    at ((k + 0.5) / s, (l + 0.5) / s) inside each pixel square [j, j+1) x [i, i+1)."""
    s = int(supersample)
    r = range(height)[rows] if rows is not None else range(height)
    off = (np.arange(s) + 0.5) / s
    ox, oy = np.meshgrid(off, off)
    u = np.arange(width)[None, :, None] + ox.ravel()[None, None, :]
    v = np.asarray(r, dtype=np.float64)[:, None, None] + oy.ravel()[None, None, :]
    u, v = np.broadcast_arrays(u, v)
    return np.stack([u, v], axis=-1).astype(np.float64)


class _Renderer:
    """Ray caster and per-camera ray cache shared by the views of one render call."""

    MAX_CACHE = 1 << 22        # camera-frame rays cached per camera model (float64 x 3)
    CHUNK = 1 << 20            # rays per Embree call

    def __init__(self, scene: ThermalScene):
        self.scene = scene
        self.caster = RayCaster(scene.vertices, scene.faces)
        self._cache: dict = {}
        self.n_rays = 0
        tri = scene.vertices[scene.faces]
        self._v0 = np.ascontiguousarray(tri[:, 0])
        self._e1 = np.ascontiguousarray(tri[:, 1] - tri[:, 0])
        self._e2 = np.ascontiguousarray(tri[:, 2] - tri[:, 0])

    def _camera_rays(self, camera: CameraModel, s: int, rows: slice) -> np.ndarray:
        px = footprint_samples(camera.width, camera.height, s, rows).reshape(-1, 2)
        return camera.rays(px)

    def image(self, view: View, s: int, sky: float) -> np.ndarray:
        cam = view.camera
        W, H = cam.width, cam.height
        rows_per = max(1, self.CHUNK // (W * s * s))
        out = np.empty((H, W), np.float32)
        cacheable = W * H * s * s <= self.MAX_CACHE
        for r0 in range(0, H, rows_per):
            rows = slice(r0, min(H, r0 + rows_per))
            key = (cam, s, r0)
            d_cam = self._cache.get(key) if cacheable else None
            if d_cam is None:
                d_cam = self._camera_rays(cam, s, rows)
                if cacheable:
                    self._cache[key] = d_cam
            # exactly View.rays: directions rotated to world, origin at the camera centre
            d = d_cam @ view.R
            bad = ~np.isfinite(d[:, 0])      # no ray (failed undistortion): sees the sky
            if bad.any():
                d[bad] = 0.0
            _, face, bu, bv = self.caster.intersect(view.center[None, :], d)
            self.n_rays += len(d)
            face[bad] = -1
            hit = np.flatnonzero(face >= 0)
            T = np.full(len(d), float(sky))
            if len(hit):
                fh = face[hit]
                u = bu[hit].astype(np.float64)[:, None]
                v = bv[hit].astype(np.float64)[:, None]
                # the hit from its barycentrics: exactly on the face plane, float64
                p = self._v0[fh] + u * self._e1[fh] + v * self._e2[fh]
                T[hit] = self.scene.temperature(p, fh)
            n = rows.stop - rows.start
            out[rows] = T.reshape(n, W, s * s).mean(axis=2)
        return out


def render(scene: ThermalScene, network: CameraNetwork, supersample: int = 3,
           sky: float = -40.0) -> list[np.ndarray]:
    """One float32 image (H, W) in degrees Celsius per view, rows top-down.

    Pixel (j, i) is the mean field temperature at the first hits of ``supersample`` ^ 2 rays
    through points spread uniformly in its square [j, j+1) x [i, i+1) (see
    ``footprint_samples``), cast with the view's full lens model; rays that miss all geometry
    contribute ``sky``. Rays are cast in chunks of ~1 M (Embree, float32, a few M rays/s).
    """
    rnd = _Renderer(scene)
    return [rnd.image(v, int(supersample), sky) for v in network.views]


def centre_hits(scene: ThermalScene, view: View, pixels: np.ndarray):
    """First hits of the rays through ``pixels`` (N, 2) of ``view``: (points (N, 3) metres,
    NaN on a miss; face (N,), -1 on a miss; t (N,) metres along the ray)."""
    o, d = view.rays(np.asarray(pixels, dtype=np.float64).reshape(-1, 2))
    t, face, _, _ = RayCaster(scene.vertices, scene.faces).intersect(o, d)
    p = o + d * np.where(np.isfinite(t), t, np.nan)[:, None]
    return p, face, t


def to_centikelvin(celsius: np.ndarray) -> np.ndarray:
    """Degrees Celsius -> uint16 centikelvin, round((T + 273.15) * 100)."""
    return np.rint((np.asarray(celsius, np.float64) + CK_OFFSET) * 100.0).astype(np.uint16)


# --------------------------------------------------------------------------- writing

def sparse_points(scene: ThermalScene, n: int, seed: int):
    """n points on the building and occluder (3/4) and the ground near them (1/4), grey
    levels from their temperature."""
    nb = n * 3 // 4
    sel = scene.part != GROUND
    pts = [synthetic.surface_points(scene.vertices, scene.faces[sel], nb, seed=seed)]
    if (~sel).any():
        rng = np.random.default_rng(seed + 7)
        g = np.c_[rng.uniform(-10, 10, n - nb), rng.uniform(-8, 8, n - nb), np.zeros(n - nb)]
        pts.append(g)
    P = np.concatenate(pts)
    T = scene.temperature(P)
    grey = np.clip((T - 5.0) / 25.0 * 255.0, 0, 255).astype(np.uint8)
    return P, np.repeat(grey[:, None], 3, axis=1)


def _write_images(folder_c: str, folder_ck: str, network: CameraNetwork, images) -> None:
    import tifffile

    os.makedirs(folder_c, exist_ok=True)
    os.makedirs(folder_ck, exist_ok=True)
    for v, img in zip(network.views, images):
        tifffile.imwrite(os.path.join(folder_c, v.stem + ".tiff"), img.astype(np.float32))
        tifffile.imwrite(os.path.join(folder_ck, v.stem + ".tiff"), to_centikelvin(img))


def write_survey(out_dir: str, n_views: int = 16, width: int = 320, height: int = 256,
                 supersample: int = 3, seed: int = 0, sky: float = -40.0,
                 ground: bool = True) -> dict:
    """Write the whole synthetic survey under ``out_dir`` (layout in the module docstring).

    Returns a dict of paths ('mesh', 'colmap', 'sparse', 'colmap_celsius', 'colmap_ck',
    'bundler', 'bundle', 'list', 'bundler_celsius', 'bundler_ck') plus 'scene' (the
    ThermalScene), 'network' (COLMAP, OPENCV) and 'bundler_network' (RADIAL twin).
    Deterministic for a seed. ``ground=False`` leaves the ground plane out (sky below too).
    """
    out_dir = os.fspath(out_dir)
    scene = make_scene(seed, ground=ground)
    net = survey_network(thermal_camera("opencv", width, height), scene, n_views, seed)
    net.points, net.colors = sparse_points(scene, 400, seed)
    radial = thermal_camera("radial", width, height)
    bnet = CameraNetwork([View(v.name, radial, v.R, v.t, image_id=v.image_id, camera_id=1)
                          for v in net.views], points=net.points, colors=net.colors,
                         format="synthetic")

    paths = {"mesh": os.path.join(out_dir, "mesh.ply"),
             "colmap": os.path.join(out_dir, "colmap"),
             "sparse": os.path.join(out_dir, "colmap", "sparse", "0"),
             "colmap_celsius": os.path.join(out_dir, "colmap", "tir_celsius"),
             "colmap_ck": os.path.join(out_dir, "colmap", "tir_ck"),
             "bundler": os.path.join(out_dir, "bundler"),
             "bundle": os.path.join(out_dir, "bundler", "bundle.out"),
             "list": os.path.join(out_dir, "bundler", "list.txt"),
             "bundler_celsius": os.path.join(out_dir, "bundler", "tir_celsius"),
             "bundler_ck": os.path.join(out_dir, "bundler", "tir_ck")}
    os.makedirs(out_dir, exist_ok=True)
    synthetic.write_ply(paths["mesh"], scene.vertices, scene.faces)
    synthetic.write_colmap(net, paths["sparse"], binary=True)
    os.makedirs(paths["bundler"], exist_ok=True)
    write_bundler(bnet, paths["bundle"], paths["list"])

    rnd = _Renderer(scene)
    _write_images(paths["colmap_celsius"], paths["colmap_ck"], net,
                  [rnd.image(v, supersample, sky) for v in net.views])
    _write_images(paths["bundler_celsius"], paths["bundler_ck"], bnet,
                  [rnd.image(v, supersample, sky) for v in bnet.views])
    paths.update(scene=scene, network=net, bundler_network=bnet)
    return paths


NORMALS = {SIDE_MY: (0, -1, 0), SIDE_PY: (0, 1, 0), SIDE_PX: (1, 0, 0), SIDE_MX: (-1, 0, 0),
           SIDE_ROOF: (0, 0, 1)}


def smooth_points(n_per_side=8, seed=3, margin=0.3):
    """Points on the building's walls and roof, at least ``margin`` m from every hard-edged
    feature and from the box edges: {id: (xyz, side)}."""
    rng = np.random.default_rng(seed)
    out = {}
    for side, nrm in NORMALS.items():
        k = 0
        while k < n_per_side:
            if side == SIDE_ROOF:
                p = np.array([rng.uniform(-5.5, 5.5), rng.uniform(-3.5, 3.5), 6.0])
            elif side in (SIDE_MY, SIDE_PY):
                p = np.array([rng.uniform(-5.5, 5.5), 4.0 * nrm[1], rng.uniform(0.5, 5.5)])
            else:
                p = np.array([6.0 * nrm[0], rng.uniform(-3.5, 3.5), rng.uniform(0.5, 5.5)])
            a1, a2 = np.eye(3)[[i for i in range(3) if nrm[i] == 0]]
            g = np.linspace(-margin, margin, 13)        # 5 cm steps: no feature slips by
            ring = p + g[:, None, None] * a1 + g[None, :, None] * a2
            masks = feature_mask(ring.reshape(-1, 3), np.full(ring.size // 3, side))
            if any(m.any() for m in masks.values()):
                continue
            out[f"s{side}_{k}"] = (p, side)
            k += 1
    return out
