"""The Lidar motion control strategy's models (paper §4.1–4.2, docs/models.md §2–3).

* :func:`bionic_range`: the pitch range that covers a person (paper Eq. 8).
* :func:`matching_speed`: the minimum matching pitch speed (paper Eqs. 9–19, **reconstructed**
  in docs/models.md §3: the paper's own formula was lost with its equations).
* :func:`brute_force_speed`: the same need found by marching the target and the swept plane in
  time, the check that the closed form is conservative (never slower than needed).
* :class:`PassTracker` and :func:`pass_speed`: the partial-pass rule, an extension of ours (not
  the paper's): a pass that cannot cover the commanded range is finished at the top speed
  (docs/models.md §3.6).

Angles in radians, distances in metres, speeds in m/s and rad/s.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from lidar_pitch_device import validate as v

EYE_FIELD_RAD = math.radians(124.0)  # the human eye's field (paper §4.1): the widest range


@dataclass(frozen=True)
class RangeModel:
    """Constants of the bionic range model (docs/models.md §2).

    :param person_height_max_m: ``H_max``, the tallest person to cover.
    :param margin_rad: ``m``, added at both ends to absorb tracking error.
    :param max_width_rad: never wider than the eye-like 124 deg.
    """

    person_height_max_m: float = 1.9
    margin_rad: float = math.radians(1.0)
    max_width_rad: float = EYE_FIELD_RAD

    def __post_init__(self) -> None:
        v.positive(self.person_height_max_m, "person_height_max_m")
        v.non_negative(self.margin_rad, "margin_rad")
        v.positive(self.max_width_rad, "max_width_rad")


@dataclass(frozen=True)
class SpeedModel:
    """Constants of the minimum matching speed model (docs/models.md §3).

    ``k``, ``delta_max_m`` and the floor ``speed_min_rad_s`` are fitted on tuning seeds in two
    stages. (1) The pitch-speed study (``python evaluate.py sweep-speed``, its defaults: tuning seeds
    100-159, evaluation seeds 1000-1059, pitch speeds 3,5,8,12,15,18,21,24,27,40,60) keeps the
    triples whose omega* lies in the band of fixed pitch speeds within 10 % of the best scan
    quality Q for the most target speeds: 24 triples reach all three (1, 3, 5 m/s), all with
    ``delta_max`` = 4.441 m. (2) ``python -m experiments.tune_speed_model`` (tuning seeds 100-119)
    runs each of them in the closed loop (``cascade-oracle`` on the comparison's five scenarios)
    and keeps the best mean Q relative to the scenario's mean: k = 0.25, omega_min = 6 deg/s
    (``docs/reports/speed-tiebreak``). On the study's evaluation seeds its omega* (7.9, 13.8, 20.7
    deg/s) lies inside the bands for 1, 3 and 5 m/s. ``delta_max`` is the target's displacement
    while the plane crosses it, 4.44 m (an RMS smear of about 1.3 m, the longest of the study's
    grid): Q changes little with the speed while frames complete (docs/models.md §8.9), so the
    band is where frames complete and the slowest of those wins. With these constants the deformation
    need sets omega* for every decision of the study's evaluation seeds at 3 and 5 m/s, and at 1 m/s
    for 42 % (the floor for the rest); k = 1 (the study's own tie-break, by omega*'s distance to the
    best speeds, shipped in session 12) let the capture need ask for up to the 60 deg/s ceiling
    whenever a 2-4 m/s walker was classed at 3-6 m (its shortest way out of reach taken as towards
    the scanner), which cost ``paper-random`` 4.8 points of Q on the tuning seeds.

    :param k: sweeps of the target's band wanted before it can leave reach.
    :param delta_max_m: ``delta_max``, the largest smear of the target while the plane crosses it.
    :param range_min_m: ``R_min`` of the lidar.
    :param range_max_m: ``R_max`` of the lidar.
    :param speed_min_rad_s: ``omega_min``.
    :param speed_max_rad_s: ``omega_max``.
    :param exit_min_m: the least exit length ``L_exit`` the capture need is worked out with.
    """

    k: float = 0.25
    delta_max_m: float = 4.441
    range_min_m: float = 0.5
    range_max_m: float = 20.0
    speed_min_rad_s: float = math.radians(6.0)
    speed_max_rad_s: float = math.radians(60.0)
    exit_min_m: float = 0.01

    def __post_init__(self) -> None:
        v.positive(self.k, "k")
        v.positive(self.exit_min_m, "exit_min_m")
        v.positive(self.delta_max_m, "delta_max_m")
        v.ordered(self.range_min_m, self.range_max_m, "range_min_m/range_max_m")
        v.ordered(self.speed_min_rad_s, self.speed_max_rad_s, "speed_min_rad_s/speed_max_rad_s")
        v.require(self.speed_min_rad_s > 0, "speed_min_rad_s", "must be > 0")


def target_band(distance_m: float, lidar_height_m: float, person_height_m: float) -> tuple[float, float]:
    """``(theta_1, theta_2)``: the elevations of a person's feet and head seen from the lidar.

    ``theta_1 = -atan(l_1 / d)``, ``theta_2 = atan(l_2 / d)`` with ``l_1 = h_lidar`` (feet on the
    ground) and ``l_2 = H - h_lidar`` (paper Eq. 8).
    """
    v.positive(distance_m, "distance_m")
    l1 = lidar_height_m
    l2 = person_height_m - lidar_height_m
    return -math.atan(l1 / distance_m), math.atan(l2 / distance_m)


def bionic_range(distance_lo_m: float | None, lidar_height_m: float, limits_rad: tuple[float, float],
                 full_range_rad: tuple[float, float], model: RangeModel = RangeModel()) -> tuple[float, float]:
    """The commanded pitch range ``[theta_1 - m, theta_2 + m]`` (paper Eq. 8, docs/models.md §2).

    ``distance_lo_m`` is the lower bound ``d_lo`` of the distance class (the widest band); ``None``
    (no target) gives ``full_range_rad``. The range is clamped to the mechanism's ``limits_rad``
    and never wider than ``model.max_width_rad`` (the eye's 124 deg), trimmed about its middle.
    """
    if distance_lo_m is None:
        return full_range_rad
    theta1, theta2 = target_band(max(distance_lo_m, 1e-3), lidar_height_m, model.person_height_max_m)
    lo, hi = theta1 - model.margin_rad, theta2 + model.margin_rad
    if hi - lo > model.max_width_rad:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * model.max_width_rad, mid + 0.5 * model.max_width_rad
    return max(lo, limits_rad[0]), min(hi, limits_rad[1])


def exit_length(distance_m: float, model: SpeedModel) -> float:
    """``L_exit = min(R_max - d, d - R_min)``: the shortest way out of reach (floored at ``model.exit_min_m``)."""
    return max(min(model.range_max_m - distance_m, distance_m - model.range_min_m), model.exit_min_m)


def speed_needs(range_rad: tuple[float, float], target_speed_m_s: float, distance_m: float,
                model: SpeedModel = SpeedModel()) -> tuple[float, float]:
    """The two needs of the matching speed model (rad/s): ``(omega_a, omega_b)``.

    (a) capture before the target leaves: ``omega_a = k (theta_2 - theta_1) v / L_exit`` (``k``
    passes of the range in the dwell time ``L_exit / v``); (b) bounded deformation: ``omega_b = v
    dphi / delta_max``, ``dphi`` the band the plane must cross on the target. docs/models.md takes
    the target's own band ``atan(l_2/d) + atan(l_1/d)``; a target walking *towards* the scanner grows
    its band during the sweep, so here ``dphi`` is the commanded range ``theta_2 - theta_1`` (the
    target's band plus margins, which holds the target while the range covers it): conservative,
    as the brute-force check requires.
    """
    v.non_negative(target_speed_m_s, "target_speed_m_s")
    width = range_rad[1] - range_rad[0]
    omega_a = model.k * width * target_speed_m_s / exit_length(distance_m, model)
    omega_b = target_speed_m_s * width / model.delta_max_m
    return omega_a, omega_b


def binding_need(range_rad: tuple[float, float], target_speed_m_s: float, distance_m: float,
                 model: SpeedModel = SpeedModel()) -> str:
    """Which bound sets ``omega*``: ``"capture"`` (a), ``"deformation"`` (b), ``"floor"`` or ``"ceiling"``."""
    omega_a, omega_b = speed_needs(range_rad, target_speed_m_s, distance_m, model)
    need = max(omega_a, omega_b)
    if need <= model.speed_min_rad_s:
        return "floor"
    if need >= model.speed_max_rad_s:
        return "ceiling"
    return "capture" if omega_a >= omega_b else "deformation"


def matching_speed(range_rad: tuple[float, float], target_speed_m_s: float, distance_m: float,
                   lidar_height_m: float, person_height_m: float, model: SpeedModel = SpeedModel()) -> float:
    """The minimum matching pitch speed ``omega*`` (docs/models.md §3, reconstructed):
    ``omega* = clamp(max(omega_a, omega_b), omega_min, omega_max)`` (:func:`speed_needs`): the
    slowest sweep, hence the densest cloud, that still captures the target and keeps its smear
    under ``delta_max``. Perception gives classes: pass the speed class's upper bound for ``v`` and
    ``d_lo`` for ``d``. (``lidar_height_m`` and ``person_height_m`` are kept for the signature the
    callers share with :func:`brute_force_speed`.)
    """
    omega_a, omega_b = speed_needs(range_rad, target_speed_m_s, distance_m, model)
    return min(max(omega_a, omega_b, model.speed_min_rad_s), model.speed_max_rad_s)


def brute_force_speed(range_rad: tuple[float, float], target_speed_m_s: float, distance_m: float,
                      lidar_height_m: float, person_height_m: float, model: SpeedModel = SpeedModel(),
                      heading_rad: float | None = None, dt_s: float = 1e-3) -> float:
    """The slowest pitch speed that meets both needs, found by marching time (no closed form).

    The target starts at ``distance_m`` straight ahead and walks at ``heading_rad`` relative to
    the line of sight (default: straight out of reach by the shortest way); the plane sweeps
    ``range_rad`` back and forth from its low end. A speed is enough when (a) ``k`` passes over
    the range (``k`` may be fractional: the same meaning as in :func:`speed_needs`) finish while
    the target is in reach, and (b) every crossing of the target's own band (as it is at that
    time) takes at most ``delta_max / v``. Bisection on the speed.
    """
    if target_speed_m_s == 0:
        return model.speed_min_rad_s
    if heading_rad is None:
        heading_rad = 0.0 if model.range_max_m - distance_m < distance_m - model.range_min_m else math.pi
    vx = target_speed_m_s * math.cos(heading_rad)
    vy = target_speed_m_s * math.sin(heading_rad)
    lo_r, hi_r = range_rad
    width = hi_r - lo_r

    def enough(omega: float) -> bool:
        t, t_needed = 0.0, model.k * width / omega  # k passes of the range
        while True:
            x, y = distance_m + vx * t, vy * t
            d = math.hypot(x, y)
            if not (model.range_min_m <= d <= model.range_max_m):
                return False
            theta1, theta2 = target_band(d, lidar_height_m, person_height_m)
            crossing_s = (min(theta2, hi_r) - max(theta1, lo_r)) / omega
            if crossing_s * target_speed_m_s > model.delta_max_m * (1 + 1e-9):
                return False
            if t >= t_needed:
                return True
            t += dt_s

    lo, hi = model.speed_min_rad_s, model.speed_max_rad_s
    if enough(lo):
        return lo
    if not enough(hi):
        return hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if enough(mid) else (mid, hi)
    return hi


class PassTracker:
    """The pass of the measured pitch in progress: its direction and the angle it began at.

    A pass is a monotonic run of the encoder angle, as the scores cut sweeps (docs/models.md §8).
    A reversal is taken once the angle has come back ``hysteresis_rad`` from its extreme, so one
    encoder count or the gear's backlash does not make one; the new pass begins at that extreme.
    Until the head has moved ``hysteresis_rad`` from where it was first seen, the direction is 0.

    >>> import math
    >>> t = PassTracker()
    >>> t.update([math.radians(a) for a in (0.0, 1.0, 5.0, 9.0, 8.0, 6.0)])
    >>> t.direction, round(math.degrees(t.start_rad), 1), round(math.degrees(t.angle_rad), 1)
    (-1, 9.0, 6.0)

    :param hysteresis_rad: how far back from its extreme the angle must come to be a reversal.
    """

    def __init__(self, hysteresis_rad: float = math.radians(0.3)) -> None:
        v.positive(hysteresis_rad, "hysteresis_rad")
        self.hysteresis_rad = float(hysteresis_rad)
        self.reset()

    def reset(self) -> None:
        """Forget the head: no angle seen yet."""
        self.direction = 0
        self.start_rad: float | None = None
        self.angle_rad: float | None = None
        self._lo = self._hi = self._extreme = math.nan

    def update(self, samples_rad: Iterable[float]) -> None:
        """Follow the encoder's samples in time order (e.g. the 1 ms samples of a step)."""
        h = self.hysteresis_rad
        for a in samples_rad:
            a = float(a)
            v.finite(a, "samples_rad")
            if self.angle_rad is None:
                self.start_rad, self._lo, self._hi = a, a, a
            elif self.direction == 0:
                self._lo, self._hi = min(self._lo, a), max(self._hi, a)
                if a - self._lo > h:
                    self.direction, self.start_rad, self._extreme = 1, self._lo, a
                elif self._hi - a > h:
                    self.direction, self.start_rad, self._extreme = -1, self._hi, a
            elif (a - self._extreme) * self.direction > 0:
                self._extreme = a
            elif (self._extreme - a) * self.direction > h:
                self.direction, self.start_rad, self._extreme = -self.direction, self._extreme, a
            self.angle_rad = a


def pass_speed(range_rad: tuple[float, float], speed_rad_s: float, tracker: PassTracker, tol_rad: float,
               top_speed_rad_s: float, cover_rad: tuple[float, float] | None = None) -> float:
    """The partial-pass rule: the speed to command for the pass in progress.

    A pass completes a target's frame only if it began at or beyond the end of the target's band
    it leaves from. One that began inside (a new plan arrived mid-pass, or the first pass of an
    episode) cannot: every second it lasts is in-reach time without a usable frame. So it is
    finished at ``top_speed_rad_s``, as is the transit of a head outside the commanded range
    ``range_rad`` towards it; the pass after the turn-around runs at the planned ``speed_rad_s``.
    ``cover_rad`` is the band a pass must cover to be worth its planned speed: with several
    targets, the farthest one's (the bands of people on the ground nest, the farthest innermost),
    so that a pass that still completes a far target is not hurried; ``None``: the range itself.
    ``tol_rad`` is how far inside an end a pass may begin and still count as covering (the
    turn-arounds stop short of the ends by a fraction of a degree). Returns ``speed_rad_s`` while
    the tracker has no direction yet.
    """
    if tracker.direction == 0 or tracker.angle_rad is None or tracker.start_rad is None:
        return speed_rad_s
    lo, hi = range_rad
    c_lo, c_hi = cover_rad if cover_rad is not None else range_rad
    a, s = tracker.angle_rad, tracker.start_rad
    if tracker.direction > 0:
        fast = a < lo or s > c_lo + tol_rad
    else:
        fast = a > hi or s < c_hi - tol_rad
    return max(speed_rad_s, top_speed_rad_s) if fast else speed_rad_s
