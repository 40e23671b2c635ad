"""``demo``: the README's main job (design report of both rigs, for now)."""

from __future__ import annotations

from typing import Sequence

from ..params import SYSTEMS, load_system
from ..report import design_report, format_report
from .common import run_tool


def main(argv: Sequence[str] | None = None) -> int:
    def body() -> int:
        for system in SYSTEMS:
            print(format_report(design_report(load_system(system))))
            print()
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
