"""Policies made of two policies: ``speed-switch-oracle`` (the true speed of the people in reach chooses
between them) and ``disagreement-gate`` (one kept wherever the other agrees with it).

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


def fast_in_reach(truth: list[dict], device: DeviceConfig, threshold_m_s: float) -> bool:
    """Whether a person of ``truth`` (``info["ground_truth"]``) in the lidar's reach (its range and
    field of view) moves at ``threshold_m_s`` or more, horizontally."""
    lidar = device.lidar
    half_fov = math.radians(lidar.field_of_view_deg) / 2
    for person in truth:
        x, y = float(person["position_m"][0]), float(person["position_m"][1])
        if not (lidar.range_min_m <= math.hypot(x, y) <= lidar.range_max_m) or abs(math.atan2(y, x)) > half_fov:
            continue
        if float(np.linalg.norm(np.asarray(person["velocity_m_s"], dtype=float)[:2])) >= threshold_m_s:
            return True
    return False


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
        return fast_in_reach(self._truth, self.device, self.threshold_m_s)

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


class DisagreementGate(Policy):
    """``base``'s command unless ``other``'s differs from it by more than ``delta`` in some component.

    A way to keep a trained agent exactly where a fine-tuned copy of it agrees with it, and take the
    copy's command only where it departs from its start (``docs/learned-planner.md``, session 22).
    Both policies act on every step; both commands are compared as sent, clipped to [-1, 1]. The gate
    sees what its two policies see and nothing more; an oracle (a policy that reads the ground truth)
    is refused as either.

    :param base: registry spec of the policy kept by default (``;`` between its options).
    :param other: registry spec of the policy taken where it disagrees.
    :param delta: the largest difference in any action component that still counts as agreement (> 0).
    """

    name = "disagreement-gate"

    def __init__(self, base: str = "sb3", other: str = "sb3", delta: float | str = 0.2, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.delta = float(delta)
        v.positive(self.delta, "delta")
        self.base_spec, self.other_spec = str(base), str(other)
        self.base, self.other = _build(base, "base"), _build(other, "other")
        for what, policy in (("base", self.base), ("other", self.other)):
            if policy.uses_ground_truth:
                raise ValueError(f"{what}: {policy.name!r} reads the ground truth; the gate's name says it does not")
        self.requires_camera = self.base.requires_camera or self.other.requires_camera
        rates = {p.camera_frame_rate_hz for p in (self.base, self.other) if p.camera_frame_rate_hz is not None}
        if len(rates) > 1:
            raise ValueError(f"base and other: run at different camera rates {sorted(rates)}")
        self.camera_frame_rate_hz = rates.pop() if rates else None
        self.steps = 0  #: steps since the last reset
        self.other_steps = 0  #: of those, the steps that sent ``other``'s command

    def reset(self) -> None:
        self.base.reset()
        self.other.reset()
        self.steps = self.other_steps = 0

    def observe_info(self, info: dict[str, Any]) -> None:
        self.base.observe_info(info)
        self.other.observe_info(info)

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        base, _ = self.base.predict(observation, deterministic=True)
        other, _ = self.other.predict(observation, deterministic=True)
        base, other = np.asarray(base, dtype=np.float32), np.asarray(other, dtype=np.float32)
        self.steps += 1
        if float(np.max(np.abs(np.clip(other, -1, 1) - np.clip(base, -1, 1)))) > self.delta:
            self.other_steps += 1
            return other
        return base

    def weight_files(self) -> list[Path]:
        return [*self.base.weight_files(), *self.other.weight_files()]

    def settings(self) -> dict[str, Any]:
        return {"base": self.base_spec, "base_settings": self.base.settings(), "other": self.other_spec,
                "other_settings": self.other.settings(), "delta": self.delta}
