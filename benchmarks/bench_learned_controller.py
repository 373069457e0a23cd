"""Time one decision of the learned speed controller against one of the ESO + IS-PID, on this CPU.

    python benchmarks/bench_learned_controller.py [--model models/speed_controller.npz] [--calls 20000]

A decision is what the MCU does at a PID tick: for the learned controller, building the
observation from the encoder history and running the numpy MLP (``LearnedSpeedController.update``);
for the IS-PID, the PID update on the observer's estimate (``SpeedPID.update``). Both also pay,
between ticks, for their 1 ms work (the learned one stores each reading; the ESO steps at 500
Hz): the whole MCU over one PID period (``OnboardController.update`` called at 1 kHz) is timed
too. Best of ``--rounds`` rounds, interleaved; the budget is 0.2 ms a decision.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from lidar_pitch_device.control import ControlConfig, OnboardController, SpeedPID
from lidar_pitch_device.control.learned import LearnedSpeedController, load_model

BUDGET_S = 0.2e-3


def _best(fn, calls: int, rounds: int) -> float:
    best = math.inf
    for _ in range(rounds):
        t = time.perf_counter()
        fn(calls)
        best = min(best, (time.perf_counter() - t) / calls)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="controller file (default: the shipped one)")
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    model = load_model(args.model)
    learned = LearnedSpeedController(model)
    learned.reset(0.0)
    c = ControlConfig()
    pid = SpeedPID(c.kp_v_s_rad, c.ki_v_rad, kf=c.kf_v_s_rad, kc=c.friction_feedforward_v,
                   output_limits=(-24.0, 24.0), separation_threshold=c.separation_threshold_rad_s,
                   separation_timeout=c.separation_timeout_s)
    rng = np.random.default_rng(0)
    refs = rng.uniform(-0.5, 0.5, 1024).tolist()

    def run_learned(n: int) -> None:
        for k in range(n):
            learned.add_sample(refs[k & 1023] * 0.01)
            learned.update(refs[k & 1023], refs[k & 1023], (-0.2, 0.3))

    def run_pid(n: int) -> None:
        for k in range(n):
            pid.update(refs[k & 1023], refs[(k + 1) & 1023], 0.05)

    def mcu_period(kind: str):
        mcu = OnboardController(c, kind, model=model if kind == "learned" else None)
        mcu.reset(0.0)
        mcu.set_command(-0.2, 0.3, 0.4)
        state = {"t": 0}

        def go(n: int) -> None:  # n PID periods of 50 calls at 1 kHz
            for _ in range(n):
                for _ in range(50):
                    state["t"] += 1
                    mcu.update(1e-4 * (state["t"] % 700), state["t"] * 1e-3)
        return go

    periods = max(1, args.calls // 50)
    learned_s = _best(run_learned, args.calls, args.rounds)
    pid_s = _best(run_pid, args.calls, args.rounds)
    mcu_learned = _best(mcu_period("learned"), periods, args.rounds)
    mcu_pid = _best(mcu_period("eso_is_pid"), periods, args.rounds)
    size = sum(w.size + b.size for w, b in model.policy.weights)
    print(f"learned controller: {len(model.policy.weights) - 1} hidden layers "
          f"{[w.shape[1] for w, _ in model.policy.weights[:-1]]}, {size} parameters, "
          f"{model.policy.input_size} inputs")
    print(f"one decision      learned {learned_s * 1e6:8.1f} us   IS-PID {pid_s * 1e6:6.1f} us   "
          f"ratio {learned_s / pid_s:5.1f}x   budget {BUDGET_S * 1e6:.0f} us: "
          f"{'within' if learned_s < BUDGET_S else 'OVER'} ({learned_s / BUDGET_S:.2f} of it)")
    print(f"one PID period    learned {mcu_learned * 1e6:8.1f} us   ESO+IS-PID {mcu_pid * 1e6:6.1f} us   "
          f"ratio {mcu_learned / mcu_pid:5.2f}x   (the whole MCU, 50 calls at 1 kHz)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
