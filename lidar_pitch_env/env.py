"""``LidarPitch-v0``: the environment, the junction of the device, the sensing world and the scores."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lidar_pitch_device._jit import jit
from lidar_pitch_device.actions import decode_sweep
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_device.control import ControlConfig, OnboardController
from lidar_pitch_device.observation import encode_counts, encode_pitch
from lidar_pitch_env.cloud import PointCloud
from lidar_pitch_env.config import EnvConfig, ScenarioConfig
from lidar_pitch_env.device import PitchDevice
from lidar_pitch_env.lidar import LidarModel
from lidar_pitch_env.render import side_view
from lidar_pitch_env.scenarios import get_scenario
from lidar_pitch_env.scores import ScanScorer
from lidar_pitch_env.world import GROUND, SensingWorld

_REVERSAL_COUNTS = 3  # encoder counts of retreat that make a reversal (scores)


@jit
def _count_finite(values):
    n = 0
    for v in values:
        if np.isfinite(v):
            n += 1
    return n


@jit
def _measure_into(measured, noise, range_min, range_max, ranges, idx):
    """Add ``noise`` to the finite ``measured`` ranges in order (in place); ``ranges`` the result
    where within ``[range_min, range_max]``, else ``inf``; the indices of those in ``idx``.
    Returns how many."""
    j = m = 0
    for i in range(len(measured)):
        v = measured[i]
        if np.isfinite(v):
            v = v + noise[j]
            j += 1
            measured[i] = v
        if v >= range_min and v <= range_max:
            ranges[i] = v
            idx[m] = i
            m += 1
        else:
            ranges[i] = np.inf
    return m


@jit
def _fill_scans_into(scans, beams, ranges, range_max, partial, partial_index, last_beam, done_scan):
    """Write each ray's range, encoded as ``encode_scan`` does, into the scan being assembled
    (``partial``, scan number ``partial_index``; reset to 1.0 when a new scan starts). A scan is
    complete at its last beam: the last one completed is copied into ``done_scan``. Returns the
    new ``partial_index`` and the completed scan's number (-1 for none). Rays come sorted by
    (scan, beam)."""
    done = -1
    for i in range(len(scans)):
        k = scans[i]
        if k != partial_index:
            partial[:] = 1.0
            partial_index = k
        v = ranges[i] / range_max
        partial[beams[i]] = np.float32(v) if np.isfinite(v) else np.float32(1.0)
        if beams[i] == last_beam:
            done_scan[:] = partial
            done = k
    return partial_index, done


class LidarPitchEnv(gym.Env):
    """A SICK LMS111 2D lidar and an RGB camera on a DC-servo pitching head, scanning moving people.

    The paper (Xu et al., 2022, "3D laser scanning strategy based on cascaded deep neural
    network") turns a 2D lidar into a 3D scanner by pitching it; how the head moves (range and
    speed) decides whether a moving person is caught, how completely and how densely. Physics run
    at 1 kHz (motor, gear backlash, gravity on the head), every lidar ray is cast at its own
    firing time, and people walk and run from motion capture.

    ## Action Space
    ``action_type="sweep"`` (default): ``Box(-1, 1, (3,), float32)``, run by the onboard
    controller (the MCU of the paper's Fig. 1: ESO speed observer + integral-separation PID):

    | index | meaning | maps -1..1 onto |
    |---|---|---|
    | 0 | one end of the pitch range | ``sweep.pitch_range_deg`` (default -20..30 deg) |
    | 1 | the other end | same |
    | 2 | pitch speed | ``sweep.speed_deg_s`` (default 2..60 deg/s) |

    The ends are sorted, so a low end above the high end is legal; ends closer than 0.5 deg
    are widened to 0.5 deg about their middle (the head dithers there).
    ``action_type="voltage"``: ``Box(-1, 1, (1,), float32)``, the motor voltage as a
    fraction of the supply (24 V). Finite actions outside ``[-1, 1]`` are clipped; a NaN or
    infinite action raises ``ValueError``. The command holds for one step (``dt`` = 0.05 s).

    ## Observation Space
    ``Dict``:

    | key | shape | dtype | meaning |
    |---|---|---|---|
    | ``scan`` | (541,) or (1081,) | float32 | the latest complete scan's ranges / 20 m; 1.0 = no return |
    | ``pitch`` | (2,) | float32 | encoder angle now, and at the scan's mid time, each / (pi/2) |
    | ``encoder`` | (50,) | float32 | the encoder's counts at each 1 ms sample of the last step (what the MCU reads) |
    | ``image`` | (240, 320, 3) | uint8 | the head camera's latest frame (only with ``camera=True``) |
    | ``image_age_s`` | (1,) | float32 | how old that frame is, s (0: taken at this step; ``CameraConfig.frame_rate_hz``) |

    Only what the real device measures: no target positions, no true pitch.

    ## Rewards
    Consistent with the headline score, the scan quality Q (``docs/models.md`` §8): at each
    sweep's end, and at truncation for the unfinished tail, every (sweep, person) pair pays
    ``T_sj * q_sj / quality_norm_points_m2``: the time ``T_sj`` (s) the person was in reach
    during the sweep times the frame's quality ``q_sj = [complete] density / (1 + deformation /
    0.1 m)`` (points/m^2). The episode's return is ``Q * sum(T_sj) / quality_norm_points_m2``,
    and ``sum(T_sj)`` does not depend on the policy: on a seed, more reward means a higher Q.
    Optional per-step shaping on returns (off by default): :class:`~lidar_pitch_env.config.RewardConfig`.

    ## Starting State
    The head at rest at ``initial_pitch_deg`` (0) with the rotor against the gear flank that
    gravity loads; motor parameters, encoder zero offset and range bias drawn for the episode;
    scene layout, colours, light and people (height, start, heading) drawn from the seed.

    ## Episode End
    No termination. Truncation after ``episode_s`` (20 s, 400 steps).

    ## Info
    Running scores (version 2, ``docs/models.md`` §8; ``None`` until defined): ``scan_quality``
    (Q, points/m^2, the headline), ``tap``, ``integrity``, ``usable_frames_per_s``, ``density``
    (points/m^2, mean over acquired pairs), ``deformation`` (m, mean over complete pairs),
    ``useful_ratio``, ``density_per_s``, ``in_reach_s`` (sum of ``T_sj``), ``in_reach`` (scored
    pairs), ``sweeps`` (scored so far; the tail counts at truncation), ``sweeps_finished`` (this
    step), and ``ground_truth``: one dict per person with ``position_m``, ``velocity_m_s``,
    ``height_m`` and, with the camera, ``bbox_px`` ([x1, y1, x2, y2] or None, in the latest
    frame), and ``people_in_reach`` (how many were in reach during this step). Ground truth and
    ``people_in_reach`` are for training data, evaluation and oracle policies only.

    ## Arguments
    ``gym.make("LidarPitch-v0", scenario="paper-3ms", camera=False, action_type="sweep",
    render_mode=None, device=DeviceConfig(), config=EnvConfig(), control=ControlConfig())``;
    ``scenario`` is a name (see :func:`lidar_pitch_env.scenarios.scenario_names`), a
    :class:`~lidar_pitch_env.config.ScenarioConfig`, or a list of either: a mix, each episode
    drawing one from its seed (``env.unwrapped.scenario`` is the episode's). ``action_type`` and ``controller``
    override the fields of ``config``.

    ## Version History
    * v0: initial release.

    >>> import gymnasium as gym, lidar_pitch_env
    >>> env = gym.make("LidarPitch-v0", scenario="paper-3ms")
    >>> obs, info = env.reset(seed=0)
    >>> obs["scan"].shape
    (541,)
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(
        self,
        scenario: str | ScenarioConfig = "paper-3ms",
        camera: bool = False,
        action_type: str | None = None,
        controller: str | None = None,
        render_mode: str | None = None,
        device: DeviceConfig | None = None,
        config: EnvConfig | None = None,
        control: ControlConfig | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        choices = scenario if isinstance(scenario, (list, tuple)) else [scenario]
        if not choices:
            raise ValueError("scenario: an empty list of scenarios")
        self.scenarios = [get_scenario(s) if isinstance(s, str) else s for s in choices]
        for s in self.scenarios:
            if not isinstance(s, ScenarioConfig):
                raise ValueError(f"scenario: must be a name or a ScenarioConfig, got {type(s).__name__}")
        self.scenario = self.scenarios[0]
        cfg = config or EnvConfig()
        if action_type is not None:
            cfg = replace(cfg, action_type=action_type)
        if controller is not None:
            cfg = replace(cfg, controller=controller)
        self.config = cfg
        self.device_config = device or DeviceConfig()
        # the MCU's Kalman noise model uses the device's encoder resolution
        self.control_config = replace(control or ControlConfig(),
                                      encoder_counts_per_turn=self.device_config.encoder.counts_per_turn)
        self.camera_enabled = bool(camera)
        self._frame_period_s = 1.0 / self.device_config.camera.frame_rate_hz
        self.render_mode = render_mode
        self.dt = cfg.control_period_s  # seconds per step
        self._h = 1.0 / cfg.physics_hz
        self._n_sub = cfg.substeps
        self._max_steps = int(round(cfg.episode_s / self.dt))
        dev = self.device_config
        self.device = PitchDevice(dev, self._h)
        self.lidar = LidarModel(dev.lidar, dev.head)
        self.world = SensingWorld(dev, cfg.pose_period_s, render_gui=(render_mode == "human"), ray_model=cfg.ray_model,
                                   render_workers=cfg.render_workers, camera_ground=cfg.camera_ground)
        self.controller = OnboardController(self.control_config, cfg.controller)
        n = self.lidar.num_beams
        half_turn = dev.encoder.counts_per_turn // 2
        obs = {
            "scan": spaces.Box(0.0, 1.0, (n,), np.float32),
            "pitch": spaces.Box(-1.0, 1.0, (2,), np.float32),
            "encoder": spaces.Box(-half_turn, half_turn, (self._n_sub,), np.float32),
        }
        if self.camera_enabled:
            c = dev.camera
            obs["image"] = spaces.Box(0, 255, (c.height_px, c.width_px, 3), np.uint8)
            obs["image_age_s"] = spaces.Box(0.0, np.inf, (1,), np.float32)
        self.observation_space = spaces.Dict(obs)
        dim = 3 if cfg.action_type == "sweep" else 1
        self.action_space = spaces.Box(-1.0, 1.0, (dim,), np.float32)
        self._sub_times = np.arange(self._n_sub + 1) * self._h
        self._pitch_hist = np.zeros(self._n_sub + 1)
        self._enc_hist = np.zeros(self._n_sub + 1)
        self.cloud = PointCloud()
        self.scorer: ScanScorer | None = None
        self._closed = False

    # -- gym API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        device_rng, world_rng, noise_rng = rng.spawn(3)
        self._noise_rng = noise_rng
        dev = self.device_config
        self.device.reset(device_rng, math.radians(self.config.initial_pitch_deg))
        bias = dev.lidar.systematic_error_max_m
        self._range_bias_m = float(device_rng.uniform(-bias, bias))
        if len(self.scenarios) > 1:  # a mix: each episode draws its scenario from the seed
            self.scenario = self.scenarios[int(rng.integers(len(self.scenarios)))]
        self.world.reset(self.scenario, world_rng)
        self.controller.reset(self.device.encoder_rad)
        self._enc_hist[:] = self.device.encoder_rad
        self._pitch_hist[:] = self.device.pitch_rad
        self._steps = 0
        self._time_s = 0.0
        self.cloud = PointCloud()
        n = self.lidar.num_beams
        self._partial_scan = np.ones(n, dtype=np.float32)
        self._partial_index = 0
        self._scan = np.ones(n, dtype=np.float32)
        self._scan_pitch = self.device.encoder_rad
        self._image = None
        head = dev.head
        self.scorer = ScanScorer(
            self.world.people,
            pivot_m=np.array([0.0, 0.0, head.pivot_height_m]),
            range_m=(dev.lidar.range_min_m, dev.lidar.range_max_m),
            half_field_rad=math.radians(dev.lidar.field_of_view_deg) / 2,
            pitch_limits_rad=tuple(math.radians(a) for a in head.pitch_limits_deg),
            hysteresis_rad=_REVERSAL_COUNTS * self.device.encoder_quantum_rad,
            max_sweep_s=self.config.max_sweep_s,
            start_s=0.0,
            bank=self.world.pose_bank,
        )
        self._last_boxes = None
        self._image_time_s = 0.0
        if self.camera_enabled:
            self._image, self._last_boxes = self.world.render_camera(self.device.pitch_rad, 0.0)
        return self._observation(), self._info([])

    def step(self, action):
        if self.scorer is None:
            raise RuntimeError("step() called before reset()")
        act = np.asarray(action, dtype=np.float64).reshape(-1)
        if act.shape != self.action_space.shape:
            raise ValueError(f"action: expected shape {self.action_space.shape}, got {np.shape(action)}")
        if not np.all(np.isfinite(act)):
            raise ValueError(f"action: must be finite, got {act.tolist()}")
        act = np.clip(act, -1.0, 1.0)
        t0 = self._time_s
        self._run_motor(act, t0)
        t1 = t0 + self.dt
        t_end = (self._steps + 1) * self.dt  # no drift from summing dt
        # a frame when one is due (1 us of slack: step times are multiples of dt, not sums); the
        # head's pitch at the step's end is known now, so strip helpers start on it at once
        frame_due = self.camera_enabled and t_end - self._image_time_s >= self._frame_period_s - 1e-6
        if frame_due:
            self.world.request_frame(self.device.pitch_rad, t_end)
        returns_on_people, finished = self._scan_step(t0, t1)
        self._steps += 1
        self._time_s = t_end
        if frame_due:
            self._image, self._last_boxes = self.world.render_camera(self.device.pitch_rad, self._time_s)
            self._image_time_s = self._time_s
        truncated = self._steps >= self._max_steps
        if truncated:  # the unfinished tail is scored (and paid) too
            finished = finished + self.scorer.finish(self._time_s)
        reward = self._reward(returns_on_people, finished)
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, False, truncated, self._info(finished)

    # -- the step's parts -------------------------------------------------------------------
    def _run_motor(self, act: np.ndarray, t0: float) -> None:
        """Run the physics substeps of one control period, recording pitch and encoder."""
        dev, ctrl = self.device, self.controller
        if self.config.action_type == "sweep":  # the onboard MCU turns the sweep into volts
            ctrl.set_command(*decode_sweep(act, self.config.sweep))
            pitch, enc = dev.run(self._n_sub, 0.0, ctrl, t0)
        else:  # a Python float: numpy scalars make the loop's scalar math several times slower
            pitch, enc = dev.run(self._n_sub, float(act[0]) * self.device_config.motor.supply_v)
        self._pitch_hist[:] = pitch
        self._enc_hist[:] = enc

    def _scan_step(self, t0: float, t1: float):
        """Cast the rays fired in ``[t0, t1)``, record the cloud, fill scans, update scores."""
        lidar, lcfg = self.lidar, self.device_config.lidar
        scans, beams, times = lidar.rays_between(t0, t1)
        rel_t = times - t0
        pitch = np.interp(rel_t, self._sub_times, self._pitch_hist)
        hits = self.world.cast(times, *lidar.rays(beams, pitch), t0, t1)
        # statistical noise on the rays that hit something (the others return nothing anyway)
        measured = hits.distance_m + self._range_bias_m
        noise = self._noise_rng.normal(0.0, lcfg.noise_sigma_m, _count_finite(measured))
        ranges, idx = np.empty(len(measured)), np.empty(len(measured), dtype=np.int64)
        idx = idx[:_measure_into(measured, noise, lcfg.range_min_m, lcfg.range_max_m, ranges, idx)]
        self._fill_scans(scans, beams, ranges, t0)
        # the returns, each selected once
        v_time, v_pitch, v_beam, v_range = times[idx], pitch[idx], beams[idx], measured[idx]
        v_true, owner = hits.position_m[idx], hits.owner[idx]
        enc_pitch = self.device.encode(v_pitch)
        assembled = lidar.assemble(v_beam, v_range, enc_pitch)
        self.cloud.append(
            xyz=assembled, true_xyz=v_true, time_s=v_time, pitch_rad=v_pitch,
            encoder_rad=enc_pitch, beam=v_beam, range_m=v_range, owner=owner,
        )
        self.scorer.add_returns(v_time, owner, hits.segment[idx], v_true[:, 2], hits.local_m[idx], assembled)
        self.scorer.add_reach(t0, t1)
        finished = self.scorer.add_pitch(t0 + self._sub_times[1:], self._enc_hist[1:])
        return int((owner >= 0).sum()), finished

    def _fill_scans(self, scans: np.ndarray, beams: np.ndarray, ranges: np.ndarray, t0: float) -> None:
        """Write ray ranges into the scan being assembled; publish each scan as it completes.

        Rays come sorted by (scan, beam), so each scan's rays are one contiguous slice.
        """
        if not len(scans):
            return
        done_scan = np.empty_like(self._partial_scan)
        self._partial_index, done = _fill_scans_into(
            scans, beams, ranges, self.device_config.lidar.range_max_m, self._partial_scan, self._partial_index,
            self.lidar.num_beams - 1, done_scan)
        if done >= 0:  # the last scan completed in the window is the one the observation shows
            self._scan = done_scan
            mid = done * self.lidar.scan_period_s + 0.5 * self.lidar.fire_offsets_s[-1]
            self._scan_pitch = float(np.interp(mid - t0, self._sub_times, self._enc_hist))

    def _reward(self, returns_on_people: int, finished) -> float:
        """``sum T_sj q_sj / quality_norm`` over the pairs of the sweeps scored this step, plus the
        optional per-step shaping on returns (``RewardConfig``)."""
        w = self.config.reward
        r = w.returns_weight * returns_on_people / w.returns_norm_points
        for sweep in finished:
            for t, q in zip(sweep.reach_s, sweep.quality):
                r += t * q / w.quality_norm_points_m2
        return float(r)

    def _observation(self) -> dict[str, np.ndarray]:
        pitch = encode_pitch(self.device.encoder_rad, self._scan_pitch)
        counts = encode_counts(self._enc_hist[1:], self.device.encoder_quantum_rad)
        obs = {"scan": self._scan.copy(), "pitch": pitch, "encoder": counts}
        if self.camera_enabled:
            obs["image"] = self._image
            obs["image_age_s"] = np.array([self._time_s - self._image_time_s], dtype=np.float32)
        return obs

    def _info(self, finished) -> dict[str, Any]:
        # undefined scores (no sweep or no target in reach yet) are None, not NaN: NaN != NaN
        # would make two identical episodes compare unequal
        info: dict[str, Any] = {k: (None if math.isnan(x) else x) for k, x in self.scorer.scores().items()}
        info["sweeps_finished"] = len(finished)
        info["people_in_reach"] = self.scorer.in_reach_now
        truth = []
        batch = self.world.pose_batch(self._time_s)
        if batch.poses:  # each person's rows of two fresh arrays (nothing the simulator holds)
            positions = batch.positions[:, 0].copy()
            velocities = batch.velocity.copy()
            for k, person in enumerate(self.world.people):
                item = {"position_m": positions[k], "velocity_m_s": velocities[k], "height_m": person.height_m}
                if self.camera_enabled:
                    item["bbox_px"] = self._last_boxes[k] if self._last_boxes is not None else None
                truth.append(item)
        info["ground_truth"] = truth
        return info

    # -- extras -----------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._time_s

    @property
    def pitch_history_rad(self) -> np.ndarray:
        """The head's true pitch (rad) at each physics substep of the last step, its start included
        (``EnvConfig.substeps + 1`` values; a copy). Simulator state: for tests and studies, not for policies."""
        return self._pitch_hist.copy()

    @property
    def lidar_to_pixel(self) -> np.ndarray:
        """The exact 3x4 matrix M mapping lidar-frame points (x_L, y_L, 0, 1) to pixels (Eq. 5)."""
        return self.world.camera.lidar_to_pixel.copy()

    def save_cloud(self, path, deskew_velocity_m_s=None, reference_time_s: float | None = None,
                   person: int | None = None):
        """Write the episode's assembled cloud as PLY (see :meth:`PointCloud.save_ply`).

        With ``deskew_velocity_m_s`` (a 3-vector, e.g. a tracker's estimate), the points on
        people (or on ``person`` only) are moved to where they would be at ``reference_time_s``
        (default: the cloud's mid time) under that constant velocity.
        """
        points = None
        if deskew_velocity_m_s is not None:
            times = self.cloud.time_s
            t_ref = reference_time_s if reference_time_s is not None else 0.5 * (times.min() + times.max())
            mask = self.cloud.owner >= 0 if person is None else self.cloud.owner == person
            points = self.cloud.deskewed(np.asarray(deskew_velocity_m_s, dtype=float), t_ref, mask)
        return self.cloud.save_ply(path, points=points)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self.render_mode == "human":
            return None
        people = []
        for person, pose in zip(self.world.people, self.world.poses(self._time_s)):
            p = pose.root_position
            people.append((float(p[0]), float(p[1]), float(person.height_m)))
        cloud = self.cloud
        xyz = cloud.xyz if len(cloud) else np.zeros((0, 3))
        owner = cloud.owner if len(cloud) else np.zeros(0, dtype=np.int64)
        return side_view(xyz, owner, self.device_config.head.pivot_height_m, self.device.pitch_rad, people,
                         self.device_config.lidar.range_max_m)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.device.close()
        self.world.close()


__all__ = ["LidarPitchEnv", "GROUND"]
