"""Perception in the loop: the cascade's own episodes on fresh seeds, scored per step and as a system.

For each set of weights (a detector and an SDSN checkpoint) the cascade runs whole episodes of
the paper's scenarios on seeds no dataset or study has used (:data:`LOOP_SEEDS`, 20 s each,
the camera at the cascade's 10 Hz, as ``evaluate.py`` runs it). Every set runs the same
(scenario, seed) episodes, so the comparison is paired.

**SDSN accuracy in the loop.** After each step's ``act`` the cascade's classified targets
(:attr:`policies.cascade.CascadePolicy.last_classified`: the track's box, distance class and
speed class) are matched to the people's ground-truth boxes of the same observation
(``info["ground_truth"][k]["bbox_px"]``, greedy by IoU, at least :data:`MATCH_IOU`). A matched
target's distance class is scored against the class of the person's true horizontal distance at
that step, its speed class against the class of the person's true speed averaged over the last
``t`` steps (the ACL window, as the SDSN's training targets are defined) and, as a second
figure, against the instantaneous speed. Targets with no person at that IoU are counted as
unmatched (a false or badly placed box), not scored. Coverage: the share of (person, step)
pairs with a box that a detector is expected to find (at most 20 m away, at least 12 px tall)
that a classified target matched.

**The system's score.** Each episode's headline Q (``info["scan_quality"]``, scores v2), and
as secondary figures TAP × integrity × density (``Q_tid``, the stand-in used before Q landed)
and TAP × density, from the env's final ``info``.

The evaluator reads ground truth to score; the policy never sees it.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import sys
from collections.abc import Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

#: The scenarios of the in-loop study (the paper's four and the comparison's multi-target).
LOOP_SCENARIOS: tuple[str, ...] = ("paper-1ms", "paper-3ms", "paper-5ms", "paper-random", "multi-target")
#: Fresh evaluation seeds (the comparison uses 1000-1009, the datasets their own SeedSequences).
LOOP_SEEDS: tuple[int, ...] = tuple(range(3000, 3006))
#: Least IoU between a classified target's box and a person's true box to score it against that person.
MATCH_IOU = 0.5
#: Boxes a detector is expected to find (coverage): at most this far (m) and at least this tall (px).
COVERAGE_MAX_DISTANCE_M = 20.0
COVERAGE_MIN_HEIGHT_PX = 12.0
#: Bins (m/s) of the true window-mean speed's distance to the nearest inner edge of the speed classes:
#: where the speed accuracy is lost (near an edge a class is a coin toss for any estimate).
EDGE_DISTANCE_BINS_M_S: tuple[float, ...] = (0.0, 0.1, 0.25, 0.5, math.inf)
#: The system scores paired between weights: the headline Q, then the two products used before it.
PAIRED_SCORES: tuple[str, ...] = ("q", "q_tid", "tap_density")


def q_tid(scores: dict[str, float]) -> float:
    """TAP × integrity × density of one episode (NaN when TAP is undefined, 0 when nobody was caught)."""
    tap, integrity, density = (scores.get(k, math.nan) for k in ("tap", "integrity", "density"))
    if not math.isfinite(tap):
        return math.nan
    if not (math.isfinite(integrity) and math.isfinite(density)):
        return 0.0
    return tap * integrity * density


def tap_density(scores: dict[str, float]) -> float:
    """TAP × density (``experiments.compare``'s metric)."""
    tap, density = scores.get("tap", math.nan), scores.get("density", math.nan)
    if not math.isfinite(tap):
        return math.nan
    return tap * density if math.isfinite(density) else 0.0


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    x1, y1 = max(a[0], b[0]), max(a[1], b[1])
    x2, y2 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(x2 - x1, 0.0) * max(y2 - y1, 0.0)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


class StepScorer:
    """Collects, step by step, the cascade's classified targets against the truth (module docstring).

    :param distance_edges: the SDSN's distance classes (``ClassEdges``).
    :param speed_edges: its speed classes.
    :param window_steps: ``t``: the true speed is averaged over this many latest steps.
    """

    def __init__(self, distance_edges: Any, speed_edges: Any, window_steps: int) -> None:
        self.d_edges, self.s_edges, self.t = distance_edges, speed_edges, window_steps
        self.speeds: dict[int, list[float]] = {}
        self.rows: list[tuple[int, int, int, int, int, int, int]] = []  # step, person, d_true, d_pred, s_mean, s_now, s_pred
        #: per row, the true values its classes came from: distance (m), window-mean speed, speed now (m/s)
        self.values: list[tuple[float, float, float]] = []
        #: this step's matches: (index into ``policy.last_classified``, person), in ``rows``' order
        self.last_matches: list[tuple[int, int]] = []
        self.unmatched = 0
        self.expected = 0
        self.covered = 0
        self.step = 0

    def __call__(self, policy: Any, observation: Any, info: dict[str, Any]) -> None:
        truth = info.get("ground_truth", [])
        for k, g in enumerate(truth):
            self.speeds.setdefault(k, []).append(float(np.hypot(*np.asarray(g["velocity_m_s"])[:2])))
        boxes = {k: np.asarray(g["bbox_px"], dtype=np.float64) for k, g in enumerate(truth) if g["bbox_px"] is not None}
        pairs = sorted(((_iou(np.asarray(box, dtype=np.float64), tb), i, k)
                        for i, (box, _, _) in enumerate(policy.last_classified) for k, tb in boxes.items()),
                       reverse=True)
        used_i: set[int] = set()
        used_k: set[int] = set()
        self.last_matches = []
        for iou, i, k in pairs:
            if iou < MATCH_IOU:
                break
            if i in used_i or k in used_k:
                continue
            used_i.add(i)
            used_k.add(k)
            self.last_matches.append((i, k))
            _, d_pred, s_pred = policy.last_classified[i]
            pos = np.asarray(truth[k]["position_m"], dtype=np.float64)
            hist = self.speeds[k][-self.t:]
            distance, mean_speed = float(np.hypot(pos[0], pos[1])), float(np.mean(hist))
            self.rows.append((self.step, k, int(self.d_edges.class_of(distance)), int(d_pred),
                              int(self.s_edges.class_of(mean_speed)), int(self.s_edges.class_of(hist[-1])), int(s_pred)))
            self.values.append((distance, mean_speed, hist[-1]))
        self.unmatched += len(policy.last_classified) - len(used_i)
        for k, tb in boxes.items():
            pos = np.asarray(truth[k]["position_m"], dtype=np.float64)
            if np.hypot(pos[0], pos[1]) <= COVERAGE_MAX_DISTANCE_M and tb[3] - tb[1] >= COVERAGE_MIN_HEIGHT_PX:
                self.expected += 1
                self.covered += int(k in used_k)
        self.step += 1


_LOADED: dict[tuple[str, str], Any] = {}


def _weights(detector: str, sdsn: str) -> tuple[Any, Any]:
    from policies.perception import load_detector, load_sdsn

    key = (detector, sdsn)
    if key not in _LOADED:
        _LOADED[key] = (load_detector(detector), load_sdsn(sdsn))
    return _LOADED[key]


def loop_episode(job: tuple[str, str, str, str, int, float | None]) -> dict[str, Any]:
    """One cascade episode with the given weights: its scores and its per-step classification rows."""
    from experiments.episodes import run_episode
    from policies.cascade import CascadePolicy

    name, detector, sdsn, scenario, seed, episode_s = job
    det, sd = _weights(detector, sdsn)
    policy = CascadePolicy(detector=det, sdsn=sd)
    cfg = sd.config
    scorer = StepScorer(cfg.distance_classes, cfg.speed_classes, cfg.sequence_steps)
    res = run_episode(policy, scenario, seed, episode_s=episode_s, on_act=scorer)
    return {"weights": name, "scenario": scenario, "seed": seed, "scores": res.scores,
            "q": res.scores.get("scan_quality", math.nan), "q_tid": q_tid(res.scores), "tap_density": tap_density(res.scores), "reward": res.total_reward,
            "rows": np.asarray(scorer.rows, dtype=np.int64).reshape(-1, 7),
            "values": np.asarray(scorer.values, dtype=np.float64).reshape(-1, 3),
            "speed_edges": [float(e) for e in cfg.speed_classes.edges], "unmatched": scorer.unmatched,
            "expected": scorer.expected, "covered": scorer.covered}


def _worker_init() -> None:
    torch.set_num_threads(1)


def run_loop(weights: dict[str, tuple[str, str]], scenarios: Sequence[str] = LOOP_SCENARIOS,
             seeds: Sequence[int] = LOOP_SEEDS, episode_s: float | None = None, workers: int = 1,
             progress: bool = True) -> list[dict[str, Any]]:
    """Every (weights, scenario, seed) episode (:func:`loop_episode`), in a fixed order whatever ``workers``."""
    jobs = [(name, str(det), str(sd), sc, int(seed), episode_s)
            for sc in scenarios for seed in seeds for name, (det, sd) in weights.items()]
    parallel = workers > 1 and len(jobs) > 1
    pool = mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_worker_init) if parallel \
        else nullcontext()
    out = []
    with pool, tqdm(total=len(jobs), desc="cascade episodes", disable=not progress, unit="ep", file=sys.stderr) as bar:
        for res in pool.imap(loop_episode, jobs, chunksize=1) if parallel else map(loop_episode, jobs):
            out.append(res)
            bar.update(1)
    return out


def speed_by_edge_distance(episodes: list[dict[str, Any]]) -> list[dict[str, Any]] | None:
    """Speed accuracy binned by how far the true window-mean speed lies from the nearest inner
    class edge (:data:`EDGE_DISTANCE_BINS_M_S`); ``None`` when an episode has no true values
    (logs written before they were recorded)."""
    parts = []
    for e in episodes:
        if "values" not in e or "speed_edges" not in e:
            return None
        rows = np.asarray(e["rows"], dtype=np.int64).reshape(-1, 7)
        vals = np.asarray(e["values"], dtype=np.float64).reshape(-1, 3)
        inner = np.asarray(e["speed_edges"], dtype=np.float64)[1:-1]
        gap = np.abs(vals[:, 1:2] - inner[None, :]).min(axis=1) if len(inner) else np.full(len(vals), np.inf)
        parts.append((gap, rows[:, 6] == rows[:, 4]))
    gap = np.concatenate([g for g, _ in parts]) if parts else np.zeros(0)
    ok = np.concatenate([o for _, o in parts]) if parts else np.zeros(0, dtype=bool)
    out = []
    for lo, hi in zip(EDGE_DISTANCE_BINS_M_S[:-1], EDGE_DISTANCE_BINS_M_S[1:]):
        sel = (gap >= lo) & (gap < hi)
        out.append({"from_m_s": lo, "to_m_s": hi if math.isfinite(hi) else None, "steps": int(sel.sum()),
                    "speed_accuracy": float(ok[sel].mean()) if sel.any() else math.nan})
    return out


def summarise(episodes: list[dict[str, Any]], reference: str | None = None) -> dict[str, Any]:
    """Per set of weights: in-loop accuracies (with episode-bootstrap CIs) and per scenario the
    system scores; with ``reference``, each other set's paired difference to it per scenario."""
    from experiments.perception import episode_bootstrap
    from experiments.stats import mean_ci, paired

    names = list(dict.fromkeys(e["weights"] for e in episodes))
    scenarios = list(dict.fromkeys(e["scenario"] for e in episodes))
    out: dict[str, Any] = {"weights": {}, "scenarios": scenarios, "match_iou": MATCH_IOU}
    for name in names:
        eps = [e for e in episodes if e["weights"] == name]
        rows = np.concatenate([e["rows"] for e in eps]) if eps else np.zeros((0, 7), np.int64)
        ep_id = np.concatenate([np.full(len(e["rows"]), i) for i, e in enumerate(eps)]) if eps else np.zeros(0)
        d_ok, s_ok, s_now_ok = rows[:, 3] == rows[:, 2], rows[:, 6] == rows[:, 4], rows[:, 6] == rows[:, 5]

        def acc(ok: np.ndarray) -> float:
            return float(ok.mean()) if len(ok) else math.nan

        expected = sum(e["expected"] for e in eps)
        per_scenario = {}
        for sc in scenarios:
            se = [e for e in eps if e["scenario"] == sc]
            sr = np.concatenate([e["rows"] for e in se]) if se else np.zeros((0, 7), np.int64)
            per_scenario[sc] = {
                "q": mean_ci([e.get("q", math.nan) for e in se]),
                "q_tid": mean_ci([e["q_tid"] for e in se]),
                "tap_density": mean_ci([e["tap_density"] for e in se]),
                **{k: mean_ci([e["scores"][k] for e in se]) for k in ("tap", "integrity", "density")},
                "distance_accuracy": acc(sr[:, 3] == sr[:, 2]),
                "speed_accuracy": acc(sr[:, 6] == sr[:, 4]),
                "scored_steps": int(len(sr)),
            }
        out["weights"][name] = {
            "episodes": len(eps),
            "scored_steps": int(len(rows)),
            "distance_accuracy": acc(d_ok),
            "distance_accuracy_ci95": episode_bootstrap(ep_id, lambda w, ok=d_ok: acc(ok[w])) if len(rows) else None,
            "speed_accuracy": acc(s_ok),
            "speed_accuracy_ci95": episode_bootstrap(ep_id, lambda w, ok=s_ok: acc(ok[w])) if len(rows) else None,
            "speed_accuracy_instantaneous": acc(s_now_ok),
            "distance_within_one_class": acc(np.abs(rows[:, 3] - rows[:, 2]) <= 1),
            "speed_within_one_class": acc(np.abs(rows[:, 6] - rows[:, 4]) <= 1),
            "speed_underestimated": acc(rows[:, 6] < rows[:, 4]),
            "speed_by_edge_distance": speed_by_edge_distance(eps),
            "unmatched_targets": int(sum(e["unmatched"] for e in eps)),
            "coverage": sum(e["covered"] for e in eps) / expected if expected else math.nan,
            "per_scenario": per_scenario,
        }
    if reference is not None and reference in names:
        out["paired_vs"] = reference
        out["paired"] = {}
        for name in names:
            if name == reference:
                continue
            out["paired"][name] = {}
            for sc in scenarios:
                def scores(n: str, key: str, sc: str = sc) -> list[float]:
                    return [e.get(key, math.nan) for e in sorted((e for e in episodes if e["weights"] == n and e["scenario"] == sc),
                                                   key=lambda e: e["seed"])]
                out["paired"][name][sc] = {key: paired(scores(name, key), scores(reference, key))
                                           for key in PAIRED_SCORES}
    return out


def loop_table(summary: dict[str, Any]) -> list[str]:
    """Markdown lines: in-loop accuracies per set of weights, then the system scores per scenario."""
    from experiments.perception import _fmt, _pct

    w = summary["weights"]
    lines = ["| weights | episodes | scored target-steps | distance acc. [95 % CI] | speed acc. (window mean) [95 % CI] | "
             "speed acc. (instantaneous) | coverage | unmatched targets |", "|---|---|---|---|---|---|---|---|"]
    for name, r in w.items():
        dci = r["distance_accuracy_ci95"] or [math.nan, math.nan]
        sci = r["speed_accuracy_ci95"] or [math.nan, math.nan]
        lines.append(f"| {name} | {r['episodes']} | {r['scored_steps']} | {_pct(r['distance_accuracy'])} "
                     f"[{_pct(dci[0])}, {_pct(dci[1])}] | {_pct(r['speed_accuracy'])} [{_pct(sci[0])}, {_pct(sci[1])}] | "
                     f"{_pct(r['speed_accuracy_instantaneous'])} | {_pct(r['coverage'])} | {r['unmatched_targets']} |")
    if all(r.get("speed_by_edge_distance") for r in w.values()) and w:
        bins = next(iter(w.values()))["speed_by_edge_distance"]
        lines += ["", "Speed accuracy by the true window-mean speed's distance to the nearest class edge "
                  "(target-steps, accuracy):", "",
                  "| weights | " + " | ".join(f"{b['from_m_s']:g}-{b['to_m_s']:g} m/s" if b["to_m_s"] is not None
                                              else f"{b['from_m_s']:g}+ m/s" for b in bins) + " |",
                  "|---|" + "---|" * len(bins)]
        for name, r in w.items():
            lines.append(f"| {name} | " + " | ".join(f"{b['steps']}: {_pct(b['speed_accuracy'])}"
                                                     for b in r["speed_by_edge_distance"]) + " |")
    lines += ["", "| scenario | " + " | ".join(f"{n}: Q / Q_tid / TAP×density / dist. acc. / speed acc." for n in w)
              + " |",
              "|---|" + "---|" * len(w)]
    for sc in summary["scenarios"]:
        cells = []
        for r in w.values():
            p = r["per_scenario"][sc]
            cells.append(f"{_fmt(p['q']['mean'])} / {_fmt(p['q_tid']['mean'])} / {_fmt(p['tap_density']['mean'])} / "
                         f"{_pct(p['distance_accuracy'])} / {_pct(p['speed_accuracy'])}")
        lines.append(f"| {sc} | " + " | ".join(cells) + " |")
    if summary.get("paired"):
        ref = summary["paired_vs"]
        lines += ["", f"Paired against `{ref}` on the same seeds (mean difference [95 % CI], wins/ties/losses):", "",
                  "| weights | scenario | Q | Q_tid | TAP×density |", "|---|---|---|---|---|"]
        for name, per in summary["paired"].items():
            for sc, d in per.items():
                cells = [f"{d[k]['mean_diff']:+.2f} [{d[k]['diff_ci95_low']:+.2f}, {d[k]['diff_ci95_high']:+.2f}], "
                         f"{d[k]['wins']}/{d[k]['ties']}/{d[k]['losses']}" for k in PAIRED_SCORES]
                lines.append(f"| {name} | {sc} | " + " | ".join(cells) + " |")
    return lines


__all__ = ["EDGE_DISTANCE_BINS_M_S", "LOOP_SCENARIOS", "LOOP_SEEDS", "MATCH_IOU", "StepScorer", "speed_by_edge_distance", "loop_episode", "loop_table", "q_tid",
           "run_loop", "summarise", "tap_density"]


if __name__ == "__main__":  # pragma: no cover - a quick look: python -m experiments.perception_loop DET SDSN
    import json

    det_path, sdsn_path = (Path(a) for a in sys.argv[1:3])
    s = summarise(run_loop({"given": (str(det_path), str(sdsn_path))}, seeds=LOOP_SEEDS[:1]))
    print(json.dumps({k: v for k, v in s["weights"]["given"].items() if k != "per_scenario"}, indent=1))
