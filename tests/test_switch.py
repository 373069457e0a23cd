"""The two-policy policies of :mod:`policies.switch`.

``speed-switch-oracle``: the true speed of the people in the lidar's reach chooses whose command is
sent, the fast policy holds the head for ``hold_s`` after the last fast step, and both policies see
every step. ``disagreement-gate``: the base policy's command unless the other's, clipped as sent,
differs from it by more than ``delta``."""

from __future__ import annotations

import numpy as np
import pytest

from policies import load_policy
from policies.base import Policy
from policies.registry import register_policy
from policies.switch import SpeedSwitchOracle


def _info(*people: tuple[tuple[float, float], tuple[float, float]]) -> dict:
    return {"ground_truth": [{"position_m": [x, y, 0.0], "velocity_m_s": [vx, vy, 0.0]}
                             for (x, y), (vx, vy) in people]}


def _switch(**kw) -> SpeedSwitchOracle:
    return load_policy("speed-switch-oracle", slow="fixed-12", fast="fixed-24", **kw)


OBS: dict = {}


def test_the_fast_policy_commands_while_a_fast_person_is_in_reach_and_for_hold_s_after() -> None:
    sw = _switch(threshold_m_s="4", hold_s="0.1")  # string options, as a registry spec gives them
    slow, fast = load_policy("fixed-12").act(OBS), load_policy("fixed-24").act(OBS)
    assert not np.array_equal(slow, fast)
    sw.reset()
    sequence = [
        (_info(((5.0, 0.0), (1.0, 0.0))), "slow"),  # a walker
        (_info(((5.0, 0.0), (1.0, 0.0)), ((8.0, 2.0), (4.5, 1.0))), "fast"),  # and a runner
        (_info(((5.0, 0.0), (1.0, 0.0)), ((8.0, 2.0), (3.0, 0.0))), "fast"),  # it slows: held 0.05 s
        (_info(((5.0, 0.0), (1.0, 0.0)), ((8.0, 2.0), (3.0, 0.0))), "fast"),  # 0.10 s: still held
        (_info(((5.0, 0.0), (1.0, 0.0)), ((8.0, 2.0), (3.0, 0.0))), "slow"),  # 0.15 s: released
        (_info(((25.0, 0.0), (6.0, 0.0))), "slow"),  # out of range
        (_info(((-5.0, -0.5), (6.0, 0.0))), "slow"),  # behind the lidar's 270 deg
        (_info(((0.3, 0.0), (6.0, 0.0))), "slow"),  # inside the minimum range
        (_info(((-2.0, 3.0), (0.0, -5.0))), "fast"),  # 124 deg to the left: inside the field
    ]
    for info, who in sequence:
        sw.observe_info(info)
        action = sw.act(OBS)
        assert sw.in_charge == who
        np.testing.assert_array_equal(action, fast if who == "fast" else slow)
    sw.reset()
    assert sw.in_charge == "slow"
    sw.observe_info(_info(((5.0, 0.0), (1.0, 0.0))))
    assert sw.in_charge == "slow" and np.array_equal(sw.act(OBS), slow)  # the hold does not outlive the episode


def test_both_policies_act_and_see_the_truth_on_every_step() -> None:
    calls = {"slow": 0, "fast": 0, "info": 0}
    sw = _switch()
    for role in ("slow", "fast"):
        policy = getattr(sw, role)
        act, observe = policy.act, policy.observe_info

        def counted_act(obs, role=role, act=act):
            calls[role] += 1
            return act(obs)

        def counted_info(info, observe=observe):
            calls["info"] += 1
            return observe(info)

        policy.act, policy.observe_info = counted_act, counted_info
    for speed in (1.0, 6.0, 1.0):
        sw.observe_info(_info(((5.0, 0.0), (speed, 0.0))))
        sw.act(OBS)
    assert calls == {"slow": 3, "fast": 3, "info": 6}


def test_options_of_the_policies_and_bad_input() -> None:
    sw = load_policy("speed-switch-oracle", slow="fixed-12", fast="fixed-range-matched-oracle;speed_deg_s=20")
    assert sw.fast.name == "fixed-range-matched-oracle" and sw.uses_ground_truth
    assert sw.settings()["fast"] == "fixed-range-matched-oracle;speed_deg_s=20"
    with pytest.raises(ValueError, match="fast: unknown policy"):
        load_policy("speed-switch-oracle", fast="cascade-orcale")
    with pytest.raises(ValueError, match="threshold_m_s"):
        _switch(threshold_m_s=0)
    with pytest.raises(ValueError, match="hold_s"):
        _switch(hold_s=-1)
    with pytest.raises(ValueError, match="not key=value"):
        load_policy("speed-switch-oracle", slow="fixed-12;fast")


class _Constant(Policy):
    """A sweep policy that always sends ``action``."""

    name = "constant"

    def __init__(self, action, **kwargs) -> None:
        super().__init__(**kwargs)
        self.action = np.asarray(action, dtype=np.float32)

    def act(self, observation):
        return self.action


def _constant(name: str, action) -> None:
    register_policy(name, lambda **kw: _Constant(action, **kw))


def test_the_gate_keeps_base_where_other_agrees_within_delta_and_counts_the_steps_it_took_other() -> None:
    _constant("test-gate-base", [0.2, -0.4, 0.5])
    _constant("test-gate-near", [0.3, -0.4, 0.5])  # 0.1 away in one component
    _constant("test-gate-far", [0.2, 0.4, 0.5])  # 0.8 away
    near = load_policy("disagreement-gate", base="test-gate-base", other="test-gate-near", delta="0.15")
    far = load_policy("disagreement-gate", base="test-gate-base", other="test-gate-far", delta=0.15)
    near.reset()
    far.reset()
    for _ in range(3):
        np.testing.assert_array_equal(near.act(OBS), np.float32([0.2, -0.4, 0.5]))
        np.testing.assert_array_equal(far.act(OBS), np.float32([0.2, 0.4, 0.5]))
    assert (near.steps, near.other_steps) == (3, 0)
    assert (far.steps, far.other_steps) == (3, 3)
    far.reset()
    assert (far.steps, far.other_steps) == (0, 0)
    tight = load_policy("disagreement-gate", base="test-gate-base", other="test-gate-near", delta=0.05)
    np.testing.assert_array_equal(tight.act(OBS), np.float32([0.3, -0.4, 0.5]))


def test_the_gate_compares_the_commands_as_sent_clipped_to_the_action_range() -> None:
    _constant("test-gate-edge", [1.0, 0.0, 0.0])
    _constant("test-gate-past", [1.6, 0.0, 0.0])  # the same command once clipped
    gate = load_policy("disagreement-gate", base="test-gate-edge", other="test-gate-past", delta=0.05)
    np.testing.assert_array_equal(gate.act(OBS), np.float32([1.0, 0.0, 0.0]))
    assert gate.other_steps == 0


def test_the_gate_refuses_an_oracle_and_a_delta_that_is_not_positive() -> None:
    with pytest.raises(ValueError, match="ground truth"):
        load_policy("disagreement-gate", base="fixed-12", other="cascade-oracle")
    with pytest.raises(ValueError, match="delta"):
        load_policy("disagreement-gate", base="fixed-12", other="fixed-24", delta=0)
    gate = load_policy("disagreement-gate", base="fixed-12", other="fixed-24", delta=0.2)
    assert not gate.uses_ground_truth
    assert gate.settings()["delta"] == 0.2 and gate.settings()["other"] == "fixed-24"
