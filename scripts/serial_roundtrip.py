#!/usr/bin/env python3
"""Round trip of SerialBackend.sample() against the emulated bridge in its own process.

    .venv/bin/python scripts/serial_roundtrip.py [--samples 2000]

Prints the median, p99 and max per rig, and the backend's counters (msg_docs/serial.md quotes it).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pendulum_ros.params import load_system
from pendulum_ros.rig_io.serial_backend import SerialBackend


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()
    for system in ("linear", "rotary"):
        rig = load_system(system)
        with tempfile.TemporaryDirectory() as tmp:
            link = Path(tmp) / "ttyRIG"
            emu = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "pendulum_ros",
                    "bridge_emulator",
                    "--system",
                    system,
                    "--link",
                    str(link),
                    "--watchdog",
                    "1.0",
                ],
                stdout=subprocess.PIPE,
                text=True,
            )
            try:
                emu.stdout.readline()  # "bridge_emulator: ... on LINK -> /dev/pts/N"
                backend = SerialBackend(rig, str(link))
                backend.initial()
                rtt = np.empty(args.samples)
                for k in range(args.samples):
                    t0 = time.perf_counter()
                    backend.sample(0.1 * np.sin(k * rig.sample_period))
                    rtt[k] = time.perf_counter() - t0
                counters = backend.counters()
                backend.close()
            finally:
                emu.send_signal(signal.SIGTERM)
                try:
                    emu.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    emu.kill()
        ms = np.percentile(rtt, [50, 99, 100]) * 1e3
        print(
            f"{system}: {args.samples} samples, round trip median {ms[0]:.3f} ms, p99 {ms[1]:.3f} ms, "
            f"max {ms[2]:.1f} ms; lost {counters['lost']}, garbled {counters['garbled']}, retries {counters['retries']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
