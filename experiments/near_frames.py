"""How much of a policy's scan quality comes from frames assembled while the person was near the scanner.

    python -m experiments.near_frames --policies cascade cascade-oracle fixed-12 fixed-range-matched \\
        --scenario paper-random --seeds 1000-1059 --out docs/runs/l13-s20-near-frames.csv
    python -m experiments.near_frames --policies fixed-12 cascade-oracle --seeds 1039 \\
        --figure docs/figures/near-frames.png

A scored frame (sweep s, person j) is *complete* when its returns span 90 % of j's height
(``docs/models.md`` §8). The span is taken over the whole pass, so a slow pass during which a
walker comes up to the scanner and goes away again can join feet caught at one distance to a head
caught at another. Below ``near_m`` the head's pitch range cannot see a person whole in one look
(with the lidar 0.6 m up and the range's top at 30 deg, a 1.75 m person's head is out of view under
2.0 m), yet the returns there are many (density grows as 1/d^2). This study calls a complete frame
*near* when more than half of its returns on j were taken while j stood within ``near_m`` of the
pivot, and reports for each episode Q, the part of Q's numerator those frames give, and
``Q_far``: Q with the near frames counted as not complete (their in-reach time stays in the
denominator). It reads the evaluator's records after the episode; no policy sees them.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_POLICIES = ("cascade", "cascade-oracle", "fixed-12", "fixed-range-matched")


def near_share(person: Any, pivot_xy: Sequence[float], times_s: np.ndarray, near_m: float) -> float:
    """The share of ``times_s`` (a frame's return times) at which ``person`` stood within ``near_m``
    of ``pivot_xy`` on the ground."""
    if len(times_s) == 0:
        return 0.0
    px, py = float(pivot_xy[0]), float(pivot_xy[1])
    d = np.array([math.hypot(x - px, y - py) for x, y in (person.ground_position(float(t)) for t in times_s)])
    return float(np.mean(d < near_m))


def scored_frames(scorer: Any, near_m: float = 2.0) -> list[tuple[int, float, float, float, float, bool, bool]]:
    """From a finished episode's :class:`~lidar_pitch_env.scores.ScanScorer`: every scored pair
    (T_sj > 0) as ``(person, start_s, end_s, T_sj, q_sj, complete, near)``, in the sweeps' order."""
    records = {(r["person"], r["mid_s"]): r for r in scorer.deformation_records}
    pivot = scorer.pivot_m[:2]
    frames = []
    for s in scorer.sweeps:
        mid = 0.5 * (s.start_s + s.end_s)
        for k, t in enumerate(s.reach_s):
            if t <= 0.0:
                continue
            complete = bool(s.complete[k])
            near = complete and near_share(scorer.people[k], pivot, records[(k, mid)]["times_s"], near_m) > 0.5
            frames.append((k, s.start_s, s.end_s, t, float(s.quality[k]), complete, near))
    return frames


def _split(frames: Sequence[tuple[int, float, float, float, float, bool, bool]]) -> dict[str, float]:
    reach = sum(f[3] for f in frames)
    total = sum(f[3] * f[4] for f in frames if f[5])
    near = sum(f[3] * f[4] for f in frames if f[6])
    nan = math.nan
    return {"scan_quality": total / reach if reach > 0 else nan,
            "q_far": (total - near) / reach if reach > 0 else nan,
            "near_q_share": near / total if total > 0 else nan,
            "complete_frames": float(sum(f[5] for f in frames)), "near_frames": float(sum(f[6] for f in frames))}


def frame_split(scorer: Any, near_m: float = 2.0) -> dict[str, float]:
    """From a finished episode's scorer: Q, the share of its numerator from near frames, Q with them
    dropped (Q_far), and how many complete frames there were and how many of them near."""
    return _split(scored_frames(scorer, near_m))


def _run(spec: str, scenario: str, seed: int, read: Any) -> tuple[Any, dict[str, float]]:
    """``read(env)`` after one episode of the policy ``spec`` (``NAME`` or ``NAME,KEY=VALUE,...``), and its scores."""
    from experiments.episodes import run_episode
    from policies import load_policy
    from policies.registry import parse_policy_spec

    name, options = parse_policy_spec(spec)
    res = run_episode(load_policy(name, **options), scenario, seed, keep_env=True)
    try:
        return read(res.env.unwrapped), res.scores
    finally:
        res.env.close()


def _episode(task: tuple[str, str, int, float]) -> dict[str, Any]:
    spec, scenario, seed, near_m = task
    split, scores = _run(spec, scenario, seed, lambda env: frame_split(env.scorer, near_m))
    # the env's own Q and this split's must agree: the split re-adds the same terms
    if not (math.isnan(split["scan_quality"]) and math.isnan(scores["scan_quality"])):
        assert math.isclose(split["scan_quality"], scores["scan_quality"], rel_tol=1e-9, abs_tol=1e-12)
    return {"policy": spec, "scenario": scenario, "seed": seed, **split}


def run_study(policies: Sequence[str], scenario: str, seeds: Sequence[int], near_m: float = 2.0,
              workers: int = 1, log: Path | None = None, resume: bool = False) -> list[dict[str, Any]]:
    """Every policy on every seed, one row per episode, on the project's runner (``workers``
    processes of one math thread each, a progress bar, and an episode log that ``resume`` goes on from)."""
    from experiments import runner

    tasks = [(p, scenario, s, near_m) for p in policies for s in seeds]
    outcome = runner.run_tasks(_episode, tasks, runner.RunnerOptions(workers=workers, desc="episodes"),
                               log=log, resume=resume)
    outcome.check("episodes")
    return outcome.ok()


def summary_lines(rows: Sequence[dict[str, Any]], reference: str) -> list[str]:
    """A markdown table: per policy Q and Q_far (means), the near frames' share of Q, and the
    reference's paired difference against each on both (mean [95 % CI], seeds it wins)."""
    from experiments.stats import paired

    by = {}
    for r in rows:
        by.setdefault(r["policy"], {})[r["seed"]] = r
    seeds = sorted(by[reference])
    out = ["| policy | Q | Q_far | near frames' share of Q | complete / near frames | "
           f"{reference} − policy, Q | {reference} − policy, Q_far |", "|---|---|---|---|---|---|---|"]
    for p, per in by.items():
        common = [s for s in seeds if s in per]
        q = [per[s]["scan_quality"] for s in common]
        qf = [per[s]["q_far"] for s in common]
        share = float(np.nansum([per[s]["near_q_share"] * per[s]["scan_quality"] for s in common])
                      / max(np.nansum(q), 1e-12))
        cells = [p, f"{np.nanmean(q):.1f}", f"{np.nanmean(qf):.1f}", f"{100 * share:.0f} %",
                 f"{sum(per[s]['complete_frames'] for s in common):.0f} / {sum(per[s]['near_frames'] for s in common):.0f}"]
        for key in ("scan_quality", "q_far"):
            if p == reference:
                cells.append("")
                continue
            d = paired([by[reference][s][key] for s in common], [per[s][key] for s in common])
            cells.append(f"{d['mean_diff']:+.1f} [{d['diff_ci95_low']:+.1f}, {d['diff_ci95_high']:+.1f}], "
                         f"{d['wins']}/{d['n_pairs']}")
        out.append("| " + " | ".join(cells) + " |")
    return out


def episode_frames(spec: str, scenario: str, seed: int, near_m: float = 2.0) -> dict[str, Any]:
    """One episode's scored frames of its first person: ``(start, end, q, complete, near)`` each,
    the person's distance over time, and the split (for :func:`frames_figure`)."""
    def read(env: Any) -> tuple[list, np.ndarray, np.ndarray]:
        sc = env.scorer
        person, pivot = sc.people[0], sc.pivot_m[:2]
        t = np.linspace(0.0, sc.elapsed_s, 401)
        dist = np.array([math.hypot(*(np.asarray(person.ground_position(float(x))) - pivot)) for x in t])
        return scored_frames(sc, near_m), t, dist

    (frames, t, dist), _ = _run(spec, scenario, seed, read)
    first = [(start, end, q, complete, near) for k, start, end, _, q, complete, near in frames if k == 0]
    return {"policy": spec, "frames": first, "t": t, "distance_m": dist, **_split(frames)}


def frames_figure(episodes: Sequence[dict[str, Any]], path: Path, title: str, near_m: float = 2.0) -> Path:
    """The person's distance over time, then for each episode its frames as bars of q over their
    span: near (orange), other complete (green), not complete (grey, q = 0)."""
    from experiments.plots import plt

    fig, axes = plt.subplots(1 + len(episodes), 1, figsize=(10, 2.0 + 1.8 * len(episodes)), sharex=True)
    ax = axes[0]
    ax.plot(episodes[0]["t"], episodes[0]["distance_m"], color="k")
    ax.axhline(near_m, color="tab:orange", ls="--", lw=1)
    ax.set_ylabel("distance (m)")
    ax.set_title(title, fontsize=10)
    top = max(max((f[2] for f in e["frames"]), default=1.0) for e in episodes)
    for ax, e in zip(axes[1:], episodes):
        for start, end, q, complete, near in e["frames"]:
            colour = "tab:orange" if near else ("tab:green" if complete else "0.8")
            ax.bar(start, q if complete else 0.02 * top, width=end - start, align="edge", color=colour,
                   edgecolor="k", lw=0.4)
        ax.set_ylim(0, 1.05 * top)
        ax.set_ylabel("q (pts/m²)")
        ax.set_title(f"{e['policy']}: Q {e['scan_quality']:.1f}, Q_far {e['q_far']:.1f} "
                     f"(near frames orange, other complete green, not complete grey)", fontsize=9)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    from experiments.compare import parse_seeds
    from policies.registry import is_policy_name, parse_policy_spec

    ap = argparse.ArgumentParser(prog="python -m experiments.near_frames", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES),
                    help="registered policies, each NAME or NAME,KEY=VALUE,... (the first is the reference)")
    ap.add_argument("--scenario", default="paper-random", help="a registered scenario (default: paper-random)")
    ap.add_argument("--seeds", default="1000-1019", help="seeds: a list and/or ranges, e.g. 1000-1059")
    ap.add_argument("--near-m", type=float, default=2.0, help="the distance under which a frame's return is near")
    ap.add_argument("--workers", type=int, default=1, help="episodes in parallel processes (default: 1)")
    ap.add_argument("--out", type=Path, default=None, help="CSV of the episodes")
    ap.add_argument("--log", type=Path, default=None, help="episode log (JSON lines), appended to as episodes finish")
    ap.add_argument("--resume", action="store_true", help="take the episodes already in --log and run the rest")
    ap.add_argument("--figure", type=Path, default=None,
                    help="instead of the study: draw the policies' frames on the first seed to this PNG")
    args = ap.parse_args(argv)
    policies = list(args.policies)
    try:
        for p in policies:
            name, _ = parse_policy_spec(p)
            if not is_policy_name(name):
                raise ValueError(f"unknown policy {name!r}")
        if not args.near_m > 0:
            raise ValueError("--near-m must be > 0")
        seeds = parse_seeds(args.seeds)
        from lidar_pitch_env.scenarios import get_scenario

        get_scenario(args.scenario)  # raises ValueError listing the valid names
    except ValueError as err:  # bad input: one line, before any episode runs
        raise SystemExit(f"near_frames: error: {err}") from None
    if args.figure is not None:
        eps = [episode_frames(p, args.scenario, seeds[0], args.near_m) for p in policies]
        print(frames_figure(eps, args.figure, f"{args.scenario}, seed {seeds[0]}: the first person's distance", args.near_m))
        return 0
    if args.resume and args.log is None:
        raise SystemExit("near_frames: error: --resume needs --log")
    rows = run_study(policies, args.scenario, seeds, args.near_m, args.workers, args.log, args.resume)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print("\n".join(summary_lines(rows, policies[0])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
