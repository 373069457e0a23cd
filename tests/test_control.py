"""Unit tests of the onboard controller: fal, observers, speed PID, sweep reference, MCU.

Cases are worked by hand where they can be (the expected numbers are in the comments).
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from lidar_pitch_device.control import (
    CONTROLLER_KINDS,
    ControlConfig,
    ExtendedStateObserver,
    FiniteDifferenceObserver,
    KalmanSpeedObserver,
    OnboardController,
    SpeedPID,
    SweepTrajectory,
    bandwidth_gains,
    eso_spectral_radius,
    fal,
)
from lidar_pitch_device.observation import encoder_quantum_rad

Q_RAD = encoder_quantum_rad(4096)  # one count: 1.534e-3 rad (0.088 deg)


def quantise(angle_rad: float) -> float:
    return math.floor(angle_rad / Q_RAD) * Q_RAD


def default_eso(config: ControlConfig | None = None) -> ExtendedStateObserver:
    c = config or ControlConfig()
    return ExtendedStateObserver(betas=c.eso_betas, delta_rad=c.eso_delta_rad, max_step_s=c.eso_max_step_s)


def ramp_errors(observer, speed_rad_s: float, dt: float, t_end: float = 3.0, settle: float = 1.0) -> list[float]:
    """Speed errors after ``settle`` for the quantised ramp y = w t."""
    observer.reset(0.0, 0.0)
    errors = []
    for k in range(1, int(round(t_end / dt)) + 1):
        t = k * dt
        observer.update(quantise(speed_rad_s * t), dt)
        if t > settle:
            errors.append(observer.speed - speed_rad_s)
    return errors


# --- fal (Eq. 20) -----------------------------------------------------------------------------


def test_fal_values_by_hand():
    assert fal(0.5, 0.5, 0.25) == pytest.approx(math.sqrt(0.5))  # |e|^chi outside delta
    assert fal(-0.5, 0.5, 0.25) == pytest.approx(-math.sqrt(0.5))
    assert fal(0.1, 0.5, 0.25) == pytest.approx(0.2)  # 0.1 / 0.25^0.5
    assert fal(0.01, 0.25, 0.0625) == pytest.approx(0.08)  # 0.01 / 0.0625^0.75 = 0.01 / 0.125
    assert fal(0.3, 1.0, 0.1) == pytest.approx(0.3)  # chi = 1 is linear
    assert fal(0.0, 0.5, 0.01) == 0.0


@pytest.mark.parametrize("chi", [0.0, 0.25, 0.5, 1.0])
@pytest.mark.parametrize("delta", [0.002, 0.05, 1.0])
def test_fal_continuous_at_delta(chi, delta):
    for sign in (1.0, -1.0):
        inside = fal(sign * delta * (1 - 1e-12), chi, delta)
        outside = fal(sign * delta * (1 + 1e-12), chi, delta)
        assert inside == pytest.approx(sign * delta**chi, rel=1e-9)
        assert outside == pytest.approx(inside, rel=1e-9)


def test_fal_rejects_bad_parameters():
    with pytest.raises(ValueError, match="delta"):
        fal(0.1, 0.5, 0.0)
    with pytest.raises(ValueError, match="chi"):
        fal(0.1, 1.5, 0.1)


# --- the ESO (Eq. 19) -------------------------------------------------------------------------


def test_han_classic_gains_unstable_at_50_ms():
    h = 0.05
    han = (1 / h, 1 / (3 * h**2), 2 / (8**2 * h**3))  # beta1 = 20, beta2 = 133.3, beta3 = 250
    assert eso_spectral_radius(han, delta=h, h=h) == pytest.approx(1.24, abs=0.005)  # docs/models.md
    with pytest.raises(ValueError, match="unstable"):
        ExtendedStateObserver(betas=han, delta_rad=h, max_step_s=h)


def test_default_eso_stable_at_its_sample_time():
    c = ControlConfig()
    # with the delta-scaled bandwidth gains the linearised poles are a triple -omega_o, and an
    # Euler step maps them to 1 - omega_o h: 1 - 45 * 0.002 = 0.91
    assert eso_spectral_radius(c.eso_betas, c.eso_delta_rad, c.eso_max_step_s) == pytest.approx(0.91, abs=1e-3)
    assert eso_spectral_radius(c.eso_betas, c.eso_delta_rad, c.observer_period_s) < 1.0
    assert c.observer_period_s <= c.eso_max_step_s  # the MCU's observer period takes single steps


def test_bandwidth_gains_are_models_md_set_at_unit_delta():
    assert bandwidth_gains(10.0) == pytest.approx((30.0, 300.0, 1000.0))  # (3 w, 3 w^2, w^3)
    b1, b2, b3 = bandwidth_gains(10.0, delta=0.01)
    assert (b1, b2, b3) == pytest.approx((30.0, 300.0 * 0.1, 1000.0 * 0.01**0.75))


def test_eso_converges_to_quantised_ramp_speed():
    speed = math.radians(10.0)
    errors = ramp_errors(default_eso(), speed, dt=0.002)
    assert abs(sum(errors) / len(errors)) < 5e-4  # bias below 0.03 deg/s
    assert max(abs(e) for e in errors) < 0.012  # ripple below 0.7 deg/s


@pytest.mark.parametrize("dt", [0.001, 0.01, 0.05])
def test_eso_any_dt_stays_stable_and_unbiased(dt):
    # 10 and 50 ms are split into 2 ms sub-steps with the innovation held; at 30 rad/s, since
    # accuracy needs omega_o dt well below 1 even when split (the MCU steps it at 2 ms)
    errors = ramp_errors(default_eso(ControlConfig(eso_bandwidth_rad_s=30.0)), 0.5, dt=dt)
    assert abs(sum(errors) / len(errors)) < 2e-3
    assert max(abs(e) for e in errors) < 0.05


def test_eso_input_gain_and_acceleration():
    eso = ExtendedStateObserver(10.0, delta_rad=0.01, b0=2.0, max_step_s=0.01)
    eso.reset(0.0)
    eso.update(0.0, 0.01, u=1.0)  # e = 0: z2 = h b0 u = 0.02, z3 = 0
    assert eso.speed == pytest.approx(0.02)
    assert eso.disturbance == 0.0
    assert eso.acceleration == pytest.approx(2.0)  # z3 + b0 u


def test_eso_reset_and_validation():
    eso = default_eso()
    eso.reset(0.3, 0.1)
    assert (eso.angle, eso.speed, eso.acceleration) == (0.3, 0.1, 0.0)
    with pytest.raises(ValueError, match="dt"):
        eso.update(0.3, 0.0)
    with pytest.raises(ValueError, match="bandwidth_rad_s"):
        ExtendedStateObserver(10.0, betas=(1.0, 1.0, 1.0), delta_rad=0.01, max_step_s=0.001)
    with pytest.raises(ValueError, match="max_step_s"):
        eso.max_step_s = 0.2  # 1 - 30 * 0.2 = -5: unstable


# --- Kalman and finite difference -------------------------------------------------------------


@pytest.mark.parametrize(("model", "psd"), [("cv", 3e-3), ("ca", 0.25)])
def test_kalman_converges_to_quantised_ramp_speed(model, psd):
    errors = ramp_errors(KalmanSpeedObserver(psd, model), math.radians(10.0), dt=0.002)
    assert abs(sum(errors) / len(errors)) < 5e-4
    assert max(abs(e) for e in errors) < 0.012


def test_kalman_noise_from_encoder_quantum_and_dt_caching():
    kf = KalmanSpeedObserver(1e-3)
    assert kf.measurement_var_rad2 == pytest.approx((2 * math.pi / 4096) ** 2 / 12)  # q^2 / 12
    kf.update(0.0, 0.002)
    f = kf.filter.F
    assert f[0, 1] == 0.002
    kf.update(0.0, 0.002)
    assert kf.filter.F is f  # same dt: not rebuilt
    kf.update(0.0, 0.005)
    assert kf.filter.F[0, 1] == 0.005
    assert kf.acceleration == 0.0  # constant-velocity model


def test_finite_difference_exact_on_unquantised_ramp():
    fd = FiniteDifferenceObserver()
    fd.reset(0.1, 0.3)
    t = 0.0
    for dt in (0.01, 0.01, 0.002, 0.05):
        t += dt
        assert fd.update(0.1 + 0.3 * t, dt) == pytest.approx(0.3, rel=1e-9)
        assert fd.acceleration == pytest.approx(0.0, abs=1e-6)
    assert fd.angle == pytest.approx(0.1 + 0.3 * t)


# --- the speed PID (Eq. 21) -------------------------------------------------------------------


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
    with pytest.raises(ValueError, match="dt"):
        pid.update(0.0, 0.0, 0.0)
    pid.output_limits = (None, 2.0)
    assert pid.output_limits == (-math.inf, 2.0)


# --- the sweep reference ----------------------------------------------------------------------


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


# --- the onboard controller -------------------------------------------------------------------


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
# tests run on the device (test_learned_controller.py, test_control_closed_loop.py)
@pytest.mark.parametrize("kind", sorted(k for k in CONTROLLER_KINDS if k != "learned"))
def test_closed_loop_tracks_a_sweep(kind):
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


def test_config_replace_keeps_one_set_of_gains():
    c = dataclasses.replace(ControlConfig(), kp_v_s_rad=0.5, ki_v_rad=40.0, friction_feedforward_v=0.3)
    pid, is_pid = OnboardController(c, "pid").pid, OnboardController(c, "eso_is_pid").pid
    gains = (0.5, 40.0, 0.0, 3.0, 0.3)
    assert (pid.kp, pid.ki, pid.kd, pid.kf, pid.kc) == (is_pid.kp, is_pid.ki, is_pid.kd, is_pid.kf, is_pid.kc) == gains
    assert pid.separation_threshold is None
    assert is_pid.separation_threshold == c.separation_threshold_rad_s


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
