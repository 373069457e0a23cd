"""Policies that command the pitching head from observations (never from the simulator's state).

``load_policy(name, **options)`` builds any of them by name; :func:`policy_names` lists them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from policies.base import Policy
from policies.fixed import FixedSweep


def _cascade(**kw) -> Policy:
    from policies.cascade import CascadePolicy

    return CascadePolicy(**kw)


def _cascade_oracle(**kw) -> Policy:
    from policies.cascade import CascadeOracle

    return CascadeOracle(**kw)


def _fixed_range_matched(speed_deg_s: float = 12.0, **kw) -> Policy:
    from policies.cascade import CascadeConfig, CascadePolicy

    return CascadePolicy(config=CascadeConfig(fixed_speed_deg_s=speed_deg_s), **kw)


_BUILDERS: dict[str, Callable[..., Policy]] = {
    "fixed-5": lambda **kw: FixedSweep(5.0, **kw),
    "fixed-12": lambda **kw: FixedSweep(12.0, **kw),
    "fixed-24": lambda **kw: FixedSweep(24.0, **kw),
    "fixed-range-matched": _fixed_range_matched,
    "cascade": _cascade,
    "cascade-oracle": _cascade_oracle,
}


def register_policy(name: str, builder: Callable[..., Policy]) -> None:
    """Add a named policy (later modules register theirs on import)."""
    _BUILDERS[name] = builder


def policy_names() -> list[str]:
    return sorted(_BUILDERS)


def load_policy(name: str, **options: Any) -> Policy:
    """Build the named policy; an unknown name raises ``ValueError`` listing the valid ones."""
    if name not in _BUILDERS:
        raise ValueError(f"policy: unknown policy {name!r}; valid: {', '.join(policy_names())}")
    return _BUILDERS[name](**options)


__all__ = ["FixedSweep", "Policy", "load_policy", "policy_names", "register_policy"]

from policies import sb3_agent as _sb3_agent  # noqa: E402, F401  (registers "sb3")
