"""Boundary conditions on named sides, compiled to per-component constraints.

On each side every displacement direction is governed by exactly one of

* a prescribed velocity component ``v_c = f(t)``, or
* a prescribed traction component ``(sigma . n)_c = f(t)``.

A component that the case does not mention is traction-free, so a side that
is not mentioned at all is a free surface.  A symmetry plane is zero normal
velocity with zero tangential traction.

Constraints are imposed on the real boundary particles after each full step
(strong imposition).  For the axis-aligned sides of the lattice,
``(sigma . n)_c = s sigma_{c a}`` where the outward normal is ``s e_a``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .kernel import SUPPORT, cubic_spline
from .operators import Operator, SingularFit, build_operator, fit_weights
from .scene import NORMALS, Scene

TimeFunction = Callable[[float], float]

AXES = {"x": 0, "y": 1}


def stress_index(c: int, a: int, dim: int) -> int:
    """Position of sigma_{ca} in the stress vector (xx, yy, xy) or (xx,)."""
    if dim == 1:
        return 0
    return c if c == a else 2


@dataclass(frozen=True)
class VelocityConstraint:
    side: str
    indices: np.ndarray
    component: int
    value: TimeFunction


@dataclass(frozen=True)
class TractionConstraint:
    side: str
    indices: np.ndarray
    component: int
    stress_index: int
    sign: float  # sigma[stress_index] = sign * traction
    value: TimeFunction


@dataclass(frozen=True)
class Closure:
    """Step-2 gradient of one component at the boundary particles, with boundary data.

    ``operator`` maps ``[values at the virtual particles; prescribed values at
    the particles `known`]`` to gradients at the real particles ``rows``.
    """

    component: int  # index into U = (velocity..., stress...)
    rows: np.ndarray
    known: np.ndarray
    operator: Operator
    #: for each known particle, the constraint giving its value
    sources: tuple


@dataclass
class BoundaryConditions:
    velocity: list[VelocityConstraint]
    traction: list[TractionConstraint]
    #: side -> (indices, side weights, outward normal), for the external power
    sides: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    closures: list[Closure]

    def impose(self, t: float, velocity: np.ndarray, stress: np.ndarray) -> None:
        """Overwrite boundary values with their prescribed values at time t."""
        for tc in self.traction:
            stress[tc.indices, tc.stress_index] = tc.sign * tc.value(t)
        for vc in self.velocity:
            velocity[vc.indices, vc.component] = vc.value(t)

    def zero_stress(self, t: float, shape: tuple[int, int]) -> np.ndarray:
        """Mask ``(n_real, n_stress)`` of the stress components prescribed to be
        zero at time t (free surfaces, symmetry planes)."""
        mask = np.zeros(shape, dtype=bool)
        for tc in self.traction:
            if tc.value(t) == 0.0:
                mask[tc.indices, tc.stress_index] = True
        return mask

    def closed_gradient(self, t: float, u_virtual: np.ndarray, grad: np.ndarray) -> None:
        """Replace, in place, the step-2 gradients ``grad`` (n_real, ncomp, dim) of
        prescribed components at the boundary particles by the fit that also
        uses the prescribed values at time ``t`` (see :func:`build_closures`)."""
        for cl in self.closures:
            known = np.empty(cl.known.size)
            for sl, value in cl.sources:
                known[sl] = value(t)
            data = np.concatenate([u_virtual[:, cl.component], known])[:, None]
            grad[cl.rows, cl.component, :] = cl.operator.gradient(data)[:, 0, :]

    def external_power(self, velocity: np.ndarray, stress: np.ndarray) -> float:
        """P = sum over sides of  integral (sigma . n) . v  ds  (trapezoidal along each side).

        In W (1D, per unit cross-section: W/m^2 x m^2 = W per bar area) or
        W/m (plane stress, per unit thickness).  The terms
        ``w_i n_a sigma_ca v_c`` are flattened once into index and weight
        arrays (this runs twice a step).
        """
        terms = self.__dict__.get("_power_terms")
        if terms is None:
            terms = self.__dict__["_power_terms"] = self._flatten_power(velocity.shape[1])
        particle, component, stress_k, weight = terms
        return float(np.dot(weight, stress[particle, stress_k] * velocity[particle, component]))

    def _flatten_power(self, dim: int):
        parts = []
        for idx, w, n in self.sides.values():
            for c in range(dim):
                for a in range(dim):
                    if n[a] != 0.0:
                        parts.append((idx, np.full(idx.size, c), np.full(idx.size, stress_index(c, a, dim)),
                                      w * n[a]))
        if not parts:
            empty = np.zeros(0, dtype=int)
            return empty, empty, empty, np.zeros(0)
        return tuple(np.concatenate([p[k] for p in parts]) for k in range(4))


def compile_boundary(
    scene: Scene,
    specs: dict[str, dict[str, dict[str, TimeFunction]]],
    tangential: str = "linear",
) -> BoundaryConditions:
    """Compile ``{side: {"velocity": {"x": f}, "traction": {"y": g}}}``.

    Components missing from a side, and sides missing from ``specs``, are
    traction-free.  Raises ``ValueError`` for an unknown side or a component
    that is prescribed twice on one side.  ``tangential`` is
    ``[numerics] tangential_gradient`` as resolved
    (:attr:`tsph_core.case.Case.tangential_fit`): "linear", "quadratic"
    (:func:`tangential_closures` on every side whose tangential velocity is
    not prescribed) or "free" (the same on the sides that prescribe no
    velocity component, the free and loaded ones; a symmetry side keeps the
    linear fit).
    """
    dim = scene.dim
    axes = list(AXES)[:dim]
    velocity, traction, sides = [], [], {}
    for side, idx in scene.sides.items():
        normal = np.array(NORMALS[side][:dim])
        sides[side] = (idx, scene.side_weights[side], normal)
        a = int(np.flatnonzero(normal)[0])
        s = float(normal[a])
        spec = specs.get(side, {})
        vspec, tspec = spec.get("velocity", {}), spec.get("traction", {})
        for name in set(vspec) | set(tspec):
            if name not in axes:
                raise ValueError(f"side {side!r}: unknown component {name!r} (use {axes})")
        for name in axes:
            c = AXES[name]
            if name in vspec and name in tspec:
                raise ValueError(
                    f"side {side!r}: component {name!r} has both a velocity and a traction"
                )
            if name in vspec:
                velocity.append(VelocityConstraint(side, idx, c, vspec[name]))
            else:
                f = tspec.get(name, _zero)
                traction.append(TractionConstraint(side, idx, c, stress_index(c, a, dim), s, f))
    unknown = set(specs) - set(scene.sides)
    if unknown:
        raise ValueError(f"unknown side {sorted(unknown)[0]!r}; sides are {list(scene.sides)}")
    # Impose traction-free conditions before prescribed ones, so that a
    # corner shared by a free side and a loaded side carries the load.
    traction.sort(key=lambda tc: tc.value is not _zero)
    closures = build_closures(scene, velocity, traction)
    if tangential == "quadratic":
        closures = tangential_closures(scene, velocity, closures)
    elif tangential == "free":
        held = {vc.side for vc in velocity}
        closures = tangential_closures(scene, velocity, closures,
                                       sides=[n for n in scene.sides if n not in held])
    elif tangential != "linear":
        raise ValueError(f"unknown tangential gradient {tangential!r}")
    return BoundaryConditions(velocity, traction, sides, closures)


def build_closures(scene: Scene, velocity, traction, datum_weight=None) -> list[Closure]:
    """Boundary closure of the step-2 gradients (docs/numerics.md, "Boundary closure").

    At a boundary particle, step 2 fits the virtual-particle data at
    t^{n+1/2} only on one side.  For every component of U that some side
    prescribes, the gradient at all boundary particles is instead the
    corrected (linear-consistent) fit over the virtual particles *and* the
    boundary particles where that component is known, carrying their
    prescribed values at t^{n+1/2}.  The fitting weight of a boundary datum
    is that of a virtual particle.  This closes the one-sided stencil with
    exact data; it is what makes the scheme stable for free, fixed and mixed
    boundaries (measured in benchmarks/stability.py).

    ``datum_weight``, for studies only (benchmarks/corner_datum.py): a map
    from ``(component, particle)`` to a factor on that datum's fitting
    weight; None (every run) leaves every weight that of a virtual particle.
    """
    dim = scene.dim
    rows = np.unique(np.concatenate(list(scene.sides.values())))
    per_component: dict[int, dict[int, tuple]] = {}
    for vc in velocity:
        for i in vc.indices:
            per_component.setdefault(vc.component, {})[int(i)] = (vc.value, 1.0)
    for tc in traction:  # later constraints win, as in impose()
        for i in tc.indices:
            per_component.setdefault(dim + tc.stress_index, {})[int(i)] = (tc.value, tc.sign)
    closures = []
    for comp, known_map in sorted(per_component.items()):
        known = np.array(sorted(known_map), dtype=np.int64)
        sources = np.vstack([scene.virtual.x, scene.real.x[known]])
        volumes = np.concatenate(
            [scene.virtual.volume, np.full(known.size, scene.virtual.volume[0])]
        )
        for pos, i in enumerate(known if datum_weight else ()):
            volumes[scene.virtual.n + pos] *= datum_weight.get((comp, int(i)), 1.0)
        op = build_operator(scene.real.x[rows], sources, volumes, scene.h)
        groups: dict[tuple, list[int]] = {}
        for pos, i in enumerate(known):
            groups.setdefault(known_map[int(i)], []).append(pos)
        srcs = tuple(
            (np.array(pos), _scaled(f, sign)) for (f, sign), pos in groups.items()
        )
        closures.append(Closure(comp, rows, known, op, srcs))
    return closures


#: support of the quadratic tangential fit, in units of the operators' 2h
TANGENTIAL_REACH = 1.5
#: the same next to a corner whose other side prescribes the component
#: (:func:`corner_fit`): 4h, so that the prescribed data closes the stencil
CORNER_REACH = 2.0


def tangential_fit(scene: Scene, i: int, axis: int,
                   whole: bool = True) -> tuple[np.ndarray, np.ndarray] | None:
    r"""The quadratic-consistent step-2 gradient at the real boundary particle
    ``i`` of a side whose outward normal lies along ``axis``: ``(J, weights)``
    over the virtual particles ``J``, weights of shape ``(|J|, dim)``, or None
    where the stencil is not whole.

    The kernel-weighted least-squares fit of ``1, r, r_a r_b`` (``r = (x_J -
    x_i) / H``, ``H = 1.5 h``, so that the support ``2H = 3h`` holds three
    layers of virtual particles inward, the cubic spline of
    :mod:`tsph_core.kernel`), its gradient the coefficients of ``r`` over
    ``H``.  It is exact on quadratic fields; the linear fit of
    :func:`tsph_core.operators.build_operator`, one-sided at a side, is off
    by ``c`` times the weighted mean normal offset of its stencil (about
    ``-0.53`` spacings) in the tangential derivative of ``c x_n x_t``: first
    order.  *Whole* means that the stencil is its own mirror image along
    the side (checked on the offsets rounded to a thousandth of a
    spacing), which leaves out the particles within three spacings of a
    corner, where the fit was measured to do worse than the linear one
    (docs/numerics.md, "The free side's tangential derivative";
    ``whole=False`` skips the check, for that measurement).
    """
    H = TANGENTIAL_REACH * scene.h
    rel = (scene.virtual.x - scene.real.x[i]) / H
    J = np.flatnonzero(np.linalg.norm(rel, axis=1) < SUPPORT * (1.0 - 1e-12))
    t = 1 - axis
    key = np.round(rel[J] * H / scene.spacing * 1000).astype(np.int64)
    mirrored = key.copy()
    mirrored[:, t] *= -1
    if whole and set(map(tuple, key)) != set(map(tuple, mirrored)):
        return None
    return _quadratic_fit(scene.real.x[i], scene.virtual.x, scene.virtual.volume, H)


def corner_fit(scene: Scene, i: int, closure: Closure) -> tuple[np.ndarray, np.ndarray] | None:
    """The quadratic fit of :func:`tangential_fit` at a side particle ``i``
    next to a corner whose other side prescribes the component, where the
    whole stencil is cut: over the virtual particles *and* the closure's
    prescribed data (``closure.known``, with a virtual particle's volume, as
    in :func:`build_closures`) within 4h (:data:`CORNER_REACH`).  Returns
    ``(J, weights)`` with ``J`` indexing the closure's sources (virtual
    particles, then its known ones), or None where the fit is singular.
    Measured (docs/numerics.md, "The free side's tangential derivative"):
    with 3h and no prescribed data, the rows by the corners lost v_y's
    far-field rate; with these fits it reaches 1.74."""
    sources = np.vstack([scene.virtual.x, scene.real.x[closure.known]])
    volumes = np.concatenate([scene.virtual.volume,
                              np.full(closure.known.size, scene.virtual.volume[0])])
    return _quadratic_fit(scene.real.x[i], sources, volumes, CORNER_REACH * scene.h)


def _quadratic_fit(x: np.ndarray, sources: np.ndarray, volumes: np.ndarray,
                   H: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The kernel-weighted least-squares fit of ``1, r, r_a r_b`` (``r = (x_J
    - x) / H``) over the ``sources`` within ``2H``: ``(J, gradient weights
    (|J|, 2))``, or None for a moment matrix with condition above 1e10."""
    rel = (sources - x) / H
    q = np.linalg.norm(rel, axis=1)
    J = np.flatnonzero(q < SUPPORT * (1.0 - 1e-12))
    r = rel[J]
    w = cubic_spline(q[J], H, 2) * volumes[J]
    basis = np.column_stack([np.ones(J.size), r[:, 0], r[:, 1],
                             r[:, 0] ** 2, r[:, 0] * r[:, 1], r[:, 1] ** 2])
    try:  # the operators' moving-least-squares solve, one target
        coeff, _ = fit_weights(np.zeros(J.size, dtype=np.int64), w, basis, 1, max_cond=1e10)
    except SingularFit:
        return None
    return J, np.ascontiguousarray(coeff[:, 1:3] / H)


def tangential_closures(scene: Scene, velocity, closures: list[Closure],
                        whole: bool = True, sides=None) -> list[Closure]:
    """``[numerics] tangential_gradient = "quadratic"``: at the particles of
    every 2D side whose tangential velocity is not prescribed (free,
    symmetry and traction sides), the step-2 gradient of the tangential
    velocity becomes :func:`tangential_fit` where its stencil is whole.

    Next to a corner whose other side prescribes that component (a fixed or
    loaded side meeting a free one), the particles whose stencil is cut
    take :func:`corner_fit` instead, which the prescribed data closes.  The
    velocity's other component, the stresses and every other particle keep
    their fits.  Where some other side prescribes the tangential component,
    its :class:`Closure` has a row at every boundary particle and those
    rows' weights are replaced; otherwise a closure with no known data is
    added (and there is no corner fit).  Both backends
    read the closures, so neither needs code of its own for this.  A
    particle where some side prescribes the tangential component (a corner)
    keeps its fit; ``whole`` is :func:`tangential_fit`'s.  ``sides``: the
    names of the sides that take the fit (None: every side)."""
    if scene.dim != 2:
        return closures
    prescribed = {(vc.side, vc.component) for vc in velocity}
    held = {(int(i), vc.component) for vc in velocity for i in vc.indices}
    by_component = {cl.component: cl for cl in closures}
    fits: dict[int, dict[int, tuple]] = {}
    for side, idx in scene.sides.items():
        axis = int(np.flatnonzero(np.array(NORMALS[side][:2]))[0])
        t = 1 - axis
        if (side, t) in prescribed or (sides is not None and side not in sides):
            continue
        for k, i in enumerate(idx):
            if (int(i), t) in held:
                continue
            fit = tangential_fit(scene, int(i), axis, whole)
            end = idx[0] if k < idx.size // 2 else idx[-1]
            if fit is None and (int(end), t) in held:  # next to a corner that prescribes t
                fit = corner_fit(scene, int(i), by_component[t])
            if fit is not None:
                fits.setdefault(t, {})[int(i)] = fit
    out = list(closures)
    for comp, rows_fit in sorted(fits.items()):
        at = next((k for k, cl in enumerate(out) if cl.component == comp), None)
        if at is None:
            rows = np.array(sorted(rows_fit), dtype=np.int64)
            op = _csr([rows_fit[int(r)] for r in rows], scene.virtual.n)
            out.append(Closure(comp, rows, np.zeros(0, dtype=np.int64), op, ()))
            continue
        cl, op = out[at], out[at].operator
        entries = []
        for r, row in enumerate(cl.rows):
            if int(row) in rows_fit:
                entries.append(rows_fit[int(row)])
            else:
                lo, hi = op.indptr[r], op.indptr[r + 1]
                entries.append((op.indices[lo:hi], op.grad[lo:hi]))
        out[at] = Closure(cl.component, cl.rows, cl.known, _csr(entries, op.n_source),
                          cl.sources)
    return out


def _csr(entries, n_source: int) -> Operator:
    """A gradient-only :class:`Operator` from per-row ``(indices, weights)``
    (its interpolation weights are zero: a closure uses the gradient only)."""
    counts = [len(j) for j, _ in entries]
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    indices = np.concatenate([j for j, _ in entries]).astype(np.int64)
    grad = np.ascontiguousarray(np.concatenate([g for _, g in entries]))
    return Operator(indptr, indices, np.zeros(indices.size), grad, n_source)


def _scaled(f: TimeFunction, sign: float) -> TimeFunction:
    if sign == 1.0:
        return f
    return lambda t: sign * f(t)


def _zero(t: float) -> float:
    return 0.0


def is_free(tc: TractionConstraint) -> bool:
    """True for a traction-free component (one the case did not prescribe)."""
    return tc.value is _zero


@dataclass(frozen=True)
class Following:
    """The free sides' particles whose velocity follows the interior
    (``[numerics] free_side = "follow"``; docs/numerics.md, "A free side that
    follows the interior").

    After every step a particle ``b`` of a side with no constraint but zero
    traction (every component free), its two corner particles left out, takes

        v_b = v_i + s d g,    g_a = -(D_at / D_aa) dv_t/dt,    g_t = -dv_a/dt,

    where ``i`` is the particle one spacing in, ``s e_a`` the side's outward
    normal, ``t`` the tangential axis, and the tangential derivatives are
    central differences along the side at ``i``: the traction-free
    conditions in rate form, ``sigma_dot_aa = sigma_dot_at = 0`` for the
    elastic matrix ``D``, with the normal derivative one-sided to first
    order (the second-order one-sided form is unstable, measured in
    benchmarks/free_side_extrapolation.py).  All sides are updated from the
    velocities before the update.  For an elastic solid, or the elastic
    update of the split coupling, these are the exact rate conditions.  Where
    the source acts inside the step (the taylor coupling), the conditions
    are those of ``sigma_dot = D (eps_dot - eps_dot_vp)``, and the step's
    viscoplastic strain rate at ``i`` (:meth:`plastic_rate`) adds
    ``(D eps_dot_vp)_a / D_aa`` to ``g_a`` and ``(D eps_dot_vp)_s / D_ss`` to
    ``g_t`` (``s`` the shear component).

    ``b`` also takes the stress components its traction leaves free
    (``sigma_tt``, and ``sigma_zz`` in plane strain) and the state variables
    of ``i``.  With the velocity alone the step grows (4.0e-5 a step on a
    21 x 21 lattice with a fixed base and top, 4.9e-5 on the 21 x 41 half
    sample: the followers' sigma_tt, fed by a slaved velocity, has no
    momentum balance to return it); with the copy it is stable up to
    ``D_at / D_aa = 0.35`` as measured (benchmarks/free_side_stability.py),
    at the price of a first-order stress at the side."""

    particles: np.ndarray  # b
    inner: np.ndarray  # i
    ahead: np.ndarray  # i's neighbours along the side, forward and back
    behind: np.ndarray
    axis: np.ndarray  # a of each b
    sign: np.ndarray  # s of each b
    spacing: float
    normal_row: np.ndarray  # D[a, :] / D_aa of each b, (n_b, ns); D_at / D_aa at column t
    shear_row: np.ndarray  # D[s, :] / D_ss, (ns,)
    copied: np.ndarray  # the stress components of each b its traction leaves free, (n_b, ns)
    compliance: np.ndarray  # C = D^-1, for the strain energy the copy changes

    def plastic_rate(self, rate: np.ndarray, before: np.ndarray, after: np.ndarray,
                     dt: float) -> np.ndarray:
        """The step's viscoplastic strain rate at the inner particles,
        ``eps_dot_vp = eps_dot - C (sigma_after - sigma_before) / dt``, from the
        real particles' step-2 strain rate and their stress before and after
        the step's stress update (before the filter); (n_b, ns), zero to
        round-off where a particle stayed elastic."""
        i = self.inner
        return rate[i] - (after[i] - before[i]) @ self.compliance.T / dt

    def apply(self, velocity: np.ndarray, stress: np.ndarray, volume: np.ndarray,
              density: float, plastic: np.ndarray | None = None,
              state: np.ndarray | None = None) -> tuple[float, np.ndarray]:
        """Overwrite the followers' velocity and copy the inner particles' free
        stress components (``copied``) and their ``state`` (the model's state
        variables, if any: the material history that goes with the stress,
        which a follower's own source would otherwise integrate from a stress
        the copy resets every step); returns the energy that changed,
        ``sum V_b [rho/2 (|v_b'|^2 - |v_b|^2) + 1/2 (s_b'.C s_b' - s_b.C s_b)]``
        (counted as the work of the velocity constraints), and ``v_b' - v_b``.
        ``plastic`` is the viscoplastic strain rate at the inner particles
        (:meth:`plastic_rate`), or None for an elastic update."""
        b, rows, a = self.particles, np.arange(self.particles.size), self.axis
        t = 1 - a
        grad = (velocity[self.ahead] - velocity[self.behind]) / (2.0 * self.spacing)
        new = velocity[self.inner].copy()
        step = self.sign * self.spacing
        new[rows, a] -= step * self.normal_row[rows, t] * grad[rows, t]
        new[rows, t] -= step * grad[rows, a]
        if plastic is not None:
            new[rows, a] += step * np.einsum("ij,ij->i", self.normal_row, plastic)
            new[rows, t] += step * (plastic @ self.shear_row)
        change = new - velocity[b]
        work = 0.5 * density * float(np.sum(volume[b][:, None] * (new ** 2 - velocity[b] ** 2)))
        velocity[b] = new
        s_new = np.where(self.copied, stress[self.inner], stress[b])
        C = self.compliance
        work += 0.5 * float(np.sum(volume[b] * (np.einsum("ij,jk,ik->i", s_new, C, s_new)
                                                - np.einsum("ij,jk,ik->i", stress[b], C, stress[b]))))
        stress[b] = s_new
        if state is not None:
            state[b] = state[self.inner]
        return work, change


def following(scene: Scene, boundary: BoundaryConditions, elastic: np.ndarray) -> Following:
    """The :class:`Following` particles of a 2D rectangle's free sides: the
    sides on which every component is traction-free and none is prescribed."""
    if scene.dim != 2:
        raise ValueError("a free side that follows the interior is for 2D lattices")
    free: dict[str, int] = {}
    for tc in boundary.traction:
        if is_free(tc):
            free[tc.side] = free.get(tc.side, 0) + 1
    nx = scene.sides["bottom"].size  # particles are numbered x-fastest: i + nx j
    step = {"left": 1, "right": -1, "bottom": nx, "top": -nx}  # to the particle one in
    parts = {k: [] for k in ("b", "i", "ahead", "behind", "axis", "sign")}
    for side, idx in scene.sides.items():
        if free.get(side, 0) != 2:
            continue
        normal = np.array(NORMALS[side][:2])
        a = int(np.flatnonzero(normal)[0])
        inner = idx + step[side]
        k = np.arange(1, idx.size - 1)
        parts["b"].append(idx[k])
        parts["i"].append(inner[k])
        parts["ahead"].append(inner[k + 1])
        parts["behind"].append(inner[k - 1])
        parts["axis"].append(np.full(k.size, a))
        parts["sign"].append(np.full(k.size, normal[a]))
    cat = {key: (np.concatenate(v) if v else np.zeros(0)) for key, v in parts.items()}
    ints = {key: cat[key].astype(np.int64) for key in ("b", "i", "ahead", "behind", "axis")}
    axis = ints["axis"]
    normal_row = elastic[axis] / elastic[axis, axis][:, None]
    shear = stress_index(0, 1, 2)
    copied = np.ones((axis.size, elastic.shape[0]), dtype=bool)
    copied[np.arange(axis.size), axis] = False  # sigma_aa and sigma_at are held at zero
    copied[:, shear] = False
    return Following(ints["b"], ints["i"], ints["ahead"], ints["behind"], axis,
                     cat["sign"].astype(float), scene.spacing,
                     normal_row, elastic[shear] / elastic[shear, shear], copied,
                     np.linalg.inv(elastic))


def predictor_cells(scene: Scene, boundary: BoundaryConditions) -> np.ndarray:
    """The virtual particles whose step-1 support holds a particle of a side
    with a prescribed traction component (free, symmetry or loaded): where
    step 1's closed predictor replaces the seed's
    (:meth:`tsph_core.integrator.TaylorIntegrator._step1_velocity`).

    There step 1's divergence of the real stresses is a fit that ignores the
    prescribed traction, as step 2's was before the closure; everywhere else
    the two predictors agree to second order and the seed's is kept, with
    its stability (docs/numerics.md, "The step-1 predictor")."""
    held = np.zeros(scene.real.n, dtype=bool)
    for tc in boundary.traction:
        held[tc.indices] = True
    rv = scene.rv
    hits = np.add.reduceat(held[rv.indices].astype(np.int64), rv.indptr[:-1]) \
        if rv.indices.size else np.zeros(rv.n_target, dtype=np.int64)
    return np.flatnonzero(hits > 0).astype(np.int64)
