"""``python train.py loop-windows``: SDSN training windows drawn from the cascade's own closed loop.

The SDSN's datasets (:mod:`training.datasets`) build each window from a person's true box,
jittered, under random or fixed sweeps. In use the SDSN reads other windows: the detector's
boxes, tracked by the cascade across its own sweeps (narrow bands, turn-arounds, the search
sweep), with the zero rows of steps a track went unseen. This module records those: the cascade
(given detector and SDSN weights) runs whole episodes of the in-loop study's scenarios on
**tuning seeds** (``--seeds``, default 100-131; ``--val-seeds`` 132-139 for a validation split
by episode), and after each step every classified target that matches a person's true box
(IoU >= 0.5, :class:`experiments.perception_loop.StepScorer`'s matching) gives one window:
the exact input the SDSN classified (``track.acl.sequence()``), labelled as the in-loop study
scores it (the distance class of the person's true horizontal distance at that step, the speed
class of the true speed averaged over the ACL window), with the class the SDSN gave.

The folder is a dataset that ``python train.py sdsn --data DIR`` trains on (fine-tune it from the
weights that drove it, ``--init``): ``meta.json`` (this dataset format's, ``kind:
loop-windows``, the weights' SHA-256 and the seeds), ``train/windows.npz`` and
``val/windows.npz`` (no pickle). Episodes are saved one by one under ``episodes/`` as they
finish, so a stopped run resumes where it was (the same command); the splits are assembled from
them in a fixed order, whatever the workers.

Labels come from ground truth (the evaluator's ``on_act`` hook); the policy never sees them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing as mp
import sys
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from experiments.perception_loop import LOOP_SCENARIOS, StepScorer
from lidar_pitch_device import validate as v
from training.datasets import FORMAT, VERSION, _camera_meta, _load_npz, _save_npz, simulator_fingerprint

DEFAULT_TRAIN_SEEDS: tuple[int, ...] = tuple(range(100, 132))
DEFAULT_VAL_SEEDS: tuple[int, ...] = tuple(range(132, 140))
KIND = "loop-windows"
_ARRAYS = ("sequences", "distance_class", "speed_class", "predicted_distance_class", "predicted_speed_class",
           "step", "person")


def _sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class WindowRecorder(StepScorer):
    """:class:`~experiments.perception_loop.StepScorer` that also keeps each matched target's
    SDSN input window (``sequences``, in ``rows``' order)."""

    def __init__(self, distance_edges, speed_edges, window_steps: int) -> None:
        super().__init__(distance_edges, speed_edges, window_steps)
        self.sequences: list[np.ndarray] = []

    def __call__(self, policy, observation, info) -> None:
        super().__call__(policy, observation, info)
        tracks = policy.classified_tracks
        for i, _ in self.last_matches:
            self.sequences.append(np.asarray(tracks[i].acl.sequence(), dtype=np.float32))


def episode_windows(job: tuple[str, str, str, int, float | None]) -> dict[str, np.ndarray]:
    """One cascade episode's windows (module docstring): ``job`` is (detector, sdsn, scenario,
    seed, episode_s)."""
    from experiments.episodes import run_episode
    from experiments.perception_loop import _weights
    from policies.cascade import CascadePolicy

    detector, sdsn, scenario, seed, episode_s = job
    det, sd = _weights(detector, sdsn)
    cfg = sd.config
    recorder = WindowRecorder(cfg.distance_classes, cfg.speed_classes, cfg.sequence_steps)
    run_episode(CascadePolicy(detector=det, sdsn=sd), scenario, seed, episode_s=episode_s, on_act=recorder)
    rows = np.asarray(recorder.rows, dtype=np.int64).reshape(-1, 7)
    t, f = cfg.sequence_steps, cfg.feature_dim
    seq = np.stack(recorder.sequences) if recorder.sequences else np.zeros((0, t, f), np.float32)
    return {"sequences": seq, "distance_class": rows[:, 2], "speed_class": rows[:, 4],
            "predicted_distance_class": rows[:, 3], "predicted_speed_class": rows[:, 6],
            "step": rows[:, 0], "person": rows[:, 1]}


def _worker_init() -> None:
    torch.set_num_threads(1)


def _episode_job(spec: tuple) -> tuple[Path, dict[str, np.ndarray]]:
    path, job = spec
    return path, episode_windows(job)


def collect(out: str | Path, detector: str | Path, sdsn: str | Path, scenarios: tuple[str, ...],
            train_seeds: tuple[int, ...] = DEFAULT_TRAIN_SEEDS, val_seeds: tuple[int, ...] = DEFAULT_VAL_SEEDS,
            episode_s: float | None = None, workers: int = 1, progress: bool = True,
            command: str | None = None) -> Path:
    """Run every (scenario, seed) episode not yet saved under ``out/episodes``, then write the
    splits and ``meta.json`` (module docstring); returns ``out``."""
    from policies.perception import load_sdsn

    v.require(not set(train_seeds) & set(val_seeds), "val_seeds", "must not share a seed with the training seeds")
    v.require(bool(scenarios), "scenarios", "must name at least one scenario")
    out = Path(out)
    sd = load_sdsn(sdsn)
    meta_path = out / "meta.json"
    weights = {"detector": str(detector), "detector_sha256": _sha256(detector), "sdsn": str(sdsn),
               "sdsn_sha256": _sha256(sdsn)}
    if meta_path.exists():  # resuming: the same weights, or the saved episodes would mix two loops
        old = json.loads(meta_path.read_text())
        v.require(old.get("weights", {}).get("detector_sha256") == weights["detector_sha256"]
                  and old.get("weights", {}).get("sdsn_sha256") == weights["sdsn_sha256"], "out",
                  f"{out} holds windows of other weights; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    (out / "episodes").mkdir(exist_ok=True)
    meta_path.write_text(json.dumps({"format": FORMAT, "version": VERSION, "kind": KIND, "weights": weights,
                                     "complete": False}, indent=1))
    seeds = {"train": tuple(int(s) for s in train_seeds), "val": tuple(int(s) for s in val_seeds)}
    plan = [(split, sc, seed) for split in ("train", "val") for sc in scenarios for seed in seeds[split]]
    path_of = {key: out / "episodes" / f"{key[1]}-{key[2]}.npz" for key in plan}
    todo = [(path_of[key], (str(detector), str(sdsn), key[1], key[2], episode_s)) for key in plan
            if not path_of[key].exists()]
    parallel = workers > 1 and len(todo) > 1
    pool = mp.get_context("spawn").Pool(min(workers, len(todo)), initializer=_worker_init) if parallel \
        else nullcontext()
    with pool, tqdm(total=len(plan), initial=len(plan) - len(todo), desc="cascade episodes", unit="ep",
                    disable=not progress, file=sys.stderr) as bar:
        for path, arrays in (pool.imap_unordered(_episode_job, todo) if parallel else map(_episode_job, todo)):
            _save_npz(path, arrays)
            bar.update(1)
    counts: dict[str, Any] = {}
    for split in ("train", "val"):
        parts = [(sc, seed, _load_npz(path_of[(split, sc, seed)])) for (sp, sc, seed) in plan if sp == split]
        arrays = {k: np.concatenate([p[k] for _, _, p in parts]) for k in _ARRAYS}
        arrays["scenario"] = np.concatenate([np.full(len(p["step"]), scenarios.index(sc)) for sc, _, p in parts])
        arrays["seed"] = np.concatenate([np.full(len(p["step"]), seed) for _, seed, p in parts])
        (out / split).mkdir(exist_ok=True)
        _save_npz(out / split / "windows.npz", arrays)
        n = len(arrays["step"])
        counts[split] = {"episodes": len(parts), "windows": n,
                         "speed_classes": np.bincount(arrays["speed_class"], minlength=sd.config.speed_classes.num_classes).tolist(),
                         "sdsn_distance_accuracy": float(np.mean(arrays["predicted_distance_class"] == arrays["distance_class"])) if n else math.nan,
                         "sdsn_speed_accuracy": float(np.mean(arrays["predicted_speed_class"] == arrays["speed_class"])) if n else math.nan}
    camera = _camera_meta()
    source = sd.meta or {}
    meta = {"format": FORMAT, "version": VERSION, "kind": KIND, "complete": True, "weights": weights,
            "scenarios": list(scenarios), "seeds": seeds, "episode_s": episode_s,
            "config": {"num_points": int(sd.config.num_points), "deflation_px": float(source.get("deflation_px", 2.0)),
                       "sequence_steps": int(sd.config.sequence_steps)},
            "splits": counts, "simulator_fingerprint": simulator_fingerprint(), **camera,
            "command": command}
    meta_path.write_text(json.dumps(meta, indent=1))
    return out


def load_windows(root: str | Path, split: str) -> dict[str, np.ndarray]:
    """``root/split/windows.npz`` (no pickle)."""
    return _load_npz(Path(root) / split / "windows.npz")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``python train.py loop-windows``."""
    from experiments.compare import parse_seeds

    parser.add_argument("--out", required=True, help="the windows' folder (resumes when it exists)")
    parser.add_argument("--detector", default="models/detector.pt")
    parser.add_argument("--sdsn", default="models/sdsn.pt")
    parser.add_argument("--scenarios", nargs="+", default=list(LOOP_SCENARIOS))
    parser.add_argument("--seeds", type=parse_seeds, default=DEFAULT_TRAIN_SEEDS, help="training seeds, e.g. 100-131")
    parser.add_argument("--val-seeds", type=parse_seeds, default=DEFAULT_VAL_SEEDS, help="validation seeds, e.g. 132-139")
    parser.add_argument("--episode-s", type=float, default=None, help="episode length (default: the scenario's)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--no-progress", action="store_false", dest="progress")


def run(args: argparse.Namespace) -> Path:
    out = collect(args.out, args.detector, args.sdsn, tuple(args.scenarios), args.seeds, args.val_seeds,
                  args.episode_s, args.workers, args.progress, command=" ".join(sys.argv))
    meta = json.loads((out / "meta.json").read_text())
    for split, c in meta["splits"].items():
        print(f"{split}: {c['episodes']} episodes, {c['windows']} windows; speed classes {c['speed_classes']}; "
              f"the SDSN that drove them: distance {c['sdsn_distance_accuracy']:.3f}, speed {c['sdsn_speed_accuracy']:.3f}")
    return out


__all__ = ["DEFAULT_TRAIN_SEEDS", "DEFAULT_VAL_SEEDS", "WindowRecorder", "add_arguments", "collect", "episode_windows", "load_windows",
           "run"]
