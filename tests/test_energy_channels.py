"""The numerical energy channels of the balance (tsph_core.fused.finish):
the energy the fourth-order filter removes and the work of the velocity
constraints, which Simulation.balance counts.

The compiled channels are checked against the energy computed directly,
with NumPy, from the reference filter (tsph_core.integrator.fourth_order_filter)
and the stored energies before and after; the two backends, which compute
them differently, are checked against each other on whole runs.
"""
from pathlib import Path

import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import energy, fused, hourglass, integrator
from tsph_core.case import read_data
from tsph_core.loads import RampLoad

ROOT = Path(__file__).resolve().parents[1]


def _case(example, *overrides):
    return tsph.Case.model_validate(
        read_data(ROOT / "examples" / example, ["geometry.nx=11", "geometry.ny=21",
                                                *overrides]))


def _stored(sim, velocity, stress):
    V = sim.scene.real.volume
    return energy.kinetic(V, sim.density, velocity) + energy.strain(V, sim.compliance, stress)


@pytest.mark.parametrize("control", [False, True])
def test_the_filter_channel_is_the_energy_the_filter_removes(control):
    """The shipped filter, or with the hourglass-strain control its velocity
    part and the cell filter on the stress (tsph_core/hourglass.py)."""
    case = _case("soil_elastic.toml")
    case.numerics.hourglass_strain = 0.3 if control else 0.0
    sim = tsph.Simulation(case)
    ig, sc = sim.integrator, sim.scene
    rng = np.random.default_rng(3)
    dim, ns = sc.dim, sim.elastic.shape[0]
    u = np.column_stack([rng.normal(0, 1.0, (sc.real.n, dim)),
                         rng.normal(0, 1e5, (sc.real.n, ns))])
    eps = 0.3
    correction = integrator.fourth_order_filter(sc, u.copy(), eps)
    cell = ig._cell_out
    if control:
        correction[:, dim:] = eps * (hourglass.cell_filter(sc) @ u[:, dim:])
        fused.cell_correction(*ig._cell, eps, u, dim, *ig._cell_scratch, cell)
    filtered = u - correction
    removed = _stored(sim, u[:, :dim], u[:, dim:]) - _stored(sim, filtered[:, :dim],
                                                              filtered[:, dim:])
    assert removed > 0  # the filter dissipates
    velocity, stress = np.zeros((sc.real.n, dim)), np.zeros((sc.real.n, ns))
    work = u.copy()
    _, _, _, a, b, d, _, _, _ = ig._bufs
    rv_ptr, rv_idx, rv_w, _, vr_ptr, vr_idx, vr_w, _ = ig._ops
    none = np.zeros(0, dtype=np.int64)
    channels = np.zeros(2)
    fused.finish(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_w, none, none, none, np.zeros(0),
                 np.zeros(1), 1e-4, eps, velocity, stress, np.zeros_like(velocity),
                 np.zeros_like(stress), np.zeros_like(stress), work, a, b, d,
                 sc.real.volume, sim.density, sim.compliance, channels, np.zeros(sc.real.n),
                 cell)
    assert np.allclose(np.column_stack([velocity, stress]), filtered, rtol=1e-12, atol=1e-9)
    assert channels[0] == pytest.approx(removed, rel=1e-10)
    assert channels[1] == 0.0


def test_the_constraint_channel_is_the_kinetic_energy_the_constraints_add():
    """The first step of a 10 m/s velocity step on the top, phase by phase
    (as fused.elastic_step runs them): the top row jumps to 10 m/s, and the
    channel is the kinetic energy that overwriting the filtered scheme
    velocity adds."""
    case = _case("soil_elastic.toml")
    (top,) = [b for b in case.boundary if b.side == "top"]
    top.velocity["y"] = RampLoad(kind="ramp", value=10.0, t0=1e-9)
    sim = tsph.Simulation(case)
    ig, sc, r, dt = sim.integrator, sim.scene, sim.real, sim.dt
    dim, eps = sc.dim, ig.numerics.filter_eps
    rv_ptr, rv_idx, rv_w, rv_g, vr_ptr, vr_idx, vr_w, vr_g = ig._ops
    u, uh, g2, a, b, d, sv, rate_v, acc = ig._bufs
    fused.half_step(rv_ptr, rv_idx, rv_w, rv_g, sim.elastic, 1.0 / sim.density, dt,
                    r.velocity, r.stress, uh, sv, rate_v)
    assert ig._predictor[0].size  # the closed predictor, the default, at the free sides
    f_now, f_rate = ig._predictor_data(0.0, dt)
    fused.predict(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_g, *ig._predictor, *ig._closure,
                  f_now, *ig._impose, f_rate, 1.0 / sim.density, dt, r.velocity, sv, acc, uh)
    fused.gradients(vr_ptr, vr_idx, vr_g, *ig._closure, ig._slots_half.values(0.5 * dt), uh, g2)
    fused.advance(sim.elastic, 1.0 / sim.density, dt, g2, r.velocity, r.stress, u,
                  ig.strain_rate)
    v_scheme = (u - integrator.fourth_order_filter(sc, u.copy(), eps))[:, :dim]
    channels = np.zeros(2)
    fused.finish(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_w, *ig._impose,
                 ig._slots_end.values(dt), dt, eps, r.velocity, r.stress, sim.displacement,
                 sim.strain, ig.strain_rate, u, a, b, d, sc.real.volume, sim.density,
                 sim.compliance, channels, np.zeros(sc.real.n), ig._cell_out)
    V, rho = sc.real.volume, sim.density
    expected = 0.5 * rho * np.sum(V[:, None] * (r.velocity ** 2 - v_scheme ** 2))
    assert np.max(r.velocity[:, 1]) == pytest.approx(10.0)
    assert expected > 0
    assert channels[1] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("example, overrides", [
    ("soil_elastic.toml", []),
    ("soil_elastic.toml", ["numerics.hourglass_strain=0"]),
    ("soil_half.toml", ["numerics.source_coupling=split"]),
])
def test_the_backends_agree_on_the_channels(example, overrides):
    """The elastic sample at the defaults runs the hourglass-strain control,
    whose cell filter leaves smooth fields alone: its filter channel is
    1.5e-4 of the external work at 0.03 s (1.9e-3 without the control)."""
    runs = []
    for backend in ("compiled", "reference"):
        sim = tsph.Simulation(_case(example, f"numerics.backend={backend}",
                                    "time.end=0.03", *overrides))
        sim.step(sim.n_steps)
        runs.append(sim)
    compiled, reference = runs
    floor = 5e-5 if compiled.hourglass_strain else 1e-3
    assert compiled.filter_dissipation > floor * compiled.external_work
    # identical elastic steps; the split relaxations differ by their tolerance
    tol = 1e-9 if example == "soil_elastic.toml" else 2e-2
    assert compiled.filter_dissipation == pytest.approx(reference.filter_dissipation, rel=tol)
    assert compiled.constraint_work == pytest.approx(reference.constraint_work, rel=tol,
                                                     abs=1e-4 * compiled.external_work)


def test_the_balance_counts_the_channels():
    sim = tsph.Simulation(_case("soil_half.toml", "time.end=0.03"))
    sim.step(sim.n_steps)
    e = sim.energy()
    stored = e["kinetic"] + e["strain"] - sim.initial_strain_energy + sim.vp_dissipation
    assert sim.physical_balance() == pytest.approx(stored / e["external_work"], rel=1e-12)
    assert sim.balance() == pytest.approx(
        (stored + sim.filter_dissipation) / (e["external_work"] + sim.constraint_work), rel=1e-12)
