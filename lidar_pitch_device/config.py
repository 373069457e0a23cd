"""The scanner's configuration: lidar, motor, head, encoder, camera, and the sweep command's limits.

What a policy may know about the device it commands (its calibration and limits), apart from the
simulator. Every configuration is a frozen dataclass, validated on construction: a bad value
raises ``ValueError`` whose message starts with the field's name. Units are in the field names
(``_m``, ``_s``, ``_deg``, ``_hz``, ``_v``...). Angles are given in degrees at this edge and
converted to radians inside the code. Symbols follow ``docs/models.md``: ``h_p`` is the pivot
height, ``T`` the lidar's scan period, ``sigma`` the range noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lidar_pitch_device import validate as v

# --- the lidar -------------------------------------------------------------------------------

#: The SICK LMS111-10100 modes: angular resolution (deg) -> scan frequency (Hz).
LMS111_MODES: dict[float, float] = {0.5: 50.0, 0.25: 25.0}


@dataclass(frozen=True)
class LidarConfig:
    """SICK LMS111-10100 (defaults): 270 deg field, 0.5 deg at 50 Hz or 0.25 deg at 25 Hz.

    :param resolution_deg: angular step between beams; 0.5 (50 Hz) or 0.25 (25 Hz).
    :param field_of_view_deg: the in-plane field, centred straight ahead.
    :param range_min_m: closer returns are dropped (no return).
    :param range_max_m: farther returns are dropped (no return).
    :param noise_sigma_m: statistical range error (1 sigma).
    :param systematic_error_max_m: bound of the systematic range error, drawn once per episode
        uniformly in ``[-max, +max]``.
    :param sweep_fraction: the fraction of the scan period ``T`` in which the mirror sweeps the
        field (the LMS111 sweeps 270 of 360 degrees: 0.75).
    """

    resolution_deg: float = 0.5
    field_of_view_deg: float = 270.0
    range_min_m: float = 0.5
    range_max_m: float = 20.0
    noise_sigma_m: float = 0.012
    systematic_error_max_m: float = 0.030
    sweep_fraction: float = 0.75

    def __post_init__(self) -> None:
        v.require(
            self.resolution_deg in LMS111_MODES,
            "resolution_deg",
            f"the LMS111 has resolutions {sorted(LMS111_MODES)} deg, got {self.resolution_deg!r}",
        )
        v.positive(self.field_of_view_deg, "field_of_view_deg")
        v.require(self.field_of_view_deg <= 270.0, "field_of_view_deg", "the LMS111 sees at most 270 deg")
        v.ordered(self.range_min_m, self.range_max_m, "range_min_m/range_max_m")
        v.require(self.range_min_m >= 0, "range_min_m", "must be >= 0")
        v.non_negative(self.noise_sigma_m, "noise_sigma_m")
        v.non_negative(self.systematic_error_max_m, "systematic_error_max_m")
        v.require(0 < self.sweep_fraction <= 1, "sweep_fraction", "must lie in (0, 1]")

    @property
    def scan_frequency_hz(self) -> float:
        return LMS111_MODES[self.resolution_deg]

    @property
    def scan_period_s(self) -> float:
        return 1.0 / self.scan_frequency_hz

    @property
    def num_beams(self) -> int:
        return int(round(self.field_of_view_deg / self.resolution_deg)) + 1


# --- the motor, gearbox, head and encoder ----------------------------------------------------


@dataclass(frozen=True)
class MotorConfig:
    """DC servo motor with gearbox driving the pitch joint.

    Electrical: ``L di/dt = u - R i - k_e w_m``; mechanical (motor side):
    ``J_m dw_m/dt = k_t i - b_m w_m - tau_c,m sign(w_m) - tau_gear / N``. The gear couples the motor
    to the output through a dead band of width ``backlash_deg`` and a stiffness (see
    :mod:`lidar_pitch_env.motor`).

    :param supply_v: supply voltage; the commanded voltage saturates at +/- this.
    :param current_limit_a: the driver's current limit (its current loop clamps the armature).
    :param dead_zone_v: driver dead zone; ``|u|`` below it gives no voltage, above it the
        voltage is ``u - sign(u) dead_zone_v``.
    :param resistance_ohm: armature resistance ``R``.
    :param inductance_h: armature inductance ``L`` (electrical time constant ``L/R``).
    :param torque_constant_nm_a: ``k_t`` (= back-EMF constant ``k_e`` in SI units).
    :param rotor_inertia_kg_m2: ``J_m``, rotor plus first gear stage, at the motor shaft.
    :param viscous_friction_nm_s: ``b_m`` at the motor shaft.
    :param coulomb_friction_nm: Coulomb friction at the motor shaft.
    :param gear_ratio: ``N``, motor turns per output turn.
    :param backlash_deg: total gear clearance at the output.
    :param gear_stiffness_nm_rad: stiffness of the engaged gear mesh at the output.
    :param gear_damping_nm_s_rad: damping of the engaged gear mesh at the output.
    :param output_viscous_friction_nm_s: bearing friction at the output.
    :param parameter_spread: per-episode relative spread of resistance, friction and torque
        constant (uniform in ``[1 - s, 1 + s]``): the unit-to-unit variation that, with backlash,
        defeats open-loop control.
    """

    supply_v: float = 24.0
    current_limit_a: float = 3.0
    dead_zone_v: float = 0.4
    resistance_ohm: float = 2.0
    inductance_h: float = 1.0e-3
    torque_constant_nm_a: float = 0.03
    rotor_inertia_kg_m2: float = 3.0e-6
    viscous_friction_nm_s: float = 2.0e-6
    coulomb_friction_nm: float = 2.0e-3
    gear_ratio: float = 100.0
    backlash_deg: float = 0.5
    gear_stiffness_nm_rad: float = 300.0
    gear_damping_nm_s_rad: float = 0.8
    output_viscous_friction_nm_s: float = 0.02
    parameter_spread: float = 0.1

    def __post_init__(self) -> None:
        for name in (
            "supply_v",
            "current_limit_a",
            "resistance_ohm",
            "inductance_h",
            "torque_constant_nm_a",
            "rotor_inertia_kg_m2",
            "gear_ratio",
            "gear_stiffness_nm_rad",
        ):
            v.positive(getattr(self, name), name)
        for name in (
            "dead_zone_v",
            "viscous_friction_nm_s",
            "coulomb_friction_nm",
            "backlash_deg",
            "gear_damping_nm_s_rad",
            "output_viscous_friction_nm_s",
            "parameter_spread",
        ):
            v.non_negative(getattr(self, name), name)
        v.require(self.dead_zone_v < self.supply_v, "dead_zone_v", "must be below supply_v")
        v.require(self.parameter_spread < 0.5, "parameter_spread", "must be below 0.5")


@dataclass(frozen=True)
class HeadConfig:
    """The pitching head: pivot, mass properties and the sensors' mounting.

    Head frame: origin on the pitch axis, x forward, z up at zero pitch, rotating about y.
    Positive pitch tilts the scan plane up in front (docs/models.md, frames and signs).

    :param pivot_height_m: ``h_p``, height of the pitch axis above the ground.
    :param mass_kg: head mass (LMS111 1.1 kg, camera and bracket).
    :param com_offset_m: centre of mass in the head frame (x forward, z up); its offset from
        the axis makes gravity load the motor.
    :param size_m: the head's box (x, y, z) for its inertia and its picture.
    :param lidar_offset_m: lidar optical centre in the head frame (the lever arm ``r``).
    :param camera_offset_m: camera optical centre in the head frame.
    :param pitch_limits_deg: mechanical end stops.
    :param end_stop_stiffness_nm_rad: stiffness of the end stops.
    """

    pivot_height_m: float = 0.6
    mass_kg: float = 1.5
    com_offset_m: tuple[float, float, float] = (0.03, 0.0, 0.05)
    size_m: tuple[float, float, float] = (0.11, 0.11, 0.16)
    lidar_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_offset_m: tuple[float, float, float] = (0.05, 0.0, 0.09)
    pitch_limits_deg: tuple[float, float] = (-45.0, 60.0)
    end_stop_stiffness_nm_rad: float = 2000.0

    def __post_init__(self) -> None:
        v.positive(self.pivot_height_m, "pivot_height_m")
        v.positive(self.mass_kg, "mass_kg")
        for name in ("com_offset_m", "size_m", "lidar_offset_m", "camera_offset_m"):
            vec = getattr(self, name)
            v.require(len(vec) == 3, name, "needs three components (x, y, z)")
            for c in vec:
                v.finite(c, name)
        for c in self.size_m:
            v.positive(c, "size_m")
        v.require(len(self.pitch_limits_deg) == 2, "pitch_limits_deg", "needs (low, high)")
        v.ordered(*self.pitch_limits_deg, "pitch_limits_deg")
        v.require(
            -90 < self.pitch_limits_deg[0] and self.pitch_limits_deg[1] < 90,
            "pitch_limits_deg",
            "must lie within (-90, 90) deg",
        )
        v.positive(self.end_stop_stiffness_nm_rad, "end_stop_stiffness_nm_rad")


@dataclass(frozen=True)
class EncoderConfig:
    """Incremental encoder on the output shaft.

    :param counts_per_turn: quantisation at the output (4096: 0.088 deg a count).
    :param zero_offset_max_deg: assembly error: the encoder's zero differs from the true level
        by an offset drawn once per episode uniformly in ``[-max, +max]``.
    """

    counts_per_turn: int = 4096
    zero_offset_max_deg: float = 0.3

    def __post_init__(self) -> None:
        v.require(
            isinstance(self.counts_per_turn, int) and self.counts_per_turn >= 16,
            "counts_per_turn",
            f"must be an integer >= 16, got {self.counts_per_turn!r}",
        )
        v.non_negative(self.zero_offset_max_deg, "zero_offset_max_deg")


@dataclass(frozen=True)
class CameraConfig:
    """RGB camera rigidly on the head, rendered with PyBullet's CPU renderer (TinyRenderer).

    :param width_px: image width.
    :param height_px: image height.
    :param horizontal_fov_deg: horizontal field of view.
    :param near_m: near clipping plane.
    :param far_m: far clipping plane.
    :param min_box_pixels: a person is "in view" with at least this many visible pixels.
    :param frame_rate_hz: frames per second. A frame is taken at reset and then at the end of
        every step at which one is due (at most one a step); between frames ``obs["image"]``
        holds the last one and ``obs["image_age_s"]`` says how old it is. The default, the
        control rate, gives a new frame every step.
    """

    width_px: int = 320
    height_px: int = 240
    horizontal_fov_deg: float = 70.0
    near_m: float = 0.1
    far_m: float = 40.0
    min_box_pixels: int = 20
    frame_rate_hz: float = 20.0

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px", "min_box_pixels"):
            val = getattr(self, name)
            v.require(isinstance(val, int) and val > 0, name, f"must be a positive integer, got {val!r}")
        v.require(0 < self.horizontal_fov_deg < 170, "horizontal_fov_deg", "must lie in (0, 170)")
        v.ordered(self.near_m, self.far_m, "near_m/far_m")
        v.require(self.near_m > 0, "near_m", "must be > 0")
        v.positive(self.frame_rate_hz, "frame_rate_hz")


@dataclass(frozen=True)
class DeviceConfig:
    """The whole scanner: head, motor, encoder, lidar and camera."""

    head: HeadConfig = field(default_factory=HeadConfig)
    motor: MotorConfig = field(default_factory=MotorConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


# --- the sweep command ---------------------------------------------------------------------

@dataclass(frozen=True)
class SweepLimits:
    """What the ``sweep`` action maps onto: ``[-1, 1]`` -> the pitch range and speed bands.

    :param pitch_range_deg: the full default scan range (also the search sweep).
    :param speed_deg_s: the commanded pitch-speed band.
    """

    pitch_range_deg: tuple[float, float] = (-20.0, 30.0)
    speed_deg_s: tuple[float, float] = (2.0, 60.0)

    def __post_init__(self) -> None:
        v.ordered(*self.pitch_range_deg, "pitch_range_deg")
        v.ordered(*self.speed_deg_s, "speed_deg_s")
        v.require(self.speed_deg_s[0] > 0, "speed_deg_s", "must be > 0")
