"""The SICK LMS111 model: beam layout, per-ray firing times and the scan geometry (Eq. 1).

Ray ``i`` of scan ``k`` fires at ``t = k T + sweep_fraction T i / (N - 1)`` (docs/models.md §1): the
mirror sweeps the 270 deg field in 0.75 of the period ``T`` and is dark for the rest. Each ray is
cast at the head's pitch at its own firing time, so a scan taken while pitching is a slanted fan,
not a flat one.

Geometry (paper Eq. 1), beam angle ``alpha`` in the scan plane, pitch ``theta`` (front up > 0)::

    direction = (cos(alpha) cos(theta), sin(alpha), cos(alpha) sin(theta))
    origin    = pivot + R_y(theta) r          (r: the lever arm, pivot to optical centre)
"""

from __future__ import annotations

import math

import numpy as np

from lidar_pitch_device._jit import jit
from lidar_pitch_device.calibration import beam_angles_rad, fire_offsets_s
from lidar_pitch_device.config import HeadConfig, LidarConfig


@jit
def _rays_into(beams, pitch, cos_a, sin_a, lever, pivot_z, ranges, origins, directions):
    """Eq. 1 for each ray, compiled: the optical centre and the unit direction (times ``ranges``
    plus the origin when ``ranges`` is not empty: the assembled point). Returns False if a beam
    index is out of range (nothing is written after it)."""
    rx, ry, rz = lever[0], lever[1], lever[2]
    n = len(cos_a)
    scale = len(ranges) > 0
    for i in range(len(beams)):
        b = beams[i]
        if b < 0 or b >= n:
            return False
        ct, st = math.cos(pitch[i]), math.sin(pitch[i])
        ox, oy, oz = rx * ct - rz * st, ry, rx * st + rz * ct + pivot_z
        ca = cos_a[b]
        dx, dy, dz = ca * ct, sin_a[b], ca * st
        if scale:
            r = ranges[i]
            dx, dy, dz = dx * r + ox, dy * r + oy, dz * r + oz
        origins[i, 0], origins[i, 1], origins[i, 2] = ox, oy, oz
        directions[i, 0], directions[i, 1], directions[i, 2] = dx, dy, dz
    return True


_NO_RANGES = np.empty(0)


class LidarModel:
    """Beam angles, firing times and ray geometry of one LMS111.

    :param config: the lidar's configuration.
    :param head: the head it rides on (pivot height, lever arm).
    """

    def __init__(self, config: LidarConfig, head: HeadConfig) -> None:
        self.config = config
        self.num_beams = config.num_beams
        self.beam_angles_rad = beam_angles_rad(config)
        self.scan_period_s = config.scan_period_s
        self.fire_offsets_s = fire_offsets_s(config)
        self.pivot_m = np.array([0.0, 0.0, head.pivot_height_m])
        self.lever_arm_m = np.asarray(head.lidar_offset_m, dtype=float)
        self._pattern_cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._cos_a = np.cos(self.beam_angles_rad)
        self._sin_a = np.sin(self.beam_angles_rad)

    def rays_between(self, t0_s: float, t1_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All rays that fire in ``[t0, t1)``: (scan index, beam index, firing time), time-ordered.

        The pattern repeats with the scan period: windows at the same phase and length share one
        computation (a step's window recurs every ``lcm(dt, T)``).
        """
        t0_ns, t1_ns = round(t0_s * 1e9), round(t1_s * 1e9)
        period_ns = round(self.scan_period_s * 1e9)
        phase_ns = t0_ns % period_ns
        key = (phase_ns, t1_ns - t0_ns)
        hit = self._pattern_cache.get(key)
        if hit is None:
            scans, beams, times = self._rays_between(phase_ns * 1e-9, (phase_ns + t1_ns - t0_ns) * 1e-9)
            hit = (scans, beams, times - phase_ns * 1e-9)
            if len(self._pattern_cache) < 64:
                self._pattern_cache[key] = hit
        k0 = (t0_ns - phase_ns) // period_ns
        return hit[0] + k0, hit[1], hit[2] + t0_s

    def _rays_between(self, t0_s: float, t1_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        period = self.scan_period_s
        k_lo = max(0, math.floor((t0_s - self.fire_offsets_s[-1]) / period) - 1)
        k_hi = math.floor(t1_s / period) + 1
        scans = np.arange(k_lo, k_hi + 1)
        times = scans[:, None] * period + self.fire_offsets_s[None, :]
        # Compare in integer nanoseconds so that a ray on a step boundary belongs to one step only.
        t_ns = np.round(times * 1e9).astype(np.int64)
        mask = (t_ns >= round(t0_s * 1e9)) & (t_ns < round(t1_s * 1e9))
        scan_idx, beam_idx = np.nonzero(mask)
        return scans[scan_idx], beam_idx, times[scan_idx, beam_idx]

    def directions(self, beams: np.ndarray, pitch_rad: np.ndarray) -> np.ndarray:
        """World directions (K, 3) of beams fired at pitches ``pitch_rad`` (Eq. 1)."""
        return self.rays(beams, pitch_rad)[1]

    def origins(self, pitch_rad: np.ndarray) -> np.ndarray:
        """World optical centres (K, 3) at pitches ``pitch_rad`` (pivot plus the rotated lever arm)."""
        return self._origins(np.cos(pitch_rad), np.sin(pitch_rad))

    def _origins(self, ct: np.ndarray, st: np.ndarray) -> np.ndarray:
        rx, ry, rz = self.lever_arm_m
        origins = np.empty((len(ct), 3))
        origins[:, 0] = rx * ct - rz * st
        origins[:, 1] = ry
        origins[:, 2] = rx * st + rz * ct + self.pivot_m[2]
        return origins

    def rays(self, beams: np.ndarray, pitch_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(origins, directions)``, both (K, 3), of beams fired at pitches ``pitch_rad``: the
        optical centre (pivot plus the rotated lever arm) and the unit direction (Eq. 1)."""
        return self._rays(beams, pitch_rad, _NO_RANGES)

    def _rays(self, beams, pitch_rad, ranges) -> tuple[np.ndarray, np.ndarray]:
        beams = np.ascontiguousarray(beams, dtype=np.int64).reshape(-1)
        pitch = np.ascontiguousarray(pitch_rad, dtype=np.float64).reshape(-1)
        if len(pitch) != len(beams) or (len(ranges) and len(ranges) != len(beams)):
            raise ValueError(f"beams, pitch_rad, ranges_m: one each per ray, got {len(beams)}, {len(pitch)}, "
                             f"{len(ranges)}")
        origins, directions = np.empty((len(beams), 3)), np.empty((len(beams), 3))
        if not _rays_into(beams, pitch, self._cos_a, self._sin_a, self.lever_arm_m, self.pivot_m[2], ranges,
                          origins, directions):
            raise IndexError(f"beams: indices must lie in [0, {self.num_beams}), got {beams.min()}..{beams.max()}")
        return origins, directions

    def assemble(self, beams: np.ndarray, ranges_m: np.ndarray, pitch_rad: np.ndarray) -> np.ndarray:
        """Points (K, 3) as an assembler places them from ranges and (measured) pitches: Eq. 1."""
        ranges = np.ascontiguousarray(ranges_m, dtype=np.float64).reshape(-1)
        if not len(ranges):  # _rays reads an empty ranges as "directions only"
            if np.size(beams) or np.size(pitch_rad):
                raise ValueError(f"beams, pitch_rad, ranges_m: one each per ray, got {np.size(beams)}, "
                                 f"{np.size(pitch_rad)}, 0")
            return np.empty((0, 3))
        return self._rays(beams, pitch_rad, ranges)[1]
