"""The one latency timer of the project's measurements (detector, SDSN, training steps)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

from lidar_pitch_device import validate as v


def time_calls(fn: Callable[[int], object], repeats: int, warmup: int = 5) -> dict[str, float]:
    """Wall time of ``fn(i)`` for ``i = 0 .. repeats - 1`` after ``warmup`` untimed calls (ms).

    Returns ``{"median", "p90", "calls"}``. ``fn`` gets the call's index, so a caller can cycle
    through inputs (frame ``i % len(frames)``).
    """
    v.require(isinstance(repeats, int) and repeats >= 1, "repeats", f"must be an integer >= 1, got {repeats!r}")
    for i in range(warmup):
        fn(i)
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        fn(i)
        times.append((time.perf_counter() - t0) * 1e3)
    times.sort()
    return {"median": float(statistics.median(times)), "p90": times[int(0.9 * (len(times) - 1))], "calls": repeats}
