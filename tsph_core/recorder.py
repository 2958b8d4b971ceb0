"""Results as netCDF4, written as the run goes and read as xarray datasets.

Three groups, each with an unlimited ``time`` dimension:

* ``fields``  (time, particle): coordinates ``x`` (and ``y``), the reference
  positions; variables ``velocity_x``, ``stress_xx``, ... and model state
  variables under their declared names;
* ``probes``  (time, probe): the same variables interpolated at points with
  the corrected kernel;
* ``history`` (time): ``kinetic_energy``, ``strain_energy``,
  ``external_work``, ``filter_dissipation``, ``constraint_work`` (the
  numerical channels of :meth:`tsph_core.Simulation.balance`), ``dt``,
  ``spurious_energy`` (:func:`tsph_core.energy.spurious`),
  and for a model with a source
  ``vp_dissipation``, ``active_fraction`` and ``max_<state>``.

The netCDF4 library creates the file, in the layout xarray reads (CF
coordinates), and appends along ``time``, opening and closing the file for each block so
that the file on disk is complete and readable between blocks.  A run that
is killed leaves every block written before the kill.

A run writes to :func:`partial_path` (``NAME.partial.nc`` beside ``NAME.nc``)
and renames it to ``NAME.nc`` only when it completes, so a run that fails, is
interrupted or hits a full disk never replaces a good earlier result; its
own records stay in the partial file, with ``status`` "failed" or
"interrupted".  :func:`claim` holds a lock (``.NAME.nc.lock``) for the
duration, so a second run on the same output is refused.
"""
from __future__ import annotations

import errno
import os
import shutil
import time as _time
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from functools import wraps
from pathlib import Path
from typing import Callable

try:
    import fcntl
except ImportError:  # not POSIX: the lock falls back to an exclusive create
    fcntl = None

import numpy as np

from . import HDF5_LOADED_FIRST
from .errors import OutputBusy, OutputError  # noqa: F401 (re-exported)

#: how often an append is tried, 0.1 s apart, while a locking reader holds the file
APPEND_ATTEMPTS = 50

AXES = ("x", "y")
#: the lattice index coordinates of the fields, along x and y
LATTICE = ("i", "j")


@dataclass(frozen=True)
class Variable:
    name: str
    units: str
    long_name: str
    value: Callable  # sim -> (n,) array on the real particles


def field_variables(sim, requested: list[str]) -> list[Variable]:
    """The recorded particle variables for the ``output.fields`` names."""
    dim = sim.scene.dim
    out = []
    for group in requested:
        if group == "velocity":
            out += [Variable(f"velocity_{a}", "m/s", f"velocity, {a} component",
                             lambda s, c=c: s.real.velocity[:, c]) for c, a in enumerate(AXES[:dim])]
        elif group == "displacement":
            out += [Variable(f"displacement_{a}", "m", f"displacement, {a} component",
                             lambda s, c=c: s.displacement[:, c]) for c, a in enumerate(AXES[:dim])]
        elif group == "stress":
            comps = sim.components
            out += [Variable(f"stress_{k}", "Pa", f"Cauchy stress {k} (tension positive)",
                             lambda s, c=c: s.real.stress[:, c]) for c, k in enumerate(comps)]
        else:
            k = [sv.name for sv in sim.model.state].index(group)
            sv = sim.model.state[k]
            out.append(Variable(sv.name, sv.units, sv.long_name, lambda s, k=k: s.real.state[:, k]))
    return out


def history_variables(sim) -> list[Variable]:
    e_units = "J/m^2" if sim.scene.dim == 1 else "J/m"
    per = "per unit area" if sim.scene.dim == 1 else "per unit thickness"
    out = [
        Variable("kinetic_energy", e_units, f"kinetic energy, {per}",
                 lambda s: s.kinetic_energy()),
        Variable("strain_energy", e_units, f"elastic strain energy, {per}",
                 lambda s: s.strain_energy()),
        Variable("external_work", e_units, f"work done by boundary tractions, {per}",
                 lambda s: s.external_work),
        Variable("filter_dissipation", e_units,
                 f"energy removed by the fourth-order filter, {per}",
                 lambda s: s.filter_dissipation),
        Variable("constraint_work", e_units,
                 f"work of the velocity constraints on the boundary particles, {per}",
                 lambda s: s.constraint_work),
        Variable("dt", "s", "time step", lambda s: s.dt),
        Variable("spurious_energy", e_units,
                 f"energy in the checkerboard and odd-even lattice patterns, {per}",
                 lambda s: s.spurious_energy()),
    ]
    if sim.integrator.control is not None:
        out.append(Variable("hourglass_energy", e_units,
                            f"energy stored in the hourglass control, {per}",
                            lambda s: s.hourglass_energy()))
    if sim.model.has_source:
        out += [
            Variable("vp_dissipation", e_units, f"dissipated viscoplastic work, {per}",
                     lambda s: s.vp_dissipation),
            Variable("active_fraction", "1", "fraction of particles above yield in the last step",
                     lambda s: s.active_fraction),
        ]
        for k, sv in enumerate(sim.model.state):
            out.append(Variable(f"max_{sv.name}", sv.units, f"largest {sv.long_name}",
                                lambda s, k=k: float(s.real.state[:, k].max())))
    return out


def partial_path(path) -> Path:
    """Where a run on ``path`` writes until it completes: ``NAME.partial.nc``."""
    p = Path(path)
    return p.with_name(f"{p.stem}.partial{p.suffix or '.nc'}")


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_target(path) -> None:
    """Refuse (:class:`OutputError`) an output ``path`` that no run could
    write: a directory, something not a regular file, or a missing or
    unwritable directory.  :func:`claim` calls it, and ``tsph run`` before it
    builds the scene, so that such a target is refused at once."""
    p = Path(path)
    where = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise OutputError(f"output {p}: is a directory; name a file")
    if p.exists() and not p.is_file():
        raise OutputError(f"output {p}: exists and is not a regular file")
    if not where.is_dir():
        raise OutputError(f"output {p}: directory {where} does not exist")
    if not os.access(where, os.W_OK | os.X_OK):
        raise OutputError(f"output {p}: directory {where} is not writable")


@contextmanager
def claim(path):
    """Lock ``path`` for one run and yield the partial file to write.

    Refuses (:class:`OutputError`) a target that is a directory or not a
    regular file, a missing or unwritable directory, and (:class:`OutputBusy`)
    a target another run holds.  The lock is an ``flock`` on
    ``.NAME.lock`` beside it, released by the system if the run is killed."""
    p = Path(path)
    check_target(p)
    lock = p.with_name(f".{p.name}.lock")
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | (0 if fcntl else os.O_EXCL), 0o644)
        except FileExistsError:
            raise OutputBusy(f"output {p}: another run is writing it (lock {lock})") from None
        except OSError as exc:
            raise OutputError(f"output {p}: cannot create its lock {lock}: {_why(exc)}") from None
        if fcntl is None:
            break
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            other = os.read(fd, 64).decode(errors="replace").strip()
            os.close(fd)
            raise OutputBusy(f"output {p}: another run (pid {other or 'unknown'}) is writing "
                             "it; wait for it, or choose another output") from None
        try:  # the lock file may have been removed by the run that held it
            if os.stat(lock).st_ino == os.fstat(fd).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, str(os.getpid()).encode())
    try:
        yield partial_path(p)
    finally:
        try:
            os.unlink(lock)
        except OSError:
            pass
        os.close(fd)


def estimate_size(sim, record: dict[str, int]) -> int:
    """Bytes of the result file for ``record`` = {group: number of records}."""
    n_fields = len(field_variables(sim, sim.case.output.fields))
    n_history = len(history_variables(sim)) + 1
    n_probes = len(sim.case.output.probes)
    return 8 * (record.get("fields", 0) * (sim.real.n * n_fields + 1)
                + record.get("history", 0) * n_history
                + record.get("probes", 0) * (n_probes * n_fields + 1))


def check_space(path, size: int) -> None:
    """Refuse a result larger than the free space where it would be written."""
    where = Path(path).parent if str(Path(path).parent) else Path(".")
    try:
        free = shutil.disk_usage(where).free
    except OSError:
        return
    if size > free:
        raise OutputError(f"output {path}: the result would take about {size / 1e9:.3g} GB "
                          f"and {where} has {free / 1e9:.3g} GB free; record less "
                          "(output.fields, output.*_interval)")


def _full(path) -> bool:
    """Less than 1 MiB free where ``path`` is: HDF5 reports a full disk only
    as "NetCDF: HDF error"."""
    try:
        return shutil.disk_usage(Path(path).parent).free < 2**20
    except OSError:
        return False


def _locked_by_another(path) -> bool:
    """Another open of ``path``, in another process or in this one, holds an
    advisory lock on it (``flock``, what HDF5's file locking takes)."""
    if fcntl is None:
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def _locks() -> bool:
    """This process's HDF5 takes file locks: it was loaded before tsph_core
    switched them off, or the environment asks for them (HDF5 reads FALSE
    or 0 as off)."""
    return HDF5_LOADED_FIRST or os.environ.get("HDF5_USE_FILE_LOCKING") not in ("FALSE", "0")


def _held_off(path) -> str:
    """Why an append to ``path`` that a reader's lock refuses failed, and
    what to do."""
    setting = os.environ.get("HDF5_USE_FILE_LOCKING", "unset")
    if HDF5_LOADED_FIRST:
        why = ("HDF5 was loaded (netCDF4, h5py or tables imported) before tsph_core, "
               "which switches HDF5's file locking off, so this process locks its "
               "writes: import tsph_core first, or set HDF5_USE_FILE_LOCKING=FALSE "
               "in the environment before Python starts")
    else:
        why = (f"this process's HDF5 file locking is on (HDF5_USE_FILE_LOCKING={setting}): "
               "set it to FALSE before Python starts")
    return (f"cannot write {path}: a reader holds it open with HDF5 file locking "
            f"(xarray, ncdump; in another process or in this one), and {why}; "
            "or close that reader")


def _writes(method):
    """Report a write that fails (a full disk, an I/O error, HDF5's errors) as
    an :class:`OutputError` naming the file."""

    @wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except OutputError:
            raise
        except (OSError, RuntimeError) as exc:
            why = _why(exc) if isinstance(exc, OSError) else str(exc)
            if _full(self.path) or getattr(exc, "errno", None) == errno.ENOSPC:
                why = f"no space left on the device ({why})"
            self.broken = True
            raise OutputError(f"cannot write {self.path}: {why}") from exc

    return wrapper


def _attrs(v: Variable) -> dict:
    return {"units": v.units, "long_name": v.long_name}


def _group(nc, name, along, fixed, variables, labels=None):
    """Create group ``name`` as xarray would write it and read it back: an
    unlimited ``time`` (NaN fill, which marks a record whose write was
    interrupted), the dimension ``along = (name, size)`` (or none), the fixed
    coordinates ``(name, values, units, long_name)`` along it without a fill
    value, and ``variables`` over ``(time, along)``, NaN-filled, naming the
    fixed coordinates in their CF ``coordinates`` attribute."""
    g = nc.createGroup(name)
    g.createDimension("time", None)
    dims = ("time",)
    if along is not None:
        g.createDimension(*along)
        dims += (along[0],)
    g.createVariable("time", "f8", ("time",), fill_value=np.nan).setncatts(
        {"units": "s", "long_name": "time"})
    if labels is not None:
        g.createVariable(along[0], str, (along[0],))[:] = np.array(labels, dtype=object)
    for a, values, units, long_name in fixed:
        var = g.createVariable(a, values.dtype, (along[0],), fill_value=None)
        var.setncatts({"units": units, "long_name": long_name})
        var[:] = values
    coordinates = " ".join(a for a, *_ in fixed)
    for v in variables:
        var = g.createVariable(v.name, "f8", dims, fill_value=np.nan)
        var.setncatts({**_attrs(v), **({"coordinates": coordinates} if coordinates else {})})
    return g


class Recorder:
    """Writes one run's results to ``path`` (see the module docstring)."""

    @_writes
    def __init__(self, path, sim, probe_operator=None, probe_names=()):
        self.path = str(path)
        #: a write failed: the file may hold a half-written block, and
        #: nothing more is written to it
        self.broken = False
        self.sim = sim
        out = sim.case.output
        self.fields = field_variables(sim, out.fields)
        self.history = history_variables(sim) if out.history else []
        self.probe_operator = probe_operator
        self.probe_names = list(probe_names)
        self.probe_vars = field_variables(sim, out.fields) if probe_names else []
        self._rows = {"probes": [], "history": []}
        dim = sim.scene.dim
        version = getattr(sim.model, "version", "unknown")
        from . import __version__

        root = {
            "title": "tsph result",
            "case": sim.case.model_dump_json(),
            "model": sim.model.name,
            "model_version": str(version),
            "tsph_version": __version__,
            # the coupling in use ([numerics] source_coupling with "auto" resolved)
            "source_coupling": sim.source_coupling,
            # step 1's predictor in use ([numerics] predictor with "auto" resolved)
            "predictor": sim.predictor,
            # step 2's tangential fit ([numerics] tangential_gradient with "auto"
            # resolved: "free" is the quadratic fit on the sides with no velocity)
            "tangential_gradient": sim.tangential_fit,
            "start_time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "end_time": "",
            "Conventions": "CF-1.10",
            "comment": "SI units; stress tension positive; energies per unit "
                       + ("area" if dim == 1 else "thickness"),
        }
        x, spacing, n = sim.real.x, sim.scene.spacing, sim.real.n
        # (name, values, units, long_name) of each group's fixed coordinates
        fixed = [(a, x[:, c], "m", f"reference {a}") for c, a in enumerate(AXES[:dim])]
        fixed += [(a, np.rint(x[:, c] / spacing).astype(np.int32), "1",  # from 0 at the origin
                   f"lattice index along {AXES[c]}") for c, a in enumerate(LATTICE[:dim])]
        # netCDF4 directly, not xarray: xarray's import (and, where dask is
        # installed, dask's, which xarray makes to check for dask arrays)
        # took 1.0-1.2 s of a run's start (benchmarks/startup.py)
        import netCDF4

        with netCDF4.Dataset(self.path, "w", format="NETCDF4") as nc:
            nc.setncatts(root)
            _group(nc, "fields", ("particle", n), fixed, self.fields)
            if self.probe_names:
                at = np.asarray([p.at for p in out.probes])
                _group(nc, "probes", ("probe", len(self.probe_names)),
                       [(a, at[:, c], "m", f"probe {a}") for c, a in enumerate(AXES[:dim])],
                       self.probe_vars, labels=self.probe_names)
            if self.history:
                _group(nc, "history", None, [], self.history)

    @contextmanager
    def _append(self):
        """The file opened for appending; retried for a few seconds if a
        reader holds it (one that uses HDF5 locking, where this process's
        HDF5 locks too: tsph_core.HDF5_LOADED_FIRST)."""
        import netCDF4

        for attempt in range(APPEND_ATTEMPTS):
            try:
                nc = netCDF4.Dataset(self.path, "a")
                break
            except OSError:
                if attempt == APPEND_ATTEMPTS - 1:
                    if _locks() and _locked_by_another(self.path):
                        raise OutputError(_held_off(self.path)) from None
                    raise
                _time.sleep(0.1)
        try:
            yield nc
        finally:
            nc.close()

    # -- sampling -----------------------------------------------------------
    @_writes
    def snapshot(self) -> None:
        """Append the current particle fields (and everything buffered) now."""
        s = self.sim
        with self._append() as nc:
            self._append_rows(nc)
            g = nc["fields"]
            k = len(g.dimensions["time"])
            # time last: a record whose write a kill interrupts has no valid
            # time, and open_result leaves it out
            for v in self.fields:
                g[v.name][k, :] = v.value(s)
            g["time"][k] = s.time
            self._write_restart(nc)

    #: the arrays of the complete state, for a restart (Simulation.restart)
    RESTART_ARRAYS = ("velocity", "stress", "state", "displacement", "strain")

    def _write_restart(self, nc) -> None:
        """The complete state at this snapshot in the group ``restart``,
        overwritten at each snapshot; its ``step_count`` attribute is written
        last and marks the group complete."""
        s = self.sim
        arrays = {"velocity": s.real.velocity, "stress": s.real.stress, "state": s.real.state,
                  "displacement": s.displacement, "strain": s.strain}
        if "restart" not in nc.groups:
            g = nc.createGroup("restart")
            g.description = ("the complete state at the last snapshot, from which tsph run "
                             "--restart continues")
            g.createDimension("particle", s.real.n)
            for name, a in arrays.items():
                g.createDimension(f"{name}_component", a.shape[1])
                g.createVariable(name, "f8", ("particle", f"{name}_component"))
        g = nc["restart"]
        if "step_count" in g.ncattrs():
            g.delncattr("step_count")  # incomplete until the end of this write
        for name, a in arrays.items():
            if a.shape[1]:
                g[name][:, :] = a
        g.time = s.time
        g.external_work = s.external_work
        g.vp_dissipation = s.vp_dissipation
        g.filter_dissipation = s.filter_dissipation
        g.constraint_work = s.constraint_work
        g.power = s._power
        g.active_fraction = s.active_fraction
        g.step_count = s.step_count

    @_writes
    def copy_records(self, path, until: float) -> None:
        """Append the records of the result ``path`` up to time ``until`` (a
        restart's first records), in the groups this recorder writes."""
        with open_result(path) as tree, self._append() as nc:
            for group in ("fields", "probes", "history"):
                if group not in tree.children or group not in nc.groups:
                    continue
                ds = tree[group].ds
                ds = ds.isel(time=np.flatnonzero(ds["time"].values <= until + 1e-12)).load()
                g = nc[group]
                m = ds.sizes["time"]
                for name in g.variables:
                    if name in ds.data_vars and "time" in g[name].dimensions:
                        g[name][:m, ...] = ds[name].values
                g["time"][:m] = ds["time"].values

    def sample_probes(self) -> None:
        s = self.sim
        # one interpolation of every variable: each column's sum is the one
        # interpolated alone, in the same order (operators.csr_interpolate)
        values = {}
        if self.probe_vars:  # none with probes but no output.fields
            at = self.probe_operator.interpolate(
                np.column_stack([v.value(s) for v in self.probe_vars]))
            values = {v.name: at[:, k] for k, v in enumerate(self.probe_vars)}
        self._rows["probes"].append((s.time, values))

    def sample_history(self) -> None:
        s = self.sim
        self._rows["history"].append((s.time, {v.name: v.value(s) for v in self.history}))

    @_writes
    def flush(self) -> None:
        if any(self._rows.values()):
            with self._append() as nc:
                self._append_rows(nc)

    def _append_rows(self, nc) -> None:
        for group, rows in self._rows.items():
            if not rows:
                continue
            g = nc[group]
            k = len(g.dimensions["time"])
            m = len(rows)
            for name in rows[0][1]:
                g[name][k:k + m, ...] = np.array([r[name] for _, r in rows])
            g["time"][k:k + m] = np.array([t for t, _ in rows])  # last, as in snapshot
            rows.clear()

    @_writes
    def close(self, status: str = "completed") -> None:
        if self.broken:
            return
        self.flush()
        with self._append() as nc:
            nc.end_time = datetime.now(timezone.utc).isoformat(timespec="seconds")
            nc.status = status


def open_result(path) -> "xr.DataTree":
    """Open a result file as an ``xarray.DataTree`` (groups fields, probes, history).

    Records without a valid time are left out: the recorder writes a
    record's time after its data, so these are the records whose write a
    kill interrupted."""
    import xarray as xr

    tree = xr.open_datatree(path, engine="netcdf4")
    for name in ("fields", "probes", "history"):
        if name not in tree.children or "time" not in tree[name].ds.dims:
            continue
        t = tree[name].ds["time"].values
        complete = np.isfinite(t) & (np.abs(t) < 1e30)  # netCDF's default fill is 9.97e36
        if not complete.all():
            tree[name] = xr.DataTree(tree[name].to_dataset().isel(time=np.flatnonzero(complete)))
    return tree


def snapshot(ds, time, path):
    """The snapshot of the fields ``ds`` nearest ``time`` [s] (default: the
    last).  A time outside the recorded span, by more than half the largest
    gap between snapshots, is a ``ValueError`` naming the span."""
    if time is None:
        return ds.isel(time=-1)
    t = ds["time"].values
    slack = 0.5 * (np.diff(t).max() if t.size > 1 else 0.0)
    if not (t[0] - slack <= time <= t[-1] + slack):
        raise ValueError(f"{path}: --time {time:g} s is outside the recorded snapshots, "
                         f"{t[0]:g} s to {t[-1]:g} s")
    return ds.sel(time=time, method="nearest")


def on_lattice(ds):
    """The particle fields of ``ds`` (a result's ``fields`` group) on the
    lattice: dimensions ``(time, y, x)`` in 2D, ``(time, x)`` in 1D, with the
    reference positions as coordinates, so that ``.plot()`` draws a map with
    the right axes and units.  ``ds.i`` and ``ds.j`` are the lattice indices."""
    index = [a for a in ("y", "x") if a in ds.coords]
    out = ds.drop_vars([v for v in LATTICE if v in ds.coords])
    if len(index) == 1:
        return out.swap_dims(particle=index[0]).sortby(index[0])
    return out.set_index(particle=index).unstack("particle")
