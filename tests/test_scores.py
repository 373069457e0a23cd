"""Sweep segmentation and the scores' bookkeeping."""

from __future__ import annotations

import math

import numpy as np

from lidar_pitch_env.scores import ScanScorer


def scorer(max_sweep_s: float = 6.0) -> ScanScorer:
    return ScanScorer([], np.array([0.0, 0.0, 0.6]), (0.5, 20.0), math.radians(135), (-0.8, 1.0),
                      hysteresis_rad=3 * 2 * math.pi / 4096, max_sweep_s=max_sweep_s)


def segment(pitch: np.ndarray, fast: bool, chunk: int = 50, max_sweep_s: float = 6.0):
    s = scorer(max_sweep_s)
    s._fast = fast
    t = np.arange(1, len(pitch) + 1) * 1e-3
    out = []
    for a in range(0, len(pitch), chunk):
        out += [(r.start_s, r.end_s) for r in s.add_pitch(t[a:a + chunk], pitch[a:a + chunk])]
    return out


def test_a_triangle_wave_gives_one_sweep_per_pass():
    t = np.arange(1, 10001) * 1e-3
    tri = 0.3 * (2 * np.abs(((t / 2.0) % 1.0) - 0.5) * 2 - 1)  # period 2 s: reversals every 1 s
    q = 2 * math.pi / 4096
    sweeps = segment(np.round(tri / q) * q, fast=False)
    ends = [round(e, 2) for _, e in sweeps]
    assert ends[:4] == [1.0, 2.0, 3.0, 4.0]


def test_whole_step_and_sample_by_sample_segmentation_agree():
    rng = np.random.default_rng(0)
    q = 2 * math.pi / 4096
    for _ in range(5):
        speed = np.repeat(rng.uniform(-1, 1, 40), 500)  # random pieces of constant speed
        pitch = np.clip(np.cumsum(speed) * 1e-3, -0.7, 0.9) + rng.normal(0, 2e-4, len(speed))
        pitch = np.round(pitch / q) * q
        assert segment(pitch, fast=True) == segment(pitch, fast=False)
        assert segment(pitch, fast=True, chunk=37, max_sweep_s=2.0) == segment(pitch, fast=False, chunk=37,
                                                                                max_sweep_s=2.0)


def test_a_head_that_never_reverses_still_ends_sweeps():
    sweeps = segment(np.zeros(15000), fast=True, max_sweep_s=6.0)
    assert len(sweeps) == 2
    assert np.allclose([e for _, e in sweeps], [6.0, 12.0], atol=3e-3)
