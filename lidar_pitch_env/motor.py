"""DC servo motor, gearbox and gear backlash, referred to the output shaft.

The motor side is integrated here in scalar Python (it runs at the physics rate, so no numpy in
the hot path); the output side (the head, loaded by gravity) is a PyBullet multibody in
:mod:`lidar_pitch_env.device`, which receives the torque that crosses the gear mesh.

All motor-side quantities are referred to the output: ``phi = theta_m / N`` is the motor angle
seen at the output, ``J_r = J_m N^2`` the reflected rotor inertia. With ``u`` the voltage after
saturation and dead zone::

    L di/dt    = u - R i - k_e N dphi/dt                          (armature)
    J_r ddphi  = N k_t i - b_m N^2 dphi - N tau_c sign(dphi) - tau_g   (rotor, Karnopp stiction)
    tau_g      = k_g dz(phi - theta) + c_g (dphi - dtheta)   while the teeth touch, else 0

``dz`` is the backlash dead band of total width ``b`` (``dz(x) = x - b/2`` above ``b/2``,
``x + b/2`` below ``-b/2``, 0 inside), and the mesh can push but never pull: a torque whose
sign differs from the mesh deflection's is cut to 0. The current uses the exact exponential
update for a step (the electrical time constant ``L/R`` is shorter than a physics step).
"""

from __future__ import annotations

import math

import numpy as np

from lidar_pitch_device.config import MotorConfig

_STICTION_SPEED_RAD_S = 1.0e-4  # below this the rotor counts as standing (Karnopp's window)


class GearedMotor:
    """DC motor with gearbox and backlash, driving an output shaft.

    :param config: the motor's nominal parameters.
    :param dt_s: the physics step.
    """

    def __init__(self, config: MotorConfig, dt_s: float) -> None:
        self.config = config
        self.dt_s = dt_s
        self._scale = (1.0, 1.0, 1.0)  # per-episode (resistance, friction, torque constant) factors
        self._derive()
        self.reset()

    # -- parameters -------------------------------------------------------------------------
    def randomize(self, rng: np.random.Generator) -> None:
        """Draw this unit's deviation from the nominal parameters (``parameter_spread``)."""
        s = self.config.parameter_spread
        self._scale = tuple(float(x) for x in rng.uniform(1.0 - s, 1.0 + s, size=3))
        self._derive()

    def _derive(self) -> None:
        c = self.config
        r_scale, f_scale, k_scale = self._scale
        n = c.gear_ratio
        self.resistance_ohm = c.resistance_ohm * r_scale
        self.torque_constant_nm_a = c.torque_constant_nm_a * k_scale
        self._n_kt = n * self.torque_constant_nm_a  # N k_t: output torque per ampere
        self._n_ke = n * self.torque_constant_nm_a  # N k_e: back-EMF per output rad/s
        self._inv_jr = 1.0 / (c.rotor_inertia_kg_m2 * n * n)  # 1 / J_r
        self._b_r = c.viscous_friction_nm_s * n * n * f_scale  # b_m N^2
        self._tau_c = c.coulomb_friction_nm * n * f_scale  # N tau_c
        self._half_gap = 0.5 * math.radians(c.backlash_deg)
        self._i_max = c.current_limit_a
        self._supply = c.supply_v
        self._dead_zone = c.dead_zone_v
        self._k_g = c.gear_stiffness_nm_rad
        self._c_g = c.gear_damping_nm_s_rad
        self._decay = math.exp(-self.dt_s * self.resistance_ohm / c.inductance_h)  # e^{-h R / L}

    # -- state ------------------------------------------------------------------------------
    def reset(self, output_angle_rad: float = 0.0, preload_sign: float = 0.0) -> None:
        """Start at rest; ``preload_sign`` places the rotor against one flank of the gap."""
        self.current_a = 0.0
        self.phi_rad = output_angle_rad + preload_sign * self._half_gap
        self.phi_rate_rad_s = 0.0
        self.voltage_v = 0.0
        self.gear_torque_nm = 0.0

    def step(self, command_v: float, theta_rad: float, theta_rate_rad_s: float) -> float:
        """Advance one physics step; return the torque the gear applies to the output.

        Scalar Python with the constants bound in :meth:`_derive`: this runs 1000 times a
        simulated second.
        """
        # supply saturation, then the driver's dead zone
        u = command_v if command_v < self._supply else self._supply
        if u < -self._supply:
            u = -self._supply
        dz = self._dead_zone
        u = u - dz if u > dz else (u + dz if u < -dz else 0.0)
        self.voltage_v = u
        # gear mesh: tau_g = k_g dz(phi - theta) + c_g (dphi - dtheta), push only
        w = self.phi_rate_rad_s
        gap = self.phi_rad - theta_rad
        half = self._half_gap
        tau_g = 0.0
        if gap > half or gap < -half:
            deflection = gap - half if gap > half else gap + half
            tau_g = self._k_g * deflection + self._c_g * (w - theta_rate_rad_s)
            if tau_g * deflection < 0.0:
                tau_g = 0.0
        self.gear_torque_nm = tau_g
        # armature: i = i_ss + (i - i_ss) e^{-hR/L},  i_ss = (u - k_e N dphi) / R, then the limit
        i_ss = (u - self._n_ke * w) / self.resistance_ohm
        i = i_ss + (self.current_a - i_ss) * self._decay
        i_max = self._i_max
        i = i_max if i > i_max else (-i_max if i < -i_max else i)
        self.current_a = i
        # rotor: J_r ddphi = N k_t i - b_r dphi - tau_c sign(dphi) - tau_g  (semi-implicit Euler)
        drive = self._n_kt * i - tau_g
        tau_c = self._tau_c
        if -_STICTION_SPEED_RAD_S < w < _STICTION_SPEED_RAD_S and -tau_c <= drive <= tau_c:
            w = 0.0  # stuck: static friction holds the rotor
        else:
            friction = tau_c if (w > 0.0 or (w == 0.0 and drive > 0.0)) else -tau_c
            w_new = w + self.dt_s * self._inv_jr * (drive - self._b_r * w - friction)
            if w != 0.0 and w_new * w < 0.0:
                w_new = 0.0  # friction stops the rotor, it does not reverse it
            w = w_new
        self.phi_rate_rad_s = w
        self.phi_rad += self.dt_s * w
        return tau_g
