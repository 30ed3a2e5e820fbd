"""Every numeric option against its physical range (addon.limits), through the options
object both front ends build (addon.pipeline.JobOptions.check)."""

from __future__ import annotations

import math

import pytest

from addon import limits
from addon.errors import SurveyError
from addon.pipeline import Correction, Deliverables, Display, JobOptions
from addon.texturing.job import TexturingOptions
from addon.texturing.projection import ProjectionParams


def _texturing(**kw):
    params = {k: kw.pop(k) for k in ("max_angle", "max_views") if k in kw}
    return JobOptions(texturing=TexturingOptions(params=ProjectionParams(**params), **kw))


def _correction(**kw):
    return JobOptions(correction=Correction(**{"reflected_C": 20.0, "emissivity": 0.9, **kw}))


BAD = [
    (_texturing(max_angle=120.0), "max_angle"), (_texturing(max_angle=0.0), "max_angle"),
    (_texturing(max_angle=90.0), "max_angle"), (_texturing(max_angle=math.nan), "max_angle"),
    (_texturing(max_views=-1), "max_views"), (_texturing(max_views=2.5), "max_views"),
    (_texturing(texel_size=0.0), "texel_size"), (_texturing(texel_size=-0.01), "texel_size"),
    (_texturing(texel_size=math.inf), "texel_size"), (_texturing(texture_size=8), "texture_size"),
    (_texturing(texture_size=40000), "texture_size"),
    (_texturing(scale=math.nan, offset=0.0), "scale"),
    (_texturing(scale=0.01, offset=math.inf), "offset"),
    (_texturing(valid_range=(-300.0, 50.0)), "valid_min"),
    (_texturing(valid_range=(50.0, -20.0)), "valid_min"),
    (_correction(emissivity=0.0), "emissivity"), (_correction(emissivity=-0.5), "emissivity"),
    (_correction(emissivity=2.0), "emissivity"), (_correction(emissivity=math.nan), "emissivity"),
    (_correction(image_emissivity=0.0), "image_emissivity"),
    (_correction(reflected_C=-280.0), "reflected_C"),
    (_correction(image_reflected_C=math.nan), "image_reflected_C"),
    (_correction(humidity_percent=140.0, atmosphere_C=10.0), "humidity_percent"),
    (_correction(humidity_percent=50.0, atmosphere_C=250.0), "atmosphere_C"),
    (JobOptions(display=Display(range=(30.0, 10.0))), "range_min"),
    (JobOptions(display=Display(range=(math.nan, 10.0))), "range_min"),
    (JobOptions(deliverables=Deliverables(ortho=True, ortho_pixel_mm=0.0)), "ortho_pixel_mm"),
    (JobOptions(deliverables=Deliverables(ortho=True, ortho_depth=-1.0)), "ortho_depth"),
    (JobOptions(deliverables=Deliverables(points="", points_max_distance=0.0)),
     "points_max_distance"),
]


@pytest.mark.parametrize("options, key", BAD)
def test_values_outside_their_range_are_refused_by_name(options, key):
    """The message names the option as the front end calls it and states the range."""
    names = {key: f"--{key}-as-the-user-knows-it"}
    with pytest.raises(SurveyError) as e:
        options.check(names)
    assert names[key] in str(e.value)


def test_the_messages_state_the_allowed_range():
    with pytest.raises(SurveyError, match=r"emissivity must be \(0, 1\], not 0"):
        _correction(emissivity=0).check()
    with pytest.raises(SurveyError, match=r"must be \(0, 90\) degrees, not 120"):
        _texturing(max_angle=120).check()
    with pytest.raises(SurveyError, match=r"\(30\) must be below .* \(10\)"):
        JobOptions(display=Display(range=(30.0, 10.0))).check()
    with pytest.raises(SurveyError, match="material 'glass': a material's emissivity"):
        _correction(materials={"brick": 0.93, "glass": 1.4}).check()


@pytest.mark.parametrize("options", [
    JobOptions(), _texturing(max_angle=89.9, max_views=0, texel_size=0.005, texture_size=16),
    _texturing(scale=0.01, offset=-273.15, valid_range=(-40.0, 120.0)),
    _correction(emissivity=1.0, image_emissivity=0.95, reflected_C=-40.0,
                humidity_percent=0.0, atmosphere_C=-30.0),
    _correction(materials={"brick": 0.93}, emissivity=None),
    JobOptions(display=Display(range=(-10.0, 35.5))),
    JobOptions(deliverables=Deliverables(ortho=True, ortho_pixel_mm=2.0, ortho_depth=0.0)),
])
def test_values_inside_their_range_pass(options):
    options.check()


def test_every_limit_has_words_and_a_consistent_interval():
    for key, lim in limits.LIMITS.items():
        assert lim.words and not lim.words.endswith("."), key
        if lim.lo is not None and lim.hi is not None:
            assert lim.lo < lim.hi, key
        assert limits.check(key, lim.lo if lim.lo is not None and not lim.lo_open
                            else (lim.hi if lim.hi is not None and not lim.hi_open else 1.0)
                            ) is not None, key
