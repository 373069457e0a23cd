"""``python train.py agent``: the Stable-Baselines3 baseline (PPO by default) on ``LidarPitch-v0``.

The agent commands sweeps (``Box(-1, 1, (3,))``: two ends and a speed) from the env's Dict
observation (scan, pitch, encoder counts; the camera image with ``--camera``), through
``MultiInputPolicy``. One scan does not show how fast a person moves, so the last
``--frame-stack`` observations are stacked (``VecFrameStack``; RecurrentPPO's LSTM holds the
history instead). Observations and rewards are normalised (``VecNormalize``); it trains across
a mix of scenarios, each episode drawing one, in ``--n-envs`` processes (``SubprocVecEnv``).

    python train.py agent                                  # PPO, seed 1, the default budget
    python train.py agent --algo recurrent-ppo --timesteps 200000
    python train.py agent --timesteps 500000 --resume      # go on from the latest checkpoint
    python train.py agent --features oracle --bc-teacher cascade-oracle   # clone a teacher, then PPO

The run folder ``runs/LidarPitch-v0__<algo>__<seed>/`` holds:

* ``config.json``: the arguments, the command, versions, and every resume;
* ``bc_agent.pt`` with ``--bc-teacher``: the behaviour clone before PPO (:mod:`training.imitation`);
* ``agent.pt`` (final) and ``best_agent.pt`` (best evaluation): self-contained checkpoints,
  weights + configuration + normalisation, loadable with ``torch.load(weights_only=True)``
  (see :mod:`policies.sb3_agent`; ``load_policy("sb3", path=...)``);
* ``learning_curve.csv``: per evaluation, the timesteps, wall time, mean reward and the
  evaluation episodes' scores (TAP, integrity, density, useful ratio, deformation) and the
  lowest and highest seed they were reset with (``eval_seed_min``, ``eval_seed_max``);
  ``evaluations.npz`` (``EvalCallback``'s);
* ``monitor/``: the training episodes (``Monitor`` CSVs, with their final scores);
* ``tb/``: TensorBoard logs;
* ``checkpoints/``: SB3 zips and ``VecNormalize`` pickles, for ``--resume`` only (pickles:
  read only when you ask to resume this run).

Evaluations run one deterministic episode on each ``--eval-scenarios`` scenario, from the same
seeds every time (``--eval-seed + i``: tuning seeds 100-199, never the report's 1000+, and the
same for every training seed, so the runs of several seeds and a search's trials are scored on
the same episodes), so the curve is not noise of the draw.
"""

from __future__ import annotations

import argparse
import ast
import csv
import inspect
import json
import math
import platform
import shlex
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, fields
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from experiments.io import write_json
from lidar_pitch_device import validate as v

ENV_ID = "LidarPitch-v0"
PAPER_SCENARIOS = ("paper-1ms", "paper-3ms", "paper-5ms", "paper-random")
SCORE_KEYS = ("tap", "integrity", "density", "useful_ratio", "deformation", "scan_quality")
ALGOS = ("ppo", "sac", "recurrent-ppo")
FEATURES = ("scan", "oracle", "mtrs")
#: the tuning seeds: a training's evaluation episodes (and so a search's objective) come from these only
TUNING_SEEDS = range(100, 200)
CURVE_COLUMNS = ("timesteps", "wall_s", "episode_s", "mean_reward", "std_reward", "mean_length", *SCORE_KEYS,
                 "eval_seed_min", "eval_seed_max")


@dataclass
class AgentArgs:
    """Arguments of ``train.py agent`` (each field is a ``--flag``; its docstring is its help)."""

    algo: str = "ppo"
    """the algorithm: ppo, sac, or recurrent-ppo (sb3-contrib)"""
    timesteps: int = 300_000
    """total env steps to train for, all envs together (with --resume: the new total)"""
    seed: int = 1
    """seed of torch, numpy, the training envs and the evaluation episodes"""
    scenarios: str = "paper-1ms,paper-3ms,paper-5ms,paper-random,multi-target,static"
    """the training mix, comma-separated: each episode draws one"""
    eval_scenarios: str = "paper-1ms,paper-3ms,paper-5ms,paper-random,multi-target"
    """one deterministic evaluation episode on each, comma-separated, same seeds every time"""
    n_envs: int = 2
    """training envs; more than 1 runs them in SubprocVecEnv processes"""
    frame_stack: int = 0
    """observations stacked as the history (0: 4, or 1 for recurrent-ppo, whose LSTM holds it)"""
    episode_seconds: float = 20.0
    """episode length of training and evaluation episodes (the env's default is 20 s)"""
    camera: bool = False
    """add the head camera's image to the observation (NatureCNN on it; much slower)"""
    features: str = "scan"
    """the observation: scan (the env's own), oracle (ground-truth perception features) or mtrs (the
    cascade's MTRS in the loop: camera, slow); see policies.features"""
    feature_noise: str = "none"
    """oracle features' errors: none, measured (models/mtrs_noise.json) or a noise JSON's path"""
    pass_features: bool = False
    """add the head's pass in progress (direction, start angle) to the features' head state: what
    the partial-pass rule decides on (a teacher like cascade-oracle-pass); --features oracle/mtrs"""
    net_arch: str = "256,256"
    """hidden layer sizes of the actor and of the critic, comma-separated"""
    activation: str = "Tanh"
    """activation of the hidden layers (a torch.nn name: Tanh, ReLU, ...)"""
    learning_rate: float = 3e-4
    """Adam learning rate"""
    gamma: float = 0.99
    """discount factor (0.99: a horizon of about 100 steps, 5 s, a few sweeps)"""
    gae_lambda: float = 0.95
    """GAE lambda (ppo, recurrent-ppo)"""
    n_steps: int = 1024
    """rollout steps per env between updates (ppo, recurrent-ppo)"""
    batch_size: int = 256
    """minibatch size"""
    n_epochs: int = 10
    """passes over each rollout (ppo, recurrent-ppo)"""
    ent_coef: float = 0.0
    """entropy bonus (ppo, recurrent-ppo)"""
    log_std_init: float = 0.0
    """initial log standard deviation of the Gaussian actions (ppo, recurrent-ppo; sac: -3 as SB3's)"""
    clip_range: float = 0.2
    """PPO's clipping of the policy ratio"""
    use_sde: bool = False
    """generalised state-dependent exploration (ppo, recurrent-ppo): the exploration noise is a
    function of the observation whose matrix is drawn again every --sde-sample-freq steps, so an
    exploring range command holds still between draws instead of jumping at every 50 ms step"""
    sde_sample_freq: int = -1
    """with --use-sde: env steps between draws of the noise matrix (-1: once per rollout)"""
    init_action: str = ""
    """the initial policy's mean command, LOW,HIGH,SPEED in deg and deg/s (ppo, recurrent-ppo; e.g.
    -20,30,12: the full-range search sweep); empty: the zero action (a 0.5 deg band at +5 deg, 31 deg/s)"""
    extractor: str = "flatten"
    """the features extractor: flatten (SB3's CombinedExtractor: every key flattened into the MLP) or
    scan-conv (policies.extractors: a 1-D convolution over the stacked scans' beams; --features scan)"""
    bc_teacher: str = ""
    """behaviour cloning first: a registered sweep policy whose demonstrations the new agent is fitted
    to before PPO (e.g. cascade-oracle; training.imitation), with options as NAME,KEY=VALUE,...
    (e.g. cascade-oracle,view=lidar); empty: none"""
    bc_init: str = ""
    """with --bc-teacher: start the student from this agent checkpoint (an agent.pt of this observation,
    frame stack and network) and its observation statistics instead of a new network, so that the
    clone keeps what that agent does wherever the teacher agrees with it (empty: a new network)"""
    bc_changed_weight: float = 1.0
    """with --bc-init: the weight in the clone's loss of the steps where the teacher's action differs from
    the start's (by more than 0.05 in some dimension); the others weigh 1 (1: no weighting)"""
    bc_episodes: int = 120
    """with --bc-teacher: demonstration episodes (the training mix in turn; seeds 100000 + 1000 * seed + i)"""
    bc_epochs: int = 30
    """with --bc-teacher: passes over the demonstrations"""
    bc_lr: float = 1e-3
    """with --bc-teacher: Adam learning rate of the fit"""
    bc_dagger_rounds: int = 0
    """with --bc-teacher: DAgger rounds after the clone (Ross et al. 2011): each runs
    --bc-dagger-episodes more episodes with the student driving and the teacher labelling every
    step, then fits again on all the demonstrations so far (0: the plain clone)"""
    bc_dagger_episodes: int = 0
    """with --bc-dagger-rounds: episodes a round (0: as many as --bc-episodes)"""
    bc_anchor_steps: int = 0
    """with --bc-teacher: after every PPO update, this many mini-batch steps of the clone's own loss
    (the mean action's squared error to the teacher's, on the demonstrations; Adam at --bc-lr / 10)
    that hold the policy near its teacher while PPO looks for better (0: none; the PPO+BC of
    DAPG and of "Overcoming exploration with demonstrations", alternated rather than summed)"""
    target_kl: float = 0.0
    """stop a PPO update's epochs early past this KL divergence (0: no limit)"""
    buffer_size: int = 30_000
    """replay buffer size (sac; stacked observations: mind the memory)"""
    learning_starts: int = 5_000
    """random steps before learning (sac)"""
    train_freq: int = 8
    """env steps between gradient phases (sac)"""
    gradient_steps: int = 4
    """gradient steps per phase (sac)"""
    eval_freq: int = 20_000
    """env steps between evaluations (all envs together)"""
    eval_seed: int = 100
    """seed of the first evaluation episode (the i-th scenario's is --eval-seed + i); all of them
    tuning seeds, 100-199"""
    checkpoint_freq: int = 50_000
    """env steps between checkpoints (all envs together)"""
    max_minutes: float = 0.0
    """stop training after this wall time, keeping what was learnt (0: no limit)"""
    runs_dir: str = "runs"
    """folder of the run folders"""
    run_name: str = ""
    """run folder name (default: LidarPitch-v0__<algo>__<seed>)"""
    resume: bool = False
    """go on from the run folder's latest checkpoint up to --timesteps"""
    ship: str = ""
    """when done, copy agent.pt and the learning curve (agent_learning_curve.csv) into this folder"""
    torch_threads: int = 1
    """torch threads of the learner (the env processes need the other cores)"""
    start_method: str = "forkserver"
    """multiprocessing start method of SubprocVecEnv (forkserver or spawn)"""
    progress_bar: bool = True
    """show a progress bar (tqdm + rich)"""
    verbose: int = 0
    """SB3 verbosity (0, 1 or 2)"""

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad field."""
        v.one_of(self.algo, ALGOS, "algo")
        v.one_of(self.features, FEATURES, "features")
        v.require(self.features == "oracle" or self.feature_noise == "none", "feature_noise",
                  "only the oracle features take noise")
        v.require(not (self.camera and self.features != "scan"), "camera", "the image goes with --features scan only")
        v.require(not self.pass_features or self.features != "scan", "pass_features", "needs --features oracle or mtrs")
        v.one_of(self.start_method, ("forkserver", "spawn", "fork"), "start_method")
        for name in ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "eval_freq", "checkpoint_freq",
                     "buffer_size", "train_freq", "gradient_steps", "torch_threads"):
            v.require(getattr(self, name) > 0, name, f"must be > 0, got {getattr(self, name)!r}")
        v.require(self.frame_stack >= 0, "frame_stack", f"must be >= 0, got {self.frame_stack!r}")
        v.non_negative(self.target_kl, "target_kl")
        v.positive(self.episode_seconds, "episode_seconds")
        v.non_negative(self.max_minutes, "max_minutes")
        seeds = self.eval_seeds
        v.require(bool(seeds) and seeds[0] in TUNING_SEEDS and seeds[-1] in TUNING_SEEDS, "eval_seed",
                  f"the evaluation seeds must be tuning seeds {TUNING_SEEDS.start}-{TUNING_SEEDS.stop - 1}, "
                  f"got {seeds[0]}-{seeds[-1]}" if seeds else "needs at least one evaluation scenario")
        v.require(bool(self.scenario_list), "scenarios", "needs at least one scenario")
        v.require(bool(self.eval_scenario_list), "eval_scenarios", "needs at least one scenario")
        v.require(all(n > 0 for n in self.hidden), "net_arch", f"sizes must be > 0, got {self.net_arch!r}")
        v.require(not self.use_sde or self.algo != "sac", "use_sde", "only with ppo or recurrent-ppo")
        v.require(self.sde_sample_freq >= -1, "sde_sample_freq", f"must be >= -1, got {self.sde_sample_freq!r}")
        v.require(not self.init_action or self.algo != "sac", "init_action", "only with ppo or recurrent-ppo")
        v.require(not self.bc_teacher or self.algo == "ppo", "bc_teacher", "only with ppo")
        v.require(not (self.bc_teacher and self.init_action), "bc_teacher", "the clone sets the start: not with --init-action")
        v.one_of(self.extractor, ("flatten", "scan-conv"), "extractor")
        v.require(self.extractor != "scan-conv" or (self.features == "scan" and not self.camera), "extractor",
                  "scan-conv reads the scan: only with --features scan and no camera")
        if self.bc_teacher:
            from policies.registry import is_policy_name, parse_policy_spec, policy_names

            teacher, _ = parse_policy_spec(self.bc_teacher)  # a bad KEY=VALUE raises here, before any env
            v.require(is_policy_name(teacher), "bc_teacher",
                      f"unknown policy {teacher!r}; valid: {', '.join(policy_names())}")
        for name in ("bc_episodes", "bc_epochs"):
            v.require(getattr(self, name) > 0, name, f"must be > 0, got {getattr(self, name)!r}")
        v.positive(self.bc_lr, "bc_lr")
        v.require(self.bc_anchor_steps >= 0, "bc_anchor_steps", f"must be >= 0, got {self.bc_anchor_steps!r}")
        v.require(self.bc_dagger_rounds >= 0 and self.bc_dagger_episodes >= 0, "bc_dagger_rounds",
                  f"rounds and episodes must be >= 0, got {self.bc_dagger_rounds!r}, {self.bc_dagger_episodes!r}")
        v.require(not self.bc_dagger_rounds or self.bc_teacher, "bc_dagger_rounds", "needs --bc-teacher")
        total = self.bc_episodes + self.bc_dagger_rounds * (self.bc_dagger_episodes or self.bc_episodes)
        from training.imitation import EPISODES_PER_SEED

        v.require(not self.bc_teacher or total <= EPISODES_PER_SEED, "bc_episodes",
                  f"at most {EPISODES_PER_SEED} demonstration episodes a training seed with the DAgger rounds, "
                  f"got {total}")
        v.require(not self.bc_anchor_steps or self.bc_teacher, "bc_anchor_steps", "needs --bc-teacher")
        v.require(not self.bc_init or self.bc_teacher, "bc_init", "needs --bc-teacher")
        v.require(self.bc_changed_weight >= 1.0, "bc_changed_weight", f"must be >= 1, got {self.bc_changed_weight!r}")
        v.require(self.bc_changed_weight == 1.0 or self.bc_init, "bc_changed_weight", "needs --bc-init")
        v.require(not self.bc_init or Path(self.bc_init).is_file(), "bc_init", f"no checkpoint at {self.bc_init}")
        self.initial_action()

    def initial_action(self) -> np.ndarray | None:
        """``--init-action`` as the sweep action in [-1, 1]^3, or ``None`` when not given."""
        if not self.init_action:
            return None
        from lidar_pitch_device.actions import encode_sweep
        from lidar_pitch_env.config import EnvConfig

        try:
            low, high, speed = (float(x) for x in self.init_action.split(","))
        except ValueError:
            raise ValueError(f"init_action: LOW,HIGH,SPEED (three numbers), got {self.init_action!r}") from None
        limits = EnvConfig().sweep
        v.require(limits.pitch_range_deg[0] <= low < high <= limits.pitch_range_deg[1], "init_action",
                  f"needs {limits.pitch_range_deg[0]:g} <= LOW < HIGH <= {limits.pitch_range_deg[1]:g} deg, "
                  f"got {low:g}, {high:g}")
        v.require(limits.speed_deg_s[0] <= speed <= limits.speed_deg_s[1], "init_action",
                  f"SPEED must be in {limits.speed_deg_s[0]:g}..{limits.speed_deg_s[1]:g} deg/s, got {speed:g}")
        return encode_sweep(low, high, speed, limits)

    @property
    def scenario_list(self) -> list[str]:
        return [s.strip() for s in self.scenarios.split(",") if s.strip()]

    @property
    def eval_scenario_list(self) -> list[str]:
        return [s.strip() for s in self.eval_scenarios.split(",") if s.strip()]

    @property
    def eval_seeds(self) -> list[int]:
        """The evaluation episodes' seeds, one per ``--eval-scenarios`` scenario."""
        return [self.eval_seed + i for i in range(len(self.eval_scenario_list))]

    @property
    def hidden(self) -> list[int]:
        try:
            return [int(n) for n in self.net_arch.split(",") if n.strip()]
        except ValueError:
            raise ValueError(f"net_arch: comma-separated integers, got {self.net_arch!r}") from None

    @property
    def n_stack(self) -> int:
        if self.frame_stack:
            return self.frame_stack
        return 1 if self.algo == "recurrent-ppo" else 4

    @property
    def name(self) -> str:
        return self.run_name or f"{ENV_ID}__{self.algo}__{self.seed}"


# --- dataclass -> argparse ------------------------------------------------------------------------


def _field_docs(cls: type) -> dict[str, str]:
    """The string literal under each field of a dataclass (CleanRL's style of documenting args)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            docs[node.target.id] = nxt.value.value.strip()
    return docs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One ``--flag`` per :class:`AgentArgs` field, its docstring as help."""
    docs = _field_docs(AgentArgs)
    hints = {"algo": {"choices": ALGOS}, "features": {"choices": FEATURES}}
    for f in fields(AgentArgs):
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not MISSING else None
        kind = f.type if isinstance(f.type, type) else {"int": int, "float": float, "str": str, "bool": bool}[f.type]
        help_text = f"{docs.get(f.name, '')} (default: {default!r})"
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=help_text)
        else:
            parser.add_argument(flag, type=kind, default=default, help=help_text, **hints.get(f.name, {}))
    parser.add_argument("--config", type=Path, default=None,
                        help="replay a configuration file (the best_config.json of a --tune search); options given "
                             "here that differ from their defaults win")
    parser.add_argument("--tune", type=int, default=0, metavar="N",
                        help="run N trials of the hyperparameter search on Ray Tune (Optuna, ASHA early stopping on "
                             "the evaluation reward), each a run folder; pip install -e '.[ray]'")
    parser.add_argument("--tune-cpus", type=int, default=0, metavar="N",
                        help="with --tune on a local Ray instance: the CPUs it may use, so at most N / --n-envs "
                             "trials at once (default: all of this machine's)")
    parser.add_argument("--address", default=None,
                        help="with --tune: 'auto' or HOST:PORT runs the trials on a Ray cluster (default: a local "
                             "Ray instance)")


def args_from_namespace(ns: argparse.Namespace) -> AgentArgs:
    """The :class:`AgentArgs` of a parsed namespace (extra attributes, e.g. ``command``, ignored);
    with ``ns.config`` a configuration file's arguments, under the options that differ from their defaults."""
    given = {f.name: getattr(ns, f.name) for f in fields(AgentArgs) if hasattr(ns, f.name)}
    if getattr(ns, "config", None) is not None:
        from training.tune import read_config

        defaults = asdict(AgentArgs())
        given = {**read_config(ns.config, AgentArgs),
                 **{k: x for k, x in given.items() if x != defaults[k]}}
    return AgentArgs(**given)


# --- envs -----------------------------------------------------------------------------------------


def make_training_env(scenarios: list[str], episode_s: float, camera: bool, features: str = "scan",
                      feature_noise: str = "none", inner: Callable[[gym.Env], gym.Env] | None = None,
                      pass_state: bool = False) -> Any:
    """One ``LidarPitch-v0`` (a mix when several scenarios), with ``features`` other than ``scan``
    under :class:`policies.features.PerceptionFeatures` (``pass_state``: with the head's pass in
    progress); ``inner`` wraps the env under the features (behaviour cloning taps the raw
    observation there for its teacher)."""
    from experiments.episodes import make_env

    kwargs: dict[str, Any] = {}
    if features == "mtrs":  # the camera at the cascade's rate
        from dataclasses import replace

        from lidar_pitch_device.config import CameraConfig, DeviceConfig
        from policies.cascade import CascadeConfig

        dev = DeviceConfig()
        kwargs["device"] = replace(dev, camera=replace(CameraConfig(), frame_rate_hz=CascadeConfig().camera_frame_rate_hz))
    env = make_env(scenarios if len(scenarios) > 1 else scenarios[0], episode_s, camera=camera or features == "mtrs",
                   **kwargs)
    if inner is not None:
        env = inner(env)
    if features != "scan":
        from policies.features import PerceptionFeatures, make_extractor

        env = PerceptionFeatures(env, make_extractor(features, noise=feature_noise if features == "oracle" else None,
                                                     pass_state=pass_state))
    return env


def make_monitored_env(scenarios: list[str], episode_s: float, camera: bool, monitor_file: str | None,
                       append: bool, features: str = "scan", feature_noise: str = "none",
                       pass_state: bool = False) -> Any:
    """:func:`make_training_env` in a ``Monitor`` that logs its final scores."""
    from stable_baselines3.common.monitor import Monitor

    env = make_training_env(scenarios, episode_s, camera, features, feature_noise, pass_state=pass_state)
    return Monitor(EpisodeSeed(env), filename=monitor_file, info_keywords=SCORE_KEYS, override_existing=not append)


class EpisodeSeed(gym.Wrapper):
    """Puts the seed the episode was reset with into every step's ``info["episode_seed"]`` (-1: an
    unseeded reset, which goes on from the previous episode's generator), so the learning curve
    records which seeds its evaluation episodes were drawn from."""

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        self._episode_seed = -1 if seed is None else int(seed)
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "episode_seed": getattr(self, "_episode_seed", -1)}


def _norm_keys(camera: bool, features: str = "scan") -> list[str]:
    """The observation keys ``VecNormalize`` scales (the perception features are scaled already)."""
    if features != "scan":
        return []
    return ["scan", "pitch", "encoder"]  # the image (uint8) is scaled by the policy, not normalised


#: Algorithms whose chain stacks before it normalises. An off-policy algorithm stores
#: ``VecNormalize.get_original_obs()`` in its replay buffer, so VecNormalize must see the stacked
#: observation (the replay buffer's shape); PPO keeps the normalise-then-stack order it shipped with.
STACK_FIRST = ("sac",)


def wrapper_order(algo: str) -> str:
    """``"stack_then_normalize"`` (off-policy) or ``"normalize_then_stack"``: saved in ``agent.pt``."""
    return "stack_then_normalize" if algo in STACK_FIRST else "normalize_then_stack"


def wrap_chain(base: Any, args: AgentArgs, training: bool, load_from: Path | None = None) -> tuple[Any, Any]:
    """``(the env the model sees, its VecNormalize)`` over a base VecEnv, in the algorithm's order:
    base -> VecNormalize -> VecFrameStack (-> transpose), or base -> VecFrameStack (-> transpose)
    -> VecNormalize for :data:`STACK_FIRST` algorithms. ``load_from``: a saved VecNormalize
    (``--resume``; training goes on with its statistics)."""
    from stable_baselines3.common.vec_env import VecNormalize

    stack_first = wrapper_order(args.algo) == "stack_then_normalize"
    inner = wrap_stack(base, args.n_stack, args.camera) if stack_first else base
    if load_from is not None:
        norm = VecNormalize.load(str(load_from), inner)
        norm.training, norm.norm_reward = training, training
    else:
        kwargs = {"norm_obs": True, "norm_reward": training, "norm_obs_keys": _norm_keys(args.camera, args.features)}
        kwargs.update({"gamma": args.gamma} if training else {"training": False})
        norm = VecNormalize(inner, **kwargs)
    return (norm if stack_first else wrap_stack(norm, args.n_stack, args.camera)), norm


def build_vec_envs(args: AgentArgs, run: Path, append: bool) -> tuple[Any, Any, Any]:
    """The training and the evaluation base VecEnvs, and the env's (unstacked) observation space."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    (run / "monitor").mkdir(parents=True, exist_ok=True)
    train_fns = [partial(make_monitored_env, args.scenario_list, args.episode_seconds, args.camera,
                         str(run / "monitor" / f"train_{i}"), append, args.features, args.feature_noise,
                         args.pass_features)
                 for i in range(args.n_envs)]
    if args.n_envs > 1:
        base = SubprocVecEnv(train_fns, start_method=args.start_method)
    else:
        base = DummyVecEnv(train_fns)
    eval_fns = [partial(make_monitored_env, [s], args.episode_seconds, args.camera, None, False, args.features,
                        args.feature_noise, args.pass_features) for s in args.eval_scenario_list]
    eval_base = DummyVecEnv(eval_fns)
    return base, eval_base, base.observation_space


def wrap_stack(venv: Any, n_stack: int, camera: bool) -> Any:
    """Frame stack (and, for the camera, channels first, which SB3 would add on its own)."""
    from stable_baselines3.common.vec_env import VecFrameStack, VecTransposeImage

    out = VecFrameStack(venv, n_stack) if n_stack > 1 else venv
    return VecTransposeImage(out) if camera else out


# --- the algorithm --------------------------------------------------------------------------------


def policy_kwargs(args: AgentArgs) -> dict[str, Any]:
    """The policy's kwargs, plain JSON (the activation by name); also saved in ``agent.pt``."""
    hidden = args.hidden
    kwargs: dict[str, Any] = {"activation_fn": args.activation}
    if args.algo == "sac":
        kwargs["net_arch"] = {"pi": hidden, "qf": hidden}
    else:
        kwargs["net_arch"] = {"pi": hidden, "vf": hidden}
    if args.algo != "sac" and args.log_std_init != 0.0:
        kwargs["log_std_init"] = args.log_std_init
    if args.algo == "recurrent-ppo":
        kwargs.update(lstm_hidden_size=256, n_lstm_layers=1)
    if args.extractor != "flatten":
        from lidar_pitch_device.config import DeviceConfig

        kwargs["features_extractor"] = args.extractor
        kwargs["features_extractor_kwargs"] = {"beams": DeviceConfig().lidar.num_beams}
    return kwargs


def make_model(args: AgentArgs, env: Any, tb_dir: Path) -> Any:
    """A new SB3 model of ``args.algo`` on ``env``."""
    from policies.sb3_agent import policy_kwargs_to_sb3

    kwargs = policy_kwargs_to_sb3(policy_kwargs(args))
    common = {"learning_rate": args.learning_rate, "gamma": args.gamma, "batch_size": args.batch_size,
              "seed": args.seed, "tensorboard_log": str(tb_dir), "verbose": args.verbose, "device": "cpu",
              "policy_kwargs": kwargs}
    if args.algo == "sac":
        from stable_baselines3 import SAC

        return SAC("MultiInputPolicy", env, buffer_size=args.buffer_size, learning_starts=args.learning_starts,
                   train_freq=args.train_freq, gradient_steps=args.gradient_steps, **common)
    on_policy = {"n_steps": args.n_steps, "n_epochs": args.n_epochs, "gae_lambda": args.gae_lambda,
                 "ent_coef": args.ent_coef, "clip_range": args.clip_range, "target_kl": args.target_kl or None,
                 "use_sde": args.use_sde, "sde_sample_freq": args.sde_sample_freq}
    if args.algo == "recurrent-ppo":
        from sb3_contrib import RecurrentPPO

        model = RecurrentPPO("MultiInputLstmPolicy", env, **on_policy, **common)
    else:
        from stable_baselines3 import PPO

        model = PPO("MultiInputPolicy", env, **on_policy, **common)
    set_initial_action(model.policy, args.initial_action())
    return model


def set_initial_action(policy: Any, action: np.ndarray | None) -> None:
    """Make ``action`` the new policy's mean for every observation: the action head's bias (its
    weights start at SB3's orthogonal gain 0.01, so the mean moves by about 0.01 around it)."""
    if action is None:
        return
    import torch

    with torch.no_grad():
        policy.action_net.bias.copy_(torch.as_tensor(action, dtype=policy.action_net.bias.dtype))


def clone_teacher(args: AgentArgs, model: Any, norm: Any, run: Path, frame_space: Any) -> tuple[dict[str, Any], Any]:
    """``--bc-teacher``: fit the new model to the teacher's demonstrations (:mod:`training.imitation`),
    write ``bc_agent.pt`` (the clone, before PPO); return what the run's config records and the
    demonstrations (for ``--bc-anchor-steps``)."""
    from policies.sb3_agent import save_checkpoint
    from training import imitation

    start, start_policy = None, None
    if args.bc_init:  # before any episode: a checkpoint that does not fit stops here
        import copy

        start = imitation.load_start(args.bc_init, model.policy, norm, agent_config(args, model, frame_space, 0))
        start_policy = copy.deepcopy(model.policy)  # frozen: what the start does (--bc-changed-weight)
    demos = imitation.collect(args, args.bc_teacher, args.bc_episodes, progress=args.progress_bar)
    q = np.array(demos.teacher_q, dtype=float)
    teacher_q = float(np.nanmean(q)) if np.isfinite(q).any() else None
    # statistics from the teacher's episodes only (with --bc-init: its returns; the start's observations)
    imitation.prime_normalisation(norm, demos, args.gamma, observations=start is None)
    t0 = time.time()
    rounds = []
    for r in range(args.bc_dagger_rounds + 1):
        if r:  # DAgger: the student of the last fit drives, the teacher labels
            per_round = args.bc_dagger_episodes or args.bc_episodes
            student = imitation.StudentActor(model.policy, norm, args.n_stack)
            more = imitation.collect(args, args.bc_teacher, per_round, progress=args.progress_bar, student=student,
                                     first=demos.episodes)
            sq = np.array(more.teacher_q, dtype=float)
            rounds.append({"round": r, "episodes": more.episodes, "collect_s": more.wall_s,
                           "student_mean_q": float(np.nanmean(sq)) if np.isfinite(sq).any() else None,
                           "action_mse_on_new": imitation.action_error(model.policy, norm, more, args.n_stack)})
            print(f"DAgger round {r}: the student's mean Q {rounds[-1]['student_mean_q']}, its action MSE on its own "
                  f"states {rounds[-1]['action_mse_on_new']:.4f}")
            demos = imitation.join(demos, more)
        rewards = norm.normalize_reward(demos.rewards)
        inputs = imitation.student_inputs(norm, demos, args.n_stack)
        targets = imitation.discounted_returns(rewards, demos.starts, args.gamma)
        weights = None
        if start_policy is not None and args.bc_changed_weight != 1.0:
            weights = imitation.changed_weights(start_policy, inputs, demos.actions, args.bc_changed_weight)
            changed_share = float(np.mean(weights != 1.0))
            print(f"behaviour cloning: the teacher differs from the start on {100 * changed_share:.1f} % of the steps")
        losses = imitation.fit(model.policy, inputs, demos.actions, targets, args.bc_epochs,
                               batch_size=args.batch_size, lr=args.bc_lr, seed=args.seed + r,
                               progress=args.progress_bar, weights=weights)
        if weights is not None:
            losses["changed_share"] = changed_share
        del inputs
    save_checkpoint(run / "bc_agent.pt", model.policy, agent_config(args, model, frame_space, 0), norm)
    summary = {"teacher": args.bc_teacher, "episodes": demos.episodes, "steps": int(len(demos.actions)),
               "seeds": [imitation.demo_seeds(args.seed, demos.episodes)[i] for i in (0, -1)],
               "collect_s": demos.wall_s, "fit_s": time.time() - t0 - sum(x["collect_s"] for x in rounds),
               "epochs": args.bc_epochs, "teacher_mean_q": teacher_q, "dagger_rounds": rounds,
               "init": start, **losses}
    print(f"behaviour cloning: {summary['steps']} steps of {args.bc_teacher} in {summary['collect_s']:.0f} s; "
          f"action MSE {losses['action_mse']:.4f} (predicting the mean: {losses['action_mse_of_mean']:.4f})")
    return summary, demos


def load_model(args: AgentArgs, zip_path: Path, env: Any, tb_dir: Path) -> Any:
    """Resume: the SB3 model saved at ``zip_path`` (a pickle of this run, read because --resume asked)."""
    if args.algo == "sac":
        from stable_baselines3 import SAC as cls
    elif args.algo == "recurrent-ppo":
        from sb3_contrib import RecurrentPPO as cls
    else:
        from stable_baselines3 import PPO as cls
    return cls.load(zip_path, env=env, device="cpu", tensorboard_log=str(tb_dir))


# --- checkpoints and the learning curve -----------------------------------------------------------


def latest_checkpoint(run: Path) -> tuple[Path, Path, int] | None:
    """The run's newest (SB3 zip, VecNormalize pickle, timesteps), or ``None``."""
    best: tuple[Path, Path, int] | None = None
    for zip_path in (run / "checkpoints").glob("rl_model_*_steps.zip"):
        try:
            steps = int(zip_path.stem.split("_")[-2])
        except ValueError:
            continue
        pkl = zip_path.with_name(f"rl_model_vecnormalize_{steps}_steps.pkl")
        if pkl.is_file() and (best is None or steps > best[2]):
            best = (zip_path, pkl, steps)
    return best


def agent_config(args: AgentArgs, model: Any, frame_space: Any, timesteps: int) -> dict[str, Any]:
    """The plain configuration saved inside ``agent.pt`` (what :class:`policies.sb3_agent.Sb3Agent` rebuilds)."""
    import stable_baselines3
    import torch
    from stable_baselines3.common.preprocessing import is_image_space

    from lidar_pitch_env.config import EnvConfig
    from policies.features import layout
    from policies.sb3_agent import describe_space

    feature_layout = layout(args.pass_features)
    transpose = [k for k, s in frame_space.spaces.items() if is_image_space(s)] if args.camera else []
    cfg = EnvConfig()
    return {
        "env_id": ENV_ID,
        "algo": args.algo,
        # the policy's own kwargs; SB3's algorithm passes use_sde to it separately
        "policy_kwargs": {**policy_kwargs(args), **({"use_sde": True} if args.use_sde else {})},
        "frame_stack": args.n_stack,
        "wrapper_order": wrapper_order(args.algo),
        "frame_observation_space": describe_space(frame_space),
        "observation_space": describe_space(model.policy.observation_space),
        "action_space": describe_space(model.action_space),
        "action_type": "sweep",
        "camera": args.camera,
        "norm_obs_keys": _norm_keys(args.camera, args.features),
        "features": args.features,
        "feature_noise": args.feature_noise,
        "feature_layout": feature_layout if args.features != "scan" else None,
        "transpose_keys": transpose,
        "scenarios": args.scenario_list,
        "eval_scenarios": args.eval_scenario_list,
        "episode_seconds": args.episode_seconds,
        "sweep": asdict(cfg.sweep),
        "reward": asdict(cfg.reward),
        "seed": args.seed,
        "bc_teacher": args.bc_teacher or None,  # started as a clone of this policy (training.imitation)
        "bc_init": args.bc_init or None,  # the clone's start: this agent's weights and statistics
        "timesteps": int(timesteps),
        "total_timesteps": args.timesteps,
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__},
    }


def read_curve(path: Path, up_to: int | None = None) -> list[dict[str, float]]:
    """Rows of a learning-curve CSV (numbers; empty cells NaN), those at or before ``up_to`` timesteps."""
    if not path.is_file():
        return []
    rows = []
    with path.open(newline="") as fh:
        for row in csv.DictReader(fh):
            item = {k: (float(x) if x not in ("", None) else math.nan) for k, x in row.items()}
            if up_to is None or item.get("timesteps", 0) <= up_to:
                rows.append(item)
    return rows


def write_curve(path: Path, rows: list[dict[str, float]]) -> None:
    """Write the learning curve (atomically: a temporary file renamed)."""
    columns = list(CURVE_COLUMNS) + sorted({k for r in rows for k in r} - set(CURVE_COLUMNS))
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if isinstance(r.get(k), float) and math.isnan(r[k]) else r.get(k, ""))
                             for k in columns})
    tmp.replace(path)


def _nanmean(values: list[float]) -> float:
    arr = np.asarray([math.nan if x is None else float(x) for x in values], dtype=float)
    return float(np.nanmean(arr)) if np.isfinite(arr).any() else math.nan


def make_callbacks(args: AgentArgs, run: Path, eval_env: Any, frame_space: Any, curve: list[dict[str, float]],
                   start_wall: float, wall_offset_s: float,
                   on_evaluation: Callable[[dict[str, float]], None] | None = None,
                   evaluate_first: bool = False) -> list[Any]:
    """Evaluation (learning curve, best checkpoint), periodic checkpoints, and the wall-time limit;
    ``on_evaluation(row)`` after each evaluation is written (a search reports it to Ray Tune);
    ``evaluate_first``: also evaluate at the first step (the behaviour-cloned start, before any
    update: it becomes ``best_agent.pt`` unless PPO does better)."""
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

    from policies.sb3_agent import save_checkpoint

    class ExportBest(BaseCallback):
        """On a new best evaluation: ``best_agent.pt`` with the normalisation of that moment."""

        def _on_step(self) -> bool:
            save_checkpoint(run / "best_agent.pt", self.model.policy,
                            agent_config(args, self.model, frame_space, self.model.num_timesteps),
                            self.model.get_vec_normalize_env())
            return True

    class ScoredEval(EvalCallback):
        """``EvalCallback`` on fixed seeds that also keeps the episodes' scores and writes the curve."""

        def __init__(self, *a: Any, **kw: Any) -> None:
            super().__init__(*a, **kw)
            self._scores: list[dict[str, Any]] = []
            self._seeds: list[int] = []

        def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
            super()._log_success_callback(locals_, globals_)
            if locals_["done"]:
                info = locals_["info"]
                self._scores.append({k: info.get(k) for k in SCORE_KEYS})
                self._seeds.append(int(info.get("episode_seed", -1)))

        def _on_step(self) -> bool:
            first = evaluate_first and self.n_calls == 1
            due = self.eval_freq > 0 and (first or self.n_calls % self.eval_freq == 0)
            if due:
                self._scores, self._seeds = [], []
                self.eval_env.seed(args.eval_seed)  # DummyVecEnv: env i gets eval_seed + i
            freq = self.eval_freq
            if first:
                self.eval_freq = 1  # EvalCallback's own test, for this call
            try:
                keep_going = super()._on_step()
            finally:
                self.eval_freq = freq
            if due:
                row = {"timesteps": float(self.num_timesteps),
                       "wall_s": wall_offset_s + time.time() - start_wall,
                       "episode_s": args.episode_seconds,
                       "mean_reward": float(self.last_mean_reward),
                       "std_reward": float(np.std(self.evaluations_results[-1])),
                       "mean_length": float(np.mean(self.evaluations_length[-1]))}
                for key in SCORE_KEYS:
                    row[key] = _nanmean([s[key] for s in self._scores])
                    self.logger.record(f"eval/{key}", row[key])
                row["eval_seed_min"] = float(min(self._seeds, default=-1))  # the episodes' own seeds, as reset
                row["eval_seed_max"] = float(max(self._seeds, default=-1))
                curve.append(row)
                write_curve(run / "learning_curve.csv", curve)
                if on_evaluation is not None:
                    on_evaluation(dict(row))
            return keep_going

    class WallClock(BaseCallback):
        """Stop when ``--max-minutes`` of wall time are spent (training keeps what it learnt)."""

        def _on_step(self) -> bool:
            if args.max_minutes and wall_offset_s + time.time() - start_wall > 60.0 * args.max_minutes:
                print(f"stopping: --max-minutes {args.max_minutes:g} reached at {self.num_timesteps} steps")
                return False
            return True

    per_env = max(1, args.n_envs)
    evaluation = ScoredEval(
        eval_env, n_eval_episodes=len(args.eval_scenario_list), eval_freq=max(1, args.eval_freq // per_env),
        log_path=str(run), best_model_save_path=None, deterministic=True, verbose=args.verbose,
        callback_on_new_best=ExportBest(),
    )
    checkpoints = CheckpointCallback(save_freq=max(1, args.checkpoint_freq // per_env),
                                     save_path=str(run / "checkpoints"), save_vecnormalize=True)
    return [evaluation, checkpoints, WallClock()]


def bc_anchor_callback(args: AgentArgs, demos: Any, norm: Any) -> Any:
    """``--bc-anchor-steps``: a callback that, after each PPO update (at the next rollout's start),
    takes that many mini-batch steps of the mean action's squared error to the teacher's actions on
    the demonstrations as the policy sees them now (normalised with the current statistics,
    stacked). Its ``losses`` keep each round's mean loss."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from training import imitation

    class BCAnchor(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rng = np.random.default_rng(args.seed + 7)
            self.losses: list[float] = []
            self._opt = None
            self._rollouts = 0

        def _on_step(self) -> bool:
            return True

        def _on_rollout_start(self) -> None:
            self._rollouts += 1
            if self._rollouts == 1:  # nothing was updated yet
                return
            policy = self.model.policy
            if self._opt is None:  # the actor only: neither the exploration noise nor the critic
                params = [p for name, p in policy.named_parameters() if name != "log_std" and "value_net" not in name]
                self._opt = torch.optim.Adam(params, lr=args.bc_lr / 10.0)
            inputs = imitation.student_inputs(norm, demos, args.n_stack)
            n = len(demos.actions)
            act = torch.as_tensor(demos.actions, dtype=torch.float32)
            total = 0.0
            policy.set_training_mode(True)
            for _ in range(args.bc_anchor_steps):
                idx = self.rng.integers(0, n, size=min(args.batch_size, n))
                batch = {k: torch.as_tensor(x[idx], dtype=torch.float32) for k, x in inputs.items()}
                loss = imitation.action_loss(policy, batch, act[idx])
                self._opt.zero_grad()
                loss.backward()
                self._opt.step()
                total += float(loss.detach())
            policy.set_training_mode(False)
            self.losses.append(total / args.bc_anchor_steps)
            self.logger.record("train/bc_anchor_loss", self.losses[-1])

    return BCAnchor()


def _preload_evaluations(callback: Any, run: Path, up_to: int) -> None:
    """On resume, give ``EvalCallback`` the evaluations made before, so ``evaluations.npz`` stays whole."""
    path = run / "evaluations.npz"
    if not path.is_file():
        return
    with np.load(path, allow_pickle=False) as data:
        keep = data["timesteps"] <= up_to
        callback.evaluations_timesteps = [int(t) for t in data["timesteps"][keep]]
        callback.evaluations_results = [list(r) for r in data["results"][keep]]
        callback.evaluations_length = [list(r) for r in data["ep_lengths"][keep]]
        if len(callback.evaluations_results):
            callback.best_mean_reward = float(max(np.mean(r) for r in callback.evaluations_results))


# --- the run --------------------------------------------------------------------------------------


def train(args: AgentArgs, argv: list[str] | None = None,
          on_evaluation: Callable[[dict[str, float]], None] | None = None) -> Path:
    """Train (or resume) one run; return its folder. ``on_evaluation(row)``: called with each
    learning-curve row as it is written (:mod:`training.tune` reports it to Ray Tune)."""
    import torch
    from stable_baselines3.common.utils import set_random_seed

    from policies.sb3_agent import save_checkpoint

    args.validate()
    run = Path(args.runs_dir) / args.name
    command = "python train.py agent " + shlex.join(argv if argv is not None else sys.argv[2:])
    resume_from = latest_checkpoint(run) if args.resume else None
    if args.resume and resume_from is None:
        raise FileNotFoundError(f"resume: no checkpoint in {run / 'checkpoints'}")
    if not args.resume and (run / "config.json").exists():
        raise FileExistsError(f"run_name: {run} exists; pass --resume to go on, or another --seed/--run-name")
    run.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(args.torch_threads)
    set_random_seed(args.seed)

    config_path = run / "config.json"
    config = json.loads(config_path.read_text()) if resume_from else {
        "args": asdict(args), "command": command, "env_id": ENV_ID, "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "python": platform.python_version(), "resumes": []}
    wall_offset_s = float(config.get("wall_s", 0.0)) if resume_from else 0.0
    if resume_from:
        old = config["args"]
        defaults = {"features": "scan", "pass_features": False}  # of runs saved before the key existed
        for key in ("algo", "frame_stack", "camera", "net_arch", "activation", "episode_seconds", "features",
                    "pass_features"):
            v.require(old.get(key, defaults.get(key)) == getattr(args, key), key,
                      f"the run was trained with {old.get(key)!r}, not {getattr(args, key)!r}")
        config["resumes"].append({"from_timesteps": resume_from[2], "to_timesteps": args.timesteps,
                                  "command": command, "at": time.strftime("%Y-%m-%d %H:%M:%S")})
        config["args"]["timesteps"] = args.timesteps

    base, eval_base, frame_space = build_vec_envs(args, run, append=resume_from is not None)
    train_env, train_norm = wrap_chain(base, args, training=True, load_from=resume_from[1] if resume_from else None)
    eval_env, _ = wrap_chain(eval_base, args, training=False)
    tb_dir = run / "tb"
    done_steps = resume_from[2] if resume_from else 0
    curve = read_curve(run / "learning_curve.csv", up_to=done_steps) if resume_from else []
    start = time.time()
    try:
        model = load_model(args, resume_from[0], train_env, tb_dir) if resume_from else make_model(args, train_env,
                                                                                                   tb_dir)
        demos = None
        if args.bc_teacher and not resume_from:
            config["behaviour_cloning"], demos = clone_teacher(args, model, train_norm, run, frame_space)
        elif args.bc_anchor_steps:  # a resumed run collects the same demonstrations again
            from training import imitation

            demos = imitation.collect(args, args.bc_teacher, args.bc_episodes, progress=args.progress_bar)
        callbacks = make_callbacks(args, run, eval_env, frame_space, curve, start, wall_offset_s, on_evaluation,
                                   evaluate_first=bool(args.bc_teacher) and not resume_from)
        if args.bc_anchor_steps:
            callbacks.append(bc_anchor_callback(args, demos, train_norm))
        write_json(config_path, config)
        if resume_from:
            _preload_evaluations(callbacks[0], run, done_steps)
        remaining = args.timesteps - model.num_timesteps
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=callbacks, progress_bar=args.progress_bar,
                        reset_num_timesteps=not resume_from, tb_log_name="tb")
        steps = model.num_timesteps
        model.save(run / "checkpoints" / f"rl_model_{steps}_steps.zip")
        train_norm.save(str(run / "checkpoints" / f"rl_model_vecnormalize_{steps}_steps.pkl"))
        save_checkpoint(run / "agent.pt", model.policy, agent_config(args, model, frame_space, steps), train_norm)
        if not (run / "best_agent.pt").exists():
            shutil.copy2(run / "agent.pt", run / "best_agent.pt")
    finally:
        train_env.close()
        eval_env.close()
    wall = wall_offset_s + time.time() - start
    config.update({"wall_s": wall, "timesteps_done": int(steps), "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
                   "final_eval": curve[-1] if curve else None})
    write_json(config_path, config)
    if args.ship:
        ship = Path(args.ship)
        ship.mkdir(parents=True, exist_ok=True)
        shutil.copy2(run / "agent.pt", ship / "agent.pt")
        if (run / "learning_curve.csv").is_file():
            shutil.copy2(run / "learning_curve.csv", ship / "agent_learning_curve.csv")
    print(f"{run}: {steps} timesteps in {wall / 60:.1f} min; agent.pt, best_agent.pt, learning_curve.csv")
    if curve:
        last = curve[-1]
        print("  last evaluation: " + ", ".join(f"{k} {last[k]:.4g}" for k in ("mean_reward", *SCORE_KEYS)))
    return run


def run(ns: argparse.Namespace) -> Path:
    """``train.py agent``'s entry point (``--tune N``: the search, :mod:`training.tune`)."""
    args = args_from_namespace(ns)
    if getattr(ns, "tune", 0):
        from training.tune import search

        return search(args, ns.tune, address=ns.address, cpus=getattr(ns, "tune_cpus", 0) or None)
    if getattr(ns, "address", None) is not None:
        raise SystemExit("--address: only with --tune")
    if getattr(ns, "tune_cpus", 0):
        raise SystemExit("--tune-cpus: only with --tune")
    return train(args)
