"""Step 1's predictor, seed against closed (``[numerics] predictor``;
docs/numerics.md, "The step-1 predictor").

Side by side in one process, each measure with ``predictor = "seed"`` and
``"closed"`` (the default, "auto", without the hourglass control):

* the elastic half sample under the C2-smooth load of
  benchmarks/fe_reference.py against the FE oracle (``--fe-elements``
  elements across, default 40: nodes at every particle of both lattices),
  21 x 41 and 41 x 81, t = 0.1 and 0.2 s: relative RMS errors of u_x and
  v_y over all particles and farther than 0.1 m from the two singular
  corners, of sigma_yy farther than 0.05 m, u_x / FE at the first particle
  above the fixed corner, and the spurious-mode energy over the strain
  energy;
* the 2D plane wave between symmetry planes (benchmarks/setups.py) at
  201, 401, 801 particles: L2 errors and the observed rate;
* the seed's soil cases (``examples/soil_half.toml``, ``soil_full.toml``,
  to 0.1 s): bands, peak ebar_vp and the counted energy balance;
* the cost: the solver loop of ``soil_full`` (the main job) and of the
  elastic half sample to 0.1 s, warm, seed and closed in turn, three rounds.

    python benchmarks/predictor.py [--fe-elements 40]

Writes benchmarks/results/predictor.{json,txt}.  About 3 minutes on the
2-core machine.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import tsph_core as tsph
from tsph_core.bands import find_bands

sys.path.insert(0, str(Path(__file__).parent))
import setups  # noqa: E402
from fe_reference import column, fe_boundary, fo, rms, tsph_case  # noqa: E402
from setups import Report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
PREDICTORS = ("seed", "closed")
TIMES = (0.1, 0.2)


def elastic(fe, nx: int, predictor: str) -> list[dict]:
    case = tsph_case("soil_elastic.toml", nx, max(TIMES))
    case.numerics.predictor = predictor
    sim = tsph.Simulation(case)
    pts = sim.real.x
    x, y = pts.T
    low, _ = column(x, y)
    far = (np.hypot(x - 0.5, y) > 0.1) & (np.hypot(x - 0.5, y - 1.0) > 0.1)
    off = (np.hypot(x - 0.5, y) > 0.05) & (np.hypot(x - 0.5, y - 1.0) > 0.05)
    every = np.ones_like(far)
    rows = []
    for k, t in enumerate(TIMES):
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        u_fe, v_fe, s_fe = fe.displacement_at(pts, k), fe.velocity_at(pts, k), fe.stress_at(pts, k)
        u, v, s = sim.displacement, sim.real.velocity, sim.real.stress
        rows.append({"predictor": predictor, "lattice": f"{nx} x {2 * nx - 1}", "t": t,
                     "ux_all": rms(u[:, 0], u_fe[:, 0], every),
                     "ux_far": rms(u[:, 0], u_fe[:, 0], far),
                     "vy_all": rms(v[:, 1], v_fe[:, 1], every),
                     "vy_far": rms(v[:, 1], v_fe[:, 1], far),
                     "syy_off": rms(s[:, 1], s_fe[:, 1], off),
                     "ux_first_ratio": float(u[low[0], 0] / u_fe[low[0], 0]),
                     "spurious_to_strain": sim.spurious_energy() / sim.strain_energy(),
                     "balance": sim.balance()})
    return rows


def plane_wave(predictor: str) -> dict:
    ns = (201, 401, 801)
    errors = []
    for n in ns:
        original = tsph.Simulation

        class Chosen(original):
            def __init__(self, case, *a, **k):
                case.numerics.predictor = predictor
                super().__init__(case, *a, **k)

        setups.tsph.Simulation = Chosen
        try:
            errors.append(setups.plane_wave(n)[0])
        finally:
            setups.tsph.Simulation = original
    rate = float(np.log(errors[0] / errors[-1]) / np.log((ns[-1] - 1) / (ns[0] - 1)))
    return {"predictor": predictor, "n": list(ns), "errors": errors, "rate": rate}


def soil(example: str, predictor: str) -> dict:
    case = tsph.load_case(ROOT / "examples" / example)
    case.numerics.predictor = predictor
    sim = tsph.Simulation(case)
    sim.step(sim.n_steps)
    names = [sv.name for sv in sim.model.state]
    x, y = sim.real.x.T
    bands = find_bands(x, y, sim.real.state[:, names.index("ebar_vp")])
    return {"predictor": predictor, "example": example, "balance": sim.balance(),
            "bands": [{"inclination_deg": b.inclination_deg, "width_m": b.width_m,
                       "peak": b.peak} for b in bands]}


def loop_time(example: str, predictor: str, end: float | None = None) -> float:
    case = tsph.load_case(ROOT / "examples" / example)
    case.numerics.predictor = predictor
    if end:
        case.time.end = end
    sim = tsph.Simulation(case)
    sim.step(1)  # compiled and loaded
    t0 = time.perf_counter()
    sim.step(sim.n_steps - 1)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fe-elements", type=int, default=40)
    a = ap.parse_args()
    say = Report()

    fe = fo.run(0.5, 1.0, a.fe_elements, 2 * a.fe_elements, boundary=fe_boundary(),
                t_out=TIMES, density=2000.0, E=8e7, nu=0.3)
    rows = [r for nx in (21, 41) for p in PREDICTORS for r in elastic(fe, nx, p)]
    say(f"# elastic half sample against FE {a.fe_elements} x {2 * a.fe_elements} Q9: "
        "relative RMS errors; u_x at (0.5, h) / FE; spurious / strain energy")
    say(f"{'lattice':>9} {'t':>4} {'predictor':>9} {'u_x all':>8} {'u_x far':>8} {'v_y all':>8} "
        f"{'v_y far':>8} {'s_yy off':>8} {'(0.5,h)':>8} {'spur/U':>8} {'balance':>8}")
    for r in sorted(rows, key=lambda r: (r["lattice"], r["t"])):
        say(f"{r['lattice']:>9} {r['t']:>4} {r['predictor']:>9} {r['ux_all']:8.4f} "
            f"{r['ux_far']:8.4f} {r['vy_all']:8.4f} {r['vy_far']:8.5f} {r['syy_off']:8.4f} "
            f"{r['ux_first_ratio']:8.2f} {r['spurious_to_strain']:8.3g} {r['balance']:8.4f}")
    for p in PREDICTORS:
        for t in TIMES:
            e = {r["lattice"]: r for r in rows if r["predictor"] == p and r["t"] == t}
            rate = {k: float(np.log2(e["21 x 41"][k] / e["41 x 81"][k]))
                    for k in ("ux_all", "ux_far", "vy_all", "vy_far", "syy_off")}
            say(f"  rates 21 x 41 -> 41 x 81, {p}, t = {t}: "
                + ", ".join(f"{k} {v:.2f}" for k, v in rate.items()))
    waves = [plane_wave(p) for p in PREDICTORS]
    say("\n# plane wave between symmetry planes: L2 error of v_y at 201, 401, 801; rate")
    for w in waves:
        say(f"  {w['predictor']:>6}: " + " ".join(f"{e:.4e}" for e in w["errors"])
            + f"  rate {w['rate']:.3f}")
    soils = [soil(ex, p) for ex in ("soil_half.toml", "soil_full.toml") for p in PREDICTORS]
    say("\n# soil cases to 0.1 s: bands (inclination [deg], width [m], peak ebar_vp), balance")
    for s in soils:
        say(f"  {s['example']:>15} {s['predictor']:>6}: balance {s['balance']:.4f}; "
            + "; ".join(f"{b['inclination_deg']:.1f} / {b['width_m']:.3f} / {b['peak']:.3f}"
                        for b in s["bands"]))
    cost = {p: {"soil_full": [], "soil_elastic_0.1": []} for p in PREDICTORS}
    for _ in range(3):
        for p in PREDICTORS:
            cost[p]["soil_full"].append(loop_time("soil_full.toml", p))
            cost[p]["soil_elastic_0.1"].append(loop_time("soil_elastic.toml", p, 0.1))
    say(f"\n# solver loop, warm, {os.cpu_count()} cores, three rounds in turn [s]")
    for p in PREDICTORS:
        say(f"  {p:>6}: soil_full " + " ".join(f"{c:.2f}" for c in cost[p]["soil_full"])
            + "; soil_elastic to 0.1 s " + " ".join(f"{c:.3f}" for c in cost[p]["soil_elastic_0.1"]))
    for k in ("soil_full", "soil_elastic_0.1"):
        ratio = min(cost["closed"][k]) / min(cost["seed"][k])
        say(f"  closed / seed, best of three, {k}: {ratio:.3f}")
    OUT.mkdir(parents=True, exist_ok=True)
    result = {"date": datetime.datetime.now().isoformat(timespec="seconds"),
              "machine": f"{platform.node()} {os.cpu_count()} cores",
              "fe_elements": a.fe_elements, "elastic": rows, "plane_wave": waves,
              "soil": soils, "loop_s": cost}
    (OUT / "predictor.json").write_text(json.dumps(result, indent=1))
    say.write(OUT / "predictor.txt")


if __name__ == "__main__":
    main()
