"""Closed loop: the env's onboard controller tracks a sweep on the simulated device; the control report.

Also the MCU's speed mode (a case worked by hand). The friction feed-forward is in
test_control_pid.py, the observer factory in test_control_eso.py.

Tolerances (stated here, checked for every controller kind): on a -10..20 deg sweep at 15 deg/s,
through ``gym.make("LidarPitch-v0", action_type="sweep")`` with its 1 kHz device (backlash, dead
zone, friction, quantised encoder),

- every turn-around of the encoder angle lies within ``TURN_TOL_DEG`` of the commanded end;
- in cruise (from ``SETTLE_STEPS`` PID ticks after the reference reaches the commanded speed), the
  true pitch speed averaged over each 50 ms step is within ``CRUISE_TOL_DEG_S`` of the commanded
  speed on average, and within ``CRUISE_MAX_DEG_S`` at every step.

Measured at the tuned gains (seeds 0-3, all kinds): turn-arounds 0.2-0.7 deg past the ends (the
speed loop lags the braking reference), cruise 0.21-0.32 deg/s on average, 0.86 at worst.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401  (registers LidarPitch-v0)
from lidar_pitch_device.actions import encode_sweep
from lidar_pitch_device.control import (
    CONTROLLER_KINDS,
    ControlConfig,
    OnboardController,
)
from lidar_pitch_env.config import EnvConfig

LOW_DEG, HIGH_DEG, SPEED_DEG_S = -10.0, 20.0, 15.0


EPISODE_S = 7.0


TURN_TOL_DEG = 1.0


SETTLE_STEPS = 6  # cruise is scored from 0.3 s after the reference reaches the commanded speed


CRUISE_TOL_DEG_S = 0.5


CRUISE_MAX_DEG_S = 1.5


REPO = Path(__file__).resolve().parents[1]


def sweep_episode(kind: str, seed: int = 0):
    """Run the sweep through the env; return the encoder angles (1 ms), the events, cruise errors and the command."""
    env = gym.make("LidarPitch-v0", scenario="empty", action_type="sweep", controller=kind,
                   config=EnvConfig(episode_s=EPISODE_S), disable_env_checker=True)
    try:
        u = env.unwrapped
        obs, _ = env.reset(seed=seed)
        action = encode_sweep(LOW_DEG, HIGH_DEG, SPEED_DEG_S, u.config.sweep)
        q = u.device.encoder_quantum_rad
        ctrl = u.controller
        encoder, events, cruise = [], [], []
        cruise_steps = 0  # PID ticks in a row cruising at the commanded speed
        done = False
        while not done:
            before = u.device.pitch_rad
            obs, _, _, done, _ = env.step(action)
            encoder.extend((obs["encoder"].astype(float) + 0.5) * q)
            events.extend(ctrl.sweep_events())
            # this step's PID tick cruises at the commanded speed, and has for SETTLE_STEPS ticks
            command = ctrl.trajectory.command  # (low, high, speed) as decoded from the action
            is_cruise = ctrl.reference_accel == 0.0 and abs(abs(ctrl.reference_speed) - command[2]) < 1e-9
            cruise_steps = cruise_steps + 1 if is_cruise else 0
            if cruise_steps > SETTLE_STEPS:
                mean_speed = (u.device.pitch_rad - before) / u.dt
                cruise.append(abs(mean_speed - ctrl.reference_speed))
        return np.asarray(encoder), events, np.degrees(cruise), command
    finally:
        env.close()


def turn_errors_deg(encoder: np.ndarray, events, command) -> list[float]:
    """Signed ``extreme angle - end`` (deg) at each reversal of the reference at an end."""
    ends = {1: command[0], -1: command[1]}  # new direction -> the end it turned at
    errors = []
    window = 300  # ms either side of the reference's reversal
    for e in events:
        if abs(e.angle_rad - ends[e.direction]) > 1e-6:
            continue
        j = int(round(e.time_s * 1000))
        seg = encoder[max(0, j - window) : j + window]
        turn = seg.max() if e.direction < 0 else seg.min()
        errors.append(math.degrees(turn - ends[e.direction]))
    return errors


PID_KINDS = sorted(k for k in CONTROLLER_KINDS if k != "learned")  # the learned one: its own tolerances below
LEARNED_CRUISE_TOL_DEG_S = 1.0  # measured, seeds 0-3: 0.73-0.82 on average
LEARNED_CRUISE_MAX_DEG_S = 3.0  # measured: 2.2-2.8 at worst


@pytest.mark.slow  # a 7 s episode of the env per controller kind
@pytest.mark.parametrize("kind", PID_KINDS)
def test_env_controller_tracks_a_sweep(kind):
    encoder, events, cruise, command = sweep_episode(kind)
    assert command == pytest.approx((math.radians(LOW_DEG), math.radians(HIGH_DEG), math.radians(SPEED_DEG_S)))
    errors = turn_errors_deg(encoder, events, command)
    assert len(errors) >= 3  # 7 s at 15 deg/s over 30 deg: at least three turn-arounds
    assert max(abs(e) for e in errors) < TURN_TOL_DEG, (kind, errors)
    assert len(cruise) >= 20
    assert cruise.mean() < CRUISE_TOL_DEG_S
    assert cruise.max() < CRUISE_MAX_DEG_S


@pytest.mark.slow  # a 7 s episode of the env
def test_env_learned_controller_tracks_a_sweep():
    """``controller="learned"`` on the same sweep: the same turn-around tolerance, looser cruise bounds.

    The shipped learned controller holds the cruise speed less tightly than the PIDs (it was trained
    for 30 minutes; docs/learned-controller.md), so its bounds are its own, stated above.
    """
    encoder, events, cruise, command = sweep_episode("learned")
    errors = turn_errors_deg(encoder, events, command)
    assert len(errors) >= 3
    assert max(abs(e) for e in errors) < TURN_TOL_DEG, errors
    assert len(cruise) >= 20
    assert cruise.mean() < LEARNED_CRUISE_TOL_DEG_S
    assert cruise.max() < LEARNED_CRUISE_MAX_DEG_S


# The commands the cascade gave on paper-random seed 1017 in session 11's comparison, step by step
# (exact: the stall depends on them): a fast sweep, then a narrow one begun while the head runs
# down at 24 deg/s, then the full search sweep. With the integral separated for as long as the
# error lasts, the head overran the narrow range's low end (-6.7 deg) down to -19.4 deg and stalled
# there for the rest of the episode, the integral frozen at a value too low to lift it.
_FULL = (-20.0, 30.0, 24.0)
_NARROW = (-12.309932474020213, 24.428692808745403)
STALL_COMMANDS = [(1, _FULL), (1, (*_NARROW, 5.0)), (1, (*_NARROW, 49.63561173082497)),
                  (25, (*_NARROW, 33.09040782054998)), (2, _FULL),
                  (26, (-6.710593137499642, 13.22512267573575, 17.95606017855023)), (60, _FULL)]


def _pitch_under(commands, control: ControlConfig, seed: int = 1017) -> np.ndarray:
    env = gym.make("LidarPitch-v0", scenario="empty", action_type="sweep", control=control,
                   disable_env_checker=True)
    env.reset(seed=seed)
    u, pitch = env.unwrapped, []
    for steps, command in commands:
        action = encode_sweep(*command, u.config.sweep)
        for _ in range(steps):
            env.step(action)
            pitch.append(math.degrees(u.device.pitch_rad))  # the true pitch (a test reads the sim)
    env.close()
    return np.asarray(pitch)


def test_separation_timeout_keeps_the_head_from_stalling():
    pitch = _pitch_under(STALL_COMMANDS, ControlConfig())
    search = pitch[56:]  # the full search sweep after the narrow one
    assert search.max() > 25.0 and search.min() < -5.0, "the head must sweep the search range"
    assert pitch[30:56].min() > -6.7 - 5.0, "the narrow sweep's low end overrun by at most 5 deg"
    # and the case still holds the failure the timeout removes: Eq. 21 to the letter stalls
    stalled = _pitch_under(STALL_COMMANDS, ControlConfig(separation_timeout_s=None))
    assert np.ptp(stalled[70:]) < 0.5


def test_speed_mode_tracks_an_external_reference_and_returns_to_the_sweep():
    """``set_speed_reference``: the PID tracks the given speed; ``None`` restarts the sweep at rest."""
    mcu = OnboardController(ControlConfig(), "eso_is_pid")
    mcu.reset(0.0)
    mcu.set_command(-0.2, 0.2, 0.3)
    mcu.set_speed_reference(0.25)
    assert mcu.speed_mode
    mcu.update(0.0, 0.05)
    assert mcu.reference_speed == 0.25 and mcu.reference_accel == 0.0
    assert mcu.trajectory.angle_rad == 0.0  # the sweep does not advance in speed mode
    mcu.set_speed_reference(None)
    assert not mcu.speed_mode
    mcu.update(0.01, 0.10)  # the sweep restarts at rest at the encoder angle: w_ref = 4 * 0.05
    assert mcu.reference_speed == pytest.approx(ControlConfig().sweep_accel_rad_s2 * 0.05)
    assert mcu.trajectory.time_s == pytest.approx(0.10)
    with pytest.raises(ValueError, match="speed_rad_s"):
        mcu.set_speed_reference(math.nan)


@pytest.mark.slow  # python evaluate.py control in a subprocess
def test_evaluate_control_smoke(tmp_path):
    out = tmp_path / "control"
    proc = subprocess.run(
        [sys.executable, "evaluate.py", "control", "--out", str(out), "--seeds", "1", "--seconds", "3"],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("report.md", "results.json", "square_wave.png", "varying.png", "observers.png"):
        assert (out / name).is_file(), name
    results = json.loads((out / "results.json").read_text())
    for exp in ("square_wave", "varying"):
        for key in ("pid", "is_pid"):
            for metric in ("mean_abs_speed_error_deg_s", "overshoot_pct", "response_time_s"):
                assert isinstance(results[exp][key][metric], float), (exp, key, metric)
    for name in ("eso", "kalman", "finite_difference"):
        assert isinstance(results["observers"][name]["speed_estimate_rms_deg_s"], float)
    assert "paper" in (out / "report.md").read_text().lower()
