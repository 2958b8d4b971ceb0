"""Where the first row's early excess comes from.  (Issue 9, acceptance 2.)

The elastic half sample of benchmarks/fe_reference.py (the top loaded
C^2-smoothly to 1 m/s by 0.05 s), at 21 x 41, 41 x 81 and 81 x 161, against
the FE oracle (tests/fe_oracle.py) on twice as many elements per side (40 x 80
to 160 x 320 Q9, whose nodes include every particle): u_x at the first particle
above the fixed corner, (0.5, h), and at the second, (0.5, 2h), tsph / FE,
at t = 0.01 ... 0.04 s, at the defaults and with the filter off, for cfl
0.75 (the default), 0.5 and 0.25 (0.75 only at 81 x 161), and 0.12 at 21 x 41.

Two questions: whether the excess is the time discretisation's (it would
shrink with the step) or the spatial scheme's (it stays as dt -> 0), and
whether it is a fixed function of physical time (a field the lattice does
not resolve) or of time in units of h / c (a transient whose duration
shrinks with the spacing).

    python benchmarks/corner_transient.py [--report]

``--report`` rebuilds the text from the JSON without running anything.  The
text ends with the default runs on one axis: the time since the first
disturbance from the top reached the base, ``t - H / c`` (H = 1 m, c the
plane-stress P-wave speed), in units of ``h / c``.

Writes benchmarks/results/corner_transient.json and .txt.  Time: FE 5 s at
40 x 80, 26 s at 80 x 160 and a few minutes at 160 x 320; each tsph run a few seconds (this
2-core machine).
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
TIMES = (0.01, 0.02, 0.03, 0.04)
#: lattice nx -> the Courant numbers run there (None: the example's, 0.75)
CFLS = {21: (None, 0.5, 0.25, 0.12), 41: (None, 0.5, 0.25), 81: (None,)}
FILTERS = (0.1, 0.0)


def ratios(nx, fe, cfl, filter_strength):
    """``(courant, [(t, first / FE, second / FE), ...])`` for one run."""
    case = tsph_case("soil_elastic.toml", nx, max(TIMES), cfl=cfl)
    case.numerics.filter_strength = filter_strength
    sim = tsph.Simulation(case)
    x, y = sim.real.x.T
    low, _ = column(x, y)
    rows = []
    for k, t in enumerate(TIMES):
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        u = fe.displacement_at(sim.real.x, k)
        rows.append((float(sim.time), float(sim.displacement[low[0], 0] / u[low[0], 0]),
                     float(sim.displacement[low[1], 0] / u[low[1], 0])))
    return float(sim.courant), rows


#: the plane-stress P-wave speed of the example's material [m/s] and its height [m]
C_P = float(np.sqrt(8e7 / (2000.0 * (1 - 0.3 ** 2))))
HEIGHT = 1.0


def collapse(runs):
    """The default runs' first-row ratios against ``tau = (t - H / c) c / h``,
    sorted by tau: ``[(tau, nx, t, ratio), ...]``."""
    rows = []
    for r in runs:
        if abs(r["courant"] - 0.75) < 0.01 and r["filter_strength"] == 0.1:
            h = 0.5 / (r["nx"] - 1)
            rows += [((x["t"] - HEIGHT / C_P) * C_P / h, r["nx"], x["t"], x["first"])
                     for x in r["rows"]]
    return sorted(rows)


def collapse_lines(runs):
    lines = ["the defaults against tau = (t - H / c) c / h (H = 1 m, c = "
             f"{C_P:.1f} m/s): tau, lattice, t [s], u_x at (0.5, h) / FE"]
    lines += [f"{tau:8.1f}  {nx} x {2 * nx - 1:<4} {t:5.2f}  {a:6.3f}"
              for tau, nx, t, a in collapse(runs)]
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--report", action="store_true",
                    help="rebuild the text from benchmarks/results/corner_transient.json")
    args = ap.parse_args()
    res = ROOT / "benchmarks" / "results"
    if args.report:
        out = json.loads((res / "corner_transient.json").read_text())
        lines = (res / "corner_transient.txt").read_text().splitlines()
        lines = lines[:next((k for k, ln in enumerate(lines) if ln.startswith("the defaults")),
                            len(lines))]
        text = "\n".join(lines + collapse_lines(out["runs"])) + "\n"
        print(text)
        (res / "corner_transient.txt").write_text(text)
        return
    out = {"meta": {"date": datetime.now().isoformat(timespec="seconds"),
                    "machine": platform.machine(), "times_s": list(TIMES)}, "runs": []}
    lines = [f"# {out['meta']['date']}: elastic half sample against FE on twice the "
             "elements per side; u_x at (0.5, h) / FE, and at (0.5, 2h) / FE in brackets"]
    for nx, cfls in CFLS.items():
        t0 = time.perf_counter()
        fe = elastic_fe(2 * (nx - 1), times=TIMES)
        lines.append(f"{nx} x {2 * nx - 1} against FE {2 * (nx - 1)} x {4 * (nx - 1)} "
                     f"({time.perf_counter() - t0:.0f} s of FE); h = {0.5 / (nx - 1)} m")
        lines.append(f"{'cfl':>6} {'filter':>6}" + "".join(f"{t:>17.2f}" for t in TIMES))
        for cfl in cfls:
            for filt in FILTERS:
                courant, rows = ratios(nx, fe, cfl, filt)
                out["runs"].append({"nx": nx, "courant": courant, "filter_strength": filt,
                                    "rows": [dict(t=t, first=a, second=b) for t, a, b in rows]})
                lines.append(f"{courant:6.3f} {filt:6.2f}"
                             + "".join(f"  {a:6.3f} ({b:5.3f})" for _, a, b in rows))
                print(lines[-1], flush=True)
    text = "\n".join(lines + collapse_lines(out["runs"])) + "\n"
    print(text)
    (res / "corner_transient.txt").write_text(text)
    (res / "corner_transient.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
