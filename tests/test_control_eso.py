"""The MCU's speed observers (lidar_pitch_device.control): fal (Eq. 20), the ESO's gains and stability,
convergence on a quantised ramp, the Kalman and finite-difference observers. Cases by hand where they can be."""

from __future__ import annotations

import math

import pytest

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from lidar_pitch_device.control import (
    OBSERVER_KINDS,
    ControlConfig,
    ExtendedStateObserver,
    FiniteDifferenceObserver,
    KalmanSpeedObserver,
    bandwidth_gains,
    eso_spectral_radius,
    fal,
    make_observer,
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


def test_make_observer_builds_each_kind_from_the_config():
    c = ControlConfig()
    kinds = {k: type(make_observer(c, k)) for k in OBSERVER_KINDS}
    assert kinds == {"eso": ExtendedStateObserver, "kalman": KalmanSpeedObserver,
                     "finite_difference": FiniteDifferenceObserver}
    assert make_observer(c, "eso").betas == pytest.approx(c.eso_betas)
    with pytest.raises(ValueError, match="kind"):
        make_observer(c, "luenberger")
