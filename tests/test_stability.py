"""Acceptance 1 and 2 of [core]: linear stability for every boundary type.

docs/numerics.md explains the formulation; benchmarks/stability.py prints the
same measurements as a table.
"""
import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import energy
from tsph_core.stability import spectral_radius, step_matrix

from setups import BOUNDARY_SETS, boundary_set, elastic_case

DEFAULT_CFL = tsph.Case.model_fields["time"].annotation.model_fields["cfl"].default
LARGEST_CFL = 0.9  # the largest Courant number docs/numerics.md documents


def total(sim):
    e = sim.energy()
    return e["kinetic"] + e["strain"]


#: (dimension, hypothesis): the bar, and the square in plane stress and in
#: plane strain (issue 15, acceptance 2)
SCENES = [(1, None), (2, "plane_stress"), (2, "plane_strain")]


@pytest.mark.parametrize("cfl", [DEFAULT_CFL, LARGEST_CFL])
@pytest.mark.parametrize("bset", list(BOUNDARY_SETS))
@pytest.mark.parametrize("dim, hypothesis", SCENES)
def test_spectral_radius_at_most_one(dim, hypothesis, bset, cfl):
    """The scheme, without the hourglass-strain control that the 2D defaults
    run on a held body ("auto"): its one-step map on 9 x 9 in all four sets,
    both hypotheses, cfl 0.1-0.9, is tests/test_hourglass_strain.py's
    test_spectral_radius_with_the_control (its map also carries the
    displacement and strain, whose Jordan blocks at 1 give 1 + O(1e-7))."""
    sim = tsph.Simulation(elastic_case(dim, boundary_set(bset, dim), cfl=cfl,
                                       hypothesis=hypothesis, hourglass_strain=0.0))
    assert sim.real.stress.shape[1] == (4 if hypothesis == "plane_strain" else 2 * dim - 1)
    assert spectral_radius(step_matrix(sim)) <= 1 + 1e-10


def _random_start(sim, rng):
    r = sim.real
    r.velocity[:] = rng.normal(size=r.velocity.shape)
    r.stress[:] = rng.normal(size=r.stress.shape)
    sim.boundary.impose(0.0, r.velocity, r.stress)


@pytest.mark.parametrize("bset", list(BOUNDARY_SETS))
@pytest.mark.parametrize("dim, hypothesis, cfl, steps", [
    # CI: the largest Courant number, 5,000 steps (about 0.5 s each); the
    # spectral radius test above covers the asymptotic growth at both cfl
    (dim, hyp, LARGEST_CFL, 5000) for dim, hyp in SCENES] + [
    # the long form under the stress marker: 20,000 steps at both Courant
    # numbers (about 2 s each)
    pytest.param(dim, hyp, cfl, 20000, marks=pytest.mark.stress)
    for dim, hyp in SCENES for cfl in (DEFAULT_CFL, LARGEST_CFL)])
def test_energy_does_not_grow(dim, hypothesis, bset, cfl, steps, rng):
    sim = tsph.Simulation(elastic_case(dim, boundary_set(bset, dim), cfl=cfl,
                                       hypothesis=hypothesis))
    _random_start(sim, rng)
    e0 = total(sim)
    sim.step(steps)
    assert sim.external_work == 0.0
    assert total(sim) <= e0 * (1 + 1e-10)


def test_checkerboard_does_not_grow(rng):
    """A seeded checkerboard on all fields decays (it is damped by the filter)."""
    n = 13
    sim = tsph.Simulation(elastic_case(2, boundary_set("free", 2), n=n))
    cb = energy.checkerboard(n, n)
    r = sim.real
    r.velocity[:] = 1e-3 * cb[:, None]
    r.stress[:] = 1e-3 * cb[:, None]
    sim.boundary.impose(0.0, r.velocity, r.stress)

    def amplitude():
        u = np.concatenate([r.velocity, r.stress], axis=1)
        return np.abs(cb @ u).max() / cb.size

    a0 = amplitude()
    sim.step(200)
    a1 = amplitude()
    sim.step(2000)
    a2 = amplitude()
    assert a1 < 0.1 * a0
    assert a2 <= a1


def test_checkerboard_is_a_neutral_mode_without_the_filter():
    """Control for the test above (which runs without the hourglass-strain
    control: a floating body): with the filter off the mode is not damped
    in the interior, so the damping measured there is the filter's doing.
    The control is off here too ("auto" runs it on this held body, with the
    filter off as well)."""
    n = 13
    sim = tsph.Simulation(elastic_case(2, boundary_set("fixed", 2), n=n, filter_strength=0.0,
                                       hourglass_strain=0.0))
    cb = energy.checkerboard(n, n)
    sim.real.velocity[:] = 1e-3 * cb[:, None]
    sim.boundary.impose(0.0, sim.real.velocity, sim.real.stress)
    # particles whose whole two-step stencil (2 x 2h) misses the boundary
    interior = np.all((sim.real.x > 4 * sim.scene.h) & (sim.real.x < 1 - 4 * sim.scene.h), axis=1)
    assert interior.sum() >= 9
    sim.step(1)
    np.testing.assert_allclose(sim.real.velocity[interior, 0], 1e-3 * cb[interior], rtol=1e-12)


@pytest.mark.stress
@pytest.mark.parametrize("bset", list(BOUNDARY_SETS))
def test_energy_does_not_grow_in_200000_steps(bset, rng):
    """The longest form of the energy test above (run with -m stress)."""
    sim = tsph.Simulation(elastic_case(2, boundary_set(bset, 2), cfl=LARGEST_CFL))
    _random_start(sim, rng)
    e0 = total(sim)
    sim.step(200_000)
    assert total(sim) <= e0 * (1 + 1e-10)


def test_the_accepted_region_of_the_stability_map_is_stable():
    """Points drawn at random inside the case file's accepted (cfl, h_factor)
    region (tsph_core.case.CFL_RANGE, H_FACTOR_RANGE, from the map of
    benchmarks/stability_map.py): the one-step map's spectral radius is at
    most 1 for every boundary set drawn, in 1D and 2D."""
    from tsph_core.case import CFL_RANGE, H_FACTOR_RANGE

    rng = np.random.default_rng(12)
    sets = list(BOUNDARY_SETS)
    for dim in (1, 1, 2, 2):
        cfl, h = rng.uniform(*CFL_RANGE), rng.uniform(*H_FACTOR_RANGE)
        bset = sets[rng.integers(len(sets))]
        sim = tsph.Simulation(elastic_case(dim, boundary_set(bset, dim), cfl=cfl, h_factor=h))
        assert spectral_radius(step_matrix(sim)) <= 1 + 1e-10, (dim, bset, cfl, h)


def test_the_region_outside_is_refused_and_is_unstable():
    """Just outside the accepted region the case file refuses, and the map's
    measurement says why: h_factor 1.2 at cfl 0.1 grows in 1D."""
    with pytest.raises(ValueError, match="numerics.h_factor = 1.2 is outside"):
        elastic_case(1, boundary_set("free", 1), cfl=0.1, h_factor=1.2)
    sim = tsph.Simulation(elastic_case(1, boundary_set("free", 1), cfl=0.1, h_factor=1.2,
                                       force=True))
    assert spectral_radius(step_matrix(sim)) > 1 + 1e-6
