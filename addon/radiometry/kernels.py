"""Compiled per-pixel passes of addon.radiometry.rasters (numba). No bpy.

Each does in one pass what a few numpy expressions did, with the same float64 operations in
the same order (no fastmath: ``raw * scale + offset`` is two roundings, as numpy's), so the
temperatures and counts are the same bits: reading 200 images of 640 x 512 spent ~1 s in
numpy's temporaries.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..compute.cache import disk_cache


@njit(nogil=True, error_model="numpy")
def usable(flat, has_nodata, nodata, out):
    """The pixels of ``flat`` (1-D, any real dtype) as float64 that are finite and not the
    nodata value (NaN nodata: not NaN), in order, into out[:n]; returns n."""
    nan_nodata = math.isnan(nodata)
    n = 0
    for i in range(flat.shape[0]):
        v = np.float64(flat[i])
        if not math.isfinite(v):
            continue
        if has_nodata and not nan_nodata and v == nodata:
            continue
        out[n] = v
        n += 1
    return n


@njit(nogil=True, error_model="numpy")
def to_celsius_masked(raw, rule, keep, use, out, counts):
    """out (float32, raw's shape) = raw * scale + offset (°C, computed in float64; ``rule`` =
    (scale, offset)), NaN where a pixel must not be used; counts[r] += the pixels whose first
    reason is r, in the order of addon.radiometry.rasters.MASK_REASONS: nodata (raw ==
    nodata, or NaN for a NaN nodata), not finite (raw or the temperature), below ``lo``,
    above ``hi`` (°C), not ``use`` (the mask file, True = use). ``keep`` = (has_nodata,
    nodata, has_lo, lo, has_hi, hi, has_mask): each test applies only where its flag is
    set. Returns (number of usable pixels, the lowest and highest of their float32
    temperatures)."""
    scale, offset = rule
    has_nodata, nodata, has_lo, lo, has_hi, hi, has_mask = keep
    nan_nodata = math.isnan(nodata)
    n_ok = 0
    t_lo = np.float32(np.inf)
    t_hi = np.float32(-np.inf)
    fr = raw.reshape(-1)
    fo = out.reshape(-1)
    fu = use.reshape(-1)
    for i in range(fr.shape[0]):
        r = np.float64(fr[i])
        c = r * scale + offset
        reason = -1
        if has_nodata and (math.isnan(r) if nan_nodata else r == nodata):
            reason = 0
        elif not (math.isfinite(r) and math.isfinite(c)):
            reason = 1
        elif has_lo and c < lo:
            reason = 2
        elif has_hi and c > hi:
            reason = 3
        elif has_mask and not fu[i]:
            reason = 4
        if reason >= 0:
            counts[reason] += 1
            fo[i] = np.nan
        else:
            t = np.float32(c)
            fo[i] = t
            n_ok += 1
            t_lo = min(t_lo, t)
            t_hi = max(t_hi, t)
    return n_ok, t_lo, t_hi


disk_cache(usable)
disk_cache(to_celsius_masked)
