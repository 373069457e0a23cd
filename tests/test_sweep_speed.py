"""The pitch-speed study's analysis: the within-10 % band and the constants' grid search."""

from __future__ import annotations

import math

import pytest

from experiments.sweep_speed import band, choose_constants, omega_star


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
