"""Spectral radius of the one-step map for every boundary set, 1D and 2D.

Prints a table of (radius - 1) and writes benchmarks/results/stability.json.
Set-up as in tests/test_stability.py: linear elastic, E = rho = 1, nu = 0.3,
21-particle bar and 13 x 13 lattice, h = h_factor * spacing.

    python benchmarks/stability.py [--h-factor 1.0] [--filter 0.1]

``--filter`` is the case file's ``filter_strength`` (per unit Courant
number: each step applies eps = filter_strength * cfl).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import tsph_core as tsph
from tsph_core.case import Numerics
from tsph_core.stability import spectral_radius, step_matrix

sys.path.insert(0, str(Path(__file__).parent))
from setups import BOUNDARY_SETS, boundary_set, elastic_case  # noqa: E402

CFLS = (0.1, 0.3, 0.5, 0.7, 0.9)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h-factor", type=float, default=1.0)
    ap.add_argument("--filter", type=float,
                    default=Numerics.model_fields["filter_strength"].default)
    ap.add_argument("--no-closure", action="store_true", help="the unclosed scheme, for comparison")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "stability.json"))
    a = ap.parse_args()
    rows = []
    print(f"h_factor = {a.h_factor}, filter_strength = {a.filter} (eps = {a.filter} * cfl), boundary closure "
          f"{'off' if a.no_closure else 'on'}: spectral radius - 1")
    print(f"{'dim':>3} {'cfl':>5} " + " ".join(f"{b:>10}" for b in BOUNDARY_SETS))
    for dim in (1, 2):
        for cfl in CFLS:
            radii = {}
            for b in BOUNDARY_SETS:
                case = elastic_case(dim, boundary_set(b, dim), cfl=cfl, force=True,
                                    h_factor=a.h_factor, filter_strength=a.filter,
                                    boundary_closure=not a.no_closure,
                                    hourglass_strain=0.0)  # the scheme, as recorded
                radii[b] = spectral_radius(step_matrix(tsph.Simulation(case))) - 1
            rows.append({"dim": dim, "cfl": cfl, "h_factor": a.h_factor,
                         "filter_strength": a.filter, "boundary_closure": not a.no_closure,
                         "radius_minus_one": radii})
            print(f"{dim:>3} {cfl:>5} " + " ".join(f"{radii[b]:>+10.1e}" for b in BOUNDARY_SETS),
                  flush=True)
    Path(a.out).parent.mkdir(exist_ok=True)
    Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
