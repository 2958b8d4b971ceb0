"""Energy balance of the Cam-Clay half sample against the stabilisation settings.

For each variant prints (kinetic + strain + dissipation) / external work at
0.1 s, the share of the external work removed by the filter, the rest
("other": the scheme's own dissipation), and the energy fraction of the
part of the solution the virtual particles do not see, |(I - P) u|^2 / |u|^2
(the checkerboard family).  Writes benchmarks/results/energy_balance.json.

    python benchmarks/energy_balance.py
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

import tsph_core as tsph
from tsph_core import integrator

ROOT = Path(__file__).parents[1]
VARIANTS = [
    ("default: fourth order, eps 0.3", 0.3, 4),
    ("fourth order, eps 0.1", 0.1, 4),
    ("no filter", 0.0, 4),
    ("sixth order, eps 0.3", 0.3, 6),
]


def run(eps, order):
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    case.numerics.filter_strength = eps
    sim = tsph.Simulation(case)
    sim.integrator.numerics.filter_order = order
    sc, rho, compliance, vol = sim.scene, sim.density, sim.compliance, sim.real.volume

    def energy(u):
        return 0.5 * rho * np.sum(vol * np.sum(u[:, :2] ** 2, 1)) + 0.5 * np.sum(
            vol * np.einsum("ik,kl,il->i", u[:, 2:], compliance, u[:, 2:]))

    removed = [0.0]
    plain = integrator.fourth_order_filter

    def counted(scene, u, strength, order=4):
        c = plain(scene, u, strength, order)
        removed[0] += energy(u) - energy(u - c)
        return c

    integrator.fourth_order_filter = counted
    t0 = time.perf_counter()
    try:
        sim.advance()
    finally:
        integrator.fourth_order_filter = plain
    wall = time.perf_counter() - t0
    e = sim.energy()
    w = e["external_work"]
    u = np.concatenate([sim.real.velocity, sim.real.stress], 1)
    d = u - sc.vr.interpolate(sc.rv.interpolate(u))
    balance = (e["kinetic"] + e["strain"] + sim.vp_dissipation) / w
    return {"balance": balance, "filter_loss": removed[0] / w,
            "other_loss": 1 - balance - removed[0] / w,
            "unseen_energy_fraction": energy(d) / energy(u), "wall_s": wall}


def main():
    rows = []
    print(f"{'variant':<32} {'balance':>8} {'filter':>7} {'other':>7} {'|(I-P)u|^2':>11} {'wall [s]':>8}")
    for name, eps, order in VARIANTS:
        r = run(eps, order)
        rows.append({"variant": name, "filter_strength": eps, "filter_order": order, **r})
        print(f"{name:<32} {r['balance']:>8.3f} {r['filter_loss']:>7.3f} {r['other_loss']:>7.3f} "
              f"{r['unseen_energy_fraction']:>11.2e} {r['wall_s']:>8.1f}", flush=True)
    out = ROOT / "benchmarks" / "results" / "energy_balance.json"
    out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
