"""Perzyna viscoplasticity with the modified Cam-Clay yield surface
(seed eqs. 3-7; Roscoe & Burland 1968 for the surface)."""
from __future__ import annotations

import numba
import numpy as np
from pydantic import ConfigDict, Field, model_validator

from tsph_core.model import (
    KERNEL_SIGNATURE,
    ElasticParameters,
    StateVariable,
    engineering_rate,
    equivalent_rate,
    invariants,
)


def _pack(parameters) -> np.ndarray:
    """``(gamma, N, pc0, (1 + e0)/(lambda - kappa), M, p_min_ratio)`` for :func:`_kernel`."""
    p = parameters
    return np.array([p.gamma, p.N, p.pc0, (1.0 + p.e0) / (p.lambda_ - p.kappa), p.M,
                     p.p_min_ratio])


@numba.njit(KERNEL_SIGNATURE, cache=True, _nrt=False)
def _kernel(prm, sig, q, ep, qd, jac, want_jac):
    r"""Pointwise Perzyna modified Cam-Clay (the formulas of :class:`PerzynaCamClay`).

    With ``p_eff = max(p, p_min_ratio pc)``, ``r = q^2/(M^2 p_eff^2)``,
    ``F = p_eff (1 + r)``, ``phi = gamma <F/pc - 1>^N``:
    ``eps_vp = phi (3 s/(M^2 p_eff) - (1 - r)/3 I)``,
    ``pc_dot = pc K phi (1 - r)`` with ``K = (1 + e0)/(lambda - kappa)``; in
    the cut-off (``p < p_min_ratio pc``) F does not depend on p, so the flow
    is ``phi 3 s/(M^2 p_eff)`` alone and ``pc_dot = 0``; and
    ``ebar_dot = sqrt(2/3 eps_vp : eps_vp)``.  The derivatives follow by the
    chain rule through ``p_eff``, ``r``, ``F`` and ``phi`` (on the cut-off
    branch ``p_eff`` depends on ``pc``, not on ``sigma``); the shear column
    moves xy and yx together (``dq/dsigma_xy = 3 s_xy / q``).
    """
    gamma, n_exp, pc0, kh, mm, pmr = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    m2 = mm * mm
    pc = q[0]
    floor = 1e-12 * pc0
    dpc = 1.0
    if not pc > floor:
        pc, dpc = floor, 0.0
    p = -(sig[0] + sig[1] + sig[2]) / 3.0
    s = (sig[0] + p, sig[1] + p, sig[2] + p, sig[3])
    ss = s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + 2.0 * s[3] * s[3]
    cut = p < pmr * pc
    peff = pmr * pc if cut else p
    ratio = 1.5 * ss / (m2 * peff * peff)
    f = peff * (1.0 + ratio)
    for c in range(4):
        ep[c] = 0.0
    qd[0] = 0.0
    qd[1] = 0.0
    if want_jac:
        for r in range(jac.shape[0]):
            for c in range(jac.shape[1]):
                jac[r, c] = 0.0
    if not f > pc:
        return False
    x = f / pc - 1.0
    linear = n_exp == 1.0
    phi = gamma * (x if linear else x**n_exp)
    a = 3.0 * phi / (m2 * peff)
    # the cut-off's F does not depend on p: its flow is deviatoric
    iso = 0.0 if cut else phi * (1.0 - ratio) / 3.0
    for c in range(4):
        ep[c] = a * s[c] - (iso if c < 3 else 0.0)
    ee = ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2] + 2.0 * ep[3] * ep[3]
    ebar = np.sqrt(2.0 / 3.0 * ee)
    # times the state's own pc, not the floored one, so that pc stays positive
    qd[0] = 3.0 * kh * q[0] * iso
    qd[1] = ebar
    if not want_jac:
        return True
    dphi_dx = gamma if linear else gamma * n_exp * x ** (n_exp - 1.0)
    # columns 0-3: sigma; 4: pc; 5: ebar_vp (nothing depends on it)
    for b in range(5):
        if b < 4:
            dpeff = 0.0 if (cut or b == 3) else -1.0 / 3.0
            dratio = 3.0 * (2.0 if b == 3 else 1.0) * s[b] / (m2 * peff * peff)
            dpcb = 0.0
        else:
            dpeff = pmr * dpc if cut else 0.0
            dratio = 0.0
            dpcb = dpc
        dratio -= 2.0 * ratio * dpeff / peff
        df = dpeff * (1.0 + ratio) + peff * dratio
        dphi = dphi_dx * (df / pc - f * dpcb / (pc * pc))
        da = 3.0 * dphi / (m2 * peff) - a * dpeff / peff
        diso = 0.0 if cut else (dphi * (1.0 - ratio) - phi * dratio) / 3.0
        for c in range(4):
            ds = 0.0
            if b < 4:
                if c == b:
                    ds = 1.0
                if c < 3 and b < 3:
                    ds -= 1.0 / 3.0
            jac[c, b] = da * s[c] + a * ds - (diso if c < 3 else 0.0)
        jac[4, b] = 3.0 * kh * ((1.0 if b == 4 else 0.0) * iso + q[0] * diso)
        if ebar > 0.0:
            de = ep[0] * jac[0, b] + ep[1] * jac[1, b] + ep[2] * jac[2, b] + 2.0 * ep[3] * jac[3, b]
            jac[5, b] = 2.0 / 3.0 * de / ebar
    return True


class PerzynaCamClay:
    """Perzyna viscoplastic modified Cam-Clay soil (the seed's material).

    With ``p = -tr(sigma)/3`` (compression positive) and ``q = sqrt(3 J2)``:

    * yield function (seed eq. 6) ``F = p + q^2 / (M^2 p)``, ``F0 = pc``,
      i.e. the ellipse ``q^2 = M^2 p (pc - p)``;
    * Perzyna flow (seed eq. 3) ``eps_dot_vp = gamma <(F - F0)/F0>^N dF/dsigma``,
      ``dF/dsigma = -(1/3)(1 - q^2/(M^2 p^2)) I + 3 s / (M^2 p)``;
    * hardening (seed eq. 7) ``pc_dot = pc (1 + e0)/(lambda - kappa) eps_dot_v_vp``,
      ``eps_dot_v_vp = -tr(eps_dot_vp) = gamma <.>^N (1 - q^2/(M^2 p^2))``
      (compression positive): it hardens on the wet side ``q < M p`` and
      softens on the dry side ``q > M p``;
    * ``ebar_vp = integral sqrt(2/3 eps_dot_vp : eps_dot_vp) dt``.

    **Tension and p -> 0** (a modelling choice, a tension cut-off): F is
    evaluated at ``p_eff = max(p, p_min_ratio * pc)``.  For ``p < p_eff`` the
    surface continues as the cylinder ``q = q_t = M sqrt(p_eff (pc - p_eff))``
    (0.17 pc for the default ratio 0.02 and the seed's M = 1.2, whose
    uniaxial compressive strength is 0.41 pc): tensile states below it are
    elastic, those above it flow
    back towards it.  There F depends on q alone, so its flow
    ``dF/dsigma = 3 s/(M^2 p_eff)`` is deviatoric (associated: the
    dissipation ``2 phi q^2/(M^2 p_eff)`` is positive) and, with no
    volumetric plastic strain, ``pc`` does not change.  Why a cut-off: the
    modified Cam-Clay ellipse has no strength at ``p = 0`` and its gradient
    carries ``1/p``, so without a floor the source is unbounded as a state
    unloads through ``p = 0``, which happens at free sides, in the unloading
    wake of the impact and wherever the sample is pulled.  Why this one
    (docs/numerics.md, "The tension cut-off"): the earlier cut-off, at ratio
    1e-3 with the volumetric flow of the ellipse at ``p_eff``, was about
    1e3 times stiffer than the surface beside it, drove ``pc`` to zero in
    finite time in tension (the independent FE oracle overflowed on the
    same pulled sample) and let a relaxation from tension overshoot into
    compression.  ``pc`` is floored at ``1e-12 pc0`` in the overstress
    ratio; its rate is proportional to the state's own ``pc``, so an exact
    integration keeps it positive.
    """

    name = "perzyna_cam_clay"
    version = "2.0"
    #: parameters of the contract's probe (tsph_core.contract): the seed's soil
    example = dict(density=2000.0, E=8e7, nu=0.3, gamma=20.0, N=1.0, pc0=6e5, e0=1.0,
                   kappa=0.08, M=1.2, **{"lambda": 1.0})

    class Parameters(ElasticParameters):
        """Perzyna modified Cam-Clay parameters (SI units)."""

        model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

        gamma: float = Field(gt=0, description="fluidity gamma [1/s]")
        N: float = Field(default=1.0, gt=0, description="Perzyna exponent N [-]")
        pc0: float = Field(gt=0, description="initial preconsolidation pressure [Pa]")
        e0: float = Field(gt=0, description="initial void ratio [-]")
        lambda_: float = Field(alias="lambda", gt=0,
                               description="slope of the normal compression line in e-ln p [-]")
        kappa: float = Field(gt=0, description="slope of the swelling line in e-ln p [-]")
        M: float = Field(gt=0, description="slope of the critical state line in p-q [-]")
        p_min_ratio: float = Field(default=0.02, gt=0, lt=1,
                                   description="tension cut-off: F is evaluated at p >= p_min_ratio pc [-]")

        @model_validator(mode="after")
        def _lambda_above_kappa(self):
            if self.lambda_ <= self.kappa:
                raise ValueError("lambda must exceed kappa")
            return self

    state = (
        StateVariable("pc", "Pa", "preconsolidation pressure", "pc0"),
        StateVariable("ebar_vp", "1", "accumulated equivalent viscoplastic strain", 0.0),
    )
    has_source = True

    @staticmethod
    def _surface(parameters, stress, pc):
        p, s, q = invariants(stress)
        cut = p < parameters.p_min_ratio * pc  # the tension cut-off's branch
        peff = np.where(cut, parameters.p_min_ratio * pc, p)
        ratio = q**2 / (parameters.M**2 * peff**2)
        return peff, s, ratio, peff * (1.0 + ratio), cut  # F = p + q^2/(M^2 p)

    @staticmethod
    def active(parameters, stress, state):
        """F > F0 = pc."""
        pc = np.maximum(state[:, 0], 1e-12 * parameters.pc0)
        return PerzynaCamClay._surface(parameters, stress, pc)[3] > pc

    @staticmethod
    def source(parameters, stress, state):
        prm = parameters
        pc = np.maximum(state[:, 0], 1e-12 * prm.pc0)
        p, s, ratio, f, cut = PerzynaCamClay._surface(prm, stress, pc)
        phi = prm.gamma * np.maximum((f - pc) / pc, 0.0) ** prm.N
        # dF/dsigma = -(1/3)(1 - q^2/(M^2 p^2)) I + 3 s / (M^2 p)
        rate4 = (3.0 * phi / (prm.M**2 * p))[:, None] * s
        # -tr(eps_dot_vp), compression positive; none in the cut-off, whose F
        # does not depend on p
        volumetric = np.where(cut, 0.0, phi * (1.0 - ratio))
        rate4[:, :3] -= (volumetric / 3.0)[:, None]
        pc_rate = state[:, 0] * (1.0 + prm.e0) / (prm.lambda_ - prm.kappa) * volumetric
        rates = np.column_stack([pc_rate, equivalent_rate(rate4)])
        return engineering_rate(rate4, stress.shape[1]), rates

    pack = staticmethod(_pack)
    kernel = staticmethod(_kernel)
