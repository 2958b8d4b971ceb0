"""The boundary odd-even pattern injected on the free column of the elastic
soil sample, for the tests of the two hourglass controls
(tests/test_hourglass.py, tests/test_hourglass_strain.py)."""
import numpy as np

import tsph_core as tsph

NX, NY = 11, 21


def free_column_pattern(option: str, kappa: float, steps: int = 1500):
    """Inject v_x = 0.01 (-1)^j m/s on the free column of the elastic soil
    sample at 11 x 21, its top held still (no load), with ``[numerics]
    option = kappa``: the pattern the real -> virtual interpolation cannot
    see (tsph_core/hourglass.py), with no other control (the defaults' "auto"
    hourglass-strain control is set to 0 unless ``option`` is it).  Returns its amplitude in u_x after each
    step, and the kinetic and strain energy at the end over those at the
    start."""
    case = tsph.load_case("examples/soil_elastic.toml", overrides=[
        f"geometry.nx={NX}", f"geometry.ny={NY}", "numerics.hourglass_strain=0",
        f"numerics.{option}={kappa}"])
    (top,) = [b for b in case.boundary if b.side == "top"]
    top.velocity["y"] = 0.0
    sim = tsph.Simulation(case)
    j = np.arange(2, NY - 2)
    col = j * NX + NX - 1
    sim.real.velocity[col, 0] = 0.01 * (-1.0) ** j

    def stored():
        e = sim.energy()
        return e["kinetic"] + e["strain"]

    start = stored()
    amp = []
    for _ in range(steps):
        sim.step(1)
        amp.append(abs(np.mean((-1.0) ** j * sim.displacement[col, 0])))
    return np.array(amp), stored() / start
