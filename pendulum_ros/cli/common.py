"""Shared argument handling of the command-line tools."""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from ..params import SYSTEMS, ConfigError, RigParams, load_system


def add_rig_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--system", required=True, choices=SYSTEMS, help="which rig")
    parser.add_argument("--config", default=None, help="rig YAML (default: the packaged config/<system>.yaml)")


def load_from_args(args: argparse.Namespace) -> RigParams:
    return load_system(args.system, args.config)


def run_tool(body: Callable[[], int]) -> int:
    """Run a tool body; a ConfigError (or ValueError from bad input) is one clear line, exit 2."""
    try:
        return body()
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    return parser.parse_args(list(argv) if argv is not None else None)
