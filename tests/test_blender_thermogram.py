"""Thermograms in Blender, through the installed extension: Open Thermogram on a survey camera
of the projected synthetic survey, spot, box, ellipse and line measurements placed by the
operators at explicit pixel positions (readouts equal the engine's on the same file), their
link to the model (T_3D beside T_2D, the analytic field), undo of a placement, the list kept
through save and reload, the CSV export, a 3D measurement point found in the images, the
Image Editor panel and overlay geometry (no screen in background mode)."""

from __future__ import annotations

import csv
import importlib
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from addon.display.palettes import colorize_ex
from addon.inspection import measurements as ms
from addon.radiometry.rasters import read_radiometric
from helpers.blender_scene import import_survey
from helpers.recording_layout import FakePanel
from helpers.synthetic_thermal import smooth_points, write_survey

pytestmark = pytest.mark.blender

PKG = "bl_ext.user_default.thermal3d"


@pytest.fixture(scope="module")
def small_survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("thermogram")
    return write_survey(str(out), n_views=10, width=192, height=160, supersample=2, seed=1,
                        ground=False)


def _spot_pixel(survey, view_index):
    """A smooth surface point that view ``view_index`` sees (validation's test), its pixel
    there and the point: ((u, v), xyz)."""
    net = survey["network"]
    view = net.views[view_index]
    for _pid, (p, _side) in smooth_points(n_per_side=6, seed=2).items():
        px, depth = view.project(p[None])
        u, v = px[0]
        if not (np.isfinite(u) and 10 < u < view.camera.width - 10
                and 10 < v < view.camera.height - 10 and depth[0] > 0):
            continue
        d = view.center - p
        if d @ np.array(_normal(p)) / np.linalg.norm(d) < 0.5:
            continue
        return (float(u), float(v)), p
    raise AssertionError("test setup: no smooth point seen square on")


def _normal(p):
    for k, lim in ((0, 6.0), (1, 4.0), (2, 6.0)):
        if abs(abs(p[k]) - lim) < 1e-9:
            n = [0.0, 0.0, 0.0]
            n[k] = math.copysign(1.0, p[k])
            return n
    return [0.0, 0.0, 1.0]


def test_thermogram_measurements_link_undo_reload_and_csv(blank, small_survey, tmp_path):
    bpy = blank
    tg = importlib.import_module(PKG + ".operators.thermogram_scene")
    _mesh, survey = import_survey(bpy, small_survey)
    assert bpy.ops.thermal3d.project(survey=survey, image_dir=small_survey["colmap_celsius"],
                                     output_dir=str(tmp_path / "out")) == {"FINISHED"}
    net = small_survey["network"]
    k = 0
    (u, v), p = _spot_pixel(small_survey, k)
    f32 = _f32
    u, v = f32(u), f32(v)          # an operator's float property holds a float32
    view = net.views[k]
    cam = bpy.data.objects[view.key]
    bpy.context.view_layer.objects.active = cam
    assert bpy.ops.thermal3d.open_thermogram() == {"FINISHED"}
    rec = cam.thermal3d_thermogram
    # the temperatures are the projection's TIFF, read as it was, kept exactly
    src = json.load(open(tmp_path / "out" / "report.json"))["images"][view.key]["file"]
    assert rec.source == src
    T = read_radiometric(src).celsius
    assert rec.image.colorspace_settings.name == "Non-Color" and rec.image.is_float
    assert rec.image.packed_file is not None and rec.display.packed_file is not None
    got = tg.temperatures(cam)
    f = np.isfinite(T)
    assert np.array_equal(np.isfinite(got), f)
    assert np.array_equal(got[f].view(np.uint32), T[f].view(np.uint32))
    # the shown image: colorize_ex with the Display settings' palette and range
    s = bpy.context.scene.thermal3d_display
    assert (rec.range_min, rec.range_max) == pytest.approx((s.range_min, s.range_max))
    px = np.empty(rec.display.size[0] * rec.display.size[1] * 4, np.float32)
    rec.display.pixels.foreach_get(px)
    shown = np.round(px.reshape(T.shape[0], T.shape[1], 4)[::-1, :, :3] * 255).astype(np.uint8)
    ref = colorize_ex(T, rec.range_min, rec.range_max, s.palette, s.reverse)
    assert np.abs(shown.astype(int) - ref).max() <= 1
    hc = ms.hot_cold(T)
    assert tuple(rec.hot) == pytest.approx((hc["hot"]["u"], hc["hot"]["v"], hc["hot"]["T"]))

    # a spot and a box with explicit coordinates: the engine's readouts
    assert bpy.ops.thermal3d.thermogram_add(camera=cam.name, kind="SPOT", u0=u, v0=v) == \
        {"FINISHED"}
    box = tuple(map(f32, (u - 6.3, v - 4.2, u + 5.1, v + 3.7)))
    assert bpy.ops.thermal3d.thermogram_add(camera=cam.name, kind="BOX", u0=box[0],
                                            v0=box[1], u1=box[2], v1=box[3]) == {"FINISHED"}
    line = tuple(map(f32, (u - 20.0, v, u + 20.0, v + 5.0)))
    assert bpy.ops.thermal3d.thermogram_add(camera=cam.name, kind="LINE", u0=line[0],
                                            v0=line[1], u1=line[2], v1=line[3]) == {"FINISHED"}
    spot, bx, li = rec.measurements
    assert [m.name for m in rec.measurements] == ["Sp1", "Bx1", "Li1"] and rec.index == 2
    want = ms.measure(T, ms.Measurement("spot", u, v))
    assert tg.readout_of(spot)["T"] == want["T"]
    assert spot.T == pytest.approx(want["T"], abs=1e-5)
    want = ms.measure(T, ms.Measurement("box", *box))
    r = tg.readout_of(bx)
    for key in ("n", "n_nan", "min", "max", "mean", "std", "median"):
        assert r[key] == want[key], key
    assert r["hot"]["u"] == want["hot"]["u"] and r["cold"]["T"] == want["cold"]["T"]
    assert bx.mean == pytest.approx(want["mean"], abs=1e-5)
    prof = tg.profile_of(li)
    wp = ms.line_profile(T, *line)
    np.testing.assert_array_equal(prof["T"], wp["T"])
    # the spot's link: the surface point it sees, T_3D beside T_2D, both the field
    link = tg.link_of(spot)
    assert link["status"] == "ok" and link["first_surface"] and link["seen"]
    assert np.linalg.norm(np.array(link["xyz"]) - p) < 1e-3
    truth = float(small_survey["scene"].temperature(p[None])[0])
    assert link["T_2D"] == want_spot(T, u, v)
    assert abs(link["T_2D"] - truth) < 0.05 and abs(link["T_3D"] - truth) < 0.05
    assert link["n_views"] >= 1 and 0 <= link["angle_deg"] < 60
    assert link["distance_m"] == pytest.approx(np.linalg.norm(view.center - p), abs=1e-3)
    bl = tg.link_of(bx)                                  # a box links by its centre
    assert (bl["u"], bl["v"]) == pytest.approx(ms.anchor(ms.Measurement("box", *box)))

    # a placement is one undo step
    bpy.ops.ed.undo_push(message="before the ellipse")
    assert bpy.ops.thermal3d.thermogram_add("EXEC_DEFAULT", True, camera=cam.name,
                                            kind="ELLIPSE", u0=box[0], v0=box[1], u1=box[2],
                                            v1=box[3]) == {"FINISHED"}
    assert len(bpy.data.objects[view.key].thermal3d_thermogram.measurements) == 4
    bpy.ops.ed.undo()
    cam = bpy.data.objects[view.key]
    rec = cam.thermal3d_thermogram
    assert [m.name for m in rec.measurements] == ["Sp1", "Bx1", "Li1"]
    bpy.ops.ed.redo()
    cam = bpy.data.objects[view.key]
    rec = cam.thermal3d_thermogram
    assert [m.name for m in rec.measurements] == ["Sp1", "Bx1", "Li1", "El1"]
    assert bpy.ops.thermal3d.thermogram_remove(camera=cam.name, index=3) == {"FINISHED"}
    assert len(rec.measurements) == 3

    # CSV: one row per measurement, the readouts and the link
    path = tmp_path / "m.csv"
    assert bpy.ops.thermal3d.thermogram_export(filepath=str(path)) == {"FINISHED"}
    rows = list(csv.DictReader(open(path, newline="")))
    assert [r["name"] for r in rows] == ["Sp1", "Bx1", "Li1"]
    assert rows[0]["camera"] == cam.name and rows[0]["image"] == view.name
    assert float(rows[0]["T_C"]) == pytest.approx(want_spot(T, u, v), abs=1e-6)
    assert float(rows[0]["T_3D_C"]) == pytest.approx(link["T_3D"], abs=1e-6)
    assert float(rows[1]["mean_C"]) == pytest.approx(want["mean"], abs=1e-6)
    assert int(rows[1]["n_pixels"]) == want["n"]
    prows = list(csv.DictReader(open(tmp_path / "m_profiles.csv", newline="")))
    assert len(prows) == len(wp["T"]) and prows[0]["name"] == "Li1"
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.thermal3d.thermogram_export(filepath=str(path))

    # a 3D measurement point, found in the images; its marker on this thermogram
    thermal = next(o for o in bpy.data.objects if o.name.endswith(" thermal"))
    bpy.context.view_layer.objects.active = thermal
    assert bpy.ops.thermal3d.measure_point(location=tuple(p)) == {"FINISHED"}
    point = next(o for o in bpy.data.objects if "thermal3d_probe" in o)
    bpy.context.view_layer.objects.active = point
    assert bpy.ops.thermal3d.point_in_images() == {"FINISHED"}
    sight = tg.sightings_of(point)
    mine = next(e for e in sight["views"] if e["camera"] == cam.name)
    X = np.array(point.matrix_world.translation)
    assert np.abs(view.project(X[None])[0][0] - (mine["u"], mine["v"])).max() < 0.01
    assert abs(mine["T"] - truth) < 0.05 and len(sight["views"]) >= 2
    spec = tg.overlay_spec(bpy.context.scene, cam)
    kinds = [s_["kind"] for s_ in spec["shapes"]]
    assert kinds.count("point") == 1 and {"spot", "box", "line", "hot", "cold"} <= set(kinds)
    assert spec["profile"] is not None                  # the active measurement is the line

    # the Image Editor's panel, drawn against a recording layout
    ctx = SimpleNamespace(space_data=SimpleNamespace(type="IMAGE_EDITOR", image=rec.display),
                          scene=bpy.context.scene, active_object=cam)
    assert bpy.types.THERMAL3D_PT_thermogram.poll(ctx)
    panel = FakePanel()
    bpy.types.THERMAL3D_PT_thermogram.draw(panel, ctx)
    ops = panel.layout.operators()
    assert ops.count("thermal3d.thermogram_place") == 4
    assert "thermal3d.thermogram_export" in ops and "thermal3d.thermogram_remove" in ops
    rec.index = 0
    panel = FakePanel()
    bpy.types.THERMAL3D_PT_thermogram.draw(panel, ctx)
    assert any(t.startswith("T_2D ") and "T_3D " in t for t in panel.layout.labels())
    panel = FakePanel()
    bpy.types.THERMAL3D_PT_point_images.draw(panel, SimpleNamespace(
        active_object=point, scene=bpy.context.scene))
    assert any(t.startswith(f"{cam.name}: (") for t in panel.layout.labels())
    header = FakePanel()
    importlib.import_module(PKG + ".panels.thermogram").draw_header(header, ctx)
    assert header.layout.operators().count("thermal3d.thermogram_place") == 4
    # X / Delete over an Image Editor remove the shown thermogram's measurement only
    remove = bpy.types.THERMAL3D_OT_thermogram_remove
    assert remove.poll(ctx)
    other = SimpleNamespace(space_data=SimpleNamespace(type="IMAGE_EDITOR", image=None),
                            scene=bpy.context.scene, active_object=cam)
    assert not remove.poll(other)
    # the modal placement's mouse -> pixel mapping (window coordinates, View2D)
    op = importlib.import_module(PKG + ".operators.thermogram")
    region = SimpleNamespace(type="WINDOW", x=20, y=10, width=400, height=300, view2d=(
        SimpleNamespace(region_to_view=lambda x, y: (x / 400, y / 300))))
    area = SimpleNamespace(regions=[SimpleNamespace(type="HEADER"), region])
    got = op.mouse_pixel(area, SimpleNamespace(mouse_x=120, mouse_y=160), 192, 160)
    assert got == pytest.approx((100 / 400 * 192, (1 - 150 / 300) * 160))
    assert op.mouse_pixel(area, SimpleNamespace(mouse_x=5, mouse_y=160), 192, 160) is None
    ov = importlib.import_module(PKG + ".panels.thermogram_overlay")
    assert ov._handle is None                           # background: no draw handler
    reg = ov.region_spec(bpy.context.scene, cam, lambda x, y: (100 * x, 50 * y))
    sp = next(s_ for s_ in reg["shapes"] if s_["kind"] == "spot")
    assert sp["region"][0] == pytest.approx((100 * u / view.camera.width,
                                             50 * (1 - v / view.camera.height)))

    # save and reload: the list, the readouts and the exact temperatures stay
    blend = tmp_path / "t.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    cam = bpy.data.objects[view.key]
    rec = cam.thermal3d_thermogram
    assert [m.name for m in rec.measurements] == ["Sp1", "Bx1", "Li1"]
    assert tg.readout_of(rec.measurements[1]) == tg.readout_of(rec.measurements[1])
    assert tg.readout_of(rec.measurements[1])["mean"] == want["mean"]
    assert tg.measurement_of(rec.measurements[1]).u0 == box[0]      # full precision
    got = tg.temperatures(cam)
    assert np.array_equal(got[f].view(np.uint32), T[f].view(np.uint32))
    assert tg.link_of(rec.measurements[0])["T_3D"] == link["T_3D"]
    # opening it again keeps the measurements and computes their readouts again
    assert bpy.ops.thermal3d.open_thermogram(camera=cam.name) == {"FINISHED"}
    assert len(rec.measurements) == 3 and rec.measurements[1].n == want["n"]


def _f32(x) -> float:
    return float(np.float32(x))


def want_spot(T, u, v):
    return ms.measure(T, ms.Measurement("spot", u, v))["T"]


def test_open_thermogram_refuses_what_it_cannot_find(blank, small_survey):
    """A camera imported without its images, no projection: nothing to read, said so."""
    bpy = blank
    bpy.ops.thermal3d.import_colmap(directory=small_survey["sparse"], import_points=False)
    cam = bpy.data.objects[small_survey["network"].views[0].key]
    with pytest.raises(RuntimeError, match="no radiometric image of"):
        bpy.ops.thermal3d.open_thermogram(camera=cam.name)
    with pytest.raises(RuntimeError, match="has no thermogram open"):
        bpy.ops.thermal3d.thermogram_add(camera=cam.name, kind="SPOT", u0=3, v0=3)
    # the image folder given at import: found through the camera's background
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.thermal3d.import_colmap(directory=small_survey["sparse"], import_points=False,
                                    image_dir=small_survey["colmap_ck"])
    cam = bpy.data.objects[small_survey["network"].views[0].key]
    assert bpy.ops.thermal3d.open_thermogram(camera=cam.name, range_mode="IMAGE") == \
        {"FINISHED"}
    rec = cam.thermal3d_thermogram
    assert rec.source.endswith(".tiff") and "colmap" in rec.source and "centikelvin" in \
        rec.units
    # no mesh in the survey: measurements have no link, but their readouts
    assert bpy.ops.thermal3d.thermogram_add(camera=cam.name, kind="BOX", u0=10, v0=10,
                                            u1=40, v1=30) == {"FINISHED"}
    item = rec.measurements[0]
    assert item.link_json == "" and item.n > 0
