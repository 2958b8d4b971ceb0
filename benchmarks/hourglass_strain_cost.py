"""What the hourglass-strain control costs (``[numerics] hourglass_strain``,
tsph_core/hourglass.py; docs/benchmarks.md, "The hourglass-strain
control's cost").

Side by side in one process, the control off and on (0.3) in turn, three
rounds, the compiled backend on all cores:

* the solver loop (``Simulation.step`` over every step but the first,
  which compiles and loads; no recording) of the main job
  ``examples/soil_full.toml`` and of the elastic half sample
  ``examples/soil_elastic.toml`` to 0.1 s;
* at the main job's size, step 800, the control's own phases, each the
  mean of 200 calls: ``fused.strain_control``, ``fused.cell_correction``
  and the yield gate's check (``pointwise.evaluate_active``), with
  ``fused.half_step`` for scale.

    python benchmarks/hourglass_strain_cost.py

Writes benchmarks/results/hourglass_strain_cost.{json,txt}.  About a
minute on the 2-core machine, once compiled.
"""
from __future__ import annotations

import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numba

import tsph_core as tsph
from tsph_core import fused, hourglass

sys.path.insert(0, str(Path(__file__).parent))
from setups import Report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
KAPPAS = (0.0, 0.3)
ROUNDS = 3


def simulation(example: str, kappa: float, end: float | None = None) -> tsph.Simulation:
    case = tsph.load_case(ROOT / "examples" / example)
    case.numerics.hourglass_strain = kappa
    if end:
        case.time.end = end
    return tsph.Simulation(case)


def loop_time(example: str, kappa: float, end: float | None = None) -> float:
    sim = simulation(example, kappa, end)
    sim.step(1)  # compiled and loaded
    t0 = time.perf_counter()
    sim.step(sim.n_steps - 1)
    return time.perf_counter() - t0


def per_call_ms(f, n: int = 200) -> float:
    f()
    t0 = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - t0) / n * 1e3


def phases() -> dict:
    """The control's phases at step 800 of the main job, in ms a call."""
    sim = simulation("soil_full.toml", 0.3)
    sim.step(800)
    ig, r = sim.integrator, sim.real
    rv_ptr, rv_idx, rv_w, rv_g, vr_ptr, vr_idx, vr_w, _ = ig._ops
    u, uh, _, _, _, _, sv, rate_v, _ = ig._bufs
    uh, sv, rate_v = uh.copy(), sv.copy(), rate_v.copy()
    tau = 0.5 * sim.dt + ig._strain_lag
    return {
        "strain_control": per_call_ms(lambda: fused.strain_control(
            rv_ptr, rv_idx, rv_w, rv_g, vr_ptr, vr_idx, vr_w, sim.elastic, 0.3, tau,
            sim.displacement, sim.strain, rate_v, ig._yielding, ig._lost, uh)),
        "cell_correction": per_call_ms(lambda: fused.cell_correction(
            *ig._cell, 0.01, u, sim.scene.dim, *ig._cell_scratch, ig._cell_out)),
        "yield_gate": per_call_ms(lambda: ig._active(r.stress, r.state)),
        "half_step": per_call_ms(lambda: fused.half_step(
            rv_ptr, rv_idx, rv_w, rv_g, sim.elastic, 1.0 / sim.density, sim.dt, r.velocity,
            r.stress, uh, sv, rate_v)),
        "cell_filter_entries_per_row": hourglass.cell_filter(sim.scene).nnz / sim.real.n,
    }


def main() -> None:
    say = Report()
    say(f"# {datetime.datetime.now().isoformat(timespec='seconds')}, {platform.node()}, "
        f"{numba.get_num_threads()} threads: the hourglass-strain control's cost")
    cases = (("soil_full.toml", None), ("soil_elastic.toml", 0.1))
    loops = {k: {ex: [] for ex, _ in cases} for k in KAPPAS}
    for _ in range(ROUNDS):
        for example, end in cases:
            for kappa in KAPPAS:
                loops[kappa][example].append(loop_time(example, kappa, end))
    say("solver loop [s], three rounds (the control off, then on, in turn)")
    for example, _ in cases:
        off, on = loops[0.0][example], loops[0.3][example]
        say(f"  {example:<18} off {' '.join(f'{t:.3f}' for t in off)}   "
            f"on {' '.join(f'{t:.3f}' for t in on)}   best on / best off {min(on) / min(off):.2f}")
    ph = phases()
    say("the control's phases at soil_full's size, step 800 [ms a call]: "
        + ", ".join(f"{k} {v:.3f}" for k, v in ph.items() if k != "cell_filter_entries_per_row")
        + f"; the cell filter has {ph['cell_filter_entries_per_row']:.1f} entries a row")
    say.write(OUT / "hourglass_strain_cost.txt")
    (OUT / "hourglass_strain_cost.json").write_text(json.dumps({
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "machine": platform.node(), "threads": numba.get_num_threads(),
        "loop_s": {str(k): v for k, v in loops.items()}, "phases_ms": ph}, indent=1))


if __name__ == "__main__":
    main()
