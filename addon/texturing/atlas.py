"""Texture atlases for thermal textures: unwrap (xatlas), texel rasterisation, gutters,
memory estimates and the survey's ground sampling distance. No bpy.

Conventions
-----------
- A texture is ``width`` x ``height`` texels (W x H); texel (column j, row i) has row 0 at the
  TOP, like EXR/TIFF/PNG files. Its centre has UV ``((j + 0.5) / W, (i + 0.5) / H)``.
- ``Atlas.uv`` is in glTF convention: u right, v DOWN, origin at the top-left corner, so
  ``(u * W, v * H)`` are texel coordinates (x = column, y = row). Blender's UV is
  ``(u, 1 - v)``.
- xatlas facts (xatlas-python 0.0.11, checked in tests/test_atlas.py):
  * its output keeps the input face order: ``indices[k]`` is input face k (degenerate faces
    included: xatlas "ignores" them, gives them their own vertices, UV (0, 0) and chart -1);
  * its UVs are texel coordinates divided by the atlas size, with v counted along the rows of
    its own chart image (``get_chart_image``: row 0 first in memory = top of the image), so
    they already are glTF UVs; no flip is applied;
  * chart growing is super-linear in the faces of a mesh and pathological on noisy
    photogrammetry-like meshes: a 100k-face jittered grid with normal noise of 0.2 cell took
    70 s with default options, with 0.02 cell noise more than 7 minutes (stopped). Here the
    mesh is cut into spatially compact blocks of <= ``BLOCK_FACES`` faces, added as separate
    xatlas meshes (charted separately, packed together into one atlas), and charts are capped
    at ``CHART_FACES`` median face areas: ~3 s for such a mesh (2 cores), at the price of
    more charts (seams at block borders).
  * it mirrors some charts (a consistent orientation per chart, not across charts); nothing
    here depends on the orientation;
  * ``PackOptions.resolution`` without ``texels_per_unit`` only approximates the size (a
    1024 request gave 1288 x 1284); an exact ``texture_size`` is therefore reached by
    repacking the charts (as a UV mesh, ``add_uv_mesh``, which is fast) with a fixed
    resolution and a texels-per-unit 10 % above the coarse packing's, scaled (then lower
    steps while nothing fits: usually one repack, ~4 s for 1 M faces); first, though, one
    pass at the scale where the mesh area fills ``DIRECT_FILL`` of the texture is tried,
    which usually fits and is then kept. That packer rounds each
    chart's scale a little (~0.5 %), so ``texel_size`` is then the effective, area-weighted
    value sqrt(3D area / UV area in texels). At a fixed resolution xatlas fills only ~60 %
    of the texture with many small charts.
- World units are metres; ``texel_size`` is metres per texel.
"""

from __future__ import annotations

import ctypes
import math
import os
from dataclasses import dataclass

import numpy as np

from ..errors import SurveyError
from ..geometry import box, face_areas, face_centroids
from ..raycast import RayCaster
from .raster import gather_rows, gutter_apply, gutter_sources, rasterize_fast, uv_areas
from .zbuffer import can_rasterise, sample_depths

__all__ = [
    "Atlas", "TexelSurface", "unwrap", "rasterize", "gutter_fill", "chart_map",
    "estimate_bytes", "check_memory", "available_memory", "median_gsd", "gsd_pixels",
    "gsd_pixel_indices",
]

DIRECT_FILL = 0.62        # share of a fixed-size texture the mesh area fills, first try,
DIRECT_USED = 0.68        # kept when xatlas' packing used at least this share
BLOCK_FACES = 2048        # faces per xatlas mesh block (see the module docstring)
CHART_FACES = 200         # chart area cap, in median face areas
MIN_TEXTURE = 16


# ====================================================================================== atlas

@dataclass
class Atlas:
    """A mesh split at UV seams, with UVs in one ``width`` x ``height`` texture."""

    width: int
    height: int
    texel_size: float          # metres per texel (the nominal packing scale)
    vertices: np.ndarray       # (M, 3) float64
    faces: np.ndarray          # (F, 3) int64, same face order as the input mesh
    uv: np.ndarray             # (M, 2) float64, glTF (v down)
    vertex_map: np.ndarray     # (M,) int64 input vertex of each atlas vertex
    chart: np.ndarray          # (F,) int64 chart id per face, -1 unknown / degenerate
    padding: int

    @property
    def blender_uv(self) -> np.ndarray:
        """UVs in Blender's convention (v up): (u, 1 - v)."""
        return np.stack([self.uv[:, 0], 1.0 - self.uv[:, 1]], axis=1)

    @property
    def n_charts(self) -> int:
        return int(self.chart.max()) + 1 if len(self.chart) else 0


def _check_mesh(V, F) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated (V float64 (N,3), F int64 (M,3), face areas (M,))."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3:
        raise SurveyError(f"the mesh vertices have shape {V.shape}, expected (N, 3).",
                          hint="Pass the vertex positions as an N x 3 array.")
    if F.size == 0:
        raise SurveyError("the mesh has no faces, so there is no surface to texture.",
                          hint="Select or import a mesh with triangles (a point cloud "
                               "must be meshed first).")
    if F.ndim != 2 or F.shape[1] != 3:
        raise SurveyError(f"the mesh faces have shape {F.shape}, expected (M, 3) triangles.",
                          hint="Triangulate the mesh first.")
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.isfinite(F)) or np.any(F != np.round(F)):
            raise SurveyError("the face indices are not integers.",
                              hint="Pass the triangles as an integer M x 3 array.")
    F = F.astype(np.int64)
    if F.min() < 0 or F.max() >= len(V):
        raise SurveyError(f"face indices run from {F.min()} to {F.max()} but the mesh has "
                          f"{len(V)} vertices.", hint="The mesh is corrupt; re-export it.")
    bad = ~np.all(np.isfinite(V), axis=1)
    if bad.any():
        raise SurveyError(f"{int(bad.sum())} of {len(V)} mesh vertices have NaN or infinite "
                          "coordinates.",
                          hint="Clean the mesh (delete the broken vertices) and export it "
                               "again.")
    area = face_areas(V, F)
    used = np.zeros(len(V), bool)
    used[F.reshape(-1)] = True
    ext = float(np.ptp(V[used], axis=0).max()) if len(F) else 0.0
    if not np.any(area > (1e-12 * ext * ext)):
        raise SurveyError(f"all {len(F)} faces of the mesh have zero area (degenerate "
                          "triangles), so there is no surface to texture.",
                          hint="Check the mesh export (scale, merged vertices).")
    return V, F, area


def _blocks(centroids: np.ndarray, max_faces: int) -> list[np.ndarray]:
    """Spatially compact groups of <= max_faces face indices (median cuts along the longest
    axis of each group's centroid box)."""
    cT = np.ascontiguousarray(np.asarray(centroids).T)   # (3, M): rows reduce fast
    out, stack = [], [np.arange(len(cT[0]))]
    while stack:
        idx = stack.pop()
        if len(idx) <= max_faces:
            out.append(idx)
            continue
        c = [row[idx] for row in cT]            # contiguous gathers (cT[:, idx] is not)
        axis = int(np.argmax([np.ptp(r) for r in c]))
        half = len(idx) // 2
        part = np.argpartition(c[axis], half)
        stack.append(idx[part[half:]])
        stack.append(idx[part[:half]])
    return out


def _pack_options(padding, texels_per_unit=0.0, resolution=0):
    import xatlas

    po = xatlas.PackOptions()
    po.padding = int(padding)
    po.bilinear = True
    po.texels_per_unit = float(texels_per_unit)
    po.resolution = int(resolution)
    return po


def _chart_pass(V, F, area, padding, tpu, resolution, max_faces=BLOCK_FACES):
    """xatlas on blocks of the mesh. Returns (xatlas.Atlas, per-face atlas vertex index
    (F,3) into the concatenated output, vertex_map, uv (texels of that atlas), chart (F,))."""
    import xatlas

    lo, hi = box(V)
    shift = 0.5 * (lo + hi)   # float32-safe for UTM coordinates
    Vl = V - shift
    cen = face_centroids(Vl, F)
    blocks = _blocks(cen, max_faces)
    atl = xatlas.Atlas()
    verts_of = []
    for fi in blocks:
        vs, inv = np.unique(F[fi], return_inverse=True)
        verts_of.append(vs)
        atl.add_mesh(np.ascontiguousarray(Vl[vs], dtype=np.float32),
                     np.ascontiguousarray(inv.reshape(-1, 3), dtype=np.uint32))
    co = xatlas.ChartOptions()
    pos = area[area > 0]
    if len(F) > CHART_FACES:
        co.max_chart_area = float(CHART_FACES * np.median(pos))
    atl.generate(co, _pack_options(padding, tpu, resolution))
    W, H = atl.width, atl.height
    faces = np.empty((len(F), 3), np.int64)
    chart = np.full(len(F), -1, np.int64)
    vmaps, uvs = [], []
    off = 0
    charts_before = 0
    for m, fi in enumerate(blocks):
        vm, idx, uv = atl[m]
        vm = vm.astype(np.int64)
        faces[fi] = idx.astype(np.int64) + off
        vmaps.append(verts_of[m][vm])
        uvs.append(uv.astype(np.float64) * (W, H))
        n_ch = atl.get_mesh_chart_count(m)
        for c in range(n_ch):
            ch = atl.get_mesh_chart(m, c)
            if ch.atlas_index != 0:
                chart[fi[np.asarray(ch.faces, np.int64)]] = -2   # marks "other atlas"
            else:
                chart[fi[np.asarray(ch.faces, np.int64)]] = charts_before + c
        charts_before += n_ch
        off += len(vm)
    return atl, faces, np.concatenate(vmaps), np.concatenate(uvs), chart


def _repack(uv_m, faces, chart, padding, tpu, resolution):
    """Pack existing charts (uv_m: UV in metres per first-pass atlas vertex) with xatlas'
    UV-mesh packer; only faces with chart >= 0 take part. Returns (xatlas.Atlas, the packed
    faces' indices, the first-pass vertices of the packed mesh)."""
    import xatlas

    ok = chart >= 0
    fi = np.nonzero(ok)[0]
    vs, inv = np.unique(faces[fi], return_inverse=True)
    atl = xatlas.Atlas()
    atl.add_uv_mesh(np.ascontiguousarray(uv_m[vs], dtype=np.float32),
                    np.ascontiguousarray(inv.reshape(-1, 3), dtype=np.uint32))
    atl.generate(xatlas.ChartOptions(), _pack_options(padding, tpu, resolution))
    return atl, fi, vs


def _finish_repack(atl, fi, vs, n_faces):
    vm, idx, uv = atl[0]
    W, H = atl.width, atl.height
    faces = np.full((n_faces, 3), -1, np.int64)
    faces[fi] = idx.astype(np.int64)
    chart = np.full(n_faces, -1, np.int64)
    for c in range(atl.get_mesh_chart_count(0)):
        ch = atl.get_mesh_chart(0, c)
        chart[fi[np.asarray(ch.faces, np.int64)]] = c if ch.atlas_index == 0 else -2
    return faces, vs[vm.astype(np.int64)], uv.astype(np.float64) * (W, H), chart


def unwrap(V, F, texel_size: float | None = None, texture_size: int | None = None,
           padding: int = 2, existing_uv: np.ndarray | None = None,
           max_texture_size: int = 16384) -> Atlas:
    """Unwrap a triangle mesh into one texture atlas.

    - ``texel_size`` only: xatlas packs at ``1 / texel_size`` texels per metre and chooses
      width and height (SurveyError when that exceeds ``max_texture_size``).
    - ``texture_size`` only: the texture is exactly ``texture_size`` squared; the largest
      texel size found (a few xatlas repacks) that fits is reported as ``texel_size``.
    - both: exactly ``texture_size`` squared at that texel size, or SurveyError if it does not
      fit.
    - neither: xatlas' own estimate of the resolution.
    - ``existing_uv`` (F, 3, 2) per face-corner UVs in glTF convention (v down) in [0, 1]:
      kept as they are (corners with equal vertex and UV are merged); ``texture_size`` is
      required, ``texel_size`` is derived (sqrt of 3D area over UV area in texels) and charts
      are the UV-connected face groups.

    ``padding`` (>= 2) is xatlas' gap in texels around each chart; bilinear spacing is on.
    """
    V, F, area = _check_mesh(V, F)
    padding, texel_size, texture_size = _check_sizes(padding, texel_size, texture_size,
                                                     max_texture_size)
    if existing_uv is not None:
        return _from_existing(V, F, area, existing_uv, texture_size, padding)
    if texel_size is not None:
        _check_texel_budget(float(area.sum()), texel_size, texture_size or max_texture_size)
    if texture_size is None:
        return _unwrap_free(V, F, area, padding, texel_size, max_texture_size)
    if texel_size is not None:
        return _unwrap_fixed(V, F, area, padding, texel_size, texture_size)
    return _unwrap_to_size(V, F, area, padding, texture_size)


def _check_sizes(padding, texel_size, texture_size, max_texture_size):
    """unwrap's padding (texels, int >= 2), texel size (m, float > 0 or None) and texture
    size (texels, int in MIN_TEXTURE..max_texture_size or None), checked."""
    padding = int(padding)
    if padding < 2:
        raise SurveyError(f"a padding of {padding} texels is too small.",
                          hint="Use a padding of at least 2 texels so that bilinear "
                               "filtering never mixes charts.")
    if texel_size is not None:
        texel_size = float(texel_size)
        if not (math.isfinite(texel_size) and texel_size > 0):
            raise SurveyError(f"the texel size {texel_size!r} is not a positive number of "
                              "metres.", hint="Pass e.g. --texel-size 0.02 (2 cm).")
    if texture_size is not None:
        texture_size = int(texture_size)
        if texture_size < MIN_TEXTURE or texture_size > max_texture_size:
            raise SurveyError(f"a texture size of {texture_size} is outside "
                              f"{MIN_TEXTURE}..{max_texture_size} texels.",
                              hint="Choose a texture size such as 2048, 4096 or 8192.")
    return padding, texel_size, texture_size


def _check_texel_budget(total: float, texel_size: float, limit: int) -> None:
    """Fails fast, before xatlas, when ``total`` m² at ``texel_size`` m per texel would need
    a texture far larger than ``limit`` texels a side."""
    side = math.sqrt(total / 0.5) / texel_size
    if side > 1.5 * limit:
        need = math.sqrt(total / 0.5) / limit
        raise SurveyError(
            f"a texel size of {texel_size:g} m on {total:.4g} m² of mesh needs a texture "
            f"of about {side:.0f} x {side:.0f} texels, more than {limit}.",
            hint=f"Use a larger --texel-size (at least about {need:.3g} m), or split the "
                 "mesh into tiles.")


def _unwrap_free(V, F, area, padding, texel_size, max_texture_size) -> Atlas:
    """unwrap without a texture size: xatlas chooses width and height (at ``texel_size``,
    or at its own estimate when None)."""
    tpu = 1.0 / texel_size if texel_size is not None else 0.0
    atl, faces, vmap, uvt, chart = _chart_pass(V, F, area, padding, tpu, 0)
    W, H = atl.width, atl.height
    if max(W, H) > max_texture_size:
        ts = texel_size or 1.0 / atl.texels_per_unit
        need = ts * max(W, H) / max_texture_size
        raise SurveyError(
            f"the atlas at {ts:g} m per texel is {W} x {H} texels, more than the "
            f"maximum of {max_texture_size}.",
            hint=f"Use a larger --texel-size (about {need * 1.05:.3g} m or more), a "
                 "--texture-size, or split the mesh into tiles.")
    ts = texel_size if texel_size is not None else 1.0 / float(atl.texels_per_unit)
    return _assemble(V, F, faces, vmap, uvt, chart, W, H, ts, padding)


def _unwrap_fixed(V, F, area, padding, texel_size, S) -> Atlas:
    """unwrap with both sizes: exactly S x S at ``texel_size``, or SurveyError."""
    atl, faces, vmap, uvt, chart = _chart_pass(V, F, area, padding, 1.0 / texel_size, S)
    if atl.atlas_count != 1 or (chart == -2).any() or max(atl.width, atl.height) > S:
        fill = float(atl.utilization) if atl.atlas_count == 1 else 0.7
        need = texel_size * math.sqrt(max(atl.atlas_count, 1) / max(fill, 0.3))
        raise SurveyError(
            f"the mesh does not fit into one {S} x {S} texture at {texel_size:g} m per "
            f"texel (xatlas needed {atl.atlas_count} such textures).",
            hint=f"Use a larger --texel-size (about {need:.3g} m), a larger "
                 "--texture-size, or leave one of them out.")
    return _assemble(V, F, faces, vmap, uvt, chart, S, S, texel_size, padding)


def _unwrap_to_size(V, F, area, padding, S) -> Atlas:
    """unwrap with a texture size only: the largest texel size whose atlas fits S x S.

    First charts and packing in one xatlas pass at the scale where the mesh area fills
    DIRECT_FILL of the texture; kept when it fits and xatlas used at least DIRECT_USED of
    the texture (many small charts, as on photogrammetry meshes, rarely pack denser: on
    the reference benchmark this takes 3.2 s for 5.7 mm texels, where charts at a coarse
    scale and a repack take 6.3 s for 5.9 mm). A few large charts pack denser: then charts
    once at a coarse scale, repacked at a searched scale."""
    total = float(area.sum())
    tpu_d = math.sqrt(DIRECT_FILL * (S - 2 * padding) ** 2 / total)
    atl, faces, vmap, uvt, chart = _chart_pass(V, F, area, padding, tpu_d, S)
    if (atl.atlas_count == 1 and not (chart == -2).any() and max(atl.width, atl.height) <= S
            and float(atl.utilization) >= DIRECT_USED):
        ts = _effective_texel_size(V[vmap], faces, uvt, area)
        return _assemble(V, F, faces, vmap, uvt, chart, S, S, ts or 1.0 / tpu_d, padding)
    tpu0 = math.sqrt(0.5 * min(S, 1024) ** 2 / total)
    atl, faces, vmap, uvt, chart = _chart_pass(V, F, area, padding, tpu0, 0)
    tpu1 = float(atl.texels_per_unit)
    uv_m = uvt / tpu1                         # chart coordinates in metres
    guess = tpu1 * (S - 2 * padding) / max(atl.width, atl.height)
    # Each xatlas repack of a large mesh takes seconds, so the search is short: the coarse
    # pass' packing scaled up wastes more space per chart than a packing at full
    # resolution (padding and chart outlines are rounded to coarse texels), so first try
    # 10 % above the scaled guess (it fits on photogrammetry-like meshes: one repack), then
    # the guess, then 8 % steps down while nothing fits.
    for tpu in [guess * 1.10] + [guess * 0.92 ** n for n in range(15)]:
        packed = _repack(uv_m, faces, chart, padding, tpu, S)
        if packed[0].atlas_count == 1 and max(packed[0].width, packed[0].height) <= S:
            break
    else:
        raise SurveyError(f"the charts of the mesh could not be packed into one {S} x {S} "
                          "texture.", hint="Use a larger --texture-size or a --texel-size.")
    patl, fi, vs = packed
    pfaces, pv, puv, pchart = _finish_repack(patl, fi, vs, len(F))
    # pv indexes the first pass' atlas vertices; unpacked (degenerate) faces keep theirs
    new_faces = pfaces.copy()
    bad = pfaces[:, 0] < 0
    vmap2 = vmap[pv]
    uv2 = puv
    if bad.any():
        old = np.unique(faces[bad])
        remap = np.full(len(vmap), -1, np.int64)
        remap[old] = len(vmap2) + np.arange(len(old))
        new_faces[bad] = remap[faces[bad]]
        vmap2 = np.concatenate([vmap2, vmap[old]])
        uv2 = np.concatenate([uv2, np.zeros((len(old), 2))])
    pchart[bad] = -1
    # xatlas' UV-mesh packer rounds each chart's scale a little (~0.5 %): report the
    # effective, area-weighted texel size rather than 1 / tpu
    ts = _effective_texel_size(V[vmap2], new_faces, uv2, area)
    return _assemble(V, F, new_faces, vmap2, uv2, pchart, S, S, ts or 1.0 / tpu, padding)


def _effective_texel_size(Vt, faces, uv_texels, area) -> float | None:
    """sqrt(3D area / UV area in texels) over the faces with UV area."""
    a2 = uv_areas(np.ascontiguousarray(uv_texels, dtype=np.float64),
                  np.ascontiguousarray(faces, dtype=np.int64))
    ok = a2 > 0
    if not ok.any():
        return None
    return math.sqrt(float(area[ok].sum()) / float(a2[ok].sum()))


def _assemble(V, F, faces, vmap, uv_texels, chart, W, H, texel_size, padding) -> Atlas:
    chart = np.where(chart < 0, -1, chart)
    # renumber charts 0..n-1 in order of first face
    used = chart >= 0
    if used.any():
        ids, first = np.unique(chart[used], return_index=True)
        order = np.argsort(first)
        lut = np.full(int(ids.max()) + 1, -1, np.int64)
        lut[ids[order]] = np.arange(len(ids))
        chart = np.where(used, lut[np.maximum(chart, 0)], -1)
    uv = uv_texels / np.array([W, H], dtype=np.float64)
    np.clip(uv, 0.0, 1.0, out=uv)
    return Atlas(width=int(W), height=int(H), texel_size=float(texel_size),
                 vertices=V[vmap], faces=faces, uv=uv, vertex_map=vmap.astype(np.int64),
                 chart=chart.astype(np.int64), padding=int(padding))


def _components(n_nodes: int, edges_a: np.ndarray, edges_b: np.ndarray) -> np.ndarray:
    """Connected-component labels (0..k-1) of a graph, by min-label hooking and pointer
    jumping (vectorised, no scipy)."""
    lab = np.arange(n_nodes, dtype=np.int64)
    a = edges_a.astype(np.int64)
    b = edges_b.astype(np.int64)
    while True:
        la, lb = lab[a], lab[b]
        diff = la != lb
        if not diff.any():
            break
        la, lb = la[diff], lb[diff]
        lo, hi = np.minimum(la, lb), np.maximum(la, lb)
        np.minimum.at(lab, hi, lo)
        while True:                           # pointer jumping to the roots
            nxt = lab[lab]
            if np.array_equal(nxt, lab):
                break
            lab = nxt
    _, out = np.unique(lab, return_inverse=True)
    return out.reshape(-1)


def _from_existing(V, F, area, existing_uv, texture_size, padding) -> Atlas:
    if texture_size is None:
        raise SurveyError("a texture size is needed to use the mesh's own UVs.",
                          hint="Pass --texture-size (e.g. 4096) with the existing UV map.")
    uv = np.asarray(existing_uv, dtype=np.float64)
    if uv.shape != (len(F), 3, 2):
        raise SurveyError(f"the existing UVs have shape {uv.shape}, expected "
                          f"({len(F)}, 3, 2): one (u, v) per face corner.",
                          hint="Export per-corner UVs (the mesh's UV map) with the mesh.")
    if not np.all(np.isfinite(uv)):
        raise SurveyError("the existing UVs contain NaN or infinite values.",
                          hint="Fix the UV map in Blender or unwrap again without "
                               "--keep-uv.")
    eps = 1e-6
    if uv.min() < -eps or uv.max() > 1 + eps:
        raise SurveyError(f"the existing UVs run from {uv.min():.4g} to {uv.max():.4g}, "
                          "outside the 0..1 square (tiled or UDIM UVs).",
                          hint="Pack the UV map into one 0..1 tile, or unwrap again.")
    uv = np.clip(uv, 0.0, 1.0)
    S = int(texture_size)
    # merge corners with the same vertex and the same UV
    key = np.concatenate([F.reshape(-1, 1).astype(np.float64), uv.reshape(-1, 2)], axis=1)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    faces = rank[inv].reshape(-1, 3)
    vmap = F.reshape(-1)[first[order]]
    uvv = uv.reshape(-1, 2)[first[order]]
    nodes = len(vmap)
    ea = np.concatenate([faces[:, 0], faces[:, 1]])
    eb = np.concatenate([faces[:, 1], faces[:, 2]])
    comp = _components(nodes, ea, eb)
    chart = comp[faces[:, 0]]
    t = uvv[faces] * (S, S)
    uv_area = 0.5 * np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                           - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))
    if uv_area.sum() <= 0:
        raise SurveyError("every face of the existing UV map has zero area.",
                          hint="Unwrap the mesh again without --keep-uv.")
    ts = _effective_texel_size(V[vmap], faces, uvv * S, area)
    return _assemble(V, F, faces, vmap, uvv * S, chart, S, S, ts, padding)


# ================================================================================ rasteriser

@dataclass
class TexelSurface:
    """The covered texels of an atlas (texel centre inside a face's UV triangle).

    ``bary`` is float32: for survey (UTM) coordinates interpolate relative to the face's
    first corner, ``V0 + b1 (V1 - V0) + b2 (V2 - V0)``, or simply use ``xyz`` (float64).
    """

    width: int
    height: int
    rows: np.ndarray       # (K,) int32
    cols: np.ndarray       # (K,) int32
    xyz: np.ndarray        # (K, 3) float64 world position of the texel centre
    texel_normal: np.ndarray | None   # (K, 3) float64, or None: from face_normals
    face: np.ndarray       # (K,) int64 face index (input order)
    bary: np.ndarray       # (K, 3) float32 barycentrics of the centre in that face
    area: float            # total mesh area, m²
    overlaps: int = 0      # texels claimed by more than one face (overlapping UVs), dropped
    extra: int = 0         # texels for faces without a texel centre (rasterize: at the end)
    face_normals: np.ndarray | None = None   # (F, 3) float64 per face index (rasterize)

    def __len__(self) -> int:
        return len(self.rows)

    def take(self, idx: np.ndarray, check: bool = True) -> "TexelSurface":
        """The same texels in another order (idx a permutation of range(K)), e.g.
        addon.texturing.projection.visit_order's; per-texel arrays are reindexed (in parallel), the
        rest shared. ``check=False`` skips the permutation test, for orders that are
        permutations by construction."""
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        if len(idx) != len(self) or (check and len(idx) and not np.array_equal(
                np.bincount(idx, minlength=len(self)), np.ones(len(self), np.int64))):
            raise ValueError("take() needs a permutation of the texels")

        def re(a):
            if a is None:
                return None
            src = np.ascontiguousarray(a)
            out = np.empty((len(idx),) + src.shape[1:], src.dtype)
            gather_rows(src.reshape(len(src), -1), idx, out.reshape(len(idx), -1))
            return out
        return TexelSurface(self.width, self.height, re(self.rows), re(self.cols),
                            re(self.xyz), re(self.texel_normal), re(self.face), re(self.bary),
                            self.area, self.overlaps, self.extra, self.face_normals)

    @property
    def normal(self) -> np.ndarray:
        """(K, 3) float64 unit geometric face normal (from the winding) of every texel. The
        rasteriser keeps one per face (``face_normals``, 3 x 8 bytes per texel less) and this
        gathers them: use normals_of for a few texels."""
        if self.texel_normal is not None:
            return self.texel_normal
        return self.face_normals[self.face]

    def normals_of(self, idx: np.ndarray) -> np.ndarray:
        """Unit normals (N, 3) float64 of texels idx."""
        if self.texel_normal is not None:
            return self.texel_normal[idx]
        return self.face_normals[self.face[idx]]

    @property
    def linear(self) -> np.ndarray:
        """Row-major texel index ``row * width + col`` (int64)."""
        return self.rows.astype(np.int64) * self.width + self.cols

    def image(self, values, fill=np.nan, dtype=np.float32) -> np.ndarray:
        """Scatter per-texel values (K,) or (K, C) into an (H, W[, C]) image (row 0 at the
        top, as written to EXR)."""
        values = np.asarray(values)
        shape = (self.height, self.width) + values.shape[1:]
        img = np.full(shape, fill, dtype=dtype)
        img[self.rows, self.cols] = values
        return img

    def covered(self) -> np.ndarray:
        m = np.zeros((self.height, self.width), bool)
        m[self.rows, self.cols] = True
        return m


def rasterize(atlas: Atlas, small_faces: bool = True,
              faces: np.ndarray | None = None) -> TexelSurface:
    """Every texel whose centre lies inside a face's UV triangle.

    ``faces`` (indices): only those faces (a tile of the atlas, see tile_faces); ``face``
    still holds indices into the whole mesh, ``area`` is the subset's. A texel claimed by
    faces of two tiles (only overlapping UVs) or an extra texel (below) taken by another
    tile's face is then not detected: the caller's last write wins.

    Exact and watertight: UVs are snapped to a 1/1024-texel fixed-point grid and tested with
    integer edge functions; a centre on a shared edge or vertex goes to exactly one face by the
    top-left rule (equivalent to moving the sample by (eps, eps²)). Work is done per (face,
    texel row): the covered column span comes from the three edge inequalities, so the cost is
    proportional to rows + covered texels. Barycentrics and positions come from the float64
    UVs and vertices. Where UVs overlap (folded meshes, a user's own UV map) a texel is kept
    for one of the faces only and counted in ``overlaps``. Texels come ordered by face.

    ``small_faces``: a face whose UV triangle contains no texel centre (a sliver, or a chart
    of one tiny face) would get no value at all, and bilinear filtering around it would read
    the gutter of nothing. Such a face gets the texel under its UV centroid when no other face
    has that texel; these ``extra`` texels are appended after the exact ones, with the face
    centroid as position (bary 1/3, 1/3, 1/3), so for them only the texel centre UV differs
    from the interpolated one.
    """
    if faces is not None:
        sub = np.asarray(faces, dtype=np.int64)
        part = Atlas(atlas.width, atlas.height, atlas.texel_size, atlas.vertices,
                     np.asarray(atlas.faces)[sub], atlas.uv, atlas.vertex_map,
                     np.asarray(atlas.chart)[sub], atlas.padding)
        s = rasterize(part, small_faces)
        s.face = sub[s.face]
        fn = np.zeros((len(atlas.faces), 3))
        fn[sub] = s.face_normals
        s.face_normals = fn
        return s
    W, H = int(atlas.width), int(atlas.height)
    Fc = np.asarray(atlas.faces, dtype=np.int64)
    uv = np.asarray(atlas.uv, dtype=np.float64)
    Vt = np.asarray(atlas.vertices, dtype=np.float64)

    rows, cols, xyz, face_normals, face, bary, mesh_area, overlaps, extra = rasterize_fast(
        W, H, Fc, uv, Vt, small_faces, per_texel_normals=False)
    return TexelSurface(W, H, rows, cols, xyz, None, face, bary, mesh_area, overlaps,
                        extra, face_normals)


def tile_faces(atlas: Atlas, rows: int) -> list[np.ndarray]:
    """Faces split into tiles by the texel row of their UV centroid (bands of ``rows``
    rows, top to bottom): each face belongs to exactly one tile, so every tile rasterises
    its faces completely (their texels may reach a few rows past the band)."""
    cy = face_centroids(np.asarray(atlas.uv)[:, 1], atlas.faces) * atlas.height
    band = np.clip((cy // max(int(rows), 1)).astype(np.int64), 0, None)
    order = np.argsort(band, kind="stable")
    cuts = np.searchsorted(band[order], np.arange(1, int(band.max()) + 2 if len(band) else 1))
    return [t for t in np.split(order, cuts[:-1]) if len(t)]


def chart_map(atlas: Atlas, surface: TexelSurface) -> np.ndarray:
    """(H, W) int64 chart id of every covered texel, -1 elsewhere."""
    img = np.full((surface.height, surface.width), -1, np.int64)
    img[surface.rows, surface.cols] = atlas.chart[surface.face]
    return img


# ==================================================================================== gutter

def gutter_fill(image: np.ndarray, covered: np.ndarray, chart_id: np.ndarray | None = None,
                iterations: int | None = None) -> np.ndarray:
    """Fill the gutter around charts so that bilinear filtering never reads NaN.

    ``image`` (H, W) or (H, W, C); ``covered`` bool (H, W). Returns a copy in which every
    uncovered texel within ``iterations`` texels (Chebyshev distance: that many 8-neighbour
    dilation steps; default 3 = the default padding 2 + 1, pass ``atlas.padding + 1``) of a
    covered texel takes the value of the nearest covered texel (exact Euclidean distance,
    ties: the first in row-major order; compiled, addon.texturing.raster.gutter_sources).
    Covered texels are unchanged bit for bit; texels further away keep their value (NaN).

    ``chart_id`` (H, W) ints, optional: where an uncovered texel has a chart id >= 0 it takes
    the value of the nearest covered texel *of that chart* (e.g. the chart whose bilinear
    footprint reaches it); uncovered texels with id < 0 take the nearest covered texel of
    any chart. The ids of covered texels give their charts. An owned texel with no covered
    texel of its chart within ``iterations`` keeps its value.
    """
    img = np.asarray(image)
    covered = np.ascontiguousarray(covered, dtype=bool)
    H, W = covered.shape
    if img.shape[:2] != (H, W):
        raise ValueError(f"image {img.shape} and covered {covered.shape} differ in size")
    r = 3 if iterations is None else int(iterations)
    if r <= 0 or not covered.any() or covered.all():
        return img.copy()
    if chart_id is None:
        cid = np.full((1, 1), -1, np.int32)
    else:
        cid = np.asarray(chart_id)
        if cid.shape != (H, W):
            raise ValueError(f"chart_id {cid.shape} and covered {covered.shape} differ in size")
        if cid.dtype not in (np.int32, np.int64):
            cid = cid.astype(np.int64)
        cid = np.ascontiguousarray(cid)
    src = np.empty((H, W), np.int32)
    gutter_sources(covered, cid, chart_id is not None, r, src)
    flat = np.ascontiguousarray(img).reshape(H * W, -1)
    out = np.empty_like(flat)
    gutter_apply(src.reshape(-1), flat, out)
    return out.reshape(img.shape)


# ==================================================================================== memory

#: Bytes per covered texel of a TexelSurface: rows, cols int32 (8), xyz, normal float64
#: (48), face int64 (8), bary float32 (12).
SURFACE_BYTES = 76
#: Bytes per covered texel and channel for projection and fusion: per-view temporaries of a
#: texel (pixel f64 x2, distance, cos, weight, sample, masks ~ 40) and the running fusion
#: sums and outputs (~ 20).
PROJECTION_BYTES = 60
#: Bytes per covered texel, channel and view held at once (median fusion stacks every view:
#: value and weight, float32).
VIEW_BYTES = 8
#: Bytes per texel of the whole texture and channel: the float32 output image.
IMAGE_BYTES = 4
#: Assumed share of covered texels (xatlas fills 60-85 % of its atlas).
COVERAGE = 0.8


def estimate_bytes(width: int, height: int, n_views: int = 1, channels: int = 1,
                   coverage: float = COVERAGE) -> int:
    """Estimated peak memory (bytes) of rasterising and projecting a width x height atlas:

        W·H · (coverage · (SURFACE_BYTES + channels · (PROJECTION_BYTES
                 + n_views · VIEW_BYTES)) + channels · IMAGE_BYTES)

    i.e. about 76 + 60 + 8 + 4 -> ~120 bytes per texel of the atlas at 80 % coverage, one
    channel and one view held at a time (weighted fusion); ``n_views`` is the number of views
    whose per-texel samples are held together (all of them for median fusion).
    """
    n = float(width) * float(height)
    per = coverage * (SURFACE_BYTES + channels * (PROJECTION_BYTES + n_views * VIEW_BYTES))
    return int(math.ceil(n * (per + channels * IMAGE_BYTES)))


#: Bytes per covered texel of one tile while it is rasterised and fused.
TILE_TEXEL_BYTES = 200
#: Bytes per atlas texel of the full-size images kept while tiles are fused: 7 float32
#: channels (28), covered + chart maps (5), the viewer channels Y, A (8), gutter fill (4).
FULL_IMAGE_BYTES = 45
#: Memory for one tile's texel arrays (and at most a quarter of what is available).
TILE_BUDGET = 3 << 30


def plan_tiles(width: int, height: int, n_views: int = 1, available: int | None = None,
               fraction: float = 0.8) -> int | None:
    """None when the atlas can be rasterised and fused whole (estimate_bytes fits), else the
    number of texel rows per tile (tile_faces) so that one tile's texels (TILE_TEXEL_BYTES
    each) fit ``TILE_BUDGET`` beside the full-size images. SurveyError (check_memory's) when
    even the full-size images do not fit."""
    if available is None:
        available = available_memory()
    if available is None or estimate_bytes(width, height, n_views=n_views) <= \
            fraction * available:
        return None
    full = float(width) * height * FULL_IMAGE_BYTES
    budget = min(TILE_BUDGET, 0.25 * available)
    if n_views > 1 or full + budget > fraction * available:
        # median fusion keeps every sample; or the images alone are too large
        check_memory(width, height, available, n_views=n_views, fraction=fraction)
    rows = int(budget / (float(width) * COVERAGE * TILE_TEXEL_BYTES))
    return max(16, min(rows, int(height)))


def available_memory() -> int | None:
    """Available memory in bytes: /proc/meminfo MemAvailable, else os.sysconf; None when
    unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        pass
    try:   # Windows
        class _MS(ctypes.Structure):
            _fields_ = [("dwLength", ctypes.c_ulong), ("dwMemoryLoad", ctypes.c_ulong),
                        ("ullTotalPhys", ctypes.c_ulonglong),
                        ("ullAvailPhys", ctypes.c_ulonglong),
                        ("ullTotalPageFile", ctypes.c_ulonglong),
                        ("ullAvailPageFile", ctypes.c_ulonglong),
                        ("ullTotalVirtual", ctypes.c_ulonglong),
                        ("ullAvailVirtual", ctypes.c_ulonglong),
                        ("sullAvailExtendedVirtual", ctypes.c_ulonglong)]
        ms = _MS()
        ms.dwLength = ctypes.sizeof(_MS)
        if ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(ms)):  # type: ignore
            return int(ms.ullAvailPhys)
    except Exception:
        pass
    return None


def check_memory(width: int, height: int, available: int | None = None, *,
                 n_views: int = 1, channels: int = 1, texel_size: float | None = None,
                 fraction: float = 0.8) -> None:
    """Raise SurveyError when ``estimate_bytes`` exceeds ``fraction`` (80 %) of the available
    memory (``available`` bytes, default ``available_memory()``; unknown -> no check)."""
    need = estimate_bytes(width, height, n_views=n_views, channels=channels)
    if available is None:
        available = available_memory()
        if available is None:
            return
    if need <= fraction * available:
        return
    gb = 1024.0 ** 3
    factor = need / (fraction * available)          # area reduction needed
    per_texel = need / (float(width) * float(height))
    side = int(math.sqrt(fraction * available / per_texel))
    side = max(MIN_TEXTURE, 1 << max(int(math.log2(max(side, 1))), 0))
    if texel_size:
        ts = f"--texel-size {texel_size * math.sqrt(factor) * 1.05:.3g} m or larger"
    else:
        ts = f"a --texel-size about {math.sqrt(factor) * 1.05:.2f} times larger"
    raise SurveyError(
        f"a {width} x {height} texture needs about {need / gb:.1f} GB of memory to project "
        f"(estimate: {per_texel:.0f} bytes per texel), but only {available / gb:.1f} GB is "
        f"available (the limit is {fraction:.0%} of it).",
        hint=f"Use {ts}, a smaller --texture-size ({side} fits), or split the mesh into "
             "tiles.")


# ======================================================================================= GSD

def gsd_pixel_indices(camera, samples: int) -> np.ndarray:
    """The pixels median_gsd samples, as row-major indices (row * W + col): an n x n grid
    (n = ceil(sqrt(samples))), the pixels that contain the centres of an n x n partition of
    the image, (n²,) int64."""
    n = max(1, int(math.ceil(math.sqrt(samples))))
    cols = np.minimum(np.floor((np.arange(n) + 0.5) / n * camera.width), camera.width - 1)
    rows = np.minimum(np.floor((np.arange(n) + 0.5) / n * camera.height), camera.height - 1)
    return (rows.astype(np.int64)[:, None] * camera.width
            + cols.astype(np.int64)[None, :]).ravel()


def gsd_pixels(camera, samples: int) -> np.ndarray:
    """The centres (col + 0.5, row + 0.5) of gsd_pixel_indices' pixels, (n², 2) float64."""
    q = gsd_pixel_indices(camera, samples)
    return np.stack([q % camera.width + 0.5, q // camera.width + 0.5], axis=1).astype(
        np.float64)


def median_gsd(network, V, F, samples_per_view: int = 64, caster=None) -> tuple[float, dict]:
    """Line-of-sight ground sampling distance of the survey, metres per pixel.

    Per view: the distance from the camera centre along the rays of a grid of pixel centres
    (``gsd_pixels``) to the first surface; gsd = that distance / fx (pixels); the view's
    value is the median over its hits. The result is the median over the views that hit the
    mesh. Where every view's lens can be rasterised the distances are the rasterised depth
    maps' at those pixels (addon.texturing.zbuffer.sample_depths: no ray-casting scene to build),
    else rays are cast (``caster``, an addon.raycast.RayCaster of (V, F), or a new one).
    Returns (median, {"per_view": {view.key: gsd}, "views_hitting_mesh": n}); views that
    see no part of the mesh are left out of ``per_view``. SurveyError when no view does.
    """
    if caster is None:
        V, F, _ = _check_mesh(V, F)
    views = list(network.views)
    if views and all(can_rasterise(v.camera) for v in views):
        # (V, F as given: addon.texturing.zbuffer caches the face clusters by these very arrays)
        dists = sample_depths(views, V, F, lambda cam: gsd_pixel_indices(cam, samples_per_view),
                              serial=True)
    else:
        caster = caster if caster is not None else RayCaster(V, F)
        dists = []
        for view in views:
            o, d = view.rays(gsd_pixels(view.camera, samples_per_view))
            ok = np.all(np.isfinite(d), axis=1)
            t = np.full(len(d), np.inf)
            if ok.any():
                t[ok] = caster.intersect(o[ok], d[ok])[0]
            dists.append(t)
    per_view = {}
    for view, tt in zip(views, dists):
        tt = tt[np.isfinite(tt)]
        if len(tt):
            per_view[view.key] = float(np.median(tt)) / float(view.camera.fx)
    if not per_view:
        raise SurveyError(
            f"no overlap between cameras and mesh: none of the {len(network.views)} views "
            "sees the mesh.", getattr(network, "source", None) or None,
            hint="Check that the mesh and the camera network are in the same coordinate "
                 "frame (same georeference, scale and axes; e.g. a mesh exported with Y up "
                 "or with a local offset).")
    med = float(np.median(list(per_view.values())))
    return med, {"per_view": per_view, "views_hitting_mesh": len(per_view)}
