"""The compiled source loop of the main job, call by call, for one or more
checkouts side by side (docs/benchmarks.md, "The source loop").

Runs ``examples/soil_full.toml`` (the taylor coupling) to step 1,600 and
keeps the arguments of its source calls (``fused.source_in_step``: the
virtual particles after step 1 and the real ones in step 2) at steps 100
(nothing yields yet), 400, 800, 1,200 and 1,600; then times each call on
fresh copies, best of 15.  With checkout paths as arguments, each is run in
its own process, in turn, twice, so that a change can be measured against
the code before it on the same noisy machine (``git worktree add``); every
checkout must give the same fields at step 1,600, bit for bit (a digest of
the stress, velocity and state), unless ``--different`` (a change of the
integration itself), when the table also gives how far apart they are.

    python benchmarks/source_loop.py [--different] [CHECKOUT ...]

Writes benchmarks/results/source_loop.{json,txt}.  About 1 minute per
checkout and round once compiled (an empty compile cache adds 30 s).
"""
from __future__ import annotations

import datetime
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
STEPS = (100, 400, 800, 1200, 1600)


def measure(tree: str) -> dict:
    """In this process, with ``tree``'s tsph_core first on the path."""
    sys.path.insert(0, tree)
    import numpy as np

    import tsph_core
    from tsph_core import fused

    assert Path(tsph_core.__file__).resolve().is_relative_to(Path(tree).resolve())
    sim = tsph_core.Simulation(tsph_core.load_case(Path(tree) / "examples" / "soil_full.toml"))
    sim.step(1)
    try:  # the main job's variant (plane stress, two state variables)
        key = (3, 2)
        source = fused._compiled_source(*key)
    except TypeError:  # a checkout from before the variants
        key = 0
        source = fused._compiled_source()
    kept, calls = [], [0]

    def keep(*args):
        calls[0] += 1
        if 1 + (calls[0] + 1) // 2 in STEPS:  # two calls a step, from step 2
            kept.append([a.copy() if isinstance(a, np.ndarray) else a for a in args])
        return source(*args)

    fused._COMPILED_SOURCE[key] = keep
    sim.step(max(STEPS) - 1)
    rows = []
    for k, args in enumerate(kept):
        best = np.inf
        for _ in range(15):
            fresh = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
            t = time.perf_counter()
            n = source(*fresh)
            best = min(best, time.perf_counter() - t)
        rows.append(dict(step=STEPS[k // 2], particles=["virtual", "real"][k % 2],
                         integrated=int(n), us=1e6 * best))
    fields = (sim.real.stress, sim.real.velocity, sim.real.state)
    return dict(tree=tree, rows=rows, total_ms=sum(r["us"] for r in rows) / 1e3,
                checksum=float(np.abs(sim.real.stress).sum()),
                digest=hashlib.sha256(b"".join(f.tobytes() for f in fields)).hexdigest())


def main():
    if len(sys.argv) > 2 and sys.argv[1] == "--one":
        print(json.dumps(measure(sys.argv[2])))
        return
    args = sys.argv[1:]
    different = "--different" in args  # a change of the integration: fields may differ
    trees = [a for a in args if a != "--different"] or [str(ROOT)]
    runs = {t: [] for t in trees}
    for _ in range(2):
        for t in trees:
            done = subprocess.run([sys.executable, __file__, "--one", t], capture_output=True,
                                  text=True, check=True, cwd=t)
            runs[t].append(json.loads(done.stdout.splitlines()[-1]))
    # every bit of the stress, velocity and state at step 1,600: a sum can
    # hide differences in the last bits
    digests = {r["digest"] for t in trees for r in runs[t]}
    if len(digests) != 1 and not different:
        raise SystemExit("the checkouts give different fields at step 1,600 "
                         "(--different to compare anyway)")
    first = runs[trees[0]][0]["rows"]
    lines = ["step  particles  integrated  " + "  ".join(f"{Path(t).name:>16}" for t in trees)]
    for k, r in enumerate(first):
        best = [min(run["rows"][k]["us"] for run in runs[t]) for t in trees]
        lines.append(f"{r['step']:>4}  {r['particles']:<9}  {r['integrated']:>10}  "
                     + "  ".join(f"{b:>13.0f} us" for b in best))
    totals = [min(run["total_ms"] for run in runs[t]) for t in trees]
    lines.append("sum" + " " * 27 + "  ".join(f"{x:>13.2f} ms" for x in totals))
    sums = [runs[t][0]["checksum"] for t in trees]
    lines.append("sum |stress| at step 1,600, relative to the first: "
                 + "  ".join(f"{c / sums[0] - 1:+.2e}" for c in sums))
    lines.append("fields at step 1,600 bit for bit those of the first: "
                 + "  ".join("yes" if runs[t][0]["digest"] == runs[trees[0]][0]["digest"]
                             else "no" for t in trees))
    if len(trees) > 1:
        lines.append("ratio to the first" + " " * 12
                     + "  ".join(f"{totals[0] / x:>16.2f}" for x in totals))
    print("\n".join(lines))
    meta = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
                machine=platform.processor() or platform.machine(), cores=os.cpu_count(),
                python=platform.python_version(), trees=trees)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "source_loop.json").write_text(json.dumps(dict(meta=meta, runs=runs), indent=1))
    (OUT / "source_loop.txt").write_text(f"# {meta['date']}, {meta['cores']} cores; "
                                         f"{', '.join(trees)}\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
