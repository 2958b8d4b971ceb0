"""Variants of the hourglass control (``[numerics] hourglass``) that were
measured and not kept (docs/numerics.md, "Why it is off by default").

1. The elastic half sample, 21 x 41, against FE 20 x 40 Q9 elements (whose
   nodes include every particle; FE 20 x 40 and 40 x 80 agree within
   0.2-1.3 % at the corner particles): tsph / FE for u_x at the first five
   free-side particles above the fixed corner, and the relative RMS error of
   u_x farther than 0.1 m from the corners and over all particles, for a
   stronger control (kappa up to 2.5, the limit at cfl 0.5) and for a more
   compact quadratic fit (support 2.5 and 3 spacings instead of 4).
2. soil_half at gamma = 2 1/s (the mesh-objective regime of issue 9's
   acceptance 6), 21 x 41, to 0.1 s, against FE 20 x 40: band inclinations,
   the fitted lines at the axis, band-mean ebar_vp, sigma_yy at the three
   probes, for kappa = 0, 0.3 and 1.

    python benchmarks/hourglass_variants.py

Writes benchmarks/results/hourglass_variants.{json,txt}.  About 8 minutes
on this 2-core machine (the gamma = 2 cases share one FE solution).
The fit support is patched in ``tsph_core.hourglass`` for part 1 only.
``kappa = 2.5`` at cfl 0.5 is within the case file's stability limit
(``sqrt(kappa LAMBDA_MAX) c dt / d <= 1.8``); every run here stays bounded.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

import tsph_core as tsph
import tsph_core.hourglass as hg

sys.path.insert(0, str(Path(__file__).parent))
import fe_reference as fr  # noqa: E402
from setups import Report  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
ELASTIC = ((1.0, 4.0), (2.5, 4.0), (1.0, 3.0), (1.0, 2.5))   # (kappa, fit support)
GAMMA2_KAPPAS = (0.0, 0.3, 1.0)


def elastic(fe, kappa, support):
    shipped = hg.FIT_SUPPORT
    hg.FIT_SUPPORT = support
    try:
        case = fr.tsph_case("soil_elastic.toml", 21, max(fr.TIMES))
        case.numerics.hourglass = kappa
        sim = tsph.Simulation(case)
    finally:
        hg.FIT_SUPPORT = shipped
    x, y = sim.real.x.T
    low, _ = fr.column(x, y)
    far = (np.hypot(x - 0.5, y) > 0.1) & (np.hypot(x - 0.5, y - 1.0) > 0.1)
    rows = []
    for k, t in enumerate(fr.TIMES):
        sim.step(int(round(t / sim.dt)) - sim.step_count)
        u, u_fe = sim.displacement[:, 0], fe.displacement_at(sim.real.x, k)[:, 0]
        rows.append({"kappa": kappa, "fit_support": support, "t": t,
                     "ux_ratio_low": (u[low] / u_fe[low]).round(3).tolist(),
                     "rms_ux_far": fr.rms(u, u_fe, far),
                     "rms_ux_all": fr.rms(u, u_fe, np.ones_like(far))})
    return rows


def gamma2(kappa):
    r = fr.viscoplastic(2.0, 21, 20, numerics={"hourglass": kappa})
    return {"kappa": kappa, **fr.band_summary(r)}


def main():
    say = Report()

    t0 = time.perf_counter()
    fe = fr.elastic_fe(20)
    say(f"elastic half sample 21 x 41 against FE 20 x 40 ({time.perf_counter() - t0:.0f} s): "
        "tsph / FE for u_x, rows 1-5 above the fixed corner; relative RMS error of u_x")
    say(f"{'kappa':>5} {'support':>7} {'t [s]':>5} {'u_x ratio, rows 1-5':>30} "
        f"{'far':>7} {'all':>7}")
    el = []
    for kappa, support in ELASTIC:
        for r in elastic(fe, kappa, support):
            el.append(r)
            say(f"{kappa:>5g} {support:>7g} {r['t']:>5g} "
                f"{' '.join(f'{q:5.2f}' for q in r['ux_ratio_low']):>30} "
                f"{r['rms_ux_far']:>7.4f} {r['rms_ux_all']:>7.4f}")
    say("")
    say("soil_half, gamma = 2 1/s, 21 x 41, t = 0.1 s, against FE 20 x 40: inclination [deg], "
        "axis crossing [m], band-mean ebar_vp (lower / upper band, FE in brackets), "
        "sigma_yy error at the probes [%]")
    g2 = []
    for kappa in GAMMA2_KAPPAS:
        r = gamma2(kappa)
        g2.append(r)
        say(f"kappa {kappa:g}: {fr.band_line(r)}")
    OUT.mkdir(exist_ok=True)
    (OUT / "hourglass_variants.json").write_text(json.dumps(
        {"date": time.strftime("%Y-%m-%d"), "elastic": el, "gamma2": g2}, indent=1))
    say.write(OUT / "hourglass_variants.txt")


if __name__ == "__main__":
    main()
