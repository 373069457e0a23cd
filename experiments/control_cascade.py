"""The system effect of the speed controller: the cascade on the learned controller against ESO + IS-PID.

    python evaluate.py control-cascade [--seeds 1000-1009] [--scenarios paper-3ms,paper-5ms] [--out DIR]

The paper's cascade (``load_policy("cascade")``: camera, YOLOv3-tiny, SDSN, range and matching
speed models) commands sweeps (``action_type="sweep"``); the env's onboard MCU runs them with
``controller="eso_is_pid"`` (the paper's) or ``controller="learned"``
(``models/speed_controller.npz``). Same seeds for both (same scene, person, unit and noise): the
comparison is paired. Scores: the comparison report's headline, the scan quality **Q**
(``scan_quality``, docs/models.md §8), and beside it TAP x density, TAP x integrity x density,
TAP, integrity, density, deformation and the head's mean speed; paired differences (learned
minus ESO + IS-PID) with 95 % bootstrap CIs (:func:`experiments.stats.paired`).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.compare import parse_seeds
from experiments.io import atomic_dir, write_json
from experiments.stats import mean_ci, paired, verdict

CONTROLLERS = ("eso_is_pid", "learned")
METRICS = ("scan_quality", "tap_x_density", "tap_x_integrity_x_density", "tap", "integrity", "density",
           "deformation", "pitch_speed_deg_s")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", default="1000-1009", help="paired seeds, e.g. 1000-1009 (default)")
    parser.add_argument("--scenarios", default="paper-3ms,paper-5ms", help="comma-separated (default paper-3ms,paper-5ms)")
    parser.add_argument("--episode-seconds", type=float, default=None, help="episode length (default: the env's 20 s)")
    parser.add_argument("--out", type=Path, default=Path("reports/control-cascade"), help="report folder")


def tap_x_density(tap: float, density: float) -> float:
    """TAP x density; NaN when no target was ever in reach, 0 when none was caught (density undefined)."""
    if not math.isfinite(tap):
        return math.nan
    return tap * density if math.isfinite(density) else 0.0


def episode_row(scenario: str, seed: int, controller: str, episode_s: float | None, policy: Any) -> dict[str, Any]:
    """One cascade episode on ``controller``: its scores."""
    from experiments.episodes import run_episode

    start = time.perf_counter()
    res = run_episode(policy, scenario, seed, episode_s, controller=controller)
    s = res.scores
    pitch = res.pitch_deg
    speed = float(np.mean(np.abs(np.diff(pitch)))) / 0.05 if len(pitch) > 1 else math.nan
    integ = s["integrity"] if math.isfinite(s["integrity"]) else 0.0
    return {"scenario": scenario, "seed": seed, "controller": controller, **s,
            "tap_x_density": tap_x_density(s["tap"], s["density"]),
            "tap_x_integrity_x_density": tap_x_density(s["tap"], s["density"]) * integ,
            "pitch_speed_deg_s": speed, "reward": res.total_reward, "wall_s": time.perf_counter() - start}


def run(args: argparse.Namespace) -> Path:
    from policies import load_policy

    seeds = parse_seeds(args.seeds)
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    if not scenarios:
        raise ValueError("--scenarios: needs at least one scenario")
    policy = load_policy("cascade")
    jobs = [(sc, seed, c) for sc in scenarios for seed in seeds for c in CONTROLLERS]
    rows = [episode_row(sc, seed, c, args.episode_seconds, policy)
            for sc, seed, c in tqdm(jobs, desc="cascade episodes", unit="ep")]
    results: dict[str, Any] = {"seeds": seeds, "scenarios": scenarios, "controllers": list(CONTROLLERS),
                               "headline": "scan_quality (Q, the comparison report's)", "rows": rows, "by_scenario": {}}
    lines = ["# The cascade on the learned speed controller against ESO + IS-PID", "",
             f"`python evaluate.py control-cascade --seeds {args.seeds} --scenarios {args.scenarios}"
             + (f" --episode-seconds {args.episode_seconds:g}" if args.episode_seconds is not None else "")
             + "`: the cascade "
             "(camera, YOLOv3-tiny, SDSN, range and matching-speed models) commanding sweeps, run by the env's MCU "
             "with each speed controller, on the same seeds. Headline: the scan quality Q (the comparison report's). "
             "Paired: learned minus ESO + IS-PID, mean [95 % bootstrap CI], seeds where the learned one is higher.",
             "", "| scenario | metric | ESO + IS-PID | learned | learned - IS-PID | learned higher |", "|---|---|---|---|---|---|"]
    for sc in scenarios:
        results["by_scenario"][sc] = {}
        for metric in METRICS:
            a = [r[metric] for s in seeds for r in rows if r["scenario"] == sc and r["seed"] == s and r["controller"] == "learned"]
            b = [r[metric] for s in seeds for r in rows if r["scenario"] == sc and r["seed"] == s and r["controller"] == "eso_is_pid"]
            res = paired(a, b)
            res["verdict"] = verdict(res)
            results["by_scenario"][sc][metric] = {"learned": mean_ci(a), "eso_is_pid": mean_ci(b), "paired": res}
            lines.append(f"| {sc} | {metric} | {res['mean_b']:.4g} | {res['mean_a']:.4g} | {res['mean_diff']:+.4g} "
                         f"[{res['diff_ci95_low']:+.4g}, {res['diff_ci95_high']:+.4g}] | {res['wins']}/{res['n_pairs']} |")
    with atomic_dir(args.out) as out:
        write_json(out / "results.json", results)
        (out / "report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return Path(args.out)
