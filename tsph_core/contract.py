"""The model contract, checked when a model is loaded (and by plugin authors).

:func:`check_model` is what :func:`tsph_core.registry.load` runs once on every
model, and what a plugin's own test suite calls
(``tsph_core.testing.check_model(MyModel)``, or ``tsph models --check NAME``).
It checks, in order:

1. **declarations**: a class with a docstring, ``name``, ``Parameters``
   derived from :class:`tsph_core.model.ElasticParameters` with every field's
   description carrying its units in brackets (``"fluidity [1/s]"``),
   ``state`` a tuple of :class:`~tsph_core.model.StateVariable` (unique
   names; a string ``initial`` names a parameter), ``has_source`` a bool,
   and ``protocol`` (optional) one of :data:`SUPPORTED_PROTOCOLS`;
2. **signatures**: ``source(parameters, stress, state)`` and
   ``active(parameters, stress, state)``; ``pack`` and ``kernel`` together,
   the kernel compiled with :data:`tsph_core.model.KERNEL_SIGNATURE`;
3. **a probe**: with the model's ``example`` parameters (or the ones given),
   ``active`` on 40 stresses per modelling hypothesis (1D uniaxial stress
   and plane stress; 1e-6 E to 1e-2 E in compression, tension, shear and
   mixed directions, so below and above a yield stress in that range), at
   the declared initial state, then ``source`` on the active ones.  The results must have the right
   shapes (``(n, nstress)`` and ``(n, nstate)``, no broadcasting) and be
   finite; a kernel must agree with a model's own ``source`` to 1e-8; and,
   unless the model declares ``isotropic = False``, the plane-stress rate
   must rotate with the stress (frame indifference: ``eps_vp(R sigma R^T)
   = R eps_vp(sigma) R^T``), which is what catches a tensor shear returned
   where the engineering one is due.  A kernel's derivatives must match
   central differences of its rates to 1e-4.

A failure raises :class:`ModelContractError`: one paragraph naming the
model, where it came from and the problem.  A model without ``example``
whose ``Parameters`` need values is probed when a case supplies them
(:class:`tsph_core.case.Case` calls :func:`probe` with the case's
parameters), not at load.
"""
from __future__ import annotations

import inspect
import re

import numpy as np

from .model import KERNEL_SIGNATURE, PROTOCOL_VERSION, ElasticParameters, StateVariable
from .registry import ModelError

#: protocol versions this core runs: 1 (vectorised source only) and 2 (adds
#: the optional pointwise kernel)
SUPPORTED_PROTOCOLS = (1, PROTOCOL_VERSION)
#: agreement asked of a kernel and the model's own vectorised source
KERNEL_SOURCE_RTOL = 1e-8
#: agreement asked of a kernel's derivatives and central differences of its
#: rates (columns scaled by the size of their variable)
JACOBIAN_RTOL = 1e-4
#: agreement asked of the rotated rates (frame indifference), relative to
#: the largest rate of the probe
ISOTROPY_RTOL = 1e-6
_UNITS = re.compile(r"\[[^\]]*\]")


class ModelContractError(ModelError, ValueError):
    """A model that breaks the contract; the message names it and the problem."""


def check_model(cls, parameters=None, origin: str | None = None) -> None:
    """Check ``cls`` against the model contract (module docstring); raise
    :class:`ModelContractError` on the first problem.

    ``parameters`` (a dict or the model's ``Parameters``) are used for the
    probe; by default the model's ``example``.  ``origin`` names where the
    class came from, for the message."""
    where = f" ({origin})" if origin else ""
    if inspect.isclass(cls):
        label = f"model {getattr(cls, 'name', cls.__name__)!r}{where}"
    else:  # a module, a function, a number: named by where it was found
        label = f"model {origin or repr(cls)}"

    def fail(problem):
        raise ModelContractError(f"{label}: {problem}")

    _declarations(cls, fail)
    from .registry import _complete

    cls = _complete(cls)  # a kernel-only model gets its derived source
    _signatures(cls, fail)
    prm = _parameters(cls, parameters, fail)
    if prm is not None:
        probe(cls, prm, origin)


#: the stress-array sizes of the hypotheses, and their names
HYPOTHESIS_OF_SIZE = {1: "uniaxial stress", 2: "uniaxial strain", 3: "plane stress",
                      4: "plane strain"}
_COMPONENTS_OF_SIZE = {1: "xx", 2: "xx, yy + zz", 3: "xx, yy, gamma_xy",
                       4: "xx, yy, gamma_xy, zz"}


def probe(cls, parameters, origin: str | None = None, sizes=(1, 3)) -> None:
    """The probe of item 3 of the contract, with the given parameters, in the
    hypotheses of stress-array ``sizes`` (1 uniaxial stress, 3 plane stress,
    4 plane strain, 2 uniaxial strain: a case in either adds its own)."""
    where = f" ({origin})" if origin else ""
    label = f"model {cls.name!r}{where}"

    def fail(problem):
        raise ModelContractError(f"{label}: {problem}")

    prm = parameters if isinstance(parameters, cls.Parameters) else \
        _parameters(cls, parameters, fail)
    if not cls.has_source:
        return
    for ns in sizes:
        stress = probe_stresses(prm.E, ns)
        state = np.tile([sv.initial_value(prm) for sv in cls.state],
                        (stress.shape[0], 1)).reshape(stress.shape[0], len(cls.state))
        on = _call_active(cls, prm, stress, state, fail)
        if not on.any():
            continue
        # the protocol passes only active particles to source
        stress, state = stress[on], state[on]
        ep, qd = _call_source(cls, prm, stress, state, fail)
        if _has_kernel(cls):
            _jacobian_agrees(cls, prm, stress, state, fail)
            if not getattr(cls, "_derived_source", False):
                _kernel_agrees(cls, prm, stress, state, ep, qd, fail)
        if ns == 3 and getattr(cls, "isotropic", True):
            _frame_indifferent(cls, prm, stress, state, ep, fail)


def probe_stresses(E: float, ns: int) -> np.ndarray:
    """40 probe stresses [Pa]: 8 directions x 5 magnitudes, 1e-6 E to 1e-2 E."""
    if ns == 1:
        dirs = np.array([[-1.0], [1.0], [-0.25], [0.25], [-0.5], [0.5], [-2.0], [2.0]])
    elif ns == 2:  # uniaxial strain: (xx, lateral)
        dirs = np.array([[-1.0, -0.4], [1.0, 0.4], [-1.0, 0.0], [0.0, -1.0], [-0.3, -1.0],
                         [0.5, -0.5], [-2.0, -0.5], [1.0, 1.0]])
    else:
        dirs = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, -1.0, 0.0],
                         [0.0, 0.0, 1.0], [-1.0, -0.3, 0.4], [0.6, 0.4, 0.8],
                         [-0.2, -1.0, -0.5], [1.0, 1.0, 0.0]])
        if ns == 4:  # plane strain: a sigma_zz of its own
            dirs = np.column_stack([dirs, [-0.3, 0.3, -0.6, 0.0, -0.2, 0.5, -0.4, 0.6]])
    mags = E * np.array([1e-6, 1e-4, 1e-3, 3e-3, 1e-2])
    return np.concatenate([m * dirs for m in mags])


# -- the checks ------------------------------------------------------------------
def _declarations(cls, fail):
    if not inspect.isclass(cls):
        fail(f"is not a class but {type(cls).__name__} {cls!r}")
    if not (cls.__doc__ or "").strip():
        fail("has no docstring; its first line is the model's title in `tsph models` and "
             "docs, the rest its description")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        fail(f"`name` must be an identifier string, not {name!r}")
    P = getattr(cls, "Parameters", None)
    if not (inspect.isclass(P) and issubclass(P, ElasticParameters)):
        fail("`Parameters` must be a class derived from tsph_core.model.ElasticParameters")
    for field, info in P.model_fields.items():
        if not _UNITS.search(info.description or ""):
            fail(f"parameter {info.alias or field!r} has no units in its description: "
                 f"{info.description!r}; end it with the SI units in brackets, e.g. "
                 f"'fluidity [1/s]' or 'slope [-]'")
    state = getattr(cls, "state", None)
    if not isinstance(state, tuple) or not all(isinstance(s, StateVariable) for s in state):
        fail("`state` must be a tuple of tsph_core.model.StateVariable (() for none)")
    names = [s.name for s in state]
    if len(set(names)) != len(names):
        fail(f"state variable names repeat: {names}")
    fields = {info.alias or f for f, info in P.model_fields.items()} | set(P.model_fields)
    for s in state:
        if isinstance(s.initial, str) and s.initial not in fields:
            fail(f"state variable {s.name!r} starts at parameter {s.initial!r}, which "
                 f"Parameters does not have")
    if not isinstance(getattr(cls, "has_source", None), bool):
        fail("`has_source` must be True or False")
    version = getattr(cls, "protocol", PROTOCOL_VERSION)
    if version not in SUPPORTED_PROTOCOLS:
        fail(f"declares model protocol {version!r}; this tsph runs protocols "
             f"{', '.join(map(str, SUPPORTED_PROTOCOLS))} (tsph_core.model.PROTOCOL_VERSION)")


def _arity_ok(fn, n):
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return True  # a builtin or compiled callable: the probe will tell
    params = list(sig.parameters.values())
    if any(p.kind == p.VAR_POSITIONAL for p in params):
        return True
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    required = [p for p in positional if p.default is p.empty]
    return len(required) <= n <= len(positional)


def _has_kernel(cls):
    return getattr(cls, "kernel", None) is not None


def _signatures(cls, fail):
    if cls.has_source:
        src = getattr(cls, "source", None)
        if not callable(src):
            fail("has_source is True but `source` is missing or not callable (give a "
                 "`source` or a `pack` and `kernel`)")
        if not _arity_ok(src, 3):
            fail(f"`source` must take (parameters, stress, state), not {inspect.signature(src)}")
        act = getattr(cls, "active", None)
        if act is not None and not _arity_ok(act, 3):
            fail(f"`active` must take (parameters, stress, state), not {inspect.signature(act)}")
    has_pack, has_kernel = getattr(cls, "pack", None) is not None, _has_kernel(cls)
    if has_pack != has_kernel:
        fail("`pack` and `kernel` come together: a kernel needs its packed parameters")
    if has_kernel:
        sigs = getattr(cls.kernel, "signatures", None)
        if sigs is None or KERNEL_SIGNATURE.args not in sigs:
            fail("`kernel` must be compiled as numba.njit(tsph_core.model.KERNEL_SIGNATURE, "
                 "cache=True)")
        if not _arity_ok(cls.pack, 1):
            fail(f"`pack` must take (parameters), not {inspect.signature(cls.pack)}")


def _parameters(cls, parameters, fail):
    """The probe's ``Parameters``; None where they cannot be had yet."""
    values = parameters if parameters is not None else getattr(cls, "example", None)
    if isinstance(values, cls.Parameters):
        return values
    if values is None:
        return None
    try:
        return cls.Parameters(**dict(values))
    except Exception as exc:
        fail(f"its parameters {dict(values)} are not valid for its own Parameters: {exc}")


def _call_source(cls, prm, stress, state, fail):
    ns, n = stress.shape[1], stress.shape[0]
    hyp = HYPOTHESIS_OF_SIZE.get(ns, f"{ns} components")
    try:
        out = cls.source(prm, stress.copy(), state.copy())
    except Exception as exc:
        fail(f"`source` raised {type(exc).__name__}: {exc} on the {hyp} probe")
    if not (isinstance(out, tuple) and len(out) == 2):
        fail(f"`source` must return (eps_dot_vp, state_rate), not {type(out).__name__}")
    ep, qd = (np.asarray(x) for x in out)
    if ep.shape != (n, ns):
        fail(f"`source` returned eps_dot_vp of shape {ep.shape} in {hyp}, expected {(n, ns)} "
             f"(one engineering component per stress component: "
             f"{_COMPONENTS_OF_SIZE.get(ns, '')})")
    if qd.shape != (n, len(cls.state)):
        fail(f"`source` returned state rates of shape {qd.shape} in {hyp}, expected "
             f"{(n, len(cls.state))} (one column per declared state variable)")
    for arr, what in ((ep, "eps_dot_vp"), (qd, "a state rate")):
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        if bad.size:
            fail(f"`source` returned a non-finite {what} in {hyp} at stress "
                 f"{stress[bad[0]].tolist()} Pa")
    return ep, qd


def _call_active(cls, prm, stress, state, fail):
    act = getattr(cls, "active", None)
    if act is None:
        return np.ones(stress.shape[0], dtype=bool)
    try:
        out = np.asarray(act(prm, stress.copy(), state.copy()))
    except Exception as exc:
        fail(f"`active` raised {type(exc).__name__}: {exc}")
    if out.shape != (stress.shape[0],):
        fail(f"`active` returned shape {out.shape}, expected {(stress.shape[0],)}")
    return out.astype(bool)


def _kernel_agrees(cls, prm, stress, state, ep, qd, fail):
    from .pointwise import evaluate

    try:
        packed = np.ascontiguousarray(cls.pack(prm), dtype=float)
        kep, kqd = evaluate(cls.kernel, packed, np.ascontiguousarray(stress),
                            np.ascontiguousarray(state, dtype=float))
    except Exception as exc:
        fail(f"`kernel` raised {type(exc).__name__}: {exc}")
    for a, b, what in ((kep, ep, "eps_dot_vp"), (kqd, qd, "state rates")):
        scale = max(np.abs(b).max(), 1e-300)
        if not np.all(np.abs(a - b) <= KERNEL_SOURCE_RTOL * scale):
            k = int(np.argmax(np.abs(a - b).max(axis=1)))
            fail(f"`kernel` and `source` disagree on {what} at stress {stress[k].tolist()} Pa: "
                 f"{a[k].tolist()} against {b[k].tolist()} (kernel works on tensor "
                 f"components (xx, yy, zz, xy) with tensor shear; source returns engineering "
                 f"shear)")


def _jacobian_agrees(cls, prm, stress, state, fail):
    """The kernel's ``jac`` against central differences at the active probe points."""
    from .pointwise import _components_to_tensor

    packed = np.ascontiguousarray(cls.pack(prm), dtype=float)
    nq = state.shape[1]
    k = 4 + nq
    ep, qd, jac = np.empty(4), np.empty(nq), np.empty((k, k))

    def rates(sig4, q):
        e, r = np.empty(4), np.empty(nq)
        on = cls.kernel(packed, sig4, q, e, r, np.empty((k, k)), False)
        return np.concatenate([e, r]), on

    rows = np.ascontiguousarray(stress, dtype=float)
    for i in range(stress.shape[0]):
        sig4 = np.zeros(4)
        _components_to_tensor(rows, i, np.int64(0), rows.shape[1], sig4)
        q = np.ascontiguousarray(state[i], dtype=float)
        try:
            if not cls.kernel(packed, sig4, q, ep, qd, jac, True):
                continue
        except Exception as exc:
            fail(f"`kernel` raised {type(exc).__name__}: {exc}")
        size = np.concatenate([np.full(4, np.abs(sig4).max()), np.abs(q) + 1e-3])
        fd = np.empty((k, k))
        straddles = False  # a difference across the yield surface measures the kink
        for b in range(k):
            h = 1e-6 * size[b]
            up_s, dn_s, up_q, dn_q = sig4.copy(), sig4.copy(), q.copy(), q.copy()
            if b < 4:
                up_s[b] += h
                dn_s[b] -= h
            else:
                up_q[b - 4] += h
                dn_q[b - 4] -= h
            (up, on_up), (dn, on_dn) = rates(up_s, up_q), rates(dn_s, dn_q)
            straddles |= not (on_up and on_dn)
            fd[:, b] = (up - dn) / (2 * h)
        if straddles:
            continue
        scaled = np.abs(jac - fd) * size
        ref = max(np.abs(fd * size).max(), 1e-300)
        if not scaled.max() <= JACOBIAN_RTOL * ref:
            r, c = np.unravel_index(np.argmax(scaled), scaled.shape)
            fail(f"`kernel` derivative jac[{r}, {c}] = {jac[r, c]:.6g} disagrees with the central "
                 f"difference {fd[r, c]:.6g} at stress {stress[i].tolist()} Pa (rows: eps_vp xx, "
                 f"yy, zz, xy, then the state rates; columns: sigma xx, yy, zz, xy, then the "
                 f"state; the xy column moves sigma_xy and sigma_yx together)")


def _rotate(v, c, s, shear):
    """In-plane rotation of (xx, yy, xy) components; shear=2 for engineering strain."""
    xx, yy, xy = v[:, 0], v[:, 1], v[:, 2] / shear
    rxx = c * c * xx + s * s * yy - 2 * c * s * xy
    ryy = s * s * xx + c * c * yy + 2 * c * s * xy
    rxy = c * s * (xx - yy) + (c * c - s * s) * xy
    return np.column_stack([rxx, ryy, shear * rxy])


def _frame_indifferent(cls, prm, stress, state, ep, fail):
    c, s = np.cos(0.6), np.sin(0.6)
    rotated = _rotate(stress, c, s, 1.0)
    ep_r, _ = _call_source(cls, prm, rotated, state, fail)
    expected = _rotate(ep, c, s, 2.0)
    scale = max(np.abs(ep).max(), 1e-300)
    err = np.abs(ep_r - expected).max(axis=1)
    if np.any(err > ISOTROPY_RTOL * scale):
        k = int(np.argmax(err))
        fail(f"its plane-stress rate does not rotate with the stress (frame indifference), "
             f"at stress {stress[k].tolist()} Pa: rotated by 0.6 rad it gives "
             f"{ep_r[k].tolist()}, where {expected[k].tolist()} is due.  The usual cause is "
             f"the tensor shear rate eps_xy returned where the engineering gamma_xy = 2 eps_xy "
             f"is due (tsph_core.model.engineering_rate); an anisotropic model declares "
             f"isotropic = False")
