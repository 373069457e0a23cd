"""Scenarios: a ScenarioConfig passed as data puts its people where it says."""

from __future__ import annotations

import numpy as np

from lidar_pitch_env.config import PersonConfig, ScenarioConfig


def test_scenario_as_dataclass(make_env):
    sc = ScenarioConfig("two", "empty", (PersonConfig(motion="static", speed_m_s=0.0, start_xy_m=(5.0, 0.0)),))
    e = make_env(scenario=sc)
    _, info = e.reset(seed=0)
    assert np.allclose(info["ground_truth"][0]["position_m"][:2], [5.0, 0.0], atol=0.05)
    e.close()
