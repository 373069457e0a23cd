"""The ``sweep`` action's mapping, both ways: ``[-1, 1]^3`` <-> (range low, range high, speed).

The environment decodes with :func:`decode_sweep`; policies that think in degrees encode with
:func:`encode_sweep`. One mapping, so the two can never disagree.
"""

from __future__ import annotations

import math

import numpy as np

from lidar_pitch_device.config import SweepLimits

MIN_SPAN_DEG = 0.5  # ends closer than this are widened about their middle: the head dithers there


def decode_sweep(action: np.ndarray, limits: SweepLimits) -> tuple[float, float, float]:
    """(low_rad, high_rad, speed_rad_s) of a clipped action.

    The two ends are sorted; ends closer than ``MIN_SPAN_DEG`` are widened to it about their
    middle, so "hold at this angle" is a tiny sweep there.
    """
    lo_deg, hi_deg = limits.pitch_range_deg
    a0 = lo_deg + (float(action[0]) + 1.0) * 0.5 * (hi_deg - lo_deg)
    a1 = lo_deg + (float(action[1]) + 1.0) * 0.5 * (hi_deg - lo_deg)
    low, high = min(a0, a1), max(a0, a1)
    if high - low < MIN_SPAN_DEG:
        mid = 0.5 * (low + high)
        low, high = mid - 0.5 * MIN_SPAN_DEG, mid + 0.5 * MIN_SPAN_DEG
    v_lo, v_hi = limits.speed_deg_s
    speed = v_lo + (float(action[2]) + 1.0) * 0.5 * (v_hi - v_lo)
    return math.radians(low), math.radians(high), math.radians(speed)


def encode_sweep(low_deg: float, high_deg: float, speed_deg_s: float, limits: SweepLimits) -> np.ndarray:
    """The action (float32, clipped to [-1, 1]) that commands a range and speed in degrees."""
    lo_deg, hi_deg = limits.pitch_range_deg
    v_lo, v_hi = limits.speed_deg_s
    a = np.array(
        [
            2.0 * (low_deg - lo_deg) / (hi_deg - lo_deg) - 1.0,
            2.0 * (high_deg - lo_deg) / (hi_deg - lo_deg) - 1.0,
            2.0 * (speed_deg_s - v_lo) / (v_hi - v_lo) - 1.0,
        ]
    )
    return np.clip(a, -1.0, 1.0).astype(np.float32)
