"""How far from the image's border a detection's edge is moved onto it (``Detector(edge_snap_px)``).

A person the camera's frame cuts has a ground-truth box that ends at the border (VOC
"truncated": the visible part). The detector places that edge a few pixels short, so its box
misses IoU 0.5 more often on cut people: AP@0.3 is about 0.95 on the fresh set where AP@0.5
is 0.90, and the cut people's AP falls from 0.95 at 0.3 to 0.78 at 0.5. Moving every edge within
``k`` pixels of the border onto it (:func:`policies.perception.boxes.snap_to_edges`) costs no
training.

``k`` is chosen on a **tuning** set, the best AP@0.5 over every positive box of a grid. The tuning
set is :data:`TUNING_CONFIG`: the fresh set's recipe, full-range fixed sweeps, on another
dataset seed (41). The chosen ``k`` is then reported once on the fresh test set (seed 17,
:data:`experiments.perception.FRESH_CONFIG`): all boxes, the cut ones, and the others. Both
sets are generated when missing (about a minute each on two workers).

    python -m experiments.edge_snap [--grid 0,2,4,6,8,10,12,16,20] [--workers 2] [--out reports/edge-snap.json]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from experiments.perception import (
    FRESH_CONFIG,
    _cached_detections,
    ensure_test_split,
    fresh_data,
    ignore_boxes,
    split_truncated,
)
from training.common.metrics import average_precision

#: The tuning set: the fresh set's recipe on a dataset seed no other set uses.
TUNING_CONFIG = replace(FRESH_CONFIG, seed=41)
DEFAULT_GRID: tuple[float, ...] = (0, 2, 4, 6, 8, 9, 10, 11, 12, 14, 16, 20, 24)


def tuning_data(folder: Path, workers: int = 1) -> Path:
    """``folder`` holding :data:`TUNING_CONFIG`'s split, generated there if missing or different."""
    return ensure_test_split(folder, TUNING_CONFIG, "tuning set", "experiments.edge_snap (tuning set)", workers)


def snapped_ap(dets: list[np.ndarray], split: Any, k: float) -> dict[str, float]:
    """AP@0.5 over every positive box, the cut ones (touching the border) and the others, with
    every detection's edges within ``k`` px of the border moved onto it."""
    from policies.perception.boxes import snap_to_edges

    height, width = split.images.shape[1:3]
    snapped = [snap_to_edges(d, width, height, k) for d in dets]
    trunc = split_truncated(split)
    subsets = {"all": np.zeros(len(trunc), dtype=bool), "truncated": ~trunc, "not_truncated": trunc}
    return {name: average_precision(snapped, split.boxes, 0.5, ignore_boxes(split, ignored))
            for name, ignored in subsets.items()}


def study(detector: Path, tune: Path, test: Path, grid: tuple[float, ...], cache: Path) -> dict[str, Any]:
    """Each ``k`` of ``grid`` on the tuning set; the best (all boxes) and 0 on the test set."""
    from policies.perception.pretrained import detector_from_checkpoint, load_detector_checkpoint
    from training.datasets import load_detector_split
    from training.detector import AP_SCORE_THRESHOLD

    det = detector_from_checkpoint(load_detector_checkpoint(detector), score_threshold=AP_SCORE_THRESHOLD)
    cache.mkdir(parents=True, exist_ok=True)
    out: dict[str, Any] = {"detector": str(detector), "grid": list(grid)}
    split = load_detector_split(tune, "test")
    dets = _cached_detections(det, split, detector, cache / "dets-tuning.npz")
    out["tuning"] = {f"{k:g}": snapped_ap(dets, split, k) for k in grid}
    best = max(grid, key=lambda k: (out["tuning"][f"{k:g}"]["all"], -k))
    out["chosen_px"] = float(best)
    split = load_detector_split(test, "test")
    dets = _cached_detections(det, split, detector, cache / "dets-test.npz")
    out["test"] = {f"{k:g}": snapped_ap(dets, split, k) for k in sorted({0.0, float(best)})}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--detector", type=Path, default=Path("models/detector.pt"))
    p.add_argument("--tune", type=Path, default=Path("data/tune-fixed"), help="the tuning set (made when missing)")
    p.add_argument("--test", type=Path, default=Path("data/fresh-fixed"), help="the fresh test set (made when missing)")
    p.add_argument("--grid", default=",".join(f"{k:g}" for k in DEFAULT_GRID), help="k values (px), comma-separated")
    p.add_argument("--workers", type=int, default=2, help="processes generating a missing set")
    p.add_argument("--out", type=Path, default=Path("reports/edge-snap.json"))
    a = p.parse_args(argv)
    try:
        grid = tuple(sorted({float(x) for x in a.grid.split(",") if x.strip()}))
    except ValueError:
        raise SystemExit(f"--grid: comma-separated numbers, got {a.grid!r}") from None
    if not grid or min(grid) < 0:
        raise SystemExit(f"--grid: numbers >= 0, got {a.grid!r}")
    res = study(a.detector, tuning_data(a.tune, a.workers), fresh_data(a.test, a.workers), grid, a.out.parent)
    for k, ap in res["tuning"].items():
        print(f"tuning k={k} px: " + ", ".join(f"{n} {v:.4f}" for n, v in ap.items()))
    print(f"chosen on the tuning set: k = {res['chosen_px']:g} px")
    for k, ap in res["test"].items():
        print(f"test   k={k} px: " + ", ".join(f"{n} {v:.4f}" for n, v in ap.items()))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
