"""What handing a model kernel to compiled code costs per call
(docs/benchmarks.md, "Handing the kernel over"; ``pointwise.address``).

A compiled function typed with the kernel as a first-class function
argument, called from Python with the kernel object, has Numba look up the
kernel's entry points through its Python API on every call.  The per-step
loops take the two addresses as an ``int64`` array instead and rebuild the
function value inside compiled code (``pointwise._kernel_at``).  This
script compiles two one-line functions that call the kernel once, one
taking the kernel object and one its address, and times them interleaved,
best of five rounds: their difference is what the hand-off costs.  For
scale, ``pointwise.relax`` on no particles (its parallel launch and its
argument checks), and a whole step of the two viscoplastic examples as
they run now (the taylor coupling calls its source loop twice a step).

    python benchmarks/kernel_handoff.py

Writes benchmarks/results/kernel_handoff.{json,txt}.  About 30 s.
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import time
from pathlib import Path

import numba
import numpy as np

import tsph_core as tsph
from tsph_core import pointwise, registry


@numba.njit(numba.boolean(pointwise.KERNEL_TYPE, numba.float64[::1], numba.float64[::1],
                          numba.float64[::1]))
def _with_object(kernel, prm, sig, q):
    return kernel(prm, sig, q, np.empty(4), np.empty(2), np.empty((6, 6)), False)


@numba.njit(numba.boolean(numba.int64[::1], numba.float64[::1], numba.float64[::1],
                          numba.float64[::1]))
def _with_address(at, prm, sig, q):
    kernel = pointwise._kernel_at(at[0], at[1])
    return kernel(prm, sig, q, np.empty(4), np.empty(2), np.empty((6, 6)), False)

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def per_call(f, calls=2000, rounds=5):
    f()
    best = np.inf
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(calls):
            f()
        best = min(best, (time.perf_counter() - t) / calls)
    return best


def main():
    m = registry.load("perzyna_cam_clay")
    p = m.Parameters(**m.example)
    prm = np.ascontiguousarray(m.pack(p), dtype=float)
    stress, state = np.zeros((0, 3)), np.zeros((0, 2))
    D = np.eye(3)
    stiffs, ids, vol = np.ascontiguousarray(D[None]), np.zeros(0, dtype=np.int64), np.zeros(0)
    work, status = np.zeros(0), np.zeros(0, dtype=np.int64)
    at = pointwise.address(m.kernel)

    sig, q = np.array([-7e5, -7e5, 0.0, 0.0]), np.array([6e5, 0.0])
    assert _with_object(m.kernel, prm, sig, q) and _with_address(at, prm, sig, q)

    rows = {"kernel object [us/call]": 1e6 * per_call(lambda: _with_object(m.kernel, prm, sig, q)),
            "address [us/call]": 1e6 * per_call(lambda: _with_address(at, prm, sig, q)),
            "relax, no particles [us/call]": 1e6 * per_call(
                lambda: pointwise.relax(at, prm, stiffs, ids, D, vol, stress, state, 1e-5, 1e-4,
                                        work, status))}
    lines = [f"{k:<32}{v:>10.1f}" for k, v in rows.items()]
    for case, steps in (("bar_viscoplastic.toml", 1000), ("soil_half.toml", 300)):
        sim = tsph.Simulation(tsph.load_case(ROOT / "examples" / case))
        sim.step(5)
        t = time.perf_counter()
        sim.step(steps)
        us = 1e6 * (time.perf_counter() - t) / steps
        rows[f"{case} [us/step]"] = us
        lines.append(f"{case + ' [us/step]':<32}{us:>10.1f}   ({sim.real.n} real particles, "
                     f"steps 5-{5 + steps})")
    print("\n".join(lines))
    meta = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
                machine=platform.processor() or platform.machine(), cores=os.cpu_count(),
                python=platform.python_version())
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "kernel_handoff.json").write_text(json.dumps(dict(meta=meta, rows=rows), indent=1))
    (OUT / "kernel_handoff.txt").write_text(f"# {meta['date']}, {meta['cores']} cores\n"
                                            + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
