"""The constitutive-model protocol: how a material supplies the source term.

The core integrates the velocity-stress form of small-strain dynamics
(seed eq. 8)

    rho dv/dt = div sigma,        dsigma/dt = D : (eps_dot - eps_dot_vp),

and a material enters only through the viscoplastic strain rate
``eps_dot_vp(sigma, state)`` and the rates of its state variables.  The core
turns the strain rate into the stress source ``S = -D : eps_dot_vp`` with the
elastic matrix :func:`elastic_matrix`.

A model is a class (not an instance) with these attributes:

``name``
    the entry-point name, e.g. ``"linear_elastic"``;
``Parameters``
    a pydantic model holding at least ``density``, ``E`` and ``nu`` (SI units);
``state``
    a tuple of :class:`StateVariable`; an empty tuple means no state;
``has_source``
    ``False`` for a purely elastic model: the core then does no source work;
``source(parameters, stress, state) -> (eps_dot_vp, state_rate)``
    vectorised over particles: ``stress`` is (n, nstress) ordered
    ``xx, yy, xy`` in 2D (``xx`` in 1D), ``state`` is (n, nstate);
    returns the viscoplastic strain rate in engineering components
    (``xx, yy, gamma_xy`` in 2D) and the state rates (n, nstate).

Stress is tension-positive throughout.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


@dataclass(frozen=True)
class StateVariable:
    """A model state variable: its name, SI units, meaning and initial value.

    ``initial`` is either a number or the name of a parameter whose value is
    the initial value (e.g. Cam-Clay ``pc`` starts at parameter ``pc0``).
    """

    name: str
    units: str
    long_name: str
    initial: float | str = 0.0

    def initial_value(self, parameters: BaseModel) -> float:
        if isinstance(self.initial, str):
            return float(getattr(parameters, self.initial))
        return float(self.initial)


class ElasticParameters(BaseModel):
    """Isotropic linear elasticity; the base of every model's ``Parameters``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    density: float = Field(gt=0, description="mass density [kg/m^3]")
    E: float = Field(gt=0, description="Young's modulus [Pa]")
    nu: float = Field(gt=-1.0, lt=0.5, description="Poisson's ratio [-]")


@runtime_checkable
class ConstitutiveModel(Protocol):
    name: ClassVar[str]
    Parameters: ClassVar[type[BaseModel]]
    state: ClassVar[tuple[StateVariable, ...]]
    has_source: ClassVar[bool]

    @staticmethod
    def source(
        parameters: BaseModel, stress: np.ndarray, state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...


def elastic_matrix(E: float, nu: float, dim: int) -> np.ndarray:
    r"""Elastic matrix D mapping engineering strain to stress.

    1D (uniaxial stress): ``D = [E]``.
    2D plane stress (seed eq. 8; sigma_33 = 0), strain ordered
    ``(eps_xx, eps_yy, gamma_xy)``:

    .. math:: D = \frac{E}{1-\nu^2}
        \begin{pmatrix}1&\nu&0\\ \nu&1&0\\ 0&0&(1-\nu)/2\end{pmatrix}
    """
    if dim == 1:
        return np.array([[E]])
    if dim == 2:
        c = E / (1.0 - nu**2)
        return c * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])
    raise ValueError(f"dim must be 1 or 2, got {dim}")


def wave_speed(E: float, nu: float, density: float, dim: int) -> float:
    """Fastest wave speed: sqrt(E/rho) in a bar, sqrt(E/(rho (1-nu^2))) in plane stress."""
    return float(np.sqrt(elastic_matrix(E, nu, dim)[0, 0] / density))
