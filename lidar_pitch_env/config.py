"""Configuration of the simulated scene and the environment: people, scenarios, reward, episode.

The device's own configuration (lidar, motor, head, encoder, camera, sweep limits) lives in
:mod:`lidar_pitch_device.config`. Every configuration is a frozen dataclass, validated on
construction: a bad value raises ``ValueError`` whose message starts with the field's name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lidar_pitch_device import validate as v
from lidar_pitch_device.config import SweepLimits
from lidar_pitch_device.control import CONTROLLER_KINDS

# --- people and scenes ----------------------------------------------------------------------

MOTIONS = ("line", "random", "stop_and_go", "static")
MAX_PEOPLE = 64  # people in one scenario
GAITS = ("auto", "walk", "run")


@dataclass(frozen=True)
class PersonConfig:
    """One person and how it moves.

    Positions are in the ground frame (x forward from the scanner, y left). Headings are
    measured from +x, counter-clockwise: 180 deg walks straight at the scanner (radial),
    90 deg crosses from right to left.

    :param motion: ``line`` (constant speed and heading), ``random`` (piecewise random heading
        and speed, each piece ``segment_s`` long, speed up to ``speed_m_s``), ``stop_and_go``
        (the line, walking ``go_s`` then standing ``stop_s``), ``static`` (standing still).
    :param speed_m_s: walking speed (the maximum for ``random``).
    :param heading_deg: walking direction.
    :param heading_spread_deg: the heading is drawn at reset in ``heading_deg +/- spread``.
    :param start_xy_m: start position; ``None`` draws one at reset (see ``start_range_m``).
    :param start_range_m: distance band from the scanner for a drawn start.
    :param start_azimuth_deg: azimuth band for a drawn start.
    :param height_m: body height; ``None`` draws one in ``height_range_m`` at reset.
    :param height_range_m: the band heights are drawn from.
    :param gait: ``walk`` or ``run`` clip; ``auto`` runs above 2 m/s.
    :param segment_s: piece length of ``random`` motion.
    :param go_s: walking time of ``stop_and_go``.
    :param stop_s: standing time of ``stop_and_go``.
    """

    motion: str = "line"
    speed_m_s: float = 1.0
    heading_deg: float = 90.0
    heading_spread_deg: float = 0.0
    start_xy_m: tuple[float, float] | None = None
    start_range_m: tuple[float, float] = (4.0, 8.0)
    start_azimuth_deg: tuple[float, float] = (-30.0, 30.0)
    height_m: float | None = None
    height_range_m: tuple[float, float] = (1.55, 1.95)
    gait: str = "auto"
    segment_s: float = 3.0
    go_s: float = 3.0
    stop_s: float = 2.0

    def __post_init__(self) -> None:
        v.one_of(self.motion, MOTIONS, "motion")
        v.one_of(self.gait, GAITS, "gait")
        v.non_negative(self.speed_m_s, "speed_m_s")
        v.require(self.speed_m_s <= 8.0, "speed_m_s", "people here move at most 8 m/s")
        v.finite(self.heading_deg, "heading_deg")
        v.non_negative(self.heading_spread_deg, "heading_spread_deg")
        if self.start_xy_m is not None:
            v.require(len(self.start_xy_m) == 2, "start_xy_m", "needs (x, y)")
            for c in self.start_xy_m:
                v.finite(c, "start_xy_m")
        v.ordered(*self.start_range_m, "start_range_m")
        v.require(self.start_range_m[0] > 0, "start_range_m", "must be > 0")
        v.require(
            self.start_azimuth_deg[0] <= self.start_azimuth_deg[1], "start_azimuth_deg", "low end above high end"
        )
        if self.height_m is not None:
            v.require(1.0 <= self.height_m <= 2.3, "height_m", f"must lie in [1.0, 2.3] m, got {self.height_m!r}")
        v.ordered(*self.height_range_m, "height_range_m")
        v.require(self.height_range_m[0] >= 1.0, "height_range_m", "must be >= 1.0 m")
        for name in ("segment_s", "go_s", "stop_s"):
            v.positive(getattr(self, name), name)


SCENES = ("outdoor", "lab", "empty")


@dataclass(frozen=True)
class ScenarioConfig:
    """A scene and the people in it.

    :param name: a label for reports.
    :param scene: ``outdoor`` (open ground, poles, trees, a building at distance), ``lab``
        (a room with walls and furniture) or ``empty`` (ground only).
    :param people: one :class:`PersonConfig` per person (may be empty; at most ``MAX_PEOPLE``, 64).
    :param randomize_appearance: randomise colours and lighting for the camera at reset.
    """

    name: str = "custom"
    scene: str = "outdoor"
    people: tuple[PersonConfig, ...] = (PersonConfig(),)
    randomize_appearance: bool = True

    def __post_init__(self) -> None:
        v.one_of(self.scene, SCENES, "scene")
        v.require(isinstance(self.people, tuple), "people", "must be a tuple of PersonConfig")
        v.require(len(self.people) <= MAX_PEOPLE, "people", f"at most {MAX_PEOPLE} people, got {len(self.people)}")
        for p in self.people:
            v.require(isinstance(p, PersonConfig), "people", f"items must be PersonConfig, got {type(p).__name__}")


# --- reward and environment ------------------------------------------------------------------


@dataclass(frozen=True)
class RewardConfig:
    """The reward, consistent with the scan quality Q (``docs/models.md`` §8; see
    :class:`lidar_pitch_env.env.LidarPitchEnv`, section Rewards).

    At each sweep's end, and at truncation for the unfinished tail, every (sweep, person) pair
    pays ``T_sj * q_sj / quality_norm_points_m2``: its in-reach time (s) times its frame's
    quality (points/m^2, 0 unless the frame is complete). Summed over the episode that is
    ``Q * sum(T_sj) / quality_norm_points_m2``, and ``sum(T_sj)`` is the same for every policy on
    a seed: a policy that earns more reward on a seed has a higher Q on it. (The reward v1 paid
    per-step returns and flat per-second bonuses for acquired pairs; a 2 deg/s sweep over a
    narrow band out-earned everyone while catching nobody whole.)

    :param quality_norm_points_m2: the frame quality that counts as 1 per second in reach.
    :param returns_weight: optional shaping, per step, ``returns_weight * (returns on people) /
        returns_norm_points``; 0 by default, which keeps the return exactly proportional to Q
        on a seed (a non-zero weight pays for clipped, incomplete frames: check the ordering).
    :param returns_norm_points: returns that count as 1 in the shaping term.
    """

    quality_norm_points_m2: float = 100.0
    returns_weight: float = 0.0
    returns_norm_points: float = 200.0

    def __post_init__(self) -> None:
        v.positive(self.quality_norm_points_m2, "quality_norm_points_m2")
        v.non_negative(self.returns_weight, "returns_weight")
        v.positive(self.returns_norm_points, "returns_norm_points")


ACTION_TYPES = ("sweep", "voltage")
RAY_MODELS = ("analytic", "bullet")
#: how the ground's top face reaches the camera's image (``EnvConfig.camera_ground``)
CAMERA_GROUND_MODES = ("analytic", "render")
#: environment variable that sets ``EnvConfig.ray_model``'s default, for a whole run and its
#: worker processes (``LIDAR_PITCH_RAY_MODEL=bullet python evaluate.py sweep-speed`` repeats a
#: study as it was measured before ``analytic`` became the default); an explicit value wins
RAY_MODEL_ENV = "LIDAR_PITCH_RAY_MODEL"


def default_ray_model() -> str:
    """``analytic``, or the value of :data:`RAY_MODEL_ENV` when set (checked: a typo is an error)."""
    import os

    value = os.environ.get(RAY_MODEL_ENV, "").strip() or "analytic"
    if value not in RAY_MODELS:
        raise ValueError(f"{RAY_MODEL_ENV}: one of {', '.join(RAY_MODELS)}, got {value!r}")
    return value


@dataclass(frozen=True)
class EnvConfig:
    """The environment's own settings.

    :param control_period_s: one ``step()``: the MCU's command period (the paper's 0.05 s).
    :param physics_hz: rate of the rigid-body and motor simulation (at least 1 kHz).
    :param episode_s: episode length; the episode is truncated after it.
    :param pose_period_s: people's poses are refreshed at this period while rays are cast,
        each batch of rays meeting poses at most half of it old.
    :param action_type: ``sweep`` (range and speed, run by the onboard controller) or
        ``voltage`` (the motor voltage directly).
    :param controller: the onboard controller of ``sweep``: ``eso_is_pid`` (the paper's),
        ``pid`` (plain PID on the ESO's estimate), ``kalman_is_pid`` (Kalman speed estimate),
        ``learned`` (the learned speed controller, ``models/speed_controller.npz``).
    :param max_sweep_s: a pass with no reversal for this long still counts as a sweep for the
        scores (a head that stands still must not hide missed targets).
    :param sweep: mapping of the ``sweep`` action.
    :param reward: reward weights.
    :param initial_pitch_deg: the head's pitch at reset.
    :param ray_model: how rays meet bodies: ``analytic`` (the default: every body a primitive
        intersected in closed form in compiled loops, :mod:`lidar_pitch_env.people.rays`: no
        PyBullet calls and no body moves for rays, about 1.5x faster than ``bullet`` for one
        person and 2x for 32) or ``bullet`` (the reference: PyBullet's ``rayTestBatch``, people's
        bodies moved to their poses before each batch). Hits agree within Bullet's convex-cast
        tolerance, a fraction of a millimetre, except grazing rays (``tests/test_people_rays.py``,
        ``docs/performance.md``); a closed loop can still diverge from the other model's episode.
        The default can be set for a whole run with the environment variable
        ``LIDAR_PITCH_RAY_MODEL`` (:data:`RAY_MODEL_ENV`).
    :param render_workers: processes that render each camera frame together, in column strips
        (this one and ``render_workers - 1`` helpers holding a mirror of the world:
        :mod:`lidar_pitch_env.camera_strips`). The frames are those of one process but for a
        pixel on a triangle's edge now and then (the strips are projected through another
        matrix: measured, 3 pixels in 26 frames); more workers only pay where cores are free (an
        evaluation's episodes already use one core each), hence the default 1.
    :param camera_ground: how the ground's top face reaches the camera's image: ``analytic`` (the
        default: hidden from TinyRenderer and drawn in closed form, one flat colour over the rows
        that see it; the renderer's cost follows the pixels it covers, and the ground covers half
        a frame or more) or ``render`` (the reference: TinyRenderer draws it). The frames agree but
        for a pixel where an object meets the ground at exactly the ground's depth (measured: 8
        pixels in 1,050 frames, never a person's; :mod:`lidar_pitch_env.camera`); a policy that
        reads the image can still part from the reference's episode (docs/performance.md).
    """

    control_period_s: float = 0.05
    physics_hz: float = 1000.0
    episode_s: float = 20.0
    pose_period_s: float = 0.005
    action_type: str = "sweep"
    controller: str = "eso_is_pid"
    max_sweep_s: float = 6.0
    sweep: SweepLimits = field(default_factory=SweepLimits)
    reward: RewardConfig = field(default_factory=RewardConfig)
    initial_pitch_deg: float = 0.0
    ray_model: str = field(default_factory=default_ray_model)
    render_workers: int = 1
    camera_ground: str = "analytic"

    def __post_init__(self) -> None:
        v.positive(self.control_period_s, "control_period_s")
        v.positive(self.physics_hz, "physics_hz")
        v.require(self.physics_hz >= 1000.0, "physics_hz", "physics must run at 1 kHz or finer")
        substeps = self.control_period_s * self.physics_hz
        v.require(
            abs(substeps - round(substeps)) < 1e-6,
            "control_period_s",
            "must be a whole number of physics steps",
        )
        v.positive(self.episode_s, "episode_s")
        v.positive(self.pose_period_s, "pose_period_s")
        v.require(self.pose_period_s <= 0.05, "pose_period_s", "must be at most 50 ms")
        v.one_of(self.action_type, ACTION_TYPES, "action_type")
        v.one_of(self.controller, CONTROLLER_KINDS, "controller")
        v.positive(self.max_sweep_s, "max_sweep_s")
        v.finite(self.initial_pitch_deg, "initial_pitch_deg")
        v.one_of(self.ray_model, RAY_MODELS, "ray_model")
        v.require(isinstance(self.render_workers, int) and not isinstance(self.render_workers, bool)
                  and 1 <= self.render_workers <= 64, "render_workers", f"must be an integer in 1..64, got {self.render_workers!r}")
        v.one_of(self.camera_ground, CAMERA_GROUND_MODES, "camera_ground")

    @property
    def substeps(self) -> int:
        return int(round(self.control_period_s * self.physics_hz))
