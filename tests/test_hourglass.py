"""The hourglass control (tsph_core/hourglass.py, ``[numerics] hourglass``):
its residual, its stability, and what it does to the corner zig-zag.

docs/numerics.md, "Boundary odd-even modes", has the measurements these
tests bound.
"""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

import tsph_core as tsph
from tsph_core import hourglass, scene
from tsph_core.stability import step_matrix

from setups import BOUNDARY_SETS, boundary_set, elastic_case
from zigzag import free_column_pattern


def _stiffness(sc):
    hq = hourglass.quadratic_residual(sc.real.x, sc.real.volume, sc.spacing)
    v = sc.real.volume
    # V^1/2 K V^-1/2 with K = V^-1 H^T V H: symmetric, same spectrum as K
    return hq, (sp.diags(v ** -0.5) @ hq.T @ sp.diags(v) @ hq @ sp.diags(v ** -0.5)).tocsc()


@pytest.mark.parametrize("h_factor", [0.8, 1.0])
def test_the_residual_vanishes_on_quadratics_at_every_particle(h_factor):
    sc = scene.rectangle(0.5, 1.0, 11, 21, h_factor)
    hq, _ = _stiffness(sc)
    x, y = sc.real.x.T
    rng = np.random.default_rng(3)
    for _ in range(3):
        c = rng.normal(size=6)
        f = c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y
        assert np.abs(hq @ f).max() < 1e-10 * np.abs(f).max()
    # a cubic is not reproduced: the residual is not trivially zero
    assert np.abs(hq @ (x ** 3)).max() > 1e-6


def test_the_residual_sees_the_free_column_zig_zag():
    """The pattern N_rv cannot see (tests/test_operators.py) is what the
    control stiffens: its residual is larger than the pattern itself."""
    nx, ny = 11, 21
    sc = scene.rectangle(0.5, 1.0, nx, ny, 1.0)
    hq, _ = _stiffness(sc)
    i, j = np.tile(np.arange(nx), ny), np.repeat(np.arange(ny), nx)
    col = (i == nx - 1) & (j > 0) & (j < ny - 1)
    f = np.where(col, (-1.0) ** j, 0.0)
    assert np.abs((hq @ f)[col]).min() > 1.0


def test_the_largest_eigenvalue_is_the_documented_constant():
    """LAMBDA_MAX, which the case file's limit on kappa uses, bounds the
    spectrum of K on lattices of different sizes and aspect."""
    for nx, ny in ((9, 9), (21, 41)):
        sc = scene.rectangle(1.0, (ny - 1) / (nx - 1), nx, ny, 1.0)
        _, k = _stiffness(sc)
        lam = sla.eigsh(k, k=1, which="LA", return_eigenvectors=False)[0]
        assert 5.0 < lam <= hourglass.LAMBDA_MAX


@pytest.mark.parametrize("kappa, cfl", [(1.0, 0.5), (0.78, 0.9)])
@pytest.mark.parametrize("bset", list(BOUNDARY_SETS))
def test_spectral_radius_with_the_control(bset, kappa, cfl):
    """The one-step map over (velocity, stress, displacement) with the
    control on.  A free body has rigid translations, whose displacement
    grows linearly (a Jordan block at 1): numerically that shows as
    1 + O(1e-8), and the energy test below checks that nothing grows."""
    sim = tsph.Simulation(elastic_case(2, boundary_set(bset, 2), n=9, cfl=cfl, hourglass=kappa))
    radius = np.abs(np.linalg.eigvals(step_matrix(sim))).max()
    assert radius <= 1 + (1e-7 if bset == "free" else 1e-10)


def _energy_run(bset, steps, kappa=1.0, cfl=0.5):
    sim = tsph.Simulation(elastic_case(2, boundary_set(bset, 2), n=9, cfl=cfl, hourglass=kappa))
    rng = np.random.default_rng(5)
    r = sim.real
    r.velocity[:] = rng.normal(size=r.velocity.shape)
    r.stress[:] = rng.normal(size=r.stress.shape)
    sim.displacement[:] = 1e-2 * rng.normal(size=sim.displacement.shape)
    sim.boundary.impose(0.0, r.velocity, r.stress)

    def total():
        e = sim.energy()
        return e["kinetic"] + e["strain"] + sim.hourglass_energy()

    e0 = total()
    sim.step(steps)
    return total(), e0


@pytest.mark.parametrize("bset", ["free", "symmetry"])
def test_energy_with_the_control_does_not_grow(bset):
    """Kinetic + strain + the control's stored energy, from a random start,
    after 5,000 steps at kappa 1 and cfl 0.5."""
    e, e0 = _energy_run(bset, 5000)
    assert e <= e0 * (1 + 1e-10)


@pytest.mark.stress
@pytest.mark.parametrize("kappa, cfl", [(1.0, 0.5), (0.78, 0.9)])
@pytest.mark.parametrize("bset", list(BOUNDARY_SETS))
def test_energy_with_the_control_does_not_grow_in_100000_steps(bset, kappa, cfl):
    """The long form of the test above, for every boundary set, at the
    largest kappa the case file accepts at cfl 0.5 and 0.9 (-m stress)."""
    e, e0 = _energy_run(bset, 100_000, kappa, cfl)
    assert e <= e0 * (1 + 1e-10)


def test_an_injected_zig_zag_is_held_by_the_control():
    """Without the control the pattern has no stiffness: its displacement
    keeps growing or stays where the damping of its velocity left it.  With
    it the pattern oscillates about zero, as a stiff mode does."""
    free, _ = free_column_pattern("hourglass", 0.0)
    held, _ = free_column_pattern("hourglass", 1.0)
    late = slice(len(free) // 2, None)
    assert free[late].min() > 0.5 * free.max()          # not restored
    assert held[late].max() < 0.1 * free[late].min()    # restored


def test_the_case_file_limits_the_control():
    with pytest.raises(ValueError, match="numerics.hourglass = 1 at Courant number 0.9"):
        tsph.load_case("examples/soil_elastic.toml",
                       overrides=["numerics.hourglass=1", "time.cfl=0.9"])
    with pytest.raises(ValueError, match="for 2D lattices"):
        tsph.load_case("examples/bar_pulse.toml", overrides=["numerics.hourglass=0.5"])
