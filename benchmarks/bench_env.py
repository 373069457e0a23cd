"""Speed of LidarPitch-v0, in one run on one scene, against references measured in the same run.

Prints:
* env steps per second and real-time factor (simulated seconds per wall second), without and
  with the camera: its ground drawn by TinyRenderer (``camera_ground="render"``, the reference),
  in closed form (the default), and the frame in two column strips (``render_workers=2``: a
  helper process renders one); two rounds, interleaved;
* the ratio of our step time to the bare ``rayTestBatch`` time for the same rays (every ray of
  each step cast in one batch, no culling, no attribution, no scoring);
* on both ray models: ``bullet`` (the reference, rays in ``rayTestBatch``) and
  ``analytic`` (the default: every body met in closed form); the camera on the default;
* panda-gym's ``PandaReach-v3`` real-time factor, if panda-gym is installed (``pip install
  panda-gym``), measured in rounds interleaved with ours;
* what the default pose period costs in accuracy: the RMS difference of the true ranges of rays
  that hit a person, default pose period against a 0.5 ms one, same seed and same rays.

    python benchmarks/bench_env.py [--steps 400] [--scenario paper-3ms]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import gymnasium as gym
import numpy as np

import lidar_pitch_env  # noqa: F401
from lidar_pitch_env.bullet import pybullet as pb
from lidar_pitch_env.config import EnvConfig
from policies import load_policy


def make(scenario: str, camera: bool = False, config: EnvConfig | None = None):
    return gym.make("LidarPitch-v0", scenario=scenario, camera=camera, config=config or EnvConfig(),
                    disable_env_checker=True)


def time_env(scenario: str, steps: int, camera: bool, seed: int = 0, record: bool = False, ray_model: str | None = None,
             render_workers: int = 1, camera_ground: str = "analytic"):
    """Wall time per step of a fixed 12 deg/s sweep; optionally record each step's rays."""
    config = EnvConfig(render_workers=render_workers, camera_ground=camera_ground)
    env = make(scenario, camera, config=config if ray_model is None else replace(config, ray_model=ray_model))
    world = env.unwrapped.world
    rays: list[tuple[np.ndarray, np.ndarray]] = []
    if record:
        inner = world.cast

        def recording(times, origins, directions, t0, t1):
            rays.append((origins.copy(), directions.copy()))
            return inner(times, origins, directions, t0, t1)

        world.cast = recording
    policy = load_policy("fixed-12")
    obs, _ = env.reset(seed=seed)
    done_steps = 0
    start = time.perf_counter()
    while done_steps < steps:
        action, _ = policy.predict(obs)
        obs, _, _, truncated, _ = env.step(action)
        done_steps += 1
        if truncated:
            obs, _ = env.reset(seed=seed + done_steps)
    elapsed = time.perf_counter() - start
    dt = env.unwrapped.dt
    return env, elapsed / steps, dt, rays


def bare_ray_time(env, rays) -> float:
    """Per step: cast that step's rays in one rayTestBatch, nothing else."""
    client = env.unwrapped.world.client
    r_max = env.unwrapped.device_config.lidar.range_max_m
    batches = [(o, o + d * r_max) for o, d in rays]
    start = time.perf_counter()
    for frm, to in batches:
        client.rayTestBatch(frm, to)
    return (time.perf_counter() - start) / len(batches)


def panda_rtf(steps: int = 1000) -> float | None:
    try:
        import panda_gym  # noqa: F401
    except ImportError:
        return None
    env = gym.make("PandaReach-v3", disable_env_checker=True)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    elapsed = time.perf_counter() - start
    dt = env.unwrapped.sim.dt
    env.close()
    return steps * dt / elapsed


def pose_accuracy(scenario: str, steps: int, fine_s: float = 0.0005) -> tuple[float, float, int]:
    """RMS and max difference (m) of true ranges on person rays: default vs fine pose period."""
    out = []
    for period in (EnvConfig().pose_period_s, fine_s):
        env = make(scenario, config=replace(EnvConfig(), pose_period_s=period))
        world = env.unwrapped.world
        inner = world.cast
        log = []

        def recording(times, origins, directions, t0, t1, inner=inner, log=log):
            hits = inner(times, origins, directions, t0, t1)
            log.append((hits.distance_m.copy(), hits.owner.copy()))
            return hits

        world.cast = recording
        policy = load_policy("fixed-24")
        obs, _ = env.reset(seed=7)
        for _ in range(steps):
            obs, *_ = env.step(policy.predict(obs)[0])
        env.close()
        out.append(log)
    diffs = []
    for (d0, o0), (d1, o1) in zip(*out):
        both = (o0 >= 0) & (o1 >= 0) & np.isfinite(d0) & np.isfinite(d1)
        diffs.append(d0[both] - d1[both])
    diff = np.concatenate(diffs) if diffs else np.zeros(0)
    if not len(diff):
        return float("nan"), float("nan"), 0
    return float(np.sqrt(np.mean(diff**2))), float(np.max(np.abs(diff))), len(diff)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--camera-steps", type=int, default=100)
    parser.add_argument("--scenario", default="paper-3ms")
    parser.add_argument("--rounds", type=int, default=3,
                        help="interleaved rounds of ours and the reference; the best of each is kept")
    args = parser.parse_args()

    # Interleave ours and the reference and keep each one's best round: on a shared machine
    # the load changes from minute to minute, and the best round is the least disturbed.
    step_s, panda, bare_s, analytic_s = float("inf"), None, float("inf"), float("inf")
    for _ in range(args.rounds):
        env, s, dt, rays = time_env(args.scenario, args.steps, camera=False, record=True, ray_model="bullet")
        step_s = min(step_s, s)
        bare_s = min(bare_s, bare_ray_time(env, rays))
        env.close()
        env, s, _, _ = time_env(args.scenario, args.steps, camera=False, ray_model="analytic")
        analytic_s = min(analytic_s, s)
        env.close()
        p = panda_rtf()
        if p is not None:
            panda = p if panda is None else max(panda, p)
    cam_step_s = strips_step_s = rendered_ground_s = float("inf")
    for _ in range(2):  # interleaved: the ground rendered, the frame whole, then in two strips
        cam_env, s, _, _ = time_env(args.scenario, args.camera_steps, camera=True, camera_ground="render")
        rendered_ground_s = min(rendered_ground_s, s)
        cam_env.close()
        cam_env, s, _, _ = time_env(args.scenario, args.camera_steps, camera=True)
        cam_step_s = min(cam_step_s, s)
        cam_env.close()
        cam_env, s, _, _ = time_env(args.scenario, args.camera_steps, camera=True, render_workers=2)
        strips_step_s = min(strips_step_s, s)
        cam_env.close()
    rms, worst, n = pose_accuracy(args.scenario, 200)
    n_rays = np.mean([len(o) for o, _ in rays])

    print(f"scene: {args.scenario}, policy fixed-12, {args.steps} steps ({n_rays:.0f} rays a step), "
          f"best of {args.rounds} interleaved rounds, pybullet API {pb.getAPIVersion()}")
    print(f"{'':34s}{'steps/s':>10s}{'real-time x':>14s}")
    print(f"{'LidarPitch-v0, no camera (bullet)':38s}{1 / step_s:10.0f}{dt / step_s:14.1f}")
    print(f"{'  the same, analytic (the default)':38s}{1 / analytic_s:10.0f}{dt / analytic_s:14.1f}")
    print(f"{'camera 320x240, ground rendered':38s}{1 / rendered_ground_s:10.0f}"
          f"{dt / rendered_ground_s:14.1f}")
    print(f"{'  ground in closed form (the default)':38s}{1 / cam_step_s:10.0f}{dt / cam_step_s:14.1f}"
          f"   ({rendered_ground_s / cam_step_s:.2f}x)")
    print(f"{'  closed form, render_workers=2':38s}{1 / strips_step_s:10.0f}{dt / strips_step_s:14.1f}"
          f"   ({rendered_ground_s / strips_step_s:.2f}x)")
    if panda is not None:
        print(f"{'panda-gym PandaReach-v3':38s}{'':10s}{panda:14.1f}")
        print(f"ratio of real-time factors, ours (no camera) / PandaReach-v3: {dt / step_s / panda:.2f} "
              f"(ray_model=bullet, the reference), {dt / analytic_s / panda:.2f} (ray_model=analytic, the default)")
    print(f"bare rayTestBatch of the same rays: {bare_s * 1e6:.0f} us a step; our step / bare ray casting: "
          f"{step_s / bare_s:.2f} (bullet), {analytic_s / bare_s:.2f} (analytic)")
    print(f"pose period {EnvConfig().pose_period_s * 1e3:g} ms vs 0.5 ms: person-ray range difference "
          f"RMS {rms * 1e3:.1f} mm, max {worst * 1e3:.1f} mm over {n} rays")


if __name__ == "__main__":
    main()
