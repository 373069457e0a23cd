"""Policies that command the pitching head from observations (never from the simulator's state).

``load_policy(name, **options)`` builds any of them by name; :func:`policy_names` lists them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from policies.base import Policy
from policies.fixed import FixedSweep

_BUILDERS: dict[str, Callable[..., Policy]] = {
    "fixed-5": lambda **kw: FixedSweep(5.0, **kw),
    "fixed-12": lambda **kw: FixedSweep(12.0, **kw),
    "fixed-24": lambda **kw: FixedSweep(24.0, **kw),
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
