"""Batched ray casting with exact culling.

``rayTestBatch`` costs about half a microsecond a ray, mostly marshalling. Most of a pitching
lidar's rays meet only the ground or nothing, and both can be answered exactly without Bullet:
the ground's top face is the plane ``z = 0``, and a ray whose direction lies outside every other
body's angular bounds, as seen from the lidar, cannot hit that body. So each batch is split:

* rays whose direction falls in a cell of the *static mask* (a conservative azimuth-elevation
  bitmap of every static obstacle, built once per reset) or inside a person's angular bounds
  (recomputed each step from a bounding box that covers the person over the step) go to
  ``rayTestBatch``;
* the others hit the ground at ``t = -o_z / d_z`` if that lies within range, else nothing.

The split is exact, not approximate: bounds are conservative, so a culled ray provably misses
every culled body. ``tests/test_raycast_culling.py`` checks the result against casting every ray.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from lidar_pitch_device._jit import jit

NO_HIT = -1
_AZ_BINS = 1440  # 0.25 deg cells
_EL_BINS = 720


def _wrap(angle: np.ndarray | float) -> np.ndarray | float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def angular_bounds(lo: np.ndarray, hi: np.ndarray, origin: np.ndarray) -> tuple[float, float, float, float] | None:
    """Conservative (az_lo, az_hi, el_lo, el_hi) of an axis-aligned box seen from ``origin``.

    ``az_hi`` may exceed pi (the interval wraps); ``None`` means "in every direction" (the
    origin's vertical line crosses the box footprint).
    """
    ox, oy, oz = origin
    x0, y0, z0 = lo[0] - ox, lo[1] - oy, lo[2] - oz
    x1, y1, z1 = hi[0] - ox, hi[1] - oy, hi[2] - oz
    if x0 <= 0.0 <= x1 and y0 <= 0.0 <= y1:
        return None
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    centre = math.atan2(cy, cx)
    corners = ((x0, y0), (x0, y1), (x1, y0), (x1, y1))
    deltas = [_wrap(math.atan2(y, x) - centre) for x, y in corners]
    # nearest and farthest horizontal distance from the origin's vertical line to the footprint
    dx = max(x0, 0.0, -x1)
    dy = max(y0, 0.0, -y1)
    d_min = math.hypot(dx, dy)
    d_max = max(math.hypot(x, y) for x, y in corners)
    el_hi = math.atan2(z1, d_min if z1 >= 0.0 else d_max)
    el_lo = math.atan2(z0, d_max if z0 >= 0.0 else d_min)
    return centre + min(deltas), centre + max(deltas), el_lo, el_hi


def direction_angles(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation (radians) of unit direction vectors (K, 3)."""
    d = np.ascontiguousarray(directions, dtype=np.float64)
    az, el = np.empty(len(d)), np.empty(len(d))
    _angles_into(d, az, el)
    return az, el


@jit
def _angles_into(d, az, el):
    for i in range(d.shape[0]):
        az[i] = math.atan2(d[i, 1], d[i, 0])
        el[i] = math.asin(min(max(d[i, 2], -1.0), 1.0))


@jit
def _cells_at(cells, az, el, out):
    # az in [-pi, pi], el in [-pi/2, pi/2]: only the top edge needs folding back, and folding
    # az = pi into the last cell instead of the first is safe (boxes mark a cell either side)
    for i in range(len(az)):
        ai = min(int((az[i] + math.pi) * (_AZ_BINS / (2.0 * math.pi))), _AZ_BINS - 1)
        ei = min(int((el[i] + math.pi / 2) * (_EL_BINS / math.pi)), _EL_BINS - 1)
        out[i] = cells[ai, ei]


class AngularMask:
    """A conservative azimuth-elevation bitmap of boxes, as seen from one origin.

    :param origin: the viewpoint (the lidar's pivot).
    :param margin_rad: widens every box's bounds (the lever arm moves the real origin).
    """

    def __init__(self, origin: np.ndarray, margin_rad: float = 0.0) -> None:
        self.origin = np.asarray(origin, dtype=float)
        self.margin_rad = margin_rad
        self.cells = np.zeros((_AZ_BINS, _EL_BINS), dtype=bool)

    def add_box(self, lo: np.ndarray, hi: np.ndarray) -> None:
        bounds = angular_bounds(np.asarray(lo), np.asarray(hi), self.origin)
        m = self.margin_rad
        el_cell = math.pi / _EL_BINS
        az_cell = 2.0 * math.pi / _AZ_BINS
        if bounds is None:
            self.cells[:, :] = True
            return
        az_lo, az_hi, el_lo, el_hi = bounds
        e0 = max(0, int(math.floor((el_lo - m + math.pi / 2) / el_cell)) - 1)
        e1 = min(_EL_BINS, int(math.floor((el_hi + m + math.pi / 2) / el_cell)) + 2)
        a0 = int(math.floor((az_lo - m + math.pi) / az_cell)) - 1
        a1 = int(math.floor((az_hi + m + math.pi) / az_cell)) + 2
        cols = np.arange(a0, a1) % _AZ_BINS
        self.cells[cols, e0:e1] = True

    def contains(self, az: np.ndarray, el: np.ndarray) -> np.ndarray:
        """Whether each direction falls in a marked cell."""
        az, el = np.ascontiguousarray(az, dtype=np.float64), np.ascontiguousarray(el, dtype=np.float64)
        out = np.empty(len(az), dtype=bool)
        _cells_at(self.cells, az, el, out)
        return out


def inside_bounds(az: np.ndarray, el: np.ndarray, bounds, margin_rad: float = 0.0) -> np.ndarray:
    """Which directions (``az`` in ``[-pi, pi]``) fall inside one box's angular bounds (see
    :func:`angular_bounds`), widened by ``margin_rad``."""
    if bounds is None:
        return np.ones(len(az), dtype=bool)
    az_lo, az_hi, el_lo, el_hi = bounds
    inside = (el >= el_lo - margin_rad) & (el <= el_hi + margin_rad)
    width = az_hi - az_lo + 2.0 * margin_rad
    if width >= 2.0 * math.pi:
        return inside
    # the interval as one or two pieces within [-pi, pi] (plain comparisons, no modulo)
    lo = _wrap(az_lo - margin_rad)
    hi = lo + width
    if hi <= math.pi:
        return inside & (az >= lo) & (az <= hi)
    return inside & ((az >= lo) | (az <= hi - 2.0 * math.pi))


@jit
def _wrap_scalar(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@jit
def boxes_masks(az, el, lo, hi, origin, margins, out):
    """``out[j] = inside_bounds(az, el, angular_bounds(lo[j], hi[j], origin), margins[j])`` for
    every box ``j`` at once (compiled; the same arithmetic as the two functions)."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    k = len(az)
    for j in range(lo.shape[0]):
        m = margins[j]
        x0, y0, z0 = lo[j, 0] - ox, lo[j, 1] - oy, lo[j, 2] - oz
        x1, y1, z1 = hi[j, 0] - ox, hi[j, 1] - oy, hi[j, 2] - oz
        if x0 <= 0.0 <= x1 and y0 <= 0.0 <= y1:
            for i in range(k):
                out[j, i] = True
            continue
        centre = math.atan2(0.5 * (y0 + y1), 0.5 * (x0 + x1))
        d_lo, d_hi = np.inf, -np.inf
        d_max = 0.0
        for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
            dlt = _wrap_scalar(math.atan2(cy, cx) - centre)
            d_lo = min(d_lo, dlt)
            d_hi = max(d_hi, dlt)
            d_max = max(d_max, math.hypot(cx, cy))
        d_min = math.hypot(max(x0, 0.0, -x1), max(y0, 0.0, -y1))
        el_hi = math.atan2(z1, d_min if z1 >= 0.0 else d_max)
        el_lo = math.atan2(z0, d_max if z0 >= 0.0 else d_min)
        e_lo, e_hi = el_lo - m, el_hi + m
        width = (centre + d_hi) - (centre + d_lo) + 2.0 * m
        a_lo = _wrap_scalar(centre + d_lo - m)
        a_hi = a_lo + width
        full = width >= 2.0 * math.pi
        wraps = a_hi > math.pi
        a_hi2 = a_hi - 2.0 * math.pi
        for i in range(k):
            e = el[i]
            inside = e >= e_lo and e <= e_hi
            if inside and not full:
                a = az[i]
                inside = (a >= a_lo or a <= a_hi2) if wraps else (a >= a_lo and a <= a_hi)
            out[j, i] = inside


def hit_points(origins: np.ndarray, directions: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Where each ray ends: ``origin + dist * direction`` (the origin where nothing is hit)."""
    position = np.empty((len(dist), 3))
    _hit_points_into(origins, directions, dist, position)
    return position


@jit
def _hit_points_into(origins, directions, dist, out):
    for i in range(len(dist)):
        t = dist[i] if dist[i] < np.inf else 0.0
        for c in range(3):
            out[i, c] = directions[i, c] * t + origins[i, c]


@jit
def _ground_into(rays, origins, directions, max_range, ground_id, body, dist):
    for i in range(len(rays)):
        dz = directions[i, 2]
        if rays[i] and dz < 0.0:
            t = origins[i, 2] / -dz
            if t <= max_range:
                dist[i] = t
                body[i] = ground_id


class RayCaster:
    """Casts rays in a PyBullet client, answering ground-only rays analytically.

    :param client: the sensing world's ``BulletClient``.
    :param max_range_m: ray length.
    """

    def __init__(self, client, max_range_m: float) -> None:
        self.client = client
        self._cid = client._client  # raw calls: BulletClient's wrapper adds microseconds a call
        self.threads = 1  # rayTestBatch's numThreads (0: Bullet picks)
        self.max_range_m = max_range_m
        self.ground_id = NO_HIT
        self.rays_cast = 0  # rays sent to Bullet (for the benchmark)
        self.rays_total = 0

    def bullet(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One ``rayTestBatch`` of full-length rays: ``(body_id, link_index, fraction)``, the
        fraction ``inf`` (and the ids ``NO_HIT``) where nothing is hit."""
        self.rays_cast += len(origins)
        if not len(origins):
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0)
        results = pb.rayTestBatch(origins, origins + directions * self.max_range_m,
                                  numThreads=self.threads, physicsClientId=self._cid)
        columns = tuple(zip(*results))  # (body, link, fraction, position, normal) per ray
        body = np.array(columns[0], dtype=np.int64)
        frac = np.array(columns[2], dtype=float)
        frac[body < 0] = np.inf
        return body, np.array(columns[1], dtype=np.int64), frac

    def ground_into(self, rays: np.ndarray, origins: np.ndarray, directions: np.ndarray, body: np.ndarray,
                    dist: np.ndarray) -> None:
        """Answer the masked ``rays`` analytically: the ground plane z = 0 if within range."""
        _ground_into(rays, origins, directions, self.max_range_m, self.ground_id, body, dist)

    def cast(self, origins: np.ndarray, directions: np.ndarray, need_bullet: np.ndarray):
        """Cast rays; ``need_bullet`` marks those that may meet something besides the ground.

        Returns ``(distance_m, body_id, link_index, position_m)``; ``body_id`` is ``NO_HIT`` and
        the distance ``inf`` where nothing is within range.
        """
        k = len(origins)
        body = np.full(k, NO_HIT, dtype=np.int64)
        link = np.full(k, NO_HIT, dtype=np.int64)
        dist = np.full(k, np.inf)
        idx = np.flatnonzero(need_bullet)
        b, lk, f = self.bullet(origins[idx], directions[idx])
        body[idx], link[idx], dist[idx] = b, lk, f * self.max_range_m
        self.ground_into(~need_bullet, origins, directions, body, dist)
        self.rays_total += k
        return dist, body, link, hit_points(origins, directions, dist)
