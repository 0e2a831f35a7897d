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
