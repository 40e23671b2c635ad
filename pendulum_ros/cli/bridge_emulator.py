"""``bridge_emulator``: an emulated serial bridge (the nonlinear model behind a pseudo-terminal).

    python -m pendulum_ros bridge_emulator --system rotary --link /tmp/ttyRIG

The driver reaches it with ``-p backend:=serial -p device:=/tmp/ttyRIG``
(core: :class:`pendulum_ros.rig_io.bridge_emulator.BridgeEmulator`).
"""

from __future__ import annotations

import argparse
import signal
import threading
from typing import Sequence

from ..rig_io.bridge_emulator import BridgeEmulator
from .common import add_rig_arguments, load_from_args, parse, run_tool


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="pendulum_ros bridge_emulator", description=__doc__.split("\n")[0].split(": ", 1)[1]
    )
    add_rig_arguments(parser)
    parser.add_argument("--link", required=True, help="symlink path the driver opens, e.g. /tmp/ttyRIG")
    parser.add_argument("--initial-angle", type=float, default=0.0, help="initial pendulum angle [rad]")
    parser.add_argument(
        "--watchdog",
        type=float,
        default=0.1,
        help="u = 0 after this many seconds without a new command; a session silent as long may be replaced",
    )
    parser.add_argument("--noise", action="store_true", help="add the YAML's encoder noise")
    parser.add_argument("--seed", type=int, default=0, help="noise seed")
    args = parse(parser, argv)

    def body() -> int:
        rig = load_from_args(args)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        bridge = BridgeEmulator(
            rig, args.link, initial_angle=args.initial_angle, noise=args.noise, seed=args.seed, watchdog=args.watchdog
        )
        with bridge:
            print(f"bridge_emulator: {rig.system} rig on {bridge.link} -> {bridge.device}", flush=True)
            stop.wait()
        moved = "never u != 0" if bridge.first_move is None else f"first u != 0 at monotonic {bridge.first_move:.6f} s"
        print(
            f"bridge_emulator: {bridge.commands} commands, {bridge.watchdog_trips} watchdog trips, "
            f"{bridge.foreign_frames} foreign frames ignored; {moved}",
            flush=True,
        )
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
