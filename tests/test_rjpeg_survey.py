"""A survey of FLIR radiometric JPEGs projected as they come: the synthetic survey's images
turned into R-JPEGs (raw counts through the Planck model with each pixel's true distance
through humid air), matched to the cameras by name, converted with the file's constants and
with the mesh's camera-to-surface distance per pixel for the air path instead of the one
object distance typed into the camera."""

from __future__ import annotations

import glob
import os

import numpy as np
import pytest
import tifffile

from addon.radiometry import rjpeg
from addon.raycast import RayCaster
from addon.texturing.job import TexturingOptions, run
from addon.texturing.projection import depth_map
from helpers.rjpeg_files import build_fff, build_jpeg
from helpers.synthetic_thermal import write_survey

pytestmark = pytest.mark.engine

#: SC660 Planck constants (Thermimage's), a camera set to 1 m, humid air much colder than the
#: wall, so that the air path matters.
PARAMS = rjpeg.FlirParameters(
    planck_r1=21106.77, planck_b=1501.0, planck_f=1.0, planck_o=-7340.0,
    planck_r2=0.012545258, emissivity=1.0, object_distance_m=1.0, reflected_C=20.0,
    atmosphere_C=-5.0, window_C=20.0, window_transmission=1.0, humidity_percent=95.0,
    alpha1=0.006569, alpha2=0.01262, beta1=-0.002276, beta2=-0.00667, x=1.9)


@pytest.fixture(scope="module")
def rjpeg_survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("rjpeg_survey")
    s = write_survey(str(out), n_views=10, width=160, height=128, supersample=2, seed=7,
                     ground=False)
    scene = s["scene"]
    caster = RayCaster(scene.vertices, scene.faces)
    folder = out / "rjpeg"
    folder.mkdir()
    for view in s["network"].views:
        stem = os.path.splitext(os.path.basename(view.name))[0]
        (tif,) = glob.glob(os.path.join(s["colmap_celsius"], stem + ".tif*"))
        T = tifffile.imread(tif).astype(np.float64)
        D = depth_map(view, caster)
        dist = np.where(np.isfinite(D), D, PARAMS.object_distance_m)
        raw = np.clip(np.round(rjpeg.celsius_to_raw(T, PARAMS, distance_m=dist)), 0, 65535)
        fff = build_fff(raw.astype(np.uint16), PARAMS)
        (folder / (stem + ".jpg")).write_bytes(build_jpeg(fff, size=(160, 128)))
    return s, str(folder)


def test_rjpeg_survey_projects_with_the_model_distances(rjpeg_survey):
    s, folder = rjpeg_survey
    scene = s["scene"]
    net = s["network"]
    res = run(net, scene.vertices, scene.faces, folder, TexturingOptions(texel_size=0.05))
    assert len(res.view_keys) == 10
    for e in res.report["images"].values():
        assert e["units"] == "flir-rjpeg" and e["file"].endswith(".jpg")
        assert e["units_parameters"]["relative_humidity_percent"] == pytest.approx(95.0)
        air = e["air_path"]
        assert air["source"] == "model" and air["file_object_distance_m"] == 1.0
        assert 3.0 < air["model_median_m"] < 60.0 and air["pixels_from_model"] > 1000
    # the air path through the model: the texture of the °C TIFFs the R-JPEGs were made
    # from, to the raw counts' rounding (0.01-0.02 K per count here)
    tiff = run(net, scene.vertices, scene.faces, s["colmap_celsius"],
               TexturingOptions(texel_size=0.05))
    diff = res.fusion.T - tiff.fusion.T
    ok = np.isfinite(diff)
    assert ok.mean() > 0.9
    assert abs(np.median(diff[ok])) < 0.01 and np.percentile(np.abs(diff[ok]), 99) < 0.05
    truth = scene.temperature(res.surface.xyz)
    err = res.fusion.T - truth
    assert abs(np.median(err[ok])) < 0.05
    # the one object distance (1 m) instead: the cold humid air is not taken out
    flat = run(net, scene.vertices, scene.faces, folder,
               TexturingOptions(texel_size=0.05, model_distance=False))
    err1 = flat.fusion.T - truth
    assert np.median(err1[ok]) < -0.15, np.median(err1[ok])   # -0.21 K: 10-20 m of air
    assert all("air_path" not in e for e in flat.report["images"].values())
