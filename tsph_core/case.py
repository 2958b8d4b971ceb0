"""The case file: a pydantic v2 description of a scene, read from TOML or JSON.

Units are SI throughout (m, s, kg, Pa, m/s).  The material section names a
model (an entry point of ``tsph.models`` or ``module:Class``); its other keys
are validated by that model's own ``Parameters`` class.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    model_validator,
)

from . import contract, registry
from .loads import Load


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class BarGeometry(_Strict):
    """1D bar on [0, length], uniaxial stress."""

    kind: Literal["bar"]
    length: float = Field(gt=0, description="bar length [m]")
    n: int = Field(ge=3, description="number of real particles, ends included")


class RectangleGeometry(_Strict):
    """2D rectangle [0, width] x [0, height], plane stress, square lattice."""

    kind: Literal["rectangle"]
    width: float = Field(gt=0, description="width along x [m]")
    height: float = Field(gt=0, description="height along y [m]")
    nx: int = Field(ge=3, description="real particles along x, sides included")
    ny: int = Field(ge=3, description="real particles along y, sides included")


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
    end: float = Field(gt=0, description="end time [s]; reached exactly")
    cfl: float = Field(
        default=0.5, gt=0, le=0.9,
        description="Courant number: dt = cfl * spacing / wave speed [-]",
    )
    dt: float | None = Field(
        default=None, gt=0, description="fixed time step [s]; overrides cfl if given"
    )


class Numerics(_Strict):
    h_factor: float = Field(
        default=1.0, ge=0.8, le=1.5,
        description="smoothing length h = h_factor * spacing [-]; support is 2h.  Only 1.0 "
        "is measured stable for every boundary set and cfl with the default filter (1.2 "
        "grows about 1.5e-5 per step in 1D at cfl 0.1; docs/numerics.md)",
    )
    filter_strength: float = Field(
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
    source_substep_limit: float = Field(
        default=1.0, gt=0, le=1.5,
        description="largest lambda*h of one explicit source substep, lambda the local "
        "relaxation rate; particles with lambda*dt above it are sub-cycled [-]",
    )
    source_coupling: Literal["split", "taylor"] = Field(
        default="split",
        description="how the viscoplastic source enters the step: 'split' (Strang "
        "splitting: pointwise relaxation of the real particles for dt/2 before and after "
        "the elastic two-step update) or 'taylor' (inside the Taylor steps, seed eqs. 12-13; "
        "backend 'reference' only)",
    )
    backend: Literal["compiled", "reference"] = Field(
        default="compiled",
        description="'compiled': the fused, threaded Numba step with per-particle source "
        "integration from the model's kernel (tsph_core/fused.py); 'reference': the NumPy "
        "implementation, kept as the oracle the compiled one is tested against",
    )
    threads: int | None = Field(
        default=None, ge=1,
        description="Numba threads for the compiled backend; default all cores. A fixed "
        "count gives bit-identical results from run to run [-]",
    )

    @model_validator(mode="after")
    def _coupling_on_backend(self):
        if self.source_coupling == "taylor" and self.backend == "compiled":
            raise ValueError("source_coupling = 'taylor' runs on backend = 'reference' only; "
                             "set backend = \"reference\"")
        return self


class InitialStress(_Strict):
    xx: float = Field(default=0.0, description="initial sigma_xx [Pa], tension positive")
    yy: float = Field(default=0.0, description="initial sigma_yy [Pa] (2D only)")
    xy: float = Field(default=0.0, description="initial sigma_xy [Pa] (2D only)")


class Initial(_Strict):
    """Uniform initial state; velocity starts at zero."""

    stress: InitialStress = Field(default_factory=InitialStress,
                                  description="uniform initial stress [Pa]")


class Probe(_Strict):
    name: str = Field(min_length=1, description="probe name, used as its coordinate label")
    at: list[float] = Field(min_length=1, max_length=2,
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
    field_interval: float | None = Field(
        default=None, gt=0,
        description="simulated time between field snapshots [s]; default: end / 10. "
        "The initial and final states are always written",
    )
    probes: list[Probe] = Field(default_factory=list, description="point probes")
    probe_interval: float | None = Field(
        default=None, gt=0, description="simulated time between probe samples [s]; default: every step"
    )
    history: bool = Field(
        default=True,
        description="record global series: energies, external work, dt, viscoplastic "
        "dissipation and the largest value of each state variable",
    )
    history_interval: float | None = Field(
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
    def _resolve(self):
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
            contract.probe(cls, self._parameters)
        except contract.ModelContractError as exc:
            raise ValueError(f"material.model: {exc}") from None
        self._model = cls
        bar = self.geometry.kind == "bar"
        sides = ("left", "right") if bar else ("left", "right", "bottom", "top")
        if bar and (self.initial.stress.yy or self.initial.stress.xy):
            raise ValueError("initial.stress: a bar has only the component xx")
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
        for b in self.boundary:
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
        return self

    @property
    def model(self):
        """The model class."""
        return self._model

    @property
    def parameters(self):
        """The model's validated ``Parameters`` instance."""
        return self._parameters


def load_case(path: str | Path) -> Case:
    """Read and validate a TOML (or ``.json``) case file.

    ``output.file`` defaults to the file's stem with ``.nc``.
    """
    path = Path(path)
    text = path.read_text()
    data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    case = Case.model_validate(data)
    if case.output.file is None:
        case.output.file = path.with_suffix(".nc").name
    return case
