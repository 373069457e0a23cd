"""The policy registry (policies.registry): every built-in name is listed, an unknown name lists them."""

from __future__ import annotations

import pytest

import lidar_pitch_env  # noqa: F401
from policies import load_policy, policy_names


def test_named_policies():
    for name in ("fixed-5", "fixed-12", "fixed-24", "fixed-range-matched", "cascade", "cascade-oracle"):
        assert name in policy_names()
    with pytest.raises(ValueError, match="fixed-12"):  # an unknown name lists the valid ones
        load_policy("cascade-13")
    # "fixed-<deg/s>" names any full-range fixed sweep (issue 13)
    assert load_policy("fixed-13").speed_deg_s == 13.0
