"""The paper's scores, computed per sweep (docs/models.md §8).

* Sweep: one monotonic pass of the *measured* pitch between two reversals (a reversal is a
  retreat of ``hysteresis`` encoder counts from the running extreme), or ``max_sweep_s`` of no
  reversal.
* In reach: at the sweep's mid time the person is within the lidar's range, within its
  +/-135 deg field, and the person's vertical band meets the mechanical pitch range.
* Acquired: at least one return on the person during the sweep. **TAP** = acquired / in reach.
* Complete: the sweep's returns on the person span at least ``complete_fraction`` of its
  true height, the body's vertical extent at the sweep's mid time (a runner leaning forward or
  in flight is shorter than standing). **Integrity** = complete / in reach.
* **Density**: returns on the person per acquired sweep over its silhouette area (points/m^2);
  ``density_per_s`` is returns on targets per second of episode.
* **Useful ratio**: returns on people over all returns within range.
* **Deformation**: over complete sweeps, the RMS distance between each return on a person as an
  assembler places it (measured range and encoder angle, no ground truth) and where that body
  point truly is at the sweep's mid time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lidar_pitch_env.people import Person
from lidar_pitch_env.people.person import AABB_MARGIN_M


@dataclass
class SweepResult:
    """One finished sweep: its span and, per person, what it caught."""

    start_s: float
    end_s: float
    in_reach: list[bool]
    acquired: list[bool]
    complete: list[bool]
    returns: list[int]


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


class ScanScorer:
    """Running scores of an episode.

    :param people: the episode's people (their poses are read at sweep mid times).
    :param pivot_m: the lidar's pivot (world).
    :param range_m: the lidar's (min, max) range.
    :param half_field_rad: half the lidar's in-plane field.
    :param pitch_limits_rad: the mechanical pitch range.
    :param hysteresis_rad: reversal threshold on the measured pitch.
    :param max_sweep_s: a pass with no reversal ends after this long.
    :param complete_fraction: the height fraction that makes a capture complete.
    """

    def __init__(self, people: list[Person], pivot_m: np.ndarray, range_m: tuple[float, float],
                 half_field_rad: float, pitch_limits_rad: tuple[float, float], hysteresis_rad: float,
                 max_sweep_s: float, complete_fraction: float = 0.9) -> None:
        self.people = people
        self.pivot_m = np.asarray(pivot_m, dtype=float)
        self.range_m = range_m
        self.half_field_rad = half_field_rad
        self.pitch_limits_rad = pitch_limits_rad
        self.hysteresis_rad = hysteresis_rad
        self.max_sweep_s = max_sweep_s
        self.complete_fraction = complete_fraction
        self._buffer = _Buffer()
        self._fast = True  # whole-step check for steps without a reversal (tests compare both paths)
        self._dir = 0
        self._start_s = 0.0
        self._start_angle = None
        self._extreme = 0.0
        self._extreme_s = 0.0
        self.sweeps: list[SweepResult] = []
        #: per complete (sweep, person): the returns as assembled and where those body points
        #: truly are at the sweep's mid time (for deskewing studies)
        self.deformation_records: list[dict[str, np.ndarray | float | int]] = []
        self.in_reach = 0
        self.acquired = 0
        self.complete = 0
        self._density_sum = 0.0
        self._deform_sq = 0.0
        self._deform_n = 0
        self.target_returns = 0
        self.all_returns = 0
        self.elapsed_s = 0.0

    # -- input ------------------------------------------------------------------------------
    def add_returns(self, times_s, owner, segment, true_z, local, assembled) -> None:
        """Returns within range of this step (``owner >= 0`` marks people)."""
        self.all_returns += len(times_s)
        people = owner >= 0
        self.target_returns += int(people.sum())
        if people.any():
            self._buffer.add(times_s[people], owner[people], segment[people], true_z[people], local[people], assembled[people])

    def add_pitch(self, times_s: np.ndarray, measured_rad: np.ndarray) -> list[SweepResult]:
        """Measured pitch samples of this step; returns the sweeps they finished."""
        finished: list[SweepResult] = []
        h = self.hysteresis_rad
        if self._start_angle is None:
            self._start_angle = float(measured_rad[0])
            self._extreme = self._start_angle
            self._start_s = float(times_s[0])
        if self._fast and self._dir != 0 and float(times_s[-1]) - self._start_s < self.max_sweep_s:
            # fast path (most steps): no reversal and no time-out within these samples; a plain
            # loop over a step's 50 samples beats numpy's per-call overhead
            d = self._dir
            values = measured_rad.tolist()
            best, k_best = d * self._extreme, -1
            for k, a in enumerate(values):
                if d * a > best:
                    best, k_best = d * a, k
                elif best - d * a > h:
                    break  # a reversal: the general path below
            else:
                if k_best >= 0:
                    self._extreme, self._extreme_s = values[k_best], float(times_s[k_best])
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
        """Is the person in reach at ``t_s`` (range, field and vertical band, docs/models.md §8)?"""
        pose = person.pose(t_s)
        rel = pose.root_position - self.pivot_m
        d = float(math.hypot(rel[0], rel[1]))
        if not (self.range_m[0] <= d <= self.range_m[1]):
            return False
        if abs(math.atan2(rel[1], rel[0])) > self.half_field_rad:
            return False
        h_p = self.pivot_m[2]
        band_lo = math.atan2(-h_p, d)
        band_hi = math.atan2(person.height_m - h_p, d)
        return band_hi >= self.pitch_limits_rad[0] and band_lo <= self.pitch_limits_rad[1]

    @staticmethod
    def extent(person: Person, t_s: float) -> float:
        """The body's vertical extent at ``t_s`` (its shapes' bounds, the bounds' margin taken off)."""
        lo, hi = person.pose(t_s).aabb
        return float((hi[2] - AABB_MARGIN_M) - max(lo[2] + AABB_MARGIN_M, 0.0))

    def _finish(self, start_s: float, end_s: float) -> SweepResult:
        pts = self._buffer.split(end_s)
        mid = 0.5 * (start_s + end_s)
        result = SweepResult(start_s, end_s, [], [], [], [])
        for k, person in enumerate(self.people):
            mine = pts["owner"] == k
            n = int(mine.sum())
            reach = self.reach(person, mid)
            acquired = n > 0
            z = pts["true_z"][mine]
            complete = acquired and float(z.max() - z.min()) >= self.complete_fraction * self.extent(person, mid)
            if reach:
                self.in_reach += 1
                self.acquired += int(acquired)
                self.complete += int(complete)
            if acquired:
                self._density_sum += n / person.silhouette_area_m2
            if complete:
                pose = person.pose(mid)
                truth = person.to_world(pose, pts["segment"][mine], pts["local"][mine])
                err = pts["assembled"][mine] - truth
                self._deform_sq += float(np.sum(err * err))
                self._deform_n += n
                self.deformation_records.append(
                    {"person": k, "mid_s": mid, "end_s": end_s, "times_s": pts["times"][mine],
                     "assembled": pts["assembled"][mine], "truth_at_mid": truth}
                )
            result.in_reach.append(reach)
            result.acquired.append(acquired)
            result.complete.append(complete)
            result.returns.append(n)
        self.sweeps.append(result)
        return result

    # -- output -----------------------------------------------------------------------------
    def scores(self) -> dict[str, float]:
        """The running scores; NaN where nothing defines them yet."""
        nan = float("nan")
        acquired_sweeps = sum(sum(s.acquired) for s in self.sweeps)
        return {
            "tap": self.acquired / self.in_reach if self.in_reach else nan,
            "integrity": self.complete / self.in_reach if self.in_reach else nan,
            "density": self._density_sum / acquired_sweeps if acquired_sweeps else nan,
            "density_per_s": self.target_returns / self.elapsed_s if self.elapsed_s > 0 else nan,
            "useful_ratio": self.target_returns / self.all_returns if self.all_returns else nan,
            "deformation": math.sqrt(self._deform_sq / self._deform_n) if self._deform_n else nan,
            "sweeps": float(len(self.sweeps)),
            "in_reach": float(self.in_reach),
        }
