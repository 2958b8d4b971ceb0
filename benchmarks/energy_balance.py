"""Energy balance of the Cam-Clay soil sample against the source coupling and the filter.

For each variant prints (kinetic + strain + dissipation) / external work at
0.1 s, the balance with the numerical channels counted
(``Simulation.balance``), the share of the external work removed by the
filter, the rest
("other": the scheme's own dissipation and the boundary imposition), and
the energy fraction of the part of the solution the virtual particles do
not see, |(I - P) u|^2 / |u|^2 (the checkerboard family), and the
spurious-mode energy (tsph_core.energy.spurious) over the strain energy.  Writes
benchmarks/results/energy_balance.{json,txt}.

    python benchmarks/energy_balance.py [--quick]

``--quick`` runs only the half-sample variants at 21 x 41.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import tsph_core as tsph

ROOT = Path(__file__).parents[1]
#: (label, example, numerics overrides, time overrides, geometry overrides)
VARIANTS = [
    ("default: taylor, filter 0.1 (eps 0.05)", "half", {}, {}, {}),
    ("taylor, filter 0.05 (eps 0.025)", "half", {"filter_strength": 0.05}, {}, {}),
    ("taylor, filter 0.2 (eps 0.1)", "half", {"filter_strength": 0.2}, {}, {}),
    ("taylor, filter 0.6 (eps 0.3)", "half", {"filter_strength": 0.6}, {}, {}),
    ("taylor, no filter", "half", {"filter_strength": 0.0}, {}, {}),
    ("split, filter 0.1", "half", {"source_coupling": "split"}, {}, {}),
    ("split, filter 0.6", "half", {"source_coupling": "split", "filter_strength": 0.6}, {}, {}),
    ("default, cfl 0.2", "half", {}, {"cfl": 0.2}, {}),
    ("default, cfl 0.9", "half", {}, {"cfl": 0.9}, {}),
    ("default, full sample 41 x 81", "full", {}, {}, {}),
    ("split, full sample 41 x 81", "full", {"source_coupling": "split"}, {}, {}),
    ("default, half sample 41 x 81", "half", {}, {}, {"nx": 41, "ny": 81}),
]


def run(example, numerics, time_, geometry):
    data = tsph.load_case(ROOT / "examples" / f"soil_{example}.toml").model_dump(by_alias=True)
    data["numerics"].update(numerics)
    data["time"].update(time_)
    data["geometry"].update(geometry)
    sim = tsph.Simulation(tsph.Case.model_validate(data))
    sc, rho, compliance, vol = sim.scene, sim.density, sim.compliance, sim.real.volume

    def energy(u):
        return 0.5 * rho * np.sum(vol * np.sum(u[:, :2] ** 2, 1)) + 0.5 * np.sum(
            vol * np.einsum("ik,kl,il->i", u[:, 2:], compliance, u[:, 2:]))

    t0 = time.perf_counter()
    sim.advance()
    wall = time.perf_counter() - t0
    e = sim.energy()
    w = e["external_work"]
    u = np.concatenate([sim.real.velocity, sim.real.stress], 1)
    d = u - sc.vr.interpolate(sc.rv.interpolate(u))
    balance = (e["kinetic"] + e["strain"] + sim.vp_dissipation) / w
    # the filter's share as both backends record it (history/filter_dissipation;
    # benchmarks/energy_audit.py checks it against an independent measurement)
    filtered = sim.filter_dissipation / w
    return {"source_coupling": sim.source_coupling, "balance": balance,
            "counted_balance": sim.balance(), "filter_loss": filtered,
            "other_loss": 1 - balance - filtered,
            "dissipation_share": sim.vp_dissipation / w, "external_work": w,
            "max_ebar_vp": float(sim.real.state[:, -1].max()),
            "unseen_energy_fraction": energy(d) / energy(u),
            "spurious_to_strain": sim.spurious_energy() / e["strain"], "wall_s": wall}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    rows = []
    lines = [f"{'variant':<40} {'balance':>8} {'counted':>8} {'filter':>7} {'other':>7} "
             f"{'D/W':>6} {'|(I-P)u|^2':>11} {'spur./U':>8} {'wall [s]':>8}"]
    print(lines[0])
    for name, example, numerics, time_, geometry in VARIANTS:
        if a.quick and (example != "half" or geometry):
            continue
        r = run(example, numerics, time_, geometry)
        rows.append({"variant": name, "example": example, "numerics": numerics, "time": time_,
                     "geometry": geometry, **r})
        lines.append(f"{name:<40} {r['balance']:>8.3f} {r['counted_balance']:>8.3f} "
                     f"{r['filter_loss']:>7.3f} {r['other_loss']:>7.3f} "
                     f"{r['dissipation_share']:>6.3f} {r['unseen_energy_fraction']:>11.2e} "
                     f"{r['spurious_to_strain']:>8.2g} {r['wall_s']:>8.1f}")
        print(lines[-1], flush=True)
    out = ROOT / "benchmarks" / "results"
    (out / "energy_balance.json").write_text(json.dumps(rows, indent=1))
    if not a.quick:
        (out / "energy_balance.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
