"""Corrected (linear-consistent) SPH operators between two particle sets.

The Taylor-SPH scheme needs four operators, all built once in the reference
configuration (Lagrangian kernel) and reused at every step:

* ``N_rv`` / ``G_rv``: interpolation and gradient at the *virtual* particles
  from *real*-particle data (step 1, seed eqs. 10 and 12);
* ``N_vr`` / ``G_vr``: the same at the *real* particles from *virtual*-particle
  data (step 2, seed eqs. 11 and 13).

Each is the kernel-weighted least-squares fit of a linear polynomial
(a moving-least-squares form of the corrected kernel; Bonet & Lok 1999,
Liu & Liu 2003 sec. 4.3): with ``P_J = [1, (x_J - x)/h]`` and
``M = sum_J V_J W_J P_J P_J^T``, the interpolation weight of neighbour J is
``e_0^T M^-1 V_J W_J P_J`` and the gradient weights are the remaining rows
divided by ``h``.  By construction

    sum_J N_J = 1,   sum_J N_J x_J = x,   sum_J dN_J = 0,   sum_J dN_J (x) x_J = I

hold to round-off, including at boundary particles with truncated supports.

Operators are stored in compressed sparse row form (:class:`Operator`) and
applied by the Numba kernels at the bottom of this module.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numba
import numpy as np

from .kernel import SUPPORT, cubic_spline


@dataclass(frozen=True)
class Operator:
    """Corrected interpolation and gradient from ``n_source`` to ``n_target`` points.

    ``indptr``/``indices`` are CSR row pointers and column indices;
    ``interp[k]`` is the interpolation weight and ``grad[k, :]`` the gradient
    weights of the k-th stored neighbour.
    """

    indptr: np.ndarray
    indices: np.ndarray
    interp: np.ndarray
    grad: np.ndarray
    n_source: int
    #: Shepard weights V_J W_J / sum V W: non-negative, exact for constants only
    positive: np.ndarray | None = None

    @property
    def n_target(self) -> int:
        return self.indptr.size - 1

    @property
    def dim(self) -> int:
        return self.grad.shape[1]

    def interpolate(self, f: np.ndarray) -> np.ndarray:
        """Interpolated values at the targets; ``f`` has shape (n_source, ncomp)."""
        return csr_interpolate(self.indptr, self.indices, self.interp, f)

    def interpolate_positive(self, f: np.ndarray) -> np.ndarray:
        """Shepard interpolation: a convex combination of the neighbours'
        values, so it keeps non-negative data non-negative and bounded by its
        neighbours (used for the increments of state variables)."""
        return csr_interpolate(self.indptr, self.indices, self.positive, f)

    def gradient(self, f: np.ndarray) -> np.ndarray:
        """Gradients at the targets, shape (n_target, ncomp, dim)."""
        return csr_gradient(self.indptr, self.indices, self.grad, f)


def neighbours(targets: np.ndarray, sources: np.ndarray, r: float):
    """For each target, the sources at distance <= r, as CSR ``(indptr,
    indices)`` with each row's indices increasing.

    A cell list: the sources are binned in cells of side r, and each target
    looks in the 3^dim cells around its own (numpy, vectorised; the result
    equals scipy's ``cKDTree.query_ball_point`` with sorted rows, which
    tests/test_operators.py checks)."""
    n, dim = targets.shape
    lo = np.minimum(sources.min(axis=0), targets.min(axis=0))
    cs = np.floor((sources - lo) / r).astype(np.int64)
    ct = np.floor((targets - lo) / r).astype(np.int64)
    span = np.maximum(cs.max(axis=0), ct.max(axis=0)) + 3  # room for the offsets -1, +1

    def key(cells):
        k = np.zeros(cells.shape[0], dtype=np.int64)
        for d in range(dim):
            k = k * span[d] + (cells[:, d] + 1)
        return k

    skeys = key(cs)
    order = np.argsort(skeys, kind="stable")
    skeys = skeys[order]
    pairs_t, pairs_s = [], []
    for offset in itertools.product((-1, 0, 1), repeat=dim):
        k = key(ct + np.asarray(offset))
        start = np.searchsorted(skeys, k, "left")
        count = np.searchsorted(skeys, k, "right") - start
        total = int(count.sum())
        first = np.repeat(start - (np.cumsum(count) - count), count)
        pairs_t.append(np.repeat(np.arange(n), count))
        pairs_s.append(order[first + np.arange(total)])
    t, s = np.concatenate(pairs_t), np.concatenate(pairs_s)
    near = np.sum((sources[s] - targets[t]) ** 2, axis=1) <= r * r
    t, s = t[near], s[near]
    o = np.lexsort((s, t))
    t, s = t[o], s[o]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(t, minlength=n))]).astype(np.int64)
    return indptr, s.astype(np.int64)


def build_operator(
    targets: np.ndarray,
    sources: np.ndarray,
    volumes: np.ndarray,
    h: float,
) -> Operator:
    """Build the corrected operator from ``sources`` (with ``volumes``) to ``targets``.

    Raises ``ValueError`` naming the first target whose moment matrix is
    singular (too few non-collinear neighbours inside the support ``2h``).
    """
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    sources = np.atleast_2d(np.asarray(sources, dtype=float))
    dim = targets.shape[1]
    # A hair under 2h so that neighbours exactly at the support edge (W = 0)
    # are dropped by the search, not left to round-off in the kernel.
    indptr, indices = neighbours(targets, sources, SUPPORT * h * (1.0 - 1e-12))
    counts = np.diff(indptr)
    rows = np.repeat(np.arange(len(targets)), counts)
    rel = (sources[indices] - targets[rows]) / h  # (nnz, dim)
    w = volumes[indices] * cubic_spline(np.linalg.norm(rel, axis=1), h, dim)
    basis = np.concatenate([np.ones((rel.shape[0], 1)), rel], axis=1)  # P_J
    moments = np.zeros((len(targets), dim + 1, dim + 1))
    np.add.at(moments, rows, w[:, None, None] * basis[:, :, None] * basis[:, None, :])
    cond = np.linalg.cond(moments)
    bad = np.flatnonzero(~np.isfinite(cond) | (cond > 1e10))
    if bad.size:
        i = bad[0]
        raise ValueError(
            f"corrected kernel is singular at target {i} (x = {targets[i].tolist()}): "
            f"{counts[i]} neighbours within 2h = {SUPPORT * h:g}; increase h_factor"
        )
    coeff = np.linalg.solve(moments[rows], (w[:, None] * basis)[:, :, None])[:, :, 0]
    return Operator(
        indptr=indptr,
        indices=indices,
        interp=np.ascontiguousarray(coeff[:, 0]),
        grad=np.ascontiguousarray(coeff[:, 1:] / h),
        n_source=len(sources),
        positive=w / moments[rows, 0, 0],
    )


@numba.njit(cache=True)
def csr_interpolate(indptr, indices, weights, f):
    """f_i = sum_J N_iJ f_J over the CSR neighbours of i (f: n_source x ncomp)."""
    n = indptr.size - 1
    ncomp = f.shape[1]
    out = np.zeros((n, ncomp))
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            w = weights[k]
            for c in range(ncomp):
                out[i, c] += w * f[j, c]
    return out


@numba.njit(cache=True)
def csr_gradient(indptr, indices, grad, f):
    """(grad f)_i = sum_J f_J (x) dN_iJ; returns (n_target, ncomp, dim)."""
    n = indptr.size - 1
    ncomp = f.shape[1]
    dim = grad.shape[1]
    out = np.zeros((n, ncomp, dim))
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            for c in range(ncomp):
                fc = f[j, c]
                for d in range(dim):
                    out[i, c, d] += fc * grad[k, d]
    return out


@numba.njit(cache=True)
def csr_max(indptr, indices, values):
    """max over the CSR neighbours J of i of values[J] (0 for no neighbours)."""
    n = indptr.size - 1
    out = np.zeros(n)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            v = values[indices[k]]
            if v > out[i]:
                out[i] = v
    return out
