"""An independent reference for the material-point tests: the stress-state ODE
sigma_dot = D (eps_dot - eps_dot_vp(sigma, state)) written with full 3 x 3
tensors (numpy), not with the models' component formulas, and integrated by
scipy's Radau at rtol 1e-10."""
import numpy as np
from scipy.integrate import solve_ivp

I3 = np.eye(3)


def tensor(sig):
    t = np.zeros((3, 3))
    t[0, 0] = sig[0]
    if len(sig) == 3:
        t[1, 1] = sig[1]
        t[0, 1] = t[1, 0] = sig[2]
    return t


def von_mises_flow(t, state, prm):
    s = t - np.trace(t) / 3 * I3
    q = np.sqrt(1.5 * np.sum(s * s))
    sy = max(prm["sigma_y0"] + prm.get("H", 0.0) * state[0], prm["sigma_y_min"])
    if q <= sy:
        return np.zeros((3, 3)), np.zeros(1)
    eps = prm["gamma"] * ((q - sy) / sy) ** prm.get("N", 1.0) * 1.5 * s / q
    return eps, np.array([np.sqrt(2 / 3 * np.sum(eps * eps))])


def cam_clay_flow(t, state, prm):
    pc = state[0]
    p = -np.trace(t) / 3
    s = t + p * I3
    q = np.sqrt(1.5 * np.sum(s * s))
    p_min = prm.get("p_min_ratio", 0.02) * pc
    cut = p < p_min
    p = max(p, p_min)
    M = prm["M"]
    f = p + q**2 / (M**2 * p)
    if f <= pc:
        return np.zeros((3, 3)), np.zeros(2)
    # in the cut-off F = F(p_min, q) does not depend on p: dF/dsigma is deviatoric
    n = (0.0 if cut else -(1 - q**2 / (M**2 * p**2)) / 3) * I3 + 3 * s / (M**2 * p)
    eps = prm["gamma"] * ((f - pc) / pc) ** prm.get("N", 1.0) * n
    pc_dot = pc * (1 + prm["e0"]) / (prm["lambda"] - prm["kappa"]) * (-np.trace(eps))
    return eps, np.array([pc_dot, np.sqrt(2 / 3 * np.sum(eps * eps))])


def elastic(prm, n):
    E, nu = prm["E"], prm["nu"]
    if n == 1:
        return np.array([[E]])
    return E / (1 - nu**2) * np.array([[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu) / 2]])


def plane_strain_tensor(sig):
    """(xx, yy, xy, zz) -> the 3 x 3 stress tensor."""
    t = tensor(sig[:3])
    t[2, 2] = sig[3]
    return t


#: solutions already computed in this process, by their arguments: several
#: tests compare against the same path (test_coupling's time-step study asks
#: for one path six times, 1.25 s each)
_SOLVED: dict = {}


def _frozen(x):
    return tuple(np.atleast_1d(np.asarray(x, dtype=float)).tolist())


def reference(flow, prm, strain_rate, t_end, stress0, state0, times, plane_strain=False,
              uniaxial_strain=False):
    """Radau on the stress ODE.  In plane strain (stress (xx, yy, xy, zz),
    strain rate (eps_xx, eps_yy, gamma_xy) with eps_zz = 0) the rate is the
    isotropic law on full tensors, sigma_dot = lambda tr(e) I + 2 mu e with
    e = eps_dot - eps_dot_vp, not a component matrix.  Returns copies of a
    solution computed once per process for the same arguments."""
    key = (flow, tuple(sorted(prm.items())), _frozen(strain_rate), float(t_end),
           _frozen(stress0), _frozen(state0), _frozen(times), plane_strain, uniaxial_strain)
    if key not in _SOLVED:
        _SOLVED[key] = _solve(flow, prm, strain_rate, t_end, stress0, state0, times,
                              plane_strain, uniaxial_strain)
    return tuple(a.copy() for a in _SOLVED[key])


def _solve(flow, prm, strain_rate, t_end, stress0, state0, times, plane_strain,
           uniaxial_strain):
    rate = np.atleast_1d(np.asarray(strain_rate, float))
    n = rate.size
    D = elastic(prm, n)
    E, nu = prm["E"], prm["nu"]
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    if plane_strain:
        n = 4
        total = np.zeros((3, 3))
        total[0, 0], total[1, 1] = rate[0], rate[1]
        total[0, 1] = total[1, 0] = rate[2] / 2
    if uniaxial_strain:  # stress (xx, lateral), strain rate diag(eps_xx, 0, 0)
        n = 2
        total = np.zeros((3, 3))
        total[0, 0] = rate[0]

    def rhs(_, y):
        if uniaxial_strain:
            eps, qdot = flow(np.diag([y[0], y[1], y[1]]), y[2:], prm)
            e = total - eps
            sd = lam * np.trace(e) * I3 + 2 * mu * e
            return np.concatenate([[sd[0, 0], sd[1, 1]], qdot])
        if plane_strain:
            eps, qdot = flow(plane_strain_tensor(y[:4]), y[4:], prm)
            e = total - eps
            sd = lam * np.trace(e) * I3 + 2 * mu * e
            return np.concatenate([[sd[0, 0], sd[1, 1], sd[0, 1], sd[2, 2]], qdot])
        eps, qdot = flow(tensor(y[:n]), y[n:], prm)
        evp = np.array([eps[0, 0]]) if n == 1 else np.array([eps[0, 0], eps[1, 1], 2 * eps[0, 1]])
        return np.concatenate([D @ (rate - evp), qdot])

    y0 = np.concatenate([np.atleast_1d(stress0).astype(float), state0])
    sol = solve_ivp(rhs, (0, t_end), y0, method="Radau", rtol=1e-10, atol=1e-12 * np.maximum(np.abs(y0), 1.0),
                    t_eval=times, max_step=t_end / 200)
    assert sol.success, sol.message
    return sol.y[:n].T, sol.y[n:].T
