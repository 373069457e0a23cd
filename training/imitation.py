"""Behaviour cloning: start a PPO agent from a teacher policy's demonstrations (``--bc-teacher``).

PPO started from a fixed command stays near it (the learned-planner notes, sessions 6-8): the
reward of one 20 s episode is a handful of sweeps' scores, and the gradient cannot find the
bionic range from a full-range start in an hour. A standard remedy (DQfD, AlphaStar, "learning
by cheating") is to clone a teacher first and let reinforcement learning improve on it. Here:

1. :func:`collect` runs the teacher (any registered sweep policy, e.g. ``cascade-oracle``, which
   reads ``info["ground_truth"]``: training data, never a runtime input of the student) on the
   training mix from demonstration seeds (``DEMO_SEED_BASE`` on, outside both the tuning seeds
   100-199 and the report's 1000+), and records what the student sees at each step (the
   training chain's observation: the features or the scan, normalised and frame-stacked exactly
   as :func:`training.agent.wrap_chain` does it, with the student's feature noise), the
   teacher's action and the reward;
2. :func:`fit` regresses the policy's mean action on the teacher's action (mean squared error)
   and the value head on the demonstrations' discounted, normalised returns, so PPO starts with
   a critic that knows the teacher's returns rather than a random one (a random critic's
   advantages would push the clone off its teacher in the first updates).

The observation statistics of ``VecNormalize`` (scan observations) and its return statistics are
set from the demonstrations before the fit, so the student is fitted on the inputs it will get.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: Demonstration episode ``i`` of a training with ``--seed s`` is reset with seed
#: ``DEMO_SEED_BASE + 1000 * s + i``: never a tuning (100-199) or an evaluation (1000-9999) seed.
DEMO_SEED_BASE = 100_000
#: Demonstration episodes a training seed can have (its seeds' span: the next seed's start).
EPISODES_PER_SEED = 1000


@dataclass
class Demonstrations:
    """What the student saw (raw frames, before normalisation and stacking), what the teacher did."""

    frames: dict[str, np.ndarray]  # key -> (N, ...) one row per step
    actions: np.ndarray  # (N, 3) the teacher's sweep actions, in [-1, 1]
    rewards: np.ndarray  # (N,)
    starts: np.ndarray  # (N,) True at an episode's first step
    episodes: int
    wall_s: float
    teacher_q: list[float]  # each episode's final Q


def demo_seeds(train_seed: int, episodes: int, first: int = 0) -> list[int]:
    """Seeds of demonstration episodes ``first`` to ``first + episodes - 1`` of a training's seed
    (at most :data:`EPISODES_PER_SEED`, so that two trainings' seeds never meet)."""
    if not (0 <= first and first + episodes <= EPISODES_PER_SEED):
        raise ValueError(f"demonstrations: at most {EPISODES_PER_SEED} episodes a training seed, "
                         f"asked for {first} + {episodes}")
    return [DEMO_SEED_BASE + EPISODES_PER_SEED * int(train_seed) + first + i for i in range(episodes)]


class StudentActor:
    """The student acting on the training chain's observation, live: ``VecNormalize``'s
    observation statistics, then the frame stack (zeros before the episode's first frame, newest
    last), then the policy's mean action: what :func:`student_inputs` gives the fit, one step at
    a time (DAgger's rounds drive the env with it)."""

    def __init__(self, policy: Any, norm: Any, n_stack: int) -> None:
        self.policy, self.norm, self.n_stack = policy, norm, int(n_stack)
        self._history: list[dict[str, np.ndarray]] = []

    def reset(self) -> None:
        self._history = []

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        frame = self.norm.normalize_obs({k: np.asarray(x)[None] for k, x in obs.items()})
        self._history = (self._history + [frame])[-self.n_stack:]
        pad = self.n_stack - len(self._history)
        stacked = {k: np.concatenate([np.zeros_like(frame[k])] * pad + [h[k] for h in self._history], axis=-1)
                   if self.n_stack > 1 else frame[k] for k in frame}
        action, _ = self.policy.predict(stacked, deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float32).reshape(-1), -1.0, 1.0)


def join(a: Demonstrations, b: Demonstrations) -> Demonstrations:
    """Two sets of demonstrations as one (DAgger aggregates every round's)."""
    return Demonstrations({k: np.concatenate([a.frames[k], b.frames[k]]) for k in a.frames},
                          np.concatenate([a.actions, b.actions]), np.concatenate([a.rewards, b.rewards]),
                          np.concatenate([a.starts, b.starts]), a.episodes + b.episodes, a.wall_s + b.wall_s,
                          [*a.teacher_q, *b.teacher_q])


class _RawTap:
    """Holds the raw observation and info of the env under the feature wrapper (for the teacher)."""

    def __init__(self) -> None:
        self.obs: Any = None
        self.info: dict[str, Any] = {}


def _tapped_env(args: Any, scenario: str, tap: _RawTap) -> Any:
    """The training env of one scenario with the raw observation tapped under the features."""
    import gymnasium as gym

    from training.agent import make_training_env

    class Tap(gym.Wrapper):
        def reset(self, **kw: Any) -> Any:
            obs, info = self.env.reset(**kw)
            tap.obs, tap.info = obs, info
            return obs, info

        def step(self, action: Any) -> Any:
            out = self.env.step(action)
            tap.obs, tap.info = out[0], out[4]
            return out

    return make_training_env([scenario], args.episode_seconds, args.camera, args.features, args.feature_noise,
                             inner=Tap, pass_state=getattr(args, "pass_features", False))


def collect(args: Any, teacher_name: str, episodes: int, progress: bool = True, student: StudentActor | None = None,
            first: int = 0) -> Demonstrations:
    """Run ``teacher_name`` for ``episodes`` episodes of the training mix (scenario ``i % len``),
    from demonstration episode ``first`` on.

    With ``student`` (DAgger, Ross et al. 2011) the student drives and the teacher only labels:
    each step records the student's observation and the teacher's action for it, so the fit
    sees the states the student's own mistakes lead to. ``teacher_q`` is then the student's Q.
    """
    from policies import load_policy
    from policies.registry import parse_policy_spec

    name, options = parse_policy_spec(teacher_name)
    teacher = load_policy(name, **options)
    if teacher.action_type != "sweep":
        raise ValueError(f"bc_teacher: {teacher_name!r} commands {teacher.action_type!r}, the agent sweeps")
    if teacher.requires_camera and not (args.camera or args.features == "mtrs"):
        raise ValueError(f"bc_teacher: {teacher_name!r} needs the camera, which this training's env does not render")
    scenarios = args.scenario_list
    frames: dict[str, list[np.ndarray]] = {}
    actions, rewards, starts, qs = [], [], [], []
    start = time.time()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc=f"{'DAgger' if student else 'demonstrations'} ({teacher_name})", unit="episode")
    envs: dict[str, tuple[Any, _RawTap]] = {}
    try:
        for i, seed in enumerate(demo_seeds(args.seed, episodes, first)):
            scenario = scenarios[(first + i) % len(scenarios)]
            if scenario not in envs:
                tap = _RawTap()
                envs[scenario] = (_tapped_env(args, scenario, tap), tap)
            env, tap = envs[scenario]
            obs, _ = env.reset(seed=seed)
            teacher.reset()
            teacher.observe_info(tap.info)
            if student is not None:
                student.reset()
            done, episode_start = False, True
            while not done:
                action, _ = teacher.predict(tap.obs, deterministic=True)
                action = np.clip(np.asarray(action, dtype=np.float32).reshape(-1), -1.0, 1.0)
                for key, x in obs.items():
                    frames.setdefault(key, []).append(np.asarray(x).copy())
                driven = action if student is None else student.act(obs)
                obs, reward, terminated, truncated, info = env.step(driven)
                teacher.observe_info(tap.info)
                actions.append(action)
                rewards.append(float(reward))
                starts.append(episode_start)
                episode_start = False
                done = terminated or truncated
            q = info.get("scan_quality")
            qs.append(float("nan") if q is None else float(q))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        for env, _ in envs.values():
            env.close()
    return Demonstrations({k: np.stack(x) for k, x in frames.items()}, np.stack(actions), np.asarray(rewards),
                          np.asarray(starts, dtype=bool), episodes, time.time() - start, qs)


def stack_frames(frames: dict[str, np.ndarray], starts: np.ndarray, n_stack: int) -> dict[str, np.ndarray]:
    """``VecFrameStack``'s observation for each row: the last ``n_stack`` frames of its episode on
    the last axis, newest last, zeros before the episode's first frame."""
    out = {}
    episode = np.cumsum(starts)  # the episode each row belongs to
    for key, x in frames.items():
        n = len(x)
        parts = []
        for lag in range(n_stack - 1, -1, -1):  # oldest first
            shifted = np.zeros_like(x)
            if lag < n:
                shifted[lag:] = x[:n - lag]
                same = np.zeros(n, dtype=bool)
                same[lag:] = episode[lag:] == episode[:n - lag]
                shifted[~same] = 0
            parts.append(shifted)
        out[key] = np.concatenate(parts, axis=-1) if n_stack > 1 else x.copy()
    return out


def discounted_returns(rewards: np.ndarray, starts: np.ndarray, gamma: float) -> np.ndarray:
    """Each step's discounted return to the end of its episode."""
    out = np.zeros(len(rewards))
    acc = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        end = i == len(rewards) - 1 or starts[i + 1]
        acc = rewards[i] + (0.0 if end else gamma * acc)
        out[i] = acc
    return out


def load_start(path: str, policy: Any, norm: Any, config: dict[str, Any]) -> dict[str, Any]:
    """``--bc-init``: load an ``agent.pt``'s weights into the new ``policy`` and its observation
    statistics into ``norm``, after checking that it was trained on the same chain as ``config``
    (this training's: features, frame stack, wrapper order, normalised keys, network, spaces).
    Returns what the run's config records of it (path, SHA-256, its own teacher and timesteps)."""
    import hashlib

    from policies.sb3_agent import load_checkpoint

    payload = load_checkpoint(path)
    theirs = payload["config"]
    for key in ("algo", "features", "frame_stack", "wrapper_order", "norm_obs_keys", "policy_kwargs",
                "observation_space", "frame_observation_space", "action_space", "camera"):
        mine = json_like(config.get(key))
        if json_like(theirs.get(key)) != mine:
            raise ValueError(f"bc_init: {path} was trained with {key} = {theirs.get(key)!r}, this training has {mine!r}")
    policy.load_state_dict(payload["policy_state_dict"], strict=True)
    for key in norm.norm_obs_keys or []:
        rms, saved = norm.obs_rms[key], payload["obs_rms"][key]
        rms.mean = saved["mean"].numpy().astype(np.float64).copy()
        rms.var = saved["var"].numpy().astype(np.float64).copy()
        rms.count = float(saved["count"])
    norm.clip_obs, norm.epsilon = float(payload["clip_obs"]), float(payload["epsilon"])
    return {"path": str(path), "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest(),
            "bc_teacher": theirs.get("bc_teacher"), "timesteps": theirs.get("timesteps"), "seed": theirs.get("seed")}


def json_like(value: Any) -> Any:
    """``value`` as JSON would give it back (tuples as lists), for comparing configurations."""
    import json

    return json.loads(json.dumps(value))


def prime_normalisation(norm: Any, demos: Demonstrations, gamma: float, observations: bool = True) -> np.ndarray:
    """Set ``VecNormalize``'s observation statistics (its keys; not with ``observations=False``,
    a start's own statistics kept) and return statistics from the demonstrations, as if it had
    watched them; return the normalised rewards."""
    for key in (norm.norm_obs_keys or []) if observations else []:
        norm.obs_rms[key].update(demos.frames[key])
    running = np.zeros(len(demos.rewards))  # VecNormalize's running return: returns * gamma + reward
    acc = 0.0
    for i, (r, s) in enumerate(zip(demos.rewards, demos.starts)):
        acc = r + (0.0 if s else gamma * acc)
        running[i] = acc
    if norm.norm_reward:
        norm.ret_rms.update(running)
    return norm.normalize_reward(demos.rewards)  # unchanged (as float32) without reward normalisation


def student_inputs(norm: Any, demos: Demonstrations, n_stack: int) -> dict[str, np.ndarray]:
    """The observations the policy gets for the demonstrations (normalise, then stack: PPO's chain)."""
    return stack_frames(norm.normalize_obs(demos.frames), demos.starts, n_stack)


def action_loss(policy: Any, batch: dict[str, Any], actions: Any, weights: Any = None) -> Any:
    """The squared error (mean over the batch and the action's dimensions, a torch scalar) of the
    policy's mean action to ``actions``: the clone's loss, in :func:`fit` and in PPO's anchor.
    ``weights`` (one per row): the weighted mean over the batch instead."""
    err = ((policy.get_distribution(batch).distribution.mean - actions) ** 2).mean(dim=-1)
    if weights is None:
        return err.mean()
    return (weights * err).sum() / weights.sum()


def changed_weights(start_policy: Any, inputs: dict[str, np.ndarray], actions: np.ndarray, weight: float,
                    tolerance: float = 0.05, batch_size: int = 4096) -> np.ndarray:
    """``--bc-changed-weight``: per row, ``weight`` where the teacher's action differs from what the
    start (``--bc-init``'s agent, frozen) commands on the same input (its mean action clipped to
    [-1, 1], as the teacher's are) by more than ``tolerance`` in some dimension, else 1. The fit then
    spends its effort where the teacher asks for something new, and keeps the start where the two agree."""
    import torch

    out = np.ones(len(actions))
    with torch.no_grad():
        for a in range(0, len(actions), batch_size):
            batch = {k: torch.as_tensor(x[a:a + batch_size], dtype=torch.float32) for k, x in inputs.items()}
            mine = np.clip(start_policy.get_distribution(batch).distribution.mean.numpy(), -1.0, 1.0)
            changed = np.abs(mine - actions[a:a + batch_size]).max(axis=1) > tolerance
            out[a:a + batch_size][changed] = float(weight)
    return out


def action_error(policy: Any, norm: Any, demos: Demonstrations, n_stack: int, batch_size: int = 4096) -> float:
    """The policy's mean action's squared error to the teacher's on ``demos`` (mean over steps and
    the action's dimensions): how well a student does on states it was not fitted on."""
    import torch

    inputs = student_inputs(norm, demos, n_stack)
    total = 0.0
    with torch.no_grad():
        for a in range(0, len(demos.actions), batch_size):
            batch = {k: torch.as_tensor(x[a:a + batch_size], dtype=torch.float32) for k, x in inputs.items()}
            actions = torch.as_tensor(demos.actions[a:a + batch_size], dtype=torch.float32)
            total += float(action_loss(policy, batch, actions)) * len(actions)  # the batch's mean, weighted
    return total / max(len(demos.actions), 1)


def fit(policy: Any, inputs: dict[str, np.ndarray], actions: np.ndarray, value_targets: np.ndarray,
        epochs: int, batch_size: int = 256, lr: float = 1e-3, value_weight: float = 0.5, seed: int = 0,
        progress: bool = True, weights: np.ndarray | None = None) -> dict[str, float]:
    """Fit the policy's mean action to ``actions`` and its value to ``value_targets`` (MSE; the
    action's weighted by ``weights``, one per row, when given); returns the final losses on the
    whole set and, per action dimension, the mean squared error (unweighted)."""
    import torch

    rng = np.random.default_rng(seed)
    n = len(actions)
    params = [p for name, p in policy.named_parameters() if name != "log_std"]  # the exploration noise stays
    opt = torch.optim.Adam(params, lr=lr)
    obs_t = {k: torch.as_tensor(x, dtype=torch.float32) for k, x in inputs.items()}
    act_t = torch.as_tensor(actions, dtype=torch.float32)
    val_t = torch.as_tensor(value_targets, dtype=torch.float32)
    w_t = None if weights is None else torch.as_tensor(weights, dtype=torch.float32)
    policy.set_training_mode(True)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=epochs, desc="behaviour cloning", unit="epoch")
    for _ in range(epochs):
        order = rng.permutation(n)
        for a in range(0, n, batch_size):
            idx = torch.as_tensor(order[a:a + batch_size])
            batch = {k: x[idx] for k, x in obs_t.items()}
            value = policy.predict_values(batch).reshape(-1)
            w = None if w_t is None else w_t[idx]
            loss = action_loss(policy, batch, act_t[idx], w) + value_weight * ((value - val_t[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    policy.set_training_mode(False)
    with torch.no_grad():
        mean = policy.get_distribution(obs_t).distribution.mean
        value = policy.predict_values(obs_t).reshape(-1)
    per_dim = ((mean - act_t) ** 2).mean(dim=0).tolist()
    return {"action_mse": float(np.mean(per_dim)), "action_mse_per_dim": [float(x) for x in per_dim],
            "value_mse": float(((value - val_t) ** 2).mean()),
            "action_mse_of_mean": float(((act_t - act_t.mean(dim=0)) ** 2).mean()),
            "value_var": float(val_t.var()) if n > 1 else math.nan}


__all__ = ["DEMO_SEED_BASE", "EPISODES_PER_SEED", "Demonstrations", "StudentActor", "action_error", "action_loss", "changed_weights", "collect", "demo_seeds",
           "discounted_returns", "fit", "join", "json_like", "load_start", "prime_normalisation", "stack_frames", "student_inputs"]
