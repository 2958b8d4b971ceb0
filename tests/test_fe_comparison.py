"""tsph against the independent finite-element oracle (issue 9 item 4).

The elastic half soil sample under a C^2-smooth load (benchmarks/fe_reference.py
builds both runs; its tables have the larger lattices).  What holds is
asserted here: the field away from the two singular corners, and that the
spurious-mode energy does not flag the FE solution.  What does not hold yet
(the free-side column next to the corners, issue 9 acceptance 1) is in
docs/numerics.md with its numbers.
"""
import functools

import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import energy

import corner_types
from fe_reference import column as fe_column
from fe_reference import elastic_fe, rms, tsph_case

T = 0.1
#: one worker runs this file, so that its module fixtures are computed once
#: (pyproject.toml's --dist loadgroup)
pytestmark = pytest.mark.xdist_group("fe_comparison")


@pytest.fixture(scope="module")
def pair():
    """tsph without the hourglass-strain control (the scheme the tests below
    compare the controls and options with; the defaults run the control,
    test_the_hourglass_strain_control_holds_the_free_column), and FE."""
    case = tsph_case("soil_elastic.toml", 21, T)
    case.numerics.hourglass_strain = 0.0
    sim = tsph.Simulation(case)
    sim.advance()
    # FE: 20 x 40 Q9 elements, whose 41 x 81 nodes include every particle
    fe = elastic_fe(20, (T,))
    return sim, fe


def test_field_away_from_the_corners_matches_fe(pair):
    sim, fe = pair
    pts = sim.real.x
    x, y = pts.T
    far = (np.hypot(x - 0.5, y) > 0.1) & (np.hypot(x - 0.5, y - 1.0) > 0.1)
    off = (np.hypot(x - 0.5, y) > 0.05) & (np.hypot(x - 0.5, y - 1.0) > 0.05)
    u_fe, v_fe, s_fe = fe.displacement_at(pts, 0), fe.velocity_at(pts, 0), fe.stress_at(pts, 0)
    # measured 0.024, 0.0037 and 0.0084 (0.033, 0.0038 and 0.0087 with the
    # seed's predictor); the corner column alone makes the all-particle u_x
    # error 0.13 (benchmarks/results/fe_reference.txt)
    assert rms(sim.displacement[:, 0], u_fe[:, 0], far) < 0.03
    assert rms(sim.real.velocity[:, 1], v_fe[:, 1], far) < 0.0045
    assert rms(sim.real.stress[:, 1], s_fe[:, 1], off) < 0.01
    # the loading: the top has moved by the integral of the smooth ramp
    top = np.isclose(y, 1.0)
    # int_0^T v_y dt: the smootherstep over t0 = 0.05 s averages 1/2 [m]
    drop = -(0.05 / 2 + (T - 0.05))
    assert sim.displacement[top, 1] == pytest.approx(drop, rel=1e-3)
    assert u_fe[top, 1] == pytest.approx(drop, rel=1e-3)


def test_spurious_energy_does_not_flag_the_fe_solution(pair):
    """The FE fields, sampled at the particles and given to the same measure,
    carry almost no spurious-mode energy: what it reports for tsph is tsph's."""
    sim, fe = pair
    pts = sim.real.x
    s_fe = fe.stress_at(pts, 0)
    strain = s_fe @ sim.compliance.T  # elastic: eps = D^-1 sigma
    args = (sim.integrator.hourglass, sim.scene.rv, sim.scene.virtual.volume, sim.density,
            sim.elastic, sim.compliance)
    fe_spurious = energy.spurious(*args, fe.velocity_at(pts, 0), s_fe, fe.displacement_at(pts, 0),
                                  strain)
    fe_strain = energy.strain(sim.real.volume, sim.compliance, s_fe)
    # measured 6.9e-4 of the strain energy, and tsph 117 times the FE value
    assert fe_spurious < 2e-3 * fe_strain
    assert sim.spurious_energy() > 10 * fe_spurious


def test_the_closed_predictor_is_closer_to_fe_than_the_seeds(pair):
    """Step 1's predictor (``[numerics] predictor``, docs/numerics.md): with
    the seed's, the virtual particles next to the clamped/free corners get a
    velocity every step that the real particles do not have.  Measured
    against this FE at 21 x 41, t = 0.1 s, closed / seed: u_x over all
    particles 0.126 / 0.199, v_y 0.0144 / 0.0170; u_x at the first particle
    above the fixed corner 5.8 / 9.4 times FE (the zig-zag remains); the
    spurious-mode energy 0.082 / 0.17 of the strain energy."""
    sim, fe = pair
    assert sim.predictor == "closed"
    case = tsph_case("soil_elastic.toml", 21, T)
    case.numerics.predictor = "seed"
    case.numerics.hourglass_strain = 0.0
    seed = tsph.Simulation(case)
    seed.advance()
    pts = sim.real.x
    u_fe, v_fe = fe.displacement_at(pts, 0), fe.velocity_at(pts, 0)
    every = np.ones(len(pts), dtype=bool)
    err = {k: [rms(s.displacement[:, 0], u_fe[:, 0], every),
               rms(s.real.velocity[:, 1], v_fe[:, 1], every)] for k, s in (("closed", sim),
                                                                         ("seed", seed))}
    assert err["closed"][0] < 0.7 * err["seed"][0]
    assert err["closed"][1] < 0.92 * err["seed"][1]
    low, _ = fe_column(*pts.T)
    assert sim.displacement[low[0], 0] < 0.7 * seed.displacement[low[0], 0]
    assert sim.spurious_energy() / sim.strain_energy() < 0.6 * (seed.spurious_energy()
                                                                / seed.strain_energy())


def test_the_hourglass_control_removes_the_zig_zag(pair):
    """With ``[numerics] hourglass = 1`` (tsph_core/hourglass.py), the free
    column next to the fixed corner is smooth, and the whole-field error
    falls.  Measured against this FE at 21 x 41, t = 0.1 s: tsph / FE for
    u_x at the first five particles 1.59 / 1.62 / 1.50 / 1.35 / 1.22
    (without the control, with the default closed predictor, 5.83 / 0.18 /
    1.84 / 1.07 / 1.14), and the all-particle u_x error 0.061 (0.126
    without; the control takes the seed's predictor).  The particles next to the
    singular corner stay above FE: issue 9 acceptance 1 (25 %) does not hold.
    At cfl 0.5, where it was measured: at the default 0.75, near the
    control's limit of 0.79, the balance is 1.0024."""
    sim0, fe = pair
    case = tsph_case("soil_elastic.toml", 21, T, cfl=0.5)
    case.numerics.hourglass = 1.0
    sim = tsph.Simulation(case)
    sim.advance()
    pts = sim.real.x
    x, y = pts.T
    low, high = fe_column(x, y)
    u_fe = fe.displacement_at(pts, 0)
    for s in (sim0, sim):
        assert np.allclose(s.real.x, pts)
    for rows in (low, high):
        ratio = sim.displacement[rows, 0] / u_fe[rows, 0]
        assert np.all((ratio > 1.0) & (ratio < 1.8))
        # no odd-even alternation: the column rises monotonically, as FE's does
        assert np.all(np.diff(sim.displacement[rows, 0]) * np.sign(np.diff(u_fe[rows, 0])) > 0)
        # the control's reference: without it, the first particle is far off
        assert sim0.displacement[rows[0], 0] / u_fe[rows[0], 0] > 4
    every = np.ones(len(x), dtype=bool)
    assert rms(sim.displacement[:, 0], u_fe[:, 0], every) < 0.08
    assert rms(sim0.displacement[:, 0], u_fe[:, 0], every) > 0.1
    assert abs(sim.balance() - 1) < 2e-3


def test_the_hourglass_strain_control_holds_the_free_column(pair):
    """At the defaults, ``[numerics] hourglass_strain = "auto"``, which is the
    control at 0.3 for this linear elastic case (tsph_core/hourglass.py), the
    first five particles above the fixed corner and below the loaded one
    are within 25 % of FE (issue 9 acceptance 1 at this lattice), the
    whole field is closer to FE and the spurious-mode energy is below 0.1 %
    of the strain energy (acceptance 4 on this example).  Measured against
    this FE at 21 x 41, t = 0.1 s: tsph / FE 1.229 / 1.057 / 1.060 / 1.031 /
    1.039 on both columns (5.83 / 0.18 / 1.84 / 1.08 / 1.14 without); u_x
    over all particles 0.017 (0.126), v_y 0.0008 (0.0144), sigma_yy off the
    corners 0.0053 (0.0084); spurious energy 1.2e-4 of U (0.082); balance
    1.0021 (docs/numerics.md: the excess is not the control's own work)."""
    sim0, fe = pair
    sim = tsph.Simulation(tsph_case("soil_elastic.toml", 21, T))
    assert sim.hourglass_strain == 0.3 and sim0.hourglass_strain == 0.0
    sim.advance()
    pts = sim.real.x
    assert np.allclose(sim0.real.x, pts)
    x, y = pts.T
    u_fe, v_fe, s_fe = fe.displacement_at(pts, 0), fe.velocity_at(pts, 0), fe.stress_at(pts, 0)
    low, high = fe_column(x, y)
    for rows in (low, high):
        ratio = sim.displacement[rows, 0] / u_fe[rows, 0]
        assert np.all(np.abs(ratio - 1) < 0.25), ratio
        assert np.all(np.diff(sim.displacement[rows, 0]) * np.sign(np.diff(u_fe[rows, 0])) > 0)
        assert sim0.displacement[rows[0], 0] / u_fe[rows[0], 0] > 4  # the default, for scale
    every = np.ones(len(x), dtype=bool)
    off = (np.hypot(x - 0.5, y) > 0.05) & (np.hypot(x - 0.5, y - 1.0) > 0.05)
    assert rms(sim.displacement[:, 0], u_fe[:, 0], every) < 0.025
    assert rms(sim.real.velocity[:, 1], v_fe[:, 1], every) < 0.0015
    assert rms(sim.real.stress[:, 1], s_fe[:, 1], off) < 0.007
    assert sim.spurious_energy() < 1e-3 * sim.strain_energy()
    assert abs(sim.balance() - 1) < 3e-3


@functools.cache
def _fe_every_0_02_s(end):
    times = tuple(np.round(np.arange(0.06, end + 1e-9, 0.02), 3))
    return times, elastic_fe(20, times)


def _first_row_against_fe(end, filter_strength):
    """tsph / FE for u_x at (0.5, h) and (0.5, 1 - h), 21 x 41, every 0.02 s
    from 0.06 s (the load's ramp ends at 0.05 s) to ``end``, at the defaults
    but for the filter: "auto" runs the hourglass-strain control with the
    filter off too (benchmarks/corner_growth.py measures it to 0.6 s
    against FE 40 x 80)."""
    from corner_growth import track

    times, fe = _fe_every_0_02_s(end)
    case = tsph_case("soil_elastic.toml", 21, end)
    case.numerics.filter_strength = filter_strength
    assert case.strain_kappa == 0.3
    assert case.tangential_fit == ("free" if filter_strength else "linear")
    rows = track(tsph.Simulation(case), fe, times)
    return np.array([(r["ratio_h"], r["ratio_1_minus_h"]) for r in rows])


@pytest.mark.parametrize("filter_strength", [0.1, 0.0])
def test_the_controlled_first_row_does_not_grow_to_0_2_s(filter_strength):
    """Issue 9 acceptance 2, reduced for the default suite (the 0.6 s run is
    the stress test below): with the default filter and with none, u_x at
    the particles next to the two corners stays within 30 % of FE once the
    load's ramp is over.  Measured: 1.228 (1.238 with no filter) at 0.06 s,
    falling to 1.185 (1.164) at 0.2 s.  During the ramp it is higher, so
    the acceptance's "throughout" does not hold there: 1.33 (1.32) at
    0.02 s against FE 40 x 80 (benchmarks/results/corner_growth.txt)."""
    ratio = _first_row_against_fe(0.2, filter_strength)
    assert np.all(np.abs(ratio - 1) < 0.3), ratio
    assert ratio[-1].max() <= ratio[0].min()  # it falls in time: no growth


@pytest.mark.stress
@pytest.mark.parametrize("filter_strength", [0.1, 0.0])
def test_the_controlled_first_row_does_not_grow_to_0_6_s(filter_strength):
    """Acceptance 2 in full: to 0.6 s.  Measured 1.174 (1.118 with no filter)
    at 0.6 s."""
    ratio = _first_row_against_fe(0.6, filter_strength)
    assert np.all(np.abs(ratio - 1) < 0.3), ratio
    assert ratio[-1].max() <= ratio[0].min()


def test_the_quadratic_tangential_fit_brings_the_free_sides_stress_closer_to_fe(pair):
    """``[numerics] tangential_gradient = "quadratic"`` (tests/test_tangential_gradient.py).
    Elastic half sample, 21 x 41, hourglass_strain 0.3, t = 0.1 s, against
    FE 20 x 40: sigma_yy on the free column, more than 0.2 m from the two
    corners, is four times closer to FE with the quadratic fit (measured
    0.0127 -> 0.00236) and u_x away from them closer (0.0117 -> 0.0109).
    sigma_yy off the corners is 13 % farther (0.0053 -> 0.0059) at this
    lattice: the corner fit's 4h stencil is coarse here (it is closer from
    41 x 81 on, and converges faster).
    benchmarks/free_side_gradient.py has the rates against FE 160 x 320."""
    _, fe = pair
    err = {}
    for tg in ("linear", "quadratic"):
        case = tsph_case("soil_elastic.toml", 21, 0.1)
        case.numerics.hourglass_strain = 0.3
        case.numerics.tangential_gradient = tg
        sim = tsph.Simulation(case)
        sim.advance()
        x, y = sim.real.x.T
        s_fe = fe.stress_at(sim.real.x, 0)[:, 1]
        u_fe = fe.displacement_at(sim.real.x, 0)[:, 0]
        r = np.minimum(np.hypot(x - 0.5, y), np.hypot(x - 0.5, y - 1.0))
        side = np.isclose(x, 0.5) & (r > 0.2)
        err[tg] = (rms(sim.real.stress[:, 1], s_fe, side), rms(sim.real.stress[:, 1], s_fe, r > 0.05),
                   rms(sim.displacement[:, 0], u_fe, r > 0.1))
    assert err["quadratic"][0] < 0.25 * err["linear"][0], err
    assert err["quadratic"][1] < 1.2 * err["linear"][1], err
    assert err["quadratic"][2] < err["linear"][2], err


@pytest.mark.stress
def test_with_the_quadratic_tangential_fit_sigma_yy_converges_at_the_target_rate():
    """Issue 9 acceptance 3's sigma_yy part, with hourglass_strain 0.3 (about
    3 min): from 41 x 81 to 81 x 161 at t = 0.1 s against FE 80 x 160,
    sigma_yy more than 0.05 m from the singular corners converges at 1.41
    with the linear fit (the free column's first-order row) and at 2.12
    with the quadratic one; u_x and v_y over all particles at 1.52 / 1.49
    and 1.56 / 1.48.  Against FE 160 x 320: 1.41 and 2.18, and every rate
    of acceptance 3 holds with the quadratic fit
    (benchmarks/free_side_gradient.py, docs/numerics.md).  The default
    ("auto": the quadratic fit on the free side, the symmetry side linear)
    at cfl 0.75 against FE 80 x 160: sigma_yy 2.13, u_x 1.57 all and 1.80
    far from the corners, v_y 1.48 all."""
    fe = elastic_fe(80, (T,))
    rates = {}
    for tg in ("linear", "quadratic", "auto"):
        err = {}
        for nx in (41, 81):
            case = tsph_case("soil_elastic.toml", nx, T)
            case.numerics.hourglass_strain = 0.3
            case.numerics.tangential_gradient = tg
            sim = tsph.Simulation(case)
            sim.step(sim.n_steps)
            x, y = sim.real.x.T
            r = np.minimum(np.hypot(x - 0.5, y), np.hypot(x - 0.5, y - 1.0))
            every = np.ones(x.size, dtype=bool)
            err[nx] = np.array([
                rms(sim.displacement[:, 0], fe.displacement_at(sim.real.x, 0)[:, 0], every),
                rms(sim.real.velocity[:, 1], fe.velocity_at(sim.real.x, 0)[:, 1], every),
                rms(sim.real.stress[:, 1], fe.stress_at(sim.real.x, 0)[:, 1], r > 0.05),
                rms(sim.displacement[:, 0], fe.displacement_at(sim.real.x, 0)[:, 0], r > 0.1)])
        rates[tg] = np.log2(err[41] / err[81])
    assert rates["linear"][2] < 1.5, rates  # the defect
    for tg in ("quadratic", "auto"):  # the default: the quadratic fit on the free side only
        assert rates[tg][2] >= 1.5, rates
        assert np.all(rates[tg][:2] >= 1.4), rates
        assert rates[tg][3] >= 1.7, rates


def test_a_free_side_that_follows_the_interior_is_closer_to_fe(pair):
    """``[numerics] free_side = "follow"`` (tsph_core.boundary.Following):
    the free side's velocity from the particle one spacing in and the
    traction-free conditions in rate form, its free stress copied from
    there.  Measured against this FE at 21 x 41, t = 0.1 s: u_x over all
    particles 0.051 (0.126 with the default), v_y 0.0053 (0.0144); tsph /
    FE for u_x at the first five particles above the fixed corner 2.20 /
    0.85 / 1.20 / 1.04 / 1.07 (5.83 / 0.18 / 1.84 / 1.07 / 1.14).  The first
    two rows still alternate about FE: issue 9 acceptance 1 does not hold
    with it either."""
    sim0, fe = pair
    case = tsph_case("soil_elastic.toml", 21, T)
    case.numerics.free_side = "follow"
    sim = tsph.Simulation(case)
    sim.advance()
    pts = sim.real.x
    x, y = pts.T
    u_fe, v_fe = fe.displacement_at(pts, 0), fe.velocity_at(pts, 0)
    every = np.ones(len(x), dtype=bool)
    for s, ux, vy in ((sim, 0.055, 0.009), (sim0, None, None)):
        e_u = rms(s.displacement[:, 0], u_fe[:, 0], every)
        e_v = rms(s.real.velocity[:, 1], v_fe[:, 1], every)
        if ux is not None:
            assert e_u < ux and e_v < vy
        else:  # the default, for scale
            assert e_u > 0.1 and e_v > 0.012
    low, high = fe_column(x, y)
    for rows in (low, high):
        ratio = sim.displacement[rows, 0] / u_fe[rows, 0]
        assert np.all(np.abs(ratio[2:] - 1) < 0.25), ratio  # rows 3-5, acceptance 1's bound
        assert 1.5 < ratio[0] < 3.0, ratio  # the corner mode that stays
    # the overwrite's kinetic energy is counted: the balance still closes
    assert abs(sim.balance() - 1) < 3e-3


@pytest.mark.stress
def test_gamma_2_bands_match_fe():
    """Issue 9 acceptance 6 at 21 x 41, what holds there (about 2 min):
    soil_half at gamma = 2 1/s, t = 0.1 s, the default (taylor) coupling,
    against FE 20 x 40 Q9 elements.  Measured: inclinations 46.6 / 45.9
    against 46.5 / 46.4 deg, band means 0.238 / 0.242 against 0.238 /
    0.244, the fitted lines at the axis 0.546 / 0.466 against 0.560 / 0.441
    m, sigma_yy -4.1, -1.3 and -3.2 % of FE (cfl 0.5, the linear tangential
    fit; at the defaults since 2026-12-25: 46.0 / 45.9 deg, 0.237 / 0.240,
    0.542 / 0.466 m, -3.7, -1.4, -3.2 %).  The targets of 0.02 m and 3 %
    are not met here (the upper band's axis crossing, two sigma_yy probes);
    at 41 x 81 against FE 40 x 80 all four hold (benchmarks/fe_reference.py
    --gamma 2 --lattices 21 41, docs/paper.md)."""
    from fe_reference import viscoplastic

    r = viscoplastic(2.0, 21, 20)
    tsph_bands, fe_bands = r["tsph"]["bands"], r["fe"]["bands"]
    assert len(tsph_bands) == len(fe_bands) == 2
    for k in range(2):  # both sorted by start, lower band first
        assert abs(tsph_bands[k]["inclination_deg"] - fe_bands[k]["inclination_deg"]) < 2.0
        assert r["tsph"]["band_mean_ebar"][k] == pytest.approx(r["fe"]["band_mean_ebar"][k],
                                                               rel=0.15)
        assert abs(r["tsph"]["axis_y"][k] - r["fe"]["axis_y"][k]) < 0.03
    # and the sample is loaded alike: sigma_yy at the probes within 5 %
    np.testing.assert_allclose(r["syy_tsph"], r["syy_fe"], rtol=0.05)
    # with a free side that follows the interior (docs/numerics.md) every
    # target holds at 21 x 41.  Measured: 47.0 / 46.3 deg, 0.567 / 0.445 m,
    # band means 0.230 / 0.234 (3-4 % low), sigma_yy -0.3, -1.9, -1.3 %
    f = viscoplastic(2.0, 21, 20, numerics={"free_side": "follow"})
    assert f["fe"] == r["fe"]  # the same FE run
    for k in range(2):
        assert abs(f["tsph"]["bands"][k]["inclination_deg"] - fe_bands[k]["inclination_deg"]) < 2.0
        assert f["tsph"]["band_mean_ebar"][k] == pytest.approx(r["fe"]["band_mean_ebar"][k],
                                                               rel=0.15)
        assert abs(f["tsph"]["axis_y"][k] - r["fe"]["axis_y"][k]) < 0.02
    np.testing.assert_allclose(f["syy_tsph"], r["syy_fe"], rtol=0.03)
    # with the hourglass-strain control (its yield gate leaves the bands
    # free), where the defaults stand, with the linear tangential fit.
    # Measured: 45.8 / 45.8 deg, band means 0.238 / 0.244, 0.532 / 0.468 m,
    # sigma_yy -4.4, +1.3, -3.9 % at cfl 0.5; 45.3 / 45.9 deg, 0.531 / 0.466 m
    # at 0.75.  With the default's quadratic fit on the free side the upper
    # band's fitted line ends one particle lower: 45.0 deg, 0.475 m (FE 0.441)
    h = viscoplastic(2.0, 21, 20, numerics={"hourglass_strain": 0.3,
                                            "tangential_gradient": "linear"})
    assert h["fe"] == r["fe"]
    for k in range(2):
        assert abs(h["tsph"]["bands"][k]["inclination_deg"] - fe_bands[k]["inclination_deg"]) < 2.0
        assert h["tsph"]["band_mean_ebar"][k] == pytest.approx(r["fe"]["band_mean_ebar"][k],
                                                               rel=0.15)
        assert abs(h["tsph"]["axis_y"][k] - r["fe"]["axis_y"][k]) < 0.03
    np.testing.assert_allclose(h["syy_tsph"], r["syy_fe"], rtol=0.05)


def test_at_regular_corners_the_free_column_matches_fe():
    """Rollers at top and bottom (v_x free there), and the top pushed in 2 ms
    so that waves cross the sample: every corner of the half sample is then
    roller/free or roller/symmetry, with no singularity.  The free column
    matches FE, its first particles next to the corners included, and the
    spurious-mode energy stays small: the zig-zag of issue 9 needs a
    clamped/free corner (docs/numerics.md, "Boundary odd-even modes").
    Measured at 21 x 41 against this FE (20 x 40; 40 x 80 gives the same to
    three digits): tsph / FE for u_x at the five particles above the bottom
    corner and below the top one 0.94-1.00 at 6 ms and 0.985-1.029 at
    10 ms, the all-particle u_x error 0.012 and 0.010, the spurious energy
    5.8e-5 and 2.4e-5 of the strain energy.  The same loading with the
    corners clamped gives 3.7 and 5.4 at the first particle below the top
    corner, alternating (0.76, 1.27; 0.63, 1.54), and 9.5e-3 and 1.6e-2."""
    sim = corner_types.simulation(clamped=False)
    steps = [int(round(t / sim.dt)) for t in (0.006, 0.01)]  # FE at the same times
    fe = corner_types.fe_solution(False, [n * sim.dt for n in steps], elements=20)
    pts = sim.real.x
    x, y = pts.T
    low, high = fe_column(x, y)
    corner = np.concatenate([low, high])
    for k, n in enumerate(steps):
        sim.step(n - sim.step_count)
        u, u_fe = sim.displacement[:, 0], fe.displacement_at(pts, k)[:, 0]
        assert np.abs(u_fe[corner]).min() > 1e-4  # the side moves: a field to match
        np.testing.assert_allclose(u[corner], u_fe[corner], rtol=0.08)
        assert rms(u, u_fe, np.ones_like(x, bool)) < 0.02
        assert sim.spurious_energy() < 2e-4 * sim.strain_energy()
