"""Acceptance 6 of [core]: the elastic half soil sample stays bounded, no source work."""
from pathlib import Path

import numpy as np
import pytest

import tsph_core as tsph
from tsph_models.linear_elastic import LinearElastic

EXAMPLE = Path(__file__).parents[1] / "examples" / "soil_elastic.toml"


def test_elastic_soil_sample_is_bounded_and_does_no_source_work(monkeypatch):
    calls = []
    monkeypatch.setattr(LinearElastic, "source", staticmethod(lambda *a: calls.append(a)))
    case = tsph.load_case(EXAMPLE)
    assert case.time.end == 0.2
    sim = tsph.Simulation(case)
    assert sim.integrator.model is None
    vmax = []
    sim.advance(callback=lambda s: vmax.append(np.abs(s.real.velocity).max()))
    assert sim.time == pytest.approx(0.2, abs=1e-12)
    assert len(vmax) == sim.n_steps
    assert max(vmax) <= 2.0
    assert calls == []
    # the top moved with the imposed velocity, and did work on the sample
    top = sim.scene.sides["top"]
    np.testing.assert_allclose(sim.real.velocity[top, 1], -1.0)
    assert sim.energy()["external_work"] > 0


@pytest.mark.parametrize("coupling", ["split", "taylor"])
def test_a_model_with_a_source_is_called(coupling):
    """Control: the same machinery does call a declared source."""
    calls = []

    class Counting(LinearElastic):
        has_source = True

        @staticmethod
        def source(parameters, stress, state):
            calls.append(stress.shape)
            return np.zeros_like(stress), np.zeros_like(state)

    case = tsph.load_case(EXAMPLE)
    case.numerics.backend = "reference"  # the NumPy path's call pattern
    case.numerics.source_coupling = coupling
    sim = tsph.Simulation(case)
    sim.integrator.model = Counting
    sim.step(3)
    if coupling == "taylor":
        # twice per step, at the virtual particles: t^n (step 1) and t^{n+1/2} (step 2)
        assert calls == [(800, 3)] * 6
    else:
        # two relaxations of the real particles per step, each one stiffness
        # estimate (zero source: no Jacobian) and one midpoint substep: its
        # two stages and the rate at its end, which checks after the fact that
        # the substep stayed inside the explicit stability interval (4 calls)
        assert sum(rows for rows, _ in calls) == 3 * 2 * 4 * 861
        assert all(cols == 3 for _, cols in calls)
