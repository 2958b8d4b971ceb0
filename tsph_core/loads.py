"""Time functions of prescribed boundary values (SI units of the quantity).

Each class is both the case file's validated ``{ kind = ... }`` table (its
fields and their descriptions are the schema of docs/case-file.md) and the
function ``f(t)`` the integrators call: one place for each formula.
"""
from __future__ import annotations

from bisect import bisect_right
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from .model import Real


class _Load(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ConstantLoad(_Load):
    """f(t) = value."""

    kind: Literal["constant"]
    value: Real = Field(description="value [SI unit of the quantity]")

    def __call__(self, t: float) -> float:
        return self.value


class RampLoad(_Load):
    """f(t) = value * min(t / t0, 1): linear from 0 to ``value`` at ``t0``, then held."""

    kind: Literal["ramp"]
    value: Real = Field(description="value reached at t0 and held [SI]")
    t0: Real = Field(gt=0, description="ramp time [s]")

    def __call__(self, t: float) -> float:
        return self.value * min(max(t, 0.0) / self.t0, 1.0)


class PulseLoad(_Load):
    """f(t) = value * sin^2(pi t / duration) for 0 <= t < duration, else 0."""

    kind: Literal["pulse"]
    value: Real = Field(description="peak value of value*sin^2(pi t/duration) [SI]")
    duration: Real = Field(gt=0, description="pulse duration [s]")

    def __call__(self, t: float) -> float:
        if 0.0 <= t < self.duration:
            return self.value * np.sin(np.pi * t / self.duration) ** 2
        return 0.0


class TableLoad(_Load):
    """Piecewise-linear interpolation of (t, value) pairs, held constant outside."""

    kind: Literal["table"]
    t: tuple[Real, ...] = Field(min_length=2, description="times, increasing [s]")
    values: tuple[Real, ...] = Field(min_length=2, description="values at those times [SI]")

    @model_validator(mode="after")
    def _check(self):
        if len(self.t) != len(self.values):
            raise ValueError("t and values must have the same length")
        if any(b <= a for a, b in zip(self.t, self.t[1:])):
            raise ValueError("t must be strictly increasing")
        return self

    def __call__(self, t: float) -> float:
        """``np.interp(t, self.t, self.values)``, by bisection of the tuples:
        np.interp converted both tuples to arrays on every call, 0.54 ms a
        call for a table of 10,001 rows, more than an elastic step of 4,005
        particles (benchmarks/setups.py's plane_wave with a table pulse)."""
        ts, vs = self.t, self.values
        j = bisect_right(ts, t) - 1
        if j < 0:
            return float(vs[0])
        if j >= len(ts) - 1:
            return float(vs[-1])
        return float(vs[j] + (vs[j + 1] - vs[j]) * (t - ts[j]) / (ts[j + 1] - ts[j]))


#: a prescribed value in a case file: a number (constant) or one of the tables above
Load = Union[
    Real,
    Annotated[
        Union[ConstantLoad, RampLoad, PulseLoad, TableLoad], Field(discriminator="kind")
    ],
]


def build_load(spec):
    """The time function of a case file's load: a number is a constant."""
    return ConstantLoad(kind="constant", value=float(spec)) if isinstance(spec, (int, float)) else spec
