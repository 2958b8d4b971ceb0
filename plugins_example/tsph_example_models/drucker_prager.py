"""Perzyna viscoplasticity with the Drucker-Prager yield surface: a model given
as a pointwise Numba kernel with its derivatives (the fast path)."""
from __future__ import annotations

import numba
import numpy as np
from pydantic import Field, model_validator

from tsph_core.model import KERNEL_SIGNATURE, ElasticParameters, StateVariable


def _pack(parameters) -> np.ndarray:
    """``(gamma, N, alpha, k0, H, k_min)`` for :func:`_kernel`."""
    p = parameters
    return np.array([p.gamma, p.N, p.alpha, p.k0, p.H, p.k_min])


@numba.njit(KERNEL_SIGNATURE, cache=True)
def _kernel(prm, sig, q, ep, qd, jac, want_jac):
    r"""Pointwise Perzyna Drucker-Prager (the formulas of :class:`PerzynaDruckerPrager`).

    ``sig = (xx, yy, zz, xy)`` tension positive, ``q = (ebar_vp,)``.  With
    ``s`` the deviator, ``qv = sqrt(3/2 s:s)``, ``p = -tr(sig)/3``,
    ``k = max(k0 + H ebar, k_min)``, ``F = qv - alpha p - k``,
    ``x = F / k`` and ``phi = gamma x^N`` (``F > 0``):
    ``eps_vp = phi n`` with ``n = dF/dsig = 3/2 s / qv + alpha/3 I`` and
    ``ebar_dot = sqrt(2/3 eps_vp : eps_vp)``.  ``jac`` holds the derivatives
    by the chain rule; its xy column moves xy and yx together.
    """
    gamma, n_exp, alpha, k0, hard, k_min = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    ep[:] = 0.0
    qd[0] = 0.0
    if want_jac:
        jac[:, :] = 0.0
    p = -(sig[0] + sig[1] + sig[2]) / 3.0
    s = (sig[0] + p, sig[1] + p, sig[2] + p, sig[3])
    ss = s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + 2.0 * s[3] * s[3]
    qv = np.sqrt(1.5 * ss)
    k = k0 + hard * q[0]
    dk = hard
    if k < k_min:
        k, dk = k_min, 0.0
    f = qv - alpha * p - k
    if not f > 0.0 or qv == 0.0:
        return False
    x = f / k
    phi = gamma * x**n_exp
    a3 = alpha / 3.0
    n = (1.5 * s[0] / qv + a3, 1.5 * s[1] / qv + a3, 1.5 * s[2] / qv + a3, 1.5 * s[3] / qv)
    for c in range(4):
        ep[c] = phi * n[c]
    ee = ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2] + 2.0 * ep[3] * ep[3]
    ebar = np.sqrt(2.0 / 3.0 * ee)
    qd[0] = ebar
    if not want_jac:
        return True
    dphi_dx = gamma * n_exp * x ** (n_exp - 1.0)
    for b in range(5):  # columns: sig xx, yy, zz, xy (both shear components), ebar
        if b < 4:
            w = 2.0 if b == 3 else 1.0
            dq = 1.5 * w * s[b] / qv
            df = dq + (alpha / 3.0 if b < 3 else 0.0)
            dx = df / k
        else:
            dq = 0.0
            dx = -dk * (k + f) / (k * k)  # F and k both depend on ebar
        dphi = dphi_dx * dx
        for c in range(4):
            dn = 0.0
            if b < 4:
                ds = (1.0 if c == b else 0.0) - (1.0 / 3.0 if (c < 3 and b < 3) else 0.0)
                dn = 1.5 * (ds / qv - s[c] * dq / (qv * qv))
            jac[c, b] = dphi * n[c] + phi * dn
        de = ep[0] * jac[0, b] + ep[1] * jac[1, b] + ep[2] * jac[2, b] + 2.0 * ep[3] * jac[3, b]
        jac[4, b] = 2.0 / 3.0 * de / ebar
    return True


class PerzynaDruckerPrager:
    """Perzyna viscoplastic Drucker-Prager solid with linear softening.

    Sign conventions are the project's: stress tension positive, the mean
    pressure ``p = -tr(sigma)/3`` positive in compression, ``q = sqrt(3 J2)``.

    * yield function ``F = q - alpha p - k``: a cone, stronger under
      compression for ``alpha > 0``;
    * associated Perzyna flow ``eps_dot_vp = gamma <F/k>^N dF/dsigma``,
      ``dF/dsigma = 3/2 s/q + alpha/3 I`` (dilatant: the volumetric rate
      ``tr(eps_dot_vp) = gamma <F/k>^N alpha`` is positive);
    * cohesion ``k = max(k0 + H ebar_vp, k_min)``, softening for ``H < 0``;
    * ``ebar_vp = integral sqrt(2/3 eps_dot_vp : eps_dot_vp) dt``.

    Given only as a pointwise kernel: tsph derives the vectorised ``source``.
    """

    name = "perzyna_drucker_prager"
    version = "0.2"
    protocol = 2
    #: parameters of the contract's probe (tsph_core.contract)
    example = dict(density=2000.0, E=8e7, nu=0.3, gamma=20.0, alpha=0.3, k0=1.5e5,
                   H=-1e6, k_min=3e4)

    class Parameters(ElasticParameters):
        """Perzyna Drucker-Prager parameters (SI units)."""

        gamma: float = Field(gt=0, description="fluidity gamma [1/s]")
        N: float = Field(default=1.0, ge=1, description="Perzyna exponent N [-]")
        alpha: float = Field(ge=0, lt=3, description="pressure sensitivity of the cone [-]")
        k0: float = Field(gt=0, description="initial cohesion, the q of yield at p = 0 [Pa]")
        H: float = Field(default=0.0, description="softening (< 0) or hardening modulus dk/d ebar_vp [Pa]")
        k_min: float = Field(gt=0, description="residual cohesion, the floor of softening [Pa]")

        @model_validator(mode="after")
        def _floor_below_k0(self):
            if self.k_min > self.k0:
                raise ValueError("k_min must not exceed k0")
            return self

    state = (StateVariable("ebar_vp", "1", "accumulated viscoplastic strain", 0.0),)
    has_source = True
    source = None  # derived from the kernel by tsph
    pack = staticmethod(_pack)
    kernel = staticmethod(_kernel)
