"""Verification of the finite-element oracle (tests/fe_oracle.py) by its own means:
exact solutions, convergence, energy identities and an independent
material-point reference.  Nothing here uses the Taylor-SPH code under test."""
import math

import numpy as np
import pytest

import fe_oracle as fo
import reference_models as ref
from tsph_models.perzyna_cam_clay import PerzynaCamClay
from tsph_models.perzyna_von_mises import PerzynaVonMises

CC = dict(density=2000.0, E=8e7, nu=0.3, gamma=20.0, N=1.0, pc0=6e5, e0=1.0, kappa=0.08, M=1.2,
          **{"lambda": 1.0})
VM = dict(density=2000.0, E=2e8, nu=0.3, gamma=5.0, N=1.0, sigma_y0=1e5, H=-2e6, sigma_y_min=2e4)


def distort(W, H, a=0.06, b=0.04):
    """Smooth map moving interior nodes only (mid-edge nodes too: curved elements)."""
    def mapping(X, Y):
        return (X + a * W * np.sin(np.pi * X / W) * np.sin(2 * np.pi * Y / H),
                Y + b * H * np.sin(2 * np.pi * X / W) * np.sin(np.pi * Y / H))
    return mapping


def engineering(L):
    """Engineering strain rate of the velocity gradient L (v = L x)."""
    return np.array([L[0, 0], L[1, 1], L[0, 1] + L[1, 0]])


def linear_field(L):
    return (lambda t, x, y: L[0, 0] * x + L[0, 1] * y,
            lambda t, x, y: L[1, 0] * x + L[1, 1] * y)


# --- patch tests ------------------------------------------------------------------

@pytest.mark.parametrize("loading", ["velocity", "traction"])
def test_patch_test_on_distorted_curved_elements_is_exact(loading):
    """v = L x (u = L x t) solves rho u_tt = div sigma with a uniform, linearly
    growing stress; Q9 reproduces it to round-off on curved elements, with the
    velocity imposed on all sides or with consistent tractions sigma(t) n on two."""
    W, H, E, nu, rho = 2.0, 1.0, 1e6, 0.3, 1000.0
    L = np.array([[0.3, -0.2], [0.5, -0.4]])
    vx, vy = linear_field(L)
    rate = fo.elastic_matrix(E, nu) @ engineering(L)       # stress rate
    if loading == "velocity":
        bc = {s: {"velocity": {"x": vx, "y": vy}} for s in fo.SIDES}
    else:
        bc = {"left": {"velocity": {"x": vx, "y": vy}},
              "bottom": {"velocity": {"x": vx, "y": vy}},
              "right": {"traction": {"x": lambda t: t * rate[0], "y": lambda t: t * rate[2]}},
              "top": {"traction": {"x": lambda t: t * rate[2], "y": lambda t: t * rate[1]}}}
    r = fo.run(W, H, 3, 2, rho, E, nu, bc, t_out=[0.01, 0.05], mesh_map=distort(W, H),
               initial_velocity=lambda x, y: (vx(0, x, y), vy(0, x, y)))
    assert r.info["n_prescribed"] < r.mesh.n_dofs - 10      # free interior nodes exist
    X = r.nodes
    interior = (X[:, 0] > 0) & (X[:, 0] < W) & (X[:, 1] > 0) & (X[:, 1] < H)
    assert np.ptp(X[interior, 0] - np.round(X[interior, 0] / (W / 6)) * (W / 6)) > 0.01  # distorted
    for k, t in enumerate(r.times):
        u_exact = t * X @ L.T
        assert np.abs(r.displacement[k] - u_exact).max() < 1e-13 * np.abs(u_exact).max()
        assert np.abs(r.velocity[k] - X @ L.T).max() < 1e-12 * np.abs(X @ L.T).max()
        assert np.abs(r.stress[k] - t * rate).max() < 1e-12 * np.abs(t * rate).max()
    # no acceleration: kinetic energy constant, the work all stored
    e = r.energy
    assert np.allclose(e.kinetic, e.kinetic[0], rtol=1e-12)
    assert abs(e.balance()[-1] - 1.0) < 1e-12


def test_stress_at_is_D_eps_of_the_displacement():
    """For an elastic run the Gauss-point Q2 interpolant is sigma0 + D eps(u) itself:
    compare with central differences of displacement_at (exact for a quadratic)."""
    E, nu, rho = 8e7, 0.3, 2000.0
    s0 = np.array([-1e4, -3e4, 2e3])
    bc = {"bottom": {"velocity": {"x": 0.0, "y": 0.0}}, "left": {"velocity": {"x": 0.0}},
          "top": {"velocity": {"x": 0.0, "y": lambda t: -fo.smootherstep(t / 0.002)}}}
    r = fo.run(0.5, 1.0, 3, 6, rho, E, nu, bc, t_out=[0.004], initial_stress=s0)
    rng = np.random.default_rng(1)
    hx, hy = 0.5 / 3, 1.0 / 6
    # points well inside elements, so that +-d stays in the same element
    ex, ey = rng.integers(0, 3, 40), rng.integers(0, 6, 40)
    p = np.column_stack([(ex + rng.uniform(0.1, 0.9, 40)) * hx, (ey + rng.uniform(0.1, 0.9, 40)) * hy])
    d = 1e-3 * hy
    dx = (r.displacement_at(p + [d, 0], 0) - r.displacement_at(p - [d, 0], 0)) / (2 * d)
    dy = (r.displacement_at(p + [0, d], 0) - r.displacement_at(p - [0, d], 0)) / (2 * d)
    eps = np.column_stack([dx[:, 0], dy[:, 1], dx[:, 1] + dy[:, 0]])
    sig = s0 + eps @ fo.elastic_matrix(E, nu)
    got = r.stress_at(p, 0)
    assert np.abs(got - sig).max() < 1e-8 * np.abs(sig).max()
    # and at the Gauss points it returns the stored values
    assert np.allclose(r.stress_at(r.gauss_points, 0), r.stress[0], rtol=0, atol=1e-9 * np.abs(sig).max())


def test_output_times_are_hit_and_input_is_checked():
    r = fo.run(1.0, 1.0, 2, 2, 1.0, 1.0, 0.25, {"bottom": {"velocity": {"y": 0.0}}},
               t_out=[0.0, 0.0123, 0.5])
    assert np.array_equal(r.times, [0.0, 0.0123, 0.5])
    assert r.energy.time[-1] == 0.5 and 0.0123 in r.energy.time
    with pytest.raises(ValueError):
        fo.run(1.0, 1.0, 2, 2, 1.0, 1.0, 0.25, {"front": {}}, t_out=[0.1])
    with pytest.raises(ValueError):
        fo.run(1.0, 1.0, 2, 2, 1.0, 1.0, 0.25,
               {"top": {"velocity": {"y": 0.0}, "traction": {"y": 0.0}}}, t_out=[0.1])
    with pytest.raises(ValueError):
        fo.run(1.0, 1.0, 2, 2, 1.0, 1.0, 0.25, {}, t_out=[0.2, 0.1])


def test_element_bound_on_omega_max():
    """The element eigenvalue bound used for dt is above the global omega_max
    (power iteration) and not far above it."""
    E, nu, rho = 8e7, 0.3, 2000.0
    mesh = fo.Mesh(0.5, 1.0, 4, 8)
    D = fo.elastic_matrix(E, nu)
    bound = mesh.omega_max_bound(D, rho)
    glob = fo.global_omega_max(mesh, D, rho, iterations=3000)
    assert glob <= bound <= 1.5 * glob, (glob, bound)


# --- plane wave -----------------------------------------------------------------------

def plane_wave_error(ne_y, safety=0.5, T=0.25, t_end=0.6, V=1e-3, nu=0.3):
    """Strip with v_x = 0 on every side, v_y = V sin^4(pi t/T) at the bottom, top free:
    the 1D wave v_y = V g(t - y/c), c = sqrt(E/(rho(1-nu^2))) = 1 here.  Square
    elements (one across), so that dt ~ h.  Returns the relative L2 error of v_y
    at t_end and stresses/velocities at points in the pulse."""
    rho, E = 1.0, 1.0 - nu**2
    c = 1.0

    def g(s):
        s = np.asarray(s, float)
        return np.where((s > 0) & (s < T), np.sin(np.pi * s / T) ** 4, 0.0)

    bc = {"left": {"velocity": {"x": 0.0}}, "right": {"velocity": {"x": 0.0}},
          "bottom": {"velocity": {"x": 0.0, "y": lambda t: V * g(t)}}}
    h = 1.0 / ne_y
    W = h
    r = fo.run(W, 1.0, 1, ne_y, rho, E, nu, bc, t_out=[t_end], safety=safety)
    xg, wg = np.polynomial.legendre.leggauss(6)
    y = ((np.arange(ne_y)[:, None] + 0.5 * (xg[None, :] + 1)) * h).ravel()
    w = np.tile(0.5 * h * wg, ne_y)
    exact = V * g(t_end - y / c)
    num = 0.0
    for x in (0.0, 0.3 * W, W):
        vh = r.velocity_at(np.column_stack([np.full_like(y, x), y]), 0)
        assert np.abs(vh[:, 0]).max() < 1e-12 * V
        num = max(num, math.sqrt(np.sum(w * (vh[:, 1] - exact) ** 2)))
    err = num / math.sqrt(np.sum(w * exact**2))
    p = np.column_stack([np.full(5, 0.5 * W), c * t_end - T * np.array([0.2, 0.35, 0.5, 0.65, 0.8])])
    s = r.stress_at(p, 0)
    v = V * g(t_end - p[:, 1] / c)
    return err, s, v, rho * c


def rates(errs, ns):
    return -np.diff(np.log(errs)) / np.diff(np.log(ns))


def test_plane_wave_converges_at_second_order_at_the_default_step():
    """At the default safety 0.5 the leapfrog error O(dt^2) = O(h^2) dominates
    (measured: 3.1e-3, 8.6e-4, 2.2e-4 for 64, 128, 256 elements: rates 1.85, 1.96)."""
    ns = (64, 128, 256)
    out = [plane_wave_error(n) for n in ns]
    errs = [o[0] for o in out]
    p = rates(errs, ns)
    assert errs[-1] < 3e-4, errs
    assert p[0] > 1.8 and p[1] > 1.9, (errs, p)
    # impedance relation and the plane-stress, uniaxial-strain ratio on the finest mesh
    _, s, v, z = out[-1]
    assert np.abs(s[:, 1] + z * v).max() < 2e-3 * z * np.abs(v).max()
    assert np.abs(s[:, 0] - 0.3 * s[:, 1]).max() < 1e-12 * np.abs(s[:, 1]).max()
    assert np.abs(s[:, 2]).max() < 1e-10 * np.abs(s[:, 1]).max()


def test_plane_wave_space_error_is_higher_order():
    """With a small step (safety 0.1) the space error shows: lumped Q2 is
    better than third order here (measured 1.1e-2, 7.4e-4, 7.1e-5 for 32, 64,
    128 elements: rates 3.9, 3.4)."""
    ns = (32, 64, 128)
    errs = [plane_wave_error(n, safety=0.1)[0] for n in ns]
    p = rates(errs, ns)
    assert np.all(p > 3.0), (errs, p)


# --- energy -------------------------------------------------------------------------------

def test_free_vibration_conserves_energy(rng):
    """All sides fixed, smooth random initial velocity.  Leapfrog conserves
    1/2 v^{n-1/2} M v^{n+1/2} + strain exactly; with full-step velocities the
    total is off by dt^2/8 (|a^n|_M^2 - |a^0|_M^2), |a|_M^2 ~ omega^2 2 E for
    the smooth modes (wave numbers <= 2 pi), a bound of (omega_s dt)^2/4.
    Measured over 4000 steps: invariant to 3.6e-14, full-step total within
    7.2e-3 (bound 1.7e-2) -- the oscillation, not a drift, of leapfrog."""
    W = H = 1.0
    E, nu, rho = 1.0, 0.25, 1.0
    A = rng.normal(size=(2, 2, 2))

    def v0(x, y):
        vx = sum(A[0, k, l] * np.sin((k + 1) * np.pi * x) * np.sin((l + 1) * np.pi * y)
                 for k in range(2) for l in range(2))
        vy = sum(A[1, k, l] * np.sin((k + 1) * np.pi * x) * np.sin((l + 1) * np.pi * y)
                 for k in range(2) for l in range(2))
        return vx, vy

    bc = {s: {"velocity": {"x": 0.0, "y": 0.0}} for s in fo.SIDES}
    omega = fo.Mesh(W, H, 6, 6).omega_max_bound(fo.elastic_matrix(E, nu), rho)
    dt = 0.5 * 2 / omega
    r = fo.run(W, H, 6, 6, rho, E, nu, bc, t_out=[4000 * dt * (1 + 1e-12)], initial_velocity=v0)
    e = r.energy
    assert r.info["n_steps"] >= 4000
    total_lf = e.kinetic_leapfrog + e.strain
    total = e.kinetic + e.strain
    assert np.abs(total_lf[1:] - total_lf[1]).max() < 1e-12 * total[0]
    c = math.sqrt(E / (rho * (1 - nu**2)))
    omega_s = c * math.pi * math.sqrt(8.0)
    bound = (omega_s * r.info["dt_max"]) ** 2 / 4
    dev = np.abs(total - total[0]).max() / total[0]
    assert dev < bound, (dev, bound)
    assert np.ptp(e.kinetic) > 0.5 * total[0]          # energy really moves between forms
    assert e.external_work[-1] == pytest.approx(0.0, abs=1e-12 * total[0])


def test_viscoplastic_energy_balance():
    """Small Cam-Clay sample under a ramped top velocity: kinetic + strain +
    dissipation = external work (reaction power of the prescribed faces)."""
    prm = PerzynaCamClay.Parameters(**CC)
    bc = {"bottom": {"velocity": {"x": 0.0, "y": 0.0}}, "left": {"velocity": {"x": 0.0}},
          "top": {"velocity": {"x": 0.0, "y": lambda t: -min(t / 0.05, 1.0)}}}
    r = fo.run(0.5, 1.0, 2, 4, model=PerzynaCamClay, parameters=prm, boundary=bc,
               t_out=[0.02, 0.04, 0.06])
    e = r.energy
    assert e.dissipation[-1] > 0.3 * e.external_work[-1]
    assert np.all(np.diff(e.dissipation) >= -1e-9 * e.external_work[-1])
    late = e.external_work > 0.01 * e.external_work[-1]
    # measured 3.6e-5 (the O(dt^2) mismatch of full-step kinetic energy and
    # leapfrog work); a dissipation using sigma_new instead of sigma_mid gives 3.8e-4
    assert np.abs(e.balance()[late] - 1.0).max() < 1e-4
    assert r.state[-1][:, 1].max() > 1e-3                  # ebar_vp: it did yield


# --- the Gauss-point integrator -----------------------------------------------------------

class LinearRelaxation:
    """Stub model: eps_vp_dot = sigma / (tau E) (no state, always active)."""

    class Parameters:
        def __init__(self, E, tau):
            self.E, self.tau = E, tau

    state = ()
    has_source = True

    @staticmethod
    def active(prm, stress, state):
        return np.ones(stress.shape[0], bool)

    @staticmethod
    def source(prm, stress, state):
        return stress / (prm.tau * prm.E), np.zeros((stress.shape[0], 0))


def relaxation_exact(D, E, tau, rate, s0, t):
    """sigma' = D rate - D sigma/(tau E): eigen-solution with the symmetric D."""
    A = -D / (tau * E)
    lam, Q = np.linalg.eigh(A)
    b = D @ rate
    c0 = Q.T @ s0
    cb = Q.T @ b
    ct = np.exp(lam * t) * c0 + np.expm1(lam * t) / lam * cb
    return Q @ ct


def test_tr_bdf2_local_error_and_its_estimate():
    """One step on a linear relaxation: local error ~ C h^3 y''' (order 3),
    and the embedded estimate matches it where h lambda is small."""
    E, nu = 8e7, 0.3
    D = fo.elastic_matrix(E, nu)
    prm = LinearRelaxation.Parameters(E, 1e-3)
    li = fo.LocalIntegrator(LinearRelaxation, prm, D, rtol=1e-6)
    s0 = np.array([[1e5, -3e5, 5e4]])
    rate = np.array([[-0.5, 0.2, 0.3]])
    errs, ests = [], []
    hs = np.array([2e-5, 1e-5, 5e-6])
    for h in hs:
        y1, est, ok = li.attempt(s0, np.array([h]), rate, np.zeros((1, 3, 3)), np.array([True]))
        exact = relaxation_exact(D, E, 1e-3, rate[0], s0[0], h)
        sc = li.rtol * np.maximum(np.abs(y1).max(), np.abs(s0).max())
        errs.append(np.abs(y1[0] - exact).max() / sc)
        ests.append(est[0])
    order = np.diff(np.log(errs)) / np.diff(np.log(hs))
    assert np.all(np.abs(order - 3.0) < 0.1), order
    assert np.allclose(ests, errs, rtol=0.1), (ests, errs)
    assert fo.tr_bdf2_error_constant() == pytest.approx(-0.0404401145, rel=1e-8)


@pytest.mark.parametrize("tau,tol", [(1e-3, 5e-5), (1e-5, 1e-10), (1e-7, 1e-10)])
def test_stiff_relaxation_through_the_fe_driver(tau, tol):
    """Uniform strain rate on a block of a linear relaxing material, starting far
    from the relaxed state: the Gauss points follow the exact solution, at
    lambda dt ~ 1 (tau = 1e-3 s; measured 1.5e-5 at rtol 1e-6) and at lambda dt
    ~ 1e2, 1e4 (tau = 1e-5, 1e-7 s), where the transient is resolved by
    sub-steps and the state then sits on the relaxed solution (L-stability)."""
    E, nu, rho = 8e7, 0.3, 2000.0
    D = fo.elastic_matrix(E, nu)
    L = np.array([[-0.5, 0.15], [0.15, 0.2]])
    vx, vy = linear_field(L)
    bc = {s: {"velocity": {"x": vx, "y": vy}} for s in fo.SIDES}
    s0 = np.array([1e5, -3e5, 5e4])
    r = fo.run(1.0, 1.0, 1, 1, rho, E, nu, bc, t_out=[5e-3, 2e-2], model=LinearRelaxation,
               parameters=LinearRelaxation.Parameters(E, tau), initial_stress=s0,
               initial_velocity=lambda x, y: (vx(0, x, y), vy(0, x, y)))
    lam_dt = np.linalg.eigvalsh(D)[-1] / (tau * E) * r.info["dt_max"]
    assert lam_dt > 0.5 * 1e-3 / tau
    for k, t in enumerate(r.times):
        exact = relaxation_exact(D, E, tau, engineering(L), s0, t)
        assert np.abs(r.stress[k] - exact).max() < tol * np.abs(exact).max()
    assert r.info["local"]["max_substeps"] > (1 if tau < 1e-4 else 0)


def homogeneous(model, prmd, rate, t_end, n_out, stress0=(0.0, 0.0, 0.0), rtol=1e-7):
    """One element with v = L x on its boundary (and initially inside)."""
    prm = model.Parameters(**prmd)
    L = np.array([[rate[0], 0.5 * rate[2]], [0.5 * rate[2], rate[1]]])
    vx, vy = linear_field(L)
    bc = {s: {"velocity": {"x": vx, "y": vy}} for s in fo.SIDES}
    return fo.run(1.0, 1.0, 1, 1, model=model, parameters=prm, boundary=bc,
                  t_out=np.linspace(0, t_end, n_out + 1)[1:], initial_stress=stress0,
                  initial_velocity=lambda x, y: (vx(0, x, y), vy(0, x, y)), rtol=rtol)


CASES = [
    ("compression", PerzynaCamClay, ref.cam_clay_flow, CC, (-0.6, -0.4, 0.3), 0.05, (0, 0, 0)),
    ("shear under compression", PerzynaCamClay, ref.cam_clay_flow, CC, (0.0, 0.0, 0.3), 0.1,
     (-2.5e5, -2.5e5, 0.0)),
    ("stiff, gamma = 1e4", PerzynaCamClay, ref.cam_clay_flow, {**CC, "gamma": 1e4},
     (-0.6, -0.4, 0.3), 0.05, (0, 0, 0)),
    ("tension cut-off", PerzynaCamClay, ref.cam_clay_flow, CC, (0.6, 0.4, 0.8), 0.05, (0, 0, 0)),
    ("von Mises, softening", PerzynaVonMises, ref.von_mises_flow, VM, (-0.01, 0.004, 0.006), 0.2,
     (0, 0, 0)),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_gauss_points_follow_the_radau_material_point_reference(case):
    _, model, flow, prmd, rate, t_end, s0 = case
    r = homogeneous(model, prmd, rate, t_end, 50, s0)
    prm = model.Parameters(**prmd)
    q0 = np.array([sv.initial_value(prm) for sv in model.state])
    with np.errstate(over="ignore"):
        s_ref, q_ref = ref.reference(flow, prmd, rate, t_end, np.asarray(s0, float), q0, r.times)
    scale = np.abs(s_ref).max()
    assert np.abs(r.stress - s_ref[:, None, :]).max() < 1e-4 * scale
    for k in range(len(q0)):
        assert np.abs(r.state[..., k] - q_ref[:, None, k]).max() < 1e-4 * np.abs(q_ref[:, k]).max()
    assert r.state[-1][:, -1].min() > 1e-4                 # ebar_vp: the path yields
    # homogeneous: no acceleration, so work = stored + dissipated exactly (the
    # midpoint dissipation sigma_mid . Delta eps_vp closes the quadratic identity)
    e = r.energy
    assert e.dissipation[-1] > 0.05 * e.external_work[-1]
    assert abs(e.balance()[-1] - 1.0) < 1e-10
    assert r.info["dt_max"] > 4e-4                         # large FE steps: sub-stepping at work
    assert r.info["local"]["max_substeps"] > 1


def test_a_strengthless_cam_clay_point_is_advanced_robustly():
    """A Gauss point met in the softened corner of the soil sample: pc has
    fallen to 0.05 Pa (1e-7 pc0), the yield surface is ~2e-3 Pa across, and a
    strain rate of 0.5 1/s drives it with relaxation rates ~1e13 1/s.  The step
    completes (if need be by the backward-Euler fallback), the stress stays on
    the tiny surface, pc does not grow (it cannot in plane stress: every
    plastic state is on the dry side, q/p >= 3/2 > M) and ebar does not fall."""
    prm = PerzynaCamClay.Parameters(**CC)
    li = fo.LocalIntegrator(PerzynaCamClay, prm, fo.elastic_matrix(CC["E"], CC["nu"]), rtol=1e-5)
    y0 = np.array([[-7.60230339e-04, -1.71584161e-03, -4.47986959e-03, 5.31192891e-02, 6.54865979]])
    rate = np.array([[0.36294502, 0.52420501, -0.27029554]])
    with np.errstate(all="ignore"):
        y, _, _ = li.integrate(y0, rate, 1.0395e-05)
    assert np.all(np.isfinite(y))
    assert np.abs(y[0, :3]).max() < 0.1                    # elastic: 400 Pa
    assert y[0, 3] <= y0[0, 3] * (1 + 1e-12)
    assert y[0, 4] >= y0[0, 4]
