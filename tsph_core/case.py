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

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

from . import loads, registry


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


class ConstantLoad(_Strict):
    kind: Literal["constant"]
    value: float = Field(description="value [SI unit of the quantity]")

    def build(self):
        return loads.Constant(self.value)


class RampLoad(_Strict):
    kind: Literal["ramp"]
    value: float = Field(description="value reached at t0 and held [SI]")
    t0: float = Field(gt=0, description="ramp time [s]")

    def build(self):
        return loads.Ramp(self.value, self.t0)


class PulseLoad(_Strict):
    kind: Literal["pulse"]
    value: float = Field(description="peak value of value*sin^2(pi t/duration) [SI]")
    duration: float = Field(gt=0, description="pulse duration [s]")

    def build(self):
        return loads.Pulse(self.value, self.duration)


class TableLoad(_Strict):
    kind: Literal["table"]
    t: list[float] = Field(min_length=2, description="times, increasing [s]")
    values: list[float] = Field(min_length=2, description="values at those times [SI]")

    @model_validator(mode="after")
    def _check(self):
        if len(self.t) != len(self.values):
            raise ValueError("t and values must have the same length")
        if any(b <= a for a, b in zip(self.t, self.t[1:])):
            raise ValueError("t must be strictly increasing")
        return self

    def build(self):
        return loads.Table(tuple(self.t), tuple(self.values))


Load = Union[
    float,
    Annotated[
        Union[ConstantLoad, RampLoad, PulseLoad, TableLoad], Field(discriminator="kind")
    ],
]


def build_load(spec):
    return loads.Constant(float(spec)) if isinstance(spec, (int, float)) else spec.build()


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
        description="smoothing length h = h_factor * spacing [-]; support is 2h",
    )
    filter_strength: float = Field(
        default=0.3, ge=0.0, le=1.0,
        description="strength eps of the fourth-order filter applied each step [-]",
    )
    boundary_closure: bool = Field(
        default=True,
        description="close step-2 boundary gradients with the prescribed values; "
        "turn off only to study the unclosed scheme, which is unstable in 2D",
    )


class Material(BaseModel):
    """``model`` plus that model's parameters (validated by the model)."""

    model_config = ConfigDict(extra="allow")
    model: str = Field(description="entry-point name in tsph.models, or module:Class")


class Case(_Strict):
    """A complete tsph scene."""

    geometry: Geometry
    material: Material
    time: Time
    boundary: list[Boundary] = Field(default_factory=list)
    numerics: Numerics = Field(default_factory=Numerics)

    _model: Any = PrivateAttr(default=None)
    _parameters: Any = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _resolve(self):
        try:
            cls = registry.load(self.material.model)
        except registry.UnknownModelError as exc:
            raise ValueError(f"material.model: {exc}") from None
        params = {k: v for k, v in (self.material.model_extra or {}).items()}
        self._model = cls
        self._parameters = cls.Parameters(**params)
        sides = ("left", "right") if self.geometry.kind == "bar" else (
            "left", "right", "bottom", "top")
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
    """Read and validate a TOML (or ``.json``) case file."""
    path = Path(path)
    text = path.read_text()
    data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    return Case.model_validate(data)
