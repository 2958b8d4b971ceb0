"""Helpers for a plugin's own test suite.

One call checks a model against the whole model contract, as scikit-fem
runs one contract test over every element::

    from tsph_core.testing import check_model

    def test_contract():
        check_model(MyModel)            # raises ModelContractError on a problem

and :func:`radau_path` is an independent reference for material-point
tests: ``scipy.integrate.solve_ivp(method="Radau")`` on the model's NumPy
``source``, at a constant strain rate.
"""
from __future__ import annotations

import numpy as np

from .contract import ModelContractError, check_model
from .model import elastic_matrix

__all__ = ["ModelContractError", "check_model", "radau_path"]


def radau_path(model, parameters, strain_rate, t_end, times, initial_stress=None, flow=None,
               rtol=1e-11):
    """Stress and state of a material point at ``times`` [s] under a constant
    engineering ``strain_rate`` [1/s], by Radau on ``flow`` (default: the
    model's ``source``).

    For a reference independent of the model's code, pass
    ``flow(parameters, stress, state) -> (eps_dot_vp, state_rate)`` for one
    particle (1D arrays, engineering strain rate) written from the model's
    equations.
    ``parameters`` is a dict or the model's ``Parameters``.  Returns
    ``(stress (nt, ns) [Pa], state (nt, nq))``.  The kink of the yield
    surface is resolved by the step-size control (``max_step`` is a
    thousandth of ``t_end``)."""
    from scipy.integrate import solve_ivp

    prm = parameters if isinstance(parameters, model.Parameters) else model.Parameters(**parameters)
    rate = np.atleast_1d(np.asarray(strain_rate, dtype=float))
    ns = rate.size
    D = elastic_matrix(prm.E, prm.nu, 1 if ns == 1 else 2)
    q0 = np.array([sv.initial_value(prm) for sv in model.state], dtype=float)
    s0 = np.zeros(ns) if initial_stress is None else np.asarray(initial_stress, dtype=float)
    active = getattr(model, "active", None)

    def rhs(_, y):
        if flow is not None:
            ep, qd = flow(prm, y[:ns], y[ns:])
            return np.concatenate([D @ (rate - np.asarray(ep)), np.asarray(qd, dtype=float)])
        s, q = y[None, :ns], y[None, ns:]
        if active is not None and not active(prm, s, q)[0]:
            return np.concatenate([D @ rate, np.zeros(q.shape[1])])
        ep, qd = model.source(prm, s, q)
        return np.concatenate([D @ (rate - ep[0]), qd[0]])

    y0 = np.concatenate([s0, q0])
    sol = solve_ivp(rhs, (0.0, t_end), y0, method="Radau", rtol=rtol,
                    atol=1e-9 * np.maximum(np.abs(y0), 1.0), t_eval=times, max_step=t_end / 1000)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[:ns].T, sol.y[ns:].T
