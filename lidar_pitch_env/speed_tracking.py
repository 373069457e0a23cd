"""``LidarPitchTracking-v0``: the speed loop alone, for training a learned speed controller.

The device model only (:class:`~lidar_pitch_env.device.PitchDevice`: the PyBullet head, the
geared motor with backlash, dead zone, current limit and friction, the 4096-count encoder with
its zero offset) at the 1 kHz physics rate; no scene, no people, no rays. The agent is the MCU's
speed loop: at every PID tick (``ControlConfig.pid_rate_hz``, the paper's 20 Hz) it reads the
observation the MCU can build (:class:`~lidar_pitch_device.control.learned.TrackingObservation`:
the last 1 ms encoder readings, its own past voltages, the speed references now and at the next
tick, the sweep's range) and sets the motor voltage held until the next tick.

References, drawn per episode: square waves of speed (the paper's Figs. 17-18: the MCU in speed
mode) or sweeps whose range and speed change every few seconds (Fig. 19: the MCU's own
:class:`~lidar_pitch_device.control.SweepTrajectory`, anchored to the encoder, exactly as the MCU
runs it). Each unit is drawn as ``LidarPitch-v0`` draws it: the first of three generators spawned
from ``env.np_random`` resets the device (motor parameter spread, encoder zero offset), so a seed
gives the same unit in both envs; the second draws the reference.

As in the MCU, the first PID period after reset runs at 0 V (the first tick comes one period
after power-up); ``reset`` returns the observation of that first tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lidar_pitch_device import validate as v
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.control import ControlConfig, SweepTrajectory
from lidar_pitch_device.control.learned import (
    ObservationSpec,
    TrackingObservation,
    action_to_voltage,
    check_rate,
    next_reference,
)
from lidar_pitch_env.device import PitchDevice

PHYSICS_DT_S = 0.001
PROGRAMS = ("mix", "square", "sweep")


@dataclass(frozen=True)
class TrackingReward:
    """``r = -tracking_weight * e - chatter_weight * |du| - overshoot_weight * p`` per PID period.

    ``e`` is the mean over the period's 1 ms intervals of ``|w - w_ref|`` in deg/s (``w`` the
    head's true mean speed over each millisecond, ``w_ref`` the ideal reference: the speed mode's
    step, or the sweep's trapezoid between the ticks, as ``evaluate.py control`` measures it);
    ``du`` is the voltage change from the last period, in volts.

    ``p`` is the overshoot: the period's largest ``(w - w_ref) s`` in deg/s (0 if ``w`` never
    passes ``w_ref``), ``s`` the sign of the reference's last change (the step's direction),
    charged only in the period where the reference changes and those that start less than
    ``overshoot_window_s`` after it (by default a square wave's step period and the next; a
    sweep's ramps and the period after), so the spike past the new speed as the gears close is
    charged, and a steady ripple on a plateau is not (that would pay the controller to hold a
    plateau short of it). ``evaluate.py control``
    measures overshoot as the largest ``(w - w_new) s`` from a step to the next, over ``|dw|``.

    :param tracking_weight: per deg/s of mean |speed error|.
    :param chatter_weight: per volt of voltage change.
    :param overshoot_weight: per deg/s of overshoot past the reference after a change (0.05: chosen on
        the validation units 200-203 against 0.1, docs/learned-controller.md).
    :param overshoot_window_s: how long after the reference's last change overshoot is charged.
    """

    tracking_weight: float = 0.1
    chatter_weight: float = 0.02
    overshoot_weight: float = 0.05
    overshoot_window_s: float = 0.1

    def __post_init__(self) -> None:
        v.non_negative(self.tracking_weight, "tracking_weight")
        v.non_negative(self.chatter_weight, "chatter_weight")
        v.non_negative(self.overshoot_weight, "overshoot_weight")
        v.non_negative(self.overshoot_window_s, "overshoot_window_s")


@dataclass(frozen=True)
class SquareProgram:
    """Speed ``sign * amplitude`` alternating every ``half_period_s``, the first half as long."""

    amplitude_rad_s: float
    half_period_s: float
    sign: float = 1.0

    def speed(self, t_s: float) -> float:
        half = self.half_period_s
        k = 0 if t_s < 0.5 * half - 1e-9 else 1 + int((t_s - 0.5 * half + 1e-9) // half)
        return self.sign * self.amplitude_rad_s * (1.0 if k % 2 == 0 else -1.0)


@dataclass(frozen=True)
class SweepProgram:
    """Sweep commands ``(t_s, low_rad, high_rad, speed_rad_s)``, each from its time on."""

    commands: tuple[tuple[float, float, float, float], ...]


@dataclass(frozen=True)
class ProgramRanges:
    """What the references are drawn from (degrees and seconds).

    :param square_probability: the share of square-wave episodes (the rest sweep).
    :param square_amplitude_deg_s: the square wave's amplitude.
    :param square_half_period_s: its half period.
    :param sweep_low_deg: the sweep's low end.
    :param sweep_width_deg: its range's width (the high end is capped at ``sweep_high_max_deg``).
    :param sweep_high_max_deg: the highest high end (the env's default range tops at 30 deg).
    :param sweep_speed_deg_s: its speed.
    :param sweep_hold_s: how long each command holds.
    """

    square_probability: float = 0.5
    square_amplitude_deg_s: tuple[float, float] = (5.0, 45.0)
    square_half_period_s: tuple[float, float] = (0.4, 1.5)
    sweep_low_deg: tuple[float, float] = (-20.0, 20.0)
    sweep_width_deg: tuple[float, float] = (5.0, 45.0)
    sweep_high_max_deg: float = 30.0
    sweep_speed_deg_s: tuple[float, float] = (5.0, 60.0)
    sweep_hold_s: tuple[float, float] = (2.0, 5.0)

    def __post_init__(self) -> None:
        v.require(0.0 <= self.square_probability <= 1.0, "square_probability", "must lie in [0, 1]")
        for name in ("square_amplitude_deg_s", "square_half_period_s", "sweep_low_deg", "sweep_width_deg",
                     "sweep_speed_deg_s", "sweep_hold_s"):
            low, high = getattr(self, name)
            v.require(low <= high, name, f"needs low <= high, got {(low, high)!r}")
        v.require(self.square_amplitude_deg_s[0] > 0 and self.square_half_period_s[0] > 0, "square_amplitude_deg_s",
                  "amplitude and half period must be > 0")
        v.require(self.sweep_width_deg[0] > 0 and self.sweep_hold_s[0] > 0 and self.sweep_speed_deg_s[0] > 0,
                  "sweep_width_deg", "width, hold and speed must be > 0")
        v.require(self.sweep_high_max_deg > self.sweep_low_deg[1], "sweep_high_max_deg", "must exceed the low ends")

    def draw(self, rng: np.random.Generator, kind: str, episode_s: float) -> SquareProgram | SweepProgram:
        """One episode's reference (``kind``: one of :data:`PROGRAMS`)."""
        if kind == "mix":
            kind = "square" if rng.random() < self.square_probability else "sweep"
        if kind == "square":
            return SquareProgram(math.radians(rng.uniform(*self.square_amplitude_deg_s)),
                                 float(rng.uniform(*self.square_half_period_s)), 1.0 if rng.random() < 0.5 else -1.0)
        commands, t = [], 0.0
        while t < episode_s:
            low = rng.uniform(*self.sweep_low_deg)
            high = min(low + rng.uniform(*self.sweep_width_deg), self.sweep_high_max_deg)
            commands.append((t, math.radians(low), math.radians(high), math.radians(rng.uniform(*self.sweep_speed_deg_s))))
            t += float(rng.uniform(*self.sweep_hold_s))
        return SweepProgram(tuple(commands))


def reference_between_ticks(tau_s: np.ndarray, h_s: float, w0: float, a0: float, w1: float, accel_max: float,
                            stepped: bool) -> np.ndarray:
    """The ideal reference at ``tau_s`` after a tick with ``(w0, dw_ref a0)``, the next tick's ``w1``.

    Speed mode (``stepped``) holds ``w0``. On a sweep the reference's slope is 0 or +/-``accel_max``:
    with ``a0 != 0`` it leaves ``w0`` at that slope and holds at ``w1`` (arrival); with ``a0 = 0`` it
    holds ``w0`` and ramps into ``w1`` at ``accel_max`` to reach it at the next tick (departure).
    (``experiments.control.ideal_reference`` is the same curve over a whole run.)
    """
    if stepped or (a0 == 0.0 and w1 == w0):
        return np.full_like(tau_s, w0, dtype=float)
    if a0 != 0.0:
        return np.clip(w0 + a0 * tau_s, min(w0, w1), max(w0, w1))
    dw = w1 - w0
    return w1 - math.copysign(1.0, dw) * np.minimum(abs(dw), accel_max * (h_s - tau_s))


class SpeedTrackingEnv(gym.Env):
    """The pitch head's speed loop: motor voltage from the encoder history, at the PID's rate.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: the motor voltage held for one PID period,
    :func:`~lidar_pitch_device.control.learned.action_to_voltage`: by default incremental, the
    last voltage plus ``action x 4 V`` (``ObservationSpec.voltage_step_scale_v``), within +/-6 V
    (``voltage_scale_v``: a 60 deg/s sweep with friction and gravity needs about 4 V) and the
    supply. Finite actions outside ``[-1, 1]`` are clipped; NaN raises.

    ## Observation Space
    ``Box(-inf, inf, (spec.size,), float32)``, :class:`~lidar_pitch_device.control.learned.TrackingObservation`
    (the MCU builds the same vector when ``controller="learned"``).

    ## Rewards
    :class:`TrackingReward`: ``-0.1`` per deg/s of the period's mean |speed error|, ``-0.02``
    per volt of voltage change (chatter), and ``-0.05`` per deg/s of overshoot past the reference
    in the direction of its last change, in the periods within 0.1 s of that change.

    ## Episode End
    No termination; truncation after ``episode_s`` (10 s: 200 decisions at 20 Hz).

    ## Info
    ``mean_abs_speed_error_deg_s`` (the period's), ``overshoot_deg_s`` (the charged overshoot ``p``
    of :class:`TrackingReward`, 0 outside its window), ``voltage_v``, ``voltage_change_v``,
    ``speed_ref_rad_s`` (at the period's tick), ``program`` (``square`` or ``sweep``), and the
    period's true ``pitch_rad`` and 1 ms ``speed_rad_s`` arrays (for analysis; not the agent's).

    :param program: ``mix`` (default), ``square`` or ``sweep``.
    :param episode_s: episode length (s).
    :param device: the device (robustness studies change it).
    :param control: the MCU's rates and sweep reference. ``pid_rate_hz`` is the decision rate and
        must equal ``spec.decision_rate_hz`` (both 20 Hz by default, the PID's); a faster learned
        controller is allowed by setting both (any rate whose period is a whole number of
        milliseconds), and the MCU then runs it at that rate. The shipped one runs at 20 Hz.
    :param spec: the observation's sizes and scales.
    :param reward: the reward's weights.
    :param ranges: what the references are drawn from.
    """

    metadata = {"render_modes": []}

    def __init__(self, program: str = "mix", episode_s: float = 10.0, device: DeviceConfig | None = None,
                 control: ControlConfig | None = None, spec: ObservationSpec | None = None,
                 reward: TrackingReward | None = None, ranges: ProgramRanges | None = None) -> None:
        v.one_of(program, PROGRAMS, "program")
        v.positive(episode_s, "episode_s")
        self.program_kind = program
        self.episode_s = float(episode_s)
        self.device_config = device or DeviceConfig()
        self.control_config = control or ControlConfig()
        self.obs_spec = spec or ObservationSpec()
        self.reward_config = reward or TrackingReward()
        self.ranges = ranges or ProgramRanges()
        c = self.control_config
        check_rate(self.obs_spec, c.pid_rate_hz)
        self.dt = c.pid_period_s
        n_sub = round(self.dt / PHYSICS_DT_S)
        v.require(n_sub >= 1 and abs(n_sub * PHYSICS_DT_S - self.dt) < 1e-9, "control",
                  f"pid period {self.dt!r} s must be a whole number of 1 ms physics steps")
        self._n_sub = n_sub
        self._max_steps = int(round(self.episode_s / self.dt))
        self._tau = (np.arange(n_sub) + 0.5) * PHYSICS_DT_S  # midpoints of the 1 ms intervals
        self.device = PitchDevice(self.device_config, PHYSICS_DT_S)
        self.trajectory = SweepTrajectory(c.sweep_accel_rad_s2, c.sweep_anchor_time_constant_s)
        self.observation = TrackingObservation(self.obs_spec)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_spec.size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.program: SquareProgram | SweepProgram | None = None
        self._steps = 0

    # -- gym API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        device_rng, program_rng, _ = self.np_random.spawn(3)  # as LidarPitch-v0: the unit first
        self.device.reset(device_rng, 0.0)
        self.program = self.ranges.draw(program_rng, self.program_kind, self.episode_s)
        self._pending = list(self.program.commands) if isinstance(self.program, SweepProgram) else []
        enc = self.device.encoder_rad
        self.trajectory.reset(enc, time_s=0.0)
        self.observation.reset(enc)
        self._volts = 0.0
        self._steps = 0
        # the overshoot term: the reference at the end of the last period (from rest: 0), the sign
        # of its last change, the time since that change
        self._last_ref, self._ref_sign, self._since_change_s = 0.0, 0.0, math.inf
        # the first PID period at 0 V, as the MCU after power-up
        _, readings = self.device.run(self._n_sub, 0.0)
        self.observation.add_samples(np.asarray(readings[1:]))
        self._t = self.dt
        self._tick()
        return self._obs(), {"program": self._program_name}

    def step(self, action):
        if self.program is None:
            raise RuntimeError("step() called before reset()")
        act = np.asarray(action, dtype=np.float64).reshape(-1)
        if act.shape != (1,):
            raise ValueError(f"action: expected shape (1,), got {np.shape(action)}")
        if not np.all(np.isfinite(act)):
            raise ValueError(f"action: must be finite, got {act.tolist()}")
        volts = action_to_voltage(self.obs_spec, float(act[0]), self._volts, self.control_config.voltage_limit_v)
        w0, a0 = self._w_ref, self._a_ref
        pitch, readings = self.device.run(self._n_sub, volts)
        self.observation.set_voltage(volts)
        self.observation.add_samples(np.asarray(readings[1:]))
        self._t += self.dt
        self._steps += 1
        self._tick()
        ref = reference_between_ticks(self._tau, self.dt, w0, a0, self._w_ref, self.control_config.sweep_accel_rad_s2,
                                      stepped=isinstance(self.program, SquareProgram))
        speed = np.diff(np.asarray(pitch)) / PHYSICS_DT_S
        err_deg_s = math.degrees(float(np.mean(np.abs(speed - ref))))
        du = abs(volts - self._volts)
        overshoot_deg_s = self._overshoot(speed, ref)
        r = self.reward_config
        reward = -r.tracking_weight * err_deg_s - r.chatter_weight * du - r.overshoot_weight * overshoot_deg_s
        info: dict[str, Any] = {
            "mean_abs_speed_error_deg_s": err_deg_s, "overshoot_deg_s": overshoot_deg_s, "voltage_v": volts,
            "voltage_change_v": du,
            "speed_ref_rad_s": w0, "program": self._program_name, "pitch_rad": np.asarray(pitch),
            "speed_rad_s": speed, "reference_rad_s": ref,
        }
        self._volts = volts
        return self._obs(), float(reward), False, self._steps >= self._max_steps, info

    def close(self) -> None:
        self.device.close()

    # -- internals --------------------------------------------------------------------------
    @property
    def _program_name(self) -> str:
        return "square" if isinstance(self.program, SquareProgram) else "sweep"

    def _overshoot(self, speed: np.ndarray, ref: np.ndarray) -> float:
        """The period's charged overshoot (deg/s, :class:`TrackingReward`); tracks the reference's changes."""
        change = np.diff(np.concatenate(([self._last_ref], ref)))
        moved = np.nonzero(np.abs(change) > 1e-9)[0]
        if len(moved):
            self._ref_sign = math.copysign(1.0, float(change[moved[-1]]))
            self._since_change_s = 0.0
        else:
            self._since_change_s += self.dt
        self._last_ref = float(ref[-1])
        if self._ref_sign == 0.0 or self._since_change_s >= self.reward_config.overshoot_window_s - 1e-9:
            return 0.0
        return math.degrees(max(0.0, float(np.max((speed - ref) * self._ref_sign))))

    def _tick(self) -> None:
        """The MCU's references at the PID tick at ``self._t`` (after the tick's encoder reading)."""
        t, enc = self._t, self.observation.encoder_rad
        if isinstance(self.program, SquareProgram):  # speed mode: a step, nothing ahead, no range
            w = self.program.speed(t)
            self._w_ref, self._a_ref, self._w_next, self._ends = w, 0.0, w, None
            return
        while self._pending and self._pending[0][0] <= t + 1e-9:
            _, low, high, speed = self._pending.pop(0)
            self.trajectory.set_command(low, high, speed)
        w, a = self.trajectory.update(enc, self.dt)
        low, high, speed = self.trajectory.command  # type: ignore[misc]
        self._w_ref, self._a_ref = w, a
        self._w_next = next_reference(w, a, self.dt, speed)
        self._ends = (low, high)

    def _obs(self) -> np.ndarray:
        return self.observation.vector(self._w_ref, self._w_next, self._ends)
