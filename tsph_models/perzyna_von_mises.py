"""Perzyna viscoplasticity with the von Mises yield function and linear
hardening or softening (Perzyna 1966; seed eqs. 3-5 with F = q)."""
from __future__ import annotations

import numpy as np
from pydantic import Field

from tsph_core.model import (
    ElasticParameters,
    StateVariable,
    engineering_rate,
    equivalent_rate,
    invariants,
)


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
