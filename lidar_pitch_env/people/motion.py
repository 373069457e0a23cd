"""Where a person is: the path of its ground point, its heading, speed and gait phase over time.

The motion patterns of :class:`~lidar_pitch_env.config.PersonConfig` set a *target* speed,
heading and gait at each time; the person follows them with human limits, integrated on a fixed
grid of ``DT_S`` (explicit midpoint rule, exact for constant speed and heading)::

    v'   = a sign(v* - v)  until v = v*             speed: constant acceleration a
    psi' = clip(k_psi wrap(psi* - psi), -w, w)       heading, turn-rate bound w
    r'   = clip((r* - r) / tau, -1/tau, 1/tau)       run weight (0 walk, 1 run)
    phi' = v / L(r)                                  gait phase (cycles); L: stride length
    x'   = v (cos psi, sin psi)                      ground point

``L(r)`` is the clip's stride (the root's advance per cycle) scaled by the person's height and
interpolated between walk and run, so a clip plays at ``v / (clip speed * h / h_skeleton)`` and
the feet do not slide. Patterns:

* ``line``: ``v* = speed``, ``psi* = heading``.
* ``static``: ``v* = 0``, ``psi* = heading`` (the way the person faces).
* ``stop_and_go``: ``v* = speed`` for ``go_s``, then ``0`` for ``stop_s``, repeated; heading
  fixed. Stopping and starting take ``speed / a`` (the acceleration bound).
* ``random``: pieces of ``segment_s``; each piece draws a waypoint in the start band (range and
  azimuth) and a speed in ``[0.4, 1] * speed_m_s``, and heads for the waypoint. Drawing
  waypoints in the band keeps a random walker in front of the scanner.

The grid is extended lazily, always in order, so a pose at time ``t`` does not depend on which
times were asked before: the same seed gives bit-identical paths. Before ``t = 0`` the person is
extrapolated backwards at its initial velocity.
"""

from __future__ import annotations

import math

import numpy as np

from lidar_pitch_device._jit import jit
from lidar_pitch_env.config import PersonConfig

DT_S = 0.01  # integration grid of the path (s)
CHUNK_STEPS = 1000  # the grid grows by this many steps at a time (10 s)
ACCEL_M_S2 = 2.0  # speed changes at this rate until it meets its target
TURN_RATE_RAD_S = math.radians(90.0)  # heading changes at most this fast
TURN_GAIN_1_S = 3.0  # k_psi: smooth approach of the target heading
HEADING_SNAP_RAD = 1e-4  # a heading this close to its target takes it
GAIT_BLEND_S = 0.5  # tau: walk <-> run transition time
RUN_ABOVE_M_S = 2.0  # gait "auto" runs above this speed
RANDOM_SPEED_FRACTION = (0.4, 1.0)  # random pieces' speed band, as fractions of speed_m_s

# columns of the grid
X, Y, HEADING, SPEED, PHASE, RUN = range(6)


def _wrap(angle_rad: float) -> float:
    """Angle into ``[-pi, pi)``."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


_MOTION_CODE = {"line": 0, "static": 1, "stop_and_go": 2, "random": 3}
_GAIT_CODE = {"auto": 0, "walk": 1, "run": 2}


@jit
def _integrate(state, n0, out, motion, gait, speed_c, go_s, stop_s, segment_s, walk_m, run_m,
               pieces, headings, reached):  # pragma: no cover - compiled; py_func is tested
    """:meth:`Path._extend_python`'s loop, operation for operation, for ``len(out)`` grid steps.

    ``state`` = ``[x, y, heading, speed, phase, run]`` (updated in place); ``pieces`` the
    ``random`` pattern's waypoints and speeds drawn so far, ``headings[:reached]`` the headings
    of those reached (the others are set here, from the state where each is first needed).
    Returns the new ``reached``.
    """
    x, y, heading, speed, phase, run = state[0], state[1], state[2], state[3], state[4], state[5]
    dt = DT_S
    two_pi = 2.0 * math.pi
    for i in range(len(out)):
        t = (n0 + i) * dt
        # the pattern's target (Path._target)
        if motion == 0:
            v_t, h_t, g_speed = speed_c, heading, speed_c
        elif motion == 1:
            v_t, h_t, g_speed = 0.0, heading, speed_c
        elif motion == 2:
            v_t = speed_c if (t % (go_s + stop_s)) < go_s else 0.0
            h_t, g_speed = heading, speed_c
        else:
            k = int(t // segment_s)
            while reached <= k:
                headings[reached] = math.atan2(pieces[reached, 1] - y, pieces[reached, 0] - x)
                reached += 1
            v_t, h_t = pieces[k, 2], headings[k]
            g_speed = v_t
        if gait == 0:
            r_t = 1.0 if g_speed > RUN_ABOVE_M_S else 0.0
        else:
            r_t = 1.0 if gait == 2 else 0.0
        dv = max(-ACCEL_M_S2 * dt, min(ACCEL_M_S2 * dt, v_t - speed))
        turn = (h_t - heading + math.pi) % two_pi - math.pi
        if abs(turn) < HEADING_SNAP_RAD:
            dh = turn
        else:
            dh = max(-TURN_RATE_RAD_S * dt, min(TURN_RATE_RAD_S * dt, TURN_GAIN_1_S * turn * dt))
        dr = max(-dt / GAIT_BLEND_S, min(dt / GAIT_BLEND_S, r_t - run))
        v_mid, h_mid, r_mid = speed + 0.5 * dv, heading + 0.5 * dh, run + 0.5 * dr
        x += v_mid * math.cos(h_mid) * dt
        y += v_mid * math.sin(h_mid) * dt
        phase += v_mid / (walk_m + r_mid * (run_m - walk_m)) * dt
        speed, heading, run = speed + dv, heading + dh, run + dr
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = x, y, heading, speed, phase, run
    state[0], state[1], state[2], state[3], state[4], state[5] = x, y, heading, speed, phase, run
    return reached


class Path:
    """The time course of one person's ground point, heading, speed, gait phase and gait.

    :param config: the person's motion pattern.
    :param start_xy_m: ground point at ``t = 0``.
    :param heading_rad: heading at ``t = 0`` (``line``, ``stop_and_go``, ``static``; ``random``
        heads for its first waypoint instead).
    :param strides_m: stride length (advance per gait cycle) of the walk and run clips at the
        person's height.
    :param phase0: gait phase at ``t = 0`` (cycles).
    :param rng: draws the ``random`` pattern's pieces (waypoints, speeds) as they are reached.
    """

    def __init__(
        self,
        config: PersonConfig,
        start_xy_m: tuple[float, float],
        heading_rad: float,
        strides_m: tuple[float, float],
        phase0: float,
        rng: np.random.Generator,
    ) -> None:
        self.config = config
        self.strides_m = strides_m
        self._rng = rng
        self._pieces: list[tuple[float, float, float]] = []  # (waypoint x, y, speed) per piece
        self._drawn: list[tuple[float, float, float]] = []  # drawn ahead, not reached yet
        self._piece_heading: list[float] = []
        x, y = start_xy_m
        speed, heading, run = self._target(0.0, x, y, heading_rad)
        if config.motion == "random":
            heading = self._piece_heading[0]
        self._heading0 = heading
        self._rows = np.array([[x, y, heading, speed, phase0, run]])
        self._state = [x, y, heading, speed, phase0, run]

    # -- targets ------------------------------------------------------------------------------
    def _gait(self, speed: float) -> float:
        gait = self.config.gait
        if gait == "auto":
            return 1.0 if speed > RUN_ABOVE_M_S else 0.0
        return 1.0 if gait == "run" else 0.0

    def _target(self, t: float, x: float, y: float, heading: float) -> tuple[float, float, float]:
        """Target speed (m/s), heading (rad) and run weight at time ``t`` from state ``x, y``."""
        c = self.config
        if c.motion == "line":
            return c.speed_m_s, heading, self._gait(c.speed_m_s)
        if c.motion == "static":
            return 0.0, heading, self._gait(c.speed_m_s)
        if c.motion == "stop_and_go":
            going = (t % (c.go_s + c.stop_s)) < c.go_s
            return (c.speed_m_s if going else 0.0), heading, self._gait(c.speed_m_s)
        k = int(t // c.segment_s)
        while len(self._pieces) <= k:
            self._draw_piece(x, y)
        wx, wy, speed = self._pieces[k]
        return speed, self._piece_heading[k], self._gait(speed)

    def _draw_piece(self, x: float, y: float) -> None:
        wx, wy, speed = self._draw_waypoint()
        self._pieces.append((wx, wy, speed))
        self._piece_heading.append(math.atan2(wy - y, wx - x))

    def _draw_waypoint(self) -> tuple[float, float, float]:
        """The next piece's waypoint and speed (the only draws of this path's generator)."""
        if self._drawn:  # drawn ahead by the compiled integration, not reached yet
            return self._drawn.pop(0)
        return self._draw_new()

    def _draw_new(self) -> tuple[float, float, float]:
        c = self.config
        r = self._rng.uniform(*c.start_range_m)
        az = math.radians(self._rng.uniform(*c.start_azimuth_deg))
        speed = c.speed_m_s * self._rng.uniform(*RANDOM_SPEED_FRACTION)
        return r * math.cos(az), r * math.sin(az), speed

    # -- integration --------------------------------------------------------------------------
    def _stride(self, run: float) -> float:
        walk_m, run_m = self.strides_m
        return walk_m + run * (run_m - walk_m)

    def _extend(self) -> None:
        """Integrate ``CHUNK_STEPS`` more grid steps: :meth:`_extend_python` in a compiled loop."""
        c = self.config
        n0 = len(self._rows) - 1
        if c.motion == "random":  # draw, in order, every piece the chunk may reach
            last = int(((n0 + CHUNK_STEPS - 1) * DT_S) // c.segment_s)
            while len(self._pieces) + len(self._drawn) <= last:
                self._drawn.append(self._draw_new())
        pieces = np.array(self._pieces + self._drawn, dtype=float).reshape(-1, 3)
        headings = np.array(self._piece_heading + [math.nan] * len(self._drawn))
        state = np.array(self._state, dtype=float)
        out = np.empty((CHUNK_STEPS, 6))
        reached = _integrate(state, n0, out, _MOTION_CODE[c.motion], _GAIT_CODE[c.gait], float(c.speed_m_s),
                             float(c.go_s), float(c.stop_s), float(c.segment_s), float(self.strides_m[0]),
                             float(self.strides_m[1]), pieces, headings, len(self._pieces))
        for k in range(len(self._pieces), reached):
            self._pieces.append(self._drawn.pop(0))
            self._piece_heading.append(float(headings[k]))
        self._state = state.tolist()
        self._rows = np.concatenate([self._rows, out])

    def _extend_python(self) -> None:
        """Integrate ``CHUNK_STEPS`` more grid steps (explicit midpoint rule): the reference."""
        x, y, heading, speed, phase, run = self._state
        n0 = len(self._rows) - 1
        out = np.empty((CHUNK_STEPS, 6))
        dt = DT_S
        for i in range(CHUNK_STEPS):
            t = (n0 + i) * dt
            v_t, h_t, r_t = self._target(t, x, y, heading)
            dv = max(-ACCEL_M_S2 * dt, min(ACCEL_M_S2 * dt, v_t - speed))
            turn = _wrap(h_t - heading)
            if abs(turn) < HEADING_SNAP_RAD:
                dh = turn
            else:
                dh = max(-TURN_RATE_RAD_S * dt, min(TURN_RATE_RAD_S * dt, TURN_GAIN_1_S * turn * dt))
            dr = max(-dt / GAIT_BLEND_S, min(dt / GAIT_BLEND_S, r_t - run))
            v_mid, h_mid, r_mid = speed + 0.5 * dv, heading + 0.5 * dh, run + 0.5 * dr
            x += v_mid * math.cos(h_mid) * dt
            y += v_mid * math.sin(h_mid) * dt
            phase += v_mid / self._stride(r_mid) * dt
            speed, heading, run = speed + dv, heading + dh, run + dr
            out[i] = (x, y, heading, speed, phase, run)
        self._state = [x, y, heading, speed, phase, run]
        self._rows = np.concatenate([self._rows, out])

    def sample(self, t_s: float) -> tuple[float, float, float, float, float, float]:
        """``(x, y, heading, speed, phase, run)`` at time ``t_s`` (linear between grid steps)."""
        if t_s < 0.0:
            x, y, heading, speed, phase, run = self._rows[0].tolist()
            return (
                x + speed * math.cos(heading) * t_s,
                y + speed * math.sin(heading) * t_s,
                heading,
                speed,
                phase + speed / self._stride(run) * t_s,
                run,
            )
        s = t_s / DT_S
        i = int(s)
        while i + 1 >= len(self._rows):
            self._extend()
        f = s - i
        (a0, a1, a2, a3, a4, a5), (b0, b1, b2, b3, b4, b5) = self._rows[i : i + 2].tolist()
        # a + f (b - a), in Python floats, written out
        return (a0 + f * (b0 - a0), a1 + f * (b1 - a1), a2 + f * (b2 - a2), a3 + f * (b3 - a3),
                a4 + f * (b4 - a4), a5 + f * (b5 - a5))
