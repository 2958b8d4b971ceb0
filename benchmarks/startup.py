"""Start-up times of the command line and the package (issue 13, item 5), and
of a small run, where the set-up is most of the time (issue 10).

Median wall time of five fresh processes each, warm disk and compile caches:
``python -c "import tsph_core"``, ``tsph --help``, ``tsph models``,
``tsph check examples/soil_full.toml`` and ``tsph run
examples/bar_pulse.toml`` (401 particles, 480 steps).  With checkout paths
as arguments, each is measured with its own ``tsph_core`` first on the path
(``git worktree add``), in turn, twice, so that a change is measured against
the code before it on the same noisy machine.

    python benchmarks/startup.py [CHECKOUT ...]

Writes benchmarks/results/startup.json.
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def commands(tree: Path, out: Path) -> dict[str, list[str]]:
    tsph = [sys.executable, "-m", "tsph_core.cli"]
    return {
        "import tsph_core": [sys.executable, "-c", "import tsph_core"],
        "tsph --help": tsph + ["--help"],
        "tsph models": tsph + ["models"],
        "tsph check examples/soil_full.toml": tsph + ["check", str(tree / "examples" / "soil_full.toml")],
        "tsph run examples/bar_pulse.toml": tsph + ["run", str(tree / "examples" / "bar_pulse.toml"),
                                                    "-o", str(out / "bar.nc"), "--quiet"],
    }


def measure(tree: Path, out: Path) -> dict:
    # run in out, so that the current directory (first on the path of
    # ``python -c``) is no checkout
    env = {**os.environ, "PYTHONPATH": str(tree)}
    run = {"capture_output": True, "check": True, "env": env, "cwd": out}
    where = subprocess.run([sys.executable, "-c", "import tsph_core; print(tsph_core.__file__)"],
                           text=True, **run).stdout
    assert Path(where.strip()).resolve().is_relative_to(tree.resolve()), where
    rows = {}
    for label, argv in commands(tree, out).items():
        subprocess.run(argv, **run)  # warm the caches
        walls = []
        for _ in range(5):
            t0 = time.perf_counter()
            subprocess.run(argv, **run)
            walls.append(time.perf_counter() - t0)
        rows[label] = {"median_s": statistics.median(walls), "min_s": min(walls)}
    return rows


def main(argv=None):
    trees = [Path(a).resolve() for a in (sys.argv[1:] if argv is None else argv)] or [ROOT]
    rounds = 2 if len(trees) > 1 else 1
    results = {str(t): [] for t in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for tree in trees:
                results[str(tree)].append(measure(tree, Path(tmp)))
    labels = list(next(iter(results.values()))[0])
    print(f"{'median wall [s] (min)':<40}" + "".join(f"{Path(t).name[:28]:>30}" for t in results))
    for label in labels:
        cells = []
        for rounds_ in results.values():
            cells.append(" / ".join(f"{m[label]['median_s']:.2f} ({m[label]['min_s']:.2f})"
                                    for m in rounds_))
        print(f"{label:<40}" + "".join(f"{c:>30}" for c in cells), flush=True)
    out = ROOT / "benchmarks" / "results" / "startup.json"
    out.write_text(json.dumps({"date": datetime.date.today().isoformat(),
                               "machine": f"{platform.node()}, {os.cpu_count()} cores",
                               "checkouts": results}, indent=1))


if __name__ == "__main__":
    main()
