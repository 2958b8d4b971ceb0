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
``active(parameters, stress, state) -> bool array`` (optional)
    the yield check ``F > F0``; only active particles are passed to
    ``source``.  Without it every particle is active.
``pack(parameters) -> float64 array`` and ``kernel`` (optional, together)
    the pointwise compiled form of the same model, used by the default
    ``compiled`` backend (:mod:`tsph_core.pointwise`).  ``kernel`` is a
    ``numba.njit(KERNEL_SIGNATURE, cache=True)`` function

        kernel(prm, sigma, q, eps_vp, q_rate, jac, want_jac) -> active

    for ONE particle: ``prm`` the packed parameters, ``sigma`` the full
    stress tensor components ``(xx, yy, zz, xy)`` (tension positive, tensor
    shear), ``q`` the state; it writes the viscoplastic strain rate
    ``eps_vp`` in the same tensor components (tensor, not engineering,
    shear) and ``q_rate``, and returns whether the particle is above yield
    (the rates are zero where it is not).  With ``want_jac`` it also writes
    ``jac`` (``(4 + nstate)`` square): the derivatives of ``(eps_vp,
    q_rate)`` with respect to ``(sigma, q)``, where the column of
    ``sigma_xy`` is the derivative with respect to the one independent
    shear component (moving ``sigma_xy`` and ``sigma_yx`` together).  The
    core projects to uniaxial stress (1D) and plane stress, so one kernel
    serves every modelling hypothesis.

A model with a kernel but no ``source`` gets a vectorised ``source``
derived from the kernel (:func:`tsph_core.pointwise.derived_source`); a
model with a ``source`` but no kernel runs on the compiled backend with its
source integrated by the NumPy path (:mod:`tsph_core.source`).
``PROTOCOL_VERSION`` below numbers this contract.

State-variable rates come back in the order of ``state``.  The core
integrates the source over each step (:mod:`tsph_core.source`); a model
only evaluates rates.

Stress is tension-positive throughout.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar, Protocol, runtime_checkable

import numpy as np
from numba import types
from pydantic import BaseModel, ConfigDict, Field

from . import jitcache  # noqa: F401  (numba's cache made safe for several processes)

#: version of the model protocol described above: 1 was the vectorised
#: ``source`` only; 2 adds the optional pointwise ``pack``/``kernel``
PROTOCOL_VERSION = 2

#: the in-plane stress components, in the order of the stress arrays (the
#: rows of the elastic matrix): uniaxial stress (1D) and plane stress (2D)
STRESS_COMPONENTS = {1: ("xx",), 2: ("xx", "yy", "xy")}
#: the stress components of each modelling hypothesis, in the order of the
#: stress arrays: plane strain adds the out-of-plane ``zz`` after the in-plane
#: ones, so that ``xx, yy, xy`` keep their columns in every 2D hypothesis
#: uniaxial strain (1D, eps_yy = eps_zz = 0) carries the lateral stress
#: sigma_yy = sigma_zz as ``yy``
HYPOTHESES = {"uniaxial_stress": ("xx",), "uniaxial_strain": ("xx", "yy"),
              "plane_stress": ("xx", "yy", "xy"), "plane_strain": ("xx", "yy", "xy", "zz")}
#: the hypothesis a dimension takes when none is named
DEFAULT_HYPOTHESIS = {1: "uniaxial_stress", 2: "plane_stress"}


def stress_components(dim: int, hypothesis: str | None = None) -> tuple[str, ...]:
    """The stress components of ``hypothesis`` (default: the dimension's)."""
    return HYPOTHESES[hypothesis or DEFAULT_HYPOTHESIS[dim]]

_vec = types.float64[::1]
#: the signature every pointwise kernel is compiled with (see above)
KERNEL_SIGNATURE = types.boolean(_vec, _vec, _vec, _vec, _vec, types.float64[:, ::1],
                                 types.boolean)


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


#: a real number of a case file or a model's parameters: finite, and never a
#: boolean (``E = true`` is refused, not read as 1 Pa); an integer is accepted
Real = Annotated[float, Field(strict=True, allow_inf_nan=False)]


class ElasticParameters(BaseModel):
    """Isotropic linear elasticity; the base of every model's ``Parameters``.

    Its configuration is inherited by every model's parameters: unknown keys
    are refused, numbers must be finite (no ``inf`` or ``nan``), and types are
    strict (no boolean or string for a number; a list given for a tuple field
    is refused too, so declare list fields as ``list``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    density: float = Field(gt=0, le=1e5, description="mass density [kg/m^3]; at most "
                           "1e5, above every solid's (osmium: 22,590)")
    E: float = Field(gt=0, le=1e13, description="Young's modulus [Pa]; at most 1e13, "
                     "above every solid's (diamond: 1.2e12)")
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


def elastic_matrix(E: float, nu: float, dim: int, hypothesis: str | None = None) -> np.ndarray:
    r"""Elastic matrix D mapping engineering strain to stress.

    1D (uniaxial stress): ``D = [E]``.
    2D plane stress (seed eq. 8; sigma_33 = 0), strain ordered
    ``(eps_xx, eps_yy, gamma_xy)``:

    .. math:: D = \frac{E}{1-\nu^2}
        \begin{pmatrix}1&\nu&0\\ \nu&1&0\\ 0&0&(1-\nu)/2\end{pmatrix}

    2D plane strain (eps_33 = 0, sigma_33 a field), strain and stress ordered
    ``(xx, yy, xy, zz)``: the isotropic stiffness on those components, with
    the Lamé constants lambda = E nu / ((1 + nu)(1 - 2 nu)), mu = E / (2 (1 + nu)):

    .. math:: D = \begin{pmatrix}\lambda+2\mu&\lambda&0&\lambda\\
        \lambda&\lambda+2\mu&0&\lambda\\ 0&0&\mu&0\\
        \lambda&\lambda&0&\lambda+2\mu\end{pmatrix}

    Its last column multiplies eps_zz, which the kinematics keep at zero: it
    matters only through the viscoplastic strain rate, whose zz component
    makes sigma_zz relax.

    1D uniaxial strain (eps_yy = eps_zz = 0, the shock-physics setting):
    stress ``(xx, l)`` with the lateral sigma_yy = sigma_zz = l, strain
    ``(eps_xx, g)`` with g = eps_yy + eps_zz, work-conjugate to l:

    .. math:: D = \begin{pmatrix}\lambda+2\mu&\lambda\\ \lambda&\lambda+\mu\end{pmatrix}
    """
    hypothesis = hypothesis or DEFAULT_HYPOTHESIS.get(dim)
    lam, mu = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), E / (2.0 * (1.0 + nu))
    if hypothesis == "uniaxial_stress" and dim == 1:
        return np.array([[E]])
    if hypothesis == "uniaxial_strain" and dim == 1:
        return np.array([[lam + 2.0 * mu, lam], [lam, lam + mu]])
    if hypothesis == "plane_stress" and dim == 2:
        c = E / (1.0 - nu**2)
        return c * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])
    if hypothesis == "plane_strain" and dim == 2:
        a = lam + 2.0 * mu
        return np.array([[a, lam, 0.0, lam], [lam, a, 0.0, lam], [0.0, 0.0, mu, 0.0],
                         [lam, lam, 0.0, a]])
    raise ValueError(f"no hypothesis {hypothesis!r} in {dim}D")


def wave_speed(E: float, nu: float, density: float, dim: int,
               hypothesis: str | None = None) -> float:
    """Fastest wave speed: sqrt(E/rho) in uniaxial stress, sqrt(E/(rho
    (1-nu^2))) in plane stress, sqrt((lambda + 2 mu)/rho) in plane and in
    uniaxial strain."""
    return float(np.sqrt(elastic_matrix(E, nu, dim, hypothesis)[0, 0] / density))


# --- stress invariants shared by the models (tension-positive stress) ---------

def tensor_components(stress: np.ndarray) -> np.ndarray:
    """Full 3D components (xx, yy, zz, xy) of a stress array of any hypothesis.

    1D uniaxial stress: (sigma, 0, 0, 0).  Uniaxial strain (xx, l): (xx, l,
    l, 0).  Plane stress (xx, yy, xy): (xx, yy, 0, xy).  Plane strain
    (xx, yy, xy, zz): (xx, yy, zz, xy).
    """
    n = stress.shape[0]
    out = np.zeros((n, 4))
    out[:, 0] = stress[:, 0]
    if stress.shape[1] == 2:
        out[:, 1] = out[:, 2] = stress[:, 1]
    if stress.shape[1] >= 3:
        out[:, 1] = stress[:, 1]
        out[:, 3] = stress[:, 2]
    if stress.shape[1] == 4:
        out[:, 2] = stress[:, 3]
    return out


def invariants(stress: np.ndarray):
    r"""Mean pressure p (compression positive), deviator s and q = sqrt(3 J2).

    ``p = -tr(sigma)/3``, ``s = sigma + p I`` (components xx, yy, zz, xy),
    ``q = sqrt(3/2 s:s)`` with ``s:s = s_xx^2 + s_yy^2 + s_zz^2 + 2 s_xy^2``.
    """
    t = tensor_components(stress)
    p = -(t[:, 0] + t[:, 1] + t[:, 2]) / 3.0
    s = t.copy()
    s[:, :3] += p[:, None]
    ss = s[:, 0] ** 2 + s[:, 1] ** 2 + s[:, 2] ** 2 + 2.0 * s[:, 3] ** 2
    return p, s, np.sqrt(1.5 * ss)


def engineering_rate(rate4: np.ndarray, nstress: int) -> np.ndarray:
    """The engineering components of a tensor rate (xx, yy, zz, xy) in the
    order of a stress array of ``nstress`` components.

    1D: ``(r_xx,)``, and in uniaxial strain ``(r_xx, r_yy + r_zz)``, the
    conjugate of the lateral stress; plane stress: ``(r_xx, r_yy, 2 r_xy)``, where the
    out-of-plane component does not act on the in-plane stress (sigma_33 =
    0); plane strain: ``(r_xx, r_yy, 2 r_xy, r_zz)``.
    """
    if nstress == 1:
        return rate4[:, :1].copy()
    if nstress == 2:  # uniaxial strain: (r_xx, r_yy + r_zz)
        return np.column_stack([rate4[:, 0], rate4[:, 1] + rate4[:, 2]])
    cols = [rate4[:, 0], rate4[:, 1], 2.0 * rate4[:, 3]]
    if nstress == 4:
        cols.append(rate4[:, 2])
    return np.column_stack(cols)


def equivalent_rate(rate4: np.ndarray) -> np.ndarray:
    """sqrt(2/3 e:e) of a tensor rate, out-of-plane component included."""
    ee = rate4[:, 0] ** 2 + rate4[:, 1] ** 2 + rate4[:, 2] ** 2 + 2.0 * rate4[:, 3] ** 2
    return np.sqrt(2.0 / 3.0 * ee)
