"""LMS111 beam layout, per-ray timing and scan geometry (docs/models.md §1, paper Eq. 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidar_pitch_device.config import HeadConfig, LidarConfig
from lidar_pitch_env.lidar import LidarModel


@pytest.mark.parametrize(("resolution", "beams", "period"), [(0.5, 541, 0.02), (0.25, 1081, 0.04)])
def test_modes(resolution, beams, period):
    lidar = LidarModel(LidarConfig(resolution_deg=resolution), HeadConfig())
    assert lidar.num_beams == beams
    assert lidar.scan_period_s == pytest.approx(period)
    assert math.degrees(lidar.beam_angles_rad[0]) == pytest.approx(-135.0)
    assert math.degrees(lidar.beam_angles_rad[-1]) == pytest.approx(135.0)
    # the field is swept in 0.75 T
    assert lidar.fire_offsets_s[-1] == pytest.approx(0.75 * period)


def test_bad_resolution_is_rejected():
    with pytest.raises(ValueError, match="resolution_deg"):
        LidarConfig(resolution_deg=1.0)


def test_steps_partition_the_rays():
    lidar = LidarModel(LidarConfig(), HeadConfig())
    seen = []
    for k in range(10):
        scans, beams, times = lidar.rays_between(k * 0.05, (k + 1) * 0.05)
        assert np.all((times >= k * 0.05 - 1e-12) & (times < (k + 1) * 0.05 + 1e-12))
        assert np.all(np.diff(times) >= 0)
        seen += list(zip(scans.tolist(), beams.tolist()))
    assert len(seen) == len(set(seen))  # no ray twice
    # every ray of the complete scans 0..24 (0.5 s at 50 Hz) fired exactly once
    assert {(s, b) for s, b in seen if s < 25} == {(s, b) for s in range(25) for b in range(541)}


def test_each_ray_has_its_own_time():
    lidar = LidarModel(LidarConfig(), HeadConfig())
    scans, beams, times = lidar.rays_between(0.0, 0.02)
    assert len(np.unique(times)) == len(times) == 541
    assert times[1] - times[0] == pytest.approx(0.75 * 0.02 / 540)


def test_geometry_eq1():
    head = HeadConfig(pivot_height_m=0.6)
    lidar = LidarModel(LidarConfig(), head)
    beams = np.array([270, 270, 540, 0])  # straight ahead, ahead, +135, -135
    pitch = np.radians([0.0, 10.0, 10.0, -5.0])
    d = lidar.directions(beams, pitch)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.allclose(d[0], [1, 0, 0])
    assert np.allclose(d[1], [math.cos(math.radians(10)), 0, math.sin(math.radians(10))])
    a = math.radians(135)
    assert np.allclose(d[2], [math.cos(a) * math.cos(pitch[2]), math.sin(a), math.cos(a) * math.sin(pitch[2])])
    pts = lidar.assemble(beams, np.full(4, 5.0), pitch)
    # x = d cos a cos t, y = d sin a, z = h_p + d cos a sin t
    assert np.allclose(pts[1], [5 * math.cos(pitch[1]), 0.0, 0.6 + 5 * math.sin(pitch[1])])


def test_lever_arm_rotates_with_the_head():
    head = HeadConfig(lidar_offset_m=(0.0, 0.0, 0.1))
    lidar = LidarModel(LidarConfig(), head)
    o = lidar.origins(np.radians([0.0, 90.0 - 1e-9]))
    assert np.allclose(o[0], [0, 0, head.pivot_height_m + 0.1])
    assert np.allclose(o[1], [-0.1, 0, head.pivot_height_m], atol=1e-9)
