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

**The hourglass-strain control**, ``[numerics] hourglass_strain = kappa``
(2D lattices, h_factor 1; the default "auto" runs it at 0.3 for a model
without a source term on a held body, ``tsph_core.case.Case.strain_kappa``,
docs/numerics.md, "The defaults").  Three pieces, measured
together (docs/numerics.md, "With a cell filter on the stress, a viscosity
and a yield gate"; benchmarks/hourglass_strain.py):

* **A stress on the hourglass strain** in step 1.  At each virtual particle
  the strain the displacement has, ``sym(G_rv u)``, and the strain the
  real particles carry, ``N_rv eps``, agree for a smooth field; their
  difference ``e = sym(G_rv u) - N_rv eps`` is what the boundary odd-even
  modes leave, which ``N_rv`` does not see.  Step 1's stress gains

      sigma_half += kappa g D [e^n + (dt/2 + beta d/c) (r - N_rv N_vr r)]

  with ``r`` step 1's strain rate ``eps(G_rv v)``, ``c`` the P-wave speed,
  ``d`` the spacing, ``beta =`` :data:`STRAIN_VISCOSITY` (the term in
  ``beta`` is a viscosity on the rate's part the round trip loses) and
  ``g = clip(1 - N_rv a, 0, 1)``, ``a = 1`` at the real particles above
  yield at t^n (the yield gate: where the soil flows, a plastic strain
  incompatibility is not a mode and is not resisted).
* **The cell filter on the stress** (:func:`cell_filter`), in place of the
  fourth-order filter's stress part (the velocity keeps it): zero on every
  quadratic field up to the boundary rows, where ``(I - P)^2`` of the
  shipped filter removes part of the corner's smooth field and so undoes
  the stress above.
* The two are stable together (9 x 9 maps of the four boundary sets,
  plane stress and strain, cfl 0.1-0.9; 20,000-step runs); without the
  viscosity the free square grows by 2.8e-4 a step at cfl 0.1, and the
  case file's further limits are in docs/stability.md.

The energy balance is not exact with it: 1.0021 on the elastic half
sample at 21 x 41, falling at first order with refinement (1.0005 at
81 x 161).  The control's force on the real particles does not explain
the excess: its own work on their kinetic energy is -0.12 % of the
external work at 0.1 s, and counting it leaves 1.0033
(docs/numerics.md).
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


# -- the hourglass-strain control ([numerics] hourglass_strain; module docstring) ---

#: beta, the viscosity of the hourglass-strain control in units of d / c:
#: without it the free 9 x 9 square grows by 2.8e-4 a step at cfl 0.1 (beta 1:
#: 9.6e-5; beta 1.5: 9.0e-6; beta 2: decays; benchmarks/hourglass_strain.py)
STRAIN_VISCOSITY = 2.0



def cell_filter(scene) -> sp.csr_matrix:
    r"""The cell filter ``M`` (real -> real) of a 2D lattice whose virtual
    particles are the cell centres: the hourglass-strain control's stress
    filter is ``sigma -= eps M sigma``.

    With ``s_ck = sign((x_k - x_c)(y_k - y_c)) = +-1`` at the four corners
    k of cell c:

        g_c = 1/4 sum_k s_ck f_k          (the cell's Q4 hourglass
                                           coefficient, Flanagan &
                                           Belytschko, IJNME 17, 1981)
        h = [1/2 (I - A)]^2 g             (A: the mean over the cell's
                                           edge neighbours, 2 to 4)
        (M f)_r = 1/n_r sum_{c at r} s_cr h_c   (n_r: the cells at r)

    ``g`` is zero for linear fields and for x^2 and y^2, and the bilinear
    ``xy`` gives the same ``g`` in every cell, which ``I - A`` removes: so
    ``M`` vanishes on every quadratic field, at the boundary rows too.  The
    checkerboard ``(-1)^(i+j)`` gives ``g_c = +-1`` alternating from cell
    to cell, ``h = g`` and ``M f = f``: eigenvalue 1, damped by ``1 - eps``
    a step, as the shipped filter damps it.  The spectrum is real, in
    [0, 1] (tests/test_hourglass_strain.py).  Raises ``ValueError`` for a scene
    that is not a 2D lattice of cells with a virtual particle at each
    centre."""
    x, xv, d = scene.real.x, scene.virtual.x, scene.spacing
    if x.shape[1] != 2:
        raise ValueError("the hourglass-strain control is for 2D lattices")
    lo = x.min(axis=0)
    ij = np.rint((x - lo) / d).astype(int)
    cells = np.rint((xv - lo) / d - 0.5).astype(int)  # each cell's lower-left corner
    if (not np.allclose(x, lo + ij * d, atol=1e-9 * d)
            or not np.allclose(xv, lo + (cells + 0.5) * d, atol=1e-9 * d)):
        raise ValueError("the hourglass-strain control needs a square lattice with a virtual "
                         "particle at each cell centre")
    at = {tuple(k): n for n, k in enumerate(ij)}
    rows, cols, vals = [], [], []
    for c, (i, j) in enumerate(cells):
        for (di, dj), sign in (((0, 0), 1), ((1, 0), -1), ((0, 1), -1), ((1, 1), 1)):
            k = at.get((i + di, j + dj))
            if k is None:
                raise ValueError(f"the hourglass-strain control: virtual particle {c} "
                                 f"(x = {xv[c].tolist()}) is not the centre of four real ones")
            rows.append(c)
            cols.append(k)
            vals.append(0.25 * sign)
    g = sp.csr_matrix((vals, (rows, cols)), shape=(len(xv), len(x)))
    cell_at = {tuple(k): n for n, k in enumerate(cells)}
    rows, cols, vals = [], [], []
    for c, (i, j) in enumerate(cells):
        near = [cell_at[q] for q in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1))
                if q in cell_at]
        rows += [c] * (len(near) + 1)
        cols += [c] + near
        vals += [0.5] + [-0.5 / len(near) for _ in near]
    half = sp.csr_matrix((vals, (rows, cols)), shape=(len(xv), len(xv)))
    per_real = np.asarray((g != 0).sum(axis=0)).ravel()
    back = sp.diags(1.0 / per_real) @ (4.0 * g).T
    m = (back @ half @ half @ g).tocsr()
    m.sort_indices()
    return m


#: the signs ``s_ck`` of :func:`cell_filter` at a cell's corners, in the
#: order of :func:`cell_topology`'s columns: (0, 0), (1, 0), (0, 1), (1, 1)
CORNER_SIGNS = (1.0, -1.0, -1.0, 1.0)


def cell_topology(scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cell filter of :func:`cell_filter` without its matrix, for the
    compiled backend (:func:`tsph_core.fused.cell_correction`): ``(corners,
    neighbours, cells)``, int64 arrays with -1 for none.  ``corners[c, k]``
    is the real particle at corner k of cell c (the order of
    :data:`CORNER_SIGNS`); ``neighbours[c]`` the edge neighbours of cell c
    at (i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1); ``cells[r, k]`` the
    cell whose corner k is the real particle r.  int32: about 48 bytes a
    particle, against about 580 for the matrix (36 entries a row), and built
    without a Python loop over the cells.  Raises ``ValueError`` as
    :func:`cell_filter` does."""
    x, xv, d = scene.real.x, scene.virtual.x, scene.spacing
    if x.shape[1] != 2:
        raise ValueError("the hourglass-strain control is for 2D lattices")
    lo = x.min(axis=0)
    ij = np.rint((x - lo) / d).astype(np.int64)
    cij = np.rint((xv - lo) / d - 0.5).astype(np.int64)
    if (not np.allclose(x, lo + ij * d, atol=1e-9 * d)
            or not np.allclose(xv, lo + (cij + 0.5) * d, atol=1e-9 * d) or cij.min() < 0):
        raise ValueError("the hourglass-strain control needs a square lattice with a virtual "
                         "particle at each cell centre")
    shape = ij.max(axis=0) + 2
    real_at = np.full(shape, -1, dtype=np.int64)
    real_at[ij[:, 0], ij[:, 1]] = np.arange(len(x))
    corners = np.stack([real_at[cij[:, 0] + di, cij[:, 1] + dj]
                        for di, dj in ((0, 0), (1, 0), (0, 1), (1, 1))], axis=1)
    missing = np.flatnonzero((corners < 0).any(axis=1))
    if missing.size:
        c = int(missing[0])
        raise ValueError(f"the hourglass-strain control: virtual particle {c} "
                         f"(x = {xv[c].tolist()}) is not the centre of four real ones")
    cell_at = np.full(shape + 1, -1, dtype=np.int64)
    cell_at[cij[:, 0] + 1, cij[:, 1] + 1] = np.arange(len(xv))  # offset: i - 1 >= 0
    i, j = cij[:, 0] + 1, cij[:, 1] + 1
    neighbours = np.stack([cell_at[i + 1, j], cell_at[i - 1, j], cell_at[i, j + 1],
                           cell_at[i, j - 1]], axis=1)
    cells = np.full((len(x), 4), -1, dtype=np.int64)
    for k in range(4):
        cells[corners[:, k], k] = np.arange(len(xv))
    return tuple(a.astype(np.int32) for a in (corners, neighbours, cells))


def strain_stress(kappa: float, elastic: np.ndarray, strain: np.ndarray, rate: np.ndarray,
                  rate_lost: np.ndarray, tau: float, gate: np.ndarray | None) -> np.ndarray:
    r"""The hourglass-strain control's stress at the virtual particles,
    ``kappa g D (e + tau (r - N_rv N_vr r))`` (the section's formula), from
    the hourglass strain ``strain = e``, step 1's rate ``r``, its round trip
    ``rate_lost = N_rv N_vr r``, ``tau = dt/2 + beta d/c`` and the gate ``g``
    (None: 1).  Engineering strains, components as the stress's."""
    out = kappa * (strain + tau * (rate - rate_lost)) @ elastic.T
    if gate is not None:
        out *= gate[:, None]
    return out
