"""The hourglass control (``[numerics] hourglass = kappa``) against the
finite-element oracle and on the seed's soil sample.

For kappa in 0, 0.1, 0.3 and 1:

* the elastic half sample under the C^2-smooth load of
  benchmarks/fe_reference.py, 21 x 41 and 41 x 81, at t = 0.1 and 0.2 s,
  against FE 40 x 80 Q9 elements (whose nodes include every particle):
  tsph / FE for u_x at the first five free-side particles above the fixed
  corner, and the relative RMS errors of u_x (all particles, and farther
  than 0.1 m from the two singular corners) and of v_y;
* ``examples/soil_half.toml`` (Perzyna Cam-Clay, gamma = 20 1/s) to 0.1 s:
  the energy balance and the bands that ``tsph bands`` measures;
* the solver loop's wall time per step on the elastic sample, 21 x 41, side
  by side (compiled backend).

    python benchmarks/hourglass.py [--kappas 0 0.1 0.3 1]

Writes benchmarks/results/hourglass.{json,txt}.  About 5 minutes.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import tsph_core as tsph
from tsph_core.bands import bands_of_result

sys.path.insert(0, str(Path(__file__).parent))
from fe_reference import TIMES, column, fe_boundary, fo, rms, tsph_case  # noqa: E402
from setups import Report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def elastic(fe, nx, kappa):
    case = tsph_case("soil_elastic.toml", nx, max(TIMES))
    case.numerics.hourglass = kappa
    sim = tsph.Simulation(case)
    x, y = sim.real.x.T
    pts = sim.real.x
    low, _ = column(x, y)
    far = (np.hypot(x - 0.5, y) > 0.1) & (np.hypot(x - 0.5, y - 1.0) > 0.1)
    every = np.ones_like(far)
    rows = []
    for k, t in enumerate(TIMES):
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        u_fe, v_fe = fe.displacement_at(pts, k), fe.velocity_at(pts, k)
        u, v = sim.displacement, sim.real.velocity
        rows.append({"kappa": kappa, "lattice": f"{nx} x {2 * nx - 1}", "t": t,
                     "ux_ratio_low": (u[low, 0] / u_fe[low, 0]).round(3).tolist(),
                     "rms_ux_all": rms(u[:, 0], u_fe[:, 0], every),
                     "rms_ux_far": rms(u[:, 0], u_fe[:, 0], far),
                     "rms_vy_all": rms(v[:, 1], v_fe[:, 1], every),
                     "rms_vy_far": rms(v[:, 1], v_fe[:, 1], far),
                     "balance": sim.balance()})
    return rows


def soil(kappa, folder):
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    case.numerics.hourglass = kappa
    path = Path(folder) / f"soil_half_{kappa:g}.nc"
    sim = tsph.Simulation(case)
    sim.run(path)
    found = bands_of_result(path)
    return {"kappa": kappa, "balance": sim.balance(),
            "bands": [{"inclination_deg": b.inclination_deg, "width_m": b.width_m,
                       "peak": b.peak} for b in found]}


def step_time(kappa, steps=400):
    case = tsph.load_case(ROOT / "examples" / "soil_elastic.toml")
    case.numerics.hourglass = kappa
    sim = tsph.Simulation(case)
    sim.step(5)
    t = time.perf_counter()
    sim.step(steps)
    return (time.perf_counter() - t) / steps


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--kappas", type=float, nargs="+", default=[0.0, 0.1, 0.3, 1.0])
    a = ap.parse_args()
    t0 = time.perf_counter()
    fe = fo.run(0.5, 1.0, 40, 80, boundary=fe_boundary(), t_out=TIMES,
                density=2000.0, E=8e7, nu=0.3)
    print(f"FE 40 x 80 Q9 elements: {time.perf_counter() - t0:.1f} s", flush=True)
    say = Report()

    say("elastic half sample against FE 40 x 80: tsph / FE for u_x at the first five "
        "free-side particles above the fixed corner; relative RMS errors")
    say(f"{'kappa':>5} {'lattice':>8} {'t [s]':>5} {'u_x ratio, rows 1-5':>32} {'u_x all':>8} "
        f"{'u_x far':>8} {'v_y all':>8} {'v_y far':>8} {'balance':>8}")
    el = []
    for nx in (21, 41):
        for kappa in a.kappas:
            for r in elastic(fe, nx, kappa):
                el.append(r)
                say(f"{kappa:>5g} {r['lattice']:>8} {r['t']:>5g} "
                    f"{' '.join(f'{q:5.2f}' for q in r['ux_ratio_low']):>32} "
                    f"{r['rms_ux_all']:>8.4f} {r['rms_ux_far']:>8.4f} {r['rms_vy_all']:>8.4f} "
                    f"{r['rms_vy_far']:>8.4f} {r['balance']:>8.4f}")
    say("")
    say("soil_half.toml (Cam-Clay, gamma = 20 1/s, 21 x 41, to 0.1 s): balance and bands "
        "(inclination [deg] / width [m] / peak ebar_vp)")
    so = []
    with tempfile.TemporaryDirectory() as folder:
        for kappa in a.kappas:
            r = soil(kappa, folder)
            so.append(r)
            say(f"{kappa:>5g} balance {r['balance']:.4f}  " + "  ".join(
                f"{b['inclination_deg']:.1f} / {b['width_m']:.3f} / {b['peak']:.2f}"
                for b in r["bands"]))
    say("")
    times = {k: step_time(k) for k in a.kappas}
    say("elastic 21 x 41, solver loop per step: " + ", ".join(
        f"kappa {k:g}: {1e6 * s:.0f} us ({s / times[a.kappas[0]]:.2f}x)" for k, s in times.items()))
    OUT.mkdir(exist_ok=True)
    (OUT / "hourglass.json").write_text(json.dumps(
        {"elastic": el, "soil": so, "step_s": {str(k): v for k, v in times.items()}}, indent=1))
    say.write(OUT / "hourglass.txt")


if __name__ == "__main__":
    main()
