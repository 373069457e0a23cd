"""The partial-pass rule seen in one episode: the head's pitch under a policy with and without it.

    python -m experiments.pass_rule --scenario paper-1ms --seed 1000 --out docs/figures/pass-rule.png

For each policy (default ``cascade-oracle`` and ``cascade-oracle-pass``, which read the truth and
need no camera) one panel: the measured pitch over time, the first person's band (the elevations
of feet and head from the ground truth, as the evaluator sees them), and each scored sweep shaded
by its frame of that person: complete (green), in reach but not complete (red). The title gives
Q and the in-reach time spent in frames that were not complete (``docs/models.md`` §3.6). The
policies act on their observations only; the band and the shading are the evaluator's.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from experiments.plots import plt

DEFAULT_POLICIES = ("cascade-oracle", "cascade-oracle-pass")


def episode_trace(policy_name: str, scenario: str, seed: int, seconds: float | None = None) -> dict[str, Any]:
    """One episode of a registered policy: time, measured pitch (deg), the first person's band
    (deg), the scored sweeps and the scores."""
    from experiments.episodes import run_episode
    from policies import load_policy

    policy = load_policy(policy_name)
    times, pitch, band = [], [], []

    def record(env, _policy) -> None:
        u = env.unwrapped
        times.append(u.time_s)
        pitch.append(math.degrees(float(u.pitch_history_rad[-1])))

    def on_act(_policy, _obs, info) -> None:
        g = info.get("ground_truth", [])
        if not g:
            band.append((math.nan, math.nan))
            return
        x, y = float(g[0]["position_m"][0]), float(g[0]["position_m"][1])
        d = max(math.hypot(x, y), 1e-3)
        band.append((d, float(g[0]["height_m"])))

    res = run_episode(policy, scenario, seed, episode_s=seconds, keep_env=True, on_step=record, on_act=on_act)
    env = res.env.unwrapped
    head = env.device_config.head
    h = head.pivot_height_m + head.lidar_offset_m[2]
    sweeps = [(s.start_s, s.end_s, s.reach_s[0] if s.reach_s else 0.0, bool(s.complete[0]) if s.complete else False)
              for s in env.scorer.sweeps]
    res.env.close()
    lo_hi = np.array([(-math.degrees(math.atan(h / d)), math.degrees(math.atan((hh - h) / d))) if math.isfinite(d)
                      else (math.nan, math.nan) for d, hh in band])
    incomplete = sum(t for *_, t, c in sweeps[:-1] if t > 0 and not c)
    # times/pitch: at the reset and after every step; the band: from each observation's info (the
    # reset's and after every step but the last), so it lines up with the first len(band) times
    return {"policy": policy_name, "t": np.asarray(times), "pitch_deg": np.asarray(pitch),
            "band_deg": lo_hi, "sweeps": sweeps, "scores": res.scores, "incomplete_s": incomplete}


def figure(traces: list[dict[str, Any]], out: Path, title: str) -> Path:
    """One panel per trace (see the module docstring)."""
    fig, axes = plt.subplots(len(traces), 1, figsize=(11, 2.6 * len(traces)), sharex=True, squeeze=False)
    for ax, tr in zip(axes[:, 0], traces, strict=True):
        for start, end, reach, complete in tr["sweeps"]:
            if reach > 0:
                ax.axvspan(start, end, color="#4caf50" if complete else "#e57373", alpha=0.25, lw=0)
                ax.axvline(end, color="w", lw=0.8)  # where one sweep ends and the next begins
        t = tr["t"]
        n = min(len(t), len(tr["band_deg"]))
        ax.fill_between(t[:n], tr["band_deg"][:n, 0], tr["band_deg"][:n, 1], color="0.6", alpha=0.35,
                        label="the person's band (truth)")
        ax.plot(t, tr["pitch_deg"], color="k", lw=1.0, label="measured pitch")
        q = tr["scores"].get("scan_quality", math.nan)
        ax.set_title(f"{tr['policy']}: Q {q:.1f} pts/m², {tr['incomplete_s']:.1f} s in reach in frames not complete",
                     fontsize=9)
        ax.set_ylabel("pitch (deg)")
    axes[-1, 0].set_xlabel("time (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    from matplotlib.patches import Patch

    handles += [Patch(color="#4caf50", alpha=0.4), Patch(color="#e57373", alpha=0.4)]
    labels += ["sweep: complete frame", "sweep: in reach, not complete"]
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.pass_rule", description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="paper-1ms")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--seconds", type=float, default=None, help="episode length (default: 20)")
    parser.add_argument("--policies", default=",".join(DEFAULT_POLICIES), help="comma-separated registered policies")
    parser.add_argument("--out", type=Path, default=Path("reports/pass-rule.png"))
    args = parser.parse_args(argv)
    names = [n for n in args.policies.split(",") if n]
    try:
        from lidar_pitch_env.scenarios import SCENARIOS
        from policies.registry import is_policy_name

        for n in names:
            if not is_policy_name(n):
                raise ValueError(f"unknown policy {n!r}")
        if args.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {args.scenario!r} (valid: {', '.join(SCENARIOS)})")
        traces = [episode_trace(n, args.scenario, args.seed, args.seconds) for n in names]
    except ValueError as err:
        print(f"python -m experiments.pass_rule: error: {err}", file=sys.stderr)
        return 2
    path = figure(traces, args.out, f"{args.scenario}, seed {args.seed}")
    for tr in traces:
        print(f"{tr['policy']}: Q {tr['scores'].get('scan_quality', math.nan):.2f}, "
              f"{tr['incomplete_s']:.2f} s in reach in frames not complete")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
