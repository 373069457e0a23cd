"""Wall time of the comparison's episodes on the process backend and on Ray, measured in one run.

The same episodes (``python evaluate.py``'s plan: every policy x scenario x seed) run on the
process pool (``--workers`` spawned processes) and on a local Ray instance with as many CPUs,
in alternating rounds; Ray's start-up (``ray.init``) is timed apart from the episodes. Prints
each round's wall time, the ratio Ray / process (episodes only, and with Ray's start-up) and
whether both backends gave the same rows (all columns but the wall time).

    python benchmarks/bench_backends.py                                   # every policy, 5 scenarios, 4 seeds
    python benchmarks/bench_backends.py --seeds 1000-1019                 # the goal's 20 seeds (long)
    python benchmarks/bench_backends.py --policies fixed-12,fixed-24 --episode-seconds 5 --rounds 3
"""

from __future__ import annotations

import argparse
import math
import time

from experiments import compare, runner


def _rows_equal(a: list[dict], b: list[dict]) -> bool:
    def same(x, y) -> bool:
        return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))

    return len(a) == len(b) and all(same(r[k], s[k]) for r, s in zip(a, b) for k in r if k != "wall_s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", default=None, help="comma-separated (default: every policy that can be built)")
    parser.add_argument("--scenarios", default=",".join(compare.DEFAULT_SCENARIOS))
    parser.add_argument("--seeds", default="1000-1003")
    parser.add_argument("--episode-seconds", type=float, default=20.0)
    parser.add_argument("--workers", type=int, default=2, help="pool processes, and the local Ray instance's CPUs")
    parser.add_argument("--rounds", type=int, default=1, help="rounds of (process, ray)")
    args = parser.parse_args()

    from policies import policy_names

    wanted = compare._names(args.policies) or compare.report_order(policy_names())
    policies, skipped, camera, _ = compare.check_policies(wanted)
    scenarios = compare._names(args.scenarios)
    seeds = compare.parse_seeds(args.seeds)
    tasks = compare.plan(policies, scenarios, seeds, args.episode_seconds, camera, None, None)
    print(f"{len(tasks)} episodes: {', '.join(policies)} x {', '.join(scenarios)} x {len(seeds)} seeds, "
          f"{args.episode_seconds:g} s; {args.workers} workers" + (f"; skipped {', '.join(skipped)}" if skipped else ""))
    ray = runner.import_ray()
    times: dict[str, list[float]] = {"process": [], "ray": [], "ray_start": []}
    rows: dict[str, list[dict]] = {}
    for r in range(args.rounds):
        for backend in ("process", "ray") if r % 2 == 0 else ("ray", "process"):  # alternate who goes first
            if backend == "ray":
                t0 = time.perf_counter()
                runner.connect(None, args.workers)
                times["ray_start"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            options = runner.RunnerOptions(backend=backend, workers=args.workers, progress=False)
            rows[backend] = compare.run_tasks(tasks, args.workers, options)
            times[backend].append(time.perf_counter() - t0)
            if backend == "ray":
                ray.shutdown()
            extra = f" (+ start-up {times['ray_start'][-1]:.1f} s)" if backend == "ray" else ""
            print(f"round {r + 1}: {backend} {times[backend][-1]:.1f} s{extra}", flush=True)
    proc, ray_s, start = (sum(times[k]) / len(times[k]) for k in ("process", "ray", "ray_start"))
    print(f"mean wall time: process {proc:.1f} s, ray {ray_s:.1f} s, ray start-up {start:.1f} s")
    print(f"ratio ray / process: {ray_s / proc:.3f} (episodes), {(ray_s + start) / proc:.3f} (with Ray's start-up)")
    print(f"same rows on both backends: {'yes' if _rows_equal(rows['process'], rows['ray']) else 'NO'}")


if __name__ == "__main__":
    main()
