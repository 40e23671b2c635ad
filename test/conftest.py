"""Shared fixtures: the packaged rigs and helpers to run the package's executables."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from graph_helpers import MAX_DOMAIN, remove_stale_fastdds_files

from pendulum_ros.params import SYSTEMS, load_system

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session", autouse=True)
def package_profile_in_the_test_process():
    """The test process's own participants (the observers) load the package's Fast DDS profile,
    as every process of the package does (type propagation off: config/fastdds.xml says why).
    Fast DDS reads it once, at the process's first participant (rmw creates it with the first
    node); the variable is set only around that, so the processes the tests start pick their own."""
    from pendulum_ros.nodes.common import PROFILE_VARIABLES
    from pendulum_ros.params import config_dir

    if any(os.environ.get(v) for v in PROFILE_VARIABLES):
        yield  # the user's own profile
        return
    import rclpy
    from rclpy.context import Context

    os.environ[PROFILE_VARIABLES[0]] = str(config_dir() / "fastdds.xml")
    try:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=MAX_DOMAIN + 1)  # outside the tests' domains
        rclpy.create_node("profile_loader", context=ctx).destroy_node()  # the participant, created with the first node
        rclpy.shutdown(context=ctx)
    finally:
        del os.environ[PROFILE_VARIABLES[0]]
    yield


@pytest.fixture(params=SYSTEMS)
def rig(request):
    """Each packaged rig in turn (every contract test runs on both)."""
    return load_system(request.param)


@pytest.fixture
def linear_rig():
    return load_system("linear")


@pytest.fixture
def rotary_rig():
    return load_system("rotary")


def run_module(*args: str, timeout: float = 120.0, cwd: Path | None = None, env: dict | None = None):
    """Run ``python -m pendulum_ros ARGS`` with a hard deadline (subprocess.run kills on timeout)."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "pendulum_ros", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or REPO,
        env=full_env,
    )


# ---------------------------------------------------------------- figures
#: Figures the fault-injection and safety tests measure (reaction times, runs survived,
#: inputs tried, messages lost). Printed at the end of the run, so they can be quoted.
FIGURES: list[str] = []


@pytest.fixture
def figure(request):
    """``figure("text")`` adds a line, prefixed with the test's name, to the end-of-run report."""

    def add(text: str) -> None:
        FIGURES.append(f"{request.node.name}: {text}")

    return add


def pytest_terminal_summary(terminalreporter):
    if FIGURES:
        terminalreporter.section("measured figures")
        for line in FIGURES:
            terminalreporter.write_line(line)


@pytest.fixture(autouse=True, scope="session")
def _plan_cache(tmp_path_factory):
    """The ``optimal`` law's plans (plant/planner.py) go to a cache of this session, not ~/.cache;
    processes the tests start inherit it, so each rig is planned once per session."""
    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg_cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old


def pytest_sessionstart(session) -> None:
    remove_stale_fastdds_files()
