"""Behaviour cloning (``train.py agent --bc-teacher``, :mod:`training.imitation`): the student's
inputs are the training chain's, the fit reproduces its teacher, and a cloned run ships an agent
that starts where its teacher is."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from lidar_pitch_device.actions import decode_sweep
from lidar_pitch_env.config import EnvConfig
from training import imitation
from training.agent import AgentArgs

REPO = Path(__file__).resolve().parent.parent


class _Counter(gym.Env):
    """Dict observations that count steps (episode lengths 3, 5, 2, ... by seed), to check stacking."""

    observation_space = gym.spaces.Dict({"a": gym.spaces.Box(-1e3, 1e3, (2,), np.float32),
                                         "b": gym.spaces.Box(-1e3, 1e3, (1,), np.float32)})
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self) -> None:
        self.episode = 0

    def _obs(self):
        return {"a": np.array([self.t + 1, 100 * self.episode], np.float32), "b": np.array([-self.t - 1], np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        self.length = (3, 5, 2, 4)[self.episode % 4]
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= self.length, {}


def test_stacked_demonstrations_are_what_vec_frame_stack_gives() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    venv = VecFrameStack(DummyVecEnv([_Counter]), 4)
    raw_env = venv.venv.envs[0]
    stacked, frames, starts = [], {"a": [], "b": []}, []
    obs = venv.reset()
    first = True
    for _ in range(20):
        stacked.append({k: x[0].copy() for k, x in obs.items()})
        raw = raw_env._obs()  # the frame under the stack (DummyVecEnv has reset it after an episode's end)
        for k in frames:
            frames[k].append(np.asarray(raw[k]).copy())
        starts.append(first)
        obs, _, dones, _ = venv.step(np.zeros((1, 1), np.float32))
        first = bool(dones[0])
    ours = imitation.stack_frames({k: np.stack(x) for k, x in frames.items()}, np.array(starts), 4)
    for i, row in enumerate(stacked):
        for k in row:
            np.testing.assert_array_equal(ours[k][i], row[k], err_msg=f"step {i}, key {k}")
    assert sum(starts) >= 4  # several episodes, so the zero padding after a reset was checked


def test_discounted_returns_stop_at_episode_ends() -> None:
    rewards = np.array([1.0, 0.0, 2.0, 1.0, 1.0])
    starts = np.array([True, False, False, True, False])
    got = imitation.discounted_returns(rewards, starts, 0.5)
    np.testing.assert_allclose(got, [1.0 + 0.5 * 0.0 + 0.25 * 2.0, 0.0 + 0.5 * 2.0, 2.0, 1.5, 1.0])


def test_demonstration_seeds_are_neither_tuning_nor_evaluation_seeds() -> None:
    for train_seed in (0, 1, 3, 99):
        seeds = imitation.demo_seeds(train_seed, 900)
        assert min(seeds) >= 100_000 and len(set(seeds)) == 900


def test_fit_clones_a_teacher_that_depends_on_the_observation() -> None:
    """A teacher whose command is a function of one input: the fitted mean follows it (far better
    than its mean action), and the exploration noise (log std) is left as it was."""
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    obs_space = gym.spaces.Dict({"x": gym.spaces.Box(-1.0, 1.0, (4,), np.float32)})
    policy = MultiInputActorCriticPolicy(obs_space, gym.spaces.Box(-1.0, 1.0, (3,), np.float32), lambda _: 3e-4,
                                         net_arch={"pi": [32, 32], "vf": [32, 32]}, log_std_init=-2.0)
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (2000, 4)).astype(np.float32)
    actions = np.stack([0.8 * x[:, 0], -0.5 * np.ones(2000), np.tanh(2 * x[:, 1])], axis=1).astype(np.float32)
    values = x[:, 2] * 3.0
    log_std = policy.log_std.detach().clone()
    out = imitation.fit(policy, {"x": x}, actions, values, epochs=40, batch_size=128, lr=3e-3, progress=False)
    assert out["action_mse"] < 0.05 * out["action_mse_of_mean"]
    assert out["value_mse"] < 0.1 * out["value_var"]
    assert torch.equal(policy.log_std, log_std)


@pytest.mark.parametrize("kwargs, match", [
    ({"bc_teacher": "cascade-oracle", "algo": "sac"}, "bc_teacher"),
    ({"bc_teacher": "cascade-oracle", "init_action": "-20,30,12"}, "bc_teacher"),
    ({"bc_teacher": "cascade-oracle", "bc_episodes": 0}, "bc_episodes"),
    ({"bc_teacher": "cascade-oracle", "bc_lr": 0.0}, "bc_lr"),
    ({"bc_anchor_steps": 4}, "bc_anchor_steps"),
    ({"bc_teacher": "cascade-oracle", "bc_anchor_steps": -1}, "bc_anchor_steps"),
    ({"bc_teacher": "cascade-orcale"}, "unknown policy"),  # a typo is refused before any episode
    ({"bc_teacher": "cascade-oracle,lidar"}, "not key=value"),
    ({"pass_features": True}, "pass_features"),  # the scan has no feature head to add the pass to
])
def test_bad_cloning_options(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AgentArgs(**kwargs).validate()


def test_the_anchor_pulls_the_actor_back_to_its_teacher_and_leaves_the_rest() -> None:
    """``--bc-anchor-steps``: after an update (not before the first), the callback's steps lower the
    actor's squared error to the teacher's actions; the critic and the exploration noise stay."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from training.agent import bc_anchor_callback

    class Obs(_Counter):
        action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    norm = VecNormalize(DummyVecEnv([Obs]), norm_obs=False, norm_reward=False)
    model = PPO("MultiInputPolicy", norm, n_steps=16, batch_size=16, policy_kwargs={"net_arch": [16]}, seed=0)
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    n = 400
    frames = {"a": rng.uniform(-5, 5, (n, 2)).astype(np.float32), "b": rng.uniform(-5, 5, (n, 1)).astype(np.float32)}
    actions = np.stack([np.tanh(frames["a"][:, 0]), 0.5 * np.ones(n), -np.tanh(frames["b"][:, 0])], 1).astype(np.float32)
    demos = imitation.Demonstrations(frames, actions, np.zeros(n), np.r_[True, np.zeros(n - 1, bool)], 1, 0.0, [])
    args = AgentArgs(bc_teacher="fixed-24", bc_anchor_steps=40, bc_lr=3e-2, batch_size=64, frame_stack=1)
    callback = bc_anchor_callback(args, demos, norm)
    callback.init_callback(model)

    def error() -> float:
        with torch.no_grad():
            obs = {k: torch.as_tensor(x) for k, x in imitation.student_inputs(norm, demos, 1).items()}
            return float(((model.policy.get_distribution(obs).distribution.mean - torch.as_tensor(actions)) ** 2).mean())

    value_net = [p.detach().clone() for p in model.policy.value_net.parameters()]
    log_std = model.policy.log_std.detach().clone()
    before = error()
    callback.on_rollout_start()  # the first rollout: no update was made, nothing to pull back
    assert error() == before and callback.losses == []
    for _ in range(5):
        callback.on_rollout_start()
    assert len(callback.losses) == 5 and error() < 0.5 * before
    assert all(torch.equal(a, b) for a, b in zip(value_net, model.policy.value_net.parameters()))
    assert torch.equal(model.policy.log_std, log_std)
    norm.close()


def test_priming_gives_the_student_the_chain_s_normalised_inputs() -> None:
    """Scan observations: VecNormalize's statistics are set from the demonstrations, the student's
    inputs are ``VecNormalize.normalize_obs`` of them (then stacked), and the rewards are scaled as
    VecNormalize scales them."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    class Scans(_Counter):
        observation_space = gym.spaces.Dict({"scan": gym.spaces.Box(0.0, 1.0, (5,), np.float32),
                                             "pitch": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)})

    norm = VecNormalize(DummyVecEnv([Scans]), norm_obs_keys=["scan"], gamma=0.9)
    rng = np.random.default_rng(1)
    n = 50
    frames = {"scan": rng.uniform(0, 1, (n, 5)).astype(np.float32), "pitch": rng.uniform(-1, 1, (n, 2)).astype(np.float32)}
    starts = np.zeros(n, dtype=bool)
    starts[[0, 20, 35]] = True
    demos = imitation.Demonstrations(frames, np.zeros((n, 3), np.float32), rng.uniform(0, 2, n), starts, 3, 0.0, [])
    rewards = imitation.prime_normalisation(norm, demos, 0.9)
    np.testing.assert_allclose(norm.obs_rms["scan"].mean, frames["scan"].mean(axis=0), rtol=1e-3)
    assert "pitch" not in norm.obs_rms  # not a normalised key: no statistics, passed through
    np.testing.assert_allclose(rewards, norm.normalize_reward(demos.rewards), rtol=1e-6)
    inputs = imitation.student_inputs(norm, demos, 2)
    expected = norm.normalize_obs({k: x.copy() for k, x in frames.items()})
    np.testing.assert_allclose(inputs["scan"][:, -5:], expected["scan"], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(inputs["pitch"][:, -2:], frames["pitch"])
    np.testing.assert_array_equal(inputs["scan"][20, :5], 0.0)  # an episode start: zeros before it


@pytest.mark.slow
def test_a_cloned_agent_starts_at_its_teacher(tmp_path: Path) -> None:
    """``--bc-teacher fixed-24`` on the oracle features with the pass state, with a DAgger round:
    the run writes bc_agent.pt and its record (the longer feature layout), evaluates the clone
    first, and the clone, loaded as ``sb3-oracle``, commands fixed-24's sweep on a fresh episode."""
    from experiments.episodes import make_env
    from policies import load_policy

    cmd = [sys.executable, "train.py", "agent", "--features", "oracle", "--bc-teacher", "fixed-24",
           "--bc-episodes", "4", "--bc-epochs", "60", "--timesteps", "64", "--runs-dir", str(tmp_path), "--n-envs", "1",
           "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1", "--eval-freq", "64", "--checkpoint-freq", "64",
           "--episode-seconds", "2", "--scenarios", "paper-1ms,paper-3ms", "--eval-scenarios", "paper-3ms",
           "--net-arch", "32,32", "--no-progress-bar", "--log-std-init", "-2",
           "--bc-dagger-rounds", "1", "--bc-dagger-episodes", "2", "--pass-features"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "LidarPitch-v0__ppo__1"
    record = json.loads((run / "config.json").read_text())["behaviour_cloning"]
    # four teacher episodes, then one DAgger round of two with the clone driving
    assert record["teacher"] == "fixed-24" and record["episodes"] == 6 and record["steps"] == 240
    assert record["seeds"] == [101_000, 101_005]
    (dagger,) = record["dagger_rounds"]
    assert dagger["episodes"] == 2 and dagger["action_mse_on_new"] < 0.05
    curve = (run / "learning_curve.csv").read_text().splitlines()
    assert len(curve) >= 3 and curve[1].startswith("1.0,")  # the clone's evaluation, then PPO's
    payload = torch.load(run / "bc_agent.pt", weights_only=True)
    assert payload["config"]["timesteps"] == 0 and payload["config"]["bc_teacher"] == "fixed-24"
    assert payload["config"]["feature_layout"]["head_fields"][-2:] == ["pass_direction", "pass_start"]
    clone = load_policy("sb3-oracle", path=run / "bc_agent.pt")
    assert clone.extractor.pass_state
    env = make_env("paper-1ms", 1.0)
    obs, info = env.reset(seed=150)
    clone.reset()
    clone.observe_info(info)
    commands = []
    for _ in range(20):
        action = clone.act(obs)
        commands.append(decode_sweep(np.clip(action, -1, 1), EnvConfig().sweep))
        obs, _, _, _, info = env.step(action)
        clone.observe_info(info)
    env.close()
    lo, hi, speed = np.degrees(np.median(np.array(commands), axis=0))
    assert lo == pytest.approx(-20.0, abs=2.5)
    assert hi == pytest.approx(30.0, abs=2.5)
    assert speed == pytest.approx(24.0, abs=2.5)


@pytest.mark.slow  # the camera and the detector in the loop, twice (student's features, teacher)
def test_cascade_demonstrations_on_the_real_mtrs_features() -> None:
    """``--features mtrs --bc-teacher cascade`` (how ``models/agent_mtrs.pt`` was made): the student
    records the MTRS features the training chain gives, and the teacher acts on the raw camera
    observation exactly as ``cascade`` alone does on the same episode."""
    from dataclasses import replace

    from experiments.episodes import make_env
    from lidar_pitch_device.config import DeviceConfig
    from policies import load_policy
    from training.agent import make_training_env

    args = AgentArgs(features="mtrs", bc_teacher="cascade", episode_seconds=1.0, scenarios="paper-3ms", seed=2)
    demos = imitation.collect(args, "cascade", 1, progress=False)
    steps = len(demos.actions)
    assert steps == 20 and demos.episodes == 1 and demos.starts.tolist() == [True] + [False] * 19
    student = make_training_env(["paper-3ms"], 1.0, False, "mtrs", "none")
    space = student.observation_space
    student.close()
    assert set(demos.frames) == set(space.spaces)  # the feature wrapper's observation, key for key
    for key, x in demos.frames.items():
        assert x.shape == (steps, *space[key].shape)
    assert demos.frames["mask"].any()  # the MTRS found the runner
    teacher = load_policy("cascade")
    device = DeviceConfig()  # the camera at the cascade's rate, as evaluate.py runs it
    device = replace(device, camera=replace(device.camera, frame_rate_hz=teacher.camera_frame_rate_hz))
    env = make_env("paper-3ms", 1.0, camera=True, device=device)
    obs, _ = env.reset(seed=imitation.demo_seeds(2, 1)[0])
    teacher.reset()
    alone = []
    for _ in range(steps):
        action = np.clip(np.asarray(teacher.act(obs), np.float32).reshape(-1), -1.0, 1.0)
        alone.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
    env.close()
    np.testing.assert_array_equal(demos.actions, np.stack(alone))


def test_the_student_actor_acts_as_the_fit_sees_it() -> None:
    """DAgger's driver (:class:`training.imitation.StudentActor`) normalises and stacks live what
    :func:`student_inputs` gives the fit in one batch: the same actions, step for step, across
    episode starts."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    norm = VecNormalize(DummyVecEnv([_Counter]), norm_obs_keys=["a"], norm_reward=False)
    rng = np.random.default_rng(3)
    n = 30
    frames = {"a": rng.uniform(-5, 5, (n, 2)).astype(np.float32), "b": rng.uniform(-5, 5, (n, 1)).astype(np.float32)}
    starts = np.zeros(n, dtype=bool)
    starts[[0, 7, 8, 19]] = True
    demos = imitation.Demonstrations(frames, np.zeros((n, 3), np.float32), np.zeros(n), starts, 4, 0.0, [])
    imitation.prime_normalisation(norm, demos, 0.99)

    class Stacked(_Counter):
        observation_space = gym.spaces.Dict({"a": gym.spaces.Box(-1e3, 1e3, (6,), np.float32),
                                             "b": gym.spaces.Box(-1e3, 1e3, (3,), np.float32)})
        action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    model = PPO("MultiInputPolicy", DummyVecEnv([Stacked]), n_steps=16, batch_size=16, seed=0,
                policy_kwargs={"net_arch": [16]})
    inputs = imitation.student_inputs(norm, demos, 3)
    batch, _ = model.policy.predict(inputs, deterministic=True)
    actor = imitation.StudentActor(model.policy, norm, 3)
    live = []
    for i in range(n):
        if starts[i]:
            actor.reset()
        live.append(actor.act({k: x[i] for k, x in frames.items()}))
    np.testing.assert_allclose(np.stack(live), np.clip(batch, -1, 1), rtol=1e-5, atol=1e-6)
    norm.close()


def test_dagger_records_the_teacher_s_labels_on_the_student_s_states() -> None:
    """With a student driving, every step's label is still the teacher's action, the states are
    the student's (another trajectory than the teacher's own on the same seed), and the episodes
    go on from ``first``."""
    args = AgentArgs(features="oracle", episode_seconds=1.5, scenarios="paper-1ms", seed=3)

    class Slow:  # a student that always asks for a 5 deg/s sweep over a narrow band
        def reset(self) -> None:
            pass

        def act(self, obs):
            from lidar_pitch_device.actions import encode_sweep

            return np.asarray(encode_sweep(-2.0, 2.0, 5.0, EnvConfig().sweep), np.float32)

    own = imitation.collect(args, "fixed-24", 1, progress=False, first=5)
    led = imitation.collect(args, "fixed-24", 1, progress=False, student=Slow(), first=5)
    np.testing.assert_array_equal(led.actions, own.actions)  # fixed-24's labels either way
    assert 0 < own.wall_s < 600 and 0 < led.wall_s < 600
    assert len(led.actions) == len(own.actions) == 30
    assert not np.array_equal(led.frames["head"], own.frames["head"])  # but the head went elsewhere
    assert imitation.demo_seeds(3, 1, first=5) == [imitation.DEMO_SEED_BASE + 3005]
    with pytest.raises(ValueError, match="at most 1000"):
        imitation.demo_seeds(3, 10, first=995)
    both = imitation.join(own, led)
    assert both.episodes == 2 and both.starts.sum() == 2 and len(both.actions) == 60


def test_a_student_can_start_from_a_trained_agent_of_the_same_chain(tmp_path: Path) -> None:
    """``--bc-init``: the start's weights and observation statistics are loaded into the new model,
    priming then leaves those statistics alone, and a checkpoint of another chain (another frame
    stack) is refused naming the difference, before any episode."""
    from policies.sb3_agent import save_checkpoint
    from training.agent import agent_config, build_vec_envs, make_model, wrap_chain

    def chain(seed: int, frame_stack: int = 0):
        args = AgentArgs(net_arch="16,16", n_envs=1, scenarios="paper-1ms", eval_scenarios="paper-1ms",
                         episode_seconds=1.0, seed=seed, frame_stack=frame_stack, log_std_init=-1.5)
        base, eval_base, frame_space = build_vec_envs(args, tmp_path / f"run{seed}-{frame_stack}", append=False)
        eval_base.close()
        env, norm = wrap_chain(base, args, training=True)
        model = make_model(args, env, tmp_path / "tb")
        return args, model, norm, agent_config(args, model, frame_space, 0), env

    _, donor, donor_norm, donor_cfg, donor_env = chain(seed=2)
    rng = np.random.default_rng(0)
    for key in donor_norm.norm_obs_keys:
        rms = donor_norm.obs_rms[key]
        rms.mean = rng.normal(size=rms.mean.shape)
        rms.var = rng.uniform(0.5, 2.0, size=rms.var.shape)
        rms.count = 123.0
    path = save_checkpoint(tmp_path / "donor.pt", donor.policy, donor_cfg, donor_norm)
    args, model, norm, cfg, env = chain(seed=1)
    assert not torch.equal(model.policy.action_net.weight, donor.policy.action_net.weight)
    record = imitation.load_start(str(path), model.policy, norm, cfg)
    for (name, mine), theirs in zip(model.policy.state_dict().items(), donor.policy.state_dict().values()):
        assert torch.equal(mine, theirs), name
    for key in norm.norm_obs_keys:
        np.testing.assert_array_equal(norm.obs_rms[key].mean, donor_norm.obs_rms[key].mean)
        np.testing.assert_array_equal(norm.obs_rms[key].var, donor_norm.obs_rms[key].var)
    assert record["path"] == str(path) and len(record["sha256"]) == 64
    frames = {k: rng.uniform(0, 1, (10, *s.shape)).astype(np.float32) for k, s in norm.observation_space.spaces.items()}
    starts = np.zeros(10, dtype=bool)
    starts[0] = True
    demos = imitation.Demonstrations(frames, np.zeros((10, 3), np.float32), np.ones(10), starts, 1, 0.0, [])
    imitation.prime_normalisation(norm, demos, 0.99, observations=False)
    for key in norm.norm_obs_keys:  # the start's statistics stay; the returns' are the demonstrations'
        np.testing.assert_array_equal(norm.obs_rms[key].mean, donor_norm.obs_rms[key].mean)
    assert norm.ret_rms.count > 1
    _, other, other_norm, other_cfg, other_env = chain(seed=3, frame_stack=2)
    with pytest.raises(ValueError, match="frame_stack"):
        imitation.load_start(str(path), other.policy, other_norm, other_cfg)
    for e in (donor_env, env, other_env):
        e.close()
    with pytest.raises(ValueError, match="bc_init"):
        AgentArgs(bc_init=str(path)).validate()  # without a teacher
    with pytest.raises(ValueError, match="bc_init"):
        AgentArgs(bc_teacher="fixed-12", bc_init=str(tmp_path / "missing.pt")).validate()


def test_the_changed_weight_marks_where_the_teacher_leaves_its_start_and_the_fit_follows_it() -> None:
    """``--bc-changed-weight``: rows where the teacher's action differs from the frozen start's get the
    weight, the others 1; the weighted loss is the weighted mean; and a fit that must trade two
    conflicting sets of rows fits the weighted set closer."""
    import copy

    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    space = gym.spaces.Dict({"x": gym.spaces.Box(-1.0, 1.0, (1,), np.float32)})
    policy = MultiInputActorCriticPolicy(space, gym.spaces.Box(-1.0, 1.0, (3,), np.float32), lambda _: 1e-3,
                                         net_arch={"pi": [], "vf": []})  # a linear policy: it cannot fit both
    with torch.no_grad():
        policy.action_net.bias[1] = 1.5  # a mean past the action space's edge: it commands +1
    start = copy.deepcopy(policy)
    inputs = {"x": np.ones((40, 1), np.float32)}  # one input, two answers
    with torch.no_grad():
        mine = start.get_distribution({"x": torch.ones(40, 1)}).distribution.mean.numpy()
    assert mine[0, 1] > 1.05
    actions = np.clip(mine, -1.0, 1.0)  # the teacher's actions are clipped: +1 is the start's command
    actions[:10] += np.array([0.5, 0.0, 0.0], np.float32)  # the teacher changes a quarter of the rows
    actions[10:12] += 0.01  # under the 0.05 tolerance: not a change
    w = imitation.changed_weights(start, inputs, actions, 10.0)
    np.testing.assert_array_equal(w, np.r_[np.full(10, 10.0), np.ones(30)])
    batch = {"x": torch.ones(40, 1)}
    err = ((torch.as_tensor(mine) - torch.as_tensor(actions)) ** 2).mean(dim=1)  # the loss sees the mean, unclipped
    wt = torch.as_tensor(w, dtype=torch.float32)
    with torch.no_grad():
        weighted_loss = float(imitation.action_loss(start, batch, torch.as_tensor(actions), wt))
        plain_loss = float(imitation.action_loss(start, batch, torch.as_tensor(actions)))
    assert weighted_loss == pytest.approx(float((wt * err).sum() / wt.sum()), rel=1e-5)
    assert plain_loss == pytest.approx(float(err.mean()), rel=1e-5)
    values = np.zeros(40)
    plain, weighted = copy.deepcopy(policy), copy.deepcopy(policy)
    imitation.fit(plain, inputs, actions, values, epochs=200, batch_size=40, lr=1e-2, progress=False)
    imitation.fit(weighted, inputs, actions, values, epochs=200, batch_size=40, lr=1e-2, progress=False, weights=w)
    with torch.no_grad():
        got_plain = plain.get_distribution(batch).distribution.mean[0, 0].item()
        got_weighted = weighted.get_distribution(batch).distribution.mean[0, 0].item()
    # the mean of the two answers, 1 : 3 unweighted and 10 : 3 weighted
    assert got_plain == pytest.approx(mine[0, 0] + 0.5 * 10 / 40, abs=0.02)
    assert got_weighted == pytest.approx(mine[0, 0] + 0.5 * 100 / 130, abs=0.02)
    with pytest.raises(ValueError, match="bc_changed_weight"):
        AgentArgs(bc_teacher="fixed-12", bc_changed_weight=3.0).validate()  # needs a start to differ from
