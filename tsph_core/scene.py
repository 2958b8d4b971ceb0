"""Particle sets of a scene: real particles, virtual particles, volumes, sides.

* 1D bar on [0, L]: ``n`` real particles including both ends, virtual
  particles at the ``n - 1`` midpoints.
* 2D rectangle [0, width] x [0, height]: ``nx * ny`` real particles on a
  lattice that includes the boundary, virtual particles at the
  ``(nx - 1)(ny - 1)`` cell centroids (21 x 41 real -> 800 virtual).

Volumes are quadrature weights: a virtual particle owns its cell; a real
particle owns the trapezoidal-rule weight (half on a side, a quarter at a
corner), so both sets integrate constants and linear fields exactly over the
body.  Real particles are numbered x-fastest: ``i + nx * j``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .operators import Operator, build_operator

SIDES = {1: ("left", "right"), 2: ("left", "right", "bottom", "top")}

#: outward unit normal of each named side
NORMALS = {
    "left": (-1.0, 0.0),
    "right": (1.0, 0.0),
    "bottom": (0.0, -1.0),
    "top": (0.0, 1.0),
}


@dataclass
class ParticleSet:
    """Positions ``x`` (n, dim) in the reference configuration and volumes ``volume`` (n,)."""

    x: np.ndarray
    volume: np.ndarray

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        return self.x.shape[1]


@dataclass
class Scene:
    """Real and virtual particles, their named sides and the four operators."""

    real: ParticleSet
    virtual: ParticleSet
    sides: dict[str, np.ndarray]
    #: boundary length (2D) or 1 (1D) carried by each side particle, for tractions
    side_weights: dict[str, np.ndarray]
    spacing: float
    h: float
    rv: Operator = field(repr=False)  # real -> virtual (step 1)
    vr: Operator = field(repr=False)  # virtual -> real (step 2)

    @property
    def dim(self) -> int:
        return self.real.dim


def _trapezoid(n: int, d: float) -> np.ndarray:
    w = np.full(n, d)
    w[[0, -1]] = 0.5 * d
    return w


def bar(length: float, n: int, h_factor: float) -> Scene:
    """1D bar of ``n`` real particles on [0, length]."""
    if n < 3:
        raise ValueError("a bar needs at least 3 real particles")
    d = length / (n - 1)
    xr = np.linspace(0.0, length, n)[:, None]
    xv = 0.5 * (xr[1:] + xr[:-1])
    real = ParticleSet(xr, _trapezoid(n, d))
    virtual = ParticleSet(xv, np.full(n - 1, d))
    sides = {"left": np.array([0]), "right": np.array([n - 1])}
    weights = {"left": np.ones(1), "right": np.ones(1)}
    return _assemble(real, virtual, sides, weights, d, h_factor)


def rectangle(width: float, height: float, nx: int, ny: int, h_factor: float) -> Scene:
    """2D rectangle of ``nx * ny`` real particles, lower-left corner at the origin."""
    if nx < 3 or ny < 3:
        raise ValueError("a rectangle needs at least 3 x 3 real particles")
    dx, dy = width / (nx - 1), height / (ny - 1)
    if abs(dx - dy) > 1e-9 * max(dx, dy):
        raise ValueError(
            f"lattice spacing must be equal in x and y: width/(nx-1) = {dx:g} m, "
            f"height/(ny-1) = {dy:g} m"
        )
    gx, gy = np.meshgrid(np.linspace(0, width, nx), np.linspace(0, height, ny))
    xr = np.column_stack([gx.ravel(), gy.ravel()])
    cx, cy = np.meshgrid(
        0.5 * (gx[0, 1:] + gx[0, :-1]), 0.5 * (gy[1:, 0] + gy[:-1, 0])
    )
    xv = np.column_stack([cx.ravel(), cy.ravel()])
    wx, wy = _trapezoid(nx, dx), _trapezoid(ny, dy)
    real = ParticleSet(xr, np.outer(wy, wx).ravel())
    virtual = ParticleSet(xv, np.full(xv.shape[0], dx * dy))
    idx = np.arange(nx * ny).reshape(ny, nx)
    sides = {
        "left": idx[:, 0],
        "right": idx[:, -1],
        "bottom": idx[0, :],
        "top": idx[-1, :],
    }
    weights = {"left": wy, "right": wy, "bottom": wx, "top": wx}
    return _assemble(real, virtual, sides, weights, dx, h_factor)


def _assemble(real, virtual, sides, weights, spacing, h_factor) -> Scene:
    h = h_factor * spacing
    rv = build_operator(virtual.x, real.x, real.volume, h)
    vr = build_operator(real.x, virtual.x, virtual.volume, h)
    return Scene(real, virtual, sides, weights, spacing, h, rv, vr)


def probe_operator(scene: Scene, points: np.ndarray) -> Operator:
    """Corrected interpolation from the real particles to arbitrary points.

    Linear fields are reproduced exactly.  A point that coincides with a real
    particle (within 1e-9 spacings) takes that particle's value exactly: the
    least-squares fit is not interpolatory, and a probe placed on a particle
    should read the particle.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    op = build_operator(points, scene.real.x, scene.real.volume, scene.h)
    interp = op.interp.copy()
    for i, p in enumerate(points):
        d = np.linalg.norm(scene.real.x - p, axis=1)
        j = int(np.argmin(d))
        if d[j] < 1e-9 * scene.spacing:
            sl = slice(op.indptr[i], op.indptr[i + 1])
            interp[sl] = (op.indices[sl] == j).astype(float)
    return Operator(op.indptr, op.indices, interp, op.grad, op.n_source, op.positive)
