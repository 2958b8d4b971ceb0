r"""Integration of the viscoplastic source over a step: the model -> integrator arrow.

A model supplies rates only (:mod:`tsph_core.model`).  Over one Taylor
(sub)step of length ``tau`` the stress and state at a particle obey the
local ODE, with the total strain rate ``eps_dot`` frozen:

    sigma' = D (eps_dot - eps_dot_vp(sigma, q)),     q' = qdot(sigma, q).

The Perzyna source is stiff: an explicit update is stable only for
``tau < 2 / lambda``, where ``lambda`` is the largest relaxation rate of
``sigma' = -D eps_dot_vp`` (about ``gamma n:D:n / F0`` for N = 1; seed
parameters give ``2/lambda ~ 2e-5 s`` against a wave step of ``6e-5 s``).

:func:`stiffness` estimates ``lambda`` per particle by a directional
difference of the relaxation rate along its own direction, which is the
dominant (return-to-surface) direction for associated Perzyna flow.
:func:`subcycle` then integrates the ODE with ``m = ceil(lambda tau / z)``
equal substeps of an explicit Runge-Kutta method: forward Euler (order 1,
used for the half-step predictor of step 1) or the explicit midpoint rule
(order 2, used for step 2 and the material-point driver), keeping
``lambda h <= z`` (``[numerics] source_substep_limit``, default 1) inside
the stability regions of both (2 for each).  Where ``lambda tau`` exceeds
IMPLICIT_ABOVE, or explicit substeps diverge because the stiffness rose
within the step, the particle is integrated by backward Euler instead.

The integrator couples the source in one of two ways (see
:mod:`tsph_core.integrator`): by default (``"split"``) it relaxes the real
particles at frozen strain with :func:`relax` for dt/2 before and after the
elastic two-step update (Strang splitting); with ``"taylor"`` it uses the
plain two-step update (seed eqs. 10-13) for every particle with
``lambda dt <= z`` and sub-cycles only the others, so a mild source gives
exactly the seed's scheme.  Cost is proportional to the stiffness: ``m``
substeps cost ``2m`` source evaluations per particle.
"""
from __future__ import annotations

import numpy as np

#: default largest lambda * h taken in one explicit substep ([numerics]
#: source_substep_limit); smaller is more accurate in the stiff initial layer
SUBSTEP_LIMIT = 1.0
#: above this lambda * tau a particle is integrated implicitly instead
#: (backward Euler, unconditionally stable): extreme stiffness, e.g. Cam-Clay
#: states pushed into tension, would otherwise cost thousands of substeps
IMPLICIT_ABOVE = 64.0


def relaxation(model, parameters, elastic, stress, state):
    """``(D eps_dot_vp, state_rate, eps_dot_vp)`` for the given particles.

    Here and below ``elastic`` is one stiffness matrix D for all particles,
    or one per particle, shape ``(n, ns, ns)``."""
    ep, qdot = model.source(parameters, stress, state)
    return _apply(elastic, ep), qdot, ep


def _apply(elastic, x):
    """``D x`` per particle."""
    if elastic.ndim == 2:
        return x @ elastic.T
    return np.einsum("ikl,il->ik", elastic, x)


def _take(elastic, idx):
    """The stiffness of the particles ``idx``."""
    return elastic if elastic.ndim == 2 else elastic[idx]


def active(model, parameters, stress, state) -> np.ndarray:
    """The model's yield check ``F > F0``; all particles if it has none."""
    check = getattr(model, "active", None)
    if check is None:
        return np.ones(stress.shape[0], dtype=bool)
    return np.asarray(check(parameters, stress, state), dtype=bool)


def stiffness(model, parameters, elastic, stress, state, rate=None) -> np.ndarray:
    r"""Estimate of the largest relaxation rate lambda [1/s] at each particle.

    The spectral radius of the forward-difference Jacobian of the local ODE
    right-hand side ``(-D eps_dot_vp, q_dot)`` with respect to
    ``(sigma, q)`` (one extra source evaluation per component; increments
    1e-7 of each component's scale), so that a fast state evolution (e.g.
    Cam-Clay softening of pc) counts as stiffness too.  Zero where the
    source vanishes.
    """
    if rate is None:
        r, qd, _ = relaxation(model, parameters, elastic, stress, state)
    else:
        r, qd = rate, None
    lam = np.zeros(stress.shape[0])
    ok = np.flatnonzero(np.any(r != 0.0, axis=1))
    if not ok.size:
        return lam
    s, q = stress[ok], state[ok]
    if qd is None:
        _, qd_ok, _ = relaxation(model, parameters, _take(elastic, ok), s, q)
    else:
        qd_ok = qd[ok]
    f0 = np.concatenate([-r[ok], qd_ok], axis=1)
    ns, k = s.shape[1], s.shape[1] + q.shape[1]
    sscale = np.abs(s).max(axis=1) + np.abs(elastic).max() * 1e-6
    jac = np.empty((ok.size, k, k))
    with np.errstate(over="ignore", invalid="ignore"):
        for c in range(k):
            sp, qp = s.copy(), q.copy()
            if c < ns:
                delta = 1e-7 * sscale
                sp[:, c] += delta
            else:
                delta = 1e-7 * (np.abs(q[:, c - ns]) + 1e-7)
                qp[:, c - ns] += delta
            r1, q1, _ = relaxation(model, parameters, _take(elastic, ok), sp, qp)
            jac[:, :, c] = (np.concatenate([-r1, q1], axis=1) - f0) / delta[:, None]
    finite = np.isfinite(jac).all(axis=(1, 2))
    lam[ok[~finite]] = np.inf
    if finite.any():
        lam[ok[finite]] = np.abs(np.linalg.eigvals(jac[finite])).max(axis=1)
    return lam


def substeps(lam: np.ndarray, tau: float, limit: float = SUBSTEP_LIMIT) -> np.ndarray:
    """Number of equal substeps so that lambda h <= limit.

    Where lambda tau > IMPLICIT_ABOVE the count is 0, meaning: integrate this
    particle implicitly (:func:`backward_euler`)."""
    m = np.maximum(np.ceil(lam * tau / limit), 1)
    return np.where(lam * tau > IMPLICIT_ABOVE, 0, m).astype(np.int64)


def subcycle(model, parameters, elastic, stress, state, strain_rate, tau, m, method="midpoint"):
    """Integrate the local ODE over ``tau``, explicitly where ``m[i] > 0``.

    All explicit particles take the same number of substeps, the largest
    ``m``: one vectorised source call per stage costs about the same for
    one particle as for many, and the particles that need fewer substeps
    gain accuracy.  Particles with ``m[i] == 0`` use :func:`backward_euler`.
    Returns the new ``(stress, state)``; the caller forms the viscoplastic
    work of the whole update with :func:`source_work`.
    """
    stress = stress.copy()
    state = state.copy()
    elastic_rate = _apply(elastic, strain_rate)
    implicit = np.flatnonzero(m == 0)
    if implicit.size:
        stress[implicit], state[implicit] = backward_euler(
            model, parameters, _take(elastic, implicit), stress[implicit], state[implicit],
            elastic_rate[implicit], tau)
    idx = np.flatnonzero(m > 0)
    if idx.size:
        count = int(m[idx].max())
        s, q, de, d_idx = stress[idx], state[idx], elastic_rate[idx], _take(elastic, idx)
        h = tau / count
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(int(count)):
                r, qd, _ = relaxation(model, parameters, d_idx, s, q)
                if method == "euler":
                    s = s + h * (de - r)
                    q = q + h * qd
                else:  # explicit midpoint
                    r, qd, _ = relaxation(model, parameters, d_idx,
                                          s + 0.5 * h * (de - r), q + 0.5 * h * qd)
                    s = s + h * (de - r)
                    q = q + h * qd
        # The stiffness can rise within the step (a state driven into
        # tension).  Viscoplastic relaxation only pulls the stress back from
        # the elastic trial, so a result far beyond |sigma0| + tau |D eps_dot|
        # means the explicit substeps diverged: redo those implicitly.
        bound = 2.0 * (np.linalg.norm(stress[idx], axis=1) + tau * np.linalg.norm(de, axis=1))
        with np.errstate(invalid="ignore"):
            bad = ~(np.isfinite(q).all(axis=1) & (np.linalg.norm(s, axis=1) <= bound))
        if bad.any():
            s[bad], q[bad] = backward_euler(model, parameters, _take(elastic, idx[bad]),
                                            stress[idx[bad]],
                                            state[idx[bad]], de[bad], tau)
        stress[idx], state[idx] = s, q
    return stress, state


def relax(model, parameters, elastic, stress, state, tau, limit=SUBSTEP_LIMIT):
    r"""Viscoplastic relaxation at frozen total strain over ``tau``.

    Integrates ``sigma' = -D eps_dot_vp(sigma, q)``, ``q' = q_dot(sigma, q)``
    with :func:`subcycle` (explicit midpoint, ``ceil(lambda tau / z)``
    substeps; backward Euler where ``lambda tau > IMPLICIT_ABOVE``).  This is
    the source half of the Strang splitting in the integrator.  Along the
    exact solution the strain energy falls at the dissipation rate,
    ``d/dt (1/2 sigma : D^-1 sigma) = -sigma : eps_dot_vp <= 0``.
    Returns the new ``(stress, state)``.
    """
    lam = stiffness(model, parameters, elastic, stress, state)
    return subcycle(model, parameters, elastic, stress, state, np.zeros_like(stress),
                    tau, substeps(lam, tau, limit), method="midpoint")


def source_work(elastic, stress_old, stress_new, strain_rate, tau):
    r"""Viscoplastic work density removed by a source update [J/m^3].

    The update changes the stress by ``tau D eps_dot - D Delta eps_vp``; with
    the quadratic strain energy, the energy removed by the source part is
    exactly ``sigma_mid : Delta eps_vp`` with ``sigma_mid`` the mean of the old and
    new stress and ``Delta eps_vp = tau eps_dot - D^-1 (sigma_new - sigma_old)``.
    For the plain (one-stage) update this is ``tau sigma_mid : eps_dot_vp``.
    """
    compliance = np.linalg.inv(elastic)
    d_vp = tau * strain_rate - (stress_new - stress_old) @ compliance.T
    return np.einsum("ij,ij->i", 0.5 * (stress_old + stress_new), d_vp)


def backward_euler(model, parameters, elastic, stress, state, elastic_rate, tau,
                   tol=1e-10, max_iter=50):
    r"""Implicit (backward Euler) update of the local ODE over ``tau``.

    Solves ``y = y0 + tau f(y)`` for ``y = (sigma, q)`` by Newton's method with
    a forward-difference Jacobian and step halving, vectorised over
    particles.  First order, L-stable: used only where explicit sub-cycling
    would need more than MAX_SUBSTEPS substeps.
    """
    ns = stress.shape[1]
    y0 = np.concatenate([stress, state], axis=1)
    scale = np.abs(y0).max(axis=1, keepdims=True) + np.abs(elastic).max() * 1e-6
    k = y0.shape[1]

    def residual(y, sel):
        r, qd, _ = relaxation(model, parameters, _take(elastic, sel), y[:, :ns], y[:, ns:])
        return y - y0[sel] - tau * np.concatenate([elastic_rate[sel] - r, qd], axis=1)

    def size(g, sel):
        return np.abs(g / scale[sel]).max(axis=1)

    every = np.arange(y0.shape[0])
    y = y0.copy()
    y[:, :ns] += tau * elastic_rate  # start from the elastic trial state
    g = residual(y, every)
    for _ in range(max_iter):
        sel = np.flatnonzero(size(g, every) > tol)
        if not sel.size:
            break
        ys, gs = y[sel], g[sel]
        jac = np.empty((sel.size, k, k))
        for c in range(k):
            dy = np.zeros_like(ys)
            dy[:, c] = 1e-7 * scale[sel, 0]
            jac[:, :, c] = (residual(ys + dy, sel) - gs) / dy[:, c:c + 1]
        step = -np.linalg.solve(jac, gs[:, :, None])[:, :, 0]
        alpha, pending = 1.0, np.ones(sel.size, dtype=bool)
        for _ in range(12):  # halve the step until the residual decreases
            cand = ys[pending] + alpha * step[pending]
            gc = residual(cand, sel[pending])
            better = size(gc, sel[pending]) < size(gs[pending], sel[pending])
            idx = np.flatnonzero(pending)[better]
            y[sel[idx]], g[sel[idx]] = cand[better], gc[better]
            pending[idx] = False
            if not pending.any():
                break
            alpha *= 0.5
        if pending.all():
            break  # no progress anywhere: accept (converged to round-off)
    return y[:, :ns], y[:, ns:]
