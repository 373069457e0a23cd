"""Perception as an observation: the cascade's MTRS (or the ground truth) as a fixed-size feature vector.

A learned planner that is to be compared with the cascade must see what the cascade sees. The
extractors here turn each step's observation into the same three arrays:

* ``targets``: ``K`` rows of :data:`TARGET_FIELDS` (flattened, ``float32 (K·F,)``), one per
  tracked target, nearest first (by the expected distance of its class probabilities):
  its box in the image (corners / image size), its bearing (from the box's centre column,
  / half the camera's field), the SDSN's distance and speed class probabilities, whether it
  has been classified, its track age and staleness, and a fixed-size summary of the scan
  points its box selects (:data:`SCAN_FIELDS`, the SDSN's step summary, scaled);
* ``mask``: ``float32 (K,)``, 1 where a row holds a target;
* ``head``: :data:`HEAD_FIELDS`, the encoder angle, the scan's mid-time pitch, and the last
  commanded sweep (the action, in the action's own ``[-1, 1]`` units); with ``pass_state=True``
  also :data:`PASS_FIELDS`, the pass of the measured pitch in progress (its direction and the
  angle it began at, from the encoder's 1 ms samples by :class:`~policies.lmcs.PassTracker`):
  what the partial-pass rule (``cascade-pass``, docs/models.md §3.6) decides on.

Every value is scaled into ``[-1, 1]``; absent rows are zeros.

:class:`MtrsFeatures` runs the cascade's own perception (detector, box selection, SDSN
and its tracks: a :class:`~policies.cascade.CascadePolicy` with the shipped weights) on the
camera observation. :class:`OracleFeatures` builds the same rows from
``info["ground_truth"]``: each person in reach inside the camera's horizontal field, its box
projected from its position and height, its true classes; with a :class:`MtrsNoise` (measured
by ``python -m experiments.mtrs_noise``) it misses detections, jitters boxes and draws the
classes from the MTRS's measured confusion matrices, with the SDSN's mean probability vector
for each (true, predicted) pair, so that an agent trained on it meets on the real features
the errors it was trained on.

:class:`PerceptionFeatures` is the Gymnasium wrapper (training); the ``sb3-mtrs`` and
``sb3-oracle`` policies (:mod:`policies.feature_agent`) call the same extractors.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from lidar_pitch_device import validate as v
from lidar_pitch_device.calibration import HEAD_TO_CV, beam_angles_rad, camera_intrinsics, lidar_to_pixel
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.observation import ObservationCodec
from policies.perception.sdsn import DEFAULT_DISTANCE_EDGES_M, DEFAULT_SPEED_EDGES_M_S, SUMMARY_FEATURES, ClassEdges

#: Targets kept (multi-target has three people).
MAX_TARGETS = 3
DISTANCE_EDGES = ClassEdges(DEFAULT_DISTANCE_EDGES_M)
SPEED_EDGES = ClassEdges(DEFAULT_SPEED_EDGES_M_S)
#: The SDSN step summary without its last entry (the pitch: in ``head``).
SCAN_FIELDS: tuple[str, ...] = tuple(f"scan_{n}" for n in SUMMARY_FEATURES[:-1])
TARGET_FIELDS: tuple[str, ...] = (
    "present", "box_u1", "box_v1", "box_u2", "box_v2", "bearing",
    *(f"distance_p{k}" for k in range(DISTANCE_EDGES.num_classes)),
    *(f"speed_p{k}" for k in range(SPEED_EDGES.num_classes)),
    "classified", "age", "staleness", *SCAN_FIELDS,
)
HEAD_FIELDS: tuple[str, ...] = ("encoder", "scan_pitch", "command_low", "command_high", "command_speed")
#: The head's pass in progress (``pass_state=True``): direction (-1, 0, +1) and start angle / (pi/2).
PASS_FIELDS: tuple[str, ...] = ("pass_direction", "pass_start")
FEATURE_KINDS = ("mtrs", "oracle")
AGE_SCALE_S = 4.0  # track age / this, clipped at 1
DEFAULT_NOISE = Path(__file__).resolve().parent.parent / "models" / "mtrs_noise.json"
# scales of the scan summary (valid, log1p n, range min/median/max/std, angle min/max/median, x, y)
_SCAN_SCALE = np.array([1.0, math.log1p(541.0), 20.0, 20.0, 20.0, 2.0, 0.75 * math.pi, 0.75 * math.pi,
                        0.75 * math.pi, 20.0, 20.0])
_D_CENTRES = np.array([np.mean(DISTANCE_EDGES.bounds(k)) for k in range(DISTANCE_EDGES.num_classes)])


def head_fields(pass_state: bool = False) -> tuple[str, ...]:
    """The ``head`` array's fields: :data:`HEAD_FIELDS`, then :data:`PASS_FIELDS` with ``pass_state``."""
    return HEAD_FIELDS + (PASS_FIELDS if pass_state else ())


def feature_space(pass_state: bool = False) -> gym.spaces.Dict:
    """The observation space every extractor fills."""
    box = gym.spaces.Box
    return gym.spaces.Dict({
        "targets": box(-1.0, 1.0, (MAX_TARGETS * len(TARGET_FIELDS),), np.float32),
        "mask": box(0.0, 1.0, (MAX_TARGETS,), np.float32),
        "head": box(-1.0, 1.0, (len(head_fields(pass_state)),), np.float32),
    })


def layout(pass_state: bool = False) -> dict[str, Any]:
    """The feature layout as JSON (saved with a trained agent; a mismatch is refused at load)."""
    return {"max_targets": MAX_TARGETS, "target_fields": list(TARGET_FIELDS),
            "head_fields": list(head_fields(pass_state))}


def pass_state_of(saved_layout: Any) -> bool | None:
    """Which layout a saved agent was trained on: ``False`` / ``True`` (with :data:`PASS_FIELDS`),
    ``None`` for neither."""
    for flag in (False, True):
        if saved_layout == layout(flag):
            return flag
    return None


@dataclass
class TargetView:
    """One tracked target as an extractor sees it (pixels, probabilities, seconds, the step's summary)."""

    box_px: np.ndarray
    distance_prob: np.ndarray | None
    speed_prob: np.ndarray | None
    age_s: float
    stale_s: float
    step_features: np.ndarray | None  # the SDSN step row of this step's box (None: no box this step)


class FeatureExtractor:
    """The shared part: rows from :class:`TargetView` s, the head's state, packing and ordering.

    :param device: the scanner (camera size and field, lidar, head), default :class:`DeviceConfig`.
    :param pass_state: add :data:`PASS_FIELDS` to ``head`` (the pass in progress).
    """

    kind = "base"
    requires_camera = False
    uses_ground_truth = False

    def __init__(self, device: DeviceConfig | None = None, dt_s: float = 0.05, memory_s: float = 1.0,
                 pass_state: bool = False) -> None:
        from policies.lmcs import PassTracker

        self.device = device or DeviceConfig()
        self.pass_state = bool(pass_state)
        self._pass = PassTracker()
        self.dt_s = float(dt_s)
        self.memory_s = float(memory_s)
        cam = self.device.camera
        self._size = (cam.width_px, cam.height_px)
        self._half_fov = math.radians(cam.horizontal_fov_deg) / 2.0
        self._focal = (cam.width_px / 2.0) / math.tan(self._half_fov)
        self.observation_space = feature_space(self.pass_state)
        self.codec = ObservationCodec(self.device)

    def reset(self, seed: int | None = None) -> None:
        """Forget the episode (``seed``: of the extractor's own noise, where it has some)."""
        self._pass.reset()

    def observe_info(self, info: dict[str, Any]) -> None:
        """The oracle reads ``info["ground_truth"]`` here; the MTRS ignores it."""

    def weight_files(self) -> list[Path]:
        """The files the features depend on (weights, measured noise); see ``Policy.weight_files``."""
        return []

    def settings(self) -> dict[str, Any]:
        """The options the features depend on besides those files; see ``Policy.settings``."""
        return {}

    def targets(self, observation: dict[str, np.ndarray]) -> list[TargetView]:
        raise NotImplementedError

    def row(self, t: TargetView) -> np.ndarray:
        """One target's :data:`TARGET_FIELDS` row, scaled into ``[-1, 1]``."""
        w, h = self._size
        b = np.asarray(t.box_px, dtype=np.float64)
        u_mid = 0.5 * (b[0] + b[2])
        bearing = math.atan((w / 2.0 - u_mid) / self._focal) / self._half_fov  # left positive, as y
        nd, ns = DISTANCE_EDGES.num_classes, SPEED_EDGES.num_classes
        dp = np.zeros(nd) if t.distance_prob is None else np.asarray(t.distance_prob, dtype=np.float64)
        sp = np.zeros(ns) if t.speed_prob is None else np.asarray(t.speed_prob, dtype=np.float64)
        scan = np.zeros(len(SCAN_FIELDS))
        if t.step_features is not None:
            k = _summary_start()
            scan = np.asarray(t.step_features[k:k + len(SCAN_FIELDS)], dtype=np.float64) / _SCAN_SCALE
        out = np.concatenate([[1.0, b[0] / w, b[1] / h, b[2] / w, b[3] / h, bearing], dp, sp,
                              [float(t.distance_prob is not None), min(t.age_s / AGE_SCALE_S, 1.0),
                               min(t.stale_s / max(self.memory_s, 1e-9), 1.0)], scan])
        return np.clip(out, -1.0, 1.0).astype(np.float32)

    def head(self, observation: dict[str, np.ndarray], last_action: np.ndarray | None) -> np.ndarray:
        a = np.zeros(3) if last_action is None else np.clip(np.asarray(last_action, dtype=np.float64).reshape(-1), -1, 1)
        p = np.asarray(observation["pitch"], dtype=np.float64)
        parts = [p[:2], a[:3]]
        if self.pass_state:
            self._pass.update(self.codec.encoder_rad(observation))
            start = self._pass.start_rad
            parts.append([float(self._pass.direction), 0.0 if start is None else start / (math.pi / 2.0)])
        return np.clip(np.concatenate(parts), -1.0, 1.0).astype(np.float32)

    @staticmethod
    def _order_key(t: TargetView) -> tuple[float, float]:
        area = float((t.box_px[2] - t.box_px[0]) * (t.box_px[3] - t.box_px[1]))
        if t.distance_prob is None or not np.sum(t.distance_prob) > 0:
            return (math.inf, -area)
        p = np.asarray(t.distance_prob, dtype=np.float64)
        return (float(p @ _D_CENTRES / p.sum()), -area)

    def features(self, observation: dict[str, np.ndarray], last_action: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The step's ``{"targets", "mask", "head"}``; ``last_action``: the sweep action that was just run.

        Call it once per step, in order: with ``pass_state`` it follows the encoder's samples."""
        views = sorted(self.targets(observation), key=self._order_key)[:MAX_TARGETS]
        f = len(TARGET_FIELDS)
        targets = np.zeros((MAX_TARGETS, f), dtype=np.float32)
        mask = np.zeros(MAX_TARGETS, dtype=np.float32)
        for i, t in enumerate(views):
            targets[i] = self.row(t)
            mask[i] = 1.0
        return {"targets": targets.reshape(-1), "mask": mask, "head": self.head(observation, last_action)}


def _summary_start() -> int:
    """Where the summary starts in an SDSN step row: after the ``2K`` points (box features may follow)."""
    return 2 * _num_points()


_NUM_POINTS: list[int] = []


def _num_points() -> int:
    if not _NUM_POINTS:
        from policies.perception import load_sdsn

        _NUM_POINTS.append(int(load_sdsn().config.num_points))
    return _NUM_POINTS[0]


class MtrsFeatures(FeatureExtractor):
    """The cascade's MTRS (YOLOv3-tiny, box selection, SDSN and its tracks) as features.

    It runs a :class:`~policies.cascade.CascadePolicy` (shipped weights unless ``cascade`` is
    given) on each observation and reads its live tracks; the cascade's own plan is not used.
    Needs the camera (``obs["image"]``, ``obs["image_age_s"]``).
    """

    kind = "mtrs"
    requires_camera = True

    def __init__(self, cascade: Any = None, device: DeviceConfig | None = None, **kwargs: Any) -> None:
        from policies.cascade import CascadePolicy

        self.cascade = cascade if cascade is not None else CascadePolicy(device=device)
        super().__init__(device=self.cascade.device, dt_s=self.cascade.dt_s, memory_s=self.cascade.config.memory_s,
                         **kwargs)
        self.camera_frame_rate_hz = self.cascade.camera_frame_rate_hz
        self.reset()

    def weight_files(self) -> list[Path]:
        return self.cascade.weight_files()

    def settings(self) -> dict[str, Any]:
        """The cascade's settings (its detector's decoding included): see ``Policy.settings``."""
        return self.cascade.settings()

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.cascade.reset()
        self._steps = 0
        self._born: dict[int, tuple[Any, float]] = {}

    def targets(self, observation: dict[str, np.ndarray]) -> list[TargetView]:
        v.require("image" in observation, "observation", "the MTRS features need the camera (camera=True)")
        now = self._steps * self.dt_s
        self.cascade.act(observation)  # detect, select, classify (its plan is not used)
        self._steps += 1
        tracks = self.cascade.tracks
        born = {}
        views = []
        for tr in tracks:
            old = self._born.get(id(tr))
            birth = old[1] if old is not None and old[0] is tr else now
            born[id(tr)] = (tr, birth)
            seen = abs(tr.last_seen_s - now) < 1e-9
            views.append(TargetView(np.asarray(tr.box, dtype=np.float64), tr.distance_prob, tr.speed_prob,
                                    now - birth, now - tr.last_seen_s, tr.acl.sequence()[-1] if seen else None))
        self._born = born
        return views


@dataclass
class MtrsNoise:
    """The MTRS's measured errors (``models/mtrs_noise.json``, ``python -m experiments.mtrs_noise``).

    :param detection_rate: share of steps on which a person in view with a visible box is a
        live track seen that step.
    :param box_bias_px: mean of (detected box - projected true box), per corner coordinate.
    :param box_std_px: standard deviation of that error.
    :param distance_confusion: counts, rows the true class, columns the predicted class.
    :param speed_confusion: the same for speed.
    :param distance_mean_prob: ``[true][pred]`` the SDSN's mean probability vector in that cell.
    :param speed_mean_prob: the same for speed.
    """

    detection_rate: float
    box_bias_px: list[float]
    box_std_px: list[float]
    distance_confusion: list[list[float]]
    speed_confusion: list[list[float]]
    distance_mean_prob: list[list[list[float]]]
    speed_mean_prob: list[list[list[float]]]

    @classmethod
    def load(cls, path: str | Path | None = None) -> MtrsNoise:
        p = Path(path) if path else DEFAULT_NOISE
        v.require(p.is_file(), "feature_noise", f"{p} does not exist (measure it: python -m experiments.mtrs_noise)")
        data = json.loads(p.read_text())
        names = cls.__dataclass_fields__
        missing = [n for n in names if n not in data]
        v.require(not missing, "feature_noise", f"{p} lacks {missing}")
        noise = cls(**{n: data[n] for n in names})
        noise.source_path = p  # the file it came from (FeatureExtractor.weight_files)
        return noise

    def rows(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """(row-normalised confusion P(pred | true), mean probabilities) of ``distance`` or ``speed``;
        a true class never seen is predicted right with a one-hot."""
        conf = np.asarray(getattr(self, f"{which}_confusion"), dtype=np.float64)
        probs = np.asarray(getattr(self, f"{which}_mean_prob"), dtype=np.float64)
        n = conf.shape[0]
        for k in range(n):
            if conf[k].sum() <= 0:
                conf[k, k] = 1.0
            for j in range(n):
                if probs[k, j].sum() <= 0:
                    probs[k, j] = np.eye(n)[j]
        return conf / conf.sum(axis=1, keepdims=True), probs


@dataclass
class _OracleTrack:
    birth_s: float
    last_seen_s: float
    box: np.ndarray
    had_points: bool = False
    pred: tuple[int, int] | None = None


class OracleFeatures(FeatureExtractor):
    """The same features from ``info["ground_truth"]`` (an oracle: its policies are named ``*-oracle``).

    A person is a target while within the lidar's range and inside the camera's horizontal
    field, its box projected from its position and height (a 0.5 x 0.3 m column from the
    ground to its height) at the encoder's pitch, and on the image. Tracks live ``memory_s``
    after they are last seen, as the cascade's do; a target counts as classified once its box
    has selected scan points, as the SDSN's tracks are.

    :param noise: draw the MTRS's errors (:class:`MtrsNoise`), or ``None`` for the truth.
    :param seed: of the noise.
    :param camera_frame_rate_hz: detections (and class draws) are renewed at this rate.
    """

    kind = "oracle"
    uses_ground_truth = True

    def __init__(self, noise: MtrsNoise | None = None, seed: int | None = None, device: DeviceConfig | None = None,
                 camera_frame_rate_hz: float = 10.0, **kwargs: Any) -> None:
        from policies.perception import load_sdsn

        super().__init__(device=device, **kwargs)
        self.noise = noise
        self._intrinsics, _ = camera_intrinsics(self.device.camera)
        self._matrix = lidar_to_pixel(self.device.camera, self.device.head)
        self._angles = beam_angles_rad(self.device.lidar)
        self._sdsn = load_sdsn()
        self._frame_every = max(1, int(round(1.0 / (camera_frame_rate_hz * self.dt_s))))
        if noise is not None:
            self._d_conf, self._d_prob = noise.rows("distance")
            self._s_conf, self._s_prob = noise.rows("speed")
        self._rng = np.random.default_rng(seed)
        self._truth: list[dict[str, Any]] = []
        self.reset()

    def weight_files(self) -> list[Path]:
        noise = getattr(self.noise, "source_path", None)
        return [p for p in (getattr(self._sdsn, "source_path", None), noise) if p]

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        super().reset(seed)
        self._steps = 0
        self._tracks: dict[int, _OracleTrack] = {}
        self._seen_now: dict[int, bool] = {}
        self._truth = []

    def observe_info(self, info: dict[str, Any]) -> None:
        self._truth = list(info.get("ground_truth", []))

    def project_world(self, points: np.ndarray, pitch_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(K, 2)`` and depths ``(K,)`` of world points seen by the head camera at a pitch
        (the camera rides the head: its mounting offsets turn with the pitch about the pivot)."""
        head = self.device.head
        c, s = math.cos(pitch_rad), math.sin(pitch_rad)
        fwd, up = np.array([c, 0.0, s]), np.array([-s, 0.0, c])
        ox, oy, oz = head.camera_offset_m
        eye = np.array([0.0, oy, head.pivot_height_m]) + ox * fwd + oz * up
        rot = np.stack([fwd, np.cross(up, fwd), up])  # world -> head axes (x forward, y left, z up)
        cam = (np.asarray(points, dtype=np.float64) - eye) @ rot.T @ HEAD_TO_CV.T
        uvw = cam @ self._intrinsics.T
        return uvw[:, :2] / uvw[:, 2:3], cam[:, 2]

    def project_box(self, position_m: np.ndarray, height_m: float, pitch_rad: float) -> np.ndarray | None:
        """The person's box (pixels) at a pitch, clipped to the image; ``None`` when off it."""
        x, y = float(position_m[0]), float(position_m[1])
        d = math.hypot(x, y)
        if d < 1e-6:
            return None
        radial = np.array([x, y]) / d
        lateral = np.array([-radial[1], radial[0]])
        pts = []
        for a in (-0.25, 0.25):
            for r in (-0.15, 0.15):
                for z in (0.0, float(height_m)):
                    xy = np.array([x, y]) + a * lateral + r * radial
                    pts.append([xy[0], xy[1], z])
        uv, depth = self.project_world(np.asarray(pts), pitch_rad)
        if np.any(depth <= 0.05):
            return None
        w, h = self._size
        box = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
        box = np.clip(box, [0, 0, 0, 0], [w, h, w, h])
        if box[2] - box[0] < 2.0 or box[3] - box[1] < 2.0:
            return None
        return box

    def _classes(self, position: np.ndarray, velocity: np.ndarray) -> tuple[int, int]:
        return (DISTANCE_EDGES.class_of(math.hypot(float(position[0]), float(position[1]))),
                SPEED_EDGES.class_of(float(np.linalg.norm(np.asarray(velocity)[:2]))))

    def targets(self, observation: dict[str, np.ndarray]) -> list[TargetView]:
        now = self._steps * self.dt_s
        frame = self._steps % self._frame_every == 0
        self._steps += 1
        lidar = self.device.lidar
        pitch = self.codec.pitch_now_rad(observation)
        scan_pitch = self.codec.scan_pitch_rad(observation)
        ranges = self.codec.scan_ranges_m(observation)
        views = []
        for k, person in enumerate(self._truth):
            pos = np.asarray(person["position_m"], dtype=np.float64)
            d = math.hypot(pos[0], pos[1])
            in_view = lidar.range_min_m <= d <= lidar.range_max_m and abs(math.atan2(pos[1], pos[0])) <= self._half_fov
            box = self.project_box(pos, float(person["height_m"]), pitch) if in_view else None
            if frame:  # detections are renewed with each camera frame, held in between
                detected = box is not None
                if detected and self.noise is not None:
                    detected = bool(self._rng.random() < self.noise.detection_rate)
                    box = box + np.asarray(self.noise.box_bias_px) + self._rng.normal(0, 1, 4) * np.asarray(
                        self.noise.box_std_px)
                    box = np.clip(np.sort(box.reshape(2, 2), axis=0).reshape(-1),
                                  0, [self._size[0], self._size[1]] * 2)
                self._seen_now[k] = detected
            seen = bool(self._seen_now.get(k, False)) and box is not None
            tr = self._tracks.get(k)
            if seen:
                if tr is None:
                    tr = self._tracks[k] = _OracleTrack(now, now, box)
                tr.box, tr.last_seen_s = np.asarray(box, dtype=np.float64), now
            if tr is None:
                continue
            if now - tr.last_seen_s > self.memory_s:
                del self._tracks[k]
                continue
            step = None
            if seen:
                step = self._sdsn.step_features(self._matrix, ranges, self._angles, scan_pitch, tr.box[None])[0]
                tr.had_points = tr.had_points or bool(step[_summary_start()] > 0.5)
            dp = sp = None
            if tr.had_points:
                dc, sc = self._classes(pos, person["velocity_m_s"])
                if self.noise is None:
                    dp, sp = np.eye(DISTANCE_EDGES.num_classes)[dc], np.eye(SPEED_EDGES.num_classes)[sc]
                else:
                    if frame or tr.pred is None:
                        tr.pred = (int(self._rng.choice(len(self._d_conf), p=self._d_conf[dc])),
                                   int(self._rng.choice(len(self._s_conf), p=self._s_conf[sc])))
                    dp, sp = self._d_prob[dc, tr.pred[0]], self._s_prob[sc, tr.pred[1]]
            views.append(TargetView(tr.box, dp, sp, now - tr.birth_s, now - tr.last_seen_s, step))
        return views


def make_extractor(kind: str, noise: str | MtrsNoise | None = None, seed: int | None = None,
                   **kwargs: Any) -> FeatureExtractor:
    """``"mtrs"`` or ``"oracle"``; ``noise`` (oracle only): ``None``/``"none"``, ``"measured"``
    (``models/mtrs_noise.json``), a path, or a :class:`MtrsNoise`."""
    v.one_of(kind, FEATURE_KINDS, "features")
    if kind == "mtrs":
        v.require(noise in (None, "none"), "feature_noise", "the MTRS features carry their own errors")
        return MtrsFeatures(**kwargs)
    if isinstance(noise, str):
        noise = None if noise == "none" else MtrsNoise.load(None if noise == "measured" else noise)
    return OracleFeatures(noise=noise, seed=seed, **kwargs)


class PerceptionFeatures(gym.Wrapper):
    """The env with a :class:`FeatureExtractor`'s features as its observation (training's wrapper).

    The extractor sees each step's raw observation, ``info`` (the oracle's ground truth) and the
    action just run, exactly as the ``sb3-mtrs`` / ``sb3-oracle`` policies feed it.
    """

    def __init__(self, env: gym.Env, extractor: FeatureExtractor) -> None:
        super().__init__(env)
        self.extractor = extractor
        self.observation_space = extractor.observation_space
        self._last = np.zeros(3, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.extractor.reset(seed)
        self._last = np.zeros(3, dtype=np.float32)
        self.extractor.observe_info(info)
        return self.extractor.features(obs, self._last), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._last = np.clip(np.asarray(action, dtype=np.float32).reshape(-1), -1.0, 1.0)
        self.extractor.observe_info(info)
        return self.extractor.features(obs, self._last), reward, terminated, truncated, info


__all__ = ["FEATURE_KINDS", "HEAD_FIELDS", "MAX_TARGETS", "PASS_FIELDS", "TARGET_FIELDS", "FeatureExtractor",
           "MtrsFeatures", "MtrsNoise", "OracleFeatures", "PerceptionFeatures", "feature_space", "head_fields", "layout",
           "make_extractor", "pass_state_of"]
