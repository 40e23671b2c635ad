"""``python -m pendulum_ros NAME [args]`` mirrors ``ros2 run pendulum_ros NAME [args]``."""

from __future__ import annotations

import faulthandler
import importlib
import signal
import sys

#: executable name -> module with ``main(argv)``; setup.py builds its console scripts from this.
EXECUTABLES: dict[str, str] = {
    "demo": "pendulum_ros.cli.demo",
    "design": "pendulum_ros.cli.design",
    "simulate": "pendulum_ros.cli.simulate",
    "experiment": "pendulum_ros.cli.experiment",
    "identify": "pendulum_ros.cli.identify",
    "plot": "pendulum_ros.cli.plot",
    "animate": "pendulum_ros.cli.animate",
    "recover": "pendulum_ros.cli.recover",
    "supervisor": "pendulum_ros.nodes.graph:run_graph",
    "driver": "pendulum_ros.nodes.driver",
    "estimator": "pendulum_ros.nodes.estimator",
    "lqr_controller": "pendulum_ros.nodes.controllers:main_lqr",
    "dynamic_controller": "pendulum_ros.nodes.controllers:main_dynamic",
    "recorder": "pendulum_ros.nodes.recorder",
    "bridge_emulator": "pendulum_ros.cli.bridge_emulator",
    "trigger": "pendulum_ros.nodes.trigger",
    "visualizer": "pendulum_ros.nodes.visualizer",
    "param": "pendulum_ros.nodes.param_tool",
    "topic": "pendulum_ros.nodes.topic_tool",
    "bench": "pendulum_ros.cli.bench",
}

#: The signal on which every executable prints the Python stack of each of its threads
STACKS_SIGNAL = signal.SIGUSR1


def enable_stack_dumps() -> None:
    """``kill -USR1 PID`` prints every thread's Python stack to the process's stderr (from the
    signal handler, so also while the main thread is blocked in C); the test harness asks for
    it before it kills a process that did not end in time. A crash (SIGSEGV, SIGBUS, SIGFPE,
    SIGABRT, SIGILL: a fault in C code, rclpy's or the middleware's) prints them too, so a
    process that dies of one says where instead of exiting silently. Called by ``python -m
    pendulum_ros`` and by every ROS process (``nodes.common.init_ros``, so the console scripts
    too); a no-op where the process has no real stderr."""
    try:
        faulthandler.enable(file=sys.__stderr__, all_threads=True)
        faulthandler.register(STACKS_SIGNAL, file=sys.__stderr__, all_threads=True)
    except (AttributeError, ValueError, OSError):  # no stderr, or one without a file descriptor
        pass


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: python -m pendulum_ros NAME [args]\n\nexecutables:\n  " + "\n  ".join(sorted(EXECUTABLES)))
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in EXECUTABLES:
        print(f"error: unknown executable {name!r}; known: {', '.join(sorted(EXECUTABLES))}", file=sys.stderr)
        return 2
    enable_stack_dumps()
    module_name, _, func = EXECUTABLES[name].partition(":")
    module = importlib.import_module(module_name)
    sys.argv = [f"pendulum_ros {name}", *rest]
    return int(getattr(module, func or "main")(rest) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
