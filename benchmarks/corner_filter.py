"""What the filter does at the singular corners of the half sample (issue 9).

Two measurements, on the elastic half sample of benchmarks/fe_reference.py
(fixed base, loaded top, free side x = 0.5, the C^2-smooth load):

Part 1, is 25 % at the first particles above a clamped/free corner a fair
target at 21 x 41?  FE Q9 meshes of 10 x 20, 20 x 40 and 40 x 80 elements
against 80 x 160, sampled at the five free-side points y = 0.025 k above
the fixed corner and below the loaded one (the 21 x 41 particles; 10 x 20
Q9 elements have their nodes exactly there).

Part 2, tsph (reference backend, ``free_side = "follow"``) at 21 x 41 and
41 x 81 against FE 40 x 80, with three treatments of the stress filter at
the two corners where the fixed (loaded) side meets the free side:

* ``follow``: the filter as shipped;
* ``blind corner``: the filter's round trip takes, at each of the two
  corner particles, the stress extrapolated linearly along the fixed side,
  ``2 s(x - d) - s(x - 2d)``, in place of the stored one (which carries the
  free side's imposed zero tractions where the elastic field is singular),
  and applies no correction there;
* ``no stress filter near the corners``: no stress correction within
  1.5 spacings of the two corners.

Part 3, what carries the free side's zero along the fixed base: the ratio
sigma_xx / sigma_yy at the first seven base particles from the corner
(nu = 0.3 where the base's eps_xx = 0 holds), 21 x 41, t = 0.1 s, with the
default filter and with the filter off, for either free side.

Printed: tsph / FE for u_x at the first five particles of the free side and
of the column one in, the relative RMS errors of u_x (all particles and
farther than 0.1 m from the corners), v_y and sigma_yy (farther than
0.05 m), the energy balance.

    python benchmarks/corner_filter.py

Writes benchmarks/results/corner_filter.{json,txt}.  About 10 minutes on
this 2-core machine (FE 80 x 160 alone about 150 s).
"""
from __future__ import annotations

import json
import platform
import time
from datetime import datetime
from pathlib import Path

import numpy as np

import fe_reference as fr
from setups import Report
import tsph_core as tsph
import tsph_core.integrator as integrator
from fe_reference import column, fe_boundary, fo, rms, tsph_case

OUT = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
MATERIAL = {"density": 2000.0, "E": 8e7, "nu": 0.3}
SHIPPED = integrator.fourth_order_filter
RUNS = [(21, (0.1, 0.2, 0.4, 0.6)), (41, (0.1, 0.2))]


def corner_rows(scene):
    """For each singular corner (0.5, 0) and (0.5, 1): the corner particle
    and the two particles next to it along the fixed (loaded) side."""
    x, y = scene.real.x.T
    d = scene.spacing

    def at(px, py):
        return int(np.flatnonzero(np.isclose(x, px) & np.isclose(y, py))[0])

    return [(at(0.5, yc), at(0.5 - d, yc), at(0.5 - 2 * d, yc)) for yc in (0.0, 1.0)]


def blind_corner(scene, u, strength, order=4):
    """The shipped filter, with the corners' stress extrapolated along the
    fixed side for its input and no correction at the corners."""
    rows = corner_rows(scene)
    dim = scene.dim
    data = u.copy()
    for c, a, b in rows:
        data[c, dim:] = 2 * u[a, dim:] - u[b, dim:]
    correction = SHIPPED(scene, data, strength, order)
    correction[[c for c, _, _ in rows]] = 0.0
    return correction


def no_stress_filter_near_corners(scene, u, strength, order=4):
    correction = SHIPPED(scene, u, strength, order)
    x = scene.real.x
    near = np.zeros(len(x), dtype=bool)
    for c, _, _ in corner_rows(scene):
        near |= np.hypot(*(x - x[c]).T) < 1.5 * scene.spacing + 1e-12
    correction[near, scene.dim:] = 0.0
    return correction


VARIANTS = {"follow": SHIPPED, "blind corner": blind_corner,
            "no stress filter near the corners": no_stress_filter_near_corners}


def fe_resolution():
    pts = np.array([[0.5, 0.025 * k] for k in range(1, 6)]
                   + [[0.5, 1.0 - 0.025 * k] for k in range(1, 6)])
    ux, walls = {}, {}
    for n in (10, 20, 40, 80):
        t0 = time.perf_counter()
        fe = fo.run(0.5, 1.0, n, 2 * n, boundary=fe_boundary(), t_out=(0.1, 0.2), **MATERIAL)
        walls[n] = time.perf_counter() - t0
        ux[n] = [fe.displacement_at(pts, k)[:, 0] for k in range(2)]
    return [{"elements": f"{n} x {2 * n}", "t": t, "wall_s": walls[n],
             "ux_ratio_low": (ux[n][k][:5] / ux[80][k][:5]).round(4).tolist(),
             "ux_ratio_high": (ux[n][k][5:] / ux[80][k][5:]).round(4).tolist()}
            for n in (10, 20, 40) for k, t in enumerate((0.1, 0.2))]


def compare(fe, nx, times, variant):
    case = tsph_case("soil_elastic.toml", nx, max(times))
    data = case.model_dump(by_alias=True)
    data["numerics"].update(backend="reference", free_side="follow")
    integrator.fourth_order_filter = VARIANTS[variant]
    try:
        sim = tsph.Simulation(tsph.Case.model_validate(data))
        x, y = sim.real.x.T
        low, _ = column(x, y)
        inner = low - 1
        far = (np.hypot(x - 0.5, y) > 0.1) & (np.hypot(x - 0.5, y - 1.0) > 0.1)
        off = (np.hypot(x - 0.5, y) > 0.05) & (np.hypot(x - 0.5, y - 1.0) > 0.05)
        rows = []
        for t in times:
            sim.step(int(round(t / sim.dt)) - sim.step_count)
            k = list(fe.times).index(min(fe.times, key=lambda s: abs(s - t)))
            u_fe, v_fe = fe.displacement_at(sim.real.x, k), fe.velocity_at(sim.real.x, k)
            s_fe = fe.stress_at(sim.real.x, k)
            u, v, s = sim.displacement, sim.real.velocity, sim.real.stress
            rows.append({"variant": variant, "lattice": f"{nx} x {2 * nx - 1}", "t": t,
                         "ux_ratio_side": (u[low, 0] / u_fe[low, 0]).round(3).tolist(),
                         "ux_ratio_inner": (u[inner, 0] / u_fe[inner, 0]).round(3).tolist(),
                         "rms_ux_all": rms(u[:, 0], u_fe[:, 0], np.ones_like(far)),
                         "rms_ux_far": rms(u[:, 0], u_fe[:, 0], far),
                         "rms_vy_all": rms(v[:, 1], v_fe[:, 1], np.ones_like(far)),
                         "rms_syy_off": rms(s[:, 1], s_fe[:, 1], off),
                         "balance": sim.balance()})
    finally:
        integrator.fourth_order_filter = SHIPPED
    return rows


def base_row():
    rows = []
    for free_side in ("momentum", "follow"):
        for strength in (None, 0.0):
            data = tsph_case("soil_elastic.toml", 21, 0.1).model_dump(by_alias=True)
            data["numerics"].update(backend="reference", free_side=free_side)
            if strength is not None:
                data["numerics"]["filter_strength"] = strength
            sim = tsph.Simulation(tsph.Case.model_validate(data))
            sim.advance()
            x, y = sim.real.x.T
            base = np.flatnonzero(np.isclose(y, 0.0))
            base = base[np.argsort(-x[base])][:7]
            s = sim.real.stress
            rows.append({"free_side": free_side, "filter_strength": sim.case.numerics.filter_strength,
                         "sxx_over_syy": (s[base, 0] / s[base, 1]).round(3).tolist()})
    return rows


def main():
    say = Report()

    say(f"# {datetime.now().isoformat(timespec='seconds')}, {platform.node()}")
    say("Part 1: FE Q9 / FE 80 x 160, u_x at y = 0.025 k, k = 1..5, on the free side x = 0.5")
    part1 = fe_resolution()
    for r in part1:
        say(f"{r['elements']:>9} t = {r['t']:.1f} s: above the fixed corner "
            f"{' '.join(f'{q:.3f}' for q in r['ux_ratio_low'])}, below the loaded corner "
            f"{' '.join(f'{q:.3f}' for q in r['ux_ratio_high'])} ({r['wall_s']:.0f} s)")
    say()
    all_times = sorted({t for _, ts in RUNS for t in ts})
    fe = fo.run(0.5, 1.0, 40, 80, boundary=fe_boundary(), t_out=all_times, **MATERIAL)
    say("Part 2: tsph (reference backend, free_side = follow) / FE 40 x 80, u_x at rows 1-5 above "
        "the fixed corner, free side and one column in; relative RMS errors; (K + U + D) / W")
    say(f"{'variant':>34} {'lattice':>8} {'t':>4} {'side, rows 1-5':>30} {'one column in':>30} "
        f"{'ux all':>7} {'ux far':>7} {'vy all':>7} {'syy off':>7} {'balance':>7}")
    part2 = []
    for nx, times in RUNS:
        for variant in VARIANTS:
            for r in compare(fe, nx, times, variant):
                part2.append(r)
                say(f"{variant:>34} {r['lattice']:>8} {r['t']:>4g} "
                    f"{' '.join(f'{q:5.2f}' for q in r['ux_ratio_side']):>30} "
                    f"{' '.join(f'{q:5.2f}' for q in r['ux_ratio_inner']):>30} "
                    f"{r['rms_ux_all']:>7.4f} {r['rms_ux_far']:>7.4f} {r['rms_vy_all']:>7.4f} "
                    f"{r['rms_syy_off']:>7.4f} {r['balance']:>7.4f}")
    say()
    say("Part 3: sigma_xx / sigma_yy at the base particles from the corner inwards, 21 x 41, "
        "t = 0.1 s (FE: 0.300)")
    part3 = base_row()
    for r in part3:
        say(f"{r['free_side']:>9}, filter {r['filter_strength']:g}: "
            f"{' '.join(f'{q:.3f}' for q in r['sxx_over_syy'])}")
    OUT.mkdir(exist_ok=True)
    (OUT / "corner_filter.json").write_text(json.dumps(
        {"date": datetime.now().isoformat(timespec="seconds"), "machine": platform.node(),
         "fe_resolution": part1, "tsph": part2, "base_row": part3}, indent=1))
    say.write(OUT / "corner_filter.txt")


if __name__ == "__main__":
    main()
