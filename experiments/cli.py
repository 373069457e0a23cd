"""The subcommand dispatch shared by ``train.py`` and ``evaluate.py``.

Each command names a module with ``add_arguments(parser)`` and ``run(args)``; only the module of
the command that runs is imported (some pull in torch). A ``ValueError`` or ``FileNotFoundError``
(bad input) ends the command with one line on stderr and exit status 1 (``SystemExit``).
"""

from __future__ import annotations

import argparse
import importlib


def dispatch(prog: str, description: str, commands: dict[str, tuple[str, str]], argv: list[str],
             default: str | None = None) -> int:
    """Parse ``argv`` as ``<command> [options]`` and run the command (``default`` when none is given)."""
    if default is not None and (not argv or argv[0] not in commands and argv[0] not in ("-h", "--help")):
        argv = [default, *argv]
    parser = argparse.ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", required=True)
    chosen = argv[0] if argv and argv[0] in commands else None
    for name, (module, help_text) in commands.items():
        p = sub.add_parser(name, help=help_text)
        if name == chosen:
            importlib.import_module(module).add_arguments(p)
    args = parser.parse_args(argv)
    try:
        importlib.import_module(commands[args.command][0]).run(args)
    except (ValueError, FileNotFoundError) as err:  # bad input: one clear line, no traceback
        raise SystemExit(f"{prog} {args.command}: error: {err}") from None
    return 0
