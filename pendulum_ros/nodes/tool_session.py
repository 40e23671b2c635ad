"""What the graph tools (``trigger``-like command lines: ``param``, ``topic``) share: a parser whose
errors are one line, and a short-lived hidden node in a fresh rclpy Context that is always shut down.

rclpy is imported only inside :func:`tool_node`, so ``--help`` and a usage error never load ROS.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from typing import Any, Iterator, NoReturn


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser (and its subcommands) whose errors are one line on stderr, exit 2."""

    def error(self, message: str) -> NoReturn:
        text = " ".join(message.split())
        head, sep, rest = text.partition(": ")
        if head.startswith("argument --") and sep and rest.startswith(head.removeprefix("argument ").split("/")[-1]):
            text = rest  # "argument --x: --x must be ..." -> "--x must be ..."
        print(f"{self.prog}: error: {text}", file=sys.stderr)
        raise SystemExit(2)


def parse(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace | int:
    """``argv`` parsed; the exit code instead when argparse exits (2 on an error, 0 after --help)."""
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def absolute_name(name: str, namespace: str) -> str:
    """``name`` as the graph names it: absolute as given, or relative to ``namespace``."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}" if namespace.strip("/") else f"/{name}"


@contextlib.contextmanager
def tool_node(role: str, namespace: str) -> Iterator[tuple[Any, Any]]:
    """(node, executor) of a hidden node ``_pendulum_ros_ROLE_PID`` in a Context of its own (so
    several tools can run, one after the other, in one process); destroyed and shut down on exit."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    ctx = Context()
    rclpy.init(context=ctx, args=None)
    node = executor = None
    try:
        node = rclpy.create_node(
            f"_pendulum_ros_{role}_{os.getpid()}",
            namespace=namespace,
            context=ctx,
            enable_rosout=False,
            start_parameter_services=False,
        )
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        yield node, executor
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        ctx.try_shutdown()


def spin_until(executor: Any, done, timeout: float) -> bool:
    """Spin ``executor`` until ``done()`` or ``timeout`` seconds; whether ``done()`` came true."""
    end = time.monotonic() + timeout
    while not done():
        left = end - time.monotonic()
        if left <= 0:
            return False
        executor.spin_once(timeout_sec=min(0.05, left))
    return True


def call_service(node: Any, executor: Any, srv_type: Any, service: str, request: Any, timeout: float):
    """The response of ``service`` to ``request``, or the one-line reason there is none (a str):
    no such service, or no answer, within ``timeout`` seconds in all."""
    end = time.monotonic() + timeout
    client = node.create_client(srv_type, service)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            return f"no service {service} within {timeout:g} s"
        fut = client.call_async(request)
        if not spin_until(executor, fut.done, max(0.0, end - time.monotonic())):
            return f"{service} did not answer within {timeout:g} s"
        return fut.result()
    finally:
        node.destroy_client(client)


def run_guarded(prog: str, body) -> int:
    """``body()``; a bad node, topic or namespace name (rclpy's name validation) is one line, exit 2;
    a reader that closed the pipe (``topic echo X | head``) ends the tool quietly, exit 0."""
    from rclpy.exceptions import NameValidationException

    try:
        return body()
    except NameValidationException as exc:
        print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 0
