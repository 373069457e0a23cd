"""``python evaluate.py`` (``compare``): every named policy on the paper's scenarios, paired seeds, one report.

Every policy runs the same episodes: each (scenario, seed) is one scene, people and device draw,
so policy A and policy B differ only by how they scan (a paired design). Episodes run in
``--workers`` processes (each builds its policies by name). The report answers, with 95 %
bootstrap confidence intervals, which policy scans better, where, and which score makes the
difference.

    python evaluate.py                                  # the main job: all policies, 5 scenarios, 20 seeds
    python evaluate.py --quick --out /tmp/cmp            # a smoke run, under a minute
    python evaluate.py --policies sb3,fixed-12 --scenarios paper-5ms --seeds 1000-1019

Writes, atomically (a half report never replaces a whole one), ``--out`` (``reports/compare``):

* ``results.csv``: one row per policy × scenario × seed (scores, reward, steps, wall seconds);
* ``summary.json``: per scenario × policy each score's mean and 95 % CI (``n`` defined episodes,
  ``n_undefined`` left out), the paired comparisons, and the generated findings;
* ``report.md`` with ``learning_curve.png``, ``scores.png`` and ``clouds/<policy>.png``.

The headline metric is the scan quality Q (``docs/models.md`` §8): the expected usable density of a
target's latest frame over the time it was in reach, each complete frame worth its density
discounted by its deformation (points/m²). Beside it, every paper index: TAP, integrity, usable
frames per second, density, deformation and the useful ratio. ``fixed-best`` is a reference row:
per scenario, the fixed full-range sweep of ``--fixed-grid`` with the best mean Q on these very
episodes (chosen in hindsight: an envelope no real fixed policy can beat).

A policy that cannot be built is an error (one line, exit status 1) unless ``--skip-missing``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.io import atomic_dir, write_json

PAPER_SCENARIOS = ("paper-1ms", "paper-3ms", "paper-5ms", "paper-random")
DEFAULT_SCENARIOS = (*PAPER_SCENARIOS, "multi-target")
DEFAULT_SEEDS = tuple(range(1000, 1020))
DEFAULT_OUT = Path("reports/compare")
DEFAULT_CURVE = Path(__file__).resolve().parent.parent / "models" / "agent_learning_curve.csv"
SCORES = ("tap", "integrity", "usable_frames_per_s", "density", "deformation", "useful_ratio")
METRIC = "scan_quality"
MOTION = ("pitch_speed_in_reach_deg_s", "command_speed_in_reach_deg_s", "at_plan_share", "search_share")
#: Q without the complete frames assembled near the scanner (experiments.near_frames, docs/models.md §8.9):
#: a diagnostic beside the headline, not a score any policy is trained or tuned on
NEAR = "q_far"
SUMMARY_KEYS = (*SCORES, METRIC, NEAR, "reward", "pitch_speed_deg_s", "pitch_span_deg", *MOTION)
COLUMNS = ("policy", "scenario", "seed", METRIC, NEAR, "near_frames", *SCORES, "density_per_s", "sweeps", "in_reach", "in_reach_s",
           "reward", "pitch_speed_deg_s", "pitch_span_deg", *MOTION, "steps", "wall_s")
FIXED_BEST = "fixed-best"  # the reference row: per scenario, the grid's best fixed speed in hindsight
DEFAULT_FIXED_GRID = (5.0, 8.0, 12.0, 16.0, 24.0, 36.0, 60.0)
LEARNED = "sb3"
ORACLE_AGENT = "sb3-oracle"  # the learned planner on ground-truth features: against the oracle cascade
AGENTS = (LEARNED, "sb3-mtrs", ORACLE_AGENT)  # the learned planners: scan only, the MTRS's features, the truth's
CASCADE = "cascade"
ORACLE = "cascade-oracle"  # the cascade on ground-truth perception: the cascade's upper bound
RANGE_MATCHED = "fixed-range-matched"  # the cascade's range model at a fixed speed: a fixed sweep too
RANGE_MATCHED_ORACLE = "fixed-range-matched-oracle"  # the same on the true distance: the range model's worth alone
PASS = "cascade-pass"  # the cascade with the partial-pass rule (ours, docs/models.md §3.6)
ORACLE_PASS = "cascade-oracle-pass"  # its oracle
QUICK = {"policies": (LEARNED, "fixed-12"), "fallback": ("fixed-12", "fixed-24"), "scenarios": ("paper-3ms", "multi-target"),
         "seeds": (1000,), "episode_seconds": 3.0}
LABELS = {"tap": "TAP", "integrity": "integrity", "density": "density (pts/m²)", "useful_ratio": "useful ratio",
          "deformation": "deformation (mm)", "usable_frames_per_s": "usable frames/s", METRIC: "Q (pts/m²)",
          NEAR: "Q_far (pts/m²)", "reward": "reward"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policies", default=None,
                        help="comma-separated policy names (default: every registered policy that can be built, "
                             "but the ones made of other policies: speed-switch-oracle, disagreement-gate)")
    parser.add_argument("--scenarios", default=None,
                        help=f"comma-separated scenarios (default: {','.join(DEFAULT_SCENARIOS)})")
    parser.add_argument("--seeds", default=None,
                        help="seeds shared by every policy: a list and/or ranges, e.g. 1000-1009,2000 "
                             f"(default: {DEFAULT_SEEDS[0]}-{DEFAULT_SEEDS[-1]})")
    parser.add_argument("--episode-seconds", type=float, default=None, help="episode length (default: 20)")
    parser.add_argument("--workers", type=int, default=2, help="episodes in parallel processes (default: 2)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"report folder (default: {DEFAULT_OUT})")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 2 policies x 2 scenarios x 1 seed x 3 s episodes (explicit options win)")
    parser.add_argument("--curve", type=Path, default=DEFAULT_CURVE,
                        help="the agent's learning curve CSV (default: models/agent_learning_curve.csv)")
    parser.add_argument("--cloud-scenario", default=None,
                        help="scenario of the point-cloud pictures, on the first seed (default: multi-target or the first)")
    parser.add_argument("--no-figures", action="store_true", help="skip the figures (tables only)")
    parser.add_argument("--fixed-grid", default=None,
                        help="pitch speeds (deg/s) of the full-range sweeps behind the fixed-best row; 'none' for no "
                             f"fixed-best row (default: {','.join(f'{v:g}' for v in DEFAULT_FIXED_GRID)}; none with "
                             "--quick)")
    parser.add_argument("--skip-missing", action="store_true",
                        help="leave out a policy that cannot be built (missing weights...) instead of stopping")
    parser.add_argument("--ray-model", choices=("bullet", "analytic"), default=None,
                        help="how the lidar's rays meet bodies (EnvConfig.ray_model; default: the env's, analytic)")
    from experiments.runner import add_arguments as add_runner_arguments

    add_runner_arguments(parser)


# --- the plan -------------------------------------------------------------------------------------


def parse_seeds(text: str) -> list[int]:
    """``"1000-1002,7"`` -> ``[1000, 1001, 1002, 7]`` (seeds >= 0); ``ValueError`` on a bad item or a repeat."""
    seeds: list[int] = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        try:
            lo, sep, hi = item.partition("-")
            a, b = int(lo), int(hi) if sep else int(lo)
            if a < 0 or b < a:
                raise ValueError
            seeds.extend(range(a, b + 1))
        except ValueError:
            raise ValueError(f"seeds: {item!r} is not a seed or an ascending range a-b") from None
    if not seeds:
        raise ValueError("seeds: no seed given")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds: repeated seeds in {text!r}")
    return seeds


def _names(text: str | None) -> list[str] | None:
    return None if text is None else [s.strip() for s in text.split(",") if s.strip()]


def report_order(names: Iterable[str]) -> list[str]:
    """The cascade, its oracle and the agent first, then the others (fixed sweeps by speed, numbers in order)."""
    import re

    first = [CASCADE, ORACLE, *AGENTS]

    def key(name: str) -> tuple:
        parts = tuple((0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", name) if t)
        return (first.index(name) if name in first else len(first), parts)

    return sorted(names, key=key)


def _fixed_name(speed_deg_s: float) -> str:
    if not (math.isfinite(speed_deg_s) and speed_deg_s > 0):
        raise ValueError(f"fixed_grid: speeds must be > 0, got {speed_deg_s!r}")
    return f"fixed-{speed_deg_s:g}"


def check_policies(names: Iterable[str]) -> tuple[list[str], dict[str, str], dict[str, bool], list[str], dict[str, str]]:
    """Build each named policy once: (the buildable ones, {skipped: reason}, {name: needs the camera}, fixed
    sweeps, {name: :func:`weights_digest`}).

    A policy that needs the camera says so with a true ``requires_camera`` (or ``uses_camera``).
    """
    from policies import FixedSweep, load_policy

    ok, skipped, camera, fixed, weights = [], {}, {}, [], {}
    for name in names:
        try:
            policy = load_policy(name)
        except (ValueError, FileNotFoundError, OSError, ImportError) as err:
            skipped[name] = f"{type(err).__name__}: {err}"
            continue
        ok.append(name)
        camera[name] = bool(getattr(policy, "requires_camera", False) or getattr(policy, "uses_camera", False))
        if isinstance(policy, FixedSweep):
            fixed.append(name)
        weights[name] = weights_digest(policy)
    return ok, skipped, camera, fixed, weights


def weights_digest(policy: Any) -> str:
    """A short SHA-256 of the files of the policy's :meth:`~policies.base.Policy.weight_files` and
    of its :meth:`~policies.base.Policy.settings` (``""`` for a policy with neither): part of its
    episodes' keys in the episode log, so that new weights or a changed default run them again."""
    files = list(getattr(policy, "weight_files", lambda: [])())
    settings = getattr(policy, "settings", lambda: {})()
    if not files and not settings:
        return ""
    h = hashlib.sha256()
    for path in files:
        h.update(Path(path).read_bytes())
    if settings:
        h.update(json.dumps(settings, sort_keys=True, default=repr).encode())
    return h.hexdigest()[:12]


def _default_ray_model() -> str:
    from lidar_pitch_env.config import EnvConfig

    return EnvConfig().ray_model


@dataclass(frozen=True)
class Task:
    """One episode: a policy on a scenario from a seed (and, for one episode per policy, its cloud picture)."""

    policy: str
    scenario: str
    seed: int
    episode_s: float
    camera: bool
    cloud_path: str | None = None
    weights: str = ""  # weights_digest of the policy: new weights make new episodes
    ray_model: str = field(default_factory=lambda: _default_ray_model())  # EnvConfig.ray_model


def plan(policies: Sequence[str], scenarios: Sequence[str], seeds: Sequence[int], episode_s: float,
         camera: dict[str, bool], cloud_dir: Path | None, cloud_scenario: str | None,
         weights: dict[str, str] | None = None, ray_model: str | None = None) -> list[Task]:
    """Every policy × scenario × seed; camera policies first (the slow ones start early, the bar stays honest)."""
    tasks = []
    for seed in seeds:
        for scenario in scenarios:
            for policy in policies:
                cloud = None
                if cloud_dir is not None and scenario == cloud_scenario and seed == seeds[0]:
                    cloud = str(cloud_dir / f"{policy}.png")
                tasks.append(Task(policy, scenario, int(seed), episode_s, camera.get(policy, False), cloud,
                                  (weights or {}).get(policy, ""), ray_model or _default_ray_model()))
    return sorted(tasks, key=lambda t: not t.camera)


def grid_only(meta: dict[str, Any]) -> list[str]:
    """The fixed grid's sweeps that are not policies of the job: run for ``fixed-best`` only."""
    return [p for p in meta["fixed_grid"] if p not in meta["policies"]]


def job_tasks(meta: dict[str, Any], cloud_dir: Path | None = None) -> list[Task]:
    """The job's episodes (``meta`` from :func:`resolve`): its policies, then :func:`grid_only`'s sweeps."""
    rays = meta.get("ray_model")
    tasks = plan(meta["policies"], meta["scenarios"], meta["seeds"], meta["episode_s"], meta["camera"],
                 cloud_dir, meta["cloud_scenario"], meta.get("weights"), rays)
    return tasks + plan(grid_only(meta), meta["scenarios"], meta["seeds"], meta["episode_s"], {}, None, None,
                        ray_model=rays)


# --- the episodes (run in worker processes) -------------------------------------------------------

_POLICIES: dict[str, Any] = {}


def run_task(task: Task) -> dict[str, Any]:
    """Run one episode; return its results.csv row (and draw its cloud when asked)."""
    from experiments.episodes import run_episode
    from lidar_pitch_env.config import EnvConfig
    from policies import load_policy

    if task.policy not in _POLICIES:
        _POLICIES[task.policy] = load_policy(task.policy)
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(1)
    policy = _POLICIES[task.policy]
    start = time.perf_counter()
    result = run_episode(policy, task.scenario, task.seed, task.episode_s, camera=task.camera,
                         keep_env=True, config=EnvConfig(ray_model=task.ray_model))
    wall = time.perf_counter() - start
    try:
        from experiments.near_frames import frame_split

        env = result.env.unwrapped
        near = frame_split(env.scorer)  # the evaluator's records, after the episode
        if task.cloud_path is not None:
            from experiments.plots import cloud_figure

            cloud_figure(env.cloud.xyz, env.cloud.owner, Path(task.cloud_path),
                         f"{task.policy} on {task.scenario}, seed {task.seed}")
            from experiments.html_report import save_cloud_sample  # for report.html's 3D view

            save_cloud_sample(env, Path(task.cloud_path).with_suffix(".npz"))
    finally:
        result.env.close()
    s = result.scores
    pitch = np.asarray(result.pitch_deg, dtype=float)
    dt = task.episode_s / max(result.steps, 1)
    row = {"policy": task.policy, "scenario": task.scenario, "seed": task.seed}
    row[METRIC] = s[METRIC]
    row[NEAR], row["near_frames"] = near["q_far"], near["near_frames"]
    row.update({k: s[k] for k in SCORES})
    row.update(density_per_s=s["density_per_s"], sweeps=s["sweeps"], in_reach=s["in_reach"], in_reach_s=s["in_reach_s"],
               reward=result.total_reward,
               pitch_speed_deg_s=float(np.mean(np.abs(np.diff(pitch))) / dt) if len(pitch) > 1 else math.nan,
               pitch_span_deg=float(np.percentile(pitch, 95) - np.percentile(pitch, 5)) if len(pitch) else math.nan,
               **{k: result.motion.get(k, math.nan) for k in MOTION}, steps=result.steps, wall_s=wall)
    return row


def task_key(task: Task) -> str:
    """An episode's key in the episode log: everything that changes its row (the policy's weights
    too: after new weights are shipped, ``--resume`` runs that policy's episodes again; and the
    ray model, so that a log of one model is not resumed on the other)."""
    key = f"{task.policy}|{task.scenario}|{task.seed}|{task.episode_s!r}"
    if task.ray_model != "bullet":  # keys without it are Bullet episodes (every log so far)
        key += f"|rays={task.ray_model}"
    return f"{key}|{task.weights}" if task.weights else key


def run_tasks(tasks: Sequence[Task], workers: int, options: Any = None, log: Path | None = None,
              resume: bool = False) -> list[dict[str, Any]]:
    """All episodes on the runner's backend (``options``: :class:`experiments.runner.RunnerOptions`;
    default ``workers`` spawned processes, this one for 1) under a progress bar, each appended to
    ``log`` as it finishes; ``resume`` runs only those not in the log (the cloud pictures' episodes
    always run). ``SystemExit`` naming the episodes that failed twice, the others kept in the log."""
    from experiments import runner

    options = options or runner.RunnerOptions(workers=workers)
    outcome = runner.run_tasks(run_task, tasks, options, key=task_key, log=log, resume=resume,
                               rerun=lambda t: t.cloud_path is not None)
    outcome.check("episodes")
    rows = outcome.ok()
    order = {(t.policy, t.scenario, t.seed): i for i, t in enumerate(
        sorted(tasks, key=lambda t: (t.scenario, t.policy, t.seed)))}
    return sorted(rows, key=lambda r: order[(r["policy"], r["scenario"], r["seed"])])


# --- the numbers ----------------------------------------------------------------------------------


def _values(rows: Sequence[dict[str, Any]], policy: str, scenario: str, key: str, seeds: Sequence[int]) -> list[float]:
    """``key`` of ``policy`` on ``scenario`` in seed order (NaN where missing)."""
    by_seed = {r["seed"]: r.get(key, math.nan) for r in rows if r["policy"] == policy and r["scenario"] == scenario}
    return [float(by_seed.get(s, math.nan)) for s in seeds]


def summarise(rows: Sequence[dict[str, Any]], policies: Sequence[str], scenarios: Sequence[str],
              seeds: Sequence[int], fixed: Sequence[str] = ()) -> dict[str, Any]:
    """Per scenario × policy: each score's mean and CI; per scenario: the paired comparisons."""
    from experiments.stats import mean_ci, paired

    scores: dict[str, dict[str, Any]] = {}
    comparisons: dict[str, list[dict[str, Any]]] = {}
    for sc in scenarios:
        scores[sc] = {p: {k: mean_ci(_values(rows, p, sc, k, seeds)) for k in SUMMARY_KEYS} for p in policies}
        comparisons[sc] = []
        for a, b, role in comparison_pairs(policies, scores[sc], fixed):
            item = {"a": a, "b": b, "role": role, "metric": METRIC,
                    **paired(_values(rows, a, sc, METRIC, seeds), _values(rows, b, sc, METRIC, seeds)),
                    "scores": {k: paired(_values(rows, a, sc, k, seeds), _values(rows, b, sc, k, seeds))
                               for k in (METRIC, NEAR, *SCORES, "pitch_speed_deg_s", "pitch_span_deg")}}
            comparisons[sc].append(item)
    return {"scores": scores, "paired": comparisons, "reward_vs_q": reward_vs_q(rows, scenarios)}


def reward_vs_q(rows: Sequence[dict[str, Any]], scenarios: Sequence[str]) -> dict[str, dict[str, float]]:
    """Per scenario, Spearman's rho between the episodes' return and their Q (every policy and seed):
    the reward is built so that, on a seed, more reward means a higher Q."""
    from scipy.stats import spearmanr

    out = {}
    for sc in scenarios:
        pairs = [(r["reward"], r[METRIC]) for r in rows if r["scenario"] == sc
                 and math.isfinite(r["reward"]) and math.isfinite(r[METRIC])]
        rho = float(spearmanr(*zip(*pairs)).statistic) if len(pairs) >= 3 and len({q for _, q in pairs}) > 1 \
            else math.nan
        out[sc] = {"spearman_rho": rho, "episodes": len(pairs)}
    return out


def fixed_best_rows(rows: Sequence[dict[str, Any]], grid: Sequence[str], scenarios: Sequence[str],
                    seeds: Sequence[int]) -> tuple[list[dict[str, Any]], dict[str, str]]:
    """The ``fixed-best`` rows: per scenario, the grid sweep with the highest mean Q on these episodes.

    Chosen in hindsight on the very seeds it is then scored on (an envelope, not a policy).
    Returns the rows (relabelled copies) and ``{scenario: chosen sweep}``.
    """
    from experiments.stats import mean_ci

    out, chosen = [], {}
    for sc in scenarios:
        means = {p: mean_ci(_values(rows, p, sc, METRIC, seeds))["mean"] for p in grid}
        ok = {p: m for p, m in means.items() if math.isfinite(m)}
        if not ok:
            continue
        best = max(ok, key=ok.__getitem__)
        chosen[sc] = best
        out += [{**r, "policy": FIXED_BEST} for r in rows if r["policy"] == best and r["scenario"] == sc]
    return out, chosen


def comparison_pairs(policies: Sequence[str], scenario_scores: dict[str, Any],
                     fixed_sweeps: Sequence[str]) -> list[tuple[str, str, str]]:
    """(A, B, role): the cascade against every fixed sweep (``fixed-range-matched`` included),
    ``fixed-best``, its oracle, every agent and ``fixed-range-matched-oracle``; ``cascade-pass``
    (the partial-pass rule) against the cascade, every fixed sweep and ``fixed-best``, and its
    oracle against ``cascade-oracle``; the oracle against the scan-only agent, the agent on the
    truth's features and ``fixed-range-matched-oracle`` (what the speed model adds on the truth)
    (as available)."""
    fixed = [p for p in fixed_sweeps if p in policies]
    if RANGE_MATCHED in policies and RANGE_MATCHED not in fixed:
        fixed.append(RANGE_MATCHED)
    agents = [p for p in AGENTS if p in policies]
    pairs = []
    if CASCADE in policies:
        pairs += [(CASCADE, p, "cascade vs fixed sweep") for p in fixed]
        if FIXED_BEST in policies:
            pairs.append((CASCADE, FIXED_BEST, "cascade vs fixed-best"))
        if ORACLE in policies:
            pairs.append((CASCADE, ORACLE, "cascade vs oracle cascade"))
        pairs += [(CASCADE, p, "cascade vs agent") for p in agents]
        if RANGE_MATCHED_ORACLE in policies:
            pairs.append((CASCADE, RANGE_MATCHED_ORACLE, "cascade vs oracle range model"))
    if PASS in policies:  # the partial-pass rule: against the cascade without it, and against the fixed sweeps
        if CASCADE in policies:
            pairs.append((PASS, CASCADE, "partial-pass cascade vs cascade"))
        pairs += [(PASS, p, "partial-pass cascade vs fixed sweep") for p in fixed]
        if FIXED_BEST in policies:
            pairs.append((PASS, FIXED_BEST, "partial-pass cascade vs fixed-best"))
    if ORACLE_PASS in policies and ORACLE in policies:
        pairs.append((ORACLE_PASS, ORACLE, "partial-pass oracle vs oracle cascade"))
    if ORACLE in policies:
        pairs += [(ORACLE, p, "oracle cascade vs agent") for p in agents if p in (LEARNED, ORACLE_AGENT)]
        if RANGE_MATCHED_ORACLE in policies:  # on the truth, what the speed model adds to the range model
            pairs.append((ORACLE, RANGE_MATCHED_ORACLE, "oracle cascade vs oracle range model"))
    if not pairs and len(policies) > 1:  # neither the cascade nor the oracle: the best against the next
        ranked = sorted(policies, key=lambda p: -_finite(scenario_scores[p][METRIC]["mean"], -math.inf))
        pairs.append((ranked[0], ranked[1], "best vs next"))
    return pairs


def _finite(x: float, default: float) -> float:
    return x if math.isfinite(x) else default


# --- the words ------------------------------------------------------------------------------------


def _fmt(x: float, key: str = "") -> str:
    if not math.isfinite(x):
        return "–"
    if key == "deformation":
        x *= 1000.0  # m -> mm at the edge
    if abs(x) >= 100:
        return f"{x:.0f}"
    if abs(x) >= 10:
        return f"{x:.1f}"
    if 0 < abs(x) < 0.1:
        return f"{x:.2g}"  # useful ratios are small: keep two significant digits
    return f"{x:.2f}"


def _cell(stat: dict[str, float], key: str) -> str:
    text = _fmt(stat["mean"], key)
    if math.isfinite(stat["ci95_low"]):
        text += f" [{_fmt(stat['ci95_low'], key)}, {_fmt(stat['ci95_high'], key)}]"
    if stat["n_undefined"]:
        text += f" (n={stat['n']})"
    return text


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0 else math.nan


def explain(sc: str, item: dict[str, Any]) -> str:
    """One sentence of verdict and one of cause, for one paired comparison, from its numbers only."""
    from experiments.stats import MIN_PAIRS, verdict

    a, b, n = item["a"], item["b"], item["n_pairs"]
    if n == 0:
        return f"**{sc}**: {a} vs {b}: no seed where both define Q."
    v = verdict(item)
    diff = f"{item['mean_diff']:+.1f}"
    if math.isfinite(item["diff_ci95_low"]):
        diff += f", 95 % CI [{item['diff_ci95_low']:+.1f}, {item['diff_ci95_high']:+.1f}]"
    head = {1: f"{a} scans better than {b}", -1: f"{b} scans better than {a}",
            0: f"no clear winner between {a} and {b}"
            + (f" (only {n} seed{'s' if n > 1 else ''}: no verdict)" if n < MIN_PAIRS else " (the CI includes 0)")}[v]
    text = (f"**{sc}**: {head}: Q {_fmt(item['mean_a'])} vs {_fmt(item['mean_b'])} pts/m² "
            f"(paired difference {diff}; {a} higher on {item['wins']}/{n} seeds).")
    s = item["scores"]
    extras = []
    for key in ("tap", "integrity", "usable_frames_per_s", "density", "deformation", "useful_ratio"):
        ma, mb = s[key]["mean_a"], s[key]["mean_b"]
        if math.isfinite(ma) and math.isfinite(mb):
            unit = {"deformation": " mm", "density": " pts/m²"}.get(key, "")
            extras.append(f"{key.replace('_', ' ')} {_fmt(ma, key)} vs {_fmt(mb, key)}{unit}")
    sp, span = s["pitch_speed_deg_s"], s["pitch_span_deg"]
    if math.isfinite(sp["mean_a"]) and math.isfinite(sp["mean_b"]):
        extras.append(f"{a} moves the head at {sp['mean_a']:.0f} deg/s over {span['mean_a']:.0f} deg, "
                      f"{b} at {sp['mean_b']:.0f} deg/s over {span['mean_b']:.0f} deg")
    if extras:
        text += " " + "; ".join(extras) + "."
    return text


def findings(summary: dict[str, Any], scenarios: Sequence[str], policies: Sequence[str]) -> list[str]:
    """The report's answers, each built from summary numbers: per scenario, then across scenarios."""
    from experiments.stats import verdict

    lines = []
    tally: dict[str, dict[str, list[str]]] = {}
    for sc in scenarios:
        for item in summary["paired"][sc]:
            lines.append(explain(sc, item))
            t = tally.setdefault(item["role"], {"a": [], "b": [], "tie": []})
            v = verdict(item)
            t["a" if v > 0 else "b" if v < 0 else "tie"].append(f"{sc} ({item['a']} vs {item['b']})")
    overall = []
    for role, t in tally.items():
        a_name, b_name = role.split(" vs ")
        parts = []
        if t["a"]:
            parts.append(f"the {a_name} is better on {', '.join(t['a'])}")
        if t["b"]:
            parts.append(f"the {b_name} is better on {', '.join(t['b'])}")
        if t["tie"]:
            parts.append(f"no difference the seeds support on {', '.join(t['tie'])}")
        overall.append(f"**{role}** (Q, paired 95 % CI): " + "; ".join(parts) + ".")
    near = near_line(summary, scenarios, policies)
    if near:
        overall.append(near)
    if LEARNED in policies and len(policies) > 1:
        overall.append(objective_line(summary, scenarios, policies))
    if CASCADE not in policies:
        overall.append(f"The cascade is not in this run (no policy named {CASCADE!r} was asked for, or it was "
                       "skipped: see the skipped policies).")
    if LEARNED not in policies:
        overall.append(f"The learned agent ({LEARNED!r}) is not in this run (not asked for, or skipped).")
    return overall + lines


def near_line(summary: dict[str, Any], scenarios: Sequence[str], policies: Sequence[str],
              least: float = 0.05) -> str | None:
    """The policies whose mean Q owes at least ``least`` of itself to frames assembled past the scanner
    (1 - mean Q_far / mean Q; docs/models.md §8.9), per scenario; ``None`` when none does."""
    parts = []
    for sc in scenarios:
        owed = []
        for p in policies:
            st = summary["scores"][sc][p]
            q, far = st[METRIC]["mean"], st.get(NEAR, {}).get("mean", math.nan)
            if math.isfinite(q) and math.isfinite(far) and q > 0 and 1.0 - far / q >= least:
                owed.append(f"{p} {100 * (1.0 - far / q):.0f} %")
        if owed:
            parts.append(f"{sc}: {', '.join(owed)}")
    if not parts:
        return None
    return ("**Frames past the scanner** (the share of mean Q that Q_far leaves out: complete frames most of "
            "whose returns were taken within 2 m, where no look of the range sees a person whole; "
            "docs/models.md §8.9): " + "; ".join(parts) + ".")


def objective_line(summary: dict[str, Any], scenarios: Sequence[str], policies: Sequence[str]) -> str:
    """How the agent's own objective (the env's reward) and Q rank it, and how it moves the head."""
    def top(sc: str, key: str) -> str | None:
        means = {p: summary["scores"][sc][p][key]["mean"] for p in policies}
        means = {p: m for p, m in means.items() if math.isfinite(m)}
        return max(means, key=means.__getitem__) if means else None

    best_reward = [sc for sc in scenarios if top(sc, "reward") == LEARNED]
    best_metric = [sc for sc in scenarios if top(sc, METRIC) == LEARNED]
    speed = [summary["scores"][sc][LEARNED]["pitch_speed_deg_s"]["mean"] for sc in scenarios]
    span = [summary["scores"][sc][LEARNED]["pitch_span_deg"]["mean"] for sc in scenarios]
    text = (f"**Objective**: the agent ({LEARNED}) was trained on the env's reward; it has the highest mean reward "
            f"on {len(best_reward)}/{len(scenarios)} scenarios"
            + (f" ({', '.join(best_reward)})" if best_reward else "")
            + f" and the highest Q on {len(best_metric)}/{len(scenarios)}"
            + (f" ({', '.join(best_metric)})" if best_metric else "") + ".")
    if all(math.isfinite(x) for x in speed + span):
        text += (f" It moves the head at {np.mean(speed):.0f} deg/s on average (per scenario "
                 f"{min(speed):.0f}–{max(speed):.0f}) over a {np.mean(span):.0f} deg span (5–95 % of its pitch).")
    return text


def score_table(sc: str, summary: dict[str, Any], policies: Sequence[str]) -> list[str]:
    keys = (METRIC, NEAR, *SCORES, "reward")
    lines = ["| policy | " + " | ".join(LABELS[k] for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for p in policies:
        cells = [_cell(summary["scores"][sc][p][k], k) for k in keys]
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    return lines


def headline_table(summary: dict[str, Any], scenarios: Sequence[str], policies: Sequence[str],
                   fixed_best: dict[str, str]) -> list[str]:
    """Q per policy and scenario: mean [95 % CI] (n), and against the cascade: paired difference [CI], wins/n."""
    lines = ["| policy | " + " | ".join(scenarios) + " |", "|---" * (len(scenarios) + 1) + "|"]
    for p in policies:
        cells = []
        for sc in scenarios:
            st = summary["scores"][sc][p][METRIC]
            text = _cell(st, METRIC).split(" (n=")[0] + f" (n={st['n']})"
            item = next((it for it in summary["paired"][sc] if it["a"] == CASCADE and it["b"] == p), None)
            if item is not None and item["n_pairs"]:
                text += f"; cascade − {p}: {_fmt(item['mean_diff'])}"
                if math.isfinite(item["diff_ci95_low"]):
                    text += f" [{_fmt(item['diff_ci95_low'])}, {_fmt(item['diff_ci95_high'])}]"
                text += f", {item['wins']}/{item['n_pairs']}"
            if p == FIXED_BEST and sc in fixed_best:
                text += f" ({fixed_best[sc]})"
            cells.append(text)
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    return lines


def motion_table(summary: dict[str, Any], scenarios: Sequence[str], policies: Sequence[str]) -> list[str]:
    """How each policy moved the head: over the episode, while someone was in reach, and against its plan."""
    lines = ["| scenario | policy | head speed, episode (deg/s) | head speed in reach | commanded in reach | "
             "at plan (within 10 %) | searching |", "|---|---|---|---|---|---|---|"]
    for sc in scenarios:
        for p in policies:
            st = summary["scores"][sc][p]
            cells = [_fmt(st[k]["mean"]) for k in ("pitch_speed_deg_s", *MOTION)]
            lines.append(f"| {sc} | {p} | " + " | ".join(cells) + " |")
    return lines


def paired_table(summary: dict[str, Any], scenarios: Sequence[str]) -> list[str]:
    lines = ["| scenario | A vs B | P(A beats B) [95 % CI] | A − B, Q [95 % CI] | wins / ties / losses |",
             "|---|---|---|---|---|"]
    for sc in scenarios:
        for it in summary["paired"][sc]:
            p = _fmt(it["p_a_beats_b"])
            if math.isfinite(it["p_ci95_low"]):
                p += f" [{_fmt(it['p_ci95_low'])}, {_fmt(it['p_ci95_high'])}]"
            d = _fmt(it["mean_diff"])
            if math.isfinite(it["diff_ci95_low"]):
                d += f" [{_fmt(it['diff_ci95_low'])}, {_fmt(it['diff_ci95_high'])}]"
            lines.append(f"| {sc} | {it['a']} vs {it['b']} | {p} | {d} | {it['wins']} / {it['ties']} / {it['losses']} |")
    return lines


def differences_table(summary: dict[str, Any], scenarios: Sequence[str]) -> list[str]:
    """Each comparison's paired difference A − B of every score, * where its CI excludes 0."""
    from experiments.stats import verdict

    keys = (METRIC, NEAR, *SCORES, "pitch_speed_deg_s")
    labels = {**LABELS, "pitch_speed_deg_s": "head speed (deg/s)"}
    lines = ["| scenario | A vs B | " + " | ".join(labels[k] for k in keys) + " |", "|---" * (len(keys) + 2) + "|"]
    for sc in scenarios:
        for it in summary["paired"][sc]:
            cells = []
            for k in keys:
                d = it["scores"][k]
                text = f"{_fmt(d['mean_diff'], k)}"
                if math.isfinite(d["diff_ci95_low"]):
                    text += f" [{_fmt(d['diff_ci95_low'], k)}, {_fmt(d['diff_ci95_high'], k)}]"
                    text += "*" if verdict(d) else ""
                if d["n_pairs"] < d["n_seeds"]:
                    text += f" (n={d['n_pairs']})"
                cells.append(text)
            lines.append(f"| {sc} | {it['a']} − {it['b']} | " + " | ".join(cells) + " |")
    return lines


def write_report(out: Path, meta: dict[str, Any], summary: dict[str, Any], rows: Sequence[dict[str, Any]],
                 figures: dict[str, Any]) -> None:
    policies, scenarios, seeds = meta["policies"], meta["scenarios"], meta["seeds"]
    n_ep = len(rows)
    seed_text = f"{seeds[0]}–{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1 \
        else ", ".join(map(str, seeds))
    md = [f"# Learned against analytic: {', '.join(policies)}", "",
          f"{n_ep} episodes: {len(policies)} policies × {len(scenarios)} scenarios × {len(seeds)} seeds "
          f"(the same seeds {seed_text} for every policy: paired), {meta['episode_s']:g} s each, rays met by "
          f"`ray_model={meta.get('ray_model', 'bullet')}`; "
          f"{meta['wall_s']:.0f} s wall {'in this resumed run ' if meta.get('resumed') else ''}with "
          f"{meta['workers']} worker(s); the episodes' own times sum to {meta.get('episode_wall_s', math.nan):.0f} s."
          + (" **Quick smoke run: too few episodes to conclude anything.**" if meta["quick"] else ""), "",
          "## Findings", "",
          "Generated from the numbers below. Q (scan quality, pts/m²) = the time-weighted usable density of a "
          "target's frame over the time it was in reach: a frame counts only when complete (its returns span "
          "90 % of the person's height), discounted by its deformation d as 1 / (1 + d / 0.1 m) "
          "(`docs/models.md` §8). A difference counts when its paired 95 % bootstrap CI excludes 0.",
          ""]
    md += [f"- {line}" for line in summary["findings"]]
    md += ["", "## Headline: Q", "", *headline_table(summary, scenarios, policies, meta.get("fixed_best", {})), "",
           "Each cell: mean Q [95 % CI] (n episodes); for the others, the paired difference cascade − policy "
           "[95 % CI] and the seeds the cascade wins. Return against Q (Spearman's rho over every episode of the "
           "scenario): " + ", ".join(f"{sc} {_fmt(v['spearman_rho'])}" for sc, v in summary["reward_vs_q"].items())
           + ".", ""]
    md += ["", "## Scores per scenario", "",
           "Mean [95 % bootstrap CI] over seeds; (n=k) when only k episodes define the score "
           "(e.g. deformation needs a complete sweep). Q_far is a diagnostic, not a score: Q with the complete "
           "frames most of whose returns were taken within 2 m of the scanner counted as not complete. There no "
           "look of the pitch range sees a person whole, yet a slow pass that joins feet caught at one distance "
           "to a head caught at another counts as complete and is the episode's densest frame "
           "(`docs/models.md` §8.9, `python -m experiments.near_frames`).", ""]
    for sc in scenarios:
        md += [f"### {sc}", "", *score_table(sc, summary, policies), ""]
    if figures.get("scores"):
        md += [f"![scores]({figures['scores']})", "",
               "Q is drawn as a share of the best policy's mean Q in each scenario (its scale runs from a few "
               "pts/m² to hundreds between scenarios); the tables above hold the values.", ""]
    md += ["## How the head moved", "",
           "Mean over seeds. Head speed from the encoder (least-squares slope over each step's 1 ms samples); "
           "'in reach' = steps with someone in reach; 'at plan' = the share of those steps whose speed is within "
           "10 % of the policy's commanded speed (policies that report a command); 'searching' = the share of "
           "them commanding the full default range (nobody perceived).", "",
           *motion_table(summary, scenarios, policies), ""]
    md += ["## Paired comparisons", "",
           "Per scenario on the same seeds: P(A beats B) = the fraction of seeds where A's Q is higher; "
           "the paired difference's CI is a bootstrap over seeds. `fixed-best` is chosen per scenario on "
           "these same episodes (in hindsight, which flatters it).", "", *paired_table(summary, scenarios), "",
           "Paired differences A − B of each score, mean [95 % CI] over the seeds where both define it; "
           "* where the CI excludes 0.", "", *differences_table(summary, scenarios), ""]
    md += ["## Learning curve", ""]
    if figures.get("curve"):
        md += [f"![learning curve]({figures['curve']})", "",
               f"The agent's evaluations while training ({figures['curve_note']}); horizontal lines: the "
               "policies of this report, mean over its scenarios and seeds.", ""]
    else:
        md += [f"No learning curve: {figures.get('curve_note', 'not drawn')}.", ""]
    md += ["## Point clouds", ""]
    if figures.get("clouds"):
        md += [f"One episode per policy: {meta['cloud_scenario']}, seed {seeds[0]}.", ""]
        md += [f"![{p}]({path})" for p, path in figures["clouds"].items()]
        md += [""]
    else:
        md += ["Not drawn.", ""]
    md += ["## Run", "", "| policy | episodes | wall s per episode |", "|---|---|---|"]
    for p in policies:
        walls = [r["wall_s"] for r in rows if r["policy"] == p]
        md.append(f"| {p} | {len(walls)} | {np.mean(walls):.1f} |")
    md += [""]
    if meta["skipped"]:
        md += ["Skipped policies (could not be built):", ""]
        md += [f"- `{p}`: {reason}" for p, reason in meta["skipped"].items()]
        md += [""]
    md += [f"Command: `{meta['command']}`", ""]
    (out / "report.md").write_text("\n".join(md))


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if isinstance(r[k], float) and not math.isfinite(r[k]) else r[k]) for k in COLUMNS})


# --- the figures ----------------------------------------------------------------------------------


def read_curve(path: Path) -> list[dict[str, float]]:
    """A learning-curve CSV as rows of floats (empty cells NaN)."""
    with path.open(newline="") as fh:
        return [{k: (float(x) if x not in ("", None) else math.nan) for k, x in row.items()} for row in csv.DictReader(fh)]


def curve_figure(path: Path, curve_csv: Path, summary: dict[str, Any], policies: Sequence[str],
                 scenarios: Sequence[str], episode_s: float) -> tuple[Path | None, str]:
    """The agent's eval reward, TAP and density against timesteps, the report's policies as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not curve_csv.is_file():
        return None, f"{curve_csv} not found"
    curve = read_curve(curve_csv)
    if not curve:
        return None, f"{curve_csv} is empty"
    t = np.array([r["timesteps"] for r in curve])
    curve_s = curve[0].get("episode_s", math.nan)
    same_length = math.isfinite(curve_s) and abs(curve_s - episode_s) < 1e-9
    panels = (("mean_reward", "reward", "eval reward per episode"), ("tap", "tap", "TAP"),
              ("density", "density", "density (pts/m²)"))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (col, key, label) in zip(axes, panels, strict=True):
        ax.plot(t, [r.get(col, math.nan) for r in curve], "k.-", label="agent (training evaluations)")
        for i, p in enumerate(policies):
            means = [summary["scores"][sc][p][key]["mean"] for sc in scenarios]
            means = [m for m in means if math.isfinite(m)]
            if not means or (key == "reward" and not same_length):
                continue
            style = "-" if p == CASCADE else ":" if p == LEARNED else "--"
            ax.axhline(float(np.mean(means)), ls=style, lw=2 if p == CASCADE else 1.2,
                       color=colours[i % len(colours)], label=f"{p} (this report)")
        ax.set(xlabel="timesteps", ylabel=label, title=label)
    axes[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    note = f"{curve_csv.name}, one episode per evaluation scenario each time"
    if not same_length:
        note += f"; its episodes are {curve_s:g} s and this report's {episode_s:g} s, so no reward lines"
    return path, note


def relative_scores(summary: dict[str, Any], policies: Sequence[str], scenarios: Sequence[str],
                    key: str = METRIC) -> dict[str, dict[str, dict[str, float]]]:
    """``key``'s mean and CI per scenario and policy divided by the best policy's mean in that
    scenario (``{scenario: {policy: {"mean", "ci95_low", "ci95_high"}}}``; NaN where the best is
    not above 0): Q's scale differs by two orders of magnitude between scenarios (a few pts/m² on
    paper-5ms, hundreds on multi-target), so on one axis the small ones read as nothing."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for sc in scenarios:
        means = [summary["scores"][sc][p][key]["mean"] for p in policies]
        best = max((m for m in means if m is not None and np.isfinite(m)), default=float("nan"))
        scale = best if best > 0 else float("nan")
        out[sc] = {p: {k: summary["scores"][sc][p][key][k] / scale for k in ("mean", "ci95_low", "ci95_high")}
                   for p in policies}
    return out


def scores_figure(path: Path, summary: dict[str, Any], policies: Sequence[str], scenarios: Sequence[str]) -> Path:
    """Q as a share of each scenario's best mean (:func:`relative_scores`), TAP, integrity and
    density per scenario and policy, with the 95 % CIs as error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = (METRIC, "tap", "integrity", "density")
    rel = relative_scores(summary, policies, scenarios)
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.2))
    width = 0.8 / max(len(policies), 1)
    x = np.arange(len(scenarios))
    # one colour per policy: the default cycle has 10, and an 11th bar would repeat the first's
    colours = plt.get_cmap("tab10" if len(policies) <= 10 else "tab20").colors
    for ax, key in zip(axes, keys, strict=True):
        for i, p in enumerate(policies):
            st = [rel[sc][p] if key == METRIC else summary["scores"][sc][p][key] for sc in scenarios]
            mean = np.array([s["mean"] for s in st], dtype=float)
            low = np.array([s["ci95_low"] for s in st], dtype=float)
            high = np.array([s["ci95_high"] for s in st], dtype=float)
            err = np.vstack([np.nan_to_num(mean - low), np.nan_to_num(high - mean)])
            ax.bar(x + (i - (len(policies) - 1) / 2) * width, np.nan_to_num(mean), width, yerr=err, capsize=2,
                   label=p, color=colours[i % len(colours)])
        ax.set_xticks(x, scenarios, rotation=20, fontsize=8)
        ax.set_title(f"{LABELS[key]} / the scenario's best mean" if key == METRIC else LABELS[key])
    handles, labels = axes[0].get_legend_handles_labels()  # below the panels: inside, it hid bars
    fig.legend(handles, labels, loc="lower center", ncol=min(len(policies), 11), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --- the job --------------------------------------------------------------------------------------


def resolve(args: argparse.Namespace) -> dict[str, Any]:
    """Policies, scenarios, seeds and episode length from the options (``--quick`` fills the unset ones)."""
    from lidar_pitch_env.scenarios import get_scenario
    from policies.registry import report_policy_names

    quick = bool(args.quick)
    scenarios = _names(args.scenarios) or list(QUICK["scenarios"] if quick else DEFAULT_SCENARIOS)
    for sc in scenarios:
        get_scenario(sc)  # raises ValueError listing the valid names
    seeds = parse_seeds(args.seeds) if args.seeds else list(QUICK["seeds"] if quick else DEFAULT_SEEDS)
    episode_s = args.episode_seconds if args.episode_seconds is not None else (
        QUICK["episode_seconds"] if quick else 20.0)
    if not (math.isfinite(episode_s) and episode_s > 0):
        raise ValueError(f"episode_seconds: must be > 0, got {episode_s!r}")
    if args.workers < 1:
        raise ValueError(f"workers: must be >= 1, got {args.workers!r}")
    wanted = _names(args.policies)
    if wanted is None:
        wanted = list(QUICK["policies"]) if quick else report_order(report_policy_names())
    policies, skipped, camera, fixed, weights = check_policies(wanted)
    if skipped and not getattr(args, "skip_missing", False):
        name, reason = next(iter(skipped.items()))
        raise ValueError(f"policy {name!r} cannot be built ({reason}); pass --skip-missing to leave it out")
    if quick and args.policies is None and len(policies) < 2:
        extra = [p for p in QUICK["fallback"] if p not in policies]
        more, more_skipped, more_camera, more_fixed, more_weights = check_policies(extra[: 2 - len(policies)])
        policies += more
        camera.update(more_camera)
        weights.update(more_weights)
        skipped.update(more_skipped)
        fixed += more_fixed
    if not policies:
        raise ValueError(f"policies: none of {wanted} could be built: {skipped}")
    cloud = args.cloud_scenario or ("multi-target" if "multi-target" in scenarios else scenarios[0])
    if cloud not in scenarios:
        raise ValueError(f"cloud_scenario: {cloud!r} is not among the scenarios {scenarios}")
    default_grid = "none" if quick else ",".join(f"{v:g}" for v in DEFAULT_FIXED_GRID)
    grid_text = (getattr(args, "fixed_grid", None) or default_grid).strip().lower()
    grid = [] if grid_text == "none" else [_fixed_name(float(x)) for x in grid_text.split(",") if x.strip()]
    return {"policies": policies, "skipped": skipped, "camera": camera, "fixed": fixed, "weights": weights,
            "scenarios": scenarios,
            "seeds": seeds, "fixed_grid": grid,
            "episode_s": float(episode_s), "workers": int(args.workers), "quick": quick, "cloud_scenario": cloud,
            "ray_model": getattr(args, "ray_model", None) or _default_ray_model()}


def _write_html(out: Path, summary: dict[str, Any], meta: dict[str, Any]) -> None:
    """report.html beside report.md (experiments/html_report.py), when plotly is installed."""
    try:
        from experiments.html_report import write_html

        write_html(out / "report.html", (out / "report.md").read_text(), summary, meta["policies"], meta["scenarios"],
                   clouds={p: out / "clouds" / f"{p}.npz" for p in meta["policies"]}, labels=LABELS)
    except ImportError as exc:
        print(f"report.html not written: {exc}", file=sys.stderr)


def run(args: argparse.Namespace) -> Path:
    """``evaluate.py compare`` (the default): run the episodes, then write the report atomically."""
    start = time.time()
    meta = resolve(args)
    meta["command"] = "python evaluate.py " + " ".join(sys.argv[1:])
    figures_on = not args.no_figures
    n = len({*meta["policies"], *meta["fixed_grid"]}) * len(meta["scenarios"]) * len(meta["seeds"])
    print(f"{n} episodes: {', '.join(meta['policies'])} on {', '.join(meta['scenarios'])}, "
          f"{len(meta['seeds'])} seeds, {meta['episode_s']:g} s, {meta['workers']} workers"
          + (f"; skipped {', '.join(meta['skipped'])}" if meta["skipped"] else ""), file=sys.stderr)
    from experiments import runner

    log = runner.prepare_log(args.out, getattr(args, "resume", False))
    with atomic_dir(args.out) as out:
        cloud_dir = out / "clouds" if figures_on else None
        if cloud_dir is not None:
            cloud_dir.mkdir()
        grid_sweeps = grid_only(meta)
        tasks = job_tasks(meta, cloud_dir)
        rows = run_tasks(tasks, meta["workers"], runner.options_from_args(args), log=log,
                         resume=getattr(args, "resume", False))
        write_csv(out / "results.csv", rows)
        # each episode's own time, whichever run played it (a resumed run plays only the rest)
        meta["episode_wall_s"] = float(sum(r["wall_s"] for r in rows if math.isfinite(r["wall_s"])))
        meta["resumed"] = bool(getattr(args, "resume", False))
        if meta["fixed_grid"]:
            best_rows, meta["fixed_best"] = fixed_best_rows(rows, meta["fixed_grid"], meta["scenarios"], meta["seeds"])
            if best_rows:
                meta["policies"] = [*meta["policies"], FIXED_BEST]
            rows = [r for r in rows if r["policy"] not in grid_sweeps] + best_rows
        summary = summarise(rows, meta["policies"], meta["scenarios"], meta["seeds"], meta["fixed"])
        summary["findings"] = findings(summary, meta["scenarios"], meta["policies"])
        figures: dict[str, Any] = {}
        if figures_on:
            curve, note = curve_figure(out / "learning_curve.png", Path(args.curve), summary, meta["policies"],
                                       meta["scenarios"], meta["episode_s"])
            figures.update(curve=curve.name if curve else None, curve_note=note,
                           scores=scores_figure(out / "scores.png", summary, meta["policies"], meta["scenarios"]).name,
                           clouds={p: f"clouds/{p}.png" for p in meta["policies"] if (cloud_dir / f"{p}.png").is_file()})
        meta["wall_s"] = time.time() - start
        meta["episodes"] = len(rows)
        write_json(out / "summary.json", {"config": {k: v for k, v in meta.items() if k != "camera"}, **summary})
        write_report(out, meta, summary, rows, figures)
        if figures_on:
            _write_html(out, summary, meta)
        runner.finish_log(log, out)
    print(f"wrote {args.out}/report.md, results.csv, summary.json in {time.time() - start:.0f} s", file=sys.stderr)
    for line in summary["findings"]:
        print("  " + line.replace("**", ""))
    return Path(args.out)
