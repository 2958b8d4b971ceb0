"""Stiff viscoplastic source in compression and tension: outcome, energy balance, cost.

Sweeps the fluidity gamma (1, 1e2, 1e4, 1e6 1/s) and the Perzyna exponent
N (1, 3, 5) of both viscoplastic models, each pushed (compression) and
pulled (tension), on two geometries:

* ``half``: the half sample of examples/soil_half.toml at 11 x 21 (its
  boundaries: symmetry left, fixed bottom, free right; top v_x = 0 and
  v_y = a ramp to -1 m/s (compression) or +1 m/s (tension), t0 = 0.05 s);
* ``bar``: the bar of examples/bar_viscoplastic.toml (L = 1 m, 201
  particles), left end fixed, right end v_x = the same ramp, to -1 m/s
  (compression) or +1 m/s (tension), t0 = 0.05 s.

Materials: ``perzyna_cam_clay`` with the parameters of soil_half.toml and
``perzyna_von_mises`` with those of bar_viscoplastic.toml (sigma_y0 = 5e5
Pa, H = -5e7 Pa), gamma and N replaced.  Also the 10 m/s velocity step
(v_y a constant +10 m/s, end 0.02 s) on the 11 x 21 half sample, Cam-Clay
at the soil_half parameters, with its compression twin (-10 m/s) for scale.

Default numerics (compiled backend, split coupling; ``--coupling taylor``
for the source inside the steps), one Numba thread, no
output file (``Simulation.advance``).  Every case runs in its own process
(this script with ``--one``) under a wall-clock limit (``--timeout``, 120
s), so that a hang or a very slow case is recorded as ``timeout``.  Per
case: the outcome (completed / blow-up with the NumericalFailure message /
timeout / error), (kinetic + strain + vp_dissipation) / external_work at
the end, D / W, the largest ebar_vp, the number of steps and the wall time
of ``advance()`` (warm: the same case is built and stepped once first, so
that loading the compiled kernels is not timed), and, for each tension
case, its wall time over that of the matching compression case.

Writes benchmarks/results/stiff_sweep.{json,txt}.  The machine is noisy:
compare ratios within one run.

    python benchmarks/stiff_sweep.py [--quick] [--end 0.1] [--timeout 120] [--coupling taylor]

``--quick``: gamma 20 and 1e4, N 1, the half sample only (and the step).
To measure a fixed revision while tsph_core is being edited, put a copy of
it first on ``PYTHONPATH`` (e.g. ``git archive HEAD tsph_core tsph_models``
unpacked elsewhere); the JSON records which tsph_core was imported.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import subprocess
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
EXAMPLES = ROOT / "examples"
GAMMAS = (1.0, 1e2, 1e4, 1e6)
NS = (1.0, 3.0, 5.0)
MODELS = {"perzyna_cam_clay": "soil_half", "perzyna_von_mises": "bar_viscoplastic"}
T0 = 0.05  # ramp time of soil_half.toml [s]
STEP_V, STEP_END = 10.0, 0.02


def build_case(spec):
    """The Case of one sweep point, from the two example files."""
    import tsph_core as tsph

    def example(name):
        return tsph.load_case(EXAMPLES / f"{name}.toml").model_dump(by_alias=True)

    material = example(MODELS[spec["model"]])["material"]
    material.update(gamma=spec["gamma"], N=spec["N"])
    sign = 1.0 if spec["direction"] == "tension" else -1.0
    if spec["load"] == "ramp":
        load = {"kind": "ramp", "value": sign * spec["v"], "t0": T0}
    else:
        load = {"kind": "constant", "value": sign * spec["v"]}
    if spec["geometry"] == "half":
        data = example("soil_half")
        data["geometry"].update(nx=11, ny=21)
        (top,) = [b for b in data["boundary"] if b["side"] == "top"]
        top["velocity"]["y"] = load
    else:
        data = example("bar_viscoplastic")
        data["boundary"] = [{"side": "left", "velocity": {"x": 0.0}},
                            {"side": "right", "velocity": {"x": load}}]
    data["material"] = material
    data["time"]["end"] = spec["end"]
    data["numerics"]["threads"] = 1
    data["numerics"]["source_coupling"] = spec.get("coupling", "split")
    data["output"] = {}  # advance() records nothing; drop the model-specific fields
    return tsph.Case.model_validate(data)


def run_one(spec):
    """Run one case in this process; returns its result dict."""
    import numpy as np
    import tsph_core as tsph

    out = {"outcome": None}
    try:
        warm = tsph.Simulation(build_case(spec))
        warm.step(1)  # load / compile every kernel of this case before timing
        sim = tsph.Simulation(build_case(spec))
        out.update(n_steps=sim.n_steps, dt=sim.dt, n_particles=int(sim.real.n))
        last = [time.perf_counter()]

        def progress(s):  # so that a timed-out case says how far it got
            now = time.perf_counter()
            if now - last[0] > 2.0:
                last[0] = now
                print(f"PROGRESS {s.step_count} {s.time:.6g}", file=sys.stderr, flush=True)

        t = time.perf_counter()
        try:
            sim.advance(progress)
            out["outcome"] = "completed"
        except tsph.NumericalFailure as exc:
            out.update(outcome="blow-up", message=str(exc), failure_time=exc.time)
        out["wall_s"] = time.perf_counter() - t
        out["steps"] = sim.step_count
        e = sim.energy()
        w = e["external_work"]
        out.update(kinetic=e["kinetic"], strain=e["strain"], vp_dissipation=sim.vp_dissipation,
                   external_work=w, time=sim.time)
        if out["outcome"] == "completed":
            out["balance"] = (e["kinetic"] + e["strain"] + sim.vp_dissipation) / w
            out["dissipation_share"] = sim.vp_dissipation / w
            out["max_ebar_vp"] = float(np.max(sim.real.state[:, -1]))
    except Exception as exc:  # noqa: BLE001 - recorded, not raised
        out.update(outcome="error", message=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc())
    return out


def run_case(spec, timeout):
    """Run one case in a subprocess under a wall-clock limit."""
    t = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, __file__, "--one", json.dumps(spec)],
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        prog = [ln.split() for ln in err.splitlines() if ln.startswith("PROGRESS")]
        r = {"outcome": "timeout", "message": f"no result within {timeout:g} s wall"}
        if prog:
            r.update(steps=int(prog[-1][1]), time=float(prog[-1][2]))
        r["process_s"] = time.perf_counter() - t
        return r
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
    if done.returncode != 0 or not lines:
        tail = done.stderr.strip().splitlines()[-1:] or [""]
        r = {"outcome": "error",
             "message": f"exit status {done.returncode}: {tail[0]}",
             "stderr": done.stderr[-4000:]}
    else:
        r = json.loads(lines[-1][len("RESULT "):])
    r["process_s"] = time.perf_counter() - t
    return r


def sweep(quick, end):
    """The list of case specs, compression before its tension twin."""
    gammas, ns, geoms = ((20.0, 1e4), (1.0,), ("half",)) if quick else (GAMMAS, NS, ("half", "bar"))
    specs = []
    for geom in geoms:
        for model in MODELS:
            for gamma in gammas:
                for n in ns:
                    for d in ("compression", "tension"):
                        specs.append({"geometry": geom, "model": model, "gamma": gamma, "N": n,
                                      "direction": d, "load": "ramp", "v": 1.0, "end": end})
    for d in ("compression", "tension"):
        specs.append({"geometry": "half", "model": "perzyna_cam_clay", "gamma": 20.0, "N": 1.0,
                      "direction": d, "load": "step", "v": STEP_V, "end": STEP_END})
    return specs


def key(spec):
    return tuple(spec[k] for k in ("geometry", "model", "gamma", "N", "load", "v", "end"))


def ratio(rows, row):
    """Wall time of a tension case over that of its completed compression twin:
    a number when both completed, ``(">", lower bound)`` when the tension case
    timed out, else None."""
    if row["direction"] != "tension":
        return None
    twin = [r for r in rows if r["direction"] == "compression" and key(r) == key(row)]
    if not twin or twin[0]["outcome"] != "completed":
        return None
    wc = twin[0]["wall_s"]
    if row["outcome"] == "completed":
        return row["wall_s"] / wc
    if row["outcome"] == "timeout":
        return (">", row["process_s"] / wc)
    return None


def ratio_text(rows, row):
    r = ratio(rows, row)
    if r is None:
        return "-" if row["direction"] == "tension" else ""
    return f">{r[1]:.0f}" if isinstance(r, tuple) else f"{r:.2f}"


HEAD = (f"{'geom':<4} {'model':<9} {'load':<10} {'dir':<5} {'gamma':>6} {'N':>2} "
        f"{'outcome':<9} {'balance':>8} {'D/W':>6} {'ebar_max':>8} {'steps':>11} "
        f"{'wall [s]':>8} {'t/c':>6}  note")


def line(rows, r):
    load = "ramp 1" if r["load"] == "ramp" else f"step {r['v']:g}"
    steps = f"{r.get('steps', '?')}/{r['n_steps']}" if "n_steps" in r else str(r.get("steps", "?"))

    def num(k, fmt):
        return format(r[k], fmt) if r.get(k) is not None else "-"
    note = ""
    if r["outcome"] == "blow-up":
        note = r["message"]
    elif r["outcome"] in ("error", "timeout"):
        note = r["message"] + (f" (reached step {r['steps']}, t = {r['time']:.4g} s)"
                               if r["outcome"] == "timeout" and "steps" in r else "")
    model = {"perzyna_cam_clay": "cam_clay", "perzyna_von_mises": "von_mises"}[r["model"]]
    return (f"{r['geometry']:<4} {model:<9} {load:<10} {r['direction'][:5]:<5} {r['gamma']:>6.0e} "
            f"{r['N']:>2g} {r['outcome']:<9} {num('balance', '8.3f'):>8} "
            f"{num('dissipation_share', '6.3f'):>6} {num('max_ebar_vp', '8.2e'):>8} {steps:>11} "
            f"{num('wall_s', '8.2f'):>8} {ratio_text(rows, r):>6}  {note}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="gamma 20 and 1e4, N 1, half sample only")
    ap.add_argument("--end", type=float, default=0.02, help="end time of the ramp cases [s]")
    ap.add_argument("--timeout", type=float, default=120.0, help="wall-clock limit per case [s]")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # internal: run one case (JSON spec)
    ap.add_argument("--coupling", choices=("split", "taylor"), default="split",
                    help="[numerics] source_coupling (compiled backend)")
    ap.add_argument("--out", help="path stem of .json and .txt (default: "
                    "results/stiff_sweep, results/stiff_sweep_taylor for --coupling taylor)")
    a = ap.parse_args()
    if a.out is None:
        a.out = str(OUT / ("stiff_sweep" if a.coupling == "split" else "stiff_sweep_taylor"))
    if a.one:
        print("RESULT " + json.dumps(run_one(json.loads(a.one))), flush=True)
        return
    import tsph_core

    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    core = Path(tsph_core.__file__).resolve().parent
    # uncommitted changes in the imported tsph_core (None: imported from outside this tree,
    # e.g. a snapshot of HEAD put first on PYTHONPATH)
    dirty = None
    if core == ROOT / "tsph_core":
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "tsph_core", "tsph_models"],
                                    cwd=ROOT, capture_output=True, text=True).stdout.strip())
    meta = {"date": datetime.datetime.now().isoformat(timespec="seconds"),
            "host": platform.node(), "python": sys.version.split()[0], "commit": commit,
            "tsph_core": str(core), "tsph_core_dirty": dirty, "quick": a.quick, "ramp_end": a.end,
            "ramp_t0": T0, "timeout_s": a.timeout, "threads": 1, "coupling": a.coupling}
    specs = [{**spec, "coupling": a.coupling} for spec in sweep(a.quick, a.end)]
    rows = []
    title = (f"stiff viscoplastic sweep, {a.coupling} coupling: ramp to 1 m/s (t0 = {T0} s) to {a.end} s, step "
             f"{STEP_V:g} m/s to {STEP_END} s; 1 thread; {a.timeout:g} s limit per case; "
             f"tsph_core from {meta['tsph_core']} @ {commit[:10]}")
    print(title)
    print(HEAD, flush=True)
    stem = Path(a.out)
    stem.parent.mkdir(parents=True, exist_ok=True)
    for spec in specs:
        rows.append({**spec, **run_case(spec, a.timeout)})
        print(line(rows, rows[-1]), flush=True)
        for r in rows:
            q = ratio(rows, r)
            r["tension_over_compression_wall"] = q if not isinstance(q, tuple) else None
            r["tension_over_compression_wall_above"] = q[1] if isinstance(q, tuple) else None
        stem.with_suffix(".json").write_text(json.dumps({"meta": meta, "cases": rows}, indent=1))
    counts = {o: sum(r["outcome"] == o for r in rows)
              for o in ("completed", "blow-up", "timeout", "error")}
    summary = ", ".join(f"{v} {k}" for k, v in counts.items())
    print(summary)
    stem.with_suffix(".txt").write_text(
        "\n".join([title, HEAD] + [line(rows, r) for r in rows] + [summary]) + "\n")


if __name__ == "__main__":
    main()
