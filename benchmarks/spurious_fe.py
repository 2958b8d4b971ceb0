"""What the spurious-mode measure gives for the FE solution of the
viscoplastic half sample (issue 9, acceptance 4; docs/numerics.md,
"Spurious-mode energy").

``tsph_core.energy.spurious_shares`` splits the measure into the real
particles' part (the velocity and stress patterns ``H v``, ``H sigma``) and
the virtual particles' part (the hourglass strain ``e = sym(G_rv u) - N_rv
eps``).  An independent solution that has no zero-energy mode of tsph's
kind, the Q9 finite-element oracle (tests/fe_oracle.py), is sampled at the
particles of ``soil_half`` (21 x 41) and given to the same measure, with
its total strain ``eps = sym(grad u)`` averaged over the elements that
meet at each particle (the Q9 gradient is discontinuous there).  Beside
it, tsph at the defaults and with ``[numerics] hourglass_strain = 0.3``,
at gamma = 2 (mesh-objective bands) and 20 (the seed's case), t = 0.1 s.
For each: both parts over the strain energy U, over all particles and
outside 0.1 m of the two singular corners (0.5, 0) and (0.5, 1), the
virtual part weighed with the control's yield gate ``g = clip(1 - N_rv a,
0, 1)``, and the share of real particles above yield (``a``).

    python benchmarks/spurious_fe.py [--gammas 2 20]

Writes benchmarks/results/spurious_fe.{json,txt}.  About 100 s an FE run
and 5 minutes in all (this 2-core machine).
"""
from __future__ import annotations

import argparse
import json
import platform
import time
from datetime import datetime

import numpy as np

import tsph_core as tsph
from fe_reference import ROOT, fe_boundary, fo, tsph_case
from tsph_core import energy, source

OUT = ROOT / "benchmarks" / "results"
NX = 21
VARIANTS = (("defaults", 0.0), ("hourglass_strain = 0.3", 0.3))


def fe_strain(fe, points) -> np.ndarray:
    """Engineering total strain ``(xx, yy, xy)`` of the FE displacement at
    ``points``: the Q9 gradient averaged over the elements on the four
    diagonal sides of each point that lie inside the body."""
    m, u = fe.mesh, fe.displacement[0]
    total = np.zeros((len(points), 2, 2))
    count = np.zeros(len(points))
    step = 1e-7 * max(m.width, m.height)
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            q = points + step * np.array([sx, sy])
            inside = (q[:, 0] > 0) & (q[:, 0] < m.width) & (q[:, 1] > 0) & (q[:, 1] < m.height)
            e, xi, eta = m.locate(np.clip(q, 0.0, [m.width, m.height]))
            _, dxi, deta = fo.q9(xi, eta)
            nodal = u[m.conn[e]]  # (n, 9, 2)
            gx = np.einsum("pk,pkc->pc", dxi, nodal) * 2.0 / m.hx
            gy = np.einsum("pk,pkc->pc", deta, nodal) * 2.0 / m.hy
            grad = np.stack([gx, gy], axis=2)  # grad[p, c, d] = du_c / dx_d
            total[inside] += grad[inside]
            count[inside] += 1
    g = total / count[:, None, None]
    return np.column_stack([g[:, 0, 0], g[:, 1, 1], g[:, 0, 1] + g[:, 1, 0]])


def measure(sim, velocity, stress, displacement, strain, state) -> dict:
    """The measure's parts over U for fields sampled at ``sim``'s particles."""
    args = (sim.integrator.hourglass, sim.scene.rv, sim.scene.virtual.volume, sim.density,
            sim.elastic, sim.compliance)
    real, virtual = energy.spurious_shares(*args, velocity, stress, displacement, strain)
    u = energy.strain(sim.real.volume, sim.compliance, stress)
    above = source.active(sim.model, sim.parameters, stress, state).astype(float)
    gate = np.clip(1.0 - sim.scene.rv.interpolate(above[:, None])[:, 0], 0.0, 1.0)

    def off(x):
        return (np.hypot(x[:, 0] - 0.5, x[:, 1]) >= 0.1) & (np.hypot(x[:, 0] - 0.5,
                                                                    x[:, 1] - 1.0) >= 0.1)

    off_r, off_v = off(sim.real.x), off(sim.scene.virtual.x)
    return {"strain_energy": u, "real": real.sum() / u, "real_off_corners": real[off_r].sum() / u,
            "virtual": virtual.sum() / u, "virtual_off_corners": virtual[off_v].sum() / u,
            "virtual_gated": (gate * virtual).sum() / u,
            "virtual_gated_off_corners": (gate * virtual)[off_v].sum() / u,
            "above_yield": float(above.mean())}


def run(gamma: float) -> list[dict]:
    from tsph_models.perzyna_cam_clay import PerzynaCamClay

    case = tsph_case("soil_half.toml", NX, 0.1, material={"gamma": gamma})
    prm = PerzynaCamClay.Parameters(**case.material.model_dump(exclude={"model"}, by_alias=True))
    t0 = time.perf_counter()
    fe = fo.run(0.5, 1.0, NX - 1, 2 * (NX - 1), boundary=fe_boundary(), t_out=(0.1,),
                model=PerzynaCamClay, parameters=prm, rtol=1e-5)
    fe_wall = time.perf_counter() - t0
    rows = []
    for label, kappa in VARIANTS:
        c = case.model_copy(deep=True)
        c.numerics.hourglass_strain = kappa
        sim = tsph.Simulation(c)
        sim.advance()
        if not rows:
            pts = sim.real.x
            rows.append({"gamma": gamma, "who": f"FE {NX - 1} x {2 * (NX - 1)} Q9",
                         "wall_s": fe_wall,
                         **measure(sim, fe.velocity_at(pts, 0), fe.stress_at(pts, 0),
                                   fe.displacement_at(pts, 0), fe_strain(fe, pts),
                                   fe.state_at(pts, 0))})
        rows.append({"gamma": gamma, "who": f"tsph, {label}",
                     **measure(sim, sim.real.velocity, sim.real.stress, sim.displacement,
                               sim.strain, sim.real.state)})
    return rows


def table(rows) -> str:
    lines = [f"# {datetime.now().isoformat(timespec='seconds')}, {platform.node()}: soil_half "
             f"{NX} x {2 * NX - 1} at 0.1 s; parts of the spurious-mode measure over U (all "
             "particles / off the corners)",
             f"{'gamma':>5}  {'':30} {'real part':>17} {'virtual part':>19} "
             f"{'gated virtual':>19} {'above yield':>11}"]
    for r in rows:
        lines.append(f"{r['gamma']:>5g}  {r['who']:30} {r['real']:>8.3g} / {r['real_off_corners']:<6.3g}"
                     f" {r['virtual']:>9.3g} / {r['virtual_off_corners']:<7.3g}"
                     f" {r['virtual_gated']:>9.3g} / {r['virtual_gated_off_corners']:<7.3g}"
                     f" {r['above_yield']:>11.3f}")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gammas", type=float, nargs="+", default=[2.0, 20.0])
    a = ap.parse_args()
    rows = [row for g in a.gammas for row in run(g)]
    text = table(rows)
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "spurious_fe.txt").write_text(text + "\n")
    (OUT / "spurious_fe.json").write_text(json.dumps(
        {"date": datetime.now().isoformat(timespec="seconds"), "machine": platform.node(),
         "lattice": f"{NX} x {2 * NX - 1}", "rows": rows}, indent=1, default=float))


if __name__ == "__main__":
    main()
