"""Energy balance of the Cam-Clay half sample pulled in tension, split against
taylor coupling, under refinement.

The half soil sample of examples/soil_half.toml with its top pulled up
(v_y a ramp to +1 m/s in 0.05 s) instead of pushed, at 11 x 21, 21 x 41 and
41 x 81, to 0.01 and 0.02 s, and pushed at 21 x 41 for scale.  For each
case and each ``[numerics] source_coupling`` (compiled backend, one
thread), side by side in this process: (kinetic + strain + dissipated) /
external work, its parts, the largest ebar_vp and the wall time of the run
(each case is stepped once before timing, so compilation is not timed).
The tension cut-off of the model makes the source 1e3 times stiffer than
beside it (docs/numerics.md); docs/stability.md discusses the results.

    python benchmarks/tension_balance.py [--quick]

``--quick``: 11 x 21 to 0.01 s only.  Writes
benchmarks/results/tension_balance.{json,txt}.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import tsph_core as tsph
from tsph_core.loads import RampLoad

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def run(n, end, velocity, coupling):
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    case.geometry.nx, case.geometry.ny = n
    case.time.end = end
    (top,) = [b for b in case.boundary if b.side == "top"]
    top.velocity["y"] = RampLoad(kind="ramp", value=velocity, t0=0.05)
    case.numerics.source_coupling = coupling
    case.numerics.threads = 1
    tsph.Simulation(case).step(1)  # compile / load every kernel first
    sim = tsph.Simulation(case)
    t0 = time.perf_counter()
    outcome = "completed"
    try:
        sim.advance()
    except tsph.NumericalFailure as exc:
        outcome = str(exc)
    wall = time.perf_counter() - t0
    e = sim.energy()
    return {"nx": n[0], "ny": n[1], "end": end, "velocity": velocity, "coupling": coupling,
            "outcome": outcome, "wall_s": wall, "kinetic": e["kinetic"], "strain": e["strain"],
            "vp_dissipation": sim.vp_dissipation, "external_work": e["external_work"],
            "balance": (e["kinetic"] + e["strain"] + sim.vp_dissipation) / e["external_work"],
            "max_ebar_vp": float(sim.real.state[:, 1].max())}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    cases = [((11, 21), 0.01, 1.0)] if a.quick else [
        ((11, 21), 0.01, 1.0), ((21, 41), 0.01, 1.0), ((41, 81), 0.01, 1.0),
        ((11, 21), 0.02, 1.0), ((21, 41), 0.02, 1.0), ((41, 81), 0.02, 1.0),
        ((21, 41), 0.02, -1.0)]
    rows, lines = [], []
    head = (f"{'lattice':>8} {'end [s]':>7} {'load':>6} {'coupling':>8} {'balance':>8} "
            f"{'K':>8} {'U':>8} {'D':>8} {'W':>8} {'ebar_max':>9} {'wall [s]':>8}")
    print(head)
    lines.append(head)
    for n, end, v in cases:
        for coupling in ("split", "taylor"):
            r = run(n, end, v, coupling)
            rows.append(r)
            line = (f"{n[0]:>3} x {n[1]:<3} {end:>7g} {'pull' if v > 0 else 'push':>6} "
                    f"{coupling:>8} {r['balance']:>8.4f} {r['kinetic']:>8.3g} {r['strain']:>8.3g} "
                    f"{r['vp_dissipation']:>8.3g} {r['external_work']:>8.3g} "
                    f"{r['max_ebar_vp']:>9.3g} {r['wall_s']:>8.2f}"
                    + ("" if r["outcome"] == "completed" else f"  {r['outcome']}"))
            print(line, flush=True)
            lines.append(line)
    if not a.quick:
        OUT.mkdir(exist_ok=True)
        (OUT / "tension_balance.json").write_text(json.dumps(rows, indent=1))
        (OUT / "tension_balance.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
