"""A stiffness on the hourglass strain at the virtual particles: a study
for issue 9's corner zig-zag.  Its second family's gated variant
(``CELL``, with the gate) is what tsph_core ships as ``[numerics]
hourglass_strain`` (tsph_core/hourglass.py); tests/test_hourglass_strain.py
checks that the shipped control and this script's class agree.

The spurious-mode diagnostic (docs/numerics.md, "Spurious-mode energy")
measures at each virtual particle the *hourglass strain*

    e = sym(G_rv u) - N_rv eps,

the compact gradient of the displacement minus the interpolated total
strain that the real particles' stress was built from.  Both are the
strain of the same motion, so ``e`` is O(d^2) for a smooth field, and of
the full gradient for the odd-even line patterns that ``N_rv`` cannot see.
The variant studied here gives ``e`` a stress: step 1's virtual stress
becomes

    s_half = N_rv s + dt/2 D r + kappa D e_half,
    e_half = e^n + dt/2 (r - N_rv N_vr r),   r = sym(G_rv v^n),

where ``r`` is step 1's strain rate at the virtual particles and the
second term is its part that the real particles cannot carry (``e`` at
t^n alone, without it, grew 0.6 % a step on the half sample).  Step 2's
momentum balance then acts on it through ``G_vr``; the stored real stress
is updated as before.  It needs only data at t^n, so a restart would
need nothing new.  The variants differ also in the
fourth-order filter: shipped; on the velocity only; or without its
stress correction within 1 or 2 spacings of the particles with a
prescribed traction (``VARIANTS``).  With the shipped filter the stress
correction spreads the free side's imposed zero tractions into the
singular corner (docs/numerics.md, "What the same nodes give in finite
elements") and keeps the first rows 1.5-2.6 times FE.

A second family (2026-12-25) keeps the velocity filter and replaces the
stress correction by a *cell filter* (:func:`cell_filter_operator`) that
acts on the checkerboard alone and vanishes on every quadratic field,
boundary rows included, and adds two terms to the hourglass stress:

    e_half = e^n + (dt/2 + beta d/c) (r - N_rv N_vr r),
    s_half += g_v kappa D e_half,   g_v = clip(1 - N_rv a, 0, 1),

``beta d/c`` (c the P-wave speed, d the spacing) a viscosity on the
unseen part of the strain rate, and ``g_v`` a gate that takes the
stiffness away where the real particles yield (``a`` = 1 where the
model's yield check holds at t^n), so that it does not resist the
shear bands.

Four parts (reference backend; a subclass of the integrator, installed
on a built Simulation, so that the variants tsph_core does not ship can
be measured beside the one it does):

1. The elastic half sample under the C^2-smooth load of
   benchmarks/fe_reference.py against FE 40 x 80 Q9 elements: tsph / FE
   for u_x at the first five free-side particles above the fixed corner
   (the loaded corner's five read the same to two digits), and the
   relative RMS errors of u_x (all particles, and farther than 0.1 m from
   the two singular corners) and of v_y, at 11 x 21, 21 x 41 and 41 x 81,
   t = 0.1 and 0.2 s, and at 21 x 41 to 0.6 s.
2. The one-step map over (velocity, stress, displacement, total strain)
   on the 9 x 9 lattices of tests/test_stability.py, for the four boundary
   sets, plane stress and plane strain, cfl 0.1-0.9: its spectral radius
   minus 1.  With the displacement and strain in the map, rigid motions
   and the strain integral give eigenvalues at 1 in Jordan blocks, which
   the eigenvalue solver returns as 1 + 1e-8 or so: only larger values
   are growth.  Then (2b) kinetic + strain energy after 20,000 steps
   from a random start on the free 13 x 13 square, over its start value:
   growth that the map's radius does not show.
3. ``examples/soil_half.toml`` (Perzyna Cam-Clay, gamma = 20 1/s, taylor
   coupling) at 21 x 41 to 0.1 s: energy balance (the hourglass stress's
   own energy not counted) and the bands of ``tsph bands``.
4. The same sample at gamma = 2 1/s against FE 20 x 40 Q9 elements with
   the same model (benchmarks/fe_reference.py ``viscoplastic``): issue 9's
   acceptance 6 measures.

    python benchmarks/hourglass_strain.py [--quick] [--fine]

Writes benchmarks/results/hourglass_strain.{json,txt}.  About 20 minutes
on this 2-core machine (``--quick``: parts 1 and 2 only, without 41 x 81;
``--fine`` adds 81 x 161 against FE 80 x 160 for two variants, about 12
minutes more).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import platform
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

import tsph_core as tsph
import tsph_core.integrator as integrator
from tsph_core import source
from tsph_core.bands import find_bands
from tsph_core.integrator import strain_rate
from tsph_core.stability import spectral_radius

sys.path.insert(0, str(Path(__file__).parent))
from fe_reference import band_line, band_summary, column, fe_boundary, fo, rms, tsph_case  # noqa: E402
from fe_reference import viscoplastic as fe_viscoplastic  # noqa: E402
from setups import BOUNDARY_SETS, Report, boundary_set, elastic_case  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
MATERIAL = {"density": 2000.0, "E": 8e7, "nu": 0.3}
SHIPPED_FILTER = integrator.fourth_order_filter

#: (label, kappa, filter, beta): the filter is True (shipped), False (on
#: the velocity only), None (off), "cell" (the velocity filter and
#: :func:`cell_filter_operator` on the stress), or a number R: no stress
#: correction within R spacings of the particles with a prescribed
#: traction component; beta the viscosity of the module docstring
VARIANTS = [("shipped", 0.0, True, 0.0), ("kappa 0.1, velocity filter", 0.1, False, 0.0),
            ("kappa 0.3, velocity filter", 0.3, False, 0.0),
            ("kappa 0.3, shipped filter", 0.3, True, 0.0),
            ("kappa 0.3, no stress filter < 1 d", 0.3, 1.0, 0.0),
            ("kappa 0.3, no stress filter < 2 d", 0.3, 2.0, 0.0),
            ("kappa 1, filter off", 1.0, None, 0.0),
            ("kappa 0.1, cell filter", 0.1, "cell", 0.0),
            ("kappa 0.3, cell filter", 0.3, "cell", 0.0),
            ("kappa 0.3, cell filter, beta 2", 0.3, "cell", 2.0),
            ("kappa 0.3, filter off, beta 2", 0.3, None, 2.0)]
#: the variant the 2026-12-25 measurements single out (parts 3, 4 and --fine)
CELL = next(v for v in VARIANTS if v[0] == "kappa 0.3, cell filter, beta 2")


def _near_tractions(sim, reach):
    """Real particles within ``reach`` spacings of one with a prescribed
    traction component (free sides, symmetry planes)."""
    x = sim.real.x
    held = np.unique(np.concatenate([tc.indices for tc in sim.boundary.traction]
                                    or [np.zeros(0, dtype=int)]))
    if not held.size:
        return np.zeros(len(x), dtype=bool)
    gap = np.min(np.linalg.norm(x[:, None, :] - x[None, held, :], axis=2), axis=1)
    return gap < reach * sim.scene.spacing + 1e-12


def cell_filter_operator(scene):
    """The cell filter ``M`` of the hourglass-strain control, which
    tsph_core now ships (:func:`tsph_core.hourglass.cell_filter`; its
    docstring has the formula)."""
    from tsph_core.hourglass import cell_filter

    return cell_filter(scene)


@contextlib.contextmanager
def stress_filter(mode, sim=None):
    """The shipped filter (``mode`` True or None), its velocity part only
    (False), the velocity part with the cell filter on the stress
    ("cell"), or without its stress correction near the traction sides (a
    number, the reach in spacings; needs ``sim``)."""
    cell = {}  # by scene: the operator is built on the filter's first call
    if isinstance(mode, str):
        keep = slice(None)
    elif mode is True or mode is None:
        keep = None
    elif mode is False:
        keep = slice(None)
    else:
        keep = _near_tractions(sim, mode)

    def partial(scene, u, strength, order=4):
        correction = SHIPPED_FILTER(scene, u, strength, order)
        if isinstance(mode, str):
            if id(scene) not in cell:
                cell[id(scene)] = cell_filter_operator(scene)
            correction[keep, scene.dim:] = strength * (cell[id(scene)] @ u[:, scene.dim:])
        else:
            correction[keep, scene.dim:] = 0.0
        return correction

    integrator.fourth_order_filter = SHIPPED_FILTER if keep is None else partial
    try:
        yield
    finally:
        integrator.fourth_order_filter = SHIPPED_FILTER


class HourglassStrainIntegrator(integrator.TaylorIntegrator):
    """The reference integrator with ``kappa D e_half`` in step 1's virtual
    stress (the module docstring's formula)."""

    kappa = 0.0
    beta = 0.0  # the viscosity of the module docstring, in units of d/c
    gate = False  # no stiffness where the real particles yield

    @classmethod
    def install(cls, sim, kappa, beta=0.0, gate=False):
        """Replace ``sim``'s integrator by this one, with the same state.  The
        hourglass stress enters step 1 (``_step1_velocity`` without a source,
        ``_predict_source`` with the taylor coupling); the split coupling
        calls neither with its model, so it would silently add nothing."""
        if getattr(sim.integrator, "_split", False):
            raise ValueError("the hourglass-strain study needs source_coupling = 'taylor'")
        new = object.__new__(cls)
        new.__dict__.update(sim.integrator.__dict__)
        new.kappa, new.beta, new.gate = kappa, beta, gate
        sim.integrator = new
        return sim

    def step(self, t, dt, velocity, stress, state, displacement=None, power_start=None,
             strain=None):
        self._u = np.zeros_like(velocity) if displacement is None else displacement
        self._eps = np.zeros_like(stress) if strain is None else strain
        if self.gate and self.model is not None:  # the yield check at t^n
            self._yielding = source.active(self.model, self.parameters, stress, state)
        super().step(t, dt, velocity, stress, state, displacement, power_start, strain)

    def hourglass_stress(self, dt, rate):
        """``kappa D e_half`` at the virtual particles, ``rate`` step 1's
        strain rate there."""
        sc, ns = self.scene, self.elastic.shape[0]
        e = strain_rate(sc.rv.gradient(self._u), ns) - sc.rv.interpolate(self._eps)
        c = np.sqrt(self.elastic[0, 0] / self.density)  # the P-wave speed
        e += (0.5 * dt + self.beta * sc.spacing / c) * (
            rate - sc.rv.interpolate(sc.vr.interpolate(rate)))
        out = self.kappa * e @ self.elastic.T
        if self.gate and self.model is not None:
            out *= np.clip(1.0 - sc.rv.interpolate(self._yielding[:, None].astype(float)), 0, 1)
        return out

    def _predict_source(self, s_interp, q_interp, rate, s_half, tau):
        s_half, q_half = super()._predict_source(s_interp, q_interp, rate, s_half, tau)
        return s_half + self.hourglass_stress(2.0 * tau, rate), q_half

    def _step1_velocity(self, t, dt, u_v, g):
        """The parent's velocity predictor; then, for a model without a
        source, the hourglass stress added to the interpolated stress
        ``u_v``, from which the parent's step 1 builds ``s_half``."""
        v_half = super()._step1_velocity(t, dt, u_v, g)
        if self.model is None:
            rate = strain_rate(g[:, :self.dim], self.elastic.shape[0])
            u_v[:, self.dim:] += self.hourglass_stress(dt, rate)
        return v_half


def _simulation(case, kappa, filter_on, beta=0.0, gate=False):
    data = case.model_dump(by_alias=True)
    data["numerics"]["backend"] = "reference"
    if filter_on is None:
        data["numerics"]["filter_strength"] = 0.0
    # the tangential fit the case runs with the control on: "auto" resolves
    # it from the control (Case.tangential_fit), which the subclass installs
    data["numerics"]["hourglass_strain"] = kappa
    fit = tsph.Case.model_validate(data, context={"force": True}).tangential_fit
    data["numerics"]["hourglass_strain"] = 0.0  # the subclass installs the variant
    pinned = type("PinnedFitCase", (tsph.Case,), {"tangential_fit": property(lambda self: fit)})
    return HourglassStrainIntegrator.install(tsph.Simulation(pinned.model_validate(data)),
                                             kappa, beta, gate)


def against_fe(fe, nx, times, label, kappa, filter_on, beta=0.0):
    sim = _simulation(tsph_case("soil_elastic.toml", nx, max(times)), kappa, filter_on, beta)
    x, y = sim.real.x.T
    low, high = column(x, y)
    far = (np.hypot(x - 0.5, y) > 0.1) & (np.hypot(x - 0.5, y - 1.0) > 0.1)
    every = np.ones_like(far)
    rows = []
    with stress_filter(filter_on, sim):
        for t in times:
            sim.step(int(round(t / sim.dt)) - sim.step_count)
            k = int(np.argmin(np.abs(np.asarray(fe.times) - t)))
            u_fe, v_fe = fe.displacement_at(sim.real.x, k), fe.velocity_at(sim.real.x, k)
            u, v = sim.displacement, sim.real.velocity
            rows.append({"variant": label, "lattice": f"{nx} x {2 * nx - 1}", "t": t,
                         "ux_ratio_low": (u[low, 0] / u_fe[low, 0]).round(3).tolist(),
                         "ux_ratio_high": (u[high, 0] / u_fe[high, 0]).round(3).tolist(),
                         "rms_ux_all": rms(u[:, 0], u_fe[:, 0], every),
                         "rms_ux_far": rms(u[:, 0], u_fe[:, 0], far),
                         "rms_vy_all": rms(v[:, 1], v_fe[:, 1], every),
                         "balance": sim.balance()})
    return rows


def step_map_radius(sim) -> float:
    """Spectral radius of the one-step map over (v, s, u, eps), affine part
    removed (as tsph_core.stability.step_matrix, with u and eps added)."""
    r, it = sim.real, sim.integrator
    n, dim = r.velocity.shape
    ns = r.stress.shape[1]
    nc = 2 * dim + 2 * ns

    def apply(z):
        z = z.reshape(n, nc)
        v, s = z[:, :dim].copy(), z[:, dim:dim + ns].copy()
        u, eps = z[:, dim + ns:2 * dim + ns].copy(), z[:, 2 * dim + ns:].copy()
        it.step(0.0, sim.dt, v, s, r.state.copy(), u, None, eps)
        return np.concatenate([v, s, u, eps], axis=1).ravel()

    size = n * nc
    base = apply(np.zeros(size))
    a = np.empty((size, size))
    for k in range(size):
        e = np.zeros(size)
        e[k] = 1.0
        a[:, k] = apply(e) - base
    return spectral_radius(a)


def stability(kappa, filter_on, beta=0.0, cfls=(0.1, 0.3, 0.5, 0.9)):
    rows = []
    for hypothesis in ("plane_stress", "plane_strain"):
        for bset in BOUNDARY_SETS:
            growth = []
            for cfl in cfls:
                case = elastic_case(2, boundary_set(bset, 2), n=9, cfl=cfl,
                                    hypothesis=hypothesis)
                sim = _simulation(case, kappa, filter_on, beta)
                with stress_filter(filter_on, sim):
                    growth.append(step_map_radius(sim) - 1.0)
            rows.append({"kappa": kappa, "stress_filter": filter_on, "beta": beta,
                         "hypothesis": hypothesis,
                         "set": bset, "cfl": list(cfls), "radius_minus_1": growth})
    return rows


def long_run(kappa, filter_on, beta=0.0, n=13, steps=20000, cfls=(0.1, 0.5, 0.9)):
    """Kinetic + strain energy after ``steps`` steps from a random start over
    its start value (as tests/test_stability.py), on the free n x n square in
    plane stress; None where the run stopped on a blow-up."""
    rng = np.random.default_rng(1)
    ratios = []
    for cfl in cfls:
        case = elastic_case(2, boundary_set("free", 2), n=n, cfl=cfl, end=1e4)
        sim = _simulation(case, kappa, filter_on, beta)
        r = sim.real
        r.velocity[:] = rng.normal(size=r.velocity.shape)
        r.stress[:] = rng.normal(size=r.stress.shape)
        sim.boundary.impose(0.0, r.velocity, r.stress)

        def total():
            e = sim.energy()
            return e["kinetic"] + e["strain"]

        e0 = total()
        try:
            with stress_filter(filter_on, sim):
                sim.step(steps)
            ratios.append(total() / e0)
        except tsph.NumericalFailure:
            ratios.append(None)
    return {"kappa": kappa, "filter": filter_on, "beta": beta, "n": n, "steps": steps,
            "cfl": list(cfls),
            "energy_ratio": ratios}


def viscoplastic(kappa, filter_on=True, beta=0.0, gate=False):
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    sim = _simulation(case, kappa, filter_on, beta, gate)
    t0 = time.perf_counter()
    with stress_filter(filter_on, sim):
        sim.advance()
    x, y = sim.real.x.T
    ebar = sim.real.state[:, [sv.name for sv in sim.model.state].index("ebar_vp")]
    bands = find_bands(x, y, ebar)
    return {"kappa": kappa, "filter": filter_on, "beta": beta, "gate": gate,
            "balance": sim.balance(), "wall_s": time.perf_counter() - t0,
            "bands": [{"inclination_deg": round(b.inclination_deg, 1),
                       "axis_y_m": round(b.end_y, 3)} for b in bands]}


def against_fe_viscoplastic(kappa, filter_on, beta=0.0, gate=False, gamma=2.0, nx=21):
    """Part 4: soil_half at ``gamma`` against FE (fe_reference.viscoplastic),
    with this study's integrator."""
    def make(case):
        return _simulation(case, kappa, filter_on, beta, gate)

    with stress_filter(filter_on):
        r = fe_viscoplastic(gamma, nx, nx - 1, simulation=make)
    return {"kappa": kappa, "filter": filter_on, "beta": beta, "gate": gate,
            "gamma": gamma, "lattice": r["lattice"], **band_summary(r)}


def _filter_label(mode) -> str:
    # by identity: 1.0 == True, so a dict lookup would name a reach of 1 "shipped"
    for value, label in ((True, "shipped filter"), (False, "velocity filter"),
                         (None, "filter off")):
        if mode is value:
            return label
    if isinstance(mode, str):
        return "cell filter"
    return f"no stress filter < {mode:g} d"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="parts 1 and 2 only, without 41 x 81")
    ap.add_argument("--fine", action="store_true",
                    help="also 81 x 161 against FE 80 x 160 (the shipped and the cell variant)")
    args = ap.parse_args()
    say = Report()
    t0 = time.perf_counter()
    fe = fo.run(0.5, 1.0, 40, 80, boundary=fe_boundary(), t_out=(0.1, 0.2, 0.4, 0.6), **MATERIAL)
    say(f"# {datetime.now().isoformat(timespec='seconds')}, {platform.node()}; "
        f"FE 40 x 80 Q9 in {time.perf_counter() - t0:.0f} s")
    say("\nPart 1: tsph / FE for u_x at the five free-side particles above the fixed corner")
    say(f"{'variant':33s} {'lattice':8s} {'t':>4s}  {'rows 1-5':27s} "
        f"{'ux all':>7s} {'ux far':>7s} {'vy all':>7s} {'balance':>7s}")
    fe_rows = []

    def part1(fe, nx, times, variants):
        for label, kappa, filter_on, beta in variants:
            for r in against_fe(fe, nx, times, label, kappa, filter_on, beta):
                fe_rows.append(r)
                say(f"{label:33s} {r['lattice']:8s} {r['t']:4.1f}  "
                    f"{' '.join(f'{q:5.2f}' for q in r['ux_ratio_low']):27s} "
                    f"{r['rms_ux_all']:7.4f} {r['rms_ux_far']:7.4f} {r['rms_vy_all']:7.4f} "
                    f"{r['balance']:7.4f}")

    lattices = [(11, (0.1, 0.2)), (21, (0.1, 0.2, 0.6))] + ([] if args.quick else [(41, (0.1, 0.2))])
    for nx, times in lattices:
        part1(fe, nx, times, VARIANTS)
    if args.fine:
        t0 = time.perf_counter()
        fine = fo.run(0.5, 1.0, 80, 160, boundary=fe_boundary(), t_out=(0.1, 0.2), **MATERIAL)
        say(f"(81 x 161 against FE 80 x 160 Q9, {time.perf_counter() - t0:.0f} s)")
        part1(fine, 81, (0.1, 0.2), [VARIANTS[0], CELL])
    say("\nPart 2: spectral radius - 1 of the map over (v, s, u, eps), 9 x 9, cfl 0.1 0.3 0.5 0.9"
        "\n(about 1e-8 is the Jordan blocks of rigid motions and the strain integral)")
    map_rows = []
    for kappa, filter_on, beta in ((0.0, True, 0.0), (0.1, True, 0.0), (0.3, True, 0.0),
                                   (0.1, False, 0.0), (0.3, False, 0.0), (0.3, 1.0, 0.0),
                                   (0.0, "cell", 0.0), (0.3, "cell", 0.0), (0.3, "cell", 2.0)):
        for r in stability(kappa, filter_on, beta):
            map_rows.append(r)
            say(f"kappa {kappa:3.1f} {_filter_label(filter_on):22s} beta {beta:g} "
                f"{r['hypothesis']:12s} {r['set']:9s} "
                + " ".join(f"{g:+8.1e}" for g in r["radius_minus_1"]))
    say("\nPart 2b: the free 13 x 13 square, plane stress, random start: kinetic + strain "
        "energy\nafter 20,000 steps over its start, cfl 0.1 0.5 0.9")
    runs = []
    for kappa, filter_on, beta in ((0.0, True, 0.0), (0.0, False, 0.0), (0.3, True, 0.0),
                                   (0.3, False, 0.0), (0.3, 1.0, 0.0), (0.3, 2.0, 0.0),
                                   (0.3, "cell", 0.0), (0.3, "cell", 2.0)):
        r = long_run(kappa, filter_on, beta)
        runs.append(r)
        say(f"kappa {kappa:3.1f} {_filter_label(filter_on):22s} beta {beta:g} "
            + " ".join("blew up" if q is None else f"{q:8.3g}" for q in r["energy_ratio"]))
    soil, against = [], []
    if not args.quick:
        say("\nPart 3: soil_half (Cam-Clay, gamma = 20 1/s) at 21 x 41 to 0.1 s")
        for kappa, filter_on, beta, gate in ((0.0, True, 0.0, False), (0.3, True, 0.0, False),
                                             (*CELL[1:], False), (*CELL[1:], True)):
            r = viscoplastic(kappa, filter_on, beta, gate)
            soil.append(r)
            say(f"kappa {kappa:3.1f} {_filter_label(filter_on):14s} beta {beta:g}"
                f"{', gated' if gate else ''}: balance {r['balance']:.4f}, bands "
                + ", ".join(f"{b['inclination_deg']} deg meeting the axis at {b['axis_y_m']} m"
                            for b in r["bands"]) + f" ({r['wall_s']:.0f} s)")
        say("\nPart 4: soil_half at gamma = 2 1/s, 21 x 41, against FE 20 x 40 (issue 9, "
            "acceptance 6):\ninclination [deg], axis crossing [m], band-mean ebar_vp (lower / "
            "upper, FE in brackets),\nsigma_yy error at the three probes [%], balance")
        for kappa, filter_on, beta, gate in ((0.0, True, 0.0, False), (*CELL[1:], False),
                                             (*CELL[1:], True)):
            r = against_fe_viscoplastic(kappa, filter_on, beta, gate)
            against.append(r)
            say(f"kappa {kappa:3.1f} {_filter_label(filter_on):14s} beta {beta:g}"
                f"{', gated' if gate else ''}: {band_line(r)}")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "hourglass_strain.json").write_text(json.dumps(
        {"meta": {"date": datetime.now().isoformat(timespec="seconds"),
                  "machine": platform.node(), "quick": args.quick, "fine": args.fine},
         "fe": fe_rows, "stability": map_rows, "long_runs": runs, "viscoplastic": soil,
         "against_fe_viscoplastic": against}, indent=1))
    say.write(OUT / "hourglass_strain.txt")


if __name__ == "__main__":
    main()
