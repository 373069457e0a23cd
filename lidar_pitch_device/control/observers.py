"""Speed observers sharing one interface: the Kalman filter and the finite difference.

Every observer takes the encoder angle ``y`` (rad) and has ``reset(y0, speed)``,
``update(y, dt, u) -> speed`` and the estimates ``angle``, ``speed``, ``acceleration``
(:class:`SpeedObserver`). The paper's observer, the ESO, is in :mod:`.eso`.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

from lidar_pitch_device import validate as v
from lidar_pitch_device.observation import encoder_quantum_rad

KALMAN_MODELS = ("cv", "ca")


class SpeedObserver(Protocol):
    """What the onboard controller needs from a speed observer."""

    def reset(self, y0: float = 0.0, speed: float = 0.0) -> None: ...

    def update(self, y: float, dt: float, u: float = 0.0) -> float: ...

    @property
    def angle(self) -> float: ...

    @property
    def speed(self) -> float: ...

    @property
    def acceleration(self) -> float: ...


class FiniteDifferenceObserver:
    """The baseline: ``speed = (y_k - y_(k-1)) / dt``, ``acceleration = (speed_k - speed_(k-1)) / dt``.

    Exact on an unquantised ramp; on a quantised encoder its resolution is ``q / dt`` (0.77 rad/s
    for 4096 counts at 2 ms). The speed is the mean over the last step (it lags by ``dt / 2``).
    ``u`` is accepted for the common interface and ignored.
    """

    def __init__(self) -> None:
        self.reset()

    @property
    def angle(self) -> float:
        """The last measured angle (rad)."""
        return self._y

    @property
    def speed(self) -> float:
        """The speed over the last step (rad/s)."""
        return self._speed

    @property
    def acceleration(self) -> float:
        """The change of speed over the last step (rad/s^2)."""
        return self._accel

    def reset(self, y0: float = 0.0, speed: float = 0.0) -> None:
        """Start from angle ``y0`` (rad) and speed ``speed`` (rad/s)."""
        v.finite(y0, "y0")
        v.finite(speed, "speed")
        self._y, self._speed, self._accel = float(y0), float(speed), 0.0

    def update(self, y: float, dt: float, u: float = 0.0) -> float:
        """Take the angle ``y`` (rad) after ``dt`` (s); return the speed (rad/s)."""
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        speed = (y - self._y) / dt  # (y_k - y_(k-1)) / dt
        self._accel = (speed - self._speed) / dt  # (w_k - w_(k-1)) / dt
        self._y, self._speed = y, speed
        return speed


class KalmanSpeedObserver:
    """Kalman filter (filterpy) on the encoder angle: constant-velocity or -acceleration model.

    State ``x = [angle, speed]`` (``"cv"``) or ``[angle, speed, acceleration]`` (``"ca"``)::

        x <- F x,          F = [[1, dt], [0, 1]]  (cv) or the 3x3 ``dt, dt^2/2`` (ca)
        P <- F P F' + Q,   Q = filterpy's Q_continuous_white_noise(dim, dt, psd)
        K = P H' / (H P H' + R),   H = [1, 0(, 0)],   R = q^2 / 12
        x <- x + K (y - H x),      P <- (I - K H) P (I - K H)' + K R K'

    ``R`` is the variance of a uniform quantisation error of one count ``q``. The process noise
    is continuous white acceleration (``cv``, psd in rad^2/s^3) or jerk (``ca``, rad^2/s^5),
    so the tuning does not depend on the rate. For ``cv`` the steady filter has a bandwidth of
    about ``(psd / (R dt))^(1/4)`` rad/s (``^(1/6)`` for ``ca``). ``F`` and ``Q`` are rebuilt only
    when ``dt`` changes. ``u`` is accepted for the common interface and ignored. The state after
    ``update(y_k, dt)`` estimates the time of ``y_k``. For ``cv`` :attr:`acceleration` is 0 (the
    model's mean).

    :param process_noise_psd: spectral density of the white acceleration (``cv``) or jerk (``ca``).
    :param model: ``"cv"`` or ``"ca"``.
    :param counts_per_turn: encoder resolution, for ``R = q^2 / 12``.
    :param initial_speed_std_rad_s: 1-sigma of the speed at ``reset``.
    :param initial_accel_std_rad_s2: 1-sigma of the acceleration at ``reset`` (``ca``).
    """

    def __init__(
        self,
        process_noise_psd: float,
        model: str = "cv",
        counts_per_turn: int = 4096,
        initial_speed_std_rad_s: float = 1.0,
        initial_accel_std_rad_s2: float = 10.0,
    ) -> None:
        v.one_of(model, KALMAN_MODELS, "model")
        v.positive(process_noise_psd, "process_noise_psd")
        v.positive(initial_speed_std_rad_s, "initial_speed_std_rad_s")
        v.positive(initial_accel_std_rad_s2, "initial_accel_std_rad_s2")
        self._model = model
        self._psd = float(process_noise_psd)
        self._dim = 2 if model == "cv" else 3
        self._r = encoder_quantum_rad(counts_per_turn) ** 2 / 12.0  # R = q^2 / 12
        self._p0 = (self._r, initial_speed_std_rad_s**2, initial_accel_std_rad_s2**2)[: self._dim]
        self._kf = KalmanFilter(dim_x=self._dim, dim_z=1)
        self._kf.H = np.eye(1, self._dim)  # H = [1, 0(, 0)]
        self._kf.R = np.array([[self._r]])
        self._kf.inv = np.reciprocal  # S = H P H' + R is 1x1: inv(S) = 1/S, 4 us faster than linalg.inv
        self._dt = math.nan
        self.reset()

    @property
    def model(self) -> str:
        """``"cv"`` (constant velocity) or ``"ca"`` (constant acceleration)."""
        return self._model

    @property
    def process_noise_psd(self) -> float:
        """The process noise spectral density (rad^2/s^3 for cv, rad^2/s^5 for ca)."""
        return self._psd

    @process_noise_psd.setter
    def process_noise_psd(self, psd: float) -> None:
        v.positive(psd, "process_noise_psd")
        self._psd = float(psd)
        self._dt = math.nan  # rebuild Q at the next update

    @property
    def measurement_var_rad2(self) -> float:
        """``R = q^2 / 12`` (rad^2)."""
        return self._r

    @property
    def filter(self) -> KalmanFilter:
        """The filterpy filter (its ``x``, ``P``, ``K`` can be inspected)."""
        return self._kf

    @property
    def angle(self) -> float:
        """The angle estimate (rad)."""
        return float(self._kf.x[0, 0])

    @property
    def speed(self) -> float:
        """The speed estimate (rad/s)."""
        return float(self._kf.x[1, 0])

    @property
    def acceleration(self) -> float:
        """The acceleration estimate (rad/s^2); 0 for the constant-velocity model."""
        return float(self._kf.x[2, 0]) if self._dim == 3 else 0.0

    def reset(self, y0: float = 0.0, speed: float = 0.0) -> None:
        """Start from angle ``y0`` (rad) and speed ``speed`` (rad/s), zero acceleration."""
        v.finite(y0, "y0")
        v.finite(speed, "speed")
        x = np.zeros((self._dim, 1))
        x[0, 0], x[1, 0] = y0, speed
        self._kf.x = x
        self._kf.P = np.diag(self._p0)

    def update(self, y: float, dt: float, u: float = 0.0) -> float:
        """Predict over ``dt`` (s), correct with the angle ``y`` (rad); return the speed (rad/s)."""
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        kf = self._kf
        if dt != self._dt:
            self._set_dt(dt)
        kf.predict()  # x = F x;  P = F P F' + Q
        kf.update(y)  # x = x + K (y - H x);  P = (I - K H) P (I - K H)' + K R K'
        return float(kf.x[1, 0])

    def _set_dt(self, dt: float) -> None:
        f = np.eye(self._dim)
        f[0, 1] = dt  # angle' = speed
        if self._dim == 3:
            f[1, 2] = dt  # speed' = accel
            f[0, 2] = 0.5 * dt * dt
        self._kf.F = f
        self._kf.Q = Q_continuous_white_noise(dim=self._dim, dt=dt, spectral_density=self._psd)
        self._dt = dt
