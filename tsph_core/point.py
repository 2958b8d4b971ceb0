"""Material-point driver: one particle under a prescribed constant strain rate.

Like MTest or matmodlab, this checks a model in isolation.  Two backends,
as for the particle scheme:

* ``"compiled"`` (the default, for a model with a pointwise kernel): the
  error-controlled ROS3P integration of :mod:`tsph_core.pointwise`, driven
  by the elastic stress rate, with local tolerance :data:`POINT_RTOL` in
  every one of the ``steps`` output intervals;
* ``"reference"``: the NumPy source integration of :mod:`tsph_core.source`
  that the reference particle scheme uses, one explicit-midpoint step per
  step, sub-cycled where the source is stiff.
"""
from __future__ import annotations

import numpy as np
import xarray as xr

from . import pointwise, registry, source
from .model import elastic_matrix, stress_components

#: local error tolerance of the compiled material point (scaled max norm of
#: :func:`tsph_core.pointwise.relax_one`): every path of tests/test_models.py,
#: the steps just after first yield included, is then within 1e-6 of an
#: independent Radau solution (docs/numerics.md)
POINT_RTOL = 1e-8
#: the largest ``lambda h`` of one ROS3P step in the material point, ``lambda``
#: the scaled row-sum norm of the Jacobian (:func:`tsph_core.pointwise.relax_one`).
#: The error estimate of ROS3P misjudges the stiff transient just after
#: yield: without the cap, von Mises simple shear was 2e-5 from Radau even at
#: rtol 1e-10; with it every path is within 1e-7 (docs/numerics.md)
STIFF_LIMIT = 0.1
#: most ROS3P steps in one of the ``steps`` intervals (the tension cut-off
#: path of tests/test_models.py takes up to 6,000 at 1,000 intervals)
MAX_STEPS = 200_000

def material_point(model, parameters, strain_rate, t_end, steps=1000,
                   initial_stress=None, initial_state=None,
                   substep_limit=source.SUBSTEP_LIMIT, rtol=None,
                   backend="compiled", hold=(), hypothesis=None) -> xr.Dataset:
    """Integrate one material point to ``t_end`` in ``steps`` equal steps.

    ``model`` is a model class or its registered name; ``parameters`` a dict
    or the model's ``Parameters``.  ``strain_rate`` is the in-plane
    engineering rate ``(eps_xx, eps_yy, gamma_xy)`` [1/s] (plane stress) or a
    number (1D, uniaxial stress).  ``initial_stress`` has the matching shape
    [Pa]; ``initial_state`` maps state names to values (default: declared).
    ``backend`` is ``"compiled"`` (ROS3P on the model's kernel, local
    tolerance ``rtol``, default :data:`POINT_RTOL`; a model without a kernel
    falls back to the reference) or ``"reference"`` (the NumPy sub-cycling;
    ``substep_limit`` is the largest ``lambda h`` of one source substep,
    the default 1 being what the particle scheme uses, and ``rtol``,
    default :data:`tsph_core.source.POINT_RTOL`, the local tolerance where
    the source is integrated implicitly,
    :func:`tsph_core.source.adaptive_implicit`).

    ``hypothesis`` ``"uniaxial_strain"`` in 1D has eps_yy = eps_zz = 0 and
    the lateral stress ``yy`` (= zz); ``initial_stress`` is then ``(xx, yy)``.
    In 2D it is ``"plane_stress"`` (the default) or
    ``"plane_strain"``: eps_zz = 0 and sigma_zz a stress component, so that
    ``initial_stress`` is ``(xx, yy, xy, zz)`` and the result has
    ``stress_zz``; the strain rate stays the in-plane ``(eps_xx, eps_yy,
    gamma_xy)``.

    ``hold`` names stress components (``"xx"``, ``"yy"``, ``"xy"``) that are
    imposed instead of their strain rate (mixed control): they keep their
    initial value, and their strain follows.  The point then relaxes and is
    driven with the Schur complement of the stiffness over the held
    components (:func:`tsph_core.integrator.held_stiffness`); holding
    ``yy`` and ``xy`` of a plane-stress point gives uniaxial stress.

    Returns a Dataset over ``time`` with ``stress_*`` [Pa], every state
    variable, and ``substeps`` (the number of source substeps, or ROS3P
    steps, per step).
    """
    if backend not in ("compiled", "reference"):
        raise ValueError(f"backend must be 'compiled' or 'reference', not {backend!r}")
    cls = registry.load(model) if isinstance(model, str) else model
    prm = parameters if isinstance(parameters, cls.Parameters) else cls.Parameters(**parameters)
    rate = np.atleast_1d(np.asarray(strain_rate, dtype=float))
    if rate.size not in (1, 3):
        raise ValueError("strain_rate must be a number (1D) or (eps_xx, eps_yy, gamma_xy)")
    dim = 1 if rate.size == 1 else 2
    if hypothesis == "plane_strain":
        if dim != 2:
            raise ValueError("plane strain needs the in-plane strain rate (eps_xx, eps_yy, "
                             "gamma_xy)")
        rate = np.append(rate, 0.0)  # eps_zz = 0
    elif hypothesis == "uniaxial_strain":
        if dim != 1:
            raise ValueError("uniaxial strain needs one strain rate, eps_xx")
        rate = np.append(rate, 0.0)  # eps_yy + eps_zz = 0
    ns = rate.size
    elastic = elastic_matrix(prm.E, prm.nu, dim, hypothesis)
    components = list(stress_components(dim, hypothesis))
    unknown = [c for c in hold if c not in components]
    if unknown:
        raise ValueError(f"no stress component {unknown[0]!r} to impose; components are "
                         f"{components}")
    if len(set(hold)) == ns:
        raise ValueError(f"every stress component {components} is imposed; at least one must "
                         "be driven by its strain rate")
    if hold:  # mixed control: the stiffness with the held components' strain free
        from .integrator import held_stiffness

        elastic = held_stiffness(elastic, np.isin(components, list(hold)))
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
    used = "compiled" if backend == "compiled" and pointwise.has_kernel(cls) else "reference"
    if used == "compiled" and cls.has_source:
        out_s, out_q, sub = _compiled(cls, prm, elastic, rate[0], stress[0], state[0], dt,
                                      steps, POINT_RTOL if rtol is None else rtol)
    else:
        out_s, out_q, sub = _reference(cls, prm, elastic, rate, stress, state, dt, steps,
                                       substep_limit, source.POINT_RTOL if rtol is None else rtol)
    t = np.linspace(0.0, t_end, steps + 1)
    data = {f"stress_{c}": ("time", out_s[:, i], {"units": "Pa", "long_name": f"stress {c}"})
            for i, c in enumerate(components)}
    for j, sv in enumerate(cls.state):
        data[sv.name] = ("time", out_q[:, j], {"units": sv.units, "long_name": sv.long_name})
    data["substeps"] = ("time", sub, {"units": "1", "long_name": "source substeps in the step"})
    return xr.Dataset(data, coords={"time": ("time", t, {"units": "s"})},
                      attrs={"model": cls.name, "parameters": prm.model_dump_json(by_alias=True),
                             "strain_rate": rate[0].tolist(), "held": ",".join(hold),
                             "backend": used,
                             "hypothesis": hypothesis or ("uniaxial_stress" if dim == 1
                                                          else "plane_stress")})


def _compiled(cls, prm, elastic, rate, stress, state, dt, steps, rtol):
    """ROS3P along the path (:func:`tsph_core.pointwise.strain_path`)."""
    ns, nq = stress.size, state.size
    y = np.concatenate([stress, state]).astype(float)
    out = np.empty((steps + 1, ns + nq))
    sub = np.zeros(steps + 1, dtype=np.int64)
    code, k = pointwise.strain_path(cls.kernel, np.ascontiguousarray(cls.pack(prm), dtype=float),
                                    np.ascontiguousarray(elastic), elastic @ rate, y, nq, dt,
                                    rtol, STIFF_LIMIT, MAX_STEPS, out, sub)
    if code != pointwise.OK:
        reason = pointwise.failure(code, MAX_STEPS, "step")
        raise source.SourceIntegrationError(
            [0], f"{reason} (model {cls.name}) at step {k}, t = {k * dt:.6g} s")
    return out[:, :ns], out[:, ns:], sub


def _reference(cls, prm, elastic, rate, stress, state, dt, steps, substep_limit, rtol):
    """The NumPy sub-cycling of :mod:`tsph_core.source`, step by step."""
    ns = stress.shape[1]
    out_s = np.empty((steps + 1, ns))
    out_q = np.empty((steps + 1, state.shape[1]))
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
    return out_s, out_q, sub
