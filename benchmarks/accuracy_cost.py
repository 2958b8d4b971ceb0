"""Error against wall time, and the settings on the Pareto front.

Three problems, each swept over resolution and Courant number, every run
timed in this one process after a warm-up (compilation excluded):

* ``bar_sin4``: the 1D sin^4 velocity pulse, L2 velocity error against the
  exact travelling pulse;
* ``plane_wave``: the 2D plane wave (sin^2 pulse in a strip with symmetry
  sides), L2 error of v_y against the exact one;
* ``stiff_bar``: the stiff boundary layer of issue 10: a Perzyna von Mises
  bar (gamma = 400 1/s, rho c V = 2 sigma_y, no hardening) driven by a
  velocity step V at its left end, right end free, to t = 0.5 L / c.  The
  error is the largest |v - v_ref| / V over the particles within 0.1 m of
  the driven end (and over the whole bar), against the method of
  characteristics (tests/moc.py) on 12,800 cells, whose own error is
  7e-7 V (second order, tests/test_stiff_bar.py).  Both couplings on both
  backends, side by side.

Prints one table per problem with the Pareto front marked, writes
benchmarks/results/accuracy_cost.{json,txt} and a log-log PNG
(docs/figures/accuracy_cost.png).

    python benchmarks/accuracy_cost.py [--quick]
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

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(1, str(Path(__file__).parents[1] / "tests"))
import moc  # noqa: E402
import setups  # noqa: E402

import tsph_core as tsph  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
FIG = ROOT / "docs" / "figures" / "accuracy_cost.png"

# the stiff bar: E, rho, sigma_y, gamma; V from rho c V = 2 sigma_y
SB = dict(E=2e8, rho=2000.0, sy=1e5, gamma=400.0, L=1.0)
SB["c"] = np.sqrt(SB["E"] / SB["rho"])
SB["V"] = 2 * SB["sy"] / (SB["rho"] * SB["c"])


def stiff_bar(n, cfl=0.5, backend="compiled", coupling="split"):
    case = tsph.Case(
        geometry={"kind": "bar", "length": SB["L"], "n": n},
        material={"model": "perzyna_von_mises", "density": SB["rho"], "E": SB["E"], "nu": 0.3,
                  "gamma": SB["gamma"], "N": 1.0, "sigma_y0": SB["sy"], "H": 0.0,
                  "sigma_y_min": SB["sy"]},
        time={"end": 0.5 * SB["L"] / SB["c"], "cfl": cfl},
        boundary=[{"side": "left", "velocity": {"x": SB["V"]}}],
        numerics={"backend": backend, "source_coupling": coupling},
    )
    sim = tsph.Simulation(case)
    sim.advance()
    return sim.real.x[:, 0].copy(), sim.real.velocity[:, 0].copy()


def timed(f, *a, **k):
    t = time.perf_counter()
    out = f(*a, **k)
    return out, time.perf_counter() - t


def pareto(rows):
    """Mark the rows no other row beats in both wall time and error."""
    for r in rows:
        r["pareto"] = not any(o["wall_s"] <= r["wall_s"] and o["error"] <= r["error"]
                              and (o["wall_s"] < r["wall_s"] or o["error"] < r["error"])
                              for o in rows)
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer resolutions (a smoke run)")
    args = ap.parse_args()
    sizes = (51, 101, 201) if args.quick else (51, 101, 201, 401, 801)
    cfls = (0.3, 0.5, 0.9)
    setups.bar_pulse(21, power=4)
    setups.plane_wave(21)
    stiff_bar(21)
    stiff_bar(21, coupling="taylor")
    stiff_bar(21, backend="reference", coupling="taylor")
    stiff_bar(21, backend="reference")
    results, lines = {}, []

    def table(name, rows, extra=""):
        pareto(rows)
        lines.append(f"\n{name}{extra}")
        lines.append(f"{'n':>6}{'cfl':>6}{'variant':>20}{'error':>11}{'wall [s]':>10}  Pareto")
        for r in sorted(rows, key=lambda r: r["wall_s"]):
            lines.append(f"{r['n']:>6}{r['cfl']:>6}{r.get('variant', ''):>20}{r['error']:>11.3e}"
                         f"{r['wall_s']:>10.3f}  {'*' if r['pareto'] else ''}")
        print("\n".join(lines[-len(rows) - 2:]), flush=True)
        results[name] = rows

    for name, f in (("bar_sin4", lambda n, cfl: setups.bar_pulse(n, cfl, power=4)),
                    ("plane_wave", lambda n, cfl: setups.plane_wave(n, cfl=cfl)[0])):
        rows = []
        for n in sizes:
            for cfl in cfls:
                err, wall = timed(f, n, cfl)
                rows.append(dict(n=n, cfl=cfl, error=err, wall_s=wall))
        table(name, rows, " (L2 velocity error; the pulse's amplitude is 1)")

    n_ref = 12800  # MOC cells
    (x_ref, v_ref, _), wall_ref = timed(moc.velocity_step, SB["L"], n_ref, 0.5 * SB["L"] / SB["c"],
                                        SB["E"], SB["rho"], SB["gamma"], SB["sy"], SB["V"])
    rows = []
    variants = (("compiled split", "compiled", "split"), ("compiled taylor", "compiled", "taylor"),
                ("reference split", "reference", "split"),
                ("reference taylor", "reference", "taylor"))
    for n in sizes[1:] if sizes[0] < 101 else sizes:
        for cfl in (0.5, 0.9):
            for label, backend, coupling in variants:
                (x, v), wall = timed(stiff_bar, n, cfl, backend, coupling)
                stride = n_ref // (n - 1)
                assert np.allclose(x, x_ref[::stride])
                diff = np.abs(v - v_ref[::stride]) / SB["V"]
                near = x <= 0.1
                rows.append(dict(n=n, cfl=cfl, variant=label, error=float(diff[near].max()),
                                 error_bar=float(diff.max()), wall_s=wall))
    table("stiff_bar", rows, f" (max |v - v_ref| / V within 0.1 m of the driven end; "
                             f"reference: characteristics, {n_ref} cells, {wall_ref:.1f} s)")
    lines.append("\nstiff_bar, the same error over the whole bar:")
    for r in rows:
        lines.append(f"{r['n']:>6}{r['cfl']:>6}{r['variant']:>20}{r['error_bar']:>11.3e}")

    meta = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
                machine=platform.processor() or platform.machine(), cores=os.cpu_count(),
                python=platform.python_version(), stiff_bar=dict(SB, n_ref=n_ref))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "accuracy_cost.json").write_text(json.dumps(dict(meta=meta, results=results), indent=1,
                                                       default=float))
    (OUT / "accuracy_cost.txt").write_text(f"# {meta['date']}, {meta['cores']} cores\n"
                                           + "\n".join(lines) + "\n")
    figure(results)


def figure(results):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 4.2))
    for ax, (name, rows) in zip(axes, results.items()):
        groups = sorted({(r["cfl"], r.get("variant", "")) for r in rows})
        for cfl, variant in groups:
            sel = sorted((r for r in rows if r["cfl"] == cfl and r.get("variant", "") == variant),
                         key=lambda r: r["n"])
            ax.loglog([r["wall_s"] for r in sel], [r["error"] for r in sel], "o-", ms=4,
                      label=f"{variant + ', ' if variant else ''}cfl {cfl}")
        front = sorted((r for r in rows if r["pareto"]), key=lambda r: r["wall_s"])
        ax.loglog([r["wall_s"] for r in front], [r["error"] for r in front], "k--", lw=1,
                  label="Pareto front")
        ax.set_title(name)
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel("error")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    FIG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIG, dpi=120)


if __name__ == "__main__":
    main()
