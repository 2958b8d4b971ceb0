r"""An independent finite-element test oracle for plane-stress elastodynamics
and Perzyna viscoplasticity (numpy + scipy.sparse only).

It is written from the continuum equations alone and shares no code with
the Taylor-SPH discretisation under test; from the project it uses only the
material models' rate functions (``model.source``, ``model.active``,
``model.state``).

Problem
=======
Small-strain dynamics on the rectangle ``[0, W] x [0, H]`` (unit thickness,
SI units, tension-positive stress)::

    rho u_tt = div sigma,      sigma = sigma0 + D (eps(u) - eps_vp),
    eps = (eps_xx, eps_yy, gamma_xy) = (u_x,x, u_y,y, u_x,y + u_y,x),
    D = E/(1-nu^2) [[1, nu, 0], [nu, 1, 0], [0, 0, (1-nu)/2]]   (plane stress),
    eps_vp_dot = f(sigma, q),  q_dot = g(sigma, q)              (the model),

with, on each side (``left`` x=0, ``right`` x=W, ``bottom`` y=0, ``top``
y=H) and each component (``x``, ``y``), either a prescribed velocity
``v_c(t)`` or a prescribed traction ``(sigma n)_c = t_c(t)`` (default 0).
``sigma0`` is a uniform initial stress; tractions prescribe the *total*
``sigma n``, so a non-zero ``sigma0`` on a free side is not in equilibrium.

Space
=====
9-node Lagrange quadrilaterals (Q2) on a uniform ``ne_x x ne_y`` grid (node
spacing ``W/(2 ne_x)``, ``H/(2 ne_y)``), isoparametric, shape functions
``N_{3b+a}(xi, eta) = L_a(xi) L_b(eta)`` with ``L_0 = xi(xi-1)/2``,
``L_1 = 1-xi^2``, ``L_2 = xi(xi+1)/2``.  Integrals use the 3 x 3
Gauss-Legendre rule (points ``0, +-sqrt(3/5)``, weights ``8/9, 5/9``);
strains at Gauss point g are ``eps_g = B_g u_e``.  The Gauss-point matrices
are assembled once into the sparse strain operator ``G`` (``eps = G u`` at
all Gauss points), so that

    f_int = G^T (w det J  sigma)          (any stress field),
    K     = sum_e sum_g w det J  B^T D B  (sparse, elastic runs: f_int = K u + f_0).

Mass is lumped by row sum of the consistent mass,
``m_i = int rho N_i dA`` (for Q9 on rectangles the Simpson weights
1/36, 4/36, 16/36 of the element mass: positive).  Tractions enter as
consistent nodal forces ``f_i = int_edge N_i t ds`` (3-point Gauss on each
edge: exact for the uniform-in-space tractions supported here).

Time
====
Explicit central differences (leapfrog) in the variable-step form of
Belytschko, Liu & Moran (*Nonlinear Finite Elements for Continua and
Structures*, Wiley 2000, section 6.2)::

    a^n       = M^-1 (f_ext(t_n) - f_int^n)
    v^n       = v^{n-1/2} + dt_{n-1}/2 a^n          (full-step velocity, reported)
    v^{n+1/2} = v^n + dt_n/2 a^n
    u^{n+1}   = u^n + dt_n v^{n+1/2}

with prescribed components set to ``v_c(t_n)`` and ``v_c(t_n + dt_n/2)``
(so a prescribed displacement is the midpoint-rule integral of ``v_c``).
With a constant step ``v^n = (v^{n-1/2} + v^{n+1/2})/2``.  The step is
``dt = safety * 2/omega_max``, ``omega_max`` bounded from above by the
element eigenvalue inequality (Irons & Treharne 1971; Belytschko et al.
2000, ch. 6): ``omega_max^2 <= max_e lambda_max(M_e^-1 K_e)``, computed
exactly (one element of the uniform grid, every element of a mapped one);
then each interval between output times is cut into equal steps, so the
output times are hit exactly.

Viscoplastic Gauss-point update
===============================
With the strain rate constant over a step, ``eps_dot = (eps^{n+1} - eps^n)/dt``,
each Gauss point integrates the local ODE

    y = (sigma, q),   y' = F(y) = ( D (eps_dot - f(sigma, q)),  g(sigma, q) )

over ``dt`` with TR-BDF2 (Bank et al. 1985; Hosea & Shampine, Appl. Numer.
Math. 20, 1996), L-stable and second order, ``gamma = 2 - sqrt 2``,
``d = gamma/2``::

    z   - d h F(z)   = y_n + d h F(y_n)                                  (trapezoid to t + gamma h)
    y_1 - d h F(y_1) = (z - (1-gamma)^2 y_n) / (gamma (2-gamma))        (BDF2 to t + h)

each solved by simplified Newton with the one iteration matrix
``W = I - d h J`` (batched LU with partial pivoting, vectorised over the
points), stopped on Hairer & Wanner's contraction test (*Solving ODEs II*,
sec. IV.8).  ``J`` is a forward-difference Jacobian; it is kept per Gauss
point between sub-steps and steps (it does not depend on ``eps_dot``) where
the step is not stiff (``h |J| < 0.1`` in the scaled row-sum norm), and
recomputed where it is, after a rejected step, and at the iterate where
Newton converges slowly.  The local error ``C h^3 y'''``,
``C = (-3 gamma^2 + 4 gamma - 2)/(12 (2-gamma))``, is estimated from the
second divided difference of ``F`` (evaluated at the converged stages, not
taken from the stage relations, which hid a spurious Newton root in
testing), filtered for stiffness as in MATLAB's ode23tb::

    est = W^-1 2 C h ( F(y_n)/gamma - F(z)/(gamma (1-gamma)) + F(y_1)/(1-gamma) )

Each point sub-steps on its own (``h <- h clip(0.8 err^-1/3, 0.2, 3)``, no
growth right after a rejection; rejected on ``err > 1`` or a Newton failure;
the last accepted proposal starts the next step) until it reaches ``dt``.
``err`` is the max-norm of ``est`` over ``rtol`` times: the point's largest
stress component for the stress; the magnitude of a dimensional state
(e.g. ``pc``); for a dimensionless state (an accumulated strain) its
magnitude but at least the elastic strain level ``max|sigma|/E``.  Only
points with ``model.active`` true at the start of the step or for the
elastic trial stress ``sigma_n + D eps_dot dt`` are integrated; the others
take ``sigma += D eps_dot dt``.  A point elastic at the start first goes
elastically to the yield surface (bisection on ``model.active`` along the
elastic path; exact for a convex elastic domain), so that the integrator
does not have to resolve the kink of the Perzyna source there.  A point the
adaptive scheme cannot advance (step below 1e-12 dt or 400 attempts in one
step: in practice a Cam-Clay point whose pc has softened to ~1e-7 pc0) takes
the rest of the step by backward Euler with damped Newton; if even that
fails and its stress is below the stress floor ``1e-6 E``, it keeps the best
iterate's stress and its state (counted in ``info["local"]``).
The step's viscoplastic dissipation is

    Delta D = sum_g w det J  sigma_mid . (eps_dot dt - D^-1 (sigma_new - sigma_old)),
    sigma_mid = (sigma_old + sigma_new)/2   (engineering components).

Energy (recorded every step)
============================
``kinetic = 1/2 v^n . M v^n`` (full-step velocities);
``kinetic_leapfrog = 1/2 v^{n-1/2} . M v^{n+1/2}`` (with ``strain`` the
exactly conserved energy of leapfrog for a linear, unloaded system);
``strain = sum_g w det J  1/2 sigma . D^-1 sigma``; ``external_work``
accumulated as ``(u^{n+1} - u^n) . (F^n + F^{n+1})/2`` (trapezoidal, as in
Belytschko et al. 2000, ch. 6), ``F = f_ext`` on free components and the reaction
``M a - f_ext + f_int`` plus ``f_ext`` on prescribed ones; ``dissipation``
accumulated as above.  The balance is
``kinetic + strain + dissipation = kinetic(0) + strain(0) + external_work``
up to ``dt^2/8 (|a^n|_M^2 - |a^0|_M^2)`` (full-step against leapfrog kinetic
energy); exact for a homogeneous (unaccelerated) viscoplastic block.

Post-processing
===============
``displacement_at``/``velocity_at`` interpolate with the Q2 shape functions;
``stress_at``/``state_at`` evaluate the unique Q2 polynomial through the
element's 3 x 3 Gauss-point values.  For an elastic field that *is*
``sigma0 + D eps(u)`` at every point of the element, since each component of
``eps(u)`` of a Q2 displacement lies in the Q2 space (``d/dx`` of
``span{1,xi,xi^2} x span{1,eta,eta^2}`` is in it); so the one method serves
both elastic and viscoplastic runs.
"""
from __future__ import annotations

import inspect
import math
import time
from dataclasses import dataclass, field
import numpy as np
import scipy.sparse as sp

__all__ = ["run", "Result", "Mesh", "elastic_matrix", "smootherstep", "tr_bdf2_error_constant",
           "LocalIntegrator", "global_omega_max"]

SIDES = ("left", "right", "bottom", "top")
COMPONENTS = {"x": 0, "y": 1}

# 3-point Gauss-Legendre rule on [-1, 1]
GAUSS_POINTS = np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
GAUSS_WEIGHTS = np.array([5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0])


def elastic_matrix(E: float, nu: float) -> np.ndarray:
    """Plane-stress D: engineering strain (xx, yy, gamma_xy) -> stress (xx, yy, xy)."""
    c = E / (1.0 - nu * nu)
    return c * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])


def smootherstep(s):
    """6 s^5 - 15 s^4 + 10 s^3 on s clipped to [0, 1] (C^2)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


# --- reference element ---------------------------------------------------------

def lagrange_nodes(xi):
    """1D quadratic Lagrange basis on the nodes -1, 0, 1 and its derivative: (..., 3) each."""
    xi = np.asarray(xi, float)
    L = np.stack([0.5 * xi * (xi - 1.0), 1.0 - xi * xi, 0.5 * xi * (xi + 1.0)], axis=-1)
    dL = np.stack([xi - 0.5, -2.0 * xi, xi + 0.5], axis=-1)
    return L, dL


def lagrange_gauss(xi):
    """1D quadratic Lagrange basis on the Gauss points -sqrt(3/5), 0, sqrt(3/5): (..., 3)."""
    xi = np.asarray(xi, float)
    g = GAUSS_POINTS
    cols = []
    for a in range(3):
        la = np.ones_like(xi)
        for b in range(3):
            if b != a:
                la = la * (xi - g[b]) / (g[a] - g[b])
        cols.append(la)
    return np.stack(cols, axis=-1)


def q9(xi, eta):
    """Q9 shape functions N_{3b+a} = L_a(xi) L_b(eta) and derivatives, each (..., 9)."""
    Lx, dLx = lagrange_nodes(xi)
    Ly, dLy = lagrange_nodes(eta)
    shp = np.broadcast(np.asarray(xi), np.asarray(eta)).shape + (9,)
    N = (Ly[..., :, None] * Lx[..., None, :]).reshape(shp)
    dxi = (Ly[..., :, None] * dLx[..., None, :]).reshape(shp)
    deta = (dLy[..., :, None] * Lx[..., None, :]).reshape(shp)
    return N, dxi, deta


def tr_bdf2_error_constant(g: float = 2.0 - math.sqrt(2.0)) -> float:
    """Local truncation error constant C of TR-BDF2: LTE = C h^3 y'''."""
    return (-3.0 * g * g + 4.0 * g - 2.0) / (12.0 * (2.0 - g))


# --- mesh ------------------------------------------------------------------------

class Mesh:
    r"""Uniform ``ne_x x ne_y`` grid of Q9 elements on ``[0, W] x [0, H]``.

    Node ``(i, j)`` (``i`` along x, ``0 <= i <= 2 ne_x``) has index
    ``j (2 ne_x + 1) + i`` and dofs ``2 node + c`` (c = 0: x, 1: y).  Element
    ``e = ey ne_x + ex`` has local node ``3b + a`` at ``(2 ex + a, 2 ey + b)``
    and Gauss point ``3j + i`` at ``(xi_i, eta_j)``; Gauss point arrays are
    flattened as ``9 e + g``.

    ``mesh_map`` (optional) maps the grid's node coordinates ``(X, Y)`` to new
    ones (for patch tests on distorted elements); the sides keep their grid
    nodes, and point evaluation needs the unmapped grid.
    """

    def __init__(self, width, height, ne_x, ne_y, mesh_map=None):
        self.width, self.height = float(width), float(height)
        self.ne_x, self.ne_y = int(ne_x), int(ne_y)
        if self.ne_x < 1 or self.ne_y < 1:
            raise ValueError("need at least one element in each direction")
        self.nx, self.ny = 2 * self.ne_x + 1, 2 * self.ne_y + 1
        self.n_nodes = self.nx * self.ny
        self.n_dofs = 2 * self.n_nodes
        self.n_elements = self.ne_x * self.ne_y
        self.n_gauss = 9 * self.n_elements
        self.hx, self.hy = self.width / self.ne_x, self.height / self.ne_y  # element sizes
        X, Y = np.meshgrid(np.linspace(0.0, self.width, self.nx),
                           np.linspace(0.0, self.height, self.ny))
        self.mapped = mesh_map is not None
        if self.mapped:
            X, Y = mesh_map(X, Y)
        self.coords = np.column_stack([np.ravel(X), np.ravel(Y)]).astype(float)

        ex, ey = np.meshgrid(np.arange(self.ne_x), np.arange(self.ne_y))
        ex, ey = ex.ravel(), ey.ravel()
        a = np.tile(np.arange(3), 3)
        b = np.repeat(np.arange(3), 3)
        self.conn = (2 * ey[:, None] + b[None, :]) * self.nx + 2 * ex[:, None] + a[None, :]
        self.edofs = np.empty((self.n_elements, 18), dtype=np.int64)
        self.edofs[:, 0::2] = 2 * self.conn
        self.edofs[:, 1::2] = 2 * self.conn + 1
        self._gauss_geometry()

    # geometry at the Gauss points ------------------------------------------------
    def _gauss_geometry(self):
        gi = np.tile(np.arange(3), 3)
        gj = np.repeat(np.arange(3), 3)
        xi, eta = GAUSS_POINTS[gi], GAUSS_POINTS[gj]
        self.gauss_w = GAUSS_WEIGHTS[gi] * GAUSS_WEIGHTS[gj]
        N, dxi, deta = q9(xi, eta)                       # (9 gp, 9 nodes)
        self.N_gauss = N
        dref = np.stack([dxi, deta], axis=1)              # (gp, 2, node)
        xe = self.coords[self.conn]                       # (e, node, 2)
        J = np.einsum("gak,ekb->egab", dref, xe)          # J_ab = d x_b / d xi_a
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        if np.any(det <= 0.0):
            raise ValueError("non-positive Jacobian: the mapped mesh is folded")
        Jinv = np.empty_like(J)
        Jinv[..., 0, 0] = J[..., 1, 1] / det
        Jinv[..., 1, 1] = J[..., 0, 0] / det
        Jinv[..., 0, 1] = -J[..., 0, 1] / det
        Jinv[..., 1, 0] = -J[..., 1, 0] / det
        dN = np.einsum("egab,gbk->egak", Jinv, dref)      # (e, gp, 2, node): dN/dx, dN/dy
        B = np.zeros((self.n_elements, 9, 3, 18))
        B[:, :, 0, 0::2] = dN[:, :, 0, :]
        B[:, :, 1, 1::2] = dN[:, :, 1, :]
        B[:, :, 2, 0::2] = dN[:, :, 1, :]
        B[:, :, 2, 1::2] = dN[:, :, 0, :]
        self.B = B
        self.wdet = det * self.gauss_w[None, :]           # (e, gp)
        self.wdet_flat = self.wdet.ravel()
        self.gauss_xy = np.einsum("gk,ekc->egc", N, xe)   # (e, gp, 2)
        rows = (np.arange(self.n_gauss * 3).reshape(self.n_elements, 9, 3)[..., None]
                * np.ones((1, 1, 1, 18), dtype=np.int64))
        cols = np.broadcast_to(self.edofs[:, None, None, :], B.shape)
        keep = B != 0.0
        self.G = sp.csr_matrix((B[keep], (rows[keep], cols[keep])),
                               shape=(3 * self.n_gauss, self.n_dofs))
        self.GT = self.G.T.tocsr()
        self.area = float(self.wdet.sum())

    def lumped_mass(self, density):
        """Row-sum lumped mass per dof: m_i = int rho N_i dA (3x3 Gauss)."""
        me = density * np.einsum("eg,gk->ek", self.wdet, self.N_gauss)
        m = np.bincount(self.conn.ravel(), me.ravel(), minlength=self.n_nodes)
        return np.repeat(m, 2), me

    def element_stiffness(self, D):
        """K_e = sum_g w det J B_g^T D B_g, (e, 18, 18)."""
        return np.einsum("eg,egia,ij,egjb->eab", self.wdet, self.B, D, self.B, optimize=True)

    def stiffness(self, D):
        """Assembled sparse K (CSR) and the element matrices."""
        Ke = self.element_stiffness(D)
        r = np.broadcast_to(self.edofs[:, :, None], Ke.shape).ravel()
        c = np.broadcast_to(self.edofs[:, None, :], Ke.shape).ravel()
        K = sp.csr_matrix((Ke.ravel(), (r, c)), shape=(self.n_dofs, self.n_dofs))
        K.sum_duplicates()
        return K, Ke

    def omega_max_bound(self, D, density):
        """Element eigenvalue inequality: max_e sqrt(lambda_max(M_e^-1 K_e)) >= omega_max."""
        Ke = self.element_stiffness(D)
        _, me = self.lumped_mass(density)
        s = 1.0 / np.sqrt(np.repeat(me, 2, axis=1))      # (e, 18)
        A = Ke * s[:, :, None] * s[:, None, :]
        if not self.mapped:                               # all elements are the same
            A = A[:1]
        return float(np.sqrt(np.linalg.eigvalsh(A)[:, -1].max()))

    # boundary --------------------------------------------------------------------
    def side_nodes(self, side):
        i = np.arange(self.nx)
        j = np.arange(self.ny)
        if side == "left":
            return j * self.nx
        if side == "right":
            return j * self.nx + self.nx - 1
        if side == "bottom":
            return i
        if side == "top":
            return (self.ny - 1) * self.nx + i
        raise ValueError(f"unknown side {side!r}; expected one of {SIDES}")

    def edge_quadrature(self, side):
        """Edges of a side: nodes (n_edge, 3), N (3 gp, 3), ds weights and points at the gp."""
        nodes = self.side_nodes(side)
        en = np.stack([nodes[0:-1:2], nodes[1::2], nodes[2::2]], axis=1)
        L, dL = lagrange_nodes(GAUSS_POINTS)              # (3 gp, 3 nodes)
        x = self.coords[en]                               # (edge, 3, 2)
        tangent = np.einsum("gk,ekc->egc", dL, x)
        ds = np.hypot(tangent[..., 0], tangent[..., 1]) * GAUSS_WEIGHTS[None, :]
        return en, L, ds, np.einsum("gk,ekc->egc", L, x)

    def edge_load(self, side, values=None):
        """Consistent nodal forces int_side N_i t ds (per node) for the traction component t.

        ``values``: t at the edge Gauss points (n_edge, 3); None for t = 1.
        """
        en, L, ds, _ = self.edge_quadrature(side)
        w = ds if values is None else ds * values
        return np.bincount(en.ravel(), (w @ L).ravel(), minlength=self.n_nodes)

    # point location (unmapped grid) ------------------------------------------------
    def locate(self, points):
        """Element index and reference coordinates (xi, eta) of points (n, 2)."""
        if self.mapped:
            raise NotImplementedError("point evaluation needs the unmapped grid")
        p = np.atleast_2d(np.asarray(points, float))
        tol = 1e-10 * max(self.width, self.height)
        if (np.any(p[:, 0] < -tol) or np.any(p[:, 0] > self.width + tol)
                or np.any(p[:, 1] < -tol) or np.any(p[:, 1] > self.height + tol)):
            raise ValueError("point outside the body")
        ex = np.clip(np.floor(p[:, 0] / self.hx).astype(int), 0, self.ne_x - 1)
        ey = np.clip(np.floor(p[:, 1] / self.hy).astype(int), 0, self.ne_y - 1)
        xi = 2.0 * (p[:, 0] - ex * self.hx) / self.hx - 1.0
        eta = 2.0 * (p[:, 1] - ey * self.hy) / self.hy - 1.0
        return ey * self.ne_x + ex, xi, eta


def global_omega_max(mesh: Mesh, D, density, free=None, iterations=3000, seed=0):
    """Power-iteration estimate (a lower bound) of omega_max of M^-1 K on the free dofs.

    Iterates on the symmetric ``M^-1/2 K M^-1/2``; a diagnostic for the
    element bound used to pick the step.
    """
    K, _ = mesh.stiffness(D)
    m, _ = mesh.lumped_mass(density)
    s = 1.0 / np.sqrt(m)
    if free is None:
        free = np.ones(mesh.n_dofs, bool)
    x = np.random.default_rng(seed).standard_normal(mesh.n_dofs) * free
    lam = 0.0
    for _ in range(iterations):
        y = s * (K @ (s * x)) * free
        lam = float(x @ y / (x @ x))
        x = y / np.linalg.norm(y)
    return math.sqrt(lam)


def _dot(a, b):
    """a . b without BLAS (multi-threaded BLAS on small vectors can be very slow)."""
    return float(np.einsum("i,i->", a, b))


def _mat3(x, A):
    """Rows of x (n, 3) times the symmetric 3 x 3 A, without BLAS."""
    return np.einsum("gi,ij->gj", x, A)


class _MatVec:
    """y = A x + b for a CSR matrix into a preallocated y (no temporaries)."""

    def __init__(self, A):
        self.A = A.tocsr()
        try:
            from scipy.sparse import _sparsetools
            self._kernel = _sparsetools.csr_matvec
            y = np.zeros(A.shape[0])
            x = np.arange(A.shape[1], dtype=float)
            self._kernel(A.shape[0], A.shape[1], self.A.indptr, self.A.indices, self.A.data, x, y)
            if not np.allclose(y, self.A @ x, rtol=1e-12, atol=0.0):
                self._kernel = None
        except Exception:                                  # pragma: no cover
            self._kernel = None

    def __call__(self, x, b, y):
        y[:] = b
        if self._kernel is None:                           # pragma: no cover
            y += self.A @ x
        else:
            A = self.A
            self._kernel(A.shape[0], A.shape[1], A.indptr, A.indices, A.data, x, y)


# --- batched dense linear algebra ------------------------------------------------

def _lu_factor(A):
    """Batched LU with partial pivoting of A (n, m, m); factors stored (m, m, n)."""
    n, m, _ = A.shape
    LU = np.ascontiguousarray(np.transpose(A, (1, 2, 0)))
    perm = np.repeat(np.arange(m)[:, None], n, axis=1)
    cols = np.arange(n)
    for k in range(m - 1):
        p = k + np.argmax(np.abs(LU[k:, k, :]), axis=0)
        sw = p != k
        if np.any(sw):
            c, pk = cols[sw], p[sw]
            rowk = LU[k, :, c].copy()
            LU[k, :, c] = LU[pk, :, c]
            LU[pk, :, c] = rowk
            tmp = perm[k, c].copy()
            perm[k, c] = perm[pk, c]
            perm[pk, c] = tmp
        piv = LU[k, k, :]
        piv = np.where(piv == 0.0, 1e-300, piv)
        LU[k, k, :] = piv
        l = LU[k + 1:, k, :] / piv
        LU[k + 1:, k, :] = l
        LU[k + 1:, k + 1:, :] -= l[:, None, :] * LU[k, None, k + 1:, :]
    LU[m - 1, m - 1, :] = np.where(LU[m - 1, m - 1, :] == 0.0, 1e-300, LU[m - 1, m - 1, :])
    return LU, perm


def _lu_solve(factors, b):
    """Solve with _lu_factor's factors for b (n, m)."""
    LU, perm = factors
    m, _, n = LU.shape
    x = b.T[perm, np.arange(n)[None, :]]                  # (m, n), rows permuted
    for i in range(1, m):
        x[i] -= np.einsum("jn,jn->n", LU[i, :i, :], x[:i])
    for i in range(m - 1, -1, -1):
        if i < m - 1:
            x[i] -= np.einsum("jn,jn->n", LU[i, i + 1:, :], x[i + 1:])
        x[i] /= LU[i, i, :]
    return x.T


# --- local (Gauss-point) integrator ------------------------------------------------

class LocalIntegrator:
    r"""Adaptive TR-BDF2 for ``y' = (D (eps_dot - f(sigma, q)), g(sigma, q))``, vectorised.

    See the module docstring for the formulas.  Errors are measured against
    ``rtol`` times: for the stress components, the point's largest stress
    component (at least ``stress_floor``, default ``1e-6 E``); for a state
    with units (e.g. ``pc`` in Pa), its magnitude (at least its initial
    value's, or ``state_floor[k]``); for a dimensionless state (an
    accumulated strain), its magnitude but at least the point's elastic
    strain level ``max|sigma| / E``.
    """

    GAMMA = 2.0 - math.sqrt(2.0)

    def __init__(self, model, parameters, D, rtol=1e-6, stress_floor=None, state_floor=None,
                 newton_tol=0.05, max_newton=7, max_attempts=400):
        self.model, self.prm, self.D = model, parameters, np.asarray(D, float)
        self.Dinv = np.linalg.inv(self.D)
        self.nstate = len(model.state)
        self.m = 3 + self.nstate
        self.rtol = float(rtol)
        E = float(self.D[0, 0])
        self.stress_floor = 1e-6 * E if stress_floor is None else float(stress_floor)
        self.E_ref = E
        # dimensionless states (accumulated strains) are measured like elastic strains
        self.strain_like = np.array([getattr(sv, "units", "") in ("1", "", "-")
                                     for sv in model.state], bool)
        if state_floor is None:
            state_floor = [0.0 if sl else abs(sv.initial_value(parameters))
                           for sv, sl in zip(model.state, self.strain_like)]
        self.state_floor = np.asarray(state_floor, float).reshape(self.nstate)
        self.newton_tol, self.max_newton, self.max_attempts = newton_tol, max_newton, max_attempts
        self.C = tr_bdf2_error_constant(self.GAMMA)
        self.stats = dict(calls=0, points=0, attempts=0, rejected=0, newton_failures=0,
                          max_substeps=0, fallback=0, fallback_max_stress=0.0)

    def rhs(self, y, epsdot):
        evp, qdot = self.model.source(self.prm, y[:, :3], y[:, 3:])
        out = np.empty_like(y)
        out[:, :3] = _mat3(epsdot - evp, self.D)
        out[:, 3:] = qdot
        return out

    def _jacobian(self, y, epsdot, F0, scale):
        """Forward differences, steps 1e-7 of the component's own size.

        The size is |y_j| (the point's largest stress component for stress),
        not the error scale: near a tiny yield surface (a strengthless point)
        a step of the error scale would jump across it.
        """
        n, m = y.shape
        size = np.abs(y)
        size[:, :3] = np.abs(y[:, :3]).max(axis=1)[:, None]
        delta = 1e-7 * np.maximum(size, 1e-12 * scale)
        Yp = np.repeat(y[:, None, :], m, axis=1)
        Yp[:, np.arange(m), np.arange(m)] += delta
        Fp = self.rhs(Yp.reshape(n * m, m), np.repeat(epsdot, m, axis=0)).reshape(n, m, m)
        # Fp[:, j, i] = F_i(y + delta_j e_j)  ->  J[:, i, j] = dF_i/dy_j
        return np.transpose((Fp - F0[:, None, :]) / delta[:, :, None], (0, 2, 1))

    def _scale(self, y):
        """Per-component magnitudes for the error norm (see the class docstring)."""
        s = np.empty_like(y)
        sig = np.maximum(np.abs(y[:, :3]).max(axis=1), self.stress_floor)
        s[:, :3] = sig[:, None]
        floor = np.where(self.strain_like[None, :], sig[:, None] / self.E_ref,
                         self.state_floor[None, :])
        s[:, 3:] = np.maximum(np.abs(y[:, 3:]), np.maximum(floor, self.state_floor[None, :]))
        return s

    def _newton(self, LU, perm, J, rhs_const, z, Fz, dh, epsdot, tol_scale):
        """Solve ``z - dh F(z) = rhs_const`` for every row by simplified Newton.

        Starts from z with F(z) = Fz given; z is updated in place and Fz set
        to F(z) (evaluated) at the end.  The
        iteration stops as converged when ``theta/(1-theta) |dz| <= kappa``
        (Hairer & Wanner, *Solving ODEs II*, sec. IV.8; ``|.|`` in units of the
        error tolerance, theta the observed contraction rate).  Where it
        converges slowly (theta > 0.3) or diverges, the Jacobian J and the
        factors (LU, perm) of ``I - dh J`` are refreshed in place at the
        current iterate (twice at most).  Returns the converged mask.
        """
        n = z.shape[0]
        kappa = self.newton_tol
        ok = np.zeros(n, bool)
        failed = np.zeros(n, bool)
        prev = np.full(n, np.nan)
        refreshed = np.zeros(n, int)
        run = np.arange(n)
        for it in range(self.max_newton + 3):
            sel = slice(None) if run.size == n else run
            if it:
                Fz[sel] = self.rhs(z[sel], epsdot[sel])
            with np.errstate(invalid="ignore", over="ignore"):
                res = rhs_const[sel] - z[sel] + dh[sel, None] * Fz[sel]
                dz = _lu_solve((LU[..., sel], perm[:, sel]), res)
                nrm = np.abs(dz / tol_scale[sel]).max(axis=1)
            finite = np.isfinite(nrm)
            nrm[~finite] = np.inf
            with np.errstate(invalid="ignore", divide="ignore"):
                theta = nrm / prev[sel]                  # nan on a first iteration
                eta = np.where(np.isnan(theta), 1.0, theta / (1.0 - theta))
            z[run[finite]] += dz[finite]
            first = np.isnan(theta)
            conv = finite & (((first | (theta < 1.0)) & (eta * nrm <= kappa)) | (nrm <= 1e-3 * kappa))
            slow = finite & ~conv & ~first & (theta > 0.3)
            div = ~finite | (~conv & ~first & (theta >= 1.0))
            need = (slow | div) & (refreshed[run] < 2) & finite
            fail_now = (div & ~need) | (~conv & ~need & (it >= self.max_newton - 1))
            ok[run[conv]] = True
            failed[run[fail_now]] = True
            prev[run] = nrm
            if np.any(need):
                r = run[need]
                Fz[r] = self.rhs(z[r], epsdot[r])
                J[r] = self._jacobian(z[r], epsdot[r], Fz[r], self._scale(z[r]))
                LUr, pr = _lu_factor(np.eye(self.m)[None] - dh[r, None, None] * J[r])
                LU[..., r] = LUr
                perm[:, r] = pr
                refreshed[r] += 1
                prev[r] = np.nan
            run = run[~(conv | fail_now)]
            if run.size == 0:
                break
        failed[run] = True
        ok &= ~failed & np.all(np.isfinite(z), axis=1)
        with np.errstate(invalid="ignore", over="ignore"):
            Fz[:] = self.rhs(z, epsdot)
        ok &= np.all(np.isfinite(Fz), axis=1)
        return ok

    def attempt(self, y0, h, epsdot, J, fresh):
        """One TR-BDF2 step of size h (n,) from y0 (n, m).

        ``J`` (n, m, m): the Jacobians to use, recomputed at y0 where ``fresh``
        and refreshed by Newton where needed (updated in place).  Returns y1,
        the error norm (inf on a Newton failure) and the Newton success mask.
        """
        g, C = self.GAMMA, self.C
        d = 0.5 * g
        F0 = self.rhs(y0, epsdot)
        scale = self._scale(y0)
        # a cached Jacobian serves only where the step is not stiff (|h J| small in
        # scaled norm): the error filter W^-1 needs a current one where it is
        Jn = np.abs(J * (scale[:, None, :] / scale[:, :, None])).sum(axis=2).max(axis=1)
        fresh = fresh | (h * Jn > 0.1)
        if np.any(fresh):
            J[fresh] = self._jacobian(y0[fresh], epsdot[fresh], F0[fresh], scale[fresh])
        dh = d * h
        LU, perm = _lu_factor(np.eye(self.m)[None] - dh[:, None, None] * J)
        tol_scale = self.rtol * scale
        # stage 1: trapezoid to t + gamma h, from y0
        z, Fz = y0.copy(), F0.copy()
        ok1 = self._newton(LU, perm, J, y0 + dh[:, None] * F0, z, Fz, dh, epsdot, tol_scale)
        # stage 2: BDF2 to t + h, from z
        r2 = (z - (1.0 - g) ** 2 * y0) / (g * (2.0 - g))
        y1, F1 = z.copy(), Fz.copy()
        ok2 = self._newton(LU, perm, J, r2, y1, F1, dh, epsdot, tol_scale)
        ok = ok1 & ok2
        with np.errstate(invalid="ignore", over="ignore"):
            est = _lu_solve((LU, perm), (2.0 * C * h)[:, None]
                            * (F0 / g - Fz / (g * (1.0 - g)) + F1 / (1.0 - g)))
            sc = self.rtol * np.maximum(self._scale(y1), scale)
            err = np.abs(est / sc).max(axis=1)
        err = np.where(ok & np.isfinite(err), err, np.inf)
        self.stats["newton_failures"] += int(np.count_nonzero(~ok))
        return y1, err, ok

    def _fallback(self, y0, epsdot, H, depth=0):
        """Backward Euler ``y = y0 + H F(y)`` by damped Newton, for rows the adaptive
        scheme cannot advance (counted in stats["fallback"]).

        Full Newton (Jacobian at every iterate) with backtracking on the
        residual in units of the error tolerance; converged when that is <= 0.1.
        A row that does not converge takes the stress of its best iterate and
        keeps its state if that stress stays below ``stress_floor`` (a
        strengthless point; stats["unconverged"]), else H is halved (6 levels
        at most, then RuntimeError).
        """
        n, m = y0.shape
        st = self.stats
        if depth == 0:
            st["fallback"] += n
            st["fallback_max_stress"] = max(st["fallback_max_stress"],
                                            float(np.abs(y0[:, :3]).max(initial=0.0)))
        tol = self.rtol * self._scale(y0)

        def residual(yy, rows):
            with np.errstate(all="ignore"):
                R = yy - y0[rows] - H[rows, None] * self.rhs(yy, epsdot[rows])
                nrm = np.abs(R / tol[rows]).max(axis=1)
            return R, np.where(np.isfinite(nrm), nrm, np.inf)

        y = y0.copy()
        allr = np.arange(n)
        R, nrm = residual(y, allr)
        ok = nrm <= 0.1
        for _ in range(60):
            run = np.flatnonzero(~ok)
            if run.size == 0:
                break
            with np.errstate(all="ignore"):
                F = self.rhs(y[run], epsdot[run])
                J = self._jacobian(y[run], epsdot[run], F, self._scale(y[run]))
                W = np.eye(m)[None] - H[run, None, None] * J
                dy = _lu_solve(_lu_factor(W), -R[run])
            alpha = np.ones(run.size)
            moved = np.zeros(run.size, bool)
            for _ in range(40):
                pend = np.flatnonzero(~moved)
                if pend.size == 0:
                    break
                rows = run[pend]
                ytry = y[rows] + alpha[pend, None] * dy[pend]
                Rt, nt = residual(ytry, rows)
                good = np.isfinite(nt) & (nt < (1.0 - 1e-4 * alpha[pend]) * nrm[rows])
                g = rows[good]
                y[g], R[g], nrm[g] = ytry[good], Rt[good], nt[good]
                moved[pend[good]] = True
                alpha[pend[~good]] *= 0.5
            if not np.any(moved):
                break
            ok = nrm <= 0.1
        # rows whose stress stays below the stress floor carry no load that
        # matters: the best iterate is kept (counted in stats["unconverged"])
        negligible = np.maximum(np.abs(y0[:, :3]).max(axis=1),
                                np.abs(y[:, :3]).max(axis=1)) <= self.stress_floor
        keep = ~ok & negligible & np.all(np.isfinite(y[:, :3]), axis=1)
        st["unconverged"] = st.get("unconverged", 0) + int(np.count_nonzero(keep))
        y[keep, 3:] = y0[keep, 3:]          # an unconverged state is not trusted: frozen
        ok |= keep
        if np.all(ok):
            return y
        bad = np.flatnonzero(~ok)
        if depth >= 6:
            raise RuntimeError("local integration failed (backward-Euler fallback at depth 6); "
                               f"state {y0[bad[0]]}, strain rate {epsdot[bad[0]]}")
        y[bad] = np.where(np.isfinite(y[bad]), y[bad], y0[bad])
        half = 0.5 * H[bad]
        ym = self._fallback(y0[bad], epsdot[bad], half, depth + 1)
        y[bad] = self._fallback(ym, epsdot[bad], half, depth + 1)
        return y

    def integrate(self, y0, epsdot, dt, h_start=None, J_start=None):
        """Integrate every row of y0 (n, m) over [0, dt] (scalar or (n,)) at constant epsdot (n, 3).

        Each row sub-steps on its own (vectorised over the rows still
        running).  ``h_start``: a first step per row (e.g. the previous call's
        suggestion); ``J_start`` (n, m, m): Jacobians to start from (NaN: none;
        ``J`` does not depend on epsdot).  Returns (y(dt), suggested next first
        step, Jacobians).
        """
        n, m = y0.shape
        st = self.stats
        st["calls"] += 1
        st["points"] += n
        dt = np.broadcast_to(np.asarray(dt, float), (n,))
        y = y0.copy()
        tau = np.zeros(n)
        h_prop = dt.copy() if h_start is None else np.minimum(np.asarray(h_start, float), dt)
        if J_start is None:
            J = np.zeros((n, m, m))
            fresh = np.ones(n, bool)
        else:
            J = np.array(J_start, float)
            fresh = ~np.all(np.isfinite(J), axis=(1, 2))
            J[fresh] = 0.0
        grow_ok = np.ones(n, bool)          # no growth right after a rejection
        nsub = np.zeros(n, int)
        natt = np.zeros(n, int)
        todo = np.arange(n)
        rounds = 0
        while todo.size:
            rounds += 1
            rem = dt[todo] - tau[todo]
            hp = h_prop[todo]
            hh = np.where(rem <= 1.1 * hp, rem, np.where(rem < 2.0 * hp, 0.5 * rem, hp))
            stuck = (hh < 1e-12 * dt[todo]) | (natt[todo] >= self.max_attempts)
            if np.any(stuck):
                # pathological rows (e.g. a nearly strengthless Cam-Clay point):
                # backward Euler with damped Newton over the rest of the step
                r = todo[stuck]
                y[r] = self._fallback(y[r], epsdot[r], dt[r] - tau[r])
                tau[r] = dt[r]
                todo, hh, hp = todo[~stuck], hh[~stuck], hp[~stuck]
                if todo.size == 0:
                    break
            full = todo.size == n
            Jt = J if full else J[todo]
            y1, err, ok = self.attempt(y if full else y[todo], hh, epsdot if full else epsdot[todo],
                                       Jt, fresh[todo])
            if not full:
                J[todo] = Jt
            st["attempts"] += todo.size
            natt[todo] += 1
            acc = err <= 1.0
            with np.errstate(divide="ignore", over="ignore"):
                fac = 0.8 * np.maximum(err, 1e-12) ** (-1.0 / 3.0)
            fac = np.where(ok & np.isfinite(err), np.clip(fac, 0.2, 3.0), 0.25)
            fac = np.where(acc & ~grow_ok[todo], np.minimum(fac, 1.0), fac)
            ia = todo[acc]
            y[ia] = y1[acc]
            tau[ia] += hh[acc]
            nsub[ia] += 1
            # proposal: from the step taken; a truncated last step does not shrink it
            new_prop = hh * fac
            h_prop[todo] = np.where(acc & (hh < hp), np.maximum(hp, new_prop), new_prop)
            grow_ok[todo] = acc
            fresh[todo] = ~acc                # a rejected step retries with a fresh Jacobian
            st["rejected"] += int(np.count_nonzero(~acc))
            done = acc & (dt[todo] - tau[todo] <= 1e-12 * dt[todo])
            todo = todo[~done]
        st["rounds"] = st.get("rounds", 0) + rounds
        st["max_substeps"] = max(st["max_substeps"], int(nsub.max(initial=0)))
        st["substeps"] = st.get("substeps", 0) + int(nsub.sum())
        return y, h_prop, J


def _yield_fraction(model, prm, s_start, s_trial, state, active_start, iterations=40):
    """Fraction s of the elastic stress increment after which the yield check turns true.

    0 where the point is already active; else bisection on
    ``model.active(s_start + s (s_trial - s_start))`` (the last inactive s), so
    that the Gauss-point ODE starts on the yield surface and need not resolve
    the kink of the Perzyna source there.
    """
    s = np.zeros(s_start.shape[0])
    idx = np.flatnonzero(~active_start)
    if idx.size == 0:
        return s
    lo = np.zeros(idx.size)
    hi = np.ones(idx.size)
    a, d, q = s_start[idx], s_trial[idx] - s_start[idx], state[idx]
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        act = model.active(prm, a + mid[:, None] * d, q)
        hi = np.where(act, mid, hi)
        lo = np.where(act, lo, mid)
    s[idx] = lo
    return s


# --- boundary conditions ------------------------------------------------------------

def _is_field(f):
    """True for a callable of (t, x, y), False for a callable of t."""
    try:
        params = [p for p in inspect.signature(f).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty]
    except (TypeError, ValueError):
        return False
    return len(params) == 3


def _as_function(f, x=None, y=None):
    """A prescription as a function of t returning a scalar or an array (over x, y)."""
    if not callable(f):
        value = float(f)
        return lambda t: value
    if _is_field(f):
        if x is None:
            raise ValueError("a callable of (t, x, y) is not allowed here")
        return lambda t: np.broadcast_to(np.asarray(f(t, x, y), float), x.shape)
    return f


def _parse_boundary(mesh: Mesh, boundary):
    """-> prescribed [(dofs, v_c)], tractions [(nodal load vector, t_c)], prescribed mask."""
    boundary = {} if boundary is None else dict(boundary)
    for side, spec in boundary.items():
        if side not in SIDES:
            raise ValueError(f"unknown side {side!r}; expected one of {SIDES}")
        for key in spec:
            if key not in ("velocity", "traction"):
                raise ValueError(f"side {side!r}: unknown key {key!r}")
        for key in ("velocity", "traction"):
            for comp in spec.get(key, {}):
                if comp not in COMPONENTS:
                    raise ValueError(f"side {side!r}: unknown component {comp!r}")
        both = set(spec.get("velocity", {})) & set(spec.get("traction", {}))
        if both:
            raise ValueError(f"side {side!r}: both velocity and traction given for {sorted(both)}")
    # velocity: a dof takes the prescription of the last side in SIDES order that has one
    owner = {}
    for side in SIDES:
        for comp, f in boundary.get(side, {}).get("velocity", {}).items():
            for node in mesh.side_nodes(side):
                owner[2 * int(node) + COMPONENTS[comp]] = (side, comp)
    groups = {}
    for dof, key in owner.items():
        groups.setdefault(key, []).append(dof)
    prescribed = []
    for (s, c), d in groups.items():
        d = np.array(sorted(d), dtype=np.int64)
        xy = mesh.coords[d // 2]
        prescribed.append((d, _as_function(boundary[s]["velocity"][c], xy[:, 0], xy[:, 1])))
    mask = np.zeros(mesh.n_dofs, bool)
    for dofs, _ in prescribed:
        mask[dofs] = True
    tractions = []   # (dofs, f(t) -> nodal forces on those dofs)
    for side in SIDES:
        for comp, f in boundary.get(side, {}).get("traction", {}).items():
            dofs = 2 * np.arange(mesh.n_nodes) + COMPONENTS[comp]
            if callable(f) and _is_field(f):
                _, _, _, xg = mesh.edge_quadrature(side)
                fn = _as_function(f, xg[..., 0], xg[..., 1])
                tractions.append((dofs, lambda t, fn=fn, side=side: mesh.edge_load(side, fn(t))))
            else:
                fn = _as_function(f)
                unit = mesh.edge_load(side)
                tractions.append((dofs, lambda t, fn=fn, unit=unit: fn(t) * unit))
    return prescribed, tractions, mask


# --- results -------------------------------------------------------------------------

@dataclass
class Energy:
    """Energy history at every step (arrays over the step times), see module docstring."""
    time: np.ndarray
    kinetic: np.ndarray
    kinetic_leapfrog: np.ndarray
    strain: np.ndarray
    external_work: np.ndarray
    dissipation: np.ndarray

    def balance(self):
        """(kinetic + strain + dissipation - kinetic(0) - strain(0)) / external_work."""
        stored = self.kinetic + self.strain + self.dissipation - self.kinetic[0] - self.strain[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            return stored / self.external_work


@dataclass
class Result:
    """Fields at the output times ``times``.

    ``displacement``, ``velocity``: (n_out, n_nodes, 2); ``stress``: (n_out,
    n_gauss, 3) and ``state``: (n_out, n_gauss, n_state) at the Gauss points
    (``mesh.gauss_xy.reshape(-1, 2)``); ``energy``: every step; ``info``: step,
    timing and local-integrator statistics.
    """
    mesh: Mesh
    times: np.ndarray
    displacement: np.ndarray
    velocity: np.ndarray
    stress: np.ndarray
    state: np.ndarray
    state_names: tuple
    energy: Energy
    info: dict = field(default_factory=dict)

    @property
    def nodes(self):
        return self.mesh.coords

    @property
    def gauss_points(self):
        return self.mesh.gauss_xy.reshape(-1, 2)

    def _nodal(self, values, points):
        e, xi, eta = self.mesh.locate(points)
        N, _, _ = q9(xi, eta)
        return np.einsum("pk,pkc->pc", N, values[self.mesh.conn[e]])

    def _gauss(self, values, points):
        e, xi, eta = self.mesh.locate(points)
        Lx, Ly = lagrange_gauss(xi), lagrange_gauss(eta)
        P = (Ly[:, :, None] * Lx[:, None, :]).reshape(-1, 9)   # g = 3 j + i
        vals = values.reshape(self.mesh.n_elements, 9, -1)[e]
        return np.einsum("pg,pgc->pc", P, vals)

    def displacement_at(self, points, i_time):
        """Q2 interpolation of the nodal displacement at points (n, 2): (n, 2)."""
        return self._nodal(self.displacement[i_time], points)

    def velocity_at(self, points, i_time):
        """Q2 interpolation of the full-step nodal velocity at points (n, 2): (n, 2)."""
        return self._nodal(self.velocity[i_time], points)

    def stress_at(self, points, i_time):
        """Q2 polynomial through the containing element's Gauss-point stresses: (n, 3).

        Equals sigma0 + D eps(u) exactly for an elastic field.
        """
        return self._gauss(self.stress[i_time], points)

    def state_at(self, points, i_time):
        """Q2 polynomial through the containing element's Gauss-point states: (n, n_state)."""
        return self._gauss(self.state[i_time], points)


# --- the driver --------------------------------------------------------------------------

def _schedule(t_out, dt_max):
    """Step times from 0 hitting every output time: equal steps within each interval."""
    t_out = np.asarray(t_out, float)
    if t_out.ndim != 1 or t_out.size == 0 or np.any(t_out < 0) or np.any(np.diff(t_out) <= 0):
        raise ValueError("t_out must be a non-empty, strictly increasing list of times >= 0")
    times = [0.0]
    out_steps = []
    t_prev = 0.0
    for t in t_out:
        if t == 0.0:
            out_steps.append(0)
            continue
        n = max(1, int(math.ceil((t - t_prev) / dt_max * (1.0 - 1e-12))))
        times.extend(t_prev + (t - t_prev) * np.arange(1, n + 1) / n)
        times[-1] = float(t)
        out_steps.append(len(times) - 1)
        t_prev = float(t)
    return np.asarray(times), out_steps


def run(width, height, ne_x, ne_y, density=None, E=None, nu=None, boundary=None, t_out=(1.0,),
        model=None, parameters=None, initial_stress=(0.0, 0.0, 0.0), initial_velocity=None,
        safety=0.5, dt=None, rtol=1e-6, mesh_map=None, progress=False) -> Result:
    """Run the Q9 / leapfrog oracle; see the module docstring.

    Parameters
    ----------
    width, height : the rectangle [0, width] x [0, height] [m].
    ne_x, ne_y : elements along x and y.
    density, E, nu : material [kg/m^3, Pa, -]; taken from ``parameters`` when None.
    boundary : ``{side: {"velocity": {comp: f}, "traction": {comp: f}}}`` with sides
        left/right/bottom/top, comps x/y, f a number, a callable of t, or a callable
        of (t, x, y) (vectorised over the side's nodes / edge Gauss points, for
        non-uniform data such as patch tests); omitted components are
        traction-free.  A dof on two sides takes the velocity prescription of
        the later side in (left, right, bottom, top).
    t_out : strictly increasing output times [s] (0 allowed).
    model, parameters : a tsph model class and its Parameters instance (viscoplastic run;
        a model with ``has_source = False`` runs elastic).
    initial_stress : uniform (s_xx, s_yy, s_xy) [Pa].
    initial_velocity : None (zero), an (n_nodes, 2) array, or a callable
        (x, y) -> (v_x, v_y); prescribed components are overwritten with v_c(0).
    safety : dt = safety * 2 / omega_max_bound (unless ``dt`` is given: the largest step).
    rtol : relative tolerance of the Gauss-point integrator.  Global errors
        against an exact material-point path are ~10 rtol at huge FE steps
        (8e-4 s, lambda dt up to 1e4); 1e-5 is ample for the soil runs
        (dt ~ 1e-5 s) and 1.5x faster than the default.
    mesh_map : optional callable (X, Y) -> (X', Y') distorting the grid (patch tests).
    progress : print the step count every 1000 steps.

    Returns a :class:`Result`; ``Result.info`` holds n_steps, dt_max, the
    omega bound, wall time and (viscoplastic) the local integrator's counters
    (``local``: points integrated, attempts, rejections, sub-steps, fallbacks).
    """
    wall0 = time.perf_counter()
    if parameters is not None:
        given = {"density": density, "E": E, "nu": nu}
        for name, val in given.items():
            if not hasattr(parameters, name):
                continue
            pv = float(getattr(parameters, name))
            if val is not None and not math.isclose(float(val), pv, rel_tol=1e-12):
                raise ValueError(f"{name}={val} contradicts parameters.{name}={pv}")
            given[name] = pv
        density, E, nu = given["density"], given["E"], given["nu"]
    if density is None or E is None or nu is None:
        raise ValueError("density, E and nu are required")
    if model is not None and parameters is None:
        raise ValueError("a model needs its parameters")
    density, E, nu = float(density), float(E), float(nu)

    mesh = Mesh(width, height, ne_x, ne_y, mesh_map)
    D = elastic_matrix(E, nu)
    Dinv = np.linalg.inv(D)
    mass, _ = mesh.lumped_mass(density)
    inv_mass = 1.0 / mass
    prescribed, tractions, pmask = _parse_boundary(mesh, boundary)

    omega = mesh.omega_max_bound(D, density)
    dt_crit = 2.0 / omega
    dt_max = safety * dt_crit if dt is None else float(dt)
    times, out_steps = _schedule(t_out, dt_max)
    n_steps = times.size - 1

    ngp = mesh.n_gauss
    sigma0 = np.asarray(initial_stress, float).reshape(3)
    wdet = mesh.wdet_flat
    viscoplastic = model is not None and getattr(model, "has_source", True)
    state_names = tuple(sv.name for sv in model.state) if model is not None else ()
    nstate = len(state_names)
    state = np.tile([sv.initial_value(parameters) for sv in model.state] if model else [],
                    (ngp, 1)).reshape(ngp, nstate)
    sigma = np.tile(sigma0, (ngp, 1))
    f0 = mesh.GT @ (wdet[:, None] * sigma).ravel()
    S0 = 0.5 * mesh.area * float(sigma0 @ Dinv @ sigma0)
    if viscoplastic:
        integrator = LocalIntegrator(model, parameters, D, rtol=rtol)
        h_hint = np.full(ngp, np.inf)                     # first local step per point
        J_cache = np.full((ngp, 3 + nstate, 3 + nstate), np.nan)   # local Jacobians
        K = None
    else:
        K, _ = mesh.stiffness(D)

    nd = mesh.n_dofs
    u = np.zeros(nd)
    if initial_velocity is None:
        v_full = np.zeros(nd)
    elif callable(initial_velocity):
        vx, vy = initial_velocity(mesh.coords[:, 0], mesh.coords[:, 1])
        v_full = np.column_stack([np.broadcast_to(vx, mesh.n_nodes),
                                  np.broadcast_to(vy, mesh.n_nodes)]).ravel().astype(float)
    else:
        v_full = np.asarray(initial_velocity, float).reshape(nd).copy()

    # work arrays, updated in place (large temporaries are slow to allocate on some hosts)
    v_half = np.zeros(nd)
    v_new = np.zeros(nd)
    a = np.zeros(nd)
    du = np.zeros(nd)
    fext = np.zeros(nd)
    fint = np.zeros(nd)
    stiffness_matvec = _MatVec(K) if K is not None else None
    pdofs = np.flatnonzero(pmask)
    m_p = mass[pdofs]

    def update_fext(t):
        if tractions:
            fext[:] = 0.0
            for dofs, fn in tractions:
                fext[dofs] += fn(t)

    def update_fint():
        if stiffness_matvec is not None:
            stiffness_matvec(u, f0, fint)                 # fint = K u + f0
        else:
            fint[:] = mesh.GT @ (wdet[:, None] * sigma).ravel()

    def set_prescribed(vec, t):
        for dofs, fn in prescribed:
            vec[dofs] = fn(t)

    def strain_energy():
        if viscoplastic:
            return 0.5 * float(np.einsum("g,gi,ij,gj->", wdet, sigma, Dinv, sigma))
        return S0 + 0.5 * (_dot(u, fint) + _dot(u, f0))

    # energy history
    n_rec = n_steps + 1
    e_kin = np.zeros(n_rec)
    e_kin_lf = np.zeros(n_rec)
    e_str = np.zeros(n_rec)
    e_ext = np.zeros(n_rec)
    e_dis = np.zeros(n_rec)
    n_out = len(out_steps)
    U = np.zeros((n_out, mesh.n_nodes, 2))
    V = np.zeros((n_out, mesh.n_nodes, 2))
    SIG = np.zeros((n_out, ngp, 3))
    Q = np.zeros((n_out, ngp, nstate))
    out_of_step = {st: k for k, st in enumerate(out_steps)}

    update_fint()
    update_fext(0.0)
    dissipation = 0.0
    work = 0.0
    half_work = 0.0           # du^{n-1} . F^{n-1} / 2, completed by du^{n-1} . F^n / 2
    v_prev_half_p = None
    for n in range(n_steps + 1):
        t = times[n]
        dt_n = times[n + 1] - t if n < n_steps else times[n] - times[n - 1]
        np.subtract(fext, fint, out=a)
        a *= inv_mass
        if n == 0:
            set_prescribed(v_full, t)
            v_prev_half_p = v_full[pdofs].copy()
            dt_avg = 0.5 * dt_n
        else:
            dt_prev = t - times[n - 1]
            np.multiply(a, 0.5 * dt_prev, out=v_full)
            v_full += v_half
            set_prescribed(v_full, t)
            v_prev_half_p = v_half[pdofs]
            dt_avg = 0.5 * (dt_prev + dt_n)
        np.multiply(a, 0.5 * dt_n, out=v_new)
        v_new += v_full
        set_prescribed(v_new, t + 0.5 * dt_n)
        # total external force F^n: f_ext on free dofs, M a + f_int (= f_ext + reaction)
        # on prescribed ones, with a^n = (v^{n+1/2} - v^{n-1/2}) / ((dt_{n-1} + dt_n)/2)
        F_p = m_p * (v_new[pdofs] - v_prev_half_p) / dt_avg + fint[pdofs]
        if n > 0:
            p_n = _dot(du[pdofs], F_p)
            if tractions:
                p_n += _dot(du, fext) - _dot(du[pdofs], fext[pdofs])
            work += half_work + 0.5 * p_n
        e_kin[n] = 0.5 * float(np.einsum("i,i,i->", mass, v_full, v_full))
        if n > 0:
            e_kin_lf[n] = 0.5 * float(np.einsum("i,i,i->", mass, v_half, v_new))
        else:
            e_kin_lf[n] = e_kin[n]
        e_str[n] = strain_energy()
        e_ext[n] = work
        e_dis[n] = dissipation
        if n in out_of_step:
            k = out_of_step[n]
            U[k] = u.reshape(-1, 2)
            V[k] = v_full.reshape(-1, 2)
            if viscoplastic:
                SIG[k] = sigma
                Q[k] = state
            else:
                SIG[k] = sigma0 + _mat3((mesh.G @ u).reshape(ngp, 3), D)
        if n == n_steps:
            break
        v_half, v_new = v_new, v_half
        np.multiply(v_half, dt_n, out=du)
        u += du
        half_work = 0.5 * _dot(du[pdofs], F_p)
        if tractions:
            half_work += 0.5 * (_dot(du, fext) - _dot(du[pdofs], fext[pdofs]))
        if viscoplastic:
            deps = (mesh.G @ du).reshape(ngp, 3)
            trial = sigma + _mat3(deps, D)
            act0 = model.active(parameters, sigma, state)
            cand = np.flatnonzero(act0 | model.active(parameters, trial, state))
            if cand.size:
                y0 = np.concatenate([sigma[cand], state[cand]], axis=1)
                # points elastic at the start go elastically up to the yield surface first
                s0 = _yield_fraction(model, parameters, sigma[cand], trial[cand], state[cand],
                                     act0[cand])
                y0[:, :3] += s0[:, None] * (trial[cand] - sigma[cand])
                y1, hn, Jn = integrator.integrate(y0, deps[cand] / dt_n, (1.0 - s0) * dt_n,
                                                  h_hint[cand], J_cache[cand])
                h_hint[cand] = hn
                J_cache[cand] = Jn
                s_new = y1[:, :3]
                dvp = deps[cand] - _mat3(s_new - sigma[cand], Dinv)
                dissipation += float(np.einsum("g,gi,gi->", wdet[cand],
                                               0.5 * (s_new + sigma[cand]), dvp))
                trial[cand] = s_new
                state[cand] = y1[:, 3:]
            sigma = trial
        update_fint()
        update_fext(times[n + 1])
        if progress and n % 1000 == 0:
            print(f"step {n}/{n_steps} t={t:.5g} {time.perf_counter() - wall0:.1f}s", flush=True)

    info = dict(n_steps=n_steps, dt_max=dt_max, dt_crit_bound=dt_crit, omega_max_bound=omega,
                dt_min=float(np.diff(times).min()) if n_steps else 0.0,
                wall_s=time.perf_counter() - wall0, n_nodes=mesh.n_nodes,
                n_elements=mesh.n_elements, n_dofs=mesh.n_dofs, n_prescribed=int(pmask.sum()))
    if viscoplastic:
        info["local"] = dict(integrator.stats)
    energy = Energy(times, e_kin, e_kin_lf, e_str, e_ext, e_dis)
    return Result(mesh, times[out_steps], U, V, SIG, Q, state_names, energy, info)
