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

The spurious-mode diagnostic uses ``H = I - N_vr N_rv``, with
``P = N_vr N_rv`` the round trip real -> virtual -> real.  ``H`` annihilates
linear fields and is the identity on the patterns ``N_rv`` cannot see
(:func:`build`, :func:`tsph_core.energy.spurious`).

**The control** (``[numerics] hourglass = kappa``, off by default, 2D only)
is a stiffness on the part of the displacement that a quadratic fit from
each particle's neighbours does not reproduce.  With ``Q`` that fit (the
kernel-weighted least-squares quadratic over the real neighbours within
four lattice spacings, the particle itself left out) and ``H_q = I - Q``, it stores the
energy

    E_hg = 1/2 kappa rho (c/d)^2 sum_i V_i |(H_q u)_i|^2,

``c`` the P-wave speed and ``d`` the lattice spacing, and adds to the
momentum balance its force

    rho V_i a_i = -dE_hg/du_i,   a = -kappa (c/d)^2 V^-1 H_q^T V H_q u.

``H_q`` annihilates quadratic fields up to every boundary and corner, so for
a smooth field the force is ``O(kappa c^2 d grad^3 u)`` at the boundary rows
and smaller inside.  A stiffness built on the linear ``H`` instead is
``O(kappa c^2 grad^2 u)`` at the boundary rows, an O(1) change of the
momentum balance there, and the linear step grew by 1e-5 to 6e-4 per step
with it.  The free column's odd-even pattern has ``|H_q f| > |f|``
(tests/test_hourglass.py) and gains a frequency of about ``sqrt(kappa) c / d``.  Following Flanagan & Belytschko (1981,
IJNME 17) for finite elements and Ganzenmüller (2015, CMAME 286) for
total-Lagrangian SPH, it is a stiffness rather than a viscosity: a viscous
control (and the fourth-order filter is one) lets a mode that the loading
keeps pushing drift without bound.

It is integrated as a kick-step-kick splitting around the unchanged
two-step update (:func:`kick`): half a step of its force, the step (which
advances the displacement by the trapezoidal rule), half a step of its
force.  For the hourglass oscillator alone that is the velocity-Verlet
scheme, which conserves ``E_hg`` plus the kinetic energy for
``sqrt(kappa lambda_max(K)) c dt / d < 2``, ``K = V^-1 H_q^T V H_q``; the
case file accepts ``sqrt(kappa LAMBDA_MAX) c dt / d <= 1.8``.

What it does and does not do, measured (docs/numerics.md, "Boundary
odd-even modes"; benchmarks/hourglass.py):

* the zig-zag of u_x on the free side of the elastic soil sample is gone.
  The whole-field u_x error against finite elements falls from 0.199 to
  0.060 at 21 x 41, and from 0.083 to 0.026 at 41 x 81 (kappa = 1);
* the particles next to the singular corners still carry 1.2-2 times the
  finite-element u_x;
* it widens the mesh-limited shear bands of the seed's gamma = 20 soil, so
  it is not on by default.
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
    """``H = I - N_vr N_rv`` on the real particles (sparse), for the
    spurious-mode diagnostic."""

    residual: sp.csr_matrix           # H
    volume: np.ndarray                # V, real-particle volumes

    def modes(self, f: np.ndarray) -> np.ndarray:
        """``H f``: the part of ``f`` (n, ncomp) the round trip does not reproduce."""
        return self.residual @ f


def build(rv: Operator, vr: Operator, volume: np.ndarray) -> Hourglass:
    """The diagnostic's ``H`` of a scene from its step-1 (``rv``) and step-2
    (``vr``) interpolations and the real-particle volumes (built once)."""
    n = volume.size
    h = (sp.identity(n, format="csr") - _matrix(vr) @ _matrix(rv)).tocsr()
    h.eliminate_zeros()
    return Hourglass(h, np.asarray(volume, dtype=float))


#: support radius of the quadratic fit of the control, in lattice spacings
#: (whatever h_factor): enough non-collinear neighbours for six
#: coefficients at a corner, and one spectrum for every lattice
FIT_SUPPORT = 4.0

#: the largest eigenvalue of ``V^-1 H_q^T V H_q`` on the square lattice,
#: reached at a corner particle: 5.0877 from 9 x 9 to 41 x 81
#: (tests/test_hourglass.py checks it).  The kick-step-kick splitting is
#: stable while ``sqrt(kappa LAMBDA_MAX) c dt / d < 2``
#: (:data:`OMEGA_DT_MAX` keeps a margin)
LAMBDA_MAX = 5.09

#: the largest ``sqrt(kappa LAMBDA_MAX) c dt / d`` the case file accepts
OMEGA_DT_MAX = 1.8


def quadratic_residual(x: np.ndarray, volume: np.ndarray, spacing: float) -> sp.csr_matrix:
    """``H_q = I - Q``: ``(Q f)_i`` is the kernel-weighted least-squares
    quadratic through the values of the neighbours of particle i within
    :data:`FIT_SUPPORT` lattice spacings (i itself left out), evaluated at
    ``x_i``.

    With ``P_J = [1, r, r (x) r]`` (``r = (x_J - x_i)/h_q``, ``h_q =
    FIT_SUPPORT spacing / 2``, the six monomials up to degree 2 in 2D) and
    ``M = sum_J V_J W_J P_J P_J^T``, the weight of J is ``e_0^T M^-1 V_J W_J
    P_J`` (the same moving-least-squares form as :mod:`tsph_core.operators`,
    one degree higher).  So ``H_q`` is zero on every quadratic field, also
    at boundary and corner particles.  Raises ``ValueError`` where the fit
    is singular."""
    from .kernel import cubic_spline
    from .operators import CHUNK, SingularFit, fit_weights, neighbours

    n, dim = x.shape
    hq = 0.5 * FIT_SUPPORT * spacing
    indptr, idx = neighbours(x, x, 2.0 * hq * (1.0 - 1e-12))
    rows_all = np.repeat(np.arange(n), np.diff(indptr))
    keep = idx != rows_all
    rows_all, idx = rows_all[keep], idx[keep]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows_all, minlength=n))])
    weights = np.empty(idx.size)
    for start in range(0, n, CHUNK):
        stop = min(start + CHUNK, n)
        lo, hi = indptr[start], indptr[stop]
        rows, cols = rows_all[lo:hi] - start, idx[lo:hi]
        rel = (x[cols] - x[start + rows]) / hq
        w = volume[cols] * cubic_spline(np.linalg.norm(rel, axis=1), hq, dim)
        terms = [np.ones(rel.shape[0])] + [rel[:, a] for a in range(dim)]
        terms += [rel[:, a] * rel[:, b] for a in range(dim) for b in range(a, dim)]
        try:
            coeff, _ = fit_weights(rows, w, np.stack(terms, axis=1), stop - start, max_cond=1e12)
        except SingularFit as exc:
            i = start + exc.index
            raise ValueError(f"hourglass control: the quadratic fit is singular at particle "
                             f"{i} (x = {x[i].tolist()})") from None
        weights[lo:hi] = coeff[:, 0]
    q = sp.csr_matrix((weights, idx, indptr), shape=(n, n))
    return (sp.identity(n, format="csr") - q).tocsr()


@dataclass(frozen=True)
class Control:
    """The hourglass stiffness ``a = -kappa (c/d)^2 V^-1 H_q^T V H_q u``."""

    residual: sp.csr_matrix   # H_q
    adjoint: sp.csr_matrix    # V^-1 H_q^T V
    #: kappa (c/d)^2 [1/s^2]
    rate: float
    volume: np.ndarray

    def acceleration(self, u: np.ndarray) -> np.ndarray:
        """The control's acceleration [m/s^2] for the displacement ``u`` (n, dim)."""
        return -self.rate * (self.adjoint @ (self.residual @ u))

    def energy(self, u: np.ndarray, density: float) -> float:
        """``E_hg = 1/2 kappa rho (c/d)^2 sum V |H_q u|^2`` [J/m in 2D]."""
        hu = self.residual @ u
        return 0.5 * density * self.rate * float(np.sum(self.volume[:, None] * hu**2))


def control(x: np.ndarray, volume: np.ndarray, spacing: float, kappa: float,
            wave_speed: float) -> Control:
    """The control of strength ``kappa`` on a scene's real particles."""
    hq = quadratic_residual(x, volume, spacing)
    adjoint = (sp.diags(1.0 / volume) @ hq.T @ sp.diags(volume)).tocsr()
    return Control(hq, adjoint, kappa * (wave_speed / spacing) ** 2,
                   np.asarray(volume, dtype=float))


def kick(ctl: Control | None, boundary, t: float, tau: float, velocity: np.ndarray,
         stress: np.ndarray, displacement: np.ndarray) -> None:
    """Half of the kick-step-kick splitting: ``v += tau a(u)``, then the
    boundary values at ``t`` imposed again.  Nothing when ``ctl`` is None."""
    if ctl is None:
        return
    velocity += tau * ctl.acceleration(displacement)
    boundary.impose(t, velocity, stress)
