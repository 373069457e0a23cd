"""The MCU's speed PID (Eq. 21): P, I, saturation with a frozen integral, integral separation, D and feed
forward, friction feed forward, bumpless reset, validated setters. Cases worked by hand."""

from __future__ import annotations

import math

import pytest

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from lidar_pitch_device.control import (
    SpeedPID,
)


def test_pid_proportional_step():
    pid = SpeedPID(kp=2.0, ki=0.0)
    assert pid.update(speed_ref=1.0, speed=0.25, dt=0.05) == pytest.approx(1.5)  # 2 * 0.75


def test_pid_integral_accumulates_constant_error():
    pid = SpeedPID(kp=0.0, ki=10.0)
    outputs = [pid.update(0.2, 0.0, 0.1) for _ in range(5)]
    assert outputs == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])  # + 10 * 0.2 * 0.1 a step


def test_pid_saturation_clamps_and_freezes_integral():
    pid = SpeedPID(kp=0.0, ki=100.0, output_limits=(-1.0, 1.0))
    assert pid.update(1.0, 0.0, 0.1) == 1.0  # the step of 10 V integrates only up to the limit
    assert pid.integral == pytest.approx(1.0)
    assert pid.saturated
    assert pid.update(1.0, 0.0, 0.1) == 1.0
    assert pid.integral == pytest.approx(1.0)  # frozen, not wound up
    assert pid.update(-0.5, 0.0, 0.1) == -1.0  # unwinds at once: 1 - 5 -> clamped at -1
    p_sat = SpeedPID(kp=100.0, ki=10.0, output_limits=(-24.0, 24.0))
    assert p_sat.update(1.0, 0.0, 0.1) == 24.0  # kp e = 100 V clamps
    assert p_sat.integral == 0.0  # saturated by P: nothing integrated


def test_pid_separation_freezes_integral_above_threshold():
    pid = SpeedPID(kp=0.0, ki=10.0, separation_threshold=0.5)
    assert pid.update(1.0, 0.0, 0.1) == 0.0  # |e| = 1 > 0.5: zeta = 0
    assert pid.separated
    assert pid.update(0.4, 0.0, 0.1) == pytest.approx(0.4)  # |e| <= 0.5: + 10 * 0.4 * 0.1
    assert not pid.separated
    assert pid.update(1.0, 0.0, 0.1) == pytest.approx(0.4)  # frozen again, held in the output
    assert pid.update(-0.2, 0.0, 0.1) == pytest.approx(0.2)  # resumes below: 0.4 - 0.2
    plain = SpeedPID(kp=0.0, ki=10.0)
    assert plain.update(1.0, 0.0, 0.1) == pytest.approx(1.0)  # plain PID: zeta = 1


def test_pid_separation_ends_after_its_timeout():
    # a large error that lasts is a load (a stalled head), not a transient: after the timeout the
    # integral accumulates again; an error back inside epsilon restarts the clock
    pid = SpeedPID(kp=0.0, ki=10.0, separation_threshold=0.5, separation_timeout=0.2)
    assert pid.separation_timeout == 0.2
    outs = [pid.update(1.0, 0.0, 0.1) for _ in range(4)]
    assert outs == pytest.approx([0.0, 0.0, 1.0, 2.0])  # separated for 0.2 s, then 10 * 1 * 0.1 a tick
    assert not pid.separated
    assert pid.update(0.3, 0.0, 0.1) == pytest.approx(2.3)  # inside: integrates, clock restarts
    assert pid.update(1.0, 0.0, 0.1) == pytest.approx(2.3)  # outside again: separated anew
    assert pid.separated


def test_separation_timeout_frees_a_stalled_head():
    # a head held by a load the proportional term cannot lift (stiction plus gravity: 1.5 V before it
    # moves) with the integral frozen at -0.7 V from the last descent: Eq. 21 to the letter keeps
    # it there for good; with the timeout the integral lifts it and the error returns inside epsilon
    def run(timeout):
        pid = SpeedPID(kp=0.267, ki=53.3, kf=3.0, kc=0.333, output_limits=(-24.0, 24.0),
                       separation_threshold=0.25, separation_timeout=timeout)
        pid.reset(-0.7 - 0.333 - 3.0 * 0.42 - 0.267 * 0.42, speed_ref=0.42, speed=0.0)  # integral -0.7 V
        speed, errors = 0.0, []
        for _ in range(40):  # 2 s at the PID's 20 Hz; the plant settles within a tick
            u = pid.update(0.42, speed, 0.05)
            speed = max(0.0, u - 1.5) / 3.0
            errors.append(0.42 - speed)
        return errors
    stuck = run(None)
    assert min(stuck) == pytest.approx(0.42)  # never moves
    freed = run(0.1)
    assert max(abs(e) for e in freed[10:]) <= 0.25


def test_pid_derivative_on_given_acceleration_and_feed_forward():
    pid = SpeedPID(kp=0.0, ki=0.0, kd=0.5)
    assert pid.update(0.0, 0.0, 0.05, accel_ref=2.0, accel=0.5) == pytest.approx(0.75)  # 0.5 * 1.5
    ff = SpeedPID(kp=1.0, ki=0.0, kf=3.0)
    assert ff.update(0.2, 0.2, 0.05) == pytest.approx(0.6)  # kf w_ref, e = 0


def test_pid_bumpless_reset():
    pid = SpeedPID(kp=2.0, ki=10.0, kf=3.0)
    pid.reset(5.0, speed_ref=0.3, speed=0.25)  # P + F = 0.1 + 0.9: the integral takes 4 V
    assert pid.integral == pytest.approx(4.0)
    assert pid.update(0.3, 0.25, 0.05) == pytest.approx(5.025)  # 5 + 10 * 0.05 * 0.05
    pid.reset()
    assert pid.integral == 0.0


def test_pid_setters_validate():
    pid = SpeedPID(1.0, 1.0)
    with pytest.raises(ValueError, match="kp"):
        pid.kp = -1.0
    with pytest.raises(ValueError, match="output_limits"):
        pid.output_limits = (1.0, -1.0)
    with pytest.raises(ValueError, match="separation_threshold"):
        pid.separation_threshold = 0.0
    with pytest.raises(ValueError, match="separation_timeout"):
        pid.separation_timeout = -0.1
    with pytest.raises(ValueError, match="dt"):
        pid.update(0.0, 0.0, 0.0)
    pid.output_limits = (None, 2.0)
    assert pid.output_limits == (-math.inf, 2.0)


def test_friction_feed_forward_by_hand():
    pid = SpeedPID(kp=0.0, ki=0.0, kf=3.0, kc=0.5)
    assert pid.update(0.2, 0.2, 0.05) == pytest.approx(1.1)  # kf w_ref + kc = 0.6 + 0.5
    assert pid.update(-0.2, -0.2, 0.05) == pytest.approx(-1.1)  # flips with the direction
    assert pid.update(0.0, 0.0, 0.05) == 0.0  # sign(0) = 0: a held reference gets none
    pid = SpeedPID(kp=2.0, ki=10.0, kf=3.0, kc=0.5)
    pid.reset(5.0, speed_ref=0.3, speed=0.25)  # P + F = 0.1 + 0.9 + 0.5: the integral takes 3.5 V
    assert pid.integral == pytest.approx(3.5)
    with pytest.raises(ValueError, match="kc"):
        pid.kc = -0.1


def test_tune_control_scores_separation_timeouts():
    # the command behind ControlConfig.separation_timeout_s: one row a timeout, the square wave the
    # same for every one (its steps leave epsilon for a single tick)
    from experiments.tune_control import timeout_table

    rows = [r.split("|") for r in timeout_table([None, 0.1], (100,)).splitlines()[2:]]
    assert [r[1].strip() for r in rows] == ["None", "0.1"]
    assert rows[0][3] == rows[1][3]
