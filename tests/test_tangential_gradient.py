"""``[numerics] tangential_gradient = "quadratic"`` (tsph_core/boundary.py,
``tangential_fit``; docs/numerics.md, "The free side's tangential
derivative"): the step-2 gradient of the tangential velocity on the sides
where that velocity is free, as a quadratic-consistent fit."""
from pathlib import Path

import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import boundary as bd
from tsph_core.stability import spectral_radius, step_matrix

from fe_reference import tsph_case
from setups import BOUNDARY_SETS, boundary_set, elastic_case

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _closures(tangential):
    sim = tsph.Simulation(tsph_case("soil_elastic.toml", 21, 0.01))
    return sim, bd.compile_boundary(sim.scene, _specs(sim), tangential).closures


def _specs(sim):
    """The half sample's boundary, as compile_boundary takes it."""
    specs = {}
    for vc in sim.boundary.velocity:
        specs.setdefault(vc.side, {"velocity": {}, "traction": {}})["velocity"]["xy"[vc.component]] \
            = vc.value
    return specs


def test_the_fit_is_exact_on_quadratics_where_the_linear_one_is_first_order():
    """On ``f = c (x - 0.5) y + y^2 + 3 x^2 + 2 y``, sampled at the virtual
    particles, the quadratic fit gives the exact gradient at every
    free-side particle it takes (all but three at each end), and the linear
    fit's tangential derivative is off by ``c`` times its stencil's weighted
    mean normal offset: measured -0.526 spacings, first order."""
    sim = tsph.Simulation(tsph_case("soil_elastic.toml", 21, 0.01))
    sc = sim.scene
    xv, yv = sc.virtual.x.T
    c = 4.0

    def f(x, y):
        return c * (x - 0.5) * y + y ** 2 + 3 * x ** 2 + 2 * y

    def exact(x, y):
        return np.array([c * y + 6 * x, c * (x - 0.5) + 2 * y + 2])

    side = sc.sides["right"]
    linear = sc.vr.gradient(f(xv, yv)[:, None])[:, 0, :]
    taken = 0
    for k, i in enumerate(side):
        fit = bd.tangential_fit(sc, int(i), 0)
        if fit is None:
            assert k < 3 or k >= side.size - 3
            continue
        J, weights = fit
        g = f(xv[J], yv[J]) @ weights
        x, y = sc.real.x[i]
        assert g == pytest.approx(exact(x, y), abs=1e-9)
        # the linear fit, one-sided: its tangential derivative is off at first order
        off = (linear[i, 1] - exact(x, y)[1]) / (c * sc.spacing)
        assert -0.7 < off < -0.4, off
        taken += 1
    assert taken == side.size - 6


def test_the_corner_fit_is_exact_on_quadratics_with_the_prescribed_data():
    """At the two particles by each corner of the free side, where the whole
    stencil is cut and the fixed or loaded side prescribes v_y, the fit over
    the virtual particles and those prescribed values is exact on a
    quadratic field sampled at both."""
    sim = tsph.Simulation(tsph_case("soil_elastic.toml", 21, 0.01))
    sc = sim.scene
    vy = next(c for c in sim.boundary.closures if c.component == 1)
    src = np.vstack([sc.virtual.x, sc.real.x[vy.known]])

    def f(p):
        x, y = p.T
        return 4.0 * (x - 0.5) * y + y ** 2 + 3 * x ** 2 + 2 * y

    side = sc.sides["right"]
    for k in (1, 2, side.size - 3, side.size - 2):
        i = int(side[k])
        J, weights = bd.corner_fit(sc, i, vy)
        assert J.max() >= sc.virtual.n  # it uses prescribed data
        x, y = sc.real.x[i]
        assert f(src[J]) @ weights == pytest.approx([4.0 * y + 6 * x, 4.0 * (x - 0.5) + 2 * y + 2],
                                                     abs=1e-9)


def _changed_rows(a_closures, b_closures):
    """``{component: [rows]}`` where two closure lists' weights differ."""
    changed = {}
    for a, b in zip(a_closures, b_closures):
        assert np.array_equal(a.rows, b.rows) and np.array_equal(a.known, b.known)
        for r, row in enumerate(a.rows):
            ga = a.operator.grad[a.operator.indptr[r]:a.operator.indptr[r + 1]]
            gb = b.operator.grad[b.operator.indptr[r]:b.operator.indptr[r + 1]]
            if ga.shape != gb.shape or not np.array_equal(ga, gb):
                changed.setdefault(a.component, []).append(int(row))
    return changed


def test_only_the_free_tangential_velocity_rows_change():
    """The option replaces the tangential velocity's rows on the free side
    (x = 0.5) and on the symmetry plane (x = 0), every particle but the two
    corners (whose v_y the fixed and loaded sides prescribe): 2 x 39 rows
    of the v_y closure, nothing else."""
    sim, linear = _closures("linear")
    _, quadratic = _closures("quadratic")
    assert [c.component for c in linear] == [c.component for c in quadratic]
    changed = _changed_rows(linear, quadratic)
    assert list(changed) == [1]  # v_y
    x, y = sim.real.x[changed[1]].T
    assert np.all(np.isclose(x, 0.5) | np.isclose(x, 0.0)) and len(x) == 78
    h = sim.scene.spacing
    assert y.min() == pytest.approx(h) and y.max() == pytest.approx(1.0 - h)


def test_the_default_fits_the_free_side_only():
    """"auto" resolves to "free": the quadratic fit on the sides that
    prescribe no velocity, here the half sample's free side x = 0.5 and not
    its symmetry plane x = 0 (39 rows of the v_y closure); the explicit
    "quadratic" row for row there."""
    sim, linear = _closures("linear")
    _, free = _closures("free")
    _, quadratic = _closures("quadratic")
    assert sim.tangential_fit == "free"
    changed = _changed_rows(linear, free)
    assert list(changed) == [1]
    x = sim.real.x[changed[1], 0]
    assert np.allclose(x, 0.5) and len(x) == 39
    same = _changed_rows(quadratic, free)
    assert list(same) == [1] and np.allclose(sim.real.x[same[1], 0], 0.0)  # symmetry rows only
    # the simulation's boundary is the one compiled with "free"
    for a, b in zip(sim.boundary.closures, free):
        assert np.array_equal(a.operator.grad, b.operator.grad)


@pytest.mark.parametrize("edit, fit", [
    ({}, "free"),
    ({"numerics": {"tangential_gradient": "linear"}}, "linear"),
    ({"numerics": {"h_factor": 0.9}}, "linear"),
    ({"numerics": {"free_side": "follow"}}, "linear"),
    ({"numerics": {"hourglass": 0.5}}, "linear"),
    ({"numerics": {"boundary_closure": False}}, "linear"),
    # plane strain nu 0.44: D_xy / D_xx 0.786, the measured bound; 0.45 above it
    ({"geometry": {"hypothesis": "plane_strain"}, "material": {"nu": 0.44}}, "free"),
    ({"geometry": {"hypothesis": "plane_strain"}, "material": {"nu": 0.45}}, "linear"),
    # not without the control, which runs for a model without a source
    # term, nor below filter_strength 0.08 (docs/stability.md, "The free-side fit")
    ({"numerics": {"hourglass_strain": 0.0}}, "linear"),
    ({"numerics": {"hourglass_strain": 0.3}}, "free"),
    ({"material": {"model": "perzyna_cam_clay", **{
        k: v for k, v in tsph.load_case(EXAMPLES / "soil_half.toml").material.model_dump(
            by_alias=True).items() if k != "model"}}}, "linear"),
    ({"numerics": {"filter_strength": 0.05}}, "linear"),
    ({"numerics": {"filter_strength": 0.0}}, "linear"),
    ({"numerics": {"filter_strength": 0.08}}, "free"),
])
def test_auto_takes_the_quadratic_fit_where_it_is_measured(edit, fit):
    data = tsph.load_case(EXAMPLES / "soil_elastic.toml").model_dump(by_alias=True)
    for table, keys in edit.items():
        data[table].update(keys)
    assert tsph.Case.model_validate(data).tangential_fit == fit


def test_auto_keeps_the_linear_fit_without_a_free_side():
    """A bar, and the plane wave's strip, whose four sides all prescribe a
    velocity, have no side for the fit."""
    for example in ("bar_pulse.toml", "plane_wave.toml"):
        assert tsph.load_case(EXAMPLES / example).tangential_fit == "linear"


def test_a_free_component_gets_a_closure_of_its_own():
    """Where no side prescribes the tangential component (every side free),
    the option adds a closure with no known data, on the particles it fits."""
    sim = tsph.Simulation(elastic_case(2, boundary_set("free", 2), tangential_gradient="linear"))
    assert sim.boundary.closures == [] or all(c.component >= 2 for c in sim.boundary.closures)
    quadratic = bd.compile_boundary(sim.scene, {}, "quadratic").closures
    added = [c for c in quadratic if c.component < 2]
    assert sorted(c.component for c in added) == [0, 1]
    for c in added:
        assert c.known.size == 0 and c.rows.size == 4 * (13 - 6) // 2


@pytest.mark.parametrize("hypothesis", ["plane_stress", "plane_strain"])
def test_the_backends_agree_to_round_off(hypothesis):
    """The closures are the backends' common input: reference and compiled
    agree to 1e-12 with the option (measured 1.4e-15 in plane stress)."""
    out = []
    for backend in ("reference", "compiled"):
        case = tsph_case("soil_elastic.toml", 21, 0.02)
        case.geometry.hypothesis = hypothesis
        case.numerics.backend = backend
        case.numerics.tangential_gradient = "quadratic"
        sim = tsph.Simulation(case)
        sim.step(sim.n_steps)
        out.append(np.concatenate([sim.real.velocity, sim.real.stress], axis=1))
    assert np.max(np.abs(out[0] - out[1])) <= 1e-12 * np.max(np.abs(out[0]))


@pytest.mark.parametrize("bset, kappa", [
    (b, 0.0) for b in BOUNDARY_SETS if b != "fixed"] + [("free", 0.3)])
def test_spectral_radius_with_the_quadratic_fit(bset, kappa):
    """13 x 13, cfl 0.9, every set with a side whose tangential velocity is
    free, and the free set on 9 x 9 with the hourglass-strain control.
    Measured at most 1 + 6.9e-15 without the control and 1 + 7.7e-8 with it (the
    control's Jordan blocks at 1, tests/test_hourglass_strain.py; the other
    sets with the control, ad hoc: docs/numerics.md)."""
    # the control doubles the unknowns: 9 x 9 keeps its matrix small (three
    # particles a side take the fit there)
    kw = {"hourglass_strain": kappa, "n": 9} if kappa else {"hourglass_strain": 0.0}
    sim = tsph.Simulation(elastic_case(2, boundary_set(bset, 2), cfl=0.9,
                                       tangential_gradient="quadratic", **kw))
    assert spectral_radius(step_matrix(sim)) <= 1 + (1e-10 if not kappa else 2e-6)


def test_energy_does_not_grow_with_the_quadratic_fit(rng):
    """The symmetry set (a free right side and top) from a random start,
    5,000 steps at cfl 0.9: no growth."""
    sim = tsph.Simulation(elastic_case(2, boundary_set("symmetry", 2), cfl=0.9,
                                       tangential_gradient="quadratic"))
    r = sim.real
    r.velocity[:] = rng.normal(size=r.velocity.shape)
    r.stress[:] = rng.normal(size=r.stress.shape)
    sim.boundary.impose(0.0, r.velocity, r.stress)
    e0 = sim.energy()["kinetic"] + sim.energy()["strain"]
    sim.step(5000)
    assert sim.energy()["kinetic"] + sim.energy()["strain"] <= e0 * (1 + 1e-10)


def test_the_case_file_refuses_it_where_it_does_not_apply():
    data = tsph.load_case(EXAMPLES / "soil_elastic.toml").model_dump(by_alias=True)
    data["numerics"]["tangential_gradient"] = "quadratic"
    data["numerics"]["boundary_closure"] = False
    with pytest.raises(ValueError, match="tangential_gradient.*boundary_closure"):
        tsph.Case.model_validate(data)
    bar = tsph.load_case(EXAMPLES / "bar_pulse.toml").model_dump(by_alias=True)
    bar["numerics"]["tangential_gradient"] = "quadratic"
    with pytest.raises(ValueError, match="tangential_gradient.*2D"):
        tsph.Case.model_validate(bar)


def test_a_datum_weight_moves_only_the_fits_that_reach_that_datum():
    """``build_closures``' ``datum_weight`` (a study's hook,
    benchmarks/corner_datum.py): weight 1 gives the closures of every run to
    the last bit; half the weight on sigma_xy at the fixed free corner (0.5, 0)
    changes the sigma_xy closure alone, and only at rows within the kernel's
    reach of that corner."""
    sim = tsph.Simulation(tsph_case("soil_elastic.toml", 9, 0.01))
    b, dim = sim.boundary, sim.scene.dim
    x, y = sim.real.x.T
    corner = int(np.flatnonzero(np.isclose(x, 0.5) & np.isclose(y, 0.0))[0])
    shear = dim + 2
    shipped = bd.build_closures(sim.scene, b.velocity, b.traction)
    assert _changed_rows(shipped, bd.build_closures(sim.scene, b.velocity, b.traction,
                                                    {(shear, corner): 1.0})) == {}
    changed = _changed_rows(shipped, bd.build_closures(sim.scene, b.velocity, b.traction,
                                                       {(shear, corner): 0.5}))
    assert list(changed) == [shear]
    reach = np.hypot(x[changed[shear]] - 0.5, y[changed[shear]])
    assert 0 < reach.max() < 2 * sim.scene.h + 1e-12 and corner in changed[shear]
