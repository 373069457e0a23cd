"""experiments.pass_rule: the figure of one episode with and without the partial-pass rule."""

from __future__ import annotations

from pathlib import Path

import pytest


def test_the_figure_shows_the_rule_shortening_the_first_partial_pass(tmp_path: Path) -> None:
    from experiments.pass_rule import episode_trace, figure

    plain = episode_trace("cascade-oracle", "paper-1ms", 1000, seconds=4.0)
    rule = episode_trace("cascade-oracle-pass", "paper-1ms", 1000, seconds=4.0)
    for tr in (plain, rule):
        assert len(tr["t"]) == len(tr["pitch_deg"]) == 81 and len(tr["band_deg"]) == 80  # reset + 80 steps
        assert tr["sweeps"] and tr["sweeps"][0][0] == 0.0
    # the episode's first pass begins inside the band: the rule finishes it sooner
    assert rule["sweeps"][0][1] < plain["sweeps"][0][1]
    assert rule["incomplete_s"] < plain["incomplete_s"]
    out = figure([plain, rule], tmp_path / "f.png", "paper-1ms, seed 1000")
    assert out.stat().st_size > 10_000


def test_the_cli_refuses_an_unknown_policy_or_scenario(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from experiments.pass_rule import main

    assert main(["--policies", "cascade-nope", "--out", str(tmp_path / "x.png")]) == 2
    assert "unknown policy 'cascade-nope'" in capsys.readouterr().err
    assert main(["--scenario", "paper-9ms", "--out", str(tmp_path / "x.png")]) == 2
    assert "unknown scenario 'paper-9ms'" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()
