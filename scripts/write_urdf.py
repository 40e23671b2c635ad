"""Rewrite urdf/<system>.urdf from config/<system>.yaml (test/test_urdf.py checks they are current)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pendulum_ros.plant.geometry import write_urdf  # noqa: E402

if __name__ == "__main__":
    for path in write_urdf(ROOT / "urdf"):
        print(path.relative_to(ROOT))
