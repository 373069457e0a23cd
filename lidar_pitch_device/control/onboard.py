"""The MCU of the pitching head: sweep reference, speed observer and speed PID on two clocks."""

from __future__ import annotations

import math

import numpy as np

from lidar_pitch_device import validate as v
from lidar_pitch_device._jit import jit
from lidar_pitch_device.control.config import ControlConfig
from lidar_pitch_device.control.eso import ExtendedStateObserver
from lidar_pitch_device.control.learned import LearnedModel, LearnedSpeedController, load_model, next_reference
from lidar_pitch_device.control.observers import FiniteDifferenceObserver, KalmanSpeedObserver, SpeedObserver
from lidar_pitch_device.control.pid import SpeedPID
from lidar_pitch_device.control.trajectory import SweepEvent, SweepTrajectory

#: The controller kinds: (observer, integral separation). The env's ``EnvConfig.controller``.
CONTROLLER_KINDS: dict[str, tuple[str, bool]] = {
    "eso_is_pid": ("eso", True),  # the paper's: ESO + integral-separation PID
    "pid": ("eso", False),  # plain PID on the ESO's estimate
    "kalman_is_pid": ("kalman", True),  # integral-separation PID on a Kalman estimate
    "learned": ("eso", True),  # the learned actor (control/learned.py) instead of the PID; the ESO only listens
}
LEARNED_KIND = "learned"
SAMPLE_RATE_HZ = 1000.0  # the learned controller's encoder samples (the env's 1 ms readings)

#: The speed observers :func:`make_observer` builds.
OBSERVER_KINDS = ("eso", "kalman", "finite_difference")

_TICK_TOL = 1e-6  # a call within this fraction of a period before a tick counts as the tick


def make_observer(config: ControlConfig, kind: str) -> SpeedObserver:
    """The speed observer ``kind`` (:data:`OBSERVER_KINDS`) with the gains of ``config``.

    The one place the observers are built from a configuration: the MCU uses it, and so do the
    experiments that run the other observers beside it on the same encoder samples.
    """
    v.one_of(kind, OBSERVER_KINDS, "kind")
    if kind == "eso":
        return ExtendedStateObserver(
            betas=config.eso_betas,
            delta_rad=config.eso_delta_rad,
            b0=config.eso_b0_rad_s2_v,
            max_step_s=config.eso_max_step_s,
        )
    if kind == "kalman":
        return KalmanSpeedObserver(
            config.kalman_process_noise_psd, config.kalman_model, counts_per_turn=config.encoder_counts_per_turn
        )
    return FiniteDifferenceObserver()


@jit
def _steps_before_tick(times, t0, rate, tol, k_done):
    """How many leading ``times`` fall before tick ``k_done + 1`` of a clock at ``rate`` from ``t0``."""
    for i in range(len(times)):
        if math.floor((times[i] - t0) * rate + tol) > k_done:
            return i
    return len(times)


@jit
def _observer_ticks(times, t0, rate, tol, k_done):
    """The samples at which the observer ticks (its count at ``floor((t - t0) rate + tol)`` passes
    the highest so far, ``k_done`` before the first): their indices, each tick's step (counts
    passed / rate), and the last count."""
    ticks, dts = np.empty(len(times), dtype=np.int64), np.empty(len(times))
    m = 0
    for i in range(len(times)):
        k = int(math.floor((times[i] - t0) * rate + tol))
        if k > k_done:
            ticks[m], dts[m] = i, (k - k_done) / rate
            m += 1
            k_done = k
    return ticks[:m], dts[:m], k_done


class OnboardController:
    """The head's microcontroller: it runs the sweep, the observer and the PID on its own clock.

    One entry point, ``update(encoder_angle_rad, t_s) -> voltage``, called at every step of the
    simulation with the encoder reading and the time. The MCU schedules two rates from ``t_s``:

    - every observer period (``ControlConfig.observer_rate_hz``) it steps the speed observer with
      the encoder angle and the voltage applied since the last sample;
    - every PID period (``pid_rate_hz``, the paper's 0.05 s) it advances the sweep reference
      (:class:`SweepTrajectory`, anchored to the encoder angle), runs the PID (Eq. 21) on the
      observer's ``z2`` and ``z3``, and holds the new voltage until the next PID tick.

    Ticks fall on a grid from the ``reset`` time, and each step uses the grid spacing as ``dt``, so
    a caller whose period divides the observer period (the 1 kHz physics) samples without jitter.
    A call between ticks only returns the held voltage. Called more slowly than the observer rate,
    the observer steps at the call rate (the ESO splits long steps). The first PID tick comes one
    PID period after ``reset``; until then the output is 0 V.

    ``kind`` picks the observer and the separation from :data:`CONTROLLER_KINDS`; the gains are
    the same for all kinds (``config``). ``"learned"`` replaces the PID by the learned actor
    (:class:`~lidar_pitch_device.control.learned.LearnedSpeedController`, numpy only): the MCU keeps
    every 1 ms encoder reading (a sample clock of its own at 1 kHz; called more slowly, a
    reading stands for the samples it missed) and at each PID tick the actor turns the last
    readings, its past voltages and the same ``w_ref`` and ``dw_ref`` the PID gets into the
    voltage. The ESO still runs beside it (``speed_estimate``), but nothing reads it.

    Speed mode (:meth:`set_speed_reference`) replaces the sweep by a speed reference given from
    outside, for tests of the speed loop alone (the paper's square wave, Figs. 17-18): the
    observer, the PID and the two clocks are the same.

    >>> import math
    >>> mcu = OnboardController(ControlConfig(), "eso_is_pid")
    >>> mcu.reset(0.0)
    >>> mcu.set_command(math.radians(-10), math.radians(10), math.radians(20))
    >>> mcu.update(0.0, 0.01)  # between ticks: the held voltage
    0.0
    >>> round(mcu.update(0.0, 0.05), 3)  # w_ref = 4 * 0.05 = 0.2: kf 0.6 + kc 0.333 + kp 0.053 + I 0.533
    1.519

    :param config: gains and rates.
    :param kind: ``"eso_is_pid"``, ``"pid"``, ``"kalman_is_pid"`` or ``"learned"``.
    :param model: the learned controller (``kind="learned"``); default: the file
        ``config.learned_model_path`` names, or the shipped ``models/speed_controller.npz``.
    """

    def __init__(self, config: ControlConfig | None = None, kind: str = "eso_is_pid",
                 model: LearnedModel | None = None) -> None:
        v.one_of(kind, CONTROLLER_KINDS, "kind")
        self._config = ControlConfig() if config is None else config
        self._kind = kind
        c = self._config
        observer_kind, separated = CONTROLLER_KINDS[kind]
        self.observer: SpeedObserver = make_observer(c, observer_kind)
        self.pid = SpeedPID(
            c.kp_v_s_rad,
            c.ki_v_rad,
            c.kd_v_s2_rad,
            kf=c.kf_v_s_rad,
            kc=c.friction_feedforward_v,
            output_limits=(-c.voltage_limit_v, c.voltage_limit_v),
            separation_threshold=c.separation_threshold_rad_s if separated else None,
            separation_timeout=c.separation_timeout_s,
        )
        self.trajectory = SweepTrajectory(c.sweep_accel_rad_s2, c.sweep_anchor_time_constant_s)
        self.learned: LearnedSpeedController | None = None
        if kind == LEARNED_KIND:
            self.learned = LearnedSpeedController(model or load_model(c.learned_model_path), c.voltage_limit_v,
                                                  c.pid_rate_hz)
        self._observer_rate = c.observer_rate_hz
        self._pid_rate = c.pid_rate_hz
        self.reset(0.0)

    @property
    def config(self) -> ControlConfig:
        return self._config

    @property
    def kind(self) -> str:
        return self._kind

    # --- outputs ------------------------------------------------------------------------

    @property
    def voltage(self) -> float:
        """The voltage held since the last PID tick (V)."""
        return self._voltage

    @property
    def speed_estimate(self) -> float:
        """The observer's pitch speed ``z2`` (rad/s)."""
        return self.observer.speed

    @property
    def angle_estimate(self) -> float:
        """The observer's pitch angle ``z1`` (rad)."""
        return self.observer.angle

    @property
    def reference_speed(self) -> float:
        """``w_ref`` of the last PID tick (rad/s): the sweep's, or the one given in speed mode."""
        return self._speed_ref

    @property
    def reference_accel(self) -> float:
        """``dw_ref`` of the last PID tick (rad/s^2); 0 in speed mode."""
        return self._accel_ref

    @property
    def speed_mode(self) -> bool:
        """Whether the PID tracks a speed reference given by :meth:`set_speed_reference`."""
        return self._external_speed is not None

    @property
    def reference_angle(self) -> float:
        """The sweep's reference angle at the last PID tick (rad)."""
        return self.trajectory.angle_rad

    @property
    def direction(self) -> int:
        """The sweep direction: ``+1`` up, ``-1`` down."""
        return self.trajectory.direction

    def sweep_events(self) -> list[SweepEvent]:
        """The sweep reversals since the last call (times on the ``t_s`` clock); clears them."""
        events, self._events = self._events, []
        return events

    # --- commands -----------------------------------------------------------------------

    def reset(self, encoder_angle_rad: float, t_s: float = 0.0) -> None:
        """Power-up at rest at the encoder angle, clock at ``t_s``; the sweep command is kept.

        Speed mode ends: the controller starts on the sweep.
        """
        v.finite(t_s, "t_s")
        self.observer.reset(encoder_angle_rad, 0.0)
        self.pid.reset()
        self.trajectory.reset(encoder_angle_rad, time_s=t_s)
        self._t0 = float(t_s)
        self._t_last = float(t_s)
        self._k_observer = 0
        self._k_pid = 0
        self._k_sample = 0
        if self.learned is not None:
            self.learned.reset(encoder_angle_rad)
        self._voltage = 0.0
        self._speed_ref = 0.0
        self._accel_ref = 0.0
        self._external_speed: float | None = None
        self._restart_sweep = False
        self._events: list[SweepEvent] = []

    def set_command(self, low_rad: float, high_rad: float, speed_rad_s: float) -> None:
        """Sweep between the two angles (either order) at ``speed_rad_s`` (see :class:`SweepTrajectory`)."""
        self.trajectory.set_command(low_rad, high_rad, speed_rad_s)

    def set_speed_reference(self, speed_rad_s: float | None) -> None:
        """Speed mode: from the next PID tick the PID tracks ``speed_rad_s`` (``dw_ref = 0``).

        The sweep reference is not advanced meanwhile (no sweep events). A new value is a step of
        the reference, taken at the next PID tick. ``None`` leaves speed mode: at the next PID tick
        the sweep restarts at rest from the encoder angle, with its command kept.
        """
        if speed_rad_s is None:
            self._restart_sweep = self._restart_sweep or self._external_speed is not None
            self._external_speed = None
            return
        v.finite(speed_rad_s, "speed_rad_s")
        self._external_speed = float(speed_rad_s)

    def hold_steps(self, times_s: np.ndarray) -> int:
        """How many of the coming calls at ``times_s`` (increasing) return the held voltage.

        The leading times at which :meth:`update` would not tick the PID: at those the MCU only
        samples the encoder, which :meth:`observe` does for a batch. The physics uses this to run
        the steps between PID ticks in one compiled loop.
        """
        return _steps_before_tick(np.asarray(times_s, dtype=np.float64), self._t0, self._pid_rate, _TICK_TOL, self._k_pid)

    def observe(self, encoder_angle_rad: np.ndarray, times_s: np.ndarray) -> None:
        """:meth:`update` at each sample, for samples before the next PID tick (see :meth:`hold_steps`).

        The same observer ticks with the same arguments as one call per sample, in one batch
        (the ESO's compiled :meth:`~.eso.ExtendedStateObserver.update_many`).
        """
        if not len(times_s):
            return
        if float(times_s[0]) < self._t_last:
            raise ValueError(f"t_s: time went backwards, {float(times_s[0])!r} after {self._t_last!r}")
        if self.hold_steps(times_s) < len(times_s):
            raise ValueError("observe: a PID tick falls within the samples; call update() there")
        if self.learned is not None:  # the learned controller's 1 ms samples, as update() takes them
            samples = np.floor((times_s - self._t0) * SAMPLE_RATE_HZ + _TICK_TOL).astype(np.int64)
            for y, k in zip(encoder_angle_rad.tolist(), samples.tolist()):
                for _ in range(k - self._k_sample):
                    self.learned.add_sample(y)
                self._k_sample = max(k, self._k_sample)
        ticks, dts, k_last = _observer_ticks(np.asarray(times_s, dtype=np.float64), self._t0, self._observer_rate,
                                             _TICK_TOL, self._k_observer)
        self._t_last = float(times_s[-1])
        if not len(ticks):
            return
        many = getattr(self.observer, "update_many", None)
        if many is not None:
            many(encoder_angle_rad[ticks], dts, self._voltage)
        else:
            for y, dt in zip(encoder_angle_rad[ticks].tolist(), dts.tolist()):
                self.observer.update(y, dt, self._voltage)
        self._k_observer = int(k_last)

    def update(self, encoder_angle_rad: float, t_s: float) -> float:
        """The encoder angle (rad) at time ``t_s`` (s); return the motor voltage (V)."""
        if t_s < self._t_last:
            raise ValueError(f"t_s: time went backwards, {t_s!r} after {self._t_last!r}")
        self._t_last = t_s
        elapsed = t_s - self._t0
        if self.learned is not None:  # the learned controller's 1 ms samples
            k = math.floor(elapsed * SAMPLE_RATE_HZ + _TICK_TOL)
            for _ in range(k - self._k_sample):
                self.learned.add_sample(encoder_angle_rad)
            self._k_sample = max(k, self._k_sample)
        k = math.floor(elapsed * self._observer_rate + _TICK_TOL)
        if k > self._k_observer:  # observer tick
            self.observer.update(encoder_angle_rad, (k - self._k_observer) / self._observer_rate, self._voltage)
            self._k_observer = k
        k = math.floor(elapsed * self._pid_rate + _TICK_TOL)
        if k > self._k_pid:  # PID tick
            dt = (k - self._k_pid) / self._pid_rate
            if self._external_speed is not None:  # speed mode: the given reference, a step
                speed_ref, accel_ref = self._external_speed, 0.0
            else:
                if self._restart_sweep:  # back from speed mode: the sweep starts at rest here
                    self.trajectory.reset(encoder_angle_rad, time_s=self._t0 + self._k_pid / self._pid_rate)
                    self._restart_sweep = False
                speed_ref, accel_ref = self.trajectory.update(encoder_angle_rad, dt)
                self._events.extend(self.trajectory.events)
            self._speed_ref, self._accel_ref = speed_ref, accel_ref
            if self.learned is not None:
                self._voltage = self._learned_update(speed_ref, accel_ref, dt)
            else:
                obs = self.observer
                self._voltage = self.pid.update(speed_ref, obs.speed, dt, accel_ref, obs.acceleration)
            self._k_pid = k
        return self._voltage

    def _learned_update(self, speed_ref: float, accel_ref: float, dt: float) -> float:
        """The learned actor's voltage at a PID tick: the references as the PID gets them, the range."""
        assert self.learned is not None
        command = self.trajectory.command
        if self._external_speed is not None:  # speed mode: a step reference, nothing ahead, no range
            return self.learned.update(speed_ref, speed_ref, None)
        ends = None if command is None else (command[0], command[1])
        speed_next = next_reference(speed_ref, accel_ref, dt, 0.0 if command is None else command[2])
        return self.learned.update(speed_ref, speed_next, ends)
