"""``speed-switch-oracle``: two sweep policies, the true speed of the people in reach choosing between them.

A privileged teacher for a scan-only student (``train.py agent --bc-teacher speed-switch-oracle``).
The shipped scan agent (``sb3``) sweeps about 41 deg at 11 deg/s in every scene: above fixed-12
on the paper's 1 and 3 m/s walkers and on the turning walker, but never fast enough to catch the
5 m/s runner whole. The students cloned from the range-and-speed models learnt the runners and
lost the turning walker (``docs/learned-planner.md``, session 16). This teacher keeps the first
(``slow``) everywhere but where someone in the lidar's reach moves at ``threshold_m_s`` or more,
and there hands the head to the second (``fast``, default ``cascade-oracle`` over the lidar's
view), so a student of it has to learn one thing from the scan: that a fast target is there.

Both policies act on every step (each keeps its own history: the agent its frame stack, the
cascade its tracks and plan); the switch only chooses whose command is sent. The fast policy
stays in charge for ``hold_s`` after the last step anyone was that fast, so a runner's brief
slowdowns do not flip the head between two plans.

The policies are given as registry specs with ``;`` between their options, since ``,`` separates
this policy's own: ``speed-switch-oracle,fast=cascade-oracle;view=lidar,threshold_m_s=4``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from lidar_pitch_device import validate as v
from lidar_pitch_device.config import DeviceConfig
from policies.base import Policy


def _build(spec: str, what: str) -> Policy:
    from policies.registry import is_policy_name, load_policy, parse_policy_spec, policy_names

    name, options = parse_policy_spec(str(spec).replace(";", ","))
    if not is_policy_name(name):
        raise ValueError(f"{what}: unknown policy {name!r}; valid: {', '.join(policy_names())}")
    policy = load_policy(name, **options)
    if policy.action_type != "sweep":
        raise ValueError(f"{what}: {spec!r} commands {policy.action_type!r}, the switch sends sweeps")
    return policy


class SpeedSwitchOracle(Policy):
    """``slow`` unless someone in the lidar's reach moves at ``threshold_m_s`` or more (the truth), then ``fast``.

    :param slow: registry spec of the policy in charge by default (``;`` between its options).
    :param fast: registry spec of the policy in charge while a fast target is in reach.
    :param threshold_m_s: the horizontal speed that makes a target fast (m/s, > 0).
    :param hold_s: how long ``fast`` stays in charge after the last fast step (s, >= 0).
    """

    name = "speed-switch-oracle"
    uses_ground_truth = True

    def __init__(self, slow: str = "sb3", fast: str = "cascade-oracle;view=lidar", threshold_m_s: float | str = 4.0,
                 hold_s: float | str = 1.0, device: DeviceConfig | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.threshold_m_s = float(threshold_m_s)
        self.hold_s = float(hold_s)
        v.positive(self.threshold_m_s, "threshold_m_s")
        v.non_negative(self.hold_s, "hold_s")
        self.slow_spec, self.fast_spec = str(slow), str(fast)
        self.slow, self.fast = _build(slow, "slow"), _build(fast, "fast")
        self.requires_camera = self.slow.requires_camera or self.fast.requires_camera
        rates = {p.camera_frame_rate_hz for p in (self.slow, self.fast) if p.camera_frame_rate_hz is not None}
        if len(rates) > 1:
            raise ValueError(f"slow and fast: run at different camera rates {sorted(rates)}")
        self.camera_frame_rate_hz = rates.pop() if rates else None
        self.device = device or DeviceConfig()
        self._half_fov = math.radians(self.device.lidar.field_of_view_deg) / 2
        self._truth: list[dict] = []
        self._since_fast = math.inf
        self.in_charge = "slow"  #: whose command the last step sent

    def reset(self) -> None:
        self.slow.reset()
        self.fast.reset()
        self._truth = []
        self._since_fast = math.inf
        self.in_charge = "slow"

    def observe_info(self, info: dict[str, Any]) -> None:
        self._truth = list(info.get("ground_truth", []))
        self.slow.observe_info(info)
        self.fast.observe_info(info)

    def fast_in_reach(self) -> bool:
        """Whether a person in the lidar's reach (range and field) moves at the threshold or more."""
        lidar = self.device.lidar
        for person in self._truth:
            x, y = float(person["position_m"][0]), float(person["position_m"][1])
            if not (lidar.range_min_m <= math.hypot(x, y) <= lidar.range_max_m) or abs(math.atan2(y, x)) > self._half_fov:
                continue
            if float(np.linalg.norm(np.asarray(person["velocity_m_s"], dtype=float)[:2])) >= self.threshold_m_s:
                return True
        return False

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        slow, _ = self.slow.predict(observation, deterministic=True)
        fast, _ = self.fast.predict(observation, deterministic=True)
        self._since_fast = 0.0 if self.fast_in_reach() else self._since_fast + self.dt_s
        self.in_charge = "fast" if self._since_fast <= self.hold_s else "slow"
        return np.asarray(fast if self.in_charge == "fast" else slow, dtype=np.float32)

    def weight_files(self) -> list[Path]:
        return [*self.slow.weight_files(), *self.fast.weight_files()]

    def settings(self) -> dict[str, Any]:
        return {"slow": self.slow_spec, "slow_settings": self.slow.settings(), "fast": self.fast_spec,
                "fast_settings": self.fast.settings(), "threshold_m_s": self.threshold_m_s, "hold_s": self.hold_s}
