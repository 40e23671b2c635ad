"""``recover``: rebuild a bag whose recorder was killed (an MCAP file without its summary).

Reads every complete chunk of the MCAP file in order (the recorder closes and
flushes one every ``flush_period``, 1 s by default) and writes them as a new,
valid bag next to it (``BAG_recovered`` or ``--out``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from ..analysis.bag import BagError, new_writer
from .common import parse, run_tool


def recover(bag: Path, out: Path) -> tuple[int, float, float]:
    from mcap.reader import NonSeekingReader
    from rosbags.typesys import Stores, get_typestore

    files = sorted(bag.glob("*.mcap")) if bag.is_dir() else [bag]
    if not files:
        raise BagError(f"{bag}: no .mcap file to recover")
    ts = get_typestore(Stores.ROS2_KILTED)
    writer = new_writer(out, "mcap")
    conns: dict[tuple[str, str], object] = {}
    count, first, last = 0, None, None
    with writer as w:
        for f in files:
            with open(f, "rb") as fh:
                try:
                    for schema, channel, message in NonSeekingReader(fh).iter_messages(log_time_order=False):
                        key = (channel.topic, schema.name if schema else "")
                        if key not in conns:
                            conns[key] = w.add_connection(channel.topic, key[1], typestore=ts)
                        w.write(conns[key], message.log_time, message.data)
                        count += 1
                        first = message.log_time if first is None else min(first, message.log_time)
                        last = message.log_time if last is None else max(last, message.log_time)
                except Exception:  # noqa: BLE001 - the file ends mid-record: keep what was complete
                    pass
    if count == 0:
        raise BagError(f"{bag}: no complete chunk found; nothing could be recovered")
    return count, (first or 0) * 1e-9, (last or 0) * 1e-9


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pendulum_ros recover", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="the bag folder (or .mcap file) of a killed recording")
    p.add_argument("--out", default=None, help="bag folder to write (default: BAG_recovered)")
    args = parse(p, argv)

    def body() -> int:
        bag = Path(args.bag)
        out = Path(args.out) if args.out else bag.with_name(bag.name + "_recovered")
        try:
            n, t0, t1 = recover(bag, out)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"recovered {n} messages ({t0:.3f} s to {t1:.3f} s) into {out}")
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
