"""Nothing lost at scale: a 1,000-episode sweep-speed study killed at half way and resumed.

Runs ``python evaluate.py sweep-speed`` three times in subprocesses (this worktree's code):

1. the whole study, uninterrupted (``OUT/whole``);
2. the same study (``OUT/resumed``), killed (``--signal KILL``: SIGKILL, or ``INT``: Ctrl-C) with
   its workers, as one process group, once ``--at`` of its episodes are in the episode log;
3. the killed one again with ``--resume``.

Then checks, and prints: the killed run left no report; the finished log begins with every line
the killed run had written (no finished episode lost), holds every episode exactly once (none ran
twice, none missing) and the resumed run ran only the others; ``results.json`` and ``episodes.csv``
are the same bytes as the uninterrupted run's. Exit status 1 if any check fails.

The default study is 4 scenarios (the 3 target speeds and paper-random, which the study reports
beside its fit) x 11 pitch speeds x 34 seeds (tuning 100-116, evaluation 1000-1016) = 1,496
episodes of 2 s (the study's ``--episode-seconds``; its default is 12 s), so that the three runs
take minutes on one core. (docs/cluster.md quotes a run from before paper-random joined the
study: 1,020 episodes.)

    python benchmarks/check_resume_at_scale.py --dir /tmp/resume-check
    python benchmarks/check_resume_at_scale.py --signal INT --workers 2
    python benchmarks/check_resume_at_scale.py --backend ray --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from experiments.runner import EpisodeLog, log_path  # noqa: E402
from experiments.sweep_speed import PITCH_SPEEDS_DEG_S, REPORT_SCENARIOS, TARGET_SPEEDS_M_S  # noqa: E402


def _complete_lines(path: Path) -> list[bytes]:
    """The log's lines that end with a newline (a line torn by the kill is not a finished episode)."""
    data = path.read_bytes() if path.is_file() else b""
    return data[: data.rfind(b"\n") + 1].splitlines()


def _study(args: argparse.Namespace, out: Path) -> list[str]:
    return [sys.executable, "evaluate.py", "sweep-speed", "--tuning-seeds", args.tuning_seeds,
            "--eval-seeds", args.eval_seeds, "--pitch-speeds", args.pitch_speeds,
            "--episode-seconds", f"{args.episode_seconds:g}", "--workers", str(args.workers),
            "--backend", args.backend, "--out", str(out)]


def _run(cmd: list[str], stderr: Path) -> float:
    t0 = time.perf_counter()
    with stderr.open("wb") as fh:
        done = subprocess.run(cmd, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, env=_env())
    if done.returncode:
        raise SystemExit(f"{' '.join(cmd[1:])} ended with status {done.returncode}: see {stderr}")
    return time.perf_counter() - t0


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _kill_at(cmd: list[str], out: Path, after: int, sig: signal.Signals, stderr: Path) -> tuple[float, int]:
    """Start the study, send ``sig`` to its process group once ``after`` episodes are in the log; wait for it
    to end. Returns (seconds until the signal, the log's complete lines when the signal was sent)."""
    log = log_path(out)
    t0 = time.perf_counter()
    with stderr.open("wb") as fh:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, env=_env(), start_new_session=True)
        try:
            while proc.poll() is None and len(_complete_lines(log)) < after:
                time.sleep(0.01)
            if proc.poll() is not None:
                raise SystemExit(f"the study ended (status {proc.returncode}) before {after} episodes were logged")
            at_signal = len(_complete_lines(log))
            os.killpg(proc.pid, sig)
            waited = time.perf_counter() - t0
            try:
                proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                raise SystemExit(f"the study did not stop within 120 s of {sig.name}") from None
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    if sig == signal.SIGINT:  # the pool's workers may outlive the driver by a moment
        time.sleep(1.0)
    return waited, at_signal


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path("/tmp/resume-check"),
                        help="where the two studies are written (emptied first)")
    parser.add_argument("--tuning-seeds", default="100-116")
    parser.add_argument("--eval-seeds", default="1000-1016")
    parser.add_argument("--pitch-speeds", default=",".join(f"{w:g}" for w in PITCH_SPEEDS_DEG_S))
    parser.add_argument("--episode-seconds", type=float, default=2.0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--backend", choices=("process", "ray"), default="process")
    parser.add_argument("--signal", choices=("KILL", "INT"), default="KILL", help="SIGKILL (a crash) or SIGINT (Ctrl-C)")
    parser.add_argument("--at", type=float, default=0.5, help="the share of the episodes logged when it is killed")
    args = parser.parse_args()

    from experiments.compare import parse_seeds

    seeds = parse_seeds(args.tuning_seeds) + parse_seeds(args.eval_seeds)
    speeds = [x for x in args.pitch_speeds.split(",") if x.strip()]
    scenarios = len(TARGET_SPEEDS_M_S) + len(REPORT_SCENARIOS)
    total = scenarios * len(speeds) * len(seeds)
    if not 0 < args.at < 1:
        raise SystemExit(f"--at: must be between 0 and 1, got {args.at}")
    after = max(1, round(args.at * total))
    if args.dir.exists():
        import shutil

        shutil.rmtree(args.dir)
    args.dir.mkdir(parents=True)
    whole, resumed = args.dir / "whole", args.dir / "resumed"
    print(f"{total} episodes: {scenarios} scenarios x {len(speeds)} pitch speeds x {len(seeds)} seeds "
          f"({args.tuning_seeds}, {args.eval_seeds}), {args.episode_seconds:g} s each; {args.backend} backend, "
          f"{args.workers} worker(s); SIG{args.signal} at {after} logged", flush=True)

    t_whole = _run(_study(args, whole), args.dir / "whole.log")
    print(f"uninterrupted: {t_whole:.1f} s", flush=True)
    t_kill, at_signal = _kill_at(_study(args, resumed), resumed, after, getattr(signal, f"SIG{args.signal}"),
                                 args.dir / "killed.log")
    before = _complete_lines(log_path(resumed))
    data = log_path(resumed).read_bytes()
    torn = bool(data) and not data.endswith(b"\n")
    print(f"killed after {t_kill:.1f} s: {at_signal} episodes logged at the signal, {len(before)} when it had ended "
          f"({len(before) / total:.0%}){'; a torn last line' if torn else ''}", flush=True)
    t_resume = _run([*_study(args, resumed), "--resume"], args.dir / "resumed.log")
    print(f"resumed: {t_resume:.1f} s", flush=True)

    failures: list[str] = []

    def check(ok: bool, what: str) -> None:
        print(f"  {'ok  ' if ok else 'FAIL'} {what}")
        if not ok:
            failures.append(what)

    final = (resumed / "episodes.jsonl").read_bytes().splitlines()
    keys = [json.loads(line)["key"] for line in final]
    whole_keys = [json.loads(line)["key"] for line in (whole / "episodes.jsonl").read_bytes().splitlines()]
    check(final[: len(before)] == before, f"the finished log begins with the {len(before)} lines written before the kill")
    check(len(keys) == len(set(keys)) == total, f"the finished log holds {len(set(keys))} distinct episodes in "
                                                f"{len(keys)} lines, of {total}")
    check(sorted(keys) == sorted(whole_keys), "the same episodes as the uninterrupted run's log")
    before_keys = {json.loads(line)["key"] for line in before}
    check(not before_keys & set(keys[len(before):]), f"the resumed run ran {len(final) - len(before)} episodes, "
                                                     "none of those logged before the kill")
    check(len(EpisodeLog(resumed / "episodes.jsonl").read()[0]) == total, "every episode read back with its result")
    check(not log_path(resumed).exists(), "the log moved into the finished report")
    for name in ("results.json", "episodes.csv"):
        a, b = (whole / name).read_bytes(), (resumed / name).read_bytes()
        check(a == b, f"{name}: the same {len(a)} bytes as the uninterrupted run's" if a == b
              else f"{name}: {len(b)} bytes, the uninterrupted run's {len(a)}")
    print(f"{'all checks passed' if not failures else f'{len(failures)} checks FAILED'}; wall: uninterrupted "
          f"{t_whole:.1f} s, killed {t_kill:.1f} s + resumed {t_resume:.1f} s = {t_kill + t_resume:.1f} s")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
