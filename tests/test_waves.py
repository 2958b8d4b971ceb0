"""Acceptance 3-5 of [core]: accuracy against exact travelling-wave solutions."""
import numpy as np
import pytest

import setups as waves


def rate(errors, ns):
    """Observed order between the coarsest and finest resolutions."""
    return float(np.log(errors[0] / errors[-1]) / np.log((ns[-1] - 1) / (ns[0] - 1)))


def test_bar_pulse_through_boundary_converges_at_second_order():
    ns = (201, 401, 801)
    errors = [waves.bar_pulse(n) for n in ns]
    assert errors[0] > errors[1] > errors[2]
    assert rate(errors, ns) >= 1.8


def test_plane_wave_reproduces_uniaxial_strain_and_converges():
    ns = (201, 401, 801)
    results = [waves.plane_wave(n) for n in ns]
    errors = [e for e, _ in results]
    assert rate(errors, ns) >= 1.8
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
    np.testing.assert_allclose(sxx, ratio * syy, atol=1e-4 * scale)
    np.testing.assert_allclose(szz, ratio * syy, atol=1e-4 * scale)
    peak = y[inside][np.argmax(vy)]
    assert abs(peak - (c * sim.time - 0.1)) < 2 * sim.scene.spacing
    assert np.abs(sim.real.velocity[:, 0]).max() < 1e-3 * waves.V0
