"""The paper's whole strategy as one policy: MTRS perception, then the LMCS models, then the MCU.

Each step (paper Fig. 3):

1. **detect**: YOLOv3-tiny finds people in the camera image;
2. **select**: the scan points inside each box, through the lidar-to-pixel matrix ``M`` and the
   pixel deflation factor ``u_d`` (Eqs. 5-6), become one step of features per target; boxes are
   associated with tracks across steps (IoU), each track keeping its ACL window;
3. **classify**: the SDSN gives each target's distance class (FC net) and speed class
   (bidirectional LSTM over the ACL window); with several targets the policy acts on the
   minimum distance class and the maximum speed class;
4. **plan**: the bionic range model (Eq. 8) picks the range from the distance class's lower
   bound, the minimum matching speed model the pitch speed from the speed class's upper bound;
   with nobody in view, a full search sweep;
5. **move**: with ``action_type="sweep"`` the command goes to the onboard MCU (ESO +
   integral-separation PID); with ``action_type="voltage"`` the policy runs the same
   :class:`~lidar_pitch_device.control.OnboardController` itself on the observation's encoder
   samples and outputs the voltage, so the whole chain of the paper is one policy. Both give the
   same pitch trajectory on the same seed.

``cascade-oracle`` runs the same chain on ground-truth distance and speed (for the people within
the camera's horizontal field), to separate perception errors from the models'.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from lidar_pitch_device import validate as v
from lidar_pitch_device.actions import decode_sweep, encode_sweep
from lidar_pitch_device.calibration import beam_angles_rad, lidar_to_pixel
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.control import ControlConfig, OnboardController
from lidar_pitch_device.observation import ObservationCodec
from policies.base import Policy
from policies.lmcs import PassTracker, RangeModel, SpeedModel, bionic_range, matching_speed, pass_speed
from policies.perception.boxes import box_iou_np, snap_to_edges
from policies.tracking import TargetTracker

_STAGES = ("detect", "select", "classify", "plan", "control")


@dataclass(frozen=True)
class CascadeConfig:
    """Settings of the cascade beyond the models' own constants.

    :param range_model: the bionic range model's constants.
    :param speed_model: the matching speed model's constants.
    :param search_speed_deg_s: pitch speed of the full search sweep (nobody in view).
    :param memory_s: keep acting on a target this long after it was last seen.
    :param score_threshold: detections below this score are ignored.
    :param track_iou: least IoU that continues a track from the last step's box.
    :param fixed_speed_deg_s: if set, the range model with this fixed speed
        (``fixed-range-matched``), no speed model.
    :param camera_frame_rate_hz: the camera rate the cascade is run with (``evaluate.py`` makes
        its env so): the detector runs on each new frame (``obs["image_age_s"]`` 0) and the
        step's box selection reuses the last frame's boxes in between. 10 Hz by default: the
        paper's whole strategy took 0.15 s a decision, so its perception ran at under 7 Hz.
    :param edge_snap_px: every detection's edge within this many pixels of the image's border is
        moved onto it before the boxes are used (:func:`~policies.perception.boxes.snap_to_edges`;
        ``python -m experiments.edge_snap`` chose 10 px on a tuning set); 0: the detector's boxes
        as they are.
    :param finish_partial_passes: the partial-pass rule (ours, not the paper's; docs/models.md
        §3.6, :func:`~policies.lmcs.pass_speed`): while a target is planned for, a pass that began
        inside the farthest target's band (so it can complete no target's frame), or a transit into
        the commanded range, runs at the speed model's top speed, so the frames it cannot complete
        last as little as they can. Off by default (the paper's cascade); ``cascade-pass`` and
        ``cascade-oracle-pass`` turn it on.
    :param partial_pass_tol_deg: how far inside an end of that band a pass may begin and still
        count as covering it.
    """

    range_model: RangeModel = field(default_factory=RangeModel)
    speed_model: SpeedModel = field(default_factory=SpeedModel)
    search_speed_deg_s: float = 24.0
    memory_s: float = 1.0
    score_threshold: float = 0.4
    track_iou: float = 0.2
    fixed_speed_deg_s: float | None = None
    camera_frame_rate_hz: float = 10.0
    edge_snap_px: float = 0.0
    finish_partial_passes: bool = False
    partial_pass_tol_deg: float = 1.0
    clip_to_command: bool = False

    def __post_init__(self) -> None:
        v.non_negative(self.partial_pass_tol_deg, "partial_pass_tol_deg")


@dataclass
class _Track:
    box: np.ndarray
    acl: Any
    tracker: TargetTracker
    last_seen_s: float
    distance_class: int | None = None
    speed_class: int | None = None
    distance_prob: np.ndarray | None = None  # the SDSN's softmax of the last classification
    speed_prob: np.ndarray | None = None


class _CascadeBase(Policy):
    """The plan and move stages, shared by the cascade and its oracle."""

    def __init__(self, device: DeviceConfig | None = None, config: CascadeConfig | None = None,
                 control: ControlConfig | None = None, controller: str = "eso_is_pid", **kwargs) -> None:
        super().__init__(**kwargs)
        self.device = device or DeviceConfig()
        self.config = config or CascadeConfig()
        head = self.device.head
        self._limits = tuple(math.radians(a) for a in head.pitch_limits_deg)
        self._full = tuple(math.radians(a) for a in self.sweep.pitch_range_deg)
        self._h_lidar = head.pivot_height_m + head.lidar_offset_m[2]
        lidar = self.device.lidar
        self._speed_model = self.config.speed_model
        self._speed_model = replace(self._speed_model, range_min_m=lidar.range_min_m, range_max_m=lidar.range_max_m)
        ctrl_cfg = replace(control or ControlConfig(), encoder_counts_per_turn=self.device.encoder.counts_per_turn)
        self._mcu = OnboardController(ctrl_cfg, controller) if self.action_type == "voltage" else None
        self._settings = {"config": asdict(self.config), "control": asdict(ctrl_cfg), "controller": controller,
                          "action_type": self.action_type, "device": asdict(self.device)}
        self.codec = ObservationCodec(self.device)
        self._physics_dt = 1e-3
        self.latency_s = {s: [] for s in _STAGES}
        self.last_command_deg: tuple[float, float, float] | None = None
        self.reset()

    def reset(self) -> None:
        self._t_s = 0.0
        self._steps = 0
        self._last_target: tuple[float, float, float] | None = None  # (d_lo, v_hi, d_far_lo)
        self._last_target_s = -math.inf
        self._pass = PassTracker()

    # -- plan -------------------------------------------------------------------------------
    def plan(self, target: tuple[float, ...] | None) -> np.ndarray:
        """The sweep action for a target ``(d_lo, v_hi, d_far_lo)`` or for nobody (``None``):
        ``d_lo`` the nearest target's distance class's lower bound, ``v_hi`` the fastest speed
        class's upper bound, ``d_far_lo`` the farthest target's distance class's lower bound (the
        partial-pass rule's inner band; optional, ``d_lo`` when left out)."""
        if target is not None:
            self._last_target, self._last_target_s = target, self._t_s
        elif self._t_s - self._last_target_s <= self.config.memory_s:
            target = self._last_target
        if target is None:
            lo, hi = self._full
            speed = math.radians(self.config.search_speed_deg_s)
        else:
            d_lo, v_hi = target[:2]
            lo, hi = bionic_range(d_lo, self._h_lidar, self._limits, self._full, self.config.range_model)
            if self.config.clip_to_command:
                lo, hi = max(lo, self._full[0]), min(hi, self._full[1])
            if self.config.fixed_speed_deg_s is not None:
                speed = math.radians(self.config.fixed_speed_deg_s)
            else:
                speed = matching_speed((lo, hi), v_hi, d_lo, self._h_lidar,
                                       self.config.range_model.person_height_max_m, self._speed_model)
            if self.config.finish_partial_passes:
                d_far = target[2] if len(target) > 2 else d_lo
                cover = bionic_range(d_far, self._h_lidar, self._limits, self._full, self.config.range_model)
                speed = pass_speed((lo, hi), speed, self._pass, math.radians(self.config.partial_pass_tol_deg),
                                   self._speed_model.speed_max_rad_s, cover)
        self.last_command_deg = (math.degrees(lo), math.degrees(hi), math.degrees(speed))
        return encode_sweep(*self.last_command_deg, self.sweep)

    # -- move -------------------------------------------------------------------------------
    def move(self, sweep_action: np.ndarray, observation) -> np.ndarray:
        """The action for the env: the sweep itself, or the MCU's voltage (voltage mode)."""
        if self._mcu is None:
            return sweep_action
        mcu, h = self._mcu, self._physics_dt
        samples = self.codec.encoder_rad(observation)
        if self._steps == 0:
            mcu.reset(samples[-1])
        else:
            # the MCU sees every 1 ms encoder sample of the last step, as onboard
            t0 = self._t_s - self.dt_s
            for j, angle in enumerate(samples[:-1]):
                mcu.update(angle, t0 + (j + 1) * h)
        mcu.set_command(*decode_sweep(sweep_action, self.sweep))
        volts = mcu.update(samples[-1], self._t_s)
        # float64 on purpose: the env multiplies back by the supply, and a float32 round trip
        # would move the voltage by ~1e-7 V, enough to part the two modes' trajectories
        return np.array([volts / self.device.motor.supply_v], dtype=np.float64)

    def settings(self) -> dict:
        """The cascade's, the controller's and the device's configuration (``Policy.settings``)."""
        return dict(self._settings)

    def _timed(self, stage: str, start: float) -> float:
        now = time.perf_counter()
        self.latency_s[stage].append(now - start)
        return now

    def act(self, observation) -> np.ndarray:
        start = time.perf_counter()
        if self.config.finish_partial_passes:
            self._pass.update(self.codec.encoder_rad(observation))
        target = self.perceive(observation, start)
        t = time.perf_counter()
        sweep = self.plan(target)
        t = self._timed("plan", t)
        action = self.move(sweep, observation)
        self._timed("control", t)
        self._steps += 1
        self._t_s = self._steps * self.dt_s
        return action

    def perceive(self, observation, start: float) -> tuple[float, float] | None:
        raise NotImplementedError


class CascadePolicy(_CascadeBase):
    """The paper's cascade: camera -> YOLOv3-tiny -> box selection -> SDSN -> range and speed models.

    :param detector: a detector with ``detect(image)`` (default: the shipped weights).
    :param sdsn: an :class:`~policies.perception.SdsnPredictor` (default: the shipped weights).
    :param device: the scanner's configuration (the lidar-to-pixel matrix, heights, limits).
    :param config: the cascade's settings.
    """

    name = "cascade"
    requires_camera = True

    def __init__(self, detector=None, sdsn=None, **kwargs) -> None:
        from policies.perception import load_detector, load_sdsn

        self.detector = detector if detector is not None else load_detector()
        self.sdsn = sdsn if sdsn is not None else load_sdsn()
        super().__init__(**kwargs)
        self._matrix = lidar_to_pixel(self.device.camera, self.device.head)
        self._angles = beam_angles_rad(self.device.lidar)
        if self.config.fixed_speed_deg_s is not None:
            self.name = "fixed-range-matched"
        self.camera_frame_rate_hz = self.config.camera_frame_rate_hz

    def settings(self) -> dict:
        """The cascade's, the controller's and the device's configuration, and the detector's decoding."""
        detect = getattr(self.detector, "settings", None)
        return {**super().settings(), "detector": detect() if callable(detect) else repr(self.detector)}

    def weight_files(self) -> list:
        """The detector's and the SDSN's checkpoints (when they were loaded from files)."""
        return [p for p in (getattr(self.detector, "source_path", None), getattr(self.sdsn, "source_path", None)) if p]

    def reset(self) -> None:
        super().reset()
        self._tracks: list[_Track] = []
        self._boxes = np.zeros((0, 5), dtype=np.float32)  # the last frame's detections
        #: this step's classified targets: (box, distance class, speed class) per live track
        self.last_classified: list[tuple[np.ndarray, int, int]] = []
        self._classified: list[_Track] = []

    @property
    def classified_tracks(self) -> tuple[_Track, ...]:
        """The tracks classified this step, in :attr:`last_classified`'s order (read-only): an
        evaluator's way to the exact SDSN input (``track.acl.sequence()``) behind each class."""
        return tuple(self._classified)

    @property
    def tracks(self) -> tuple[_Track, ...]:
        """The live targets (seen within ``memory_s``), oldest first (read-only): each has its last
        ``box``, its ACL window (``acl``), its ``tracker``, ``last_seen_s`` and the classes (and
        class probabilities) of the last decision."""
        return tuple(self._tracks)

    def _associate(self, boxes: np.ndarray) -> list[_Track]:
        """Match this step's boxes to the live tracks (greedy by IoU); new tracks for the rest."""
        now = self._t_s
        assigned: dict[int, _Track] = {}
        if self._tracks:
            iou = box_iou_np(boxes[:, :4], np.stack([t.box for t in self._tracks]))
            used: set[int] = set()
            for flat in np.argsort(-iou, axis=None).tolist():
                b, j = divmod(flat, iou.shape[1])
                if iou[b, j] < self.config.track_iou:
                    break
                if b not in assigned and j not in used:
                    assigned[b] = self._tracks[j]
                    used.add(j)
        out = []
        for b, box in enumerate(boxes[:, :4]):
            track = assigned.get(b)
            if track is None:
                track = _Track(box.copy(), self.sdsn.accumulator(), TargetTracker(self.dt_s), now)
                self._tracks.append(track)
            track.box, track.last_seen_s = box.copy(), now
            out.append(track)
        return out

    def perceive(self, observation, start: float):
        age = observation.get("image_age_s")
        if age is None or float(age[0]) < 0.5 * self.dt_s:  # a new frame: detect
            image = observation["image"]
            boxes = snap_to_edges(self.detector.detect(image), image.shape[1], image.shape[0], self.config.edge_snap_px)
            self._boxes = boxes[boxes[:, 4] >= self.config.score_threshold] if len(boxes) else boxes
            t = self._timed("detect", start)
        else:  # the frame is the last one: its boxes select this step's scan
            t = time.perf_counter()
        boxes = self._boxes
        ranges = self.codec.scan_ranges_m(observation)
        pitch = self.codec.scan_pitch_rad(observation)
        # forget tracks unseen for memory_s, then match this step's boxes to the rest
        self._tracks = [tr for tr in self._tracks if self._t_s - tr.last_seen_s <= self.config.memory_s]
        tracks = self._associate(boxes) if len(boxes) else []
        # a live track unseen this step gets the zero row the SDSN's training windows hold for a
        # step without a box (its ACL window stays aligned with the steps, as in training)
        seen = {id(track) for track in tracks}
        for track in self._tracks:
            if id(track) not in seen:
                track.acl.push(np.zeros(track.acl.feature_dim, dtype=np.float32))
        feats = self.sdsn.step_features(self._matrix, ranges, self._angles, pitch, boxes[:, :4]) if tracks else None
        valid_index = 2 * self.sdsn.config.num_points  # the "valid" summary feature
        live = []
        for track, f in zip(tracks, feats if feats is not None else []):
            track.acl.push(f)
            has_points = f[valid_index] > 0.5
            x_med = f[valid_index + 9]
            y_med = f[valid_index + 10]
            track.tracker.update(np.array([x_med, y_med]) if has_points else None)
            if has_points:
                live.append(track)
        t = self._timed("select", t)
        self.last_classified = []
        self._classified = live
        if not live:
            self._timed("classify", t)
            return None
        pred = self.sdsn.predict(np.stack([tr.acl.sequence() for tr in live]))
        d_cls = int(pred.distance_class.min())
        s_cls = int(pred.speed_class.max())
        for tr, dc, sc, dp, sp in zip(live, pred.distance_class, pred.speed_class, pred.distance_prob,
                                      pred.speed_prob):
            tr.distance_class, tr.speed_class = int(dc), int(sc)
            tr.distance_prob, tr.speed_prob = dp, sp
            self.last_classified.append((tr.box.copy(), int(dc), int(sc)))
        self._timed("classify", t)
        d_lo = self.sdsn.distance_bounds(d_cls)[0]
        v_hi = self.sdsn.speed_bounds(s_cls)[1]
        d_far = self.sdsn.distance_bounds(int(pred.distance_class.max()))[0]
        r_min = self.device.lidar.range_min_m
        return max(d_lo, r_min), v_hi, max(d_far, r_min)

    @property
    def detections(self) -> np.ndarray:
        """The latest frame's detections kept (K, 5): ``x1, y1, x2, y2, score`` in pixels."""
        return self._boxes.copy()

class CascadeOracle(_CascadeBase):
    """The cascade's models and controller fed the ground-truth distance and speed (an oracle).

    It reads ``info["ground_truth"]`` (through :meth:`observe_info`): the people in reach within
    the camera's horizontal field, their horizontal distance and speed, quantised into the same
    classes as the SDSN's, so that its gap to ``cascade`` is perception's error alone.

    :param distance_edges_m: the distance classes' edges (default: the SDSN's).
    :param speed_edges_m_s: the speed classes' edges (default: the SDSN's).
    :param view: ``"camera"``: people within the camera's horizontal field (what the cascade
        could see); ``"lidar"``: within the lidar's reach (studies of the models alone).
    """

    name = "cascade-oracle"
    uses_ground_truth = True
    requires_camera = False

    def __init__(self, distance_edges_m=None, speed_edges_m_s=None, view: str = "camera", **kwargs) -> None:
        if view not in ("camera", "lidar"):
            raise ValueError(f"view: must be 'camera' or 'lidar', got {view!r}")
        from policies.perception.sdsn import DEFAULT_DISTANCE_EDGES_M, DEFAULT_SPEED_EDGES_M_S, ClassEdges

        self._d_edges = ClassEdges(tuple(distance_edges_m or DEFAULT_DISTANCE_EDGES_M))
        self._s_edges = ClassEdges(tuple(speed_edges_m_s or DEFAULT_SPEED_EDGES_M_S))
        self._truth: list[dict] = []
        super().__init__(**kwargs)
        fov = self.device.camera.horizontal_fov_deg if view == "camera" else self.device.lidar.field_of_view_deg
        self._half_fov = math.radians(fov) / 2

    def observe_info(self, info: dict[str, Any]) -> None:
        self._truth = list(info.get("ground_truth", []))

    def perceive(self, observation, start: float):
        lidar = self.device.lidar
        d_classes, s_classes = [], []
        for person in self._truth:
            x, y = float(person["position_m"][0]), float(person["position_m"][1])
            d = math.hypot(x, y)
            if not (lidar.range_min_m <= d <= lidar.range_max_m) or abs(math.atan2(y, x)) > self._half_fov:
                continue
            d_classes.append(self._d_edges.class_of(d))
            s_classes.append(self._s_edges.class_of(float(np.linalg.norm(person["velocity_m_s"][:2]))))
        self._timed("classify", start)
        if not d_classes:
            return None
        d_lo = self._d_edges.bounds(min(d_classes))[0]
        v_hi = self._s_edges.bounds(max(s_classes))[1]
        d_far = self._d_edges.bounds(max(d_classes))[0]
        return max(d_lo, lidar.range_min_m), v_hi, max(d_far, lidar.range_min_m)


def range_matched(speed_deg_s: float = 12.0, **kwargs) -> CascadePolicy:
    """``fixed-range-matched``: the cascade's range model at a fixed pitch speed (no speed model)."""
    return CascadePolicy(config=CascadeConfig(fixed_speed_deg_s=speed_deg_s), **kwargs)


def range_matched_oracle(speed_deg_s: float = 12.0, **kwargs) -> CascadeOracle:
    """``fixed-range-matched-oracle``: the range model on the true distance at a fixed pitch speed.

    ``fixed-range-matched`` without perception's errors: what the range model alone is worth,
    and a teacher whose command depends on the distance class only (no speed class), for a
    student that cannot see speed (``train.py agent --features scan --bc-teacher ...``).
    """
    oracle = CascadeOracle(config=CascadeConfig(fixed_speed_deg_s=float(speed_deg_s)), **kwargs)
    oracle.name = "fixed-range-matched-oracle"
    return oracle


def _with_passes(config: CascadeConfig | None) -> CascadeConfig:
    return replace(config or CascadeConfig(), finish_partial_passes=True)


def cascade_pass(config: CascadeConfig | None = None, **kwargs) -> CascadePolicy:
    """``cascade-pass``: the cascade with the partial-pass rule (``CascadeConfig.finish_partial_passes``)."""
    policy = CascadePolicy(config=_with_passes(config), **kwargs)
    policy.name = "cascade-pass"
    return policy


def cascade_oracle_pass(config: CascadeConfig | None = None, **kwargs) -> CascadeOracle:
    """``cascade-oracle-pass``: ``cascade-oracle`` with the partial-pass rule."""
    oracle = CascadeOracle(config=_with_passes(config), **kwargs)
    oracle.name = "cascade-oracle-pass"
    return oracle
