"""Where the spurious-mode energy of the soil examples sits (issue 9,
acceptance 4; docs/numerics.md, "Boundary odd-even modes").

``Simulation.spurious_energy`` (``tsph_core.energy.spurious``) is the sum
of two parts:

- the real particles' part, ``1/2 V [rho |H v|^2 + H sigma . C H sigma]``
  with ``H = I - N_vr N_rv``: the checkerboard and odd-even patterns of
  velocity and stress;
- the virtual particles' part, ``1/2 V_v e . D e`` with the hourglass
  strain ``e = sym(G_rv u) - N_rv eps``: displacement patterns that the
  strain integral does not follow.

For each soil example at its end time this prints both parts against the
strain energy, and how the virtual part divides over the virtual
particles by their interpolated accumulated viscoplastic strain
``N_rv ebar_vp``: where the soil has flowed, ``e . D e`` weighs a
kinematic mismatch with the elastic stiffness although the stress is
capped by the yield surface.

    python benchmarks/spurious_split.py [--examples soil_half soil_full]

Writes benchmarks/results/spurious_split.{json,txt}.  About 10 s a run on
this 2-core machine (warm compile cache).
"""
from __future__ import annotations

import argparse
import json
import platform
from datetime import datetime
from pathlib import Path

import numpy as np

import tsph_core as tsph

ROOT = Path(__file__).parents[1]
OUT = ROOT / "benchmarks" / "results"
#: bins of the interpolated ebar_vp at the virtual particles (the
#: interpolation's negative weights can give a value just below 0)
EDGES = (-np.inf, 0.01, 0.1, np.inf)


def split(example: str) -> dict:
    case = tsph.load_case(ROOT / "examples" / f"{example}.toml")
    sim = tsph.Simulation(case)
    sim.advance()
    r = sim.real
    real, virtual = sim.integrator.spurious_shares(r.velocity, r.stress, sim.displacement,
                                                   sim.strain)
    row = {"example": example, "time_s": sim.time, "strain_energy": sim.strain_energy(),
           "real_part": float(real.sum()), "virtual_part": float(virtual.sum()), "bins": []}
    names = [sv.name for sv in sim.model.state]
    if "ebar_vp" in names:
        ebar = sim.scene.rv.interpolate(r.state[:, [names.index("ebar_vp")]])[:, 0]
        for lo, hi in zip(EDGES[:-1], EDGES[1:]):
            inside = (ebar >= lo) & (ebar < hi)
            row["bins"].append({"ebar_from": lo, "ebar_to": hi, "virtual_particles":
                                int(inside.sum()),
                                "share": float(virtual[inside].sum() / virtual.sum())})
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", nargs="+", default=["soil_half", "soil_full"])
    a = ap.parse_args()
    rows = [split(e) for e in a.examples]
    lines = [f"# {datetime.now().isoformat(timespec='seconds')}, {platform.node()}",
             "example     t [s]   U [J/m]   real part / U   virtual part / U   "
             "share of the virtual part at N_rv ebar_vp below 0.01, [0.01, 0.1), 0.1 and above"]
    for row in rows:
        u = row["strain_energy"]
        shares = "  ".join(f"{b['share']:.3f} ({b['virtual_particles']})" for b in row["bins"])
        lines.append(f"{row['example']:10s} {row['time_s']:6.3f} {u:9.4g}   "
                     f"{row['real_part'] / u:13.3g}   {row['virtual_part'] / u:16.3g}   {shares}")
    lines.append("(in brackets: how many virtual particles are in the bin)")
    print("\n".join(lines))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "spurious_split.txt").write_text("\n".join(lines) + "\n")
    (OUT / "spurious_split.json").write_text(json.dumps(
        {"date": datetime.now().isoformat(timespec="seconds"), "machine": platform.node(),
         "rows": rows}, indent=1, default=float))


if __name__ == "__main__":
    main()
