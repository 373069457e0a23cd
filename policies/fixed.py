"""Fixed-sweep baselines: the whole default range at a constant pitch speed (paper Table 7)."""

from __future__ import annotations

import numpy as np

from lidar_pitch_device.actions import encode_sweep
from policies.base import Policy


class FixedSweep(Policy):
    """Sweep a fixed range at a fixed speed, whatever the scene.

    :param speed_deg_s: the pitch speed.
    :param range_deg: the range (default: the env's full ``sweep.pitch_range_deg``).
    """

    def __init__(self, speed_deg_s: float, range_deg: tuple[float, float] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        if self.action_type != "sweep":
            raise ValueError("FixedSweep commands sweeps: use action_type='sweep'")
        if not speed_deg_s > 0:
            raise ValueError(f"speed_deg_s: must be > 0, got {speed_deg_s!r}")
        self.speed_deg_s = float(speed_deg_s)
        self.range_deg = tuple(range_deg) if range_deg is not None else self.sweep.pitch_range_deg
        self.name = f"fixed-{speed_deg_s:g}"
        self._action = encode_sweep(self.range_deg[0], self.range_deg[1], self.speed_deg_s, self.sweep)
        #: (low, high, speed) in degrees: what every step commands
        self.last_command_deg = (float(self.range_deg[0]), float(self.range_deg[1]), self.speed_deg_s)

    def act(self, observation) -> np.ndarray:
        return self._action.copy()
