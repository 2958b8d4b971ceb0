"""A free side whose velocity follows the interior (issue 9, a direction
measured and not kept; docs/numerics.md, "Boundary odd-even modes").

The shipped scheme advances a free-side particle's velocity by its own
momentum balance (step 2, with the boundary closure) and overwrites its
traction components with zero.  The variant measured here replaces that
velocity, after every step, by one that follows from the interior and the
traction-free conditions in rate form on the side x = 0.5 (plane stress):

    dv_x/dx = -nu dv_y/dy,    dv_y/dx = -dv_x/dy,

with the normal derivative taken one-sided from the next column in, b - 1:

* ``first``:  v_b = v_{b-1} + d g,  the tangential derivatives of g by
  central differences along column b - 1;
* ``second``: v_b = (4 v_{b-1} - v_{b-2} + 2 d g) / 3, the tangential
  derivatives extrapolated linearly from columns b - 1 and b - 2.

The kinetic energy the overwrite changes is counted with the velocity
constraints' work, as for a prescribed velocity.  It is a study on the
reference backend, for the elastic half sample of benchmarks/fe_reference.py
only (free side x = 0.5, both of its corner particles fully prescribed);
nothing in tsph_core uses it.

Reported: tsph / FE for u_x at the first five free-side particles above the
fixed corner and at the five particles one column in; the relative RMS
errors of u_x and v_y over all particles and farther than 0.1 m from the
two singular corners, and of sigma_yy farther than 0.05 m; the energy
balance; and the spectral radius of the one-step map of the 11 x 21 half
sample at cfl 0.1, 0.5 and 0.9 (tsph_core.stability).

    python benchmarks/free_side_extrapolation.py

Writes benchmarks/results/free_side_extrapolation.{json,txt}.  About 6
minutes on this 2-core machine (FE 40 x 80 Q9 elements to 0.6 s, whose
nodes include every particle of both lattices; tsph on the reference
backend).
"""
from __future__ import annotations

import json
import platform
import time
from datetime import datetime
from pathlib import Path

import numpy as np

import setups
import tsph_core as tsph
from fe_reference import column, fe_boundary, fo, rms, tsph_case
from tsph_core.integrator import TaylorIntegrator
from tsph_core.stability import spectral_radius, step_matrix

OUT = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
NU = 0.3
RUNS = [  # (variant, lattice nx, filter_strength (None: the default), hourglass kappa, times)
    ("shipped", 21, None, 0.0, (0.1, 0.2, 0.4, 0.6)),
    ("first", 21, None, 0.0, (0.1, 0.2, 0.4, 0.6)),
    ("second", 21, None, 0.0, (0.1, 0.2, 0.4, 0.6)),
    ("first", 21, 0.0, 0.0, (0.1, 0.2, 0.4, 0.6)),
    ("shipped", 21, None, 1.0, (0.1, 0.2, 0.6)),
    ("first", 21, None, 1.0, (0.1, 0.2, 0.6)),
    ("shipped", 41, None, 0.0, (0.1, 0.2)),
    ("first", 41, None, 0.0, (0.1, 0.2)),
    ("first", 41, None, 1.0, (0.1, 0.2)),
]


class FollowingSide(TaylorIntegrator):
    """The reference step, then the free side's velocity from the interior."""

    variant = "first"

    def follow(self, nx, ny, spacing):
        self._rows = np.arange(nx * ny).reshape(ny, nx)  # x runs fastest
        self._d = spacing

    def _taylor_step(self, t, dt, velocity, stress, state, model):
        super()._taylor_step(t, dt, velocity, stress, state, model)
        rows, d, v = self._rows, self._d, velocity
        b, b1, b2 = rows[1:-1, -1], rows[1:-1, -2], rows[1:-1, -3]

        def d_dy(col, c):  # central d v_c / dy on column col, rows 1 .. ny - 2
            return (v[rows[2:, col], c] - v[rows[:-2, col], c]) / (2 * d)

        new = np.empty((b.size, 2))
        if self.variant == "first":
            g = np.column_stack([-NU * d_dy(-2, 1), -d_dy(-2, 0)])
            new[:] = v[b1] + d * g
        else:
            g = np.column_stack([-NU * (2 * d_dy(-2, 1) - d_dy(-3, 1)),
                                 -(2 * d_dy(-2, 0) - d_dy(-3, 0))])
            new[:] = (4 * v[b1] - v[b2] + 2 * d * g) / 3
        vol = self.scene.real.volume[b]
        self.channels[1] += 0.5 * self.density * np.sum(vol[:, None] * (new ** 2 - v[b] ** 2))
        v[b] = new


class FollowingEnd(TaylorIntegrator):
    """The reference step, then the free right end's velocity from the
    particle next to it (1D: E dv/dx = 0 there)."""

    def _taylor_step(self, t, dt, velocity, stress, state, model):
        super()._taylor_step(t, dt, velocity, stress, state, model)
        v_end = velocity[-2].copy()
        vol = self.scene.real.volume[-1]
        self.channels[1] += 0.5 * self.density * vol * float(v_end @ v_end
                                                              - velocity[-1] @ velocity[-1])
        velocity[-1] = v_end


def reflection(variant, n, cfl=0.5):
    """L2 velocity error of the sin^4 pulse after it reflects off a free end."""
    c = np.sqrt(setups.E / setups.RHO)
    t = np.linspace(0.0, 0.2 * setups.L / c, 10001)
    load = {"kind": "table", "t": list(t) + [1e3],
            "values": list(setups.pulse(c * t, 4)) + [0.0]}
    case = tsph.Case(
        geometry={"kind": "bar", "length": setups.L, "n": n},
        material={"model": "linear_elastic", "density": setups.RHO, "E": setups.E,
                  "nu": setups.NU},
        time={"end": 1.4 * setups.L / c, "cfl": cfl},
        boundary=[{"side": "left", "velocity": {"x": load}}],
        numerics={"backend": "reference"})
    sim = tsph.Simulation(case)
    assert np.isclose(sim.real.x[-1, 0], setups.L)
    if variant != "shipped":
        sim.integrator.__class__ = FollowingEnd
    sim.advance()
    x = sim.real.x[:, 0]
    exact = (setups.pulse(c * sim.time - x, 4)
             + setups.pulse(c * sim.time - 2 * setups.L + x, 4))
    return float(np.sqrt(np.sum(sim.real.volume * (sim.real.velocity[:, 0] - exact) ** 2)))


def simulation(variant, nx, end, filter_strength=None, cfl=None, kappa=0.0):
    case = tsph_case("soil_elastic.toml", nx, end)
    data = case.model_dump(by_alias=True)
    data["numerics"].update(backend="reference", hourglass=kappa)
    if filter_strength is not None:
        data["numerics"]["filter_strength"] = filter_strength
    if cfl is not None:
        data["time"].update(dt=None, cfl=cfl)
    sim = tsph.Simulation(tsph.Case.model_validate(data))
    if variant != "shipped":
        assert type(sim.integrator) is TaylorIntegrator
        sim.integrator.__class__ = FollowingSide
        sim.integrator.variant = variant
        sim.integrator.follow(nx, 2 * nx - 1, sim.scene.spacing)
    return sim


def compare(fe, times, variant, nx, strength, kappa):
    sim = simulation(variant, nx, max(times), strength, kappa=kappa)
    x, y = sim.real.x.T
    low, _ = column(x, y)
    inner = low - 1  # one column in
    assert np.allclose(x[inner], 0.5 - sim.scene.spacing)
    far = (np.hypot(x - 0.5, y) > 0.1) & (np.hypot(x - 0.5, y - 1.0) > 0.1)
    off = (np.hypot(x - 0.5, y) > 0.05) & (np.hypot(x - 0.5, y - 1.0) > 0.05)
    every = np.ones_like(far)
    rows = []
    for t in times:
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        k = int(np.argmin(np.abs(np.asarray(fe.times) - t)))
        u_fe, v_fe = fe.displacement_at(sim.real.x, k), fe.velocity_at(sim.real.x, k)
        s_fe = fe.stress_at(sim.real.x, k)
        u, v, s = sim.displacement, sim.real.velocity, sim.real.stress
        rows.append({"variant": variant, "lattice": f"{nx} x {2 * nx - 1}",
                     "filter_strength": sim.case.numerics.filter_strength,
                     "hourglass": kappa, "t": t,
                     "ux_ratio_side": (u[low, 0] / u_fe[low, 0]).round(3).tolist(),
                     "ux_ratio_inner": (u[inner, 0] / u_fe[inner, 0]).round(3).tolist(),
                     "rms_ux_all": rms(u[:, 0], u_fe[:, 0], every),
                     "rms_ux_far": rms(u[:, 0], u_fe[:, 0], far),
                     "rms_vy_all": rms(v[:, 1], v_fe[:, 1], every),
                     "rms_vy_far": rms(v[:, 1], v_fe[:, 1], far),
                     "rms_syy_off": rms(s[:, 1], s_fe[:, 1], off),
                     "balance": sim.balance()})
    return rows


def main():
    lines = []

    def say(line=""):
        print(line, flush=True)
        lines.append(line)

    all_times = sorted({t for *_, ts in RUNS for t in ts})
    t0 = time.perf_counter()
    fe = fo.run(0.5, 1.0, 40, 80, boundary=fe_boundary(), t_out=all_times,
                density=2000.0, E=8e7, nu=NU)
    say(f"# {datetime.now().isoformat(timespec='seconds')}, {platform.node()}; "
        f"FE 40 x 80 Q9 to {max(all_times)} s in {time.perf_counter() - t0:.0f} s")
    say("elastic half sample, smooth load; tsph / FE for u_x at rows 1-5 above the fixed corner, "
        "on the free side and one column in; relative RMS errors; (K + U + D) / W")
    say(f"{'variant':>8} {'lattice':>8} {'filter':>6} {'kappa':>5} {'t':>4} {'side, rows 1-5':>30} "
        f"{'one column in':>30} {'ux all':>7} {'ux far':>7} {'vy all':>7} {'vy far':>7} "
        f"{'syy off':>7} {'balance':>7}")
    results = []
    for variant, nx, strength, kappa, times in RUNS:
        for r in compare(fe, times, variant, nx, strength, kappa):
            results.append(r)
            say(f"{variant:>8} {r['lattice']:>8} {r['filter_strength']:>6g} {kappa:>5g} {r['t']:>4g} "
                f"{' '.join(f'{q:5.2f}' for q in r['ux_ratio_side']):>30} "
                f"{' '.join(f'{q:5.2f}' for q in r['ux_ratio_inner']):>30} "
                f"{r['rms_ux_all']:>7.4f} {r['rms_ux_far']:>7.4f} {r['rms_vy_all']:>7.4f} "
                f"{r['rms_vy_far']:>7.4f} {r['rms_syy_off']:>7.4f} {r['balance']:>7.4f}")
    say()
    say("spectral radius - 1 of the one-step map, 11 x 21 half sample, default filter")
    say(f"{'variant':>8} " + " ".join(f"{'cfl ' + str(c):>10}" for c in (0.1, 0.5, 0.9)))
    radii = {}
    for variant in ("shipped", "first", "second"):
        radii[variant] = [spectral_radius(step_matrix(simulation(variant, 11, 0.1, cfl=c))) - 1
                          for c in (0.1, 0.5, 0.9)]
        say(f"{variant:>8} " + " ".join(f"{r:>+10.1e}" for r in radii[variant]))
    say()
    say("1D sin^4 pulse reflected off a free end, t = 1.4 L/c: L2 velocity error (rate)")
    bar = {}
    ns = (101, 201, 401, 801)
    say(f"{'variant':>8} " + " ".join(f"{n:>16}" for n in ns))
    for variant in ("shipped", "first"):
        bar[variant] = [reflection(variant, n) for n in ns]
        e = bar[variant]
        say(f"{variant:>8} " + " ".join(
            f"{e[k]:>9.2e}" + (f" ({np.log2(e[k - 1] / e[k]):.2f})" if k else " " * 7)
            for k in range(len(ns))))
    OUT.mkdir(exist_ok=True)
    (OUT / "free_side_extrapolation.json").write_text(json.dumps(
        {"date": datetime.now().isoformat(timespec="seconds"), "machine": platform.node(),
         "runs": results, "radius_minus_one": radii, "cfl": [0.1, 0.5, 0.9],
         "bar_reflection": {"n": list(ns), "l2_velocity_error": bar}}, indent=1))
    (OUT / "free_side_extrapolation.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
