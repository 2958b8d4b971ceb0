"""The stiff boundary layer of [speed] item 2 against the method of
characteristics (tests/moc.py), an independent reference.

A Perzyna von Mises bar (gamma = 400 1/s, no hardening, N = 1) at rest
takes a velocity step V at its left end, with rho c V = 2 sigma_y.  The
overstress relaxes within c / (E gamma / (2 sigma_y)) = 0.8 mm of the
front, far below every lattice spacing here, so the source is stiff
(lambda dt of about 10 at 101 particles) and the boundary layer at the
driven end is unresolved: the error there converges slowly for any
coupling, and the test checks that it does converge to the exact
solution, for both couplings.
"""
import numpy as np
import pytest

import moc

from accuracy_cost import SB, stiff_bar

E, RHO, SY, GAMMA, L, V, C = (SB[k] for k in ("E", "rho", "sy", "gamma", "L", "V", "c"))
T_END = 0.5 * L / C
#: MOC cells of the reference: its error near the driven end is 1.5e-5 V
#: (second order, below), 1e-3 of the smallest tsph error checked here
CELLS = 3200


@pytest.fixture(scope="module")
def exact():
    return moc.velocity_step(L, CELLS, T_END, E, RHO, GAMMA, SY, V)


def test_the_characteristics_solution_converges_at_second_order():
    fine = moc.velocity_step(L, 6400, T_END, E, RHO, GAMMA, SY, V)
    errors = []
    for cells in (800, 1600, 3200):
        x, v, s = moc.velocity_step(L, cells, T_END, E, RHO, GAMMA, SY, V)
        stride = 6400 // cells
        assert np.array_equal(x, fine[0][::stride])
        errors.append(np.abs(v - fine[1][::stride]).max() / V)
    # against the finest, the error of the middle one counts 1/3 extra (second order)
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert (rates > 1.9).all(), (errors, rates)
    assert errors[-1] < 2e-5


def test_the_characteristics_front_decays_as_the_closed_form():
    """With gamma = 4 1/s the front's overstress decays over the run
    (exp(-6.3)); the front node follows sigma_y + (rho c V - sigma_y)
    exp(-E gamma t / (2 sigma_y)) to second order in dt."""
    errors = []
    for cells in (400, 800, 1600):
        x, v, s = moc.velocity_step(L, cells, T_END, E, RHO, 4.0, SY, V)
        front = cells // 2
        exact = moc.front_amplitude(T_END, E, RHO, 4.0, SY, V)
        assert s[front + 1] == 0.0 and v[front + 1] == 0.0  # ahead of the front: at rest
        errors.append(abs(abs(s[front]) - exact) / (RHO * C * V - SY))
    assert errors[-1] < 1e-5
    assert np.log2(errors[0] / errors[1]) > 1.9 and np.log2(errors[1] / errors[2]) > 1.9


def _error_near_the_driven_end(n, coupling, exact):
    x_ref, v_ref, _ = exact
    x, v = stiff_bar(n, 0.5, "compiled", coupling)
    stride = CELLS // (n - 1)
    assert np.allclose(x, x_ref[::stride])
    near = x <= 0.1
    return float(np.abs(v - v_ref[::stride])[near].max() / V)


@pytest.mark.parametrize("coupling, bound_101", [("taylor", 0.035), ("split", 0.25)])
def test_the_driven_end_converges_to_the_characteristics_solution(coupling, bound_101, exact):
    """Compiled backend, cfl 0.5.  Measured against the MOC: taylor
    3.1e-2 and 1.9e-2 of V at 101 and 201 particles (rate 0.75), split
    2.2e-1 and 1.1e-1 (rate 0.95); docs/benchmarks.md has the table to
    801 particles."""
    e101 = _error_near_the_driven_end(101, coupling, exact)
    e201 = _error_near_the_driven_end(201, coupling, exact)
    assert e101 < bound_101, e101
    assert np.log2(e101 / e201) > 0.5, (e101, e201)
