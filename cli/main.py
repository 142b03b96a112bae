"""The ``fraglab`` command: one entry point, subcommands in their own modules.

Each module listed in ``COMMAND_MODULES`` has ``register(subparsers)`` which adds
its subcommands; a subcommand's parser sets ``func`` to a callable taking the
parsed arguments and returning an exit code.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMAND_MODULES = [
    "fraglab.cli.run_cmd",       # run, soundspeed
    "fraglab.cli.service_cmd",   # serve, worker, token, submit, status, watch, cancel, fetch
    "fraglab.cli.sweep_cmd",     # sweep
    "fraglab.cli.analysis_cmd",  # analyze, plot
]


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse parser whose errors are one line on stderr and exit code 2."""

    def error(self, message: str):  # noqa: D401
        self.exit(2, f"fraglab: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog="fraglab", description="Impact fragmentation laboratory")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineErrorParser)
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("fraglab: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
