"""Where an async vector env's time goes, and what the polling worker buys.

For 1 and 2 envs of ``gym.make_vec("LidarPitch-v0", vectorization_mode="async")`` (a fixed full-range
sweep on ``paper-3ms``):

* the idle penalty: the in-process step back to back and with a 1 ms ``time.sleep`` after each
  (what a worker that sleeps between steps pays on waking), interleaved rounds;
* a wrapper inside each worker times its ``step`` and the gap between steps (the round trip:
  gymnasium's pipe, shared memory and info merging, and the driver's own work), with Gymnasium's
  worker and with :func:`lidar_pitch_env.vector.spin_worker`;
* env steps per second of 1 and 2 envs with each worker, interleaved rounds, the ratio per round
  and its median (this VM's speed drifts by tens of percent between rounds);
* the round trip of a do-nothing env with the same spaces, with a one-key info (gymnasium's and
  the OS's floor) and with a real step's info (what our info costs to ship and merge).

Wall times, one run.

    python benchmarks/bench_vector.py [--steps 800] [--rounds 5]
"""

from __future__ import annotations

import argparse
import copy
import os
import time

import gymnasium as gym
import numpy as np

import lidar_pitch_env  # noqa: F401
from lidar_pitch_env.vector import spin_worker

ACTION = np.array([-1.0, 1.0, 0.0], dtype=np.float32)


class StepTimer(gym.Wrapper):
    """Times ``step`` and the gaps between steps; prints them on ``close``."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.busy = self.gap = 0.0
        self.steps = 0
        self._last = None

    def step(self, action):
        start = time.perf_counter()
        if self._last is not None:
            self.gap += start - self._last
        out = self.env.step(action)
        self._last = time.perf_counter()
        self.busy += self._last - start
        self.steps += 1
        return out

    def close(self):
        if self.steps > 1:
            print(f"  worker {os.getpid()}: step {self.busy / self.steps * 1e6:.0f} us, "
                  f"between steps {self.gap / (self.steps - 1) * 1e6:.0f} us", flush=True)
        return super().close()


class Idle(gym.Env):
    """LidarPitch-v0's spaces, nothing simulated; its info one key, or (``real_info``) a copy of a
    real step's info each step."""

    def __init__(self, real_info: bool = False) -> None:
        env = gym.make("LidarPitch-v0", scenario="paper-3ms", disable_env_checker=True)
        self.observation_space, self.action_space = env.observation_space, env.action_space
        env.reset(seed=0)
        for _ in range(40):
            info = env.step(ACTION)[4]
        env.close()
        self._info = info if real_info else {"a": 1.0}
        self._obs = self.observation_space.sample()

    def reset(self, seed=None, options=None):
        return self._obs, copy.deepcopy(self._info)

    def step(self, action):
        return self._obs, 0.0, False, False, copy.deepcopy(self._info)


def _timed():
    return StepTimer(gym.make("LidarPitch-v0", scenario="paper-3ms", disable_env_checker=True))


WORKERS = {"gymnasium": None, "polling": spin_worker}


def vector_step_s(env_id: str, n: int, steps: int, worker=None, **env_kwargs) -> float:
    """Seconds a vector step of ``n`` async envs, after 5 warm-up steps."""
    kwargs = {} if worker is None else {"worker": worker}
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="async", vector_kwargs=kwargs,
                        disable_env_checker=True, **env_kwargs)
    envs.reset(seed=0)
    actions = np.tile(ACTION, (n, 1))
    for _ in range(5):
        envs.step(actions)
    start = time.perf_counter()
    for _ in range(steps):
        envs.step(actions)
    elapsed = (time.perf_counter() - start) / steps
    envs.close()
    return elapsed


def idle_penalty(steps: int, rounds: int, pause_s: float = 1e-3) -> tuple[float, float]:
    """Median over interleaved rounds of the in-process step, back to back and with ``pause_s`` of
    sleep after each step (seconds): what waking from a sleep costs a step here."""
    env = gym.make("LidarPitch-v0", scenario="paper-3ms", disable_env_checker=True)
    times: dict[float, list[float]] = {0.0: [], pause_s: []}
    for _ in range(rounds):
        for pause in times:
            env.reset(seed=0)
            for _ in range(5):
                env.step(ACTION)
            busy = 0.0
            for _ in range(steps):
                start = time.perf_counter()
                env.step(ACTION)
                busy += time.perf_counter() - start
                if pause:
                    time.sleep(pause)
            times[pause].append(busy / steps)
    env.close()
    return float(np.median(times[0.0])), float(np.median(times[pause_s]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=800)
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the rates")
    args = parser.parse_args(argv)
    gym.register("LidarPitchTimed-v0", entry_point=_timed)
    gym.register("LidarPitchIdle-v0", entry_point=Idle)
    gym.register("LidarPitchIdleInfo-v0", entry_point=lambda: Idle(real_info=True))
    env = gym.make("LidarPitch-v0", scenario="paper-3ms", disable_env_checker=True)
    env.reset(seed=0)
    for _ in range(5):
        env.step(ACTION)
    start = time.perf_counter()
    for _ in range(args.steps):
        env.step(ACTION)
    inproc = (time.perf_counter() - start) / args.steps
    env.close()
    print(f"in-process: {inproc * 1e6:.0f} us a step, {1 / inproc:.0f} steps/s")
    awake, woken = idle_penalty(min(args.steps, 300), 3)
    print(f"idle penalty: in-process step {awake * 1e6:.0f} us back to back, {woken * 1e6:.0f} us with "
          f"1 ms of sleep after each ({woken / awake:.2f}x; median of 3 interleaved rounds)")
    for label, worker in WORKERS.items():
        for n in (1, 2):
            print(f"async, {n} env{'s' if n > 1 else ''}, {label} worker:")
            s = vector_step_s("LidarPitchTimed-v0", n, args.steps, worker)
            print(f"  {s * 1e6:.0f} us a vector step, {n / s:.0f} env steps/s")
    rates: dict[tuple[str, int], list[float]] = {(w, n): [] for w in WORKERS for n in (1, 2)}
    print(f"env steps per second, {args.rounds} interleaved rounds of {args.steps} steps "
          "(gymnasium 1 / 2 envs, polling 1 / 2 envs):")
    for r in range(args.rounds):
        for label, worker in WORKERS.items():
            for n in (1, 2):
                rates[label, n].append(n / vector_step_s("LidarPitch-v0", n, args.steps, worker,
                                                         scenario="paper-3ms"))
        row = ", ".join(f"{label} {rates[label, 1][-1]:.0f} / {rates[label, 2][-1]:.0f} "
                        f"= {rates[label, 2][-1] / rates[label, 1][-1]:.2f}x" for label in WORKERS)
        print(f"  round {r + 1}: {row}")
    for label in WORKERS:
        ratios = np.array(rates[label, 2]) / np.array(rates[label, 1])
        print(f"2 envs / 1 env, {label} worker: median {np.median(ratios):.2f}x "
              f"(rounds {ratios.min():.2f}-{ratios.max():.2f}x); 2 envs {np.median(rates[label, 2]):.0f} steps/s")
    gain = np.array(rates["polling", 2]) / np.array(rates["gymnasium", 2])
    print(f"2 envs, polling / gymnasium worker: median {np.median(gain):.2f}x")
    for n in (1, 2):
        idle = vector_step_s("LidarPitchIdle-v0", n, args.steps)
        with_info = vector_step_s("LidarPitchIdleInfo-v0", n, args.steps)
        print(f"do-nothing env, {n} async: {idle * 1e6:.0f} us a vector step (the round trip's floor), "
              f"{with_info * 1e6:.0f} us with a real step's info")


if __name__ == "__main__":
    main()
