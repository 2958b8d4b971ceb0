"""Acceptance 3-5 of [core]: accuracy against exact travelling-wave solutions."""
import numpy as np
import pytest

import tsph_core as tsph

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
    E, rho, V, n = 1.0, 1.0, 1.0, 401
    c = np.sqrt(E / rho)
    case = tsph.Case(
        geometry={"kind": "bar", "length": 1.0, "n": n},
        material={"model": "linear_elastic", "density": rho, "E": E, "nu": 0.0},
        time={"end": 0.5},
        boundary=[{"side": "left", "velocity": {"x": V}}],
    )
    sim = tsph.Simulation(case)
    sim.run()
    x, v, s = sim.real.x[:, 0], sim.real.velocity[:, 0], sim.real.stress[:, 0]
    front = c * sim.time
    # the dispersive (Lax-Wendroff-like) wake behind the front is
    # oscillatory; the plateau is the half of the loaded zone next to the end
    plateau = x <= 0.5 * front
    np.testing.assert_allclose(s[plateau], -rho * c * V, rtol=0.01)
    # Front position: the sharp step carrying the same momentum,
    # x_f = integral(v dx) / V.  The dispersive front has an Airy-like
    # profile whose V/2 point trails the characteristic by ~ (c t)^(1/3)
    # h^(2/3); that lag is reported, and bounded, separately.
    x_f = np.sum(sim.real.volume * v) / V
    assert abs(x_f - front) <= 1.5 * sim.scene.spacing
    k = np.flatnonzero(v > 0.5 * V).max()
    half = x[k] + (v[k] - 0.5 * V) / (v[k] - v[k + 1]) * (x[k + 1] - x[k])
    print(f"velocity-step front: momentum front {(x_f - front) / sim.scene.spacing:+.3f}, "
          f"V/2 point {(half - front) / sim.scene.spacing:+.2f} spacings from c t")
    assert abs(half - front) <= 2.5 * sim.scene.spacing
    overshoot = (v.max() - V) / V
    print(f"velocity-step overshoot: {100 * overshoot:.1f} %")
    assert 0.0 <= overshoot < 0.3
