"""Shared argument handling of the command-line tools.

Every number a tool takes goes through :func:`number` (an argparse ``type=``): NaN, infinities
and values outside the option's range are refused before anything runs. :func:`parse` makes
every argparse error one line (``PROG: error: ...``, exit 2) instead of a usage block, and
:func:`run_tool` turns a bad rig file into one line (exit 2) and a numerical failure of the
design (``LinAlgError``, a ``ValueError`` of the maths) into one line (exit 1).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Callable, NoReturn, Sequence

import numpy as np

from ..params import SYSTEMS, ConfigError, RigParams, load_system


def add_rig_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--system", required=True, choices=SYSTEMS, help="which rig")
    parser.add_argument("--config", default=None, help="rig YAML (default: the packaged config/<system>.yaml)")


def load_from_args(args: argparse.Namespace) -> RigParams:
    return load_system(args.system, args.config)


def _bound_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    if low is None and high is None:
        return "a finite number"
    if high is None:
        return f"a finite number {'>' if low_open else '>='} {low:g}"
    if low is None:
        return f"a finite number {'<' if high_open else '<='} {high:g}"
    return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"


def check_number(
    value: float,
    what: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> str:
    """Why ``value`` is not a finite number in the range ("" when it is), worded for ``what``."""
    bad = not math.isfinite(value)
    bad = bad or (low is not None and (value <= low if low_open else value < low))
    bad = bad or (high is not None and (value >= high if high_open else value > high))
    return f"{what} must be {_bound_text(low, high, low_open, high_open)}, got {value!r}" if bad else ""


def parse_number(
    text: str,
    what: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> float:
    """``text`` as a finite number in the range; argparse.ArgumentTypeError naming ``what`` if not."""
    try:
        value: float = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise argparse.ArgumentTypeError(f"{what} must be {kind}, got {text!r}") from None
    reason = check_number(float(value), what, low, high, low_open=low_open, high_open=high_open)
    if reason:
        raise argparse.ArgumentTypeError(reason)
    return value


def number(
    what: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> Callable[[str], float]:
    """An argparse ``type=`` for the option ``what``: a finite number (an integer with
    ``integer``) in [low, high] (``low_open``/``high_open``: the bound itself excluded)."""

    def convert(text: str) -> float:
        return parse_number(text, what, low, high, low_open=low_open, high_open=high_open, integer=integer)

    convert.__name__ = "number"  # argparse names the type in its own messages
    return convert


def fresh_output(path: str | None, what: str = "--out") -> str:
    """Why the output ``path`` cannot be written ("" when it can): checked before a run, so a
    long run is not thrown away at the end."""
    if not path:
        return ""
    out = Path(path)
    if out.exists():
        return f"{what} {path}: exists already; refusing to overwrite"
    parent = out.resolve().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"{what} {path}: {parent} is not a folder"
    return ""


def run_tool(body: Callable[[], int]) -> int:
    """Run a tool body: a ConfigError is one clear line, exit 2; a numerical failure of the
    maths (LinAlgError, ValueError, ZeroDivisionError, OverflowError) one line, exit 1."""
    try:
        return body()
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        print(f"error: numerical failure ({type(exc).__name__}): {text}", file=sys.stderr)
        return 1


def _one_line_error(parser: argparse.ArgumentParser) -> Callable[[str], NoReturn]:
    def error(message: str) -> NoReturn:
        text = " ".join(message.split())
        head, sep, rest = text.partition(": ")
        if head.startswith("argument ") and sep and rest.startswith(head[len("argument ") :].split("/")[-1] + " "):
            text = rest  # "argument --x: --x must be ..." -> "--x must be ..."
        print(f"{parser.prog}: error: {text}", file=sys.stderr)
        raise SystemExit(2)

    return error


def parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse ``argv`` (None: sys.argv); a bad argument is one line on stderr and exit 2."""
    parser.error = _one_line_error(parser)  # type: ignore[method-assign]
    return parser.parse_args(list(argv) if argv is not None else None)
