"""Grid search of the speed-loop gains on the simulated plant (the method behind ``ControlConfig``).

    python -m experiments.tune_control [--out reports/tune_control] [--seeds 100 101] [--quick]
    python -m experiments.tune_control --separation-timeouts none 0.05 0.1 0.25 1 --seeds 100 101 ... 109

Every candidate runs the paper's controller (ESO + integral-separation PID) on the real simulated
device (:func:`experiments.control.simulate`: PyBullet head at 1 kHz, backlash, dead zone,
friction, quantised encoder) through the two experiments of ``evaluate.py control``, on tuning
seeds that the evaluation does not use (it uses 0..N-1): an 8 s square wave and the 19 s varying
sweep. The objective, averaged over the seeds::

    J = (mean|e|_square + mean|e|_varying) / 2        (deg/s, true speed against the reference)

subject to a square-wave overshoot of at most ``MAX_OVERSHOOT_PCT`` and a turn-around angle error
(encoder) of at most ``MAX_TURN_ERROR_DEG`` on the varying sweep, and to a gain margin: the
candidate must stay feasible with ``kp`` and ``ki`` both raised by ``GAIN_MARGIN`` (the units'
gains spread by +/-10 %, and near ``K ki h = 1`` the sampled integral turns oscillatory). The
feasible candidate with the lowest ``J`` that keeps the margin is chosen. Two stages: a coarse
grid (:class:`Grid`, 384 candidates), then a fine grid of each field's pick times
``FINE_FACTORS`` (3^5). About 9 minutes on one core; ``--quick`` is a smoke test. The plain PID shares the gains (the
paper's comparison); as a check of fairness the search also scores the plain PID over the same
grids (without ``epsilon``) with the same objective and reports its best, so that the report can
say whether integral separation still wins against a plain PID tuned for itself.
"""

from __future__ import annotations

import argparse
import itertools
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.control import VARYING_SCHEDULE, VARYING_SECONDS, SquareWave, run_metrics, simulate
from experiments.io import atomic_dir, write_json
from lidar_pitch_device.control import ControlConfig

MAX_OVERSHOOT_PCT = 20.0  # square wave: "the overshoot during turning has almost been removed"
MAX_TURN_ERROR_DEG = 0.5  # varying sweep: mean |angle - end| at the turn-arounds (encoder)
GAIN_MARGIN = 1.25  # kp and ki x 1.25 must stay feasible
MAX_MARGIN_CHECKS = 30  # candidates tried, best first, for the gain margin
TUNING_SEEDS = (100, 101)
SQUARE_S = 8.0


@dataclass(frozen=True)
class Grid:
    """The candidate values of each tuned field."""

    eso_bandwidth_rad_s: tuple[float, ...] = (30.0, 60.0)
    friction_feedforward_v: tuple[float, ...] = (0.0, 0.25, 0.53)
    kp_v_s_rad: tuple[float, ...] = (0.2, 0.35, 0.5, 0.7)
    ki_v_rad: tuple[float, ...] = (10.0, 20.0, 40.0, 60.0)
    separation_threshold_rad_s: tuple[float, ...] = (0.15, 0.25, 0.35, 0.5)


QUICK = Grid((60.0,), (0.25, 0.53), (0.35, 0.5), (20.0, 40.0), (0.25, 0.35))
FINE_FACTORS = (0.75, 1.0, 4.0 / 3.0)


def fine_grid(pick: dict[str, Any]) -> Grid:
    """Each field's pick times ``FINE_FACTORS`` (rounded to 3 significant digits)."""
    return Grid(**{f: tuple(float(f"{pick[f] * k:.3g}") for k in FINE_FACTORS) for f in asdict(Grid())})


def score(config: ControlConfig, kind: str, seeds: tuple[int, ...]) -> dict[str, float]:
    """Mean over ``seeds`` of the square-wave and varying-sweep metrics, and the objective ``J``."""
    rows = []
    for seed in seeds:
        sq = run_metrics(simulate(kind, seed, SQUARE_S, square=SquareWave(seconds=SQUARE_S), config=config))
        vy = run_metrics(simulate(kind, seed, VARYING_SECONDS, schedule=VARYING_SCHEDULE, config=config))
        rows.append({
            "square_error_deg_s": sq["mean_abs_speed_error_deg_s"],
            "square_overshoot_pct": sq["overshoot_pct"],
            "square_response_s": sq["response_time_s"],
            "varying_error_deg_s": vy["mean_abs_speed_error_deg_s"],
            "varying_response_s": vy["response_time_s"],
            "varying_turn_error_deg": vy["turnaround_angle_error_encoder_deg"],
        })
    out = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    out["objective"] = 0.5 * (out["square_error_deg_s"] + out["varying_error_deg_s"])
    out["feasible"] = float(out["square_overshoot_pct"] <= MAX_OVERSHOOT_PCT
                            and out["varying_turn_error_deg"] <= MAX_TURN_ERROR_DEG)
    return out


def candidates(grid: Grid, separated: bool) -> list[dict[str, float]]:
    """Every combination of the grid; without separation ``epsilon`` is left out."""
    fields = [f for f in asdict(grid) if separated or f != "separation_threshold_rad_s"]
    values = [getattr(grid, f) for f in fields]
    return [dict(zip(fields, combo, strict=True)) for combo in itertools.product(*values)]


def best(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The feasible row with the lowest objective; the lowest overall if none is feasible."""
    pool = [r for r in rows if r["feasible"]] or rows
    return min(pool, key=lambda r: r["objective"]) if pool else None


def robust_best(rows: list[dict[str, Any]], kind: str, seeds: tuple[int, ...]) -> dict[str, Any] | None:
    """The best feasible row that stays feasible with ``kp`` and ``ki`` x ``GAIN_MARGIN``.

    The margin variant's scores are stored in the row (``margin_*``). Falls back to :func:`best`.
    """
    tuned = list(asdict(Grid()))
    for row in sorted((r for r in rows if r["feasible"]), key=lambda r: r["objective"])[:MAX_MARGIN_CHECKS]:
        fields = {f: row[f] for f in tuned if f in row}
        fields["kp_v_s_rad"] *= GAIN_MARGIN
        fields["ki_v_rad"] *= GAIN_MARGIN
        variant = score(replace(ControlConfig(), **fields), kind, seeds)
        row.update({f"margin_{k}": v for k, v in variant.items()})
        if variant["feasible"]:
            return row
    return best(rows)


def _score_grid(grid: Grid, seeds: tuple[int, ...], rows: dict[str, list[dict[str, Any]]], stage: str,
                progress: bool) -> None:
    """Score the IS-PID over ``grid`` and the plain PID over it without ``epsilon``; append to ``rows``.

    Candidates already in ``rows`` (from an earlier stage) are not run again.
    """
    base = ControlConfig()
    jobs = [("eso_is_pid", c) for c in candidates(grid, True)] + [("pid", c) for c in candidates(grid, False)]
    tuned = list(asdict(Grid()))
    seen = {(kind, tuple(r.get(f) for f in tuned)) for kind, rs in rows.items() for r in rs}
    for kind, fields in tqdm(jobs, desc=f"tuning ({stage})", unit="cand", disable=not progress):
        key = (kind, tuple(fields.get(f) for f in tuned))
        if key in seen:
            continue
        seen.add(key)
        rows[kind].append({**fields, **score(replace(base, **fields), kind, seeds), "stage": stage})


def search(grid: Grid, seeds: tuple[int, ...], progress: bool = True, fine: bool = True) -> dict[str, Any]:
    """Coarse grid, then (``fine``) the fine grid around its pick; return every row and the picks."""
    rows: dict[str, list[dict[str, Any]]] = {"eso_is_pid": [], "pid": []}
    _score_grid(grid, seeds, rows, "coarse", progress)
    grids = {"coarse": asdict(grid)}
    coarse_pick = robust_best(rows["eso_is_pid"], "eso_is_pid", seeds)
    if fine and coarse_pick is not None:
        fine_g = fine_grid(coarse_pick)
        grids["fine"] = asdict(fine_g)
        _score_grid(fine_g, seeds, rows, "fine", progress)
    chosen = robust_best(rows["eso_is_pid"], "eso_is_pid", seeds)
    same_gains_pid = None
    if chosen is not None:
        fields = {k: chosen[k] for k in candidates(grid, False)[0]}
        same_gains_pid = next(r for r in rows["pid"] if all(r[k] == v for k, v in fields.items()))
    return {
        "seeds": list(seeds),
        "grids": grids,
        "constraints": {"max_square_overshoot_pct": MAX_OVERSHOOT_PCT, "max_turn_error_deg": MAX_TURN_ERROR_DEG,
                        "gain_margin": GAIN_MARGIN},
        "chosen_is_pid": chosen,
        "pid_same_gains": same_gains_pid,
        "pid_own_best": robust_best(rows["pid"], "pid", seeds),
        "is_pid_unconstrained": min(rows["eso_is_pid"], key=lambda r: r["objective"]),
        "pid_unconstrained": min(rows["pid"], key=lambda r: r["objective"]),
        "rows": rows,
    }


def _row_line(name: str, r: dict[str, Any] | None) -> str:
    if r is None:
        return f"| {name} | none |"
    gains = ", ".join(f"{k}={r[k]:g}" for k in asdict(Grid()) if k in r)
    return (f"| {name} | {gains} | {r['objective']:.3f} | {r['square_error_deg_s']:.3f} | "
            f"{r['square_overshoot_pct']:.1f} | {r['varying_error_deg_s']:.3f} | {r['varying_turn_error_deg']:.3f} | "
            f"{'yes' if r['feasible'] else 'no'} | {_margin_cell(r)} |")


def _margin_cell(r: dict[str, Any]) -> str:
    if "margin_feasible" not in r:
        return "-"
    return f"{'kept' if r['margin_feasible'] else 'lost'} (J {r['margin_objective']:.3f})"


def report(result: dict[str, Any]) -> str:
    """tuning.md: the picks and the ten best feasible IS-PID candidates."""
    head = ["| candidate | gains | J (deg/s) | square error (deg/s) | square overshoot (%) | varying error (deg/s) "
            "| turn error (deg) | feasible | gain margin |", "|---|---|---|---|---|---|---|---|---|"]
    lines = ["# Speed-loop tuning on the simulated plant", "", __doc__.split("\n\n", 1)[1].strip(), "",
             f"Seeds {result['seeds']}; constraints {result['constraints']}.", "", *head,
             _row_line("chosen (ESO + IS-PID)", result["chosen_is_pid"]),
             _row_line("plain PID, same gains", result["pid_same_gains"]),
             _row_line("plain PID, its own best", result["pid_own_best"]),
             _row_line("IS-PID, lowest J (no constraints)", result["is_pid_unconstrained"]),
             _row_line("plain PID, lowest J (no constraints)", result["pid_unconstrained"]),
             "", "## Ten best feasible IS-PID", "",
             *head]
    feasible = sorted((r for r in result["rows"]["eso_is_pid"] if r["feasible"]), key=lambda r: r["objective"])
    lines += [_row_line(str(i + 1), r) for i, r in enumerate(feasible[:10])]
    return "\n".join(lines) + "\n"


def timeout_table(timeouts: list[float | None], seeds: tuple[int, ...]) -> str:
    """``score`` of the shipped gains at each separation timeout (``None``: no limit), as a table."""
    lines = ["| separation_timeout_s | J (deg/s) | square | varying | turn-around (deg) | feasible |",
             "|---|---|---|---|---|---|"]
    for t in timeouts:
        r = score(ControlConfig(separation_timeout_s=t), "eso_is_pid", seeds)
        lines.append(f"| {t} | {r['objective']:.3f} | {r['square_error_deg_s']:.3f} | {r['varying_error_deg_s']:.3f} "
                     f"| {r['varying_turn_error_deg']:.3f} | {'yes' if r['feasible'] else 'no'} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("reports/tune_control"))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(TUNING_SEEDS))
    parser.add_argument("--quick", action="store_true", help="a small grid (a smoke test of the search)")
    parser.add_argument("--separation-timeouts", nargs="+", metavar="S",
                        type=lambda x: None if x.lower() == "none" else float(x),
                        help="instead of the search: J of the shipped gains at each timeout ('none': no limit)")
    args = parser.parse_args(argv)
    if args.separation_timeouts:
        print(timeout_table(args.separation_timeouts, tuple(args.seeds)), end="")
        return 0
    result = search(QUICK if args.quick else Grid(), tuple(args.seeds), fine=not args.quick)
    with atomic_dir(args.out) as out:
        write_json(out / "tuning.json", result)
        (out / "tuning.md").write_text(report(result))
    print(report(result).split("## Ten best")[0])
    c = result["chosen_is_pid"]
    if c is not None and not math.isnan(c["objective"]):
        print("chosen:", {k: c[k] for k in asdict(Grid())})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
