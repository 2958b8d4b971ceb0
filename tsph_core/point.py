"""Material-point driver: one particle under a prescribed constant strain rate.

Like MTest or matmodlab, this checks a model in isolation, through the same
local source integration (:mod:`tsph_core.source`) that the Taylor steps use:
each of the ``steps`` steps is one explicit-midpoint step, sub-cycled where
the source is stiff.
"""
from __future__ import annotations

import numpy as np
import xarray as xr

from . import registry, source
from .model import elastic_matrix

STRESS_NAMES = {1: ("xx",), 2: ("xx", "yy", "xy")}


def material_point(model, parameters, strain_rate, t_end, steps=1000,
                   initial_stress=None, initial_state=None,
                   substep_limit=source.SUBSTEP_LIMIT, rtol=source.POINT_RTOL) -> xr.Dataset:
    """Integrate one material point to ``t_end`` in ``steps`` equal steps.

    ``model`` is a model class or its registered name; ``parameters`` a dict
    or the model's ``Parameters``.  ``strain_rate`` is the in-plane
    engineering rate ``(eps_xx, eps_yy, gamma_xy)`` [1/s] (plane stress) or a
    number (1D, uniaxial stress).  ``initial_stress`` has the matching shape
    [Pa]; ``initial_state`` maps state names to values (default: declared).
    ``substep_limit`` is the largest ``lambda h`` of one source substep
    (:mod:`tsph_core.source`): the default 1 is what the particle scheme
    uses; 0.02 resolves the stiff initial layer after yield to ~1e-8.
    ``rtol`` is the local error tolerance where the source is integrated
    implicitly (:func:`tsph_core.source.adaptive_implicit`).

    Returns a Dataset over ``time`` with ``stress_*`` [Pa], every state
    variable, and ``substeps`` (the number of source substeps per step).
    """
    cls = registry.load(model) if isinstance(model, str) else model
    prm = parameters if isinstance(parameters, cls.Parameters) else cls.Parameters(**parameters)
    rate = np.atleast_1d(np.asarray(strain_rate, dtype=float))
    if rate.size not in (1, 3):
        raise ValueError("strain_rate must be a number (1D) or (eps_xx, eps_yy, gamma_xy)")
    dim = 1 if rate.size == 1 else 2
    ns = rate.size
    elastic = elastic_matrix(prm.E, prm.nu, dim)
    stress = np.zeros((1, ns)) if initial_stress is None else \
        np.atleast_1d(np.asarray(initial_stress, dtype=float)).reshape(1, ns)
    names = [sv.name for sv in cls.state]
    state = np.array([[sv.initial_value(prm) for sv in cls.state]]).reshape(1, len(names))
    for k, v in (initial_state or {}).items():
        if k not in names:
            raise ValueError(f"{cls.name} has no state variable {k!r}; it has {names}")
        state[0, names.index(k)] = v
    dt = t_end / steps
    rate = rate.reshape(1, ns)
    out_s = np.empty((steps + 1, ns))
    out_q = np.empty((steps + 1, len(names)))
    sub = np.zeros(steps + 1, dtype=np.int64)
    out_s[0], out_q[0] = stress[0], state[0]
    for k in range(1, steps + 1):
        if cls.has_source:
            tau = dt
            trial = stress + dt * rate @ elastic.T
            if not source.active(cls, prm, stress, state)[0] and source.active(cls, prm, trial, state)[0]:
                # the step crosses the yield surface: go elastically to the
                # crossing (bisection on the elastic path), integrate the rest;
                # this keeps the kink of <F - F0> from costing an order
                lo, hi = 0.0, 1.0
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    on = source.active(cls, prm, stress + mid * dt * rate @ elastic.T, state)[0]
                    lo, hi = (lo, mid) if on else (mid, hi)
                stress = stress + lo * dt * rate @ elastic.T
                tau = (1.0 - lo) * dt
            # substeps from the stiffness at the start and at the end of an
            # elastic trial step
            lam = np.maximum(source.stiffness(cls, prm, elastic, stress, state),
                             source.stiffness(cls, prm, elastic, trial, state))
            m = source.substeps(lam, tau, substep_limit)
            try:
                stress, state = source.subcycle(cls, prm, elastic, stress, state, rate, tau, m,
                                                rtol=rtol)
            except source.SourceIntegrationError as exc:
                raise source.SourceIntegrationError(
                    exc.rows, f"{exc.reason} at step {k}, t = {k * dt:.6g} s") from None
        else:
            m = np.ones(1, dtype=np.int64)
            stress = stress + dt * rate @ elastic.T
        out_s[k], out_q[k], sub[k] = stress[0], state[0], m[0]
    t = np.linspace(0.0, t_end, steps + 1)
    data = {f"stress_{c}": ("time", out_s[:, i], {"units": "Pa", "long_name": f"stress {c}"})
            for i, c in enumerate(STRESS_NAMES[dim])}
    for j, sv in enumerate(cls.state):
        data[sv.name] = ("time", out_q[:, j], {"units": sv.units, "long_name": sv.long_name})
    data["substeps"] = ("time", sub, {"units": "1", "long_name": "source substeps in the step"})
    return xr.Dataset(data, coords={"time": ("time", t, {"units": "s"})},
                      attrs={"model": cls.name, "strain_rate": rate[0].tolist()})
