"""Stability of a free side that follows the interior (issue 9;
``[numerics] free_side = "follow"``, tsph_core.boundary.Following;
docs/numerics.md, "A free side that follows the interior").

The spectral radius of the one-step map (tsph_core.stability, dense) of
linear elastic lattices with followers, at cfl 0.5 and the default filter,
for the option as shipped and for two variants that are not:

* ``shipped``: the followers' velocity from the rate conditions, and their
  free stress components (sigma_tt; sigma_zz in plane strain) copied from
  the particle one spacing in;
* ``velocity only``: the velocity alone, each follower keeping the stress
  its own step 2 gave it (the option before the copy);

on the unit square (E = rho = 1) with every side free (``free``: four
free/free corners) and with a fixed base and a top held at zero velocity
(``base_top``: free sides between clamped corners), at n x n particles,
for the ratio D_xy / D_xx that the rate condition dv_a/da = -r dv_t/dt
carries (nu in plane stress, nu / (1 - nu) in plane strain); and the
elastic half sample (examples/soil_elastic.toml) at 21 x 41.

The case file refuses ``follow`` above r = 0.35
(tsph_core.case.FOLLOW_RATIO_MAX).

    python benchmarks/free_side_stability.py

Writes benchmarks/results/free_side_stability.{json,txt}.  About 12 minutes
on this 2-core machine (a dense eigenvalue problem of 4,805 unknowns at 31 x
31 takes about 80 s).
"""
from __future__ import annotations

import dataclasses
import json
import platform
import time
from datetime import datetime
from pathlib import Path

import numpy as np

import fe_reference as fr
import tsph_core as tsph
from setups import Report, boundary_set, elastic_case
from tsph_core.boundary import Following
from tsph_core.stability import spectral_radius, step_matrix

OUT = Path(__file__).resolve().parents[1] / "benchmarks" / "results"


class VelocityOnly(Following):
    """The followers' velocity only: their stress is put back after the copy."""

    def apply(self, velocity, stress, volume, density, plastic=None, state=None):
        keep = stress[self.particles].copy()
        work, change = super().apply(velocity, stress, volume, density, plastic)
        back = 0.5 * float(np.sum(volume[self.particles] * (
            np.einsum("ij,jk,ik->i", keep, self.compliance, keep)
            - np.einsum("ij,jk,ik->i", stress[self.particles], self.compliance,
                        stress[self.particles]))))
        stress[self.particles] = keep
        return work + back, change


def square(bset, n, hypothesis, nu, cfl=0.5):
    # the followers are installed by radius(): above 0.35 the case file refuses them
    data = elastic_case(2, boundary_set(bset, 2), n=n, cfl=cfl, hypothesis=hypothesis,
                        force=True).model_dump(by_alias=True)
    data["material"]["nu"] = nu
    return data


def half_sample(nx, cfl):
    data = fr.tsph_case("soil_elastic.toml", nx, 0.1).model_dump(by_alias=True)
    data["numerics"]["free_side"] = "momentum"
    data["time"].update(dt=None, cfl=cfl)
    return data


def radius(data, variant):
    from tsph_core.boundary import following

    sim = tsph.Simulation(tsph.Case.model_validate(data, context={"force": True}))
    f = following(sim.scene, sim.boundary, sim.elastic)
    if variant == "velocity only":
        f = VelocityOnly(**{k.name: getattr(f, k.name) for k in dataclasses.fields(f)})
    sim.integrator._following = f
    return spectral_radius(step_matrix(sim)) - 1


RUNS = [  # (variant, scene, set or lattice, n, hypothesis, nu)
    ("shipped", "square", "free", 21, "plane_stress", 0.3),
    ("shipped", "square", "free", 31, "plane_stress", 0.3),
    ("shipped", "square", "base_top", 21, "plane_stress", 0.3),
    ("shipped", "square", "base_top", 31, "plane_stress", 0.3),
    ("shipped", "square", "free", 31, "plane_stress", 0.35),
    ("shipped", "square", "base_top", 21, "plane_stress", 0.35),
    ("shipped", "square", "free", 21, "plane_stress", 0.4),
    ("shipped", "square", "free", 31, "plane_stress", 0.4),
    ("shipped", "square", "free", 21, "plane_strain", 0.25),
    ("shipped", "square", "free", 21, "plane_strain", 0.3),
    ("shipped", "square", "base_top", 21, "plane_strain", 0.3),
    ("shipped", "half sample", "21 x 41", 21, "plane_stress", 0.3),
    ("velocity only", "square", "base_top", 21, "plane_stress", 0.3),
    ("velocity only", "square", "base_top", 13, "plane_strain", 0.3),
    ("velocity only", "half sample", "21 x 41", 21, "plane_stress", 0.3),
]


def main():
    say = Report()

    say(f"# {datetime.now().isoformat(timespec='seconds')}, {platform.node()}; "
        "spectral radius - 1 of the one-step map, cfl 0.5, default filter")
    say(f"{'variant':>14} {'scene':>12} {'sides':>9} {'n':>3} {'hypothesis':>13} {'nu':>5} "
        f"{'D_xy/D_xx':>9} {'radius - 1':>11} {'[s]':>5}")
    rows = []
    for variant, scene, sides, n, hypothesis, nu in RUNS:
        t = time.perf_counter()
        data = square(sides, n, hypothesis, nu) if scene == "square" else half_sample(n, 0.5)
        r = radius(data, variant)
        ratio = nu / (1 - nu) if hypothesis == "plane_strain" else nu
        rows.append(dict(variant=variant, scene=scene, sides=sides, n=n, hypothesis=hypothesis,
                         nu=nu, ratio=ratio, growth=r, seconds=time.perf_counter() - t))
        say(f"{variant:>14} {scene:>12} {sides:>9} {n:>3} {hypothesis:>13} {nu:>5g} "
            f"{ratio:>9.3f} {r:>+11.1e} {rows[-1]['seconds']:>5.0f}")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "free_side_stability.json").write_text(json.dumps(
        {"date": datetime.now().isoformat(timespec="seconds"), "rows": rows}, indent=1))
    say.write(OUT / "free_side_stability.txt")


if __name__ == "__main__":
    main()
