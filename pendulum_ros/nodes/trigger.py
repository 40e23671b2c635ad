"""trigger: call a std_srvs/Trigger service of the graph (``ros2 service call`` for machines without the ros2 CLI).

    python -m pendulum_ros trigger driver/estop        # also driver/reset, driver/home, start, stop, rearm
    python -m pendulum_ros trigger /rig_a/rearm --timeout 5

Prints the service's answer; exit 0 if it succeeded, 1 if it refused, 2 if nobody answered.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pendulum_ros trigger", description=__doc__.splitlines()[0])
    ap.add_argument("service", help="service name, relative (to --namespace) or absolute")
    ap.add_argument("--namespace", default="/", help="namespace for a relative name (default /)")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the service (default 10)")
    args = ap.parse_args(argv)

    import rclpy
    from std_srvs.srv import Trigger

    rclpy.init(args=None)
    node = rclpy.create_node("pendulum_ros_trigger", namespace=args.namespace)
    try:
        client = node.create_client(Trigger, args.service)
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(f"error: no service {args.service} within {args.timeout:g} s", file=sys.stderr)
            return 2
        fut = client.call_async(Trigger.Request())
        end = time.monotonic() + args.timeout
        while not fut.done() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        if not fut.done():
            print(f"error: {args.service} did not answer within {args.timeout:g} s", file=sys.stderr)
            return 2
        res = fut.result()
        print(f"{'ok' if res.success else 'refused'}: {res.message}")
        return 0 if res.success else 1
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
