"""A free side whose velocity follows the interior (issue 9;
``[numerics] free_side = "follow"``, tsph_core.boundary.Following;
docs/numerics.md, "A free side that follows the interior").

The default (``free_side = "momentum"``) advances a free-side particle's
velocity by its own momentum balance (step 2, with the boundary closure)
and overwrites its traction components with zero.  ``follow`` replaces that
velocity, after every step, by one that follows from the interior and the
traction-free conditions in rate form; on the side x = 0.5 (plane stress):

    dv_x/dx = -nu dv_y/dy,    dv_y/dx = -dv_x/dy,

with the normal derivative taken one-sided from the next column in, b - 1:

* ``first`` (the option): v_b = v_{b-1} + d g, the tangential derivatives
  of g by central differences along column b - 1;
* ``second`` (a subclass of the reference integrator here, not in
  tsph_core): v_b = (4 v_{b-1} - v_{b-2} + 2 d g) / 3, the tangential
  derivatives extrapolated linearly from columns b - 1 and b - 2.

Part 1, the elastic half sample of benchmarks/fe_reference.py against FE
40 x 80 Q9 elements (whose nodes include every particle of both lattices),
reference backend: tsph / FE for u_x at the first five free-side particles
above the fixed corner and at the five particles one column in; the
relative RMS errors of u_x and v_y over all particles and farther than
0.1 m from the two singular corners, and of sigma_yy farther than 0.05 m;
the energy balance; with and without the filter and the hourglass control
(kappa = 1, its kicks around the same step; the case file refuses follow
with the control, which is unstable with a fixed base and top, so it is
installed on the integrator by hand).  And the spectral radius of
the one-step map of the 11 x 21 half sample at cfl 0.1, 0.5 and 0.9
(tsph_core.stability).

Part 2, what the first-order row costs a wave: a 1D bar (E = rho = 1,
L = 1) with the sin^4 velocity pulse of benchmarks/setups.py entering at
the driven left end and reflecting off the free right end, where a
subclass sets v_b = v_{b-1} (the traction-free rate condition in 1D,
E dv/dx = 0; the option itself is for 2D).  At t = 1.4 L/c the reflected
pulse lies in 0.6 L < x < 0.8 L; the L2 velocity error against
d'Alembert's solution v = p(ct - x) + p(ct - 2L + x), with the observed
rates, at 101 to 801 particles.

Part 3, soil_half at gamma = 2 1/s (issue 9's acceptance 6), 21 x 41, to
0.1 s, compiled backend, against FE 20 x 40 (benchmarks/fe_reference.py's
viscoplastic comparison): split and taylor coupling, each with the default
free side and with ``follow`` (with the taylor coupling its rate
conditions take the step's viscoplastic strain rate).

    python benchmarks/free_side_extrapolation.py

Writes benchmarks/results/free_side_extrapolation.{json,txt}.  About 8
minutes on this 2-core machine.
"""
from __future__ import annotations

import json
import platform
import time
from datetime import datetime
from pathlib import Path

import numpy as np

import fe_reference as fr
import setups
from setups import Report
import tsph_core as tsph
from fe_reference import column, fe_boundary, fo, rms, tsph_case
from tsph_core.boundary import following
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


class SecondOrderSide(TaylorIntegrator):
    """The reference step, then the free side x = 0.5's velocity from the
    two columns in, second order in x (the form that grows)."""

    def follow(self, nx, ny, spacing):
        self._rows = np.arange(nx * ny).reshape(ny, nx)  # x runs fastest
        self._d = spacing

    def _taylor_step(self, t, dt, velocity, stress, state, model):
        super()._taylor_step(t, dt, velocity, stress, state, model)
        rows, d, v = self._rows, self._d, velocity
        b, b1, b2 = rows[1:-1, -1], rows[1:-1, -2], rows[1:-1, -3]

        def d_dy(col, c):  # central d v_c / dy on column col, rows 1 .. ny - 2
            return (v[rows[2:, col], c] - v[rows[:-2, col], c]) / (2 * d)

        g = np.column_stack([-NU * (2 * d_dy(-2, 1) - d_dy(-3, 1)),
                             -(2 * d_dy(-2, 0) - d_dy(-3, 0))])
        new = (4 * v[b1] - v[b2] + 2 * d * g) / 3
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
    # the case file refuses follow with the control (unstable with a fixed
    # base and top, tests/test_free_side.py): installed by hand here
    by_hand = variant == "first" and kappa > 0
    data["numerics"].update(backend="reference", hourglass=kappa,
                            free_side="follow" if variant == "first" and not by_hand
                            else "momentum")
    if filter_strength is not None:
        data["numerics"]["filter_strength"] = filter_strength
    if cfl is not None:
        data["time"].update(dt=None, cfl=cfl)
    sim = tsph.Simulation(tsph.Case.model_validate(data))
    if by_hand:
        sim.integrator._following = following(sim.scene, sim.boundary, sim.elastic)
    if variant == "second":
        assert type(sim.integrator) is TaylorIntegrator
        sim.integrator.__class__ = SecondOrderSide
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


def gamma2():
    """soil_half at gamma = 2 1/s against FE 20 x 40, both couplings, each
    with and without followers (fe_reference runs the FE once)."""
    rows = []
    for coupling in ("split", "taylor"):
        for free_side in ("momentum", "follow"):
            r = fr.viscoplastic(2.0, 21, 20, numerics={"source_coupling": coupling,
                                                       "free_side": free_side})
            rows.append({"coupling": coupling, "free_side": free_side, **fr.band_summary(r)})
    return rows


def main():
    say = Report()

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
    say()
    say("soil_half, gamma = 2 1/s, 21 x 41, t = 0.1 s, against FE 20 x 40: inclination [deg], "
        "axis crossing [m], band-mean ebar_vp (lower / upper band, FE in brackets), "
        "sigma_yy error at the three probes [%]")
    g2 = gamma2()
    for r in g2:
        say(f"{r['coupling']:>6} {r['free_side']:>8}: {fr.band_line(r)}")
    OUT.mkdir(exist_ok=True)
    (OUT / "free_side_extrapolation.json").write_text(json.dumps(
        {"date": datetime.now().isoformat(timespec="seconds"), "machine": platform.node(),
         "runs": results, "radius_minus_one": radii, "cfl": [0.1, 0.5, 0.9],
         "bar_reflection": {"n": list(ns), "l2_velocity_error": bar}, "gamma2": g2}, indent=1))
    say.write(OUT / "free_side_extrapolation.txt")


if __name__ == "__main__":
    main()
