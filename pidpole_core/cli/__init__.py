"""The numerics' command line: ``pidpole design|metrics|robustness|compare|plot|study|rule|
identify|reduce|convert|export|certify|fleet``.

Errors in the arguments exit with status 2 and one line on stderr; ``--json`` prints one
JSON document on stdout; long runs show a progress bar on stderr when it is a terminal.
:func:`main` is the installed ``pidpole`` command. Other packages add commands through the
``pidpole.commands`` entry points (a function taking the subcommand group): the service
registers ``serve``, ``worker`` and ``migrate`` that way, so the core imports none of it.

One module per command group (:mod:`.design`, :mod:`.evaluate`, :mod:`.study`,
:mod:`.identify`, :mod:`.convert`, :mod:`.export`, :mod:`.certify`, :mod:`.fleet`); argument
declarations in :mod:`._args`, output in :mod:`._output`.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from ..exceptions import OptionError
from . import certify, convert, design, evaluate, export, fleet, identify, study
from ._args import Parser, UsageError, flags_of

__all__ = ["COMMAND_GROUP", "UsageError", "build_parser", "main", "run"]

#: entry-point group of commands that other packages add (``pidpole.services`` and the others)
COMMAND_GROUP = "pidpole.commands"
#: the order the service's commands are listed in; any others follow by name
_ORDER = ("serve", "worker", "migrate")


def build_parser(plugins: bool = True) -> tuple[argparse.ArgumentParser, Any]:
    """The parser and its subcommand group, with the commands of the ``pidpole.commands``
    entry points when ``plugins``."""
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
    export.add_commands(sub)
    certify.add_commands(sub)
    fleet.add_commands(sub)
    if plugins:
        _add_plugin_commands(sub)
    return parser, sub


def _add_plugin_commands(sub: Any) -> None:
    from importlib.metadata import entry_points

    found = sorted(
        entry_points(group=COMMAND_GROUP),
        key=lambda ep: (_ORDER.index(ep.name) if ep.name in _ORDER else len(_ORDER), ep.name),
    )
    for ep in found:
        try:
            add = ep.load()
        except ImportError:  # an installation without that package's dependencies
            continue
        add(sub)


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
    except (UsageError, OptionError) as exc:
        error = exc if isinstance(exc, UsageError) else UsageError.of(exc)
        print(f"pidpole: error: {error.render(flags_of(parser))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pidpole: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`pidpole ... | head`): no traceback; stdout to /dev/null so
        # that the interpreter's last flush cannot fail again (Python's documented recipe)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


def main(argv: Sequence[str] | None = None) -> int:
    """The ``pidpole`` command (also ``python -m pidpole_core.cli``)."""
    return run(build_parser()[0], argv)
