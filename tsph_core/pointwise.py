r"""Compiled, per-particle integration of the viscoplastic source from a model kernel.

A model's pointwise kernel (:mod:`tsph_core.model`, ``KERNEL_SIGNATURE``)
works on the full tensor ``(xx, yy, zz, xy)``.  This module projects it to
the in-plane stress vector of the scene (``(xx,)`` uniaxial stress,
``(xx, yy, xy)`` plane stress with ``sigma_zz = 0``) and integrates the
local relaxation ODE of the split coupling at frozen total strain,

    sigma' = -D' eps_dot_vp(sigma, q),      q' = q_dot(sigma, q),

particle by particle, each with its own steps (no lock-step over the
stiffest particle).  ``D'`` is the particle's stiffness: the elastic matrix,
or its Schur complement where a stress component is held at zero
(:func:`tsph_core.integrator.held_stiffness`).

**The method: ROS3P**, the three-stage, third-order, A-stable Rosenbrock
method of Lang & Verwer (BIT 41, 2001), in the transformed form of Hairer &
Wanner (*Solving ODEs II*, eq. IV.7.25) with the model's analytic Jacobian
``J`` and ``A = I/(g h) - J``::

    A u_i = f(y + sum_j a_ij u_j) + sum_j (c_ij / h) u_j,    y+ = y + sum_i m_i u_i,

with an embedded second-order solution (weights ``m^``) whose difference
is the local error estimate, measured in the scaled max norm of
:func:`tsph_core.source._scales` (the largest stress component of the
particle, ``|q| + 1e-3`` for each state variable).  A step is accepted
below ``rtol`` and the next ``h`` is ``0.9 err^(-1/3)`` times the last.
Linearly implicit: no Newton iteration that can stall, one LU of a
``(ns + nstate)`` matrix and three kernel calls per step.  The orders were
checked against Radau (tests/test_backends.py); on the seed's soil sample
ROS3P reached a given accuracy in 0.3-0.5 of the time of the L-stable
second-order ROS2 of Verwer et al. (1999), whose first-order error
estimate forces ``h ~ rtol^(1/2)`` (docs/numerics.md, "Source integration,
compiled").

A particle whose integration fails (non-finite rates, or more than
``MAX_STEPS`` steps) is reported through ``status``; the caller turns it
into :class:`tsph_core.source.SourceIntegrationError` (exit status 3).

**No reference counting in the per-particle code.**  The helpers that a
particle's integration calls (:func:`relax_one` down to :func:`_lu`), and
the shipped models' kernels, are compiled with ``_nrt=False``, numba's
option for code without its runtime: they allocate nothing and work on
arrays that the caller owns, and numba would otherwise increment and
decrement an atomic reference count for array arguments and views at
every call.  It gave 1.26 times on the main job's source calls
(benchmarks/source_loop.py; the fields bit for bit the same).  A function
compiled so must not allocate an array; numba refuses to compile one that
does.
"""
from __future__ import annotations

import functools

import numba
import numpy as np
from numba import prange, types
from numba.core import cgutils
from numba.experimental import function_type as _function_type
from numba.extending import intrinsic

from .model import KERNEL_SIGNATURE

#: ROS3P (Lang & Verwer, BIT 41, 2001) in the transformed form of Hairer &
#: Wanner, *Solving ODEs II*, eq. IV.7.25: gamma = 1/2 + sqrt(3)/6
GAMMA = 0.5 + np.sqrt(3.0) / 6.0
A21 = A31 = 1.0 / GAMMA
A32 = 0.0
C21 = -1.607695154586736
C31 = -3.464101615137755
C32 = -1.732050807568877
#: weights of the third-order solution and of the embedded second-order one
B1, B2, B3 = 2.0, 5.773502691896258e-01, 4.226497308103742e-01
E1, E2, E3 = 2.113248654051871, 1.0, 4.226497308103742e-01
#: local error tolerance of the compiled relaxation (scaled max norm).  On
#: soil_half to 0.025 s the stress is then 1.5e-3 (max norm, relative) from a
#: tightly integrated reference run, where the reference path's defaults are
#: 3.2e-3 from it; 1e-6 gives 9e-5 at 1.8x the run time (docs/numerics.md)
RTOL = 1e-4
#: most steps one particle may take over one relaxation interval
MAX_STEPS = 5000
#: the stiffness cap of :func:`relax_one` (``stiff_limit``) never makes a step
#: shorter than this fraction of the interval
STIFF_LIMIT_STEPS_MIN = 1.0 / 200.0
#: particles per parallel chunk (scratch arrays are allocated per chunk)
CHUNK = 64

KERNEL_TYPE = types.FunctionType(KERNEL_SIGNATURE)
_v, _m = types.float64[::1], types.float64[:, ::1]
# explicit signatures taking the kernel as a first-class function (or, for
# the per-step relax, its address): compiled once, cached on disk, and
# shared by every model
_RELAX_SIG = types.int64(types.int64[::1], _v, types.float64[:, :, ::1], types.int64[::1], _m, _v,
                         _m, _m, types.float64, types.float64, _v, types.int64[::1])
_EVAL_SIG = types.Tuple((_m, _m))(KERNEL_TYPE, _v, _m, _m)
_PATH_SIG = types.UniTuple(types.int64, 2)(KERNEL_TYPE, _v, _m, _v, _v, types.int64,
                                           types.float64, types.float64, types.float64,
                                           types.int64, _m, types.int64[::1])
_ACTIVE_SIG = types.boolean[::1](KERNEL_TYPE, _v, _m, _m)

#: status codes
OK, NONFINITE, TOO_MANY_STEPS = 0, 1, 2


def address(kernel, sig=KERNEL_SIGNATURE) -> np.ndarray:
    """``int64[2]``: the two entry points of a compiled kernel that a
    first-class function value holds, its C wrapper and its Numba function.

    The per-step loops (:func:`relax`, :func:`tsph_core.fused.source_in_step`)
    take this array instead of the kernel and rebuild the function value
    with :func:`_kernel_at`.  Passing the kernel object itself from Python
    cost 66-101 us a call against 0.6-1.0 us (benchmarks/kernel_handoff.py):
    Numba looks both addresses up through its Python API on every call
    (``numba.experimental.function_type``), which on a 1D bar of 201
    particles was 64 % of a step.  Computed once per run; the
    kernel must stay alive meanwhile (a model class holds it).  With
    ``sig``, the same for another explicitly typed function: ROS3P, called
    through its address by the threaded loops (:func:`function_at`)."""
    jit = getattr(_function_type, "_get_jit_address", None)
    return np.array([_function_type._get_wrapper_address(kernel, sig),
                     jit(kernel, sig) if jit is not None else 0], dtype=np.int64)


def function_at(fn_type):
    """An intrinsic ``f(c_addr, jit_addr)`` giving the ``fn_type`` value whose
    :func:`address` is ``(c_addr, jit_addr)``: the struct Numba builds when
    it unboxes a first-class function object, filled from the two
    addresses (a zero ``jit_addr`` is called through the C wrapper).

    A call through it is not linked into the caller: a caller that calls
    a compiled function directly links that function's code into its own
    and generates its machine code again (docs/benchmarks.md,
    "Compilation")."""
    @intrinsic
    def at(typingctx, c_addr, jit_addr):
        def codegen(context, builder, signature, args):
            fn = cgutils.create_struct_proxy(fn_type)(context, builder)
            ptr = context.get_value_type(types.voidptr)
            names = set(context.data_model_manager[fn_type]._fields)
            for name in names:
                setattr(fn, name, cgutils.get_null_value(ptr))
            setattr(fn, "c_addr" if "c_addr" in names else "addr", builder.inttoptr(args[0], ptr))
            if "jit_addr" in names:
                fn.jit_addr = builder.inttoptr(args[1], ptr)
            return fn._getvalue()

        return fn_type(types.int64, types.int64), codegen

    return at


#: the type of :func:`_scratch`'s tuple, and the signature of :func:`relax_one`
#: and its copies as first-class functions: the threaded loops call them
#: through their address (:func:`_relax_loop`,
#: :func:`tsph_core.fused.source_in_step`)
SCRATCH_TYPE = types.Tuple((_v, _v, _v, _v, _m) + (_v,) * 8 + (_m, _m, types.int64[::1]))
RELAX_ONE_SIG = types.UniTuple(types.int64, 2)(
    KERNEL_TYPE, _v, _m, _v, _v, types.int64, types.int64, types.float64, types.float64,
    types.float64, SCRATCH_TYPE, types.float64, types.int64)
RELAX_ONE_TYPE = types.FunctionType(RELAX_ONE_SIG)
_relax_at = function_at(RELAX_ONE_TYPE)


#: the kernel whose :func:`address` is ``(c_addr, jit_addr)``, as a
#: ``KERNEL_TYPE`` value (:func:`function_at`)
_kernel_at = function_at(KERNEL_TYPE)


def typed_on_first_call(signature, **options):
    """``numba.njit(signature, cache=True, **options)``, applied on the first
    call instead of at import, for the functions called from Python: each
    explicitly typed function loads its machine code from Numba's cache at
    about 70 ms, which ``import tsph_core.pointwise`` (and so ``tsph check``)
    need not pay for the ones it does not call.  The cache entry is the one
    the decorator at import would use (same function, same signature)."""
    def wrap(py):
        compiled = None

        @functools.wraps(py)
        def call(*args):
            nonlocal compiled
            if compiled is None:
                compiled = numba.njit(signature, cache=True, **options)(py)
            return compiled(*args)

        call.py_func = py
        return call

    return wrap


def failure(code: int, max_steps: int, interval: str = "interval") -> str:
    """The words for a failed status ``code``, as SourceIntegrationError's reason."""
    if code == NONFINITE:
        return "gave a non-finite rate"
    return f"needed more than {max_steps} ROS3P steps in one {interval}"


@numba.njit(cache=True, _nrt=False)
def _components_to_tensor(rows, i, col, ns, sig4):
    """The ``ns`` stress components ``rows[i, col:col + ns]`` -> (xx, yy, zz,
    xy): 1D (s, 0, 0, 0); uniaxial strain (xx, l) -> (xx, l, l, 0); plane
    stress (xx, yy, xy) -> (xx, yy, 0, xy); plane strain (xx, yy, xy, zz) ->
    (xx, yy, zz, xy).  Read element by element, so that a per-particle loop
    passes the whole array and an index rather than a row view."""
    sig4[0] = rows[i, col]
    sig4[1] = sig4[2] = sig4[3] = 0.0
    if ns == 2:  # uniaxial strain: the lateral stress on yy and zz
        sig4[1] = sig4[2] = rows[i, col + 1]
    if ns >= 3:
        sig4[1] = rows[i, col + 1]
        sig4[3] = rows[i, col + 2]
    if ns == 4:
        sig4[2] = rows[i, col + 3]


@numba.njit(cache=True, _nrt=False)
def _copy_stiffness(stiffs, k, stiff):
    """``stiff[:] = stiffs[k]``, element by element, into the particle's
    scratch."""
    for a in range(stiff.shape[0]):
        for b in range(stiff.shape[1]):
            stiff[a, b] = stiffs[k, a, b]


@numba.njit(cache=True, _nrt=False)
def _plane(ns, j):
    """Tensor component (of xx, yy, zz, xy) of component j of a stress array
    of ns components, and the engineering factor of its strain."""
    if ns == 1:
        return 0, 1.0
    if j == 2:
        return 3, 2.0
    if j == 3:
        return 2, 1.0
    return j, 1.0


@numba.njit(cache=True, _nrt=False)
def _rate_of(ns, j, r4):
    """Engineering component j (of a stress array of ns components) of the
    tensor rate ``r4`` (xx, yy, zz, xy): uniaxial strain's lateral component
    is r_yy + r_zz, the conjugate of the lateral stress."""
    if ns == 2 and j == 1:
        return r4[1] + r4[2]
    c, w = _plane(ns, j)
    return w * r4[c]


@numba.njit(cache=True, _nrt=False)
def _rate_of_column(ns, j, jac4, b):
    """:func:`_rate_of` applied to column ``b`` of the kernel's Jacobian: the
    derivative of engineering component j of eps_vp with respect to the
    kernel's variable b (no scratch: this runs in every ROS3P stage)."""
    if ns == 2 and j == 1:
        return jac4[1, b] + jac4[2, b]
    c, w = _plane(ns, j)
    return w * jac4[c, b]


@numba.njit(cache=True, _nrt=False)
def _rhs(kernel, prm, stiff, drive, y, ns, nq, sig4, qv, ep4, qd, jac4, f, jac, want_jac):
    """f = (drive - D' eps_vp, q_dot) at y = (sigma, q) and, with want_jac, its Jacobian.

    ``drive`` is the elastic stress rate ``D' eps_dot`` of a strain-driven
    material point, zero for the relaxation at frozen strain.

    Plane stress: sigma = (xx, yy, 0, xy), eps_eng = (e_xx, e_yy, 2 e_xy);
    plane strain: sigma = (xx, yy, zz, xy) from (xx, yy, xy, zz), eps_eng =
    (e_xx, e_yy, 2 e_xy, e_zz); uniaxial stress: sigma = (xx, 0, 0, 0),
    eps_eng = e_xx; uniaxial strain: sigma = (xx, l, l, 0) from (xx, l),
    eps_eng = (e_xx, e_yy + e_zz)."""
    for a in range(4):
        sig4[a] = 0.0
    for a in range(ns):
        sig4[_plane(ns, a)[0]] = y[a]
    if ns == 2:
        sig4[2] = y[1]
    for k in range(nq):  # a contiguous copy: a slice would be copied on every call
        qv[k] = y[ns + k]
    active = kernel(prm, sig4, qv, ep4, qd, jac4, want_jac)
    for i in range(ns):
        acc = 0.0
        for j in range(ns):
            acc += stiff[i, j] * _rate_of(ns, j, ep4)
        f[i] = drive[i] - acc
    for k in range(nq):
        f[ns + k] = qd[k]
    if want_jac:
        for col in range(ns + nq):
            # d(eps_vp, q_dot) / d y[col], the kernel's column b; the lateral
            # stress of uniaxial strain moves yy and zz together (column 2 too)
            b = _plane(ns, col)[0] if col < ns else 4 + col - ns
            both = ns == 2 and col == 1
            for i in range(ns):
                acc = 0.0
                for j in range(ns):
                    d = _rate_of_column(ns, j, jac4, b)
                    if both:
                        d += _rate_of_column(ns, j, jac4, np.int64(2))
                    acc += stiff[i, j] * d
                jac[i, col] = -acc
            for k in range(nq):
                jac[ns + k, col] = jac4[4 + k, b] + (jac4[4 + k, 2] if both else 0.0)
    return active


@numba.njit(cache=True, _nrt=False, inline="always")
def _lu_n(a, piv, n):
    """In-place LU with partial pivoting of a small square matrix, rows
    swapped whole (so that ``P A = L U``), the diagonal of U stored as its
    reciprocal so that :func:`_solve_n` multiplies where it would divide (the
    three ROS3P stages would make 15 divisions, each some 20 cycles and in
    the dependency chain); False if a pivot is zero or not finite."""
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            v = abs(a[i, k])
            if v > big:
                big, p = v, i
        piv[k] = p
        if not (big > 0.0 and big < np.inf):  # NaN fails both
            return False
        if p != k:
            for j in range(n):
                t = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = t
        r = 1.0 / a[k, k]
        a[k, k] = r
        for i in range(k + 1, n):
            f = a[i, k] * r
            a[i, k] = f
            for j in range(k + 1, n):
                a[i, j] -= f * a[k, j]
    return True


@numba.njit(cache=True, _nrt=False, inline="always")
def _solve_n(a, piv, b, n):
    """Solve ``A x = b`` in place with the factors of :func:`_lu_n`: the row
    swaps in order, then the two triangular solves."""
    for k in range(n):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(n):
        acc = b[i]
        for j in range(i):
            acc -= a[i, j] * b[j]
        b[i] = acc
    for k in range(n - 1, -1, -1):
        acc = b[k]
        for j in range(k + 1, n):
            acc -= a[k, j] * b[j]
        b[k] = acc * a[k, k]


@numba.njit(cache=True, _nrt=False)
def _lu(a, piv):
    """:func:`_lu_n` for the matrix's size, the common sizes of the ROS3P
    system as constants so that its loops unroll: 4 and 5, plane stress
    with one or two state variables (von Mises, Cam-Clay)."""
    n = a.shape[0]
    if n == 5:
        return _lu_n(a, piv, 5)
    if n == 4:
        return _lu_n(a, piv, 4)
    return _lu_n(a, piv, n)


@numba.njit(cache=True, _nrt=False)
def _solve(a, piv, b):
    """:func:`_solve_n` for the matrix's size (the constant sizes of :func:`_lu`)."""
    n = a.shape[0]
    if n == 5:
        _solve_n(a, piv, b, 5)
    elif n == 4:
        _solve_n(a, piv, b, 4)
    else:
        _solve_n(a, piv, b, n)


@numba.njit(cache=True, _nrt=False)
def relax_one(kernel, prm, stiff, drive, y, ns, nq, tau, rtol, floor, w, stiff_limit,
              max_steps):
    """:func:`_relax_one_n`: ROS3P over tau for one particle, in place on y;
    returns (status, steps)."""
    return _relax_one_n(kernel, prm, stiff, drive, y, ns, nq, tau, rtol, floor, w, stiff_limit,
                        max_steps)


@numba.njit(cache=True, _nrt=False)
def relax_one_plane_stress_2(kernel, prm, stiff, drive, y, ns, nq, tau, rtol, floor, w,
                             stiff_limit, max_steps):
    """:func:`relax_one` with the sizes of plane stress with two state
    variables (the Cam-Clay soil samples), ``ns = 3`` and ``nq = 2``, as
    constants, so that the loops over the 5 components unroll: the same
    operations in the same order, 1.08-1.15 times faster on the main job's
    source calls (docs/benchmarks.md, "The source loop, 2026-12-24").  A second copy of the
    ROS3P code, about 3.5 s more to compile, so only the taylor coupling's
    source on such a scene uses it (:func:`tsph_core.fused._compiled_source`);
    ``ns`` and ``nq`` are taken for the signature and not read."""
    return _relax_one_n(kernel, prm, stiff, drive, y, 3, 2, tau, rtol, floor, w, stiff_limit,
                        max_steps)


@numba.njit(cache=True, _nrt=False, inline="always")
def _relax_one_n(kernel, prm, stiff, drive, y, ns, nq, tau, rtol, floor, w, stiff_limit,
                 max_steps):
    """ROS3P over tau for one particle, in place on y; returns (status, steps).

    ``drive`` is the elastic stress rate (:func:`_rhs`): all zero for the
    relaxation at frozen strain, where a particle below yield at the start
    stays there and takes no step.  ``w`` is scratch of :func:`_scratch`.
    ``floor`` is the stress-scale floor (1e-9 of the largest stiffness, as in
    :func:`tsph_core.source._scales`).  ``stiff_limit`` > 0 caps each step at
    ``lambda h <= stiff_limit``, ``lambda`` the row-sum norm of the Jacobian
    scaled like the error norm, but never below
    :data:`STIFF_LIMIT_STEPS_MIN` of ``tau`` (the material point; 0, no cap,
    in the particle scheme).  More than ``max_steps`` steps is a failure.
    Callers pass every argument, ``max_steps`` as ``np.int64(...)``: an
    omitted default, or a constant, which numba types as a literal, would
    compile another copy of this function for each caller (1.5-3 s each on
    an empty cache)."""
    sig4, qv, ep4, qd, jac4, f0, fs, u1, u2, u3, ys, est, scale, jac, m, piv = w
    k = ns + nq
    driven = False
    for i in range(ns):
        driven = driven or drive[i] != 0.0
    smax = 0.0
    for i in range(ns):
        smax = max(smax, abs(y[i]))
    for i in range(ns):
        scale[i] = smax + floor
    for i in range(nq):
        scale[ns + i] = abs(y[ns + i]) + 1e-3
    t = 0.0
    h = tau
    steps = 0
    fresh = False  # f0 and jac belong to the current y
    while t < tau * (1.0 - 1e-12):
        if steps >= max_steps:
            return TOO_MANY_STEPS, steps
        if not fresh:
            active = _rhs(kernel, prm, stiff, drive, y, ns, nq, sig4, qv, ep4, qd, jac4, f0, jac,
                          np.bool_(True))
            if not active and steps == 0 and not driven:
                return OK, 0
            fresh = True
            if stiff_limit > 0.0:
                lam = 0.0
                for i in range(k):
                    row = 0.0
                    for j in range(k):
                        row += abs(jac[i, j]) * scale[j]
                    lam = max(lam, row / scale[i])
                if lam * h > stiff_limit:
                    h = max(stiff_limit / lam, STIFF_LIMIT_STEPS_MIN * tau)
        h = min(h, tau - t)
        # A = I/(g h) - J, factorised once for the three stages
        for i in range(k):
            for j in range(k):
                m[i, j] = -jac[i, j]
            m[i, i] += 1.0 / (GAMMA * h)
        if not _lu(m, piv):
            return NONFINITE, steps
        for i in range(k):
            u1[i] = f0[i]
        _solve(m, piv, u1)
        for i in range(k):
            ys[i] = y[i] + A21 * u1[i]
        _rhs(kernel, prm, stiff, drive, ys, ns, nq, sig4, qv, ep4, qd, jac4, fs, jac4,
             np.bool_(False))
        for i in range(k):
            u2[i] = fs[i] + C21 / h * u1[i]
        _solve(m, piv, u2)
        for i in range(k):
            ys[i] = y[i] + A31 * u1[i] + A32 * u2[i]
        _rhs(kernel, prm, stiff, drive, ys, ns, nq, sig4, qv, ep4, qd, jac4, fs, jac4,
             np.bool_(False))
        for i in range(k):
            u3[i] = fs[i] + (C31 * u1[i] + C32 * u2[i]) / h
        _solve(m, piv, u3)
        for i in range(k):
            est[i] = (B1 - E1) * u1[i] + (B2 - E2) * u2[i] + (B3 - E3) * u3[i]
        err = 0.0
        for i in range(k):
            e = abs(est[i]) / scale[i]
            if not e <= err:  # NaN propagates
                err = e
        err /= rtol
        steps += 1
        if not np.isfinite(err):
            if h < 1e-14 * tau:
                return NONFINITE, steps
            h *= 0.25
            continue
        if err <= 1.0:
            for i in range(k):
                y[i] += B1 * u1[i] + B2 * u2[i] + B3 * u3[i]
            t += h
            fresh = False
        h *= min(4.0, max(0.2, 0.9 / np.cbrt(max(err, 1e-12))))
    for i in range(k):
        if not np.isfinite(y[i]):
            return NONFINITE, steps
    return OK, steps


@numba.njit(cache=True)
def _abs_max(a):
    """``np.abs(a).max()`` of a matrix, as a loop.  The threaded loops
    (:func:`relax`, :func:`tsph_core.fused.source_in_step`) call this and
    :func:`_zeros` and :func:`_total` instead of writing the array
    expressions: under ``parallel=True`` numba makes each array expression
    a parallel loop of its own, a gufunc to compile, about 3 s of the 16 s
    that source_in_step took to compile on an empty cache (13.0 s without
    them, measured in one process each on this machine)."""
    m = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            m = max(m, abs(a[i, j]))
    return m


@numba.njit(cache=True)
def _zeros(n):
    """``np.zeros(n)`` outside a parallel loop (:func:`_abs_max`)."""
    z = np.empty(n)
    for i in range(n):
        z[i] = 0.0
    return z


@numba.njit(cache=True)
def _total(counts):
    """``counts.sum()`` outside a parallel loop (:func:`_abs_max`)."""
    t = 0
    for c in range(counts.size):
        t += counts[c]
    return t


@numba.njit(cache=True)
def spread_stride(nchunk):
    """A stride coprime with ``nchunk``, near ``0.618 nchunk``: iteration
    ``c`` of a parallel loop over chunks takes chunk ``(c * stride) %
    nchunk``, so that every chunk is visited once and any run of consecutive
    iterations (one thread's share under numba's static division of a
    prange) is spread over the whole index range.  The particles that yield
    lie in bands, which fill a few contiguous index ranges: at step 1,600 of
    the main job, 1,734 of the 1,900 ROS3P steps of the virtual particles'
    source fell in the second half of their range, so that the second of two
    threads did nine tenths of the work (docs/benchmarks.md, "The source
    loop")."""
    if nchunk < 3:
        return 1
    s = max(1, int(0.618034 * nchunk))
    while True:
        a, b = s, nchunk
        while b:
            a, b = b, a % b
        if a == 1:
            return s
        s += 1


@numba.njit(cache=True)
def _scratch(ns, nq):
    k = ns + nq
    return (np.empty(4), np.empty(nq), np.empty(4), np.empty(nq), np.empty((4 + nq, 4 + nq)),
            np.empty(k), np.empty(k), np.empty(k), np.empty(k), np.empty(k), np.empty(k),
            np.empty(k), np.empty(k), np.empty((k, k)), np.empty((k, k)),
            np.empty(k, dtype=np.int64))


@functools.cache
def _relax_one_at() -> np.ndarray:
    """:func:`relax_one`'s :func:`address`, taken (and the function compiled
    or loaded from the cache) on first use.  The compiled callers below take
    it, and call ROS3P through it rather than linking in its code
    (:func:`function_at`)."""
    return address(relax_one, RELAX_ONE_SIG)


def relax_point(kernel, prm, stiff, drive, y, ns, nq, tau, rtol, floor):
    """:func:`relax_one` for one particle called from Python (tests, tools),
    with its own scratch; returns ``(status, steps)``
    (:func:`_relax_point`)."""
    return _relax_point(_relax_one_at(), kernel, prm, stiff, drive, y, ns, nq, tau, rtol, floor)


@typed_on_first_call(types.UniTuple(types.int64, 2)(
    types.int64[::1], KERNEL_TYPE, _v, _m, _v, _v, types.int64, types.int64, types.float64,
    types.float64, types.float64))
def _relax_point(relax_at, kernel, prm, stiff, drive, y, ns, nq, tau, rtol, floor):
    """:func:`relax_point`, explicitly typed, so compiled once and cached for
    every model; a call of ``relax_one`` itself with a model's kernel would
    be compiled anew in each process."""
    return _relax_at(relax_at[0], relax_at[1])(kernel, prm, stiff, drive, y, ns, nq, tau, rtol,
                                               floor, _scratch(ns, nq), 0.0, np.int64(MAX_STEPS))


def relax(kernel_at, prm, stiffs, stiff_id, compliance, volume, stress, state, tau, rtol,
          work, status):
    """Relax every real particle over tau, in place; returns the number active
    (:func:`_relax_loop`, given :func:`relax_one`'s address)."""
    return _relax_loop(_relax_one_at(), kernel_at, prm, stiffs, stiff_id, compliance, volume,
                       stress, state, tau, rtol, work, status)


@typed_on_first_call(types.int64(types.int64[::1], *_RELAX_SIG.args), parallel=True)
def _relax_loop(relax_at, kernel_at, prm, stiffs, stiff_id, compliance, volume, stress, state,
                tau, rtol, work, status):
    """Relax every real particle over tau, in place; returns the number active.

    ``kernel_at`` is the model kernel's :func:`address`;
    ``stiffs[stiff_id[i]]`` is particle i's stiffness; ``work[i]`` receives
    the energy density dissipated, ``sigma_mid : Delta eps_vp`` with
    ``Delta eps_vp = -C (sigma_new - sigma_old)`` at frozen strain (C the
    compliance), times the volume; ``status[i]`` an error code
    (:data:`OK`, :data:`NONFINITE`, :data:`TOO_MANY_STEPS`).  Each particle is
    integrated independently, so the result does not depend on the thread
    count.  ``relax_at`` is :func:`relax_one`'s address: called through
    it, ROS3P's code is not linked into this loop and compiled again with
    it (:func:`function_at`)."""
    kernel = _kernel_at(kernel_at[0], kernel_at[1])
    relax = _relax_at(relax_at[0], relax_at[1])
    n, ns = stress.shape
    nq = state.shape[1]
    floor = 1e-9 * _abs_max(stiffs[0])
    nchunk = (n + CHUNK - 1) // CHUNK
    counts = np.empty(nchunk, dtype=np.int64)
    frozen = _zeros(ns)
    stride = spread_stride(nchunk)  # the bands' particles shared among the threads
    # no array expression in this function (see _abs_max): only the prange
    for c in prange(nchunk):
        counts[c] = 0
        first = (c * stride) % nchunk * CHUNK
        w = _scratch(ns, nq)
        sig4, qv, ep4, qd, jac4 = w[0], w[1], w[2], w[3], w[4]
        y = np.empty(ns + nq)
        old = np.empty(ns)
        stiff = np.empty((ns, ns))
        for i in range(first, min(n, first + CHUNK)):
            # the yield check alone first: most particles are elastic, and
            # this costs a fifth of a call of relax_one that takes no step
            _components_to_tensor(stress, i, np.int64(0), ns, sig4)
            for a in range(nq):
                qv[a] = state[i, a]
            status[i] = OK
            work[i] = 0.0
            if not kernel(prm, sig4, qv, ep4, qd, jac4, False):
                continue
            for a in range(ns):
                y[a] = stress[i, a]
                old[a] = stress[i, a]
            for a in range(nq):
                y[ns + a] = state[i, a]
            _copy_stiffness(stiffs, stiff_id[i], stiff)
            code, steps = relax(kernel, prm, stiff, frozen, y, ns, nq, tau, rtol, floor, w,
                                0.0, np.int64(MAX_STEPS))
            status[i] = code
            work[i] = 0.0
            if steps == 0 or code != OK:
                continue
            counts[c] += 1
            for a in range(ns):
                stress[i, a] = y[a]
            for a in range(nq):
                state[i, a] = y[ns + a]
            acc = 0.0
            for a in range(ns):
                d = 0.0
                for b in range(ns):
                    d -= compliance[a, b] * (y[b] - old[b])
                acc += 0.5 * (old[a] + y[a]) * d
            work[i] = volume[i] * acc
    return _total(counts)


def strain_path(kernel, prm, stiff, drive, y, nq, dt, rtol, stiff_limit, max_steps, out,
                substeps):
    """A material point driven at a constant strain rate, ``out[0] = y`` to
    ``out[-1]`` (:func:`_strain_path`, given :func:`relax_one`'s address)."""
    return _strain_path(_relax_one_at(), kernel, prm, stiff, drive, y, nq, dt, rtol, stiff_limit,
                        max_steps, out, substeps)


@typed_on_first_call(types.UniTuple(types.int64, 2)(types.int64[::1], *_PATH_SIG.args))
def _strain_path(relax_at, kernel, prm, stiff, drive, y, nq, dt, rtol, stiff_limit, max_steps,
                 out, substeps):
    """A material point driven at a constant strain rate, ``out[0] = y`` to ``out[-1]``.

    Each of the ``out.shape[0] - 1`` intervals of length ``dt`` is one call
    of :func:`relax_one` with the elastic stress rate ``drive = D eps_dot``
    (error-controlled ROS3P steps).  An interval that starts below yield and
    whose elastic trial ends above it is split at the crossing, found by
    bisection on the elastic path, so that the kink of ``<F - F0>`` falls
    on a step boundary.  ``substeps[k]`` is the number of ROS3P steps of interval k.
    Returns ``(status, interval)``: :data:`OK` and the number of intervals,
    or the error code and the interval that failed.  ``relax_at`` is
    :func:`relax_one`'s address."""
    relax = _relax_at(relax_at[0], relax_at[1])
    ns = y.shape[0] - nq
    w = _scratch(ns, nq)
    sig4, qv, ep4, qd, jac4, f0, fs, u1, u2, u3, ys, est, scale, jac, m, piv = w
    floor = 1e-9 * np.abs(stiff).max()
    zero = np.zeros(ns)
    for j in range(y.shape[0]):
        out[0, j] = y[j]
    substeps[0] = 0
    for k in range(1, out.shape[0]):
        tau = dt
        if not _rhs(kernel, prm, stiff, zero, y, ns, nq, sig4, qv, ep4, qd, jac4, f0, jac,
                    np.bool_(False)):
            for j in range(ns):
                ys[j] = y[j] + dt * drive[j]
            for j in range(nq):
                ys[ns + j] = y[ns + j]
            if _rhs(kernel, prm, stiff, zero, ys, ns, nq, sig4, qv, ep4, qd, jac4, f0, jac,
                    np.bool_(False)):
                # the interval crosses the yield surface: go elastically to the
                # crossing (bisection on the elastic path), so that the kink of
                # <F - F0> falls on a step boundary
                lo, hi = 0.0, 1.0
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    for j in range(ns):
                        ys[j] = y[j] + mid * dt * drive[j]
                    if _rhs(kernel, prm, stiff, zero, ys, ns, nq, sig4, qv, ep4, qd, jac4, f0,
                            jac, np.bool_(False)):
                        hi = mid
                    else:
                        lo = mid
                for j in range(ns):
                    y[j] += hi * dt * drive[j]
                tau = (1.0 - hi) * dt
        code, steps = relax(kernel, prm, stiff, drive, y, ns, nq, tau, rtol, floor, w,
                            stiff_limit, max_steps)
        substeps[k] = steps
        if code != OK:
            return code, k
        for j in range(y.shape[0]):
            out[k, j] = y[j]
    return OK, out.shape[0] - 1


@typed_on_first_call(_EVAL_SIG)
def evaluate(kernel, prm, stress, state):
    """Vectorised source from the kernel: engineering eps_vp (n, ns) and q_dot (n, nq)."""
    n, ns = stress.shape
    nq = state.shape[1]
    ep = np.zeros((n, ns))
    qrate = np.zeros((n, nq))
    sig4, ep4, qd, jac4 = np.empty(4), np.empty(4), np.empty(nq), np.empty((4 + nq, 4 + nq))
    for i in range(n):
        _components_to_tensor(stress, i, np.int64(0), ns, sig4)
        kernel(prm, sig4, state[i], ep4, qd, jac4, False)
        for j in range(ns):
            ep[i, j] = _rate_of(ns, j, ep4)
        for k in range(nq):
            qrate[i, k] = qd[k]
    return ep, qrate


@typed_on_first_call(_ACTIVE_SIG)
def evaluate_active(kernel, prm, stress, state):
    """The kernel's yield check for every particle."""
    n, ns = stress.shape
    nq = state.shape[1]
    out = np.zeros(n, dtype=np.bool_)
    sig4, ep4, qd, jac4 = np.empty(4), np.empty(4), np.empty(nq), np.empty((4 + nq, 4 + nq))
    for i in range(n):
        _components_to_tensor(stress, i, np.int64(0), ns, sig4)
        out[i] = kernel(prm, sig4, state[i], ep4, qd, jac4, False)
    return out


def has_kernel(model) -> bool:
    """Whether a model supplies the pointwise form (``pack`` and ``kernel``)."""
    return getattr(model, "kernel", None) is not None and getattr(model, "pack", None) is not None


def derived_source(model):
    """``(source, active)`` for a model that has only a kernel: the vectorised
    protocol functions computed by the compiled loops above."""
    def source(parameters, stress, state):
        return evaluate(model.kernel, model.pack(parameters),
                        np.ascontiguousarray(stress, dtype=float),
                        np.ascontiguousarray(state, dtype=float))

    def active(parameters, stress, state):
        return evaluate_active(model.kernel, model.pack(parameters),
                               np.ascontiguousarray(stress, dtype=float),
                               np.ascontiguousarray(state, dtype=float))

    return staticmethod(source), staticmethod(active)
