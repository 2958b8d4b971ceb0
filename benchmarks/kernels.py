"""Cost of each phase of the fused elastic step, per particle, and the
cost of subnormal numbers (docs/benchmarks.md).

On the elastic rectangle of benchmarks/throughput.py (plane stress, free
sides) at 41 x 81, 101 x 201 and 301 x 601 real particles, with random
fields (no zeros, no subnormals), one and two threads, in this process
after a warm-up: ``half_step`` (step 1), ``gradients`` (the step-2
gradients with the closure), ``roundtrip`` (one N_vr N_rv round trip; the
filter takes two), the whole ``elastic_step``, and the spurious-energy
diagnostic (``fused.spurious``) in microseconds per call.

Then ``half_step`` alone on the same fields with 3 % of the values
replaced by subnormals (5e-320), against the same fields with those set to
zero: what a wave front's numerical tail cost before the step flushed
values below ``fused.FLUSH_BELOW``.

    python benchmarks/kernels.py

Writes benchmarks/results/kernels.{json,txt}.  About 1 min.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numba
import numpy as np

import tsph_core as tsph
from tsph_core import fused

sys.path.insert(0, str(Path(__file__).parent))
from throughput import elastic_rectangle  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def scene(n):
    sim = tsph.Simulation(elastic_rectangle(n))
    rng = np.random.default_rng(1)
    for f in (sim.real.velocity, sim.real.stress, sim.displacement, sim.strain):
        f[:] = rng.random(f.shape)
    return sim


def per_call(f, repeat):
    f()
    t = time.perf_counter()
    for _ in range(repeat):
        f()
    return (time.perf_counter() - t) / repeat


def phases(sim):
    ig, r, dt = sim.integrator, sim.real, sim.dt
    rv_ptr, rv_idx, rv_w, rv_g, vr_ptr, vr_idx, vr_w, vr_g = ig._ops
    u, uh, g2, a, b, d, sv, rate_v, acc = ig._bufs
    f_half = ig._slots_half.values(0.5 * dt)
    f_now, f_rate = ig._predictor_data(0.0, dt)
    rho = 1.0 / ig.density
    return {
        "half_step": lambda: fused.half_step(rv_ptr, rv_idx, rv_w, rv_g, ig.elastic, rho, dt,
                                             r.velocity, r.stress, uh, sv, rate_v),
        "predict": lambda: fused.predict(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_g,
                                         *ig._predictor, *ig._closure, f_now, *ig._impose, f_rate,
                                         rho, dt, r.velocity, sv, acc, uh),
        "gradients": lambda: fused.gradients(vr_ptr, vr_idx, vr_g, *ig._closure, f_half, uh, g2),
        "roundtrip": lambda: fused._roundtrip(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_w, u, a, b),
        # the step itself flushes nothing here: the random fields are all normal
        "elastic_step": lambda: ig._elastic(0.0, dt, r.velocity, r.stress, sim.displacement,
                                            sim.strain),
        "spurious": lambda: sim.spurious_energy(),
    }


def main():
    rows, lines = [], []
    head = (f"{'real':>8} {'threads':>7} " + " ".join(f"{k:>13}" for k in
            ("half_step", "predict", "gradients", "roundtrip", "elastic_step")) + "   [ns/particle]"
            + f"  {'spurious [us]':>13}")
    print(head)
    lines.append(head)
    for n in (41, 101, 301):
        sim = scene(n)
        nr = sim.real.n
        repeat = max(10, 400_000 // nr)
        for threads in (1, 2):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            cost = {k: per_call(f, repeat) for k, f in phases(sim).items()}
            rows.append({"real": nr, "threads": threads, **{k: v for k, v in cost.items()}})
            line = (f"{nr:>8} {threads:>7} " + " ".join(
                f"{cost[k] / nr * 1e9:>13.1f}" for k in
                ("half_step", "predict", "gradients", "roundtrip", "elastic_step"))
                + f"{'':>18}{cost['spurious'] * 1e6:>13.1f}")
            print(line, flush=True)
            lines.append(line)
    # subnormals: half_step on fields with 3 % subnormal values, against zeros there
    numba.set_num_threads(1)
    sim = scene(301)
    r = sim.real
    rng = np.random.default_rng(2)
    mask_v = rng.random(r.velocity.shape) < 0.03
    mask_s = rng.random(r.stress.shape) < 0.03
    half = phases(sim)["half_step"]
    r.velocity[mask_v], r.stress[mask_s] = 5e-320, 5e-320
    sub = per_call(half, 20)
    r.velocity[mask_v], r.stress[mask_s] = 0.0, 0.0
    zero = per_call(half, 20)
    line = (f"half_step, 1 thread, {r.n} real, 3 % of the values subnormal: "
            f"{sub / r.n * 1e9:.1f} ns/particle; the same values zero: {zero / r.n * 1e9:.1f} "
            f"({sub / zero:.2f}x)")
    print(line)
    lines.append(line)
    rows.append({"subnormal_half_step_s": sub, "zero_half_step_s": zero, "real": r.n})
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "kernels.json").write_text(json.dumps(rows, indent=1))
    (OUT / "kernels.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
