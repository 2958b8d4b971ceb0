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

from . import jitcache  # noqa: F401  (numba's cache made safe for several processes)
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
        """Interpolated values at the targets; ``f`` has shape (n_source, ncomp)
        (made contiguous, so that the kernel is compiled for one layout only)."""
        return csr_interpolate(self.indptr, self.indices, self.interp, np.ascontiguousarray(f))

    def interpolate_positive(self, f: np.ndarray) -> np.ndarray:
        """Shepard interpolation: a convex combination of the neighbours'
        values, so it keeps non-negative data non-negative and bounded by its
        neighbours (used for the increments of state variables)."""
        return csr_interpolate(self.indptr, self.indices, self.positive,
                               np.ascontiguousarray(f))

    def gradient(self, f: np.ndarray) -> np.ndarray:
        """Gradients at the targets, shape (n_target, ncomp, dim)."""
        return csr_gradient(self.indptr, self.indices, self.grad, f)


#: targets handled at once by :func:`neighbours` and :func:`build_operator`,
#: so that their temporaries (about 40 candidates and a 3 x 3 moment matrix
#: per target) stay a few tens of MB whatever the particle count
CHUNK = 32768


def neighbours(targets: np.ndarray, sources: np.ndarray, r: float):
    """For each target, the sources at distance <= r, as CSR ``(indptr,
    indices)`` with each row's indices increasing.

    A cell list: the sources are binned once in cells of side r, and each
    target looks in the 3^dim cells around its own, :data:`CHUNK` targets at
    a time (numpy, vectorised; the result equals scipy's
    ``cKDTree.query_ball_point`` with sorted rows, which
    tests/test_operators.py checks)."""
    n, dim = targets.shape
    lo = np.minimum(sources.min(axis=0), targets.min(axis=0))
    cs = np.floor((sources - lo) / r).astype(np.int64)
    span = np.maximum(cs.max(axis=0), np.floor((targets.max(axis=0) - lo) / r)).astype(np.int64) + 3

    def key(cells):
        k = np.zeros(cells.shape[0], dtype=np.int64)
        for d in range(dim):
            k = k * span[d] + (cells[:, d] + 1)
        return k

    skeys = key(cs)
    order = np.argsort(skeys, kind="stable")
    skeys = skeys[order]
    offsets = [np.asarray(o) for o in itertools.product((-1, 0, 1), repeat=dim)]
    counts, chunks = np.zeros(n, dtype=np.int64), []
    for start in range(0, n, CHUNK):
        tx = targets[start:start + CHUNK]
        ct = np.floor((tx - lo) / r).astype(np.int64)
        pairs_t, pairs_s = [], []
        for offset in offsets:
            k = key(ct + offset)
            first = np.searchsorted(skeys, k, "left")
            count = np.searchsorted(skeys, k, "right") - first
            total = int(count.sum())
            base = np.repeat(first - (np.cumsum(count) - count), count)
            pairs_t.append(np.repeat(np.arange(tx.shape[0]), count))
            pairs_s.append(order[base + np.arange(total)])
        t, src = np.concatenate(pairs_t), np.concatenate(pairs_s)
        near = np.sum((sources[src] - tx[t]) ** 2, axis=1) <= r * r
        t, src = t[near], src[near]
        o = np.lexsort((src, t))
        counts[start:start + tx.shape[0]] = np.bincount(t, minlength=tx.shape[0])
        chunks.append(src[o])
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    indices = np.concatenate(chunks) if chunks else np.zeros(0, dtype=np.int64)
    return indptr, indices.astype(np.int64)


class SingularFit(ValueError):
    """A target whose moment matrix is singular (``index``: its position in
    the chunk given to :func:`fit_weights`)."""

    def __init__(self, index: int):
        super().__init__(f"singular moment matrix at target {index}")
        self.index = index


def fit_weights(rows: np.ndarray, w: np.ndarray, basis: np.ndarray, n: int, max_cond: float):
    """The moving-least-squares weights of stored neighbours: with the basis
    ``P_J`` (rows of ``basis``) and kernel weights ``w_J`` of the neighbours
    of target ``rows[J]``, ``M = sum_J w_J P_J P_J^T`` per target and the
    coefficients ``M^-1 w_J P_J``.  Returns ``(coefficients (nnz, m), M (n, m,
    m))``; raises :class:`SingularFit` for the first target whose condition
    number is not finite or above ``max_cond``."""
    m = basis.shape[1]
    moments = np.zeros((n, m, m))
    np.add.at(moments, rows, w[:, None, None] * basis[:, :, None] * basis[:, None, :])
    cond = np.linalg.cond(moments)
    bad = np.flatnonzero(~np.isfinite(cond) | (cond > max_cond))
    if bad.size:
        raise SingularFit(int(bad[0]))
    coeff = np.linalg.solve(moments[rows], (w[:, None] * basis)[:, :, None])[:, :, 0]
    return coeff, moments


def build_operator(
    targets: np.ndarray,
    sources: np.ndarray,
    volumes: np.ndarray,
    h: float,
) -> Operator:
    """Build the corrected operator from ``sources`` (with ``volumes``) to ``targets``.

    The weights are computed :data:`CHUNK` targets at a time; each row
    depends on its own target only, so the result does not depend on the
    chunk size.  Raises ``ValueError`` naming the first target whose moment
    matrix is singular (too few non-collinear neighbours inside the support
    ``2h``).
    """
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    sources = np.atleast_2d(np.asarray(sources, dtype=float))
    dim = targets.shape[1]
    # A hair under 2h so that neighbours exactly at the support edge (W = 0)
    # are dropped by the search, not left to round-off in the kernel.
    indptr, indices = neighbours(targets, sources, SUPPORT * h * (1.0 - 1e-12))
    nnz = indices.size
    interp, grad, positive = np.empty(nnz), np.empty((nnz, dim)), np.empty(nnz)
    for start in range(0, len(targets), CHUNK):
        stop = min(start + CHUNK, len(targets))
        lo, hi = indptr[start], indptr[stop]
        cols = indices[lo:hi]
        counts = np.diff(indptr[start:stop + 1])
        rows = np.repeat(np.arange(stop - start), counts)
        rel = (sources[cols] - targets[start:stop][rows]) / h  # (nnz, dim)
        w = volumes[cols] * cubic_spline(np.linalg.norm(rel, axis=1), h, dim)
        basis = np.concatenate([np.ones((rel.shape[0], 1)), rel], axis=1)  # P_J
        try:
            coeff, moments = fit_weights(rows, w, basis, stop - start, max_cond=1e10)
        except SingularFit as exc:
            i = start + exc.index
            raise ValueError(
                f"corrected kernel is singular at target {i} (x = {targets[i].tolist()}): "
                f"{counts[exc.index]} neighbours within 2h = {SUPPORT * h:g}; increase h_factor"
            ) from None
        interp[lo:hi] = coeff[:, 0]
        grad[lo:hi] = coeff[:, 1:] / h
        positive[lo:hi] = w / moments[rows, 0, 0]
    return Operator(
        indptr=indptr,
        indices=indices,
        interp=interp,
        grad=np.ascontiguousarray(grad),
        n_source=len(sources),
        positive=positive,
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
