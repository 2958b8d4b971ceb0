"""Energy balance of the Cam-Clay half sample pulled in tension against
pushed, split against taylor coupling ([stress] acceptance 3).

The half soil sample of examples/soil_half.toml with its top pulled up
(v_y = +1 m/s, a ramp in 0.05 s to 0.1 s, and a 10 m/s step to 0.02 s) or
pushed down (the same with v_y < 0), at 11 x 21 and 21 x 41.  For each
case and each ``[numerics] source_coupling`` (compiled backend, one
thread), side by side in this process: (kinetic + strain + dissipated) /
external work, its parts, the smallest pc, the largest ebar_vp and the wall
time of the run (each case is stepped once before timing, so compilation
is not timed).  docs/stability.md discusses the results.

    python benchmarks/tension_balance.py [--quick]

``--quick``: 11 x 21 only.  Writes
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


def run(n, end, velocity, t0, coupling):
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    case.geometry.nx, case.geometry.ny = n
    case.time.end = end
    (top,) = [b for b in case.boundary if b.side == "top"]
    top.velocity["y"] = RampLoad(kind="ramp", value=velocity, t0=t0)
    case.numerics.source_coupling = coupling
    case.numerics.threads = 1
    load = "ramp" if t0 > 1e-6 else "step"
    tsph.Simulation(case).step(1)  # compile / load every kernel first
    sim = tsph.Simulation(case)
    start = time.perf_counter()
    outcome = "completed"
    try:
        sim.advance()
    except tsph.NumericalFailure as exc:
        outcome = str(exc)
    wall = time.perf_counter() - start
    e = sim.energy()
    return {"nx": n[0], "ny": n[1], "end": end, "velocity": velocity, "coupling": coupling,
            "load": load, "time_reached": sim.time,
            "outcome": outcome, "wall_s": wall, "kinetic": e["kinetic"], "strain": e["strain"],
            "vp_dissipation": sim.vp_dissipation, "external_work": e["external_work"],
            "balance": sim.balance(), "min_pc": float(sim.real.state[:, 0].min()),
            "max_ebar_vp": float(sim.real.state[:, 1].max())}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    lattices = [(11, 21)] if a.quick else [(11, 21), (21, 41)]
    loads = [(0.1, 1.0, 0.05), (0.02, 10.0, 1e-9)]  # (end, |v|, ramp time; 1e-9 s: a step)
    rows, lines = [], []
    head = (f"{'lattice':>8} {'load':>10} {'coupling':>8} {'balance':>8} {'K':>8} {'U':>8} "
            f"{'D':>8} {'W':>8} {'min pc':>8} {'ebar_max':>8} {'wall [s]':>8} {'pull/push':>9}")
    print(head)
    lines.append(head)
    for n in lattices:
        for end, v, t0 in loads:
            for coupling in ("split", "taylor"):
                wall = {}
                for sign in (1.0, -1.0):
                    r = run(n, end, sign * v, t0, coupling)
                    rows.append(r)
                    wall[sign] = r["wall_s"]
                    ratio = f"{wall[1.0] / wall[-1.0]:>9.2f}" if sign < 0 else " " * 9
                    name = f"{'pull' if sign > 0 else 'push'} {r['load']}"
                    line = (f"{n[0]:>3} x {n[1]:<3} {name:>10} {coupling:>8} {r['balance']:>8.4f} "
                            f"{r['kinetic']:>8.4g} {r['strain']:>8.4g} {r['vp_dissipation']:>8.4g} "
                            f"{r['external_work']:>8.4g} {r['min_pc']:>8.3g} "
                            f"{r['max_ebar_vp']:>8.3g} {r['wall_s']:>8.2f} {ratio}"
                            + ("" if r["outcome"] == "completed" else f"  {r['outcome'][:90]}"))
                    print(line, flush=True)
                    lines.append(line)
    if not a.quick:
        OUT.mkdir(exist_ok=True)
        (OUT / "tension_balance.json").write_text(json.dumps(rows, indent=1))
        (OUT / "tension_balance.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
