"""Acceptance of [models]: the Perzyna models against an independent reference,
time convergence, closed forms, robustness, and the source integration."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tsph_core as tsph
from tsph_core import registry, source
from tsph_core.model import elastic_matrix
from tsph_models.perzyna_cam_clay import PerzynaCamClay
from tsph_models.perzyna_von_mises import PerzynaVonMises

import reference_models as ref

VM = dict(density=2000.0, E=2e8, nu=0.3, gamma=5.0, N=1.0, sigma_y0=1e5, H=-2e6, sigma_y_min=2e4)
CC = dict(density=2000.0, E=8e7, nu=0.3, gamma=20.0, N=1.0, pc0=6e5, e0=1.0, kappa=0.08, M=1.2,
          **{"lambda": 1.0})


def compare(model, flow, prm, rate, t_end, steps, stress0=None, state0=None, **options):
    ds = tsph.material_point(model, prm, rate, t_end, steps, initial_stress=stress0,
                             initial_state=state0, **options)
    cls = registry.load(model)
    names = [sv.name for sv in cls.state]
    comps = [c for c in ("xx", "yy", "xy") if f"stress_{c}" in ds]
    s = np.column_stack([ds[f"stress_{c}"].values for c in comps])
    q = np.column_stack([ds[n].values for n in names])
    s_ref, q_ref = ref.reference(flow, prm, rate, t_end,
                                 np.zeros(len(comps)) if stress0 is None else stress0,
                                 q[0], ds.time.values)
    err_s = np.abs(s - s_ref).max() / np.abs(s_ref).max()
    err_q = max(np.abs(q[:, k] - q_ref[:, k]).max() / max(np.abs(q_ref[:, k]).max(), 1e-300)
                for k in range(len(names)))
    return err_s, err_q, ds


PATHS = {
    "perzyna_von_mises": [
        ("uniaxial compression", VM, -0.01, 0.2, None),
        ("simple shear", VM, (0.0, 0.0, 0.01), 0.2, None),
        ("biaxial compression", VM, (-0.01, -0.01, 0.0), 0.2, None),
        ("mixed, N = 2, hardening", {**VM, "N": 2.0, "H": 5e6}, (-0.01, 0.004, 0.006), 0.2, None),
    ],
    "perzyna_cam_clay": [
        ("uniaxial compression", CC, -0.1, 0.1, None),
        ("simple shear under compression", CC, (0.0, 0.0, 0.05), 0.1, (-2.5e5, -2.5e5, 0.0)),
        ("biaxial compression", CC, (-0.1, -0.1, 0.0), 0.1, None),
        ("dry side, softening", CC, (-0.02, -0.1, 0.0), 0.1, (-1e5, -1.5e5, 0.0)),
        ("wet side, hardening (M = 2)", {**CC, "M": 2.0}, (-0.1, -0.1, 0.0), 0.1, None),
    ],
}
FLOWS = {"perzyna_von_mises": ref.von_mises_flow, "perzyna_cam_clay": ref.cam_clay_flow}


@pytest.mark.parametrize("model,path", [(m, p) for m, ps in PATHS.items() for p in ps],
                         ids=lambda x: x if isinstance(x, str) else x[0])
def test_driver_matches_an_independent_radau_reference(model, path):
    """The default (compiled) material point, 1000 steps, over the whole
    history: the steps just after first yield included."""
    _, prm, rate, t_end, stress0 = path
    err_s, err_q, ds = compare(model, FLOWS[model], prm, rate, t_end, 1000, stress0)
    assert ds.attrs["backend"] == "compiled"
    assert ds["ebar_vp"].values[-1] > 1e-4, "the path must reach the viscoplastic regime"
    assert err_s < 1e-6 and err_q < 1e-6, (err_s, err_q)


@pytest.mark.parametrize("model,index", [
    pytest.param("perzyna_von_mises", 1, marks=pytest.mark.stress),  # 7 s
    ("perzyna_cam_clay", 3)])
def test_reference_driver_matches_the_radau_reference(model, index):
    """The NumPy sub-cycling of the reference backend (the ``taylor``
    coupling's source integration) with lambda h <= 0.05.  Its error is
    second order in lambda h: on the Cam-Clay path, 7.3e-8, 4.6e-7 and
    1.8e-6 in stress at 0.02, 0.05 and 0.1."""
    _, prm, rate, t_end, stress0 = PATHS[model][index]
    err_s, err_q, ds = compare(model, FLOWS[model], prm, rate, t_end, 1000, stress0,
                               backend="reference", substep_limit=0.05)
    assert ds.attrs["backend"] == "reference"
    assert err_s < 1e-6 and err_q < 1e-6, (err_s, err_q)


def test_cam_clay_paths_soften_on_the_dry_side_and_harden_on_the_wet_side():
    _, prm, rate, t_end, s0 = PATHS["perzyna_cam_clay"][3]
    dry = tsph.material_point("perzyna_cam_clay", prm, rate, t_end, 1000, initial_stress=s0)
    _, prm, rate, t_end, s0 = PATHS["perzyna_cam_clay"][4]
    wet = tsph.material_point("perzyna_cam_clay", prm, rate, t_end, 1000, initial_stress=s0)
    assert dry.ebar_vp.values[-1] > 1e-3 and wet.ebar_vp.values[-1] > 1e-3
    assert np.all(np.diff(dry.pc.values) <= 0) and dry.pc.values[-1] < CC["pc0"] - 1e3
    assert np.all(np.diff(wet.pc.values) >= 0) and wet.pc.values[-1] > CC["pc0"] + 1e3


def _final_error(prm, rate, t_end, steps, stress0):
    s, q, _ = compare("perzyna_von_mises", ref.von_mises_flow, prm, rate, t_end, steps, stress0)
    return s


def test_second_order_in_time_for_a_mild_source():
    """Start above yield (no kink to cross) under shear; halve dt twice."""
    prm = {**VM, "gamma": 0.2}  # lambda = 3 G gamma / sigma_y = 460 1/s: lambda dt < 1
    tau0 = 1.2 * VM["sigma_y0"] / np.sqrt(3)
    errs = []
    for steps in (50, 100, 200):
        ds = tsph.material_point("perzyna_von_mises", prm, (0.0, 0.0, 0.005), 0.05, steps,
                                 initial_stress=(0.0, 0.0, tau0), backend="reference")
        assert ds.substeps.values.max() == 1  # mild: no sub-cycling
        s_ref, _ = ref.reference(ref.von_mises_flow, prm, (0.0, 0.0, 0.005), 0.05,
                                 (0.0, 0.0, tau0), [0.0], [0.05])
        errs.append(abs(ds.stress_xy.values[-1] - s_ref[-1, 2]) / abs(s_ref[-1, 2]))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert orders.min() >= 1.9, (errs, orders)


def test_stable_and_accurate_at_ten_times_the_explicit_limit():
    prm = {**VM, "gamma": 1e4, "H": 0.0}
    G = prm["E"] / (2 * (1 + prm["nu"]))
    # pure shear: n_voigt = (0, 0, sqrt 3), n:D:n = 3 G; explicit limit 2 F0 / (gamma n:D:n)
    dt_explicit = 2 * prm["sigma_y0"] / (prm["gamma"] * 3 * G)
    t_end = 0.001
    steps = int(round(t_end / (10 * dt_explicit)))
    tau0 = 1.1 * prm["sigma_y0"] / np.sqrt(3)
    ds = tsph.material_point("perzyna_von_mises", prm, (0.0, 0.0, 0.1), t_end, steps,
                             initial_stress=(0.0, 0.0, tau0))
    s_ref, _ = ref.reference(ref.von_mises_flow, prm, (0.0, 0.0, 0.1), t_end, (0.0, 0.0, tau0),
                             [0.0], ds.time.values)
    assert ds.substeps.values.max() > 1
    err = np.abs(ds.stress_xy.values - s_ref[:, 2]).max() / np.abs(s_ref[:, 2]).max()
    assert err < 1e-3, err


def test_von_mises_relaxation_closed_form():
    """N = 1, H = 0, constant shear rate from the yield surface:
    tau(t) = tau_ss + (tau_0 - tau_ss) exp(-k t), k = 3 G gamma / sigma_y,
    tau_ss = sigma_y / sqrt 3 + gamma_dot sigma_y / (3 gamma)."""
    prm = {**VM, "H": 0.0}
    G = prm["E"] / (2 * (1 + prm["nu"]))
    sy, gam, rate = prm["sigma_y0"], prm["gamma"], 0.02
    tau0 = sy / np.sqrt(3)
    ds = tsph.material_point("perzyna_von_mises", prm, (0.0, 0.0, rate), 0.05, 2000,
                             initial_stress=(0.0, 0.0, tau0), substep_limit=0.02)
    k = 3 * G * gam / sy
    tau_ss = sy / np.sqrt(3) + rate * sy / (3 * gam)
    exact = tau_ss + (tau0 - tau_ss) * np.exp(-k * ds.time.values)
    np.testing.assert_allclose(ds.stress_xy.values, exact, rtol=1e-5)
    np.testing.assert_allclose(ds.stress_xx.values, 0.0, atol=1e-6)


def _on_surface(rng, M, pc, n=50):
    """Plane-stress states on q^2 = M^2 p (pc - p): random direction, scaled."""
    out = []
    while len(out) < n:
        d = rng.normal(size=3)
        d[:2] = -np.abs(d[:2])  # compressive in-plane normal stresses
        _, _, q = tsph.model.invariants(d[None])
        p = -(d[0] + d[1]) / 3
        if p <= 0:
            continue
        # scale a: a^2 q^2 = M^2 a p (pc - a p)  ->  a = M^2 p pc / (q^2 + M^2 p^2)
        a = M**2 * p[0] * pc / (q[0] ** 2 + M**2 * p[0] ** 2) if np.ndim(p) else \
            M**2 * p * pc / (q[0] ** 2 + M**2 * p**2)
        out.append(a * d)
    return np.array(out)


def test_cam_clay_cut_off_flow_is_deviatoric_and_keeps_pc(rng):
    """Below p_min_ratio pc, F = F(p_min, q) does not depend on p: the flow is
    deviatoric, normal to the cylinder q = q_t, dissipates, and leaves pc as
    it is (it has no volumetric part to harden or soften with)."""
    prm = PerzynaCamClay.Parameters(**CC)
    pc = 5e5
    p_min = prm.p_min_ratio * pc
    q_t = prm.M * np.sqrt(p_min * (pc - p_min))
    stress = rng.normal(size=(200, 3)) * 3 * q_t
    p, s, q = tsph.model.invariants(stress)
    keep = (p < p_min) & (q > 1.01 * q_t)
    assert keep.sum() > 50
    stress, p, s, q = stress[keep], p[keep], s[keep], q[keep]
    ep, rates = PerzynaCamClay.source(prm, stress, np.tile([pc, 0.0], (len(stress), 1)))
    ep4 = np.column_stack([ep[:, 0], ep[:, 1], -(ep[:, 0] + ep[:, 1]), ep[:, 2] / 2])
    # eps_zz of plane stress closes the trace: it is -(xx + yy) exactly when deviatoric
    phi = prm.gamma * ((p_min + q**2 / (prm.M**2 * p_min)) / pc - 1.0)
    np.testing.assert_allclose(ep4, (3 * phi / (prm.M**2 * p_min))[:, None] * s,
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(rates[:, 0], 0.0)
    work = np.einsum("ij,ij->i", stress, ep)
    np.testing.assert_allclose(work, 2 * phi * q**2 / (prm.M**2 * p_min), rtol=1e-10)
    assert np.all(work > 0)


def test_cam_clay_flow_is_normal_to_the_surface(rng):
    prm = PerzynaCamClay.Parameters(**CC)
    pc = 5e5
    stress = _on_surface(rng, prm.M, pc)
    # the ellipse, not the cut-off below p_min_ratio pc (test below)
    stress = stress[-(stress[:, 0] + stress[:, 1]) / 3 > prm.p_min_ratio * pc]
    assert len(stress) > 30
    # just outside the surface, so that the flow is non-zero
    ep, _ = PerzynaCamClay.source(prm, stress * (1 + 1e-9), np.tile([pc, 0.0], (len(stress), 1)))

    def g(s):  # the surface function in Voigt components (sigma_xy independent)
        p, _, q = tsph.model.invariants(s)
        return q**2 - prm.M**2 * p * (pc - p)

    grad = np.empty_like(stress)
    for c in range(3):
        h = np.zeros(3)
        h[c] = 1e-3
        grad[:, c] = (g(stress + h) - g(stress - h)) / 2e-3
    cos = np.einsum("ij,ij->i", ep, grad) / np.linalg.norm(ep, axis=1) / np.linalg.norm(grad, axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-6)


def test_cam_clay_volumetric_rate_changes_sign_at_critical_state():
    prm = PerzynaCamClay.Parameters(**{**CC, "M": 2.0})
    # plane stress states sigma = -(1, b, 0) s0 with q/p swept through M = 2
    b = np.linspace(0.0, 1.0, 2001)
    stress = -np.column_stack([np.ones_like(b), b, np.zeros_like(b)]) * 4e5
    p, _, q = tsph.model.invariants(stress)
    pc = 0.9 * (p + q**2 / (prm.M**2 * p))  # every state 10 % outside its surface
    _, rates = PerzynaCamClay.source(prm, stress, np.column_stack([pc, np.zeros_like(pc)]))
    pc_rate = rates[:, 0]
    assert np.all(pc_rate[q / p < prm.M * (1 - 1e-6)] > 0)   # wet: compaction, hardening
    assert np.all(pc_rate[q / p > prm.M * (1 + 1e-6)] < 0)   # dry: dilation, softening
    assert (q / p).min() < prm.M < (q / p).max()


stress_values = st.one_of(st.floats(-1e9, 1e9), st.floats(-1.0, 1.0), st.just(0.0))


@settings(max_examples=300, deadline=None)
@given(sxx=stress_values, syy=stress_values, sxy=stress_values,
       pc=st.floats(1.0, 1e9), ebar=st.floats(0.0, 50.0))
def test_sources_are_finite_for_any_stress(sxx, syy, sxy, pc, ebar):
    stress = np.array([[sxx, syy, sxy]])
    for model, prm, state in (
        (PerzynaCamClay, PerzynaCamClay.Parameters(**CC), np.array([[pc, ebar]])),
        (PerzynaVonMises, PerzynaVonMises.Parameters(**VM), np.array([[ebar]])),
    ):
        for s in (stress, stress[:, :1]):
            ep, rates = model.source(prm, s, state)
            assert np.isfinite(ep).all() and np.isfinite(rates).all()


def test_cam_clay_tension_cut_off():
    """Small tensile states inside the cut-off surface are elastic; uniaxial
    tension yields at the cut-off (F evaluated at p_min = p_min_ratio pc) and
    stays bounded."""
    prm = PerzynaCamClay.Parameters(**CC)
    state = np.array([[CC["pc0"], 0.0]])
    assert not PerzynaCamClay.active(prm, np.array([[1e3, 1e3, 0.0]]), state)[0]
    assert PerzynaCamClay.active(prm, np.array([[2e5, 2e5, 0.0]]), state)[0]
    ds = tsph.material_point("perzyna_cam_clay", CC, 0.02, 0.1, 2000)
    sigma = ds.stress_xx.values
    assert np.isfinite(sigma).all()
    # the cut-off surface in uniaxial tension: q = sigma, F(p_min) = pc gives
    # sigma = M sqrt(p_min (pc - p_min)); the viscous overstress adds little
    p_min = prm.p_min_ratio * CC["pc0"]
    q_cut = prm.M * np.sqrt(p_min * (CC["pc0"] - p_min))
    assert q_cut < sigma.max() < 1.5 * q_cut
    assert ds["ebar_vp"].values[-1] > 0


@pytest.mark.parametrize("backend,bound", [
    ("compiled", 1e-6),
    pytest.param("reference", 3e-4, marks=pytest.mark.stress),  # 20 s
])
def test_tension_cut_off_path_matches_radau_at_5000_steps(backend, bound):
    """[accuracy] acceptance 5: a plane-stress path that starts in tension,
    eps_dot = (0.6, 0.4, 0.8) 1/s for 0.05 s at gamma = 20.  It yields in the
    tension cut-off and stays there (its flow is deviatoric).  With the
    earlier cut-off (ratio 1e-3, volumetric flow), 1e3 times stiffer than
    the surface beside it, the path turned within microseconds and ended in
    compression.
    With 5,000 steps (dt = 1e-5 s, a sixth of the wave step) the driver was
    81 % off in stress: one backward Euler step per step landed on another
    point of the yield surface.  The error-controlled implicit integration
    (source.adaptive_implicit) follows the trajectory.  The default
    (compiled) driver holds the whole history, not only the end state,
    within 1e-6; the reference driver's first-order implicit steps within
    3e-4."""
    rate, t_end = (0.6, 0.4, 0.8), 0.05
    ds = tsph.material_point("perzyna_cam_clay", CC, rate, t_end, 5000, backend=backend)
    s = np.column_stack([ds[f"stress_{c}"].values for c in ("xx", "yy", "xy")])
    s_ref, q_ref = ref.reference(ref.cam_clay_flow, CC, rate, t_end, np.zeros(3),
                                 np.array([CC["pc0"], 0.0]), ds.time.values[::50])
    scale = np.abs(s_ref).max()
    # the end state (81 % off before) to 1e-6; the history to ``bound`` of
    # the largest stress (the reference's implicit path keeps first-order
    # backward Euler steps, their local error held below source.POINT_RTOL)
    assert np.abs(s[-1] - s_ref[-1]).max() < 1e-6 * scale
    assert np.abs(s[::50] - s_ref).max() < bound * scale
    for k, name in enumerate(("pc", "ebar_vp")):
        q = ds[name].values[::50]
        assert abs(q[-1] - q_ref[-1, k]) < 1e-6 * abs(q_ref[-1, k])
        assert np.abs(q - q_ref[:, k]).max() < bound * np.abs(q_ref[:, k]).max()
    # the path does go through the cut-off: it starts in tension (p < 0),
    # yields there and stays, with pc unchanged
    p = -(s[:, 0] + s[:, 1]) / 3
    first_yield = np.argmax(ds["ebar_vp"].values > 0)
    assert 0 < first_yield < len(p) - 1
    assert np.all(p[first_yield - 1:] < 0)
    np.testing.assert_array_equal(ds["pc"].values, CC["pc0"])


def test_explicit_substep_that_leaves_the_stability_interval_is_redone():
    """A state just inside the cut-off surface, driven across it within the
    step: the stiffness estimate at the start (elastic: zero) plans one
    explicit substep; the check after the fact sees lambda h far above 2
    and the particle is integrated again implicitly, ending within 1e-4 of
    Radau instead of being thrown off.  With the cut-off at p_min_ratio 1e-3,
    where its flow is stiffest."""
    cc = {**CC, "p_min_ratio": 1e-3}
    prm = PerzynaCamClay.Parameters(**cc)
    D = elastic_matrix(CC["E"], CC["nu"], 2)
    rate = np.array([[0.6, 0.4, 0.8]])
    tau = 1e-4
    s0 = np.array([[1.9e4, 1.5e4, 7.3e3]])  # elastic, just short of the cut-off
    q0 = np.array([[CC["pc0"], 0.0]])
    assert not PerzynaCamClay.active(prm, s0, q0)[0]
    assert source.stiffness(PerzynaCamClay, prm, D, s0, q0)[0] == 0.0
    redone = []
    orig = source.adaptive_implicit
    source.adaptive_implicit = lambda *a, **k: redone.append(a[3].shape[0]) or orig(*a, **k)
    try:
        s1, q1 = source.subcycle(PerzynaCamClay, prm, D, s0, q0, rate, tau,
                                 np.array([1]), method="midpoint", rtol=1e-6)
    finally:
        source.adaptive_implicit = orig
    assert redone == [1]
    s_ref, q_ref = ref.reference(ref.cam_clay_flow, cc, rate[0], tau, s0[0], q0[0],
                                 np.array([0.0, tau]))
    assert np.abs(s1[0] - s_ref[-1]).max() < 1e-4 * np.abs(s_ref[-1]).max()


def test_mild_source_reduces_to_the_plain_two_step_update():
    """With a mild source and the "taylor" coupling every particle takes the
    plain update of seed eqs. 12-13."""
    case = tsph.Case(
        geometry={"kind": "rectangle", "width": 0.2, "height": 0.2, "nx": 9, "ny": 9},
        material={"model": "perzyna_von_mises", **{**VM, "gamma": 1e-3}},
        time={"end": 1e-3}, initial={"stress": {"xx": -1.2e5}},
        numerics={"filter_strength": 0.0, "source_coupling": "taylor", "backend": "reference"},
    )
    sim = tsph.Simulation(case)
    calls = []
    orig = source.subcycle
    source.subcycle = lambda *a, **k: calls.append(1) or orig(*a, **k)
    try:
        s0, q0 = sim.real.stress.copy(), sim.real.state.copy()
        sim.step(1)
    finally:
        source.subcycle = orig
    assert calls == []
    # the plain update written out by hand
    sc, D, dt, prm = sim.scene, sim.elastic, sim.dt, sim.parameters
    from tsph_core.integrator import strain_rate, stress_divergence
    u = np.concatenate([np.zeros_like(sim.real.velocity), s0], 1)
    uv, g = sc.rv.interpolate(u), sc.rv.gradient(u)
    qv = sc.rv.interpolate(q0)
    ep, qd = PerzynaVonMises.source(prm, uv[:, 2:], qv)
    s_half = uv[:, 2:] + 0.5 * dt * (strain_rate(g[:, :2]) - ep) @ D.T
    q_half = qv + 0.5 * dt * qd
    v_half = uv[:, :2] + 0.5 * dt / sim.density * stress_divergence(g[:, 2:])
    # the closed predictor (the default) next to the free sides: the step-2
    # divergence of the interpolated stress, with the sides' closure at t = 0,
    # back to the virtual particles (no side has a prescribed velocity)
    from tsph_core.boundary import predictor_cells
    cells = predictor_cells(sc, sim.boundary)
    assert 0 < cells.size < sc.virtual.n
    g0 = sc.vr.gradient(uv)
    sim.boundary.closed_gradient(0.0, uv, g0)
    a = stress_divergence(g0[:, 2:]) / sim.density
    v_half[cells] = (uv[:, :2] + 0.5 * dt * sc.rv.interpolate(a))[cells]
    g2 = sc.vr.gradient(np.concatenate([v_half, s_half], 1))
    sim.boundary.closed_gradient(0.5 * dt, np.concatenate([v_half, s_half], 1), g2)
    ep2, qd2 = PerzynaVonMises.source(prm, s_half, q_half)
    s1 = s0 + dt * (strain_rate(g2[:, :2]) - sc.vr.interpolate(ep2)) @ D.T
    sim.boundary.impose(dt, np.zeros_like(sim.real.velocity), s1)
    np.testing.assert_allclose(sim.real.stress, s1, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(sim.real.state, q0 + dt * sc.vr.interpolate_positive(qd2), rtol=1e-12)
    expected = PerzynaVonMises.active(prm, s_half, q_half).mean()
    assert 0.5 < expected < 1 and sim.active_fraction == expected


def test_elastic_particles_cost_no_source_evaluation():
    """Below yield the source is never evaluated (only the yield check runs)."""
    case = tsph.Case(
        geometry={"kind": "rectangle", "width": 0.2, "height": 0.2, "nx": 9, "ny": 9},
        material={"model": "perzyna_von_mises", **VM}, time={"end": 1e-3},
    )
    sim = tsph.Simulation(case)
    calls = []
    orig = PerzynaVonMises.source
    PerzynaVonMises.source = staticmethod(lambda *a: calls.append(a) or orig(*a))
    try:
        sim.step(5)
    finally:
        PerzynaVonMises.source = staticmethod(orig)
    assert calls == [] and sim.active_fraction == 0.0



def test_point_command(capsys):
    from tsph_core.cli import main

    args = ["point", "perzyna_von_mises", "--strain-rate", "-0.01", "--t-end", "0.1"]
    args += [f"--param={k}={v}" for k, v in VM.items()]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "stress_xx" in out and "ebar_vp" in out
    assert main(["point", "perzyna_von_mises", "--strain-rate", "1", "--t-end", "1",
                 "--param", "E=stiff"]) == 2


#: plane-strain paths (issue 15, acceptance 3): stress (xx, yy, xy, zz)
PLANE_STRAIN_PATHS = [
    ("perzyna_von_mises", "simple shear", VM, (0.0, 0.0, 0.01), 0.2, None),
    ("perzyna_von_mises", "biaxial compression", VM, (-0.01, -0.01, 0.0), 0.2, None),
    ("perzyna_cam_clay", "oedometric from p = pc0 / 2", CC, (0.0, -0.1, 0.0), 0.1,
     (-3e5, -3e5, 0.0, -3e5)),
    ("perzyna_cam_clay", "from the dry side to the wet", CC, (-0.02, -0.1, 0.0), 0.1,
     (-1e5, -1.5e5, 0.0, -1e5)),
]


def _plane_strain_point(model, prm, rate, t_end, s0, hypothesis="plane_strain"):
    ds = tsph.material_point(model, prm, rate, t_end, 1000, initial_stress=s0,
                             hypothesis=hypothesis)
    comps = [c for c in ("xx", "yy", "xy", "zz") if f"stress_{c}" in ds]
    return ds, np.column_stack([ds[f"stress_{c}"].values for c in comps])


@pytest.mark.parametrize("model, name, prm, rate, t_end, s0", PLANE_STRAIN_PATHS,
                         ids=[f"{p[0]}-{p[1]}" for p in PLANE_STRAIN_PATHS])
def test_plane_strain_paths_match_an_independent_radau_reference(model, name, prm, rate,
                                                                 t_end, s0):
    """The compiled material point in plane strain against Radau on the
    isotropic law written with full tensors (tests/reference_models.py)."""
    ds, s = _plane_strain_point(model, prm, rate, t_end, s0)
    assert ds.attrs["hypothesis"] == "plane_strain" and "stress_zz" in ds
    names = [sv.name for sv in registry.load(model).state]
    q = np.column_stack([ds[n].values for n in names])
    s_ref, q_ref = ref.reference(FLOWS[model], prm, rate, t_end,
                                 np.zeros(4) if s0 is None else s0, q[0], ds.time.values,
                                 plane_strain=True)
    assert ds["ebar_vp"].values[-1] > 1e-4, "the path must reach the viscoplastic regime"
    err_s = np.abs(s - s_ref).max() / np.abs(s_ref).max()
    err_q = max(np.abs(q[:, k] - q_ref[:, k]).max() / np.abs(q_ref[:, k]).max()
                for k in range(len(names)))
    assert err_s < 1e-6 and err_q < 1e-6, (err_s, err_q)


def _p_q(ds):
    zz = ds["stress_zz"].values if "stress_zz" in ds else 0.0
    t = np.stack([ds["stress_xx"].values, ds["stress_yy"].values, zz + 0 * ds["stress_xx"].values])
    p = -t.sum(axis=0) / 3
    dev = t + p
    q = np.sqrt(1.5 * ((dev**2).sum(axis=0) + 2 * ds["stress_xy"].values ** 2))
    return p, q


def test_plane_strain_reaches_the_wet_side_where_plane_stress_stays_dry():
    """The same strain path from the same in-plane stress, p0 < pc0 / 2 (the
    dry side): in plane strain sigma_zz builds up, the point yields at
    p > pc / 2 with q / p < M and hardens (pc grows); in plane stress it
    yields at q / p > M and softens."""
    rate, s0 = (-0.02, -0.1, 0.0), (-1e5, -1.5e5, 0.0)
    results = {}
    for hyp, start in (("plane_strain", s0 + (-1e5,)), ("plane_stress", s0)):
        ds, _ = _plane_strain_point("perzyna_cam_clay", CC, rate, 0.1, start, hyp)
        p, q = _p_q(ds)
        k = int(np.argmax(ds["ebar_vp"].values > 0))  # the first step above yield
        assert k > 0 and p[0] < CC["pc0"] / 2
        results[hyp] = (p[k], q[k], ds["pc"].values[k], ds["pc"].values[-1])
    p, q, pc, pc_end = results["plane_strain"]
    assert p > pc / 2 and q / p < CC["M"]  # wet side
    assert pc_end > 1.01 * CC["pc0"]  # hardening
    p, q, pc, pc_end = results["plane_stress"]
    assert p < pc / 2 and q / p > CC["M"]  # dry side
    assert pc_end < 0.995 * CC["pc0"]  # softening


@pytest.mark.parametrize("model, prm, rate, t_end", [
    ("perzyna_von_mises", VM, -0.01, 0.2), ("perzyna_cam_clay", CC, -0.1, 0.1)])
def test_uniaxial_strain_paths_match_an_independent_radau_reference(model, prm, rate, t_end):
    """Uniaxial strain (eps_yy = eps_zz = 0), stress (xx, lateral), against
    Radau on the isotropic law with full tensors."""
    ds = tsph.material_point(model, prm, rate, t_end, 1000, hypothesis="uniaxial_strain")
    assert ds.attrs["hypothesis"] == "uniaxial_strain"
    s = np.column_stack([ds["stress_xx"].values, ds["stress_yy"].values])
    names = [sv.name for sv in registry.load(model).state]
    q = np.column_stack([ds[n].values for n in names])
    s_ref, q_ref = ref.reference(FLOWS[model], prm, rate, t_end, np.zeros(2), q[0],
                                 ds.time.values, uniaxial_strain=True)
    assert ds["ebar_vp"].values[-1] > 1e-4
    err_s = np.abs(s - s_ref).max() / np.abs(s_ref).max()
    err_q = max(np.abs(q[:, k] - q_ref[:, k]).max() / np.abs(q_ref[:, k]).max()
                for k in range(len(names)))
    assert err_s < 1e-6 and err_q < 1e-6, (err_s, err_q)
