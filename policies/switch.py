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


class PolicyPair(Policy):
    """Two named sweep policies that both act on every step, one command of the two sent.

    What the two kinds below share: building both from registry specs, the camera they need, their
    resets and info, their weight files and settings. ``roles`` names the two (their attributes, the
    keys of :meth:`settings`, the messages); a subclass chooses between their commands in :meth:`act`.
    """

    roles: tuple[str, str] = ("first", "second")

    def __init__(self, first: str, second: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._specs = (str(first), str(second))
        self._pair = (_build(first, self.roles[0]), _build(second, self.roles[1]))
        for role, policy in zip(self.roles, self._pair):
            setattr(self, role, policy)
        self.requires_camera = any(p.requires_camera for p in self._pair)
        rates = {p.camera_frame_rate_hz for p in self._pair if p.camera_frame_rate_hz is not None}
        if len(rates) > 1:
            raise ValueError(f"{self.roles[0]} and {self.roles[1]}: run at different camera rates {sorted(rates)}")
        self.camera_frame_rate_hz = rates.pop() if rates else None

    def reset(self) -> None:
        for policy in self._pair:
            policy.reset()

    def observe_info(self, info: dict[str, Any]) -> None:
        for policy in self._pair:
            policy.observe_info(info)

    def commands(self, observation: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Both policies' deterministic commands on ``observation`` (each keeps its own history)."""
        a, b = (np.asarray(p.predict(observation, deterministic=True)[0], dtype=np.float32) for p in self._pair)
        return a, b

    def weight_files(self) -> list[Path]:
        return [f for policy in self._pair for f in policy.weight_files()]

    def settings(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for role, spec, policy in zip(self.roles, self._specs, self._pair):
            out[role] = spec
            out[f"{role}_settings"] = policy.settings()
        return out


class SpeedSwitchOracle(PolicyPair):
    """``slow`` unless someone in the lidar's reach moves at ``threshold_m_s`` or more (the truth), then ``fast``.

    :param slow: registry spec of the policy in charge by default (``;`` between its options).
    :param fast: registry spec of the policy in charge while a fast target is in reach.
    :param threshold_m_s: the horizontal speed that makes a target fast (m/s, > 0).
    :param hold_s: how long ``fast`` stays in charge after the last fast step (s, >= 0).
    """

    name = "speed-switch-oracle"
    uses_ground_truth = True
    roles = ("slow", "fast")

    def __init__(self, slow: str = "sb3", fast: str = "cascade-oracle;view=lidar", threshold_m_s: float | str = 4.0,
                 hold_s: float | str = 1.0, device: DeviceConfig | None = None, **kwargs: Any) -> None:
        self.threshold_m_s = float(threshold_m_s)
        self.hold_s = float(hold_s)
        v.positive(self.threshold_m_s, "threshold_m_s")
        v.non_negative(self.hold_s, "hold_s")
        super().__init__(slow, fast, **kwargs)
        self.device = device or DeviceConfig()
        self._truth: list[dict] = []
        self._since_fast = math.inf
        self.in_charge = "slow"  #: whose command the last step sent

    def reset(self) -> None:
        super().reset()
        self._truth = []
        self._since_fast = math.inf
        self.in_charge = "slow"

    def observe_info(self, info: dict[str, Any]) -> None:
        self._truth = list(info.get("ground_truth", []))
        super().observe_info(info)

    def fast_in_reach(self) -> bool:
        """Whether a person in the lidar's reach (range and field) moves at the threshold or more."""
        return fast_in_reach(self._truth, self.device, self.threshold_m_s)

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        slow, fast = self.commands(observation)
        self._since_fast = 0.0 if self.fast_in_reach() else self._since_fast + self.dt_s
        self.in_charge = "fast" if self._since_fast <= self.hold_s else "slow"
        return fast if self.in_charge == "fast" else slow

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "threshold_m_s": self.threshold_m_s, "hold_s": self.hold_s}


class DisagreementGate(PolicyPair):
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
    roles = ("base", "other")

    def __init__(self, base: str = "sb3", other: str = "sb3", delta: float | str = 0.2, **kwargs: Any) -> None:
        self.delta = float(delta)
        v.positive(self.delta, "delta")
        super().__init__(base, other, **kwargs)
        for role, policy in zip(self.roles, self._pair):
            if policy.uses_ground_truth:
                raise ValueError(f"{role}: {policy.name!r} reads the ground truth; the gate's name says it does not")
        self.steps = 0  #: steps since the last reset
        self.other_steps = 0  #: of those, the steps that sent ``other``'s command

    def reset(self) -> None:
        super().reset()
        self.steps = self.other_steps = 0

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        base, other = self.commands(observation)
        self.steps += 1
        if float(np.max(np.abs(np.clip(other, -1, 1) - np.clip(base, -1, 1)))) > self.delta:
            self.other_steps += 1
            return other
        return base

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "delta": self.delta}
