"""The episode runner: results in the specs' order, the episode log (torn lines, resume), retries and failures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments import runner
from experiments.runner import EpisodeLog, RunnerOptions, run_tasks


def square(spec: dict) -> dict:
    """A task: plain data in, plain data out (a float that JSON must keep bit for bit)."""
    if spec.get("fail") == "always":
        raise RuntimeError(f"seed {spec['seed']} is broken")
    if spec.get("fail") == "once":
        marker = Path(spec["dir"]) / f"tried-{spec['seed']}"
        if not marker.exists():
            marker.touch()
            raise RuntimeError("first try fails")
    return {"seed": spec["seed"], "value": spec["seed"] ** 2 / 7.0, "nan": float("nan")}


def _specs(n: int, **extra) -> list[dict]:
    return [{"seed": s, **extra} for s in range(n)]


def test_pool_returns_results_in_spec_order_and_logs_each(tmp_path: Path) -> None:
    log = tmp_path / "run.episodes.jsonl"
    out = run_tasks(square, _specs(6), RunnerOptions(workers=2, progress=False), log=log)
    assert [r["seed"] for r in out.results] == list(range(6))
    assert [r["value"] for r in out.results] == [s**2 / 7.0 for s in range(6)]
    lines = log.read_text().splitlines()
    assert len(lines) == 6 and all(json.loads(line)["result"]["seed"] in range(6) for line in lines)
    done, failed = EpisodeLog(log).read()
    assert not failed and sorted(r["value"] for r in done.values()) == sorted(s**2 / 7.0 for s in range(6))


def test_resume_runs_only_what_the_log_lacks(tmp_path: Path) -> None:
    log = tmp_path / "run.episodes.jsonl"
    specs = _specs(5)
    first = run_tasks(square, specs[:3], RunnerOptions(workers=1, progress=False), log=log)
    seen: list[int] = []
    again = run_tasks(square, specs, RunnerOptions(workers=1, progress=False), log=log, resume=True,
                      on_result=lambda spec, _r: seen.append(spec["seed"]))
    assert again.resumed == 3 and sorted(seen) == list(range(5))
    assert len(log.read_text().splitlines()) == 5, "the three done tasks did not run again"
    assert [r["value"] for r in again.results[:3]] == [r["value"] for r in first.results]


def test_a_torn_last_line_is_ignored_and_cut_before_the_next_append(tmp_path: Path) -> None:
    path = tmp_path / "x.episodes.jsonl"
    log = EpisodeLog(path)
    log.append({"key": "a", "result": 1.5})
    log.close()
    with path.open("ab") as fh:
        fh.write(b'{"key": "b", "res')  # killed in the middle of a write
    assert EpisodeLog(path).read()[0] == {"a": 1.5}
    log = EpisodeLog(path)
    log.append({"key": "c", "result": [1, 2]})
    log.close()
    assert path.read_bytes().count(b"\n") == 2
    assert EpisodeLog(path).read()[0] == {"a": 1.5, "c": [1, 2]}
    with path.open("ab") as fh:  # a complete line without its newline is also unfinished: run again
        fh.write(b'{"key": "d", "result": 3}')
    assert "d" not in EpisodeLog(path).read()[0]


def test_a_damaged_line_inside_the_log_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "x.episodes.jsonl"
    path.write_text('{"key": "a", "result": 1}\nnot json\n{"key": "b", "result": 2}\n')
    with pytest.raises(ValueError, match="line 2"):
        EpisodeLog(path).read()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_task_is_retried_once_then_reported_and_the_others_kept(tmp_path: Path, workers: int) -> None:
    log = tmp_path / "run.episodes.jsonl"
    specs = _specs(4, dir=str(tmp_path))
    specs[1]["fail"] = "once"
    specs[2]["fail"] = "always"
    out = run_tasks(square, specs, RunnerOptions(workers=workers, progress=False), log=log)
    assert out.results[1]["seed"] == 1, "a task that fails once succeeds on its retry"
    assert out.results[2] is None and [f.seed for f in out.failures] == [2]
    assert "RuntimeError: seed 2 is broken" in out.failures[0].error
    assert [r["seed"] for r in out.ok()] == [0, 1, 3]
    with pytest.raises(SystemExit, match=r"(?s)1 of 4 episodes failed.*\(seed 2\): RuntimeError: seed 2 is broken"):
        out.check("episodes")
    done, failed = EpisodeLog(log).read()
    assert len(done) == 3 and list(failed.values())[0]["seed"] == 2


def test_resume_after_a_failure_runs_only_the_failed_task(tmp_path: Path) -> None:
    log = tmp_path / "run.episodes.jsonl"
    key = lambda s: str(s["seed"])  # noqa: E731
    specs = _specs(3)
    specs[1]["fail"] = "always"
    run_tasks(square, specs, RunnerOptions(workers=1, progress=False), key=key, log=log)
    specs[1].pop("fail")
    again = run_tasks(square, specs, RunnerOptions(workers=1, progress=False), key=key, log=log, resume=True)
    assert again.resumed == 2 and not again.failures and again.results[1]["seed"] == 1


def test_bad_options_are_one_line_errors() -> None:
    with pytest.raises(ValueError, match="backend"):
        RunnerOptions(backend="slurm")
    with pytest.raises(ValueError, match="address: only with --backend ray"):
        RunnerOptions(address="auto")
    with pytest.raises(ValueError, match="workers"):
        RunnerOptions(workers=0)
    with pytest.raises(ValueError, match="same key"):
        run_tasks(square, [{"seed": 1}, {"seed": 1}], RunnerOptions(progress=False))


def test_prepare_log_keeps_an_old_log_and_resumes_from_a_finished_report(tmp_path: Path) -> None:
    out = tmp_path / "report"
    path = runner.log_path(out)
    assert path == tmp_path / "report.episodes.jsonl"
    path.write_text('{"key": "a", "result": 1}\n')
    assert runner.prepare_log(out, resume=False) == path and not path.exists()
    assert (tmp_path / "report.episodes.jsonl.old").is_file()
    out.mkdir()
    (out / runner.LOG_NAME).write_text('{"key": "a", "result": 1}\n')
    runner.prepare_log(out, resume=True)
    assert EpisodeLog(path).read()[0] == {"a": 1}


def test_the_process_backend_never_imports_ray() -> None:
    import subprocess
    import sys

    code = ("import math, sys; from experiments.runner import RunnerOptions, run_tasks; "
            "out = run_tasks(math.sqrt, [4.0, 9.0], RunnerOptions(workers=2, progress=False)); "
            "assert out.results == [2.0, 3.0], out; print('ray' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parent.parent,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "False"
