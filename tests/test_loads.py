"""Time functions of prescribed boundary values, and exact end time."""
import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import loads


def test_time_functions():
    assert loads.ConstantLoad(kind="constant", value=2.0)(5.0) == 2.0
    r = loads.RampLoad(kind="ramp", value=-1.0, t0=0.05)
    assert (r(0.0), r(0.025), r(0.05), r(1.0)) == (0.0, -0.5, -1.0, -1.0)
    p = loads.PulseLoad(kind="pulse", value=3.0, duration=0.2)
    assert p(0.1) == pytest.approx(3.0) and p(0.05) == pytest.approx(1.5) and p(0.2) == 0.0
    t = loads.TableLoad(kind="table", t=[0.0, 1.0, 3.0], values=[0.0, 2.0, -2.0])
    assert (t(0.5), t(2.0), t(9.0)) == (1.0, 0.0, -2.0)


def test_a_table_interpolates_as_np_interp():
    """The table's own bisection against numpy's interpolation, inside, at
    every knot and outside on both sides."""
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.1, 1.0, 40))
    v = rng.normal(size=40)
    table = loads.TableLoad(kind="table", t=list(t), values=list(v))
    x = np.concatenate([rng.uniform(t[0] - 1, t[-1] + 1, 2000), t])
    np.testing.assert_allclose([table(s) for s in x], np.interp(x, t, v), rtol=0, atol=1e-14)


@pytest.mark.parametrize("end", [0.1, 0.0123, 1e-3])
def test_end_time_is_reached_exactly(end):
    case = tsph.Case(geometry={"kind": "bar", "length": 1.0, "n": 11},
                     material={"model": "linear_elastic", "density": 1, "E": 1, "nu": 0},
                     time={"end": end, "cfl": 0.5})
    sim = tsph.Simulation(case)
    assert sim.dt <= 0.5 * 0.1 / 1.0 + 1e-15
    sim.advance()
    assert sim.time == pytest.approx(end, rel=1e-14)


def test_fixed_dt_is_respected():
    case = tsph.Case(geometry={"kind": "bar", "length": 1.0, "n": 11},
                     material={"model": "linear_elastic", "density": 1, "E": 1, "nu": 0},
                     time={"end": 0.1, "dt": 0.01})
    sim = tsph.Simulation(case)
    assert sim.dt == pytest.approx(0.01) and sim.n_steps == 10


def test_boundary_traction_is_imposed_and_does_work():
    """A constant traction on the right end of a free bar: sigma there equals
    the traction, and the external work equals the kinetic plus strain energy
    to within the scheme's small dissipation."""
    case = tsph.Case(geometry={"kind": "bar", "length": 1.0, "n": 201},
                     material={"model": "linear_elastic", "density": 1, "E": 1, "nu": 0},
                     time={"end": 0.5},
                     boundary=[{"side": "right", "traction": {"x": {"kind": "ramp", "value": 1.0, "t0": 0.1}}}])
    sim = tsph.Simulation(case)
    sim.advance()
    assert sim.real.stress[-1, 0] == pytest.approx(1.0)
    e = sim.energy()
    np.testing.assert_allclose(e["kinetic"] + e["strain"], e["external_work"], rtol=1e-2)
