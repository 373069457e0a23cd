"""The learned speed controller beside the ESO + IS-PID in ``evaluate.py control``: paired CIs and robustness.

Every comparison is paired: the same seed is the same unit (motor spread, encoder offset) for
both controllers, and :func:`experiments.stats.paired` gives the mean of ``learned - is_pid``
over the seeds with its 95 % bootstrap CI (a CI below 0 on an error metric: the learned
controller is better on these units).

Robustness: the device changed in one way at a time (:data:`VARIANTS`), neither controller
adapted to it (the ESO + IS-PID not retuned, the learned one not retrained). For each variant and
metric: the mean under the variant, each controller's degradation (variant minus nominal, per
seed), and the paired difference of the degradations (``learned - is_pid``: below 0, the learned
controller degrades less).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from tqdm import tqdm

from experiments.stats import paired, verdict
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.control import ControlConfig

#: The metrics compared (results.json names) and whether lower is better.
SQUARE_METRICS = ("mean_abs_speed_error_deg_s", "overshoot_pct", "response_time_s", "response_time_mean_s",
                  "error_transient_deg_s", "error_steady_deg_s")
VARYING_METRICS = ("mean_abs_speed_error_deg_s", "overshoot_pct", "response_time_mean_s",
                   "turnaround_angle_error_encoder_deg", "turnaround_angle_error_deg", "error_transient_deg_s",
                   "error_steady_deg_s")


def _variants() -> dict[str, DeviceConfig]:
    base = DeviceConfig()
    m, head = base.motor, base.head
    return {
        "backlash x2": replace(base, motor=replace(m, backlash_deg=2.0 * m.backlash_deg)),
        "friction x0.5": replace(base, motor=replace(
            m, coulomb_friction_nm=0.5 * m.coulomb_friction_nm, viscous_friction_nm_s=0.5 * m.viscous_friction_nm_s,
            output_viscous_friction_nm_s=0.5 * m.output_viscous_friction_nm_s)),
        "head mass x1.5": replace(base, head=replace(head, mass_kg=1.5 * head.mass_kg)),
        "motor 20% weaker": replace(base, motor=replace(m, torque_constant_nm_a=0.8 * m.torque_constant_nm_a)),
    }


#: One change each; descriptions for the report.
VARIANTS = _variants()
VARIANT_NOTES = {
    "backlash x2": "gear backlash 0.5 -> 1.0 deg",
    "friction x0.5": "Coulomb and viscous friction (motor and output bearing) halved",
    "head mass x1.5": "head mass 1.5 -> 2.25 kg (gravity's torque and the inertia of the head x1.5)",
    "motor 20% weaker": "torque constant (= back-EMF constant) x0.8: 20 % less torque per ampere and at the "
                        "current limit; the speed per volt rises by 25 %",
}


def paired_table(metrics: dict[str, dict[str, list[dict[str, float]]]], a: str = "learned",
                 b: str = "is_pid") -> dict[str, dict[str, dict[str, float]]]:
    """``{experiment: {metric: paired(a, b)}}`` over the seeds of ``metrics[exp][key]`` (lists per seed)."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for exp, names in (("square_wave", SQUARE_METRICS), ("varying", VARYING_METRICS)):
        runs = metrics.get(exp, {})
        if a not in runs or b not in runs:
            continue
        out[exp] = {}
        for name in names:
            res = paired([r.get(name, math.nan) for r in runs[a]], [r.get(name, math.nan) for r in runs[b]])
            res["verdict"] = verdict(res)
            out[exp][name] = res
    return out


def run_robustness(seeds: Sequence[int], config: ControlConfig, seconds: float | None,
                   controllers: dict[str, str], progress: bool = True) -> dict[str, Any]:
    """Every variant x seed x experiment x controller: the metrics, as ``run_experiments`` lays them out."""
    from experiments.control import VARYING_SCHEDULE, VARYING_SECONDS, SquareWave, run_metrics, simulate

    square = SquareWave() if seconds is None else SquareWave(seconds=float(seconds))
    varying_s = VARYING_SECONDS if seconds is None else float(seconds)
    out: dict[str, Any] = {}
    jobs = [(name, exp, key, seed) for name in VARIANTS for seed in seeds for exp in ("square_wave", "varying")
            for key in controllers]
    for name in VARIANTS:
        out[name] = {exp: {key: [] for key in controllers} for exp in ("square_wave", "varying")}
    for name, exp, key, seed in tqdm(jobs, desc="robustness runs", unit="run", disable=not progress):
        device = VARIANTS[name]
        if exp == "square_wave":
            run = simulate(controllers[key], seed, square.seconds, square=square, config=config, device=device)
        else:
            run = simulate(controllers[key], seed, varying_s, schedule=VARYING_SCHEDULE, config=config, device=device)
        out[name][exp][key].append(run_metrics(run))
    return out


def robustness_summary(nominal: dict[str, dict[str, list[dict[str, float]]]], variants: dict[str, Any],
                       a: str = "learned", b: str = "is_pid") -> dict[str, Any]:
    """Per variant, experiment and metric: both means, both degradations, and their paired difference."""
    out: dict[str, Any] = {}
    for name, by_exp in variants.items():
        out[name] = {}
        for exp, names in (("square_wave", SQUARE_METRICS[:2]), ("varying", VARYING_METRICS[:1] + VARYING_METRICS[3:4])):
            out[name][exp] = {}
            for metric in names:
                va = [r.get(metric, math.nan) for r in by_exp[exp][a]]
                vb = [r.get(metric, math.nan) for r in by_exp[exp][b]]
                na = [r.get(metric, math.nan) for r in nominal[exp][a]]
                nb = [r.get(metric, math.nan) for r in nominal[exp][b]]
                da = [x - y for x, y in zip(va, na, strict=True)]
                db = [x - y for x, y in zip(vb, nb, strict=True)]
                diff = paired(da, db)
                diff["verdict"] = verdict(diff)
                out[name][exp][metric] = {
                    f"{a}_mean": _mean(va), f"{b}_mean": _mean(vb),
                    f"{a}_degradation": _mean(da), f"{b}_degradation": _mean(db),
                    "degradation_diff": diff, "under_variant": paired(va, vb),
                }
    return out


def _mean(values: Sequence[float]) -> float:
    ok = [x for x in values if math.isfinite(x)]
    return sum(ok) / len(ok) if ok else math.nan


def _ci(res: dict[str, float], fmt: str = "+.3f") -> str:
    return f"{res['mean_diff']:{fmt}} [{res['diff_ci95_low']:{fmt}}, {res['diff_ci95_high']:{fmt}}]"


_UNITS = {"mean_abs_speed_error_deg_s": "deg/s", "overshoot_pct": "%", "response_time_s": "s",
          "response_time_mean_s": "s", "turnaround_angle_error_encoder_deg": "deg", "turnaround_angle_error_deg": "deg",
          "error_transient_deg_s": "deg/s", "error_steady_deg_s": "deg/s"}
_NAMES = {"mean_abs_speed_error_deg_s": "mean abs speed error", "overshoot_pct": "overshoot",
          "response_time_s": "worst response time", "response_time_mean_s": "mean response time",
          "turnaround_angle_error_encoder_deg": "turn-around angle error (encoder)",
          "turnaround_angle_error_deg": "turn-around angle error (true)",
          "error_transient_deg_s": "mean abs speed error, its part within 0.1 s of a transition",
          "error_steady_deg_s": "mean abs speed error, the rest"}


def report_lines(table: dict[str, Any], robustness: dict[str, Any] | None, meta: dict[str, Any]) -> list[str]:
    """The report's section on the learned controller."""
    lines = [
        "## The learned speed controller against the ESO + IS-PID",
        "",
        f"`models/speed_controller.npz` ({meta.get('algo', '?')}, seed {meta.get('seed', '?')}, "
        f"{meta.get('timesteps', '?')} steps, trained on `LidarPitchTracking-v0` units from its own generator; "
        "docs/learned-controller.md). Paired over the seeds (same unit for both): learned minus IS-PID, mean "
        "[95 % bootstrap CI]; below 0 on these metrics favours the learned controller.",
        "",
        "| experiment | metric | learned | IS-PID | learned - IS-PID | learned better on |",
        "|---|---|---|---|---|---|",
    ]
    for exp, rows in table.items():
        for metric, res in rows.items():
            better = f"{res['losses']}/{res['n_pairs']}"
            lines.append(f"| {exp} | {_NAMES[metric]} ({_UNITS[metric]}) | {res['mean_a']:.3f} | {res['mean_b']:.3f} "
                         f"| {_ci(res)} | {better} seeds |")
    if robustness:
        lines += [
            "",
            "### Robustness (neither controller retuned or retrained)",
            "",
            "Each change alone; degradation = the metric under the change minus nominal, per seed; the last column "
            "is the paired difference of the degradations, learned minus IS-PID (below 0: the learned controller "
            "degrades less).",
            "",
            "| change | experiment | metric | learned | IS-PID | degradation learned | degradation IS-PID | "
            "difference [95 % CI] | degrades less |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name, by_exp in robustness.items():
            for exp, rows in by_exp.items():
                for metric, r in rows.items():
                    d = r["degradation_diff"]
                    less = {1: "IS-PID", -1: "learned", 0: "neither (CI includes 0)"}[d["verdict"]]
                    lines.append(
                        f"| {name} | {exp} | {_NAMES[metric]} ({_UNITS[metric]}) | {r['learned_mean']:.3f} | "
                        f"{r['is_pid_mean']:.3f} | {r['learned_degradation']:+.3f} | {r['is_pid_degradation']:+.3f} | "
                        f"{_ci(d)} | {less} |")
        lines += ["", "Changes: " + "; ".join(f"{k}: {v}" for k, v in VARIANT_NOTES.items()) + "."]
    return lines + [""]
