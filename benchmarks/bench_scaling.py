"""How a LidarPitch-v0 step's cost grows with the work, in one run, rounds interleaved.

Prints, each the best of ``--rounds`` rounds interleaved over all settings (a shared machine's
load changes from minute to minute; the best round is the least disturbed). Every round of a
setting replays the same work: the same seeded episode from its reset, the same ``--steps``
steps (the default 100, 5 s: more than one pass of the 12 deg/s sweep over the pitch range), so
a round differs from another only by the machine's noise. (Until session 8 the rounds were
consecutive windows of one long run, and the best window was kept: the cheapest part of the
sweep, where few rays meet people, which made crowds look 2x cheaper than they are.)

* step time against the number of people (``crowd`` scenarios of 0, 1, 3, 8, 16, 32 people, a
  fifth standing, the others walking 0.8-2 m/s in front of the scanner), and as a ratio to the
  one-person step (the median over rounds of the two settings' ratio within a round: the machine's
  speed drifts from round to round, which a ratio of the two best rounds would take in), on both ray models (``bullet``, the reference, and ``analytic``, the default);
* step time at 541 and 1081 beams (0.5 deg at 50 Hz, 0.25 deg at 25 Hz: the same rays a second,
  so the same rays a step, in scans of twice the beams), one person (analytic);
* step time with and without the camera (320 x 240 at 20 Hz), one person (analytic);
* ``gym.make_vec(..., vectorization_mode="async")`` steps per second with 1 and 2 envs, with
  Gymnasium's worker and with the polling one (:mod:`lidar_pitch_env.vector`): 3 interleaved
  rounds after the step rounds, the median of the per-round ratio (``benchmarks/bench_vector.py``
  says where the time goes);
* our step against the bare ``rayTestBatch`` of the same rays (every ray of a step in one batch);
* the share of a step by stage (physics, poses, ray casting, camera, scoring, bookkeeping),
  timed by wrapping the stages' functions (exclusive time; the wrappers add a little).

Writes the table to ``--out`` (JSON) and a log-log plot to ``--plot``.

    python benchmarks/bench_scaling.py [--steps 100] [--rounds 5] [--plot docs/bench_scaling.png]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections import defaultdict

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import lidar_pitch_env  # noqa: F401
import lidar_pitch_env.world as world_module
from lidar_pitch_device.config import DeviceConfig, LidarConfig
from lidar_pitch_env.config import EnvConfig
from lidar_pitch_env.env import LidarPitchEnv
from lidar_pitch_env.people import rays as people_rays_module
from lidar_pitch_env.people.person import Person, PoseBank
from lidar_pitch_env.raycast import RayCaster
from lidar_pitch_env.scenarios import crowd
from lidar_pitch_env.scores import ScanScorer
from lidar_pitch_env.vector import spin_worker
from lidar_pitch_env.world import SensingWorld
from policies import load_policy

PEOPLE = (0, 1, 3, 8, 16, 32)
STAGES = ("physics", "poses", "rays: Bullet", "rays: closed form", "rays: culling, attribution", "camera",
          "scoring", "bookkeeping")


def make(people: int = 1, camera: bool = False, beams: int = 541, ray_model: str | None = None) -> gym.Env:
    """A crowd of ``people``; ``ray_model`` None: the env's default."""
    device = DeviceConfig(lidar=LidarConfig(resolution_deg=0.5 if beams == 541 else 0.25))
    config = EnvConfig() if ray_model is None else EnvConfig(ray_model=ray_model)
    return gym.make("LidarPitch-v0", scenario=crowd(people), camera=camera, device=device, config=config,
                    disable_env_checker=True)


class Runner:
    """One env, stepped by the fixed 12 deg/s sweep from the reset of one seed."""

    def __init__(self, env: gym.Env, seed: int = 0) -> None:
        self.env = env
        self.seed = seed
        self.policy = load_policy("fixed-12")
        self.obs, _ = env.reset(seed=seed)

    def run(self, steps: int) -> float:
        """Seconds per step over the next ``steps`` steps (episode resets not counted)."""
        start = time.perf_counter()
        resets = 0.0
        for _ in range(steps):
            self.obs, _, _, truncated, _ = self.env.step(self.policy.predict(self.obs)[0])
            if truncated:
                t = time.perf_counter()
                self.obs, _ = self.env.reset(seed=self.seed)
                resets += time.perf_counter() - t
        return (time.perf_counter() - start - resets) / steps

    def replay(self, steps: int) -> float:
        """Seconds per step of the first ``steps`` steps of the seed's episode (the reset not
        counted): the same work every call, so calls differ only by the machine's noise."""
        self.obs, _ = self.env.reset(seed=self.seed)
        return self.run(steps)


class StageTimer:
    """Exclusive wall time per stage: a wrapped call charges its time to its stage, minus the
    time of wrapped calls inside it (charged to theirs)."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self._stack: list[str] = []
        self._mark = 0.0
        self._patched: list[tuple[object, str, object]] = []

    def patch(self, owner, name: str, stage: str) -> None:
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            now = time.perf_counter()
            if self._stack:
                self.totals[self._stack[-1]] += now - self._mark
            self._stack.append(stage)
            self._mark = now
            try:
                return original(*args, **kwargs)
            finally:
                now = time.perf_counter()
                self.totals[self._stack.pop()] += now - self._mark
                self._mark = now

        setattr(owner, name, timed)
        self._patched.append((owner, name, original))

    def __enter__(self) -> StageTimer:
        for owner, name, stage in (
            (LidarPitchEnv, "step", "bookkeeping"),
            (LidarPitchEnv, "_run_motor", "physics"),
            (PoseBank, "arrays", "poses"),
            (PoseBank, "batch", "poses"),
            (world_module, "fill_aabbs", "poses"),
            (Person, "apply", "poses"),
            (SensingWorld, "cast", "rays: culling, attribution"),
            (RayCaster, "bullet", "rays: Bullet"),
            (people_rays_module, "cast_people", "rays: closed form"),
            (world_module, "_cast_scenery", "rays: closed form"),
            (people_rays_module, "cast_slots", "rays: closed form"),
            (SensingWorld, "render_camera", "camera"),
            (ScanScorer, "add_returns", "scoring"),
            (ScanScorer, "add_reach", "scoring"),
            (ScanScorer, "add_pitch", "scoring"),
            (ScanScorer, "scores", "scoring"),
            (LidarPitchEnv, "_reward", "scoring"),
        ):
            self.patch(owner, name, stage)
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, original in reversed(self._patched):
            setattr(owner, name, original)
        self._patched.clear()

    def shares(self) -> dict[str, float]:
        total = sum(self.totals.values())
        return {s: self.totals.get(s, 0.0) / total for s in STAGES}


def stage_shares(people: int, camera: bool, steps: int, ray_model: str = "bullet") -> tuple[dict[str, float], float]:
    """Shares of a step by stage, and the instrumented step time (s)."""
    runner = Runner(make(people, camera, ray_model=ray_model))
    runner.run(10)
    with StageTimer() as timer:
        step_s = runner.replay(steps)
    runner.env.close()
    return timer.shares(), step_s


def bare_ray_ratio(people: int, steps: int, rounds: int, ray_model: str) -> tuple[float, float, float]:
    """(our step s, bare rayTestBatch s of the same rays, rays a step), best of rounds each."""
    env = make(people, ray_model=ray_model)
    world = env.unwrapped.world
    rays: list[tuple[np.ndarray, np.ndarray]] = []
    inner = world.cast

    def recording(times, origins, directions, t0, t1):
        rays.append((origins.copy(), directions.copy()))
        return inner(times, origins, directions, t0, t1)

    runner = Runner(env)
    runner.run(5)
    world.cast = recording
    runner.replay(steps)
    world.cast = inner
    r_max = env.unwrapped.device_config.lidar.range_max_m
    batches = [(o, o + d * r_max) for o, d in rays]
    client = world.client
    best_step, best_bare = float("inf"), float("inf")
    for _ in range(rounds):
        runner2 = Runner(make(people, ray_model=ray_model))
        best_step = min(best_step, runner2.replay(steps))
        runner2.env.close()
        start = time.perf_counter()
        for frm, to in batches:
            client.rayTestBatch(frm, to)
        best_bare = min(best_bare, (time.perf_counter() - start) / len(batches))
    env.close()
    return best_step, best_bare, float(np.mean([len(o) for o, _ in rays]))


def vector_rate(num_envs: int, steps: int, worker=None) -> float:
    """Env steps per second (all envs together) of an async vector env (``worker``: an
    ``AsyncVectorEnv`` worker, None for Gymnasium's)."""
    envs = gym.make_vec("LidarPitch-v0", num_envs=num_envs, vectorization_mode="async",
                        vector_kwargs={} if worker is None else {"worker": worker},
                        scenario="paper-3ms", disable_env_checker=True)
    obs, _ = envs.reset(seed=0)
    single = {k: v[0] for k, v in obs.items()}
    action = np.tile(load_policy("fixed-12").predict(single)[0], (num_envs, 1))
    for _ in range(5):
        envs.step(action)
    start = time.perf_counter()
    for _ in range(steps):
        envs.step(action)
    rate = steps * num_envs / (time.perf_counter() - start)
    envs.close()
    return rate


def plot(results: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.6))
    people = [n for n in PEOPLE if n > 0]
    ms = [results["people_ms"][str(n)] for n in people]
    ms_a = [results["people_ms_analytic"][str(n)] for n in people]
    ax.loglog(people, ms_a, "s-", color="C4", label="ray_model=analytic (default)")
    ax.loglog(people, ms, "o-", label="ray_model=bullet (reference)")
    ax.loglog(people, [ms_a[0] * n for n in people], ":", color="grey", label="linear in people")
    ax.axhline(results["people_ms_analytic"]["0"], color="C2", ls="--", lw=1, label="no people (analytic)")
    ax.axhline(3 * ms_a[0], color="C3", ls="-.", lw=1, label="goal at 32: 3x one person")
    ax.set_xlabel("people in the scene")
    ax.set_ylabel("ms a step")
    ax.set_title("step time against people")
    ax.legend(fontsize=7)
    labels = ["no people", "1 person\n541 beams", "1 person\n1081 beams", "1 person\ncamera 20 Hz"]
    values = [results["people_ms_analytic"]["0"], results["beams"]["541"]["ms"], results["beams"]["1081"]["ms"],
              results["camera_ms"]]
    bx.bar(range(len(values)), values, color=["C2", "C0", "C0", "C1"])
    bx.set_yscale("log")
    bx.set_xticks(range(len(values)), labels, fontsize=7)
    bx.set_ylabel("ms a step")
    bx.set_title(f"same rays a step ({results['beams']['541']['rays']:.0f}), other work (analytic)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100,
                        help="steps per setting and round, from the reset")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--vec-steps", type=int, default=300)
    parser.add_argument("--out", default=None, help="write the results as JSON")
    parser.add_argument("--plot", default=None, help="write the log-log plot (PNG)")
    parser.add_argument("--replot", default=None, help="only redraw the plot from a JSON written by --out")
    args = parser.parse_args()
    if args.replot:
        with open(args.replot) as f:
            plot(json.load(f), args.plot)
        return

    settings = {f"people {n}": (lambda n=n: make(n, ray_model="bullet")) for n in PEOPLE}
    settings.update({f"people {n} analytic": (lambda n=n: make(n, ray_model="analytic")) for n in PEOPLE})
    settings["beams 1081 analytic"] = lambda: make(1, beams=1081, ray_model="analytic")
    settings["camera 20 Hz analytic"] = lambda: make(1, camera=True, ray_model="analytic")
    runners = {name: Runner(build()) for name, build in settings.items()}
    for r in runners.values():
        r.run(5)  # warm: compiled kernels, first path chunks
    best = dict.fromkeys(runners, float("inf"))
    rounds: dict[str, list[float]] = {name: [] for name in runners}
    # rounds interleaved over the settings: a load spike spoils one round of one setting
    for _ in tqdm(range(args.rounds), desc="rounds"):
        for name, runner in runners.items():
            rounds[name].append(runner.replay(args.steps))
            best[name] = min(best[name], rounds[name][-1])
    workers = {"gymnasium": None, "polling": spin_worker}
    vec_rounds: dict[str, dict[int, list[float]]] = {w: {1: [], 2: []} for w in workers}
    for _ in tqdm(range(3), desc="make_vec rounds"):
        for label, worker in workers.items():
            for n in (1, 2):
                vec_rounds[label][n].append(vector_rate(n, args.vec_steps, worker))
    vec = {label: {n: float(np.median(r[n])) for n in r} for label, r in vec_rounds.items()}
    vec_ratio = {label: float(np.median(np.array(r[2]) / np.array(r[1]))) for label, r in vec_rounds.items()}
    dt = runners["people 1"].env.unwrapped.dt
    rays_541 = float(np.mean([len(runners["people 1"].env.unwrapped.lidar.rays_between(k * dt, (k + 1) * dt)[0])
                              for k in range(50)]))
    rays_1081 = float(np.mean([len(runners["beams 1081 analytic"].env.unwrapped.lidar.rays_between(k * dt, (k + 1) * dt)[0])
                               for k in range(50)]))
    for r in runners.values():
        r.env.close()
    one = best["people 1"]
    one_analytic = best["people 1 analytic"]
    print(f"best of {args.rounds} interleaved rounds, each the first {args.steps} steps of the same seeded episode "
          "fixed 12 deg/s sweep")
    print("make_vec: medians of 3 interleaved rounds")
    print(f"{'setting':26s}{'ms a step':>11s}{'x one person':>14s}{'real-time x':>13s}")
    ratio = {}  # x one person: the median over rounds of the ratio within the round (the machine's
    # speed drifts between rounds; the two settings of one round ran a few seconds apart)
    for name, s in best.items():
        ref = "people 1 analytic" if name.endswith("analytic") else "people 1"
        ratio[name] = float(np.median(np.array(rounds[name]) / np.array(rounds[ref])))
        print(f"{name:26s}{s * 1e3:11.2f}{ratio[name]:14.2f}{dt / s:13.1f}")
    print("(people N: ray_model=bullet, the reference; analytic (the default): every body met in closed form; "
          f"x one person: against the one-person step of the same ray_model; one person analytic / bullet = "
          f"{one_analytic / one:.2f})")
    for label in workers:
        print(f"make_vec async, {label} worker: 1 env {vec[label][1]:.0f} steps/s, 2 envs {vec[label][2]:.0f} "
              f"steps/s: {vec_ratio[label]:.2f}x (median of the rounds' ratios)")

    ray_rows = {}
    for rays in ("bullet", "analytic"):
        for people in (1, 32):
            step_s, bare_s, n_rays = bare_ray_ratio(people, args.steps, 3, rays)
            ray_rows[f"{people} {rays}"] = (step_s, bare_s, n_rays)
            print(f"people {people}, {rays}: step {step_s * 1e3:.2f} ms, bare rayTestBatch of its {n_rays:.0f} rays "
                  f"{bare_s * 1e3:.2f} ms: step / bare = {step_s / bare_s:.2f}")

    shares = {}
    for label, people, camera, rays in (("1 person", 1, False, "bullet"), ("32 people", 32, False, "bullet"),
                                        ("1 person, camera, analytic", 1, True, "analytic"),
                                        ("1 person, analytic people", 1, False, "analytic"),
                                        ("32 people, analytic people", 32, False, "analytic")):
        share, step_s = stage_shares(people, camera, args.steps, rays)
        shares[label] = share
        parts = ", ".join(f"{s} {100 * f:.0f} %" for s, f in share.items() if f >= 0.005)
        print(f"stages, {label} ({step_s * 1e3:.2f} ms a step instrumented): {parts}")

    results = {
        "people_ms": {str(n): best[f"people {n}"] * 1e3 for n in PEOPLE},
        "people_ms_analytic": {str(n): best[f"people {n} analytic"] * 1e3 for n in PEOPLE},
        "x_one_person": ratio,
        "beams": {"541": {"ms": one_analytic * 1e3, "rays": rays_541},
                  "1081": {"ms": best["beams 1081 analytic"] * 1e3, "rays": rays_1081}},
        "camera_ms": best["camera 20 Hz analytic"] * 1e3,
        "vec_steps_s": {label: {str(k): v for k, v in r.items()} for label, r in vec.items()},
        "vec_ratio": vec_ratio,
        "bare_rays": {str(k): {"step_ms": v[0] * 1e3, "bare_ms": v[1] * 1e3, "rays": v[2]} for k, v in ray_rows.items()},
        "shares": shares,
        "dt_s": dt,
    }
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    if args.plot:
        plot(results, args.plot)
        print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
