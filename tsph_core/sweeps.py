"""Parameter sweeps: the cases of a grid run as Dask tasks, on a local
cluster or an existing one, their results combined in one dataset.

Data flow: sweep file -> :func:`load_sweep` (the base case, the grid's
points, each validated as a case and named by :func:`case_hash`) -> one
:func:`run_case` task per case that is not already complete, each writing
its own result file -> :func:`combine` (the ``collect``-ed outputs, read
from the per-case files on the client) -> the combined netCDF.

A task returns a few numbers (status, message, wall time, steps); fields
never pass through the scheduler.  The per-case files must therefore lie on
a file system that the workers and the client share: always so on one
machine, and a cluster's shared disk elsewhere.

Dask and distributed are an optional dependency, ``pip install 'tsph[dask]'``;
only :func:`sweep` needs them.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import logging
import os
import time as _time
import tomllib
import uuid
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .case import (Case, OverrideError, _key_path, apply_overrides, read_data, set_key,
                   validation_message)

#: the outputs a sweep can collect into the combined file, one group each
COLLECT = ("history", "probes", "fields", "bands")
#: the status of a case in the combined file: run now and completed; failed
#: (the message says why); or skipped, its result file being already complete
#: for the same case (a rerun)
STATUS = ("ok", "failed", "skipped")
#: the band measures collected per band (tsph_core.bands.Band)
BAND_FIELDS = {  # name: (units, long_name, comment)
    "start_x": ("m", "band start x", "the band's end nearer the top or bottom face"),
    "start_y": ("m", "band start y", ""),
    "end_x": ("m", "band end x", ""),
    "end_y": ("m", "band end y", ""),
    "inclination_deg": ("degree", "band inclination", "to the horizontal"),
    "width_m": ("m", "band width", "full width at half maximum of ebar_vp across the band"),
    "width_spacings": ("1", "band width in spacings", ""),
    "peak": ("1", "peak ebar_vp", "the largest ebar_vp on the band"),
    "rows": ("1", "band rows", "lattice rows the band crosses"),
}


class SweepError(ValueError):
    """An invalid sweep file, or a case of it that is not a valid case: one
    paragraph, exit status 2; nothing has run."""


class SweepOutput(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    file: str | None = Field(
        None, description="the combined netCDF4 file (default: the sweep file's stem with "
                          ".nc, in the working directory)")
    directory: str | None = Field(
        None, description="the folder of the per-case result files, each named by its case "
                          "hash (default: the combined file's stem with _cases, beside it)")


class Sweep(BaseModel):
    """A sweep file: a base case, the values to vary, and what to collect."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)
    base: str | dict[str, Any] = Field(
        description="the base case: a case file's path (relative to the sweep file) or an "
                    "inline case table")
    set: dict[str, Any] = Field(
        {},
        description="dotted keys set in every case, before the grid's: "
                    "{ \"time.end\" = 0.05 }")
    grid: dict[str, list[Any]] = Field(
        {},
        description="dotted key -> list of values; the cases are the Cartesian product, the "
                    "last key varying fastest")
    cases: list[dict[str, Any]] = Field(
        [], alias="case",
        description="explicit cases ([[case]] tables of dotted keys), after the grid's")
    collect: list[Literal["history", "probes", "fields", "bands"]] = Field(
        ["history"],
        description="outputs gathered into the combined file: the history group, the probes "
                    "group, the final fields, and the shear bands of the final ebar_vp "
                    "(tsph bands); [] for none")
    force: bool = Field(False, description="accept cases outside the measured stable region "
                                           "(tsph run --force)")
    output: SweepOutput = Field(default_factory=SweepOutput,
                                description="where the results go: [output] below")

    @field_validator("grid", "set")
    @classmethod
    def _keys(cls, v):
        for key in v:
            _key_path(key)
        return v

    @field_validator("grid")
    @classmethod
    def _nonempty(cls, v):
        for key, values in v.items():
            if not values:
                raise ValueError(f"{key!r} has no values")
        return v

    @model_validator(mode="after")
    def _some_case(self):
        if not self.grid and not self.cases:
            raise ValueError("give a [grid] or [[case]] tables: nothing to sweep")
        return self

    def points(self) -> list[dict[str, Any]]:
        """The swept settings of each case, in order: the grid's product, then
        the explicit cases."""
        keys = list(self.grid)
        out = [dict(zip(keys, values)) for values in itertools.product(*self.grid.values())]
        return out + [dict(c) for c in self.cases]


def _canonical(case_dict: dict) -> str:
    d = copy.deepcopy(case_dict)
    d.get("output", {}).pop("file", None)
    return json.dumps(d, sort_keys=True, separators=(",", ":"))


def case_hash(case: Case | dict) -> str:
    """Sixteen hex digits of the SHA-256 of the validated case, all of it but
    ``output.file``: equal for equal cases, whatever their file is called.
    A result file's ``case`` attribute gives the same hash as its case."""
    d = json.loads(case.model_dump_json()) if isinstance(case, Case) else case
    return hashlib.sha256(_canonical(d).encode()).hexdigest()[:16]


@dataclass
class Point:
    """One case of a sweep."""
    index: int
    settings: dict[str, Any]
    data: dict = field(repr=False)   # the raw case, output.file set to path
    hash: str = ""
    path: Path = Path()


@dataclass
class Plan:
    sweep: Sweep
    points: list[Point]
    file: Path        # the combined result
    directory: Path   # the per-case results
    source: str       # the sweep file's path


def _read(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SweepError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise SweepError(f"{path}: is a directory, not a file") from None
    except UnicodeDecodeError:
        raise SweepError(f"{path}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: cannot parse: {exc}") from None
    except OSError as exc:
        raise SweepError(f"{path}: cannot read: {exc.strerror or exc}") from None


def load_sweep(path, overrides=(), force: bool = False) -> Plan:
    """Read a sweep file and validate every case it makes.

    ``overrides`` are ``--set KEY=VALUE`` strings applied to the base case
    of every point (before the sweep's ``set`` and the grid's values).
    Raises :class:`SweepError` naming the key, the case and the problem."""
    path = Path(path)
    try:
        sweep = Sweep.model_validate(_read(path))
    except ValidationError as exc:
        raise SweepError(f"{path}: invalid sweep file: {validation_message(exc)}") from None
    force = force or sweep.force
    if isinstance(sweep.base, str):
        base_path = path.parent / sweep.base
        try:
            base = read_data(base_path)
        except (FileNotFoundError, IsADirectoryError):
            raise SweepError(f"{path}: base: no case file {base_path}") from None
        except (ValueError, OSError) as exc:
            raise SweepError(f"{path}: base: cannot read {base_path}: {exc}") from None
    else:
        base = copy.deepcopy(sweep.base)
    try:
        apply_overrides(base, overrides)
    except OverrideError as exc:
        raise SweepError(f"{path}: {exc}") from None
    out = sweep.output
    combined = Path(out.file or path.with_suffix(".nc").name)
    directory = Path(out.directory) if out.directory else \
        combined.with_name(f"{combined.stem}_cases")
    points = []
    for k, settings in enumerate(sweep.points()):
        data = copy.deepcopy(base)
        where = f"case {k} ({_describe(settings)})"
        for origin, items in (("set", sweep.set), ("", settings)):
            for key, value in items.items():
                try:
                    set_key(data, key, copy.deepcopy(value))
                except OverrideError as exc:
                    label = f"set.{exc}" if origin else f"{where}: {exc}"
                    raise SweepError(f"{path}: {label}") from None
        with warnings.catch_warnings():  # one warning for the sweep, not one per case
            warnings.simplefilter("ignore")
            try:
                case = Case.model_validate(data, context={"force": force})
            except ValidationError as exc:
                raise SweepError(f"{path}: {where}: invalid case: "
                                 f"{validation_message(exc)}") from None
        _check_collect(sweep.collect, case, path, where)
        h = case_hash(case)
        file = (directory / f"{h}.nc").resolve()
        data.setdefault("output", {})["file"] = str(file)
        points.append(Point(k, settings, data, h, file))
    if force:
        warnings.warn("force = true: cases outside the measured stable region are run "
                      "(docs/stability.md)", stacklevel=2)
    return Plan(sweep, points, combined, directory, str(path))


def _describe(settings: dict) -> str:
    return ", ".join(f"{k} = {json.dumps(v)}" for k, v in settings.items())


def _check_collect(collect, case: Case, path, where) -> None:
    if "bands" in collect:
        if case.geometry.kind != "rectangle":
            raise SweepError(f"{path}: {where}: collect \"bands\" needs a 2D case "
                             "(geometry.kind = \"rectangle\")")
        if "ebar_vp" not in case.output.fields:
            raise SweepError(f"{path}: {where}: collect \"bands\" needs \"ebar_vp\" in "
                             "output.fields")
    if "probes" in collect and not case.output.probes:
        raise SweepError(f"{path}: {where}: collect \"probes\" but the case has no "
                         "output.probes")
    if "history" in collect and not case.output.history:
        raise SweepError(f"{path}: {where}: collect \"history\" but output.history is false")


def is_complete(path, hash_: str) -> bool:
    """Whether ``path`` is a completed result of the case with ``hash_``."""
    import netCDF4

    path = Path(path)
    if not path.is_file():
        return False
    try:
        with netCDF4.Dataset(path) as nc:
            if getattr(nc, "status", "") != "completed":
                return False
            stored = json.loads(nc.getncattr("case"))
    except (OSError, ValueError, AttributeError):
        return False
    return case_hash(stored) == hash_


# -- the tasks (run on the workers) ---------------------------------------------------


def _threads_here(threads) -> int | None:
    """The Numba thread count of this worker: ``threads`` is a count, or a
    map from worker address to count."""
    if isinstance(threads, dict):
        from distributed import get_worker

        try:
            return threads.get(get_worker().address, 1)
        except ValueError:  # not on a worker
            return None
    return threads


def _set_threads(threads) -> None:
    n = _threads_here(threads)
    if n:
        import numba

        numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))


def run_case(data: dict, threads=None, outputs=()) -> dict:
    """Run one case of a sweep (a Dask task); its result goes to
    ``output.file``.  Returns its status, failure message, wall time [s],
    step count and worker, its energy balance and balance warning
    (:meth:`~tsph_core.Simulation.balance_warning`; NaN and "" for a failed
    case), and the ``outputs`` (of :data:`SMALL`) read back
    from its file: a failure of any kind is a result, never an exception, so
    that it never stops the sweep."""
    from .simulation import NumericalFailure, Simulation

    _set_threads(threads)
    t0 = _time.perf_counter()
    sim = None
    try:
        with warnings.catch_warnings():  # the client warned once for the sweep
            warnings.simplefilter("ignore")
            case = Case.model_validate(data, context={"force": True})
            sim = Simulation(case)
            sim.record(case.output.file)
    except NumericalFailure as exc:
        message = str(exc)
    except Exception as exc:  # noqa: BLE001 - reported in the combined file
        message = f"{type(exc).__name__}: {exc}"
    else:
        message = ""
    wall = _time.perf_counter() - t0
    got = {}
    if not message:
        try:
            got = collect(case.output.file, [n for n in outputs if n in SMALL])
        except Exception as exc:  # noqa: BLE001
            message = f"reading the result: {type(exc).__name__}: {exc}"
    ok = not message
    return {"status": "ok" if ok else "failed", "message": message, "wall_s": wall,
            "steps": sim.step_count if sim is not None else 0, "worker": _worker_address(),
            "outputs": got, "balance": sim.balance() if ok else np.nan,
            "warning": sim.balance_warning() if ok else ""}


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):  # not on a Dask worker
        return ""


def warm_up(data: dict, threads=None) -> float:
    """Load (or compile) the kernels a case uses, on a small copy of it, so
    that the first case on a worker is timed like the others; returns the
    seconds it took."""
    from .simulation import Simulation

    _set_threads(threads)
    t0 = _time.perf_counter()
    small = copy.deepcopy(data)
    geometry = small.get("geometry", {})
    for key in ("n", "nx", "ny"):
        if key in geometry:
            geometry[key] = min(geometry[key], 11)
    small.get("output", {}).pop("probes", None)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            Simulation(Case.model_validate(small, context={"force": True})).step(2)
    except Exception:  # noqa: BLE001 - warming is an optimisation only
        pass
    return _time.perf_counter() - t0


# -- the cluster -----------------------------------------------------------------------


def cores() -> int:
    """The CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _threads_per_host(client) -> dict[str, int]:
    """Numba threads for each worker of ``client``'s cluster: the cores of
    its host shared among the Dask threads of all the workers there, so that
    workers x threads does not exceed the cores."""
    workers = client.scheduler_info(n_workers=-1)["workers"]
    counts = client.run(cores)
    on_host: dict[str, int] = {}
    for info in workers.values():
        on_host[info["host"]] = on_host.get(info["host"], 0) + info["nthreads"]
    return {addr: max(1, counts.get(addr, 1) // on_host[info["host"]])
            for addr, info in workers.items()}


@contextmanager
def _cluster(client=None, scheduler=None, workers=None, threads_per_worker=None, tasks=1):
    """``(client, threads)``: the given client, one connected to
    ``scheduler`` (an address or a scheduler file), or a new LocalCluster of
    ``workers`` processes with one Dask thread each."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SweepError("tsph sweep needs Dask: pip install 'tsph[dask]'") from None
    if client is not None:
        yield client, threads_per_worker or _threads_per_host(client)
        return
    if scheduler is not None:
        try:
            if Path(scheduler).is_file():
                c = Client(scheduler_file=str(scheduler), timeout="10s")
            else:
                c = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        try:
            yield c, threads_per_worker or _threads_per_host(c)
        finally:
            c.close()
        return
    n = workers or max(1, min(tasks, cores()))
    threads = threads_per_worker or max(1, cores() // n)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    c = Client(cluster)
    try:
        yield c, threads
    finally:
        c.close()
        cluster.close()


def sweep(path, *, overrides=(), force=False, client=None, scheduler=None, workers=None,
          threads_per_worker=None, progress=True):
    """Run the sweep file ``path``; returns the combined results (an
    ``xarray.DataTree``, also written to the sweep's ``output.file``).

    With no ``client`` or ``scheduler`` it starts a ``LocalCluster`` of
    ``workers`` processes (default: one per core, at most one per case),
    each running one case at a time with ``threads_per_worker`` Numba
    threads (default: the cores shared among the workers).  ``scheduler`` is
    an existing scheduler's address (``tcp://host:8786``) or scheduler file.
    Cases whose result file is already complete for the same case are
    skipped; a case that fails is recorded as failed and the others go on."""
    for name, value in (("workers", workers), ("threads_per_worker", threads_per_worker)):
        if value is not None and value < 1:
            raise SweepError(f"--{name.replace('_', '-')} {value}: must be at least 1")
    if workers is not None and (scheduler is not None or client is not None):
        raise SweepError("--workers sizes the LocalCluster; an existing cluster "
                         "(--scheduler) has the workers it has")
    plan = load_sweep(path, overrides, force)
    plan.directory.mkdir(parents=True, exist_ok=True)
    from .errors import OutputError
    from .recorder import check_target

    # the combined file, before any case runs; after the mkdir, which makes
    # the default layout's folder (NAME_cases beside the combined file)
    try:
        check_target(plan.file)
    except OutputError as exc:
        raise SweepError(f"{path}: {exc}") from None
    unique = {p.hash: p for p in plan.points}
    done = {h for h, p in unique.items() if is_complete(p.path, h)}
    todo = [p for h, p in unique.items() if h not in done]
    results = {h: {"status": "skipped", "message": "", "wall_s": np.nan, "steps": -1,
                   "worker": ""} for h in done}
    if todo:
        try:
            from distributed import as_completed
        except ImportError:
            raise SweepError("tsph sweep needs Dask to run cases: pip install 'tsph[dask]'") \
                from None
        from tqdm import tqdm

        with _cluster(client, scheduler, workers, threads_per_worker, len(todo)) as (c, threads):
            try:
                c.wait_for_workers(1, timeout=60)
            except TimeoutError:
                raise SweepError(f"{scheduler}: the cluster has no workers (after 60 s)") \
                    from None
            addresses = list(c.scheduler_info(n_workers=-1)["workers"])
            c.gather([c.submit(warm_up, todo[0].data, threads, workers=[a],
                               allow_other_workers=False, pure=False) for a in addresses])
            run = uuid.uuid4().hex[:8]  # a key of its own, though a cluster saw the case
            futures = {c.submit(run_case, p.data, threads, plan.sweep.collect,
                                key=f"tsph-case-{p.hash}-{run}", pure=False): p.hash
                       for p in todo}
            bar = tqdm(total=len(futures), unit="case", disable=not progress,
                       desc=Path(plan.source).name)
            for fut in as_completed(futures):
                h = futures[fut]
                try:
                    results[h] = fut.result()
                except Exception as exc:  # noqa: BLE001 - a worker died, say
                    results[h] = {"status": "failed", "message": f"{type(exc).__name__}: {exc}",
                                  "wall_s": np.nan, "steps": 0, "worker": ""}
                bar.update()
            bar.close()
    tree = combine(plan, results)
    write(tree, plan.file)
    tree.attrs["written_to"] = str(plan.file)  # for the caller; not in the file
    return tree


# -- the combined result ---------------------------------------------------------------


def _coordinate(values: list):
    """The swept values of one key as an array: numbers as float (int where
    all are whole), text as text, anything else (a table) as its JSON."""
    if all(isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.int8)
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.int64)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) or v is None
           for v in values):
        return np.array([np.nan if v is None else float(v) for v in values])
    return np.array([v if isinstance(v, str) else ("" if v is None else json.dumps(v))
                     for v in values], dtype=object)


def _stack(parts: list):
    """Datasets (or None for a case without one) stacked along a new leading
    ``case`` dimension; shorter ones padded with NaN (empty text).  A
    coordinate equal in every case that has it (the lattice, the probes)
    stays one coordinate."""
    import xarray as xr

    present = [p for p in parts if p is not None]
    if not present:
        return xr.Dataset()
    sizes: dict[str, int] = {}
    for p in present:
        for d, s in p.sizes.items():
            sizes[d] = max(sizes.get(d, 0), s)
    data_vars, coords = {}, {}
    names = dict.fromkeys(n for p in present for n in p.variables)
    for name in names:
        ref = next(p[name] for p in present if name in p.variables)
        values = [p[name].values if p is not None and name in p.variables else None
                  for p in parts]
        is_coord = name in ref.coords
        given = [v for v in values if v is not None]
        if is_coord and all(v.shape == given[0].shape and np.array_equal(v, given[0])
                            for v in given):
            coords[name] = (ref.dims, given[0], ref.attrs)  # the lattice, the probes
            continue
        text = ref.dtype.kind in "OSU"
        shape = (len(parts), *(sizes[d] for d in ref.dims))
        arr = np.full(shape, "", dtype=object) if text else np.full(shape, np.nan)
        for k, v in enumerate(values):
            if v is not None:
                arr[(k, *(slice(0, s) for s in v.shape))] = v
        (coords if is_coord else data_vars)[name] = (("case", *ref.dims), arr, ref.attrs)
    return xr.Dataset(data_vars, coords=coords)


def _history_like(ds):
    """A time series group with ``time`` as a variable along ``sample``."""
    ds = ds.rename_dims(time="sample").reset_coords()
    return ds.set_coords(["time"] + [c for c in ("probe", "x", "y") if c in ds])


#: outputs small enough to come back from a task; fields are read from the
#: per-case file by the client, and never pass through the scheduler
SMALL = ("history", "probes", "bands")


def file_balance(path) -> float:
    """The energy balance of :meth:`tsph_core.Simulation.balance` from the
    last row of a result's history (NaN without a history or without
    work): ``(K + U - U0 + D_vp + E_hg + D_filter) / (W + W_c)``, U0 the
    strain energy of the first row.  For the cases a sweep skips."""
    from .recorder import open_result

    with open_result(path) as tree:
        if "history" not in tree.children:
            return float("nan")
        h = tree["history"].to_dataset()
        last = h.isel(time=-1)
        stored = float(last["kinetic_energy"] + last["strain_energy"]
                       - h["strain_energy"][0] + last["filter_dissipation"])
        stored += sum(float(last[k]) for k in ("vp_dissipation", "hourglass_energy") if k in h)
        work = float(last["external_work"] + last["constraint_work"])
    return stored / work if work else float("nan")


def collect(path, names) -> dict:
    """The outputs ``names`` (of :data:`COLLECT`) of the result file ``path``,
    as datasets read into memory; the file is closed on return (a file that
    xarray leaves open is closed by the garbage collector, in whatever thread
    it runs, one of distributed's say, and HDF5 is not thread-safe)."""
    import xarray as xr

    from .bands import find_bands
    from .recorder import open_result

    out = {}
    if not names:
        return out
    with open_result(path) as tree:
        for name in names:
            if name == "bands":  # tsph bands on the last snapshot
                snap = tree["fields"].to_dataset().isel(time=-1)
                bands = find_bands(snap["x"].values, snap["y"].values, snap["ebar_vp"].values)
                out[name] = xr.Dataset(
                    {f"band_{f}": ("band", np.array([getattr(b, f) for b in bands], float),
                                   {"units": u, "long_name": n, "comment": c})
                     for f, (u, n, c) in BAND_FIELDS.items()}
                ).assign(band_count=((), len(bands), {"long_name": "shear bands found "
                                                                    "(tsph bands)"}))
            elif name == "fields":  # the last snapshot
                ds = tree["fields"].to_dataset().isel(time=-1)
                out[name] = ds.reset_coords("time").set_coords("time").load()
            else:
                out[name] = _history_like(tree[name].to_dataset()).load()
    return out


def _result_file(point: Point, result: dict) -> Path:
    from .recorder import partial_path

    partial = partial_path(point.path)
    return partial if result["status"] == "failed" and partial.exists() else point.path


def combine(plan: Plan, results: dict[str, dict]):
    """The combined ``xarray.DataTree``: a root with the ``case`` dimension,
    the swept keys as coordinates, ``status``, ``message``, ``file``,
    ``hash``, ``wall_s``, ``steps``, ``worker``, ``balance`` and ``warning``;
    and a group per collected output,
    read from the per-case files."""
    import xarray as xr

    from . import __version__
    from .simulation import balance_warning

    pts = plan.points
    keys = list(dict.fromkeys(k for p in pts for k in p.settings))
    coords = {"case": ("case", np.arange(len(pts)), {"long_name": "case index"})}
    for key in keys:
        coords[key] = ("case", _coordinate([p.settings.get(key) for p in pts]),
                       {"long_name": f"swept case key {key}"})
    res = [results.get(p.hash, {"status": "failed", "message": "not run", "wall_s": np.nan,
                                "steps": 0, "worker": ""}) for p in pts]
    base = plan.file.resolve().parent
    root = xr.Dataset(
        {"status": ("case", np.array([r["status"] for r in res], dtype=object),
                    {"long_name": "ok, failed or skipped (complete from an earlier run)"}),
         "message": ("case", np.array([r["message"] for r in res], dtype=object),
                     {"long_name": "why the case failed"}),
         "file": ("case", np.array([os.path.relpath(_result_file(p, r), base)
                                    for p, r in zip(pts, res)], dtype=object),
                  {"long_name": "the case's result file, relative to this file (a failed "
                                "case's records up to the failure: NAME.partial.nc)"}),
         "hash": ("case", np.array([p.hash for p in pts], dtype=object),
                  {"long_name": "case hash (tsph_core.sweeps.case_hash)"}),
         "wall_s": ("case", np.array([float(r["wall_s"]) for r in res]),
                    {"units": "s", "long_name": "wall time of the run (NaN: not run now)"}),
         "steps": ("case", np.array([int(r["steps"]) for r in res], dtype=np.int64),
                   {"long_name": "time steps taken (-1: not run now)"}),
         "worker": ("case", np.array([r["worker"] for r in res], dtype=object),
                    {"long_name": "the Dask worker that ran the case (empty: not run now)"}),
         "balance": ("case", np.array([float(r.get("balance", np.nan)) for r in res]),
                     {"units": "1", "long_name": "counted energy balance at the end, "
                      "tsph_core.Simulation.balance (of a skipped case, from its file's "
                      "history; NaN: failed, or no history)"}),
         "warning": ("case", np.array([r.get("warning", "") for r in res], dtype=object),
                     {"long_name": "why a completed case is not to be trusted (the energy "
                                   "balance ends more than 5 % from 1), or empty"})},
        coords=coords,
        attrs={"title": "tsph sweep", "sweep": plan.sweep.model_dump_json(by_alias=True),
               "sweep_file": plan.source, "tsph_version": __version__,
               "Conventions": "CF-1.10", "comment": "SI units; one case per index of case"})
    groups = {"/": root}
    swept = {k: coords[k] for k in keys}
    names = plan.sweep.collect
    outputs = []
    for k, (p, r) in enumerate(zip(pts, res)):
        got = dict(r.get("outputs", {}))  # what the task brought back
        if r["status"] != "failed":
            try:
                if r["status"] == "skipped":  # its balance, from its file
                    root["balance"][k] = file_balance(p.path)
                    root["warning"][k] = balance_warning(float(root["balance"][k]))
                got.update(collect(p.path, [n for n in names if n not in got]))
            except Exception as exc:  # noqa: BLE001 - an unreadable file fails its case only
                root["status"][k] = "failed"
                root["message"][k] = f"reading the result: {type(exc).__name__}: {exc}"
                got = {}
        outputs.append(got)
    for name in names:
        groups[f"/{name}"] = _stack([o.get(name) for o in outputs]).assign_coords(swept)
    return xr.DataTree.from_dict(groups)


def write(tree, path) -> None:
    """Write the combined tree to ``path`` through a temporary file, so that
    an earlier combined file is replaced only by a complete one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tree.to_netcdf(tmp, engine="netcdf4")
    os.replace(tmp, path)


def open_sweep(path):
    """Open a combined sweep file as an ``xarray.DataTree``; every group
    carries the swept keys as coordinates."""
    import xarray as xr

    return xr.open_datatree(path, engine="netcdf4")


__all__ = ["Sweep", "SweepError", "case_hash", "load_sweep", "sweep", "open_sweep",
           "combine", "run_case", "is_complete", "COLLECT", "STATUS"]
