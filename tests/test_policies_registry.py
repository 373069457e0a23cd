"""The policy registry (policies.registry): every built-in name is listed, an unknown name lists them."""

from __future__ import annotations

import pytest

import lidar_pitch_env  # noqa: F401
from policies import load_policy, policy_names
from policies.registry import parse_policy_spec


def test_named_policies():
    for name in ("fixed-5", "fixed-12", "fixed-24", "fixed-range-matched", "cascade", "cascade-oracle"):
        assert name in policy_names()
    with pytest.raises(ValueError, match="fixed-12"):  # an unknown name lists the valid ones
        load_policy("cascade-13")
    # "fixed-<deg/s>" names any full-range fixed sweep (issue 13)
    assert load_policy("fixed-13").speed_deg_s == 13.0


def test_policy_spec_parses_options_and_refuses_a_bare_word():
    assert parse_policy_spec("cascade-oracle") == ("cascade-oracle", {})
    assert parse_policy_spec("fixed-range-matched-oracle, view=lidar,speed_deg_s=16") == (
        "fixed-range-matched-oracle", {"view": "lidar", "speed_deg_s": "16"})
    with pytest.raises(ValueError, match="not key=value"):
        parse_policy_spec("cascade-oracle,lidar")


def test_the_default_comparison_leaves_out_the_policies_made_of_others_and_nothing_else():
    from policies.registry import COMPOSITE, report_policy_names

    assert COMPOSITE <= set(policy_names())  # a renamed composite would otherwise slip back into the report
    assert set(report_policy_names()) == set(policy_names()) - COMPOSITE
    assert {"cascade", "sb3", "fixed-12"} <= set(report_policy_names())
