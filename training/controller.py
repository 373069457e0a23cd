"""``python train.py controller``: the learned speed controller (SAC by default, PPO as an option).

Stable-Baselines3 on ``LidarPitchTracking-v0`` (:mod:`lidar_pitch_env.speed_tracking`): the
voltage at the PID's 20 Hz from the MCU's encoder history and references, one env, units drawn
from the motor spread and encoder offsets by the env's own generator, seeded with ``--seed``
(default 100: the project's tuning seeds; ``evaluate.py control`` reports on seeds 1000+, drawn
another way, so no evaluation unit is a training unit). Every ``--eval-freq`` steps the actor is
exported to numpy and run deterministically on the validation units (``--val-seeds``): in the
tracking env on a square wave and a sweep each, and on ``evaluate.py control``'s own square wave
(+/-20 deg/s, a reversal every second, 12 s, the MCU in speed mode), where its overshoot is set
against the ESO + IS-PID's on the same units. The export kept is the one with the lowest score:
the tracking env's mean |speed error| (square waves and sweeps), plus ``--select-overshoot``
deg/s per point of the control square wave's overshoot above the IS-PID's (the goal is both:
less error, no more overshoot). Every export is kept in ``exports/``.

    python train.py controller                               # SAC, seed 100, the default budget
    python train.py controller --algo ppo --timesteps 300000
    python train.py controller --max-minutes 30 --ship models  # models/speed_controller.npz

The run folder ``runs/LidarPitchTracking-v0__<algo>__<seed>/`` holds ``config.json`` (arguments,
command, versions, steps and wall time), ``learning_curve.csv`` (per validation: timesteps, wall
time, mean |speed error| on the square waves and the sweeps, mean episode reward),
``controller.npz`` (the last export), ``best_controller.npz`` (the best validation) and the SB3
``model.zip`` (torch; the npz files need numpy only). The learning curve's ``control_*`` columns are
the square wave of ``evaluate.py control`` on the validation units (``control_is_pid_*``: the
IS-PID's there, the same on every row). ``--ship DIR`` copies the best export to
``DIR/speed_controller.npz`` and the curve to ``DIR/speed_controller_learning_curve.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import platform
import shlex
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from lidar_pitch_device.control.learned import MLPPolicy, ObservationSpec, load_model, save_model
from lidar_pitch_env.speed_tracking import ProgramRanges, SpeedTrackingEnv, TrackingReward

ENV_ID = "LidarPitchTracking-v0"
ALGOS = ("sac", "ppo")
CURVE_COLUMNS = ("timesteps", "wall_s", "square_error_deg_s", "sweep_error_deg_s", "mean_error_deg_s",
                 "mean_reward", "control_error_deg_s", "control_overshoot_pct", "control_is_pid_error_deg_s",
                 "control_is_pid_overshoot_pct", "score")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--algo", choices=ALGOS, default="sac", help="sac (default) or ppo")
    a("--timesteps", type=int, default=200_000, help="env steps (PID decisions) to train for")
    a("--max-minutes", type=float, default=30.0, help="stop after this wall time, keeping what was learnt (0: none)")
    a("--seed", type=int, default=100, help="seed of torch, numpy and the training env (tuning seeds: 100-199)")
    a("--val-seeds", type=str, default="200,201,202", help="validation episodes, comma-separated")
    a("--episode-seconds", type=float, default=10.0, help="training episode length (s)")
    a("--square-probability", type=float, default=0.5, help="share of square-wave training episodes (the rest sweep)")
    a("--overshoot-weight", type=float, default=TrackingReward.overshoot_weight,
      help="reward: per deg/s of overshoot past the reference after a change (TrackingReward)")
    a("--overshoot-window", type=float, default=TrackingReward.overshoot_window_s,
      help="reward: how long after the reference's last change overshoot is charged (s)")
    a("--select-overshoot", type=float, default=0.1,
      help="best export: deg/s added to the validation error per point of square-wave overshoot above the IS-PID's")
    a("--net-arch", type=str, default="128,128", help="actor hidden layers (the critic: twice as wide)")
    a("--learning-rate", type=float, default=3e-4, help="Adam learning rate")
    a("--gamma", type=float, default=0.9, help="discount (the plant settles within a period: a short horizon)")
    a("--batch-size", type=int, default=256, help="minibatch size")
    a("--buffer-size", type=int, default=300_000, help="replay buffer (sac)")
    a("--learning-starts", type=int, default=2_000, help="random steps before learning (sac)")
    a("--train-freq", type=int, default=1, help="env steps between gradient phases (sac)")
    a("--gradient-steps", type=int, default=1, help="gradient steps a phase (sac)")
    a("--n-steps", type=int, default=2048, help="rollout length (ppo)")
    a("--eval-freq", type=int, default=10_000, help="env steps between validations")
    a("--runs-dir", type=Path, default=Path("runs"), help="folder of the run folders")
    a("--ship", type=Path, default=None, help="copy the best export to DIR/speed_controller.npz")
    a("--torch-threads", type=int, default=1, help="torch threads")
    a("--progress-bar", action=argparse.BooleanOptionalAction, default=True, help="tqdm progress bar")


def _hidden(text: str) -> list[int]:
    try:
        sizes = [int(n) for n in text.split(",") if n.strip()]
    except ValueError:
        raise ValueError(f"--net-arch: comma-separated integers, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise ValueError(f"--net-arch: sizes must be > 0, got {text!r}")
    return sizes


def export_actor(model: Any, algo: str) -> MLPPolicy:
    """The SB3 model's deterministic actor as numpy weights (SAC: tanh of the mean; PPO: the clipped mean)."""
    import torch

    if algo == "sac":
        hidden, out, activation, output = model.policy.actor.latent_pi, model.policy.actor.mu, "relu", "tanh"
    else:
        hidden, out, activation, output = model.policy.mlp_extractor.policy_net, model.policy.action_net, "tanh", "clip"
    layers = [m for m in hidden if isinstance(m, torch.nn.Linear)] + [out]
    weights = [(m.weight.detach().cpu().numpy().T.copy(), m.bias.detach().cpu().numpy().copy()) for m in layers]
    return MLPPolicy(weights, activation, output)


def control_square(kind: str, seeds: list[int], model_path: Path | None = None) -> dict[str, float]:
    """``evaluate.py control``'s square wave on these units: mean |speed error| (deg/s) and overshoot (%)."""
    from dataclasses import replace

    from experiments import control
    from lidar_pitch_device.control import ControlConfig

    config = replace(ControlConfig(), learned_model_path="" if model_path is None else str(model_path))
    square = control.SquareWave()
    runs = [control.run_metrics(control.simulate(kind, seed, square.seconds, square=square, config=config))
            for seed in seeds]
    return {"error_deg_s": float(np.mean([m["mean_abs_speed_error_deg_s"] for m in runs])),
            "overshoot_pct": float(np.mean([m["overshoot_pct"] for m in runs]))}


def selection_score(row: dict[str, float], select_overshoot: float) -> float:
    """The validation score (lower is better), in deg/s.

    The tracking env's mean |speed error| plus ``select_overshoot`` deg/s per point of the control
    square wave's overshoot above the IS-PID's on the same units.
    """
    excess = max(0.0, row["control_overshoot_pct"] - row["control_is_pid_overshoot_pct"])
    return row["mean_error_deg_s"] + select_overshoot * excess


def validate(policy: MLPPolicy, spec: ObservationSpec, seeds: list[int], episode_s: float,
             reward: TrackingReward | None = None) -> dict[str, float]:
    """Mean |speed error| (deg/s) and reward of the numpy actor on a square wave and a sweep per seed."""
    out: dict[str, float] = {}
    rewards = []
    for program in ("square", "sweep"):
        env = SpeedTrackingEnv(program=program, episode_s=episode_s, spec=spec, reward=reward)
        errs = []
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            done, total = False, 0.0
            while not done:
                obs, r, _, done, info = env.step(policy(obs))
                errs.append(info["mean_abs_speed_error_deg_s"])
                total += r
            rewards.append(total)
        env.close()
        out[f"{program}_error_deg_s"] = float(np.mean(errs))
    out["mean_error_deg_s"] = 0.5 * (out["square_error_deg_s"] + out["sweep_error_deg_s"])
    out["mean_reward"] = float(np.mean(rewards))
    return out


def run(args: argparse.Namespace) -> Path:
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    for name in ("timesteps", "eval_freq", "batch_size", "buffer_size", "train_freq", "gradient_steps", "n_steps",
                 "torch_threads"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')}: must be >= 1, got {getattr(args, name)}")
    if args.max_minutes < 0:
        raise ValueError(f"--max-minutes: must be >= 0, got {args.max_minutes}")
    hidden = _hidden(args.net_arch)
    val_seeds = [int(s) for s in args.val_seeds.split(",") if s.strip()]
    if not val_seeds:
        raise ValueError("--val-seeds: needs at least one seed")
    torch.set_num_threads(args.torch_threads)
    spec = ObservationSpec()
    run_dir = args.runs_dir / f"{ENV_ID}__{args.algo}__{args.seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    ranges = ProgramRanges(square_probability=args.square_probability)
    reward = TrackingReward(overshoot_weight=args.overshoot_weight, overshoot_window_s=args.overshoot_window)
    env = Monitor(SpeedTrackingEnv(episode_s=args.episode_seconds, spec=spec, ranges=ranges, reward=reward),
                  str(run_dir / "monitor.csv"))
    if args.algo == "sac":
        model = SAC("MlpPolicy", env, learning_rate=args.learning_rate, gamma=args.gamma, batch_size=args.batch_size,
                    buffer_size=args.buffer_size, learning_starts=args.learning_starts, train_freq=args.train_freq,
                    gradient_steps=args.gradient_steps, seed=args.seed, verbose=0,
                    policy_kwargs={"net_arch": {"pi": hidden, "qf": [2 * n for n in hidden]}})
    else:
        model = PPO("MlpPolicy", env, learning_rate=args.learning_rate, gamma=args.gamma, batch_size=args.batch_size,
                    n_steps=args.n_steps, seed=args.seed, verbose=0,
                    policy_kwargs={"net_arch": {"pi": hidden, "vf": [2 * n for n in hidden]}})
    command = "python train.py controller " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    meta_base: dict[str, Any] = {
        "env": ENV_ID, "algo": args.algo, "seed": args.seed, "net_arch": hidden, "gamma": args.gamma,
        "square_probability": args.square_probability, "reward": asdict(reward),
        "select_overshoot": args.select_overshoot, "val_seeds": val_seeds,
        "command": command, "observation": "lidar_pitch_device.control.learned.TrackingObservation",
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
                     "numpy": np.__version__, "python": platform.python_version()},
    }
    curve: list[dict[str, float]] = []
    best = {"score": math.inf, "error": math.inf}
    is_pid = control_square("eso_is_pid", val_seeds)  # the baseline on the validation units, once
    start = time.monotonic()

    def checkpoint(steps: int) -> None:
        policy = export_actor(model, args.algo)
        row: dict[str, float] = {"timesteps": steps, "wall_s": time.monotonic() - start,
                                 **validate(policy, spec, val_seeds, args.episode_seconds, reward)}
        save_model(run_dir / "controller.npz", policy, spec, {**meta_base, "timesteps": steps})
        learned = control_square("learned", val_seeds, run_dir / "controller.npz")
        row.update(control_error_deg_s=learned["error_deg_s"], control_overshoot_pct=learned["overshoot_pct"],
                   control_is_pid_error_deg_s=is_pid["error_deg_s"],
                   control_is_pid_overshoot_pct=is_pid["overshoot_pct"])
        row["score"] = selection_score(row, args.select_overshoot)
        curve.append(row)
        meta = {**meta_base, "timesteps": steps, "wall_s": row["wall_s"], "validation": row}
        save_model(run_dir / "controller.npz", policy, spec, meta)
        save_model(run_dir / "exports" / f"controller_{steps}.npz", policy, spec, meta)
        if row["score"] < best["score"]:
            best.update(score=row["score"], error=row["mean_error_deg_s"])
            save_model(run_dir / "best_controller.npz", policy, spec, meta)
        with open(run_dir / "learning_curve.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=CURVE_COLUMNS)
            w.writeheader()
            w.writerows({k: r[k] for k in CURVE_COLUMNS} for r in curve)

    class Guard(BaseCallback):
        """Validate every ``--eval-freq`` steps; stop at ``--max-minutes``."""

        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_freq == 0:
                checkpoint(self.num_timesteps)
            return not (args.max_minutes and time.monotonic() - start > 60.0 * args.max_minutes)

    model.learn(total_timesteps=args.timesteps, callback=Guard(), progress_bar=args.progress_bar)
    steps, wall = int(model.num_timesteps), time.monotonic() - start
    if not curve or curve[-1]["timesteps"] != steps:
        checkpoint(steps)
    model.save(run_dir / "model.zip")
    config = {**meta_base, "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
              "timesteps_done": steps, "wall_s": wall, "best_validation_error_deg_s": best["error"],
              "best_validation_score": best["score"]}
    (run_dir / "config.json").write_text(json.dumps(config, indent=2))
    print(f"{steps} steps in {wall / 60:.1f} min; best validation score {best['score']:.3f} (mean |speed error| "
          f"{best['error']:.3f} deg/s); run folder {run_dir}")
    if args.ship is not None:
        args.ship.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run_dir / "best_controller.npz", args.ship / "speed_controller.npz")
        shutil.copyfile(run_dir / "learning_curve.csv", args.ship / "speed_controller_learning_curve.csv")
        load_model(args.ship / "speed_controller.npz")  # it loads
        print(f"shipped {args.ship / 'speed_controller.npz'}")
    return run_dir
