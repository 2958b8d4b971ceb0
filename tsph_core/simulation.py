"""The API object: a case turned into particles, a model and an integrator."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import energy, scene as scene_mod
from .boundary import compile_boundary
from .case import Case, build_load
from .integrator import Numerics, TaylorIntegrator
from .model import elastic_matrix, wave_speed


@dataclass
class RealParticles:
    """State on the real particles. ``velocity``, ``stress`` and ``state`` are writable."""

    x: np.ndarray          # (n, dim) reference positions [m]
    volume: np.ndarray     # (n,) quadrature weights [m or m^2]
    velocity: np.ndarray   # (n, dim) [m/s]
    stress: np.ndarray     # (n, 1) xx in 1D; (n, 3) xx, yy, xy in 2D [Pa]
    state: np.ndarray      # (n, nstate) model state variables

    @property
    def n(self) -> int:
        return self.x.shape[0]


class Simulation:
    """A TSPH run: ``sim.step(k)``, ``sim.time``, ``sim.dt``, ``sim.energy()``."""

    def __init__(self, case: Case):
        self.case = case
        g, num = case.geometry, case.numerics
        if g.kind == "bar":
            self.scene = scene_mod.bar(g.length, g.n, num.h_factor)
        else:
            self.scene = scene_mod.rectangle(g.width, g.height, g.nx, g.ny, num.h_factor)
        dim = self.scene.dim
        self.model = case.model
        self.parameters = p = case.parameters
        self.density = p.density
        self.elastic = elastic_matrix(p.E, p.nu, dim)
        self.compliance = np.linalg.inv(self.elastic)
        specs: dict = {}
        for b in case.boundary:
            side = specs.setdefault(b.side, {"velocity": {}, "traction": {}})
            for kind in ("velocity", "traction"):
                for comp, load in getattr(b, kind).items():
                    side[kind][comp] = build_load(load)
        self.boundary = compile_boundary(self.scene, specs)
        source = None
        if self.model.has_source:
            model, params = self.model, p

            def source(stress, state):
                return model.source(params, stress, state)

        self.integrator = TaylorIntegrator(
            self.scene, self.elastic, self.density, self.boundary, source,
            Numerics(num.filter_strength, num.boundary_closure),
        )
        n = self.scene.real.n
        nstress = 1 if dim == 1 else 3
        state0 = [sv.initial_value(p) for sv in self.model.state]
        self.real = RealParticles(
            x=self.scene.real.x,
            volume=self.scene.real.volume,
            velocity=np.zeros((n, dim)),
            stress=np.zeros((n, nstress)),
            state=np.tile(np.array(state0, dtype=float), (n, 1)).reshape(n, len(state0)),
        )
        self.wave_speed = wave_speed(p.E, p.nu, p.density, dim)
        t = case.time
        dt = t.dt if t.dt is not None else t.cfl * self.scene.spacing / self.wave_speed
        #: number of steps to reach time.end exactly with a uniform dt <= the requested one
        self.n_steps = max(1, math.ceil(t.end / dt - 1e-9))
        self.dt = t.end / self.n_steps
        self.time = 0.0
        self.step_count = 0
        self.external_work = 0.0
        self.boundary.impose(0.0, self.real.velocity, self.real.stress)
        self._power = self.boundary.external_power(self.real.velocity, self.real.stress)

    def step(self, k: int = 1) -> None:
        """Advance ``k`` steps of size ``dt``."""
        r = self.real
        for _ in range(k):
            self.integrator.step(self.time, self.dt, r.velocity, r.stress, r.state)
            self.step_count += 1
            self.time = self.step_count * self.dt
            power = self.boundary.external_power(r.velocity, r.stress)
            # external work: trapezoidal rule in time of the boundary power
            self.external_work += 0.5 * self.dt * (self._power + power)
            self._power = power

    def energy(self) -> dict[str, float]:
        """Kinetic and strain energy and external work so far, in J (1D: J/m^2; 2D: J/m)."""
        r = self.real
        return {
            "kinetic": energy.kinetic(r.volume, self.density, r.velocity),
            "strain": energy.strain(r.volume, self.compliance, r.stress),
            "external_work": self.external_work,
        }

    def run(self, every: int = 0, callback=None) -> list[dict]:
        """Step to ``time.end``; returns the energy history sampled every ``every`` steps."""
        history = [{"time": self.time, **self.energy()}]
        while self.step_count < self.n_steps:
            self.step(1)
            if callback is not None:
                callback(self)
            if (every and self.step_count % every == 0) or self.step_count == self.n_steps:
                history.append({"time": self.time, **self.energy()})
        return history
