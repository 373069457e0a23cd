"""Perception datasets from the simulator: camera frames with person boxes, and box-selected scans.

``python train.py dataset --out data/perception --seed 0 [--frames 2800 ...]`` runs episodes of
``LidarPitch-v0`` (camera on) over a mix of randomly drawn scenarios while the head sweeps, and
writes, for each split, the frames the detector learns from and, for every step, each person's
box-selected lidar features (paper §3.2.1, docs/models.md §7) with the ground-truth distance and speed.

## Episodes

Each episode draws its own :class:`~lidar_pitch_env.config.ScenarioConfig`
(:func:`random_scenario`): scene ``outdoor`` (55 %), ``lab`` (35 %) or ``empty`` (10 %), with
randomised colours and light; 0–3 people (6 / 30 / 32 / 32 %), each with a motion (``line``
45 %, ``static`` 15 %, ``random`` 20 %, ``stop_and_go`` 20 %), a heading anywhere in 360°, a
height in 1.5–2.0 m and a speed from one of five bands: standing (0), walking (0.7–1.8 m/s),
jogging (2.3–3.7), running (4.3–5.7) and sprinting (6.3–7.5); ``random`` and ``stop_and_go``
motions then pass through every speed below their band. People start 1.5–18 m away (1.5–8 m in
the lab) within ±35° of straight ahead (the camera's field); with two or more people, 40 % of
the episodes put them in one 10°-wide sector at different ranges, so that they occlude each
other. The lab's furniture occludes people near its side walls.

The head sweeps with sweep actions (:func:`lidar_pitch_device.actions.encode_sweep`) drawn anew
every ``sweep_every_steps`` steps (:func:`random_sweep`): a wide sweep (40 %), a narrow one
around the horizon as the bionic range would command for a person (40 %), or a held pitch
(20 %), at random speeds, so the camera sees people at many pitches and the scan plane crosses
them at many heights.

Episode ``i`` of split ``s`` draws everything from ``SeedSequence([seed, s, i])`` (``s`` = 0, 1,
2 for train, validation, test): the splits never share an episode, and the first ``n`` episodes
of a split are the same whatever the split's size (a smaller test set is a prefix of a larger
one). ``--workers N`` simulates ``N`` episodes at once in their own processes (``--backend ray``:
as Ray tasks, on a cluster with ``--address``) and puts them together in order: the files are the
same for any ``N`` and either backend.

## Files (``OUT/``)

``meta.json``: format and version, the :class:`DatasetConfig`, the simulator's source
fingerprint (:func:`simulator_fingerprint`), the camera (intrinsics, the lidar-to-pixel matrix
``M``), the lidar's beam angles, the feature names and per-split counts.

``{split}/detector.npz`` (``split`` in ``train``, ``val``, ``test``), one frame every
``frame_every`` steps (first frame at a random offset):

======================  ====================  ==========================================================
array                   dtype, shape          meaning
======================  ====================  ==========================================================
``images``              uint8 (N, H, W, 3)    the camera frame (``obs["image"]``)
``frame_episode``       int32 (N,)            episode index within the split
``frame_step``          int32 (N,)            step of the episode (1 = after the first ``step()``)
``frame_pitch_rad``     float32 (N,)          the measured (encoder) pitch when the frame was taken
``frame_scene``         int8 (N,)             index into ``meta["scenes"]``
``boxes``               float32 (M, 4)        person boxes ``[x1, y1, x2, y2]`` (image pixels, from the
                                              segmentation mask: ``info["ground_truth"][k]["bbox_px"]``)
``box_frame``           int32 (M,)            the frame of each box
``box_person``          int32 (M,)            the person's index in its episode
``box_distance_m``      float32 (M,)          the person's horizontal distance from the scanner
``box_visible``         float32 (M,)          box area over the area of the box around the person's
                                              projected body keypoints (clipped to the image, capped
                                              at 1): about 1 when unoccluded, low when occluded
``box_difficult``       bool (M,)             VOC "difficult" (see :func:`difficult_boxes`)
======================  ====================  ==========================================================

``{split}/sdsn.npz``: one row per (episode, person, step), for every step of the episode, sorted
by episode, person and step (a person's steps are consecutive rows):

======================  ====================  ==========================================================
``features``            float32 (R, F)        :func:`~policies.perception.sdsn.box_step_features` of the
                                              row's box on that step's scan (zeros without a box)
``episode``             int32 (R,)            episode index within the split
``person``              int32 (R,)            person index in the episode
``step``                int32 (R,)            step (0-based row within the track)
``has_box``             bool (R,)             the person was seen by the camera (a mask box)
``box_px``              float32 (R, 4)        the box used (the true box jittered, see below; NaN if none)
``true_box_px``         float32 (R, 4)        the mask's box (NaN if none)
``visible``             float32 (R,)          as ``box_visible`` (0 without a box)
``difficult``           bool (R,)             the true box is "difficult" (:func:`difficult_boxes`)
``points_kept``         int16 (R,)            scan points the box kept (Eq. 6)
``points_on_person``    int16 (R,)            of those, how many truly hit this person (ground truth from
                                              the env's cloud, :func:`scan_owners`; diagnostics only)
``distance_m``          float32 (R,)          true horizontal distance ``√(x² + y²)`` of the person's
                                              root from the scanner
``speed_m_s``           float32 (R,)          true horizontal speed ``|v|`` of the person's path
``pitch_rad``           float32 (R,)          measured pitch at the scan's mid time (``obs["pitch"][1]``)
``scan_row``            int32 (R,)            row of this step's scan in ``scans``
``scans``               float32 (E·T, N_b)    ``obs["scan"]`` (ranges / 20 m; 1 = no return) per
                                              (episode, step), for re-encoding with other settings
======================  ====================  ==========================================================

Box jitter: the SDSN learns on boxes that look like a detector's, each edge moved by a normal
draw of ``box_jitter`` times the box's width (x) or height (y). Features use the env's exact
``M`` (``env.unwrapped.lidar_to_pixel``), the scan's beam angles, ranges ``obs["scan"] · 20 m``
(1 = no return is dropped) and the pitch ``obs["pitch"][1] · π/2``.

All files load with ``np.load(path, allow_pickle=False)``; :func:`load_detector_split`,
:func:`load_sdsn_split` and :func:`sdsn_dataset` read them back.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import lidar_pitch_env
from experiments.runner import RunnerOptions, run_tasks
from lidar_pitch_device import validate as v
from lidar_pitch_device.actions import encode_sweep
from lidar_pitch_device.config import SweepLimits
from lidar_pitch_device.observation import ObservationCodec
from lidar_pitch_env.config import EnvConfig, PersonConfig, ScenarioConfig
from policies.perception.boxsel import box_select
from policies.perception.sdsn import SUMMARY_FEATURES, SdsnConfig, box_step_features, with_box_features
from training.common.loops import SdsnDataset

FORMAT = "lidar-pitch/perception-dataset"
VERSION = 1
SPLITS: tuple[str, ...] = ("train", "val", "test")
SCENES: tuple[str, ...] = ("outdoor", "lab", "empty")

#: Speed bands (m/s) people are drawn from: standing, walking, jogging, running, sprinting.
SPEED_BANDS_M_S: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.7, 1.8), (2.3, 3.7), (4.3, 5.7), (6.3, 7.5))

#: VOC "difficult": a box is difficult beyond this distance (the lidar's reach) ...
DIFFICULT_DISTANCE_M = 20.0
#: ... or when it is shorter than this (px) ...
DIFFICULT_MIN_HEIGHT_PX = 12.0
#: ... or when it covers less than this fraction of the box around its projected keypoints.
DIFFICULT_MIN_VISIBLE = 0.3
#: A box whose edge lies within this (px) of the image's edge is "truncated" (cut by the frame).
TRUNCATED_MARGIN_PX = 1.0

#: How an episode's head is driven (:class:`DatasetConfig` ``sweep_mix``).
SWEEP_MODES: tuple[str, ...] = ("random", "fixed", "cascade")
#: Speeds (deg/s) of the ``fixed`` full-range sweeps: uniform in this band.
FIXED_SWEEP_SPEEDS_DEG_S: tuple[float, float] = (5.0, 60.0)
#: How ``box_visible`` is measured (:class:`DatasetConfig` ``visibility``).
VISIBILITY: tuple[str, ...] = ("clipped", "full_body")


# --- configuration ----------------------------------------------------------------------------


@dataclass(frozen=True)
class DatasetConfig:
    """What :func:`write_dataset` generates.

    :param seed: root seed of every episode (module docstring).
    :param frames: detector frames wanted over all splits; each split gets whole episodes,
        ``ceil(frames · fraction / frames_per_episode)`` of them.
    :param split_fractions: shares of train, validation and test.
    :param episode_steps: control steps per episode (0.05 s each).
    :param frame_every: one detector frame every this many steps.
    :param sweep_every_steps: a new sweep command every this many steps.
    :param deflation_px: ``u_d`` of the box-selected layer (Eq. 6).
    :param num_points: ``K`` of the step features (``F = 2K + 12``).
    :param box_jitter: standard deviation of each box edge's jitter, as a fraction of the box's
        width or height (SDSN rows only; the detector frames keep the true boxes).
    :param sweep_mix: shares of the episodes whose head is driven by random sweeps
        (:func:`random_sweep`), by one fixed full-range sweep (:data:`SWEEP_MODES` ``fixed``:
        the whole range at a speed drawn from :data:`FIXED_SWEEP_SPEEDS_DEG_S`, as the ``fixed-N``
        policies sweep) or by the cascade itself (``cascade``: the shipped detector and SDSN
        choose the sweeps, as in deployment). Each episode draws its mode from its own seed
        (``SeedSequence([seed, s, i, 1])``), so the default (random only) leaves the episodes
        of earlier datasets bit for bit as they were.
    :param visibility: how ``box_visible`` is measured: ``clipped`` (box area over the area of
        the projected body's box clipped to the image: a person cut by the frame's edge counts
        as fully visible) or ``full_body`` (over the projected body's whole box: a person half
        out of the frame is 0.5 visible, and under 30 % "difficult").
    :param grouped_share: share of the episodes with two or more people that put them in one
        10°-wide sector at different ranges, occluding each other (:func:`random_scenario`).
    :param min_people: at least this many people an episode (0-3; 2 with ``grouped_share`` 1:
        every episode a group).
    """

    seed: int = 0
    frames: int = 5600
    split_fractions: tuple[float, float, float] = (0.85, 0.05, 0.10)
    episode_steps: int = 120
    frame_every: int = 12
    sweep_every_steps: int = 40
    deflation_px: float = 2.0
    num_points: int = 16
    box_jitter: float = 0.05
    sweep_mix: tuple[float, float, float] = (1.0, 0.0, 0.0)
    visibility: str = "clipped"
    grouped_share: float = 0.4
    min_people: int = 0

    def __post_init__(self) -> None:
        v.require(isinstance(self.seed, int) and self.seed >= 0, "seed", f"must be an integer >= 0, got {self.seed!r}")
        v.require(isinstance(self.frames, int) and self.frames >= 1, "frames", "must be a positive integer")
        object.__setattr__(self, "split_fractions", tuple(float(f) for f in self.split_fractions))
        v.require(len(self.split_fractions) == 3, "split_fractions", "needs three shares (train, val, test)")
        for f in self.split_fractions:
            v.non_negative(f, "split_fractions")
        v.require(sum(self.split_fractions) > 0, "split_fractions", "must not all be 0")
        for name in ("episode_steps", "frame_every", "sweep_every_steps", "num_points"):
            val = getattr(self, name)
            v.require(isinstance(val, int) and val >= 1, name, f"must be a positive integer, got {val!r}")
        v.non_negative(self.deflation_px, "deflation_px")
        v.non_negative(self.box_jitter, "box_jitter")
        object.__setattr__(self, "sweep_mix", tuple(float(f) for f in self.sweep_mix))
        v.require(len(self.sweep_mix) == len(SWEEP_MODES), "sweep_mix",
                  f"needs {len(SWEEP_MODES)} shares ({', '.join(SWEEP_MODES)})")
        for f in self.sweep_mix:
            v.non_negative(f, "sweep_mix")
        v.require(sum(self.sweep_mix) > 0, "sweep_mix", "must not all be 0")
        v.one_of(self.visibility, VISIBILITY, "visibility")
        v.require(0.0 <= self.grouped_share <= 1.0, "grouped_share", f"must lie in [0, 1], got {self.grouped_share!r}")
        v.require(isinstance(self.min_people, int) and 0 <= self.min_people <= 3, "min_people",
                  f"must be an integer in 0-3, got {self.min_people!r}")

    @property
    def frames_per_episode(self) -> int:
        """Detector frames one episode gives (at least 1)."""
        return max(1, self.episode_steps // self.frame_every)

    def episodes(self, split: str) -> int:
        """Episodes of a split (0 if its share is 0)."""
        v.one_of(split, SPLITS, "split")
        share = self.split_fractions[SPLITS.index(split)] / sum(self.split_fractions)
        return math.ceil(self.frames * share / self.frames_per_episode) if share > 0 else 0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict."""
        d = asdict(self)
        d["split_fractions"] = list(self.split_fractions)
        d["sweep_mix"] = list(self.sweep_mix)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DatasetConfig:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        d["split_fractions"] = tuple(d["split_fractions"])
        if "sweep_mix" in d:
            d["sweep_mix"] = tuple(d["sweep_mix"])
        return cls(**d)  # a dataset written before sweep_mix / visibility has their defaults


#: The simulator's sources that decide what the camera and the lidar see (bodies, scenery, camera).
FINGERPRINT_SOURCES: tuple[str, ...] = ("people/*.py", "camera.py", "scene.py")


def simulator_fingerprint() -> str:
    """SHA-256 (first 16 hex digits) of :data:`FINGERPRINT_SOURCES` in ``lidar_pitch_env``.

    Saved with the data and the weights: a different fingerprint means the people's bodies and
    motions, the scenery or the camera changed since, and the data should be regenerated.
    """
    root = Path(lidar_pitch_env.__file__).parent
    h = hashlib.sha256()
    for path in sorted(p for pattern in FINGERPRINT_SOURCES for p in root.glob(pattern)):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


# --- scenarios and sweeps -----------------------------------------------------------------------


def _speed(rng: np.random.Generator, motion: str) -> float:
    if motion == "static":
        return 0.0
    lo, hi = SPEED_BANDS_M_S[int(rng.integers(1, len(SPEED_BANDS_M_S)))]
    return float(rng.uniform(lo, hi))


def random_scenario(rng: np.random.Generator, name: str = "dataset", grouped_share: float = 0.4,
                    min_people: int = 0) -> ScenarioConfig:
    """One episode's scene and people, drawn as the module docstring describes; ``grouped_share``
    of the episodes with two or more people put them in one sector, and an episode has at least
    ``min_people`` (the draws are the same whatever the two, so the defaults give the episodes of
    before)."""
    scene = str(rng.choice(SCENES, p=[0.55, 0.35, 0.10]))
    n = max(int(rng.choice(4, p=[0.06, 0.30, 0.32, 0.32])), min_people)
    range_m = (1.5, 8.0) if scene == "lab" else (1.5, 18.0)
    grouped = n >= 2 and rng.random() < grouped_share
    centre_deg = float(rng.uniform(-25.0, 25.0))
    people = []
    for _ in range(n):
        motion = str(rng.choice(("line", "static", "random", "stop_and_go"), p=[0.45, 0.15, 0.20, 0.20]))
        az = (centre_deg - 5.0, centre_deg + 5.0) if grouped else (-35.0, 35.0)
        people.append(
            PersonConfig(
                motion=motion,
                speed_m_s=_speed(rng, motion),
                heading_deg=float(rng.uniform(0.0, 360.0)),
                start_range_m=range_m,
                start_azimuth_deg=az,
                height_range_m=(1.5, 2.0),
                segment_s=float(rng.uniform(1.5, 3.0)),
                go_s=float(rng.uniform(1.5, 3.0)),
                stop_s=float(rng.uniform(1.0, 2.5)),
            )
        )
    return ScenarioConfig(name=name, scene=scene, people=tuple(people), randomize_appearance=True)


def random_sweep(rng: np.random.Generator, limits: SweepLimits) -> np.ndarray:
    """A sweep action: wide (40 %), narrow around the horizon (40 %) or a held pitch (20 %)."""
    mode = rng.choice(3, p=[0.4, 0.4, 0.2])
    if mode == 0:
        lo, hi, speed = rng.uniform(-20.0, -5.0), rng.uniform(8.0, 30.0), rng.uniform(10.0, 60.0)
    elif mode == 1:
        lo, hi, speed = rng.uniform(-12.0, -1.0), rng.uniform(2.0, 14.0), rng.uniform(4.0, 40.0)
    else:
        lo = hi = rng.uniform(-8.0, 15.0)
        speed = 30.0
    return encode_sweep(float(lo), float(hi), float(speed), limits)


# --- one episode --------------------------------------------------------------------------------


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence the process's C-level stdout (PyBullet prints ``argv[0]=`` on every connect)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # pragma: no cover - no file descriptor 1
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def difficult_boxes(distance_m: np.ndarray, boxes: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """VOC-style "difficult" flags: beyond the lidar's reach, tiny, or mostly hidden.

    A box is difficult when its person is farther than :data:`DIFFICULT_DISTANCE_M` (the MTRS
    has no use for it: the lidar cannot see it), when it is shorter than
    :data:`DIFFICULT_MIN_HEIGHT_PX`, or when it covers less than :data:`DIFFICULT_MIN_VISIBLE`
    of the box around the person's projected keypoints (occluded; with ``visibility="full_body"``
    also when the image's edge cuts off more than 70 % of it). A person cut by the frame but
    more visible than that is a positive (VOC "truncated", :func:`truncated_boxes`).
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    height = b[:, 3] - b[:, 1]
    return (
        (np.asarray(distance_m) > DIFFICULT_DISTANCE_M)
        | (height < DIFFICULT_MIN_HEIGHT_PX)
        | (np.asarray(visible) < DIFFICULT_MIN_VISIBLE)
    )


def truncated_boxes(boxes: np.ndarray, width: int, height: int, margin_px: float = TRUNCATED_MARGIN_PX) -> np.ndarray:
    """VOC "truncated": the box touches the image's edge (within ``margin_px``), i.e. the frame cuts the person."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return (b[:, 0] <= margin_px) | (b[:, 1] <= margin_px) | (b[:, 2] >= width - margin_px) \
        | (b[:, 3] >= height - margin_px)


def _expected_area(env: Any, person: int, width: int, height: int, clip: bool = True) -> float:
    """Area (px²) of the box around the person's projected body keypoints, clipped to the image
    (``clip``) or whole (the body as the camera would see it with no frame edge).

    Ground truth from the simulator's state (the keypoints: head top, joints, heels and toes),
    unoccluded by anything; the silhouette's box is a little larger.
    """
    u = env.unwrapped
    points = u.world.people[person].pose(u.time_s).keypoints
    uv, depth = u.world.camera.project_world(points, u.device.pitch_rad)
    if np.any(depth <= 0.05):
        return float(width * height)
    x1, x2 = uv[:, 0].min(), uv[:, 0].max()
    y1, y2 = uv[:, 1].min(), uv[:, 1].max()
    if clip:
        x1, x2 = np.clip([x1, x2], 0, width)
        y1, y2 = np.clip([y1, y2], 0, height)
    return float(max(x2 - x1, 1.0) * max(y2 - y1, 1.0))


def _visible(env: Any, person: int, box: np.ndarray, width: int, height: int, visibility: str = "clipped") -> float:
    """Box area over the keypoint box's area, capped at 1 (``box_visible``; ``visibility`` as in
    :class:`DatasetConfig`)."""
    area = float((box[2] - box[0]) * (box[3] - box[1]))
    return min(1.0, area / _expected_area(env, person, width, height, clip=visibility == "clipped"))


def scan_owners(env: Any) -> np.ndarray:
    """Per beam of ``obs["scan"]`` (the latest complete scan), who the return hit (ground truth).

    A person's index, ``-1`` (scenery), ``-2`` (ground) or ``-3`` (no return); read from the
    env's point cloud (the returns of scan ``k``, fired in ``[kT, kT + 0.75 T]``). For
    diagnostics only (``points_on_person``): a policy never sees it.
    """
    u = env.unwrapped
    lidar = u.lidar
    period, last = lidar.scan_period_s, lidar.fire_offsets_s[-1]
    k = math.floor((u.time_s - last) / period - 1e-9)
    cloud = u.cloud
    owners = np.full(lidar.num_beams, -3, dtype=np.int64)
    if len(cloud) == 0 or k < 0:
        return owners
    times = cloud.time_s
    lo = np.searchsorted(times, k * period - 1e-9)
    hi = np.searchsorted(times, k * period + last + 1e-9, side="right")
    owners[cloud.beam[lo:hi]] = cloud.owner[lo:hi]
    return owners


def _jitter(box: np.ndarray, sigma: float, rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    w, h = box[2] - box[0], box[3] - box[1]
    out = box + rng.normal(0.0, sigma, 4) * np.array([w, h, w, h])
    out[[0, 2]] = np.clip(np.sort(out[[0, 2]]), 0, width)
    out[[1, 3]] = np.clip(np.sort(out[[1, 3]]), 0, height)
    return out


@dataclass
class _SplitBuffers:
    """Arrays of one split as lists, appended episode by episode."""

    det: dict[str, list] = field(default_factory=lambda: {k: [] for k in _DET_KEYS})
    sdsn: dict[str, list] = field(default_factory=lambda: {k: [] for k in _SDSN_KEYS})


_DET_KEYS = (
    "images",
    "frame_episode",
    "frame_step",
    "frame_pitch_rad",
    "frame_scene",
    "frame_sweep_mode",
    "boxes",
    "box_frame",
    "box_person",
    "box_distance_m",
    "box_visible",
)
_SDSN_KEYS = (
    "features",
    "episode",
    "person",
    "step",
    "has_box",
    "box_px",
    "true_box_px",
    "visible",
    "points_kept",
    "points_on_person",
    "distance_m",
    "speed_m_s",
    "pitch_rad",
    "scan_row",
    "sweep_mode",
    "scans",
)


_CASCADE: dict[str, Any] = {}


def _cascade_policy() -> Any:
    """The shipped cascade (one per process: loading the weights is the slow part), reset per episode."""
    if "policy" not in _CASCADE:
        from policies.cascade import CascadePolicy

        _CASCADE["policy"] = CascadePolicy()
    return _CASCADE["policy"]


class _SweepDriver:
    """The head's commands in one episode: random sweeps, one fixed full-range sweep, or the cascade.

    The mode and the fixed sweep's speed come from the episode's second seed
    (``SeedSequence([seed, s, i, 1])``), never from ``rng``, so random-sweep episodes draw
    exactly what they drew before the other modes existed.
    """

    def __init__(self, cfg: DatasetConfig, split_index: int, episode: int, rng: np.random.Generator,
                 limits: SweepLimits) -> None:
        self.cfg, self.rng, self.limits = cfg, rng, limits
        mix = np.asarray(cfg.sweep_mix, dtype=np.float64)
        if mix[1:].sum() == 0:  # random only: no draw at all
            self.mode = 0
        else:
            own = np.random.default_rng(np.random.SeedSequence([cfg.seed, split_index, episode, 1]))
            self.mode = int(own.choice(len(SWEEP_MODES), p=mix / mix.sum()))
            speed = float(own.uniform(*FIXED_SWEEP_SPEEDS_DEG_S))
        if self.mode == 0:
            self._action = random_sweep(rng, limits)
        elif self.mode == 1:
            self._action = encode_sweep(*limits.pitch_range_deg, speed, limits)
        else:
            self.policy = _cascade_policy()
            self.policy.reset()

    def action(self, step: int, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The action of ``step`` (0-based) given the observation before it."""
        if self.mode == 0:
            if step % self.cfg.sweep_every_steps == 0 and step > 0:
                self._action = random_sweep(self.rng, self.limits)
            return self._action
        if self.mode == 1:
            return self._action
        return self.policy.predict(obs, deterministic=True)[0]


def record_episode(cfg: DatasetConfig, split_index: int, episode: int, buf: _SplitBuffers) -> None:
    """Simulate one episode and append its frames and rows to ``buf`` (module docstring)."""
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, split_index, episode]))
    scenario = random_scenario(rng, name=f"{SPLITS[split_index]}-{episode}", grouped_share=cfg.grouped_share,
                               min_people=cfg.min_people)
    env_seed = int(rng.integers(2**31 - 1))
    env_cfg = EnvConfig(episode_s=cfg.episode_steps * EnvConfig().control_period_s + 1.0)
    with quiet_stdout():
        env = gym.make("LidarPitch-v0", scenario=scenario, camera=True, config=env_cfg, disable_env_checker=True)
    try:
        _simulate(env, cfg, scenario, env_seed, rng, episode, buf, split_index)
    finally:
        env.close()


def _simulate(
    env: Any,
    cfg: DatasetConfig,
    scenario: ScenarioConfig,
    env_seed: int,
    rng: np.random.Generator,
    episode: int,
    buf: _SplitBuffers,
    split_index: int = 0,
) -> None:
    obs, info = env.reset(seed=env_seed)
    u = env.unwrapped
    matrix, angles = u.lidar_to_pixel, u.lidar.beam_angles_rad
    height, width = obs["image"].shape[:2]
    codec = ObservationCodec(u.device_config)
    limits = u.config.sweep
    n_people = len(scenario.people)
    offset = int(rng.integers(cfg.frame_every))
    scan_base = len(buf.sdsn["scans"])
    rows: list[list[tuple]] = [[] for _ in range(n_people)]
    driver = _SweepDriver(cfg, split_index, episode, rng, limits)
    for step in range(cfg.episode_steps):
        action = driver.action(step, obs)
        obs, _, _, _, info = env.step(action)
        truth = info["ground_truth"]
        if step % cfg.frame_every == offset:
            _add_frame(buf, env, obs, truth, episode, step + 1, scenario.scene, width, height, cfg.visibility,
                       driver.mode)
        buf.sdsn["scans"].append(obs["scan"].astype(np.float32))
        ranges = codec.scan_ranges_m(obs)
        pitch = codec.scan_pitch_rad(obs)
        owners = scan_owners(env) if n_people else None
        for k, g in enumerate(truth):
            pos, vel = g["position_m"], g["velocity_m_s"]
            row = {
                "features": np.zeros(2 * cfg.num_points + len(SUMMARY_FEATURES), dtype=np.float32),
                "episode": episode,
                "person": k,
                "step": step,
                "has_box": g["bbox_px"] is not None,
                "box_px": np.full(4, np.nan),
                "true_box_px": np.full(4, np.nan),
                "visible": 0.0,
                "points_kept": 0,
                "points_on_person": 0,
                "distance_m": math.hypot(pos[0], pos[1]),
                "speed_m_s": math.hypot(vel[0], vel[1]),
                "pitch_rad": pitch,
                "scan_row": scan_base + step,
                "sweep_mode": driver.mode,
            }
            if g["bbox_px"] is not None:
                true_box = np.asarray(g["bbox_px"], dtype=np.float64)
                box = _jitter(true_box, cfg.box_jitter, rng, width, height)
                kept = box_select(matrix, ranges, angles, box[None], cfg.deflation_px)[0]
                row.update(
                    features=box_step_features(matrix, ranges, angles, pitch, box[None], cfg.deflation_px,
                                               cfg.num_points)[0],
                    box_px=box,
                    true_box_px=true_box,
                    visible=_visible(env, k, true_box, width, height, cfg.visibility),
                    points_kept=len(kept),
                    points_on_person=int((owners[kept] == k).sum()),
                )
            rows[k].append(row)
    for track in rows:
        for row in track:
            for key, value in row.items():
                buf.sdsn[key].append(value)


def _add_frame(
    buf: _SplitBuffers,
    env: Any,
    obs: dict[str, np.ndarray],
    truth: list[dict[str, Any]],
    episode: int,
    step: int,
    scene: str,
    width: int,
    height: int,
    visibility: str = "clipped",
    sweep_mode: int = 0,
) -> None:
    d = buf.det
    frame = len(d["frame_step"])
    d["images"].append(obs["image"].copy())
    d["frame_episode"].append(episode)
    d["frame_step"].append(step)
    d["frame_pitch_rad"].append(ObservationCodec(env.unwrapped.device_config).pitch_now_rad(obs))
    d["frame_scene"].append(SCENES.index(scene))
    d["frame_sweep_mode"].append(sweep_mode)
    for k, g in enumerate(truth):
        if g["bbox_px"] is None:
            continue
        box = np.asarray(g["bbox_px"], dtype=np.float32)
        d["boxes"].append(box)
        d["box_frame"].append(frame)
        d["box_person"].append(k)
        d["box_distance_m"].append(math.hypot(g["position_m"][0], g["position_m"][1]))
        d["box_visible"].append(_visible(env, k, box, width, height, visibility))


# --- writing ------------------------------------------------------------------------------------


def _arrays(buf: _SplitBuffers, cfg: DatasetConfig, n_beams: int, image_hw: tuple[int, int]) -> tuple[dict, dict]:
    d, s = buf.det, buf.sdsn
    h, w = image_hw
    f_dim = 2 * cfg.num_points + len(SUMMARY_FEATURES)
    boxes = np.asarray(d["boxes"], dtype=np.float32).reshape(-1, 4)
    det = {
        "images": np.asarray(d["images"], dtype=np.uint8).reshape(-1, h, w, 3),
        "frame_episode": np.asarray(d["frame_episode"], dtype=np.int32),
        "frame_step": np.asarray(d["frame_step"], dtype=np.int32),
        "frame_pitch_rad": np.asarray(d["frame_pitch_rad"], dtype=np.float32),
        "frame_scene": np.asarray(d["frame_scene"], dtype=np.int8),
        "frame_sweep_mode": np.asarray(d["frame_sweep_mode"], dtype=np.int8),
        "boxes": boxes,
        "box_frame": np.asarray(d["box_frame"], dtype=np.int32),
        "box_person": np.asarray(d["box_person"], dtype=np.int32),
        "box_distance_m": np.asarray(d["box_distance_m"], dtype=np.float32),
        "box_visible": np.asarray(d["box_visible"], dtype=np.float32),
    }
    det["box_difficult"] = difficult_boxes(det["box_distance_m"], boxes, det["box_visible"])
    det["box_truncated"] = truncated_boxes(boxes, w, h)
    sd = {
        "features": np.asarray(s["features"], dtype=np.float32).reshape(-1, f_dim),
        "episode": np.asarray(s["episode"], dtype=np.int32),
        "person": np.asarray(s["person"], dtype=np.int32),
        "step": np.asarray(s["step"], dtype=np.int32),
        "has_box": np.asarray(s["has_box"], dtype=bool),
        "box_px": np.asarray(s["box_px"], dtype=np.float32).reshape(-1, 4),
        "true_box_px": np.asarray(s["true_box_px"], dtype=np.float32).reshape(-1, 4),
        "visible": np.asarray(s["visible"], dtype=np.float32),
        "points_kept": np.asarray(s["points_kept"], dtype=np.int16),
        "points_on_person": np.asarray(s["points_on_person"], dtype=np.int16),
        "distance_m": np.asarray(s["distance_m"], dtype=np.float32),
        "speed_m_s": np.asarray(s["speed_m_s"], dtype=np.float32),
        "pitch_rad": np.asarray(s["pitch_rad"], dtype=np.float32),
        "scan_row": np.asarray(s["scan_row"], dtype=np.int32),
        "sweep_mode": np.asarray(s["sweep_mode"], dtype=np.int8),
        "scans": np.asarray(s["scans"], dtype=np.float32).reshape(-1, n_beams),
    }
    true_box = np.nan_to_num(sd["true_box_px"])
    sd["difficult"] = sd["has_box"] & difficult_boxes(sd["distance_m"], true_box, sd["visible"])
    return det, sd


def _save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez_compressed`` to a temporary sibling, then an atomic rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def _append(buf: _SplitBuffers, part: _SplitBuffers) -> None:
    """Append one episode's buffers, moving its frame and scan indices past those already in ``buf``."""
    frames, scans = len(buf.det["frame_step"]), len(buf.sdsn["scans"])
    for key, values in part.det.items():
        buf.det[key].extend([x + frames for x in values] if key == "box_frame" else values)
    for key, values in part.sdsn.items():
        buf.sdsn[key].extend([x + scans for x in values] if key == "scan_row" else values)


def generate_split(
    cfg: DatasetConfig, split: str, episodes: int | None = None, *, progress: bool = True, workers: int = 1,
    backend: str = "process", address: str | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The arrays of one split (``detector.npz``, ``sdsn.npz``) from its first ``episodes`` episodes.

    :param cfg: the dataset's configuration.
    :param split: ``train``, ``val`` or ``test``.
    :param episodes: how many (default ``cfg.episodes(split)``); fewer gives a prefix.
    :param progress: a tqdm bar over episodes.
    :param workers: processes simulating episodes at once. Every episode draws from its own
        seed and the episodes are put together in order, so the arrays are the same for any
        number of workers, and on either backend.
    :param backend: ``process`` (a pool of ``workers`` processes) or ``ray`` (:mod:`experiments.runner`).
    :param address: Ray only: ``auto`` or ``HOST:PORT`` joins a cluster (default: a local instance).
    """
    v.one_of(split, SPLITS, "split")
    n = cfg.episodes(split) if episodes is None else episodes
    v.require(isinstance(n, int) and n >= 0, "episodes", f"must be an integer >= 0, got {n!r}")
    v.require(isinstance(workers, int) and workers >= 1, "workers", f"must be a positive integer, got {workers!r}")
    buf = _SplitBuffers()
    i_split = SPLITS.index(split)
    jobs = [(cfg, i_split, episode) for episode in range(n)]
    # each worker (a spawned process or a Ray worker) starts its own PyBullet clients
    options = RunnerOptions(backend=backend, address=address, workers=workers, progress=progress,
                            desc=f"{split} episodes")
    outcome = run_tasks(_episode_job, jobs, options, key=lambda job: f"{job[1]}|{job[2]}")
    outcome.check(f"{split} episodes")
    for part in outcome.results:
        _append(buf, part)  # episode by episode, in order, whoever simulated it
    camera = lidar_pitch_env.DeviceConfig().camera
    n_beams = lidar_pitch_env.DeviceConfig().lidar.num_beams
    return _arrays(buf, cfg, n_beams, (camera.height_px, camera.width_px))


def _episode_job(job: tuple[DatasetConfig, int, int]) -> _SplitBuffers:
    """One episode's frames and rows on their own buffers (the unit :func:`generate_split` puts together)."""
    buf = _SplitBuffers()
    record_episode(*job, buf)
    return buf


def _split_counts(det: dict[str, np.ndarray], sd: dict[str, np.ndarray], episodes: int) -> dict[str, int]:
    has_person = np.zeros(len(det["images"]), dtype=bool)
    has_person[det["box_frame"]] = True
    valid = sd["features"][:, -len(SUMMARY_FEATURES)] > 0.5 if len(sd["features"]) else np.zeros(0, bool)
    return {
        "episodes": episodes,
        "frames": len(det["images"]),
        "empty_frames": int((~has_person).sum()),
        "boxes": len(det["boxes"]),
        "difficult_boxes": int(det["box_difficult"].sum()),
        "truncated_boxes": int(det["box_truncated"].sum()),
        "truncated_positive_boxes": int((det["box_truncated"] & ~det["box_difficult"]).sum()),
        "frames_by_sweep_mode": {m: int((det["frame_sweep_mode"] == i).sum()) for i, m in enumerate(SWEEP_MODES)},
        "track_steps": len(sd["features"]),
        "steps_with_box": int(sd["has_box"].sum()),
        "steps_with_points": int(valid.sum()),
        "steps_with_points_on_person": int((sd["points_on_person"] > 0).sum()),
    }


def _camera_meta() -> dict[str, Any]:
    with quiet_stdout():
        env = gym.make("LidarPitch-v0", scenario="empty", camera=True, disable_env_checker=True)
    try:
        u = env.unwrapped
        cam = u.world.camera
        return {
            "camera": {
                "width_px": cam.config.width_px,
                "height_px": cam.config.height_px,
                "horizontal_fov_deg": cam.config.horizontal_fov_deg,
                "intrinsics": cam.intrinsics.tolist(),
                "lidar_to_pixel": u.lidar_to_pixel.tolist(),
            },
            "lidar": {
                "num_beams": int(u.lidar.num_beams),
                "beam_angles_rad": u.lidar.beam_angles_rad.tolist(),
                "range_max_m": u.device_config.lidar.range_max_m,
            },
        }
    finally:
        env.close()


def write_dataset(
    out: str | Path,
    cfg: DatasetConfig,
    splits: Sequence[str] = SPLITS,
    *,
    episodes: dict[str, int] | None = None,
    progress: bool = True,
    command: str | None = None,
    workers: int = 1,
    backend: str = "process",
    address: str | None = None,
) -> Path:
    """Generate the splits and write them under ``out`` (module docstring); returns ``out``.

    :param out: the dataset folder (made if needed; files in it are replaced).
    :param cfg: what to generate.
    :param splits: which splits (all three by default).
    :param episodes: per split, a number of episodes overriding ``cfg.episodes(split)``.
    :param progress: tqdm bars.
    :param command: the command line, recorded in ``meta.json``.
    :param workers: processes simulating episodes at once (:func:`generate_split`; the data
        do not depend on it).
    :param backend: ``process`` or ``ray``; ``address``: the Ray cluster to join (:func:`generate_split`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "meta.json"
    meta: dict[str, Any] = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    if meta.get("config") != cfg.to_dict() or meta.get("format") != FORMAT:
        meta = {"splits": {}}
    meta.update(
        format=FORMAT,
        version=VERSION,
        config=cfg.to_dict(),
        simulator_fingerprint=simulator_fingerprint(),
        scenes=list(SCENES),
        feature_names=[f"angle_{i}_rad" for i in range(cfg.num_points)]
        + [f"range_{i}_m" for i in range(cfg.num_points)]
        + list(SUMMARY_FEATURES),
        speed_bands_m_s=[list(b) for b in SPEED_BANDS_M_S],
        sweep_modes=list(SWEEP_MODES),
        fixed_sweep_speeds_deg_s=list(FIXED_SWEEP_SPEEDS_DEG_S),
        truncated_margin_px=TRUNCATED_MARGIN_PX,
        difficult={
            "distance_m": DIFFICULT_DISTANCE_M,
            "min_height_px": DIFFICULT_MIN_HEIGHT_PX,
            "min_visible": DIFFICULT_MIN_VISIBLE,
        },
        command=command,
        **_camera_meta(),
    )
    for split in splits:
        n = (episodes or {}).get(split, cfg.episodes(split))
        t0 = time.perf_counter()
        det, sd = generate_split(cfg, split, n, progress=progress, workers=workers, backend=backend,
                                 address=address)
        _save_npz(out / split / "detector.npz", det)
        _save_npz(out / split / "sdsn.npz", sd)
        meta["splits"][split] = {**_split_counts(det, sd, n), "seconds": round(time.perf_counter() - t0, 1)}
        _write_json(meta_path, meta)
    return out


# --- reading ------------------------------------------------------------------------------------


def read_meta(root: str | Path) -> dict[str, Any]:
    """``meta.json`` of a dataset folder; ``ValueError`` if it is not one of ours."""
    path = Path(root) / "meta.json"
    v.require(path.exists(), "root", f"{root} holds no meta.json (generate it with `python train.py dataset`)")
    meta = json.loads(path.read_text())
    v.require(meta.get("format") == FORMAT, "root", f"{path} is not a {FORMAT} file")
    v.require(meta.get("version") == VERSION, "root", f"{path}: version {meta.get('version')!r}, expected {VERSION}")
    return meta


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    v.require(path.exists(), "split", f"{path} does not exist")
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@dataclass(frozen=True)
class DetectorSplit:
    """One split's detector frames (``detector.npz`` as arrays and per-frame box lists).

    :param images: ``uint8 (N, H, W, 3)``.
    :param boxes: per frame, ``float32 (n_i, 4)`` image-pixel corner boxes.
    :param difficult: per frame, ``bool (n_i,)``.
    :param arrays: every array of the file, as stored.
    """

    images: np.ndarray
    boxes: list[np.ndarray]
    difficult: list[np.ndarray]
    arrays: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.images)


def load_detector_split(root: str | Path, split: str) -> DetectorSplit:
    """Read ``root/split/detector.npz`` (no pickle)."""
    v.one_of(split, SPLITS, "split")
    a = _load_npz(Path(root) / split / "detector.npz")
    n = len(a["images"])
    order = np.argsort(a["box_frame"], kind="stable")
    cuts = np.searchsorted(a["box_frame"][order], np.arange(n + 1))
    boxes = [a["boxes"][order[cuts[i] : cuts[i + 1]]] for i in range(n)]
    difficult = [a["box_difficult"][order[cuts[i] : cuts[i + 1]]] for i in range(n)]
    return DetectorSplit(images=a["images"], boxes=boxes, difficult=difficult, arrays=a)


def load_sdsn_split(root: str | Path, split: str) -> dict[str, np.ndarray]:
    """Read ``root/split/sdsn.npz`` (no pickle) as a dict of arrays."""
    v.one_of(split, SPLITS, "split")
    return _load_npz(Path(root) / split / "sdsn.npz")


def sdsn_windows(rows: dict[str, np.ndarray], steps: int, min_valid_steps: int = 3) -> np.ndarray:
    """The ACL windows of a split: ``int64 (S, t)`` row indices, oldest first, ``-1`` padding.

    A window ends at every row whose box kept scan points (``valid``) and is not difficult
    (:func:`difficult_boxes`: a detector is not expected to find it), and holds the ``t`` steps
    of the same track up to it (rows before the track's start are ``-1``); it is kept when at
    least ``min_valid_steps`` of its steps are valid (the speed net needs a trajectory).

    :param rows: :func:`load_sdsn_split`'s arrays.
    :param steps: ``t``, the ACL length.
    :param min_valid_steps: valid steps a window needs.
    """
    v.require(isinstance(steps, int) and steps >= 1, "steps", "must be a positive integer")
    feats = rows["features"]
    valid = feats[:, -len(SUMMARY_FEATURES)] > 0.5 if len(feats) else np.zeros(0, dtype=bool)
    ends = np.flatnonzero(valid & ~rows["difficult"]) if "difficult" in rows else np.flatnonzero(valid)
    idx = ends[:, None] + np.arange(-steps + 1, 1)[None, :]
    ok = idx >= 0
    safe = np.clip(idx, 0, max(len(feats) - 1, 0))
    same = (
        ok
        & (rows["episode"][safe] == rows["episode"][ends][:, None])
        & (rows["person"][safe] == rows["person"][ends][:, None])
    )
    idx = np.where(same, idx, -1)
    counts = (valid[np.clip(idx, 0, None)] & (idx >= 0)).sum(axis=1)
    return idx[counts >= min_valid_steps].astype(np.int64)


def window_sequences(rows: dict[str, np.ndarray], idx: np.ndarray, config: SdsnConfig) -> np.ndarray:
    """``float32 (S, t, F)`` feature sequences of :func:`sdsn_windows` ``idx`` as ``config`` wants them.

    Padding rows are zeros (``valid = 0``); with ``config.box_features`` each step's box
    (``box_px``) is appended (:func:`~policies.perception.sdsn.with_box_features`).
    """
    feats = rows["features"]
    v.require(feats.shape[1] == 2 * config.num_points + len(SUMMARY_FEATURES), "config",
              f"num_points={config.num_points} does not match the data's features ({feats.shape[1]} columns)")
    safe = np.clip(idx, 0, None)
    seq = np.where((idx >= 0)[..., None], feats[safe], 0.0).astype(np.float32)
    boxes = np.where((idx >= 0)[..., None], rows["box_px"][safe], np.nan)  # padding: no box
    return with_box_features(seq, boxes, config)


def sdsn_dataset(rows: dict[str, np.ndarray], config: SdsnConfig, min_valid_steps: int = 3) -> SdsnDataset:
    """Feature sequences and classes for the SDSN from a split's rows.

    Sequences are the :func:`sdsn_windows` of ``config.sequence_steps`` steps
    (:func:`window_sequences`); the distance class is the newest step's true distance, the speed
    class the true speed averaged over the window's steps (``config``'s class edges).
    """
    idx = sdsn_windows(rows, config.sequence_steps, min_valid_steps)
    seq = window_sequences(rows, idx, config).reshape(len(idx), config.sequence_steps, config.feature_dim)
    dist, mean_speed = window_targets(rows, idx)
    return SdsnDataset(
        sequences=torch.from_numpy(seq),
        distance_class=torch.from_numpy(config.distance_classes.classes_of(dist)),
        speed_class=torch.from_numpy(config.speed_classes.classes_of(mean_speed)),
    )


def window_targets(rows: dict[str, np.ndarray], idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True distance at the newest step and true speed averaged over the window's steps."""
    speed = np.where(idx >= 0, rows["speed_m_s"][np.clip(idx, 0, None)], 0.0)
    mean_speed = speed.sum(axis=1) / np.maximum((idx >= 0).sum(axis=1), 1)
    dist = rows["distance_m"][idx[:, -1]] if len(idx) else np.zeros(0, dtype=np.float32)
    return dist, mean_speed


# --- command line -------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``python train.py dataset``."""
    d = DatasetConfig()
    parser.add_argument("--out", type=Path, default=Path("data/perception"), help="dataset folder")
    parser.add_argument("--seed", type=int, default=d.seed, help="root seed of all episodes")
    parser.add_argument("--frames", type=int, default=d.frames, help="detector frames over all splits")
    parser.add_argument("--split", type=float, nargs=3, default=list(d.split_fractions), metavar=("TRAIN", "VAL", "TEST"),
                        help="shares of the splits")
    parser.add_argument("--episode-steps", type=int, default=d.episode_steps, help="steps (0.05 s) per episode")
    parser.add_argument("--frame-every", type=int, default=d.frame_every, help="a detector frame every N steps")
    parser.add_argument("--sweep-every", type=int, default=d.sweep_every_steps, help="a new sweep every N steps")
    parser.add_argument("--deflation-px", type=float, default=d.deflation_px, help="u_d of the box-selected layer")
    parser.add_argument("--num-points", type=int, default=d.num_points, help="K points per step feature")
    parser.add_argument("--box-jitter", type=float, default=d.box_jitter, help="SDSN box jitter (fraction of size)")
    parser.add_argument("--sweep-mix", type=float, nargs=3, default=list(d.sweep_mix), metavar=("RANDOM", "FIXED", "CASCADE"),
                        help="shares of episodes swept at random, by one fixed full-range sweep (5-60 deg/s), "
                             "or by the shipped cascade")
    parser.add_argument("--visibility", choices=VISIBILITY, default=d.visibility,
                        help="box_visible against the body's box clipped to the image, or whole (full_body: "
                             "a person mostly outside the frame is 'difficult')")
    parser.add_argument("--grouped-share", type=float, default=d.grouped_share,
                        help="share of the episodes with 2+ people that put them in one sector (occluding)")
    parser.add_argument("--min-people", type=int, default=d.min_people, help="at least this many people an episode (0-3)")
    parser.add_argument("--splits", nargs="+", default=list(SPLITS), choices=SPLITS, help="which splits to write")
    parser.add_argument("--workers", type=int, default=1,
                        help="processes simulating episodes at once (the data are the same for any number)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    from experiments.runner import add_arguments as add_runner_arguments

    add_runner_arguments(parser, resume=False)


def run(args: argparse.Namespace) -> Path:
    """``python train.py dataset``: generate and write the dataset."""
    torch.set_num_threads(2)
    cfg = DatasetConfig(
        seed=args.seed,
        frames=args.frames,
        split_fractions=tuple(args.split),
        episode_steps=args.episode_steps,
        frame_every=args.frame_every,
        sweep_every_steps=args.sweep_every,
        deflation_px=args.deflation_px,
        num_points=args.num_points,
        box_jitter=args.box_jitter,
        sweep_mix=tuple(args.sweep_mix),
        visibility=args.visibility,
        grouped_share=args.grouped_share,
        min_people=args.min_people,
    )
    print(
        "episodes: " + ", ".join(f"{s} {cfg.episodes(s)}" for s in args.splits)
        + f" ({cfg.frames_per_episode} frames, {cfg.episode_steps} steps each)",
        flush=True,
    )
    t0 = time.perf_counter()
    out = write_dataset(args.out, cfg, args.splits, progress=not args.no_progress, command=" ".join(sys.argv),
                        workers=args.workers, backend=args.backend, address=args.address)
    meta = read_meta(out)
    for split in args.splits:
        print(f"{split}: {meta['splits'][split]}")
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s")
    return out
