"""The numerics' command line: ``pidpole design|metrics|robustness|compare|plot|study|rule|
identify|reduce|convert``.

Errors in the arguments exit with status 2 and one line on stderr; ``--json`` prints one
JSON document on stdout; long runs show a progress bar on stderr when it is a terminal.
The service layer (``services.cli``) extends :func:`build_parser` with ``serve``, ``worker``
and ``migrate``; the installed ``pidpole`` command is that extended parser.

One module per command group (:mod:`.design`, :mod:`.evaluate`, :mod:`.study`,
:mod:`.identify`, :mod:`.convert`); argument
declarations in :mod:`._args`, output in :mod:`._output`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from . import convert, design, evaluate, identify, study
from ._args import Parser, UsageError, flag_names

__all__ = ["UsageError", "build_parser", "main", "run"]


def build_parser() -> tuple[argparse.ArgumentParser, Any]:
    """The parser and its subcommand group (to which other layers add their commands)."""
    parser = Parser(
        prog="pidpole",
        description="Robust PID tuning for SOPTD processes by dominant pole placement.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    design.add_commands(sub)
    evaluate.add_commands(sub)
    study.add_commands(sub)
    identify.add_commands(sub)
    convert.add_commands(sub)
    return parser, sub


def run(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen command: its exit status, 2 for bad input."""
    if not (sys.argv[1:] if argv is None else list(argv)):
        # bare `pidpole`: the commands, one line each, rather than "COMMAND is required"
        parser.print_help(sys.stderr)
        return 2
    try:
        args = parser.parse_args(argv)
        status: int = args.func(args)
        return status
    except UsageError as exc:
        print(f"pidpole: error: {flag_names(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pidpole: interrupted", file=sys.stderr)
        return 130


def main(argv: Sequence[str] | None = None) -> int:
    """The numerics' commands only (``python -m pidpole_core.cli``)."""
    return run(build_parser()[0], argv)
