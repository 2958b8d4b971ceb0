import sys
from pathlib import Path

import numpy as np
import pytest

# scene set-ups are shared with benchmarks/ (one definition, two users)
sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
