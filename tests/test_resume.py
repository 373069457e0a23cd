"""Nothing lost on a crash: a run killed partway (SIGKILL, workers and all) and resumed gives the same results."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.runner import EpisodeLog, log_path

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(900)


def _run(cmd: list[str]) -> None:
    subprocess.run([sys.executable, "evaluate.py", *cmd], cwd=ROOT, check=True, capture_output=True,
                   env={**os.environ, "OMP_NUM_THREADS": "1"})


def _kill_partway(cmd: list[str], out: Path, after: int, total: int) -> list[str]:
    """Start the run, SIGKILL its process group once ``after`` episodes are in the log; the log's lines."""
    proc = subprocess.Popen([sys.executable, "evaluate.py", *cmd], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    log = log_path(out)
    deadline = time.monotonic() + 600
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if log.is_file() and log.read_bytes().count(b"\n") >= after:
                break
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not out.exists(), "a killed run leaves no report"
    lines = log.read_text().splitlines()
    assert after <= len(lines) < total, f"killed partway: {len(lines)} of {total} episodes in the log"
    return lines


def _csv(path: Path, drop: tuple[str, ...] = ("wall_s",)) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return [{k: x for k, x in r.items() if k not in drop} for r in csv.DictReader(fh)]


def _resumed_log(out: Path, before: list[str], total: int) -> None:
    """The finished log holds every episode once, and begins with the lines written before the kill."""
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert lines[: len(before)] == before
    keys = [json.loads(line)["key"] for line in lines]
    assert len(keys) == total == len(set(keys)), "no finished episode ran again, none is missing"
    assert len(EpisodeLog(out / "episodes.jsonl").read()[0]) == total


def test_compare_killed_and_resumed_gives_the_same_report(tmp_path: Path) -> None:
    cmd = ["--policies", "fixed-12,fixed-24", "--scenarios", "paper-3ms", "--seeds", "1000-1004",
           "--episode-seconds", "2", "--workers", "2", "--no-figures", "--fixed-grid", "none", "--out"]
    _run([*cmd, str(tmp_path / "whole")])
    out = tmp_path / "resumed"
    before = _kill_partway([*cmd, str(out)], out, after=3, total=10)
    _run([*cmd, str(out), "--resume"])
    assert _csv(out / "results.csv") == _csv(tmp_path / "whole" / "results.csv")
    whole, resumed = (json.loads((d / "summary.json").read_text()) for d in (tmp_path / "whole", out))
    for key in ("scores", "paired", "findings"):
        assert resumed[key] == whole[key]
    _resumed_log(out, before, 10)
    assert not log_path(out).exists(), "the log moved into the finished report"


@pytest.mark.slow
def test_sweep_speed_killed_at_half_way_and_resumed_ends_with_the_same_results(tmp_path: Path) -> None:
    cmd = ["sweep-speed", "--tuning-seeds", "100", "--eval-seeds", "1000", "--pitch-speeds", "12,24",
           "--episode-seconds", "1", "--workers", "2", "--out"]
    _run([*cmd, str(tmp_path / "whole")])
    out = tmp_path / "resumed"
    # 3 target speeds and paper-random (reported only), 2 pitch speeds, 2 seeds
    before = _kill_partway([*cmd, str(out)], out, after=8, total=16)
    _run([*cmd, str(out), "--resume"])
    assert (out / "results.json").read_text() == (tmp_path / "whole" / "results.json").read_text()
    assert _csv(out / "episodes.csv", drop=()) == _csv(tmp_path / "whole" / "episodes.csv", drop=())
    _resumed_log(out, before, 16)
