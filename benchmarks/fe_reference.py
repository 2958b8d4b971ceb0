"""tsph against the independent finite-element oracle (tests/fe_oracle.py).

The half soil sample of examples/soil_elastic.toml and soil_half.toml, with
the top loaded C^2-smoothly, v_y(t) = -1 m/s * S(t / 0.05 s), S the
smootherstep 6s^5 - 15s^4 + 10s^3 (a table time function with 2,000
intervals in tsph), so that no load kink caps the rates.  The FE solution
(Q9, lumped mass, central differences) runs on a mesh whose nodes include
every tsph particle, and is sampled there.

Elastic part (issue 9 acceptance 1 and 3):

* u_x at the first five particles of the free side x = 0.5 above the fixed
  corner and below the loaded corner, tsph / FE, at t = 0.1 and 0.2 s;
* relative RMS errors of u_x and v_y over all particles, and over those
  farther than 0.1 m from the two singular corners (0.5, 0) and (0.5, 1),
  and of sigma_yy over those farther than 0.05 m, with the observed rates
  between successive lattices.

Viscoplastic part (``--gamma 2``, acceptance 6; ``--gamma 20``, the seed's
case): the bands, sigma_yy probes, external work, dissipation, energy
balance and the share of points in the tension cut-off of soil_half at
t = 0.1 s, tsph nx x (2 nx - 1) against FE (nx - 1) x (2 nx - 2) Q9
elements, whose nodes are twice as dense as the particles (21 x 41 by
default; ``--lattices 21 41`` adds 41 x 81).

    python benchmarks/fe_reference.py [--lattices 21 41 81] [--fe-elements 80]
    python benchmarks/fe_reference.py --hourglass-strain 0.3 --lattices 21 41 81 \
        --fe-elements 160
    python benchmarks/fe_reference.py --gamma 2 [--lattices 21 41] [--follow]

Writes benchmarks/results/fe_reference.json (elastic; with
``--hourglass-strain``, that control on, fe_reference_hourglass_strain.json
and .txt) or
fe_reference_gamma2.json (a list, one entry per lattice; with ``--follow``,
``free_side = "follow"``, fe_reference_gamma2_follow.json).  Times: FE 40 x 80
elements elastic about 15 s; tsph 41 x 81 to 0.2 s about 40 s; the gamma = 2
FE run about 80 s at 20 x 40 elements and about 10 minutes at 40 x 80;
the elastic FE run at 160 x 320 elements about 18 minutes (this 2-core
machine).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import platform
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

import tsph_core as tsph

ROOT = Path(__file__).parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import fe_oracle as fo  # noqa: E402

T0, V0 = 0.05, 1.0
TIMES = (0.1, 0.2)
#: the elastic half sample's material (examples/soil_elastic.toml), SI
MATERIAL = {"density": 2000.0, "E": 8e7, "nu": 0.3}


def elastic_fe(elements, times=TIMES):
    """The FE oracle of the elastic half sample: ``elements`` x ``2 elements``
    Q9 elements, the smooth load (:func:`fe_boundary`), outputs at ``times``."""
    return fo.run(0.5, 1.0, elements, 2 * elements, boundary=fe_boundary(), t_out=times,
                  **MATERIAL)


def smooth_load(t):
    return -V0 * fo.smootherstep(np.asarray(t) / T0)


def tsph_case(example, nx, end, material=None, cfl=None):
    """The example on an nx x (2 nx - 1) lattice to ``end``, its top loaded
    with the smooth load, at a step that divides 0.1 s, at or below the
    Courant number ``cfl`` (default: the example's)."""
    data = tsph.load_case(ROOT / "examples" / example).model_dump(by_alias=True)
    data["geometry"].update(nx=nx, ny=2 * nx - 1)
    data["time"]["end"] = end
    m = data["material"]
    c = np.sqrt(m["E"] / (m["density"] * (1 - m["nu"] ** 2)))
    dt_cfl = (cfl or data["time"]["cfl"]) * 0.5 / (nx - 1) / c
    data["time"]["dt"] = 0.1 / np.ceil(0.1 / dt_cfl)
    t = np.linspace(0.0, T0, 2001)
    table = {"kind": "table", "t": list(t) + [10.0], "values": list(smooth_load(t)) + [-V0]}
    for b in data["boundary"]:
        if b["side"] == "top":
            b["velocity"]["y"] = table
    if material:
        data["material"].update(material)
    data["output"]["probes"] = []
    return tsph.Case.model_validate(data)


def fe_boundary():
    return {"bottom": {"velocity": {"x": 0.0, "y": 0.0}},
            "left": {"velocity": {"x": 0.0}},
            "top": {"velocity": {"x": 0.0, "y": lambda t: float(smooth_load(t))}}}


def column(x, y):
    """Indices of the first five free-side particles above the fixed corner
    and below the loaded corner."""
    side = np.flatnonzero(np.isclose(x, 0.5))
    side = side[np.argsort(y[side])]
    return side[1:6], side[-2:-7:-1]


def rms(a, b, mask):
    return float(np.sqrt(np.mean((a[mask] - b[mask]) ** 2)) / np.sqrt(np.mean(b[mask] ** 2)))


def elastic(lattices, fe_elements, numerics=None):
    """The elastic half sample at each lattice against one FE run;
    ``numerics`` overrides the case's ``[numerics]`` keys."""
    t0 = time.perf_counter()
    fe = elastic_fe(fe_elements)
    fe_wall = time.perf_counter() - t0
    rows = []
    print(f"FE reference: {fe_elements} x {2 * fe_elements} Q9 elements, {fe_wall:.1f} s")
    for nx in lattices:
        case = tsph_case("soil_elastic.toml", nx, max(TIMES))
        for key, value in (numerics or {}).items():
            setattr(case.numerics, key, value)
        sim = tsph.Simulation(case)
        x, y = sim.real.x.T
        pts = sim.real.x
        low, high = column(x, y)
        far = np.hypot(x - 0.5, y) > 0.1
        far &= np.hypot(x - 0.5, y - 1.0) > 0.1
        off = (np.hypot(x - 0.5, y) > 0.05) & (np.hypot(x - 0.5, y - 1.0) > 0.05)
        t1 = time.perf_counter()
        for k, t in enumerate(TIMES):
            target = int(round(t / sim.dt))
            sim.step(target - sim.step_count)
            if abs(sim.time - t) > 1e-3 * sim.dt:
                raise RuntimeError(f"t = {t} s is not on the step grid (dt = {sim.dt} s)")
            u_fe, v_fe = fe.displacement_at(pts, k), fe.velocity_at(pts, k)
            s_fe = fe.stress_at(pts, k)
            u, v, st = sim.displacement, sim.real.velocity, sim.real.stress
            row = {"lattice": f"{nx} x {2 * nx - 1}", "t": t,
                   "ux_low_tsph_mm": (1e3 * u[low, 0]).round(2).tolist(),
                   "ux_low_fe_mm": (1e3 * u_fe[low, 0]).round(2).tolist(),
                   "ux_high_tsph_mm": (1e3 * u[high, 0]).round(2).tolist(),
                   "ux_high_fe_mm": (1e3 * u_fe[high, 0]).round(2).tolist(),
                   "rms_ux_all": rms(u[:, 0], u_fe[:, 0], np.ones_like(far)),
                   "rms_ux_far": rms(u[:, 0], u_fe[:, 0], far),
                   "rms_vy_all": rms(v[:, 1], v_fe[:, 1], np.ones_like(far)),
                   "rms_vy_far": rms(v[:, 1], v_fe[:, 1], far),
                   "rms_syy_off": rms(st[:, 1], s_fe[:, 1], off),
                   "spurious_to_strain": sim.spurious_energy() / sim.energy()["strain"]}
            rows.append(row)
        row["tsph_wall_s"] = time.perf_counter() - t1
    return {"fe_elements": fe_elements, "fe_wall_s": fe_wall, "numerics": numerics or {},
            "rows": rows}


def print_elastic(res):
    for r in res["rows"]:
        print(f"\n{r['lattice']}, t = {r['t']} s: u_x [mm] on the free side x = 0.5")
        print(f"{'':>22} " + " ".join(f"{k:>7}" for k in ("h", "2h", "3h", "4h", "5h")))
        for key, name in (("low", "above the fixed corner"), ("high", "below the loaded corner")):
            a, b = r[f"ux_{key}_tsph_mm"], r[f"ux_{key}_fe_mm"]
            print(f"{'tsph ' + name[:17]:>22} " + " ".join(f"{v:>7.2f}" for v in a))
            print(f"{'FE':>22} " + " ".join(f"{v:>7.2f}" for v in b))
            print(f"{'ratio':>22} " + " ".join(f"{p / q:>7.2f}" for p, q in zip(a, b)))
        print(f"relative RMS error: u_x {r['rms_ux_all']:.3g} (all), {r['rms_ux_far']:.3g} "
              f"(> 0.1 m from the corners); v_y {r['rms_vy_all']:.3g}, {r['rms_vy_far']:.3g}; "
              f"sigma_yy {r['rms_syy_off']:.3g} (> 0.05 m from the corners); "
              f"spurious / strain energy {r['spurious_to_strain']:.3g}")
    keys = ("rms_ux_all", "rms_ux_far", "rms_vy_all", "rms_vy_far", "rms_syy_off")
    rows = res["rows"]
    for t in TIMES:
        at = [r for r in rows if r["t"] == t]
        for a, b in zip(at, at[1:]):
            rates = {k: np.log2(a[k] / b[k]) for k in keys}
            print(f"rates {a['lattice']} -> {b['lattice']}, t = {t} s: "
                  + ", ".join(f"{k[4:]} {v:.2f}" for k, v in rates.items()))


#: the viscoplastic FE runs, by (gamma, elements): one run serves every tsph
#: variant compared with it in a process
_FE_RUNS: dict = {}


def viscoplastic(gamma, nx, fe_elements, numerics=None, simulation=None):
    """soil_half at ``gamma`` on an nx x (2 nx - 1) lattice against FE
    ``fe_elements`` x ``2 fe_elements`` Q9 elements, at t = 0.1 s;
    ``numerics`` overrides the case's ``[numerics]`` keys; ``simulation``
    builds the run from the case (default :class:`tsph_core.Simulation`;
    a study's variant of the integrator, benchmarks/hourglass_strain.py)."""
    from tsph_core.bands import find_bands
    from tsph_models.perzyna_cam_clay import PerzynaCamClay

    case = tsph_case("soil_half.toml", nx, 0.1, material={"gamma": gamma})
    for key, value in (numerics or {}).items():
        setattr(case.numerics, key, value)
    t0 = time.perf_counter()
    sim = (simulation or tsph.Simulation)(case)
    sim.advance()
    wall = time.perf_counter() - t0
    names = [sv.name for sv in sim.model.state]
    prm = PerzynaCamClay.Parameters(**case.material.model_dump(exclude={"model"}, by_alias=True))
    t0 = time.perf_counter()
    if (gamma, fe_elements) not in _FE_RUNS:
        _FE_RUNS[gamma, fe_elements] = fo.run(
            0.5, 1.0, fe_elements, 2 * fe_elements, boundary=fe_boundary(), t_out=(0.1,),
            model=PerzynaCamClay, parameters=prm, rtol=1e-5)
    fe = _FE_RUNS[gamma, fe_elements]
    fe_wall = time.perf_counter() - t0
    pts = sim.real.x
    x, y = pts.T
    e_t = sim.real.state[:, names.index("ebar_vp")]
    e_f = fe.state_at(pts, 0)[:, names.index("ebar_vp")]
    out = {"gamma": gamma, "lattice": f"{nx} x {2 * nx - 1}", "fe_elements": fe_elements,
           "source_coupling": sim.source_coupling,
           "tsph_wall_s": wall, "fe_wall_s": fe_wall}

    def cutoff(stress, state):
        # share of the points in the Cam-Clay tension cut-off, p < p_min_ratio pc
        p = -(stress[:, 0] + stress[:, 1]) / 3.0
        return float(np.mean(p < prm.p_min_ratio * state[:, names.index("pc")]))

    e = sim.energy()
    out["tsph"] = {"external_work_J_per_m": e["external_work"],
                   "dissipation_J_per_m": sim.vp_dissipation,
                   "balance": (e["kinetic"] + e["strain"] + sim.vp_dissipation)
                   / e["external_work"],
                   "counted_balance": sim.balance(),
                   "cutoff_fraction": cutoff(sim.real.stress, sim.real.state)}
    en = fe.energy
    out["fe"] = {"external_work_J_per_m": float(en.external_work[-1]),
                 "dissipation_J_per_m": float(en.dissipation[-1]),
                 "balance": float(en.balance()[-1]),
                 "cutoff_fraction": cutoff(fe.stress[0], fe.state[0])}
    corner = (np.hypot(x - 0.5, y) < 0.1) | (np.hypot(x - 0.5, y - 1.0) < 0.1)
    for who, e in (("tsph", e_t), ("fe", e_f)):
        bands = find_bands(x, y, e)
        out[who].update({"bands": [b.__dict__ for b in bands], "axis_y": [], "band_mean_ebar": []})
        for b in bands:
            # where the band's least-squares line meets the axis x = 0 (the
            # line through its two end points moves by 0.04 m when an end
            # moves by one particle)
            out[who]["axis_y"].append(b.axis_y)
            d = np.array([b.end_x - b.start_x, b.end_y - b.start_y])
            d /= np.hypot(*d)
            # mean over the particles within half a width of the line, away
            # from the singular corners
            dist = np.abs((x - b.start_x) * d[1] - (y - b.start_y) * d[0])
            inside = (dist <= 0.5 * b.width_m) & ~corner
            out[who]["band_mean_ebar"].append(float(e[inside].mean()))
    # interior probes on particles (and FE nodes) of the 21 x 41 lattice
    probes = np.array([[0.1, 0.5], [0.25, 0.5], [0.25, 0.25]])
    at = [int(np.argmin(np.hypot(x - px, y - py))) for px, py in probes]
    s_t = sim.real.stress[at, 1]
    s_f = fe.stress_at(probes, 0)[:, 1]
    out["probes"] = probes.tolist()
    out["syy_tsph"], out["syy_fe"] = s_t.tolist(), s_f.tolist()
    return out


def band_summary(r) -> dict:
    """The measures of issue 9's acceptance 6 from a :func:`viscoplastic`
    result, tsph's and FE's side by side."""
    return {"inclination_deg": [b["inclination_deg"] for b in r["tsph"]["bands"]],
            "fe_inclination_deg": [b["inclination_deg"] for b in r["fe"]["bands"]],
            "axis_y": r["tsph"]["axis_y"], "fe_axis_y": r["fe"]["axis_y"],
            "band_mean_ebar": r["tsph"]["band_mean_ebar"],
            "fe_band_mean_ebar": r["fe"]["band_mean_ebar"],
            "syy_rel_error": (np.array(r["syy_tsph"]) / np.array(r["syy_fe"]) - 1).tolist(),
            "counted_balance": r["tsph"]["counted_balance"]}


def band_line(row) -> str:
    """One line of a :func:`band_summary`: inclination [deg], axis crossing
    [m], band-mean ebar_vp (lower / upper band, FE in brackets), sigma_yy
    error at the probes [%], the counted balance."""
    def pair(a, b, f):
        return " / ".join(f"{f(p)} ({f(q)})" for p, q in zip(a, b))

    return (f"{pair(row['inclination_deg'], row['fe_inclination_deg'], lambda v: f'{v:.1f}')}; "
            f"{pair(row['axis_y'], row['fe_axis_y'], lambda v: f'{v:.3f}')}; "
            f"{pair(row['band_mean_ebar'], row['fe_band_mean_ebar'], lambda v: f'{v:.3f}')}; "
            f"{' '.join(f'{100 * e:+.1f}' for e in row['syy_rel_error'])}; "
            f"balance {row['counted_balance']:.4f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lattices", type=int, nargs="+", default=None,
                    help="lattices nx (default: 21 41 elastic, 21 viscoplastic)")
    ap.add_argument("--fe-elements", type=int, default=40)
    ap.add_argument("--gamma", type=float, default=None)
    ap.add_argument("--hourglass-strain", type=float, default=None, metavar="KAPPA",
                    help="elastic: with [numerics] hourglass_strain = KAPPA, written to "
                    "fe_reference_hourglass_strain.json and .txt")
    ap.add_argument("--follow", action="store_true",
                    help="viscoplastic: free_side = follow, the default (taylor) coupling "
                    "(docs/numerics.md, \"A free side that follows the interior\")")
    a = ap.parse_args()
    results = ROOT / "benchmarks" / "results"
    if a.gamma is None and a.hourglass_strain is not None:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            print(f"# {datetime.now().isoformat(timespec='seconds')}, {platform.node()}: "
                  f"[numerics] hourglass_strain = {a.hourglass_strain:g}")
            res = elastic(a.lattices or [21, 41], a.fe_elements,
                          {"hourglass_strain": a.hourglass_strain})
            print_elastic(res)
        print(out.getvalue(), end="")
        (results / "fe_reference_hourglass_strain.json").write_text(
            json.dumps({"elastic": res}, indent=1))
        (results / "fe_reference_hourglass_strain.txt").write_text(out.getvalue())
    elif a.gamma is None:
        res = elastic(a.lattices or [21, 41], a.fe_elements)
        print_elastic(res)
        (results / "fe_reference.json").write_text(json.dumps({"elastic": res}, indent=1))
    else:
        res = []
        numerics = {"free_side": "follow"} if a.follow else None
        for nx in a.lattices or [21]:
            res.append(viscoplastic(a.gamma, nx, nx - 1, numerics))
            res[-1]["numerics"] = numerics or {}
            print(json.dumps(res[-1], indent=1), flush=True)
        suffix = "_follow" if a.follow else ""
        (results / f"fe_reference_gamma{a.gamma:g}{suffix}.json").write_text(
            json.dumps({"viscoplastic": res}, indent=1))


if __name__ == "__main__":
    main()
