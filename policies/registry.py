"""The policy registry: every named policy, declared in one table.

Builders are imported when a policy is built, not when this module is (the cascade pulls in
torch, the agent Stable-Baselines3). Add your own with :func:`register_policy`; the shipped ones
are the entries of :data:`BUILTIN`, and ``fixed-<deg/s>`` names any full-range fixed sweep
(``fixed-8``: 8 deg/s).
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from typing import Any

from policies.base import Policy

#: name -> ("module:callable", keyword arguments the callable is given before the user's)
BUILTIN: dict[str, tuple[str, dict[str, Any]]] = {
    "fixed-5": ("policies.fixed:FixedSweep", {"speed_deg_s": 5.0}),
    "fixed-12": ("policies.fixed:FixedSweep", {"speed_deg_s": 12.0}),
    "fixed-24": ("policies.fixed:FixedSweep", {"speed_deg_s": 24.0}),
    "fixed-range-matched": ("policies.cascade:range_matched", {}),
    "fixed-range-matched-oracle": ("policies.cascade:range_matched_oracle", {}),
    "cascade": ("policies.cascade:CascadePolicy", {}),
    "cascade-oracle": ("policies.cascade:CascadeOracle", {}),
    "cascade-pass": ("policies.cascade:cascade_pass", {}),
    "cascade-oracle-pass": ("policies.cascade:cascade_oracle_pass", {}),
    "sb3": ("policies.sb3_agent:Sb3Agent", {}),
    "sb3-mtrs": ("policies.feature_agent:FeatureAgent", {"features": "mtrs"}),
    "sb3-oracle": ("policies.feature_agent:FeatureAgent", {"features": "oracle"}),
    "speed-switch-oracle": ("policies.switch:SpeedSwitchOracle", {}),
    "disagreement-gate": ("policies.switch:DisagreementGate", {}),
}

_USER: dict[str, Callable[..., Policy]] = {}


def register_policy(name: str, builder: Callable[..., Policy]) -> None:
    """Add a named policy: ``builder(**options)`` returns a :class:`~policies.base.Policy`."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"name: must be a non-empty string, got {name!r}")
    _USER[name] = builder


def policy_names() -> list[str]:
    return sorted({*BUILTIN, *_USER})


#: policies made of other named policies (a training teacher, a gate): not rows of the default
#: comparison, which holds their parts; ``evaluate.py --policies`` runs them when named
COMPOSITE = frozenset({"speed-switch-oracle", "disagreement-gate"})


def report_policy_names() -> list[str]:
    """The policies of the default comparison: every named policy but the :data:`COMPOSITE` ones."""
    return [name for name in policy_names() if name not in COMPOSITE]


def _fixed_speed(name: str) -> float | None:
    """The speed of a ``fixed-<deg/s>`` name (``fixed-8``, ``fixed-2.5``), else ``None``."""
    m = re.fullmatch(r"fixed-(\d+(?:\.\d+)?)", name)
    return float(m.group(1)) if m and float(m.group(1)) > 0 else None


def is_policy_name(name: str) -> bool:
    """Whether :func:`load_policy` knows ``name`` (a registered name or a ``fixed-<deg/s>``)."""
    return name in _USER or name in BUILTIN or _fixed_speed(name) is not None


def parse_policy_spec(spec: str) -> tuple[str, dict[str, str]]:
    """``"name,key=value,..."`` -> ``(name, {key: value})`` (the values stay strings; each
    builder converts its own), e.g. ``"fixed-range-matched-oracle,view=lidar,speed_deg_s=16"``."""
    name, *items = (part.strip() for part in spec.split(","))
    options = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"policy: {item!r} in {spec!r} is not key=value")
        options[key] = value
    return name, options


def load_policy(name: str, **options: Any) -> Policy:
    """Build the named policy; an unknown name raises ``ValueError`` listing the valid ones."""
    if name in _USER:
        return _USER[name](**options)
    speed = _fixed_speed(name)
    if name not in BUILTIN and speed is not None:  # "fixed-<deg/s>": any full-range fixed sweep
        from policies.fixed import FixedSweep

        return FixedSweep(**{"speed_deg_s": speed, **options})
    if name not in BUILTIN:
        raise ValueError(f"policy: unknown policy {name!r}; valid: {', '.join(policy_names())}")
    target, defaults = BUILTIN[name]
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)(**{**defaults, **options})
