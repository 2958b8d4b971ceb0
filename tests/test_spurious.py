"""The spurious-mode energy (tsph_core.energy.spurious) of [accuracy] item 2.

It must vanish for the fields the scheme represents exactly (linear ones),
see the odd-even pattern along a free side that the virtual particles
cannot see, and drive the run summary's warning.
"""
import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import cli, energy, hourglass

from setups import boundary_set, elastic_case

N = 13


def _sim(**numerics):
    return tsph.Simulation(elastic_case(2, boundary_set("base_top", 2), n=N, **numerics))


def _set_displacement(sim, ux, uy, exx, eyy, gxy):
    sim.displacement[:] = np.column_stack([ux, uy])
    sim.strain[:] = np.column_stack([exx, eyy, gxy])


def _free_column_zigzag(sim, amplitude):
    """``amplitude * (-1)^j`` on the free side x = 1, zero elsewhere."""
    x, y = sim.real.x.T
    j = np.rint(y * (N - 1)).astype(int)
    return np.where(np.isclose(x, 1.0), amplitude * (-1.0) ** j, 0.0)


def test_spurious_energy_vanishes_for_linear_fields():
    sim = _sim()
    x, y = sim.real.x.T
    r = sim.real
    r.velocity[:] = np.column_stack([0.3 + 0.2 * x - 0.1 * y, -0.4 * x + 0.5 * y])
    r.stress[:] = np.column_stack([1 + x, 2 - y, 0.5 * x + 0.3 * y])
    # u = (a x + b y, c x + e y), strain (u_x,x, u_y,y, u_x,y + u_y,x)
    a, b, c, e = 1e-3, -2e-3, 5e-4, 3e-3
    _set_displacement(sim, a * x + b * y, c * x + e * y, np.full_like(x, a), np.full_like(x, e),
                      np.full_like(x, b + c))
    en = sim.energy()
    assert sim.spurious_energy() <= 1e-24 * (en["kinetic"] + en["strain"]) + 1e-30


def test_spurious_energy_sees_the_free_side_odd_even_pattern():
    """A zig-zag displacement of the free column has no stress (no other
    energy sees it) but a full hourglass strain; a smooth displacement of the
    same amplitude with its own strain has almost none."""
    sim = _sim()
    x, y = sim.real.x.T
    amp, d = 1e-3, 1.0 / (N - 1)
    _set_displacement(sim, _free_column_zigzag(sim, amp), 0 * x, 0 * x, 0 * x, 0 * x)
    zigzag = sim.spurious_energy()
    # u_x = amp * y^2 (smooth, quadratic): strain (0, 0, 2 amp y)
    _set_displacement(sim, amp * y**2, 0 * x, 0 * x, 0 * x, 2 * amp * y)
    smooth = sim.spurious_energy()
    # the zig-zag's virtual-particle gradient is about amp / d over a strip of
    # width d along the side: energy of order 1/2 E (amp/d)^2 * d * height
    scale = 0.5 * 1.0 * (amp / d) ** 2 * d * 1.0
    assert 0.05 * scale < zigzag < 2 * scale
    assert smooth < 1e-3 * zigzag


def test_injected_free_side_velocity_zigzag_is_damped():
    """[accuracy] acceptance 4, second part: the odd-even velocity pattern on
    the free side (which then also leaves a displacement pattern) loses its
    energy; the spurious kinetic and stress part falls more than 100-fold."""
    sim = _sim()
    r = sim.real
    r.velocity[:, 0] = _free_column_zigzag(sim, 1e-3)
    sim.boundary.impose(0.0, r.velocity, r.stress)
    hg = sim.integrator.hourglass

    def pattern_energy():
        v, s = hg.modes(r.velocity), hg.modes(r.stress)
        return float(np.sum(hg.volume * (np.sum(v**2, 1) + np.sum(s**2, 1))))

    e0 = pattern_energy()
    total0 = sim.energy()["kinetic"]
    sim.step(1000)
    e = sim.energy()
    assert pattern_energy() < 1e-2 * e0
    assert e["kinetic"] + e["strain"] < 1e-2 * total0


def test_run_summary_warns_above_one_percent(capsys):
    sim = _sim()
    cli._warn_spurious(sim)  # nothing at rest
    assert capsys.readouterr().err == ""
    x, y = sim.real.x.T
    r = sim.real
    # a smooth stressed state plus a free-side zig-zag displacement
    r.stress[:] = np.column_stack([0 * x, -1e-3 * (1 + y), 0 * x])
    _set_displacement(sim, _free_column_zigzag(sim, 1e-3), 0 * x, 0 * x, 0 * x, 0 * x)
    cli._warn_spurious(sim)
    err = capsys.readouterr().err
    assert "spurious-mode energy" in err and "warning" in err
    # the two parts, which add up to the whole, each against the strain energy
    real, virtual = sim.spurious_parts()
    assert real + virtual == pytest.approx(sim.spurious_energy(), rel=1e-12)
    assert virtual > 10 * real  # the zig-zag is a displacement pattern
    printed = float(err.split("hourglass strain at the virtual particles ")[1].split()[0])
    assert printed == pytest.approx(100 * virtual / sim.strain_energy(), rel=0.05)
    # and it says where: on the free side x = 1, or the virtual column next to it
    at = float(err.split("spacings of x = (")[1].split(",")[0])
    assert at >= 1.0 - 0.5 / (N - 1) - 1e-3  # printed to four digits
    assert "bands too narrow" not in err  # elastic: no caveat about yielding


def test_the_warning_says_what_the_measure_counts_where_the_soil_yields(capsys):
    """With a viscoplastic model the warning adds that the measure also counts
    the bands' lattice-scale content, which the FE solution has too
    (benchmarks/spurious_fe.py)."""
    from pathlib import Path

    case = tsph.load_case(Path(__file__).parents[1] / "examples" / "soil_half.toml")
    sim = tsph.Simulation(case)
    x, y = sim.real.x.T
    sim.real.stress[:] = np.column_stack([0 * x, -1e4 * (1 + y), 0 * x])
    zig = np.where(np.isclose(x, x.max()), 1e-4 * (-1.0) ** np.rint(y / sim.scene.spacing), 0.0)
    _set_displacement(sim, zig, 0 * x, 0 * x, 0 * x, 0 * x)
    cli._warn_spurious(sim)
    err = capsys.readouterr().err
    assert "spurious-mode energy" in err and "bands too narrow" in err
    assert "benchmarks/spurious_fe.py" in err


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_the_peak_is_where_the_pattern_was_put(backend):
    """A checkerboard velocity confined to two spacings around one interior
    point: the largest share of the spurious-mode energy is within a spacing
    of it, and most of the energy within three."""
    sim = _sim(backend=backend)
    x, y = sim.real.x.T
    d = 1.0 / (N - 1)
    centre = np.array([0.5, 0.25])
    i, j = np.rint(x / d).astype(int), np.rint(y / d).astype(int)
    near = np.hypot(x - centre[0], y - centre[1]) <= 2 * d + 1e-12
    sim.real.velocity[:, 1] = np.where(near, (-1.0) ** (i + j), 0.0)
    at, share = sim.spurious_peak()
    assert np.hypot(*(at - centre)) <= d + 1e-12
    assert share > 0.7


@pytest.mark.parametrize("dim, hypothesis", [(1, None), (2, "plane_stress"), (2, "plane_strain")])
def test_the_compiled_diagnostic_equals_the_reference_formula(dim, hypothesis):
    """The compiled backend's spurious energy (tsph_core.fused.spurious) is
    energy.spurious, the formula written over scipy.sparse, on random fields
    (with a zig-zag on top, so that every term is far from zero)."""
    sim = tsph.Simulation(elastic_case(dim, boundary_set("free", dim), n=N, n_bar=N,
                                       hypothesis=hypothesis))
    assert sim.case.numerics.backend == "compiled"
    rng = np.random.default_rng(7)
    r = sim.real
    for f in (r.velocity, r.stress, sim.displacement, sim.strain):
        f[:] = rng.standard_normal(f.shape)
    ig = sim.integrator
    expected = energy.spurious(hourglass.build(sim.scene.rv, sim.scene.vr, sim.scene.real.volume),
                               sim.scene.rv, sim.scene.virtual.volume, sim.density, sim.elastic,
                               sim.compliance, r.velocity, r.stress, sim.displacement, sim.strain)
    assert expected > 0.1
    assert ig.spurious_energy(r.velocity, r.stress, sim.displacement, sim.strain) == \
        pytest.approx(expected, rel=1e-12)
    # and particle by particle, the shares the warning locates the energy by
    want = energy.spurious_shares(hourglass.build(sim.scene.rv, sim.scene.vr,
                                                  sim.scene.real.volume),
                                  sim.scene.rv, sim.scene.virtual.volume, sim.density,
                                  sim.elastic, sim.compliance, r.velocity, r.stress,
                                  sim.displacement, sim.strain)
    got = ig.spurious_shares(r.velocity, r.stress, sim.displacement, sim.strain)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-14 * expected)
    assert sum(w.sum() for w in want) == pytest.approx(expected, rel=1e-14)
