"""Can a scan-only planner see the fast runner? A classifier on the scan's history, against the truth.

Issue 14's goal 3 asks the scan-only agent (``sb3``) to catch paper-5ms's 5 m/s runner whole without
losing the turning walker of paper-random. Its clones learnt to act differently, but no more often
with the runner in reach than without (``docs/learned-planner.md``, Sessions 21-22). This study asks
the question beneath: from what the agent observes, can one tell that someone fast is in reach?

It runs a policy (default ``sb3``, the shipped agent, so the head moves as that agent moves it) on
tuning scenarios and seeds. At every step it records the observation the policy acted on (the newest
frame of scan, encoder and pitch; the agent stacks such frames) and the label: someone in the lidar's
reach moves at ``--threshold`` m/s or more (:func:`policies.switch.fast_in_reach`, the truth). Then,
for each history length, it trains a small MLP on the last ``lags`` frames of the train seeds and
reports on the held-out seeds:

* ROC AUC over all steps, and within the fast scenario alone (so that telling the scenes apart does
  not count as seeing the runner);
* the share of the fast steps flagged at the threshold that flags 1 % of the train seeds' other steps,
  and the share of each scenario's other steps flagged at it (the false flags).

    python -m experiments.runner_visibility --seeds 100-199 --test-from 160 --history 4,20,40:2 \\
        --out docs/runs/l14-s22-runner-visibility.json

Only tuning seeds (100-199) are accepted: the report's seeds (1000+) stay unseen.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.compare import DEFAULT_SCENARIOS as SCENARIOS  # the comparison's five
from experiments.compare import parse_seeds
from experiments.io import write_json

FRAME_KEYS = ("encoder", "pitch", "scan")


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """ROC AUC of ``score`` for the binary ``label`` (Mann-Whitney, ties counted half); NaN if one class is absent."""
    score, label = np.asarray(score, dtype=float), np.asarray(label, dtype=bool)
    pos, neg = int(label.sum()), int((~label).sum())
    if pos == 0 or neg == 0:
        return math.nan
    from scipy.stats import rankdata

    ranks = rankdata(score)  # ties get their average rank
    return float((ranks[label].sum() - pos * (pos + 1) / 2) / (pos * neg))


def parse_history(text: str) -> list[list[int]]:
    """``"4,20,40:2"`` -> the lags of each history: the last 4 frames, the last 20, every 2nd of the last 40."""
    out = []
    for item in text.split(","):
        length, _, stride = item.strip().partition(":")
        try:
            n, k = int(length), int(stride or 1)
        except ValueError:
            raise ValueError(f"history: N or N:STRIDE items, got {item!r}") from None
        if n < 1 or k < 1 or k > n:
            raise ValueError(f"history: need 1 <= STRIDE <= N, got {item!r}")
        out.append(list(range(0, n, k)))
    return out


def collect(policy_name: str, scenarios: list[str], seeds: list[int], episode_s: float, threshold_m_s: float,
            progress: bool = True) -> dict[str, np.ndarray]:
    """Every step of ``policy_name``'s episodes: the frame it acted on, the label, the episode's indices."""
    from tqdm import tqdm

    from experiments.episodes import run_episode
    from lidar_pitch_device.config import DeviceConfig
    from policies import load_policy
    from policies.switch import fast_in_reach

    policy = load_policy(policy_name)
    device = DeviceConfig()
    frames, labels, seed_of, scen_of, step_of = [], [], [], [], []

    def on_act(_policy: Any, obs: dict, info: dict) -> None:
        frames.append(np.concatenate([np.asarray(obs[k], dtype=np.float32).ravel() for k in FRAME_KEYS]))
        labels.append(fast_in_reach(list(info.get("ground_truth", [])), device, threshold_m_s))

    bar = tqdm(total=len(scenarios) * len(seeds), desc="episodes", unit="ep", file=sys.stderr, disable=not progress)
    for i, scenario in enumerate(scenarios):
        for seed in seeds:
            first = len(frames)
            run_episode(policy, scenario, seed, episode_s, on_act=on_act)
            n = len(frames) - first
            seed_of += [seed] * n
            scen_of += [i] * n
            step_of += range(n)
            bar.update()
    bar.close()
    return {"frames": np.stack(frames), "label": np.asarray(labels), "seed": np.asarray(seed_of),
            "scenario": np.asarray(scen_of), "step": np.asarray(step_of)}


def history_matrix(frames: np.ndarray, step: np.ndarray, lags: list[int]) -> np.ndarray:
    """Row t: the frames at t - lag for each lag, zeros before the episode's first (as the agent stacks).
    Rows of one episode must be consecutive, in step order."""
    n = len(frames)
    parts = []
    for lag in lags:
        src = np.maximum(np.arange(n) - lag, 0)
        f = frames[src].astype(np.float16)
        f[step < lag] = 0
        parts.append(f)
    return np.concatenate(parts, axis=1)


def fit_and_score(data: dict[str, np.ndarray], lags: list[int], test_from: int, fast_scenario: int | None,
                  epochs: int = 6, seed: int = 0, n_scenarios: int | None = None, dt_s: float = 0.05) -> dict[str, Any]:
    """Train the MLP on seeds below ``test_from`` with the history ``lags`` (steps of ``dt_s``); score it
    on the rest."""
    import torch

    torch.manual_seed(seed)
    x = history_matrix(data["frames"], data["step"], lags)
    y = data["label"].astype(bool)
    train, test = data["seed"] < test_from, data["seed"] >= test_from
    if not (y[train].any() and (~y[train]).any()):
        raise ValueError("fit: the train seeds need steps with and without someone fast in reach")
    total, square = np.zeros(x.shape[1]), np.zeros(x.shape[1])
    for b in range(0, len(x), 8192):  # the train rows' mean and spread, in chunks (memory)
        chunk = x[b:b + 8192][train[b:b + 8192]].astype(np.float64)
        total += chunk.sum(0)
        square += (chunk ** 2).sum(0)
    mean = total / train.sum()
    std = np.sqrt(np.maximum(square / train.sum() - mean ** 2, 0)) + 1e-3
    for b in range(0, len(x), 8192):  # standardise in place, in float16 (memory)
        x[b:b + 8192] = ((x[b:b + 8192].astype(np.float32) - mean) / std).astype(np.float16)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 256), torch.nn.Tanh(), torch.nn.Linear(256, 256),
                              torch.nn.Tanh(), torch.nn.Linear(256, 1))
    opt = torch.optim.Adam(net.parameters(), 1e-3, weight_decay=1e-5)
    pos_weight = torch.tensor(float((~y[train]).sum() / y[train].sum()))
    rows = np.flatnonzero(train)
    target = torch.tensor(y.astype(np.float32))
    rng = np.random.default_rng(seed)
    for _ in range(epochs):
        rng.shuffle(rows)
        for b in range(0, len(rows), 512):
            j = rows[b:b + 512]
            logits = net(torch.from_numpy(x[j].astype(np.float32))).squeeze(1)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, target[j], pos_weight=pos_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        score = torch.cat([net(torch.from_numpy(x[b:b + 4096].astype(np.float32))).squeeze(1)
                           for b in range(0, len(x), 4096)]).numpy()
    threshold = float(np.quantile(score[train & ~y], 0.99))
    scen = data["scenario"]
    n_scen = n_scenarios if n_scenarios is not None else int(scen.max()) + 1
    out = {"lags": lags, "history_s": (lags[-1] + 1) * dt_s, "auc_train": auc(score[train], y[train]), "auc_test": auc(score[test], y[test]),
           "fast_steps_flagged_test": float((score[test & y] > threshold).mean()) if (test & y).any() else math.nan,
           "false_flags_test": [float((score[test & ~y & (scen == i)] > threshold).mean())
                                if (test & ~y & (scen == i)).any() else math.nan for i in range(n_scen)]}
    if fast_scenario is not None:
        m = test & (scen == fast_scenario)
        out["auc_test_within_fast_scenario"] = auc(score[m], y[m])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="sb3", help="the policy that moves the head (default: the shipped sb3)")
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    p.add_argument("--fast-scenario", default="paper-5ms", help="the scenario with the runner (within-scene AUC)")
    p.add_argument("--seeds", default="100-199", help="tuning seeds only (100-199)")
    p.add_argument("--test-from", type=int, default=160, help="seeds from this one on are held out")
    p.add_argument("--history", default="4,20,40:2", help="N or N:STRIDE frames per history (comma-separated)")
    p.add_argument("--threshold", type=float, default=4.0, help="the speed that makes someone fast (m/s)")
    p.add_argument("--episode-seconds", type=float, default=20.0)
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--torch-threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--no-progress-bar", action="store_true")
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(a.torch_threads)
    seeds = parse_seeds(a.seeds)
    if not all(100 <= s <= 199 for s in seeds):
        p.error("--seeds: tuning seeds 100-199 only (the report's seeds stay unseen)")
    if not (min(seeds) < a.test_from <= max(seeds)):
        p.error(f"--test-from: must split the seeds {min(seeds)}-{max(seeds)} in two")
    scenarios = [s.strip() for s in a.scenarios.split(",") if s.strip()]
    if a.fast_scenario not in scenarios:
        p.error(f"--fast-scenario: {a.fast_scenario!r} is not among {scenarios}")
    histories = parse_history(a.history)
    t0 = time.time()
    data = collect(a.policy, scenarios, seeds, a.episode_seconds, a.threshold, progress=not a.no_progress_bar)
    results = []
    for lags in histories:
        r = fit_and_score(data, lags, a.test_from, scenarios.index(a.fast_scenario), epochs=a.epochs,
                          n_scenarios=len(scenarios))
        r["false_flags_test"] = dict(zip(scenarios, r["false_flags_test"]))
        results.append(r)
        print(f"{len(lags)} frames over {r['history_s']:.2f} s: AUC {r['auc_test']:.3f} (train {r['auc_train']:.3f}), "
              f"within {a.fast_scenario} {r['auc_test_within_fast_scenario']:.3f}; at 1 % false flags the fast "
              f"steps flagged {r['fast_steps_flagged_test']:.3f}; false flags "
              + " ".join(f"{k} {v:.3f}" for k, v in r["false_flags_test"].items()), flush=True)
    summary = {"policy": a.policy, "scenarios": scenarios, "seeds": [min(seeds), max(seeds)], "test_from": a.test_from,
               "threshold_m_s": a.threshold, "steps": int(len(data["label"])),
               "fast_share": {sc: float(data["label"][data["scenario"] == i].mean()) for i, sc in enumerate(scenarios)},
               "results": results, "wall_s": time.time() - t0, "command": "python -m experiments.runner_visibility "
               + " ".join(argv if argv is not None else sys.argv[1:])}
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(a.out, summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
