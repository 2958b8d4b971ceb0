"""The free-side column next to regular and to singular corners, against FE
(docs/numerics.md, "Boundary odd-even modes"; issue 9).

The elastic half sample (examples/soil_elastic.toml, 21 x 41) with its top
pushed to 1 m/s in 2 ms along a smootherstep, so that waves cross the
sample, in two variants:

* rollers: top and bottom prescribe v_y only, so that every corner is
  roller/free or roller/symmetry and the solution is smooth up to them;
* clamped: top and bottom prescribe v_x = 0 as well, as in the example, so
  that the two right-hand corners are clamped/free and singular.

Against the FE oracle (tests/fe_oracle.py, 40 x 80 Q9 elements, whose
nodes include every particle) at the steps nearest t = 4, 6 and 10 ms
(within half a step, 30 us; FE is sampled at the same times): tsph / FE for u_x at
the five free-side particles above the bottom corner and below the top
one, the relative RMS errors of u_x over all particles and of v_x on the
free side, and the spurious-mode energy over the strain energy.

    python benchmarks/corner_types.py

Writes benchmarks/results/corner_types.{json,txt}.  About 1 minute.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

import tsph_core as tsph

sys.path.insert(0, str(Path(__file__).parent))
import fe_reference as fr  # noqa: E402
from setups import Report  # noqa: E402

fo = fr.fo
OUT = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
T0 = 0.002      # s, the push's rise time
TIMES = (0.004, 0.006, 0.01)
MAT = {"density": 2000.0, "E": 8e7, "nu": 0.3}


def push(t):
    return -float(fo.smootherstep(t / T0))


def simulation(clamped, end=max(TIMES)):
    """tsph on the scene of the module docstring, 21 x 41, to ``end``."""
    data = fr.tsph_case("soil_elastic.toml", 21, end).model_dump(by_alias=True)
    t = np.linspace(0.0, T0, 2001)
    for b in data["boundary"]:
        if b["side"] == "top":
            b["velocity"]["y"] = {"kind": "table", "t": [*t, 10.0],
                                  "values": [push(s) for s in t] + [-1.0]}
        if b["side"] in ("top", "bottom") and not clamped:
            b["velocity"].pop("x")
    return tsph.Simulation(tsph.Case.model_validate(data))


def fe_solution(clamped, times, elements=40):
    """FE ``elements x 2 elements`` Q9 of the same scene, sampled at ``times``."""
    bc = {"bottom": {"velocity": {"y": 0.0}}, "left": {"velocity": {"x": 0.0}},
          "top": {"velocity": {"y": push}}}
    if clamped:
        bc["bottom"]["velocity"]["x"] = bc["top"]["velocity"]["x"] = 0.0
    return fo.run(0.5, 1.0, elements, 2 * elements, boundary=bc, t_out=times, **MAT)


def main():
    rows, say = [], Report()

    say(f"{'corners':>8} {'t [ms]':>6} {'u_x ratio, bottom rows 1-5':>31} "
        f"{'top rows 1-5':>31} {'u_x all':>8} {'v_x side':>8} {'spur./U':>8}")
    for clamped in (False, True):
        sim = simulation(clamped)
        # the output times on tsph's step grid, where FE is sampled too
        steps = [int(round(t / sim.dt)) for t in TIMES]
        fe = fe_solution(clamped, [n * sim.dt for n in steps])
        pts = sim.real.x
        x, y = pts.T
        low, high = fr.column(x, y)
        every, side = np.ones_like(x, bool), np.isclose(x, 0.5)
        for k, (t, n) in enumerate(zip(TIMES, steps)):
            sim.step(n - sim.step_count)
            u, u_fe = sim.displacement[:, 0], fe.displacement_at(pts, k)[:, 0]
            v, v_fe = sim.real.velocity[:, 0], fe.velocity_at(pts, k)[:, 0]
            row = {"corners": "clamped" if clamped else "rollers", "t": t,
                   "ux_ratio_bottom": (u[low] / u_fe[low]).tolist(),
                   "ux_ratio_top": (u[high] / u_fe[high]).tolist(),
                   "ux_fe_bottom_mm": (1e3 * u_fe[low]).tolist(),
                   "rms_ux_all": fr.rms(u, u_fe, every), "rms_vx_side": fr.rms(v, v_fe, side),
                   "spurious_to_strain": sim.spurious_energy() / sim.strain_energy()}
            rows.append(row)

            def ratios(r):
                return " ".join(f"{q:5.2f}" if abs(q) < 100 else "  n/a" for q in r)

            say(f"{row['corners']:>8} {1e3 * t:>6g} {ratios(row['ux_ratio_bottom']):>31} "
                f"{ratios(row['ux_ratio_top']):>31} {row['rms_ux_all']:>8.4f} "
                f"{row['rms_vx_side']:>8.4f} {row['spurious_to_strain']:>8.1e}")
    say("(n/a: FE's u_x there is below 1e-6 mm, before the wave arrives)")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "corner_types.json").write_text(json.dumps(
        {"date": time.strftime("%Y-%m-%d %H:%M"), "rows": rows}, indent=1))
    say.write(OUT / "corner_types.txt")


if __name__ == "__main__":
    main()
