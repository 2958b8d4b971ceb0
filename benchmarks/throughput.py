"""Throughput of the two backends, side by side in one run.

Particle-steps per second of the solver loop (warm: every kernel compiled
and cached before timing) for

* the elastic rectangle (linear elastic, fixed base, loaded top, free
  sides) at several sizes, for the compiled backend with 1 and 2 threads
  and for the reference backend;
* the main job, ``examples/soil_full.toml`` (Perzyna Cam-Clay, 3,321 real
  particles, 1,678 steps to 0.1 s), compiled (2 threads) and reference.

Writes benchmarks/results/throughput.{json,txt}.  The machine is noisy:
compare ratios within one run, not across runs.

    python benchmarks/throughput.py [--sizes 21 41 81 161] [--steps 200] [--no-soil]
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time
from pathlib import Path

import numba

import tsph_core as tsph

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def elastic_case(n, steps, backend, threads):
    case = tsph.Case(
        geometry={"kind": "rectangle", "width": 1.0, "height": 2.0, "nx": n, "ny": 2 * n - 1},
        material={"model": "linear_elastic", "density": 2000.0, "E": 8e7, "nu": 0.3},
        time={"end": 1.0, "cfl": 0.5},
        boundary=[{"side": "bottom", "velocity": {"x": 0.0, "y": 0.0}},
                  {"side": "top", "velocity": {"x": 0.0, "y": {"kind": "ramp", "value": -1.0,
                                                               "t0": 0.05}}}],
        numerics={"backend": backend, "threads": threads},
    )
    sim = tsph.Simulation(case)
    sim.step(2)  # compile / warm caches
    t = time.perf_counter()
    sim.step(steps)
    wall = time.perf_counter() - t
    return sim.real.n * steps / wall, wall


def soil(backend, threads):
    case = tsph.load_case(ROOT / "examples" / "soil_full.toml")
    case.numerics.backend = backend
    case.numerics.threads = threads
    sim = tsph.Simulation(case)
    t = time.perf_counter()
    sim.advance()
    wall = time.perf_counter() - t
    e = sim.energy()
    balance = (e["kinetic"] + e["strain"] + sim.vp_dissipation) / e["external_work"]
    return sim.real.n * sim.n_steps / wall, wall, balance


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[21, 41, 81, 161])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--no-soil", action="store_true")
    args = ap.parse_args()
    cores = numba.config.NUMBA_NUM_THREADS
    rows, lines = [], []
    head = f"{'case':<28}{'real':>9}{'backend':>11}{'threads':>8}{'p-steps/s':>12}{'wall [s]':>10}"
    lines.append(head)
    for n in args.sizes:
        for backend, threads in (("compiled", 1), ("compiled", min(2, cores)), ("reference", 1)):
            steps = args.steps if backend == "compiled" else max(20, args.steps // 5)
            rate, wall = elastic_case(n, steps, backend, threads)
            real = n * (2 * n - 1)
            rows.append(dict(case="elastic rectangle", real=real, backend=backend,
                             threads=threads, steps=steps, rate=rate, wall=wall))
            lines.append(f"{'elastic rectangle':<28}{real:>9}{backend:>11}{threads:>8}"
                         f"{rate:>12.3g}{wall:>10.2f}")
    if not args.no_soil:
        for backend in ("compiled", "reference"):
            rate, wall, balance = soil(backend, min(2, cores))
            rows.append(dict(case="soil_full to 0.1 s", real=3321, backend=backend,
                             threads=min(2, cores), steps=1678, rate=rate, wall=wall,
                             balance=balance))
            lines.append(f"{'soil_full to 0.1 s':<28}{3321:>9}{backend:>11}{min(2, cores):>8}"
                         f"{rate:>12.3g}{wall:>10.2f}   balance {balance:.4f}")
    print("\n".join(lines))
    OUT.mkdir(parents=True, exist_ok=True)
    meta = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
                machine=platform.processor() or platform.machine(), cores=os.cpu_count(),
                python=platform.python_version(), numba=numba.__version__)
    (OUT / "throughput.json").write_text(json.dumps(dict(meta=meta, rows=rows), indent=1))
    (OUT / "throughput.txt").write_text(
        f"# {meta['date']}, {meta['cores']} cores, numba {meta['numba']}\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
