"""The onboard MCU (OnboardController): its kinds, configuration checks, the voltage held between PID ticks,
one set of gains, and each kind tracking a sweep on a first-order motor."""

from __future__ import annotations

import dataclasses
import math

import pytest

from lidar_pitch_device.control import (
    CONTROLLER_KINDS,
    ControlConfig,
    OnboardController,
)


def test_controller_kinds_match_the_env():
    from lidar_pitch_env.config import CONTROLLER_KINDS as CONTROLLERS

    assert set(CONTROLLER_KINDS) == set(CONTROLLERS)


def test_config_validates():
    with pytest.raises(ValueError, match="eso_bandwidth_rad_s"):
        ControlConfig(eso_bandwidth_rad_s=1000.0)  # 1 - 1000 * 0.002 = -1: unstable
    with pytest.raises(ValueError, match="observer_rate_hz"):
        ControlConfig(observer_rate_hz=10.0)
    with pytest.raises(ValueError, match="kalman_model"):
        ControlConfig(kalman_model="ekf")
    with pytest.raises(ValueError, match="kind"):
        OnboardController(ControlConfig(), "lqr")


def test_controller_holds_voltage_between_pid_ticks():
    mcu = OnboardController(ControlConfig(), "eso_is_pid")
    mcu.reset(0.0)
    mcu.set_command(-0.2, 0.2, 0.3)
    volts = [mcu.update(0.0, k * 0.001) for k in range(151)]
    assert volts[:50] == [0.0] * 50  # first tick one PID period after reset
    assert volts[50] != 0.0
    assert volts[50:100] == [volts[50]] * 50
    assert volts[100] != volts[50]


def test_config_replace_keeps_one_set_of_gains():
    c = dataclasses.replace(ControlConfig(), kp_v_s_rad=0.5, ki_v_rad=40.0, friction_feedforward_v=0.3)
    pid, is_pid = OnboardController(c, "pid").pid, OnboardController(c, "eso_is_pid").pid
    gains = (0.5, 40.0, 0.0, 3.0, 0.3)
    assert (pid.kp, pid.ki, pid.kd, pid.kf, pid.kc) == (is_pid.kp, is_pid.ki, is_pid.kd, is_pid.kf, is_pid.kc) == gains
    assert pid.separation_threshold is None
    assert is_pid.separation_threshold == c.separation_threshold_rad_s


class FirstOrderMotor:
    """Output speed ``w' = (K u - w) / tau`` (K = 1/3 rad/s per V, tau = 9 ms), exact steps."""

    def __init__(self, gain: float = 1 / 3, tau_s: float = 0.009) -> None:
        self.gain, self.tau = gain, tau_s
        self.angle = self.speed = 0.0

    def step(self, volts: float, dt: float) -> None:
        a = math.exp(-dt / self.tau)
        target = self.gain * volts
        self.angle += target * dt + (self.speed - target) * self.tau * (1 - a)
        self.speed = target + (self.speed - target) * a


# the learned controller was trained on the PitchDevice, not on this first-order motor: its closed-loop
# tests run on the device (test_learned_controller.py, test_closed_loop.py)
@pytest.mark.parametrize("kind", sorted(k for k in CONTROLLER_KINDS if k != "learned"))
def test_closed_loop_tracks_a_sweep(kind, quantise):
    low, high, speed = math.radians(-10.0), math.radians(15.0), math.radians(20.0)
    motor = FirstOrderMotor()
    mcu = OnboardController(ControlConfig(friction_feedforward_v=0.0), kind)  # the motor has no friction
    mcu.reset(quantise(motor.angle))
    mcu.set_command(low, high, speed)
    dt, cruise_errors, angles, events = 0.001, [], [], []
    for k in range(1, 5001):  # 5 s at the 1 kHz physics rate
        motor.step(mcu.update(quantise(motor.angle), (k - 1) * dt), dt)
        if k > 1000:
            angles.append(motor.angle)
            if mcu.trajectory.accel_ref_rad_s2 == 0.0:
                cruise_errors.append(abs(motor.speed - mcu.reference_speed))
        events += mcu.sweep_events()
    assert sum(cruise_errors) / len(cruise_errors) < math.radians(1.0)
    assert min(angles) == pytest.approx(low, abs=math.radians(1.0))
    assert max(angles) == pytest.approx(high, abs=math.radians(1.0))
    assert len(events) >= 3
    assert [e.direction for e in events] == [(-1) ** (i + 1) for i in range(len(events))]
    assert {round(e.angle_rad, 6) for e in events} <= {round(low, 6), round(high, 6)}
    assert mcu.sweep_events() == []  # drained
