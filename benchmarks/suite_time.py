"""Wall time of the default test suite (issue 10, acceptance 6;
docs/benchmarks.md, "The test suite").

Runs ``python -m pytest -q`` in this checkout as the README's second command
does, each time on a new, empty ``NUMBA_CACHE_DIR`` (what a fresh clone
has), in three settings, in turn, for ``--rounds`` rounds, so that they are
compared on the same noisy machine:

- ``default``: the suite's settings (``-n 2 --dist loadgroup``,
  pyproject.toml; passive OpenMP waiting, one OpenBLAS thread and one
  numba thread per worker, tests/conftest.py);
- ``serial``: ``-n 0``, one process, as the suite ran before;
- ``two workers, by file``: ``--dist loadfile``, each test file's tests on
  one worker, so that module fixtures and per-process memos are not
  computed twice (off unless ``--by-file``);
- ``default at PATH`` (with ``--against PATH``): the default setting in
  another checkout, such as a worktree of an earlier commit, in turn with
  this one (its tests import its own ``tsph_core``; the ``tsph`` commands
  that some tests start are this environment's);
- ``two workers, spinning``: ``-n 2`` with ``OMP_WAIT_POLICY=ACTIVE`` and
  ``OPENBLAS_NUM_THREADS=2``, what the conftest settings avoid (stopped
  after ``--limit`` seconds; off unless ``--spinning``).

Reports pytest's own "passed in" time and the wall time of the process.

    python benchmarks/suite_time.py [--rounds 1] [--spinning] [--by-file] [--no-serial]
                                    [--against PATH] [--limit 600] [--tag TAG]

Writes benchmarks/results/suite_time.{json,txt} (``suite_time_TAG`` with
``--tag TAG``).  About 2 minutes a run with two workers, 4 serially.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
SETTINGS = {
    "default": ([], {}),
    "serial": (["-n", "0"], {}),
    "two workers, by file": (["--dist", "loadfile"], {}),
    "two workers, spinning": ([], {"OMP_WAIT_POLICY": "ACTIVE", "OPENBLAS_NUM_THREADS": "2"}),
}


def run(args: list[str], env: dict, limit: float, cwd: Path = ROOT) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, **env, "NUMBA_CACHE_DIR": cache}
        t0 = time.perf_counter()
        try:
            done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                   *args], cwd=cwd, env=env, capture_output=True, text=True,
                                  timeout=limit)
        except subprocess.TimeoutExpired:
            return {"wall_s": time.perf_counter() - t0, "pytest_s": None, "summary": "timed out"}
        wall = time.perf_counter() - t0
    lines = done.stdout.strip().splitlines()
    last = lines[-1]
    m = re.search(r" in ([0-9.]+)s", last)
    row = {"wall_s": wall, "pytest_s": float(m.group(1)) if m else None, "summary": last,
           "returncode": done.returncode}
    if done.returncode:  # what failed, and how, for the record
        row["failed"] = [ln for ln in lines if ln.startswith(("FAILED", "ERROR"))]
        row["failure_lines"] = [ln for ln in lines if ln.startswith("E ")][:60]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--spinning", action="store_true")
    ap.add_argument("--by-file", action="store_true")
    ap.add_argument("--no-serial", action="store_true")
    ap.add_argument("--against", type=Path, help="another checkout, run in turn with this one")
    ap.add_argument("--limit", type=float, default=600.0)
    ap.add_argument("--tag", default="", help="results go to suite_time[_TAG].{json,txt}")
    a = ap.parse_args()
    names = [n for n in SETTINGS if (a.spinning or n != "two workers, spinning")
             and (a.by_file or n != "two workers, by file") and not (a.no_serial and n == "serial")]
    settings = dict(SETTINGS)
    if a.against:
        other = f"default at {a.against.resolve()}"
        settings[other] = ([], {})
        names.insert(1, other)
    rows = {n: [] for n in names}
    for _ in range(a.rounds):
        for n in names:
            args, env = settings[n]
            cwd = a.against if n.startswith("default at ") else ROOT
            rows[n].append(run(args, env, a.limit, cwd))
            r = rows[n][-1]
            print(f"{n:24s} pytest {r['pytest_s']} s, wall {r['wall_s']:.1f} s: {r['summary']}",
                  flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    result = {"date": datetime.datetime.now().isoformat(timespec="seconds"),
              "machine": f"{platform.node()} {platform.processor() or platform.machine()} "
                         f"{os.cpu_count()} cores",
              "python": sys.version.split()[0], "rows": rows}
    stem = "suite_time" + (f"_{a.tag}" if a.tag else "")
    (OUT / f"{stem}.json").write_text(json.dumps(result, indent=1))
    lines = [f"# {result['date']}, {result['machine']}, empty Numba cache each run",
             "| setting | pytest time [s] | process wall [s] | summary |", "|---|---|---|---|"]
    for n in names:
        for r in rows[n]:
            p = "—" if r["pytest_s"] is None else f"{r['pytest_s']:.1f}"
            lines.append(f"| {n} | {p} | {r['wall_s']:.1f} | {r['summary']} |")
    (OUT / f"{stem}.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
