"""Accuracy against run time: the 1D pulse and the 2D plane wave.

For each resolution prints the L2 error, the observed order against the
previous resolution, the wall time and the throughput; writes
benchmarks/results/convergence.json.  Runs are timed side by side in one
process after a warm-up run (Numba compilation excluded).

    python benchmarks/convergence.py
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import setups  # noqa: E402


def timed(f, *args, **kw):
    t0 = time.perf_counter()
    out = f(*args, **kw)
    return out, time.perf_counter() - t0


def main():
    setups.bar_pulse(21)  # warm-up: compile / load the Numba cache
    rows = []
    def bar_sin4(n, cfl):
        return setups.bar_pulse(n, cfl, power=4)

    for name, f in (("bar_pulse", setups.bar_pulse), ("plane_wave", setups.plane_wave),
                    ("bar_pulse_sin4", bar_sin4)):
        for cfl in (0.5, 0.9):
            prev = None
            print(f"\n{name}, cfl = {cfl}")
            print(f"{'n':>6} {'L2 error':>10} {'order':>6} {'wall [s]':>9}")
            for n in (101, 201, 401, 801):
                out, wall = timed(f, n, cfl=cfl)
                err = out[0] if isinstance(out, tuple) else out
                order = np.log2(prev / err) * 1.0 if prev else float("nan")
                # resolution doubles in spacing: (n-1) doubles
                print(f"{n:>6} {err:>10.3e} {order:>6.2f} {wall:>9.3f}", flush=True)
                rows.append({"case": name, "cfl": cfl, "n": n, "l2_error": err,
                             "order": None if prev is None else order, "wall_s": wall})
                prev = err
    print("\nvelocity step, bar; fronts in spacings from c t")
    print(f"{'n':>6} {'cfl':>4} {'ct/h':>5} {'plateau err':>11} {'momentum front':>14} {'V/2 point':>9} "
          f"{'overshoot':>9}")
    for n, end in ((201, 0.5), (401, 0.5), (801, 0.25)):
        for cfl in (0.5, 0.9):
            m = setups.velocity_step(n, end, cfl)
            m.pop("sim")
            print(f"{n:>6} {cfl:>4} {end * (n - 1):>5.0f} {m['plateau_error']:>11.2e} {m['momentum_front']:>+14.3f} "
                  f"{m['half_front']:>+9.2f} {m['overshoot']:>9.3f}", flush=True)
            rows.append({"case": "velocity_step", "n": n, "cfl": cfl, "end": end, **m})
    out = Path(__file__).parent / "results" / "convergence.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
