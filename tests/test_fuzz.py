"""[stress] Fuzzing the case file (issue 12, acceptance 6).

Hypothesis mutates valid case files: a value replaced by another type, a
non-finite number or an extreme, a key removed, an unknown key added.  Each
mutant goes through ``tsph check``; where check passes, a few steps are
run.  The outcome must be exit 0 or 2 (a one-paragraph message) from check,
and from the steps either nothing or a ``NumericalFailure`` (exit 3): never
a traceback, and never a hang (each example has a 20 s alarm).
"""
import contextlib
import copy
import io
import json
import random
import signal
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import tsph_core as tsph
from tsph_core.cli import main

ROOT = Path(__file__).parents[1]


def _small(name, **geometry):
    data = tomllib.loads((ROOT / "examples" / name).read_text())
    data["geometry"].update(geometry)
    data["output"].pop("probes", None)
    return data


#: valid cases, shrunk so that a few steps cost milliseconds
BASES = [
    _small("bar_viscoplastic.toml", n=21),
    _small("soil_half.toml", width=0.5, height=1.0, nx=5, ny=9),
    _small("soil_elastic.toml", nx=5, ny=9),
]

#: replacements: non-finite, extreme, ill-typed, or None (the key removed)
ODD = [
    float("nan"), float("inf"), -float("inf"), 0, -1, 0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e300,
    -1e300, 2**63, -2**63, 2**31, True, False, "", "x", "1.0", [], [1.0], {}, {"kind": "ramp"},
    None,
]


def _paths(data, prefix=()):
    """Every key path of a nested dict/list (lists by index)."""
    items = data.items() if isinstance(data, dict) else enumerate(data)
    for k, v in items:
        yield prefix + (k,)
        if isinstance(v, (dict, list)):
            yield from _paths(v, prefix + (k,))


@st.composite
def mutants(draw):
    """Up to three mutations of a base: mostly a number replaced by a scaled,
    negated, odd or ill-typed value (so that many mutants still pass check
    and are run), sometimes a section replaced, a key removed or added.
    Choices are uniform, from a drawn seed: Hypothesis's own draws favour the
    first element of a list, which here would be the geometry's kind."""
    rnd = random.Random(draw(st.integers(0, 2**64 - 1)))
    data = json.loads(json.dumps(rnd.choice(BASES)))
    for _ in range(rnd.randint(1, 3)):
        paths = list(_paths(data))
        leaves = [q for q in paths if isinstance(_get(data, q), (int, float, str))]
        path = rnd.choice(leaves if rnd.random() < 0.8 else paths)
        parent = _get(data, path[:-1])
        old = parent[path[-1]]
        action = rnd.choice(["scale", "scale", "odd", "odd", "remove", "add"])
        if action == "scale" and isinstance(old, (int, float)) and not isinstance(old, bool):
            factor = rnd.choice([-1, 0.5, 2, 10, 1e-3, 1e3, 1e-9, 1e9])
            parent[path[-1]] = old * factor if isinstance(old, float) else int(old * factor)
        elif action == "remove":
            del parent[path[-1]]
        elif action == "add" and isinstance(parent, dict):
            parent[rnd.choice(["extra", "E", "nx", "kind", "value", "cfl"])] = copy.deepcopy(rnd.choice(ODD))
        else:
            value = copy.deepcopy(rnd.choice(ODD))  # a fresh list or table each time
            if value is None:
                del parent[path[-1]]
            else:
                parent[path[-1]] = value
    return data


def _get(data, path):
    for k in path:
        data = data[k]
    return data


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang("no answer in 20 s")


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=mutants())
def test_mutated_case_files_never_give_a_traceback_or_hang(data, tmp_path):
    path = tmp_path / "case.json"
    path.write_text(json.dumps(data))  # NaN and Infinity are JSON5-style tokens json reads
    err = io.StringIO()
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(20)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["check", str(path)])
        assert code in (0, 2), err.getvalue()
        if code == 2:
            assert err.getvalue().startswith("tsph: error: ") and err.getvalue().count("\n") == 1
        else:
            sim = tsph.Simulation(tsph.load_case(path))
            try:
                sim.step(min(3, sim.n_steps))
            except tsph.NumericalFailure:
                pass  # exit 3 from the command line, with its message
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert "Traceback" not in err.getvalue()


def test_the_bases_are_valid():
    """The fuzz mutates valid cases: each base passes check as it is."""
    for data in BASES:
        case = tsph.Case.model_validate(data)
        assert tsph.Simulation(case).n_steps >= 3


@pytest.fixture(autouse=True)
def _no_output_in_the_repository(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
