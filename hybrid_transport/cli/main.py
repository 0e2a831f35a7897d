"""The ``hybrid-transport`` command line: multi-robot cooperative transport (DeReCo) in MuJoCo.

Each command is a small module that parses its arguments and hands off to library code, so everything the CLI
does is also reachable from Python. ``hybrid-transport COMMAND --help`` describes a command.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points
from types import ModuleType

from hybrid_transport import __version__
from hybrid_transport.cli.options import HelpFormatter, OneLineParser, plain_text
from hybrid_transport.config.schema import InputError

#: the entry-point group of the command modules (protocol: :mod:`hybrid_transport.cli`)
COMMANDS_GROUP = "hybrid_transport.commands"


def add_command(subparsers: argparse._SubParsersAction, name: str, module: ModuleType) -> None:
    """Add command ``name``, ``module`` (:mod:`hybrid_transport.cli`'s protocol), to ``subparsers``: its docstring's
    first line is the help line, the whole docstring (its Sphinx markup stripped,
    :func:`~hybrid_transport.cli.options.plain_text`) the description, its ``EXAMPLE`` the epilog,
    ``add_arguments`` declares the rest and the parsed arguments' ``func`` is its ``run``."""
    doc = plain_text((module.__doc__ or "").strip())
    parser = subparsers.add_parser(name, help=doc.splitlines()[0] if doc else None, description=doc,
                                   epilog=example_epilog(module.EXAMPLE), formatter_class=HelpFormatter)
    module.add_arguments(parser)
    parser.set_defaults(func=module.run)


def example_epilog(example: str) -> str:
    """A command's epilog: its example command line(s), indented."""
    return "example:\n" + "\n".join(f"  {line}" for line in example.strip().splitlines())


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command registered under :data:`COMMANDS_GROUP`, sorted by name, and ``--version``."""
    parser = OneLineParser(prog="hybrid-transport", description=plain_text(__doc__ or ""),
                           epilog=example_epilog("hybrid-transport run scenarios/quickstart.toml --trials 1"),
                           formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for entry in sorted(entry_points(group=COMMANDS_GROUP), key=lambda entry: entry.name):
        add_command(sub, entry.name, entry.load())
    return parser


#: the exit status of a command stopped by Ctrl-C: 128 + SIGINT, as a shell reports it
INTERRUPTED = 130


def main(argv: list[str] | None = None) -> int:
    """Run a command; a bad input (:class:`InputError`, argparse's refusals included) is one line on stderr and
    exit status 2; Ctrl-C is one line and :data:`INTERRUPTED`, without a traceback: everything a command writes is
    written whole or not at all (results, checkpoints), an unfinished video is removed
    (:meth:`~hybrid_transport.evaluation.video.EpisodeRecorder.abort`) and a training run writes ``latest.pt`` at
    the end of the iteration in progress (:mod:`learning.runs.interrupts`)."""
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except InputError as error:
        line = " ".join(str(error).split())
        # a value quoted in the message could hold a terminal escape: print it escaped, never raw
        print("error: " + "".join(c if c.isprintable() else ascii(c)[1:-1] for c in line), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: stopped by Ctrl-C; nothing half-written is left (results and checkpoints are written "
              "whole or not at all), and a training run resumes from its latest.pt", file=sys.stderr)
        return INTERRUPTED
