"""Why sigma_yy converges at first order on a free side, and what a
quadratic fit of the tangential velocity there changes (issue 9,
acceptance 3; docs/numerics.md, "The free side's tangential derivative").

At a real particle of a free side, step 2's velocity gradient is the
linear-consistent fit to the virtual particles of one side only.  For a
field with a mixed term ``c n t`` (``n`` along the outward normal, ``t``
along the side) the fit's tangential derivative at the side is off by
``c`` times the weighted mean normal offset of its stencil, about
``-0.53 d``: first order in the spacing ``d``.  The tangential stress
(``sigma_yy`` on ``x = 0.5``) is fed by that derivative.

This script runs the elastic half sample (examples/soil_elastic.toml with
the smooth load of benchmarks/fe_reference.py) at 21 x 41, 41 x 81 and
81 x 161, with ``[numerics] hourglass_strain = 0.3`` (the free side's
corner mode removed, so the side's own error can be seen), against one Q2
FE solution (tests/fe_oracle.py), for three settings of ``[numerics]
tangential_gradient`` (tsph_core/boundary.py, ``tangential_fit``):

* ``linear`` (the default);
* ``quadratic``: at the particles of the sides whose tangential velocity
  is free, the step-2 gradient of that velocity is a quadratic-consistent
  fit over the virtual particles within 3h, where that stencil is whole
  (three spacings or more from a corner), and next to a corner whose other
  side prescribes the component, the same fit over the virtual particles
  and the prescribed data within 4h (``boundary.corner_fit``);
* ``quadratic to the corners``: the 3h fit over the virtual particles on
  every such particle but the corner itself (a measurement, not an
  option).  The results file at b749c1e has the option before the corner
  fit, the whole stencils only;

and the first two at the defaults (``hourglass_strain = 0``), where the
corner mode dominates the errors.

It prints, for each variant, sigma_yy's error at the free side's
particles that the three lattices share (the pointwise order), the
relative RMS errors of issue 9's acceptance 3 and their rates, and the
share of sigma_yy's squared error that lies on the free column.

    python benchmarks/free_side_gradient.py [--fe-elements 80]

Writes benchmarks/results/free_side_gradient.{json,txt}.  About 5 minutes
with FE 80 x 160 on the 2-core machine, and 25 with FE 160 x 320 (its FE
took 1,084 s of them at 05:14 on 2026-12-25; the tsph runs about 4 min).
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import io
import json
import platform
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

import tsph_core as tsph
from tsph_core import boundary as bd

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from fe_reference import TIMES, fe_boundary, rms, tsph_case  # noqa: E402
from setups import Report  # noqa: E402

import fe_oracle as fo  # noqa: E402

OUT = Path(__file__).parent / "results"
LATTICES = (21, 41, 81)
KAPPA = 0.3
PROBES_Y = (0.1, 0.2, 0.3, 0.4, 0.5)  # on x = 0.5, shared by the three lattices
NAMES = ("u_x all", "u_x far", "v_y all", "v_y far", "sigma_yy off")


VARIANTS = ("linear", "quadratic", "quadratic to the corners")
#: (variant, hourglass_strain kappa): with the control, and at the defaults
RUNS = tuple((v, KAPPA) for v in VARIANTS) + (("linear", 0.0), ("quadratic", 0.0))


@contextlib.contextmanager
def variant_of(name: str):
    """``[numerics] tangential_gradient`` for ``name``; "quadratic to the
    corners" also takes the quadratic fit where its stencil is cut by a
    corner (``whole=False``), patched over ``boundary.tangential_closures``."""
    if name != "quadratic to the corners":
        yield name.split()[0]
        return
    original = bd.tangential_closures
    bd.tangential_closures = functools.partial(original, whole=False)
    try:
        yield "quadratic"
    finally:
        bd.tangential_closures = original


def run(variant: str, kappa: float, fe) -> dict:
    errors, probes, shares, first = {}, {}, {}, {}
    for nx in LATTICES:
        case = tsph_case("soil_elastic.toml", nx, max(TIMES))
        case.numerics.hourglass_strain = kappa
        with variant_of(variant) as option:
            case.numerics.tangential_gradient = option
            sim = tsph.Simulation(case)
        x, y = sim.real.x.T
        r = np.minimum(np.hypot(x - 0.5, y), np.hypot(x - 0.5, y - 1.0))
        every, far, off = np.ones(x.size, bool), r > 0.1, r > 0.05
        side = np.isclose(x, 0.5)
        column = np.flatnonzero(side)
        column = column[np.argsort(y[column])]
        at = [int(np.flatnonzero(side & np.isclose(y, yp))[0]) for yp in PROBES_Y]
        for k, t in enumerate(TIMES):
            sim.step(int(round(t / sim.dt)) - sim.step_count)
            U, V, S = fe.displacement_at(sim.real.x, k), fe.velocity_at(sim.real.x, k), \
                fe.stress_at(sim.real.x, k)
            u, v, s = sim.displacement[:, 0], sim.real.velocity[:, 1], sim.real.stress[:, 1]
            errors[nx, t] = (rms(u, U[:, 0], every), rms(u, U[:, 0], far), rms(v, V[:, 1], every),
                             rms(v, V[:, 1], far), rms(s, S[:, 1], off))
            scale = np.sqrt(np.mean(S[:, 1] ** 2))
            probes[nx, t] = [float(abs(s[i] - S[i, 1]) / scale) for i in at]
            sq = (s - S[:, 1]) ** 2
            shares[nx, t] = float(sq[off & side].sum() / sq[off].sum())
            first[nx, t] = float(u[column[1]] / U[column[1], 0])
    return dict(errors=errors, probes=probes, shares=shares, first=first)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fe-elements", type=int, default=80)
    args = parser.parse_args()
    say = Report()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        fe = fo.run(0.5, 1.0, args.fe_elements, 2 * args.fe_elements, boundary=fe_boundary(),
                    t_out=TIMES, density=2000.0, E=8e7, nu=0.3)
    say(f"free-side tangential gradient, {datetime.now():%Y-%m-%d %H:%M}, {platform.node()}; "
        f"FE {args.fe_elements} x {2 * args.fe_elements} in {time.perf_counter() - t0:.0f} s; "
        "compiled backend")
    results = {}
    for variant, kappa in RUNS:
        res = results[f"{variant}, hourglass_strain {kappa:g}"] = run(variant, kappa, fe)
        for t in TIMES:
            say(f"\n{variant}, hourglass_strain = {kappa:g}, t = {t:g} s")
            say("  |sigma_yy - FE| / rms(FE) on x = 0.5 at y = "
                + ", ".join(f"{yp:g}" for yp in PROBES_Y) + " m")
            for nx in LATTICES:
                say(f"    {nx:3d} x {2 * nx - 1:3d}: "
                    + " ".join(f"{e:.2e}" for e in res["probes"][nx, t])
                    + f"   free column's share of sigma_yy's squared error "
                      f"{res['shares'][nx, t]:.2f}; u_x(0.5, h) / FE {res['first'][nx, t]:.3f}")
            for a, b in zip(LATTICES, LATTICES[1:]):
                pw = np.log2(np.array(res["probes"][a, t]) / np.array(res["probes"][b, t]))
                say(f"    pointwise rate {a} -> {b}: " + " ".join(f"{p:5.2f}" for p in pw))
            for nx in LATTICES:
                say(f"    RMS {nx:3d}: " + "  ".join(f"{n} {e:.3e}"
                                                   for n, e in zip(NAMES, res["errors"][nx, t])))
            for a, b in zip(LATTICES, LATTICES[1:]):
                say(f"    rates {a} -> {b}: " + "  ".join(
                    f"{n} {np.log2(res['errors'][a, t][j] / res['errors'][b, t][j]):.2f}"
                    for j, n in enumerate(NAMES)))
    OUT.mkdir(exist_ok=True)
    meta = dict(date=datetime.now().isoformat(timespec="seconds"), machine=platform.node(),
                cpu=platform.processor(), fe_elements=args.fe_elements, runs=RUNS,
                lattices=LATTICES, times=TIMES, probes_y=PROBES_Y, names=NAMES)
    flat = {v: {key: {f"{nx}@{t:g}": val for (nx, t), val in d.items()} for key, d in r.items()}
            for v, r in results.items()}
    (OUT / "free_side_gradient.json").write_text(json.dumps(dict(meta=meta, results=flat),
                                                            indent=1))
    say.write(OUT / "free_side_gradient.txt")


if __name__ == "__main__":
    main()
