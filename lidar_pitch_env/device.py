"""The pitching head: a rigid body on a revolute joint, driven by a geared DC motor.

Two backends integrate the head's rigid-body dynamics (its inertia, its centre of mass off the
axis, gravity):

* ``"bullet"``: a PyBullet multibody in a client of its own that holds only the device, stepped
  by ``stepSimulation`` (three PyBullet calls a 1 kHz step). This is the reference model.
* ``"analytic"`` (default): the same one-degree-of-freedom equation, ``J dw = tau + tau_gravity``,
  integrated as Bullet integrates a multibody (semi-implicit Euler: the velocity first, then the
  angle with the new velocity), with ``J`` the box's inertia about its centre plus ``m r^2``, as
  PyBullet computes it. It runs the motor, the head and the encoder of a whole control period
  in one compiled loop (:mod:`lidar_pitch_device._jit`); ``tests/test_speed.py`` checks it
  against the multibody (1e-15 rad over 10 s of a voltage profile that hits the end stop).

The sensing world (scene, people, ray casts, camera) lives in :mod:`lidar_pitch_env.world`.

Joint convention: the axis is ``-y`` so that a positive joint angle pitches the front up
(docs/models.md, frames and signs).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from lidar_pitch_device._jit import jit
from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_env.bullet import connect
from lidar_pitch_env.motor import _STICTION_SPEED_RAD_S, GearedMotor

GRAVITY_M_S2 = 9.81
_TORQUE = pb.TORQUE_CONTROL
BACKENDS = ("analytic", "bullet")

# the kernel's state vector: the head's angle and rate, then the motor's state
_THETA, _OMEGA, _CURRENT, _PHI, _PHI_RATE, _VOLTAGE, _GEAR_TORQUE = range(7)


@jit
def _run_held(n, volts, x, p, pitch, enc, start):  # pragma: no cover - compiled; py_func is tested
    """``n`` physics steps at a held command ``volts``: motor, gear, end stops, head, encoder.

    ``x`` is the state (see ``_THETA``...), updated in place; ``p`` the parameters (see
    :meth:`PitchDevice._kernel_parameters`). Writes the angle and encoder reading after step
    ``i`` into ``pitch[start + i]`` and ``enc[start + i]``. The motor is
    :meth:`GearedMotor.step` operation for operation (bit-identical; the tests compare them).
    """
    (supply, dead_zone, half_gap, k_g, c_g, n_ke, resistance, decay, i_max, n_kt, tau_c, inv_jr, b_r,
     h, lo, hi, stop_k, bearing, inertia, neg_mg, com_x, com_z, q, off) = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12],
        p[13], p[14], p[15], p[16], p[17], p[18], p[19], p[20], p[21], p[22], p[23])
    theta, omega = x[0], x[1]
    current, phi, w = x[2], x[3], x[4]
    u, tau_g = x[5], x[6]
    for i in range(n):
        # -- the motor (GearedMotor.step) --
        u = volts if volts < supply else supply
        if u < -supply:
            u = -supply
        u = u - dead_zone if u > dead_zone else (u + dead_zone if u < -dead_zone else 0.0)
        gap = phi - theta
        tau_g = 0.0
        if gap > half_gap or gap < -half_gap:
            deflection = gap - half_gap if gap > half_gap else gap + half_gap
            tau_g = k_g * deflection + c_g * (w - omega)
            if tau_g * deflection < 0.0:
                tau_g = 0.0
        i_ss = (u - n_ke * w) / resistance
        cur = i_ss + (current - i_ss) * decay
        current = i_max if cur > i_max else (-i_max if cur < -i_max else cur)
        drive = n_kt * current - tau_g
        if -_STICTION_SPEED_RAD_S < w < _STICTION_SPEED_RAD_S and -tau_c <= drive <= tau_c:
            w = 0.0
        else:
            friction = tau_c if (w > 0.0 or (w == 0.0 and drive > 0.0)) else -tau_c
            w_new = w + h * inv_jr * (drive - b_r * w - friction)
            if w != 0.0 and w_new * w < 0.0:
                w_new = 0.0
            w = w_new
        phi += h * w
        # -- the head: bearing, end stops, gravity; semi-implicit Euler as Bullet's multibody --
        tau = tau_g - bearing * omega
        if theta < lo:
            tau += stop_k * (lo - theta) - 0.5 * omega
        elif theta > hi:
            tau += stop_k * (hi - theta) - 0.5 * omega
        tau += neg_mg * (com_x * math.cos(theta) - com_z * math.sin(theta))
        omega = omega + h * tau / inertia
        theta = theta + h * omega
        pitch[start + i] = theta
        enc[start + i] = (math.floor((theta + off) / q) + 0.5) * q
    x[0], x[1] = theta, omega
    x[2], x[3], x[4] = current, phi, w
    x[5], x[6] = u, tau_g


class PitchDevice:
    """Head, motor, gear backlash, end stops and encoder, stepped at the physics rate.

    :param config: the device's configuration.
    :param dt_s: physics step (1 ms or finer).
    :param backend: ``"analytic"`` (default, compiled) or ``"bullet"`` (the PyBullet multibody,
        the reference model); see the module docstring.
    """

    def __init__(self, config: DeviceConfig, dt_s: float, backend: str = "analytic") -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend: must be one of {BACKENDS}, got {backend!r}")
        self.config = config
        self.dt_s = dt_s
        self.backend = backend
        self.motor = GearedMotor(config.motor, dt_s)
        head = config.head
        self._limits_rad = tuple(math.radians(a) for a in head.pitch_limits_deg)
        self._stop_k = head.end_stop_stiffness_nm_rad
        self._bearing = config.motor.output_viscous_friction_nm_s
        self._quantum_rad = 2.0 * math.pi / config.encoder.counts_per_turn
        self._encoder_offset_rad = 0.0
        self._client = None
        if backend == "bullet":
            self._client = connect()
            self._cid = self._client._client
            self._build()
        self.time_s = 0.0
        self.pitch_rad = 0.0
        self.pitch_rate_rad_s = 0.0
        self._params = self._kernel_parameters()

    # -- construction -----------------------------------------------------------------------
    def _build(self) -> None:
        c = self._client
        head = self.config.head
        c.setGravity(0.0, 0.0, -GRAVITY_M_S2)
        c.setTimeStep(self.dt_s)
        half = [0.5 * s for s in head.size_m]
        box = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        self.body_id = c.createMultiBody(
            baseMass=0.0,
            basePosition=[0.0, 0.0, head.pivot_height_m],
            linkMasses=[head.mass_kg],
            linkCollisionShapeIndices=[box],
            linkVisualShapeIndices=[-1],
            linkPositions=[[0.0, 0.0, 0.0]],
            linkOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkInertialFramePositions=[list(head.com_offset_m)],
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkParentIndices=[0],
            linkJointTypes=[pb.JOINT_REVOLUTE],
            linkJointAxis=[[0.0, -1.0, 0.0]],
        )
        # The collision box sits at the COM, so PyBullet's inertia is the box's about its centre;
        # the offset from the axis adds m r^2 through the multibody's kinematics.
        c.changeDynamics(self.body_id, 0, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
        c.setCollisionFilterGroupMask(self.body_id, -1, 0, 0)
        c.setCollisionFilterGroupMask(self.body_id, 0, 0, 0)
        c.setJointMotorControl2(self.body_id, 0, pb.VELOCITY_CONTROL, force=0.0)

    @property
    def inertia_kg_m2(self) -> float:
        """The head's inertia about the pitch axis: the box's about its centre (at the COM) plus
        ``m r^2``; with the ``bullet`` backend, as PyBullet's mass matrix has it."""
        if self._client is not None:
            mass_matrix = self._client.calculateMassMatrix(self.body_id, [self.pitch_rad])
            return float(mass_matrix[0][0])
        head = self.config.head
        (sx, _, sz), (x, _, z), m = head.size_m, head.com_offset_m, head.mass_kg
        return m * (sx * sx + sz * sz) / 12.0 + m * (x * x + z * z)

    def gravity_torque_nm(self, pitch_rad: float) -> float:
        """Gravity's torque about the axis at a pitch (positive lifts the front)."""
        x, _, z = self.config.head.com_offset_m
        # COM in the world (x-z plane) at pitch theta: (x cos - z sin... ) -> torque = -m g x_w
        x_world = x * math.cos(pitch_rad) - z * math.sin(pitch_rad)
        return -self.config.head.mass_kg * GRAVITY_M_S2 * x_world

    # -- episode ----------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, pitch_rad: float = 0.0) -> None:
        """Start at rest at ``pitch_rad`` with this unit's drawn parameters and assembly error."""
        self.motor.randomize(rng)
        off = math.radians(self.config.encoder.zero_offset_max_deg)
        self._encoder_offset_rad = float(rng.uniform(-off, off))
        # Gravity pulls the front down or up: the rotor starts against the flank that holds it.
        preload = 1.0 if self.gravity_torque_nm(pitch_rad) < 0 else -1.0
        self.motor.reset(pitch_rad, preload_sign=preload)
        if self._client is not None:
            self._client.resetJointState(self.body_id, 0, pitch_rad, 0.0)
        self._params = self._kernel_parameters()
        self.time_s = 0.0
        self.pitch_rad = pitch_rad
        self.pitch_rate_rad_s = 0.0

    def step(self, command_v: float) -> None:
        """Advance one physics step with the motor driver commanded to ``command_v``."""
        self.run(1, command_v)

    def run(self, n: int, command_v: float, controller=None, t0_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Run ``n`` physics steps; return the true pitches and encoder readings, ``n + 1`` each
        (the first before the first step).

        With ``controller`` (an MCU: an :class:`~lidar_pitch_device.control.OnboardController`, or
        any callable ``(encoder_rad, t_s) -> volts``) the voltage of step ``j`` is its answer to
        the reading before that step at ``t0_s + j dt``; without it ``command_v`` is held
        (:meth:`step` is ``run(1, command_v)``). An OnboardController is called only where its
        output may change (its PID ticks): the steps in between run in one compiled loop at the
        held voltage, and their readings reach its observer afterwards in one batch
        (:meth:`~lidar_pitch_device.control.OnboardController.observe`), which is exactly what
        calling it at every step does.
        """
        pitch, enc = np.empty(n + 1), np.empty(n + 1)
        pitch[0] = self.pitch_rad
        enc[0] = self.encoder_rad
        if self._client is not None:
            self._run_bullet(n, command_v, controller, t0_s, pitch, enc)
        elif controller is None:
            self._run_analytic(0, n, command_v, pitch, enc)
        elif hasattr(controller, "hold_steps"):  # an MCU: call it at its ticks only
            h = self.dt_s
            times = t0_s + np.arange(n) * h  # t0_s + j h, as the per-step call computes it
            j = 0
            while j < n:
                volts = controller.update(float(enc[j]), float(times[j]))
                m = 1 + controller.hold_steps(times[j + 1:])  # steps at this voltage
                self._run_analytic(j, m, volts, pitch, enc)
                if m > 1:
                    controller.observe(enc[j + 1:j + m], times[j + 1:j + m])
                j += m
        else:
            h = self.dt_s
            for j in range(n):
                self._run_analytic(j, 1, controller(float(enc[j]), t0_s + j * h), pitch, enc)
        self.time_s += n * self.dt_s
        return pitch, enc

    def _kernel_parameters(self) -> np.ndarray:
        m, head = self.motor, self.config.head
        lo, hi = self._limits_rad
        return np.array([
            m._supply, m._dead_zone, m._half_gap, m._k_g, m._c_g, m._n_ke, m.resistance_ohm, m._decay,
            m._i_max, m._n_kt, m._tau_c, m._inv_jr, m._b_r,
            self.dt_s, lo, hi, self._stop_k, self._bearing, self.inertia_kg_m2,
            -head.mass_kg * GRAVITY_M_S2, head.com_offset_m[0], head.com_offset_m[2],
            self._quantum_rad, self._encoder_offset_rad,
        ])

    def _run_analytic(self, j: int, m: int, volts: float, pitch: np.ndarray, enc: np.ndarray) -> None:
        """Steps ``j .. j + m - 1`` at ``volts`` in the kernel; fills ``pitch``/``enc`` ``[j + 1 .. j + m]``."""
        mot = self.motor
        x = np.array([self.pitch_rad, self.pitch_rate_rad_s, mot.current_a, mot.phi_rad, mot.phi_rate_rad_s,
                      mot.voltage_v, mot.gear_torque_nm])
        _run_held(m, float(volts), x, self._params, pitch, enc, j + 1)
        self.pitch_rad, self.pitch_rate_rad_s = float(x[_THETA]), float(x[_OMEGA])
        mot.current_a, mot.phi_rad, mot.phi_rate_rad_s = float(x[_CURRENT]), float(x[_PHI]), float(x[_PHI_RATE])
        mot.voltage_v, mot.gear_torque_nm = float(x[_VOLTAGE]), float(x[_GEAR_TORQUE])

    def _run_bullet(self, n, command_v, controller, t0_s, pitch, enc) -> None:
        """The reference: :class:`GearedMotor` in Python and the head as a PyBullet multibody.

        One loop with its constants bound locally (raw pybullet calls with the client id:
        BulletClient's wrapper costs more than the physics).
        """
        motor_step = self.motor.step
        set_torque, step_sim, joint_state = pb.setJointMotorControl2, pb.stepSimulation, pb.getJointState
        cid, body, h = self._cid, self.body_id, self.dt_s
        lo, hi = self._limits_rad
        stop_k, bearing = self._stop_k, self._bearing
        q, off = self._quantum_rad, self._encoder_offset_rad
        floor = math.floor
        update = getattr(controller, "update", controller)
        theta, omega = self.pitch_rad, self.pitch_rate_rad_s
        reading = float(enc[0])
        volts = command_v
        for j in range(n):
            if controller is not None:
                volts = update(reading, t0_s + j * h)
            tau = motor_step(volts, theta, omega) - bearing * omega
            if theta < lo:
                tau += stop_k * (lo - theta) - 0.5 * omega
            elif theta > hi:
                tau += stop_k * (hi - theta) - 0.5 * omega
            set_torque(body, 0, _TORQUE, force=tau, physicsClientId=cid)
            step_sim(physicsClientId=cid)
            theta, omega = joint_state(body, 0, physicsClientId=cid)[:2]
            reading = (floor((theta + off) / q) + 0.5) * q
            pitch[j + 1] = theta
            enc[j + 1] = reading
        self.pitch_rad, self.pitch_rate_rad_s = theta, omega

    # -- measurement ------------------------------------------------------------------------
    def encode(self, pitch_rad: float | np.ndarray) -> float | np.ndarray:
        """What the encoder reads at a true pitch: zero offset, then quantised to a count's centre."""
        q = self._quantum_rad
        return (np.floor((pitch_rad + self._encoder_offset_rad) / q) + 0.5) * q

    @property
    def encoder_rad(self) -> float:
        """The encoder's reading now (scalar fast path of :meth:`encode`)."""
        q = self._quantum_rad
        return (math.floor((self.pitch_rad + self._encoder_offset_rad) / q) + 0.5) * q

    @property
    def encoder_quantum_rad(self) -> float:
        return self._quantum_rad

    def close(self) -> None:
        """Release the PyBullet client (safe to call twice)."""
        if self._client is not None:
            try:
                self._client.disconnect()
            except pb.error:
                pass
            self._client = None
