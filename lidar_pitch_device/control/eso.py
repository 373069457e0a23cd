"""Extended state observer with Han's ``fal`` (paper Eqs. 19-20, ``docs/models.md`` section 4).

The observer takes the encoder angle ``y`` and estimates the pitch angle ``z1``, the pitch speed
``z2`` and the acceleration ``z3`` (the total disturbance when ``b0 != 0``)::

    e  = z1 - y
    z1 <- z1 + h (z2 - beta1 e)
    z2 <- z2 + h (z3 - beta2 fal(e, 1/2, delta) + b0 u)
    z3 <- z3 - h beta3 fal(e, 1/4, delta)

Inside ``|e| <= delta`` the observer is linear with the gains ``beta1``, ``beta2 delta^(-1/2)``,
``beta3 delta^(-3/4)``: that is what :func:`eso_spectral_radius` checks.
"""

from __future__ import annotations

import math

import numpy as np

from lidar_pitch_device import validate as v
from lidar_pitch_device._jit import jit

#: The exponents chi of the two fal terms (Eq. 19).
CHI_SPEED = 0.5
CHI_ACCEL = 0.25


def fal(e: float, chi: float, delta: float) -> float:
    """Han's saturation function ``fal(e, chi, delta)`` (paper Eq. 20).

    ``e / delta^(1 - chi)`` for ``|e| <= delta``, else ``|e|^chi sign(e)``: both pieces equal
    ``delta^chi sign(e)`` at ``|e| = delta``, so fal is continuous. Small errors get the high slope
    ``delta^(chi - 1)``, large ones the sub-linear ``|e|^chi``.

    >>> fal(0.5, 0.5, 0.25), fal(0.25, 0.5, 0.25), fal(-0.01, 0.5, 0.0625)
    (0.7071067811865476, 0.5, -0.04)

    :param e: the error.
    :param chi: the exponent, ``0 <= chi <= 1`` (1 is linear).
    :param delta: half-width of the linear zone, ``> 0``.
    """
    v.require(0.0 <= chi <= 1.0, "chi", f"must lie in [0, 1], got {chi!r}")
    v.positive(delta, "delta")
    if abs(e) <= delta:
        return e / delta ** (1.0 - chi)  # linear zone: e / delta^(1 - chi)
    return math.copysign(abs(e) ** chi, e)  # |e|^chi sign(e)


def bandwidth_gains(omega_o: float, delta: float = 1.0) -> tuple[float, float, float]:
    """Observer gains ``(beta1, beta2, beta3)`` from a bandwidth ``omega_o`` (rad/s).

    ``beta1 = 3 omega_o``, ``beta2 = 3 omega_o^2 delta^(1/2)``, ``beta3 = omega_o^3 delta^(3/4)``.
    With ``delta = 1`` these are ``docs/models.md``'s ``(3 omega_o, 3 omega_o^2, omega_o^3)``, which
    place the poles of a *linear* ESO at ``-omega_o``. The fal of Eq. 19 multiplies ``beta2`` by
    ``delta^(-1/2)`` and ``beta3`` by ``delta^(-3/4)`` inside ``|e| <= delta``; the ``delta``
    factors here undo that, so the linearised observer keeps its triple pole at ``-omega_o``
    (without them a small ``delta`` gives lightly damped poles far above ``omega_o``, and a much
    noisier speed from a quantised encoder).
    """
    v.positive(omega_o, "omega_o")
    v.positive(delta, "delta")
    return 3.0 * omega_o, 3.0 * omega_o**2 * delta**CHI_SPEED, omega_o**3 * delta ** (1.0 - CHI_ACCEL)


def eso_spectral_radius(betas: tuple[float, float, float], delta: float, h: float) -> float:
    """Spectral radius of the ESO linearised at ``e = 0`` and stepped with sample time ``h``.

    The error dynamics of the Euler steps above, for ``|e| <= delta``::

        eps <- (I + h A) eps,   A = [[-beta1,                 1, 0],
                                     [-beta2 delta^(-1/2),    0, 1],
                                     [-beta3 delta^(-3/4),    0, 0]]

    Below 1 the observer is (locally) stable at ``h``. Han's classic set ``beta1 = 1/h``,
    ``beta2 = 1/(3 h^2)``, ``beta3 = 2/(8^2 h^3)`` at ``h = delta = 0.05`` gives about 1.24.
    """
    b1, b2, b3 = betas
    a = np.array(
        [
            [-b1, 1.0, 0.0],
            [-b2 * delta ** (CHI_SPEED - 1.0), 0.0, 1.0],
            [-b3 * delta ** (CHI_ACCEL - 1.0), 0.0, 0.0],
        ]
    )
    return float(np.max(np.abs(np.linalg.eigvals(np.eye(3) + h * a))))


def check_eso_stable(betas: tuple[float, float, float], delta: float, h: float, field: str) -> None:
    """Raise ``ValueError`` naming ``field`` unless the ESO is stable stepped at ``h``.

    Two conditions: the linearised spectral radius is below 1, and ``beta1 h < 2`` (the ``z1``
    loop alone, which is what remains for errors far outside ``delta`` where the fal terms flatten).
    """
    rho = eso_spectral_radius(betas, delta, h)
    v.require(rho < 1.0, field, f"the ESO is unstable at a {h * 1e3:g} ms step (spectral radius {rho:.3f})")
    v.require(betas[0] * h < 2.0, field, f"beta1 h = {betas[0] * h:.3f} must be below 2 at a {h * 1e3:g} ms step")


@jit
def _eso_run(z, ys, dts, b0u, p):  # pragma: no cover - compiled; py_func is tested
    """:meth:`ExtendedStateObserver.update` for each ``(ys[i], dts[i])``, operation for operation.

    ``z`` = ``[z1, z2, z3]`` (updated in place); ``p`` = ``[beta1, beta2, beta3, delta, lin2,
    lin3, max_step]``.
    """
    beta1, beta2, beta3, delta, lin2, lin3, max_step = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    z1, z2, z3 = z[0], z[1], z[2]
    for i in range(len(ys)):
        y, dt = ys[i], dts[i]
        split = dt > max_step
        if not split:
            n, h, offset = 1, dt, 0.0
        else:
            n = math.ceil(dt / max_step - 1e-9)
            h = dt / n
            offset = y - z1
        p1, p2, p3 = z1, z2, z3
        for _ in range(n):
            e = z1 - (p1 + offset) if split else z1 - y
            if -delta <= e <= delta:
                g2 = lin2 * e
                g3 = lin3 * e
            else:
                r2 = math.sqrt(-e if e < 0.0 else e)
                r4 = math.sqrt(r2)
                if e < 0.0:
                    r2, r4 = -r2, -r4
                g2 = beta2 * r2
                g3 = beta3 * r4
            z1, z2, z3 = z1 + h * (z2 - beta1 * e), z2 + h * (z3 - g2 + b0u), z3 - h * g3
            p1, p2 = p1 + h * p2, p2 + h * (p3 + b0u)
    z[0], z[1], z[2] = z1, z2, z3


class ExtendedStateObserver:
    """Third-order extended state observer with Han's fal (paper Eqs. 19-20).

    Estimates the pitch angle ``z1`` (rad), speed ``z2`` (rad/s) and acceleration ``z3``
    (rad/s^2) from the encoder angle. With ``b0 = 0`` (default) it is a tracking differentiator
    and ``z3`` is the acceleration; with ``b0 != 0`` the input ``b0 u`` enters ``z2`` and ``z3``
    becomes the total disturbance (:attr:`acceleration` then returns ``z3 + b0 u``).

    Like Han's discrete ESO it is a one-step predictor: after ``update(y_k, dt)`` the state
    estimates the signal at ``t_k + dt`` (a 2 ms lead at a 500 Hz observer rate).

    ``update`` takes any ``dt``. Up to ``max_step_s`` it takes one Euler step of ``dt``. A longer
    ``dt`` is split into equal sub-steps no longer than ``max_step_s``; between samples the
    *innovation* ``e`` is held (the measurement is extrapolated with the observer's own model), so
    a sampled ramp gives no bias (holding the measurement itself would slow the estimate down
    between samples). The construction checks the observer stable at ``max_step_s``
    (:func:`check_eso_stable`); the linearisation is then stable at any smaller step too (Euler's
    stability disks are nested). Accuracy needs ``omega_o dt`` well below 1 even when split.

    >>> eso = ExtendedStateObserver(20.0, delta_rad=0.01, max_step_s=0.002)
    >>> eso.reset(0.0)
    >>> for k in range(1, 1001):  # 2 s of a 10 deg/s ramp
    ...     _ = eso.update(0.174533 * k * 0.002, 0.002)
    >>> round(math.degrees(eso.speed), 3)
    10.0

    :param bandwidth_rad_s: ``omega_o``; the gains come from :func:`bandwidth_gains` with
        ``delta_rad``. Give either this or ``betas``.
    :param betas: ``(beta1, beta2, beta3)`` given directly (units 1/s, rad^(1/2)/s^2,
        rad^(3/4)/s^3 with the fal terms).
    :param delta_rad: ``delta``, half-width of fal's linear zone (rad).
    :param b0: input gain (rad/s^2 per unit of ``u``); 0 makes a pure tracking differentiator.
    :param max_step_s: the longest Euler step; longer ``dt`` are split.
    """

    def __init__(
        self,
        bandwidth_rad_s: float | None = None,
        *,
        betas: tuple[float, float, float] | None = None,
        delta_rad: float,
        b0: float = 0.0,
        max_step_s: float,
    ) -> None:
        v.require((bandwidth_rad_s is None) != (betas is None), "bandwidth_rad_s", "give either it or betas")
        v.positive(delta_rad, "delta_rad")
        if betas is None:
            betas = bandwidth_gains(bandwidth_rad_s, delta_rad)  # type: ignore[arg-type]
        self._set(betas, delta_rad, max_step_s, "betas")
        self.b0 = b0
        self.reset()

    # --- parameters ---------------------------------------------------------------------

    def _set(self, betas: tuple[float, float, float], delta: float, max_step: float, field: str) -> None:
        """Validate and store the gains, ``delta`` and the step together (stability couples them)."""
        v.require(len(betas) == 3, "betas", "needs (beta1, beta2, beta3)")
        for b in betas:
            v.positive(b, "betas")
        v.positive(delta, "delta_rad")
        v.positive(max_step, "max_step_s")
        check_eso_stable(betas, delta, max_step, field)
        self._beta1, self._beta2, self._beta3 = (float(b) for b in betas)
        self._delta = float(delta)
        self._max_step = float(max_step)
        # slopes of the linear zone |e| <= delta: fal(e, chi, delta) = e delta^(chi - 1)
        self._lin2 = self._beta2 * delta ** (CHI_SPEED - 1.0)
        self._lin3 = self._beta3 * delta ** (CHI_ACCEL - 1.0)

    @property
    def betas(self) -> tuple[float, float, float]:
        """The gains ``(beta1, beta2, beta3)``."""
        return self._beta1, self._beta2, self._beta3

    @betas.setter
    def betas(self, betas: tuple[float, float, float]) -> None:
        self._set(betas, self._delta, self._max_step, "betas")

    @property
    def delta_rad(self) -> float:
        """``delta``, half-width of fal's linear zone (rad)."""
        return self._delta

    @delta_rad.setter
    def delta_rad(self, delta: float) -> None:
        self._set(self.betas, delta, self._max_step, "delta_rad")

    @property
    def max_step_s(self) -> float:
        """The longest Euler step (s); a longer ``dt`` is split into sub-steps."""
        return self._max_step

    @max_step_s.setter
    def max_step_s(self, max_step: float) -> None:
        self._set(self.betas, self._delta, max_step, "max_step_s")

    @property
    def b0(self) -> float:
        """Input gain ``b0`` (rad/s^2 per unit of ``u``)."""
        return self._b0

    @b0.setter
    def b0(self, b0: float) -> None:
        v.finite(b0, "b0")
        self._b0 = float(b0)

    # --- state --------------------------------------------------------------------------

    @property
    def angle(self) -> float:
        """``z1``, the angle estimate (rad)."""
        return self._z1

    @property
    def speed(self) -> float:
        """``z2``, the speed estimate (rad/s)."""
        return self._z2

    @property
    def acceleration(self) -> float:
        """The acceleration estimate ``z3 + b0 u`` (rad/s^2); ``z3`` itself when ``b0 = 0``."""
        return self._z3 + self._b0 * self._u

    @property
    def disturbance(self) -> float:
        """``z3``, the extended state: the total disturbance when ``b0 != 0``."""
        return self._z3

    def reset(self, y0: float = 0.0, speed: float = 0.0) -> None:
        """Start from angle ``y0`` (rad) and speed ``speed`` (rad/s), zero acceleration."""
        v.finite(y0, "y0")
        v.finite(speed, "speed")
        self._z1, self._z2, self._z3 = float(y0), float(speed), 0.0
        self._u = 0.0

    # --- the update ---------------------------------------------------------------------

    def update(self, y: float, dt: float, u: float = 0.0) -> float:
        """Take the encoder angle ``y`` (rad) after ``dt`` (s); return the speed estimate ``z2``.

        :param u: the input held over the step (V), used only with ``b0 != 0``.
        """
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        self._u = u
        b0u = self._b0 * u
        if dt <= self._max_step:
            self._step(self._z1 - y, dt, b0u)  # e = z1 - y
            return self._z2
        # split: n sub-steps of h = dt / n; between samples the innovation is held, i.e. the
        # measurement is extrapolated with the model's free motion p from the sample on
        n = math.ceil(dt / self._max_step - 1e-9)
        h = dt / n
        offset = y - self._z1
        p1, p2, p3 = self._z1, self._z2, self._z3
        for _ in range(n):
            self._step(self._z1 - (p1 + offset), h, b0u)
            p1, p2 = p1 + h * p2, p2 + h * (p3 + b0u)  # free motion: p1' = p2, p2' = p3 + b0 u
        return self._z2

    def update_many(self, ys: np.ndarray, dts: np.ndarray, u: float = 0.0) -> float:
        """:meth:`update` for each sample ``(ys[i], dts[i])`` in turn with the same ``u``, compiled;
        returns the last speed estimate."""
        if len(dts) and not float(np.min(dts)) > 0.0:
            raise ValueError(f"dts: must be > 0, got {float(np.min(dts))!r}")
        self._u = u
        z = np.array([self._z1, self._z2, self._z3])
        p = np.array([self._beta1, self._beta2, self._beta3, self._delta, self._lin2, self._lin3, self._max_step])
        _eso_run(z, np.asarray(ys, dtype=float), np.asarray(dts, dtype=float), self._b0 * u, p)
        self._z1, self._z2, self._z3 = float(z[0]), float(z[1]), float(z[2])
        return self._z2

    def _step(self, e: float, h: float, b0u: float) -> None:
        """One Euler step of Eq. 19 with the error ``e = z1 - y`` and step ``h``."""
        if -self._delta <= e <= self._delta:
            g2 = self._lin2 * e  # beta2 fal(e, 1/2, delta) = beta2 e / delta^(1/2)
            g3 = self._lin3 * e  # beta3 fal(e, 1/4, delta) = beta3 e / delta^(3/4)
        else:
            r2 = math.sqrt(-e if e < 0.0 else e)  # |e|^(1/2)
            r4 = math.sqrt(r2)  # |e|^(1/4)
            if e < 0.0:
                r2, r4 = -r2, -r4  # ... sign(e)
            g2 = self._beta2 * r2
            g3 = self._beta3 * r4
        z2, z3 = self._z2, self._z3
        self._z1 += h * (z2 - self._beta1 * e)  # z1 <- z1 + h (z2 - beta1 e)
        self._z2 = z2 + h * (z3 - g2 + b0u)  # z2 <- z2 + h (z3 - beta2 fal(e, 1/2, delta) + b0 u)
        self._z3 = z3 - h * g3  # z3 <- z3 - h beta3 fal(e, 1/4, delta)
