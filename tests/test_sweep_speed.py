"""The pitch-speed study's analysis: the within-10 % band and the constants' grid search."""

from __future__ import annotations

import math

import pytest

from experiments.sweep_speed import _normalise, band, choose_constants, omega_star, scenario_curve


def test_band_interpolates_where_the_curve_crosses_ninety_percent():
    table = {2.0: 0.0, 4.0: 8.0, 8.0: 10.0, 16.0: 9.5, 32.0: 4.0}
    best, lo, hi = band(table)
    assert best == 8.0
    # below: 8 -> 10 between 4 and 8 deg/s crosses 9 half-way in log speed
    assert lo == pytest.approx(math.exp(math.log(4.0) + 0.5 * math.log(2.0)))
    # above: 16 deg/s is still inside (9.5 >= 9); 9.5 -> 4 crosses 9 at 1/11 of the log step
    assert hi == pytest.approx(math.exp(math.log(16.0) + (0.5 / 5.5) * math.log(2.0)))


def test_grid_search_finds_constants_that_put_omega_star_in_every_band():
    """Bands centred on what a known (k, delta_max, omega_min) of the grid commands: the search
    must land omega* inside all three (the floor is what makes a slow target's band reachable)."""
    samples = {1.0: [(5.0, 0.2), (6.0, 0.2)], 3.0: [(5.0, 3.5), (6.0, 3.5)], 5.0: [(5.0, 5.5), (6.0, 5.5)]}
    truth = {v: omega_star(s, 0.5, 0.931, omega_min_deg_s=6.0) for v, s in samples.items()}
    assert truth[1.0] == pytest.approx(6.0)  # the floor is active for the slow target
    tables = {}
    for v, star in truth.items():
        tables[v] = {w: 10.0 * math.exp(-(math.log(w / star) / 0.1) ** 2) for w in (2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 24, 32, 45, 60)}
        tables[v][star] = 10.0
    pick, grid = choose_constants(samples, tables)
    assert pick["inside"] == 3
    for v, star in pick["omega_star"].items():
        _, lo, hi = band(tables[v])
        assert lo <= star <= hi
    assert len(grid) > 100 and {"k", "delta_max_m", "omega_min_deg_s"} <= set(pick)


def test_a_report_only_scenarios_curve_gives_its_band_and_spread_on_its_own_seeds_only():
    rows = [{"scenario": "paper-random", "pitch_speed_deg_s": w, "seed": seed, "scan_quality": q}
            for seed, scale in ((100, 1.0), (1000, 2.0)) for w, q in ((6.0, 9.0 * scale), (12.0, 10.0 * scale),
                                                                    (24.0, 5.0 * scale))]
    rows.append({"scenario": "paper-3ms", "pitch_speed_deg_s": 24.0, "seed": 1000, "scan_quality": 99.0})
    rows.append({"scenario": "paper-random", "pitch_speed_deg_s": 24.0, "seed": 1001, "scan_quality": math.nan})
    curve = scenario_curve(rows, "paper-random", [1000, 1001], [6.0, 12.0, 24.0])
    assert curve["scores"] == {"6": 18.0, "12": 20.0, "24": 10.0}  # another scenario's row and NaN left out
    assert curve["best_omega_deg_s"] == 12.0
    lo, hi = curve["band_deg_s"]
    assert lo == 6.0 and 12.0 < hi < 24.0  # 6 deg/s is at 90 % exactly: inside
    assert curve["worst_over_best"] == pytest.approx(0.5)
    assert math.isnan(scenario_curve(rows, "paper-random", [5], [6.0])["best_omega_deg_s"])


def test_rows_of_the_study_before_report_scenarios_read_as_their_paper_scenario():
    assert _normalise({"target_speed_m_s": 3.0, "seed": 1})["scenario"] == "paper-3ms"
    assert _normalise({"scenario": "paper-random", "target_speed_m_s": math.nan})["scenario"] == "paper-random"
