"""Where the energy balance of the soil sample goes: an audit of the step.

The physical balance ``(K + U - U0 + D) / W`` of
:meth:`tsph_core.Simulation.physical_balance` is 1 for an exact scheme
without a filter.  This script splits ``balance - 1`` into the
phases of the compiled step, for both ``[numerics] source_coupling``
values, by measuring ``K + U`` (kinetic plus elastic strain energy of the
real particles) before and after each phase of every step:

* ``scheme``: the two-step update itself (seed eqs. 10-13, with the source
  inside it for taylor, whose dissipation is added back), minus ``W*``, the
  boundary power of the mid-step fields, ``dt P((v^n + v^{n+1})/2,
  (sigma^n + sigma^{n+1})/2)``.  What the update gains or loses against
  the work entering through the boundary: the two-step scheme's own
  dissipation of grid-scale content and the operators' departure from
  summation by parts near the boundaries;
* ``lag``: ``W* - W``, with W the recorded work (the trapezoidal rule of
  the boundary power at the step ends).  For the split coupling the
  mid-step traction has not relaxed, and the body takes more work than W;
* ``filter``: the fourth-order filter (``[numerics] filter_strength``);
* ``impose``: the strong imposition of the boundary values at t^{n+1}.

``W_c`` is the velocity constraints' share of ``impose``, and ``counted``
the balance :meth:`tsph_core.Simulation.balance` reports, which counts the
filter's dissipation and ``W_c`` (``(K + U - U0 + D + D_filter) / (W +
W_c)``): what is left of ``balance - 1`` there is ``scheme + lag`` and the
stress part of ``impose``.  The filter channel recorded by the run equals
the ``filter`` part measured here (asserted).

The split coupling's relaxations remove exactly the energy they record as
dissipation, so they add nothing (checked).  The parts add up to
``balance - 1`` to round-off, and the audited run's balance equals an
unaudited run's (both asserted).

Cases: the seed's soil_half (gamma = 20, 21 x 41, ramp to 1 m/s, pushed),
the same at cfl 0.125, with the filter off, at gamma = 2 (bands wide enough to resolve), and
pulled up by a 10 m/s step to 0.02 s ([stress] acceptance 3); and, balance
only, the seed case at 41 x 81 and mirrored into a full-width sample.  docs/numerics.md
("Where the energy goes") discusses the results.

    python benchmarks/energy_audit.py

Writes benchmarks/results/energy_audit.{json,txt}.  About 3.5 min.
"""
from __future__ import annotations

import json
from pathlib import Path

import tsph_core as tsph
from tsph_core import energy, fused, integrator
from tsph_core.case import read_data
from tsph_core.loads import RampLoad

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"

CASES = [
    ("seed (gamma 20), pushed", [], None),
    ("seed, cfl 0.125", ["time.cfl=0.125"], None),
    ("seed, filter off", ["numerics.filter_strength=0"], None),
    ("gamma 2, pushed", ["material.gamma=2.0"], None),
    ("10 m/s step, pulled", [], (10.0, 1e-9, 0.02)),
]


#: balance only (no audit): the same seed case at 41 x 81, and mirrored into
#: a full-width 1 m x 1 m sample (41 x 41, both sides free, no symmetry plane)
PLAIN = [
    ("seed, 41 x 81", ["geometry.nx=41", "geometry.ny=81"], False),
    ("seed mirrored, 41 x 41", ["geometry.nx=41", "geometry.width=1.0"], True),
]


def build(coupling, overrides, pull, mirrored=False):
    data = read_data(ROOT / "examples" / "soil_half.toml",
                     [f"numerics.source_coupling={coupling}", "numerics.threads=1",
                      *overrides])
    if mirrored:
        data["boundary"] = [b for b in data["boundary"] if b["side"] != "left"]
        data["output"]["probes"] = []
    case = tsph.Case.model_validate(data)
    if pull is not None:
        v, t0, end = pull
        (top,) = [b for b in case.boundary if b.side == "top"]
        top.velocity["y"] = RampLoad(kind="ramp", value=v, t0=t0)
        case.time.end = end
    return tsph.Simulation(case)


def audit(coupling, overrides, pull):
    """One audited run; returns the parts, in J/m."""
    sim = build(coupling, overrides, pull)
    ig = sim.integrator
    assert ig.control is None, "the audit does not split the hourglass kicks"
    V, rho, C, dim = sim.scene.real.volume, sim.density, sim.compliance, sim.scene.dim
    power = sim.boundary.external_power

    def stored(v, s):
        return energy.kinetic(V, rho, v) + energy.strain(V, C, s)

    acc = dict(update=0.0, wstar=0.0, filter=0.0, impose=0.0, relax=0.0)
    start = {}
    finish = fused.finish

    def audited_finish(*args):
        # finish(rv_ptr, ..., f_end, dt, eps, velocity, stress, ..., u, a, b, d)
        dt, eps, velocity, stress, u = args[11], args[12], args[13], args[14], args[18]
        e1 = stored(u[:, :dim], u[:, dim:])
        acc["update"] += e1 - start["e"]
        acc["wstar"] += dt * power(0.5 * (start["v"] + u[:, :dim]),
                                   0.5 * (start["s"] + u[:, dim:]))
        filtered = u - integrator.fourth_order_filter(sim.scene, u.copy(), eps)
        e2 = stored(filtered[:, :dim], filtered[:, dim:])
        acc["filter"] += e2 - e1
        finish(*args)
        acc["impose"] += stored(velocity, stress) - e2

    def mark(velocity, stress):
        start.update(e=stored(velocity, stress), v=velocity.copy(), s=stress.copy())

    if coupling == "split":
        def elastic(t, dt, velocity, stress, displacement, strain):
            # fused.elastic_step, phase by phase, so that finish can be audited
            mark(velocity, stress)
            rv_ptr, rv_idx, rv_w, rv_g, vr_ptr, vr_idx, vr_w, vr_g = ig._ops
            u, uh, g2, a, b, d, sv, rate_v, acc = ig._bufs
            fused.half_step(rv_ptr, rv_idx, rv_w, rv_g, ig.elastic, 1.0 / ig.density, dt,
                            velocity, stress, uh, sv, rate_v)
            if ig._predictor[0].size:
                f_now, f_rate = ig._predictor_data(t, dt)
                fused.predict(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_g, *ig._predictor,
                              *ig._closure, f_now, *ig._impose, f_rate, 1.0 / ig.density, dt,
                              velocity, sv, acc, uh)
            fused.gradients(vr_ptr, vr_idx, vr_g, *ig._closure,
                            ig._slots_half.values(t + 0.5 * dt), uh, g2)
            fused.advance(ig.elastic, 1.0 / ig.density, dt, g2, velocity, stress, u,
                          ig.strain_rate)
            audited_finish(rv_ptr, rv_idx, rv_w, vr_ptr, vr_idx, vr_w, *ig._impose,
                           ig._slots_end.values(t + dt), dt, ig.numerics.filter_eps, velocity,
                           stress, displacement, strain, ig.strain_rate, u, a, b, d,
                           sim.scene.real.volume, ig.density, ig.compliance, ig.channels,
                           ig._per)

        relax = ig._relax

        def audited_relax(t, stress, state, tau):
            e0 = energy.strain(V, C, stress)
            dissipated = relax(t, stress, state, tau)
            acc["relax"] += energy.strain(V, C, stress) - e0 + dissipated
            return dissipated

        ig._elastic, ig._relax = elastic, audited_relax
    else:
        taylor = ig._taylor

        def audited_taylor(t, dt, velocity, stress, *rest):
            mark(velocity, stress)
            taylor(t, dt, velocity, stress, *rest)
            acc["update"] += ig.dissipated  # the source's share of the update

        ig._taylor = audited_taylor
        fused.finish = audited_finish
    try:
        sim.step(sim.n_steps)
    finally:
        fused.finish = finish
    e = sim.energy()
    W = e["external_work"]
    parts = {"scheme": acc["update"] - acc["wstar"], "lag": acc["wstar"] - W,
             "filter": acc["filter"], "impose": acc["impose"], "relax": acc["relax"]}
    balance = sim.physical_balance()  # without the channels the audit splits out
    assert abs(sum(parts.values()) / W - (balance - 1.0)) < 1e-9, (parts, balance)
    assert abs(acc["relax"]) < 1e-9 * W
    # the filter channel that the balance counts (tsph_core.fused.finish) is
    # the filter part measured here
    assert abs(sim.filter_dissipation + acc["filter"]) < 1e-9 * W
    plain = build(coupling, overrides, pull)
    plain.step(plain.n_steps)
    assert abs(plain.physical_balance() - balance) < 1e-12, "the audit changed the run"
    return {"W": W, "K": e["kinetic"], "D": sim.vp_dissipation, "balance": balance,
            "counted": sim.balance(), "constraint_work": sim.constraint_work / W,
            **{k: v for k, v in parts.items() if k != "relax"}}


def main():
    rows, lines = [], []
    head = (f"{'case':<26} {'coupling':>8} {'W [J/m]':>9} {'balance':>8} | {'scheme':>7} "
            f"{'lag':>7} {'filter':>7} {'impose':>7} | {'W_c':>7} {'counted':>8}"
            "   (fractions of W; balance: physical, counted: Simulation.balance)")
    print(head)
    lines.append(head)
    for name, overrides, pull in CASES:
        for coupling in ("split", "taylor"):
            r = audit(coupling, overrides, pull)
            rows.append({"case": name, "coupling": coupling, **r})
            W = r["W"]
            line = (f"{name:<26} {coupling:>8} {W:>9.1f} {r['balance']:>8.4f} | "
                    + " ".join(f"{r[k] / W:>+7.4f}" for k in ("scheme", "lag", "filter", "impose"))
                    + f" | {r['constraint_work']:>+7.4f} {r['counted']:>8.4f}")
            print(line, flush=True)
            lines.append(line)
    for name, overrides, mirrored in PLAIN:
        for coupling in ("split", "taylor"):
            sim = build(coupling, overrides, None, mirrored)
            sim.step(sim.n_steps)
            W = sim.energy()["external_work"]
            rows.append({"case": name, "coupling": coupling, "W": W,
                         "balance": sim.physical_balance(), "counted": sim.balance()})
            line = (f"{name:<26} {coupling:>8} {W:>9.1f} {sim.physical_balance():>8.4f} |"
                    f"   (not audited){'':>24} | {'':>7} {sim.balance():>8.4f}")
            print(line, flush=True)
            lines.append(line)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "energy_audit.json").write_text(json.dumps(rows, indent=1))
    (OUT / "energy_audit.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
