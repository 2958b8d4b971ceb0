"""The default Courant number, by measurement (``[time] cfl``;
docs/benchmarks.md, "The default Courant number").

Side by side in one process, at cfl 0.5, 0.75 and 0.9 (the step that
divides the end time, at or below ``cfl * spacing / c``):

* **the main job**, ``examples/soil_full.toml``: its solver loop
  (``Simulation.step`` over every step but the first, no recording), three
  rounds in turn; the counted energy balance and the four bands' inclination
  and peak ebar_vp (``tsph_core.bands.find_bands``);
* **the viscoplastic half sample against FE**, ``soil_half`` at
  gamma = 2 and 20 1/s, 21 x 41, to 0.1 s, against Q9 finite elements
  20 x 40 (``benchmarks/fe_reference.viscoplastic``): issue 9's
  acceptance-6 measures (inclination, axis crossing, band-mean ebar_vp,
  sigma_yy at three probes);
* **the elastic half sample against FE**, ``soil_elastic`` with the smooth
  load of ``fe_reference``, 21 x 41 and 41 x 81, at 0.1 and 0.2 s, against
  Q9 40 x 80: u_x at the first five free-side particles above the fixed
  corner over FE, and the relative RMS errors of u_x and v_y (all
  particles, and farther than 0.1 m from the singular corners) and of
  sigma_yy (farther than 0.05 m).

    python benchmarks/default_cfl.py [--rounds 3]

Writes benchmarks/results/default_cfl.{json,txt}.  About 5 minutes on the
2-core machine, most of it the two viscoplastic FE runs.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

import tsph_core as tsph
from tsph_core.bands import find_bands

sys.path.insert(0, str(Path(__file__).parent))
import fe_reference as fr  # noqa: E402
from setups import Report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
CFLS = (0.5, 0.75, 0.9)


def step_for(case, cfl: float, period: float = 0.1) -> float:
    """The step that divides ``period`` (every sampled time is a multiple of
    it), at or below the Courant number ``cfl``."""
    dt = cfl * case.spacing() / case.wave_speed()
    return period / np.ceil(period / dt - 1e-9)


def main_job(cfl: float) -> dict:
    case = tsph.load_case(ROOT / "examples" / "soil_full.toml")
    case.time.cfl = cfl
    sim = tsph.Simulation(case)
    sim.step(1)  # compiled and loaded
    t0 = time.perf_counter()
    sim.step(sim.n_steps - 1)
    loop = time.perf_counter() - t0
    x, y = sim.real.x.T
    names = [sv.name for sv in sim.model.state]
    bands = find_bands(x, y, sim.real.state[:, names.index("ebar_vp")])
    return {"loop_s": loop, "steps": sim.n_steps, "courant": sim.courant,
            "balance": sim.balance(),
            "inclination_deg": [b.inclination_deg for b in bands],
            "peak_ebar": [b.peak for b in bands]}


def viscoplastic(gamma: float, cfl: float) -> dict:
    def build(case, cfl=cfl):
        case.time.dt = step_for(case, cfl)
        return tsph.Simulation(case)

    r = fr.viscoplastic(gamma, 21, 20, simulation=build)
    return {**fr.band_summary(r), "wall_s": r["tsph_wall_s"]}


def elastic(fe, nx: int, cfl: float) -> list[dict]:
    case = fr.tsph_case("soil_elastic.toml", nx, max(fr.TIMES))
    case.time.dt = step_for(case, cfl)
    sim = tsph.Simulation(case)
    x, y = sim.real.x.T
    low, _ = fr.column(x, y)
    far = (np.hypot(x - 0.5, y) > 0.1) & (np.hypot(x - 0.5, y - 1.0) > 0.1)
    off = (np.hypot(x - 0.5, y) > 0.05) & (np.hypot(x - 0.5, y - 1.0) > 0.05)
    every = np.ones_like(far)
    rows = []
    for k, t in enumerate(fr.TIMES):
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        assert abs(sim.time - t) < 1e-9 * t, (sim.time, t)
        u_fe, v_fe = fe.displacement_at(sim.real.x, k), fe.velocity_at(sim.real.x, k)
        s_fe = fe.stress_at(sim.real.x, k)
        u, v, s = sim.displacement, sim.real.velocity, sim.real.stress
        rows.append({"lattice": f"{nx} x {2 * nx - 1}", "t": t, "courant": sim.courant,
                     "rows_1_5": (u[low, 0] / u_fe[low, 0]).tolist(),
                     "ux_all": fr.rms(u[:, 0], u_fe[:, 0], every),
                     "ux_far": fr.rms(u[:, 0], u_fe[:, 0], far),
                     "vy_all": fr.rms(v[:, 1], v_fe[:, 1], every),
                     "vy_far": fr.rms(v[:, 1], v_fe[:, 1], far),
                     "syy_off": fr.rms(s[:, 1], s_fe[:, 1], off),
                     "balance": sim.balance()})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    rep = Report()
    rep(f"# {datetime.datetime.now().isoformat(timespec='seconds')}, "
        f"{platform.node()}: the default Courant number, cfl {', '.join(map(str, CFLS))}")
    res: dict = {"cfls": CFLS, "main_job": {}, "viscoplastic": {}, "elastic": {}}

    rep("\nmain job (soil_full.toml to 0.1 s): solver loop [s], rounds in turn; "
        "balance; band inclinations [deg]; peak ebar_vp")
    loops = {c: [] for c in CFLS}
    for _ in range(a.rounds):
        for c in CFLS:
            r = main_job(c)
            loops[c].append(r["loop_s"])
            res["main_job"][str(c)] = {**r, "loop_s": loops[c]}
    for c in CFLS:
        r = res["main_job"][str(c)]
        rep(f"  cfl {c:<4} {r['steps']:5d} steps  loop "
            + " ".join(f"{t:.3f}" for t in r["loop_s"])
            + f"  best / best at 0.5 {min(r['loop_s']) / min(loops[0.5]):.2f}"
            + f"  balance {r['balance']:.4f}  "
            + " / ".join(f"{i:.1f}" for i in r["inclination_deg"]) + "  "
            + " / ".join(f"{p:.3f}" for p in r["peak_ebar"]))

    for gamma in (2.0, 20.0):
        rep(f"\nsoil_half, gamma = {gamma:g} 1/s, 21 x 41, 0.1 s, against FE 20 x 40: "
            "inclination [deg]; axis crossing [m]; band-mean ebar_vp (FE in brackets); "
            "sigma_yy error at the probes [%]; balance; wall [s]")
        for c in CFLS:
            r = viscoplastic(gamma, c)
            res["viscoplastic"][f"{gamma:g}/{c}"] = r
            rep(f"  cfl {c:<4} {fr.band_line(r)}; {r['wall_s']:.2f} s")

    t0 = time.perf_counter()
    fe = fr.elastic_fe(40)
    rep(f"\nelastic half sample against FE 40 x 80 ({time.perf_counter() - t0:.0f} s): "
        "u_x over FE at rows 1-5 above the fixed corner; relative RMS errors")
    rep(f"  {'lattice':8} {'cfl':>4} {'t':>4}  {'rows 1-5':29} {'ux all':>7} {'ux far':>7} "
        f"{'vy all':>8} {'vy far':>8} {'syy off':>8} balance")
    for nx in (21, 41):
        for c in CFLS:
            rows = elastic(fe, nx, c)
            res["elastic"][f"{nx}/{c}"] = rows
            for r in rows:
                rep(f"  {r['lattice']:8} {c:4} {r['t']:4}  "
                    + " ".join(f"{v:5.3f}" for v in r["rows_1_5"])
                    + f" {r['ux_all']:7.4f} {r['ux_far']:7.4f} {r['vy_all']:8.5f} "
                    f"{r['vy_far']:8.5f} {r['syy_off']:8.5f} {r['balance']:.4f}")
    rep.write(OUT / "default_cfl.txt")
    (OUT / "default_cfl.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
