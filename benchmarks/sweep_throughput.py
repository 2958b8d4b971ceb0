"""Sweep throughput on Dask (issue 14, acceptance 5): cases per second of a
16-case sweep on 2 LocalCluster workers against 1 worker, side by side.

The cases: the half soil sample (examples/soil_half.toml, 21 x 41 real
particles, Perzyna Cam-Clay) to ``--end`` s at 16 fluidities gamma from 2 to
200 1/s, so that each case is a distinct task.  Each measurement is a whole :func:`tsph.sweep`
call (the worker warm-up, the 16 runs, the combined file) into a fresh
folder, so nothing is skipped, on a LocalCluster started for it before the
clock starts and closed after it stops.  The configurations are measured in the
order A B C ... C B A (``--repeats`` 2), on the same machine in one run,
and each is reported by its best repetition and its median.

    python benchmarks/sweep_throughput.py [--cases 16] [--end 0.05] [--repeats 2]

Writes benchmarks/results/sweep_throughput.json and .txt.
"""
from __future__ import annotations

import argparse
import json
import logging
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: (label, Dask worker processes, Numba threads per case)
CONFIGS = [("1 worker x 1 thread", 1, 1), ("2 workers x 1 thread", 2, 1),
           ("1 worker x 2 threads", 1, 2)]


def write_sweep(folder: Path, cases: int, end: float) -> Path:
    gammas = ", ".join(f"{g:.6g}" for g in np.geomspace(2.0, 200.0, cases))
    path = folder / "sweep.toml"
    path.write_text(f'base = "{ROOT / "examples" / "soil_half.toml"}"\n'
                    f'collect = ["history", "bands"]\n'
                    f'set = {{ "time.end" = {end}, "output.field_interval" = {end / 2} }}\n'
                    f'[grid]\n"material.gamma" = [{gammas}]\n')
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=16)
    ap.add_argument("--end", type=float, default=0.05, help="time.end of each case [s]")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()

    from distributed import Client, LocalCluster

    from tsph_core.sweeps import cores, sweep

    work = Path(tempfile.mkdtemp(prefix="tsph_sweep_bench_"))
    path = write_sweep(work, args.cases, args.end)
    walls: dict[str, list[float]] = {c[0]: [] for c in CONFIGS}
    per_case: dict[str, list[float]] = {c[0]: [] for c in CONFIGS}
    busy: dict[str, list[float]] = {c[0]: [] for c in CONFIGS}
    starts: dict[str, list[float]] = {}
    order = (CONFIGS + CONFIGS[::-1]) * max(1, args.repeats // 2) if args.repeats >= 2 \
        else CONFIGS
    for k, (label, workers, threads) in enumerate(order):
        # a cluster of its own for each measurement, started before the clock
        # and closed after it: an idle cluster's heartbeats would load the others
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        client = Client(cluster)
        starts.setdefault(label, []).append(time.perf_counter() - t0)
        out = work / f"run{k}"
        out.mkdir()
        (out / "sweep.toml").write_text(path.read_text().replace(
            "[grid]", f'[output]\nfile = "{out / "sweep.nc"}"\n[grid]'))
        try:
            t0 = time.perf_counter()
            tree = sweep(out / "sweep.toml", client=client, threads_per_worker=threads,
                         progress=False)
            wall = time.perf_counter() - t0
        finally:
            client.close()
            cluster.close()
        status = tree.ds["status"].values.tolist()
        assert status == ["ok"] * args.cases, status
        walls[label].append(wall)
        case_walls = tree.ds["wall_s"].values
        per_case[label].append(float(np.mean(case_walls)))
        busy[label].append(float(np.sum(case_walls)) / (workers * wall))
        print(f"{label:<24} {wall:7.2f} s for {args.cases} cases "
              f"({args.cases / wall:.3f} cases/s; a case {np.min(case_walls):.2f}-"
              f"{np.max(case_walls):.2f} s, mean {per_case[label][-1]:.2f} s; workers "
              f"busy {100 * busy[label][-1]:.0f} % of the time)", flush=True)
        shutil.rmtree(out)
    shutil.rmtree(work, ignore_errors=True)

    base = CONFIGS[0][0]
    rows = {}
    for label, workers, threads in CONFIGS:
        best = min(walls[label])
        rows[label] = {
            "workers": workers, "threads_per_case": threads,
            "cluster_start_s": statistics.median(starts[label]),
            "walls_s": walls[label], "best_s": best, "median_s": statistics.median(walls[label]),
            "cases_per_s_best": args.cases / best,
            "speed_up_best": min(walls[base]) / best,
            "speed_up_median": statistics.median(walls[base]) / statistics.median(walls[label]),
            "case_wall_s_mean": statistics.mean(per_case[label]),
            "workers_busy": statistics.mean(busy[label]),
        }
    # the ratio of each 2-worker sweep to the 1-worker sweep next to it in the
    # order (A B C C B A: the pairs (A, B) and (B, A)), less exposed to the
    # machine's drift than best or median
    seq = [c[0] for c in order]
    two, one = CONFIGS[1][0], CONFIGS[0][0]
    paired = []
    for k, label in enumerate(seq):
        if label == two:
            near = [j for j in (k - 1, k + 1) if 0 <= j < len(seq) and seq[j] == one]
            for j in near:
                paired.append(walls[one][seq[:j + 1].count(one) - 1]
                              / walls[two][seq[:k + 1].count(two) - 1])
    lines = [f"sweep throughput: {args.cases} cases of soil_half (21 x 41) to {args.end} s, "
             f"{cores()} cores; each sweep call timed whole (warm-up, runs, combined file)",
             f"{'configuration':<24} {'best [s]':>9} {'median [s]':>10} {'cases/s':>8} "
             f"{'x 1 worker':>10} {'(median)':>9} {'a case [s]':>10} {'busy':>5}"]
    for label, r in rows.items():
        lines.append(f"{label:<24} {r['best_s']:>9.2f} {r['median_s']:>10.2f} "
                     f"{r['cases_per_s_best']:>8.3f} {r['speed_up_best']:>10.2f} "
                     f"{r['speed_up_median']:>9.2f} {r['case_wall_s_mean']:>10.2f} "
                     f"{100 * r['workers_busy']:>4.0f}%")
    if paired:
        lines.append(f"2 workers against the 1-worker sweep next to it: "
                     + ", ".join(f"{p:.2f}" for p in paired) + " x")
    text = "\n".join(lines)
    print(text)
    results = ROOT / "benchmarks" / "results"
    (results / "sweep_throughput.txt").write_text(text + "\n")
    (results / "sweep_throughput.json").write_text(json.dumps(
        {"cases": args.cases, "end_s": args.end, "cores": cores(), "order": seq,
         "paired_speed_up_2_workers": paired, "configs": rows}, indent=1))


if __name__ == "__main__":
    main()
