"""Meshes for the tests: grids with known geometry, a plane fitted to points, the demo mesh."""

from __future__ import annotations

import os

import numpy as np

from helpers.env import ROOT


def bumpy_grid(n, jitter=0.2, bump=0.2, seed=1, cell=0.05):
    """A photogrammetry-like surface: jittered grid with noise along the normal."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0))
    P = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    P[:, :2] += rng.uniform(-jitter, jitter, (len(P), 2))
    P[:, 2] = 3 * np.sin(P[:, 0] / 50) * np.cos(P[:, 1] / 70) + rng.normal(0, bump, len(P))
    k = n + 1
    a = (np.arange(n)[:, None] * k + np.arange(n)[None, :]).ravel()
    F = np.concatenate([np.stack([a, a + 1, a + k + 1], 1), np.stack([a, a + k + 1, a + k], 1)])
    return P * cell, F


def fan_on_texel_centres():
    """(W, H, uv in texels, faces) of 4 x 4 quads with vertices on the centres of an 8 x 8
    atlas, the middle 2 x 2 as a fan of 8 triangles, mixed orientations."""
    W = H = 8
    n = 4                                                  # 4 x 4 quads, vertices on centres
    g = np.arange(n + 1) + 1.5
    gx, gy = np.meshgrid(g, g)
    uvt = np.stack([gx.ravel(), gy.ravel()], axis=1)
    k = n + 1
    faces = []
    for i in range(n):
        for j in range(n):
            a = i * k + j
            if (i, j) in ((1, 1), (1, 2), (2, 1), (2, 2)):
                continue
            faces += [(a, a + 1, a + k + 1), (a, a + k + 1, a + k)] if (i + j) % 2 else \
                [(a, a + 1, a + k), (a + 1, a + k + 1, a + k)]
    # the middle 2 x 2 quads as a fan of 8 triangles around the centre vertex (2, 2)
    c = 2 * k + 2
    ring = [1 * k + 1, 1 * k + 2, 1 * k + 3, 2 * k + 3, 3 * k + 3, 3 * k + 2, 3 * k + 1,
            2 * k + 1]
    faces += [(c, ring[q], ring[(q + 1) % 8]) for q in range(8)]
    faces = np.array(faces, np.int64)
    faces[::3] = faces[::3, ::-1]                          # mixed orientations
    return W, H, uvt, faces


def facade_plane(points: np.ndarray, margin: float = 2.0, nx: int = 40, ny: int = 20):
    """A rectangle mesh in the least-squares plane of the points (+ margin, metres), with
    horizontal and vertical edges; returns (V, F, unit normal, (width, height) in metres)."""
    c = points.mean(0)
    _, _, Vt = np.linalg.svd(points - c)
    n = Vt[2]
    a1 = np.cross([0.0, 0.0, 1.0], n)
    a1 /= np.linalg.norm(a1)
    a2 = np.cross(n, a1)
    q = (points - c) @ np.stack([a1, a2]).T
    lo, hi = q.min(0) - margin, q.max(0) + margin
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], nx + 1), np.linspace(lo[1], hi[1], ny + 1))
    V = c + gx.reshape(-1, 1) * a1 + gy.reshape(-1, 1) * a2
    k = nx + 1
    a = (np.arange(ny)[:, None] * k + np.arange(nx)[None, :]).ravel()
    F = np.concatenate([np.stack([a, a + 1, a + k + 1], 1), np.stack([a, a + k + 1, a + k], 1)])
    return V, F, n, tuple(hi - lo)


def demo_mesh():
    """demo/mesh.ply as helpers.synthetic.write_ply writes it (float64 xyz, int32 triangles)."""
    data = open(os.path.join(ROOT, "demo", "mesh.ply"), "rb").read()
    head, body = data.split(b"end_header\n", 1)
    words = head.decode("ascii").split()
    nv = int(words[words.index("vertex") + 1])
    nf = int(words[words.index("face") + 1])
    V = np.frombuffer(body, "<f8", 3 * nv).reshape(nv, 3)
    faces = np.frombuffer(body[24 * nv:], [("n", "u1"), ("v", "<i4", 3)], nf)
    assert (faces["n"] == 3).all()
    return V.astype(np.float64), faces["v"].astype(np.int64)


def dunr_facade():
    """The real DUNR survey on a facade plane fitted to its control points P1-P6, facing the
    cameras: (network, V, F, (width, height) in metres, control points)."""
    from addon.cameras.control import read_control
    from addon.cameras.metashape import read_metashape

    from .env import dunr

    net = read_metashape(dunr("DUNR-ImgCoords-TIR.xml"))
    cp = read_control(dunr("DUNR-GeomControl.csv"))
    P = np.array([v["xyz"] for k, v in cp.items() if k.startswith("P")])
    V, F, n, size = facade_plane(P)
    if (np.mean([v.center for v in net.views], axis=0) - P.mean(0)) @ n < 0:
        F = F[:, ::-1]
    return net, V, F, size, cp
