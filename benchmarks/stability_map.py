"""Stability map of the linear-elastic scheme over Courant number and h_factor.

For every (dim, h_factor, cfl, boundary set) two measurements, at the default
filter_strength (0.1, so eps = 0.1 * cfl) with the boundary closure on:

(a) ``radius - 1``: the spectral radius of the one-step matrix
    (tsph_core.stability.step_matrix) minus 1, on the small set-up of
    benchmarks/stability.py and tests/test_stability.py (linear elastic,
    E = rho = 1, nu = 0.3, 21-particle bar, 13 x 13 lattice);
(b) ``E/E0``: kinetic + strain energy after 20,000 steps over its initial
    value, on a larger set-up (81-particle bar, 21 x 21 lattice), started
    from a seeded random velocity and stress (np.random.default_rng(0),
    normal, then the boundary values imposed, as tests/test_stability.py
    does).  A NumericalFailure is recorded as "blow-up at step k".  (b) is
    skipped where (a) already gives radius - 1 > 1e-3 (clearly unstable):
    "skipped: unstable by (a)".

A point is *stable* when radius - 1 <= 1e-10 and E/E0 <= 1 + 1e-10.

cfl runs over (0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.1, 1.2, 1.5) and h_factor over
(0.8, 1.0, 1.2, 1.5), past the case file's accepted ranges (validated with
``force``).  The Courant number is taken exactly: the end time is set to a
whole number of steps of dt = cfl * spacing / c (Simulation otherwise rounds
dt down to reach time.end, e.g. to 0.484 for 0.5 on the 13 x 13 lattice).
Numba runs on one thread (reproducible, undisturbed timings).

Prints one table per dim (rows h_factor, cfl; columns the four boundary sets:
radius - 1, E/E0 and a flag, ``s`` stable, ``U`` unstable, ``!`` error), the
largest cfl at which all four sets are stable for each h_factor, and the
accepted rectangle recommended (the cfl and h_factor ranges in which every
point is stable in both dims).  Writes benchmarks/results/stability_map.json
(one row per point) and .txt (the printed output) and
docs/figures/stability_map.png (per dim: cfl x h_factor, coloured by the
worst boundary set's log10(max(radius - 1, 1e-16)), stable cells ringed, the
default (cfl 0.5, h 1.0) boxed).

    python benchmarks/stability_map.py [--quick]

``--quick`` (a smoke run: cfl 0.5, 0.9, 1.2, h_factor 1.0, 1.5, 2,000 steps)
writes its outputs to the system temporary directory, not over the results.
The full map takes about 25 minutes (one Numba thread, a shared 2-core machine).
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import tsph_core as tsph
from tsph_core.case import Numerics
from tsph_core.simulation import NumericalFailure
from tsph_core.stability import spectral_radius, step_matrix

sys.path.insert(0, str(Path(__file__).parent))
from setups import BOUNDARY_SETS, boundary_set, elastic_case  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
FIG = ROOT / "docs" / "figures" / "stability_map.png"

CFLS = (0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.1, 1.2, 1.5)
H_FACTORS = (0.8, 1.0, 1.2, 1.5)
QUICK_CFLS, QUICK_H = (0.5, 0.9, 1.2), (1.0, 1.5)
STEPS, QUICK_STEPS, CHUNK = 20_000, 2_000, 1_000
FILTER = Numerics.model_fields["filter_strength"].default
DEFAULT = (0.5, 1.0)           # (cfl, h_factor) of the case file's defaults
TOL = 1e-10                    # stability tolerance on radius - 1 and E/E0 - 1
SKIP_ABOVE = 1e-3              # radius - 1 beyond which (b) is not run
SMALL, LARGE = dict(n=13, n_bar=21), dict(n=21, n_bar=81)


def make_sim(dim, bset, cfl, h_factor, size):
    """A Simulation at exactly Courant number ``cfl`` and ``h_factor``."""
    # the map looks past the accepted ranges it sets: force
    # the scheme's map, without the hourglass-strain control that "auto"
    # runs on elastic lattices (its own limits: docs/stability.md)
    case = elastic_case(dim, boundary_set(bset, dim), cfl=cfl, h_factor=h_factor, threads=1,
                        force=True, hourglass_strain=0.0, **size)
    # Simulation rounds dt down so that time.end is a whole number of steps;
    # set time.end to one so that the Courant number is the one asked for.
    probe = tsph.Simulation(case)
    dt = cfl * probe.scene.spacing / probe.wave_speed
    case.time.end = max(1, round(case.time.end / dt)) * dt
    sim = tsph.Simulation(case)
    assert abs(sim.courant - cfl) < 1e-9, (sim.courant, cfl)
    return sim


def total_energy(sim):
    e = sim.energy()
    return e["kinetic"] + e["strain"]


def measure(dim, bset, cfl, h_factor, steps):
    row = {"dim": dim, "h_factor": h_factor, "cfl": cfl, "boundary": bset,
           "filter_strength": FILTER, "boundary_closure": True, "steps": steps,
           "radius_minus_one": None, "energy_ratio": None, "energy_outcome": None,
           "error": None}
    t0 = time.perf_counter()
    # (a) spectral radius of the one-step map on the small set-up
    try:
        sim = make_sim(dim, bset, cfl, h_factor, SMALL)
        row["radius_minus_one"] = spectral_radius(step_matrix(sim)) - 1
    except Exception as exc:  # noqa: BLE001 - the outcome is the error
        row["error"] = f"(a) {type(exc).__name__}: {exc}"
    # (b) energy after `steps` steps from a seeded random start, larger set-up
    r1 = row["radius_minus_one"]
    if r1 is not None and r1 > SKIP_ABOVE:
        row["energy_outcome"] = "skipped: unstable by (a)"
    else:
        try:
            sim = make_sim(dim, bset, cfl, h_factor, LARGE)
            rng = np.random.default_rng(0)
            r = sim.real
            r.velocity[:] = rng.normal(size=r.velocity.shape)
            r.stress[:] = rng.normal(size=r.stress.shape)
            sim.boundary.impose(0.0, r.velocity, r.stress)
            e0 = total_energy(sim)
            try:
                while sim.step_count < steps:
                    sim.step(min(CHUNK, steps - sim.step_count))
                row["energy_ratio"] = total_energy(sim) / e0
                row["energy_outcome"] = f"{row['energy_ratio']:.6e}"
            except NumericalFailure as exc:
                row["energy_outcome"] = f"blow-up at step {exc.step}"
        except Exception as exc:  # noqa: BLE001
            row["energy_outcome"] = f"error: {type(exc).__name__}: {exc}"
            row["error"] = ((row["error"] + "; ") if row["error"] else "") + \
                f"(b) {type(exc).__name__}: {exc}"
    er = row["energy_ratio"]
    row["stable"] = bool(r1 is not None and r1 <= TOL and er is not None and er <= 1 + TOL)
    row["seconds"] = time.perf_counter() - t0
    return row


def flag(row):
    if row["error"]:
        return "!"
    return "s" if row["stable"] else "U"


def energy_cell(row):
    o = row["energy_outcome"] or ""
    if row["energy_ratio"] is not None:
        return f"{row['energy_ratio']:.3e}"
    if o.startswith("blow-up"):
        return "blow@" + o.rsplit(" ", 1)[1]
    if o.startswith("skipped"):
        return "skipped"
    return "error"


def table(rows, dim, cfls, hs):
    sets = list(BOUNDARY_SETS)
    w = 22
    lines = [f"dim {dim}: radius - 1 (small set-up), E/E0 (large set-up), s stable / U unstable / ! error",
             f"{'h':>4} {'cfl':>4} | " + " | ".join(f"{b:^{w}}" for b in sets) + " | all",
             f"{'':>4} {'':>4} | " + " | ".join(f"{'r-1':>9} {'E/E0':>10} f"[:w].rjust(w) for _ in sets)
             + " |"]
    by = {(r["h_factor"], r["cfl"], r["boundary"]): r for r in rows if r["dim"] == dim}
    for h in hs:
        for c in cfls:
            cells, ok = [], True
            for b in sets:
                r = by[(h, c, b)]
                rad = "error" if r["radius_minus_one"] is None else f"{r['radius_minus_one']:+.1e}"
                cells.append(f"{rad:>9} {energy_cell(r):>10} {flag(r)}")
                ok &= r["stable"]
            lines.append(f"{h:>4} {c:>4} | " + " | ".join(f"{x:>{w}}" for x in cells)
                         + f" | {'yes' if ok else 'no'}")
        lines.append("")
    return lines


def all_stable(rows, dim, h, c):
    return all(r["stable"] for r in rows
               if r["dim"] == dim and r["h_factor"] == h and r["cfl"] == c)


def summary(rows, cfls, hs):
    lines = ["largest cfl at which all four boundary sets are stable "
             "(and the largest cfl up to which every smaller swept cfl is stable too):"]
    for dim in (1, 2):
        for h in hs:
            ok = [c for c in cfls if all_stable(rows, dim, h, c)]
            upto = None
            for c in cfls:
                if not all_stable(rows, dim, h, c):
                    break
                upto = c
            lines.append(f"  dim {dim}, h_factor {h}: largest stable cfl {max(ok) if ok else 'none'}"
                         f"; stable for every cfl <= {upto if upto is not None else '(none: ' + str(cfls[0]) + ' fails)'}"
                         + (f"; stable at {ok}" if ok and ok != [c for c in cfls if c <= max(ok)] else ""))
    # the largest grid rectangle (contiguous in cfl and h_factor) stable in both
    # dims, preferring one holding the default, then more cells, then wider cfl
    both = {(h, c): all_stable(rows, 1, h, c) and all_stable(rows, 2, h, c) for h in hs for c in cfls}
    best = None
    for i0 in range(len(hs)):
        for i1 in range(i0, len(hs)):
            for j0 in range(len(cfls)):
                for j1 in range(j0, len(cfls)):
                    if not all(both[(hs[i], cfls[j])] for i in range(i0, i1 + 1)
                               for j in range(j0, j1 + 1)):
                        continue
                    has_default = hs[i0] <= DEFAULT[1] <= hs[i1] and cfls[j0] <= DEFAULT[0] <= cfls[j1]
                    key = (has_default, (i1 - i0 + 1) * (j1 - j0 + 1), j1 - j0, i1 - i0)
                    if best is None or key > best[0]:
                        best = (key, (hs[i0], hs[i1]), (cfls[j0], cfls[j1]))
    if best is None:
        lines.append("recommended accepted rectangle: none (no point stable in both dims)")
    else:
        (has_default, ncell, _, _), (hlo, hhi), (clo, chi) = best
        lines.append(f"recommended accepted rectangle (every swept point stable in both dims): "
                     f"{clo} <= cfl <= {chi}, {hlo} <= h_factor <= {hhi}  ({ncell} grid points"
                     f"{'' if has_default else ', NOT containing the default'}; between swept "
                     "values untested)")
    disagree = [r for r in rows if r["radius_minus_one"] is not None and (
        (r["radius_minus_one"] <= TOL) != (r["energy_ratio"] is not None and r["energy_ratio"] <= 1 + TOL))
        and not (r["energy_outcome"] or "").startswith("skipped")]
    lines.append(f"points where (a) and (b) disagree: {len(disagree)}")
    for r in disagree:
        lines.append(f"  dim {r['dim']} h {r['h_factor']} cfl {r['cfl']} {r['boundary']}: "
                     f"radius - 1 = {r['radius_minus_one']:+.2e}, E/E0 = {r['energy_outcome']}")
    return lines


def figure(rows, cfls, hs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    vmin, vmax = -16, 0
    for ax, dim in zip(axes, (1, 2)):
        z = np.full((len(hs), len(cfls)), np.nan)
        for i, h in enumerate(hs):
            for j, c in enumerate(cfls):
                rs = [r["radius_minus_one"] for r in rows
                      if r["dim"] == dim and r["h_factor"] == h and r["cfl"] == c]
                rs = [x for x in rs if x is not None]
                if rs:
                    z[i, j] = np.log10(max(max(rs), 1e-16))
        cmap = plt.get_cmap("viridis").copy()
        cmap.set_bad("lightgrey")
        im = ax.imshow(np.ma.masked_invalid(z), origin="lower", cmap=cmap, vmin=vmin, vmax=vmax,
                       aspect="auto")
        for i, h in enumerate(hs):
            for j, c in enumerate(cfls):
                if np.isfinite(z[i, j]):
                    ax.text(j, i - 0.32, f"{10 ** z[i, j]:.0e}" if z[i, j] > -16 else "<=1e-16",
                            ha="center", va="center", fontsize=7,
                            color="white" if z[i, j] < -8 else "black")
                if all_stable(rows, dim, h, c):
                    ax.plot(j, i, "o", mfc="none", mec="white", ms=14, mew=2)
                elif np.isfinite(z[i, j]) and z[i, j] <= np.log10(TOL):
                    ax.plot(j, i, "x", color="white", ms=9, mew=2)  # (a) passes, (b) fails
        jd, id_ = cfls.index(DEFAULT[0]), hs.index(DEFAULT[1])
        ax.add_patch(Rectangle((jd - 0.5, id_ - 0.5), 1, 1, fill=False, ec="red", lw=2.5))
        ax.set_xticks(range(len(cfls)), [str(c) for c in cfls])
        ax.set_yticks(range(len(hs)), [str(h) for h in hs])
        ax.set_xlabel("cfl")
        ax.set_ylabel("h_factor")
        ax.set_title(f"{dim}D: worst boundary set, log10(max(radius - 1, 1e-16))", fontsize=10)
    fig.colorbar(im, ax=axes, label="log10(max(radius - 1, 1e-16))")
    fig.suptitle(f"Stability map (filter {FILTER}, closure on). o: stable (radius - 1 <= 1e-10 and "
                 "E/E0 <= 1 + 1e-10); x: radius passes, energy fails; red box: default", fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true",
                    help="cfl 0.5, 0.9, 1.2, h 1.0, 1.5, 2,000 steps; outputs to the temp dir")
    a = ap.parse_args()
    cfls, hs, steps = (QUICK_CFLS, QUICK_H, QUICK_STEPS) if a.quick else (CFLS, H_FACTORS, STEPS)
    if a.quick:
        out = Path(tempfile.gettempdir())
        js, txt, fig = (out / "stability_map_quick.json", out / "stability_map_quick.txt",
                        out / "stability_map_quick.png")
    else:
        js, txt, fig = OUT / "stability_map.json", OUT / "stability_map.txt", FIG
    t0 = time.perf_counter()
    rows = []
    n = 2 * len(hs) * len(cfls) * len(BOUNDARY_SETS)
    for dim in (1, 2):
        for h in hs:
            for c in cfls:
                for b in BOUNDARY_SETS:
                    r = measure(dim, b, c, h, steps)
                    rows.append(r)
                    rad = "error" if r["radius_minus_one"] is None else f"{r['radius_minus_one']:+.2e}"
                    print(f"[{len(rows)}/{n}] dim {dim} h {h} cfl {c} {b:>8}: r-1 {rad}, "
                          f"E/E0 {r['energy_outcome']}, {flag(r)} ({r['seconds']:.1f} s)"
                          + (f"  {r['error']}" if r["error"] else ""), flush=True)
    wall = time.perf_counter() - t0
    head = [f"# {datetime.datetime.now().isoformat(timespec='seconds')}, {platform.node()}, "
            f"numba threads 1; filter_strength {FILTER}, boundary closure on; (a) 21-bar / 13 x 13, "
            f"(b) {steps} steps on 81-bar / 21 x 21 from rng(0); stable: radius - 1 <= {TOL:g} "
            f"and E/E0 <= 1 + {TOL:g}", ""]
    lines = head + table(rows, 1, cfls, hs) + table(rows, 2, cfls, hs) + summary(rows, cfls, hs) \
        + [f"wall time {wall:.0f} s ({wall / 60:.1f} min)"]
    text = "\n".join(lines)
    print("\n" + text)
    js.parent.mkdir(parents=True, exist_ok=True)
    js.write_text(json.dumps(rows, indent=1))
    txt.write_text(text + "\n")
    figure(rows, list(cfls), list(hs), fig)
    print(f"wrote {js}, {txt}, {fig}")


if __name__ == "__main__":
    main()
