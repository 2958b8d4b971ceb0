"""Time functions for prescribed boundary values (SI units of the quantity)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Constant:
    """f(t) = value."""

    value: float

    def __call__(self, t: float) -> float:
        return self.value


@dataclass(frozen=True)
class Ramp:
    """f(t) = value * min(t / t0, 1): linear from 0 to ``value`` at ``t0``, then held."""

    value: float
    t0: float

    def __call__(self, t: float) -> float:
        return self.value * min(max(t, 0.0) / self.t0, 1.0)


@dataclass(frozen=True)
class Pulse:
    """f(t) = value * sin^2(pi t / duration) for 0 <= t < duration, else 0."""

    value: float
    duration: float

    def __call__(self, t: float) -> float:
        if 0.0 <= t < self.duration:
            return self.value * np.sin(np.pi * t / self.duration) ** 2
        return 0.0


@dataclass(frozen=True)
class Table:
    """Piecewise-linear interpolation of (t, value) pairs, held constant outside."""

    t: tuple[float, ...]
    values: tuple[float, ...]

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.t, self.values))
