"""Linear stability analysis of a simulation's one-step map.

For a linear (elastic) scene the Taylor step is an affine map
``U^{n+1} = A U^n + b(t)``.  :func:`step_matrix` builds ``A`` column by
column with the same code path the run uses, so its spectral radius is a
direct measurement of the scheme as implemented (docs/numerics.md).
"""
from __future__ import annotations

import numpy as np


def step_matrix(sim) -> np.ndarray:
    """Dense one-step matrix over U = (velocity, stress) on the real particles,
    and the displacement as well when the hourglass control is on.

    Unknowns are ordered particle-major: ``U.reshape(n, dim + nstress)``, or
    ``U.reshape(n, 2 dim + nstress)`` with the displacement last (which the
    hourglass control reads; the integrator's step advances it by the
    trapezoidal rule).  Without the control the displacement
    is a pure accumulator with eigenvalue exactly 1, which would only hide
    the damping of the other modes, so it is left out.  The response to zero
    data is subtracted, so inhomogeneous boundary values do not enter.
    Cost: one step per unknown, plus one.
    """
    r = sim.real
    n, dim = r.velocity.shape
    ns = r.stress.shape[1]
    with_u = bool(sim.integrator.numerics.hourglass)
    nc = dim + ns + (dim if with_u else 0)

    def apply(u):
        v, s = u[:, :dim].copy(), u[:, dim:dim + ns].copy()
        d = u[:, dim + ns:].copy() if with_u else np.zeros((n, dim))
        sim.integrator.step(sim.time, sim.dt, v, s, r.state.copy(), d)  # advances d too
        if not with_u:
            return np.concatenate([v, s], axis=1).ravel()
        return np.concatenate([v, s, d], axis=1).ravel()

    base = apply(np.zeros((n, nc)))
    a = np.empty((n * nc, n * nc))
    for k in range(n * nc):
        e = np.zeros(n * nc)
        e[k] = 1.0
        a[:, k] = apply(e.reshape(n, nc)) - base
    return a


def spectral_radius(a: np.ndarray) -> float:
    """max |lambda| over the eigenvalues of ``a``."""
    return float(np.max(np.abs(np.linalg.eigvals(a))))
