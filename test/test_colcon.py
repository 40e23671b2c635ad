"""colcon (the PyPI colcon) builds the package into the layout ``ros2 run`` looks up."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

from pendulum_ros.__main__ import EXECUTABLES

COLCON = Path(sys.executable).with_name("colcon")


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> Path:
    if not COLCON.exists():
        pytest.fail(f"colcon is not installed next to {sys.executable}; run scripts/setup.sh")
    base = tmp_path_factory.mktemp("colcon")
    src = base / "src" / "pendulum_ros"
    shutil.copytree(
        REPO,
        src,
        ignore=shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "*.egg-info", "__pycache__"),
    )
    out = subprocess.run(
        [
            str(COLCON),
            "--log-base",
            str(base / "log"),
            "build",
            "--base-paths",
            str(base / "src"),
            "--build-base",
            str(base / "build"),
            "--install-base",
            str(base / "install"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=base,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    return base / "install"


def _env(install: Path) -> dict[str, str]:
    prefix = install / "pendulum_ros"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(prefix)
    env["PYTHONPATH"] = str(site)
    return env


def test_ament_index_resolves_and_every_executable_is_where_ros2_run_looks(install) -> None:
    code = "from ament_index_python.packages import get_package_prefix as g; print(g('pendulum_ros'))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=_env(install))
    assert out.returncode == 0, out.stderr
    prefix = Path(out.stdout.strip())
    assert prefix == install / "pendulum_ros"
    for name in EXECUTABLES:
        exe = prefix / "lib" / "pendulum_ros" / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    assert (prefix / "share" / "pendulum_ros" / "config" / "rotary.yaml").is_file()
    assert (prefix / "share" / "pendulum_ros" / "package.xml").is_file()


def test_installed_executable_runs_from_the_install_tree(install, tmp_path) -> None:
    exe = install / "pendulum_ros" / "lib" / "pendulum_ros" / "design"
    out = subprocess.run(
        [sys.executable, str(exe), "--system", "rotary", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        env=_env(install),
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    # it found its config through the ament index, not the source tree
    assert rep["source"].startswith(str(install / "pendulum_ros" / "share" / "pendulum_ros" / "config"))
