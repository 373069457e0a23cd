"""The sweep reference (SweepTrajectory): triangular between the ends at the commanded speed, independent
of the update rate, continuous across new commands, heading into its range, softly anchored, robust."""

from __future__ import annotations

import math

import pytest

from lidar_pitch_device.control import (
    SweepTrajectory,
)


def run_sweep(sweep: SweepTrajectory, t_end: float, dt: float):
    angles, speeds, events = [], [], []
    for _ in range(int(round(t_end / dt))):
        speed, _ = sweep.update(sweep.angle_rad, dt)
        angles.append(sweep.angle_rad)
        speeds.append(speed)
        events.extend(sweep.events)
    return angles, speeds, events


def test_sweep_is_triangular_between_ends_at_commanded_speed():
    sweep = SweepTrajectory(accel_rad_s2=5.0)
    sweep.reset(-0.2)
    sweep.set_command(-0.2, 0.3, 0.5)
    angles, speeds, events = run_sweep(sweep, 5.0, 0.01)
    assert min(angles) >= -0.2 - 1e-9
    assert max(angles) <= 0.3 + 1e-9
    assert max(speeds) == pytest.approx(0.5)
    assert min(speeds) == pytest.approx(-0.5)
    # each sweep: accelerate and brake (v / A = 0.1 s in all), cruise the rest of 0.5 rad at 0.5
    # rad/s: 0.5 / 0.5 + 0.1 = 1.1 s
    assert [e.time_s for e in events] == pytest.approx([1.1, 2.2, 3.3, 4.4])
    assert [e.angle_rad for e in events] == pytest.approx([0.3, -0.2, 0.3, -0.2])
    assert [e.direction for e in events] == [-1, 1, -1, 1]


def test_sweep_does_not_depend_on_the_update_rate():
    a, b = SweepTrajectory(4.0), SweepTrajectory(4.0)
    for s in (a, b):
        s.reset(0.0)
        s.set_command(-0.1, 0.2, 0.4)
    coarse = run_sweep(a, 3.0, 0.05)[0]
    fine = run_sweep(b, 3.0, 0.001)[0][49::50]
    assert coarse == pytest.approx(fine, abs=1e-9)


def test_sweep_new_command_mid_sweep_no_angle_jump():
    sweep = SweepTrajectory(accel_rad_s2=4.0)
    sweep.reset(0.0)
    sweep.set_command(-0.3, 0.3, 0.5)
    run_sweep(sweep, 0.7, 0.05)
    before, speed_before = sweep.angle_rad, sweep.speed_rad_s
    sweep.set_command(0.25, -0.1, 0.2)  # narrower, slower, ends swapped
    assert sweep.angle_rad == before
    assert sweep.command == (-0.1, 0.25, 0.2)  # sorted
    sweep.update(sweep.angle_rad, 0.05)
    sweep_events_after = sweep.events
    assert abs(sweep.angle_rad - before) <= abs(speed_before) * 0.05 + 1e-12  # continuous
    assert abs(sweep.speed_rad_s - speed_before) <= 4.0 * 0.05 + 1e-12  # bounded acceleration
    _, speeds, events = run_sweep(sweep, 5.0, 0.05)
    events = list(sweep_events_after) + events
    assert max(abs(w) for w in speeds[-40:]) == pytest.approx(0.2)
    # at 0.7 s it was still rising at 0.1 rad/s above the new range: it turns there, 0.1^2 / (2 * 4)
    # further up, then sweeps the new range
    assert events[0].angle_rad == pytest.approx(before + speed_before**2 / 8.0)
    assert events[0].direction == -1
    assert {round(e.angle_rad, 9) for e in events[1:]} == {-0.1, 0.25}


def test_sweep_heads_towards_a_range_it_is_outside():
    sweep = SweepTrajectory(accel_rad_s2=4.0)
    sweep.reset(0.5)
    sweep.set_command(-0.2, 0.3, 0.5)
    assert sweep.direction == -1
    sweep.reset(-0.5)
    assert sweep.direction == 1
    with pytest.raises(ValueError, match="low_rad/high_rad"):
        sweep.set_command(0.1, 0.1, 0.5)


def test_sweep_anchors_softly_to_the_measured_angle():
    sweep = SweepTrajectory(accel_rad_s2=4.0, anchor_time_constant_s=0.5)
    sweep.reset(0.0)  # no command: hold
    for _ in range(20):
        sweep.update(0.1, 0.05)
    assert sweep.angle_rad == pytest.approx(0.1 * (1 - math.exp(-2.0)))  # 1 s = 2 T_a


def test_sweep_survives_a_measured_angle_far_outside_its_range():
    """A head dragged far beyond the range (stalled, pushed): the reference never breaks."""
    import math as _math

    from lidar_pitch_device.control import ControlConfig as _Cfg
    from lidar_pitch_device.control import OnboardController as _Mcu

    mcu = _Mcu(_Cfg(), "eso_is_pid")
    mcu.reset(0.0)
    mcu.set_command(-0.3, 0.5, 0.2)
    for i in range(20000):  # the encoder runs away at 1 rad/s, far past the upper end
        volts = mcu.update(0.001 * i, 0.001 * i)
        assert _math.isfinite(volts)
    assert mcu.direction == -1  # it is trying to come back down
