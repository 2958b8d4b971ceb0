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


#: Poisson's ratio of each hypothesis here: plane strain with nu = 0.3 has
#: D_xy / D_xx = 0.43, where follow grows and the case file refuses it
#: (tsph_core.case.FOLLOW_RATIO_MAX = 0.35); nu = 0.25 gives 1/3
NU = {"plane_stress": 0.3, "plane_strain": 0.25}


def _square(bset="free", hypothesis="plane_stress", n=9, **numerics):
    return tsph.Simulation(elastic_case(2, boundary_set(bset, 2), n=n, hypothesis=hypothesis,
                                        nu=NU[hypothesis], free_side="follow", **numerics))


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
        f.apply(new, np.zeros(sim.real.stress.shape), sim.real.volume, sim.density)
        assert np.allclose(new[f.particles[on]], v[f.particles[on]], rtol=0, atol=1e-12)
        # the normal derivative off by e: the follower moves by -s d e
        e = 0.7
        bad = v.copy()
        bad[:, axis] += e * x[:, axis]
        moved = bad.copy()
        f.apply(moved, np.zeros(sim.real.stress.shape), sim.real.volume, sim.density)
        b = f.particles[on]
        expect = bad[b, axis] - f.sign[on] * sim.scene.spacing * e
        assert np.allclose(moved[b, axis], expect, rtol=0, atol=1e-12)


@pytest.mark.parametrize("hypothesis", ["plane_stress", "plane_strain"])
def test_a_linear_velocity_traction_free_with_a_viscoplastic_rate_is_kept(hypothesis, rng):
    """With the source inside the step, the conditions are those of sigma_dot
    = D (eps_dot - eps_dot_vp): a linear velocity whose stress rate has zero
    traction for a given uniform eps_dot_vp (plane strain: with an
    out-of-plane component, which D couples in) is kept with that rate, and
    changed without it, by d (D eps_dot_vp)_a / D_aa along the normal."""
    sim = _square(hypothesis=hypothesis)
    f = sim.integrator._following
    D = sim.elastic
    ns, x, d = D.shape[0], sim.real.x, sim.scene.spacing
    vp = rng.normal(size=ns)
    for axis in (0, 1):
        on = f.axis == axis
        t = 1 - axis
        grad = np.zeros((2, 2))
        grad[t, t], grad[axis, t] = rng.normal(size=2)
        # (D (eps_dot - vp))_a = 0 and its shear component = 0
        grad[axis, axis] = (-D[axis, t] * grad[t, t] + D[axis] @ vp) / D[axis, axis]
        grad[t, axis] = -grad[axis, t] + D[2] @ vp / D[2, 2]
        rate = np.array([grad[0, 0], grad[1, 1], grad[0, 1] + grad[1, 0]] + [0.0] * (ns - 3))
        sigma_dot = D @ (rate - vp)
        assert max(abs(sigma_dot[axis]), abs(sigma_dot[2])) < 1e-12 * np.abs(sigma_dot).max()
        v = x @ grad.T + rng.normal(size=2)
        b = f.particles[on]
        kept = v.copy()
        f.apply(kept, np.zeros((x.shape[0], ns)), sim.real.volume, sim.density,
                np.tile(vp, (f.particles.size, 1)))
        assert np.allclose(kept[b], v[b], rtol=0, atol=1e-12)
        elastic = v.copy()
        f.apply(elastic, np.zeros((x.shape[0], ns)), sim.real.volume, sim.density)
        shift = f.sign[on] * d * (D[axis] @ vp) / D[axis, axis]
        assert np.allclose(elastic[b, axis], v[b, axis] - shift, rtol=0, atol=1e-12)


@pytest.mark.parametrize("hypothesis", ["plane_stress", "plane_strain"])
def test_the_followers_take_the_inner_particles_free_stress(hypothesis, rng):
    """The stress components a side's traction leaves free (sigma_tt, and
    sigma_zz in plane strain) are copied from the particle one spacing in,
    with the state variables; the held ones (sigma_aa, sigma_at) are kept;
    the energy returned is the change of kinetic plus strain energy."""
    sim = _square(hypothesis=hypothesis)
    f, C = sim.integrator._following, np.linalg.inv(sim.elastic)
    n, ns = sim.real.stress.shape
    V, rho = sim.real.volume, sim.density
    v, s = rng.normal(size=(n, 2)), rng.normal(size=(n, ns))
    q = rng.normal(size=(n, 2))
    v1, s1, q1 = v.copy(), s.copy(), q.copy()
    work, _ = f.apply(v1, s1, V, rho, state=q1)
    assert np.array_equal(q1[f.particles], q[f.inner])
    b, a = f.particles, f.axis
    rows = np.arange(b.size)
    free = [c for c in range(ns) if c != 2]  # the shear component is always held
    for k in rows:
        for c in free:
            expect = s[f.inner[k], c] if c != a[k] else s[b[k], c]
            assert s1[b[k], c] == expect
        assert s1[b[k], 2] == s[b[k], 2]
    others = np.setdiff1d(np.arange(n), b)
    assert np.array_equal(s1[others], s[others]) and np.array_equal(v1[others], v[others])
    assert np.array_equal(q1[others], q[others])

    def energy(v, s):
        return 0.5 * np.sum(V * (rho * np.sum(v * v, axis=1) + np.einsum("ij,jk,ik->i", s, C, s)))

    assert work == pytest.approx(energy(v1, s1) - energy(v, s), rel=1e-12)


def test_the_plastic_rate_is_the_strain_rate_the_stress_update_left_out(rng):
    """eps_dot_vp = eps_dot - C (sigma_after - sigma_before) / dt at the inner
    particles: an elastic update gives zero, and an update that leaves out
    D vp dt gives vp back."""
    sim = _square()
    f, D = sim.integrator._following, sim.elastic
    n, ns, dt = sim.real.n, D.shape[0], 1e-3
    rate, before = rng.normal(size=(n, ns)), rng.normal(size=(n, ns))
    vp = rng.normal(size=(n, ns))
    assert np.abs(f.plastic_rate(rate, before, before + dt * rate @ D.T, dt)).max() < 1e-12
    after = before + dt * (rate - vp) @ D.T
    np.testing.assert_allclose(f.plastic_rate(rate, before, after, dt), vp[f.inner],
                               rtol=0, atol=1e-10)


@pytest.mark.parametrize("cfl", [0.5, 0.9])
@pytest.mark.parametrize("bset", [b for b in BOUNDARY_SETS if b != "fixed"])  # none follow there
@pytest.mark.parametrize("hypothesis", ["plane_stress", "plane_strain"])
def test_spectral_radius_at_most_one(hypothesis, bset, cfl):
    """Measured: round-off (|lambda| - 1 within 1e-14) for the sets with a
    free side (the free set has four free/free corners), both hypotheses,
    here at 13 x 13, and up to 31 x 31 in benchmarks/free_side_stability.py;
    the second-order one-sided form grew by 3.9e-5 a step
    (benchmarks/free_side_extrapolation.py)."""
    sim = tsph.Simulation(elastic_case(2, boundary_set(bset, 2), n=13, cfl=cfl, force=True,
                                       hypothesis=hypothesis, nu=NU[hypothesis],
                                       free_side="follow"))
    assert spectral_radius(step_matrix(sim)) <= 1 + 1e-10


def test_copying_the_free_stress_is_what_keeps_the_followers_stable():
    """Fixed base and top, plane stress, 17 x 17, cfl 0.5: with the velocity
    alone (each follower keeping the stress of its own step 2, the option
    before the copy) the step grows, by 3.5e-7 here and 4e-5 at 21 x 21 and
    on the 21 x 41 half sample (benchmarks/free_side_stability.py); with the
    copy it does not."""
    from free_side_stability import VelocityOnly

    sim = _square("base_top", n=17, cfl=0.5)
    assert spectral_radius(step_matrix(sim)) <= 1 + 1e-10
    f = sim.integrator._following
    sim.integrator._following = VelocityOnly(**{k: getattr(f, k)
                                                for k in f.__dataclass_fields__})
    assert spectral_radius(step_matrix(sim)) > 1 + 1e-7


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


@pytest.mark.parametrize("coupling", ["split", "taylor"])
def test_the_backends_agree_with_a_source_as_without_followers(coupling):
    """soil_half to 0.03 s (yielding from 0.017 s): the backends' source
    integrations differ (split: NumPy sub-cycling against ROS3P; taylor:
    the interpolated source against ROS3P per particle), by 7e-3 (split)
    and 0.1 (taylor) of the velocity here; the followers, applied after the
    elastic update (split) or after the step with the step's viscoplastic
    rate (taylor), add nothing to that difference (measured: they reduce
    it, except the reference's velocity with taylor, 1.3 times).  Balances
    measured: 1.000-1.005 split, 1.004-1.028 taylor (the reference's
    interpolated source the farthest, 1.019 without followers)."""
    limit = {"split": 0.01, "taylor": 0.035}[coupling]
    diff = {}
    for free_side in ("momentum", "follow"):
        a, b = (_short("soil_half.toml", backend, free_side, source_coupling=coupling)
                for backend in ("reference", "compiled"))
        diff[free_side] = [np.abs(x - y).max() / np.abs(x).max()
                           for x, y in zip(_fields(a), _fields(b))]
        assert abs(a.balance() - 1) < limit and abs(b.balance() - 1) < limit
    assert all(f <= 1.5 * m + 1e-12 for f, m in zip(diff["follow"], diff["momentum"])), diff


@pytest.mark.parametrize("coupling", ["split", "taylor"])
def test_the_seed_case_runs_with_followers(coupling):
    """soil_half (gamma = 20 1/s) to 0.1 s at 11 x 21: the bands form (peak
    ebar_vp well above the first yield), nothing blows up, and the balance
    stays within 5 %."""
    c = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    c.geometry.nx, c.geometry.ny = 11, 21
    c.numerics.free_side, c.numerics.source_coupling = "follow", coupling
    sim = tsph.Simulation(c)
    sim.advance()
    ebar = sim.real.state[:, [s.name for s in sim.model.state].index("ebar_vp")]
    assert ebar.max() > 0.1
    assert abs(sim.balance() - 1) < 0.05


def _validate(data):
    return tsph.Case.model_validate(data)


def test_follow_is_refused_for_a_bar_and_taken_with_either_coupling():
    bar = tsph.load_case(ROOT / "examples" / "bar_pulse.toml").model_dump(by_alias=True)
    bar["numerics"]["free_side"] = "follow"
    with pytest.raises(pydantic.ValidationError, match="numerics.free_side: 'follow' is for 2D"):
        _validate(bar)
    soil = tsph.load_case(ROOT / "examples" / "soil_half.toml").model_dump(by_alias=True)
    soil["numerics"]["free_side"] = "follow"
    for coupling in ("auto", "taylor", "split"):
        soil["numerics"]["source_coupling"] = coupling
        assert _validate(soil).numerics.free_side == "follow"


@pytest.mark.parametrize("hypothesis, nu", [("plane_strain", 0.3), ("plane_stress", 0.4)])
def test_follow_is_refused_where_it_grows(hypothesis, nu):
    """Above D_xy / D_xx = 0.35 (measured: 0.40 grows by 5.7e-7 a step at 31 x
    31, 0.43, plane strain with nu = 0.3, by 5.8e-6 at 21 x 21): refused,
    with the field named."""
    data = elastic_case(2, boundary_set("free", 2), hypothesis=hypothesis,
                        nu=nu).model_dump(by_alias=True)
    data["numerics"]["free_side"] = "follow"
    with pytest.raises(pydantic.ValidationError, match="numerics.free_side: 'follow' grows"):
        _validate(data)
    data["material"]["nu"] = 0.25 if hypothesis == "plane_strain" else 0.35
    assert _validate(data).numerics.free_side == "follow"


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
