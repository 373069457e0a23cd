"""The matching-speed model's constants, tie-broken in the closed loop on tuning seeds.

The pitch-speed study (``evaluate.py sweep-speed``) scores each ``(k, delta_max, omega_min)`` of its
grid by how many target speeds' omega* land inside the band of fixed pitch speeds within 10 % of
the best Q (its tuning seeds, 100-159). Many triples tie there: on the shipped study 24 reach 3 of
3. The study then broke the tie by omega*'s summed log distance to each band's best speed, a
criterion of the open-loop study alone. That tie-break never sees the cascade plan in the loop,
where its speed changes as the distance and speed classes do, nor a walker that keeps turning
(``paper-random``; its fixed-speed curve is in the study but not fitted on), and the two rules
part there: with ``k`` = 1 the capture need (the target's shortest way out of reach, ``L_exit``,
taken as towards the scanner) asks for up to the 60 deg/s ceiling whenever a 2-4 m/s walker is
classed at 3-6 m, though it never walks out of reach.

This command breaks the tie the way the cascade is judged: every tied triple (read from the
study's ``results.json``) drives ``cascade-oracle`` (the same planner on ground-truth classes, no
camera: the speed model alone differs) on the comparison's scenarios over **tuning seeds**
(default 100-119, never the report's 1000+), and the triple with the best mean Q over the
scenarios wins (each scenario's Q divided by the scenario's mean over all candidates, so that no
scenario outweighs the others by its scale). Triples that plan the same speeds give the same
episodes; the report shows them all.

    python -m experiments.tune_speed_model [--study docs/reports/sweep-speed/results.json]
        [--seeds 100-119] [--scenarios paper-1ms,paper-3ms,paper-5ms,paper-random,multi-target]
        [--workers 2] [--out reports/speed-tiebreak]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from experiments.compare import parse_seeds
from experiments.io import atomic_dir, write_json
from experiments.runner import add_arguments, finish_log, options_from_args, prepare_log, run_tasks

DEFAULT_SCENARIOS = ("paper-1ms", "paper-3ms", "paper-5ms", "paper-random", "multi-target")


def tied_candidates(study: dict[str, Any]) -> list[dict[str, float]]:
    """The study grid's triples with the most target speeds inside their bands."""
    grid = study.get("grid")
    if not grid:
        raise ValueError("the study's results.json has no 'grid' (run evaluate.py sweep-speed first)")
    top = max(g["inside"] for g in grid)
    return [{"k": g["k"], "delta_max_m": g["delta_max_m"], "omega_min_deg_s": g["omega_min_deg_s"],
             "log_distance": g["log_distance"]} for g in grid if g["inside"] == top]


def _key(spec: tuple) -> str:
    (k, delta, floor), scenario, seed = spec
    return f"k={k}|delta={delta}|floor={floor}|{scenario}|{seed}"


def run_candidate_episode(spec: tuple) -> float:
    """Q of ``cascade-oracle`` with the triple ``(k, delta_max_m, omega_min_deg_s)`` on one episode."""
    from experiments.episodes import run_episode
    from policies.cascade import CascadeConfig, CascadeOracle
    from policies.lmcs import SpeedModel

    (k, delta, floor), scenario, seed = spec
    model = SpeedModel(k=k, delta_max_m=delta, speed_min_rad_s=math.radians(floor))
    result = run_episode(CascadeOracle(config=CascadeConfig(speed_model=model)), scenario, seed)
    q = result.scores["scan_quality"]
    return 0.0 if q is None or not math.isfinite(q) else float(q)


def choose(table: dict[tuple, dict[str, float]], scenarios) -> tuple[tuple, dict[tuple, float]]:
    """The triple with the best mean over the scenarios of Q over the scenario's mean over all
    triples (ties: the first in the study's order); and each triple's score."""
    mean = {s: float(np.mean([row[s] for row in table.values()])) for s in scenarios}
    score = {c: float(np.mean([row[s] / mean[s] if mean[s] > 0 else 1.0 for s in scenarios])) for c, row in table.items()}
    best = max(score, key=lambda c: (score[c], -list(table).index(c)))
    return best, score


def _span(seeds) -> str:
    return f"{min(seeds)}-{max(seeds)}" if list(seeds) == list(range(min(seeds), max(seeds) + 1)) else ",".join(map(str, seeds))


def eval_check(study: dict[str, Any], triple: tuple) -> dict[float, dict[str, Any]]:
    """omega* of ``triple`` over the targets ``cascade-oracle`` plans for on the study's evaluation
    seeds, against the study's evaluation bands (what the study reports for its own pick)."""
    from experiments.sweep_speed import TARGET_SPEEDS_M_S, _omega_star_samples, in_band, omega_star

    k, delta, floor = triple
    out = {}
    for v in TARGET_SPEEDS_M_S:
        row = study["per_target_speed"][f"{v:g}"]
        samples = _omega_star_samples(v, study["eval_seeds"], study["episode_seconds"])
        star = omega_star(samples, k, delta, omega_min_deg_s=floor)
        lo, hi = row["band_deg_s"]
        out[v] = {"omega_star_deg_s": star, "band_deg_s": [lo, hi], "inside": in_band(star, lo, hi)}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--study", default="docs/reports/sweep-speed/results.json",
                        help="the pitch-speed study's results.json (its grid's tied triples are the candidates)")
    parser.add_argument("--seeds", default="100-119", help="tuning seeds (default 100-119; never the report's 1000+)")
    parser.add_argument("--scenarios", default=",".join(DEFAULT_SCENARIOS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="reports/speed-tiebreak")
    parser.add_argument("--no-eval-check", action="store_true",
                        help="skip omega* of the chosen triple on the study's evaluation seeds (goal 3's check)")
    add_arguments(parser)
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    if any(s >= 1000 for s in seeds):
        parser.error("--seeds: the report's seeds (1000+) are for evaluation, not for choosing constants")
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    study_path = Path(args.study)
    if not study_path.is_file():
        parser.error(f"--study: no file {study_path}")
    study = json.loads(study_path.read_text())
    candidates = tied_candidates(study)
    triples = [(c["k"], c["delta_max_m"], c["omega_min_deg_s"]) for c in candidates]
    specs = [(t, s, seed) for t in triples for s in scenarios for seed in seeds]
    out = Path(args.out)
    log = prepare_log(out, args.resume)
    outcome = run_tasks(run_candidate_episode, specs, options_from_args(args, desc="candidate episodes"), key=_key,
                        log=log, resume=args.resume)
    if outcome.failures:
        for f in outcome.failures:
            print(f"failed: {f}")
        return 1
    per: dict[tuple, dict[str, list[float]]] = {t: {s: [] for s in scenarios} for t in triples}
    for (t, s, _), q in zip(specs, outcome.results):
        per[t][s].append(q)
    table = {t: {s: float(np.mean(v)) for s, v in row.items()} for t, row in per.items()}
    best, score = choose(table, scenarios)
    shipped = study.get("constants", {})
    lines = [
        "# The matching-speed model's tie-break in the closed loop",
        "",
        f"`python -m experiments.tune_speed_model --seeds {args.seeds}`: the {len(triples)} triples of "
        f"`{study_path}` tied at the most target speeds inside their bands, each driving `cascade-oracle` on "
        f"{', '.join(scenarios)} over tuning seeds {args.seeds} ({len(seeds)} seeds). Mean Q per scenario; "
        "`score` is the mean over the scenarios of Q / the scenario's mean over every triple; the open-loop "
        "study's own tie-break (`log distance`, lower first) beside it.",
        "",
        "| k | delta_max (m) | omega_min (deg/s) | " + " | ".join(scenarios) + " | score | log distance |",
        "|" + "---|" * (len(scenarios) + 5),
    ]
    for c, t in zip(candidates, triples):
        mark = " **(chosen)**" if t == best else ""
        lines.append(f"| {t[0]:g} | {t[1]:g} | {t[2]:g}{mark} | " + " | ".join(f"{table[t][s]:.2f}" for s in scenarios)
                     + f" | {score[t]:.4f} | {c['log_distance']:.3f} |")
    chosen_at = len(lines) + 1
    lines += ["", f"Chosen: k = {best[0]:g}, delta_max = {best[1]:g} m, omega_min = {best[2]:g} deg/s "
              f"(the study's own pick: k = {shipped.get('k')}, delta_max = {shipped.get('delta_max_m')} m, "
              f"omega_min = {shipped.get('omega_min_deg_s')} deg/s)."]
    check = {}
    if not args.no_eval_check and study.get("per_target_speed") and study.get("eval_seeds"):
        check = eval_check(study, best)
        lines += ["", f"On the study's evaluation seeds ({_span(study['eval_seeds'])}, where nothing was fitted), "
                  "omega* of the chosen triple against the band of pitch speeds within 10 % of the best Q:", "",
                  "| target speed (m/s) | omega* (deg/s) | band (deg/s) | inside |", "|---|---|---|---|"]
        for v, row in check.items():
            lines.append(f"| {v:g} | {row['omega_star_deg_s']:.1f} | {row['band_deg_s'][0]:.1f}-{row['band_deg_s'][1]:.1f} "
                         f"| {'yes' if row['inside'] else 'no'} |")
    with atomic_dir(out) as folder:
        (folder / "report.md").write_text("\n".join(lines) + "\n")
        write_json(folder / "results.json", {
            "seeds": seeds, "scenarios": scenarios, "study": str(study_path),
            "candidates": [{"k": t[0], "delta_max_m": t[1], "omega_min_deg_s": t[2], "mean_q": table[t],
                            "score": score[t], "log_distance": c["log_distance"]} for c, t in zip(candidates, triples)],
            "chosen": {"k": best[0], "delta_max_m": best[1], "omega_min_deg_s": best[2]},
            "eval_check": {str(v): row for v, row in check.items()},
        })
        finish_log(log, folder)
    print("\n".join(lines[chosen_at:]))
    print(f"report: {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
