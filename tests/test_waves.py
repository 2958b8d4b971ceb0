"""Acceptance 3-5 of [core]: accuracy against exact travelling-wave solutions."""
import numpy as np
import pytest

import setups as waves

import tsph_core as tsph


def rate(errors, ns):
    """Observed order between the coarsest and finest resolutions."""
    return float(np.log(errors[0] / errors[-1]) / np.log((ns[-1] - 1) / (ns[0] - 1)))


def test_bar_pulse_through_boundary_converges_at_second_order():
    ns = (201, 401, 801)
    errors = [waves.bar_pulse(n) for n in ns]
    assert errors[0] > errors[1] > errors[2]
    assert rate(errors, ns) >= 1.8


def test_plane_wave_reproduces_uniaxial_strain_and_converges():
    """The defaults run the hourglass-strain control ("auto"; its cell filter
    replaces the fourth-order filter's stress part): measured 1.43e-2,
    4.14e-3 and 1.20e-3, a rate of 1.79, against 1.75e-2, 4.98e-3 and
    1.44e-3 (1.80) without it.  The sin^2 pulse's jump in its second time
    derivative limits the order below 2 either way (a sin^4 pulse gives
    1.99, docs/numerics.md, "Accuracy")."""
    ns = (201, 401, 801)
    results = [waves.plane_wave(n) for n in ns]
    errors = [e for e, _ in results]
    assert results[-1][1].hourglass_strain == 0.3
    assert rate(errors, ns) >= 1.75
    # the scheme without the control keeps its own rate, and the control is
    # more accurate at every resolution
    bare = [waves.plane_wave(n, hourglass_strain=0.0)[0] for n in ns]
    assert rate(bare, ns) >= 1.8
    assert all(e < 0.9 * b for e, b in zip(errors, bare))
    # sigma_yy = -rho c v behind a front running at sqrt(E / (rho (1 - nu^2)))
    _, sim = results[-1]
    c = np.sqrt(waves.E / (waves.RHO * (1 - waves.NU**2)))
    y = sim.real.x[:, 1]
    inside = (y > 0.4) & (y < 0.6)
    vy, syy = sim.real.velocity[inside, 1], sim.real.stress[inside, 1]
    np.testing.assert_allclose(syy, -waves.RHO * c * vy, atol=1e-3 * waves.RHO * c)
    # the pulse peak sits where the exact one does: y = c t - 0.1 L
    peak = y[inside][np.argmax(vy)]
    assert abs(peak - (c * sim.time - 0.1)) < 2 * sim.scene.spacing
    # uniaxial strain: no lateral motion
    assert np.abs(sim.real.velocity[:, 0]).max() < 1e-3 * waves.V0


def test_bar_velocity_step():
    """Plateau sigma = -rho c V within 1 %; front within 1.5 spacings of c t.

    The front is the sharp step carrying the same momentum.  The dispersive
    front has an Airy-like profile whose V/2 point trails the characteristic
    by ~ (c t)^(1/3) h^(2/3); that lag is reported and bounded separately.
    """
    m = waves.velocity_step(401)
    print(f"velocity step: plateau error {100 * m['plateau_error']:.2f} %, momentum front "
          f"{m['momentum_front']:+.3f}, V/2 point {m['half_front']:+.2f} spacings from c t, "
          f"overshoot {100 * m['overshoot']:.1f} %")
    assert m["plateau_error"] < 0.01
    assert abs(m["momentum_front"]) <= 1.5
    assert abs(m["half_front"]) <= 2.5
    assert 0.0 <= m["overshoot"] < 0.3


def test_plane_wave_in_plane_strain():
    """Issue 15, acceptance 1: a sin^4 pulse in plane strain runs at
    c = sqrt((lambda + 2 mu) / rho) with sigma_yy = -rho c v and sigma_xx =
    sigma_zz = nu / (1 - nu) sigma_yy (uniaxial strain), and the L2 error
    converges at rate >= 1.9."""
    ns = (201, 401, 801)
    results = [waves.plane_wave(n, hypothesis="plane_strain", power=4) for n in ns]
    errors = [e for e, _ in results]
    assert errors[0] > errors[1] > errors[2]
    assert rate(errors, ns) >= 1.9
    _, sim = results[-1]
    assert sim.components == ("xx", "yy", "xy", "zz")
    lam = waves.E * waves.NU / ((1 + waves.NU) * (1 - 2 * waves.NU))
    mu = waves.E / (2 * (1 + waves.NU))
    c = np.sqrt((lam + 2 * mu) / waves.RHO)
    assert abs(sim.wave_speed - c) < 1e-12 * c
    y = sim.real.x[:, 1]
    inside = (y > 0.4) & (y < 0.6)
    vy = sim.real.velocity[inside, 1]
    sxx, syy, szz = (sim.real.stress[inside, k] for k in (0, 1, 3))
    scale = waves.RHO * c * waves.V0
    np.testing.assert_allclose(syy, -waves.RHO * c * vy, atol=1e-3 * scale)
    ratio = waves.NU / (1 - waves.NU)
    # measured: 4.3e-6 rho c V (the filter and the side constraints)
    np.testing.assert_allclose(sxx, ratio * syy, atol=2e-5 * scale)
    np.testing.assert_allclose(szz, ratio * syy, atol=2e-5 * scale)
    peak = y[inside][np.argmax(vy)]
    assert abs(peak - (c * sim.time - 0.1)) < 2 * sim.scene.spacing
    assert np.abs(sim.real.velocity[:, 0]).max() < 1e-3 * waves.V0


def _uniaxial_strain_step(material, n=401, end=0.5):
    """A bar in uniaxial strain (a plate struck face-on), E = rho = 1,
    nu = 0.3, its left end pushed in at V = 1."""
    case = tsph.Case(
        geometry={"kind": "bar", "length": 1.0, "n": n, "hypothesis": "uniaxial_strain"},
        material={"density": 1.0, "E": 1.0, "nu": 0.3, **material}, time={"end": end},
        boundary=[{"side": "left", "velocity": {"x": 1.0}}])
    sim = tsph.Simulation(case)
    sim.advance()
    return sim


NU = 0.3
LAME = (NU / ((1 + NU) * (1 - 2 * NU)), 1 / (2 * (1 + NU)))  # lambda, mu at E = 1


def test_uniaxial_strain_step_plateau():
    """Issue 15, acceptance 4: the plateau is sigma = -rho c_p V with
    c_p = sqrt((lambda + 2 mu) / rho), and the lateral stress is
    nu / (1 - nu) of it."""
    sim = _uniaxial_strain_step({"model": "linear_elastic"})
    lam, mu = LAME
    cp = np.sqrt(lam + 2 * mu)
    assert sim.components == ("xx", "yy") and abs(sim.wave_speed - cp) < 1e-12
    x, sxx, lateral = sim.real.x[:, 0], sim.real.stress[:, 0], sim.real.stress[:, 1]
    plateau = x <= 0.5 * cp * sim.time
    assert np.abs(sxx[plateau] / -cp - 1).max() < 0.01
    np.testing.assert_allclose(lateral[plateau], NU / (1 - NU) * sxx[plateau], rtol=1e-12)


def test_uniaxial_strain_von_mises_elastic_precursor_at_the_hugoniot_elastic_limit():
    """Von Mises in uniaxial strain, nearly rate-independent (gamma = 1000):
    an elastic precursor at c_p carries the Hugoniot elastic limit
    sigma_HEL = (1 - nu) / (1 - 2 nu) sigma_y ahead of the plastic wave,
    which runs at the bulk speed sqrt(K / rho), K = lambda + 2 mu / 3."""
    sy = 0.2
    sim = _uniaxial_strain_step({"model": "perzyna_von_mises", "sigma_y0": sy,
                                 "sigma_y_min": sy, "H": 0.0, "gamma": 1000.0, "N": 1.0})
    lam, mu = LAME
    cp, cb, t = np.sqrt(lam + 2 * mu), np.sqrt(lam + 2 * mu / 3), sim.time
    hel = (1 - NU) / (1 - 2 * NU) * sy
    x, sxx = sim.real.x[:, 0], sim.real.stress[:, 0]
    precursor = (x > cb * t + 0.4 * (cp - cb) * t) & (x < cp * t - 0.3 * (cp - cb) * t)
    assert precursor.sum() >= 10
    # the overstress of Perzyna at gamma = 1000 keeps it 2-3 % above the limit
    assert np.all(np.abs(sxx[precursor] / -hel - 1) < 0.04)
    # ahead of the precursor the bar is at rest; behind the plastic wave the
    # stress is well beyond the limit
    assert np.abs(sxx[x > cp * t + 0.1]).max() < 1e-2 * hel  # beyond the dispersive toe
    assert sxx[x < 0.8 * cb * t].max() < -2 * hel
