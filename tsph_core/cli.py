"""The ``tsph`` command line.

Exit status: 0 success, 2 invalid input, 3 numerical failure.
"""
from __future__ import annotations

import argparse
import sys
import time as _time
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .case import load_case
from .simulation import Simulation


def _fail(code: int, message: str) -> int:
    print(f"tsph: error: {message}", file=sys.stderr)
    return code


def _load(path: str):
    p = Path(path)
    try:
        return load_case(p), None
    except FileNotFoundError:
        return None, f"{p}: no such file"
    except ValidationError as exc:
        lines = [
            f"{'.'.join(str(x) for x in e['loc']) or '(root)'}: {e['msg']}" for e in exc.errors()
        ]
        return None, f"{p}: invalid case file: " + "; ".join(lines)
    except (ValueError, OSError) as exc:  # tomllib.TOMLDecodeError is a ValueError
        return None, f"{p}: {exc}"


def cmd_run(args) -> int:
    case, err = _load(args.case)
    if err:
        return _fail(2, err)
    try:
        sim = Simulation(case)
    except ValueError as exc:
        return _fail(2, f"{args.case}: {exc}")
    every = max(1, sim.n_steps // 20)
    print(f"{args.case}: {sim.real.n} real, {sim.scene.virtual.n} virtual particles, "
          f"dt = {sim.dt:.4g} s, {sim.n_steps} steps, model {sim.model.name}")
    print(f"{'time [s]':>12} {'kinetic':>12} {'strain':>12} {'ext. work':>12} {'balance':>8}")
    t0 = _time.perf_counter()

    def row(h):
        bal = (h["kinetic"] + h["strain"]) / h["external_work"] if h["external_work"] else np.nan
        print(f"{h['time']:12.5f} {h['kinetic']:12.5g} {h['strain']:12.5g} "
              f"{h['external_work']:12.5g} {bal:8.4f}")

    def monitor(s):
        if not (np.isfinite(s.real.velocity).all() and np.isfinite(s.real.stress).all()):
            raise FloatingPointError(f"non-finite field at step {s.step_count}, t = {s.time:.6g} s")
        if s.step_count % every == 0 or s.step_count == s.n_steps:
            row({"time": s.time, **s.energy()})

    row({"time": sim.time, **sim.energy()})
    try:
        sim.run(callback=monitor)
    except FloatingPointError as exc:
        return _fail(3, str(exc))
    wall = _time.perf_counter() - t0
    print(f"done in {wall:.2f} s ({sim.n_steps * sim.real.n / wall:.3g} particle-steps/s); "
          "energies in J/m (plane stress, per unit thickness)")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tsph", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run a case file and print its energy history")
    p.add_argument("case")
    p.set_defaults(func=cmd_run)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
