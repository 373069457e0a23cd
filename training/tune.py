"""``train.py agent --tune N``: the agent's hyperparameter search on Ray Tune.

N trials, each a normal ``train.py agent`` run (its own run folder, learning curve and
checkpoints) with the options the search picks from :data:`SEARCH_SPACES`, the others from the
command line. The trials' suggestions come from Optuna (``OptunaSearch``, a TPE sampler seeded by
``--seed``); each evaluation of a trial (every ``--eval-freq`` steps) is reported to Tune as
``eval_reward`` (the learning curve's ``mean_reward``), and ASHA (``ASHAScheduler``,
``grace_period`` 1 evaluation, reduction factor 2) stops the trials whose evaluation reward falls
behind. Each trial asks for ``--n-envs`` CPUs; locally (a Ray instance on this machine, with
``--tune-cpus`` CPUs: ``--tune-cpus 1 --n-envs 1`` runs one trial at a time on one core) or on a
cluster with ``--address``. The objective is the training evaluation's reward, on the tuning seeds
``--eval-seed + i`` (100-199; never the report's seeds).

    python train.py agent --tune 8 --timesteps 50000                 # PPO's search, 8 trials
    python train.py agent --tune 30 --features oracle --n-envs 1 --tune-cpus 1 --timesteps 20000 --eval-freq 5000
    python train.py agent --tune 16 --algo sac --address auto         # SAC's, on a running cluster
    python train.py agent --config runs/<search>/best_config.json     # replay the best configuration

The search folder ``runs/<run-name or LidarPitch-v0__<algo>__tune<seed>>/`` holds one run folder
per trial (``trial_<id>/``), Tune's own records (``tune/``), ``trials.json`` (each trial's
options, best and last evaluation reward, evaluations and status) and ``best_config.json``:
``{"format": ..., "args": {...}, "search": {...}}``, the full arguments of the trial with the best
evaluation reward, which ``--config`` reads back (plain JSON, read with ``json.loads``).

The objective is generic over the agent's training options: :func:`search` takes the arguments'
dataclass and the training function by name (``module:attribute``), and a search space keyed by
the names of that dataclass's fields; a new agent registers its space with :func:`register_space`.
"""

from __future__ import annotations

import importlib
import json
import math
import os
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path
from typing import Any

CONFIG_FORMAT = "lidar-pitch/agent-config"
METRIC = "eval_reward"
#: arguments that belong to one invocation, not to a configuration (never read from a file)
PER_RUN = ("runs_dir", "run_name", "resume", "ship", "progress_bar")

#: The search space, the one place it is defined: per algorithm, each searched field of
#: :class:`training.agent.AgentArgs` and its distribution, ``("loguniform", low, high)``,
#: ``("uniform", low, high)``, ``("int", low, high)`` or ``("choice", [values])``.
SEARCH_SPACES: dict[str, dict[str, tuple]] = {
    "ppo": {
        "learning_rate": ("loguniform", 1e-5, 1e-3),
        "gamma": ("uniform", 0.95, 0.999),
        "gae_lambda": ("uniform", 0.9, 0.995),
        "n_steps": ("choice", [256, 512, 1024, 2048]),
        "batch_size": ("choice", [64, 128, 256]),
        "n_epochs": ("choice", [5, 10, 20]),
        "ent_coef": ("loguniform", 1e-5, 1e-2),
        "clip_range": ("choice", [0.1, 0.2, 0.3]),
        "log_std_init": ("uniform", -2.5, -0.5),
        "target_kl": ("choice", [0.0, 0.02, 0.05]),
    },
    "sac": {
        "learning_rate": ("loguniform", 1e-5, 1e-3),
        "gamma": ("uniform", 0.95, 0.999),
        "batch_size": ("choice", [64, 128, 256]),
        "train_freq": ("choice", [1, 4, 8]),
        "gradient_steps": ("choice", [1, 2, 4]),
        "learning_starts": ("choice", [1000, 5000]),
    },
}
SEARCH_SPACES["recurrent-ppo"] = SEARCH_SPACES["ppo"]


def register_space(algo: str, space: dict[str, tuple]) -> None:
    """Add (or replace) the search space of ``algo`` (:data:`SEARCH_SPACES`' format)."""
    for name, dist in space.items():
        _check_dist(name, dist)
    SEARCH_SPACES[algo] = dict(space)


def _check_dist(name: str, dist: tuple) -> None:
    kinds = ("loguniform", "uniform", "int", "choice")
    if not (isinstance(dist, tuple) and dist and dist[0] in kinds):
        raise ValueError(f"search space: {name}: a ({'|'.join(kinds)}, ...) tuple, got {dist!r}")


def tune_space(space: dict[str, tuple]) -> dict[str, Any]:
    """:data:`SEARCH_SPACES`' format as Ray Tune's sampling objects (OptunaSearch converts them)."""
    from ray import tune

    out: dict[str, Any] = {}
    for name, dist in space.items():
        _check_dist(name, dist)
        kind, *params = dist
        if kind == "choice":
            out[name] = tune.choice(list(params[0]))
        elif kind == "loguniform":
            out[name] = tune.loguniform(*params)
        elif kind == "uniform":
            out[name] = tune.uniform(*params)
        else:
            out[name] = tune.randint(params[0], params[1] + 1)
    return out


def resolve(name: str) -> Any:
    """``"package.module:attribute"`` -> the attribute."""
    module, _, attr = name.partition(":")
    return getattr(importlib.import_module(module), attr)


# --- the trial --------------------------------------------------------------------------------------


def trial(config: dict[str, Any], *, base: dict[str, Any], args_cls: str, train_fn: str, folder: str) -> None:
    """One trial (a Tune function trainable): train with ``base`` under the sampled ``config``,
    reporting every evaluation's reward to Tune.

    :param config: the options Tune sampled for this trial.
    :param base: the other arguments (a dict of ``args_cls``'s fields).
    :param args_cls: the arguments' dataclass, ``module:Class``.
    :param train_fn: ``train(args, argv=..., on_evaluation=...)``, ``module:function``.
    :param folder: the search folder; the trial's run folder is ``folder/trial_<id>``.
    """
    from ray import tune

    cls, fn = resolve(args_cls), resolve(train_fn)
    trial_id = tune.get_context().get_trial_id()
    args = cls(**{**base, **config, "runs_dir": folder, "run_name": f"trial_{trial_id}", "resume": False,
                  "ship": "", "progress_bar": False})

    def report(row: dict[str, float]) -> None:
        metrics = {METRIC: row["mean_reward"], **{k: x for k, x in row.items() if isinstance(x, (int, float))}}
        tune.report({k: (None if isinstance(x, float) and not math.isfinite(x) else x) for k, x in metrics.items()})

    argv = [f"--{k.replace('_', '-')}={x}" for k, x in sorted(config.items())]
    fn(args, argv=argv, on_evaluation=report)


# --- the search ---------------------------------------------------------------------------------


def search(args: Any, trials: int, *, address: str | None = None, cpus: int | None = None,
           space: dict[str, tuple] | None = None,
           args_cls: str = "training.agent:AgentArgs", train_fn: str = "training.agent:train",
           progress: bool = True) -> Path:
    """Run ``trials`` trials of ``args``' search on Ray Tune; write ``best_config.json``; return the search folder.

    :param args: the arguments every trial starts from (a dataclass with ``algo``, ``seed``,
        ``n_envs``, ``timesteps``, ``eval_freq``, ``runs_dir``, ``run_name``).
    :param trials: how many (``--tune N``).
    :param address: a Ray cluster to join (``auto`` or ``HOST:PORT``); default a local instance.
    :param cpus: the local instance's CPUs (``--tune-cpus``; default all of this machine's): at most
        ``cpus // n_envs`` trials run at once. Not with ``address`` (the cluster has its own).
    :param space: the search space (default ``SEARCH_SPACES[args.algo]``).
    """
    if not (isinstance(trials, int) and trials >= 1):
        raise ValueError(f"tune: the number of trials must be >= 1, got {trials!r}")
    if getattr(args, "resume", False):
        raise ValueError("resume: not with --tune (each trial is a new run)")
    per_trial = max(1, int(getattr(args, "n_envs", 1)))
    if cpus is not None:
        if not (isinstance(cpus, int) and cpus >= per_trial):
            raise ValueError(f"tune_cpus: at least --n-envs ({per_trial}) CPUs, an integer, got {cpus!r}")
        if address is not None:
            raise ValueError("tune_cpus: only with a local Ray instance, not with --address")
    if hasattr(args, "validate"):
        args.validate()
    if space is None:
        if args.algo not in SEARCH_SPACES:
            raise ValueError(f"algo: no search space for {args.algo!r} (known: {', '.join(SEARCH_SPACES)})")
        space = SEARCH_SPACES[args.algo]
    names = {f.name for f in fields(args)}
    unknown = sorted(set(space) - names)
    if unknown:
        raise ValueError(f"search space: {', '.join(unknown)} are not options of {type(args).__name__}")

    from experiments.runner import connect, import_ray

    ray = import_ray()
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.optuna import OptunaSearch

    folder = (Path(args.runs_dir) / (args.run_name or f"LidarPitch-v0__{args.algo}__tune{args.seed}")).resolve()
    if (folder / "best_config.json").exists():
        raise FileExistsError(f"run_name: the search {folder} exists; pass another --run-name or --seed")
    folder.mkdir(parents=True, exist_ok=True)
    os.environ["RAY_CHDIR_TO_TRIAL_DIR"] = "0"  # trials keep the driver's working directory
    base = {k: x for k, x in asdict(args).items() if k not in space}
    evaluations = max(1, args.timesteps // args.eval_freq)
    owned = connect(address, cpus or os.cpu_count() or 1)
    try:
        trainable = tune.with_resources(
            tune.with_parameters(trial, base=base, args_cls=args_cls, train_fn=train_fn, folder=str(folder)),
            {"cpu": per_trial})
        tuner = tune.Tuner(
            trainable,
            param_space=tune_space(space),
            tune_config=tune.TuneConfig(
                metric=METRIC, mode="max", num_samples=trials,
                search_alg=OptunaSearch(seed=int(args.seed)),
                scheduler=ASHAScheduler(max_t=evaluations, grace_period=1, reduction_factor=2,
                                        stop_last_trials=False)),
            run_config=tune.RunConfig(name="tune", storage_path=str(folder), verbose=1 if progress else 0),
        )
        grid = tuner.fit()
    finally:
        if owned:
            ray.shutdown()
    return write_results(folder, grid, base, space, args, trials, type(args))


def write_results(folder: Path, grid: Any, base: dict[str, Any], space: dict[str, tuple], args: Any, trials: int,
                  cls: type) -> Path:
    """``trials.json`` and ``best_config.json`` from Tune's result grid."""
    from experiments.io import write_json

    records = []
    for result in grid:
        frame = result.metrics_dataframe
        rewards = [float(x) for x in frame[METRIC]] if frame is not None and METRIC in frame else []
        records.append({"trial": f"trial_{result.metrics.get('trial_id', '?')}" if result.metrics else None,
                        "config": result.config, "best_eval_reward": max(rewards) if rewards else None,
                        "last_eval_reward": rewards[-1] if rewards else None, "evaluations": len(rewards),
                        "error": str(result.error) if result.error else None})
    write_json(folder / "trials.json", {"metric": METRIC, "mode": "max", "trials": records})
    scored = [r for r in records if r["best_eval_reward"] is not None]
    if not scored:
        raise SystemExit(f"tune: no trial reported an evaluation (see {folder / 'trials.json'})")
    best = max(scored, key=lambda r: r["best_eval_reward"])
    full = {k: x for k, x in {**base, **best["config"]}.items() if k not in PER_RUN}
    write_json(folder / "best_config.json", {
        "format": CONFIG_FORMAT, "args": full,
        "search": {"trials": trials, "metric": METRIC, "best_eval_reward": best["best_eval_reward"],
                   "trial_run": str(folder / best["trial"]) if best["trial"] else None,
                   "space": {k: list(d) for k, d in space.items()}, "seed": getattr(args, "seed", None)},
    })
    print(f"{folder}: {len(records)} trials; best {METRIC} {best['best_eval_reward']:.4g} ({best['trial']}): "
          + ", ".join(f"{k}={x:.4g}" if isinstance(x, float) else f"{k}={x}" for k, x in best["config"].items()))
    print(f"replay it: python train.py agent --config {folder / 'best_config.json'}")
    return folder


def read_config(path: str | os.PathLike, cls: type) -> dict[str, Any]:
    """The arguments of a configuration file (``best_config.json``) for the dataclass ``cls``;
    ``ValueError`` naming what is wrong. Per-invocation fields (run folder, resume) are not read."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"config: {path} does not exist")
    try:
        data = json.loads(path.read_text())
    except ValueError as err:
        raise ValueError(f"config: {path} is not JSON ({err})") from None
    if not (isinstance(data, dict) and data.get("format") == CONFIG_FORMAT and isinstance(data.get("args"), dict)):
        raise ValueError(f"config: {path} is not a {CONFIG_FORMAT} file")
    names = {f.name for f in fields(cls)} if is_dataclass(cls) else set()
    unknown = sorted(set(data["args"]) - names)
    if unknown:
        raise ValueError(f"config: {path}: unknown options {', '.join(unknown)}")
    return {k: x for k, x in data["args"].items() if k not in PER_RUN}
