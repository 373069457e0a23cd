"""Every gain and rate of the onboard controller, in one frozen dataclass.

Radians and seconds throughout; units are in the field names (``_rad_s`` is rad/s, ``_v_s_rad``
is V per rad/s). Degrees appear only in the comments.
"""

from __future__ import annotations

from dataclasses import dataclass

from lidar_pitch_device import validate as v
from lidar_pitch_device.control.eso import bandwidth_gains, check_eso_stable
from lidar_pitch_device.control.observers import KALMAN_MODELS


@dataclass(frozen=True)
class ControlConfig:
    """Gains and rates of the onboard controller (:class:`~lidar_pitch_device.control.OnboardController`).

    Tuning method: a two-stage grid search on the simulated plant (``python -m
    experiments.tune_control``; the PitchDevice at 1 kHz with backlash, dead zone, current limit,
    Coulomb friction, gravity and the 4096-count encoder, units drawn from tuning seeds 100 and 101,
    which the evaluation does not use). Tuned: ``kp``, ``ki``, ``epsilon``, the friction
    feed-forward and the ESO bandwidth; objective: the ESO + IS-PID's mean |true speed - reference|
    averaged over the 8 s square wave (+/-20 deg/s) and the 19 s varying sweep of ``evaluate.py
    control``, subject to a square-wave overshoot <= 20 %, a turn-around error <= 0.5 deg and a
    gain margin (still feasible with ``kp`` and ``ki`` x 1.25). Coarse grid of 384 candidates, fine
    grid of each pick x (3/4, 1, 4/3), 243; the pick: J = 1.80 deg/s (square 1.98, overshoot 9.6 %;
    sweep 1.61, turn-around 0.31 deg). The plain PID at the same gains scores J = 2.55 (square
    3.45 deg/s, overshoot 133 %). Fairness check, the plain PID tuned for itself over the same
    grids: under the same constraints J = 2.72 (square 2.46 deg/s, overshoot 12 %); without them
    J = 1.72 (square 1.82 deg/s, overshoot 81 %), where the IS-PID's unconstrained best is
    J = 1.59 (square 1.19 deg/s, overshoot 32 %). ``kf``, ``kd`` and the Kalman noise were not
    searched (``kd`` > 0 was tried by hand: worse, ``z3`` is noisy).

    The model (nominal). 24 V DC motor, ``R`` = 2 ohm, ``L`` = 1 mH, ``k_t = k_e`` = 0.03 N m/A,
    gear ``N`` = 100: output speed gain ``K = 1 / (k_e N)`` = 0.33 rad/s per V (19 deg/s per V);
    inertia at the output ``J`` = 0.01 + ``J_m N^2`` = 0.04 kg m^2; electrical damping
    ``k_t k_e N^2 / R`` = 4.5 N m s/rad; mechanical time constant ``tau = R J / (k_t k_e N^2)``
    = 8.9 ms (electrical ``L/R`` = 0.5 ms); dead time ``theta`` = 25 ms (half the 50 ms hold).
    The plant settles within one PID period: the loop is nearly static, apart from the gear's
    backlash and compliance, which ring for some 50 ms after a voltage step.

    The PID (Eq. 21). ``kf = 1 / K`` = 3 feeds the back-EMF voltage forward and the friction
    feed-forward ``0.333 sign(w_ref)`` V about two thirds of what the dead zone (0.4 V) and the
    Coulomb friction (0.13 V) take (Eq. 21 has neither; without them the integral must carry the
    whole voltage and swing by 3 V at every reversal of a 20 deg/s square wave, which a frozen
    integral cannot do). The full 0.53 V lowers the mean error but slams the gear across its
    backlash at each reversal (30-40 % overshoot of the true speed for 10-20 ms). With the
    feed-forwards the loop is nearly all integral: ``K ki h`` = 0.88 at 20 Hz (close to
    deadbeat), ``K kp`` = 0.09. A plain PID with this ``ki`` winds up over the steps of a square
    wave, which is where the separation earns its keep: ``epsilon`` = 0.25 rad/s (14 deg/s) freezes
    the integral for the first ticks after a 40 deg/s step, and is wide enough that a sweep's
    turn-arounds (a ramped reference) stay unseparated. ``kd = 0``: ``z3`` from a quantised
    encoder is noisy. The plain PID and the integral-separation PID share every gain (the paper's
    comparison) and differ only in the separation.

    :param pid_rate_hz: rate of the speed PID and the sweep reference (the paper's 0.05 s).
    :param observer_rate_hz: rate at which the MCU samples the encoder and steps the observer.
    :param kp_v_s_rad: ``k_p`` (V per rad/s).
    :param ki_v_rad: ``k_i`` (V per rad).
    :param kd_v_s2_rad: ``k_d`` (V per rad/s^2), on ``dw_ref - z3``.
    :param kf_v_s_rad: speed feed-forward ``kf w_ref`` (V per rad/s); 0 is Eq. 21 as printed.
    :param friction_feedforward_v: ``kc`` of the friction feed-forward ``kc sign(w_ref)`` (V): the
        MCU knows its driver's dead zone and roughly its friction; 0 is Eq. 21 as printed.
    :param separation_threshold_rad_s: ``epsilon`` of the integral separation (rad/s; 14 deg/s).
        Proportional action alone must bring the error inside it after the voltage the plant needs
        jumps by ``du``, so ``epsilon > K du / (1 + K kp)``; below that the integral-separation PID
        can stay separated with a steady error. With the feed-forwards ``du`` is what they miss
        at a reversal, ``2 (dkf w + 0.53 - kc)`` with the unit's spread ``dkf`` (+/-10 % of
        ``kf``): up to 0.6 V for the +/-20 deg/s square wave (0.18 rad/s, inside ``epsilon``).
        The sweep ramps its reversals, so there the error stays inside and the integral follows.
    :param separation_timeout_s: the longest the integral stays separated while ``|e| > epsilon``
        (s; ``None``: for as long as the error lasts, Eq. 21 to the letter). A load no ``epsilon``
        foresees breaks the bound above: gravity far down a sweep, with the integral frozen at the
        value of the last descent, can hold the head still against a reference that proportional
        action alone cannot lift it to (session 12 found the cascade stalled at -19 deg for the
        rest of the episode on 2 of 100 comparison episodes, and overrunning a narrow sweep's end
        by 12 deg before that). Chosen on tuning units 100-109, the gains kept (``python -m
        experiments.tune_control --separation-timeouts none 0.05 0.1 0.25 1 --seeds 100 ... 109``): no limit J = 2.14 deg/s (varying sweep 2.33, turn-around 0.56 deg: over
        the 0.5 bound), 0.05 s 1.84, **0.1 s 1.84** (sweep 1.72, turn-around 0.31), 0.25 s 1.88,
        1 s 1.99; the square wave is the same for all (its steps leave ``epsilon`` for one tick).
    :param voltage_limit_v: the output is clamped to +/- this (the motor supply).
    :param eso_bandwidth_rad_s: ``omega_o`` of the ESO (:func:`~.eso.bandwidth_gains`). At 45 rad/s
        a quantised ramp's speed carries 0.87 deg/s RMS noise at 2 deg/s, 0.30 at 10 deg/s (0.40
        and 0.14 at 30 rad/s); the spectral radius at the 2 ms step is 0.91. ``omega_o dt`` must stay well below 1: stepped
        at the PID's 50 ms the ESO is stable but lags, and the loop limit-cycles.
    :param eso_delta_rad: ``delta`` of fal (0.57 deg, 6.5 counts: quantisation stays linear).
    :param eso_b0_rad_s2_v: ``b0`` of the ESO; 0 makes a tracking differentiator whose ``z3`` is
        the acceleration.
    :param eso_max_step_s: the ESO's longest Euler step; longer observer periods are split.
    :param kalman_model: ``"cv"`` or ``"ca"`` for the Kalman observer.
    :param kalman_process_noise_psd: its white acceleration (cv, rad^2/s^3) or jerk (ca, rad^2/s^5)
        density. The default gives the cv filter the speed noise of the ESO at 30 rad/s on a
        quantised ramp (bandwidth about 53 rad/s at 500 Hz); being second order, it lags more in
        acceleration. Not retuned with the speed loop.
    :param encoder_counts_per_turn: the encoder's resolution as the MCU knows it (the Kalman
        ``R = q^2 / 12``); keep it equal to the device's ``EncoderConfig.counts_per_turn``.
    :param sweep_accel_rad_s2: the sweep reference's largest acceleration at the turn-arounds and
        speed changes (229 deg/s^2: a 60 deg/s sweep turns in 0.52 s over 7.9 deg).
    :param sweep_anchor_time_constant_s: ``T_a`` anchoring the reference angle to the encoder.
    :param learned_model_path: the learned controller's file (``controller="learned"``); empty:
        the shipped ``models/speed_controller.npz``.
    """

    pid_rate_hz: float = 20.0
    observer_rate_hz: float = 500.0
    kp_v_s_rad: float = 0.267
    ki_v_rad: float = 53.3
    kd_v_s2_rad: float = 0.0
    kf_v_s_rad: float = 3.0
    friction_feedforward_v: float = 0.333
    separation_threshold_rad_s: float = 0.25
    separation_timeout_s: float | None = 0.1
    voltage_limit_v: float = 24.0
    eso_bandwidth_rad_s: float = 45.0
    eso_delta_rad: float = 0.01
    eso_b0_rad_s2_v: float = 0.0
    eso_max_step_s: float = 0.002
    kalman_model: str = "cv"
    kalman_process_noise_psd: float = 3.0e-3
    encoder_counts_per_turn: int = 4096
    sweep_accel_rad_s2: float = 4.0
    sweep_anchor_time_constant_s: float = 0.5
    learned_model_path: str = ""

    def __post_init__(self) -> None:
        v.positive(self.pid_rate_hz, "pid_rate_hz")
        v.positive(self.observer_rate_hz, "observer_rate_hz")
        v.require(self.observer_rate_hz >= self.pid_rate_hz, "observer_rate_hz", "must be at least pid_rate_hz")
        for name in ("kp_v_s_rad", "ki_v_rad", "kd_v_s2_rad", "kf_v_s_rad", "friction_feedforward_v", "eso_b0_rad_s2_v"):
            v.non_negative(getattr(self, name), name)
        for name in (
            "separation_threshold_rad_s",
            "voltage_limit_v",
            "eso_bandwidth_rad_s",
            "eso_delta_rad",
            "eso_max_step_s",
            "kalman_process_noise_psd",
            "sweep_accel_rad_s2",
            "sweep_anchor_time_constant_s",
        ):
            v.positive(getattr(self, name), name)
        if self.separation_timeout_s is not None:
            v.positive(self.separation_timeout_s, "separation_timeout_s")
        check_eso_stable(self.eso_betas, self.eso_delta_rad, self.eso_max_step_s, "eso_bandwidth_rad_s")
        v.one_of(self.kalman_model, KALMAN_MODELS, "kalman_model")
        v.require(
            isinstance(self.encoder_counts_per_turn, int) and self.encoder_counts_per_turn >= 16,
            "encoder_counts_per_turn",
            f"must be an integer >= 16, got {self.encoder_counts_per_turn!r}",
        )

    @property
    def eso_betas(self) -> tuple[float, float, float]:
        """The ESO gains ``(beta1, beta2, beta3)`` from ``eso_bandwidth_rad_s`` and ``eso_delta_rad``."""
        return bandwidth_gains(self.eso_bandwidth_rad_s, self.eso_delta_rad)

    @property
    def pid_period_s(self) -> float:
        return 1.0 / self.pid_rate_hz

    @property
    def observer_period_s(self) -> float:
        return 1.0 / self.observer_rate_hz
