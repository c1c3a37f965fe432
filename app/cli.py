"""`doorqual`: the command line.

Each group of commands lives in its own module under `app/commands/`, which exposes
`register(subparsers, common)`; a command's handler takes the parsed arguments and returns an
exit status (or None for 0). `common` is the parent parser that gives every command `--data`
and `--json`.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from pathlib import Path
from typing import Any

from app.errors import user_error_types

# One module per group of commands; each owns its handlers.
COMMAND_MODULES = [
    "app.commands.data",      # env, import, export
    "app.commands.sim",       # simulate, plan-poses
    "app.commands.models",    # train-general, predict
    "app.commands.qualify",   # evaluate, qualify
    "app.commands.jobs",      # worker, jobs, report
    "app.commands.server",    # serve, token, user, upload
]

DEFAULT_DATA = "doorqual-data"


class _Parser(argparse.ArgumentParser):
    """argparse, but bad usage is one line and exit status 2 (argparse prints the whole usage)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        command = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        sys.stderr.write(f"doorqual: {command}{message} (see --help)\n" if not command else
                         f"doorqual {command}{message} (see --help)\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    # --data goes before or after the command's name (as `git -C`); resolved in `parse`.
    common.add_argument("--data", default=None, help="data directory (default: $DOORQUAL_DATA or ./doorqual-data)")
    common.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    parser = _Parser(prog="doorqual", description=__doc__.splitlines()[0])
    parser.add_argument("--data", dest="data_before", default=None, metavar="DATA",
                        help="data directory, for every command (default: $DOORQUAL_DATA or ./doorqual-data)")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers, common)
    return parser


def emit(args: argparse.Namespace, document: Any, text: str) -> None:
    """Print `document` as JSON with --json, else the human-readable `text`."""
    if getattr(args, "json", False):
        json.dump(document, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text.rstrip("\n") + "\n")


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The parsed command line, with `args.data` from wherever --data was given."""
    parser = build_parser()
    args = parser.parse_args(argv)
    before, after = args.data_before, getattr(args, "data", None)
    if before and after and Path(before) != Path(after):
        parser.error(f"--data is given twice ({before} and {after}); give it once")
    args.data = after or before or os.environ.get("DOORQUAL_DATA", DEFAULT_DATA)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    try:
        status = args.func(args)
    except user_error_types() as error:
        message = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        sys.stderr.write(f"doorqual {args.command}: {message}\n")
        return 2
    except KeyboardInterrupt:
        return 130
    return int(status or 0)


if __name__ == "__main__":
    raise SystemExit(main())
