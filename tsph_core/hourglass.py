r"""Hourglass control: stiffness for the patterns the virtual particles cannot see.

On the square lattice with centroid virtual particles, the real -> virtual
interpolation ``N_rv`` annihilates every pattern that alternates along a
lattice line, ``(-1)^i g(j)`` and ``g(i) (-1)^j`` for any ``g``; the
corrected weights at an interior centroid are symmetric in x and in y.  The
stored stress is updated from ``G_vr`` of the interpolated velocity, so a
displacement in that family produces no stress: it has no stiffness.  The
step-1 gradient ``G_rv`` sees these patterns, except the checkerboard
``(-1)^(i+j)``, but only in the dt/2 Lax-Wendroff terms, which damp their
velocity (tests/test_operators.py).  Along a free side next to a fixed or
loaded corner, the singular corner field drives an odd-even zig-zag of u_x
up the side of the soil sample.  It is 9-16 times the finite-element value
next to the corner, and grows in time and with refinement (docs/numerics.md).

The control is a stiffness on the part of the displacement that the round
trip real -> virtual -> real does not reproduce.  With ``P = N_vr N_rv`` and
``H = I - P`` (``H`` annihilates linear fields, and is the identity on
patterns ``N_rv`` cannot see), it stores the energy

    E_hg = 1/2 kappa rho (c/d)^2 sum_i V_i |(H u)_i|^2,

``c`` the P-wave speed and ``d`` the lattice spacing, and adds to the
momentum balance its force

    rho V_i a_i = -dE_hg/du_i,   a = -kappa (c/d)^2 V^-1 H^T V H u.

For a smooth field ``H u = O(d^2 grad^2 u)``, so the force is
``O(kappa c^2 d^2 grad^4 u)``: a second-order perturbation, which leaves the
order of the scheme unchanged.  The hourglass family has ``H u = u`` and
gains the frequency ``sqrt(kappa) c / d``.  The finite-element solution
of the soil sample, sampled at the particles, has ``|H u|`` below 1 mm next
to the singular corner where the uncontrolled scheme has 30-44 mm, so the
control acts on the spurious family and barely on the physical field.
Following Flanagan & Belytschko (1981, IJNME 17) for finite elements and
Ganzenmüller (2015, CMAME 286) for total-Lagrangian SPH, it is a stiffness
rather than a viscosity: a viscous control (and the fourth-order filter is
one) lets a mode that the loading keeps pushing drift without bound.

**Status: a study tool, off by default.**  With kappa = 3 the corner
column of the elastic soil sample comes within 12-18 % of the FE solution
at 21 x 41 and 41 x 81, but the linear step then grows by 1e-5 to 6e-4 per
step whenever a side has a prescribed velocity (docs/numerics.md,
"Boundary odd-even modes").  ``StepOptions.hourglass`` is therefore not in
the case file.  :func:`build` is still used by every run: ``H`` measures
the spurious-mode energy (:func:`tsph_core.energy.spurious`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .operators import Operator


def _matrix(op: Operator) -> sp.csr_matrix:
    return sp.csr_matrix((op.interp, op.indices, op.indptr), shape=(op.n_target, op.n_source))


@dataclass(frozen=True)
class Hourglass:
    """``H = I - N_vr N_rv`` and, when the control is on, ``K = V^-1 H^T V H``
    on the real particles (sparse)."""

    residual: sp.csr_matrix           # H
    stiffness: sp.csr_matrix | None   # K (None: control off)
    volume: np.ndarray                # V, real-particle volumes

    def modes(self, f: np.ndarray) -> np.ndarray:
        """``H f``: the part of ``f`` (n, ncomp) the round trip does not reproduce."""
        return self.residual @ f

    def acceleration(self, u: np.ndarray, kappa: float, c: float, d: float) -> np.ndarray:
        """``-kappa (c/d)^2 K u`` [m/s^2] for the displacement ``u`` (n, dim)."""
        return -(kappa * (c / d) ** 2) * (self.stiffness @ u)

    def energy(self, u: np.ndarray, kappa: float, c: float, d: float, density: float) -> float:
        """``E_hg = 1/2 kappa rho (c/d)^2 sum V |H u|^2`` [J/m in 2D, J/m^2 in 1D]."""
        hu = self.residual @ u
        return 0.5 * kappa * density * (c / d) ** 2 * float(np.sum(self.volume[:, None] * hu**2))


def build(rv: Operator, vr: Operator, volume: np.ndarray, stiffness: bool = True) -> Hourglass:
    """The hourglass operators of a scene from its step-1 (``rv``) and step-2
    (``vr``) interpolations and the real-particle volumes (built once);
    ``stiffness=False`` leaves out ``K``, which only the control uses."""
    n = volume.size
    h = (sp.identity(n, format="csr") - _matrix(vr) @ _matrix(rv)).tocsr()
    h.eliminate_zeros()
    k = (sp.diags(1.0 / volume) @ h.T @ sp.diags(volume) @ h).tocsr() if stiffness else None
    return Hourglass(h, k, np.asarray(volume, dtype=float))
