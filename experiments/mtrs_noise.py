"""Measure the MTRS's errors against the truth, for the oracle features' noise (``models/mtrs_noise.json``).

Runs the cascade's perception (:class:`policies.features.MtrsFeatures`: detector, box selection,
SDSN tracks) on camera episodes of tuning seeds (100-199 only: the report's seeds are 1000+) and,
every step, matches each person in view (its box projected as :class:`~policies.features.OracleFeatures`
projects it) to the live track seen that step with the highest IoU (at least ``--iou``). It counts:

* the detection rate: matched persons / persons in view with a box;
* the box error of the matched track (its box minus the projected one, per coordinate): mean and std;
* the distance and speed confusion matrices of the classified matched tracks (rows: the true class),
  and the SDSN's mean probability vector in each (true, predicted) cell.

    python -m experiments.mtrs_noise --seeds 100-102 --out models/mtrs_noise.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from experiments.io import write_json

SCENARIOS = ("paper-1ms", "paper-3ms", "paper-5ms", "paper-random", "multi-target")


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    x1, y1 = max(a[0], b[0]), max(a[1], b[1])
    x2, y2 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x2 - x1) * max(0.0, y2 - y1)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def measure(scenarios: list[str], seeds: list[int], episode_s: float, iou: float) -> dict:
    from tqdm import tqdm

    from experiments.episodes import make_env
    from lidar_pitch_device.actions import encode_sweep
    from lidar_pitch_device.config import DeviceConfig
    from policies.cascade import CascadePolicy
    from policies.features import DISTANCE_EDGES, SPEED_EDGES, MtrsFeatures, OracleFeatures

    for s in seeds:
        if not 100 <= s <= 199:
            raise ValueError(f"seeds: the noise is fitted on tuning seeds 100-199 only, got {s}")
    cascade = CascadePolicy()
    mtrs = MtrsFeatures(cascade=cascade)
    geometry = OracleFeatures()  # its box projection and classes only
    nd, ns = DISTANCE_EDGES.num_classes, SPEED_EDGES.num_classes
    d_conf, s_conf = np.zeros((nd, nd)), np.zeros((ns, ns))
    d_prob, s_prob = np.zeros((nd, nd, nd)), np.zeros((ns, ns, ns))
    in_view = matched = 0
    errors = []
    dev = DeviceConfig()
    device = replace(dev, camera=replace(dev.camera, frame_rate_hz=cascade.camera_frame_rate_hz))
    tasks = [(sc, sd) for sd in seeds for sc in scenarios]
    start = time.time()
    for scenario, seed in tqdm(tasks, desc="episodes", unit="ep", file=sys.stderr):
        env = make_env(scenario, episode_s, camera=True, device=device)
        try:
            obs, info = env.reset(seed=seed)
            mtrs.reset()
            done, step = False, 0
            while not done:
                mtrs.targets(obs)  # the cascade's perception (and plan) on this step
                now = step * mtrs.dt_s
                step += 1
                seen = [t for t in cascade.tracks if abs(t.last_seen_s - now) < 1e-9]
                pitch = float(obs["pitch"][0]) * math.pi / 2
                for person in info["ground_truth"]:
                    pos = np.asarray(person["position_m"], dtype=float)
                    d = math.hypot(pos[0], pos[1])
                    if not (0.5 <= d <= 20.0 and abs(math.atan2(pos[1], pos[0])) <= geometry._half_fov):
                        continue
                    box = geometry.project_box(pos, float(person["height_m"]), pitch)
                    if box is None:
                        continue
                    in_view += 1
                    scored = [(_iou(np.asarray(t.box), box), t) for t in seen]
                    best = max(scored, key=lambda x: x[0], default=(0.0, None))
                    if best[0] < iou:
                        continue
                    matched += 1
                    tr = best[1]
                    errors.append(np.asarray(tr.box, dtype=float) - box)
                    if tr.distance_prob is not None:
                        dc, sc = geometry._classes(pos, person["velocity_m_s"])
                        pd, ps = int(np.argmax(tr.distance_prob)), int(np.argmax(tr.speed_prob))
                        d_conf[dc, pd] += 1
                        s_conf[sc, ps] += 1
                        d_prob[dc, pd] += tr.distance_prob
                        s_prob[sc, ps] += tr.speed_prob
                # the cascade's own plan drives the head, as in evaluate.py
                action = encode_sweep(*cascade.last_command_deg, cascade.sweep)
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
        finally:
            env.close()
    err = np.asarray(errors) if errors else np.zeros((0, 4))

    def mean_prob(total: np.ndarray, conf: np.ndarray) -> list:
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(conf[..., None] > 0, total / np.maximum(conf[..., None], 1), 0.0)
        return out.tolist()

    return {
        "detection_rate": matched / in_view if in_view else 1.0,
        "box_bias_px": err.mean(axis=0).tolist() if len(err) else [0.0] * 4,
        "box_std_px": err.std(axis=0).tolist() if len(err) else [0.0] * 4,
        "distance_confusion": d_conf.tolist(),
        "speed_confusion": s_conf.tolist(),
        "distance_mean_prob": mean_prob(d_prob, d_conf),
        "speed_mean_prob": mean_prob(s_prob, s_conf),
        "distance_accuracy": float(np.trace(d_conf) / max(d_conf.sum(), 1)),
        "speed_accuracy": float(np.trace(s_conf) / max(s_conf.sum(), 1)),
        "steps_in_view": in_view,
        "steps_matched": matched,
        "scenarios": scenarios,
        "seeds": seeds,
        "episode_s": episode_s,
        "match_iou": iou,
        "wall_s": time.time() - start,
    }


def main(argv: list[str] | None = None) -> int:
    from experiments.compare import parse_seeds

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="100-102", help="tuning seeds (100-199), e.g. 100-102")
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    p.add_argument("--episode-seconds", type=float, default=20.0)
    p.add_argument("--iou", type=float, default=0.3, help="least IoU of a track with the true box (default 0.3)")
    p.add_argument("--out", type=Path, default=Path("models/mtrs_noise.json"))
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    result = measure([s.strip() for s in a.scenarios.split(",") if s.strip()], parse_seeds(a.seeds),
                     a.episode_seconds, a.iou)
    result["command"] = "python -m experiments.mtrs_noise " + " ".join(argv if argv is not None else sys.argv[1:])
    write_json(a.out, result)
    print(json.dumps({k: result[k] for k in ("detection_rate", "box_bias_px", "box_std_px", "distance_accuracy",
                                             "speed_accuracy", "steps_in_view", "wall_s")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
