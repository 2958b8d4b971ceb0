"""The seed's shear-band results: run times, band measures, resolution study.

Runs (or reuses, from --results DIR) the half sample at 21 x 41, 41 x 81 and
81 x 161 at the seed's fluidity gamma = 20 1/s and at gamma = 2 1/s, and
the full sample; prints the band table of each and writes
benchmarks/results/paper.json and the figures of docs/paper.md.

    python benchmarks/paper.py [--results DIR] [--max-n 81] [--figures]

``--figures``: only the full sample at 41 x 81 and the half at 21 x 41, and
the three figures of docs/paper.md redrawn from them.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import tsph_core as tsph
from tsph_core.bands import asdict, bands_of_result, table
from tsph_core.plot import plot_field, plot_panel

ROOT = Path(__file__).parents[1]


def case_for(name, n, gamma):
    data = tsph.load_case(ROOT / "examples" / f"soil_{name}.toml").model_dump(by_alias=True)
    if name == "half":
        data["geometry"].update(nx=n, ny=2 * n - 1)
    data["material"]["gamma"] = gamma
    data["output"]["field_interval"] = 0.05
    return tsph.Case.model_validate(data)  # default numerics: the taylor coupling


def wall_time(tree):
    from datetime import datetime

    t0, t1 = (datetime.fromisoformat(tree.attrs[k]) for k in ("start_time", "end_time"))
    return (t1 - t0).total_seconds()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "paper"))
    ap.add_argument("--max-n", type=int, default=81)
    ap.add_argument("--figures", action="store_true",
                    help="only the two runs behind docs/figures, and redraw those figures "
                         "(benchmarks/results/paper.json is left as it is)")
    a = ap.parse_args()
    out = Path(a.results)
    out.mkdir(parents=True, exist_ok=True)
    runs = [("full", 41, 20.0)] + [("half", n, g) for g in (20.0, 2.0) for n in (21, 41, 81)
                                   if n <= a.max_n]
    if a.figures:
        runs = [("full", 41, 20.0), ("half", 21, 20.0)]
    rows = []
    for name, n, gamma in runs:
        path = out / f"soil_{name}_{n}_g{gamma:g}.nc"
        if not path.exists():
            tsph.Simulation(case_for(name, n, gamma)).run(path)
        tree = tsph.open_result(path)
        wall = wall_time(tree)  # from the file's start and end stamps (1 s resolution)
        bands = bands_of_result(path)
        h = tree["history"].ds
        stored = (h.kinetic_energy + h.strain_energy - h.strain_energy[0] + h.vp_dissipation)[-1]
        balance = float(stored / h.external_work[-1])
        # the balance tsph run prints (Simulation.balance): the filter's
        # dissipation and the constraints' work counted
        hourglass = h.hourglass_energy[-1] if "hourglass_energy" in h else 0.0
        counted = float((stored + hourglass + h.filter_dissipation[-1])
                        / (h.external_work[-1] + h.constraint_work[-1]))
        coupling = tree.attrs["source_coupling"]
        predictor = tree.attrs.get("predictor", "seed")  # files before the key: the seed's
        spacing = (0.5 if name == "half" else 1.0) / (n - 1)
        print(f"\n{name} sample, {n} x {2 * n - 1}, gamma = {gamma:g} 1/s, "
              f"spacing {spacing:.4g} m, "
              f"{coupling} coupling, {predictor} predictor, wall {wall:.0f} s, "
              f"energy balance {balance:.3f} "
              f"(counted {counted:.3f})")
        print(table(bands))
        rows.append({"case": name, "nx": n, "gamma": gamma, "spacing": spacing, "wall_s": wall,
                     "source_coupling": coupling, "predictor": predictor,
                     "energy_balance": balance,
                     "counted_balance": counted, "bands": [asdict(b) for b in bands],
                     "particles": int(tree["fields"].sizes["particle"])})
    if not a.figures:
        (ROOT / "benchmarks" / "results" / "paper.json").write_text(json.dumps(rows, indent=1))
    figs = ROOT / "docs" / "figures"
    figs.mkdir(exist_ok=True)
    plot_field(out / "soil_full_41_g20.nc", "ebar_vp", figs / "soil_full_ebar_vp.png")
    plot_field(out / "soil_half_21_g20.nc", "ebar_vp", figs / "soil_half_ebar_vp.png", mirror=True)
    plot_panel(out / "soil_half_21_g20.nc", figs / "soil_half_deformed.png", mirror=True)


if __name__ == "__main__":
    main()
