"""[stress] Reliability: every bad input refused with exit 2 naming the field,
no hang, and results that survive failed, killed, concurrent and
disk-full runs (issue 12, acceptance 1, 4 and 5)."""
import hashlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import recorder
from tsph_core.cli import main

from long_run import Run

ROOT = Path(__file__).parents[1]
ELASTIC = (ROOT / "examples" / "soil_elastic.toml").read_text()
CAM = (ROOT / "examples" / "soil_half.toml").read_text()
BAR = (ROOT / "examples" / "bar_pulse.toml").read_text()


def edit(text, *pairs):
    for old, new in zip(pairs[::2], pairs[1::2]):
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


#: name: (case text, what the message must say); each was a traceback, an
#: accepted invalid input, a blow-up or a hang before issue 12
REFUSED = {
    "density = inf": (edit(ELASTIC, "density = 2000.0", "density = inf"),
                      "material.density: Input should be a finite number"),
    "E = inf": (edit(ELASTIC, "E = 8.0e7", "E = inf"), "material.E: Input should be a finite number"),
    "E = nan": (edit(ELASTIC, "E = 8.0e7", "E = nan"), "material.E: Input should be a finite number"),
    "E = true": (edit(ELASTIC, "E = 8.0e7", "E = true"), "material.E: Input should be a valid number"),
    "E = 1e308": (edit(ELASTIC, "E = 8.0e7", "E = 1e308"), "material.E: Input should be less than"),
    "density = 1e-300": (edit(ELASTIC, "density = 2000.0", "density = 1e-300"),
                         "above time.max_steps"),
    "time.end = inf": (edit(ELASTIC, "end = 0.2 ", "end = inf "), "time.end: Input should be a finite number"),
    "time.end = 1e30": (edit(ELASTIC, "end = 0.2 ", "end = 1e30 "), "= 1.12e+34 steps, above time.max_steps"),
    "time.dt = 1e-30": (edit(ELASTIC, "end = 0.2 ", "dt = 1e-30\nend = 0.2 "), "= 2e+29 steps, above time.max_steps"),
    "time.dt = inf": (edit(ELASTIC, "end = 0.2 ", "dt = inf\nend = 0.2 "), "time.dt: Input should be a finite number"),
    # c = 209.7 m/s, spacing 0.025 m: Courant numbers 1.5 and 3
    "time.dt at Courant 1.5": (edit(ELASTIC, "end = 0.2 ", "dt = 1.788e-4\nend = 0.2 "),
                               "time.dt = 0.0001788 s is above the stable limit 0.0001073 s"),
    "time.dt at Courant 3 (Cam-Clay)": (edit(CAM, "end = 0.1", "end = 0.1\ndt = 3.577e-4"),
                                        "its Courant number c dt / spacing is 3 > 0.9"),
    "width = 1e-300": (edit(ELASTIC, "width = 0.5", "width = 1e-300", "height = 1.0", "height = 2e-300"),
                       "geometry.rectangle.width: Input should be greater than or equal to 0.000001"),
    "nx = ny = 100000": (edit(ELASTIC, "width = 0.5", "width = 1.0", "nx = 21", "nx = 100000",
                              "ny = 41", "ny = 100000"),
                         "= 10,000,000,000 real particles would need about 60 TB of memory"),
    "nx = true": (edit(ELASTIC, "nx = 21", "nx = true"), "geometry.rectangle.nx: Input should be a valid integer"),
    "model = os:path": (edit(ELASTIC, 'model = "linear_elastic"', 'model = "os:path"'),
                        "material.model: model os:path, from module os: is not a class but module"),
    "model = math:pi": (edit(ELASTIC, 'model = "linear_elastic"', 'model = "math:pi"'),
                        "material.model: model math:pi, from module math: is not a class but float"),
    "model = json:loads": (edit(ELASTIC, 'model = "linear_elastic"', 'model = "json:loads"'),
                           "material.model: model json:loads, from module json: is not a class but function"),
    "gamma = inf": (edit(CAM, "gamma = 20.0", "gamma = inf"), "material.gamma: Input should be a finite number"),
    "pc0 = inf": (edit(CAM, "pc0 = 6.0e5", "pc0 = inf"), "material.pc0: Input should be a finite number"),
    "e0 = inf": (edit(CAM, "e0 = 1.0 ", "e0 = inf "), "material.e0: Input should be a finite number"),
    "pulse duration = inf": (edit(BAR, "duration = 0.001", "duration = inf"),
                             'boundary[0] (side "left").velocity.x.pulse.duration: Input should be a finite number'),
    "table t = [0, inf]": (edit(BAR, '{ kind = "pulse", value = 1.0, duration = 0.001 }',
                                '{ kind = "table", t = [0.0, inf], values = [0.0, 1.0] }'),
                           'boundary[0] (side "left").velocity.x.table.t.1: Input should be a finite number'),
    "table values NaN": (edit(BAR, '{ kind = "pulse", value = 1.0, duration = 0.001 }',
                              '{ kind = "table", t = [0.0, 1.0], values = [0.0, nan] }'),
                         'boundary[0] (side "left").velocity.x.table.values.1: Input should be a finite number'),
    "NaN velocity": (edit(CAM, "value = -1.0", "value = nan"),
                     'boundary[2] (side "top").velocity.y.ramp.value: Input should be a finite number'),
    "NaN constant velocity": (edit(BAR, "velocity = { x = 0.0 }", "velocity = { x = nan }"),
                              'boundary[1] (side "right").velocity.x: Input should be a finite number'),
    "NaN traction": (edit(CAM, "traction = { y = 0.0 }", "traction = { y = nan }"),
                     'boundary[0] (side "left").traction.y: Input should be a finite number'),
    "NaN ramp time": (edit(CAM, "t0 = 0.05 }", "t0 = nan }"),
                      'boundary[2] (side "top").velocity.y.ramp.t0: Input should be a finite number'),
    "NaN initial stress": (CAM + "\n[initial.stress]\nxx = nan\n",
                           "initial.stress.xx: Input should be a finite number"),
    "inf initial stress": (CAM + "\n[initial.stress]\nyy = -inf\n",
                           "initial.stress.yy: Input should be a finite number"),
    "two boundaries prescribe v_y on top": (
        CAM + '\n[[boundary]]\nside = "top"\nvelocity = { y = -2.0 }\n',
        "boundary[3]: the velocity 'y' of side 'top' conflicts with the velocity 'y' that "
        "boundary[2] prescribes there"),
    "velocity and traction on one component in two entries": (
        CAM + '\n[[boundary]]\nside = "top"\ntraction = { x = 0.0 }\n',
        "boundary[3]: the traction 'x' of side 'top' conflicts with the velocity 'x'"),
    "50,000 nested arrays": (ELASTIC + "\n[extra]\nx = " + "[" * 50000 + "]" * 50000 + "\n",
                             "cannot parse: arrays or tables nested too deeply"),
}


@pytest.mark.parametrize("name", list(REFUSED))
def test_invalid_input_exits_2_naming_the_field(name, tmp_path, capsys):
    text, expected = REFUSED[name]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    t0 = time.perf_counter()
    assert main(["check", str(path)]) == 2
    assert time.perf_counter() - t0 < 30, "refused within its guard, not after a long set-up"
    err = capsys.readouterr().err
    assert err.startswith(f"tsph: error: {path}"), err
    assert expected in err, err
    assert "Traceback" not in err and "Warning" not in err
    assert err.count("\n") == 1, "one paragraph, and no warning printed before it"


def test_symlink_loop_exits_2(tmp_path, capsys):
    loop = tmp_path / "loop.toml"
    loop.symlink_to(tmp_path / "loop.toml")
    assert main(["check", str(loop)]) == 2
    err = capsys.readouterr().err
    assert f"{loop}: cannot read: Too many levels of symbolic links" in err, err


def test_a_dt_at_the_stable_limit_is_accepted_and_force_runs_beyond_it(tmp_path, capsys):
    """The limit is the Courant number 0.9 whether it comes from cfl or dt;
    --force accepts a case beyond it, with one warning."""
    c, d = np.sqrt(8e7 / (2000 * (1 - 0.3**2))), 0.025
    path = tmp_path / "c.toml"
    path.write_text(edit(ELASTIC, "end = 0.2 ", f"dt = {float(0.9 * d / c)!r}\nend = 0.2 "))
    assert main(["check", str(path)]) == 0
    path.write_text(edit(ELASTIC, "cfl = 0.75", "cfl = 1.2"))
    capsys.readouterr()
    assert main(["check", str(path)]) == 2
    assert "time.cfl = 1.2 is above the stable limit 0.9" in capsys.readouterr().err
    assert main(["check", "--force", str(path)]) == 0
    err = capsys.readouterr().err
    assert err.startswith("tsph: warning: time.cfl = 1.2 is above the stable limit 0.9: forced")
    assert err.count("\n") == 1


# -- no hang --------------------------------------------------------------------

SHORT_BAR = edit(BAR, "n = 401", "n = 41", "end = 0.003 ", "end = 0.0005 ")


@pytest.mark.parametrize("value", ["1e-300", "5e-324"])
@pytest.mark.parametrize("key", ["field_interval", "history_interval", "probe_interval"])
def test_tiny_sampling_interval_records_every_step_without_hanging(key, value, tmp_path):
    """An interval of 1e-300 s, far below dt, used to loop forever at step 0
    (and the smallest float, 5e-324, would overflow end / interval)."""
    path = tmp_path / "tiny.toml"
    text = SHORT_BAR.replace("field_interval = 0.0005\n", "")
    path.write_text(text + f"{key} = {value}\n")
    out = tmp_path / "tiny.nc"
    t0 = time.perf_counter()
    assert main(["run", str(path), "-o", str(out), "--quiet"]) == 0
    assert time.perf_counter() - t0 < 30
    sim = tsph.Simulation(tsph.load_case(path))
    group = {"field_interval": "fields", "history_interval": "history",
             "probe_interval": "probes"}[key]
    with tsph.open_result(out) as tree:
        assert tree[group].ds.sizes["time"] == sim.n_steps + 1


# -- output paths ---------------------------------------------------------------

def _bar_case(tmp_path, text=SHORT_BAR, name="bar.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("where, message", [
    ("missing/out.nc", "directory {tmp}/missing does not exist"),
    ("adir", "output {tmp}/adir: is a directory; name a file"),
    ("/dev/full", "output /dev/full: exists and is not a regular file"),
])
def test_unwritable_output_exits_2_with_the_reason(where, message, tmp_path, capsys, monkeypatch):
    """Refused before the scene is built: no header, no progress bar."""
    import tsph_core.simulation

    def never(*args, **kwargs):
        raise AssertionError("the scene was built for an output no run can write")

    monkeypatch.setattr(tsph_core.simulation, "Simulation", never)
    (tmp_path / "adir").mkdir()
    case = _bar_case(tmp_path)
    out = where if where.startswith("/") else str(tmp_path / where)
    assert main(["run", str(case), "-o", out]) == 2
    captured = capsys.readouterr()
    assert message.format(tmp=tmp_path) in captured.err and "Traceback" not in captured.err, captured.err
    assert captured.out == "" and "step" not in captured.err, captured
    assert not list((tmp_path / "adir").iterdir())


def test_output_is_never_the_case_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where the default output goes
    case = _bar_case(tmp_path)
    before = case.read_bytes()
    assert main(["run", str(case), "-o", str(case), "--quiet"]) == 2
    assert "is the case file itself" in capsys.readouterr().err
    named_nc = _bar_case(tmp_path, name="case.nc")  # a TOML case file called case.nc
    assert main(["run", "case.nc", "--quiet"]) == 2
    assert case.read_bytes() == before and named_nc.read_bytes() == before


def _digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture
def good_result(tmp_path):
    """A completed result at tmp/out.nc, and its digest."""
    out = tmp_path / "out.nc"
    assert main(["run", str(_bar_case(tmp_path)), "-o", str(out), "--quiet"]) == 0
    return out, _digest(out)


def test_a_good_result_survives_a_run_that_fails_at_step_1(good_result, tmp_path, capsys):
    out, digest = good_result
    # a compaction kernel that returns NaN as soon as it has compacted, from
    # an initial pressure above its limit (tests/unstable_model.py)
    text = SHORT_BAR.replace('model = "linear_elastic"',
                             'model = "unstable_model:KernelOnly"\nlimit = 5e4')
    text += "\n[initial.stress]\nxx = -3e5\n"
    assert main(["run", str(_bar_case(tmp_path, text, "unstable.toml")), "-o", str(out),
                 "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "numerical blow-up at step 1," in err, err
    assert f"are in {tsph.partial_path(out)}" in err
    assert _digest(out) == digest
    with tsph.open_result(tsph.partial_path(out)) as tree:
        assert tree.attrs["status"] == "failed"
        assert tree["history"].ds.sizes["time"] == 1  # the initial state, nothing more


@pytest.fixture
def tmpfs(tmp_path):
    """A 1 MB tmpfs (needs root and mount; skipped with the reason otherwise)."""
    where = tmp_path / "small"
    where.mkdir()
    if os.geteuid() != 0:
        pytest.skip("a full disk is simulated with a tmpfs, which needs root to mount")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(where)],
                          capture_output=True, text=True)
    if proc.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    yield where
    # lazily: after a failed write on a full disk, HDF5 may keep the file open
    subprocess.run(["umount", "--lazy", str(where)], check=True)


def test_a_full_disk_stops_the_run_keeping_complete_records_and_the_good_result(tmpfs, tmp_path):
    out = tmpfs / "out.nc"
    case = tsph.load_case(_bar_case(tmp_path))
    tsph.Simulation(case).run(out).close()
    digest = _digest(out)
    # a run that records every step, and a disk that fills up after step 10
    case = tsph.load_case(_bar_case(tmp_path, SHORT_BAR.replace(
        "field_interval = 0.0005", "field_interval = 1e-9").replace(
        "end = 0.0005 ", "end = 0.003 "), "every.toml"))  # 48 steps

    def fill(sim):
        if sim.step_count == 10:
            with open(tmpfs / "filler", "wb") as f:
                try:
                    f.write(b"\0" * (2 << 20))
                except OSError:
                    pass

    with pytest.raises(tsph.OutputError, match="no space left on the device"):
        tsph.Simulation(case).run(out, callback=fill)
    assert _digest(out) == digest
    (tmpfs / "filler").unlink()
    # what reached the disk is readable, and complete records only
    with tsph.open_result(tsph.partial_path(out)) as tree:
        ds = tree["fields"].ds
        assert ds.sizes["time"] >= 11  # the 11 records written before the disk filled
        assert np.isfinite(ds["velocity_x"].values).all()
        assert np.all(np.diff(ds["time"].values) > 0)


def test_a_result_larger_than_the_free_space_is_refused_before_it_starts(tmpfs, tmp_path,
                                                                         capsys):
    case = _bar_case(tmp_path, SHORT_BAR.replace("n = 41", "n = 2001").replace(
        "field_interval = 0.0005", "field_interval = 1e-9"))
    assert main(["run", str(case), "-o", str(tmpfs / "big.nc"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert re.search(r"the result would take about [0-9.]+ GB and .* has [0-9.e-]+ GB free", err), err
    assert not list(tmpfs.iterdir())


def test_a_read_only_directory_exits_2(tmpfs, tmp_path, capsys):
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    try:
        assert main(["run", str(_bar_case(tmp_path)), "-o", str(tmpfs / "out.nc"),
                     "--quiet"]) == 2
        assert f"directory {tmpfs} is not writable" in capsys.readouterr().err
    finally:
        subprocess.run(["mount", "-o", "remount,rw", str(tmpfs)], check=True)


def test_a_second_run_on_a_locked_output_is_refused(good_result, tmp_path, capsys):
    out, digest = good_result
    with recorder.claim(out):  # what a run in progress holds
        assert main(["run", str(_bar_case(tmp_path)), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"output {out}: another run (pid {os.getpid()}) is writing it" in err, err
    assert _digest(out) == digest
    assert main(["run", str(_bar_case(tmp_path)), "-o", str(out), "--quiet"]) == 0


# -- HDF5's file locks -------------------------------------------------------------

#: in a fresh process: import in the order given, then append to the file at
#: argv[1], which the test holds a reader's lock on
APPEND = """
import sys, types
{imports}
from tsph_core import recorder
recorder.APPEND_ATTEMPTS = 2
try:
    with recorder.Recorder._append(types.SimpleNamespace(path=sys.argv[1])):
        print("appended")
except tsph_core.OutputError as exc:
    print(exc)
"""


@pytest.mark.parametrize("imports, locking, says", [
    ("import tsph_core\nimport netCDF4", None, "appended"),
    ("import netCDF4\nimport tsph_core", None, "HDF5 was loaded (netCDF4, h5py or tables "
                                                "imported) before tsph_core"),
    ("import tsph_core\nimport netCDF4", "TRUE", "this process's HDF5 file locking is on "
                                                  "(HDF5_USE_FILE_LOCKING=TRUE)"),
])
def test_a_reader_s_lock_never_stops_a_run_that_imported_tsph_first(imports, locking, says,
                                                                     tmp_path):
    """HDF5 reads HDF5_USE_FILE_LOCKING once, when its library loads, so tsph
    sets it at its first import, unless the environment sets it.  A run that
    imported tsph first appends past a reader's shared lock; one whose
    process loaded HDF5 before (netCDF4 imported first), or whose environment
    asks for locks, locks its writes, and when a reader holds it off, its
    error says why and what to do, instead of HDF5's bare "HDF error"."""
    import fcntl

    import netCDF4

    path = tmp_path / "r.nc"
    with netCDF4.Dataset(path, "w") as nc:
        nc.createDimension("time", None)
    env = {k: v for k, v in os.environ.items() if k != "HDF5_USE_FILE_LOCKING"}
    if locking is not None:
        env["HDF5_USE_FILE_LOCKING"] = locking
    with open(path, "rb") as reader:
        fcntl.flock(reader.fileno(), fcntl.LOCK_SH)  # what a locking reader holds
        done = subprocess.run([sys.executable, "-c", APPEND.format(imports=imports), str(path)],
                              capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 0, done.stderr
    assert says in done.stdout, done.stdout + done.stderr
    if says != "appended":
        assert f"cannot write {path}: a reader holds it open" in done.stdout


# -- signals and kills: a real process ------------------------------------------

LONG = edit(ELASTIC, "end = 0.2 ", "end = 50.0 ", "field_interval = 0.02", "field_interval = 0.002")


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_closes_the_file_as_interrupted_with_every_row(signum, code, good_result,
                                                                tmp_path, capsys):
    """A long run under way on a good result's path: a second run on that
    path is refused; the signal stops the first with status "interrupted",
    every history row up to its last step flushed, and the good result
    untouched (as after a SIGKILL)."""
    out, digest = good_result
    case = _bar_case(tmp_path, LONG, "long.toml")
    run = Run(case, out, tmp_path)
    partial = run.partial
    try:
        run.wait_for(2)
        assert main(["run", str(case), "-o", str(out), "--quiet"]) == 2
        assert "another run (pid" in capsys.readouterr().err
        run.proc.send_signal(signum)
        err = run.finish()
    finally:
        run.close()
    assert run.proc.returncode == code, err
    m = re.search(rf"interrupted by {signal.Signals(signum).name} at step (\d+)", err)
    assert m and "Traceback" not in err, err
    with tsph.open_result(partial) as tree:
        assert tree.attrs["status"] == "interrupted"
        assert tree["history"].ds.sizes["time"] == int(m.group(1)) + 1
    assert _digest(out) == digest
    assert not (tmp_path / ".out.nc.lock").exists()


def test_a_killed_run_leaves_the_good_result_and_no_lock_held(good_result, tmp_path):
    out, digest = good_result
    case = _bar_case(tmp_path, LONG, "long.toml")
    run = Run(case, out, tmp_path)
    try:
        run.wait_for(1)
    finally:
        run.close()  # a SIGKILL
    assert _digest(out) == digest
    # the kill released the lock: the next run takes it
    assert main(["run", str(_bar_case(tmp_path)), "-o", str(out), "--quiet"]) == 0


def test_a_change_of_the_linked_source_drops_the_compiled_cache(tmp_path):
    """numba validates a cached function against its own file only; the
    fused step links in pointwise.py's code, so a new digest of that file
    must remove fused.py's cache files (and only those), and the same
    digest must keep them."""
    from tsph_core import fused

    cached = [tmp_path / "fused.source_in_step-420.py311.nbi",
              tmp_path / "fused.source_in_step-420.py311.1.nbc"]
    other = tmp_path / "pointwise.relax_one-300.py311.nbi"
    for f in cached + [other]:
        f.write_bytes(b"x")
    assert fused._drop_stale_cache(tmp_path, "a")  # no stamp yet: dropped
    assert not any(f.exists() for f in cached) and other.exists()
    for f in cached:
        f.write_bytes(b"x")
    assert not fused._drop_stale_cache(tmp_path, "a")  # the same code: kept
    assert all(f.exists() for f in cached)
    assert fused._drop_stale_cache(tmp_path, "b")  # pointwise.py changed
    assert not any(f.exists() for f in cached) and other.exists()
    # the running process keeps its digest where numba caches fused.py
    assert (fused._cache_dir() / "fused.linked-sources").read_text() == fused._linked_digest()


def test_no_place_to_cache_compiled_code_is_not_an_import_error(monkeypatch):
    """Where numba finds no cache locator (a read-only install without a
    user cache directory), the stale-cache check stands aside instead of
    breaking the import of the compiled backend."""
    import numba.core.caching

    from tsph_core import fused

    def no_locator(py_func):
        raise RuntimeError("cannot cache function: no locator available for file")

    monkeypatch.setattr(numba.core.caching, "FunctionCache", no_locator)
    assert fused._cache_dir() is None


def test_a_cache_that_cannot_be_refreshed_warns_and_is_left(tmp_path):
    """Where the cache directory cannot be written (here a path under a
    regular file), the stale-cache check says so with a warning naming the
    directory and what to do, and reports that nothing was dropped."""
    from tsph_core import fused

    blocker = tmp_path / "a file"
    blocker.write_text("")
    with pytest.warns(RuntimeWarning, match="NUMBA_CACHE_DIR") as caught:
        assert not fused._drop_stale_cache(blocker / "cache", "a")
    assert str(blocker / "cache") in str(caught[0].message)
