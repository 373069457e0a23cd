"""Integral-separation PID on the pitch speed (paper Eq. 21, ``docs/models.md`` section 5)."""

from __future__ import annotations

import math

from lidar_pitch_device import validate as v


class SpeedPID:
    """Speed PID with optional integral separation (paper Eq. 21) and anti-windup.

    With the observer's speed ``z2`` and acceleration ``z3``::

        e(k)  = w_ref(k) - z2(k)
        de(k) = dw_ref(k) - z3(k)
        I(k)  = I(k-1) + zeta(k) ki e(k) h          (frozen when zeta = 0 or saturating)
        u(k)  = sat(kp e(k) + I(k) + kd de(k) + kf w_ref(k) + kc sign(w_ref(k)))
        zeta(k) = 1 if |e(k)| <= epsilon else 0

    This is Eq. 21, ``u = kp e + zeta ki sum_j e(j) h + kd de``, with two choices made explicit:

    - ``zeta`` gates the *accumulation*: while ``|e| > epsilon`` the integral is frozen and its
      held value stays in the output (it carries the gravity and friction load); nothing is
      accumulated in secret to reappear later. ``separation_threshold=None`` is the plain PID
      (``zeta = 1``).
    - Anti-windup: the integral grows only until the output reaches a limit and is frozen while
      the output sits at the limit in the step's direction (it is never wound up and clamped).

    The integral is stored as its contribution ``I = sum_j ki e(j) h`` (volts), so a change of
    ``ki`` does not bump the output (simple-pid's choice). ``kf w_ref`` is an optional
    feed-forward of the reference speed (the back-EMF voltage ``k_e N w_ref`` of a DC drive);
    Eq. 21 has none, so ``kf`` defaults to 0 here and the configuration chooses it. ``kc
    sign(w_ref)`` is an optional friction feed-forward: the voltage the driver's dead zone and the
    Coulomb friction take, which flips with the direction of motion (``sign(0) = 0``: a held
    reference gets none). With it the integral no longer has to swing by that jump at every
    reversal, which is what lets the separation threshold be small (see the caveat below).

    A caveat of separation with a frozen integral: proportional action alone must bring ``|e|``
    inside ``epsilon`` after a load change, or the loop stays separated with a steady error. For
    a plant of gain ``K`` whose required voltage jumps by ``du`` (Coulomb friction and dead
    zone flip at a reversal) that needs ``epsilon > K du / (1 + K kp)``. A load no threshold
    foresees (gravity at the far end of a sweep, a stalled head) breaks that, so
    ``separation_timeout`` bounds the separation in time: an error that stays outside
    ``epsilon`` for longer than it is a load, not a transient, and the integral accumulates
    again (``zeta = 1``) until the error is back inside. ``None`` separates for as long as the
    error is large (Eq. 21 to the letter).

    >>> pid = SpeedPID(kp=2.0, ki=10.0, output_limits=(-24.0, 24.0))
    >>> pid.update(speed_ref=0.5, speed=0.25, dt=0.05)  # 2 * 0.25 + 10 * 0.25 * 0.05
    0.625

    :param kp: ``k_p`` (V per rad/s).
    :param ki: ``k_i`` (V per rad).
    :param kd: ``k_d`` (V per rad/s^2), on ``de = dw_ref - z3``.
    :param kf: speed feed-forward (V per rad/s).
    :param kc: friction feed-forward (V), applied as ``kc sign(w_ref)``.
    :param output_limits: ``(low, high)`` output bounds (V); ``None`` for an open side.
    :param separation_threshold: ``epsilon`` (rad/s); ``None`` for the plain PID.
    :param separation_timeout: the longest the integral stays separated (s) while ``|e|`` stays
        above ``epsilon``; ``None`` for no limit.
    """

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float = 0.0,
        *,
        kf: float = 0.0,
        kc: float = 0.0,
        output_limits: tuple[float | None, float | None] = (None, None),
        separation_threshold: float | None = None,
        separation_timeout: float | None = None,
    ) -> None:
        self.kp, self.ki, self.kd, self.kf, self.kc = kp, ki, kd, kf, kc
        self._integral = 0.0
        self.output_limits = output_limits
        self.separation_threshold = separation_threshold
        self.separation_timeout = separation_timeout
        self.reset()

    # --- parameters ---------------------------------------------------------------------

    @property
    def kp(self) -> float:
        """Proportional gain ``k_p`` (V per rad/s)."""
        return self._kp

    @kp.setter
    def kp(self, value: float) -> None:
        v.non_negative(value, "kp")
        self._kp = float(value)

    @property
    def ki(self) -> float:
        """Integral gain ``k_i`` (V per rad)."""
        return self._ki

    @ki.setter
    def ki(self, value: float) -> None:
        v.non_negative(value, "ki")
        self._ki = float(value)

    @property
    def kd(self) -> float:
        """Derivative gain ``k_d`` (V per rad/s^2)."""
        return self._kd

    @kd.setter
    def kd(self, value: float) -> None:
        v.non_negative(value, "kd")
        self._kd = float(value)

    @property
    def kf(self) -> float:
        """Speed feed-forward gain (V per rad/s)."""
        return self._kf

    @kf.setter
    def kf(self, value: float) -> None:
        v.non_negative(value, "kf")
        self._kf = float(value)

    @property
    def kc(self) -> float:
        """Friction feed-forward (V), applied as ``kc sign(w_ref)``."""
        return self._kc

    @kc.setter
    def kc(self, value: float) -> None:
        v.non_negative(value, "kc")
        self._kc = float(value)

    @property
    def output_limits(self) -> tuple[float, float]:
        """``(low, high)`` output bounds (V), ``-inf``/``inf`` where open."""
        return self._low, self._high

    @output_limits.setter
    def output_limits(self, limits: tuple[float | None, float | None]) -> None:
        v.require(len(limits) == 2, "output_limits", "needs (low, high)")
        low = -math.inf if limits[0] is None else limits[0]
        high = math.inf if limits[1] is None else limits[1]
        for x in (low, high):
            v.require(isinstance(x, (int, float)) and not math.isnan(x), "output_limits", f"got {limits!r}")
        v.require(low < high, "output_limits", f"low end {low!r} must be below high end {high!r}")
        self._low, self._high = float(low), float(high)
        self._integral = min(max(self._integral, self._low), self._high)

    @property
    def separation_threshold(self) -> float | None:
        """``epsilon`` (rad/s): the integral is frozen while ``|e| > epsilon``; ``None``: never."""
        return None if self._eps == math.inf else self._eps

    @separation_threshold.setter
    def separation_threshold(self, eps: float | None) -> None:
        if eps is not None:
            v.positive(eps, "separation_threshold")
        self._eps = math.inf if eps is None else float(eps)

    @property
    def separation_timeout(self) -> float | None:
        """The longest separation (s) while ``|e| > epsilon``; ``None``: as long as the error lasts."""
        return None if self._timeout == math.inf else self._timeout

    @separation_timeout.setter
    def separation_timeout(self, timeout: float | None) -> None:
        if timeout is not None:
            v.positive(timeout, "separation_timeout")
        self._timeout = math.inf if timeout is None else float(timeout)

    # --- state --------------------------------------------------------------------------

    @property
    def integral(self) -> float:
        """The integral term ``I`` (V)."""
        return self._integral

    @property
    def output(self) -> float:
        """The last output ``u`` (V)."""
        return self._output

    @property
    def separated(self) -> bool:
        """Whether the last update was separated (``zeta = 0``)."""
        return self._separated

    @property
    def saturated(self) -> bool:
        """Whether the last output sits at a limit."""
        return self._saturated

    def reset(
        self,
        output: float = 0.0,
        *,
        speed_ref: float = 0.0,
        speed: float = 0.0,
        accel_ref: float = 0.0,
        accel: float = 0.0,
    ) -> None:
        """Clear the state; bumpless: set the integral so that the output continues from ``output``.

        The integral becomes ``sat(output) - (kp e + kd de + kf w_ref + kc sign(w_ref))`` for the
        signals given, so an update with them returns ``output`` (plus that update's own
        integration step).
        ``reset()`` clears the integral.
        """
        signals = {"output": output, "speed_ref": speed_ref, "speed": speed, "accel_ref": accel_ref, "accel": accel}
        for name, x in signals.items():
            v.finite(x, name)
        out = min(max(float(output), self._low), self._high)
        terms = self._kp * (speed_ref - speed) + self._kd * (accel_ref - accel) + self._feed_forward(speed_ref)
        self._integral = out - terms
        self._output = out
        self._separated = False
        self._saturated = False
        self._outside_s = 0.0

    # --- the update ---------------------------------------------------------------------

    def update(self, speed_ref: float, speed: float, dt: float, accel_ref: float = 0.0, accel: float = 0.0) -> float:
        """One PID step of ``dt`` (s); return the output ``u`` (V).

        :param speed_ref: ``w_ref`` (rad/s).
        :param speed: ``z2``, the observer's speed (rad/s).
        :param accel_ref: ``dw_ref``, the reference's derivative (rad/s^2).
        :param accel: ``z3``, the observer's acceleration (rad/s^2).
        """
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        e = speed_ref - speed  # e(k) = w_ref(k) - z2(k)
        de = accel_ref - accel  # de(k) = dw_ref(k) - z3(k)
        rest = self._kp * e + self._kd * de + self._feed_forward(speed_ref)  # kp e + kd de + kf w_ref + kc sgn
        low, high = self._low, self._high
        outside = not -self._eps <= e <= self._eps
        self._outside_s = self._outside_s + dt if outside else 0.0
        # zeta = 0 when |e| > epsilon, for at most the separation timeout
        self._separated = outside and self._outside_s <= self._timeout + 1e-12
        if not self._separated:
            i = self._integral
            i_new = i + self._ki * e * dt  # I(k) = I(k-1) + zeta ki e(k) h
            # anti-windup: integrate up to the limit, never beyond it, never away from it
            if i_new > i and rest + i_new > high:
                i_new = max(i, high - rest)
            elif i_new < i and rest + i_new < low:
                i_new = min(i, low - rest)
            self._integral = i_new
        u = rest + self._integral
        u = min(max(u, low), high)  # sat(u)
        self._saturated = u == high or u == low
        self._output = u
        return u

    def _feed_forward(self, speed_ref: float) -> float:
        """``kf w_ref + kc sign(w_ref)`` (V)."""
        sign = 1.0 if speed_ref > 0.0 else -1.0 if speed_ref < 0.0 else 0.0
        return self._kf * speed_ref + self._kc * sign
