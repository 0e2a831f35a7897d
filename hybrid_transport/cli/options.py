"""Command-line options held to the same rule as scenario keys: a bad value is one line and exit status 2.

argparse's own refusals (an unknown option, ``--solves abc``) print a usage block and exit from inside
``parse_args``; :class:`OneLineParser` turns them into an :class:`~hybrid_transport.config.schema.InputError`
instead, which :func:`hybrid_transport.cli.main.main` prints as the one line every other bad input gets. The
option types :func:`int_in` and :func:`float_in` declare an option's allowed range where the option is declared,
so the refusal happens before the command's ``run`` does anything and names the option and the range.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from hybrid_transport.config.schema import InputError


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose refusals raise InputError (one line naming the command and the option); its
    subparsers are of the same class."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise InputError(f"{self.prog}: {message}")


def int_in(lo: int, hi: int, unit: str = "") -> Callable[[str], int]:
    """An argparse ``type``: an integer in ``[lo, hi]`` (``unit`` names what it counts, for the message)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer: allowed [{lo}, {hi}]{unit}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{value} is out of range: allowed [{lo}, {hi}]{unit}")
        return value

    return parse


def float_in(lo: float, hi: float, *, lo_open: bool = False, unit: str = "") -> Callable[[str], float]:
    """An argparse ``type``: a finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    allowed = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]{unit}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number: allowed {allowed}") from None
        below = value <= lo if lo_open else value < lo
        if not math.isfinite(value) or below or value > hi:
            raise argparse.ArgumentTypeError(f"{value:g} is out of range: allowed {allowed}")
        return value

    return parse


# --- the command line's one grammar: every command spells the same thing the same way -------------------------

#: where a command writes when it needs an output folder and none is given (gitignored)
RUNS_DIR = "runs"


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every command's help: the description and epilog as written (line breaks kept), and each option's default
    appended as ``(default: ...)`` unless its help already names it or there is none worth showing (``None``,
    ``False``, an empty list)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        shown = action.default not in (None, False, [], "", argparse.SUPPRESS)
        if shown and "default" not in text and (action.option_strings or action.nargs in ("?", "*")):
            text += " (default: %(default)s)"
        return text


def plain_text(doc: str) -> str:
    """``doc`` without its Sphinx markup, for a terminal: ``:role:`~a.b.c``` -> ``c``, ``:role:`a.b``` -> ``a.b``,
    ``:role:`text <target>``` -> ``text``, double backticks dropped, a ``.. math::`` directive's marker dropped (its
    formula kept), ``::`` ending a line -> ``:``."""
    import re

    def role(match: re.Match) -> str:
        target = match.group(1)
        labelled = re.fullmatch(r"(.*?)\s*<[^>]*>", target)
        if labelled:
            return labelled.group(1)
        return target.rsplit(".", 1)[-1] if target.startswith("~") else target

    text = re.sub(r":[a-z:]+:`([^`]*)`", role, doc)
    text = re.sub(r"``([^`]*)``", r"\1", text)
    text = re.sub(r"\.\. math::\s*", "", text)
    return re.sub(r"(\S)::$", r"\1:", text, flags=re.MULTILINE)


def refuse(message: str) -> type[argparse.Action]:
    """An argparse action that refuses the option it is given to with ``message`` (one line, exit status 2)."""

    class Refuse(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            parser.error(message)

    return Refuse


def add_renamed(parser: argparse.ArgumentParser, old: str, new: str) -> None:
    """Refuse the old spelling ``old`` of an option (with or without a value), naming its new spelling ``new``;
    hidden from the help."""
    parser.add_argument(old, nargs="?", action=refuse(f"{old} is now {new}"), help=argparse.SUPPRESS)


def add_refused_positional(parser: argparse.ArgumentParser, new: str) -> None:
    """Refuse a positional argument where a command takes none any more (e.g. a run folder that became
    ``--checkpoint RUN``), naming its new spelling ``new``; hidden from the help."""

    class Refuse(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            if values is not None:
                parser.error(f"a positional argument ({values!r}) is now {new}")

    parser.add_argument("refused_positional", nargs="?", action=Refuse, help=argparse.SUPPRESS)


def add_scenario_argument(parser: argparse.ArgumentParser, help: str = "scenario TOML file") -> None:
    """The positional SCENARIO of a command that needs one; the old ``--scenario`` option refused."""
    parser.add_argument("scenario", metavar="SCENARIO", help=help)
    add_renamed(parser, "--scenario", f"positional: {parser.prog} SCENARIO")


def check_scenario_argument(text: str, command: str) -> None:
    """Refuse a checkpoint given where the scenario goes (the old ``COMMAND CHECKPOINT --scenario S`` order): a
    ``.pt`` file or a folder."""
    from pathlib import Path

    if text.endswith(".pt") or Path(text).is_dir():
        raise InputError(f"argument SCENARIO = {text!r} is a checkpoint or run folder, not a scenario file: the "
                         f"checkpoint is now an option ({command} SCENARIO --checkpoint PATH)")


def add_checkpoint_option(parser: argparse.ArgumentParser, help: str, *, required: bool = False,
                          repeatable: bool = False, metavar: str = "PATH") -> None:
    """``--checkpoint PATH``, the one spelling of a policy checkpoint (repeatable where a command plays several);
    the old ``--policy`` refused."""
    parser.add_argument("--checkpoint", required=required, metavar=metavar, help=help,
                        **({"action": "append", "default": []} if repeatable else {}))
    add_renamed(parser, "--policy", "--checkpoint")


def add_trials_option(parser: argparse.ArgumentParser, help: str = "episodes per object", *,
                      default: int | None = None, lo: int = 1, hi: int | None = None) -> None:
    """``--trials N``, the one spelling of an episode count, within ``[lo, hi]`` (``hi`` default: the machine
    limit ``MAX_TRIALS``); the old ``--episodes`` refused."""
    from hybrid_transport.machine_limits import MAX_TRIALS

    parser.add_argument("--trials", type=int_in(lo, MAX_TRIALS if hi is None else hi), default=default,
                        metavar="N", help=help)
    add_renamed(parser, "--episodes", "--trials")


def add_num_envs_option(parser: argparse.ArgumentParser, help: str = "parallel environments", *,
                        default: int | None = None, unit: str = " environments on this machine") -> None:
    """``--num-envs N``, the one spelling of a count of parallel environments, up to this machine's
    :func:`~hybrid_transport.machine_limits.max_envs`; the old ``--envs`` and ``--batch`` refused."""
    from hybrid_transport.machine_limits import max_envs

    parser.add_argument("--num-envs", type=int_in(1, max_envs(), unit), default=default, metavar="N", help=help)
    add_renamed(parser, "--envs", "--num-envs")
    add_renamed(parser, "--batch", "--num-envs")


def add_out_option(parser: argparse.ArgumentParser, help: str) -> None:
    """``--out DIR``: the folder the command writes its results into (an empty value is refused)."""
    parser.add_argument("--out", metavar="DIR", help=help)


def add_json_option(parser: argparse.ArgumentParser, help: str = "print the result as one JSON object") -> None:
    """``--json``: the command's result as one JSON object on stdout."""
    parser.add_argument("--json", action="store_true", help=help)


def add_no_progress_option(parser: argparse.ArgumentParser) -> None:
    """``--no-progress``: no progress bars."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def output_dir_or_fresh(out: str | None, command: str, name: str = "") -> str:
    """``--out`` as given, or a fresh folder ``runs/COMMAND[-NAME]`` (``-2``, ``-3``, ... appended while that
    name holds anything), so that a default never writes over earlier results nor into a committed folder."""
    from pathlib import Path

    if out is not None:
        return out
    stem = Path(RUNS_DIR) / (f"{command}-{name}" if name else command)
    candidate, k = stem, 1
    while candidate.exists() and (not candidate.is_dir() or any(candidate.iterdir())):
        k += 1
        candidate = stem.with_name(f"{stem.name}-{k}")
    return str(candidate)
