"""The bionic range model and the minimum matching speed, by hand and against brute force."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from policies.lmcs import RangeModel, SpeedModel, bionic_range, brute_force_speed, matching_speed, target_band

LIMITS = (math.radians(-45), math.radians(60))
FULL = (math.radians(-20), math.radians(30))


def test_target_band_by_hand():
    # lidar 0.6 m up, person 1.8 m tall at 4 m: feet 0.6 m below, head 1.2 m above
    t1, t2 = target_band(4.0, 0.6, 1.8)
    assert t1 == pytest.approx(-math.atan(0.15))
    assert t2 == pytest.approx(math.atan(0.3))


def test_bionic_range_by_hand():
    lo, hi = bionic_range(3.0, 0.6, LIMITS, FULL, RangeModel(person_height_max_m=1.9, margin_rad=math.radians(1)))
    assert math.degrees(lo) == pytest.approx(-math.degrees(math.atan(0.6 / 3.0)) - 1.0)
    assert math.degrees(hi) == pytest.approx(math.degrees(math.atan(1.3 / 3.0)) + 1.0)


def test_no_target_gives_the_full_range():
    assert bionic_range(None, 0.6, LIMITS, FULL) == FULL


def test_range_is_clamped_and_never_wider_than_the_eye():
    lo, hi = bionic_range(0.5, 0.6, LIMITS, FULL)  # very close: the band is huge
    assert lo >= LIMITS[0] and hi <= LIMITS[1]
    assert hi - lo <= math.radians(124) + 1e-12
    model = RangeModel(max_width_rad=math.radians(20))
    lo, hi = bionic_range(1.0, 0.6, LIMITS, FULL, model)
    assert hi - lo == pytest.approx(math.radians(20))


def test_matching_speed_by_hand():
    model = SpeedModel(k=2.0, delta_max_m=1.0)
    rng = (math.radians(-10), math.radians(20))
    width = math.radians(30)
    # d = 6 m, v = 1 m/s: L_exit = min(14, 5.5) = 5.5; omega_a = 2 * width * 1 / 5.5
    # omega_b = 1 * width / 1.0 = 30 deg/s (larger), within the clamp
    w = matching_speed(rng, 1.0, 6.0, 0.6, 1.9, model)
    assert w == pytest.approx(max(2 * width * 1 / 5.5, 1 * width))
    assert math.degrees(w) == pytest.approx(30.0)
    # near the far edge of reach the dwell bounds it: d = 19 m, L_exit = 1 m
    w = matching_speed(rng, 1.0, 19.0, 0.6, 1.9, SpeedModel(k=2.0, delta_max_m=10.0))
    assert w == pytest.approx(2 * width * 1 / 1.0)


def test_matching_speed_clamps():
    model = SpeedModel()
    rng = (math.radians(-10), math.radians(20))
    assert matching_speed(rng, 0.0, 6.0, 0.6, 1.9, model) == model.speed_min_rad_s
    assert matching_speed(rng, 50.0 / 3.6 * 3, 19.9, 0.6, 1.9, model) == model.speed_max_rad_s


def test_faster_targets_need_faster_sweeps():
    rng = (math.radians(-10), math.radians(20))
    speeds = [matching_speed(rng, v, 6.0, 0.6, 1.9) for v in (0.5, 1.0, 3.0, 5.0)]
    assert speeds == sorted(speeds) and speeds[0] < speeds[-1]


@pytest.mark.parametrize("v", [1.0, 3.0, 5.0])
@pytest.mark.parametrize("d", [3.0, 8.0, 16.0])
@pytest.mark.parametrize("heading_deg", [None, 90.0, 180.0, 45.0])
def test_closed_form_is_never_slower_than_brute_force(v, d, heading_deg):
    """With the shipped constants (the ceiling lifted, so that clamping hides nothing)."""
    model = replace(SpeedModel(), speed_max_rad_s=math.radians(200))
    rng = bionic_range(d, 0.6, LIMITS, FULL)
    closed = matching_speed(rng, v, d, 0.6, 1.9, model)
    heading = None if heading_deg is None else math.radians(heading_deg)
    brute = brute_force_speed(rng, v, d, 0.6, 1.9, model, heading_rad=heading, dt_s=2e-3)
    # the capture need is exact in the closed form; the march's 2 ms step rounds the brute-force finish
    # up by at most one step of a dwell of >= 0.4 s here, so the two may differ by up to 0.5 %
    assert closed >= brute * (1 - 5e-3)


# -- the partial-pass rule (ours: docs/models.md §3.6) ---------------------------------------------
def _deg(*angles):
    return [math.radians(a) for a in angles]


def test_pass_tracker_follows_reversals_with_hysteresis():
    from policies.lmcs import PassTracker

    t = PassTracker(hysteresis_rad=math.radians(0.3))
    t.update(_deg(2.0, 2.1, 2.0, 2.2))  # jitter under the hysteresis: no direction yet
    assert t.direction == 0 and t.start_rad == pytest.approx(math.radians(2.0))
    t.update(_deg(3.0, 6.0, 10.0))
    assert t.direction == 1 and t.start_rad == pytest.approx(math.radians(2.0))  # from the lowest angle seen
    t.update(_deg(9.9, 9.8))  # a count or two of backlash back: still the same pass
    assert t.direction == 1
    t.update(_deg(9.5, 7.0))
    assert t.direction == -1 and t.start_rad == pytest.approx(math.radians(10.0))  # the extreme
    assert t.angle_rad == pytest.approx(math.radians(7.0))
    t.reset()
    assert t.direction == 0 and t.angle_rad is None
    with pytest.raises(ValueError, match="samples_rad"):
        t.update([float("nan")])


def test_pass_speed_finishes_only_the_passes_that_cannot_cover_the_range():
    from policies.lmcs import PassTracker, pass_speed

    lo_hi, planned, top, tol = tuple(_deg(-10.0, 20.0)), math.radians(12.0), math.radians(60.0), math.radians(1.0)

    def speed(samples):
        t = PassTracker()
        t.update(_deg(*samples))
        return pass_speed(lo_hi, planned, t, tol, top)

    assert speed([0.0]) == planned  # no direction yet
    assert speed([-10.0, -5.0, 0.0]) == planned  # began at the low end, going up: it covers the range
    assert speed([-9.5, -5.0, 0.0]) == planned  # within the tolerance of the end
    assert speed([0.0, 5.0, 10.0]) == top  # began inside the range: finished at the top speed
    assert speed([20.0, 10.0, 0.0]) == planned  # began at the high end, going down
    assert speed([5.0, 2.0, 0.0]) == top
    assert speed([-20.0, -17.0, -14.0]) == top  # outside, heading in: transit
    assert speed([30.0, 27.0, 24.0]) == top
    up_from_0 = PassTracker()
    up_from_0.update(_deg(0.0, 5.0, 10.0))
    assert pass_speed(lo_hi, math.radians(70.0), up_from_0, tol, top) == math.radians(70.0)  # never slower
    # a far target's band [-3, 8]: the pass from 0 deg cannot complete it either, one from -5 can
    assert pass_speed(lo_hi, planned, up_from_0, tol, top, cover_rad=tuple(_deg(-3.0, 8.0))) == top
    up_from_m5 = PassTracker()
    up_from_m5.update(_deg(-5.0, 0.0, 5.0))
    assert speed([-5.0, 0.0, 5.0]) == top  # not the whole range...
    assert pass_speed(lo_hi, planned, up_from_m5, tol, top, cover_rad=tuple(_deg(-3.0, 8.0))) == planned  # ...but the far band


def test_the_exit_floor_and_the_commandable_range_change_only_the_nearest_class():
    """Session 20's two options (docs/runs/l13-s20-near-rule.md, not adopted): the nearest distance
    class (lower bound 0.5 m = R_min) asks for the 60 deg/s ceiling by default, because its way out of
    reach is 0 and its band is taken to the end stops; with both options its speed is the deformation
    need on the 50 deg the action can command. Every other class plans as before."""
    from policies import load_policy
    from policies.cascade import CascadeConfig
    from policies.lmcs import exit_length, speed_needs

    with pytest.raises(ValueError, match="exit_min_m"):
        SpeedModel(exit_min_m=0.0)
    assert exit_length(0.5, SpeedModel()) == pytest.approx(0.01)
    assert exit_length(0.5, SpeedModel(exit_min_m=2.5)) == pytest.approx(2.5)
    assert exit_length(6.0, SpeedModel(exit_min_m=2.5)) == pytest.approx(5.5)
    base = load_policy("cascade-oracle")
    both = load_policy("cascade-oracle", config=CascadeConfig(clip_to_command=True,
                                                              speed_model=SpeedModel(exit_min_m=2.5)))
    base.plan((0.5, 2.0))
    assert base.last_command_deg[2] == pytest.approx(60.0)
    both.plan((0.5, 2.0))
    lo, hi, speed = both.last_command_deg
    assert (lo, hi) == pytest.approx((-20.0, 30.0))
    model = replace(SpeedModel(exit_min_m=2.5), range_min_m=0.5, range_max_m=20.0)
    need = max(speed_needs((math.radians(lo), math.radians(hi)), 2.0, 0.5, model))
    assert speed == pytest.approx(math.degrees(need))
    assert 20.0 < speed < 25.0  # 2 m/s over 50 deg with delta_max 4.44 m
    for target in ((3.0, 2.0), (6.0, 4.0), (15.0, 0.5)):
        base.plan(target)
        both.plan(target)
        assert both.last_command_deg == pytest.approx(base.last_command_deg)
