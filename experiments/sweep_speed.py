"""The pitch-speed study (paper §5.2.3, Table 7, Figs. 20-21): scores against pitch speed.

For each target speed (1, 3, 5 m/s: the scenarios ``paper-1ms`` ... ``paper-5ms``) and each
pitch speed from 3 to 60 deg/s, the range model (fed the true distance class, so that only the
speed varies) sweeps at that fixed speed for several seeds; every score is measured, and the
study's metric is the headline scan quality Q (``docs/models.md`` §8). ``paper-random``
(``REPORT_SCENARIOS``) is run the same way and reported beside the fit, never fitted on: how much
the pitch speed matters at all for a walker whose speed and heading keep changing.

The model's constants (``k``, ``delta_max`` and the floor ``omega_min``, ``docs/models.md`` §3) are
*fitted* here, so the seeds are split: a grid search on the **tuning seeds** (default 100-159)
picks the triple whose omega* lands, for the most target speeds, inside the band of pitch speeds
whose Q is within 10 % of the best (ties broken by the summed distance of omega* to the best
pitch speed); the **evaluation seeds** (default 1000-1059, the first 20 of them the report's) then show omega* against
the measured best on episodes no constant was fitted on. ``delta_max`` (the displacement during
the crossing; RMS smear about ``delta_max / sqrt(12)``) is searched only over lengths a person can
be smeared by and still be recognised (0.1-4.4 m, an RMS smear up to about 1.3 m). The report also says which
need (capture or deformation, or the floor/ceiling) sets omega* for each target speed.

Many triples tie on the first criterion (24 on the shipped study). The log-distance tie-break is
the study's own, an open-loop criterion; the shipped constants (``SpeedModel``'s defaults) are the
tied triple that ``python -m experiments.tune_speed_model`` finds best in the closed loop, the
cascade's planner on the comparison's scenarios over tuning seeds (``docs/reports/speed-tiebreak``).

    python evaluate.py sweep-speed --out reports/sweep-speed [--tuning-seeds 100-159] [--eval-seeds 1000-1059]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from experiments.io import atomic_dir, write_json

TARGET_SPEEDS_M_S = (1.0, 3.0, 5.0)
#: scenarios whose Q-against-speed curve is measured and reported beside the fit, not fitted on: a
#: walker whose speed (0-3 m/s) and heading change every 3 s has no one target speed to plan for,
#: and its curve says how much the pitch speed can matter there at all
REPORT_SCENARIOS = ("paper-random",)
#: the grid the shipped constants were fitted on: finer from 12 to 27 deg/s, where the bands' ends lie
PITCH_SPEEDS_DEG_S = (3.0, 5.0, 8.0, 12.0, 15.0, 18.0, 21.0, 24.0, 27.0, 40.0, 60.0)
SCORES = ("tap", "integrity", "usable_frames_per_s", "density", "deformation", "useful_ratio")
METRIC = "scan_quality"
DESKEW = ("deformation_raw_m", "deformation_deskewed_m")
BAND = 0.10  # within 10 % of the best
K_GRID = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
#: delta_max is the target's displacement while the plane crosses it (its RMS smear is about
#: delta_max / sqrt(12)): 0.1 m to 4.4 m, 25 % apart, up to an RMS smear of about a body's width
#: and a half (beyond it a person is not recognisable as one)
DELTA_GRID_M = tuple(round(0.1 * 1.25**i, 3) for i in range(18))
DEFAULT_TUNING_SEEDS = "100-159"
DEFAULT_EVAL_SEEDS = "1000-1059"
OMEGA_MIN_GRID_DEG_S = (2.0, 3.0, 4.0, 5.0, 6.0, 8.0)  # 2 deg/s: the sweep action's own floor


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("reports/sweep-speed"))
    parser.add_argument("--tuning-seeds", default=DEFAULT_TUNING_SEEDS,
                        help="seeds the constants are fitted on (default: %(default)s)")
    parser.add_argument("--eval-seeds", default=DEFAULT_EVAL_SEEDS,
                        help="seeds omega* is judged on, never fitted on (default: %(default)s)")
    parser.add_argument("--episode-seconds", type=float, default=12.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--pitch-speeds", default=",".join(f"{w:g}" for w in PITCH_SPEEDS_DEG_S),
                        help="comma-separated pitch speeds (deg/s)")
    parser.add_argument("--from-csv", type=Path, default=None,
                        help="re-analyse the episodes.csv of an earlier run instead of running episodes")
    from experiments.runner import add_arguments as add_runner_arguments

    add_runner_arguments(parser)


def scenario_of(v: float | str) -> str:
    """The scenario of a study task: a target speed's ``paper-<v>ms``, or a REPORT_SCENARIOS name."""
    return v if isinstance(v, str) else f"paper-{v:g}ms"


def _episode(task: tuple[float, float, int, float]) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    from experiments.episodes import run_episode
    from policies.cascade import CascadeConfig, CascadeOracle

    v, w, seed, seconds = task
    scenario = scenario_of(v)
    policy = CascadeOracle(config=CascadeConfig(fixed_speed_deg_s=w), view="lidar")
    result = run_episode(policy, scenario, seed, seconds, keep_env=True)
    try:
        env = result.env.unwrapped
        raw, deskewed = deskew_effect(env.cloud, env.scorer.deformation_records, env.dt)
    finally:
        result.env.close()
    row = {"scenario": scenario, "target_speed_m_s": math.nan if isinstance(v, str) else v,
           "pitch_speed_deg_s": w, "seed": seed, **result.scores,
           "deformation_raw_m": raw, "deformation_deskewed_m": deskewed}
    return row


def deskew_effect(cloud, records, dt_s: float) -> tuple[float, float]:
    """RMS deformation of the complete sweeps, as assembled and deskewed by a Kalman tracker.

    The tracker (:class:`policies.tracking.TargetTracker`) follows the person from the median
    ground-plane position of its assembled returns each control step (the returns are told
    apart by their hit body here: association is taken as solved); each complete sweep is
    deskewed to its mid time with the velocity the tracker had at the sweep's end (causal).
    """
    from policies.tracking import TargetTracker, deskew

    if not records:
        return math.nan, math.nan
    mine = cloud.owner == 0
    times, xyz = cloud.time_s[mine], cloud.xyz[mine]
    step = np.floor(times / dt_s).astype(np.int64)
    tracker = TargetTracker(dt_s)
    velocity_at: dict[int, np.ndarray] = {}
    last = int(np.ceil(max(r["end_s"] for r in records) / dt_s)) + 1
    order = np.argsort(step, kind="stable")
    step, xyz = step[order], xyz[order]
    cuts = np.searchsorted(step, np.arange(last + 1))
    for k in range(last):
        a, b = cuts[k], cuts[k + 1]
        tracker.update(np.median(xyz[a:b, :2], axis=0) if b > a else None)
        velocity_at[k] = tracker.velocity_m_s
    raw_sq = desk_sq = 0.0
    n = 0
    for r in records:
        if r["person"] != 0:
            continue
        v = velocity_at.get(int(r["end_s"] / dt_s), np.zeros(3))
        fixed = deskew(r["assembled"], r["times_s"], v, r["mid_s"])
        raw_sq += float(np.sum((r["assembled"] - r["truth_at_mid"]) ** 2))
        desk_sq += float(np.sum((fixed - r["truth_at_mid"]) ** 2))
        n += len(fixed)
    return (math.sqrt(raw_sq / n), math.sqrt(desk_sq / n)) if n else (math.nan, math.nan)


def _omega_star_samples(v: float, seeds, seconds: float) -> list[tuple[float, float]]:
    """The targets ``(d_lo, v_hi)`` the cascade-oracle plans for in ``paper-<v>ms``, sampled over its episodes."""
    from experiments.episodes import run_episode
    from policies.cascade import CascadeOracle

    samples = []
    for seed in seeds:
        policy = CascadeOracle(view="lidar")
        record: list[tuple[float, float]] = []
        plan = policy.plan

        def recording(target, plan=plan, record=record):
            if target is not None:
                record.append(tuple(target[:2]))  # (d_lo, v_hi)
            return plan(target)

        policy.plan = recording
        run_episode(policy, scenario_of(v), seed, seconds)
        samples += record
    return samples


def _model(k: float, delta_m: float, omega_min_deg_s: float | None = None):
    from policies.lmcs import SpeedModel

    model = replace(SpeedModel(), k=k, delta_max_m=delta_m)
    if omega_min_deg_s is not None:
        model = replace(model, speed_min_rad_s=math.radians(omega_min_deg_s))
    return model


def _planned_ranges(samples, device=None):
    """The (range, v_hi, d_lo) the range model gives each sampled target."""
    from lidar_pitch_device.config import DeviceConfig, SweepLimits
    from policies.lmcs import RangeModel, bionic_range

    device = device or DeviceConfig()
    head = device.head
    h = head.pivot_height_m + head.lidar_offset_m[2]
    limits = tuple(math.radians(a) for a in head.pitch_limits_deg)
    full = tuple(math.radians(a) for a in SweepLimits().pitch_range_deg)
    return [(bionic_range(d_lo, h, limits, full, RangeModel()), v_hi, d_lo) for d_lo, v_hi in samples], h


def binding_needs(samples, k: float, delta_m: float, omega_min_deg_s: float | None = None) -> dict[str, float]:
    """The share of the sampled decisions whose omega* each need sets (capture, deformation, floor, ceiling)."""
    from policies.lmcs import binding_need

    model = _model(k, delta_m, omega_min_deg_s)
    plans, _ = _planned_ranges(samples)
    counts = {"capture": 0, "deformation": 0, "floor": 0, "ceiling": 0}
    for rng, v_hi, d_lo in plans:
        counts[binding_need(rng, v_hi, d_lo, model)] += 1
    n = max(len(plans), 1)
    return {key: c / n for key, c in counts.items()}


def omega_star(samples, k: float, delta_m: float, device=None, omega_min_deg_s: float | None = None) -> float:
    """The mean omega* (deg/s) the model commands over the sampled targets, for (k, delta_max,
    omega_min; the model's default floor when ``omega_min_deg_s`` is None)."""
    from policies.lmcs import RangeModel, matching_speed

    model = _model(k, delta_m, omega_min_deg_s)
    plans, h = _planned_ranges(samples, device)
    out = [math.degrees(matching_speed(rng, v_hi, d_lo, h, RangeModel().person_height_max_m, model))
           for rng, v_hi, d_lo in plans]
    return float(np.mean(out)) if out else math.nan


def band(table: dict[float, float]) -> tuple[float, float, float]:
    """(best pitch speed, low and high end of the band within 10 % of the best).

    Between two measured speeds the combined score is interpolated linearly in log speed, so
    the band's ends are where that curve crosses 90 % of the best measured score.
    """
    speeds = sorted(table)
    best = max(speeds, key=lambda w: table[w])
    level = (1 - BAND) * table[best]
    i = speeds.index(best)
    lo = hi = best
    for step, edge in ((-1, "lo"), (1, "hi")):
        j = i
        while 0 <= j + step < len(speeds) and table[speeds[j + step]] >= level:
            j += step
        end = speeds[j]
        k = j + step
        if 0 <= k < len(speeds) and table[speeds[j]] > table[speeds[k]]:
            f = (table[speeds[j]] - level) / (table[speeds[j]] - table[speeds[k]])
            end = math.exp(math.log(speeds[j]) + f * (math.log(speeds[k]) - math.log(speeds[j])))
        if edge == "lo":
            lo = end
        else:
            hi = end
    return best, lo, hi


def in_band(omega: float, lo: float, hi: float) -> bool:
    """Whether ``omega`` lies in the band ``[lo, hi]`` (its ends included, to rounding)."""
    return lo - 1e-9 <= omega <= hi + 1e-9


def choose_constants(samples: dict[float, list], tables: dict[float, dict[float, float]]):
    """Grid search for (k, delta_max, omega_min): omega* inside every band, then closest to the best speeds."""
    results = []
    for k, delta, floor in ((k, d, f) for k in K_GRID for d in DELTA_GRID_M for f in OMEGA_MIN_GRID_DEG_S):
        stars = {v: omega_star(samples[v], k, delta, omega_min_deg_s=floor) for v in samples}
        inside = 0
        distance = 0.0
        for v, star in stars.items():
            best, lo, hi = band(tables[v])
            # the band is measured at discrete speeds: between two neighbours inside it counts
            inside += int(in_band(star, lo, hi))
            distance += abs(math.log(star / best))
        results.append({"k": k, "delta_max_m": delta, "omega_min_deg_s": floor, "inside": inside,
                        "log_distance": distance, "omega_star": stars})
    results.sort(key=lambda r: (-r["inside"], r["log_distance"]))
    return results[0], results


def scenario_curve(rows, scenario: str, seeds, speeds) -> dict[str, Any]:
    """A report-only scenario's mean Q per pitch speed over ``seeds``, its best speed and 10 % band,
    and the curve's spread: the lowest mean Q over the grid against the best (1.0: flat)."""
    means = _score_table(rows, scenario, seeds, speeds, keys=(METRIC,))
    table = {w: m[METRIC] for w, m in means.items() if math.isfinite(m[METRIC])}
    if not table:
        return {"scores": {}, "best_omega_deg_s": math.nan, "band_deg_s": [math.nan, math.nan],
                "worst_over_best": math.nan}
    best, lo, hi = band(table)
    return {"scores": {f"{w:g}": q for w, q in table.items()}, "best_omega_deg_s": best, "band_deg_s": [lo, hi],
            "worst_over_best": min(table.values()) / table[best] if table[best] > 0 else math.nan}


def _normalise(row: dict[str, Any]) -> dict[str, Any]:
    """A row of any version of the study: the scenario named (rows before REPORT_SCENARIOS had none)."""
    if "scenario" not in row:
        row = {"scenario": scenario_of(row["target_speed_m_s"]), **row}
    return row


def _score_table(rows, scenario: str, seeds, speeds,
                 keys=(METRIC, *SCORES, *DESKEW)) -> dict[float, dict[str, float]]:
    """Per pitch speed: each of ``keys``' mean over ``seeds`` in ``scenario`` (NaN where none is finite)."""
    keep = set(seeds)
    out = {}
    for w in speeds:
        sel = [r for r in rows if r["scenario"] == scenario and r["pitch_speed_deg_s"] == w and r["seed"] in keep]
        out[w] = {k: float(np.nanmean([r[k] for r in sel])) if any(np.isfinite(r[k]) for r in sel) else math.nan
                  for k in keys}
    return out


def _tables(rows, seeds, speeds):
    """Per target speed: mean Q per pitch speed (the metric) and every score's mean, over ``seeds``."""
    score_tables = {v: _score_table(rows, scenario_of(v), seeds, speeds) for v in TARGET_SPEEDS_M_S}
    tables = {v: {w: m[METRIC] for w, m in t.items()} for v, t in score_tables.items()}
    return tables, score_tables


def run(args: argparse.Namespace) -> Path:
    from experiments.compare import parse_seeds
    from lidar_pitch_env.config import EnvConfig

    speeds = [float(x) for x in args.pitch_speeds.split(",") if x.strip()]
    tuning, evaluation = parse_seeds(args.tuning_seeds), parse_seeds(args.eval_seeds)
    if set(tuning) & set(evaluation):
        raise ValueError(f"eval_seeds: must not overlap the tuning seeds ({sorted(set(tuning) & set(evaluation))})")
    rows: list[dict[str, Any]] = []
    if args.from_csv is not None:
        import csv

        with open(args.from_csv) as f:
            rows = [{k: x if k == "scenario" else float(x) for k, x in r.items()} for r in csv.DictReader(f)]
        speeds = sorted({r["pitch_speed_deg_s"] for r in rows})
    else:
        tasks = [(v, w, s, args.episode_seconds) for v in (*TARGET_SPEEDS_M_S, *REPORT_SCENARIOS) for w in speeds
                 for s in (*tuning, *evaluation)]
        rows = _run_episodes(tasks, args)
    rows = [_normalise(r) for r in rows]
    rows.sort(key=lambda r: (r["scenario"], r["pitch_speed_deg_s"], r["seed"]))
    tune_tables, _ = _tables(rows, tuning, speeds)
    eval_tables, score_tables = _tables(rows, evaluation, speeds)
    # omega* is averaged over every decision the cascade-oracle makes on every seed of the set (not
    # on its first two seeds only, a small sample of the targets planned for)
    tune_samples = {v: _omega_star_samples(v, tuning, args.episode_seconds) for v in TARGET_SPEEDS_M_S}
    eval_samples = {v: _omega_star_samples(v, evaluation, args.episode_seconds) for v in TARGET_SPEEDS_M_S}
    pick, grid = choose_constants(tune_samples, tune_tables)
    k, delta, floor = pick["k"], pick["delta_max_m"], pick["omega_min_deg_s"]
    with atomic_dir(args.out) as out:
        results = {"metric": "scan quality Q (docs/models.md §8), mean over seeds",
                   "constants": {"k": k, "delta_max_m": delta, "omega_min_deg_s": floor},
                   "tuning_seeds": tuning, "eval_seeds": evaluation, "episode_seconds": args.episode_seconds,
                   "ray_model": EnvConfig().ray_model if args.from_csv is None else "that of the CSV's run",
                   "per_target_speed": {}}
        for v in TARGET_SPEEDS_M_S:
            best, lo, hi = band(eval_tables[v])
            t_best, t_lo, t_hi = band(tune_tables[v])
            star = omega_star(eval_samples[v], k, delta, omega_min_deg_s=floor)
            results["per_target_speed"][f"{v:g}"] = {
                "omega_star_deg_s": star, "best_omega_deg_s": best, "band_deg_s": [lo, hi],
                "omega_star_in_band": in_band(star, lo, hi),
                "tuning": {"omega_star_deg_s": pick["omega_star"][v], "best_omega_deg_s": t_best,
                           "band_deg_s": [t_lo, t_hi]},
                "binding_need": binding_needs(eval_samples[v], k, delta, floor),
                "scores": {f"{w:g}": score_tables[v][w] for w in speeds},
            }
        results["report_scenarios"] = {
            name: {"evaluation": scenario_curve(rows, name, evaluation, speeds),
                   "tuning": scenario_curve(rows, name, tuning, speeds)} for name in REPORT_SCENARIOS}
        results["grid"] = [{key: g[key] for key in ("k", "delta_max_m", "omega_min_deg_s", "inside", "log_distance")}
                           for g in grid]
        eval_rows = [r for r in rows if r["seed"] in set(evaluation)]
        results["deskew"] = _deskew_summary(eval_rows)
        write_json(out / "results.json", results)
        _write_rows(out / "episodes.csv", rows)
        _figures(out, score_tables, results, speeds)
        _pictures(out, results["per_target_speed"]["3"]["omega_star_deg_s"], args.episode_seconds, evaluation[0])
        _report(out, results, speeds, args)
        if args.from_csv is None:
            from experiments.runner import finish_log, log_path

            finish_log(log_path(args.out), out)
    print(f"wrote {args.out}/report.md")
    return Path(args.out)


def _run_episodes(tasks: list[tuple[float, float, int, float]], args: argparse.Namespace) -> list[dict[str, Any]]:
    """The episodes on the runner's backend (``--backend``, ``--workers``), each appended to the episode
    log beside ``--out`` as it finishes; ``--resume`` runs only those not in it."""
    from experiments import runner

    resume = getattr(args, "resume", False)
    log = runner.prepare_log(args.out, resume)
    outcome = runner.run_tasks(_episode, tasks, runner.options_from_args(args, "sweep-speed episodes"),
                               log=log, resume=resume)
    outcome.check("episodes")
    return outcome.ok()


def _write_rows(path: Path, rows) -> None:
    import csv

    keys = list(rows[0])
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _deskew_summary(rows) -> dict[str, Any]:
    """Per target speed: mean RMS deformation of complete sweeps, raw and deskewed, and the cut."""
    out = {}
    for v in TARGET_SPEEDS_M_S:
        sel = [r for r in rows if r["scenario"] == scenario_of(v) and math.isfinite(r["deformation_raw_m"])]
        raw = float(np.mean([r["deformation_raw_m"] for r in sel])) if sel else math.nan
        desk = float(np.mean([r["deformation_deskewed_m"] for r in sel])) if sel else math.nan
        out[f"{v:g}"] = {"raw_m": raw, "deskewed_m": desk, "removed_pct": 100 * (1 - desk / raw) if sel else math.nan,
                         "episodes": len(sel)}
    return out


def _sweep_points(policy, scenario: str, seed: int, seconds: float):
    """One episode: the target's assembled points of its richest complete sweep, and the whole cloud."""
    from experiments.episodes import run_episode

    result = run_episode(policy, scenario, seed, seconds, keep_env=True)
    try:
        env = result.env.unwrapped
        recs = [r for r in env.scorer.deformation_records if r["person"] == 0]
        best = max(recs, key=lambda r: len(r["times_s"])) if recs else None
        cloud = (env.cloud.xyz.copy(), env.cloud.owner.copy())
        if best is None:  # no complete sweep: show every return on the target, the smear as it is
            mine = env.cloud.owner == 0
            best = {"assembled": env.cloud.xyz[mine], "truth_at_mid": env.cloud.true_xyz[mine], "incomplete": True}
        return best, cloud, result.scores
    finally:
        result.env.close()


def _pictures(out: Path, omega_star_3: float, seconds: float, seed: int) -> None:
    """Fig. 21 (a 3 m/s target at 5 deg/s, at omega*, at 24 deg/s) and Fig. 20 (range mismatch)."""
    from experiments.plots import plt
    from policies.cascade import CascadeConfig, CascadeOracle
    from policies.fixed import FixedSweep

    fig = plt.figure(figsize=(15, 5))
    for i, w in enumerate((5.0, omega_star_3, 24.0)):
        rec, _, scores = _sweep_points(CascadeOracle(config=CascadeConfig(fixed_speed_deg_s=w), view="lidar"),
                                       "paper-3ms", seed, seconds)
        ax = fig.add_subplot(1, 3, i + 1, projection="3d")
        if rec is not None:
            p, t = rec["assembled"], rec["truth_at_mid"]
            ax.scatter(t[:, 0], t[:, 1], t[:, 2], s=1, c="0.8", label="true body at mid-sweep")
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=2, c=p[:, 2], cmap="viridis", label="assembled")
            if rec.get("incomplete"):
                ax.set_title(f"{w:.1f} deg/s: no complete sweep; all {len(p)} returns (grey: true)")
            else:
                ax.set_title(f"{w:.1f} deg/s: {len(p)} points, deformation {scores['deformation']:.2f} m")
        ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    fig.suptitle("A 3 m/s target, one complete sweep (paper Fig. 21): too slow smears, too fast thins")
    fig.tight_layout()
    fig.savefig(out / "fig21_target_3ms.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(14, 4.5))
    for ax, (label, policy) in zip(axes, (("mismatched: full range", FixedSweep(omega_star_3)),
                                          ("matched: range model", CascadeOracle(
                                              config=CascadeConfig(fixed_speed_deg_s=omega_star_3), view="lidar")))):
        _, (xyz, owner), scores = _sweep_points(policy, "paper-1ms", seed, seconds)
        for code, colour in ((-2, "#b59b6d"), (-1, "#6f83a6")):
            sel = owner == code
            ax.scatter(xyz[sel, 0], xyz[sel, 2], s=0.3, c=colour)
        sel = owner >= 0
        ax.scatter(xyz[sel, 0], xyz[sel, 2], s=1, c="crimson")
        ax.set(xlim=(-1, 21), ylim=(-0.5, 4), xlabel="x (m)", ylabel="z (m)",
               title=f"{label}: useful ratio {scores['useful_ratio']:.3f}, TAP {scores['tap']:.2f}")
    fig.suptitle(f"Range mismatch against the range model (paper Fig. 20), 1 m/s target, {omega_star_3:.1f} deg/s")
    fig.tight_layout()
    fig.savefig(out / "fig20_range.png", dpi=110)
    plt.close(fig)


def _figures(out: Path, score_tables, results, speeds) -> None:
    from experiments.plots import plt

    fig, axes = plt.subplots(2, 4, figsize=(19, 8))
    fig.delaxes(axes.flat[-1]) if len(SCORES) + 1 < axes.size else None
    for ax, key in zip(axes.flat, (METRIC, *SCORES)):
        for v in TARGET_SPEEDS_M_S:
            ys = [score_tables[v][w][key] for w in speeds]
            line = ax.plot(speeds, ys, marker="o", label=f"{v:g} m/s")[0]
            star = results["per_target_speed"][f"{v:g}"]["omega_star_deg_s"]
            ax.axvline(star, color=line.get_color(), linestyle="--", alpha=0.6)
        if key == METRIC:
            for name, r in results.get("report_scenarios", {}).items():
                curve = r["evaluation"]["scores"]
                ax.plot([float(w) for w in curve], list(curve.values()), marker="s", color="0.4", linestyle=":",
                        label=f"{name} (not fitted)")
        ax.set(xscale="log", xlabel="pitch speed (deg/s)", title=key)
        ax.set_xticks([2, 5, 10, 20, 60], labels=["2", "5", "10", "20", "60"])
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        ax.grid(alpha=0.3)
    axes.flat[0].legend(title="target speed; dashed: omega*")
    fig.suptitle("Scores against pitch speed on the evaluation seeds (range model on the true distance, fixed speed)")
    fig.tight_layout()
    fig.savefig(out / "scores_vs_pitch_speed.png", dpi=110)
    plt.close(fig)


def _report(out: Path, results, speeds, args) -> None:
    c = results["constants"]
    tuning, evaluation = results["tuning_seeds"], results["eval_seeds"]
    lines = [
        "# The pitch-speed study",
        "",
        f"Command: `python evaluate.py sweep-speed --tuning-seeds {args.tuning_seeds} --eval-seeds {args.eval_seeds} "
        f"--episode-seconds {args.episode_seconds:g} --pitch-speeds {args.pitch_speeds}`. {len(tuning)} tuning and "
        f"{len(evaluation)} evaluation seeds per cell, {args.episode_seconds:g} s episodes, scenarios "
        "paper-1ms/3ms/5ms (and paper-random, reported only); the range model is fed the true distance class and the pitch speed is fixed, so only the "
        "speed varies. Metric: the scan quality Q (pts/m², `docs/models.md` §8). Rays met by "
        f"`ray_model={results.get('ray_model', 'bullet')}`.",
        "",
        f"**Constants fitted on the tuning seeds:** k = {c['k']:g}, delta_max = {c['delta_max_m']:g} m, omega_min = "
        f"{c['omega_min_deg_s']:g} deg/s, by a grid search over k in {list(K_GRID)}, delta_max in "
        f"{list(DELTA_GRID_M)} m and omega_min in {list(OMEGA_MIN_GRID_DEG_S)} deg/s for the triple whose omega* "
        "(averaged over the targets the cascade-oracle plans for) lies inside the within-10 %-of-best band for the "
        "most target speeds, ties broken by the summed |log(omega*/best)|. That tie-break is this open-loop "
        f"study's own; {sum(g['inside'] == max(x['inside'] for x in results['grid']) for g in results['grid'])} "
        "triples tie on the first criterion, and the shipped constants (`SpeedModel`'s defaults) are the tied "
        "triple that `python -m experiments.tune_speed_model` finds best in the closed loop.",
        "",
        "**Judged on the evaluation seeds** (no constant was fitted on them):",
        "",
        "| target speed | omega* (deg/s) | best Q at (deg/s) | band within 10 % (deg/s) | omega* in band | "
        "tuning: omega*, best, band | omega* set by |",
        "|---|---|---|---|---|---|---|",
    ]
    for v, r in results["per_target_speed"].items():
        lo, hi = r["band_deg_s"]
        t = r["tuning"]
        needs = ", ".join(f"{k} {100 * x:.0f} %" for k, x in r["binding_need"].items() if x > 0)
        lines.append(f"| {v} m/s | {r['omega_star_deg_s']:.1f} | {r['best_omega_deg_s']:g} | {lo:.1f}-{hi:.1f} | "
                     f"{'yes' if r['omega_star_in_band'] else 'no'} | {t['omega_star_deg_s']:.1f}, "
                     f"{t['best_omega_deg_s']:g}, {t['band_deg_s'][0]:.1f}-{t['band_deg_s'][1]:.1f} | {needs} |")
    for name, r in results.get("report_scenarios", {}).items():
        e, t = r["evaluation"], r["tuning"]
        curve = ", ".join(f"{w}: {q:.1f}" for w, q in e["scores"].items())
        lines += ["", f"**{name}** (measured, not fitted: its walker changes speed and heading every 3 s, so "
                  "there is no one target speed to plan for): Q per pitch speed on the evaluation seeds "
                  f"{curve}; best at {e['best_omega_deg_s']:g} deg/s, band within 10 % "
                  f"{e['band_deg_s'][0]:.1f}-{e['band_deg_s'][1]:.1f} deg/s, the grid's worst speed at "
                  f"{100 * e['worst_over_best']:.0f} % of the best (tuning seeds: best {t['best_omega_deg_s']:g}, band "
                  f"{t['band_deg_s'][0]:.1f}-{t['band_deg_s'][1]:.1f}, worst {100 * t['worst_over_best']:.0f} %)."]
    lines += ["", "![scores](scores_vs_pitch_speed.png)", "",
              "## Deskewing with the Kalman tracker", "",
              "RMS deformation of the complete sweeps (evaluation seeds), as assembled and after deskewing each sweep "
              "to its mid time with the velocity a constant-velocity Kalman filter (`policies/tracking.py`) estimated "
              "from the target's returns (association by hit body), averaged over every pitch speed and seed:", "",
              "| target speed | raw (m) | deskewed (m) | removed |", "|---|---|---|---|"]
    for v, d in results["deskew"].items():
        lines.append(f"| {v} m/s | {d['raw_m']:.3f} | {d['deskewed_m']:.3f} | {d['removed_pct']:.0f} % |")
    lines += ["", "![Fig. 21](fig21_target_3ms.png)", "", "![Fig. 20](fig20_range.png)", ""]
    keys = (METRIC, *SCORES)
    for v, r in results["per_target_speed"].items():
        lines += [f"## {v} m/s (evaluation seeds)", "", "| pitch speed | " + " | ".join(keys) + " |",
                  "|---" * (len(keys) + 1) + "|"]
        for w, s in r["scores"].items():
            lines.append(f"| {w} | " + " | ".join(f"{s[k]:.3g}" for k in keys) + " |")
        lines.append("")
    (out / "report.md").write_text("\n".join(lines) + "\n")
