"""Matching camera-network image names to radiometric TIFFs (and mask files)."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from addon.cameras.models import CameraModel
from addon.cameras.network import CameraNetwork, View
from addon.errors import SurveyError
from addon.images.files import ImageMatch, find_image, match_masks, match_radiometric
from helpers.env import dunr


def network(*names: str) -> CameraNetwork:
    cam = CameraModel("PINHOLE", 640, 512, np.array([800.0, 800.0, 320.0, 256.0]))
    return CameraNetwork([View(name=n, camera=cam, R=np.eye(3), t=np.zeros(3)) for n in names])


def touch(folder, *names: str) -> list[str]:
    out = []
    for n in names:
        p = os.path.join(str(folder), n)
        os.makedirs(os.path.dirname(p), exist_ok=True)
        with open(p, "wb") as fh:
            fh.write(b"II*\x00")
        out.append(p)
    return out


@pytest.mark.parametrize("tiff", ["DJI_0001_T.tiff", "DJI_0001_T_R.tiff", "dji_0001_t.TIF",
                                  "DJI_0001.tiff", "DJI_0001_T-radiometric.tif",
                                  "DJI_0001_T_radiometric.tiff"])
def test_usual_suffix_differences(tmp_path, tiff):
    (p,) = touch(tmp_path, tiff)
    m = match_radiometric(network("DJI_0001_T.JPG"), str(tmp_path))
    assert isinstance(m, ImageMatch)
    assert m.paths == {"DJI_0001_T.JPG": p} and m.missing == [] and m.unused == []
    assert m.ambiguous == {}


def test_radiometric_suffix_dunr_style(tmp_path):
    (p,) = touch(tmp_path, "22-18-41-880-radiometric.tiff")
    m = match_radiometric(network("22-18-41-880.jpg"), str(tmp_path))
    assert m.paths == {"22-18-41-880.jpg": p}


def test_view_name_carries_the_suffix(tmp_path):
    (p,) = touch(tmp_path, "IR_0001.tif")
    m = match_radiometric(network("IR_0001_R.jpg"), str(tmp_path))
    assert m.paths == {"IR_0001_R.jpg": p}


def test_exact_stem_preferred_over_suffix(tmp_path):
    exact, other = touch(tmp_path, "DJI_0001_T.tiff", "DJI_0001_T_R.tiff")
    m = match_radiometric(network("DJI_0001_T.JPG"), str(tmp_path))
    assert m.paths == {"DJI_0001_T.JPG": exact}
    assert m.unused == [other] and m.missing == [] and m.ambiguous == {}


def test_fewest_suffixes_win(tmp_path):
    # A_T.jpg and A.jpg both reach A_T_R.tiff, A_T with one suffix less: it gets it.
    (p,) = touch(tmp_path, "A_T_R.tiff")
    m = match_radiometric(network("A.jpg", "A_T.jpg"), str(tmp_path))
    assert m.paths == {"A_T.jpg": p} and m.missing == ["A.jpg"] and m.ambiguous == {}


def test_views_in_sub_folders_match_by_base_stem(tmp_path):
    a, b = touch(tmp_path, "IR_0001.tif", "IR_0002.tiff")
    m = match_radiometric(network("images/IR_0001.jpg", "images\\IR_0002.JPG"), str(tmp_path))
    assert m.paths == {"images/IR_0001.jpg": a, "images\\IR_0002.JPG": b}


def test_relative_path_resolves_colliding_stems(tmp_path):
    a, b = touch(tmp_path, "cam1/img0001.tif", "CAM2/img0001.TIFF")
    m = match_radiometric(network("cam1/img0001.jpg", "cam2/img0001.jpg"), str(tmp_path))
    assert m.paths == {"cam1/img0001.jpg": a, "cam2/img0001.jpg": b}
    assert m.missing == [] and m.unused == []


def test_two_views_never_share_a_file(tmp_path):
    (p,) = touch(tmp_path, "img0001.tif")
    m = match_radiometric(network("cam1/img0001.jpg", "cam2/img0001.jpg"), str(tmp_path))
    assert m.paths == {}
    assert m.missing == ["cam1/img0001.jpg", "cam2/img0001.jpg"]
    assert m.ambiguous == {"cam1/img0001.jpg": [p], "cam2/img0001.jpg": [p]}
    assert m.unused == [p]


def test_ambiguous_suffix_drop_is_not_guessed(tmp_path):
    # two views reduce to the same stem
    (p,) = touch(tmp_path, "X.tiff")
    m = match_radiometric(network("X_T.jpg", "X_IR.jpg"), str(tmp_path))
    assert m.paths == {} and m.missing == ["X_T.jpg", "X_IR.jpg"] and m.unused == [p]
    assert set(m.ambiguous) == {"X_T.jpg", "X_IR.jpg"}
    text = "\n".join(m.report())
    assert "ambiguous" in text and "X_T.jpg" in text and "X.tiff" in text


def test_ambiguous_files_are_not_guessed(tmp_path):
    t, ir = touch(tmp_path, "X_T.tiff", "X_IR.tiff")
    m = match_radiometric(network("X.jpg"), str(tmp_path))
    assert m.paths == {} and m.missing == ["X.jpg"]
    assert m.ambiguous == {"X.jpg": sorted([t, ir])}
    assert sorted(m.unused) == sorted([t, ir])
    a, b = touch(tmp_path / "two", "Y.tif", "y.tiff")
    m = match_radiometric(network("Y.jpg"), str(tmp_path / "two"))
    assert m.paths == {} and m.ambiguous == {"Y.jpg": [a, b]}


def test_only_suffix_free_stem_unique_matches(tmp_path):
    # DJI_0001 exists as a view: the _T view must not take DJI_0001.tiff
    (p,) = touch(tmp_path, "DJI_0001.tiff")
    m = match_radiometric(network("DJI_0001_T.JPG", "DJI_0001.JPG"), str(tmp_path))
    assert m.paths == {"DJI_0001.JPG": p} and m.missing == ["DJI_0001_T.JPG"]


def test_missing_and_unused_reported(tmp_path):
    a, extra = touch(tmp_path, "a.tif", "zzz.tiff")
    touch(tmp_path, "b.jpg", "notes.txt", "clahe/b.tif")  # not TIFFs / not in the folder
    m = match_radiometric(network("a.jpg", "b.jpg", "c.jpg"), str(tmp_path))
    assert m.paths == {"a.jpg": a}
    assert m.missing == ["b.jpg", "c.jpg"] and m.unused == [extra]
    lines = m.report()
    assert lines[0].startswith("1 images matched") and "2 without a file" in lines[0]
    assert "no file for image 'b.jpg'." in lines and "no camera uses zzz.tiff." in lines


def test_names_and_views_accepted(tmp_path):
    (p,) = touch(tmp_path, "a.tif")
    assert match_radiometric(["a.jpg"], str(tmp_path)).paths == {"a.jpg": p}
    assert match_radiometric(network("a.jpg").views, str(tmp_path)).paths == {"a.jpg": p}
    assert match_radiometric(["a.jpg"], str(tmp_path), exts=("tiff",)).paths == {}


def test_missing_folder_is_an_error(tmp_path):
    with pytest.raises(SurveyError, match="does not exist") as e:
        match_radiometric(network("a.jpg"), str(tmp_path / "nope"))
    assert e.value.path == str(tmp_path / "nope")


def test_mask_files(tmp_path):
    a, b = touch(tmp_path, "DJI_0001_T_mask.png", "DJI_0002_T.png")
    m = match_masks(network("DJI_0001_T.JPG", "DJI_0002_T.JPG", "DJI_0003_T.JPG"), str(tmp_path))
    assert m.paths == {"DJI_0001_T.JPG": a, "DJI_0002_T.JPG": b}
    assert m.missing == ["DJI_0003_T.JPG"]


def test_find_image_still_works(tmp_path):
    (p,) = touch(tmp_path, "IR_0001.TIF")
    assert find_image(str(tmp_path), "images/ir_0001.jpg") == p
    assert find_image(str(tmp_path), "other.jpg") is None


def test_dunr_survey_matches_every_tiff():
    tir = dunr("tir")
    with open(dunr("DUNR-ImgCoords-TIR.xml"), encoding="utf-8") as fh:
        labels = re.findall(r'<camera id="\d+" sensor_id="0"[^>]*label="([^"]+)"', fh.read())
    assert len(labels) == 45
    # as Metashape names them (the file stems) ...
    m = match_radiometric(network(*labels), tir)
    assert len(m.paths) == 45 and m.missing == [] and m.unused == []
    # ... and as a survey of JPEG copies without the suffix would
    jpgs = [lab.replace("-radiometric", "") + ".jpg" for lab in labels]
    m = match_radiometric(network(*jpgs), tir)
    assert len(m.paths) == 45 and m.missing == [] and m.unused == []
    assert m.paths["22-18-41-880.jpg"] == os.path.join(tir, "22-18-41-880-radiometric.tiff")


@pytest.mark.parametrize("name", ["../secret/secret.png", "a/../../secret/secret.png",
                                  "..\\secret\\secret.png", "/abs/secret.png", "C:/secret.png",
                                  "\\\\server\\share\\secret.png"])
def test_find_image_never_leaves_the_folder(tmp_path, name):
    """A name that points outside the image folder finds nothing there, even when the file
    it names exists (outside) and a file of the same base name exists (inside)."""
    images = tmp_path / "images"
    touch(tmp_path, "secret/secret.png", "images/secret.png", "images/other.png")
    assert os.path.isfile(tmp_path / "secret" / "secret.png")
    assert find_image(str(images), name) is None
    assert find_image(str(images), "secret.png") == str(images / "secret.png")


@pytest.mark.parametrize("name", ["../x.png", "sub/../../x.png", "/x.png", "D:\\x.png", ""])
def test_a_network_refuses_names_outside_the_image_folder(name):
    """The last guard, whatever reader made the views: CameraNetwork itself refuses."""
    with pytest.raises(SurveyError, match="outside the image folder"):
        network("ok.png", name)
    assert [v.name for v in network("ok.png", "sub/dir/x.png").views] == ["ok.png",
                                                                         "sub/dir/x.png"]
