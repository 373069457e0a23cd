"""Wall time of the comparison's episodes on the process backend and on Ray, measured in one run.

The task list is ``python evaluate.py``'s own (``experiments.compare.resolve`` and ``job_tasks``
on these options: the policies, then the fixed grid's sweeps not among them, x scenarios x
seeds). Its seeds are cut into ``--blocks`` blocks; every block runs on both backends, as a
separate job each (a new pool of ``--workers`` spawned processes; a new local Ray instance with
as many CPUs, its start-up, ``ray.init``, timed apart), in the order process, ray, ray, process,
... (ABBA: a load that drifts through the run weighs on both backends alike). So each backend
runs every episode once, and the two backends' rows are compared episode by episode (every
column but the wall time, NaN equal to NaN).

Prints every block's wall time and the 1-minute load average, the ratio Ray / process (episodes
only, and with Ray's start-up), and per backend the share of worker time spent inside episodes
(the rest: worker start-up and imports, scheduling, result transfer, idle workers at the end).

    python benchmarks/bench_backends.py        # the goal's 20 seeds: the fixed sweeps, range-matched, the grid (800)
    python benchmarks/bench_backends.py --fixed-grid none     # without the grid's other sweeps (400 episodes)
    python benchmarks/bench_backends.py --policies fixed-5,fixed-12,fixed-24 --fixed-grid none --blocks 4   # 300
    python benchmarks/bench_backends.py --policies fixed-12,fixed-24 --seeds 1000-1003 --episode-seconds 5
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's code, not an installed copy

from experiments import compare, runner  # noqa: E402

GOAL_POLICIES = "fixed-5,fixed-12,fixed-24,fixed-range-matched"


def _same(a: dict, b: dict) -> bool:
    """Two rows equal in every column but the wall time (as JSON: NaN equals NaN)."""
    def body(r: dict) -> str:
        return json.dumps({k: v for k, v in r.items() if k != "wall_s"}, sort_keys=True)

    return body(a) == body(b)


def _blocks(seeds: list[int], n: int) -> list[list[int]]:
    n = max(1, min(n, len(seeds)))
    size, extra = divmod(len(seeds), n)
    out, at = [], 0
    for i in range(n):
        out.append(seeds[at: at + size + (i < extra)])
        at += size + (i < extra)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", default=GOAL_POLICIES, help="comma-separated (default: %(default)s)")
    parser.add_argument("--scenarios", default=None, help="comma-separated (default: the comparison's five)")
    parser.add_argument("--seeds", default="1000-1019")
    parser.add_argument("--episode-seconds", type=float, default=None, help="default: the comparison's 20 s")
    parser.add_argument("--fixed-grid", default=None,
                        help="the comparison's fixed-best grid (default: its own; 'none' for no grid sweeps)")
    parser.add_argument("--workers", type=int, default=2, help="pool processes, and the local Ray instance's CPUs")
    parser.add_argument("--blocks", type=int, default=2,
                        help="seed blocks, each run on both backends in ABBA order (default: %(default)s)")
    parser.add_argument("--overhead", type=int, default=500,
                        help="then time this many no-op tasks on each backend (0: not): the per-task cost")
    args = parser.parse_args()

    meta = compare.resolve(argparse.Namespace(
        policies=args.policies, scenarios=args.scenarios, seeds=args.seeds, episode_seconds=args.episode_seconds,
        workers=args.workers, quick=False, skip_missing=False, cloud_scenario=None, fixed_grid=args.fixed_grid))
    blocks = _blocks(meta["seeds"], args.blocks)
    n_tasks = len(compare.job_tasks(meta))
    names = [*meta["policies"], *(p for p in meta["fixed_grid"] if p not in meta["policies"])]
    print(f"python {' '.join(sys.argv)}")
    print(f"{n_tasks} episodes a backend: {', '.join(names)} x {', '.join(meta['scenarios'])} x "
          f"{len(meta['seeds'])} seeds ({args.seeds}), {meta['episode_s']:g} s each; {args.workers} workers; "
          f"{len(blocks)} blocks of seeds, ABBA order; {os.cpu_count()} CPUs here", flush=True)
    ray = runner.import_ray()
    wall = {"process": 0.0, "ray": 0.0, "ray_start": 0.0}
    inside = {"process": 0.0, "ray": 0.0}
    rows: dict[str, dict[tuple, dict]] = {"process": {}, "ray": {}}
    step = 0
    for b, seeds in enumerate(blocks):
        tasks = compare.job_tasks({**meta, "seeds": seeds})
        for backend in ("process", "ray") if b % 2 == 0 else ("ray", "process"):
            step += 1
            load = os.getloadavg()[0]
            start = 0.0
            if backend == "ray":
                t0 = time.perf_counter()
                runner.connect(None, args.workers)  # the runner then uses this instance
                start = time.perf_counter() - t0
                wall["ray_start"] += start
            t0 = time.perf_counter()
            options = runner.RunnerOptions(backend=backend, workers=args.workers, progress=False)
            got = compare.run_tasks(tasks, args.workers, options)
            took = time.perf_counter() - t0
            if backend == "ray":
                ray.shutdown()
            wall[backend] += took
            inside[backend] += sum(r["wall_s"] for r in got)
            rows[backend].update({(r["policy"], r["scenario"], r["seed"]): r for r in got})
            extra = f" + start-up {start:.1f} s" if backend == "ray" else ""
            print(f"{step}. block {b + 1} (seeds {seeds[0]}-{seeds[-1]}, {len(tasks)} episodes): {backend} "
                  f"{took:.1f} s{extra}; load {load:.2f} before, {os.getloadavg()[0]:.2f} after", flush=True)
    proc, on_ray, start = wall["process"], wall["ray"], wall["ray_start"]
    print(f"total wall time: process {proc:.1f} s, ray {on_ray:.1f} s + {start:.1f} s of start-up")
    for backend in ("process", "ray"):
        share = inside[backend] / (wall[backend] * args.workers)
        print(f"{backend}: {inside[backend]:.1f} s inside episodes = {share:.1%} of {args.workers} workers' wall time")
    print(f"ratio ray / process: {on_ray / proc:.3f} (episodes), {(on_ray + start) / proc:.3f} (with Ray's start-up)")
    keys = sorted(rows["process"])
    differ = [k for k in keys if k not in rows["ray"] or not _same(rows["process"][k], rows["ray"][k])]
    same = len(keys) == len(rows["ray"]) == n_tasks and not differ
    print(f"per-episode results identical on both backends: {'yes' if same else 'NO'} "
          f"({n_tasks - len(differ)} of {n_tasks} episodes the same)")
    for k in differ[:5]:
        print(f"  differs: {k}")
    if args.overhead > 10:
        _overhead(args.overhead, args.workers)


def _overhead(n: int, workers: int) -> None:
    """Per-task cost of each backend: (time of n no-op tasks - time of 10) / (n - 10), start-up cancelled out
    (each run a new pool; on one Ray instance, after a warm-up run)."""
    ray = runner.import_ray()
    runner.connect(None, workers)
    try:
        for backend in ("process", "ray"):
            options = runner.RunnerOptions(backend=backend, workers=workers, progress=False)
            took = []
            for count in (10, 10, n):  # the first warms Ray's workers up
                t0 = time.perf_counter()
                runner.run_tasks(runner.default_key, [{"seed": i} for i in range(count)], options)
                took.append(time.perf_counter() - t0)
            print(f"per-task cost, {n} no-op tasks on {workers} workers: {backend} "
                  f"{(took[2] - took[1]) / (n - 10) * 1000:.2f} ms")
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
