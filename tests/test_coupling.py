"""The source coupling of the integrator (both ``source_coupling`` options) on
a homogeneous deformation: a viscoplastic patch test.

A block with v = (a x, b y) prescribed on its sides (normal velocity, zero
shear traction) and as initial data has the exact solution v = (a x, b y)
for all t, with a uniform stress that obeys the material-point ODE under the
constant strain rate (a, b, 0).  The corrected operators are exact for
linear fields and the filter annihilates them, so the discrete solution is
uniform to round-off and its error is the coupling's time error alone;
it is compared with the independent tensor-form Radau reference.
"""
from pathlib import Path

import numpy as np
import pytest

import tsph_core as tsph
import tsph_core.loads

import reference_models as ref
from test_models import CC, VM

ROOT = Path(__file__).parents[1]
L, N = 0.2, 9


#: (source_coupling, backend): the split coupling (compiled), the taylor
#: coupling on the reference backend (explicit sub-cycling) and compiled
#: (ROS3P driven by the step's strain rate, tsph_core.fused.source_in_step)
COUPLINGS = [("split", "compiled"), ("taylor", "reference"), ("taylor", "compiled")]


def block(model, prm, rate, t_end, dt, coupling, stress0):
    coupling, backend = coupling if isinstance(coupling, tuple) else (
        coupling, "reference" if coupling == "taylor" else "compiled")
    a, b = rate
    case = tsph.Case(
        geometry={"kind": "rectangle", "width": L, "height": L, "nx": N, "ny": N},
        material={"model": model, **prm},
        time={"end": t_end, "dt": dt},
        boundary=[
            {"side": "left", "velocity": {"x": 0.0}, "traction": {"y": 0.0}},
            {"side": "bottom", "velocity": {"y": 0.0}, "traction": {"x": 0.0}},
            {"side": "right", "velocity": {"x": a * L}, "traction": {"y": 0.0}},
            {"side": "top", "velocity": {"y": b * L}, "traction": {"x": 0.0}},
        ],
        initial={"stress": dict(zip(("xx", "yy", "xy"), stress0))},
        numerics={"source_coupling": coupling, "backend": backend},
    )
    sim = tsph.Simulation(case)
    sim.real.velocity[:] = sim.real.x * np.array([a, b])
    sim.advance()
    return sim


def error(model, flow, prm, rate, t_end, dt, coupling, stress0):
    """(relative stress error against Radau, relative spread over the particles)."""
    sim = block(model, prm, rate, t_end, dt, coupling, stress0)
    s = sim.real.stress
    q0 = np.array([sv.initial_value(sim.parameters) for sv in sim.model.state])
    s_ref, _ = ref.reference(flow, prm, (*rate, 0.0), t_end, np.asarray(stress0, float), q0,
                             np.array([0.0, t_end]))
    scale = np.abs(s_ref[-1]).max()
    assert sim.real.state[:, -1].max() > 0, "the path must yield"
    return np.abs(s.mean(0) - s_ref[-1]).max() / scale, np.abs(s - s.mean(0)).max() / scale


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_mild_source_second_order_in_dt(coupling):
    """Von Mises with softening, lambda dt ~ 0.1: every coupling converges at
    order 2 or better (the compiled taylor coupling integrates each particle's
    own path at the step's strain rate, exact here up to its tolerance: 5e-9
    and 5e-10)."""
    prm = {**VM, "gamma": 1.0}
    errs = []
    for dt in (6e-5, 3e-5):
        e, spread = error("perzyna_von_mises", ref.von_mises_flow, prm, (-0.05, 0.015), 0.03,
                          dt, coupling, (0.0, 0.0, 0.0))
        assert spread < 1e-12  # homogeneous to round-off: no spatial error
        errs.append(e)
    order = np.log2(errs[0] / errs[1])
    assert order > 1.9, errs
    # the split coupling's own time error with an accurately integrated
    # relaxation is 2.3e-5 here (compiled backend, and the reference backend
    # at source_substep_limit 0.01); the reference at its default limit of 1
    # gets 1.7e-6 because its one-substep midpoint error cancels part of the
    # splitting error (docs/numerics.md, "Source integration, compiled")
    assert errs[0] < (3e-6 if coupling[0] == "taylor" else 4e-5)


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_seed_cam_clay_at_the_wave_step(coupling):
    """The seed's Cam-Clay parameters at the wave step of the soil sample
    (dt = 6e-5 s, cfl ~ 0.5 at 0.025 m; lambda dt ~ 3): stable and accurate
    to 2e-4 on a dry-side, softening path."""
    e, spread = error("perzyna_cam_clay", ref.cam_clay_flow, CC, (-0.5, -0.2), 0.02, 6e-5,
                      coupling, (-1e5, -2e5, 0.0))
    assert spread < 1e-12
    # split: 1.2e-4 is the coupling's own error with an accurate relaxation
    # (reference backend at source_substep_limit 0.02: 1.22e-4; compiled:
    # 1.31e-4); the reference default's 3.8e-5 is an error cancellation;
    # taylor: 2.4e-7 on the reference backend, 1.5e-8 compiled
    assert e < {"split": 2e-4, "taylor": 1e-4}[coupling[0]]
    if coupling == ("taylor", "compiled"):
        assert e < 1e-6


def test_relaxation_holds_zero_prescribed_stress():
    """At a free side (normal x) the split relaxation keeps sigma_xx = sigma_xy = 0
    and relaxes sigma_yy with the uniaxial modulus E (the Schur complement
    of the plane-stress stiffness), so no re-imposition is needed there."""
    from tsph_core.integrator import held_stiffness
    from tsph_core.model import elastic_matrix
    E, nu = 8e7, 0.3
    D = elastic_matrix(E, nu, 2)
    reduced = held_stiffness(D, np.array([True, False, True]))
    expected = np.zeros((3, 3))
    expected[1, 1] = E
    np.testing.assert_allclose(reduced, expected, rtol=1e-12, atol=1e-6)
    np.testing.assert_array_equal(held_stiffness(D, np.zeros(3, bool)), D)
    # a Cam-Clay particle on that side relaxes along sigma_yy only, as the
    # uniaxial ODE sigma_yy' = -E eps_dot_vp_yy written out here and solved
    # by Radau; the dissipation recorded is the strain energy it loses
    from scipy.integrate import solve_ivp

    from tsph_core import source
    from tsph_core.registry import load
    model = load("perzyna_cam_clay")
    prm = model.Parameters(**CC)
    s0 = np.array([[0.0, -6e5, 0.0]])
    q0 = np.array([[CC["pc0"], 0.0]])
    tau = 1e-3
    s1, q1 = source.relax(model, prm, reduced, s0, q0, tau, limit=0.01)
    assert s1[0, 0] == 0.0 and s1[0, 2] == 0.0

    def rhs(_, y):
        ep, qd = model.source(prm, np.array([[0.0, y[0], 0.0]]), y[None, 1:])
        return np.concatenate([[-E * ep[0, 1]], qd[0]])

    ref = solve_ivp(rhs, (0.0, tau), [s0[0, 1], *q0[0]], method="Radau", rtol=1e-10, atol=1e-6)
    assert -6e5 < ref.y[0, -1] < -1e5  # the path relaxes substantially
    np.testing.assert_allclose(s1[0, 1], ref.y[0, -1], rtol=1e-5)
    np.testing.assert_allclose(q1[0], ref.y[1:, -1], rtol=1e-5)
    lost = 0.5 * (s0[0, 1] ** 2 - s1[0, 1] ** 2) / E
    work = source.source_work(D, s0, s1, np.zeros_like(s0), tau)[0]
    assert lost > 0 and work == pytest.approx(lost, rel=1e-10)


def _pulled(coupling, n=(11, 21), end=0.1, velocity=1.0, t0=0.05, cfl=None):
    """The half soil sample pulled at the top (v_y a ramp to ``velocity`` in
    ``t0``): the Cam-Clay tension cut-off (docs/stability.md).  Returns the
    simulation, advanced to ``end``."""
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    if cfl:
        case.time.cfl = cfl
    case.geometry.nx, case.geometry.ny = n
    case.time.end = end
    case.boundary[2].velocity["y"] = tsph.loads.RampLoad(kind="ramp", value=velocity, t0=t0)
    case.numerics.source_coupling = coupling
    sim = tsph.Simulation(case)
    sim.advance()
    assert sim.real.state[:, 1].max() > 1e-2  # it yields
    return sim


def test_pulled_sample_balances_energy():
    """[stress] acceptance 3, the ramp: pulled to +1 m/s in 0.05 s, to 0.1 s,
    the split coupling balances to 5 % at cfl 0.5 and the taylor coupling
    (the default) to 1 % at the default cfl (measured at 11 x 21: 1.037 and
    1.0022 at cfl 0.5; with the earlier cut-off, 1.80 to 0.1 s and a pc
    driven to zero).  The split coupling's error grows with the step: 1.057
    at cfl 0.75, the default since 2026-12-25 (docs/benchmarks.md, "The
    default Courant number").  The cut-off's flow is deviatoric, so pc
    stays at pc0 where the sample is pulled."""
    for coupling, bound, cfl in (("split", 0.05, 0.5), ("taylor", 0.01, None)):
        sim = _pulled(coupling, cfl=cfl)
        assert abs(sim.balance() - 1) < bound, (coupling, sim.balance())
        assert sim.real.state[:, 0].min() == pytest.approx(CC["pc0"])


def test_pulled_step_balances_at_the_default_settings():
    """[stress] acceptance 3, the step: the top pulled up at 10 m/s from
    t = 0, to 0.02 s, on soil_half as shipped (21 x 41, the default
    coupling: taylor for Cam-Clay).  Both the balance and the physical
    ratio without the numerical channels are within 5 % (measured 1.0097
    and 1.0454); the split coupling takes 2.49 times the work
    (docs/numerics.md, "Where the energy goes")."""
    sim = _pulled("auto", n=(21, 41), end=0.02, velocity=10.0, t0=1e-9)
    assert sim.source_coupling == "taylor"
    assert abs(sim.balance() - 1) < 0.05, sim.balance()
    assert abs(sim.physical_balance() - 1) < 0.05, sim.physical_balance()
    assert sim.constraint_work > 0  # the top row reset to 10 m/s each step


def test_taylor_coupling_runs_the_seed_case():
    """soil_half as shipped, with source_coupling = "taylor": its in-step
    source drove the stress components held at zero on the free side with
    the full elastic matrix, so that they grew without relaxing, F grew
    without bound and pc collapsed at the loaded free corner: the run
    stopped at step 900 (exit 3, "more than 5000 ROS3P steps").  Driven
    with the held-stress stiffness it completes with the seed's two bands
    (measured: 46.9 and 45.0 deg, balance 0.923, W 6,521 J/m against FE
    5,895 at 21 x 41 nodes and split 6,960)."""
    from tsph_core.bands import find_bands

    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    case.numerics.source_coupling = "taylor"
    sim = tsph.Simulation(case)
    sim.advance()
    assert sim.real.state[:, 0].min() > 0
    assert 0.9 < sim.balance() < 1.01
    x, y = sim.real.x.T
    bands = find_bands(x, y, sim.real.state[:, 1])
    assert len(bands) == 2
    for b in bands:
        assert abs(b.inclination_deg - 45.0) < 3.0


@pytest.mark.stress
def test_pulled_sample_matches_the_fe_oracle():
    """The pulled ramp against the independent FE oracle (tests/fe_oracle.py,
    Q9 elements whose nodes are the 11 x 21 particles, the same model's
    source at the Gauss points, 12 s): external work and dissipation at
    0.1 s.  Measured: FE W = 3,956 J/m; tsph taylor 3,949 (0.2 %), split
    4,043 (2.2 %, its stiff-limit splitting error, docs/stability.md) at
    cfl 0.5.  Taylor at the default cfl 0.75: W 0.12 % low, D 0.17 % high;
    split is checked at 0.5, where it was measured: at 0.75 its D is 8.3 %
    high (docs/benchmarks.md, "The default Courant number")."""
    import fe_oracle as fo
    from tsph_models.perzyna_cam_clay import PerzynaCamClay

    prm = PerzynaCamClay.Parameters(**CC)
    fe = fo.run(0.5, 1.0, 5, 10, t_out=(0.1,), model=PerzynaCamClay, parameters=prm, rtol=1e-5,
                boundary={"bottom": {"velocity": {"x": 0.0, "y": 0.0}},
                          "left": {"velocity": {"x": 0.0}},
                          "top": {"velocity": {"x": 0.0, "y": lambda t: min(t / 0.05, 1.0)}}})
    w_fe, d_fe = fe.energy.external_work[-1], fe.energy.dissipation[-1]
    assert abs(fe.energy.balance()[-1] - 1) < 1e-6
    for coupling, bound, cfl in (("taylor", 0.005, None), ("split", 0.04, 0.5)):
        sim = _pulled(coupling, cfl=cfl)
        assert abs(sim.energy()["external_work"] / w_fe - 1) < bound, coupling
        assert abs(sim.vp_dissipation / d_fe - 1) < 2 * bound, coupling


def test_auto_coupling_is_taylor_with_a_kernel_and_split_without(tmp_path):
    """source_coupling = "auto" (the default): taylor for a model with a
    pointwise kernel (Cam-Clay), split for one with only the NumPy source
    (the example plugin's Maxwell model), "none" without a source; the
    result file says which."""
    import netCDF4

    cam = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    cam.geometry.nx, cam.geometry.ny, cam.time.end = 5, 9, 0.002
    data = cam.model_dump(by_alias=True)
    data["material"] = dict(model="maxwell_viscoelastic", density=2000.0, E=8e7, nu=0.3,
                            tau=0.02)
    data["output"]["fields"] = ["velocity", "stress"]
    data["output"]["probes"] = []
    maxwell = tsph.Case.model_validate(data)
    for case, expected in ((cam, "taylor"), (maxwell, "split")):
        assert case.numerics.source_coupling == "auto"
        sim = tsph.Simulation(case)
        assert sim.source_coupling == expected
        assert sim.integrator.numerics.source_coupling == expected
        path = tmp_path / f"{expected}.nc"
        sim.run(path).close()
        with netCDF4.Dataset(path) as nc:
            assert nc.getncattr("source_coupling") == expected
    data["material"] = dict(model="linear_elastic", density=2000.0, E=8e7, nu=0.3)
    assert tsph.Simulation(tsph.Case.model_validate(data)).source_coupling == "none"
