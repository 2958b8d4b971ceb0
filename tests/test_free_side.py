"""``[numerics] free_side = "follow"`` (tsph_core.boundary.Following): a free
side whose velocity follows the interior through the traction-free
conditions in rate form.  Its comparison with finite elements is in
tests/test_fe_comparison.py; docs/numerics.md has the measurements."""
from pathlib import Path

import numpy as np
import pydantic
import pytest

import tsph_core as tsph
from tsph_core.boundary import following
from tsph_core.stability import spectral_radius, step_matrix

from setups import BOUNDARY_SETS, boundary_set, elastic_case

ROOT = Path(__file__).parents[1]


def _square(bset="free", hypothesis="plane_stress", **numerics):
    return tsph.Simulation(elastic_case(2, boundary_set(bset, 2), n=9, hypothesis=hypothesis,
                                        free_side="follow", **numerics))


def test_the_followers_are_the_free_sides_without_their_corners():
    sim = tsph.Simulation(tsph.load_case(ROOT / "examples" / "soil_elastic.toml"))
    f = following(sim.scene, sim.boundary, sim.elastic)
    x, y = sim.real.x.T
    d = sim.scene.spacing
    # the half sample: symmetry left, fixed base, loaded top, free right side
    side = np.flatnonzero(np.isclose(x, 0.5) & (y > 0.5 * d) & (y < 1.0 - 0.5 * d))
    assert sorted(f.particles) == sorted(side)
    assert np.allclose(x[f.inner], 0.5 - d) and np.allclose(y[f.inner], y[f.particles])
    assert np.allclose(y[f.ahead] - y[f.inner], d) and np.allclose(y[f.inner] - y[f.behind], d)
    # every side free: all four, corners left out; every side fixed: none
    assert _square().integrator._following.particles.size == 4 * 7
    assert _square("fixed").integrator._following.particles.size == 0


@pytest.mark.parametrize("hypothesis", ["plane_stress", "plane_strain"])
def test_a_traction_free_linear_velocity_is_kept_on_every_side(hypothesis, rng):
    """v = A x + b with dv_x/dx = -r dv_y/dy on the sides x = const and
    dv_y/dy = -r dv_x/dx on y = const (r = D_xy / D_xx), and zero
    shear rate: each follower's new velocity is its own.  A velocity that
    breaks the conditions is changed, by d times the normal derivative's
    error, with the outward sign of each side."""
    sim = _square(hypothesis=hypothesis)
    f = sim.integrator._following
    D = sim.elastic
    r = D[0, 1] / D[0, 0]
    x = sim.real.x
    # a rotation rate w, and equal normal rates that are traction free on
    # both kinds of side only with r = 1: use a field per side kind instead
    for axis in (0, 1):
        on = f.axis == axis
        t = 1 - axis
        grad = np.zeros((2, 2))  # grad[c, k] = dv_c / dx_k
        grad[t, t] = rng.normal()
        grad[axis, axis] = -r * grad[t, t]
        grad[axis, t] = rng.normal()
        grad[t, axis] = -grad[axis, t]
        # the field is traction free on these sides: sigma_dot . n = 0 there
        rate = [grad[0, 0], grad[1, 1], grad[0, 1] + grad[1, 0]] + [0.0] * (D.shape[0] - 3)
        sigma_dot = D @ np.array(rate)
        assert abs(sigma_dot[axis]) < 1e-12 * np.abs(sigma_dot).max() and abs(sigma_dot[2]) < 1e-12
        v = x @ grad.T + rng.normal(size=2)
        new = v.copy()
        f.apply(new, sim.real.volume, sim.density)
        assert np.allclose(new[f.particles[on]], v[f.particles[on]], rtol=0, atol=1e-12)
        # the normal derivative off by e: the follower moves by -s d e
        e = 0.7
        bad = v.copy()
        bad[:, axis] += e * x[:, axis]
        moved = bad.copy()
        f.apply(moved, sim.real.volume, sim.density)
        b = f.particles[on]
        expect = bad[b, axis] - f.sign[on] * sim.scene.spacing * e
        assert np.allclose(moved[b, axis], expect, rtol=0, atol=1e-12)


@pytest.mark.parametrize("cfl", [0.5, 0.9])
@pytest.mark.parametrize("bset", [b for b in BOUNDARY_SETS if b != "fixed"])  # none follow there
@pytest.mark.parametrize("hypothesis", ["plane_stress", "plane_strain"])
def test_spectral_radius_at_most_one(hypothesis, bset, cfl):
    """Measured: round-off (|lambda| - 1 within 1e-14) for the sets with a
    free side (the free set has four free/free corners), both hypotheses,
    cfl 0.1-0.9; the second-order one-sided form grew by 3.9e-5 a step
    (benchmarks/free_side_extrapolation.py)."""
    sim = tsph.Simulation(elastic_case(2, boundary_set(bset, 2), n=9, cfl=cfl, force=True,
                                       hypothesis=hypothesis, free_side="follow"))
    assert spectral_radius(step_matrix(sim)) <= 1 + 1e-10


def _short(example, backend, free_side, **numerics):
    c = tsph.load_case(ROOT / "examples" / example)
    c.geometry.nx, c.geometry.ny = 11, 21
    c.time.end = 0.03
    c.numerics.free_side, c.numerics.backend = free_side, backend
    for k, v in numerics.items():
        setattr(c.numerics, k, v)
    s = tsph.Simulation(c)
    s.advance()
    return s


def _fields(s):
    return (s.real.velocity, s.real.stress, s.displacement)


def test_the_backends_agree_to_round_off_on_the_elastic_half_sample():
    a, b = (_short("soil_elastic.toml", backend, "follow") for backend in ("reference", "compiled"))
    for x, y in zip(_fields(a), _fields(b)):
        assert np.abs(x - y).max() <= 1e-12 * np.abs(x).max()
    assert b.constraint_work == pytest.approx(a.constraint_work, rel=1e-12)
    assert b.external_work == pytest.approx(a.external_work, rel=1e-12)


def test_the_backends_agree_with_the_split_coupling_as_without_followers():
    """soil_half to 0.03 s (yielding from 0.017 s), split: the backends'
    relaxations differ (NumPy sub-cycling against ROS3P), by 5e-3 of the
    velocity here; the followers, applied between the elastic update and
    the second relaxation on both, add nothing to that difference."""
    diff = {}
    for free_side in ("momentum", "follow"):
        a, b = (_short("soil_half.toml", backend, free_side, source_coupling="split")
                for backend in ("reference", "compiled"))
        diff[free_side] = [np.abs(x - y).max() / np.abs(x).max()
                           for x, y in zip(_fields(a), _fields(b))]
        assert abs(a.balance() - 1) < 0.01 and abs(b.balance() - 1) < 0.01
    assert all(f <= 1.5 * m + 1e-12 for f, m in zip(diff["follow"], diff["momentum"])), diff


def test_the_seed_case_runs_split_with_followers():
    """soil_half (gamma = 20 1/s) to 0.1 s, split coupling, at 11 x 21: the
    bands form (peak ebar_vp well above the first yield), nothing blows up,
    and the balance stays within 5 %."""
    c = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    c.geometry.nx, c.geometry.ny = 11, 21
    c.numerics.free_side, c.numerics.source_coupling = "follow", "split"
    sim = tsph.Simulation(c)
    sim.advance()
    ebar = sim.real.state[:, [s.name for s in sim.model.state].index("ebar_vp")]
    assert ebar.max() > 0.1
    assert abs(sim.balance() - 1) < 0.05


def _validate(data):
    return tsph.Case.model_validate(data)


def test_follow_is_refused_for_a_bar_and_with_the_taylor_coupling():
    bar = tsph.load_case(ROOT / "examples" / "bar_pulse.toml").model_dump(by_alias=True)
    bar["numerics"]["free_side"] = "follow"
    with pytest.raises(pydantic.ValidationError, match="numerics.free_side: 'follow' is for 2D"):
        _validate(bar)
    soil = tsph.load_case(ROOT / "examples" / "soil_half.toml").model_dump(by_alias=True)
    soil["numerics"]["free_side"] = "follow"
    for coupling in ("auto", "taylor"):
        soil["numerics"]["source_coupling"] = coupling
        with pytest.raises(pydantic.ValidationError, match='source_coupling = "split"'):
            _validate(soil)
    soil["numerics"]["source_coupling"] = "split"
    assert _validate(soil).numerics.free_side == "follow"


def test_follow_with_the_hourglass_control_is_refused_and_grows():
    """Measured: with kappa = 1 and the followers, a 9 x 9 lattice with a
    fixed base and top grows by 8.1e-4 a step at cfl 0.5."""
    data = elastic_case(2, boundary_set("base_top", 2), n=9).model_dump(by_alias=True)
    data["numerics"].update(free_side="follow", hourglass=1.0)
    with pytest.raises(pydantic.ValidationError, match="hourglass control"):
        _validate(data)
    data["numerics"]["free_side"] = "momentum"
    sim = tsph.Simulation(_validate(data))
    sim.integrator._following = following(sim.scene, sim.boundary, sim.elastic)
    assert spectral_radius(step_matrix(sim)) > 1 + 1e-4
