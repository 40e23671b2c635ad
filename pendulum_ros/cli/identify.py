"""``identify``: estimate the model coefficients from recorded experiments; write a rig YAML."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import yaml

from ..analysis.bag import read_record
from ..params import ConfigError, default_config, load_rig
from ..plant.identify import NAMES, IdentificationError, identify
from .common import parse, run_tool

DESIGN_KEYS = ("K", "K1", "K2", "b", "omega_n", "delta")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pendulum_ros identify", description=__doc__.splitlines()[0])
    p.add_argument("bags", nargs="+", help="bags of identification experiments (see 'experiment')")
    p.add_argument("--system", required=True, choices=("linear", "rotary"))
    p.add_argument("--config", default=None, help="rig YAML to start from (default: the packaged one)")
    p.add_argument("--out", required=True, help="rig YAML to write")
    args = parse(p, argv)

    def body() -> int:
        base_path = Path(args.config) if args.config else default_config(args.system)
        rig = load_rig(base_path)
        if rig.system != args.system:
            raise ConfigError(f"{base_path}: key 'system': file is for {rig.system!r}, not {args.system!r}")
        out = Path(args.out)
        if out.exists():
            print(f"error: {out}: exists already; refusing to overwrite", file=sys.stderr)
            return 2
        try:
            records = [read_record(b) for b in args.bags]
            res = identify(records, rig)
        except IdentificationError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{'coefficient':12s} {'estimate':>12s} {'std. error':>11s} {'previous':>11s} {'change':>8s}")
        for n in NAMES:
            new, old = getattr(res.model, n), getattr(rig.model, n)
            change = f"{100 * (new / old - 1):+.2f}%" if old else "-"
            print(f"{n:12s} {new:12.6g} {res.stderr[n]:11.2g} {old:11.6g} {change:>8s}")
        print(
            f"fit: NRMSE p {res.nrmse['p']:.2e}, phi {res.nrmse['phi']:.2e} over {res.windows} windows "
            f"of {len(records)} records"
        )
        document = yaml.safe_load(base_path.read_text())
        params = next(iter(document.values()))["ros__parameters"]
        for n in NAMES:
            params["model"][n] = float(f"{getattr(res.model, n):.6g}")
        params["design_model"] = {
            "source": f"identified from {', '.join(Path(b).name for b in args.bags)}",
            **{k: float(f"{getattr(res.model, k):.6g}") for k in DESIGN_KEYS},
        }
        header = (
            f"# Rig parameters identified by 'pendulum_ros identify' from {', '.join(args.bags)}\n"
            f"# (starting from {base_path}); every gain is recomputed from these at start-up.\n"
        )
        out.write_text(header + yaml.safe_dump(document, sort_keys=False))
        load_rig(out)  # the written file must load
        print(f"wrote {out}")
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
