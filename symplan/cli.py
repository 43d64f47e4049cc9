"""The ``symplan`` command: parse arguments, call the library, map results to exit codes.

Each subcommand lives in ``symplan/commands/<name>.py`` and exposes ``add_parser(subparsers)`` and
``run(args) -> int``. Library errors (``SymplanError``) become one line on stderr and their
documented exit code; nothing else here knows about planning.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from symplan.errors import ExitCode, SymplanError

# Subcommand modules, in the order `symplan --help` lists them. Each imports its heavy parts
# (geometry, torch) only when it runs, so listing them all costs little.
COMMANDS = ("solve", "validate", "export", "collect_expert", "render", "train", "evaluate",
            "reproduce_lid")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="symplan", description="Household task planning toolkit.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"symplan.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage; ours is documented as 36
        return int(exc.code) if exc.code in (0, None) else int(ExitCode.USAGE_ERROR)
    try:
        return int(args.run(args))
    except SymplanError as err:
        print(f"symplan: error: {err}", file=sys.stderr)
        return int(err.exit_code)
    except KeyboardInterrupt:
        print("symplan: interrupted", file=sys.stderr)
        return int(ExitCode.INTERRUPTED)
    except BrokenPipeError:
        return 0


def entry_point() -> None:
    sys.exit(main())


if __name__ == "__main__":
    entry_point()
