"""Policies that command the pitching head from observations (never from the simulator's state).

``load_policy(name, **options)`` builds any of them by name (:mod:`policies.registry`);
:func:`policy_names` lists them. Policies import the device model (:mod:`lidar_pitch_device`),
never the simulator (:mod:`lidar_pitch_env`) or the training code (:mod:`training`).
"""

from __future__ import annotations

from policies.base import Policy
from policies.fixed import FixedSweep
from policies.registry import load_policy, policy_names, register_policy

__all__ = ["FixedSweep", "Policy", "load_policy", "policy_names", "register_policy"]
