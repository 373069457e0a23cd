"""Tracking a target from its lidar points: a filterpy Kalman filter on the ground-plane centroid.

Each control step the box-selected points of a target give one measurement, the median of
their ground-frame ``(x, y)``; a constant-velocity Kalman filter turns those into a position and
a velocity. The velocity deskews the target's part of the assembled cloud to a sweep's mid time
(``p' = p + v (t_mid - t)``), removing the smear a pitching scanner leaves on a moving target.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from lidar_pitch_device import validate as v


class TargetTracker:
    """Constant-velocity Kalman filter of a target's ground-plane position.

    State ``x = [p_x, p_y, v_x, v_y]``; ``x = F x`` with ``F = [[I, dt I], [0, I]]``;
    measurement ``z = H x + r``, ``H = [I, 0]``.

    :param dt_s: the time between measurements (the control period).
    :param measurement_std_m: the centroid's noise (a box's points wander over the body).
    :param acceleration_std_m_s2: white-acceleration process noise (people turn and stop).
    """

    def __init__(self, dt_s: float, measurement_std_m: float = 0.08, acceleration_std_m_s2: float = 2.0) -> None:
        v.positive(dt_s, "dt_s")
        v.positive(measurement_std_m, "measurement_std_m")
        v.positive(acceleration_std_m_s2, "acceleration_std_m_s2")
        self.dt_s = dt_s
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = np.array([[1, 0, dt_s, 0], [0, 1, 0, dt_s], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
        kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], dtype=float)
        kf.R = np.eye(2) * measurement_std_m**2
        # Q = G G^T sigma_a^2, G = [dt^2/2, dt]^T per axis (discrete white acceleration)
        g = np.array([0.5 * dt_s**2, dt_s])
        q = np.outer(g, g) * acceleration_std_m_s2**2
        kf.Q = np.zeros((4, 4))
        kf.Q[np.ix_([0, 2], [0, 2])] = q
        kf.Q[np.ix_([1, 3], [1, 3])] = q
        self._kf = kf
        self._initialised = False
        self.updates = 0

    def reset(self) -> None:
        self._initialised = False
        self.updates = 0

    def update(self, xy_m: np.ndarray | None) -> None:
        """One control step: predict, then correct with the centroid (``None``: no points)."""
        kf = self._kf
        if not self._initialised:
            if xy_m is None:
                return
            kf.x = np.array([xy_m[0], xy_m[1], 0.0, 0.0])
            kf.P = np.diag([0.1, 0.1, 9.0, 9.0])  # speed unknown: up to ~3 m/s at 1 sigma
            self._initialised = True
            self.updates = 1
            return
        kf.predict()  # x = F x ; P = F P F^T + Q
        if xy_m is not None:
            kf.update(np.asarray(xy_m, dtype=float))  # x = x + K (z - H x)
            self.updates += 1

    @property
    def ready(self) -> bool:
        return self._initialised and self.updates >= 3

    @property
    def position_m(self) -> np.ndarray:
        return self._kf.x[:2].copy()

    @property
    def velocity_m_s(self) -> np.ndarray:
        """The velocity estimate ``(v_x, v_y, 0)`` (people walk on the ground)."""
        return np.array([self._kf.x[2], self._kf.x[3], 0.0])

    @property
    def speed_m_s(self) -> float:
        return float(np.hypot(self._kf.x[2], self._kf.x[3]))


def deskew(points: np.ndarray, times_s: np.ndarray, velocity_m_s: np.ndarray, reference_time_s: float) -> np.ndarray:
    """Move points to where they would be at ``reference_time_s``: ``p + v (t_ref - t)``."""
    return points + (reference_time_s - np.asarray(times_s))[:, None] * np.asarray(velocity_m_s)[None, :]
