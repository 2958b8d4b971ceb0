"""The seed's soil sample in plane strain beside plane stress (issue 15,
acceptance 5; docs/paper.md, "Plane strain").

Runs, to 0.1 s:

* ``soil_half`` and ``soil_full`` in plane stress (the seed's) and in plane
  strain (examples/soil_*_plane_strain.toml), from the seed's zero stress;
* the half sample in plane strain from an isotropic p = pc0 / 2, held by the
  same confining pressure on its free side (the wet-side variant of the
  examples' header).

For each: the energy balance of ``tsph run`` (``Simulation.balance``: (K + U -
U0 + D + filter) / (W + constraint work)), the bands of
``tsph bands``, the largest ebar_vp, the range of pc and of sigma_zz; and the
figures docs/figures/plane_strain_*.png.

    python benchmarks/plane_strain.py [--results DIR]

Writes benchmarks/results/plane_strain.json and .txt.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import tsph_core as tsph
from tsph_core.bands import asdict, bands_of_result, table
from tsph_core.plot import plot_field, plot_panel

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
CONFINED = ["initial.stress={ xx = -3.0e5, yy = -3.0e5, zz = -3.0e5 }"]
RUNS = {
    "half, plane stress": (EX / "soil_half.toml", []),
    "half, plane strain": (EX / "soil_half_plane_strain.toml", []),
    "half, plane strain, confined at p = pc0/2": (EX / "soil_half_plane_strain.toml", CONFINED),
    "full, plane stress": (EX / "soil_full.toml", []),
    "full, plane strain": (EX / "soil_full_plane_strain.toml", []),
}
#: the confining pressure on the free sides of the confined run
CONFINING = {"side": "right", "traction": {"x": -3.0e5, "y": 0.0}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "plane_strain"))
    a = ap.parse_args()
    out = Path(a.results)
    out.mkdir(parents=True, exist_ok=True)
    rows, lines = [], []
    for label, (path, overrides) in RUNS.items():
        case = tsph.load_case(path, overrides=overrides)
        if "confined" in label:
            case = tsph.Case.model_validate(
                {**case.model_dump(by_alias=True),
                 "boundary": [b.model_dump(by_alias=True) for b in case.boundary] + [CONFINING]})
        nc = out / (label.replace(", ", "_").replace(" ", "_").replace("/", "") + ".nc")
        t0 = time.perf_counter()
        sim = tsph.Simulation(case)
        sim.run(nc).close()
        wall = time.perf_counter() - t0
        bands = bands_of_result(nc)
        tree = tsph.open_result(nc)
        f = tree["fields"].ds.isel(time=-1)
        row = {"run": label, "hypothesis": sim.hypothesis, "wall_s": wall,
               "energy_balance": sim.balance(), "bands": [asdict(b) for b in bands],
               "max_ebar_vp": float(f["ebar_vp"].max()),
               "pc_range": [float(f["pc"].min()), float(f["pc"].max())],
               "active_fraction": sim.active_fraction}
        if "stress_zz" in f:
            row["stress_zz_range"] = [float(f["stress_zz"].min()), float(f["stress_zz"].max())]
        tree.close()
        rows.append(row)
        text = (f"\n{label}: balance {row['energy_balance']:.4f}, max ebar_vp "
                f"{row['max_ebar_vp']:.3f}, pc {row['pc_range'][0]:.4g} to "
                f"{row['pc_range'][1]:.4g} Pa, {wall:.0f} s\n{table(bands)}")
        print(text, flush=True)
        lines.append(text)
        if label.startswith("half, plane strain"):
            tag = "confined" if "confined" in label else "half"
            plot_panel(nc, ROOT / "docs" / "figures" / f"plane_strain_{tag}.png", mirror=True)
        if label == "full, plane strain":
            plot_field(nc, "ebar_vp", ROOT / "docs" / "figures" / "plane_strain_full.png")
    results = ROOT / "benchmarks" / "results"
    (results / "plane_strain.json").write_text(json.dumps(rows, indent=1))
    (results / "plane_strain.txt").write_text("\n".join(lines).lstrip() + "\n")


if __name__ == "__main__":
    main()
