r"""The compiled backend: one fused, threaded step (``[numerics] backend = "compiled"``).

It runs the same scheme as the reference NumPy path of
:mod:`tsph_core.integrator` (the oracle it is tested against), with

* the elastic two-step update (seed eqs. 10-13), the boundary closure of
  the step-2 gradients, the fourth-order filter, the strong imposition, the
  displacement and strain integrals in one compiled call per step
  (:func:`elastic_step`), over buffers allocated once;
* the viscoplastic relaxations of the split coupling integrated particle by
  particle in compiled code from the model's kernel
  (:func:`tsph_core.pointwise.relax`), or, for a model without a kernel, by
  the NumPy path (:func:`tsph_core.source.relax`);
* everything fixed for the run (CSR operators, closure rows, constraint
  tables, held-stress stiffnesses per particle) flattened once here.

Time functions of the loads stay Python callables: each step evaluates each
distinct one once (a handful of calls, independent of the particle count).
Loops over targets run under numba ``prange``; every output value is written
by one iteration and sums are taken serially, so results are bit-identical
for any thread count (``[numerics] threads``).
"""
from __future__ import annotations

import numba
import numpy as np
from numba import prange

from . import hourglass, pointwise, source
from .boundary import is_free
from .integrator import held_stiffness
from .scene import Scene

#: virtual particles per parallel chunk of step 1 (scratch allocated per chunk)
CHUNK = 256


@numba.njit(parallel=True, cache=True)
def elastic_step(rv_ptr, rv_idx, rv_w, rv_g, vr_ptr, vr_idx, vr_w, vr_g,
                 cl_row, cl_comp, cl_ptr, cl_src, cl_grad, cl_slot, f_half,
                 im_part, im_col, im_slot, im_sign, f_end,
                 D, inv_rho, dt, eps, velocity, stress, displacement, strain, strain_rate,
                 u, uh, g2, a, b, d):
    """One elastic two-step update with closure, filter and imposition, in place.

    Step 1 (seed eqs. 10, 12) at each virtual particle from the real data::

        v_half = N_rv v + dt/2 div(G_rv sigma) / rho,   s_half = N_rv s + dt/2 D eps(G_rv v)

    Step 2 (seed eqs. 11, 13) at each real particle::

        v += dt div(G_vr s_half) / rho,    s += dt D eps(G_vr v_half)

    where the closure entries ``(cl_row, cl_comp)`` replace the step-2 gradient
    by their fit over the virtual data and the prescribed values
    (``cl_src < 0`` names slot ``-1 - cl_src`` of ``f_half[cl_slot]``).  Then
    the fourth-order filter ``u -= eps (P d - d)``, ``d = P u - u``,
    ``P = N_vr N_rv``, and the constraints ``u[im_part, im_col] =
    im_sign * f_end[im_slot]`` in order (later ones win).  Finally
    ``displacement += dt/2 (v_old + v)`` and ``strain += dt eps``.
    """
    nr, dim = velocity.shape
    ns = stress.shape[1]
    nc = dim + ns
    nv = rv_ptr.size - 1
    for i in prange(nr):
        for c in range(dim):
            u[i, c] = velocity[i, c]
        for c in range(ns):
            u[i, dim + c] = stress[i, c]
    # step 1: real (t^n) -> virtual (t^{n+1/2}), in chunks so that the
    # scratch is allocated once per chunk, not once per particle
    for ch in prange((nv + CHUNK - 1) // CHUNK):
        val = np.empty(nc)
        gr = np.empty((nc, dim))
        rate = np.empty(ns)
        for j in range(ch * CHUNK, min(nv, (ch + 1) * CHUNK)):
            val[:] = 0.0
            gr[:, :] = 0.0
            for k in range(rv_ptr[j], rv_ptr[j + 1]):
                src = rv_idx[k]
                w = rv_w[k]
                for c in range(nc):
                    f = u[src, c]
                    val[c] += w * f
                    for e in range(dim):
                        gr[c, e] += f * rv_g[k, e]
            if dim == 1:
                uh[j, 0] = val[0] + 0.5 * dt * inv_rho * gr[1, 0]
                rate[0] = gr[0, 0]
            else:
                uh[j, 0] = val[0] + 0.5 * dt * inv_rho * (gr[2, 0] + gr[4, 1])
                uh[j, 1] = val[1] + 0.5 * dt * inv_rho * (gr[4, 0] + gr[3, 1])
                rate[0] = gr[0, 0]
                rate[1] = gr[1, 1]
                rate[2] = gr[0, 1] + gr[1, 0]
            for c in range(ns):
                acc = 0.0
                for e in range(ns):
                    acc += D[c, e] * rate[e]
                uh[j, dim + c] = val[dim + c] + 0.5 * dt * acc
    # step 2: gradients at the real particles from the virtual data
    for i in prange(nr):
        for c in range(nc):
            for e in range(dim):
                g2[i, c, e] = 0.0
        for k in range(vr_ptr[i], vr_ptr[i + 1]):
            src = vr_idx[k]
            for c in range(nc):
                f = uh[src, c]
                for e in range(dim):
                    g2[i, c, e] += f * vr_g[k, e]
    # boundary closure: each (row, component) entry is written once
    for q in prange(cl_row.size):
        i, c = cl_row[q], cl_comp[q]
        for e in range(dim):
            g2[i, c, e] = 0.0
        for k in range(cl_ptr[q], cl_ptr[q + 1]):
            src = cl_src[k]
            f = uh[src, c] if src >= 0 else f_half[cl_slot[-1 - src]]
            for e in range(dim):
                g2[i, c, e] += f * cl_grad[k, e]
    for i in prange(nr):
        if dim == 1:
            strain_rate[i, 0] = g2[i, 0, 0]
            u[i, 0] += dt * inv_rho * g2[i, 1, 0]
        else:
            strain_rate[i, 0] = g2[i, 0, 0]
            strain_rate[i, 1] = g2[i, 1, 1]
            strain_rate[i, 2] = g2[i, 0, 1] + g2[i, 1, 0]
            u[i, 0] += dt * inv_rho * (g2[i, 2, 0] + g2[i, 4, 1])
            u[i, 1] += dt * inv_rho * (g2[i, 4, 0] + g2[i, 3, 1])
        for c in range(ns):
            acc = 0.0
            for e in range(ns):
                acc += D[c, e] * strain_rate[i, e]
            u[i, dim + c] += dt * acc
    if eps != 0.0:
        _roundtrip(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_w, u, a, b)
        for i in prange(nr):
            for c in range(nc):
                d[i, c] = b[i, c] - u[i, c]
        _roundtrip(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_w, d, a, b)
        for i in prange(nr):
            for c in range(nc):
                u[i, c] -= eps * (b[i, c] - d[i, c])
    for q in range(im_part.size):
        u[im_part[q], im_col[q]] = im_sign[q] * f_end[im_slot[q]]
    for i in prange(nr):
        for c in range(dim):
            displacement[i, c] += 0.5 * dt * (velocity[i, c] + u[i, c])
            velocity[i, c] = u[i, c]
        for c in range(ns):
            stress[i, c] = u[i, dim + c]
            strain[i, c] += dt * strain_rate[i, c]


@numba.njit(parallel=True, cache=True)
def _interpolate_into(ptr, idx, weights, f, out):
    """out_i = sum_J N_iJ f_J over the CSR neighbours (operators.csr_interpolate, in place)."""
    nc = f.shape[1]
    for i in prange(ptr.size - 1):
        for c in range(nc):
            out[i, c] = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            w = weights[k]
            for c in range(nc):
                out[i, c] += w * f[idx[k], c]


@numba.njit(cache=True)
def _roundtrip(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_w, f, a, b):
    """b = N_vr (N_rv f), through the virtual buffer a."""
    _interpolate_into(rv_ptr, rv_idx, rv_w, f, a)
    _interpolate_into(vr_ptr, vr_idx, vr_w, a, b)


@numba.njit(cache=True)
def impose(im_part, im_col, im_slot, im_sign, f_end, velocity, stress):
    """The constraints of :func:`elastic_step` alone (after a relaxation)."""
    dim = velocity.shape[1]
    for q in range(im_part.size):
        c = im_col[q]
        value = im_sign[q] * f_end[im_slot[q]]
        if c < dim:
            velocity[im_part[q], c] = value
        else:
            stress[im_part[q], c - dim] = value


@numba.njit(cache=True)
def boundary_power(part, comp, stress_k, weight, velocity, stress):
    """P = sum_k w_k sigma[p_k, s_k] v[p_k, c_k] (BoundaryConditions.external_power)."""
    acc = 0.0
    for k in range(part.size):
        acc += weight[k] * (stress[part[k], stress_k[k]] * velocity[part[k], comp[k]])
    return acc


@numba.njit(cache=True)
def first_bad(field, limit):
    """Flat index of the first entry with ``not |x| <= limit`` (NaN included), or -1."""
    flat = field.ravel()
    for k in range(flat.size):
        if not abs(flat[k]) <= limit:
            return k
    return -1


class _Slots:
    """Distinct time functions of a run, evaluated once per sampling time."""

    def __init__(self):
        self.functions: list = []
        self._index: dict[int, int] = {}

    def slot(self, f) -> int:
        key = id(f)
        if key not in self._index:
            self._index[key] = len(self.functions)
            self.functions.append(f)
        return self._index[key]

    def values(self, t: float) -> np.ndarray:
        return np.array([float(f(t)) for f in self.functions] or [0.0])


class CompiledIntegrator:
    """The split-coupling (or source-free) step of :class:`tsph_core.integrator.TaylorIntegrator`,
    compiled.  Same attributes after :meth:`step`: ``dissipated``, ``active_fraction``,
    ``work``, ``power_end``, ``strain_rate``, and ``hourglass`` for the diagnostics."""

    def __init__(self, scene: Scene, elastic, density, boundary, model=None, parameters=None,
                 numerics=None):
        from .integrator import StepOptions

        self.numerics = numerics or StepOptions()
        if self.numerics.filter_order != 4 or self.numerics.hourglass:
            raise ValueError("the compiled backend implements the fourth-order filter "
                             "without hourglass stiffness; use backend = 'reference'")
        if model is not None and self.numerics.source_coupling != "split":
            raise ValueError("source_coupling = 'taylor' runs on backend = 'reference' only")
        self.scene, self.elastic, self.density, self.boundary = scene, elastic, density, boundary
        self.model, self.parameters = model, parameters
        #: the boundary-mode projector, for the spurious-energy diagnostic only
        self.hourglass = hourglass.build(scene.rv, scene.vr, scene.real.volume, stiffness=False)
        self.dim = dim = scene.dim
        nr, nv, ns = scene.real.n, scene.virtual.n, elastic.shape[0]
        nc = dim + ns
        self.dissipated = self.active_fraction = self.work = self.power_end = 0.0
        self.strain_rate = np.zeros((nr, ns))
        self._bufs = (np.zeros((nr, nc)), np.zeros((nv, nc)), np.zeros((nr, nc, dim)),
                      np.zeros((nv, nc)), np.zeros((nr, nc)), np.zeros((nr, nc)))
        self._ops = tuple(np.ascontiguousarray(x) for op in (scene.rv, scene.vr)
                          for x in (op.indptr, op.indices, op.interp, op.grad))
        self._slots_half, self._slots_end = _Slots(), _Slots()
        self._closure = self._flatten_closures() if self.numerics.boundary_closure else \
            self._flatten_closures(empty=True)
        self._impose = self._flatten_constraints()
        self._power = boundary._flatten_power(dim)
        self._work = np.zeros(nr)
        self._status = np.zeros(nr, dtype=np.int64)
        self.compliance = np.linalg.inv(elastic)
        if model is not None:
            self._compiled_source = pointwise.has_kernel(model)
            if self._compiled_source:
                self._prm = np.ascontiguousarray(model.pack(parameters), dtype=float)
            self._held_key = None
            #: prescribed non-zero tractions: the held pattern can change in time
            self._loaded = any(not is_free(tc) for tc in boundary.traction)
            self._stiffs, self._stiff_id = self._held_stiffnesses(0.0)

    # -- set-up ----------------------------------------------------------------
    def _flatten_closures(self, empty=False):
        rows, comps, ptr, src, grad, slot = [], [], [0], [], [], []
        nv = self.scene.virtual.n
        for cl in [] if empty else self.boundary.closures:
            # slot of each known datum in f_half: one entry per datum
            base = len(slot)
            slot.extend([0] * cl.known.size)
            for positions, f in cl.sources:
                for p in np.atleast_1d(positions):
                    slot[base + int(p)] = self._slots_half.slot(f)
            op = cl.operator
            for r, row in enumerate(cl.rows):
                rows.append(int(row))
                comps.append(cl.component)
                cols = op.indices[op.indptr[r]:op.indptr[r + 1]]
                src.extend(np.where(cols < nv, cols, -1 - (base + cols - nv)))
                grad.append(op.grad[op.indptr[r]:op.indptr[r + 1]])
                ptr.append(ptr[-1] + cols.size)
        dim = self.dim
        return (np.array(rows, dtype=np.int64), np.array(comps, dtype=np.int64),
                np.array(ptr, dtype=np.int64), np.array(src, dtype=np.int64),
                np.ascontiguousarray(np.concatenate(grad) if grad else np.zeros((0, dim))),
                np.array(slot or [0], dtype=np.int64))

    def _flatten_constraints(self):
        part, col, slot, sign = [], [], [], []
        dim = self.dim
        for tc in self.boundary.traction:
            part.append(tc.indices)
            col.append(np.full(tc.indices.size, dim + tc.stress_index))
            slot.append(np.full(tc.indices.size, self._slots_end.slot(tc.value)))
            sign.append(np.full(tc.indices.size, tc.sign))
        for vc in self.boundary.velocity:
            part.append(vc.indices)
            col.append(np.full(vc.indices.size, vc.component))
            slot.append(np.full(vc.indices.size, self._slots_end.slot(vc.value)))
            sign.append(np.ones(vc.indices.size))
        if not part:
            z = np.zeros(0, dtype=np.int64)
            return z, z, z, np.zeros(0)
        return (np.concatenate(part).astype(np.int64), np.concatenate(col).astype(np.int64),
                np.concatenate(slot).astype(np.int64), np.concatenate(sign).astype(float))

    def _held_stiffnesses(self, t):
        """One stiffness per held-stress pattern and the pattern of each particle:
        rebuilt only when the set of zero prescribed stresses changes (a load
        that passes through zero), never per step otherwise."""
        held = self.boundary.zero_stress(t, self.strain_rate.shape)
        key = held.tobytes()
        if key == self._held_key:
            return self._stiffs, self._stiff_id
        self._held_key = key
        patterns, group = np.unique(held, axis=0, return_inverse=True)
        stiffs = np.ascontiguousarray(np.stack([held_stiffness(self.elastic, p) for p in patterns]))
        return stiffs, np.ascontiguousarray(group.ravel().astype(np.int64))

    # -- the step ----------------------------------------------------------------
    def step(self, t, dt, velocity, stress, state, displacement, power_start=None,
             strain=None):
        """Advance in place from t to t + dt; ``displacement`` and ``strain``
        (the total strain integral) are advanced too."""
        p0 = self.power(velocity, stress) if power_start is None else power_start
        strain = np.zeros_like(stress) if strain is None else strain
        displacement = np.zeros_like(velocity) if displacement is None else displacement
        if self.model is None:
            self._elastic(t, dt, velocity, stress, displacement, strain)
            self.dissipated = 0.0
        else:
            first = self._relax(t, stress, state, 0.5 * dt)
            self._elastic(t, dt, velocity, stress, displacement, strain)
            second = self._relax(t + dt, stress, state, 0.5 * dt)
            impose(*self._impose, self._slots_end.values(t + dt), velocity, stress)
            self.dissipated = first + second
        self.power_end = self.power(velocity, stress)
        self.work = 0.5 * dt * (p0 + self.power_end)

    def power(self, velocity, stress) -> float:
        return boundary_power(*self._power, velocity, stress)

    def _elastic(self, t, dt, velocity, stress, displacement, strain):
        elastic_step(*self._ops, *self._closure, self._slots_half.values(t + 0.5 * dt),
                     *self._impose, self._slots_end.values(t + dt),
                     self.elastic, 1.0 / self.density, dt, self.numerics.filter_eps,
                     velocity, stress, displacement, strain, self.strain_rate, *self._bufs)

    def _relax(self, t, stress, state, tau):
        if self._loaded:
            self._stiffs, self._stiff_id = self._held_stiffnesses(t)
        if not self._compiled_source:
            return self._relax_numpy(t, stress, state, tau)
        n = pointwise.relax(self.model.kernel, self._prm, self._stiffs, self._stiff_id,
                            self.compliance, self.scene.real.volume, stress, state, tau,
                            pointwise.RTOL, self._work, self._status)
        self.active_fraction = n / stress.shape[0]
        bad = np.flatnonzero(self._status)
        if bad.size:
            reason = pointwise.failure(self._status[bad[0]], pointwise.MAX_STEPS)
            raise source.SourceIntegrationError(bad, f"{reason} (model {self.model.name})")
        return float(self._work.sum())

    def _relax_numpy(self, t, stress, state, tau):
        """A model without a kernel: the NumPy relaxation of the reference path."""
        m, prm = self.model, self.parameters
        act = np.flatnonzero(source.active(m, prm, stress, state))
        self.active_fraction = act.size / stress.shape[0]
        if not act.size:
            return 0.0
        s0 = stress[act]
        stiff = self._stiffs[self._stiff_id[act]]
        try:
            stress[act], state[act] = source.relax(m, prm, stiff, s0, state[act], tau,
                                                   self.numerics.source_substep_limit)
        except source.SourceIntegrationError as exc:
            raise exc.remap(act) from exc.__cause__
        work = source.source_work(self.elastic, s0, stress[act], np.zeros_like(s0), tau)
        return float(np.sum(self.scene.real.volume[act] * work))

