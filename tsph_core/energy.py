"""Energy accounting and diagnostics on the real particles.

Quadrature is by the real-particle volumes (trapezoidal weights).  In 1D the
energies are per unit cross-section area (J/m^2), in plane stress per unit
thickness (J/m).
"""
from __future__ import annotations

import numpy as np


def kinetic(volume: np.ndarray, density: float, velocity: np.ndarray) -> float:
    """K = 1/2 sum_i V_i rho |v_i|^2."""
    return 0.5 * density * float(np.sum(volume * np.sum(velocity**2, axis=1)))


def strain(volume: np.ndarray, compliance: np.ndarray, stress: np.ndarray) -> float:
    """U = 1/2 sum_i V_i sigma_i . D^-1 sigma_i (elastic strain energy)."""
    return 0.5 * float(np.sum(volume * np.einsum("ik,kl,il->i", stress, compliance, stress)))


def checkerboard(nx: int, ny: int) -> np.ndarray:
    """The lattice mode (-1)^(i+j) on an nx x ny real lattice (x-fastest numbering).

    It has zero corrected interpolation and gradient at every interior
    centroid virtual particle (the zero-energy mode of docs/numerics.md).
    """
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    return ((-1.0) ** (i + j)).ravel()
