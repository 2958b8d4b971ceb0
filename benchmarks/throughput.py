"""Throughput of the two backends, side by side in one run.

Particle-steps per second of the solver loop (warm: every kernel compiled
and cached before timing) for

* the elastic rectangle (linear elastic, fixed base, loaded top, free
  sides) from 861 to 998,991 real particles, for the compiled backend with
  1 and 2 threads and, up to ``--reference-up-to``, the reference backend.
  Each run is its own process, so that its peak resident memory
  (``ru_maxrss``, set-up included) can be reported per real particle;
* the main job, ``examples/soil_full.toml`` (Perzyna Cam-Clay, 3,321 real
  particles, 1,119 steps to 0.1 s at the default cfl 0.75), compiled (2 threads)
  and reference.

Writes benchmarks/results/throughput.{json,txt}.  The machine is noisy:
compare ratios within one run, not across runs.

    python benchmarks/throughput.py [--sizes 21 41 81 161 321 707] [--steps 200] [--no-soil]
    python benchmarks/throughput.py --soil-only   # the main job, both couplings, both backends
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

import tsph_core as tsph

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def elastic_rectangle(n, backend="compiled", threads=None, control="auto") -> tsph.Case:
    """The elastic rectangle: n x (2n - 1) real particles over 1 m x 2 m,
    linear elastic, fixed base, ramped top velocity, free sides, cfl 0.5;
    ``control``: ``[numerics] hourglass_strain`` (the default "auto" runs the
    control here, since 2026-12-25; "0": the scheme without it)."""
    return tsph.Case(
        geometry={"kind": "rectangle", "width": 1.0, "height": 2.0, "nx": n, "ny": 2 * n - 1},
        material={"model": "linear_elastic", "density": 2000.0, "E": 8e7, "nu": 0.3},
        time={"end": 1.0, "cfl": 0.5},
        boundary=[{"side": "bottom", "velocity": {"x": 0.0, "y": 0.0}},
                  {"side": "top", "velocity": {"x": 0.0, "y": {"kind": "ramp", "value": -1.0,
                                                               "t0": 0.05}}}],
        numerics={"backend": backend, "threads": threads,
                  "hourglass_strain": control if control == "auto" else float(control)},
    )


def elastic_case(n, steps, backend, threads, control="auto"):
    case = elastic_rectangle(n, backend, threads, control)
    t = time.perf_counter()
    sim = tsph.Simulation(case)
    setup = time.perf_counter() - t
    sim.step(2)  # compile / warm caches
    t = time.perf_counter()
    sim.step(steps)
    wall = time.perf_counter() - t
    return sim.real.n * steps / wall, wall, setup


def worker(n, steps, backend, threads, control="auto"):
    """One elastic run in this process: prints rate, wall, set-up and peak memory."""
    rate, wall, setup = elastic_case(n, steps, backend, threads, control)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB
    print(json.dumps(dict(rate=rate, wall=wall, setup=setup, peak_bytes=peak)))


def in_process(n, steps, backend, threads, control="auto"):
    out = subprocess.run([sys.executable, __file__, "--worker", str(n), str(steps), backend,
                          str(threads), control], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def soil(backend, threads, coupling="auto"):
    """The main job's solver loop: (particle-steps/s, wall [s], physical
    balance, counted balance, steps)."""
    case = tsph.load_case(ROOT / "examples" / "soil_full.toml")
    case.numerics.backend = backend
    case.numerics.threads = threads
    case.numerics.source_coupling = coupling
    tsph.Simulation(case).step(2)  # compiled (or loaded from the cache) before timing
    sim = tsph.Simulation(case)
    t = time.perf_counter()
    sim.advance()
    wall = time.perf_counter() - t
    return (sim.real.n * sim.n_steps / wall, wall, sim.physical_balance(), sim.balance(),
            sim.n_steps)


def soil_only(threads):
    """``--soil-only``: the main job on both backends with both couplings,
    side by side in one process (each path compiled before it is timed), to
    benchmarks/results/throughput_soil.{json,txt}."""
    rows, lines = [], []
    head = (f"{'backend':>10} {'coupling':>8} {'threads':>7} {'p-steps/s':>10} {'loop [s]':>9} "
            f"{'physical':>9} {'counted':>8}")
    print(head, flush=True)
    lines.append(head)
    for backend in ("compiled", "reference"):
        for coupling in ("taylor", "split"):
            rate, wall, physical, counted, _ = soil(backend, threads, coupling)
            rows.append(dict(backend=backend, coupling=coupling, threads=threads, rate=rate,
                             wall=wall, physical_balance=physical, balance=counted))
            lines.append(f"{backend:>10} {coupling:>8} {threads:>7} {rate:>10.3g} {wall:>9.2f} "
                         f"{physical:>9.4f} {counted:>8.4f}")
            print(lines[-1], flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "throughput_soil.json").write_text(json.dumps(rows, indent=1))
    (OUT / "throughput_soil.txt").write_text("\n".join(lines) + "\n")


@numba.njit(parallel=True, cache=True)
def _triad(a, b, c, s):
    for i in numba.prange(a.size):
        a[i] = b[i] + s * c[i]


@numba.njit(parallel=True, cache=True)
def _fma(n, x, nthreads):
    """8 independent multiply-add chains per thread: 16 n flops per thread."""
    out = np.zeros(nthreads)
    for t in numba.prange(out.size):
        a0, a1, a2, a3, a4, a5, a6, a7 = x, x + 1, x + 2, x + 3, x + 4, x + 5, x + 6, x + 7
        for _ in range(n):
            a0 = a0 * 0.999999 + 1e-7
            a1 = a1 * 0.999999 + 1e-7
            a2 = a2 * 0.999999 + 1e-7
            a3 = a3 * 0.999999 + 1e-7
            a4 = a4 * 0.999999 + 1e-7
            a5 = a5 * 0.999999 + 1e-7
            a6 = a6 * 0.999999 + 1e-7
            a7 = a7 * 0.999999 + 1e-7
        out[t] = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7
    return out.sum()


def machine(threads):
    """Measured memory bandwidth (a = b + s c over 3 x 160 MB) and multiply-add rate."""
    numba.set_num_threads(threads)
    n = 20_000_000
    a, b, c = np.zeros(n), np.ones(n), np.ones(n)
    _triad(a, b, c, 2.0)
    best = min(_timed(_triad, a, b, c, 2.0) for _ in range(5))
    bandwidth = 3 * 8 * n / best
    _fma(10, 1.0, threads)
    reps = 50_000_000
    best = min(_timed(_fma, reps, 1.0, threads) for _ in range(3))
    return bandwidth, 16 * reps * threads / best


def _timed(f, *a):
    t = time.perf_counter()
    f(*a)
    return time.perf_counter() - t


def cost_per_particle_step(n=161):
    """Flops and bytes of one fused elastic step (tsph_core.fused.elastic_step,
    plane stress, filter on) per real particle, counted from the operators'
    sizes: every CSR entry's weights and index are read once per use, every
    field of a particle is read or written once per loop that touches it
    (gathers from neighbours hit the cache)."""
    from tsph_core import scene as scene_mod

    sc = scene_mod.rectangle(1.0, 2.0, n, 2 * n - 1, 1.0)
    nr, nv = sc.real.n, sc.virtual.n
    e_rv, e_vr = sc.rv.indices.size, sc.vr.indices.size
    nc, dim, idx = 5, 2, sc.rv.indices.itemsize
    # step 1: interpolation + gradient of 5 fields per rv entry; step 2:
    # gradient of 5 fields per vr entry; the filter: two round trips, each an
    # interpolation of 5 fields over rv then vr
    flops = e_rv * nc * (1 + dim) * 2 + e_vr * nc * dim * 2 + 2 * (e_rv + e_vr) * nc * 2
    ops_bytes = (e_rv * (idx + 8 + 8 * dim) + e_vr * (idx + 8 * dim)
                 + 2 * (e_rv + e_vr) * (idx + 8))
    # fields: copy-in (v, s -> u), step 1 writes u_half, step 2 reads u, u_half
    # and writes g2 then u and the strain rate, the filter reads and writes
    # a (virtual) and b, d (real) twice, the end updates v, s, u, strain
    field_bytes = 8 * (nr * (5 + 5) + nv * 5 + nv * 5 + nr * (nc * dim * 2 + 5 * 2 + 3)
                       + 2 * (nv * 5 * 2 + nr * 5 * 3) + nr * (5 + 2 * 2 + 3 * 2 + 3 * 2))
    return flops / nr, (ops_bytes + field_bytes) / nr, dict(real=nr, virtual=nv,
                                                           rv_entries=e_rv, vr_entries=e_vr)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[21, 41, 81, 161, 321, 707])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--reference-up-to", type=int, default=161)
    ap.add_argument("--no-soil", action="store_true")
    ap.add_argument("--soil-only", action="store_true",
                    help="only the main job, both backends and both couplings")
    ap.add_argument("--control", choices=["auto", "0", "both"], default="auto",
                    help="the elastic rectangle's hourglass_strain: the default 'auto' (the "
                         "control on), '0' (the scheme without it), or both side by side; "
                         "other than 'auto' the results go to throughput_control.{json,txt}")
    ap.add_argument("--worker", nargs=5, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        n, steps, backend, threads, control = args.worker
        return worker(int(n), int(steps), backend, int(threads), control)
    if args.soil_only:
        return soil_only(min(2, numba.config.NUMBA_NUM_THREADS))
    cores = numba.config.NUMBA_NUM_THREADS
    rows, lines = [], []
    controls = ["auto", "0"] if args.control == "both" else [args.control]
    head = (f"{'case':<28}{'real':>9}{'backend':>11}{'threads':>8}{'p-steps/s':>12}"
            f"{'wall [s]':>10}{'set-up [s]':>11}{'peak B/real':>12}{'control':>9}")
    lines.append(head)
    print(head, flush=True)
    for n in args.sizes:
        real = n * (2 * n - 1)
        runs = [("compiled", 1), ("compiled", min(2, cores))]
        if n <= args.reference_up_to:
            runs.append(("reference", 1))
        for (backend, threads), control in ((run, c) for run in runs for c in controls):
            steps = args.steps if backend == "compiled" else max(20, args.steps // 5)
            steps = max(10, min(steps, int(4e7 // real)))  # about 10 s of stepping at most
            r = in_process(n, steps, backend, threads, control)
            rows.append(dict(case="elastic rectangle", real=real, backend=backend,
                             threads=threads, steps=steps, hourglass_strain=control, **r))
            lines.append(f"{'elastic rectangle':<28}{real:>9}{backend:>11}{threads:>8}"
                         f"{r['rate']:>12.3g}{r['wall']:>10.2f}{r['setup']:>11.2f}"
                         f"{r['peak_bytes'] / real:>12.0f}{control:>9}")
            print(lines[-1], flush=True)
    if not args.no_soil:
        for backend in ("compiled", "reference"):
            rate, wall, _, balance, steps = soil(backend, min(2, cores))
            rows.append(dict(case="soil_full to 0.1 s", real=3321, backend=backend,
                             threads=min(2, cores), steps=steps, rate=rate, wall=wall,
                             balance=balance))
            lines.append(f"{'soil_full to 0.1 s':<28}{3321:>9}{backend:>11}{min(2, cores):>8}"
                         f"{rate:>12.3g}{wall:>10.2f}   balance {balance:.4f}")
            print(lines[-1], flush=True)
    flops, nbytes, sizes = cost_per_particle_step()
    limit = []
    for threads in (1, min(2, cores)):
        bw, fr = machine(threads)
        best = min(bw / nbytes, fr / flops)
        # the bound is the fused step's, without the hourglass-strain control
        # (its phases add passes): compared with that run where there is one
        bare = "0" if "0" in controls else "auto"
        measured = max((r["rate"] for r in rows if r["case"] == "elastic rectangle"
                        and r["backend"] == "compiled" and r["threads"] == threads
                        and r.get("hourglass_strain") == bare
                        and r["real"] == max(x["real"] for x in rows)), default=float("nan"))
        limit.append(dict(threads=threads, bandwidth=bw, flop_rate=fr, bound=best,
                          measured_largest=measured))
    lines.append(f"\nphysical limit of the fused elastic step: {flops:.0f} flops and "
                 f"{nbytes:.0f} bytes per particle-step ({sizes['rv_entries'] / sizes['virtual']:.1f} "
                 f"rv and {sizes['vr_entries'] / sizes['real']:.1f} vr entries per particle)")
    for x in limit:
        lines.append(f"  {x['threads']} thread(s): bandwidth {x['bandwidth'] / 1e9:.1f} GB/s, "
                     f"multiply-add rate {x['flop_rate'] / 1e9:.1f} Gflop/s -> at most "
                     f"{x['bound']:.3g} particle-steps/s; measured at the largest size "
                     f"{x['measured_largest']:.3g} ({x['measured_largest'] / x['bound']:.0%})")
    print("\n".join(lines[-1 - len(limit):]), flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    meta = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
                machine=platform.processor() or platform.machine(), cores=os.cpu_count(),
                python=platform.python_version(), numba=numba.__version__)
    stem = "throughput" if args.control == "auto" else "throughput_control"
    (OUT / f"{stem}.json").write_text(json.dumps(
        dict(meta=meta, rows=rows, limit=dict(flops=flops, bytes=nbytes, **sizes, runs=limit)),
        indent=1))
    (OUT / f"{stem}.txt").write_text(
        f"# {meta['date']}, {meta['cores']} cores, numba {meta['numba']}\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
