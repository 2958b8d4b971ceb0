"""Parameter sweeps on Dask (tsph_core.sweeps, tsph sweep): a LocalCluster
and an existing scheduler, statuses and failure messages, resuming, and the
combined results equal to the cases run one by one, bit for bit."""
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import distributed  # the tsph[dask] extra, installed by the README's test command

from tsph_core import Simulation, load_case, open_sweep  # noqa: E402
from tsph_core.cli import main  # noqa: E402
from tsph_core.sweeps import SweepError, case_hash, is_complete, load_sweep, sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: one worker runs this file, so that its module fixtures are computed once
#: (pyproject.toml's --dist loadgroup)
pytestmark = pytest.mark.xdist_group("sweeps")

#: a von Mises bar hit by a velocity pulse: 101 particles, 120 steps
BAR = """
[geometry]
kind = "bar"
length = 1.0
n = 101

[material]
model = "perzyna_von_mises"
density = 2000.0
E = 8.0e7
nu = 0.3
sigma_y0 = 1.0e5
sigma_y_min = 1.0e5
H = 0.0
gamma = 20.0

[time]
end = 0.003

[[boundary]]
side = "left"
velocity = { x = { kind = "pulse", value = 1.0, duration = 0.001 } }

[[boundary]]
side = "right"
velocity = { x = 0.0 }

[output]
fields = ["velocity", "stress", "ebar_vp"]
field_interval = 0.001
probes = [{ name = "middle", at = [0.5] }]
"""

#: three fluidities on a grid, and one explicit case at Courant number 2
#: (forced), which blows up (at 5.6 ms with the taylor coupling, hence its
#: longer end): it must fail alone.  (The bar has no traction side, so the
#: closed step-1 predictor is the seed's there.)
SWEEP = """
base = "bar.toml"
force = true
collect = ["history", "probes", "fields"]

[grid]
"material.gamma" = [2.0, 20.0, 200.0]

[[case]]
"time.cfl" = 2.0
"time.end" = 0.01
"""


def write(folder: Path, sweep_text=SWEEP) -> Path:
    (folder / "bar.toml").write_text(BAR)
    (folder / "sweep.toml").write_text(sweep_text)
    return folder / "sweep.toml"


def _compile_here(case_file, *overrides):
    """Run the case for two steps in this process first.  On an empty
    compile cache this process then compiles its kernels once and saves
    them, and the sweep's two worker processes load them instead of both
    compiling the same kernels at the same time on two cores (test time
    only: the sweep itself is what the tests check)."""
    Simulation(load_case(case_file, overrides=overrides)).step(2)


@pytest.fixture(scope="module")
def client():
    """A LocalCluster of two worker processes, shared by the tests below."""
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=40)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The sweep run once through ``tsph sweep --workers 2`` (its own
    LocalCluster), in a folder of its own."""
    folder = tmp_path_factory.mktemp("sweep")
    path = write(folder)
    _compile_here(folder / "bar.toml")
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        code = main(["sweep", str(path), "--workers", "2", "--quiet"])
    finally:
        os.chdir(cwd)
    return folder, path, code


def test_a_local_sweep_records_every_case_and_the_failure(swept):
    folder, path, code = swept
    assert code == 3  # one case failed; the combined file is written all the same
    tree = open_sweep(folder / "sweep.nc")
    root = tree.ds
    assert root.sizes["case"] == 4
    assert list(root["case"].values) == [0, 1, 2, 3]
    gamma, cfl = root["material.gamma"].values, root["time.cfl"].values
    assert np.array_equal(gamma[:3], [2.0, 20.0, 200.0]) and np.isnan(gamma[3])
    assert np.isnan(cfl[:3]).all() and cfl[3] == 2.0
    assert list(root["status"].values) == ["ok", "ok", "ok", "failed"]
    message = str(root["message"].values[3])
    assert message.startswith("numerical blow-up at step ") and "real particle" in message
    assert all(str(m) == "" for m in root["message"].values[:3])
    # the completed cases' energy balances, which a sweep keeps per case
    balance = root["balance"].values
    assert (np.abs(balance[:3] - 1) < 0.05).all() and np.isnan(balance[3])
    assert all(str(w) == "" for w in root["warning"].values)
    # the failed case's records up to the failure are in its partial file
    assert str(root["file"].values[3]).endswith(".partial.nc")
    assert (folder / str(root["file"].values[3])).is_file()
    # the groups carry the swept keys; the failed case's rows are NaN
    for group in ("history", "probes", "fields"):
        ds = tree[group].ds
        assert "material.gamma" in ds.coords and ds.sizes["case"] == 4
    ke = tree["history"].ds["kinetic_energy"].values
    assert np.isfinite(ke[:3, :121]).all() and np.isnan(ke[3]).all()
    # the fluidity matters: the cases differ
    sig = tree["fields"].ds["stress_xx"].values
    assert not np.array_equal(sig[0], sig[2])


def test_a_rerun_skips_the_completed_cases(swept, client):
    folder, path, _ = swept
    files = sorted((folder / "sweep_cases").glob("*.nc"))
    stamps = {f: f.stat().st_mtime_ns for f in files}
    first = open_sweep(folder / "sweep.nc")
    ran = first.ds["balance"].values.copy()  # of the live runs
    first.close()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with pytest.warns(UserWarning, match="force = true"):  # the sweep file forces
            tree = sweep(path, client=client, progress=False)
    finally:
        os.chdir(cwd)
    root = tree.ds
    assert list(root["status"].values) == ["skipped", "skipped", "skipped", "failed"]
    assert np.isnan(root["wall_s"].values[:3]).all() and root["wall_s"].values[3] > 0
    for f in files:
        if not f.name.endswith(".partial.nc"):
            assert f.stat().st_mtime_ns == stamps[f], f"{f.name} was rewritten"
    # skipped cases still bring their outputs, and their balances, from the files
    assert np.isfinite(tree["history"].ds["kinetic_energy"].values[:3, :121]).all()
    np.testing.assert_allclose(root["balance"].values[:3], ran[:3], rtol=1e-12)


def test_the_combined_results_equal_the_cases_run_one_by_one(swept, tmp_path):
    folder, path, _ = swept
    tree = open_sweep(folder / "sweep.nc")
    for k, gamma in enumerate([2.0, 20.0, 200.0]):
        case = load_case(folder / "bar.toml", overrides=[f"material.gamma={gamma}"])
        alone = Simulation(case).run(tmp_path / f"alone_{k}.nc")
        for group in ("history", "probes"):
            mine = alone[group].ds
            theirs = tree[group].ds.isel(case=k)
            n = mine.sizes["time"]
            assert np.array_equal(theirs["time"].values[:n], mine["time"].values)
            assert np.isnan(theirs["time"].values[n:]).all()
            for name in mine.data_vars:
                assert np.array_equal(theirs[name].values[:n], mine[name].values), \
                    (group, name, k)
        last = alone["fields"].ds.isel(time=-1)
        fields = tree["fields"].ds.isel(case=k)
        assert float(fields["time"]) == float(last["time"])
        for name in last.data_vars:
            assert np.array_equal(fields[name].values, last[name].values), (name, k)
        assert np.array_equal(tree["fields"].ds["x"].values, last["x"].values)
        alone.close()


def test_an_existing_scheduler_and_two_workers(client, tmp_path):
    """The sweep connects to a running scheduler through --scheduler ADDRESS
    (here the module's LocalCluster, whose two worker processes it did not
    start), its cases run on that cluster's workers, and it leaves them
    running."""
    address = client.scheduler.address
    before = set(client.scheduler_info(n_workers=-1)["workers"])
    assert len(before) == 2
    path = write(tmp_path, SWEEP.replace('"material.gamma" = [2.0, 20.0, 200.0]',
                                         '"material.gamma" = [2.0, 200.0]'))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        code = main(["sweep", str(path), "--scheduler", address, "--quiet"])
    finally:
        os.chdir(cwd)
    assert code == 3
    root = open_sweep(tmp_path / "sweep.nc").ds
    assert list(root["status"].values) == ["ok", "ok", "failed"]
    # the cases ran on that cluster's workers, which are still there
    with distributed.Client(address, timeout="20s") as c:
        workers = set(c.scheduler_info(n_workers=-1)["workers"])
    assert workers == before
    assert set(root["worker"].values.tolist()) <= workers


def test_the_example_sweep_runs_and_plots(client, tmp_path):
    """examples/sweep_fluidity.toml, on a coarser lattice and a shorter time
    (--set), and its band plot."""
    _compile_here(ROOT / "examples" / "soil_half.toml", "geometry.nx=11", "geometry.ny=21")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        tree = sweep(ROOT / "examples" / "sweep_fluidity.toml", client=client, progress=False,
                     overrides=["geometry.nx=11", "geometry.ny=21", "time.end=0.03",
                                "output.field_interval=0.015"])
        assert list(tree.ds["status"].values) == ["ok"] * 6
        bands = tree["bands"].ds
        assert set(np.unique(bands["material.gamma"].values)) == {2.0, 20.0, 200.0}
        assert bands["band_inclination_deg"].dims == ("case", "band")
        assert (bands["band_count"].values > 0).any()  # the bands have started at 0.03 s
        assert main(["plot", "sweep_fluidity.nc", "--bands", "-o", "bands.png"]) == 0
        assert (tmp_path / "bands.png").stat().st_size > 10_000
    finally:
        os.chdir(cwd)


# -- the sweep file, without a cluster ----------------------------------------------


def test_the_grid_is_the_product_then_the_explicit_cases(tmp_path):
    path = write(tmp_path, 'base = "bar.toml"\n[grid]\n"material.gamma" = [2.0, 20.0]\n'
                           '"time.cfl" = [0.3, 0.5, 0.8]\n[[case]]\n"material.gamma" = 7.0\n')
    plan = load_sweep(path)
    settings = [p.settings for p in plan.points]
    assert settings[:3] == [{"material.gamma": 2.0, "time.cfl": c} for c in (0.3, 0.5, 0.8)]
    assert settings[3]["material.gamma"] == 20.0 and settings[-1] == {"material.gamma": 7.0}
    assert len({p.hash for p in plan.points}) == 7
    # beside the combined file, which goes to the working directory (as tsph run's)
    assert plan.file == Path("sweep.nc")
    assert all(p.path.parent == Path("sweep_cases").resolve() for p in plan.points)


@pytest.mark.parametrize("text, expected", [
    ('base = "bar.toml"\n[grid]\n"material.gama" = [2.0]\n',
     "case 0 (material.gama = 2.0): material.gama: unknown key 'gama'"),
    ('base = "bar.toml"\n[grid]\n"material.gamma" = [2.0, -1.0]\n',
     "case 1 (material.gamma = -1.0): invalid case: "),
    ('base = "missing.toml"\n[grid]\n"material.gamma" = [2.0]\n', "base: no case file"),
    ('base = "bar.toml"\n', "nothing to sweep"),
    ('base = "bar.toml"\n[grid]\n"material.gamma" = []\n', "'material.gamma' has no values"),
    ('base = "bar.toml"\ncollect = ["bands"]\n[grid]\n"material.gamma" = [2.0]\n',
     'collect "bands" needs a 2D case'),
    ('base = "bar.toml"\ncolect = []\n[grid]\n"material.gamma" = [2.0]\n',
     "colect: Extra inputs are not permitted"),
])
def test_an_invalid_sweep_names_the_case_and_the_key(tmp_path, text, expected):
    path = write(tmp_path, text)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    assert expected in str(err.value)


def test_an_invalid_sweep_exits_2_before_anything_runs(tmp_path, capsys):
    path = write(tmp_path, 'base = "bar.toml"\n[grid]\n"material.gamma" = [2.0, -1.0]\n')
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert "case 1 (material.gamma = -1.0)" in err and "Traceback" not in err
    assert not (tmp_path / "sweep_cases").exists()


@pytest.mark.parametrize("combined, message", [
    ("missing/sweep.nc", "directory {tmp}/missing does not exist"),
    ("adir", "output {tmp}/adir: is a directory; name a file"),
])
def test_an_unwritable_combined_file_exits_2_before_any_case_runs(tmp_path, capsys, combined,
                                                                  message):
    """The combined file's directory need not be the cases' (output.directory
    elsewhere): it is checked before the cluster starts, not after every case
    has run."""
    (tmp_path / "adir").mkdir()
    cases = tmp_path / "cases"
    path = write(tmp_path, f'base = "bar.toml"\n[grid]\n"material.gamma" = [2.0]\n'
                           f'[output]\nfile = "{tmp_path / combined}"\ndirectory = "{cases}"\n')
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert message.format(tmp=tmp_path) in err and "Traceback" not in err, err
    assert not list(cases.glob("*.nc")) and not list((tmp_path / "adir").iterdir())


def test_the_case_hash_ignores_the_file_name_and_matches_the_result(tmp_path):
    (tmp_path / "bar.toml").write_text(BAR)
    a = load_case(tmp_path / "bar.toml", overrides=["output.file='a.nc'"])
    b = load_case(tmp_path / "bar.toml", overrides=["output.file='b.nc'"])
    c = load_case(tmp_path / "bar.toml", overrides=["material.gamma=21.0"])
    assert case_hash(a) == case_hash(b) != case_hash(c)
    Simulation(a).run(tmp_path / "a.nc").close()
    assert is_complete(tmp_path / "a.nc", case_hash(b))
    assert not is_complete(tmp_path / "a.nc", case_hash(c))
    assert not is_complete(tmp_path / "none.nc", case_hash(a))


@pytest.mark.parametrize("argv, expected", [
    (["--workers", "0"], "--workers 0: must be at least 1"),
    (["--threads-per-worker", "-1"], "--threads-per-worker -1: must be at least 1"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers sizes the LocalCluster"),
])
def test_bad_cluster_options_exit_2(tmp_path, capsys, argv, expected):
    path = write(tmp_path)
    assert main(["sweep", str(path), *argv]) == 2
    assert expected in capsys.readouterr().err


def test_without_dask_a_sweep_says_what_to_install(tmp_path, monkeypatch, capsys):
    path = write(tmp_path)
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert "pip install 'tsph[dask]'" in err and "Traceback" not in err


def test_a_case_whose_energy_balance_is_off_is_ok_with_a_warning(tmp_path):
    """The coarse soil sample at a forced Courant number of 2 ends with finite
    fields (the source caps the growing step) and a balance far from 1
    (tests/test_ux.py): its case is "ok" and carries the warning that
    ``tsph run`` prints, with the balance; at the default Courant number
    it carries none."""
    import tomllib

    from tsph_core.sweeps import file_balance, run_case

    data = tomllib.loads((ROOT / "examples" / "soil_half.toml").read_text())
    data["geometry"].update(nx=11, ny=21)
    data["time"]["end"] = 0.03
    data["output"] = {"file": str(tmp_path / "forced.nc"), "fields": []}
    forced = run_case({**data, "time": {**data["time"], "cfl": 2.0}})
    assert forced["status"] == "ok" and forced["message"] == ""
    assert abs(forced["balance"] - 1) > 0.05
    assert forced["warning"].startswith("the energy balance") and \
        f"{forced['balance']:.4g}" in forced["warning"]
    # the same balance from the file's history, as for a case a rerun skips
    assert file_balance(tmp_path / "forced.nc") == pytest.approx(forced["balance"], rel=1e-12)
    data["output"]["file"] = str(tmp_path / "default.nc")
    default = run_case(data)
    assert default["status"] == "ok" and abs(default["balance"] - 1) < 0.05
    assert default["warning"] == ""
