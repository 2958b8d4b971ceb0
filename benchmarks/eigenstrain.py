"""Stress that no displacement explains, near the clamped/free corner (issue 9;
docs/numerics.md, "The hourglass control").

Elastic half sample (``examples/soil_elastic.toml``, 21 x 41) under the
C2-smooth top load of benchmarks/fe_reference.py, hourglass control
``kappa`` (default 1), compiled backend.  The real particles carry the
total strain ``eps`` of their motion (the time integral of the step-2
strain rate, ``Simulation.strain``).  For a linear elastic solid the stress
should be ``D eps``; ``r = sigma - D eps`` is what the boundary imposition
and the filter put into the stress without a motion to go with it (an
eigenstrain ``-C r``).

Prints, at t = 0.1 s, sigma and D eps along the free column x = 0.5 m and
the columns 0.475 and 0.25 m, for filter strengths 0.1 (default), 0 and
1; then ``max |r| / max |sigma|`` near the fixed corner and u_x at
(0.5, h) at t = 0.1 ... 0.6 s.

    python benchmarks/eigenstrain.py [--kappa 1]

Writes benchmarks/results/eigenstrain.{json,txt}.  About 40 s.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
from pathlib import Path

import numpy as np

import tsph_core as tsph
from fe_reference import tsph_case

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
COLUMNS = (0.5, 0.475, 0.25)
ROWS = 6  # the first particles above the fixed corner, y = 0 ... 5 h


def simulation(kappa: float, filter_strength: float, end: float) -> tsph.Simulation:
    case = tsph_case("soil_elastic.toml", 21, end)
    case.numerics.hourglass = kappa
    case.numerics.filter_strength = filter_strength
    return tsph.Simulation(case)


def residual(sim) -> tuple[np.ndarray, np.ndarray]:
    """``(sigma, D eps)`` of the real particles [Pa]."""
    return sim.real.stress, sim.strain @ sim.elastic.T


def profile(kappa: float, filter_strength: float) -> dict:
    sim = simulation(kappa, filter_strength, 0.1)
    sim.step(sim.n_steps)
    x, y = sim.real.x.T
    s, de = residual(sim)
    out = {}
    for c in COLUMNS:
        idx = np.where(np.abs(x - c) < 1e-9)[0]
        idx = idx[np.argsort(y[idx])][:ROWS]
        out[f"{c}"] = {"y": y[idx].tolist(),
                       **{f"sigma_{k}": s[idx, j].tolist() for j, k in enumerate(("xx", "yy", "xy"))},
                       **{f"D_eps_{k}": de[idx, j].tolist() for j, k in enumerate(("xx", "yy", "xy"))}}
    return out


def growth(kappa: float) -> list[dict]:
    sim = simulation(kappa, 0.1, 0.6)
    x, y = sim.real.x.T
    d = sim.scene.spacing
    first = np.argmin(np.hypot(x - 0.5, y - d))
    near = np.hypot(x - 0.5, y) < 3.01 * d
    rows = []
    for t in np.arange(0.1, 0.61, 0.1):
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        s, de = residual(sim)
        r = np.abs(s - de).max(axis=1) / np.abs(s).max()
        rows.append({"t": round(float(t), 3), "r_near_corner": float(r[near].max()),
                     "ux_first_mm": 1e3 * float(sim.displacement[first, 0]),
                     "balance": sim.balance()})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kappa", type=float, default=1.0)
    a = ap.parse_args()
    lines = [f"# eigenstrain.py, kappa = {a.kappa}, elastic half sample 21 x 41, t = 0.1 s [kPa]"]
    profiles = {}
    for fs in (0.1, 0.0, 1.0):
        profiles[f"{fs}"] = p = profile(a.kappa, fs)
        for c, col in p.items():
            lines.append(f"filter_strength {fs}, column x = {c} m: y, sigma_xx / D eps_xx, "
                         "sigma_xy / D eps_xy")
            for k, yy in enumerate(col["y"]):
                lines.append(f"  {yy:.3f}  {col['sigma_xx'][k] / 1e3:9.1f} / {col['D_eps_xx'][k] / 1e3:9.1f}"
                             f"  {col['sigma_xy'][k] / 1e3:9.1f} / {col['D_eps_xy'][k] / 1e3:9.1f}")
    rows = growth(a.kappa)
    lines.append("t [s], max |sigma - D eps| / max |sigma| within 3 h of the fixed corner, "
                 "u_x at (0.5, h) [mm], balance (filter_strength 0.1)")
    lines += [f"  {r['t']:.1f}  {r['r_near_corner']:.3f}  {r['ux_first_mm']:.2f}  {r['balance']:.4f}"
              for r in rows]
    print("\n".join(lines))
    OUT.mkdir(parents=True, exist_ok=True)
    result = {"date": datetime.datetime.now().isoformat(timespec="seconds"),
              "machine": f"{platform.node()} {os.cpu_count()} cores", "kappa": a.kappa,
              "profiles": profiles, "growth": rows}
    (OUT / "eigenstrain.json").write_text(json.dumps(result, indent=1))
    (OUT / "eigenstrain.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
