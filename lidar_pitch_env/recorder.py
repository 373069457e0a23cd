"""Record an episode as it runs, for the formats robotics tools open (ROS 2 bag, PLY, LAS, video).

:class:`EpisodeRecorder` is a Gymnasium wrapper: it passes every call through unchanged and
keeps what the scanner measured (encoder samples, camera frames), the env's cloud and sweeps,
and, on a separate track, the people's ground truth, so that after the episode
``recorder.write_bag("episode.mcap")`` (or :func:`lidar_pitch_env.ros2bag.write_bag`) writes it
all out, ``recorder.write_video("episode.mp4")`` films it, and ``recorder.cloud`` saves as PLY or
LAS (:meth:`~lidar_pitch_env.cloud.PointCloud.save_ply`, ``save_las``). It reads the environment, never the policy: whoever drives the env may add per-step
annotations of their own (a detector's boxes) with :meth:`EpisodeRecorder.annotate`.

::

    env = EpisodeRecorder(gym.make("LidarPitch-v0", camera=True))
    obs, info = env.reset(seed=0)
    while not done: ...env.step(action)...
    env.write_bag("episode.mcap")
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from lidar_pitch_device import calibration
from lidar_pitch_device.observation import ObservationCodec

#: the running scores kept per step (those the env's info has; docs/models.md §8)
SCORE_KEYS = ("scan_quality", "tap", "integrity", "usable_frames_per_s", "density", "deformation", "useful_ratio",
              "sweeps")


@dataclass
class PersonTruth:
    """One person's ground truth at one time: the box that holds the body, its motion."""

    box_min_m: np.ndarray  # world axis-aligned box of the body
    box_max_m: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    height_m: float
    bbox_px: list[float] | None = None  # the camera frame's box, when the camera is on


@dataclass
class StepRecord:
    """What one step (or the reset, ``step == 0``) left: at the env's time ``time_s``."""

    step: int
    time_s: float
    encoder_times_s: np.ndarray  # the 1 ms encoder samples of the step
    encoder_rad: np.ndarray
    people: list[PersonTruth]
    scores: dict[str, float | None]
    reward: float = 0.0
    image: np.ndarray | None = None  # a new camera frame taken at ``time_s`` (None: no new frame)
    annotations: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DeviceFacts:
    """The scanner's fixed facts a recording needs (datasheet and calibration, not state)."""

    beam_angles_rad: np.ndarray
    fire_offsets_s: np.ndarray
    scan_period_s: float
    range_min_m: float
    range_max_m: float
    pivot_height_m: float
    lidar_offset_m: tuple[float, float, float]
    camera_offset_m: tuple[float, float, float]
    camera_intrinsics: np.ndarray  # K, 3 x 3
    image_size_px: tuple[int, int]  # (width, height)
    dt_s: float
    encoder_quantum_rad: float

    @property
    def num_beams(self) -> int:
        return len(self.beam_angles_rad)


class EpisodeRecorder(gym.Wrapper):
    """Records the episode an env runs (the latest one since ``reset``); see the module docstring.

    :param env: a ``LidarPitch-v0`` env (as made by ``gym.make``, wrappers allowed).
    :param images: keep the camera's frames (about 0.23 MB each, 20 a second).
    """

    def __init__(self, env: gym.Env, images: bool = True) -> None:
        super().__init__(env)
        base = env.unwrapped
        dev = base.device_config
        self.images = bool(images)
        self._codec = ObservationCodec(dev)
        self.facts = DeviceFacts(
            beam_angles_rad=calibration.beam_angles_rad(dev.lidar),
            fire_offsets_s=calibration.fire_offsets_s(dev.lidar),
            scan_period_s=dev.lidar.scan_period_s,
            range_min_m=dev.lidar.range_min_m,
            range_max_m=dev.lidar.range_max_m,
            pivot_height_m=dev.head.pivot_height_m,
            lidar_offset_m=tuple(dev.head.lidar_offset_m),
            camera_offset_m=tuple(dev.head.camera_offset_m),
            camera_intrinsics=calibration.camera_intrinsics(dev.camera)[0],
            image_size_px=(dev.camera.width_px, dev.camera.height_px),
            dt_s=base.dt,
            encoder_quantum_rad=self._codec.quantum_rad,
        )
        self._h = 1.0 / base.config.physics_hz
        self.records: list[StepRecord] = []
        self.seed: int | None = None
        self._cloud = None
        self._sweeps: list = []

    # -- recording --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.seed = seed
        self.records = []
        self._record(obs, info, 0.0, first=True)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._record(obs, info, float(reward), first=False)
        return obs, reward, terminated, truncated, info

    def annotate(self, **values: Any) -> None:
        """Attach values to the latest step (e.g. ``detections=[[x1, y1, x2, y2, score], ...]``)."""
        if not self.records:
            raise RuntimeError("annotate() called before reset()")
        self.records[-1].annotations.update(values)

    def _record(self, obs, info, reward: float, first: bool) -> None:
        base = self.env.unwrapped
        t = float(base.time_s)
        angles = np.asarray(self._codec.encoder_rad(obs))  # the 1 ms samples of obs["encoder"], in rad
        if first:  # at reset every sample is the resting reading: one sample at t = 0
            times, angles = np.array([t]), angles[-1:]
        else:
            times = t - self.facts.dt_s + self._h * np.arange(1, len(angles) + 1)
        people = []
        truth = info.get("ground_truth", [])
        for item, pose in zip(truth, base.world.poses(t)):
            lo, hi = pose.aabb
            people.append(PersonTruth(np.asarray(lo, dtype=float).copy(), np.asarray(hi, dtype=float).copy(),
                                      np.asarray(item["position_m"], dtype=float).copy(),
                                      np.asarray(item["velocity_m_s"], dtype=float).copy(), float(item["height_m"]),
                                      item.get("bbox_px")))
        image = None
        if self.images and "image" in obs and float(obs["image_age_s"][0]) == 0.0:
            image = np.array(obs["image"], copy=True)
        scores = {k: info.get(k) for k in SCORE_KEYS}
        self.records.append(StepRecord(len(self.records), t, times, angles, people, scores, reward, image))
        # the episode's cloud and sweeps: the env replaces both at reset, so these stay this episode's
        self._cloud = base.cloud
        self._sweeps = base.scorer.sweeps

    # -- what was recorded ------------------------------------------------------------------
    @property
    def cloud(self):
        """The episode's assembled cloud (:class:`lidar_pitch_env.cloud.PointCloud`)."""
        if self._cloud is None:
            raise RuntimeError("nothing recorded: call reset() first")
        return self._cloud

    @property
    def end_time_s(self) -> float:
        return self.records[-1].time_s if self.records else 0.0

    def sweep_edges_s(self) -> np.ndarray:
        """Start of every sweep and the episode's end: ``[0, end_1, end_2, ..., t_end]``.

        The sweeps are the env's (reversals of the measured pitch, as scored); the last entry
        closes the unfinished sweep at the episode's end.
        """
        ends = [float(s.end_s) for s in self._sweeps if 0.0 < s.end_s < self.end_time_s]
        return np.array([0.0, *ends, self.end_time_s])

    def encoder(self) -> tuple[np.ndarray, np.ndarray]:
        """Every encoder sample of the episode: times (s) and angles (rad), 1 + 50 per step."""
        if not self.records:
            return np.zeros(0), np.zeros(0)
        return (np.concatenate([r.encoder_times_s for r in self.records]),
                np.concatenate([r.encoder_rad for r in self.records]))

    def scans(self) -> tuple[np.ndarray, np.ndarray]:
        """Every complete scan of the episode rebuilt from the cloud: start times (S,) and ranges
        (S, N) in m, ``inf`` where a beam had no return in range."""
        f, cloud = self.facts, self.cloud
        period = f.scan_period_s
        n_scans = int(math.floor((self.end_time_s - f.fire_offsets_s[-1]) / period + 1e-9)) + 1
        n_scans = max(n_scans, 0)
        ranges = np.full((n_scans, f.num_beams), np.inf)
        if len(cloud):
            beam = cloud.beam.astype(np.int64)
            k = np.round((cloud.time_s - f.fire_offsets_s[beam]) / period).astype(np.int64)
            keep = k < n_scans
            ranges[k[keep], beam[keep]] = cloud.range_m[keep]
        return np.arange(n_scans) * period, ranges

    def write_bag(self, path, **kwargs) -> Any:
        """Write the episode as a ROS 2 bag (see :func:`lidar_pitch_env.ros2bag.write_bag`)."""
        from lidar_pitch_env.ros2bag import write_bag

        return write_bag(self, path, **kwargs)

    def write_video(self, path, **kwargs) -> Any:
        """Write the episode as a video (see :func:`lidar_pitch_env.video.write_video`)."""
        from lidar_pitch_env.video import write_video

        return write_video(self, path, **kwargs)


__all__ = ["DeviceFacts", "EpisodeRecorder", "PersonTruth", "StepRecord"]
