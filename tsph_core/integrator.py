"""The two-step Taylor update of U = (velocity, stress) (seed eqs. 10-13).

With the flux-divergence form of seed eq. (8),
``dU/dt = A(grad U) + S(U)``, where ``A`` gives
``(div sigma / rho, D : sym grad v)`` and ``S = (0, -D : eps_dot_vp)``:

Step 1, real particles at t^n -> virtual particles at t^{n+1/2}
(seed eqs. 10, 12)::

    U_v^{n+1/2} = N_rv U_r^n + dt/2 [A(G_rv U_r^n) + S(N_rv U_r^n)]

Step 2, virtual particles at t^{n+1/2} -> real particles at t^{n+1}
(seed eqs. 11, 13)::

    U_r^{n+1} = U_r^n + dt [A(G_vr U_v^{n+1/2}) + S(U_v^{n+1/2})]

followed by the stabilising filter (:func:`fourth_order_filter`) and the
strong imposition of the boundary values at t^{n+1}.  See docs/numerics.md
for why the filter is there and what it costs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .boundary import BoundaryConditions
from .scene import Scene


def strain_rate(grad_v: np.ndarray) -> np.ndarray:
    """Engineering strain rate from the velocity gradient ``grad_v[i, c, d] = dv_c/dx_d``.

    1D: ``eps_dot = dv/dx``; 2D: ``(dvx/dx, dvy/dy, dvx/dy + dvy/dx)``.
    """
    if grad_v.shape[1] == 1:
        return grad_v[:, 0, :1].copy()
    return np.column_stack(
        [grad_v[:, 0, 0], grad_v[:, 1, 1], grad_v[:, 0, 1] + grad_v[:, 1, 0]]
    )


def stress_divergence(grad_s: np.ndarray) -> np.ndarray:
    """div sigma from ``grad_s[i, k, d] = d sigma_k / dx_d``, sigma = (xx, yy, xy).

    1D: ``d sigma/dx``; 2D: ``(dsxx/dx + dsxy/dy, dsxy/dx + dsyy/dy)``.
    """
    if grad_s.shape[1] == 1:
        return grad_s[:, 0, :1].copy()
    return np.column_stack(
        [grad_s[:, 0, 0] + grad_s[:, 2, 1], grad_s[:, 2, 0] + grad_s[:, 1, 1]]
    )


@dataclass
class Numerics:
    """Stabilisation settings (see docs/numerics.md)."""

    filter_strength: float = 0.3
    boundary_closure: bool = True


class TaylorIntegrator:
    """Advances (velocity, stress, state) on the real particles by one step.

    ``source`` is ``None`` for a model without a source term; otherwise a
    callable ``source(stress, state) -> (eps_dot_vp, state_rate)``.
    """

    def __init__(
        self,
        scene: Scene,
        elastic: np.ndarray,
        density: float,
        boundary: BoundaryConditions,
        source=None,
        numerics: Numerics | None = None,
    ):
        self.scene = scene
        self.elastic = elastic
        self.density = density
        self.boundary = boundary
        self.source = source
        self.numerics = numerics or Numerics()
        self.dim = scene.dim
        #: viscoplastic work dissipated in the last step and the fraction of
        #: particles above yield in it (zero for a model without a source)
        self.dissipated = 0.0
        self.active_fraction = 0.0

    def step(self, t, dt, velocity, stress, state):
        """Advance in place from t to t + dt."""
        sc, dim = self.scene, self.dim
        u = np.concatenate([velocity, stress], axis=1)
        # step 1: real (t^n) -> virtual (t^{n+1/2}); seed eqs. 10, 12
        u_v = sc.rv.interpolate(u)
        g = sc.rv.gradient(u)
        v_half = u_v[:, :dim] + (0.5 * dt / self.density) * stress_divergence(g[:, dim:])
        rate = strain_rate(g[:, :dim])
        state_half = None
        if self.source is not None:
            s_int = u_v[:, dim:]
            state_v = sc.rv.interpolate(state) if state.shape[1] else state
            ep, srate = self.source(s_int, state_v)
            rate = rate - ep
            state_half = state_v + 0.5 * dt * srate
        s_half = u_v[:, dim:] + 0.5 * dt * rate @ self.elastic.T
        # step 2: virtual (t^{n+1/2}) -> real (t^{n+1}); seed eqs. 11, 13
        u_half = np.concatenate([v_half, s_half], axis=1)
        g = sc.vr.gradient(u_half)
        if self.numerics.boundary_closure:
            self.boundary.closed_gradient(t + 0.5 * dt, u_half, g)
        rate = strain_rate(g[:, :dim])
        if self.source is not None:
            ep, srate = self.source(s_half, state_half)
            rate = rate - sc.vr.interpolate(ep)
            if state.shape[1]:
                state += dt * sc.vr.interpolate(srate)
        velocity += (dt / self.density) * stress_divergence(g[:, dim:])
        stress += dt * rate @ self.elastic.T
        if self.numerics.filter_strength:
            u = np.concatenate([velocity, stress], axis=1)
            u -= fourth_order_filter(sc, u, self.numerics.filter_strength)
            velocity[:] = u[:, :dim]
            stress[:] = u[:, dim:]
        self.boundary.impose(t + dt, velocity, stress)


def fourth_order_filter(scene: Scene, u: np.ndarray, strength: float) -> np.ndarray:
    r"""Correction of the fourth-order filter: returns ``eps (P d - d)``, ``d = P u - u``.

    ``P = N_vr N_rv`` is the round trip real -> virtual -> real.  ``I - P``
    annihilates linear fields (both interpolations are linear-exact), so the
    correction ``eps (I - P)^2 u`` vanishes for quadratic-free data in the
    interior and acts like ``h^4 d^4/dx^4``: a fourth-order dissipation that
    leaves second-order accuracy intact.  The checkerboard, invisible to
    ``N_rv`` in the interior, is an eigenvector of ``I - P`` with eigenvalue 1
    and is damped by the factor ``1 - eps`` per step.
    """
    def roundtrip(f):
        return scene.vr.interpolate(scene.rv.interpolate(f))

    d = roundtrip(u) - u
    return strength * (roundtrip(d) - d)
