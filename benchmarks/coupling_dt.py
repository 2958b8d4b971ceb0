"""Time error of the two source couplings on the seed's half sample.

soil_half (examples/soil_half.toml, 21 x 41, gamma = 20) to 0.1 s with
``source_coupling`` "split" (the default) and "taylor", at Courant numbers
0.5 (the default), 0.25, 0.125 and 0.0625, side by side in one process
(compiled backend, one thread).  For each: the external work W, the
dissipation D, (K + U + D) / W, the two bands (inclination, width, peak
ebar_vp) and the wall time.  As dt falls the two couplings must meet,
since they discretise the same equations in time; how far each is from
that limit at the default step is its time error.  The balance in the
limit is the spatial scheme's own (filter and bands), which no coupling
removes.

    python benchmarks/coupling_dt.py

Writes benchmarks/results/coupling_dt.{json,txt}.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import tsph_core as tsph
from tsph_core.bands import find_bands

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
CFLS = (0.5, 0.25, 0.125, 0.0625)


def run(coupling, cfl):
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    case.numerics.source_coupling = coupling
    case.numerics.threads = 1
    case.time.cfl = cfl
    tsph.Simulation(case).step(1)  # compile / load every kernel first
    sim = tsph.Simulation(case)
    t0 = time.perf_counter()
    sim.advance()
    wall = time.perf_counter() - t0
    x, y = sim.real.x.T
    bands = find_bands(x, y, sim.real.state[:, 1])
    return {"coupling": coupling, "cfl": cfl, "steps": sim.n_steps, "wall_s": wall,
            "external_work": sim.energy()["external_work"], "vp_dissipation": sim.vp_dissipation,
            "balance": sim.balance(),
            "bands": [{"inclination_deg": b.inclination_deg, "width_m": b.width_m, "peak": b.peak}
                      for b in bands]}


def main():
    rows, lines = [], []
    head = (f"{'coupling':>8} {'cfl':>7} {'steps':>6} {'W [J/m]':>9} {'D [J/m]':>9} "
            f"{'balance':>8} {'bands: incl. [deg] / width [m] / peak':>40} {'wall [s]':>8}")
    print(head)
    lines.append(head)
    for cfl in CFLS:
        for coupling in ("split", "taylor"):
            r = run(coupling, cfl)
            rows.append(r)
            bands = "  ".join(f"{b['inclination_deg']:.1f}/{b['width_m']:.3f}/{b['peak']:.2f}"
                              for b in r["bands"])
            line = (f"{coupling:>8} {cfl:>7g} {r['steps']:>6} {r['external_work']:>9.1f} "
                    f"{r['vp_dissipation']:>9.1f} {r['balance']:>8.4f} {bands:>40} "
                    f"{r['wall_s']:>8.2f}")
            print(line, flush=True)
            lines.append(line)
    OUT.mkdir(exist_ok=True)
    (OUT / "coupling_dt.json").write_text(json.dumps(rows, indent=1))
    (OUT / "coupling_dt.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
