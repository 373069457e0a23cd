"""Figures of the learned planner: learning curves over seeds, and what it commands against the cascade.

    python -m experiments.learned_planner curves --runs "runs/oracle__*" --label sb3-oracle --out docs/figures/x.png
    python -m experiments.learned_planner traces --seed 1000 --out docs/figures/traces.png
    python -m experiments.learned_planner search-table --search runs/<search> --out docs/x.md
    python -m experiments.learned_planner paired --rows a.csv --rows b.csv --against cascade-oracle

``curves``: each run's ``learning_curve.csv`` (``train.py agent``), the mean over runs and the
min-max band of the evaluation reward (and TAP x density) against timesteps; prints per run
the last and best evaluation and the slope of the last three (is the curve still rising?).

``search-table``: a ``train.py agent --tune`` search's ``trials.json`` as a markdown table (trial,
the searched options, best and last evaluation reward, evaluations, status), best first.

``paired``: per scenario, each policy's mean Q with its 95 % CI and its paired difference from
``--against`` on the seeds both have (rows of ``score --out`` or of ``evaluate.py``'s results.csv).

``traces``: for one seed per paper scenario, ``sb3-oracle`` against ``cascade-oracle``: the
commanded range (both ends) and pitch speed over time (decoded from each policy's sweep
action), the measured pitch, and the target's distance and speed from the ground truth.
"""

from __future__ import annotations

import argparse
import csv
import glob
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from experiments.plots import plt

PAPER = ("paper-1ms", "paper-3ms", "paper-5ms", "paper-random")


def _read(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    keys = rows[0].keys() if rows else []
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else math.nan for r in rows]) for k in keys}


def curves(groups: list[tuple[str, list[Path]]], out: Path,
           references: list[tuple[str, float, float]] | None = None) -> list[dict]:
    """Mean and min-max band per group; returns one summary row per run. ``references``:
    ``(label, reward, Q)`` drawn as dashed horizontal lines (a fixed policy on the same
    evaluation episodes, say)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for label, reward, q in references or []:
        for ax, y in zip(axes, (reward, q)):
            ax.axhline(y, ls="--", lw=1.0, color="0.4")
            ax.annotate(label, (0.0, y), xycoords=("axes fraction", "data"), fontsize=7, color="0.3",
                        xytext=(3, 2), textcoords="offset points")
    summary = []
    for label, runs in groups:
        data = [(_read(r / "learning_curve.csv"), r) for r in runs if (r / "learning_curve.csv").is_file()]
        if not data:
            continue
        n = min(len(d["timesteps"]) for d, _ in data)
        t = data[0][0]["timesteps"][:n]
        for ax, key in zip(axes, ("mean_reward", "scan_quality")):
            ys = []
            for d, _ in data:
                y = d.get(key, np.full(len(d["timesteps"]), np.nan))
                ys.append(y[:n])
            ys = np.array(ys)
            line, = ax.plot(t, ys.mean(axis=0), label=f"{label} (n={len(ys)})")
            ax.fill_between(t, ys.min(axis=0), ys.max(axis=0), color=line.get_color(), alpha=0.2)
        for d, r in data:
            y = d["mean_reward"]
            tail = y[-3:]
            slope = float(np.polyfit(d["timesteps"][-3:], tail, 1)[0] * 1e4) if len(tail) >= 2 else math.nan
            summary.append({"group": label, "run": r.name, "timesteps": int(d["timesteps"][-1]),
                            "wall_min": float(d["wall_s"][-1] / 60), "last_reward": float(y[-1]),
                            "best_reward": float(np.nanmax(y)), "slope_per_10k": slope})
    axes[0].set(xlabel="timesteps", ylabel="evaluation reward (mean of the eval scenarios)")
    axes[1].set(xlabel="timesteps", ylabel="evaluation scan quality Q (pts/m²)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("learning curves: mean over seeds, band min-max")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return summary


def trace(policy_name: str, scenario: str, seed: int, episode_s: float) -> dict[str, np.ndarray]:
    """One episode of a named policy: per step the commanded range and speed (deg, deg/s), the
    measured pitch, and the first person's horizontal distance and speed."""
    import gymnasium as gym  # noqa: F401

    from experiments.episodes import make_env
    from lidar_pitch_device.actions import decode_sweep
    from policies import load_policy

    policy = load_policy(policy_name)
    env = make_env(scenario, episode_s, camera=policy.requires_camera)
    rows = []
    try:
        obs, info = env.reset(seed=seed)
        policy.reset()
        policy.observe_info(info)
        done, k = False, 0
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            lo, hi, speed = decode_sweep(np.clip(action, -1, 1), policy.sweep)
            obs, _, term, trunc, info = env.step(action)
            policy.observe_info(info)
            person = info["ground_truth"][0]
            p, vel = np.asarray(person["position_m"]), np.asarray(person["velocity_m_s"])
            rows.append((k * 0.05, math.degrees(lo), math.degrees(hi), math.degrees(speed), float(obs["pitch"][0]) * 90,
                         math.hypot(p[0], p[1]), float(np.linalg.norm(vel[:2]))))
            done, k = term or trunc, k + 1
        final = {key: info.get(key) for key in ("scan_quality", "tap", "integrity", "density")}
    finally:
        env.close()
    arr = np.array(rows)
    names = ("t", "low", "high", "speed", "pitch", "distance", "target_speed")
    out = {n: arr[:, i] for i, n in enumerate(names)}
    out["final"] = final  # type: ignore[assignment]
    return out


def traces(policies: list[str], scenarios: list[str], seed: int, episode_s: float, out: Path) -> None:
    fig, axes = plt.subplots(2, len(scenarios), figsize=(4.2 * len(scenarios), 6.5), sharex=True, squeeze=False)
    colours = {"sb3-oracle": "tab:red", "cascade-oracle": "tab:blue", "cascade-oracle-pass": "tab:green"}
    spare = iter(["tab:orange", "tab:purple", "tab:brown", "tab:olive", "tab:cyan"])
    for name in policies:  # any other policy a colour of its own (matplotlib's cycle would repeat one)
        colours.setdefault(name, next(spare, "tab:gray"))
    rows = []
    for j, sc in enumerate(scenarios):
        ax_r, ax_s = axes[0, j], axes[1, j]
        for name in policies:
            tr = trace(name, sc, seed, episode_s)
            c = colours.get(name)
            ax_r.fill_between(tr["t"], tr["low"], tr["high"], color=c, alpha=0.15, step="post")
            ax_r.plot(tr["t"], tr["pitch"], color=c, lw=0.8, label=f"{name} pitch")
            ax_s.plot(tr["t"], tr["speed"], color=c, lw=1.2, label=f"{name} commanded speed")
            f = tr["final"]
            rows.append({"scenario": sc, "policy": name, "mean_low": float(np.mean(tr["low"])),
                         "mean_high": float(np.mean(tr["high"])), "mean_speed": float(np.mean(tr["speed"])),
                         **{k: (math.nan if f[k] is None else float(f[k])) for k in f}})
            dist, vt, t = tr["distance"], tr["target_speed"], tr["t"]
        ax_d = ax_r.twinx()
        ax_d.plot(t, dist, color="k", ls="--", lw=1.0, label="target distance (m)")
        ax_d.set_ylabel("target distance (m)")
        ax_v = ax_s.twinx()
        ax_v.plot(t, vt, color="k", ls="--", lw=1.0, label="target speed (m/s)")
        ax_v.set_ylabel("target speed (m/s)")
        ax_r.set_title(f"{sc}, seed {seed}")
        ax_r.set_ylabel("commanded range (band) and pitch (deg)")
        ax_s.set_ylabel("commanded pitch speed (deg/s)")
        ax_s.set_xlabel("time (s)")
        for ax in (ax_r, ax_s):
            ax.grid(alpha=0.3)
        if j == 0:
            ax_r.legend(fontsize=7, loc="upper left")
            ax_s.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    for r in rows:
        print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))


def score_runs(specs: list[tuple[str, str, dict]], scenarios: list[str], seeds: list[int], episode_s: float,
               out: Path | None) -> list[dict]:
    """Each ``(label, policy name, options)`` on every scenario x seed: Q, the paper indices and the reward per episode
    (CSV at ``out``), and the per-scenario means printed."""
    from tqdm import tqdm

    from experiments.episodes import run_episode
    from policies import load_policy

    rows = []
    bar = tqdm(total=len(specs) * len(scenarios) * len(seeds), desc="episodes", unit="ep", file=sys.stderr)
    for label, name, options in specs:
        policy = load_policy(name, **options)
        for sc in scenarios:
            for seed in seeds:
                r = run_episode(policy, sc, seed, episode_s)
                rows.append({"label": label, "scenario": sc, "seed": seed, "reward": r.total_reward,
                             **{k: r.scores.get(k, math.nan) for k in ("scan_quality", "tap", "integrity", "density",
                                                                      "deformation")}})
                bar.update()
    bar.close()
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        with out.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    for label, _, _ in specs:
        cells = []
        for sc in scenarios:
            sel = [r for r in rows if r["label"] == label and r["scenario"] == sc]
            cells.append(f"{sc} {np.nanmean([r['scan_quality'] for r in sel]):.1f}/{np.mean([r['reward'] for r in sel]):.2f}")
        print(f"{label}: " + ", ".join(cells) + "  (Q / reward)")
    return rows


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.3g}" if abs(x) < 1e-2 and x != 0 else f"{x:.4g}"
    return str(x)


def search_table(folder: Path) -> str:
    """``trials.json`` of the search in ``folder`` as a markdown table, the best trial first. Status:
    ``error``, ``ran to the end`` (all of ``timesteps // eval_freq`` evaluations, from
    ``best_config.json``) or ``stopped by ASHA``."""
    import json

    trials = json.loads((folder / "trials.json").read_text())["trials"]
    best = folder / "best_config.json"
    args = json.loads(best.read_text())["args"] if best.is_file() else {}
    full = max(1, int(args["timesteps"]) // int(args["eval_freq"])) if args else None
    names = sorted({k for t in trials for k in (t.get("config") or {})})
    head = ["rank", "trial", *names, "best eval reward", "last eval reward", "evaluations", "status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    order = sorted(trials, key=lambda t: -math.inf if t.get("best_eval_reward") is None else t["best_eval_reward"],
                   reverse=True)
    for rank, t in enumerate(order, 1):
        if t.get("error"):
            status = "error"
        elif full is not None and t["evaluations"] >= full:
            status = "ran to the end"
        else:
            status = "stopped by ASHA"
        cfg = t.get("config") or {}
        cells = [rank, t.get("trial"), *(cfg.get(k, "") for k in names),
                 t.get("best_eval_reward"), t.get("last_eval_reward"), t.get("evaluations"), status]
        lines.append("| " + " | ".join("–" if c is None else _fmt(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def _rows(paths: list[Path]) -> list[dict[str, Any]]:
    """Episode rows from ``score --out`` CSVs (``label``) or results.csv files (``policy``)."""
    rows = []
    for path in paths:
        with path.open(newline="") as fh:
            for r in csv.DictReader(fh):
                name = r.get("label") or r.get("policy")
                if name is None:
                    raise ValueError(f"rows: {path} has neither a label nor a policy column")
                rows.append({"policy": name, "scenario": r["scenario"], "seed": int(r["seed"]),
                             "q": float(r["scan_quality"]) if r["scan_quality"] not in ("", None) else math.nan})
    return rows


def paired_table(paths: list[Path], against: str) -> str:
    """Per scenario and policy: mean Q [95 % CI] and the paired difference from ``against`` [95 % CI]
    (wins / pairs), on the seeds both have, as a markdown table."""
    from experiments.stats import mean_ci, paired

    rows = _rows(paths)
    q = {(r["policy"], r["scenario"], r["seed"]): r["q"] for r in rows}
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    if against not in policies:
        raise ValueError(f"against: no rows of {against!r} (have {', '.join(policies)})")
    lines = ["| policy | scenario | seeds | mean Q [95 % CI] | minus " + against + " [95 % CI] (wins/pairs) |",
             "|---|---|---|---|---|"]
    for name in policies:
        for sc in scenarios:
            seeds = sorted(s for (p, c, s) in q if p == name and c == sc)
            if not seeds:
                continue
            m = mean_ci([q[name, sc, s] for s in seeds])
            cell = f"{m['mean']:.3g} [{m['ci95_low']:.3g}, {m['ci95_high']:.3g}]"
            both = [s for s in seeds if (against, sc, s) in q]
            diff = "–"
            if name != against and both:
                d = paired([q[name, sc, s] for s in both], [q[against, sc, s] for s in both])
                diff = (f"{d['mean_diff']:+.3g} [{d['diff_ci95_low']:+.3g}, {d['diff_ci95_high']:+.3g}] "
                        f"({d['wins']}/{d['n_pairs']})")
            lines.append(f"| {name} | {sc} | {seeds[0]}-{seeds[-1]} ({len(seeds)}) | {cell} | {diff} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("curves")
    c.add_argument("--runs", action="append", required=True, help="a glob of run folders (repeat per group)")
    c.add_argument("--label", action="append", required=True, help="the group's label (one per --runs)")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--ref", action="append", default=[], metavar="LABEL=REWARD,Q",
                   help="a dashed reference line on both panels (repeat)")
    t = sub.add_parser("traces")
    t.add_argument("--policies", default="sb3-oracle,cascade-oracle")
    t.add_argument("--scenarios", default=",".join(PAPER))
    t.add_argument("--seed", type=int, default=1000)
    t.add_argument("--episode-seconds", type=float, default=20.0)
    t.add_argument("--out", type=Path, required=True)
    st = sub.add_parser("search-table", help="a --tune search's trials.json as a markdown table")
    st.add_argument("--search", type=Path, required=True, help="the search folder (trials.json)")
    st.add_argument("--out", type=Path, default=None, help="write the table here (default: print it)")
    pa = sub.add_parser("paired", help="mean Q and paired differences from one policy, per scenario")
    pa.add_argument("--rows", type=Path, action="append", required=True,
                    help="a score --out CSV or an evaluate.py results.csv (repeat)")
    pa.add_argument("--against", default="cascade-oracle")
    pa.add_argument("--out", type=Path, default=None)
    e = sub.add_parser("score", help="policies (name[:path][:noise]) on scenarios x seeds")
    e.add_argument("--policy", action="append", required=True,
                   help="label=name[,path=...][,feature_noise=...][,features=...] (repeat)")
    e.add_argument("--scenarios", default=",".join((*PAPER, "multi-target")))
    e.add_argument("--seeds", default="1000-1004")
    e.add_argument("--episode-seconds", type=float, default=20.0)
    e.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    if a.cmd in ("search-table", "paired"):
        text = search_table(a.search) if a.cmd == "search-table" else paired_table(a.rows, a.against)
        if a.out is None:
            print(text, end="")
        else:
            a.out.parent.mkdir(parents=True, exist_ok=True)
            a.out.write_text(text)
        return 0
    import torch

    torch.set_num_threads(1)
    if a.cmd == "curves":
        if len(a.runs) != len(a.label):
            raise SystemExit("curves: one --label per --runs")
        groups = [(lab, sorted(Path(x) for x in glob.glob(g))) for g, lab in zip(a.runs, a.label)]
        refs = []
        for item in a.ref:
            label, _, values = item.rpartition("=")
            try:
                reward, q = (float(x) for x in values.split(","))
            except ValueError:
                raise SystemExit(f"--ref: LABEL=REWARD,Q, got {item!r}") from None
            refs.append((label, reward, q))
        for row in curves(groups, a.out, refs):
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
    elif a.cmd == "score":
        from experiments.compare import parse_seeds
        from policies.registry import parse_policy_spec

        specs = []
        for item in a.policy:
            label, _, rest = item.partition("=")
            specs.append((label, *parse_policy_spec(rest)))
        score_runs(specs, a.scenarios.split(","), parse_seeds(a.seeds), a.episode_seconds, a.out)
    else:
        traces(a.policies.split(","), a.scenarios.split(","), a.seed, a.episode_seconds, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
