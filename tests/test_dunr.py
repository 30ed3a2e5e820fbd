"""The real Thermitage DUNR survey (tests/helpers/env.py says where it is looked for): a facade
plane fitted to the control points, textured from the 45 Workswell TIFFs, as they come (the
WIRIS rule, °C = raw * 0.025 - 100) and with a user-given linear scale, which overrides it.

What is checked is the geometry and the pipeline on real data: coverage of the facade, every
image read with the rule (recorded per image) or the user's interpretation, a plausible
night-time temperature range.
"""

from __future__ import annotations

import numpy as np

from addon.texturing.job import TexturingOptions, run
from helpers.env import dunr
from helpers.meshes import dunr_facade


def _facade():
    net, V, F, (w, h), _ = dunr_facade()
    return net, V, F, w, h


def test_facade_textured_from_the_tiffs_as_they_come():
    """No scale given: the WIRIS rule, recorded per image with its evidence."""
    net, V, F, w, h = _facade()
    res = run(net, V, F, dunr("tir"), TexturingOptions(texel_size=0.03))
    assert len(res.view_keys) == 45
    for e in res.report["images"].values():
        assert e["units"] == "workswell-wiris" and e["units_source"] == "camera rule"
        assert e["units_rule"]["formula"] == "°C = raw × 0.025 − 100"
        assert e["units_rule"]["uncertainty_K"] == 1.0
    cov = res.report["coverage"]
    assert cov["fraction"] > 0.8, cov
    # a red-brick facade on an October night (the fitted plane runs past the walls: sky
    # pixels at -25 °C fall on it too)
    assert -30 < cov["temperature_min_C"] < 0 < cov["temperature_max_C"] < 15, cov
    assert -8 < np.nanmedian(res.channels["T"]) < 5


def test_facade_textured_from_the_45_radiometric_tiffs():
    net, V, F, w, h = _facade()
    res = run(net, V, F, dunr("tir"),
              TexturingOptions(scale=0.01, offset=-36.0, texel_size=0.03))
    cov = res.report["coverage"]
    assert len(res.view_keys) == 45
    assert all(e["units"] == "linear" and e["units_source"] == "user"
               for e in res.report["images"].values())
    assert cov["fraction"] > 0.8, cov
    assert abs(cov["area_m2"] - w * h) < 1e-6 * w * h  # the facade rectangle
    assert -20 < cov["temperature_min_C"] < cov["temperature_max_C"] < 30
    assert cov["mean_views_per_texel"] > 5
