"""The scores, version 2: every (sweep, person) pair weighted by its time in reach (``docs/models.md`` §8).

* **Sweep** s: one monotonic pass of the *measured* pitch between two reversals (a reversal is a
  retreat of ``hysteresis`` encoder counts from the running extreme), or ``max_sweep_s`` of no
  reversal. At truncation the pass in progress is scored too (the tail, :meth:`ScanScorer.finish`),
  so the sweeps partition the episode and no time goes unscored.
* **Pair** (s, j) and its **in-reach time** ``T_sj``: the part of the sweep during which person
  j is within the lidar's range, inside its +/-135 deg field, and its vertical band meets the
  mechanical pitch range (judged once per env step, at the step's mid time). Pairs with
  ``T_sj = 0`` are not scored; ``sum_s T_sj`` is the time j spent in reach, the same for every
  policy on a seed.
* **Acquired**: at least one return on j during s. **Complete**: those returns span at least
  ``complete_fraction`` of j's true vertical extent at the sweep's mid time.
* **TAP** = ``sum T_sj [acquired] / sum T_sj``; **integrity** = ``sum T_sj [complete] / sum T_sj``.
* **Density** ``rho_sj``: returns on j in s over j's silhouette area (points/m^2), reported as
  the mean over acquired pairs; ``density_per_s`` is returns on people per second of episode.
* **Deformation** ``delta_sj``: the RMS distance between each of j's returns in s as an assembler
  places it (measured range and encoder angle, no ground truth) and where that body point truly
  is at the sweep's mid time; reported as the mean over complete pairs.
* **Useful ratio**: returns on people over all returns within range.
* **Usable frames per second**: complete pairs per second in reach, ``sum [complete] / sum T_sj``.
* **Scan quality Q** (the headline, points/m^2)::

      q_sj = [complete_sj] rho_sj / (1 + delta_sj / delta_0),    delta_0 = 0.1 m
      Q    = sum T_sj q_sj / sum T_sj

  0 for an episode with no complete frame; undefined (NaN) only when nobody was ever in reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lidar_pitch_device._jit import jit
from lidar_pitch_env.people import Person
from lidar_pitch_env.people.person import AABB_MARGIN_M, PoseBank

#: ``delta_0`` of the scan quality: a frame smeared by this much is worth half its density (m)
DEFORMATION_SCALE_M = 0.1


@dataclass
class SweepResult:
    """One scored sweep: its span and, per person, its in-reach time and what it caught.

    ``quality`` is ``q_sj`` (points/m^2): the frame's density if complete, discounted by its
    deformation; ``deformation_m`` is ``None`` where the frame is not complete.
    """

    start_s: float
    end_s: float
    reach_s: list[float]
    acquired: list[bool]
    complete: list[bool]
    returns: list[int]
    density: list[float]
    deformation_m: list[float | None]
    quality: list[float]

    @property
    def in_reach(self) -> list[bool]:
        """The scored pairs: ``T_sj > 0``."""
        return [t > 0.0 for t in self.reach_s]


@dataclass
class _Buffer:
    times: list[np.ndarray] = field(default_factory=list)
    owner: list[np.ndarray] = field(default_factory=list)
    segment: list[np.ndarray] = field(default_factory=list)
    true_z: list[np.ndarray] = field(default_factory=list)
    local: list[np.ndarray] = field(default_factory=list)
    assembled: list[np.ndarray] = field(default_factory=list)

    def add(self, times, owner, segment, true_z, local, assembled) -> None:
        self.times.append(times)
        self.owner.append(owner)
        self.segment.append(segment)
        self.true_z.append(true_z)
        self.local.append(local)
        self.assembled.append(assembled)

    def split(self, t_s: float) -> dict[str, np.ndarray]:
        """Remove and return everything before ``t_s``."""
        if not self.times:
            return {"times": np.zeros(0), "owner": np.zeros(0, np.int64), "segment": np.zeros(0, np.int64),
                    "true_z": np.zeros(0), "local": np.zeros((0, 3)), "assembled": np.zeros((0, 3))}
        cat = {name: np.concatenate(getattr(self, name)) for name in ("times", "owner", "segment", "true_z", "local", "assembled")}
        before = cat["times"] < t_s
        for name, arr in cat.items():
            setattr(self, name, [arr[~before]])
        return {name: arr[before] for name, arr in cat.items()}


def _mean(values: list[float], cache: dict, name: str) -> float:
    """``np.mean(values)`` (NaN for none), recomputed only when the list (append-only) has grown."""
    if not values:
        return float("nan")
    hit = cache.get(name)
    if hit is None or hit[0] != len(values):
        hit = cache[name] = (len(values), float(np.mean(values)))
    return hit[1]


@jit
def _extreme_before_reversal(values, d, best, h):
    """The index of the new extreme (``d * value`` above ``best``) among ``values``, -1 if none,
    or -2 if the values reverse (fall more than ``h`` behind the extreme so far)."""
    k_best = -1
    for k in range(len(values)):
        a = d * values[k]
        if a > best:
            best, k_best = a, k
        elif best - a > h:
            return -2
    return k_best


class ScanScorer:
    """Running scores of an episode (version 2, ``docs/models.md`` §8).

    Per env step, call :meth:`add_returns`, then :meth:`add_reach`, then :meth:`add_pitch`
    (which scores the sweeps the step finished); at truncation, :meth:`finish` scores the tail.

    :param people: the episode's people (their poses are read at sweep mid times).
    :param pivot_m: the lidar's pivot (world).
    :param range_m: the lidar's (min, max) range.
    :param half_field_rad: half the lidar's in-plane field.
    :param pitch_limits_rad: the mechanical pitch range.
    :param hysteresis_rad: reversal threshold on the measured pitch.
    :param max_sweep_s: a pass with no reversal ends after this long.
    :param complete_fraction: the height fraction that makes a capture complete.
    :param start_s: the episode's start: the first sweep begins here.
    :param fast_path: check whole steps without a reversal at once (the default); ``False``
        segments sample by sample, the reference the fast path must reproduce.
    :param bank: a :class:`~lidar_pitch_env.people.person.PoseBank` of exactly ``people`` (the
        world's, so the paths are not copied twice); default: one made here.
    """

    def __init__(self, people: list[Person], pivot_m: np.ndarray, range_m: tuple[float, float],
                 half_field_rad: float, pitch_limits_rad: tuple[float, float], hysteresis_rad: float,
                 max_sweep_s: float, complete_fraction: float = 0.9, start_s: float = 0.0,
                 fast_path: bool = True, bank: PoseBank | None = None) -> None:
        self.people = people
        self._bank = bank if bank is not None else PoseBank(people)  # every person's reach in one pass
        self.pivot_m = np.asarray(pivot_m, dtype=float)
        self._pivot = tuple(self.pivot_m.tolist())
        self.range_m = range_m
        self.half_field_rad = half_field_rad
        self.pitch_limits_rad = pitch_limits_rad
        self.hysteresis_rad = hysteresis_rad
        self.max_sweep_s = max_sweep_s
        self.complete_fraction = complete_fraction
        self._buffer = _Buffer()
        self._fast = bool(fast_path)
        self._dir = 0
        self._start_s = float(start_s)
        self._start_angle = None
        self._extreme = 0.0
        self._extreme_s = 0.0
        # in-reach intervals (t0, t1, reach per person) not yet consumed by a finished sweep
        self._reach: list[tuple[float, float, list[bool]]] = []
        self.sweeps: list[SweepResult] = []
        #: per complete (sweep, person): the returns as assembled and where those body points
        #: truly are at the sweep's mid time (for deskewing studies)
        self.deformation_records: list[dict[str, np.ndarray | float | int]] = []
        self.reach_s = 0.0  # sum T_sj
        self._acquired_s = 0.0  # sum T_sj [acquired]
        self._complete_s = 0.0  # sum T_sj [complete]
        self._quality_s = 0.0  # sum T_sj q_sj
        self.pairs = 0  # pairs with T_sj > 0
        self.complete_pairs = 0
        self._densities: list[float] = []  # rho_sj of acquired pairs
        self._deformations: list[float] = []  # delta_sj of complete pairs
        self._mean_cache: dict[str, tuple[int, float]] = {}  # name -> (list length, its mean)
        self.target_returns = 0
        self.all_returns = 0
        self.elapsed_s = 0.0
        self._finished = False

    # -- input ------------------------------------------------------------------------------
    def add_returns(self, times_s, owner, segment, true_z, local, assembled) -> None:
        """Returns within range of this step (``owner >= 0`` marks people)."""
        self.all_returns += len(times_s)
        people = owner >= 0
        self.target_returns += int(people.sum())
        if people.any():
            self._buffer.add(times_s[people], owner[people], segment[people], true_z[people], local[people], assembled[people])

    def add_reach(self, t0_s: float, t1_s: float) -> None:
        """Record who is in reach during ``[t0, t1)`` (judged at its mid time)."""
        mid = 0.5 * (t0_s + t1_s)
        ground = self._bank.ground(mid).tolist() if self.people else []
        self._reach.append((t0_s, t1_s, [self._reach_at(p, x, y) for p, (x, y) in zip(self.people, ground)]))

    @property
    def in_reach_now(self) -> int:
        """How many people were in reach during the last step recorded by :meth:`add_reach`."""
        return sum(self._reach[-1][2]) if self._reach else 0

    def add_pitch(self, times_s: np.ndarray, measured_rad: np.ndarray) -> list[SweepResult]:
        """Measured pitch samples of this step; returns the sweeps they finished."""
        finished: list[SweepResult] = []
        h = self.hysteresis_rad
        if self._start_angle is None:
            self._start_angle = float(measured_rad[0])
            self._extreme = self._start_angle
        if self._fast and self._dir != 0 and float(times_s[-1]) - self._start_s < self.max_sweep_s:
            # fast path (most steps): no reversal and no time-out within these samples, found in
            # one compiled pass over the step's samples
            k_best = _extreme_before_reversal(measured_rad, self._dir, self._dir * self._extreme, h)
            if k_best > -2:
                if k_best >= 0:
                    self._extreme, self._extreme_s = float(measured_rad[k_best]), float(times_s[k_best])
                self.elapsed_s = float(times_s[-1])
                return finished
        for t, a in zip(times_s.tolist(), measured_rad.tolist()):
            end = None
            if self._dir == 0:
                if abs(a - self._start_angle) > h:
                    self._dir = 1 if a > self._start_angle else -1
                    self._extreme, self._extreme_s = a, t
            elif (a - self._extreme) * self._dir > 0:
                self._extreme, self._extreme_s = a, t
            elif (self._extreme - a) * self._dir > h:
                end = self._extreme_s
                self._dir = -self._dir
                self._extreme, self._extreme_s = a, t
            if end is None and t - self._start_s >= self.max_sweep_s:
                end = t
            if end is not None and end > self._start_s:
                finished.append(self._finish(self._start_s, end))
                self._start_s = end
        self.elapsed_s = float(times_s[-1])
        return finished

    # -- per sweep --------------------------------------------------------------------------
    def reach(self, person: Person, t_s: float) -> bool:
        """Is the person in reach at ``t_s`` (range, field and vertical band, ``docs/models.md`` §8)?

        Judged on the person's position on the ground (its path), not its swaying pelvis.
        """
        return self._reach_at(person, *person.ground_position(t_s))

    def _reach_at(self, person: Person, x: float, y: float) -> bool:
        """:meth:`reach` of a person whose path point is ``(x, y)``."""
        px, py, h_p = self._pivot  # Python floats: numpy scalars' arithmetic is slower, not different
        rx, ry = x - px, y - py
        d = math.hypot(rx, ry)
        if not (self.range_m[0] <= d <= self.range_m[1]):
            return False
        if abs(math.atan2(ry, rx)) > self.half_field_rad:
            return False
        band_lo = math.atan2(-h_p, d)
        band_hi = math.atan2(person.height_m - h_p, d)
        return band_hi >= self.pitch_limits_rad[0] and band_lo <= self.pitch_limits_rad[1]

    @staticmethod
    def extent(person: Person, t_s: float) -> float:
        """The body's vertical extent at ``t_s`` (its shapes' bounds, the bounds' margin taken off)."""
        lo, hi = person.pose(t_s).aabb
        return float((hi[2] - AABB_MARGIN_M) - max(lo[2] + AABB_MARGIN_M, 0.0))

    def _reach_times(self, start_s: float, end_s: float) -> list[float]:
        """``T_sj`` of each person over ``[start, end]``; drops the intervals wholly before ``end``."""
        times = [0.0] * len(self.people)
        keep = []
        for t0, t1, reach in self._reach:
            overlap = min(t1, end_s) - max(t0, start_s)
            if overlap > 0.0:
                for k, r in enumerate(reach):
                    if r:
                        times[k] += overlap
            if t1 > end_s:
                keep.append((t0, t1, reach))
        self._reach = keep
        return times

    def _finish(self, start_s: float, end_s: float) -> SweepResult:
        pts = self._buffer.split(end_s)
        mid = 0.5 * (start_s + end_s)
        reach_s = self._reach_times(start_s, end_s)
        result = SweepResult(start_s, end_s, reach_s, [], [], [], [], [], [])
        for k, person in enumerate(self.people):
            mine = pts["owner"] == k
            n = int(mine.sum())
            acquired = n > 0
            z = pts["true_z"][mine]
            complete = acquired and float(z.max() - z.min()) >= self.complete_fraction * self.extent(person, mid)
            density = n / person.silhouette_area_m2
            deformation = None
            if complete:
                pose = person.pose(mid)
                truth = person.to_world(pose, pts["segment"][mine], pts["local"][mine])
                err = pts["assembled"][mine] - truth
                deformation = math.sqrt(float(np.sum(err * err)) / n)
                self.deformation_records.append(
                    {"person": k, "mid_s": mid, "end_s": end_s, "times_s": pts["times"][mine],
                     "assembled": pts["assembled"][mine], "truth_at_mid": truth}
                )
            quality = density / (1.0 + deformation / DEFORMATION_SCALE_M) if complete else 0.0
            t = reach_s[k]
            if t > 0.0:  # pairs out of reach for the whole sweep are not scored
                self.pairs += 1
                self.reach_s += t
                self._acquired_s += t * acquired
                self._complete_s += t * complete
                self._quality_s += t * quality
                if acquired:
                    self._densities.append(density)
                if complete:
                    self.complete_pairs += 1
                    self._deformations.append(deformation)
            result.acquired.append(acquired)
            result.complete.append(complete)
            result.returns.append(n)
            result.density.append(density)
            result.deformation_m.append(deformation)
            result.quality.append(quality)
        self.sweeps.append(result)
        return result

    def finish(self, end_s: float) -> list[SweepResult]:
        """Score the tail: the pass in progress at truncation (``[]`` if it has no duration).

        Call once, at the episode's end; later samples are not scored.
        """
        if self._finished:
            return []
        self._finished = True
        self.elapsed_s = max(self.elapsed_s, float(end_s))
        if end_s <= self._start_s:
            return []
        tail = self._finish(self._start_s, float(end_s))
        self._start_s = float(end_s)
        return [tail]

    # -- output -----------------------------------------------------------------------------
    def scores(self) -> dict[str, float]:
        """The running scores; NaN where nothing defines them yet."""
        nan = float("nan")
        t = self.reach_s
        return {
            "scan_quality": self._quality_s / t if t > 0 else nan,
            "tap": self._acquired_s / t if t > 0 else nan,
            "integrity": self._complete_s / t if t > 0 else nan,
            "usable_frames_per_s": self.complete_pairs / t if t > 0 else nan,
            "density": _mean(self._densities, self._mean_cache, "density"),
            "density_per_s": self.target_returns / self.elapsed_s if self.elapsed_s > 0 else nan,
            "useful_ratio": self.target_returns / self.all_returns if self.all_returns else nan,
            "deformation": _mean(self._deformations, self._mean_cache, "deformation"),
            "sweeps": float(len(self.sweeps)),
            "in_reach": float(self.pairs),
            "in_reach_s": t,
        }
