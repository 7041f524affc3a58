"""Command line: the studio (no command) and the headless commands.

Each command is a module in `app/commands/` exposing `HELP`, `add_arguments(parser)` and `run(args) -> int`.
User errors (`UserError`), and a missing optional extra (`app/extras.py`), print as one line and exit 2, without a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from app.arg_types import OneLineParser
from app.extras import missing_extra
from prism_loc.errors import UserError

COMMANDS = ("info", "simulate2d", "simulate3d", "evaluate", "register", "record", "compare", "tune")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="prism-loc",
        description="prism_loc: a browser-based studio for LiDAR localization. "
        "With no command, opens the studio (on the bundled sample unless --map/--log are given).",
    )
    from app.studio.cli import add_studio_arguments

    add_studio_arguments(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    for name in COMMANDS:
        module = importlib.import_module(f"app.commands.{name}")
        command = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command is None:
            from app.studio.cli import run_studio

            return run_studio(args)
        return int(args.run(args) or 0)
    except UserError as exc:
        print(f"prism-loc: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:  # an optional extra's module (app/extras.py) is one line; any other is a bug
        error = missing_extra(exc, args.command)
        if error is None:
            raise
        print(f"prism-loc: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `prism-loc info LOG | head`: the reader stopped reading, nothing went wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at interpreter exit
        return 0
