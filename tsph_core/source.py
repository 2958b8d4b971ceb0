r"""Integration of the viscoplastic source over a step: the model -> integrator arrow.

A model supplies rates only (:mod:`tsph_core.model`).  Over one Taylor
(sub)step of length ``tau`` the stress and state at a particle obey the
local ODE, with the total strain rate ``eps_dot`` frozen:

    sigma' = D (eps_dot - eps_dot_vp(sigma, q)),     q' = qdot(sigma, q).

The Perzyna source is stiff: an explicit update is stable only for
``tau < 2 / lambda``, where ``lambda`` is the largest relaxation rate of
``sigma' = -D eps_dot_vp`` (about ``gamma n:D:n / F0`` for N = 1; seed
parameters give ``2/lambda ~ 2e-5 s`` against a wave step of ``6e-5 s``).

:func:`stiffness` estimates ``lambda`` per particle as the spectral radius
of a forward-difference Jacobian of the local right-hand side.
:func:`subcycle` then integrates the ODE with ``m = ceil(lambda tau / z)``
equal substeps of an explicit Runge-Kutta method: forward Euler (order 1,
used for the half-step predictor of step 1) or the explicit midpoint rule
(order 2, used for step 2 and the material-point driver), keeping
``lambda h <= z`` (``[numerics] source_substep_limit``, default 1) inside
the stability regions of both (2 for each).  The estimate at the start of a
step cannot see a stiffness that rises within it (a state entering the
Cam-Clay tension cut-off at ``p_min_ratio`` 1e-3 is about 1e3 times
stiffer than one beside it), so every explicit substep is checked after
the fact and a particle that left the stability interval is integrated
again.  Where ``lambda tau`` exceeds
IMPLICIT_ABOVE, or the check fails, the particle is integrated by
:func:`adaptive_implicit`: backward Euler with step doubling and local
error control, which never accepts a Newton iteration that did not converge.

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
#: (:func:`adaptive_implicit`, L-stable): extreme stiffness, e.g. Cam-Clay
#: states pushed into tension, would otherwise cost thousands of substeps
IMPLICIT_ABOVE = 64.0
#: largest lambda * h accepted after the fact in an explicit substep: the
#: real-axis stability bound of forward Euler and of the explicit midpoint rule
EXPLICIT_STABLE = 2.0
#: local error tolerance of :func:`adaptive_implicit` in the particle scheme
#: (scaled max norm): far below the splitting error of the source coupling
#: (4e-5 of the stress at the wave step, docs/numerics.md) only at a cost of
#: 5x the run time (soil_half: 1e-4 took 209 s, 1e-3 40 s)
IMPLICIT_RTOL = 1e-3
#: the same for the material-point driver, which is a reference tool
POINT_RTOL = 1e-6
#: most substeps :func:`adaptive_implicit` may take over one interval
MAX_IMPLICIT_SUBSTEPS = 2000


class SourceIntegrationError(RuntimeError):
    """The local ODE of some particles could not be integrated over the step.

    ``rows`` indexes the particles in the arrays the raising function was
    given; each caller maps it to its own indexing on the way up, so that
    :class:`tsph_core.simulation.Simulation` can name the particle."""

    def __init__(self, rows, reason):
        self.rows = np.asarray(rows, dtype=int)
        self.reason = reason
        super().__init__(f"viscoplastic source: {self.rows.size} particle(s) {reason}")

    def remap(self, index):
        """The same failure, with ``rows`` taken through ``index`` (``index[rows]``);
        the exception behind it (a plugin's own, say) stays its ``__cause__``."""
        new = SourceIntegrationError(np.asarray(index)[self.rows], self.reason)
        new.__cause__ = self.__cause__
        return new


def relaxation(model, parameters, elastic, stress, state):
    """``(D eps_dot_vp, state_rate, eps_dot_vp)`` for the given particles.

    Here and below ``elastic`` is one stiffness matrix D for all particles,
    or one per particle, shape ``(n, ns, ns)``."""
    ep, qdot = _checked_source(model, parameters, stress, state)
    return _apply(elastic, ep), qdot, ep


def _checked_source(model, parameters, stress, state):
    """``model.source``, with what it returns checked: an exception, a wrong
    shape or a non-finite value is a :class:`SourceIntegrationError` naming
    the model and the first particle concerned (exit status 3 in a run),
    never a traceback or a silently broadcast result."""
    name = getattr(model, "name", model)
    try:
        ep, qdot = model.source(parameters, stress, state)
    except Exception as exc:
        raise SourceIntegrationError(
            [_first_raising(model, parameters, stress, state)],
            f"made the model's source raise {type(exc).__name__}: {exc} (model {name})") from exc
    ep, qdot = np.asarray(ep, dtype=float), np.asarray(qdot, dtype=float)
    if ep.shape != stress.shape or qdot.shape != state.shape:
        raise SourceIntegrationError(
            [0], f"got rates of shapes {ep.shape} and {qdot.shape} from the model's source, "
                 f"expected {stress.shape} and {state.shape} (model {name})")
    bad = np.flatnonzero(~(np.isfinite(ep).all(axis=1) & np.isfinite(qdot).all(axis=1)))
    if bad.size:
        raise SourceIntegrationError(bad, f"gave a non-finite rate (model {name})")
    return ep, qdot


def _first_raising(model, parameters, stress, state) -> int:
    """The first particle on which ``model.source`` raises alone (0 if none)."""
    for i in range(stress.shape[0]):
        try:
            model.source(parameters, stress[i:i + 1], state[i:i + 1])
        except Exception:
            return i
    return 0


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
    try:
        out = np.asarray(check(parameters, stress, state), dtype=bool)
    except Exception as exc:
        raise SourceIntegrationError(
            [0], f"made the model's active raise {type(exc).__name__}: {exc} "
                 f"(model {getattr(model, 'name', model)})") from None
    if out.shape != (stress.shape[0],):
        raise SourceIntegrationError(
            [0], f"got a yield check of shape {out.shape} from the model's active, expected "
                 f"{(stress.shape[0],)} (model {getattr(model, 'name', model)})")
    return out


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
    particle implicitly (:func:`adaptive_implicit`)."""
    m = np.maximum(np.ceil(lam * tau / limit), 1)
    return np.where(lam * tau > IMPLICIT_ABOVE, 0, m).astype(np.int64)


def subcycle(model, parameters, elastic, stress, state, strain_rate, tau, m, method="midpoint",
             rtol=IMPLICIT_RTOL):
    """Integrate the local ODE over ``tau``, explicitly where ``m[i] > 0``.

    All explicit particles take the same number of substeps, the largest
    ``m``: one vectorised source call per stage costs about the same for
    one particle as for many, and the particles that need fewer substeps
    gain accuracy.  Particles with ``m[i] == 0`` use :func:`adaptive_implicit`.

    Every explicit substep is checked after the fact: the stiffness seen
    between its stages and its end, ``|f(y_b) - f(y_a)| / |y_b - y_a|``
    (scaled), must keep ``lambda h`` inside the method's stability interval
    (``<= 2``), and the result must be finite.  The stiffness can rise far
    within a step (a state entering the Cam-Clay tension cut-off at
    ``p_min_ratio`` 1e-3 is about 1e3 times stiffer than one beside it),
    which no estimate at the start of the step sees.  A particle that fails is integrated again from its
    initial state by :func:`adaptive_implicit`.
    ``rtol`` is the local error tolerance of the implicit path.
    Returns the new ``(stress, state)``; the caller forms the viscoplastic
    work of the whole update with :func:`source_work`.
    """
    stress0, state0 = stress, state
    stress = stress.copy()
    state = state.copy()
    elastic_rate = _apply(elastic, strain_rate)
    redo = np.flatnonzero(m == 0)
    idx = np.flatnonzero(m > 0)
    if idx.size:
        count = int(m[idx].max())
        s, q, de, d_idx = stress[idx], state[idx], elastic_rate[idx], _take(elastic, idx)
        ns = s.shape[1]
        scale = _scales(s, q, de, tau, elastic)
        h = tau / count
        bad = np.zeros(idx.size, dtype=bool)

        def rhs(y):
            r, qd, _ = relaxation(model, parameters, d_idx, y[:, :ns], y[:, ns:])
            return np.concatenate([de - r, qd], axis=1)

        def rate_of_change(fa, fb, ya, yb):
            # |f(y_b) - f(y_a)| / |y_b - y_a| in the scaled max norm [1/s]
            dy = np.abs((yb - ya) / scale).max(axis=1)
            df = np.abs((fb - fa) / scale).max(axis=1)
            return np.where(dy > 0.0, df / np.where(dy > 0.0, dy, 1.0), 0.0)

        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            y = np.concatenate([s, q], axis=1)
            f0 = rhs(y)
            for _ in range(count):
                if method == "euler":
                    y1 = y + h * f0
                    f1 = rhs(y1)
                    lam = rate_of_change(f0, f1, y, y1)
                else:  # explicit midpoint
                    ym = y + 0.5 * h * f0
                    fm = rhs(ym)
                    y1 = y + h * fm
                    f1 = rhs(y1)
                    lam = np.maximum(rate_of_change(f0, fm, y, ym),
                                     rate_of_change(fm, f1, ym, y1))
                bad |= ~(lam * h <= EXPLICIT_STABLE) | ~np.isfinite(y1).all(axis=1)
                y, f0 = y1, f1
        stress[idx], state[idx] = y[:, :ns], y[:, ns:]
        redo = np.concatenate([redo, idx[bad]])
    if redo.size:
        try:
            stress[redo], state[redo] = adaptive_implicit(
                model, parameters, _take(elastic, redo), stress0[redo], state0[redo],
                elastic_rate[redo], tau, rtol)
        except SourceIntegrationError as exc:
            raise exc.remap(redo) from exc.__cause__
    return stress, state


def relax(model, parameters, elastic, stress, state, tau, limit=SUBSTEP_LIMIT):
    r"""Viscoplastic relaxation at frozen total strain over ``tau``.

    Integrates ``sigma' = -D eps_dot_vp(sigma, q)``, ``q' = q_dot(sigma, q)``
    with :func:`subcycle` (explicit midpoint, ``ceil(lambda tau / z)``
    substeps; :func:`adaptive_implicit` where ``lambda tau > IMPLICIT_ABOVE``
    or where a substep fails its after-the-fact stability check).  This is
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


def _scales(stress, state, elastic_rate, tau, elastic):
    """Per-particle, per-component size of ``y = (sigma, q)`` for error norms:
    the largest stress component plus the elastic increment over ``tau`` (with
    a floor of 1e-9 of the stiffness) for every stress component, and
    ``|q_c|`` plus 1e-3 (in the state's own units: 1e-3 Pa for ``pc``, a strain of
    1e-3 for ``ebar_vp``) for each state variable."""
    floor = 1e-9 * np.abs(elastic).max()
    s = np.abs(stress).max(axis=1) + tau * np.abs(elastic_rate).max(axis=1) + floor
    return np.concatenate(
        [np.repeat(s[:, None], stress.shape[1], axis=1), np.abs(state) + 1e-3], axis=1)


def adaptive_implicit(model, parameters, elastic, stress, state, elastic_rate, tau,
                      rtol=IMPLICIT_RTOL):
    r"""Error-controlled, L-stable integration of the local ODE over ``tau``.

    ``y' = F(y)`` with ``y = (sigma, q)`` and ``F = (D eps_dot - D eps_dot_vp, q_dot)``.
    Each substep of length ``h`` takes one backward Euler step, ``y_F``, and
    two of ``h/2``, ``y_H``; ``y_H`` is kept (first order, L-stable).  Its
    local error is estimated by ``(I - h/2 J)^-1 (y_H - y_F)``, with ``J`` the
    Jacobian of the last Newton solve: the raw difference decays only like
    ``1/(lambda h)`` in the stiff, damped components, and would force steps
    far shorter than the accuracy needs, while the filtered one decays like
    ``1/(lambda h)^2`` there and is unchanged in the slow components (the
    filtering of Shampine, used in Radau5; Hairer & Wanner, *Solving ODEs
    II*, sec. IV.8).  A substep is accepted when the estimate is below
    ``rtol`` in the scaled max norm (:func:`_scales`); the next ``h`` follows
    from it.  A substep whose Newton iterations do not converge is rejected
    and its step divided by 4, never accepted.

    One backward Euler step over the whole interval is not enough: entering
    the Cam-Clay tension cut-off the flow direction turns by almost 90
    degrees within microseconds, and one step lands on another point of the
    yield surface than the true trajectory (the tension path of
    tests/test_models.py ended 81 % off in stress with 5,000 steps; now
    within 1e-6 of Radau).
    Returns the new ``(stress, state)``.
    """
    n, ns = stress.shape
    y = np.concatenate([stress, state], axis=1)
    scale = _scales(stress, state, elastic_rate, tau, elastic)
    # Newton's iterations stop three orders below the local error tolerance
    newton = 1e-3 * rtol
    t = np.zeros(n)
    h = np.full(n, float(tau))
    todo = np.arange(n)
    for _ in range(MAX_IMPLICIT_SUBSTEPS):
        if not todo.size:
            break
        hs = np.minimum(h[todo], tau - t[todo])
        d, y0, g, sc = _take(elastic, todo), y[todo], elastic_rate[todo], scale[todo]
        y_full, ok, _ = _implicit_euler(model, parameters, d, y0, g, hs, sc, ns, newton)
        y_half, ok1, _ = _implicit_euler(model, parameters, d, y0, g, 0.5 * hs, sc, ns, newton)
        y_half, ok2, jac = _implicit_euler(model, parameters, d, y_half, g, 0.5 * hs, sc, ns,
                                            newton)
        ok &= ok1 & ok2
        with np.errstate(invalid="ignore", over="ignore"):
            diff = np.nan_to_num((y_half - y_full) / sc, nan=np.inf)
            try:
                diff = np.linalg.solve(jac, diff[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                pass
            err = np.abs(diff).max(axis=1) / rtol
        accept = ok & (err <= 1.0)
        y_new = y_half
        done = todo[accept]
        y[done] = y_new[accept]
        t[done] += hs[accept]
        # step-size control for an error ~ h^2 (that of y_H)
        with np.errstate(divide="ignore", invalid="ignore"):
            factor = np.where(ok, 0.9 / np.sqrt(np.maximum(err, 1e-12)), 0.25)
        h[todo] = hs * np.clip(factor, 0.2, 4.0)
        finished = t[todo] >= tau * (1.0 - 1e-12)
        todo = todo[~finished]
    else:
        raise SourceIntegrationError(
            todo, f"not integrated in {MAX_IMPLICIT_SUBSTEPS} implicit substeps")
    return y[:, :ns], y[:, ns:]


def _implicit_euler(model, parameters, elastic, y0, elastic_rate, h, scale, ns,
                    tol=1e-10, max_iter=30):
    r"""Backward Euler ``y = y0 + h F(y)`` per particle (``h`` an array), by Newton's
    method with a forward-difference Jacobian and step halving, from the
    elastic trial state, until the scaled update is below ``tol``
    (:func:`adaptive_implicit` passes ``1e-3 rtol``).  The Jacobian of a particle is kept from one
    iteration to the next while its residual falls at least tenfold per
    iteration, and rebuilt otherwise (a simplified Newton method: the same
    converged solution, to ``tol``, for about a third of the source
    evaluations).  Returns ``(y, converged, jacobian)``; ``converged`` is
    False where the scaled Newton update did not fall below ``tol``."""
    k = y0.shape[1]

    def residual(y, sel):
        r, qd, _ = relaxation(model, parameters, _take(elastic, sel), y[:, :ns], y[:, ns:])
        f = np.concatenate([elastic_rate[sel] - r, qd], axis=1)
        return (y - y0[sel] - h[sel, None] * f) / scale[sel]

    every = np.arange(y0.shape[0])
    y = y0.copy()
    y[:, :ns] += h[:, None] * elastic_rate
    converged = np.zeros(y0.shape[0], dtype=bool)
    last_jac = np.broadcast_to(np.eye(k), (y0.shape[0], k, k)).copy()
    fresh = np.zeros(y0.shape[0], dtype=bool)  # last_jac is usable
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        g = residual(y, every)
        for _ in range(max_iter):
            sel = np.flatnonzero(~converged)
            if not sel.size:
                break
            ys, gs = y[sel], g[sel]
            build = np.flatnonzero(~fresh[sel])
            if build.size:
                jb = np.empty((build.size, k, k))
                for c in range(k):
                    dy = np.zeros_like(ys[build])
                    dy[:, c] = 1e-7 * scale[sel[build], c]
                    jb[:, :, c] = (residual(ys[build] + dy, sel[build]) - gs[build]) / 1e-7
                ok_b = np.isfinite(jb).all(axis=(1, 2))
                last_jac[sel[build[ok_b]]] = jb[ok_b]
                fresh[sel[build]] = ok_b
            jac = last_jac[sel]
            built_now = np.zeros(sel.size, dtype=bool)
            built_now[build] = True
            good = fresh[sel] & np.isfinite(gs).all(axis=1)
            step = np.zeros_like(ys)
            if good.any():
                try:
                    step[good] = -np.linalg.solve(jac[good], gs[good][:, :, None])[:, :, 0]
                except np.linalg.LinAlgError:
                    good[:] = False
            size0 = np.abs(gs).max(axis=1)
            alpha = np.ones(sel.size)
            pending = good.copy()
            for _ in range(10):  # halve the Newton step until the residual decreases
                if not pending.any():
                    break
                p = np.flatnonzero(pending)
                cand = ys[p] + alpha[p, None] * step[p] * scale[sel[p]]
                gc = residual(cand, sel[p])
                better = np.abs(gc).max(axis=1) < size0[p]
                better |= np.abs(alpha[p, None] * step[p]).max(axis=1) < tol
                q = p[better]
                y[sel[q]], g[sel[q]] = cand[better], gc[better]
                pending[q] = False
                alpha[p[~better]] *= 0.5
            moved = np.abs(alpha[:, None] * step).max(axis=1)
            # keep a Jacobian only while it gives a full step that cuts the
            # residual tenfold
            fresh[sel] &= ~pending & (alpha == 1.0) & (np.abs(g[sel]).max(axis=1) <= 0.1 * size0)
            converged[sel] = good & ~pending & ((moved < tol) | (np.abs(g[sel]).max(axis=1) < 1e-3 * tol))
            # a particle is stuck when even a Jacobian built at its current
            # state gives no descent; one with a kept Jacobian tries again
            stuck = (~good | pending) & built_now
            if stuck.all():
                break
    return y, converged & np.isfinite(y).all(axis=1), last_jac
