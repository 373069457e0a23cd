"""Score policies and reproduce the paper's experiments.

    python evaluate.py demo [--policy fixed-12 --scenario paper-3ms]   # one episode, its cloud
    python evaluate.py control --out DIR                              # the control experiments
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> module in experiments/ (each has add_arguments(parser) and run(args))
COMMANDS = {
    "demo": ("experiments.demo", "one episode of a policy: scores, cloud (PLY) and a picture"),
    "control": ("experiments.control", "the paper's control experiments (Figs. 17-19) on the simulated head"),
    "sweep-speed": ("experiments.sweep_speed", "the pitch-speed study: scores against pitch speed, omega*"),
    "compare": ("experiments.compare", "every policy on the paper's scenarios, paired seeds: the report"),
}
DEFAULT_COMMAND = "compare"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS and argv[0] not in ("-h", "--help"):
        argv.insert(0, DEFAULT_COMMAND)
    parser = argparse.ArgumentParser(prog="evaluate.py", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    chosen = argv[0] if argv[0] in COMMANDS else None
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        if name == chosen:  # import only the module that runs (some pull in torch)
            importlib.import_module(module).add_arguments(p)
    args = parser.parse_args(argv)
    importlib.import_module(COMMANDS[args.command][0]).run(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
