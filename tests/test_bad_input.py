"""Bad and hostile input by class, across the readers: every case is one SurveyError that
names the file (and the line where there is one) and the fix, never another exception.

Classes: text files in another encoding or not files at all; sizes no camera makes;
structures of the wrong shape (ROI JSON); duplicate ids; XML entity tricks; region face
ids and materials the mesh does not have."""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from addon.cameras.colmap import read_colmap
from addon.cameras.control import read_control
from addon.cameras.metashape import read_metashape
from addon.cameras.models import MAX_IMAGE_SIDE, CameraModel
from addon.cameras.rig import read_rig, read_times_csv
from addon.errors import SurveyError
from addon.inputs import read_text
from addon.inspection.tasks import check_rois, load_material_map, load_rois
from addon.inspection.validation import read_observations
from helpers.synthetic import ring_network, write_colmap


def _refused(fn, path, line=None, words=""):
    with pytest.raises(SurveyError) as e:
        fn(str(path))
    assert e.value.path == str(path), e.value
    if line is not None:
        assert e.value.line == line, e.value
    assert words in str(e.value)
    assert e.value.hint, "every refusal says what to do"
    return e.value


# ------------------------------------------------------------------ text files

TEXT_READERS = [
    (read_control, "id,x,y,z\nP1,1,2,3\nP\xe9,4,5,6\n"),
    (read_observations, "Point ID,T_obs (degC)\nP1,10\nP\xe9,11\n"),
    (read_times_csv, "name,time\nimg1,1.0\nimg\xe9,2.0\n"),
    (load_material_map, "material,emissivity\nBrick,0.93\nCr\xe9pi,0.9\n"),
    (load_rois, '{"regions": [\n{"name": "a", "faces": [0]},\n{"name": "caf\xe9", '
                '"faces": [1]}]}'),
    (read_rig, '{"lever_arm_m": [0, 0, 0],\n"note": "\xe9"}'),
]


@pytest.mark.parametrize("reader, text", TEXT_READERS, ids=lambda x: getattr(x, "__name__", ""))
def test_a_text_file_in_latin_1_names_the_file_and_line(tmp_path, reader, text):
    p = tmp_path / "in.txt"
    p.write_bytes(text.encode("latin-1"))
    e = _refused(reader, p, None, "is not UTF-8 text (byte 0xe9")
    assert e.line == text[:text.index("\xe9")].count("\n") + 1


@pytest.mark.parametrize("reader, text", TEXT_READERS, ids=lambda x: getattr(x, "__name__", ""))
def test_a_folder_or_a_missing_file_is_refused_by_name(tmp_path, reader, text):
    _refused(reader, tmp_path / "missing.csv", None, "does not exist")
    (tmp_path / "folder.csv").mkdir()
    _refused(reader, tmp_path / "folder.csv", None, "folder")


def test_a_byte_order_mark_is_not_part_of_the_text(tmp_path):
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbfid,x,y,z\nP1,1,2,3\n")
    assert read_text(p, "the file") == "id,x,y,z\nP1,1,2,3\n"
    assert list(read_control(str(p))) == ["P1"]


# ------------------------------------------------------------------ sizes

@pytest.mark.parametrize("width", [1 << 40, MAX_IMAGE_SIDE + 1, 1 << 31])
def test_a_camera_size_no_camera_makes_is_refused_before_any_allocation(tmp_path, width):
    net = ring_network(CameraModel("PINHOLE", 640, 512, [500.0, 500.0, 320.0, 256.0]), n=4)
    d = write_colmap(net, str(tmp_path / "m"), binary=True)
    p = os.path.join(d, "cameras.bin")
    b = bytearray(open(p, "rb").read())
    struct.pack_into("<Q", b, 16, width)            # camera 1: id, model, width, height
    open(p, "wb").write(b)
    with pytest.raises(SurveyError) as e:
        read_colmap(d)
    assert e.value.path == p and f"image width {width}, more than any camera makes" in str(
        e.value)


# ------------------------------------------------------------------ Metashape XML

XML = '''<?xml version="1.0" encoding="UTF-8"?>
<document version="1.2.0"><chunk label="c" enabled="true"><sensors next_id="1">
<sensor id="0" label="s0" type="frame"><resolution width="SW" height="512"/>
<calibration type="frame" class="adjusted">CALRES<f>FOCAL</f><cx>0</cx><cy>0</cy></calibration>
</sensor></sensors><cameras><camera id="0" sensor_id="0" label="img0"><transform>
1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</transform></camera></cameras></chunk></document>'''


def _xml(sensor_w="640", cal_res="", focal="773.7", head=None):
    text = XML.replace("SW", sensor_w).replace("CALRES", cal_res).replace("FOCAL", focal)
    return text if head is None else text.replace(text.splitlines()[0], head)


@pytest.mark.parametrize("text, line, words", [
    (_xml(sensor_w="abc"), 3, "sensor 0's image resolution is not two whole numbers"),
    (_xml(sensor_w="6.5e2"), 3, "not two whole numbers"),
    (_xml(cal_res='<resolution width="640" height="x"/>'), 4, "calibration's image resolution"),
    (_xml(sensor_w="1000000000000"), 4, "more than any camera makes"),
    (_xml(focal="773.7&x;"), 4, "undefined entity"),
    (_xml(focal="773.7&x;", head='<?xml version="1.0"?><!DOCTYPE d [<!ENTITY x "5">]>'), 1,
     "DOCTYPE"),
    (_xml(head='<?xml version="1.0"?><!DOCTYPE d [<!ENTITY a "aaaaaaaaaa">'
               '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>'), 1, "DOCTYPE"),
])
def test_metashape_numbers_are_what_they_say(tmp_path, text, line, words):
    p = tmp_path / "cams.xml"
    p.write_text(text)
    _refused(read_metashape, p, line, words)


def test_metashape_plain_values_still_read(tmp_path):
    p = tmp_path / "cams.xml"
    p.write_text(_xml())
    cam = read_metashape(str(p)).views[0].camera
    assert (cam.width, cam.height) == (640, 512) and cam.params[0] == 773.7


# ------------------------------------------------------------------ duplicates

def test_duplicate_control_point_ids_are_refused_with_both_lines(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("id,x,y,z\nP1,1,2,3\nP2,4,5,6\nP1,7,8,9\n")
    _refused(read_control, p, 4, "'P1' appears twice (lines 2 and 4)")
    p.write_text("P1,1,2,3\n P1 ,4,5,6\n")                   # no header, spaces around
    _refused(read_control, p, 2, "appears twice")
    p.write_text("id,x,y,z\n,1,2,3\n")
    _refused(read_control, p, 2, "no point id")


def test_duplicate_observation_ids_are_refused(tmp_path):
    p = tmp_path / "o.csv"
    p.write_text("Point ID,T_obs (degC)\nP1,10\nP1,11\n")
    _refused(read_observations, p, 3, "appears twice")


# ------------------------------------------------------------------ regions of interest

@pytest.mark.parametrize("doc, words", [
    ({"regions": [5]}, "region 1 is 5, not an object"),
    ({"regions": {"name": "a"}}, "must be a list"),
    ({"regions": [{"faces": [1]}]}, "needs a name"),
    ({"regions": [{"name": "a"}]}, "exactly one of faces, material or range"),
    ({"regions": [{"name": "a", "faces": [1], "material": "B"}]}, "not faces, material"),
    ({"regions": [{"name": "a", "faces": []}]}, "list of face indices"),
    ({"regions": [{"name": "a", "faces": [1, -2]}]}, "list of face indices"),
    ({"regions": [{"name": "a", "faces": [1.5]}]}, "list of face indices"),
    ({"regions": [{"name": "a", "faces": "0-9"}]}, "list of face indices"),
    ({"regions": [{"name": "a", "material": 3}]}, "material's name"),
    ({"regions": [{"name": "a", "range": [30, 10], "seed": [0, 0, 0]}]}, "low < high"),
    ({"regions": [{"name": "a", "range": [10, "x"], "seed": [0, 0, 0]}]}, "low < high"),
    ({"regions": [{"name": "a", "range": [10, 20]}]}, "no seed point"),
    ({"regions": [{"name": "a", "range": [10, 20], "seed": [0, 0]}]}, "seed must be"),
    ({"regions": [{"name": "a", "faces": [0]}], "above": 25}, '"above" must be a list'),
    ({"regions": [{"name": "a", "faces": [0]}], "below": [10, None]}, '"below" must be'),
])
def test_regions_of_the_wrong_shape_are_refused(tmp_path, doc, words):
    p = tmp_path / "rois.json"
    p.write_text(json.dumps(doc))
    _refused(load_rois, p, None, words)


def test_regions_the_mesh_cannot_have_are_refused_before_the_job(tmp_path):
    p = tmp_path / "rois.json"
    p.write_text(json.dumps({"regions": [{"name": "ok", "faces": [0, 9]},
                                         {"name": "far", "faces": [3, 10]}]}))
    spec = load_rois(str(p))
    with pytest.raises(SurveyError, match=r"region 2 \('far'\) lists face 10, but the mesh "
                                          r"has 10 faces \(0 to 9\)"):
        check_rois(spec, 10, None, str(p))
    check_rois(spec, 11, None, str(p))
    p.write_text(json.dumps({"regions": [{"name": "m", "material": "Glass"}]}))
    spec = load_rois(str(p))
    with pytest.raises(SurveyError, match="The mesh's materials: Brick, Render"):
        check_rois(spec, 3, ["Brick", "Render", "Brick"], str(p))
    with pytest.raises(SurveyError, match="The mesh has no materials"):
        check_rois(spec, 3, None, str(p))
    check_rois(spec, 3, ["Glass", None, "Brick"], str(p))


# ------------------------------------------------------------------ counts and ids

def _bundle(d, n_cam=3, f=500.0, header=None, n_pts=2):
    d.mkdir(exist_ok=True)
    lines = ["# Bundle file v0.3", header or f"{n_cam} {n_pts}"]
    for i in range(n_cam):
        lines += [f"{f} 0.01 -0.001", "1 0 0", "0 1 0", "0 0 1", f"{-i} 0 -5"]
    lines += ["0.1 0.2 0.3", "255 0 10", "2 0 5 1.5 -2.5 1 7 3.25 4.0",
              "-0.1 0 0.5", "1 2 3", "0"][:3 * n_pts]
    (d / "bundle.out").write_text("\n".join(lines) + "\n")
    (d / "list.txt").write_text("".join(f"img_{i}.png\n" for i in range(n_cam)))
    return d / "bundle.out"


@pytest.mark.parametrize("kw, words", [
    (dict(f=0.0), "none of the 3 cameras was reconstructed (all have f = 0)"),
    (dict(header="4 2"), "line 2 promises 4 cameras, but the file holds 3"),
    (dict(header="5 2"), "line 2 promises 5 cameras, but the file holds 3"),
])
def test_bundler_counts_that_do_not_fit_are_named_on_line_2(tmp_path, kw, words):
    from addon.cameras.bundler import read_bundler

    b = _bundle(tmp_path / "s", **kw)
    with pytest.raises(SurveyError) as e:
        read_bundler(str(b), image_size=(640, 512))
    assert e.value.path == str(b) and e.value.line == 2 and words in str(e.value)


def test_duplicate_colmap_image_ids_name_both_images(tmp_path):
    net = ring_network(CameraModel("PINHOLE", 640, 512, [500.0, 500.0, 320.0, 256.0]), n=4)
    d = write_colmap(net, str(tmp_path / "t"), binary=False)
    p = os.path.join(d, "images.txt")
    lines = open(p).read().split("\n")
    data = [i for i, ln in enumerate(lines) if ln and not ln.startswith("#")]
    k = next(i for i in data if lines[i].endswith(net.views[2].name))
    lines[k] = "1 " + lines[k].split(" ", 1)[1]                   # the third image: id 1
    open(p, "w").write("\n".join(lines))
    with pytest.raises(SurveyError) as e:
        read_colmap(d)
    assert e.value.path == p and e.value.line == k + 1
    assert "the image id 1 appears twice" in str(e.value)
    assert net.views[0].name in str(e.value) and net.views[2].name in str(e.value)


# ------------------------------------------------------------------ image headers

def test_an_image_header_claiming_a_huge_size_is_never_decoded(tmp_path):
    """100000 x 60000 claimed by a 2 x 2 file: the camera background and the radiometric
    reader refuse from the header (decoding it would ask for 11 GiB)."""
    from addon.cameras.preview import camera_preview
    from addon.radiometry.rasters import read_radiometric
    from helpers.tiff import tiff_claiming

    p = tiff_claiming(tmp_path / "huge.tif", 100000, 60000)
    cam = CameraModel("PINHOLE", 640, 512, [500.0, 500.0, 320.0, 256.0])
    with pytest.raises(SurveyError, match="is 100000 x 60000 pixels, its camera expects 640"):
        camera_preview(p, cam)
    big = CameraModel("PINHOLE", 100000, 60000, [5e4, 5e4, 5e4, 3e4])
    with pytest.raises(SurveyError, match="claims 100000 x 60000 pixels"):
        camera_preview(p, big)
    with pytest.raises(SurveyError, match="is 100000 x 60000 pixels but its camera is 640"):
        read_radiometric(p, units="centikelvin", expected_size=(640, 512))
    with pytest.raises(SurveyError, match="claims 60000 x 100000 pixels"):
        read_radiometric(p, units="centikelvin")
    ok = tiff_claiming(tmp_path / "ok.tif", 2, 2)
    assert read_radiometric(ok, units="centikelvin", expected_size=(2, 2)).celsius.shape == (2, 2)


# ------------------------------------------------------------------ mesh files

def _ply_ascii(verts, faces):
    head = ["ply", "format ascii 1.0", f"element vertex {len(verts)}", "property float x",
            "property float y", "property float z", f"element face {len(faces)}",
            "property list uchar int vertex_indices", "end_header"]
    return "\n".join(head + [" ".join(map(str, v)) for v in verts]
                     + [" ".join(map(str, [len(f), *f])) for f in faces]) + "\n"


def _ply_binary(path, V, F, order="<", count="u1", quads=False):
    head = (f"ply\nformat binary_{'little' if order == '<' else 'big'}_endian 1.0\n"
            f"element vertex {len(V)}\nproperty double x\nproperty double y\n"
            f"property double z\nelement face {len(F)}\nproperty list "
            f"{'uchar' if count == 'u1' else 'int'} int vertex_indices\nend_header\n")
    body = np.asarray(V, order + "f8").tobytes()
    for f in F:
        body += np.array([len(f)], order + count).tobytes() + np.asarray(f, order + "i4").tobytes()
    path.write_bytes(head.encode() + body)
    return str(path)


GOOD_V = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)]
GOOD_F = [(0, 1, 2), (1, 3, 2)]


@pytest.mark.parametrize("verts, faces, line, words", [
    ([(0, 0, 0), (1, 0, "nan"), (0, 1, 0), (1, 1, 0)], GOOD_F, 11, "vertex 1 has a non-finite"),
    ([(0, 0, 0), (1, 0, 0), ("inf", 1, 0), (1, 1, 0)], GOOD_F, 12, "vertex 2 has a non-finite"),
    (GOOD_V, [(0, 1, 2), (1, 4, 2)], 15, "face 1 names vertex 4, but the file has 4 vertices"),
    (GOOD_V, [(0, -1, 2), (1, 3, 2)], 14, "face 0 names vertex -1"),
])
def test_ascii_ply_with_what_blender_would_silently_change(tmp_path, verts, faces, line,
                                                            words):
    from addon.formats.mesh_files import check_mesh_file

    p = tmp_path / "m.ply"
    p.write_text(_ply_ascii(verts, faces))
    _refused(check_mesh_file, p, line, words)


@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("count", ["u1", "i4"])
def test_binary_ply_checked_fast_and_one_face_at_a_time(tmp_path, order, count):
    from addon.formats.mesh_files import check_mesh_file

    V = np.array(GOOD_V, float)
    check_mesh_file(_ply_binary(tmp_path / "ok.ply", V, GOOD_F, order, count))
    check_mesh_file(_ply_binary(tmp_path / "mixed.ply", V, [(0, 1, 3, 2), (0, 1, 2)], order,
                                count))
    bad = V.copy()
    bad[3, 2] = np.nan
    _refused(check_mesh_file, _ply_binary(tmp_path / "nan.ply", bad, GOOD_F, order, count),
             None, "vertex 3 has a non-finite coordinate")
    _refused(check_mesh_file, _ply_binary(tmp_path / "far.ply", V, [(0, 1, 2), (1, 9, 2)],
                                          order, count), None, "face 1 names vertex 9")
    _refused(check_mesh_file, _ply_binary(tmp_path / "far2.ply", V, [(0, 1, 2, 3), (7, 1, 2)],
                                          order, count), None, "face 1 names vertex 7")
    short = tmp_path / "short.ply"
    short.write_bytes(open(_ply_binary(tmp_path / "x.ply", V, GOOD_F, order, count),
                           "rb").read()[:-30])
    _refused(check_mesh_file, short, None, "truncated")


@pytest.mark.parametrize("text, line, words", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 nan\nf 1 2 3\n", 3, "vertex 3 is not three finite numbers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1\nf 1 2 3\n", 3, "not three finite numbers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", 4, "names vertex 4, but only 3"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/2 0/3\n", 4, "names vertex 0"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", 4, "names vertex -4"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf a b c\n", 4, "no vertex number"),
])
def test_obj_with_what_blender_would_silently_change(tmp_path, text, line, words):
    from addon.formats.mesh_files import check_mesh_file

    p = tmp_path / "m.obj"
    p.write_text(text)
    _refused(check_mesh_file, p, line, words)
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1/1 2//1 -1\n")
    check_mesh_file(str(p))
