"""``speed-switch-oracle`` (:mod:`policies.switch`): the true speed of the people in the lidar's reach
chooses whose command is sent, the fast policy holds the head for ``hold_s`` after the last fast
step, and both policies see every step."""

from __future__ import annotations

import numpy as np
import pytest

from policies import load_policy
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
