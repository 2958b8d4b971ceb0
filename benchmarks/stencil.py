"""Should the compiled backend store operator weights only near the
boundaries?  A measured prototype of issue 10's "stencil path"
(docs/benchmarks.md, "The stencil path").

On the regular lattices of every example, the rows of an operator whose
neighbourhood misses the boundary are translates of one another: the same
neighbour offsets (in index units) and the same weights to round-off.  A
stencil path stores one such row (the template) and, per target, only the
index of its first neighbour; boundary rows stay in CSR.  That removes the
8-byte neighbour index and the weights from most of the bytes a step
streams (docs/benchmarks.md, "The physical limit").

This script builds the templates from the operators themselves (no
lattice bookkeeping: a row is a template row when its offsets from its
first neighbour equal the most common pattern and its weights equal the
template's within 1e-12 of the largest), and times, on the elastic
rectangle with random fields, one and two threads, in one process:

* step 1 (``fused.half_step``) against the same loop over the template;
* one interpolation N_rv f and one N_vr f (``fused._interpolate_into``,
  the four calls of the filter's two round trips) against the same.

Each pair is checked to agree within 1e-13 of the field's scale (the
template's weights differ from each row's own by round-off).

    python benchmarks/stencil.py

Writes benchmarks/results/stencil.{json,txt}.  About 2 minutes.
"""
from __future__ import annotations

import json
import sys
import time
from collections import Counter
from pathlib import Path

import numba
import numpy as np
from numba import prange

from tsph_core import fused

sys.path.insert(0, str(Path(__file__).parent))
from kernels import per_call, scene  # noqa: E402
from setups import Report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def template(ptr, idx, w, g):
    """(is_template[row], first[row], offsets, weights, gradient weights) of
    the CSR operator: see the module docstring."""
    n = ptr.size - 1
    keys = [tuple(idx[ptr[i]:ptr[i + 1]] - idx[ptr[i]]) for i in range(n)]
    key, _ = Counter(keys).most_common(1)[0]
    rows = [i for i in range(n) if keys[i] == key]
    # the template is the row nearest the median: rows next to a boundary
    # can share the offsets but not the weights
    ws = np.array([w[ptr[i]:ptr[i + 1]] for i in rows])
    r0 = rows[int(np.argmin(np.abs(ws - np.median(ws, axis=0)).max(axis=1)))]
    lo, hi = ptr[r0], ptr[r0 + 1]
    tw, tg = w[lo:hi].copy(), g[lo:hi].copy()
    scale_w, scale_g = np.abs(tw).max(), np.abs(tg).max()
    is_t = np.zeros(n, dtype=np.bool_)
    for i in rows:
        a, b = ptr[i], ptr[i + 1]
        is_t[i] = (np.abs(w[a:b] - tw).max() <= 1e-12 * scale_w
                   and np.abs(g[a:b] - tg).max() <= 1e-12 * scale_g)
    first = idx[ptr[:-1]].astype(np.int64)
    return is_t, first, np.array(key, dtype=np.int64), tw, np.ascontiguousarray(tg)


@numba.njit(parallel=True, cache=True)
def half_step_stencil(rv_ptr, rv_idx, rv_w, rv_g, is_t, first, toff, tw, tg,
                      D, inv_rho, dt, velocity, stress, u, uh, sv, rate_v):
    """``fused.half_step`` in 2D (plane stress), with template rows read from
    ``(toff, tw, tg)`` at ``first[j] + toff[k]`` and the others from CSR."""
    nr, dim = velocity.shape
    ns = stress.shape[1]
    nc = dim + ns
    nv = rv_ptr.size - 1
    nt = toff.size
    for i in prange(nr):
        for c in range(dim):
            u[i, c] = velocity[i, c]
        for c in range(ns):
            u[i, dim + c] = stress[i, c]
    for j in prange(nv):
        vxx = vxy = vyx = vyy = sxx_x = syy_y = sxy_x = sxy_y = 0.0
        if is_t[j]:
            b = first[j]
            for c in range(nc):
                acc = 0.0
                for k in range(nt):
                    acc += tw[k] * u[b + toff[k], c]
                uh[j, c] = acc
            for k in range(nt):
                src = b + toff[k]
                gx = tg[k, 0]
                gy = tg[k, 1]
                vxx += u[src, 0] * gx
                vxy += u[src, 0] * gy
                vyx += u[src, 1] * gx
                vyy += u[src, 1] * gy
                sxx_x += u[src, 2] * gx
                syy_y += u[src, 3] * gy
                sxy_x += u[src, 4] * gx
                sxy_y += u[src, 4] * gy
        else:
            lo, hi = rv_ptr[j], rv_ptr[j + 1]
            for c in range(nc):
                acc = 0.0
                for k in range(lo, hi):
                    acc += rv_w[k] * u[rv_idx[k], c]
                uh[j, c] = acc
            for k in range(lo, hi):
                src = rv_idx[k]
                gx = rv_g[k, 0]
                gy = rv_g[k, 1]
                vxx += u[src, 0] * gx
                vxy += u[src, 0] * gy
                vyx += u[src, 1] * gx
                vyy += u[src, 1] * gy
                sxx_x += u[src, 2] * gx
                syy_y += u[src, 3] * gy
                sxy_x += u[src, 4] * gx
                sxy_y += u[src, 4] * gy
        uh[j, 0] += 0.5 * dt * inv_rho * (sxx_x + sxy_y)
        uh[j, 1] += 0.5 * dt * inv_rho * (sxy_x + syy_y)
        rate_v[j, 0] = vxx
        rate_v[j, 1] = vyy
        rate_v[j, 2] = vxy + vyx
        for c in range(ns):
            acc = 0.0
            for e in range(ns):
                acc += D[c, e] * rate_v[j, e]
            sv[j, c] = uh[j, dim + c]
            uh[j, dim + c] += 0.5 * dt * acc


@numba.njit(parallel=True, cache=True)
def interpolate_stencil(ptr, idx, weights, is_t, first, toff, tw, f, out):
    """``fused._interpolate_into`` with the template rows of :func:`template`."""
    nc = f.shape[1]
    nt = toff.size
    for i in prange(ptr.size - 1):
        for c in range(nc):
            out[i, c] = 0.0
        if is_t[i]:
            b = first[i]
            for c in range(nc):  # scalar accumulators, one component at a time
                acc = 0.0
                for k in range(nt):
                    acc += tw[k] * f[b + toff[k], c]
                out[i, c] = acc
        else:
            for k in range(ptr[i], ptr[i + 1]):
                w = weights[k]
                for c in range(nc):
                    out[i, c] += w * f[idx[k], c]


def main():
    rows, say = [], Report()

    say(f"{'real':>8} {'template rows rv / vr':>22} {'threads':>7} "
        f"{'step 1 CSR':>11} {'stencil':>8} {'ratio':>6} "
        f"{'N_rv+N_vr CSR':>14} {'stencil':>8} {'ratio':>6}   [ns/real particle]")
    for n in (41, 201, 401):
        sim = scene(n)
        ig, r, dt = sim.integrator, sim.real, sim.dt
        rv_ptr, rv_idx, rv_w, rv_g, vr_ptr, vr_idx, vr_w, vr_g = ig._ops
        u, uh, g2, a, b, d, sv, rate_v, _ = ig._bufs
        trv = template(rv_ptr, rv_idx, rv_w, rv_g)
        tvr = template(vr_ptr, vr_idx, vr_w, vr_g)
        rho = 1.0 / ig.density
        uh2, sv2, rv2 = uh.copy(), sv.copy(), rate_v.copy()
        a2, b2 = a.copy(), b.copy()
        u_in = u.copy()
        u_in[:, :2], u_in[:, 2:] = r.velocity, r.stress

        def csr_step():
            fused.half_step(rv_ptr, rv_idx, rv_w, rv_g, ig.elastic, rho, dt, r.velocity,
                            r.stress, uh, sv, rate_v)

        def st_step():
            half_step_stencil(rv_ptr, rv_idx, rv_w, rv_g, *trv[:3], trv[3], trv[4],
                              ig.elastic, rho, dt, r.velocity, r.stress, u, uh2, sv2, rv2)

        def csr_interp():
            fused._interpolate_into(rv_ptr, rv_idx, rv_w, u_in, a)
            fused._interpolate_into(vr_ptr, vr_idx, vr_w, a, b)

        def st_interp():
            interpolate_stencil(rv_ptr, rv_idx, rv_w, *trv[:4], u_in, a2)
            interpolate_stencil(vr_ptr, vr_idx, vr_w, *tvr[:4], a2, b2)

        for f in (csr_step, st_step, csr_interp, st_interp):
            f()
        agree = max(np.abs(uh2 - uh).max() / np.abs(uh).max(),
                    np.abs(rv2 - rate_v).max() / np.abs(rate_v).max(),
                    np.abs(b2 - b).max() / np.abs(b).max())
        assert agree <= 1e-13, agree
        share = f"{trv[0].mean():.3f} / {tvr[0].mean():.3f}"
        repeat = max(20, 2_000_000 // r.n)
        for threads in (1, 2):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            # interleaved, best of three rounds of each: the machine is noisy
            best = {k: np.inf for k in ("cs", "ss", "ci", "si")}
            for _ in range(3):
                for k, f in (("cs", csr_step), ("ss", st_step), ("ci", csr_interp),
                             ("si", st_interp)):
                    best[k] = min(best[k], per_call(f, repeat))
            ns = {k: v / r.n * 1e9 for k, v in best.items()}
            rows.append({"real": r.n, "threads": threads, "template_rows_rv": float(trv[0].mean()),
                         "template_rows_vr": float(tvr[0].mean()), "agree": float(agree),
                         **{f"{k}_ns": v for k, v in ns.items()}})
            say(f"{r.n:>8} {share:>22} {threads:>7} {ns['cs']:>11.1f} {ns['ss']:>8.1f} "
                f"{ns['cs'] / ns['ss']:>6.2f} {ns['ci']:>14.1f} {ns['si']:>8.1f} "
                f"{ns['ci'] / ns['si']:>6.2f}")
    say(f"(stencil and CSR agree within {max(x['agree'] for x in rows):.1e} of each field's "
        "scale)")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "stencil.json").write_text(json.dumps(
        {"date": time.strftime("%Y-%m-%d %H:%M"), "rows": rows}, indent=1))
    say.write(OUT / "stencil.txt")


if __name__ == "__main__":
    main()
