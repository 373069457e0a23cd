"""The motor, gear backlash, gravity load, end stops and encoder of the pitching head."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidar_pitch_device.config import DeviceConfig, HeadConfig, MotorConfig
from lidar_pitch_env.device import PitchDevice

H = 0.001


@pytest.fixture
def device():
    d = PitchDevice(DeviceConfig(), H)
    d.reset(np.random.default_rng(0), 0.0)
    yield d
    d.close()


def run(d: PitchDevice, volts: float, seconds: float) -> None:
    for _ in range(int(round(seconds / H))):
        d.step(volts)


def test_inertia_is_the_heads_real_inertia(device):
    head = device.config.head
    sx, _, sz = head.size_m
    x, _, z = head.com_offset_m
    expected = head.mass_kg * (sx**2 + sz**2) / 12 + head.mass_kg * (x**2 + z**2)
    assert device.inertia_kg_m2 == pytest.approx(expected, rel=1e-6)


def test_gravity_loads_the_motor(device):
    # the centre of mass sits ahead of the axis: unpowered, the head sinks at the front
    run(device, 0.0, 0.5)
    assert math.degrees(device.pitch_rad) < -1.0
    # with the centre of mass on the axis nothing pulls it
    cfg = DeviceConfig(head=HeadConfig(com_offset_m=(0.0, 0.0, 0.0)))
    d = PitchDevice(cfg, H)
    d.reset(np.random.default_rng(0), 0.0)
    run(d, 0.0, 0.5)
    assert abs(math.degrees(d.pitch_rad)) < 0.05
    d.close()


def test_speed_per_volt_matches_the_motor_constants(device):
    run(device, 3.0, 0.4)  # ends near 20 deg, where gravity's load is small
    m = device.config.motor
    no_load = (3.0 - m.dead_zone_v) / (device.motor.torque_constant_nm_a * m.gear_ratio)  # rad/s at the output
    assert device.pitch_rate_rad_s == pytest.approx(no_load, rel=0.3)
    assert device.pitch_rate_rad_s < no_load  # friction and gravity only take speed away


def test_backlash_is_lost_motion_on_reversal():
    # centre of mass on the axis, so that gravity does not hold the gear on one flank
    device = PitchDevice(DeviceConfig(head=HeadConfig(com_offset_m=(0.0, 0.0, 0.0))), H)
    device.reset(np.random.default_rng(0), 0.0)
    run(device, 3.0, 0.3)  # driving up: rotor ahead of the output by half the gap
    ahead = device.motor.phi_rad - device.pitch_rad
    run(device, -3.0, 0.3)  # driving down: rotor behind
    behind = device.motor.phi_rad - device.pitch_rad
    gap = math.radians(device.config.motor.backlash_deg)
    device.close()
    assert ahead > 0 > behind
    assert ahead - behind == pytest.approx(gap, rel=0.35)  # the gap, plus mesh deflection


def test_no_backlash_means_no_gap():
    cfg = DeviceConfig(motor=MotorConfig(backlash_deg=0.0))
    d = PitchDevice(cfg, H)
    d.reset(np.random.default_rng(0), 0.0)
    run(d, 3.0, 0.3)
    ahead = d.motor.phi_rad - d.pitch_rad
    run(d, -3.0, 0.3)
    behind = d.motor.phi_rad - d.pitch_rad
    assert abs(ahead - behind) < math.radians(0.1)
    d.close()


def test_open_loop_control_fails():
    """The paper: open-loop control cannot hold accuracy (assembly error, gear clearance).

    The same up-and-back voltage profile, meant to return to level, ends at different angles on
    units that differ by their parameter spread and assembly error, and none of them returns.
    """
    ends = []
    for seed in range(6):
        d = PitchDevice(DeviceConfig(), H)
        d.reset(np.random.default_rng(seed), 0.0)
        run(d, 2.0, 1.0)
        run(d, -2.0, 1.0)
        run(d, 0.0, 0.2)
        ends.append(math.degrees(d.encoder_rad))
        d.close()
    assert max(abs(e) for e in ends) > 2.0
    assert np.ptp(ends) > 1.0


def test_overhauling_load_keeps_one_flank(device):
    # with the centre of mass ahead of the axis, driving down is braking a falling head: the
    # rotor stays on the flank that holds the head up, so the gap is not crossed
    run(device, -3.0, 0.3)
    assert device.motor.phi_rad - device.pitch_rad > 0


def test_end_stops_hold(device):
    run(device, 24.0, 1.5)
    hi = device.config.head.pitch_limits_deg[1]
    assert hi - 0.5 < math.degrees(device.pitch_rad) < hi + 3.0


def test_encoder_quantises_to_counts(device):
    q = 2 * math.pi / device.config.encoder.counts_per_turn
    angles = np.linspace(-0.3, 0.3, 1001)
    readings = device.encode(angles)
    assert np.all(np.abs(readings - angles) <= q / 2 + math.radians(device.config.encoder.zero_offset_max_deg) + 1e-12)
    steps = np.diff(np.unique(np.round(readings / q, 6)))
    assert np.allclose(steps, 1.0)


def test_close_twice_is_safe():
    d = PitchDevice(DeviceConfig(), H)
    d.close()
    d.close()
