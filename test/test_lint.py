"""The linter, run like ros2 packages run flake8: ``ruff check`` and ``ruff format --check``
with the repository's ruff.toml (pinned ruff from requirements.lock)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args, "--no-cache", "."], cwd=REPO, capture_output=True, text=True, timeout=120
    )


def test_ruff_check_passes() -> None:
    out = _ruff("check")
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_format_is_applied() -> None:
    out = _ruff("format", "--check")
    assert out.returncode == 0, out.stdout + out.stderr
