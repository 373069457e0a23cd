"""New perception weights against the shipped ones, on what issue 17 measures (docs/perception.md).

    python evaluate.py perception-weights --new DIR [--old models] --out reports/perception-weights \\
        [--parts detector,sdsn,loop] [--loop-seeds 3000-3005] [--loop-scenarios paper-1ms,...]

``DIR`` and ``--old`` each hold a ``detector.pt`` and an ``sdsn.pt``. The parts, each written to
``OUT/<part>.json`` as it finishes (so a part can be run, or rerun, alone):

- ``detector``: AP@0.5 of both detectors on the fresh-seed, full-range fixed-sweep test set
  (``--fresh``, :data:`experiments.perception.FRESH_CONFIG`) over every positive box, the
  truncated ones and those not touching the edge, with episode-bootstrap 95 % intervals
  (:func:`experiments.perception.detector_metrics`, each at its checkpoint's inference setting),
  and on the validation split of ``--data`` (the fine-tuning's own held-out episodes);
- ``sdsn``: both SDSNs' distance and speed accuracy on the fresh set's windows and on ``--data``'s
  validation windows (:func:`experiments.perception.sdsn_metrics`);
- ``loop``: the cascade with each set of weights on the same (scenario, seed) episodes
  (:func:`experiments.perception_loop.loop_episode`): the SDSN's accuracy per step in the loop and
  the system's Q (scores v2), Q_tid and TAP × density, paired per scenario against ``--old``
  (:func:`experiments.perception_loop.summarise`). Each episode is appended to the runner's episode
  log ``OUT/loop.jsonl`` as it ends (keyed with the weights' SHA-256), so a stopped run resumes
  where it stopped and changed weights run again.

This is the part of ``evaluate.py perception --compare-models`` that compares weights, without the
original test split's regeneration, the plain-loss checkpoints and the latency timing.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from experiments.io import write_json
from experiments.perception import (
    _cached_detections,
    _fmt,
    _pct,
    detector_metrics,
    fresh_data,
    ignore_boxes,
    parse_seeds,
    sdsn_metrics,
    split_truncated,
)
from experiments.perception_loop import loop_episode, loop_table, summarise
from policies.perception.boxes import box_iou_np
from policies.perception.checkpoint import load_detector_checkpoint
from policies.perception.pretrained import MODELS_DIR, detector_from_checkpoint
from training.datasets import DetectorSplit, load_detector_split, load_sdsn_split
from training.detector import AP_SCORE_THRESHOLD

#: The paper's scenarios (the in-loop comparison's default).
PAPER_SCENARIOS: tuple[str, ...] = ("paper-1ms", "paper-3ms", "paper-5ms", "paper-random")
PARTS: tuple[str, ...] = ("detector", "sdsn", "loop")
#: Score thresholds of the error breakdown: the detector's deployed 0.25 and the cascade's 0.4.
ERROR_THRESHOLDS: tuple[float, ...] = (0.25, 0.4)
#: A false positive with at least this IoU on a person (but under 0.5) is a badly placed box.
BADLY_PLACED_IOU = 0.1
SUBSETS: tuple[tuple[str, str], ...] = (("all", "every positive box (truncated counted)"),
                                        ("truncated", "touching the image's edge (truncated)"),
                                        ("not_truncated", "not touching the edge"),
                                        ("overlapped", "overlapped by another person's box"),
                                        ("not_overlapped", "overlapped by none"))


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _weights(args: argparse.Namespace) -> dict[str, tuple[Path, Path]]:
    out = {}
    for name, folder in (("new", args.new), ("old", args.old)):
        det, sd = Path(folder) / "detector.pt", Path(folder) / "sdsn.pt"
        for p in (det, sd):
            if not p.is_file():
                raise FileNotFoundError(f"--{name}: {p} does not exist")
        out[name] = (det, sd)
    return out


def error_breakdown(dets: list[np.ndarray], split: DetectorSplit,
                    thresholds: tuple[float, ...] = ERROR_THRESHOLDS) -> dict[str, Any]:
    """Where a detector's errors are, at each score threshold: the recall of the positive boxes
    touching the edge and not (a box is found when a detection at IoU >= 0.5 covers it), and its
    false positives (one-to-one matching by score, as VOC) as badly placed (IoU 0.1-0.5 on a
    person), duplicates (IoU >= 0.5 on a person already matched) or background, per frame.
    Detections on difficult boxes count as neither."""
    trunc = [t & ~d for t, d in zip(ignore_boxes(split, split_truncated(split)), split.difficult, strict=True)]
    out: dict[str, Any] = {}
    for thr in thresholds:
        found = {"truncated": [0, 0], "not_truncated": [0, 0]}
        fp = {"badly_placed": 0, "duplicate": 0, "background": 0}
        for d, g, hard, tr in zip(dets, split.boxes, split.difficult, trunc, strict=True):
            d = d[d[:, 4] >= thr]
            g = np.asarray(g, dtype=np.float64).reshape(-1, 4)
            iou = box_iou_np(d[:, :4], g) if len(d) and len(g) else np.zeros((len(d), len(g)))
            for k in np.flatnonzero(~np.asarray(hard, bool)):
                key = "truncated" if tr[k] else "not_truncated"
                found[key][1] += 1
                found[key][0] += int(len(d) > 0 and iou[:, k].max() >= 0.5)
            taken = np.zeros(len(g), dtype=bool)
            for j in np.argsort(-d[:, 4], kind="stable"):
                cand = np.flatnonzero((iou[j] >= 0.5) & ~taken) if len(g) else []
                if len(cand):
                    k = cand[np.argmax(iou[j, cand])]
                    taken[k] = True
                    continue
                if len(g) and (iou[j] >= 0.5).any():
                    if not np.asarray(hard, bool)[iou[j] >= 0.5].all():
                        fp["duplicate"] += 1
                elif len(g) and iou[j].max() >= BADLY_PLACED_IOU:
                    fp["badly_placed"] += 1
                else:
                    fp["background"] += 1
        out[f"{thr:g}"] = {"recall": {k: f / n if n else float("nan") for k, (f, n) in found.items()},
                           "false_positives_per_frame": {k: v / max(len(dets), 1) for k, v in fp.items()}}
    return out


def detector_part(weights: dict[str, tuple[Path, Path]], fresh: Path, data: Path, out: Path) -> dict[str, Any]:
    """Both detectors on the fresh set and on ``data``'s validation split (detections cached in ``out``)."""
    res: dict[str, Any] = {}
    for split_name, split in (("fresh", load_detector_split(fresh, "test")), ("val", load_detector_split(data, "val"))):
        res[split_name] = {}
        for name, (det, _) in weights.items():
            cache = out / f"dets-{split_name}-{name}.npz"
            m = detector_metrics(det, split, training_input=False, cache=cache)
            run_det = detector_from_checkpoint(load_detector_checkpoint(det), score_threshold=AP_SCORE_THRESHOLD)
            m["errors"] = error_breakdown(_cached_detections(run_det, split, det, cache), split)
            res[split_name][name] = m
            print(f"{split_name} {name}: AP@0.5 " + " / ".join(
                f"{k} {m['by_truncation'][k]['ap50']:.4f}" for k, _ in SUBSETS), flush=True)
    return res


def sdsn_part(weights: dict[str, tuple[Path, Path]], fresh: Path, data: Path) -> dict[str, Any]:
    """Both SDSNs on the fresh set's windows and on ``data``'s validation windows."""
    res: dict[str, Any] = {}
    for split_name, rows in (("fresh", load_sdsn_split(fresh, "test")), ("val", load_sdsn_split(data, "val"))):
        res[split_name] = {}
        for name, (_, sd) in weights.items():
            m = sdsn_metrics(sd, rows)
            res[split_name][name] = {k: v for k, v in m.items() if not k.endswith("_confusion")}
            res[split_name][name]["speed_confusion"] = np.asarray(m["speed_confusion"]).tolist()
            print(f"SDSN {split_name} {name}: distance {m['distance_accuracy']:.4f}, speed {m['speed_accuracy']:.4f} "
                  f"({m['windows']} windows)", flush=True)
    return res


def _loop_task(spec: tuple) -> dict[str, Any]:
    """One in-loop episode for the runner: ``spec`` is :func:`loop_episode`'s job plus the weights'
    SHA-256, which is in the spec (so in its log key) so that changed weights run again."""
    return loop_episode(spec[:-1])


def loop_part(weights: dict[str, tuple[Path, Path]], scenarios: list[str], seeds: list[int],
              episode_s: float | None, out: Path, workers: int = 1) -> dict[str, Any]:
    """The cascade with each set of weights on the same episodes (``workers`` at a time; the
    episodes do not depend on it), each logged to ``loop.jsonl`` as it ends
    (:func:`experiments.runner.run_tasks`): a rerun takes what is there."""
    from experiments.runner import RunnerOptions, run_tasks

    shas = {name: _sha(det) + _sha(sd) for name, (det, sd) in weights.items()}
    specs = [(name, str(det), str(sd), sc, seed, episode_s, shas[name]) for seed in seeds for sc in scenarios
             for name, (det, sd) in weights.items()]
    outcome = run_tasks(_loop_task, specs, RunnerOptions(workers=workers, desc="cascade episodes"),
                        log=out / "loop.jsonl", resume=True)
    outcome.check("cascade episodes")
    eps = [{**e, "rows": np.asarray(e["rows"], dtype=np.int64).reshape(-1, 7)} for e in outcome.ok()]
    summary = summarise(eps, reference="old")
    summary["seeds"] = sorted({e["seed"] for e in eps})
    summary["episode_s"] = episode_s
    return summary


def report_md(res: dict[str, Any]) -> str:
    """Markdown of whatever parts ``res`` holds."""
    lines = ["# New perception weights against the shipped ones", "",
             f"new: `{res['weights']['new']}`, old: `{res['weights']['old']}`", ""]
    det = res.get("detector")
    if det:
        for split_name, title in (("fresh", "fresh-seed full-range test set"), ("val", "validation split of the new data")):
            lines += [f"## Detector AP@0.5, {title}", "", "| boxes | n | old [95 % CI] | new [95 % CI] |", "|---|---|---|---|"]
            for key, text in SUBSETS:
                if not all(key in det[split_name][w]["by_truncation"] for w in ("old", "new")):
                    continue  # a part written before the subset existed
                o, n = det[split_name]["old"]["by_truncation"][key], det[split_name]["new"]["by_truncation"][key]
                lines.append(f"| {text} | {n['boxes']} | {_fmt(o['ap50'])} [{_fmt(o['ap50_ci95'][0])}, "
                             f"{_fmt(o['ap50_ci95'][1])}] | {_fmt(n['ap50'])} [{_fmt(n['ap50_ci95'][0])}, "
                             f"{_fmt(n['ap50_ci95'][1])}] |")
            o, n = det[split_name]["old"], det[split_name]["new"]
            lines += [f"| every box, difficult ones too | – | {_fmt(o['ap50_all_boxes'])} | {_fmt(n['ap50_all_boxes'])} |",
                      f"| AP@0.75 | – | {_fmt(o['ap75'])} | {_fmt(n['ap75'])} |"]
            for band in o["ap50_by_distance_m"]:
                lines.append(f"| people at {band} m | – | {_fmt(o['ap50_by_distance_m'][band])} | "
                             f"{_fmt(n['ap50_by_distance_m'][band])} |")
            lines += [f"| recall / false positives a frame at score ≥ 0.25 | – | {_fmt(o['recall'])} / "
                      f"{o['false_positives_per_frame']:.2f} | {_fmt(n['recall'])} / {n['false_positives_per_frame']:.2f} |"]
            for thr in (o.get("errors") or {}):
                eo, en = o["errors"][thr], n["errors"][thr]
                lines += [f"| recall at score ≥ {thr}: touching the edge / not | – | "
                          f"{_fmt(eo['recall']['truncated'])} / {_fmt(eo['recall']['not_truncated'])} | "
                          f"{_fmt(en['recall']['truncated'])} / {_fmt(en['recall']['not_truncated'])} |",
                          f"| false positives a frame at score ≥ {thr}: badly placed / duplicate / background | – | "
                          + " / ".join(f"{eo['false_positives_per_frame'][k]:.3f}" for k in ("badly_placed", "duplicate", "background"))
                          + " | " + " / ".join(f"{en['false_positives_per_frame'][k]:.3f}"
                                              for k in ("badly_placed", "duplicate", "background")) + " |"]
            lines.append("")
    sd = res.get("sdsn")
    if sd:
        lines += ["## SDSN accuracy on windows of ground-truth boxes", "",
                  "| windows | n | distance old / new | speed old / new |", "|---|---|---|---|"]
        for split_name in ("fresh", "val"):
            o, n = sd[split_name]["old"], sd[split_name]["new"]
            lines.append(f"| {split_name} | {n['windows']} | {_pct(o['distance_accuracy'])} / {_pct(n['distance_accuracy'])} | "
                         f"{_pct(o['speed_accuracy'])} / {_pct(n['speed_accuracy'])} |")
        lines.append("")
    loop = res.get("loop")
    if loop and loop["weights"]:
        lines += [f"## In the loop (seeds {loop['seeds']})", "", *loop_table(loop), ""]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--new", type=Path, required=True, help="folder with the new detector.pt and sdsn.pt")
    parser.add_argument("--old", type=Path, default=MODELS_DIR, help="folder with the weights to compare against")
    parser.add_argument("--data", type=Path, default=Path("data/perception-v2"),
                        help="the fine-tuning's dataset (its validation split is scored)")
    parser.add_argument("--fresh", type=Path, default=Path("data/fresh-fixed"),
                        help="the fresh-seed, full-range fixed-sweep test set (generated there if missing)")
    parser.add_argument("--out", type=Path, default=Path("reports/perception-weights"), help="report folder")
    parser.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated, of {', '.join(PARTS)}")
    parser.add_argument("--loop-seeds", default="3000-3005", help="seeds of the in-loop episodes (A-B or a,b,c)")
    parser.add_argument("--loop-scenarios", default=",".join(PAPER_SCENARIOS), help="scenarios of the in-loop episodes")
    parser.add_argument("--loop-episode-s", type=float, default=None, help="episode length (s; default the env's 20 s)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--workers", type=int, default=1, help="processes running the in-loop episodes")


def run(args: argparse.Namespace) -> Path:
    parts = [p for p in args.parts.split(",") if p]
    bad = sorted(set(parts) - set(PARTS))
    if bad:
        raise ValueError(f"--parts: unknown {', '.join(bad)} (choose from {', '.join(PARTS)})")
    torch.set_num_threads(args.threads)
    weights = _weights(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fresh = fresh_data(args.fresh) if {"detector", "sdsn"} & set(parts) else None  # the loop needs no fresh set
    for part in parts:
        if part == "detector":
            res = detector_part(weights, fresh, args.data, out)
        elif part == "sdsn":
            res = sdsn_part(weights, fresh, args.data)
        else:
            res = loop_part(weights, [s for s in args.loop_scenarios.split(",") if s], parse_seeds(args.loop_seeds),
                            args.loop_episode_s, out, args.workers)
        write_json(out / f"{part}.json", res)
    results: dict[str, Any] = {"weights": {k: [str(p) for p in v] for k, v in weights.items()}}
    for part in PARTS:
        if (out / f"{part}.json").exists():
            results[part] = json.loads((out / f"{part}.json").read_text())
    (out / "report.md").write_text(report_md(results))
    print(f"wrote {out}/report.md", file=sys.stderr)
    return out


__all__ = ["PAPER_SCENARIOS", "PARTS", "add_arguments", "detector_part", "error_breakdown", "loop_part", "report_md", "run", "sdsn_part"]
