"""The free side's stress datum at a held corner, in the boundary closure.

A measured alternative, not the shipped scheme.  At a corner particle where
a free (or loaded) side meets a side that prescribes a velocity, the free
side's traction data (sigma . n = 0) both are imposed and close the step-2
gradient fits around the corner (tsph_core.boundary.build_closures).  Here
the variant "drop" leaves those data out of the closure (they are still
imposed); "shear" leaves out only the shear datum, sigma_xy, "normal" only
the normal one; "shear xW" keeps the shear datum at W times a virtual
particle's fitting weight (W = 1: shipped); "shear dx" and "shear dy" keep
it only in the fit of d sigma_xy / dx (the v_y equation) or of
d sigma_xy / dy (the v_x equation).  Where a
clamped base meets a free side the field is singular and the base carries
shear up to the corner, so the free side's zero there is not the value of
the field the fits represent.

Measured, each against the FE oracle (tests/fe_oracle.py):

* elastic half sample, 21 x 41, u_x at the first particle above the fixed
  corner / FE 40 x 80, at 0.01-0.6 s, and the largest |ratio - 1| over the
  first five particles by each corner (issue 9 acceptances 1 and 2);
* the same at 41 x 81 and 81 x 161 at t = 0.1 s against FE 80 x 160: the
  relative RMS errors and the rates between the two (acceptance 3);
* soil_half at gamma = 2, 21 x 41, to 0.1 s against FE 20 x 40: the band
  summary of benchmarks/fe_reference.py (acceptance 6).

    python benchmarks/corner_datum.py [--variants NAME ...] [--out NAME]

Writes benchmarks/results/NAME.json and .txt (default corner_datum).  Time:
about 4 minutes for the default three variants on this 2-core machine
(2026-12-25, 13:53-13:57); the eight of results/corner_datum_weight.txt,
``--variants shipped drop shear normal "shear x0.5" "shear x0.25" "shear dx"
"shear dy" --out corner_datum_weight``, about 6 minutes.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import platform
from dataclasses import replace
from datetime import datetime
from pathlib import Path

import numpy as np

import tsph_core as tsph
from tsph_core import boundary
from fe_reference import (band_line, band_summary, column, elastic_fe, rms, tsph_case,
                          viscoplastic)

ROOT = Path(__file__).parents[1]
VARIANTS = ("shipped", "drop", "shear")
GROWTH_TIMES = (0.01, 0.02, 0.04, 0.1, 0.2, 0.4, 0.6)
RATE_TIME = 0.1


def _corner_data(velocity, traction):
    """``(constraint, corner, shear)`` for each traction constraint of a side
    that prescribes no velocity: its particles where another side prescribes
    one, and whether it is the shear datum (``corner`` is None on a side that
    prescribes a velocity)."""
    held = {vc.side for vc in velocity}
    for tc in traction:
        normal = int(np.flatnonzero(boundary.NORMALS[tc.side][:2])[0])
        if tc.side in held:
            yield tc, None, tc.component != normal
            continue
        others = [vc.indices for vc in velocity if vc.side != tc.side]
        corner = np.intersect1d(tc.indices, np.concatenate(others)) if others else \
            np.zeros(0, dtype=tc.indices.dtype)
        yield tc, corner, tc.component != normal


def _without_corner_data(velocity, traction, which="both"):
    """The traction constraints less the corner particles of a side that
    prescribes no velocity, where another side prescribes one: both its
    data there, or only the shear or the normal one (``which``)."""
    out = []
    for tc, corner, shear in _corner_data(velocity, traction):
        # "shear" keeps the normal datum, "normal" the shear one, "both" neither
        kept = {"shear": not shear, "normal": shear}.get(which, False)
        if corner is None or kept:
            out.append(tc)
        else:
            out.append(replace(tc, indices=tc.indices[~np.isin(tc.indices, corner)]))
    return out


def _corner_shear_weights(scene, velocity, traction, weight):
    """``datum_weight`` of :func:`tsph_core.boundary.build_closures`: ``weight``
    on the shear datum of a side that prescribes no velocity, at its corner
    particles where another side prescribes one."""
    return {(scene.dim + tc.stress_index, int(i)): weight
            for tc, corner, shear in _corner_data(velocity, traction)
            if corner is not None and shear for i in corner}


def _shear_components(scene, velocity, traction):
    """The closure components of those shear data (sigma_xy's, whatever the
    hypothesis's component order)."""
    return {scene.dim + tc.stress_index
            for tc, corner, shear in _corner_data(velocity, traction)
            if corner is not None and shear and corner.size}


def _one_derivative(with_datum, without, n_virtual, axis):
    """The closure ``with_datum`` whose gradient is its own along ``axis`` and
    ``without``'s (the same closure less a datum) along the other axis, over
    the union of their neighbours (a neighbour one of them lacks weighs 0)."""
    a, b = with_datum.operator, without.operator
    assert np.array_equal(with_datum.rows, without.rows)
    position = {int(p): k for k, p in enumerate(with_datum.known)}
    ptr, cols, interp, grad = [0], [], [], []
    for r in range(with_datum.rows.size):
        ka, kb = slice(a.indptr[r], a.indptr[r + 1]), slice(b.indptr[r], b.indptr[r + 1])
        own = {int(c): (g, w) for c, g, w in zip(a.indices[ka], a.grad[ka], a.interp[ka])}
        # b's columns in a's numbering: the virtual particles, then a's data
        other = {(int(c) if c < n_virtual else n_virtual + position[int(without.known[c - n_virtual])]): g
                 for c, g in zip(b.indices[kb], b.grad[kb])}
        for c in sorted(own.keys() | other.keys()):
            g = np.array(other.get(c, np.zeros(a.grad.shape[1])), dtype=float)
            g[axis] = own[c][0][axis] if c in own else 0.0
            cols.append(c)
            grad.append(g)
            interp.append(own[c][1] if c in own else 0.0)
        ptr.append(len(cols))
    op = replace(a, indptr=np.array(ptr, dtype=np.int64), indices=np.array(cols, dtype=np.int64),
                 interp=np.array(interp), grad=np.array(grad), positive=None)
    return replace(with_datum, operator=op)


@contextlib.contextmanager
def variant(name):
    """The scheme with ``name``'s closure (the shipped one for "shipped"):
    "drop" (both data left out), "shear" or "normal" (that one only),
    "shear xW", the corner shear datum at fitting weight W (0 < W; 1 is
    "shipped"), or "shear dx" / "shear dy", the shear datum kept only in the
    fit of d sigma_xy / dx (the v_y equation) / d sigma_xy / dy (v_x)."""
    if name == "shipped":
        yield
        return
    shipped = boundary.build_closures

    def closures(scene, velocity, traction):
        if name.startswith("shear x"):
            weight = float(name.removeprefix("shear x"))
            return shipped(scene, velocity, traction,
                           _corner_shear_weights(scene, velocity, traction, weight))
        if name in ("shear dx", "shear dy"):
            kept = shipped(scene, velocity, traction)
            less = shipped(scene, velocity, _without_corner_data(velocity, traction, "shear"))
            shear, axis = _shear_components(scene, velocity, traction), "xy".index(name[-1])
            return [_one_derivative(a, b, scene.virtual.n, axis) if a.component in shear else a
                    for a, b in zip(kept, less)]
        return shipped(scene, velocity, _without_corner_data(velocity, traction, name))

    boundary.build_closures = closures
    try:
        yield
    finally:
        boundary.build_closures = shipped


def growth(fe):
    """u_x at (0.5, h) / FE and the largest |ratio - 1| over ten particles."""
    rows = []
    case = tsph_case("soil_elastic.toml", 21, max(GROWTH_TIMES))
    sim = tsph.Simulation(case)
    x, y = sim.real.x.T
    low, high = column(x, y)
    ten = np.concatenate([low[:5], high[:5]])
    for k, t in enumerate(GROWTH_TIMES):
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        u = fe.displacement_at(sim.real.x, k)
        ratio = sim.displacement[ten, 0] / u[ten, 0]
        rows.append({"t": t, "first": float(ratio[0]), "worst": float(np.abs(ratio - 1).max())})
    return rows


def errors(fe, nx):
    case = tsph_case("soil_elastic.toml", nx, RATE_TIME)
    sim = tsph.Simulation(case)
    sim.step(sim.n_steps)
    pts = sim.real.x
    x, y = pts.T
    r = np.minimum(np.hypot(x - 0.5, y), np.hypot(x - 0.5, y - 1.0))
    u, v, s = fe.displacement_at(pts, 0), fe.velocity_at(pts, 0), fe.stress_at(pts, 0)
    every = np.ones(x.size, dtype=bool)
    return {"ux_all": rms(sim.displacement[:, 0], u[:, 0], every),
            "ux_far": rms(sim.displacement[:, 0], u[:, 0], r > 0.1),
            "vy_all": rms(sim.real.velocity[:, 1], v[:, 1], every),
            "vy_far": rms(sim.real.velocity[:, 1], v[:, 1], r > 0.1),
            # the free side alone, away from the corners: where leaving out
            # the corner's shear datum puts its far-field error
            "vy_side_far": rms(sim.real.velocity[:, 1], v[:, 1], (r > 0.1) & np.isclose(x, 0.5)),
            "syy_off": rms(sim.real.stress[:, 1], s[:, 1], r > 0.05)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS),
                    help='of "shipped", "drop", "shear", "normal", "shear xW", "shear dx" '
                         'and "shear dy" (default: the first three)')
    ap.add_argument("--out", default="corner_datum",
                    help="results name under benchmarks/results (default: corner_datum)")
    args = ap.parse_args(argv)
    out = {"meta": {"date": datetime.now().isoformat(timespec="seconds"),
                    "machine": platform.machine()}, "variants": {}}
    fe_growth = elastic_fe(40, GROWTH_TIMES)
    fe_rates = elastic_fe(80, (RATE_TIME,))
    lines = [f"# {out['meta']['date']}: the free side's stress datum at a held corner"]
    for name in args.variants:
        with variant(name):
            g = growth(fe_growth)
            err = {nx: errors(fe_rates, nx) for nx in (41, 81)}
            rates = {k: float(np.log2(err[41][k] / err[81][k])) for k in err[41]}
            vp = band_summary(viscoplastic(2.0, 21, 20))
        out["variants"][name] = {"growth": g, "errors": err, "rates": rates, "gamma2_21": vp}
        lines += [f"\n{name}",
                  "  21 x 41 against FE 40 x 80, u_x at (0.5, h) / FE (worst of ten): "
                  + "  ".join(f"{r['t']:.2f} s {r['first']:.3f} ({r['worst']:.2f})" for r in g),
                  f"  against FE 80 x 160 at {RATE_TIME} s, 41 x 81 / 81 x 161 and the rate: "
                  + "; ".join(f"{k} {err[41][k]:.3g} / {err[81][k]:.3g} ({rates[k]:.2f})"
                              for k in rates),
                  "  soil_half, gamma = 2, 21 x 41 against FE 20 x 40 (FE in brackets): "
                  + band_line(vp)]
        print("\n".join(lines[-4:]), flush=True)
    text = "\n".join(lines) + "\n"
    res = ROOT / "benchmarks" / "results"
    (res / f"{args.out}.txt").write_text(text)
    (res / f"{args.out}.json").write_text(json.dumps(out, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
