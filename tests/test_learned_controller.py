"""The learned speed controller: its tracking env, its numpy actor, the MCU option ``controller="learned"``.

Tolerance stated (``HOLD_TOL_DEG_S``): the shipped controller holds a constant 15 deg/s speed
reference in closed loop on the simulated device (1 kHz, backlash, dead zone, friction, gravity,
quantised encoder), in speed mode, with a mean |true speed - reference| over the last 2 s of a
3 s run below 1.5 deg/s on each of four evaluation units (measured: see docs/learned-controller.md).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import lidar_pitch_env  # noqa: F401  (registers the envs)
from lidar_pitch_device.actions import encode_sweep
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.control import ControlConfig, OnboardController
from lidar_pitch_device.control.learned import (
    DEFAULT_MODEL,
    LearnedModel,
    LearnedSpeedController,
    MLPPolicy,
    ObservationSpec,
    TrackingObservation,
    action_to_voltage,
    load_model,
    next_reference,
    raw_matrix,
    save_model,
)
from lidar_pitch_env.device import PitchDevice
from lidar_pitch_env.speed_tracking import (
    ProgramRanges,
    SpeedTrackingEnv,
    SquareProgram,
    TrackingReward,
    reference_between_ticks,
)

HOLD_TOL_DEG_S = 1.5


def test_tracking_env_spaces_and_a_hand_worked_step():
    env = gym.make("LidarPitchTracking-v0", program="square")
    u = env.unwrapped
    spec = u.obs_spec
    assert env.observation_space.shape == (spec.size,) == (99 + 1 + 2 + 2 + 2,)
    assert env.action_space.shape == (1,) and env.action_space.low[0] == -1.0 and env.action_space.high[0] == 1.0
    obs, info = env.reset(seed=3)
    assert info["program"] == "square" and isinstance(u.program, SquareProgram)
    w_ref = u.program.speed(0.05)  # the first tick comes one PID period after power-up
    h = spec.history_ms
    assert obs[h - 1 + 1 + 2] == pytest.approx(w_ref / spec.speed_scale_rad_s)  # now
    assert obs[h - 1 + 1 + 3] == pytest.approx(w_ref / spec.speed_scale_rad_s)  # next: speed mode, no preview
    assert list(obs[h - 1 + 1 + 4:]) == [-1.0, 1.0]  # no range in speed mode
    assert list(obs[h: h + 2]) == [0.0, 0.0]  # no voltage yet

    obs, reward, terminated, truncated, info = env.step(np.array([0.25], dtype=np.float32))
    # incremental: 0 V + 0.25 x 4 V
    assert info["voltage_v"] == pytest.approx(1.0) and info["voltage_change_v"] == pytest.approx(1.0)
    # by hand: the true speed over each 1 ms against the held step reference, in deg/s
    speed = np.diff(info["pitch_rad"]) / 1e-3
    err_deg_s = math.degrees(float(np.mean(np.abs(speed - w_ref))))
    assert info["mean_abs_speed_error_deg_s"] == pytest.approx(err_deg_s)
    # the overshoot term: the reference has just changed (from rest to w_ref), so the period is charged
    over_deg_s = math.degrees(max(0.0, float(np.max((speed - w_ref) * math.copysign(1.0, w_ref)))))
    assert info["overshoot_deg_s"] == pytest.approx(over_deg_s)
    assert reward == pytest.approx(-0.1 * err_deg_s - 0.02 * 1.0 - 0.05 * over_deg_s)
    # the observation: the newest 50 readings are the encoder at the period's samples, relative to the last
    readings = u.device.encode(info["pitch_rad"][1:])
    norm = spec.speed_scale_rad_s * h * 1e-3
    assert obs[h - 50: h - 1] == pytest.approx((readings[:-1] - readings[-1]) / norm, abs=1e-5)
    assert obs[h - 1] == pytest.approx(readings[-1] / (math.pi / 2), abs=1e-6)
    assert obs[h] == pytest.approx(1.0 / spec.voltage_scale_v)
    assert not terminated and not truncated
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([math.nan]))
    env.close()


def test_tracking_reward_charges_overshoot_after_a_change_by_hand():
    # a 5 deg/s square wave reversing at 0.2 s, then every 0.4 s; the first tick at 0.05 s
    ranges = ProgramRanges(square_amplitude_deg_s=(5.0, 5.0), square_half_period_s=(0.4, 0.4))
    env = SpeedTrackingEnv(program="square", ranges=ranges, reward=TrackingReward(overshoot_weight=0.3))
    env.reset(seed=3)
    w_ref = env.program.speed(0.05)
    sign = math.copysign(1.0, w_ref)

    def past(info, ref, s):  # the period's largest (w - w_ref) s, deg/s
        return math.degrees(float(np.max((info["speed_rad_s"] - ref) * s)))

    # 4 V towards the reference: the head passes 5 deg/s within the step's period and the next (charged)
    for k, action in enumerate((sign, 0.0)):
        _, reward, _, _, info = env.step(np.array([action]))
        over = past(info, w_ref, sign)
        assert over > 0 and info["overshoot_deg_s"] == pytest.approx(over)
        du = 4.0 if k == 0 else 0.0
        assert reward == pytest.approx(-0.1 * info["mean_abs_speed_error_deg_s"] - 0.02 * du - 0.3 * over)
    # the third period after the change starts 0.1 s after it: no longer charged, though still past the reference
    _, reward, _, _, info = env.step(np.array([0.0]))
    assert past(info, w_ref, sign) > 0 and info["overshoot_deg_s"] == 0.0
    assert reward == pytest.approx(-0.1 * info["mean_abs_speed_error_deg_s"])
    # the reversal at 0.2 s: charged again, in the new direction (the head, still moving the old way, is not past it)
    _, reward, _, _, info = env.step(np.array([-sign]))
    assert env.program.speed(0.2) == pytest.approx(-w_ref)
    assert past(info, -w_ref, sign) > 0 and info["overshoot_deg_s"] == pytest.approx(max(0.0, past(info, -w_ref, -sign)))
    env.close()
    with pytest.raises(ValueError, match="overshoot_weight"):
        TrackingReward(overshoot_weight=-1.0)


def test_best_export_score_charges_only_overshoot_above_the_is_pid():
    from training.controller import selection_score

    row = {"mean_error_deg_s": 1.5, "control_overshoot_pct": 20.0, "control_is_pid_overshoot_pct": 12.0}
    assert selection_score(row, 0.1) == pytest.approx(1.5 + 0.1 * 8.0)
    assert selection_score({**row, "control_overshoot_pct": 11.0}, 0.1) == pytest.approx(1.5)  # below: no credit
    assert selection_score(row, 0.0) == pytest.approx(1.5)


def test_tracking_env_passes_the_gymnasium_checker():
    from gymnasium.utils.env_checker import check_env

    env = SpeedTrackingEnv(episode_s=1.0)
    check_env(env, skip_render_check=True)
    env.close()


def test_tracking_env_draws_the_unit_as_the_main_env_and_repeats_by_seed():
    a, b = SpeedTrackingEnv(), SpeedTrackingEnv()
    main = gym.make("LidarPitch-v0", scenario="empty")
    a.reset(seed=7)
    b.reset(seed=7)
    main.reset(seed=7)
    m, mm = a.device.motor, main.unwrapped.device.motor
    assert (m.resistance_ohm, m.torque_constant_nm_a) == (mm.resistance_ohm, mm.torque_constant_nm_a)
    assert a.device._encoder_offset_rad == main.unwrapped.device._encoder_offset_rad
    for _ in range(30):
        oa, ra, *_ = a.step([0.1])
        ob, rb, *_ = b.step([0.1])
        assert ra == rb and np.array_equal(oa, ob)  # same seed, same episode bit for bit
    a.reset(seed=8)
    assert a.device.motor.resistance_ohm != mm.resistance_ohm
    main.close()


def test_sweep_reference_between_ticks_by_hand():
    tau = np.array([0.0, 0.01, 0.03, 0.05])
    # arrival: from 0.1 at +4 rad/s^2, held at 0.2 (reached after 25 ms)
    assert reference_between_ticks(tau, 0.05, 0.1, 4.0, 0.2, 4.0, False) == pytest.approx([0.1, 0.14, 0.2, 0.2])
    # departure: holds 0.3, then ramps at 4 rad/s^2 to reach 0.2 at the next tick (starts 25 ms before)
    assert reference_between_ticks(tau, 0.05, 0.3, 0.0, 0.2, 4.0, False) == pytest.approx([0.3, 0.3, 0.28, 0.2])
    assert reference_between_ticks(tau, 0.05, 0.3, 0.0, -0.3, 4.0, True) == pytest.approx([0.3] * 4)
    assert next_reference(0.5, 4.0, 0.05, 0.6) == pytest.approx(0.6)  # capped at the commanded speed
    assert next_reference(-0.5, -4.0, 0.05, 0.6) == pytest.approx(-0.6)


def test_action_to_voltage_modes_and_limits():
    inc = ObservationSpec()
    assert action_to_voltage(inc, -0.5, 1.0, 24.0) == pytest.approx(-1.0)
    assert action_to_voltage(inc, 2.0, 5.0, 24.0) == pytest.approx(6.0)  # clipped action, then +/- 6 V
    absolute = ObservationSpec(action_mode="absolute")
    assert action_to_voltage(absolute, 0.5, 5.0, 24.0) == pytest.approx(3.0)
    assert action_to_voltage(absolute, -1.0, 0.0, 2.0) == pytest.approx(-2.0)  # the supply limit
    with pytest.raises(ValueError, match="action_mode"):
        ObservationSpec(action_mode="both")


def test_numpy_actor_matches_the_sb3_actor_and_round_trips(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO, SAC

    from training.controller import export_actor

    env = SpeedTrackingEnv(episode_s=1.0)
    obs, _ = env.reset(seed=0)
    batch = np.stack([obs + 0.1 * k for k in range(5)]).astype(np.float32)
    for algo, cls in (("sac", SAC), ("ppo", PPO)):
        model = cls("MlpPolicy", env, seed=0, policy_kwargs={"net_arch": [16, 16]}, device="cpu")
        policy = export_actor(model, algo)
        expected, _ = model.predict(batch, deterministic=True)
        assert policy(batch) == pytest.approx(expected, abs=1e-5), algo
        path = save_model(tmp_path / f"{algo}.npz", policy, env.obs_spec, {"algo": algo})
        with np.load(path, allow_pickle=False) as z:  # plain arrays only
            assert z["w0"].dtype == np.float32
        loaded = load_model(path)
        assert loaded.meta == {"algo": algo} and loaded.spec == env.obs_spec
        assert loaded.policy(batch) == pytest.approx(policy(batch), abs=1e-5)
    env.close()


def test_the_decision_rate_is_the_training_rate():
    spec = ObservationSpec()
    policy = MLPPolicy([(np.zeros((spec.size, 1)), np.zeros(1))])
    with pytest.raises(ValueError, match="pid_rate_hz"):
        OnboardController(ControlConfig(pid_rate_hz=50.0), "learned", model=LearnedModel(policy, spec, {}))
    with pytest.raises(ValueError, match="pid_rate_hz"):
        SpeedTrackingEnv(control=ControlConfig(pid_rate_hz=50.0))
    fast = ObservationSpec(decision_rate_hz=50.0)
    env = SpeedTrackingEnv(control=ControlConfig(pid_rate_hz=50.0), spec=fast)  # allowed when both say so
    assert env.dt == pytest.approx(0.02)
    env.close()


def test_model_files_fail_with_one_clear_line(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_model(tmp_path / "missing.npz")
    spec = ObservationSpec(history_ms=5)
    bad = MLPPolicy([(np.zeros((3, 1)), np.zeros(1))])
    with pytest.raises(ValueError, match="inputs"):
        save_model(tmp_path / "bad.npz", bad, spec, {})
    with pytest.raises(ValueError, match="weights"):
        MLPPolicy([(np.zeros((3, 4)), np.zeros(4)), (np.zeros((5, 1)), np.zeros(1))])


def test_observation_rolls_samples_and_voltages():
    obs = TrackingObservation(ObservationSpec(history_ms=4, previous_voltages=2))
    obs.reset(1.0)
    obs.add_samples(np.array([1.1, 1.2]))
    obs.add_sample(1.3)
    obs.set_voltage(2.0)
    obs.set_voltage(3.0)
    vec = obs.vector(0.0, 0.0, (1.0, 3.0))
    norm = math.radians(60.0) * 4e-3
    assert vec[:3] == pytest.approx(np.array([-0.3, -0.2, -0.1]) / norm, rel=1e-5)
    assert vec[4:6] == pytest.approx([0.5, 2.0 / 6.0])  # newest first
    assert vec[-2:] == pytest.approx([(1.0 - 1.3) / math.radians(45), 1.0])  # clipped at 1
    assert raw_matrix(obs.spec) @ obs.raw(0.0, 0.0, (1.0, 3.0)) == pytest.approx(vec, rel=1e-6)


def test_controller_fast_path_is_the_policy_on_the_observation():
    """The MCU's folded first layer gives the actor's action on the env's observation vector."""
    spec = ObservationSpec()
    rng = np.random.default_rng(1)
    sizes = [spec.size, 32, 32, 1]
    weights = [(rng.normal(0, 0.3, (a, b)), rng.normal(0, 0.1, b)) for a, b in zip(sizes, sizes[1:])]
    for activation, output in (("relu", "tanh"), ("tanh", "clip")):
        policy = MLPPolicy(weights, activation, output, rng.normal(0, 0.1, spec.size), rng.uniform(0.5, 2, spec.size))
        ctrl = LearnedSpeedController(LearnedModel(policy, spec, {}))
        ctrl.reset(0.1)
        for k in range(300):
            ctrl.add_sample(0.1 + 0.002 * k + 0.001 * math.sin(k))
            if k % 50 == 49:
                prev = ctrl._voltage
                expected = action_to_voltage(spec, float(policy(ctrl.observation.vector(0.3, 0.35, (0.0, 0.5)))[0]),
                                             prev, 24.0)
                assert ctrl.update(0.3, 0.35, (0.0, 0.5)) == pytest.approx(expected, abs=1e-4)


# --- the shipped controller -------------------------------------------------------------------


def test_shipped_controller_loads_and_acts_within_the_voltage_limits():
    model = load_model()
    assert DEFAULT_MODEL.stat().st_size < 2_000_000
    assert model.policy.input_size == model.spec.size
    rng = np.random.default_rng(0)
    mcu = OnboardController(ControlConfig(), "learned")
    mcu.reset(0.0)
    mcu.set_command(math.radians(-10), math.radians(10), math.radians(30))
    limit = min(model.spec.voltage_scale_v, ControlConfig().voltage_limit_v)
    volts = [mcu.update(float(x), 0.001 * k) for k, x in enumerate(rng.normal(0.0, 0.3, 2000))]
    assert max(abs(x) for x in volts) <= limit
    assert len(set(volts)) > 10  # it acts (a new voltage at the PID ticks)
    actions = model.policy(rng.normal(0.0, 3.0, (200, model.spec.size)))
    assert np.all(np.abs(actions) <= 1.0)


@pytest.mark.parametrize("seed", [1000, 1001, 1002, 1003])
def test_shipped_controller_holds_a_constant_speed(seed):
    dev = PitchDevice(DeviceConfig(), 0.001)
    dev.reset(np.random.default_rng(seed), 0.0)
    mcu = OnboardController(ControlConfig(), "learned")
    mcu.reset(dev.encoder_rad)
    ref = math.radians(15.0)
    mcu.set_speed_reference(ref)
    errors = []
    for j in range(3000):
        dev.step(mcu.update(dev.encoder_rad, j * 0.001))
        if j >= 1000:
            errors.append(abs(dev.pitch_rate_rad_s - ref))
    dev.close()
    assert math.degrees(float(np.mean(errors))) < HOLD_TOL_DEG_S


def test_batched_samples_between_ticks_give_the_same_voltages():
    """The physics' fast path (``hold_steps`` + ``observe`` between PID ticks) feeds the learned
    controller every 1 ms sample, exactly as one ``update`` a millisecond does."""
    rng = np.random.default_rng(3)
    readings = np.cumsum(rng.normal(0.0, 3e-4, 500))
    times = np.arange(500) * 1e-3
    one, batched = OnboardController(ControlConfig(), "learned"), OnboardController(ControlConfig(), "learned")
    for mcu in (one, batched):
        mcu.reset(0.0)
        mcu.set_command(math.radians(-10), math.radians(10), math.radians(25))
    expected = [one.update(float(y), float(t)) for y, t in zip(readings, times)]
    got, j = [], 0
    while j < len(times):
        got.append(batched.update(float(readings[j]), float(times[j])))
        m = 1 + batched.hold_steps(times[j + 1:])
        batched.observe(readings[j + 1:j + m], times[j + 1:j + m])
        got += [batched.voltage] * (m - 1)
        j += m
    assert got == pytest.approx(expected, abs=1e-12)
    assert len(set(expected)) > 5


def test_learned_controller_runs_through_the_main_env():
    env = gym.make("LidarPitch-v0", scenario="empty", controller="learned")
    assert env.unwrapped.controller.kind == "learned" and env.unwrapped.controller.learned is not None
    env.reset(seed=1000)
    action = encode_sweep(-10.0, 10.0, 20.0, env.unwrapped.config.sweep)
    angles = []
    for _ in range(80):  # 4 s
        obs, *_ = env.step(action)
        angles.append(float(obs["pitch"][0]) * 90.0)
    env.close()
    assert max(angles) > 8.0 and min(angles[20:]) < -8.0  # it sweeps between the ends
    assert max(angles) < 12.0 and min(angles) > -12.0
