"""The serial copies of the elastic phases against the threaded ones on
small scenes (docs/benchmarks.md, "Small scenes"; ``fused.SERIAL_BELOW``).

Each parallel loop of the compiled step costs the threading layer a few
microseconds, even on one thread, and a step runs about a dozen of them.
This script times both copies (``fused.serial_phases()``,
``fused.parallel_phases()``) on the same scene in one process, warm,
interleaved, best of three rounds: linear elastic, fixed sides, cfl 0.9,
random initial velocities (benchmarks/setups.py), on 1D bars of 21 to
1,601 particles and 2D squares of 9 x 9 to 29 x 29, with one and two
threads.  The two copies must give the same velocities to the last bit.

    python benchmarks/small_scenes.py

Writes benchmarks/results/small_scenes.{json,txt}.  About 1 minute.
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
from setups import Report, boundary_set, elastic_case  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
SCENES = [(1, n) for n in (21, 101, 201, 401, 801, 1601)] + [(2, n) for n in (9, 13, 17, 21, 29)]


def per_step(dim, n, phases, steps):
    case = elastic_case(dim, boundary_set("fixed", dim), cfl=0.9, n=n, n_bar=n)
    sim = tsph.Simulation(case)
    sim.integrator.phases = phases
    sim.real.velocity[:] = np.random.default_rng(0).normal(size=sim.real.velocity.shape)
    sim.step(20)
    t = time.perf_counter()
    sim.step(steps)
    entries = sim.scene.rv.indices.size + sim.scene.vr.indices.size
    return (time.perf_counter() - t) / steps, sim.real.velocity.copy(), sim.real.n, entries


def main():
    rows, say = [], Report()

    copies = {"serial": fused.serial_phases(), "threaded": fused.parallel_phases()}
    say(f"{'dim':>3} {'real':>6} {'entries':>7} {'threads':>7} {'threaded [us/step]':>19} "
        f"{'serial [us/step]':>17} {'threaded / serial':>18}")
    for dim, n in SCENES:
        steps = 3000 if n <= 101 else 800
        for threads in (1, 2):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            best, final = {k: np.inf for k in copies}, {}
            for _ in range(3):
                for name, phases in copies.items():
                    t, v, nr, entries = per_step(dim, n, phases, steps)
                    best[name] = min(best[name], t)
                    final[name] = v
            assert np.array_equal(final["serial"], final["threaded"])
            rows.append({"dim": dim, "real": nr, "entries": entries, "threads": threads,
                         "threaded_s": best["threaded"], "serial_s": best["serial"]})
            say(f"{dim:>3} {nr:>6} {entries:>7} {threads:>7} {best['threaded'] * 1e6:>19.1f} "
                f"{best['serial'] * 1e6:>17.1f} {best['threaded'] / best['serial']:>18.2f}")
    say(f"(the same velocities to the last bit in every case; fused.SERIAL_BELOW = "
        f"{fused.SERIAL_BELOW} operator entries)")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "small_scenes.json").write_text(json.dumps(
        {"date": time.strftime("%Y-%m-%d %H:%M"), "rows": rows}, indent=1))
    say.write(OUT / "small_scenes.txt")


if __name__ == "__main__":
    main()
