"""Scene set-ups shared by tests/ and benchmarks/ (one definition, two users).

* the four boundary sets of the [core] stability acceptance tests;
* a small linear-elastic case on a 21-particle bar or 13 x 13 lattice;
* the 1D pulse and the 2D plane wave with their exact solutions.

Each wave set-up returns the L2 error of the velocity against the exact
travelling-wave solution of a sin^2 pulse of duration 0.2 L/c entering
through a prescribed-velocity boundary, at t = 0.6 L/c (before any
reflection).
"""
import warnings
from pathlib import Path

import numpy as np

import tsph_core as tsph
from tsph_core.case import StabilityWarning

#: the four boundary sets of the stability acceptance tests
BOUNDARY_SETS = {
    "fixed": {"bar": ["left", "right"], "rect": ["left", "right", "bottom", "top"]},
    "free": {"bar": [], "rect": []},
    "base_top": {"bar": ["left"], "rect": ["bottom", "top"]},
    "symmetry": {"bar": [], "rect": ["bottom"]},
}


def boundary_set(name: str, dim: int) -> list[dict]:
    """(a) every side fixed, (b) every side free, (c) fixed base, free sides,
    top held at zero velocity, (d) symmetry left, fixed bottom, free right and top.

    In 1D, (c) is a fixed left end and free right end; (d) a symmetry-like
    left end (zero velocity, which in 1D is the normal component) and free right.
    """
    key = "bar" if dim == 1 else "rect"
    zero = {"x": 0.0} if dim == 1 else {"x": 0.0, "y": 0.0}
    out = [{"side": s, "velocity": dict(zero)} for s in BOUNDARY_SETS[name][key]]
    if name == "symmetry":
        out.append({"side": "left", "velocity": {"x": 0.0}})
    return out


def elastic_case(dim: int, boundary: list[dict], n: int = 13, n_bar: int = 21,
                 cfl: float = 0.5, end: float = 1.0, force: bool = False,
                 hypothesis: str | None = None, nu: float = 0.3, **numerics) -> tsph.Case:
    """Linear elastic, E = rho = 1, nu = 0.3 (default), on a unit bar of ``n_bar``
    particles (dim 1) or a unit square of ``n x n`` (dim 2; ``hypothesis``
    plane stress, the default, or plane strain).  ``force`` accepts a cfl or
    h_factor outside the stability map's range."""
    geometry = (
        {"kind": "bar", "length": 1.0, "n": n_bar}
        if dim == 1
        else {"kind": "rectangle", "width": 1.0, "height": 1.0, "nx": n, "ny": n,
              "hypothesis": hypothesis or "plane_stress"}
    )
    data = dict(
        geometry=geometry,
        material={"model": "linear_elastic", "density": 1.0, "E": 1.0, "nu": nu},
        time={"end": end, "cfl": cfl},
        boundary=boundary,
        numerics=numerics,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)
        return tsph.Case.model_validate(data, context={"force": force})


E, RHO, NU, L, V0 = 1.0, 1.0, 0.3, 1.0, 1.0


def pulse(t, power=2):
    return np.where((t > 0) & (t < 0.2 * L), V0 * np.sin(np.pi * t / 0.2) ** power, 0.0)


def bar_pulse(n: int, cfl: float = 0.5, power: int = 2) -> float:
    """``power = 2`` is the sin^2 pulse load; another power is given as a
    finely sampled table (10^4 intervals), to show the effect of the data's
    smoothness on the observed order."""
    c = np.sqrt(E / RHO)
    load = {"kind": "pulse", "value": V0, "duration": 0.2 * L / c}
    if power != 2:
        t = np.linspace(0.0, 0.2 * L / c, 10001)
        load = {"kind": "table", "t": list(t) + [1e3], "values": list(pulse(c * t, power)) + [0.0]}
    case = tsph.Case(
        geometry={"kind": "bar", "length": L, "n": n},
        material={"model": "linear_elastic", "density": RHO, "E": E, "nu": NU},
        time={"end": 0.6 * L / c, "cfl": cfl},
        boundary=[
            {"side": "left", "velocity": {"x": load}},
            {"side": "right", "velocity": {"x": 0.0}},
        ],
    )
    sim = tsph.Simulation(case)
    sim.advance()
    exact = pulse(c * sim.time - sim.real.x[:, 0], power)
    return float(np.sqrt(np.sum(sim.real.volume * (sim.real.velocity[:, 0] - exact) ** 2)))


def plane_wave(ny: int, nx: int = 5, cfl: float = 0.5, hypothesis: str = "plane_stress",
               power: int = 2, **numerics):
    """Tall strip, symmetry planes left and right, pulse in v_y through the bottom.

    The front runs at the P-wave speed of the hypothesis: sqrt(E / (rho (1 -
    nu^2))) in plane stress, sqrt((lambda + 2 mu) / rho) in plane strain.
    ``power`` as in :func:`bar_pulse`; ``numerics``: ``[numerics]`` keys.
    Returns (L2 error of v_y, simulation)."""
    from tsph_core.model import wave_speed

    c = wave_speed(E, NU, RHO, 2, hypothesis)
    d = L / (ny - 1)
    load = {"kind": "pulse", "value": V0, "duration": 0.2 * L / c}
    if power != 2:
        t = np.linspace(0.0, 0.2 * L / c, 10001)
        load = {"kind": "table", "t": list(t) + [1e3], "values": list(pulse(c * t, power)) + [0.0]}
    case = tsph.Case(
        geometry={"kind": "rectangle", "width": (nx - 1) * d, "height": L, "nx": nx, "ny": ny,
                  "hypothesis": hypothesis},
        material={"model": "linear_elastic", "density": RHO, "E": E, "nu": NU},
        time={"end": 0.6 * L / c, "cfl": cfl},
        boundary=[
            {"side": "left", "velocity": {"x": 0.0}},
            {"side": "right", "velocity": {"x": 0.0}},
            {"side": "bottom", "velocity": {"x": 0.0, "y": load}},
            {"side": "top", "velocity": {"x": 0.0, "y": 0.0}},
        ],
        numerics=numerics,
    )
    sim = tsph.Simulation(case)
    sim.advance()
    exact = pulse(c * sim.time - sim.real.x[:, 1], power)
    area = sim.real.volume.sum()
    err = np.sqrt(np.sum(sim.real.volume * (sim.real.velocity[:, 1] - exact) ** 2) / area * L)
    return float(err), sim


def velocity_step(n: int = 401, end: float = 0.5, cfl: float = 0.5) -> dict:
    """A velocity step V at the left end of a bar of length L (right end free).

    Returns the simulation and the measured front: ``plateau_error`` (largest
    relative deviation of sigma from -rho c V over the half of the loaded zone
    next to the end), ``momentum_front`` (x_f = integral(v dx)/V, the sharp step
    with the same momentum) and ``half_front`` (where v falls through V/2, by
    linear interpolation), both in spacings from c t, and ``overshoot``
    ((max v - V)/V)."""
    c = np.sqrt(E / RHO)
    case = tsph.Case(
        geometry={"kind": "bar", "length": L, "n": n},
        material={"model": "linear_elastic", "density": RHO, "E": E, "nu": 0.0},
        time={"end": end, "cfl": cfl},
        boundary=[{"side": "left", "velocity": {"x": V0}}],
    )
    sim = tsph.Simulation(case)
    sim.advance()
    x, v, s = sim.real.x[:, 0], sim.real.velocity[:, 0], sim.real.stress[:, 0]
    front, d = c * sim.time, sim.scene.spacing
    plateau = x <= 0.5 * front
    k = np.flatnonzero(v > 0.5 * V0).max()
    half = x[k] + (v[k] - 0.5 * V0) / (v[k] - v[k + 1]) * (x[k + 1] - x[k])
    return {
        "sim": sim,
        "plateau_error": float(np.abs(s[plateau] / (-RHO * c * V0) - 1).max()),
        "momentum_front": float((np.sum(sim.real.volume * v) / V0 - front) / d),
        "half_front": float((half - front) / d),
        "overshoot": float((v.max() - V0) / V0),
    }


class Report:
    """A benchmark's text result: ``say(line)`` prints each line at once (a
    long run shows its progress) and keeps it; ``write(path)`` saves them."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def __call__(self, line: str = "") -> None:
        print(line, flush=True)
        self.lines.append(line)

    def write(self, path) -> None:
        Path(path).write_text("\n".join(self.lines) + "\n")
