"""Perzyna viscoplasticity with the modified Cam-Clay yield surface
(seed eqs. 3-7; Roscoe & Burland 1968 for the surface)."""
from __future__ import annotations

import numpy as np
from pydantic import ConfigDict, Field, model_validator

from tsph_core.model import (
    ElasticParameters,
    StateVariable,
    engineering_rate,
    equivalent_rate,
    invariants,
)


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

    **Tension and p -> 0** (a modelling choice, a tension cut-off): F and
    dF/dsigma are evaluated at ``p_eff = max(p, p_min_ratio * pc)``.  For
    ``p < p_eff`` the surface continues as ``q = M sqrt(p_eff (pc - p_eff))``
    (about 0.04 pc for the default ratio 1e-3): tensile states below it are
    elastic, those above it flow back towards it, so the stress stays
    bounded and the source finite for any stress.  The flow there is very
    stiff (it scales like ``(q/p_eff)^4``, about 1e3 times the stiffness
    beside the cut-off).  Why a cut-off: the modified Cam-Clay ellipse has
    no strength at ``p = 0`` and its gradient carries ``1/p``, so without a
    floor the source is unbounded as a state unloads through ``p = 0``,
    which happens at free sides and in the unloading wake of the impact.
    The core checks every explicit substep after the fact and integrates a
    particle that enters the cut-off within a step implicitly, under error
    control (tsph_core/source.py, docs/numerics.md).  ``pc`` is floored at
    ``1e-12 pc0`` in the overstress ratio.
    """

    name = "perzyna_cam_clay"
    version = "1.0"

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
        p_min_ratio: float = Field(default=1e-3, gt=0, lt=1,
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
        peff = np.maximum(p, parameters.p_min_ratio * pc)
        ratio = q**2 / (parameters.M**2 * peff**2)
        return peff, s, ratio, peff * (1.0 + ratio)  # F = p + q^2/(M^2 p)

    @staticmethod
    def active(parameters, stress, state):
        """F > F0 = pc."""
        pc = np.maximum(state[:, 0], 1e-12 * parameters.pc0)
        return PerzynaCamClay._surface(parameters, stress, pc)[3] > pc

    @staticmethod
    def source(parameters, stress, state):
        prm = parameters
        pc = np.maximum(state[:, 0], 1e-12 * prm.pc0)
        p, s, ratio, f = PerzynaCamClay._surface(prm, stress, pc)
        phi = prm.gamma * np.maximum((f - pc) / pc, 0.0) ** prm.N
        # dF/dsigma = -(1/3)(1 - q^2/(M^2 p^2)) I + 3 s / (M^2 p)
        rate4 = (3.0 * phi / (prm.M**2 * p))[:, None] * s
        rate4[:, :3] -= (phi * (1.0 - ratio) / 3.0)[:, None]
        volumetric = phi * (1.0 - ratio)  # -tr(eps_dot_vp), compression positive
        pc_rate = pc * (1.0 + prm.e0) / (prm.lambda_ - prm.kappa) * volumetric
        rates = np.column_stack([pc_rate, equivalent_rate(rate4)])
        return engineering_rate(rate4, stress.shape[1]), rates
