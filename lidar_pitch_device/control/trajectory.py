"""The sweep reference: a triangular pitch sweep with bounded-acceleration turn-arounds."""

from __future__ import annotations

import math
from dataclasses import dataclass

from lidar_pitch_device import validate as v

_TOL_W = 1e-9  # rad/s: speeds this close are equal
_TOL_S = 1e-9  # rad: distances this small are zero
_MAX_PHASES = 100  # phase switches handled in one update (a guard; a sweep needs 4 per cycle)


@dataclass(frozen=True, slots=True)
class SweepEvent:
    """A reversal of the reference sweep: the boundary between two sweeps.

    :param time_s: when it happened, on the trajectory's clock (:attr:`SweepTrajectory.time_s`).
    :param angle_rad: the reference angle there: an end of the range, or where a new command
        turned the sweep (past an end when it came too late to brake).
    :param direction: the new direction, ``+1`` (pitching up) or ``-1``.
    """

    time_s: float
    angle_rad: float
    direction: int


class SweepTrajectory:
    """Speed reference ``w_ref`` and its derivative ``dw_ref`` for a sweep between two angles.

    The reference is a double integrator driven by a piecewise constant acceleration: it runs at
    the commanded speed, brakes with at most ``accel_rad_s2`` so that it stops exactly at the end
    of the range, and accelerates back: a triangular angle wave with rounded tips (a trapezoidal
    speed profile). When the range is too short to reach the speed, the profile is triangular.
    ``update`` advances it by ``dt`` exactly, switching phases inside the step, so the result does
    not depend on the update rate.

    A new command (:meth:`set_command`) never moves the reference angle: the speed changes with the
    bounded acceleration and the ends apply from then on. Outside the new range the sweep heads
    towards it; inside, it keeps its direction. A command that leaves no room to brake lets the
    reference overrun the end by at most ``w^2 / (2 accel)`` before it turns. Every reversal of
    the reference's motion is an event (:attr:`events`): at an end, or where a new command turned
    it.

    The generator integrates its own reference angle ``theta_r``, so that the ends and the
    reversals do not depend on a noisy measurement, and anchors it softly to the measured angle,
    ``theta_r <- theta_r + (1 - exp(-dt / T_a)) (theta - theta_r)``, so a speed loop with a steady
    error cannot let the reference drift away from the head (the lag settles at ``error T_a``).
    The anchoring pauses while the reference brakes into an end, so that a head that lags or
    stalls there cannot hold the reference short of the end: every turn-around completes.
    ``anchor_time_constant_s=None`` integrates without anchoring.

    >>> import math
    >>> sweep = SweepTrajectory(accel_rad_s2=4.0)
    >>> sweep.reset(0.0)
    >>> sweep.set_command(math.radians(10), math.radians(-10), math.radians(20))
    >>> ends = []
    >>> for _ in range(60):  # 3 s at 20 Hz
    ...     w_ref, dw_ref = sweep.update(sweep.angle_rad, 0.05)
    ...     ends += [(round(e.time_s, 4), round(math.degrees(e.angle_rad), 6)) for e in sweep.events]
    >>> ends
    [(0.5873, 10.0), (1.6745, -10.0), (2.7618, 10.0)]

    :param accel_rad_s2: the largest reference acceleration (rad/s^2).
    :param anchor_time_constant_s: ``T_a``, time constant of the anchoring; ``None`` for none.
    """

    def __init__(self, accel_rad_s2: float, anchor_time_constant_s: float | None = None) -> None:
        self.accel_rad_s2 = accel_rad_s2
        self.anchor_time_constant_s = anchor_time_constant_s
        self._command: tuple[float, float, float] | None = None
        self.reset()

    # --- parameters ---------------------------------------------------------------------

    @property
    def accel_rad_s2(self) -> float:
        """The largest reference acceleration (rad/s^2)."""
        return self._accel

    @accel_rad_s2.setter
    def accel_rad_s2(self, accel: float) -> None:
        v.positive(accel, "accel_rad_s2")
        self._accel = float(accel)

    @property
    def anchor_time_constant_s(self) -> float | None:
        """``T_a`` (s), or ``None`` when the reference is not anchored to the measurement."""
        return self._anchor

    @anchor_time_constant_s.setter
    def anchor_time_constant_s(self, tau: float | None) -> None:
        if tau is not None:
            v.positive(tau, "anchor_time_constant_s")
        self._anchor = tau

    @property
    def command(self) -> tuple[float, float, float] | None:
        """``(low_rad, high_rad, speed_rad_s)``, or ``None`` before the first command (hold)."""
        return self._command

    # --- state --------------------------------------------------------------------------

    @property
    def angle_rad(self) -> float:
        """``theta_r``, the reference angle (rad)."""
        return self._theta

    @property
    def speed_rad_s(self) -> float:
        """``w_ref``, the reference speed (rad/s)."""
        return self._omega

    @property
    def accel_ref_rad_s2(self) -> float:
        """``dw_ref``, the reference acceleration from now on (rad/s^2)."""
        return self._accel_ref

    @property
    def direction(self) -> int:
        """The sweep direction: ``+1`` towards the high end, ``-1`` towards the low end."""
        return self._dir

    @property
    def time_s(self) -> float:
        """The trajectory's clock (s): ``time_s`` of ``reset`` plus the ``dt`` since."""
        return self._t

    @property
    def events(self) -> tuple[SweepEvent, ...]:
        """The reversals that happened in the last update, in time order."""
        return self._events

    def reset(self, angle_rad: float = 0.0, direction: int = 1, time_s: float = 0.0) -> None:
        """Stand still at ``angle_rad`` with the clock at ``time_s``; the command is kept."""
        v.finite(angle_rad, "angle_rad")
        v.one_of(direction, (1, -1), "direction")
        v.finite(time_s, "time_s")
        self._theta, self._omega, self._accel_ref, self._t = float(angle_rad), 0.0, 0.0, float(time_s)
        self._dir = direction
        self._events: tuple[SweepEvent, ...] = ()
        self._head_for_range()

    def set_command(self, low_rad: float, high_rad: float, speed_rad_s: float) -> None:
        """Sweep between the two ends (either order) at ``speed_rad_s``; 0 stops and holds."""
        v.finite(low_rad, "low_rad")
        v.finite(high_rad, "high_rad")
        low, high = sorted((float(low_rad), float(high_rad)))
        v.require(low < high, "low_rad/high_rad", f"the ends must differ, got {low_rad!r} twice")
        v.non_negative(speed_rad_s, "speed_rad_s")
        self._command = (low, high, float(speed_rad_s))
        self._head_for_range()

    # --- the update ---------------------------------------------------------------------

    def update(self, angle_rad: float, dt: float) -> tuple[float, float]:
        """Advance by ``dt`` (s), anchor to the measured ``angle_rad``; return ``(w_ref, dw_ref)``."""
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        events: list[SweepEvent] = []
        left = dt
        for _ in range(_MAX_PHASES):
            self._turn_at_end()
            a, duration, kind = self._phase()
            if duration >= left:
                break
            self._advance(a, duration)
            left -= duration
            if kind == "brake":  # stopped at the end: reverse
                self._omega = 0.0
                self._dir = -self._dir
                events.append(SweepEvent(self._t, self._theta, self._dir))
            elif kind == "turn":  # stopped short of an end after a new command: reverse
                self._omega = 0.0
                events.append(SweepEvent(self._t, self._theta, self._dir))
            elif kind == "to_speed":
                self._omega = self._dir * self._command_speed()
        self._advance(a, left)
        self._turn_at_end()  # the last advance may have ended at (or just past) an end
        if self._anchor is not None and self._phase()[2] != "brake":
            self._theta += (1.0 - math.exp(-dt / self._anchor)) * (angle_rad - self._theta)
        self._turn_at_end()
        self._accel_ref = self._phase()[0]
        self._events = tuple(events)
        return self._omega, self._accel_ref

    def _command_speed(self) -> float:
        return 0.0 if self._command is None else self._command[2]

    def _distance_to_end(self) -> float:
        """``s``: from the reference angle to the end ahead, along the direction."""
        if self._command is None:
            return math.inf
        end = self._command[1] if self._dir > 0 else self._command[0]
        return self._dir * (end - self._theta)

    def _head_for_range(self) -> None:
        """Outside the range, point the sweep towards it."""
        if self._command is not None:
            low, high, _ = self._command
            if self._theta < low:
                self._dir = 1
            elif self._theta > high:
                self._dir = -1

    def _turn_at_end(self) -> None:
        """At or past the end ahead and not moving outwards: turn (no event: nothing reversed)."""
        if self._distance_to_end() <= _TOL_S and self._dir * self._omega <= _TOL_W:
            self._dir = -self._dir

    def _phase(self) -> tuple[float, float, str]:
        """The current phase: ``(acceleration, duration, kind)``; ``w``, ``s`` along the direction."""
        accel, d = self._accel, self._dir
        w = d * self._omega  # speed along the direction
        s = self._distance_to_end()
        speed = self._command_speed()
        if w > _TOL_W and s <= w * w / (2.0 * accel) + _TOL_S:
            # brake to stop at the end: w^2 = 2 a s; late (a > accel): brake hard and overrun
            a = min(w * w / (2.0 * s), accel) if s > _TOL_S else accel
            return -d * a, w / a, "brake"
        if w < -_TOL_W:  # moving against the direction (after a new command): stop, then reverse
            return d * accel, -w / accel, "turn"
        if w > speed + _TOL_W:
            return -d * accel, (w - speed) / accel, "to_speed"
        if w < speed - _TOL_W:
            # accelerate until the speed is reached or the braking curve w^2 = 2 accel s is met:
            # (w + accel t)^2 / (2 accel) = s - w t - accel t^2 / 2
            t_speed = (speed - w) / accel
            # (a reference just past an end, s < 0, has met the curve already: t_curve <= 0)
            t_curve = (math.sqrt(max(0.0, 0.5 * w * w + accel * s)) - w) / accel
            if t_curve < t_speed:
                return d * accel, t_curve, "to_curve"
            return d * accel, t_speed, "to_speed"
        if speed <= _TOL_W:
            return 0.0, math.inf, "hold"
        return 0.0, max(0.0, (s - speed * speed / (2.0 * accel)) / speed), "cruise"

    def _advance(self, a: float, tau: float) -> None:
        """Constant acceleration ``a`` for ``tau``: exact double-integrator motion."""
        self._theta += self._omega * tau + 0.5 * a * tau * tau  # theta += w tau + a tau^2 / 2
        self._omega += a * tau  # w += a tau
        self._t += tau
