"""The pitching head: a PyBullet multibody on a revolute joint, driven by a geared DC motor.

The head's rigid-body dynamics (its inertia, its centre of mass off the axis, gravity) run in a
PyBullet client of their own that holds only the device: people and scenery never touch the
head, so keeping them out of this world makes each 1 kHz physics step cost a few microseconds
instead of a broadphase over the whole scene. The sensing world (scene, people, ray casts,
camera) lives in :mod:`lidar_pitch_env.world`.

Joint convention: the axis is ``-y`` so that a positive joint angle pitches the front up
(docs/models.md, frames and signs).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from lidar_pitch_device.config import DeviceConfig
from lidar_pitch_env.bullet import connect
from lidar_pitch_env.motor import GearedMotor

GRAVITY_M_S2 = 9.81
_TORQUE = pb.TORQUE_CONTROL


class PitchDevice:
    """Head, motor, gear backlash, end stops and encoder, stepped at the physics rate.

    :param config: the device's configuration.
    :param dt_s: physics step (1 ms or finer).
    """

    def __init__(self, config: DeviceConfig, dt_s: float) -> None:
        self.config = config
        self.dt_s = dt_s
        self.motor = GearedMotor(config.motor, dt_s)
        head = config.head
        self._limits_rad = tuple(math.radians(a) for a in head.pitch_limits_deg)
        self._stop_k = head.end_stop_stiffness_nm_rad
        self._bearing = config.motor.output_viscous_friction_nm_s
        self._quantum_rad = 2.0 * math.pi / config.encoder.counts_per_turn
        self._encoder_offset_rad = 0.0
        self._client = connect()
        self._cid = self._client._client
        self._build()
        self.time_s = 0.0
        self.pitch_rad = 0.0
        self.pitch_rate_rad_s = 0.0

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
        """The head's inertia about the pitch axis, as PyBullet integrates it."""
        mass_matrix = self._client.calculateMassMatrix(self.body_id, [self.pitch_rad])
        return float(mass_matrix[0][0])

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
        self._client.resetJointState(self.body_id, 0, pitch_rad, 0.0)
        self.time_s = 0.0
        self.pitch_rad = pitch_rad
        self.pitch_rate_rad_s = 0.0

    def step(self, command_v: float) -> None:
        """Advance one physics step with the motor driver commanded to ``command_v``."""
        self.run(1, command_v)

    def run(self, n: int, command_v: float, controller=None, t0_s: float = 0.0) -> tuple[list[float], list[float]]:
        """Run ``n`` physics steps; return the true pitches and encoder readings, ``n + 1`` each
        (the first before the first step).

        With ``controller`` (a callable ``(encoder_rad, t_s) -> volts``, an MCU's update) the
        voltage of step ``j`` is its answer to the reading before that step at
        ``t0_s + j dt``; without it ``command_v`` is held (:meth:`step` is ``run(1, command_v)``).
        One loop with its constants bound locally: this is the simulator's innermost loop (raw
        pybullet calls with the client id: BulletClient's wrapper costs more than the physics).
        """
        motor_step = self.motor.step
        set_torque, step_sim, joint_state = pb.setJointMotorControl2, pb.stepSimulation, pb.getJointState
        cid, body, h = self._cid, self.body_id, self.dt_s
        lo, hi = self._limits_rad
        stop_k, bearing = self._stop_k, self._bearing
        q, off = self._quantum_rad, self._encoder_offset_rad
        floor = math.floor
        theta, omega = self.pitch_rad, self.pitch_rate_rad_s
        reading = (floor((theta + off) / q) + 0.5) * q
        pitch, enc = [theta], [reading]
        volts = command_v
        for j in range(n):
            if controller is not None:
                volts = controller(reading, t0_s + j * h)
            tau = motor_step(volts, theta, omega) - bearing * omega
            if theta < lo:
                tau += stop_k * (lo - theta) - 0.5 * omega
            elif theta > hi:
                tau += stop_k * (hi - theta) - 0.5 * omega
            set_torque(body, 0, _TORQUE, force=tau, physicsClientId=cid)
            step_sim(physicsClientId=cid)
            theta, omega = joint_state(body, 0, physicsClientId=cid)[:2]
            reading = (floor((theta + off) / q) + 0.5) * q
            pitch.append(theta)
            enc.append(reading)
        self.pitch_rad, self.pitch_rate_rad_s = theta, omega
        self.time_s += n * h
        return pitch, enc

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
