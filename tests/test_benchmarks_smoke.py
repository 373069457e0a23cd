"""The camera and vector benchmarks run end to end on tiny budgets (their figures are printed, not asserted)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))


def test_bench_camera_prints_the_table_and_the_closed_form_ground_agreement(capsys) -> None:
    import bench_camera

    bench_camera.main(["--rounds", "1", "--frames", "1", "--agreement-steps", "4"])
    out = capsys.readouterr().out
    assert "closed-form ground" in out and "ground pixels" in out
    assert "pixels differ (0 of them a person's)" in out  # 14 frames: the boxes' pixels never differ


def test_bench_vector_times_the_workers_and_the_round_trip(capfd) -> None:
    import bench_vector

    bench_vector.main(["--steps", "10", "--rounds", "1"])
    out = capfd.readouterr().out  # the workers print from their own processes
    assert "idle penalty" in out and "round trip's floor" in out
    for worker in ("gymnasium", "polling"):
        assert f"2 envs / 1 env, {worker} worker: median" in out
    assert out.count("  worker ") >= 6  # each worker's timing: 1 + 2 envs, with each worker


def test_bench_camera_ab_alternates_two_checkouts(capsys) -> None:
    import bench_camera_ab

    bench_camera_ab.main(["--base", str(ROOT), "--rounds", "1", "--steps", "5"])
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith("1 ") and out[-1].count("x)") == 3
