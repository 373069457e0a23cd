"""The pitch-speed study (paper §5.2.3, Table 7, Figs. 20-21): scores against pitch speed.

For each target speed (1, 3, 5 m/s: the scenarios ``paper-1ms`` ... ``paper-5ms``) and each
pitch speed from 2 to 60 deg/s, the range model (fed the true distance class, so that only the
speed varies) sweeps at that fixed speed for several seeds; TAP, integrity, density, useful
ratio and deformation are measured. The **combined score** is
``TAP x integrity x density / (1 + deformation / 0.1 m)``: a target caught, whole, densely and
undistorted; its best pitch speed is compared with the matching speed model's omega*.

The model's constants (``k``, ``delta_max``, models.md §3) are chosen here: a grid search over
(k, delta_max) for the pair whose omega* lands, for every target speed, inside the band of pitch
speeds whose combined score is within 10 % of the best measured (ties broken by the summed
distance of omega* to the best pitch speed); the report states the pick.

    python evaluate.py sweep-speed --out reports/sweep-speed [--seeds 4] [--workers 2]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.io import atomic_dir, write_json

TARGET_SPEEDS_M_S = (1.0, 3.0, 5.0)
PITCH_SPEEDS_DEG_S = (2.0, 3.0, 5.0, 8.0, 12.0, 16.0, 24.0, 32.0, 45.0, 60.0)
SCORES = ("tap", "integrity", "density", "useful_ratio", "deformation")
DEFORMATION_REF_M = 0.1
BAND = 0.10  # within 10 % of the best
K_GRID = (0.5, 1.0, 2.0, 3.0, 4.0)
DELTA_GRID_M = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("reports/sweep-speed"))
    parser.add_argument("--seeds", type=int, default=4, help="seeds per (target speed, pitch speed)")
    parser.add_argument("--episode-seconds", type=float, default=20.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--pitch-speeds", default=",".join(f"{w:g}" for w in PITCH_SPEEDS_DEG_S),
                        help="comma-separated pitch speeds (deg/s)")


def combined(scores: dict[str, float]) -> float:
    """``TAP x integrity x density / (1 + deformation / 0.1 m)``; undefined parts count as 0."""
    tap, integ, dens, deform = (scores.get(k, math.nan) for k in ("tap", "integrity", "density", "deformation"))
    if not (math.isfinite(tap) and math.isfinite(integ) and math.isfinite(dens)) or integ == 0:
        return 0.0
    penalty = 1.0 + (deform / DEFORMATION_REF_M if math.isfinite(deform) else 0.0)
    return tap * integ * dens / penalty


def _episode(task: tuple[float, float, int, float]) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    from experiments.episodes import run_episode
    from policies.cascade import CascadeConfig, CascadeOracle

    v, w, seed, seconds = task
    policy = CascadeOracle(config=CascadeConfig(fixed_speed_deg_s=w), view="lidar")
    result = run_episode(policy, f"paper-{v:g}ms", seed, seconds)
    row = {"target_speed_m_s": v, "pitch_speed_deg_s": w, "seed": seed, **result.scores}
    row["combined"] = combined(result.scores)
    return row


def _omega_star_samples(v: float, seeds: int, seconds: float, model=None) -> list[tuple[tuple[float, float], float, float]]:
    """The (range, v_hi, d_lo) the cascade-oracle plans with in ``paper-<v>ms``, sampled over its episodes."""
    from experiments.episodes import run_episode
    from policies.cascade import CascadeOracle

    samples = []
    for seed in range(seeds):
        policy = CascadeOracle(view="lidar")
        record: list[tuple[float, float]] = []
        plan = policy.plan

        def recording(target, plan=plan, record=record):
            if target is not None:
                record.append(target)
            return plan(target)

        policy.plan = recording
        run_episode(policy, f"paper-{v:g}ms", 1000 + seed, seconds)
        samples += record
    return samples


def omega_star(samples, k: float, delta_m: float, device=None) -> float:
    """The mean omega* (deg/s) the model commands over the sampled targets, for (k, delta_max)."""
    from lidar_pitch_env.config import DeviceConfig, SweepLimits
    from policies.lmcs import RangeModel, SpeedModel, bionic_range, matching_speed

    device = device or DeviceConfig()
    head = device.head
    h = head.pivot_height_m + head.lidar_offset_m[2]
    limits = tuple(math.radians(a) for a in head.pitch_limits_deg)
    full = tuple(math.radians(a) for a in SweepLimits().pitch_range_deg)
    model = replace(SpeedModel(), k=k, delta_max_m=delta_m)
    rm = RangeModel()
    out = []
    for d_lo, v_hi in samples:
        rng = bionic_range(d_lo, h, limits, full, rm)
        out.append(math.degrees(matching_speed(rng, v_hi, d_lo, h, rm.person_height_max_m, model)))
    return float(np.mean(out)) if out else math.nan


def band(table: dict[float, float]) -> tuple[float, float, float]:
    """(best pitch speed, low and high end of the speeds within 10 % of the best)."""
    speeds = sorted(table)
    best = max(speeds, key=lambda w: table[w])
    ok = [w for w in speeds if table[w] >= (1 - BAND) * table[best]]
    return best, min(ok), max(ok)


def choose_constants(samples: dict[float, list], tables: dict[float, dict[float, float]]):
    """Grid search for (k, delta_max): omega* inside every band, then closest to the best speeds."""
    results = []
    for k in K_GRID:
        for delta in DELTA_GRID_M:
            stars = {v: omega_star(samples[v], k, delta) for v in samples}
            inside = 0
            distance = 0.0
            for v, star in stars.items():
                best, lo, hi = band(tables[v])
                # the band is measured at discrete speeds: between two neighbours inside it counts
                inside += int(lo - 1e-9 <= star <= hi + 1e-9)
                distance += abs(math.log(star / best))
            results.append({"k": k, "delta_max_m": delta, "inside": inside, "log_distance": distance, "omega_star": stars})
    results.sort(key=lambda r: (-r["inside"], r["log_distance"]))
    return results[0], results


def run(args: argparse.Namespace) -> Path:
    speeds = [float(x) for x in args.pitch_speeds.split(",") if x.strip()]
    tasks = [(v, w, 1000 + s, args.episode_seconds) for v in TARGET_SPEEDS_M_S for w in speeds for s in range(args.seeds)]
    rows: list[dict[str, Any]] = []
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        for row in tqdm(pool.imap_unordered(_episode, tasks), total=len(tasks), desc="sweep-speed episodes"):
            rows.append(row)
    rows.sort(key=lambda r: (r["target_speed_m_s"], r["pitch_speed_deg_s"], r["seed"]))
    tables: dict[float, dict[float, float]] = {}
    score_tables: dict[float, dict[float, dict[str, float]]] = {}
    for v in TARGET_SPEEDS_M_S:
        tables[v], score_tables[v] = {}, {}
        for w in speeds:
            sel = [r for r in rows if r["target_speed_m_s"] == v and r["pitch_speed_deg_s"] == w]
            tables[v][w] = float(np.mean([r["combined"] for r in sel]))
            score_tables[v][w] = {k: float(np.nanmean([r[k] for r in sel])) if any(np.isfinite(r[k]) for r in sel)
                                  else math.nan for k in (*SCORES, "combined")}
    samples = {v: _omega_star_samples(v, 2, args.episode_seconds) for v in TARGET_SPEEDS_M_S}
    pick, grid = choose_constants(samples, tables)
    with atomic_dir(args.out) as out:
        results = {"combined_score": "TAP x integrity x density / (1 + deformation / 0.1 m)",
                   "constants": {"k": pick["k"], "delta_max_m": pick["delta_max_m"]}, "per_target_speed": {}}
        for v in TARGET_SPEEDS_M_S:
            best, lo, hi = band(tables[v])
            star = pick["omega_star"][v]
            results["per_target_speed"][f"{v:g}"] = {
                "omega_star_deg_s": star, "best_omega_deg_s": best, "band_deg_s": [lo, hi],
                "omega_star_in_band": bool(lo - 1e-9 <= star <= hi + 1e-9),
                "scores": {f"{w:g}": score_tables[v][w] for w in speeds},
            }
        results["grid"] = [{k: g[k] for k in ("k", "delta_max_m", "inside", "log_distance")} for g in grid]
        write_json(out / "results.json", results)
        _figures(out, score_tables, results, speeds)
        _report(out, results, speeds, args)
    print(f"wrote {args.out}/report.md")
    return Path(args.out)


def _figures(out: Path, score_tables, results, speeds) -> None:
    from experiments.plots import plt

    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, key in zip(axes.flat, (*SCORES, "combined")):
        for v in TARGET_SPEEDS_M_S:
            ys = [score_tables[v][w][key] for w in speeds]
            line = ax.plot(speeds, ys, marker="o", label=f"{v:g} m/s")[0]
            star = results["per_target_speed"][f"{v:g}"]["omega_star_deg_s"]
            ax.axvline(star, color=line.get_color(), linestyle="--", alpha=0.6)
        ax.set(xscale="log", xlabel="pitch speed (deg/s)", title=key)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(title="target speed; dashed: omega*")
    fig.suptitle("Scores against pitch speed (range model on the true distance, fixed speed)")
    fig.tight_layout()
    fig.savefig(out / "scores_vs_pitch_speed.png", dpi=110)
    plt.close(fig)


def _report(out: Path, results, speeds, args) -> None:
    c = results["constants"]
    lines = [
        "# The pitch-speed study",
        "",
        f"Command: `python evaluate.py sweep-speed --seeds {args.seeds} --episode-seconds {args.episode_seconds:g}`. "
        f"{args.seeds} seeds per cell, {args.episode_seconds:g} s episodes, scenarios paper-1ms/3ms/5ms; the range "
        "model is fed the true distance class and the pitch speed is fixed, so only the speed varies.",
        "",
        f"Combined score: {results['combined_score']}.",
        "",
        f"**Constants chosen:** k = {c['k']:g}, delta_max = {c['delta_max_m']:g} m, by a grid search over "
        f"k in {list(K_GRID)} and delta_max in {list(DELTA_GRID_M)} m for the pair whose omega* (averaged over the "
        "targets the cascade-oracle plans for) lies inside the within-10 %-of-best band for the most target speeds, "
        "ties broken by the summed |log(omega*/best)|.",
        "",
        "| target speed | omega* (deg/s) | best measured (deg/s) | band within 10 % (deg/s) | omega* in band |",
        "|---|---|---|---|---|",
    ]
    for v, r in results["per_target_speed"].items():
        lo, hi = r["band_deg_s"]
        lines.append(f"| {v} m/s | {r['omega_star_deg_s']:.1f} | {r['best_omega_deg_s']:g} | {lo:g}-{hi:g} | "
                     f"{'yes' if r['omega_star_in_band'] else 'no'} |")
    lines += ["", "![scores](scores_vs_pitch_speed.png)", ""]
    for v, r in results["per_target_speed"].items():
        lines += [f"## {v} m/s", "", "| pitch speed | " + " | ".join((*SCORES, "combined")) + " |",
                  "|---" * (len(SCORES) + 2) + "|"]
        for w, s in r["scores"].items():
            lines.append(f"| {w} | " + " | ".join(f"{s[k]:.3g}" for k in (*SCORES, "combined")) + " |")
        lines.append("")
    (out / "report.md").write_text("\n".join(lines) + "\n")
