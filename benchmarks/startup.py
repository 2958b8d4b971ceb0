"""Start-up times of the command line and the package (issue 13, item 5).

Median wall time of five fresh processes each, warm disk and compile caches:
``python -c "import tsph_core"``, ``tsph --help``, ``tsph models`` and
``tsph check examples/soil_full.toml``.  Writes benchmarks/results/startup.json.

    python benchmarks/startup.py
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TSPH = [sys.executable, "-m", "tsph_core.cli"]
COMMANDS = {
    "import tsph_core": [sys.executable, "-c", "import tsph_core"],
    "tsph --help": TSPH + ["--help"],
    "tsph models": TSPH + ["models"],
    "tsph check examples/soil_full.toml": TSPH + ["check", str(ROOT / "examples" / "soil_full.toml")],
}


def main():
    rows = {}
    for label, argv in COMMANDS.items():
        subprocess.run(argv, capture_output=True, check=True)  # warm the caches
        walls = []
        for _ in range(5):
            t0 = time.perf_counter()
            subprocess.run(argv, capture_output=True, check=True)
            walls.append(time.perf_counter() - t0)
        rows[label] = {"median_s": statistics.median(walls), "min_s": min(walls)}
        print(f"{label:<40} median {rows[label]['median_s']:.3f} s, min {rows[label]['min_s']:.3f} s",
              flush=True)
    out = ROOT / "benchmarks" / "results" / "startup.json"
    out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
