"""Perzyna viscoplasticity with the von Mises yield function and linear
hardening or softening (Perzyna 1966; seed eqs. 3-5 with F = q)."""
from __future__ import annotations

import numba
import numpy as np
from pydantic import Field

from tsph_core.model import (
    KERNEL_SIGNATURE,
    ElasticParameters,
    StateVariable,
    engineering_rate,
    equivalent_rate,
    invariants,
)


def _pack(parameters) -> np.ndarray:
    """``(gamma, N, sigma_y0, H, sigma_y_min)`` for :func:`_kernel`."""
    p = parameters
    return np.array([p.gamma, p.N, p.sigma_y0, p.H, p.sigma_y_min])


@numba.njit(KERNEL_SIGNATURE, cache=True, _nrt=False)
def _kernel(prm, sig, q, ep, qd, jac, want_jac):
    r"""Pointwise Perzyna von Mises (the formulas of :class:`PerzynaVonMises`).

    ``eps_vp = c s`` with ``c = 3 gamma phi / (2 q)``, ``phi = <(q - F0)/F0>^N``,
    ``ebar_dot = gamma phi``.  Derivatives: ``dq/dsigma_b = 3 w_b s_b / (2 q)``
    (``w = (1, 1, 1, 2)``: the shear column moves xy and yx together),
    ``d s_a/d sigma_b = delta_ab - 1/3`` on the normal components.
    """
    gamma, n_exp, sy0, hard, symin = prm[0], prm[1], prm[2], prm[3], prm[4]
    p = -(sig[0] + sig[1] + sig[2]) / 3.0
    s0, s1, s2, s3 = sig[0] + p, sig[1] + p, sig[2] + p, sig[3]
    qq = np.sqrt(1.5 * (s0 * s0 + s1 * s1 + s2 * s2 + 2.0 * s3 * s3))
    f0 = sy0 + hard * q[0]
    hardening = f0 > symin
    if not hardening:
        f0 = symin
    for c in range(4):
        ep[c] = 0.0
    qd[0] = 0.0
    if want_jac:
        for r in range(jac.shape[0]):
            for c in range(jac.shape[1]):
                jac[r, c] = 0.0
    if not qq > f0:
        return False
    r = (qq - f0) / f0
    linear = n_exp == 1.0
    phi = r if linear else r**n_exp
    c = 1.5 * gamma * phi / qq
    ep[0], ep[1], ep[2], ep[3] = c * s0, c * s1, c * s2, c * s3
    qd[0] = gamma * phi
    if want_jac:
        s = (s0, s1, s2, s3)
        slope = 1.0 if linear else n_exp * r ** (n_exp - 1.0)  # d phi / d r
        dphi_dq = slope / f0
        dc_dq = 1.5 * gamma * (dphi_dq * qq - phi) / (qq * qq)
        dphi_df0 = -slope * qq / (f0 * f0)
        df0 = hard if hardening else 0.0
        for b in range(4):
            dq_b = 1.5 * (2.0 if b == 3 else 1.0) * s[b] / qq
            for a in range(4):
                ds = 0.0
                if a == b:
                    ds = 1.0
                if a < 3 and b < 3:
                    ds -= 1.0 / 3.0
                jac[a, b] = c * ds + s[a] * dc_dq * dq_b
            jac[4, b] = gamma * dphi_dq * dq_b
        for a in range(4):
            jac[a, 4] = 1.5 * gamma * s[a] / qq * dphi_df0 * df0
        jac[4, 4] = gamma * dphi_df0 * df0
    return True


class PerzynaVonMises:
    """Perzyna viscoplastic von Mises solid with linear hardening (H > 0) or softening (H < 0).

    * yield function ``F = q = sqrt(3 J2)``, yield stress
      ``F0 = sigma_y(ebar) = max(sigma_y0 + H ebar_vp, sigma_y_min)``;
    * Perzyna flow (seed eq. 3): ``eps_dot_vp = gamma <(F - F0)/F0>^N dF/dsigma``
      with ``dF/dsigma = 3 s / (2 q)``;
    * ``ebar_vp = integral sqrt(2/3 eps_dot_vp : eps_dot_vp) dt``, out-of-plane
      component included, which for von Mises flow is ``gamma <.>^N``.

    Finite for every finite stress: the flow is zero below yield, and
    ``q >= F0 >= sigma_y_min > 0`` wherever it is not.
    """

    name = "perzyna_von_mises"
    version = "1.0"
    #: parameters of the contract's probe (tsph_core.contract)
    example = dict(density=2000.0, E=2e8, nu=0.3, gamma=5.0, N=1.0, sigma_y0=1e5, H=-2e6,
                   sigma_y_min=2e4)

    class Parameters(ElasticParameters):
        """Perzyna von Mises parameters (SI units)."""

        gamma: float = Field(gt=0, description="fluidity gamma [1/s]")
        N: float = Field(default=1.0, gt=0, description="Perzyna exponent N [-]")
        sigma_y0: float = Field(gt=0, description="initial yield stress in uniaxial stress [Pa]")
        H: float = Field(default=0.0, description="hardening modulus d sigma_y / d ebar_vp; negative softens [Pa]")
        sigma_y_min: float = Field(gt=0, description="residual yield stress, the floor of softening [Pa]")

    state = (StateVariable("ebar_vp", "1", "accumulated equivalent viscoplastic strain", 0.0),)
    has_source = True

    @staticmethod
    def yield_stress(parameters, ebar):
        """sigma_y = max(sigma_y0 + H ebar, sigma_y_min)."""
        p = parameters
        return np.maximum(p.sigma_y0 + p.H * ebar, p.sigma_y_min)

    @staticmethod
    def active(parameters, stress, state):
        """F > F0."""
        _, _, q = invariants(stress)
        return q > PerzynaVonMises.yield_stress(parameters, state[:, 0])

    @staticmethod
    def source(parameters, stress, state):
        p = parameters
        _, s, q = invariants(stress)
        f0 = PerzynaVonMises.yield_stress(p, state[:, 0])
        phi = np.maximum((q - f0) / f0, 0.0) ** p.N
        # dF/dsigma = 3 s / (2 q); where phi > 0, q > f0 > 0
        scale = np.where(phi > 0.0, 1.5 * p.gamma * phi / np.maximum(q, f0), 0.0)
        rate4 = scale[:, None] * s
        return engineering_rate(rate4, stress.shape[1]), equivalent_rate(rate4)[:, None]

    pack = staticmethod(_pack)
    kernel = staticmethod(_kernel)

