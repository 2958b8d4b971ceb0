"""The settled first-row excess against Poisson's ratio.  (Issue 9, acceptances 1-2.)

The elastic half sample of benchmarks/fe_reference.py at 21 x 41 and
41 x 81, for nu = 0, 0.1, 0.3 (the examples') and 0.45, against the FE oracle
(tests/fe_oracle.py, 40 x 80 Q9 for each nu) at t = 0.1 and 0.2 s, each at
the default Courant number 0.75 of its own wave speed.

It tests one explanation of the first row's excess (u_x at (0.5, h), tsph
/ FE, about 1.16-1.19 at nu = 0.3 on every lattice): that it is a
polynomial fit's error on the clamped-free corner's singular field u ~ r^lambda,
0.5 < lambda < 1.  A linear two-point slope from the pinned corner is
2^(lambda - 1) / lambda times the exact one, so the excess should grow as
the field becomes more singular (lambda smaller).  lambda depends on nu; it is
estimated here from FE's own u_x on the free side, ``log(u(2h)/u(h)) / log 2``
and ``log(u(3h)/u(h)) / log 3``.  At nu = 0 a pushed plane-stress sample does
not expand sideways, FE's u_x is zero, and tsph's u_x is its error alone.

It also splits tsph's excess over the first three particles, e_k = u_k -
u_k(FE), into a smooth part and the odd-even pattern of the zig-zag
mode, ``a = (e_1 - 2 e_2 + e_3) / 4``, as a fraction of FE's u_x at (0.5, h);
and, at nu = 0.3 and t = 0.1 s, gives that split over the first five
particles with one setting changed at a time (the tangential fit, the
corner's shear datum of benchmarks/corner_datum.py, the step-1 predictor,
the filter, the hourglass-strain control's kappa) and on 41 x 81.

    python benchmarks/corner_poisson.py

Writes benchmarks/results/corner_poisson.json and .txt.  Time: about two
minutes on this 2-core machine.
"""
from __future__ import annotations

import json
import math
import platform
from datetime import datetime
from pathlib import Path

import numpy as np

import tsph_core as tsph
from corner_datum import variant
from fe_reference import MATERIAL, column, elastic_fe, fe_boundary, fo, tsph_case

ROOT = Path(__file__).parents[1]
NUS = (0.0, 0.1, 0.3, 0.45)
TIMES = (0.1, 0.2)
LATTICES = (21, 41)
CFL = 0.75


def wave_speed(nu):
    return math.sqrt(MATERIAL["E"] / (MATERIAL["density"] * (1.0 - nu * nu)))


def measure(nu):
    material = dict(MATERIAL, nu=nu)
    fe = fo.run(0.5, 1.0, 40, 80, boundary=fe_boundary(), t_out=TIMES, **material)
    rows = []
    for nx in LATTICES:
        h = 0.5 / (nx - 1)
        # tsph_case takes the Courant number at the example's nu: scale it
        cfl = CFL * wave_speed(MATERIAL["nu"]) / wave_speed(nu)
        sim = tsph.Simulation(tsph_case("soil_elastic.toml", nx, max(TIMES),
                                        material={"nu": nu}, cfl=cfl))
        x, y = sim.real.x.T
        low, _ = column(x, y)
        for k, t in enumerate(TIMES):
            sim.step(int(round(t / sim.dt)) - sim.step_count)
            u_fe = fe.displacement_at(sim.real.x, k)[:, 0]
            u = sim.displacement[:, 0]
            first = low[:3]
            row = {"nu": nu, "lattice": f"{nx} x {2 * nx - 1}", "t": t,
                   "kappa": sim.hourglass_strain,
                   "ux_max_fe_mm": 1e3 * float(np.abs(u_fe).max()),
                   "ux_max_tsph_mm": 1e3 * float(np.abs(u).max())}
            if nu > 0:
                ref = fe.displacement_at(np.array([[0.5, h], [0.5, 2 * h], [0.5, 3 * h]]), k)[:, 0]
                lam2 = math.log(ref[1] / ref[0]) / math.log(2)
                lam3 = math.log(ref[2] / ref[0]) / math.log(3)
                e = u[first] - u_fe[first]
                row.update(ratio=float(u[first[0]] / u_fe[first[0]]), lambda_2h=lam2,
                           lambda_3h=lam3, predicted=2 ** (lam2 - 1) / lam2,
                           odd_even=float((e[0] - 2 * e[1] + e[2]) / 4 / u_fe[first[0]]),
                           excess=[float(v / u_fe[first[0]]) for v in e])
            rows.append(row)
    return rows


#: one setting changed at a time: (label, [numerics] keys, corner_datum variant, lattice)
SETTINGS = (("defaults", {}, "shipped", 21),
            ("tangential_gradient linear", {"tangential_gradient": "linear"}, "shipped", 21),
            ("corner shear datum left out", {}, "shear", 21),
            ("predictor seed", {"predictor": "seed"}, "shipped", 21),
            ("filter_strength 0.05", {"filter_strength": 0.05}, "shipped", 21),
            ("hourglass_strain 0.2", {"hourglass_strain": 0.2}, "shipped", 21),
            ("hourglass_strain 0.4", {"hourglass_strain": 0.4}, "shipped", 21),
            ("defaults, 41 x 81", {}, "shipped", 41))


def parts(fe):
    """The excess over the first five particles at nu = 0.3, t = 0.1 s, by setting."""
    rows = []
    for label, numerics, name, nx in SETTINGS:
        with variant(name):
            case = tsph_case("soil_elastic.toml", nx, 0.1)
            for key, value in numerics.items():
                setattr(case.numerics, key, value)
            sim = tsph.Simulation(case)
            sim.advance()
        x, y = sim.real.x.T
        low, _ = column(x, y)
        u, u_fe = sim.displacement[low, 0], fe.displacement_at(sim.real.x[low], 0)[:, 0]
        e = (u - u_fe) / u_fe[0]
        odd_even = (e[0] - 2 * e[1] + e[2]) / 4
        rows.append({"setting": label, "ratio": float(u[0] / u_fe[0]),
                     "excess": [float(v) for v in e], "odd_even": float(odd_even),
                     "smooth_first": float(e[0] - odd_even)})
    return rows


def main():
    out = {"meta": {"date": datetime.now().isoformat(timespec="seconds"),
                    "machine": platform.machine()}, "rows": []}
    lines = [f"# {out['meta']['date']}: the first row's excess against Poisson's ratio "
             "(21 x 41 and 41 x 81 against FE 40 x 80)",
             "  nu  lattice     t  tsph/FE at (0.5,h)  FE lambda (2h, 3h)  2^(l-1)/l  "
             "excess rows 1-3 / FE u_x(h)  odd-even part"]
    for nu in NUS:
        for r in measure(nu):
            out["rows"].append(r)
            if nu == 0:
                line = (f"{nu:4.2f}  {r['lattice']:8s} {r['t']:4.2f}  FE max |u_x| "
                        f"{r['ux_max_fe_mm']:.2g} mm, tsph {r['ux_max_tsph_mm']:.2g} mm")
            else:
                line = (f"{nu:4.2f}  {r['lattice']:8s} {r['t']:4.2f}  {r['ratio']:18.3f}  "
                        f"{r['lambda_2h']:8.3f} {r['lambda_3h']:.3f}  {r['predicted']:9.3f}  "
                        + " ".join(f"{v:+.3f}" for v in r["excess"]) + f"  {r['odd_even']:+.3f}")
            lines.append(line)
            print(line, flush=True)
    lines += ["", "nu = 0.3, t = 0.1 s, 21 x 41 unless said, against FE 40 x 80: the excess over "
              "the first five particles / FE u_x(h), its odd-even part and the smooth rest at (0.5, h)"]
    out["parts"] = parts(elastic_fe(40, (0.1,)))
    for r in out["parts"]:
        lines.append(f"  {r['setting']:28s} tsph/FE {r['ratio']:.3f}  excess "
                     + " ".join(f"{v:+.3f}" for v in r["excess"])
                     + f"  odd-even {r['odd_even']:+.3f}  smooth {r['smooth_first']:+.3f}")
        print(lines[-1], flush=True)
    res = ROOT / "benchmarks" / "results"
    (res / "corner_poisson.txt").write_text("\n".join(lines) + "\n")
    (res / "corner_poisson.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
