"""Bad input gives a clear error: NaN and infinite actions raise, out-of-range actions are clipped, sweep
ends are sorted, an unknown scenario lists the valid ones, each configuration names the field it rejects."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lidar_pitch_device.config import HeadConfig, LidarConfig
from lidar_pitch_env.config import RAY_MODEL_ENV, EnvConfig, PersonConfig, ScenarioConfig


def test_nan_action_raises(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([0.0, np.nan, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.inf, 0.0, 0.0], dtype=np.float32))


def test_out_of_range_actions_are_clipped(make_env, rollout):
    e1, e2 = make_env(scenario="paper-1ms"), make_env(scenario="paper-1ms")
    wild = [np.array([-3.0, 7.0, 0.2], dtype=np.float32)] * 10
    tame = [np.array([-1.0, 1.0, 0.2], dtype=np.float32)] * 10
    _, c1 = rollout(e1, wild)
    _, c2 = rollout(e2, tame)
    assert np.array_equal(c1.xyz, c2.xyz)
    e1.close(), e2.close()


def test_sweep_ends_are_sorted(make_env, rollout):
    e1, e2 = make_env(scenario="paper-1ms"), make_env(scenario="paper-1ms")
    _, c1 = rollout(e1, [np.array([0.5, -0.5, 0.0], dtype=np.float32)] * 10)
    _, c2 = rollout(e2, [np.array([-0.5, 0.5, 0.0], dtype=np.float32)] * 10)
    assert np.array_equal(c1.xyz, c2.xyz)
    e1.close(), e2.close()


def test_unknown_scenario_lists_valid_ones(make_env):
    with pytest.raises(ValueError, match="paper-3ms"):
        make_env(scenario="paper-9ms")


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: PersonConfig(speed_m_s=-1.0), "speed_m_s"),
        (lambda: HeadConfig(pitch_limits_deg=(30.0, -30.0)), "pitch_limits_deg"),
        (lambda: LidarConfig(resolution_deg=0.33), "resolution_deg"),
        (lambda: EnvConfig(physics_hz=500.0), "physics_hz"),
        (lambda: ScenarioConfig(scene="moon"), "scene"),
        (lambda: replace(EnvConfig(), action_type="torque"), "action_type"),
    ],
)
def test_invalid_configuration_names_the_field(factory, field):
    with pytest.raises(ValueError, match=field):
        factory()


def test_ray_model_default_is_analytic_or_the_environment_variable(monkeypatch):
    monkeypatch.delenv(RAY_MODEL_ENV, raising=False)
    assert EnvConfig().ray_model == "analytic"
    monkeypatch.setenv(RAY_MODEL_ENV, "bullet")
    assert EnvConfig().ray_model == "bullet"
    assert EnvConfig(ray_model="analytic").ray_model == "analytic"  # an explicit value wins
    monkeypatch.setenv(RAY_MODEL_ENV, "bulet")
    with pytest.raises(ValueError, match=RAY_MODEL_ENV):
        EnvConfig()
