"""Does the corner zig-zag grow in time?  (Issue 9, acceptance 2.)

The elastic half sample of benchmarks/fe_reference.py (the top loaded
C^2-smoothly to 1 m/s by 0.05 s, then held at that speed), 21 x 41, to
0.6 s, against the FE oracle (tests/fe_oracle.py, 40 x 80 Q9 elements, whose
nodes include every particle).  For the default filter and the filter off,
for the closed step-1 predictor (the default) and the seed's, and for the
hourglass-strain control (``[numerics] hourglass_strain = 0.3``), alone and
with ``tangential_gradient = "quadratic"``, and the defaults ("auto", marked
(a) with what they resolve to): u_x at the first particle above
the fixed corner, (0.5, h), tsph / FE, at t = 0.02, 0.03, 0.05 and 0.1 ...
0.6 s; the largest |tsph / FE - 1| over the first five
free-side particles above the fixed corner and below the loaded one; and
the spurious-mode energy over the strain energy.

    python benchmarks/corner_growth.py [--nx 21] [--fe-elements 40]

Writes benchmarks/results/corner_growth.json and .txt.  Time: FE about 60 s,
each tsph run a few seconds (this 2-core machine).
"""
from __future__ import annotations

import argparse
import json
import platform
import time
from datetime import datetime
from pathlib import Path

import numpy as np

import tsph_core as tsph
from fe_reference import column, elastic_fe, tsph_case

ROOT = Path(__file__).parents[1]
TIMES = (0.02, 0.03, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
#: (predictor, filter_strength, hourglass_strain, tangential_gradient)
VARIANTS = [("closed", 0.1, 0.0, "linear"), ("closed", 0.0, 0.0, "linear"),
            ("seed", 0.1, 0.0, "linear"), ("seed", 0.0, 0.0, "linear"),
            ("closed", 0.1, 0.3, "linear"), ("closed", 0.0, 0.3, "linear"),
            ("closed", 0.1, 0.3, "quadratic"), ("closed", 0.0, 0.3, "quadratic"),
            # the defaults, with the default filter and with it off: "auto" runs
            # the control in both, with the free-side fit at the default filter
            # and the linear one with the filter off
            ("closed", 0.1, "auto", "auto"), ("closed", 0.0, "auto", "auto")]


def track(sim, fe, times) -> list[dict]:
    """Step ``sim`` (the elastic half sample) to each of ``times``, where
    ``fe`` has its output k, and measure the free column against it."""
    x, y = sim.real.x.T
    low, high = column(x, y)
    five = np.concatenate([low, high])
    rows = []
    for k, t in enumerate(times):
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        u_fe = fe.displacement_at(sim.real.x, k)[:, 0]
        u = sim.displacement[:, 0]
        rows.append({"t": t, "ux_h_tsph_mm": 1e3 * float(u[low[0]]),
                     "ux_h_fe_mm": 1e3 * float(u_fe[low[0]]),
                     "ratio_h": float(u[low[0]] / u_fe[low[0]]),
                     "ratio_1_minus_h": float(u[high[0]] / u_fe[high[0]]),
                     "worst_of_ten": float(np.abs(u[five] / u_fe[five] - 1).max()),
                     "spurious_to_strain": sim.spurious_energy() / sim.strain_energy(),
                     "balance": sim.balance()})
    return rows


def run(nx: int, fe_elements: int) -> dict:
    t0 = time.perf_counter()
    fe = elastic_fe(fe_elements, TIMES)
    out = {"date": datetime.now().isoformat(timespec="seconds"), "machine": platform.node(),
           "lattice": f"{nx} x {2 * nx - 1}", "fe_elements": fe_elements,
           "fe_wall_s": time.perf_counter() - t0, "times": list(TIMES), "runs": []}
    for predictor, strength, kappa, tangential in VARIANTS:
        case = tsph_case("soil_elastic.toml", nx, max(TIMES))
        case.numerics.predictor = predictor
        case.numerics.filter_strength = strength
        case.numerics.hourglass_strain = kappa
        case.numerics.tangential_gradient = tangential
        rows = track(tsph.Simulation(case), fe, TIMES)
        out["runs"].append({"predictor": predictor, "filter_strength": strength,
                            "hourglass_strain": kappa, "tangential_gradient": tangential,
                            "resolved": [case.strain_kappa, case.tangential_fit],
                            "rows": rows})
    return out


def table(res: dict) -> str:
    lines = [f"# {res['date']}, {res['machine']}: elastic half sample {res['lattice']} against "
             f"FE {res['fe_elements']} x {2 * res['fe_elements']} Q9 ({res['fe_wall_s']:.0f} s)",
             "u_x at (0.5, h), tsph / FE; in brackets the largest |tsph / FE - 1| over the ten "
             "free-side particles next to the two corners; then the spurious-mode energy / "
             "strain energy at 0.6 s",
             f"{'predictor':>9} {'filter':>6} {'hg_strain':>9} {'tangential':>10} "
             + " ".join(f"{t:>13g}" for t in res["times"])
             + f" {'spurious':>9}"]
    for r in res["runs"]:
        cells = " ".join(f"{row['ratio_h']:>6.2f} ({row['worst_of_ten']:>4.2f})"
                         for row in r["rows"])
        kappa, fit = r.get("hourglass_strain", 0.0), r.get("tangential_gradient", "linear")
        if "resolved" in r and (kappa, fit) == ("auto", "auto"):
            kappa, fit = f"{r['resolved'][0]:g}(a)", f"{r['resolved'][1]}(a)"
        lines.append(f"{r['predictor']:>9} {r['filter_strength']:>6g} "
                     f"{kappa:>9} "
                     f"{fit:>10} {cells} "
                     f"{r['rows'][-1]['spurious_to_strain']:>9.3g}")
    fe_mm = " ".join(f"{row['ux_h_fe_mm']:>13.3g}" for row in res["runs"][0]["rows"])
    lines.append(f"{'FE u_x(0.5, h) [mm]':>27} {fe_mm}")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--nx", type=int, default=21)
    ap.add_argument("--fe-elements", type=int, default=40)
    a = ap.parse_args()
    res = run(a.nx, a.fe_elements)
    text = table(res)
    print(text)
    results = ROOT / "benchmarks" / "results"
    (results / "corner_growth.json").write_text(json.dumps(res, indent=1))
    (results / "corner_growth.txt").write_text(text + "\n")


if __name__ == "__main__":
    main()
