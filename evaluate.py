"""Score policies and reproduce the paper's experiments.

    python evaluate.py demo [--policy fixed-12 --bag ep.mcap --video ep.mp4]  # one episode, its cloud
    python evaluate.py control --out DIR                              # the control experiments
    python evaluate.py control-cascade --out DIR                      # the cascade on each speed controller
    python evaluate.py sweep-speed --out DIR                          # the pitch-speed study
    python evaluate.py perception --out DIR                           # the detector and SDSN on held-out data
    python evaluate.py perception-weights --new DIR --out DIR         # new perception weights against the shipped
    python evaluate.py [compare] [--quick]                            # the comparison report (default)
"""

from __future__ import annotations

import sys

from experiments.cli import dispatch

# subcommand -> module in experiments/ (each has add_arguments(parser) and run(args))
COMMANDS = {
    "demo": ("experiments.demo", "one episode of a policy: scores, cloud (PLY, LAS), a picture; a ROS 2 bag, a video"),
    "control": ("experiments.control", "the paper's control experiments (Figs. 17-19) on the simulated head"),
    "control-cascade": ("experiments.control_cascade",
                        "the cascade on the learned speed controller against ESO + IS-PID, paired seeds"),
    "sweep-speed": ("experiments.sweep_speed", "the pitch-speed study: scores against pitch speed, omega*"),
    "compare": ("experiments.compare", "every policy on the paper's scenarios, paired seeds: the report"),
    "perception": ("experiments.perception", "the detector and SDSN on held-out data: AP, accuracies, latency"),
    "perception-weights": ("experiments.perception_weights",
                           "new detector and SDSN weights against the shipped: fresh-set AP, accuracies, the loop's Q"),
}
DEFAULT_COMMAND = "compare"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return dispatch("evaluate.py", __doc__.splitlines()[0], COMMANDS, argv, default=DEFAULT_COMMAND)


if __name__ == "__main__":
    raise SystemExit(main())
