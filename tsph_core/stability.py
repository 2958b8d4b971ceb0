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
    with the displacement when the hourglass control is on, and the
    displacement and the strain when the hourglass-strain control is.

    Unknowns are ordered particle-major: ``U.reshape(n, nc)``, the
    displacement (which the controls read; the integrator's step advances
    it by the trapezoidal rule) and then the strain after the stress.
    Without a control they are pure accumulators with eigenvalue exactly 1,
    which would only hide the damping of the other modes, so they are left
    out.  With one, a free body's rigid translations make Jordan blocks at
    1, which round-off splits into eigenvalues 1 + O(1e-7).  The response
    to zero data is subtracted, so inhomogeneous boundary values do not
    enter.  Cost: one step per unknown, plus one.
    """
    r = sim.real
    n, dim = r.velocity.shape
    ns = r.stress.shape[1]
    options = sim.integrator.numerics
    with_eps = bool(options.hourglass_strain)
    with_u = with_eps or bool(options.hourglass)
    nc = dim + ns + (dim if with_u else 0) + (ns if with_eps else 0)

    def apply(u):
        v, s = u[:, :dim].copy(), u[:, dim:dim + ns].copy()
        d = u[:, dim + ns:2 * dim + ns].copy() if with_u else np.zeros((n, dim))
        eps = u[:, 2 * dim + ns:].copy() if with_eps else None
        # advances d and eps too
        sim.integrator.step(sim.time, sim.dt, v, s, r.state.copy(), d, None, eps)
        parts = [v, s] + ([d] if with_u else []) + ([eps] if with_eps else [])
        return np.concatenate(parts, axis=1).ravel()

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
