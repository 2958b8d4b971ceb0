"""The case file: a pydantic v2 description of a scene, read from TOML or JSON.

Units are SI throughout (m, s, kg, Pa, m/s).  The material section names a
model (an entry point of ``tsph.models`` or ``module:Class``); its other keys
are validated by that model's own ``Parameters`` class.
"""
from __future__ import annotations

import json
import math
import re
import tomllib
import types
import warnings
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    model_validator,
)

from . import contract, registry
from .loads import Load
from .model import Real, wave_speed

#: a count in a case file: an integer, never a boolean or a float
Count = Annotated[int, Field(strict=True)]

#: Courant numbers c dt / spacing outside this range are refused (``time.cfl``
#: and ``time.dt`` alike) unless the case is validated with ``force``.  The
#: stability map (benchmarks/stability_map.py, docs/stability.md) measures
#: every boundary set stable for cfl 0.1-1.0 at h_factor 0.8-1.0 (1.1 at
#: h_factor 1.0); 0.9 keeps a margin below the sharp limit, and nothing
#: below 0.1 was measured
CFL_RANGE = (0.1, 0.9)
STABLE_CFL = CFL_RANGE[1]
#: the default ``time.cfl``.  Measured side by side against 0.5 (the default
#: until 2026-12-25) and 0.9 by benchmarks/default_cfl.py: against finite
#: elements the elastic and the viscoplastic half samples are as accurate at
#: 0.75 as at 0.5 (docs/benchmarks.md, "The default Courant number"), and
#: the main job takes two thirds of the steps; 0.75
#: stays below the accepted 0.9 and below 0.79, where ``hourglass = 1`` ends
DEFAULT_CFL = 0.75
#: the sides of a bar and of a rectangle, as tsph_core.scene.SIDES names them
#: (not imported from there: the scene module loads numba, which validating a
#: case file does not need)
CASE_SIDES = {1: ("left", "right"), 2: ("left", "right", "bottom", "top")}
#: accepted range of ``numerics.h_factor`` outside ``force``: 1.2 grows in 1D
#: at cfl 0.1-0.3, 1.5 for every cfl (docs/stability.md)
H_FACTOR_RANGE = (0.8, 1.0)
#: length of a geometry: at least a micrometre, at most a thousand kilometres [m]
LENGTH_RANGE = (1e-6, 1e6)


class StabilityWarning(UserWarning):
    """A forced case outside the measured stable region (docs/stability.md)."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class BarGeometry(_Strict):
    """1D bar on [0, length], in uniaxial stress or uniaxial strain."""

    kind: Literal["bar"]
    length: Real = Field(ge=LENGTH_RANGE[0], le=LENGTH_RANGE[1], description="bar length [m]")
    n: Count = Field(ge=3, description="number of real particles, ends included")
    hypothesis: Literal["uniaxial_stress", "uniaxial_strain"] = Field(
        "uniaxial_stress", description="uniaxial stress (a slender bar) or uniaxial strain "
                                       "(eps_yy = eps_zz = 0, a plate under impact; the "
                                       "lateral sigma_yy = sigma_zz recorded as stress_yy)")


class RectangleGeometry(_Strict):
    """2D rectangle [0, width] x [0, height], square lattice, in plane stress
    (the seed's) or plane strain."""

    kind: Literal["rectangle"]
    width: Real = Field(ge=LENGTH_RANGE[0], le=LENGTH_RANGE[1], description="width along x [m]")
    height: Real = Field(ge=LENGTH_RANGE[0], le=LENGTH_RANGE[1], description="height along y [m]")
    nx: Count = Field(ge=3, description="real particles along x, sides included")
    ny: Count = Field(ge=3, description="real particles along y, sides included")
    hypothesis: Literal["plane_stress", "plane_strain"] = Field(
        "plane_stress", description="plane stress (sigma_zz = 0, the seed's) or plane strain "
                                    "(eps_zz = 0; sigma_zz a field, recorded as stress_zz)")


Geometry = Annotated[Union[BarGeometry, RectangleGeometry], Field(discriminator="kind")]


class Boundary(_Strict):
    """Conditions on one named side; components not given are traction-free."""

    side: str = Field(description="left, right (1D and 2D), bottom, top (2D)")
    velocity: dict[Literal["x", "y"], Load] = Field(
        default_factory=dict, description="prescribed velocity components [m/s]"
    )
    traction: dict[Literal["x", "y"], Load] = Field(
        default_factory=dict, description="prescribed traction components sigma.n [Pa]"
    )


class Time(_Strict):
    end: Real = Field(gt=0, description="end time [s]; reached exactly")
    cfl: Real = Field(
        default=DEFAULT_CFL, gt=0, le=2.0,
        description=f"Courant number: dt = cfl * spacing / wave speed; in [{CFL_RANGE[0]}, "
        f"{CFL_RANGE[1]}], the measured stable range (docs/stability.md; with --force, up to "
        "2). The default is as accurate against finite elements as 0.5 and takes two thirds "
        "of its steps (benchmarks/default_cfl.py) [-]",
    )
    dt: Real | None = Field(
        default=None, gt=0,
        description=f"fixed time step [s]; overrides cfl if given; its Courant number must "
        f"lie in the range of cfl",
    )
    max_steps: Count = Field(
        default=10_000_000, ge=1,
        description="the most steps a run may take: a guard against an end time or a time "
        "step off by orders of magnitude [-]",
    )


#: the largest D_xy / D_xx (nu in plane stress, nu / (1 - nu) in plane strain)
#: for which ``free_side = "follow"`` was measured stable: the one-step map's
#: spectral radius is 1 to round-off at ratio 0.30 on square lattices up to
#: 31 x 31 (all sides free; fixed base and top; cfl 0.5) and on the 21 x 41
#: half sample, and at 0.35 at 31 x 31 (free) and 21 x 21 (fixed base and
#: top); 0.40 grows by 5.7e-7 a step at 31 x 31, 0.43 by 5.8e-6 at 21 x 21
#: (benchmarks/free_side_stability.py)
FOLLOW_RATIO_MAX = 0.35

#: the largest D_xy / D_xx (nu in plane stress, nu / (1 - nu) in plane
#: strain) for which ``hourglass_strain`` was measured stable: the one-step
#: map of the four boundary sets on 9 x 9 at kappa 0.3, cfl 0.1-0.9, is at
#: 1 + 6e-7 or less up to plane strain nu = 0.46 (ratio 0.852); at 0.47
#: (0.887) the free set grows by 5.8e-4 a step at cfl 0.5, at 0.48 by 2.0e-3
STRAIN_RATIO_MAX = 0.852

#: the largest kappa of ``hourglass_strain``: measured stable at 0.3 up to
#: cfl 0.9 with the viscosity beta = 2; kappa 1 blew up (kappa beta cfl = 1)
STRAIN_KAPPA_MAX = 0.3

#: the largest D_xy / D_xx for ``hourglass_strain`` with ``tangential_gradient
#: = "quadratic"``: on 9 x 9 at cfl 0.1-0.9 plane strain nu = 0.44 (0.786)
#: stays at 1 + 1.3e-7, 0.45 (0.818) grows by 2.2e-4 a step in the free set
#: and 1.0e-4 in the symmetry set, 0.46 by 9.0e-4 and 4.0e-4 (with the linear
#: fit 0.46 is stable: STRAIN_RATIO_MAX)
STRAIN_QUADRATIC_RATIO_MAX = 0.786

#: the largest Courant number at which "auto" runs ``hourglass_strain``: its
#: maps are measured at cfl 0.1-0.9 (docs/stability.md); at 1.0 the four
#: sets on 9 x 9 stay at 1 + 6.7e-7, at 1.1 (forced) they grow by 0.24-0.33
#: a step, where the scheme without it is stable in three of the four
STRAIN_CFL_MAX = 0.9

#: the smallest ``filter_strength`` with which ``hourglass_strain`` was
#: measured stable on every boundary set: at 0.08 the maps of the four
#: sets, both hypotheses, cfl 0.1-0.9, are at 1 + 6.7e-7 or less; at 0.05
#: the free (floating) set grows by 2.2e-5 a step at cfl 0.1, at 0.02 by
#: 1.0e-4, with the filter off by 1.7e-4 (its energy 5.7 times its start
#: after 20,000 steps).  Below it the control runs on held bodies with
#: ``D_xy / D_xx <= STRAIN_QUADRATIC_RATIO_MAX`` only, and the free-side
#: tangential fit not at all (:attr:`Case.tangential_fit`)
STRAIN_FILTER_MIN = 0.08


class Numerics(_Strict):
    h_factor: Real = Field(
        default=1.0, ge=0.5, le=2.0,
        description=f"smoothing length h = h_factor * spacing [-]; support is 2h.  Accepted "
        f"in [{H_FACTOR_RANGE[0]}, {H_FACTOR_RANGE[1]}] (with --force, in [0.5, 2]), where the stability map measures "
        "every boundary set stable for cfl 0.1-1.0 (1.2 grows about 1.5e-5 per step in 1D "
        "at cfl 0.1; docs/stability.md)",
    )
    filter_strength: Real = Field(
        default=0.1, ge=0.0, le=1.0,
        description="strength of the fourth-order filter per unit Courant number: each "
        "step applies eps = filter_strength * c dt / spacing, so that its dissipation per "
        "unit time does not depend on dt [-]",
    )
    boundary_closure: bool = Field(
        default=True,
        description="close step-2 boundary gradients with the prescribed values; "
        "turn off only to study the unclosed scheme, which is unstable in 2D",
    )
    predictor: Literal["auto", "closed", "seed"] = Field(
        default="auto",
        description="the acceleration a in step 1's velocity predictor v_half = N_rv v + "
        "dt/2 a: 'closed' takes the real particles' acceleration, the step-2 divergence of "
        "the interpolated stress with the boundary closure (a prescribed velocity: its "
        "prescribed rate), interpolated to the virtual particles; 'seed' the divergence of "
        "the real stresses at the virtual particles (seed eq. 10); 'auto' (default): closed, "
        "or seed with the hourglass control, with which closed is unstable (a 9 x 9 lattice "
        "at cfl 0.5 grows by 1.8e-4 to 2.5e-4 a step). Next to a clamped/free corner the seed's "
        "predictor gives the virtual particles a velocity the real ones do not have; closed "
        "takes 37-43 % off the elastic half sample's all-particle u_x error against finite "
        "elements (docs/numerics.md)",
    )
    source_substep_limit: Real = Field(
        default=1.0, gt=0, le=1.5,
        description="largest lambda*h of one explicit source substep, lambda the local "
        "relaxation rate; particles with lambda*dt above it are sub-cycled [-]",
    )
    source_coupling: Literal["auto", "split", "taylor"] = Field(
        default="auto",
        description="how the viscoplastic source enters the step: 'taylor' (inside the "
        "Taylor steps, seed eqs. 12-13: on the compiled backend, each virtual and real "
        "particle integrated by ROS3P at its step's strain rate; needs a model with a "
        "pointwise kernel), 'split' (Strang splitting: pointwise relaxation of the real "
        "particles for dt/2 before and after the elastic two-step update; any model), or "
        "'auto' (default): taylor for a model with a kernel, as the shipped ones, and split "
        "otherwise. taylor is the more accurate where the source is stiff (a pulled "
        "Cam-Clay sample, the stiff boundary layer of a bar; docs/numerics.md)",
    )
    hourglass: Real = Field(
        default=0.0, ge=0.0, le=1.0,
        description="hourglass control kappa: a stiffness kappa rho (c/d)^2 on the part of "
        "the displacement a quadratic fit from the neighbours does not reproduce "
        "(tsph_core/hourglass.py). It removes the odd-even zig-zag on free sides next to "
        "fixed or loaded corners, but widens mesh-limited shear bands; 0 (default) is off; "
        "2D only; with its stiffest pattern turning by sqrt(5.09 kappa) c dt / spacing <= 1.8 "
        "per step (kappa <= 1 up to cfl 0.79; docs/numerics.md) [-]",
    )
    hourglass_strain: Annotated[Real, Field(ge=0.0, le=STRAIN_KAPPA_MAX)] | Literal["auto"] = Field(
        default="auto",
        description="hourglass-strain control kappa: step 1's stress gains kappa D times the "
        "hourglass strain sym(G_rv u) - N_rv eps at the virtual particles, with a viscosity "
        "on its rate, except where the real particles yield, and the filter's stress part "
        "becomes the cell filter, zero on quadratic fields up to the boundary rows "
        "(tsph_core/hourglass.py). Against finite elements it holds the odd-even zig-zag on "
        "free sides next to fixed or loaded corners to 1.19-1.23 times FE's u_x at the first "
        "particle at 21 x 41, 41 x 81 and 81 x 161 (5.8-9.1 without), at 1.3-1.6 times the "
        "solver loop's time. 'auto' (default): 0.3 for a model without a source term (linear "
        "elastic) on a 2D lattice where the control is measured stable (h_factor 1, "
        "D_xy / D_xx <= 0.852, or <= 0.786 below filter_strength 0.08, the filter off "
        "included, where it is what holds the corner mode, no hourglass control, free_side = "
        "'momentum', cfl <= 0.9, a velocity prescribed in x and in y on some side: a floating "
        "body drifts), else 0: with a source term its yield gate leaves the yielding corners' "
        "mode as it is (first row 2.5 times FE at gamma = 2 with or without it) and it moves "
        "the yield in the interior (docs/numerics.md). 0 is off, "
        "0.3 the measured setting and the largest accepted; an explicit value is for 2D "
        "lattices with h_factor 1 only "
        "(at 0.9 it grows from cfl 0.7), D_xy / D_xx <= 0.852 (plane strain nu <= 0.46), "
        "below filter_strength 0.08 on a body held in x and y with D_xy / D_xx <= 0.786 only "
        "(a floating body grows without the filter), not with the hourglass "
        "control or free_side = 'follow' (docs/numerics.md, docs/stability.md) [-]",
    )
    free_side: Literal["momentum", "follow"] = Field(
        default="momentum",
        description="the velocity of a free side (a side with no constraint: every "
        "component traction-free), its corner particles left out: 'momentum' (default), "
        "its own momentum balance in step 2 with the boundary closure; 'follow', after every "
        "step the velocity of the particle one spacing in plus the normal derivative that "
        "the traction-free conditions give in rate form, sigma_dot = D (eps_dot - eps_dot_vp) "
        "with the step's viscoplastic rate, and that particle's free stress components. On "
        "the elastic half sample against finite elements, follow takes 2.5 times off the u_x "
        "error and 2.7 times off v_y, but the clamped/free corner's odd-even mode stays on "
        "the first two rows (docs/numerics.md, \"A free side that follows the interior\"); "
        "2D only, not with the hourglass control, and for D_xy / D_xx <= 0.35 (nu <= 0.35 in "
        "plane stress, nu <= 0.259 in plane strain), above which it grows",
    )
    tangential_gradient: Literal["auto", "linear", "quadratic"] = Field(
        default="auto",
        description="step 2's gradient of the tangential velocity at the particles of a "
        "side whose tangential velocity is not prescribed (free, symmetry and traction "
        "sides): 'linear', the linear-consistent one-sided fit, first order there "
        "in the tangential derivative, so that the tangential stress on a free side "
        "converges at first order; 'quadratic', a quadratic-consistent fit over the virtual "
        "particles within 3h where that stencil is whole (three spacings or more from a "
        "corner) and, next to a corner whose other side prescribes that velocity, over the "
        "virtual particles and the prescribed data within 4h. On the elastic half sample "
        "against finite elements, with hourglass_strain = 0.3, every convergence rate of "
        "issue 9's acceptance 3 then holds from 41 x 81 to 81 x 161 (sigma_yy 2.18 instead "
        "of 1.41, v_y far from the corners 1.74 instead of 1.59; docs/numerics.md, \"The free "
        "side's tangential derivative\"); "
        "2D only, with the boundary closure; without the hourglass-strain control it grows "
        "on small lattices (the symmetry set on 9 x 9; 13 x 13 is stable; "
        "docs/stability.md). 'auto' (default): the quadratic fit on the sides that prescribe "
        "no velocity (free and loaded sides; a symmetry side keeps the "
        "linear one, where the quadratic fit bent a plane wave's uniaxial strain) on a 2D "
        "lattice with the boundary closure, h_factor 1, free_side = 'momentum', no hourglass "
        "control, D_xy / D_xx <= 0.786 (plane strain nu <= 0.44), the hourglass-strain "
        "control on and filter_strength >= 0.08, where it is measured stable (without the "
        "control, as with a source term, it grows on lattices up to 12 x 12; "
        "docs/stability.md), and the linear fit otherwise",
    )
    backend: Literal["compiled", "reference"] = Field(
        default="compiled",
        description="'compiled': the fused, threaded Numba step with per-particle source "
        "integration from the model's kernel (tsph_core/fused.py); 'reference': the NumPy "
        "implementation, kept as the oracle the compiled one is tested against",
    )
    threads: Count | None = Field(
        default=None, ge=1,
        description="Numba threads for the compiled backend; default all cores. A fixed "
        "count gives bit-identical results from run to run, and every count the same "
        "results. A scene too small for threads to pay (1D bars up to about 375 "
        "particles, 2D lattices up to about 11 x 11: tsph_core.fused.SERIAL_BELOW) runs "
        "its elastic phases on one thread [-]",
    )



class InitialStress(_Strict):
    xx: Real = Field(default=0.0, description="initial sigma_xx [Pa], tension positive")
    yy: Real = Field(default=0.0, description="initial sigma_yy [Pa] (2D only)")
    xy: Real = Field(default=0.0, description="initial sigma_xy [Pa] (2D only)")
    zz: Real = Field(default=0.0, description="initial sigma_zz [Pa] (plane strain only)")


class Initial(_Strict):
    """Uniform initial state; velocity starts at zero."""

    stress: InitialStress = Field(default_factory=InitialStress,
                                  description="uniform initial stress [Pa]")


class Probe(_Strict):
    name: str = Field(min_length=1, description="probe name, used as its coordinate label")
    at: list[Real] = Field(min_length=1, max_length=2,
                            description="reference position [m]: [x] in 1D, [x, y] in 2D")


FIELD_GROUPS = ("velocity", "stress", "displacement")


class Output(_Strict):
    """What the run records, and where (netCDF4, groups fields / probes / history)."""

    file: str | None = Field(
        default=None,
        description="result file; default: the case file's stem with .nc, in the current directory",
    )
    fields: list[str] = Field(
        default_factory=lambda: list(FIELD_GROUPS),
        description="particle fields to record: velocity, stress, displacement, and any "
        "state variable of the model by name",
    )
    field_interval: Real | None = Field(
        default=None, gt=0,
        description="simulated time between field snapshots [s]; default: end / 10. "
        "The initial and final states are always written",
    )
    probes: list[Probe] = Field(default_factory=list, description="point probes")
    probe_interval: Real | None = Field(
        default=None, gt=0, description="simulated time between probe samples [s]; default: every step"
    )
    history: bool = Field(
        default=True,
        description="record global series: energies, external work, dt, viscoplastic "
        "dissipation and the largest value of each state variable",
    )
    history_interval: Real | None = Field(
        default=None, gt=0, description="simulated time between history samples [s]; default: every step"
    )

    @model_validator(mode="after")
    def _unique_probes(self):
        names = [p.name for p in self.probes]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"probe names must be unique; repeated: {sorted(dup)}")
        return self


class Material(BaseModel):
    """``model`` plus that model's parameters (validated by the model)."""

    model_config = ConfigDict(extra="allow")
    model: str = Field(description="entry-point name in tsph.models, or module:Class")


class Case(_Strict):
    """A complete tsph scene."""

    geometry: Geometry
    material: Material
    time: Time
    boundary: list[Boundary] = Field(
        default_factory=list, description="conditions on named sides; unmentioned sides are free"
    )
    initial: Initial = Field(default_factory=Initial)
    numerics: Numerics = Field(default_factory=Numerics)
    output: Output = Field(default_factory=Output)

    _model: Any = PrivateAttr(default=None)
    _parameters: Any = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _resolve(self, info: ValidationInfo):
        try:
            cls = registry.load(self.material.model)
        except registry.ModelError as exc:
            raise ValueError(f"material.model: {exc}") from None
        params = dict(self.material.model_extra or {})
        try:
            self._parameters = cls.Parameters(**params)
        except ValidationError as exc:
            problems = "; ".join(
                f"material.{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors()
            )
            raise ValueError(f"model {cls.name!r}: {problems}") from None
        try:  # the contract's probe, with this case's parameters
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                extra = {"plane_strain": (4,), "uniaxial_strain": (2,)}.get(self.hypothesis, ())
                contract.probe(cls, self._parameters, sizes=(1, 3) + extra)
        except contract.ModelContractError as exc:
            raise ValueError(f"material.model: {exc}") from None
        self._model = cls
        bar = self.geometry.kind == "bar"
        sides = CASE_SIDES[1 if bar else 2]
        lateral = self.hypothesis == "uniaxial_strain"
        if bar and (self.initial.stress.xy or (self.initial.stress.yy and not lateral)):
            raise ValueError("initial.stress: a bar has only the component xx (and yy, the "
                             "lateral stress, in uniaxial strain)")
        if self.numerics.hourglass and self.numerics.predictor == "closed":
            raise ValueError("numerics.predictor: 'closed' is unstable with the hourglass "
                             "control (numerics.hourglass > 0); use 'seed' or 'auto' "
                             "(docs/numerics.md, \"The step-1 predictor\")")
        if bar and self.numerics.hourglass:
            raise ValueError("numerics.hourglass: the hourglass control is for 2D lattices "
                             "(a bar has no corner modes, and in 1D it is unstable at cfl "
                             "0.9); set it to 0")
        if bar and self.numerics.free_side == "follow":
            raise ValueError("numerics.free_side: 'follow' is for 2D lattices (a bar's free "
                             "end keeps its own momentum balance); use 'momentum'")
        if self.numerics.free_side == "follow" and not bar:
            nu, ratio = self._parameters.nu, self._coupling_ratio()
            if ratio > FOLLOW_RATIO_MAX:
                raise ValueError(
                    f"numerics.free_side: 'follow' grows for D_xy / D_xx = {ratio:.3g} "
                    f"(nu = {nu:g}, {self.hypothesis}); it is stable for at most "
                    f"{FOLLOW_RATIO_MAX:g} (plane stress nu <= {FOLLOW_RATIO_MAX:g}, plane "
                    f"strain nu <= {FOLLOW_RATIO_MAX / (1 + FOLLOW_RATIO_MAX):.3g}; "
                    "measured, docs/numerics.md); use 'momentum'")
        if self.numerics.free_side == "follow" and self.numerics.hourglass:
            raise ValueError("numerics.free_side: 'follow' with the hourglass control "
                             "(numerics.hourglass > 0) is unstable: on a 9 x 9 lattice with a "
                             "fixed base and top the step grows by 8e-4 at cfl 0.5; use one "
                             "of the two")
        if self.numerics.tangential_gradient == "quadratic":
            if bar:
                raise ValueError("numerics.tangential_gradient: 'quadratic' is for 2D "
                                 "lattices (a bar's end has no tangential direction); use "
                                 "'linear'")
            if not self.numerics.boundary_closure:
                raise ValueError("numerics.tangential_gradient: 'quadratic' is a boundary "
                                 "closure and needs numerics.boundary_closure = true")
        if self._explicit_strain_kappa():
            if bar:
                raise ValueError("numerics.hourglass_strain: the hourglass-strain control is "
                                 "for 2D lattices (a bar has no corner modes); set it to 0")
            if self.numerics.hourglass:
                raise ValueError("numerics.hourglass_strain: use one hourglass control, "
                                 "numerics.hourglass or numerics.hourglass_strain, not both")
            nu, ratio = self._parameters.nu, self._coupling_ratio()
            if ratio > STRAIN_RATIO_MAX:
                raise ValueError(
                    f"numerics.hourglass_strain: the control grows for D_xy / D_xx = "
                    f"{ratio:.3g} (nu = {nu:g}, {self.hypothesis}); it is stable for at most "
                    f"{STRAIN_RATIO_MAX:g} (plane strain nu <= "
                    f"{STRAIN_RATIO_MAX / (1 + STRAIN_RATIO_MAX):.3g}; measured, "
                    "docs/stability.md); set it to 0")
            if (self.numerics.tangential_gradient == "quadratic"
                    and ratio > STRAIN_QUADRATIC_RATIO_MAX):
                raise ValueError(
                    f"numerics.hourglass_strain: with tangential_gradient = 'quadratic' the "
                    f"control grows for D_xy / D_xx = {ratio:.3g} (nu = {nu:g}, "
                    f"{self.hypothesis}); it is stable for at most "
                    f"{STRAIN_QUADRATIC_RATIO_MAX:g} (plane strain nu <= 0.44; measured, "
                    "docs/stability.md); use tangential_gradient = 'linear'")
            if self.numerics.free_side == "follow":
                raise ValueError("numerics.hourglass_strain: with free_side = 'follow' the "
                                 "first row of the elastic half sample is 1.5-1.8 times FE "
                                 "and the gamma = 2 bands break up (docs/numerics.md); use "
                                 "free_side = 'momentum'")
        if self.initial.stress.zz and self.hypothesis != "plane_strain":
            raise ValueError("initial.stress.zz: only plane strain has a sigma_zz "
                             "(geometry.hypothesis = \"plane_strain\")")
        state_names = [sv.name for sv in cls.state]
        for name in self.output.fields:
            if name not in FIELD_GROUPS and name not in state_names:
                raise ValueError(
                    f"output.fields: unknown field {name!r}; choose from "
                    f"{list(FIELD_GROUPS) + state_names}"
                )
        g = self.geometry
        extent = [g.length] if bar else [g.width, g.height]
        for p in self.output.probes:
            if len(p.at) != len(extent):
                raise ValueError(f"output.probes: probe {p.name!r} needs {len(extent)} coordinates")
            if any(not (-1e-9 * e <= a <= e * (1 + 1e-9)) for a, e in zip(p.at, extent)):
                raise ValueError(
                    f"output.probes: probe {p.name!r} at {p.at} lies outside the body "
                    f"[0, {extent[0]}]" + ("" if bar else f" x [0, {extent[1]}]") + " m"
                )
        self._check_boundary(sides)
        self._check_time((info.context or {}).get("force", False))
        if self._explicit_strain_kappa() and not self._held():
            warnings.warn(
                "numerics.hourglass_strain on a body with no velocity prescribed in x or in y: "
                "the control's stress by a free side exerts a net force, and a floating body "
                "drifts (the free 13 x 13 square's energy test ends at 3.8 times its start "
                "after 200,000 steps; docs/numerics.md, \"The defaults\")",
                StabilityWarning, stacklevel=2)
        return self

    def _held(self) -> bool:
        """Whether some side prescribes a velocity in x and some side one in y
        (in 2D; a bar: in x)."""
        held = {c for b in self.boundary for c in b.velocity}
        return {"x"} <= held if self.geometry.kind == "bar" else {"x", "y"} <= held

    def _check_boundary(self, sides) -> None:
        """Known sides and components, and each side's component prescribed once."""
        held: dict[tuple[str, str], tuple[int, str]] = {}
        for i, b in enumerate(self.boundary):
            if b.side not in sides:
                raise ValueError(f"boundary side {b.side!r} is unknown; sides are {list(sides)}")
            if self.geometry.kind == "bar" and ("y" in b.velocity or "y" in b.traction):
                raise ValueError(f"boundary {b.side!r}: a bar has only component 'x'")
            both = set(b.velocity) & set(b.traction)
            if both:
                raise ValueError(
                    f"boundary {b.side!r}: component {sorted(both)[0]!r} has both a "
                    "velocity and a traction"
                )
            for kind in ("velocity", "traction"):
                for comp in getattr(b, kind):
                    if (b.side, comp) in held:
                        j, other = held[b.side, comp]
                        raise ValueError(
                            f"boundary[{i}]: the {kind} {comp!r} of side {b.side!r} conflicts "
                            f"with the {other} {comp!r} that boundary[{j}] prescribes there; "
                            "give each component of a side once"
                        )
                    held[b.side, comp] = (i, kind)

    def spacing(self) -> float:
        """Lattice spacing [m]."""
        g = self.geometry
        return g.length / (g.n - 1) if g.kind == "bar" else g.width / (g.nx - 1)

    @property
    def hypothesis(self) -> str:
        """``uniaxial_stress`` or ``uniaxial_strain`` (a bar), ``plane_stress``
        or ``plane_strain``."""
        return self.geometry.hypothesis

    def wave_speed(self) -> float:
        """Fastest elastic wave speed of the material in this geometry [m/s]."""
        p = self._parameters
        return wave_speed(p.E, p.nu, p.density, 1 if self.geometry.kind == "bar" else 2,
                          self.hypothesis)

    def steps(self) -> tuple[int, float]:
        """``(n_steps, dt)``: the uniform step, at most the requested one
        (``time.dt``, or ``time.cfl * spacing / wave speed``), that reaches
        ``time.end`` exactly in ``n_steps`` steps."""
        n = max(1, math.ceil(self.time.end / self.requested_dt() - 1e-9))
        return n, self.time.end / n

    def requested_dt(self) -> float:
        """``time.dt``, or ``time.cfl * spacing / wave speed`` [s]."""
        t = self.time
        return t.dt if t.dt is not None else t.cfl * self.spacing() / self.wave_speed()

    def _coupling_ratio(self) -> float:
        """``D_xy / D_xx`` of the elastic matrix in 2D: nu in plane stress,
        nu / (1 - nu) in plane strain (the limits of ``free_side = "follow"``
        and of ``hourglass_strain`` are in it)."""
        nu = self._parameters.nu
        return nu / (1.0 - nu) if self.hypothesis == "plane_strain" else nu

    def _explicit_strain_kappa(self) -> float:
        """``[numerics] hourglass_strain`` as the case file gives it, 0 for "auto"."""
        k = self.numerics.hourglass_strain
        return 0.0 if k == "auto" else float(k)

    @property
    def tangential_fit(self) -> str:
        """``[numerics] tangential_gradient`` as this case runs it
        (:func:`tsph_core.boundary.compile_boundary`): "linear" and
        "quadratic" as given; "auto" resolved to "free", the quadratic fit on
        the sides that prescribe no velocity component, on a 2D lattice that
        has such a side, with the boundary closure, h_factor 1, free_side
        "momentum", no hourglass control, ``D_xy / D_xx <=``
        :data:`STRAIN_QUADRATIC_RATIO_MAX`, the hourglass-strain control on
        and filter_strength >= :data:`STRAIN_FILTER_MIN` (where the fit is
        measured stable), and to "linear" otherwise.  Without the control the
        fit grows on small lattices (symmetry, fixed base, free right and top
        sides, 9 x 9 to 12 x 12 at the default filter, by up to 7.2e-5 a step
        at cfl 0.9), and with the filter off on every lattice measured
        (docs/stability.md, "The free-side fit")."""
        n = self.numerics
        if n.tangential_gradient != "auto":
            return n.tangential_gradient
        held = {b.side for b in self.boundary if b.velocity}
        controlled = (self._explicit_strain_kappa() if n.hourglass_strain != "auto"
                      else self._auto_strain_kappa(STRAIN_RATIO_MAX)) > 0
        on = (self._measured_lattice() and n.boundary_closure
              and bool(set(CASE_SIDES[2]) - held)
              and self._coupling_ratio() <= STRAIN_QUADRATIC_RATIO_MAX
              and controlled and n.filter_strength >= STRAIN_FILTER_MIN)
        return "free" if on else "linear"

    def _measured_lattice(self) -> bool:
        """A 2D lattice at h_factor 1 with free_side "momentum" and no
        hourglass control: where the hourglass-strain control and the
        free-side fit were measured (:attr:`strain_kappa`,
        :attr:`tangential_fit`)."""
        n = self.numerics
        return (self.geometry.kind != "bar" and abs(n.h_factor - 1.0) <= 1e-12
                and n.free_side == "momentum" and not n.hourglass)

    @property
    def strain_kappa(self) -> float:
        """The hourglass-strain control's kappa this case runs with:
        ``[numerics] hourglass_strain``, "auto" resolved to 0.3 for a model
        without a source term on a 2D lattice where the control is measured
        stable (h_factor 1, ``D_xy / D_xx <=`` :data:`STRAIN_RATIO_MAX`, or
        :data:`STRAIN_QUADRATIC_RATIO_MAX` with a quadratic tangential fit,
        no hourglass control, free_side "momentum", a Courant number of at
        most :data:`STRAIN_CFL_MAX`) and held in both directions (a velocity
        component x and y prescribed on some side: the control's stress at
        the virtual particles by a free side exerts a net force, which a
        floating body does not react), and to 0 otherwise.  Below
        filter_strength :data:`STRAIN_FILTER_MIN`, the filter off included,
        it needs ``D_xy / D_xx <=`` :data:`STRAIN_QUADRATIC_RATIO_MAX`: there
        the held body's one-step map with the control grows by at most
        4.8e-6 a step (plane strain nu 0.44), where without it the scheme
        grows by up to 1.9e-4, and the control is what holds the corner mode
        (docs/stability.md, "Without the filter")."""
        if self.numerics.hourglass_strain != "auto":
            return float(self.numerics.hourglass_strain)
        return self._auto_strain_kappa(STRAIN_QUADRATIC_RATIO_MAX if self.tangential_fit != "linear"
                                       else STRAIN_RATIO_MAX)

    def _auto_strain_kappa(self, ratio_max: float) -> float:
        """"auto"'s kappa (:attr:`strain_kappa`) with the coupling-ratio
        limit ``ratio_max`` of the tangential fit it runs with."""
        n = self.numerics
        if n.filter_strength < STRAIN_FILTER_MIN:
            ratio_max = min(ratio_max, STRAIN_QUADRATIC_RATIO_MAX)
        on = (self._measured_lattice() and not self._model.has_source
              and self._coupling_ratio() <= ratio_max
              and self.wave_speed() * self.steps()[1] / self.spacing() <= STRAIN_CFL_MAX + 1e-9
              and self._held())
        return STRAIN_KAPPA_MAX if on else 0.0

    def _check_time(self, force: bool) -> None:
        """The Courant number and h_factor within the stable map, the step
        count within ``time.max_steps``."""
        t, c, d = self.time, self.wave_speed(), self.spacing()
        if not math.isfinite(c):
            raise ValueError("material: the wave speed sqrt(E / (rho (1 - nu^2))) is not a "
                             "finite number")
        dt = self.requested_dt()
        n = t.end / dt
        if not n <= t.max_steps:
            raise ValueError(
                f"time: end / dt = {t.end:.4g} s / {dt:.4g} s = {n:.3g} steps, above "
                f"time.max_steps = {t.max_steps:,}; check the end time and the units "
                f"(dt follows from the wave speed {c:.4g} m/s and the spacing {d:.4g} m), "
                "or raise time.max_steps"
            )
        problems = []
        lo, hi = CFL_RANGE
        if t.dt is not None and c * t.dt / d > hi * (1 + 1e-12):
            problems.append(
                f"time.dt = {t.dt:.4g} s is above the stable limit {hi * d / c:.4g} s: "
                f"its Courant number c dt / spacing is {c * t.dt / d:.3g} > {hi} "
                f"(c = {c:.4g} m/s, spacing {d:.4g} m)")
        if t.dt is not None and c * t.dt / d < lo * (1 - 1e-12):
            problems.append(
                f"time.dt = {t.dt:.4g} s is below the measured range: its Courant number "
                f"c dt / spacing is {c * t.dt / d:.3g} < {lo} (c = {c:.4g} m/s, spacing "
                f"{d:.4g} m)")
        if t.dt is None and t.cfl > hi:
            problems.append(f"time.cfl = {t.cfl:g} is above the stable limit {hi}")
        if t.dt is None and t.cfl < lo:
            problems.append(f"time.cfl = {t.cfl:g} is below the measured range [{lo}, {hi}]")
        if self.numerics.hourglass:
            from .hourglass import LAMBDA_MAX, OMEGA_DT_MAX

            omega_dt = math.sqrt(self.numerics.hourglass * LAMBDA_MAX) * c * dt / d
            if omega_dt > OMEGA_DT_MAX:
                problems.append(
                    f"numerics.hourglass = {self.numerics.hourglass:g} at Courant number "
                    f"{c * dt / d:.3g}: the control's stiffest pattern would turn by "
                    f"omega dt = {omega_dt:.3g} per step, above {OMEGA_DT_MAX} (the splitting "
                    f"is unstable beyond 2); lower numerics.hourglass to "
                    f"{OMEGA_DT_MAX ** 2 / (LAMBDA_MAX * (c * dt / d) ** 2):.3g} or the "
                    "Courant number")
        if (self._explicit_strain_kappa() and self.numerics.filter_strength < STRAIN_FILTER_MIN
                and not (self._held() and self._coupling_ratio() <= STRAIN_QUADRATIC_RATIO_MAX)):
            problems.append(
                f"numerics.hourglass_strain with numerics.filter_strength = "
                f"{self.numerics.filter_strength:g}: below filter_strength "
                f"{STRAIN_FILTER_MIN:g} the control is measured stable on a body held in x and "
                f"in y with D_xy / D_xx <= {STRAIN_QUADRATIC_RATIO_MAX:g} only (plane strain "
                "nu <= 0.44); on a floating body its one-step map grows by 2.2e-5 a step at 0.05 "
                "and 1.7e-4 with the filter off (free sides, cfl 0.1), and at plane strain nu "
                "0.46 by 3.0e-4 with the filter off (fixed base and top, free sides)")
        if self._explicit_strain_kappa() and abs(self.numerics.h_factor - 1.0) > 1e-12:
            problems.append(
                f"numerics.hourglass_strain with numerics.h_factor = "
                f"{self.numerics.h_factor:g}: the control is measured stable at h_factor 1 "
                "only (its one-step map grows by 0.13 a step at h_factor 0.9, cfl 0.7, and "
                "by 0.05 at 0.8, cfl 0.6); use h_factor = 1")
        lo, hi = H_FACTOR_RANGE
        if not lo <= self.numerics.h_factor <= hi:
            problems.append(f"numerics.h_factor = {self.numerics.h_factor:g} is outside the "
                            f"measured stable range [{lo}, {hi}]")
        for message in problems:
            if not force:
                raise ValueError(message + " (docs/stability.md); --force runs it anyway")
            warnings.warn(message + ": forced, outside the measured stable region "
                          "(docs/stability.md)", StabilityWarning, stacklevel=2)

    @property
    def model(self):
        """The model class."""
        return self._model

    @property
    def parameters(self):
        """The model's validated ``Parameters`` instance."""
        return self._parameters


#: a location step that names a branch of a union (``float``,
#: ``tagged-union[...]``, ``function-after[...]``), not a key of the case file
_BRANCH = re.compile(r"^(float|int|str|bool|none|list|dict)$|^[\w-]+\[|^function-")
#: errors that say only "this branch of the union does not take this type"
_TYPE_MISMATCH = {"float_type", "int_type", "string_type", "bool_type", "dict_type",
                  "model_type", "model_attributes_type", "list_type", "tuple_type"}


def validation_message(exc: ValidationError) -> str:
    """One line per problem, ``location: message``.  Of the errors of a union's
    branches at one location, only those of the branch the input's type
    selects are kept: a NaN given for a load is "not a finite number", not
    also "not a valid dictionary"."""
    groups: dict[str, list[dict]] = {}
    for e in exc.errors():
        loc = ".".join(str(x) for x in e["loc"] if not _BRANCH.match(str(x)))
        groups.setdefault(loc, []).append(e)
    parts = []
    for loc, errors in groups.items():
        specific = [e for e in errors if e["type"] not in _TYPE_MISMATCH]
        if not specific and any(other.startswith(f"{loc}.") for other in groups):
            continue  # another branch went deeper: its error is the one that applies
        specific = specific or errors[:1]
        for e in specific:
            msg = e["msg"].removeprefix("Value error, ")
            parts.append(f"{loc}: {msg}" if loc else msg)
    return "; ".join(dict.fromkeys(parts))


class OverrideError(ValueError):
    """A ``--set KEY=VALUE`` that names no key of the case, or is malformed."""


def _key_path(key: str) -> list[str | int]:
    """``"boundary[2].velocity.y"`` -> ``["boundary", 2, "velocity", "y"]``."""
    out: list[str | int] = []
    for part in key.split("."):
        name, _, rest = part.partition("[")
        if not name and not out:
            raise OverrideError(f"{key}: a key starts with a section name, e.g. time.end")
        if name:
            out.append(name)
        while rest:
            index, sep, rest = rest.partition("]")
            if not sep or not index.isdigit():
                raise OverrideError(f"{key}: an index is written [N], N a whole number")
            out.append(int(index))
            rest = rest.removeprefix("[")
    if not out or any(k == "" for k in out):
        raise OverrideError(f"{key}: empty key")
    return out


def _value(raw: str):
    """A TOML value (``0.02``, ``true``, ``[1, 2]``, ``{ kind = "ramp", ... }``,
    ``"text"``); anything else is taken as a string (``linear_elastic``)."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def _model_at(cls, node):
    """The pydantic model class a field annotation ``cls`` holds for the data
    ``node`` (a union resolved by its ``kind``), or None."""
    import typing

    origin = typing.get_origin(cls)
    if origin is Annotated:
        return _model_at(typing.get_args(cls)[0], node)
    if origin in (Union, types.UnionType):
        models = [m for m in (_model_at(a, node) for a in typing.get_args(cls)) if m]
        kind = node.get("kind") if isinstance(node, dict) else None
        for m in models:
            f = m.model_fields.get("kind")
            if f is not None and kind in typing.get_args(f.annotation):
                return m
        return models[0] if len(models) == 1 else None
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return cls
    return None


def _keys_at(data: dict, path: list) -> list[str] | None:
    """The keys the case accepts in the table at ``path`` of ``data`` (str
    keys, int list indices), or None where that is open (a table of
    components, a load) or not known."""
    import typing

    cls, node = Case, data
    for k in path:
        if isinstance(k, int):
            node = node[k] if isinstance(node, list) and k < len(node) else {}
            continue
        if cls is None or cls is Material or k not in cls.model_fields:
            return None
        node = node.get(k, {}) if isinstance(node, dict) else {}
        ann = cls.model_fields[k].annotation
        if typing.get_origin(ann) is list:
            ann = typing.get_args(ann)[0]  # the entries' model; an index follows
        cls = _model_at(ann, node)
    if cls is Material:
        try:
            model = registry.load(node.get("model", ""))
        except registry.ModelError:
            return None
        return ["model"] + [f.alias or n for n, f in model.Parameters.model_fields.items()]
    return list(cls.model_fields) if cls is not None else None


def _dotted(path) -> str:
    return "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path).lstrip(".")


def _check_key(data, where, node, k, key) -> None:
    """``k`` must be a key the case accepts in the table ``node`` at ``where``."""
    known = _keys_at(data, where)
    if known is not None and k not in known:
        raise OverrideError(f"{key}: unknown key {k!r}; valid keys of "
                            f"{_dotted(where) or 'the case'}: {', '.join(known)}")
    if not isinstance(node, dict):
        raise OverrideError(f"{key}: {_dotted(where)} is not a table")


def set_key(data: dict, key: str, value) -> dict:
    """Set the dotted ``key`` of the raw case ``data`` to ``value`` (a parsed
    TOML value), in place, before validation.  Keys are dotted, with ``[N]``
    for the N-th (from 0) entry of a list: ``time.end``, ``material.gamma``,
    ``boundary[2].velocity.y``.  Raises :class:`OverrideError` naming the key
    and the valid ones."""
    key = key.strip()
    path = _key_path(key)
    node, where = data, []
    for k in path[:-1]:
        if isinstance(k, int):
            if not isinstance(node, list) or k >= len(node):
                count = len(node) if isinstance(node, list) else 0
                raise OverrideError(f"{key}: {_dotted(where)} has {count} entries"
                                    + (f", [0] to [{count - 1}]" if count else ""))
            node = node[k]
        else:
            _check_key(data, where, node, k, key)
            node = node.setdefault(k, {})
        where.append(k)
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise OverrideError(f"{key}: no entry [{last}] there")
    else:
        _check_key(data, where, node, last, key)
    node[last] = value
    return data


def apply_overrides(data: dict, overrides) -> dict:
    """Apply each ``KEY=VALUE`` string of ``overrides`` (``--set``) to the raw
    case ``data`` with :func:`set_key`, the value in TOML syntax:
    ``time.end=0.02``, ``material.gamma=2``,
    ``boundary[2].velocity.y={ kind = "ramp", value = -2.0, t0 = 0.05 }``."""
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise OverrideError(f"--set {item!r}: expected KEY=VALUE, e.g. time.end=0.02")
        try:
            set_key(data, key, _value(raw.strip()))
        except OverrideError as exc:
            raise OverrideError(f"--set {exc}") from None
    return data


def read_data(path: str | Path, overrides=()) -> dict:
    """The raw (unvalidated) data of a TOML or ``.json`` case file, with the
    ``overrides`` applied."""
    path = Path(path)
    text = path.read_text()
    data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    return apply_overrides(data, overrides)


def load_case(path: str | Path, force: bool = False, overrides=()) -> Case:
    """Read and validate a TOML (or ``.json``) case file.

    ``output.file`` defaults to the file's stem with ``.nc``.  ``force``
    accepts a Courant number or ``h_factor`` outside the measured stable
    region, with a :class:`StabilityWarning`.  ``overrides`` are
    ``KEY=VALUE`` strings (:func:`apply_overrides`).
    """
    path = Path(path)
    data = read_data(path, overrides)
    case = Case.model_validate(data, context={"force": force})
    if case.output.file is None:
        case.output.file = path.with_suffix(".nc").name
    return case
