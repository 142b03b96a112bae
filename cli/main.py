"""The ``fraglab`` command: one entry point, subcommands in their own modules.

Each module listed in ``COMMAND_MODULES`` has ``register(subparsers)`` which adds
its subcommands; a subcommand's parser sets ``func`` to a callable taking the
parsed arguments and returning an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

COMMAND_MODULES = [
    "fraglab.cli.run_cmd",  # run, soundspeed
    "fraglab.cli.serve_cmd",  # serve, worker
    "fraglab.cli.store_cmd",  # token, backup, restore
    "fraglab.cli.client_cmd",  # submit, status, watch, cancel, fetch
    "fraglab.cli.archive_cmd",  # delete, archive, usage, gc
    "fraglab.cli.sweep_cmd",  # sweep
    "fraglab.cli.screen_cmd",  # screen
    "fraglab.cli.diagnose_cmd",  # diagnose
    "fraglab.cli.analysis_cmd",  # analyze, plot
    "fraglab.cli.report_cmd",  # report
    "fraglab.cli.picture_cmd",  # picture
]


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse parser whose errors are one line on stderr and exit code 2."""

    def error(self, message: str):  # noqa: D401
        self.exit(2, f"fraglab: error: {message}\n")


EXIT_CODES = """exit codes:
  0    success
  1    the work failed: a realisation diverged, a sweep has failed realisations, a watched
       sweep did not succeed, the service answered with an error or cannot be reached
  2    bad usage: an unknown option, a value out of range, an unreadable input file
  130  interrupted (Ctrl-C)
  141  the output pipe was closed early (e.g. piped into head); nothing more is written"""

LOG_LEVELS = ("debug", "info", "warning", "error", "critical")


def _version() -> str:
    from fraglab.engine.version import FRAGLAB_VERSION, MODEL_VERSION

    return f"fraglab {FRAGLAB_VERSION} (model {MODEL_VERSION})"


def _add_log_level(p: argparse.ArgumentParser, default) -> None:
    p.add_argument(
        "--log-level",
        choices=LOG_LEVELS,
        default=default,
        type=str.lower,
        help="diagnostics shown on stderr (default info, or $FRAGLAB_LOG_LEVEL); for serve also "
        "the web server's level (default warning)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="fraglab", description="Impact fragmentation laboratory", epilog=EXIT_CODES, formatter_class=_Formatter
    )
    parser.add_argument("--version", action="version", version=_version())
    _add_log_level(parser, None)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineErrorParser)
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    for p in sub.choices.values():  # every command takes it too, after its name
        _add_log_level(p, argparse.SUPPRESS)
        if p.epilog is None and p.formatter_class is argparse.HelpFormatter:
            p.epilog = EXIT_CODES
            p.formatter_class = _Formatter
    return parser


class _Formatter(argparse.HelpFormatter):
    """Help as argparse writes it, with the table of exit codes kept verbatim."""

    def _fill_text(self, text, width, indent):
        if text.startswith("exit codes:"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def _quiet_broken_pipe() -> int:
    """The reader of our output went away (``| head``): end without a traceback; Python's
    own flush at exit would raise again, so stdout is pointed at /dev/null."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141


def _leave_now(code: int) -> NoReturn:
    """End the process after a Ctrl-C, once the command has saved its work (a sweep has
    checkpointed its file and reaped its workers): flush, then exit without the
    interpreter's teardown, which joins the threads of a process pool and can block on
    them when its workers were terminated mid-task (CPython concurrent.futures)."""
    import logging

    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)  # --help and --version print here
        from fraglab.service.logs import setup_logging

        setup_logging(getattr(args, "log_level", None))
        rc = int(args.func(args) or 0)
        sys.stdout.flush()
        return rc
    except KeyboardInterrupt:
        print("fraglab: interrupted", file=sys.stderr)
        _leave_now(130)
    except BrokenPipeError:
        return _quiet_broken_pipe()


if __name__ == "__main__":
    sys.exit(main())
