"""The tsph command line.

    tsph run CASE [-o OUT] [--set KEY=VALUE ...] [--restart RESULT] [--quiet] [--force]
                                         run a case, write its netCDF result
    tsph check CASE [--set KEY=VALUE ...] [--force]
                                         validate a case and summarise it
    tsph models [--check NAME]           list installed models, or check one
    tsph schema [--markdown]             JSON Schema of the case file (or its docs)
    tsph plot OUT --var NAME [...]       draw a field snapshot or a probe history
    tsph plot OUT --history A,B          draw history series against time
    tsph plot OUT --panel [--mirror]     ebar_vp on the deformed body, bands drawn over it
    tsph plot SWEEP.nc --bands           band measures of a sweep against its keys
    tsph point MODEL --param ... [...]   material-point driver
    tsph bands OUT                       measure shear bands in ebar_vp
    tsph export OUT [-o DIR]             ParaView time series (.vtu per snapshot, .pvd)
    tsph sweep SWEEP [--scheduler ADDRESS] [--workers N] [--threads-per-worker T]
                                         run a parameter sweep on Dask, one combined file

Exit status: 0 success; 2 invalid input (a model that breaks the model
contract included) or an output that cannot be written; 3 numerical
failure (tsph sweep: a case failed; the others ran); 130 and 143 a run stopped by SIGINT and SIGTERM.  A run that does
not complete leaves its records in NAME.partial.nc and never replaces an
earlier NAME.nc.  tsph --debug ... also prints the traceback behind an
error.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import threading
import time as _time
from contextlib import contextmanager
from pathlib import Path

from pydantic import ValidationError

EXIT_INPUT, EXIT_NUMERICAL = 2, 3


class InputError(Exception):
    """Invalid input: reported in one paragraph, exit status 2."""


#: set by ``--debug``: show the traceback behind an error (a plugin's own
#: code included) as well as its one-paragraph message
DEBUG = False


def _fail(code: int, message: str) -> int:
    if DEBUG and sys.exc_info()[1] is not None:
        import traceback

        traceback.print_exc()
    print(f"tsph: error: {message}", file=sys.stderr)
    return code


def _boundary_locations(message: str, path, overrides) -> str:
    """``boundary.2.velocity.y`` -> ``boundary[2] (side "top").velocity.y``: the
    index as ``--set`` writes it, with the side it names."""
    from .case import read_data

    try:
        entries = read_data(path, overrides).get("boundary", [])
    except Exception:  # noqa: BLE001 - only a nicer location is lost
        entries = []

    def side(m):
        i = int(m.group(1))
        entry = entries[i] if isinstance(entries, list) and i < len(entries) else None
        name = entry.get("side") if isinstance(entry, dict) else None
        return f"boundary[{i}]" + (f' (side "{name}")' if isinstance(name, str) else "")

    return re.sub(r"\bboundary\.(\d+)", side, message)


def load(path: str, output: str | None = None, force: bool = False, overrides=()):
    """Load a case file; raises :class:`InputError` with a one-paragraph message.

    ``force`` accepts a case outside the measured stable region, with a
    warning; ``overrides`` are ``--set KEY=VALUE`` strings."""
    from .case import OverrideError, load_case, validation_message

    p = Path(path)
    try:
        case = load_case(p, force=force, overrides=overrides)
    except OverrideError as exc:
        raise InputError(f"{p}: {exc}") from None
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, not a case file") from None
    except ValidationError as exc:
        message = validation_message(exc)
        notes = ""
        for item in overrides:  # name the override a problem comes from
            key = re.sub(r"\[(\d+)\]", r".\1", item.partition("=")[0].strip())
            if f"{key}:" in message or f"{key}." in message:
                notes += f" (from --set {item})"
        message = _boundary_locations(message, p, overrides)
        raise InputError(f"{p}: invalid case file: {message}{notes}") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file") from None
    except ValueError as exc:  # tomllib.TOMLDecodeError and json.JSONDecodeError
        raise InputError(f"{p}: cannot parse: {exc}") from None
    except RecursionError:
        raise InputError(f"{p}: cannot parse: arrays or tables nested too deeply") from None
    except OSError as exc:  # a symbolic-link loop, a permission, an I/O error
        raise InputError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if output:
        case.output.file = output
    return case


def _simulation(case, path):
    from .simulation import Simulation

    try:
        return Simulation(case)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None


def cmd_run(args) -> int:
    from tqdm import tqdm

    from .errors import OutputError
    from .recorder import check_target, partial_path
    from .simulation import Interrupted, NumericalFailure

    case = load(args.case, args.output, args.force, args.set)
    out = case.output.file
    if args.restart and not Path(args.restart).is_file():
        raise InputError(f"--restart {args.restart}: no such file")
    if Path(out).resolve() == Path(args.case).resolve():
        raise InputError(f"{args.case}: the output file {out} is the case file itself; "
                         "name another with -o or output.file")
    try:  # refused before the scene is built and the progress bar printed
        check_target(out)
    except OutputError as exc:
        return _fail(EXIT_INPUT, f"{args.case}: {exc}")
    sim = _simulation(case, args.case)
    if args.restart:  # refused before the header and the progress bar are printed
        try:
            sim.check_restart(args.restart)
        except ValueError as exc:
            raise InputError(f"{args.case}: {exc}") from None
    if not args.quiet:
        print(f"{args.case}: {sim.real.n} real + {sim.scene.virtual.n} virtual particles, "
              f"model {sim.model.name}, dt = {sim.dt:.4g} s, {sim.n_steps} steps -> {out}")
    bar = tqdm(total=sim.n_steps, unit="step", disable=args.quiet, dynamic_ncols=True,
               bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, "
                          "{rate_fmt}{postfix}]")
    stop = []

    def progress(s):
        if stop:
            raise Interrupted(stop[0])
        bar.update(s.step_count - bar.n)  # a restart starts at its snapshot's step
        if s.step_count % 20 == 0 or s.step_count == s.n_steps:
            bar.set_postfix_str(f"t = {s.time:.4g} s", refresh=False)

    partial = partial_path(out)
    t0 = _time.perf_counter()
    try:
        with _signals_stop(stop):
            sim.record(out, callback=progress, restart=args.restart)
    except ValueError as exc:
        bar.close()
        if not str(exc).startswith("--restart"):
            raise
        raise InputError(f"{args.case}: {exc}") from None
    except NumericalFailure as exc:
        bar.close()
        return _fail(EXIT_NUMERICAL, f"{args.case}: {exc}; results up to step "
                                     f"{exc.step - 1} are in {partial}")
    except OutputError as exc:
        bar.close()
        kept = (f"; records up to t = {sim.time:.6g} s are in {partial}"
                if sim.step_count and partial.exists() else "")
        return _fail(EXIT_INPUT, f"{args.case}: {exc}{kept}")
    except Interrupted as exc:
        bar.close()
        return _fail(128 + exc.signum, f"{args.case}: {exc} at step {sim.step_count}, "
                                       f"t = {sim.time:.6g} s; results so far are in {partial}")
    bar.close()
    wall = _time.perf_counter() - t0
    if not args.quiet:
        work = sim.external_work + sim.constraint_work
        share = (f" (filter {100 * sim.filter_dissipation / work:.2g} % of the work)"
                 if work and sim.filter_dissipation else "")
        print(f"wrote {out}: {wall:.2f} s wall, {sim.n_steps * sim.real.n / wall:.3g} "
              f"particle-steps/s; energy balance {sim.balance():.4f}{share}")
    _warn_spurious(sim)
    _warn_balance(sim)
    return 0


@contextmanager
def _signals_stop(stop: list):
    """While recording, SIGINT and SIGTERM append their number to ``stop``;
    the run then ends after its step, closing its file as "interrupted".  A
    second SIGINT interrupts at once."""
    import signal

    def handler(signum, frame):
        if stop and signum == signal.SIGINT:
            raise KeyboardInterrupt
        stop.append(signum)

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


#: spurious-mode energy above this fraction of the strain energy is reported
SPURIOUS_WARNING = 0.01


def _warn_spurious(sim) -> None:
    """Warn (on stderr, whatever --quiet says) when the energy in the patterns
    the virtual particles cannot see exceeds 1 % of the strain energy, say
    how much of it is in the velocity and stress patterns and how much in
    the hourglass strain, and where most of it sits.  With a source, it says
    that in yielding material the measure also counts the bands' own
    lattice-scale content, as it does for the FE solution
    (benchmarks/spurious_fe.py)."""
    strain = sim.strain_energy()
    real, virtual = sim.spurious_parts()
    spurious = real + virtual
    if strain > 0 and spurious > SPURIOUS_WARNING * strain:

        def size(e):
            return f"{e / strain:.3g} times" if e >= strain else f"{100 * e / strain:.2g} % of"

        at, near = sim.spurious_peak()
        where = ", ".join(f"{c:.4g}" for c in at)
        plastic = ("; where the material yields, the measure also counts bands too "
                   "narrow for the lattice, and a finite-element solution of soil_half "
                   "sampled at its particles is far above this threshold too "
                   "(benchmarks/spurious_fe.py)" if sim.model.has_source else "")
        print(f"tsph: warning: spurious-mode energy (checkerboard and odd-even lattice "
              f"patterns) is {size(spurious)} the strain energy at the end, above "
              f"{100 * SPURIOUS_WARNING:g} %: the real particles' velocity and stress "
              f"patterns hold {size(real)} the strain energy, and the hourglass strain at "
              f"the virtual particles {size(virtual)} it, weighed with the elastic "
              f"stiffness; {100 * near:.0f} % of the whole lies within three spacings of "
              f"x = ({where}) m, where the fields are least to be trusted{plastic} "
              f"(history/spurious_energy; docs/numerics.md, \"Spurious-mode energy\")",
              file=sys.stderr)


def _warn_balance(sim) -> None:
    """Print :meth:`tsph_core.Simulation.balance_warning`, if any, on stderr
    (whatever --quiet says)."""
    if text := sim.balance_warning():
        print(f"tsph: warning: {text}", file=sys.stderr)


def cmd_check(args) -> int:
    from .boundary import is_free

    case = load(args.case, force=args.force, overrides=args.set)
    sim = _simulation(case, args.case)
    g = case.geometry
    shape = f"bar, L = {g.length} m" if g.kind == "bar" else (
        f"rectangle {g.width} m x {g.height} m, {g.nx} x {g.ny}")
    print(f"{args.case}: valid")
    print(f"  geometry   {shape}, {sim.hypothesis.replace('_', ' ')}; spacing "
          f"{sim.scene.spacing:.4g} m, h = {sim.scene.h:.4g} m")
    print(f"  particles  {sim.real.n} real, {sim.scene.virtual.n} virtual")
    print(f"  time       end {case.time.end:g} s, dt = {sim.dt:.4g} s, {sim.n_steps} steps "
          f"(wave speed {sim.wave_speed:.4g} m/s)")
    print(f"  model      {sim.model.name}: " + ", ".join(
        f"{k} = {v:g}" for k, v in sim.parameters.model_dump(by_alias=True).items()))
    print(f"  numerics   {_numerics_line(case.numerics, sim)}")
    for side, idx in sim.scene.sides.items():
        held = [f"v_{'xy'[vc.component]}" for vc in sim.boundary.velocity if vc.side == side]
        held += [f"t_{'xy'[tc.component]}" for tc in sim.boundary.traction
                 if tc.side == side and not is_free(tc)]
        print(f"  boundary   {side:<7} {idx.size:>4} particles: "
              + (", ".join(held) + " prescribed" if held else "traction-free"))
    from .recorder import estimate_size

    records = sim.records()
    print(f"  output     {case.output.file}: fields {case.output.fields}, "
          f"{len(case.output.probes)} probes; {records['fields']} snapshots, "
          f"about {estimate_size(sim, records) / 1e6:.3g} MB")
    return 0


def _numerics_line(num, sim) -> str:
    """``[numerics]`` as the run will use it: the values that ``auto`` resolves
    to (predictor, source coupling) and the thread count, not only the file's."""
    import numba

    def resolved(name, used):
        return f"{used} (auto)" if getattr(num, name) == "auto" else f"{used}"

    parts = [f"backend {num.backend}",
             f"predictor {resolved('predictor', sim.predictor)}",
             f"source coupling {resolved('source_coupling', sim.source_coupling)}",
             f"filter {num.filter_strength:g}", f"h_factor {num.h_factor:g}"]
    if num.hourglass:
        parts.append(f"hourglass {num.hourglass:g}")
    if sim.hourglass_strain:
        parts.append(f"hourglass strain {resolved('hourglass_strain', f'{sim.hourglass_strain:g}')}")
    if num.free_side != "momentum":
        parts.append(f"free side {num.free_side}")
    fit = {"free": "quadratic on the free sides"}.get(sim.tangential_fit, sim.tangential_fit)
    if fit != "linear" or num.tangential_gradient == "auto":
        parts.append(f"tangential gradient {resolved('tangential_gradient', fit)}")
    if not num.boundary_closure:
        parts.append("boundary closure off")
    if num.backend == "compiled":
        n = numba.get_num_threads()
        parts.append(f"{n} thread{'' if n == 1 else 's'}")
    return ", ".join(parts)


def cmd_models(args) -> int:
    from . import registry
    from .docs import model_table, models_markdown

    if args.check:
        registry.load(args.check)  # a ModelError is reported with exit status 2
        print(f"{args.check}: meets the model contract (tsph_core.contract)")
        return 0
    if args.markdown:
        print(models_markdown())
        return 0
    for name in registry.available():
        found = registry.candidates(name)
        try:
            print(model_table(registry.load(name)))
        except registry.DuplicateModelError as exc:
            print(f"### `{name}`\n\n{exc}\n")
            for ep in found:  # each candidate under its qualified name
                try:
                    print(model_table(registry.load(registry.qualified(ep)),
                                      title=registry.qualified(ep)))
                except registry.ModelError as err:
                    print(f"### `{registry.qualified(ep)}`\n\nnot usable: {err}\n")
        except registry.ModelError as exc:
            print(f"### `{name}`\n\nnot usable: {exc}\n")
    return 0


def cmd_point(args) -> int:
    from . import registry, source
    from .model import stress_components
    from .case import validation_message
    from .point import material_point

    params = {}
    model = args.model
    hypothesis = args.hypothesis
    if args.case:  # the model and its parameters from a case file's [material]
        case = load(args.case)
        model = case.material.model
        params = case.parameters.model_dump(by_alias=True)
        if hypothesis is None and case.hypothesis in ("plane_strain", "uniaxial_strain"):
            hypothesis = case.hypothesis
    if not model:
        raise InputError("point: name a MODEL or give --case FILE")
    initial = list(args.initial_stress) if args.initial_stress else None
    hold = []
    for item in args.stress:
        key, sep, value = item.partition("=")
        try:
            hold.append(key.strip())
            value = float(value)
        except ValueError:
            raise InputError(f"--stress {item!r}: expected COMPONENT=VALUE [Pa]") from None
        if not sep:
            raise InputError(f"--stress {item!r}: expected COMPONENT=VALUE [Pa]")
        names = list(stress_components(1 if len(args.strain_rate) == 1 else 2, hypothesis))
        if key.strip() not in names:
            raise InputError(f"--stress {item!r}: components are {names}")
        initial = initial or [0.0] * len(names)
        initial[names.index(key.strip())] = value
    for item in args.param:
        key, sep, value = item.partition("=")
        if not sep:
            raise InputError(f"--param {item!r}: expected NAME=VALUE")
        try:
            params[key] = float(value)
        except ValueError:
            raise InputError(f"--param {key}: {value!r} is not a number") from None
    try:
        ds = material_point(model, params, args.strain_rate, args.t_end, args.steps,
                            initial_stress=initial, hold=tuple(hold), hypothesis=hypothesis)
    except registry.ModelError as exc:
        raise InputError(str(exc)) from None
    except ValidationError as exc:
        raise InputError(f"model {args.model!r}: {validation_message(exc)}") from None
    except ValueError as exc:
        raise InputError(str(exc)) from None
    except source.SourceIntegrationError as exc:
        print(f"tsph: numerical failure: {exc}", file=sys.stderr)
        return 3
    if args.output:
        ds.to_netcdf(args.output, engine="netcdf4")
    names = [v for v in ds.data_vars if v != "substeps"]
    heads = [f"{n} [{ds[n].attrs.get('units', '-')}]" for n in names]
    width = max(14, *(len(h) for h in heads))
    print(f"{'time [s]':>12} " + " ".join(f"{h:>{width}}" for h in heads))
    n = ds.sizes["time"]
    rows = sorted(set(range(0, n, max(1, n // 10))) | {n - 1})  # every tenth, and the last once
    for k in rows:
        print(f"{float(ds.time[k]):12.5g} "
              + " ".join(f"{float(ds[v][k]):{width}.6g}" for v in names))
    return 0


def cmd_bands(args) -> int:
    from .bands import asdict, bands_of_result, table

    path = Path(args.result)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    try:
        bands = bands_of_result(path, var=args.var, time=args.time, threshold=args.threshold)
    except OSError as exc:  # as tsph plot says it
        raise InputError(f"{path}: not a tsph result file ({exc})") from None
    except (KeyError, ValueError) as exc:  # the message itself, not KeyError's repr of it
        raise InputError(str(exc.args[0] if exc.args else exc)) from None
    if args.json:
        print(json.dumps([asdict(b) for b in bands], indent=1))
    else:
        print(f"{path}: {len(bands)} bands in {args.var}")
        print(table(bands))
    return 0


def cmd_export(args) -> int:
    from .export import export_vtu

    path = Path(args.result)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    try:
        pvd = export_vtu(path, args.output)
    except (KeyError, ValueError) as exc:
        raise InputError(f"{path}: cannot export: {str(exc).strip(chr(39))}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot export: {exc.strerror or exc}") from None
    print(f"wrote {pvd} (open it in ParaView)")
    return 0


def cmd_sweep(args) -> int:
    from .sweeps import SweepError, sweep

    try:
        tree = sweep(args.sweep, overrides=args.set, force=args.force,
                     scheduler=args.scheduler, workers=args.workers,
                     threads_per_worker=args.threads_per_worker, progress=not args.quiet)
    except SweepError as exc:
        raise InputError(str(exc)) from None
    root = tree.ds
    status = [str(s) for s in root["status"].values]
    counts = {s: status.count(s) for s in ("ok", "skipped", "failed")}
    if not args.quiet:
        print(f"wrote {tree.attrs['written_to']}: {len(status)} cases, {counts['ok']} ok, "
              f"{counts['skipped']} skipped (complete from an earlier run), "
              f"{counts['failed']} failed")
    for k, s in enumerate(status):
        if s == "failed":
            print(f"tsph: case {k} failed: {root['message'].values[k]}", file=sys.stderr)
        elif text := str(root["warning"].values[k]):
            print(f"tsph: warning: case {k}: {text}", file=sys.stderr)
    return EXIT_NUMERICAL if counts["failed"] else 0


def cmd_schema(args) -> int:
    from .case import Case
    from .docs import case_markdown

    print(case_markdown() if args.markdown else json.dumps(Case.model_json_schema(), indent=2))
    return 0


def cmd_plot(args) -> int:
    from . import plot

    path = Path(args.result)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if args.bands:
        png = args.output or f"{path.with_suffix('')}_bands.png"
        return _plot_to(png, lambda: plot.plot_sweep_bands(path, png, x=args.x, hue=args.hue))
    if args.panel:
        png = args.output or f"{path.with_suffix('')}_panel.png"
        return _plot_to(png, lambda: plot.plot_panel(path, png, time=args.time,
                                                     deformed=args.deformed or 1.0,
                                                     mirror=args.mirror))
    if not (args.var or args.history):
        raise InputError("plot: give --var NAME (a field, or with --probe a probe variable) "
                         "or --history NAME[,NAME...]")
    what = args.var or args.history.replace(",", "_")
    png = args.output or f"{path.with_suffix('')}_{what}.png"
    if args.history:
        names = [n.strip() for n in args.history.split(",") if n.strip()]
        return _plot_to(png, lambda: plot.plot_history(path, names, png))
    if args.probe:
        return _plot_to(png, lambda: plot.plot_probe(path, args.var, args.probe, png))
    return _plot_to(png, lambda: plot.plot_field(path, args.var, png, time=args.time,
                                                 deformed=args.deformed, mirror=args.mirror))


def _plot_to(png, draw) -> int:
    """Run ``draw`` (a function of :mod:`tsph_core.plot` writing ``png``):
    refused before it reads anything where no file can be written at
    ``png`` (:func:`tsph_core.recorder.check_target`), and an error writing it
    is one line, exit 2, as a run's output."""
    from .errors import OutputError
    from .plot import PlotError
    from .recorder import check_target

    check_target(png)
    try:
        draw()
    except PlotError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise OutputError(f"output {png}: {exc.strerror or exc}") from None
    print(f"wrote {png}")
    return 0


FORCE_HELP = ("accept a Courant number (time.cfl, time.dt) or numerics.h_factor outside "
              "the measured stable region, with a warning (docs/stability.md)")


SET_HELP = ("override a key of the case file (repeat): dotted, [N] for a list entry, the "
            "value in TOML syntax, e.g. --set time.end=0.02 --set material.gamma=2 "
            "--set 'boundary[2].velocity.y=-2.0'; validated like the file and recorded in "
            "the result's case attribute")


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"tsph: warning: {message}", file=sys.stderr)


#: a negative number, an exponent allowed: -1, -0.5, -.5, -1e5, -2.5E-3
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def build_parser() -> argparse.ArgumentParser:
    """The ``tsph`` argument parser, every option with its help text."""
    parser = argparse.ArgumentParser(prog="tsph", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true",
                        help="show tracebacks behind errors (a plugin's code included)")
    from . import __version__

    parser.add_argument("--version", action="version", version=f"tsph {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run a case file and write its netCDF result")
    p.add_argument("case", help="the case file (TOML, or .json)")
    p.add_argument("-o", "--output", help="result file (default: output.file)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    p.add_argument("--restart", metavar="RESULT",
                   help="continue from the last snapshot of RESULT, a result (partial or "
                        "not) of the same case; the output is what an uninterrupted run "
                        "writes")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("check", help="validate a case file and print a summary")
    p.add_argument("case", help="the case file (TOML, or .json)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("models", help="list installed models, parameters and state")
    p.add_argument("--markdown", action="store_true", help="print docs/models.md")
    p.add_argument("--check", metavar="NAME",
                   help="check one model against the model contract (exit 2 if it fails)")
    p.set_defaults(func=cmd_models)
    p = sub.add_parser("point", help="material-point driver: one particle, constant strain rate")
    # so that --strain-rate -1e-2 and --initial-stress -1e5 are numbers, not
    # options (argparse's own pattern knows no exponent)
    p._negative_number_matcher = NEGATIVE_NUMBER
    p.add_argument("model", nargs="?", help="model name or module:Class (or --case)")
    p.add_argument("--case", metavar="FILE",
                   help="take the model and its parameters from a case file's [material]")
    p.add_argument("--stress", action="append", default=[], metavar="COMPONENT=VALUE",
                   help="impose a stress component [Pa] instead of its strain rate (mixed "
                        "control; repeat), e.g. --stress yy=0 --stress xy=0")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a model parameter (repeat)")
    p.add_argument("--strain-rate", nargs="+", type=float, required=True,
                   help="eps_dot (1D) or eps_xx eps_yy gamma_xy (plane stress) [1/s]")
    p.add_argument("--t-end", type=float, required=True, help="end time [s]")
    p.add_argument("--steps", type=int, default=1000, help="equal output steps to t-end")
    p.add_argument("--initial-stress", nargs="+", type=float,
                   help="[Pa]: xx (1D); xx yy (uniaxial strain, yy the lateral); xx yy xy "
                        "(plane stress); xx yy xy zz (plane strain)")
    p.add_argument("--hypothesis", choices=["uniaxial_strain", "plane_stress", "plane_strain"],
                   help="1D: uniaxial strain (eps_yy = eps_zz = 0; default uniaxial stress); "
                        "2D: plane stress (default) or plane strain (eps_zz = 0, sigma_zz "
                        "recorded); with --case, the case's")
    p.add_argument("-o", "--output", help="write the series as netCDF")
    p.set_defaults(func=cmd_point)
    p = sub.add_parser("schema", help="print the case file's JSON Schema")
    p.add_argument("--markdown", action="store_true", help="print docs/case-file.md instead")
    p.set_defaults(func=cmd_schema)
    p = sub.add_parser("export", help="write a result's snapshots for ParaView (.vtu + .pvd)")
    p.add_argument("result", help="a result file (netCDF4)")
    p.add_argument("--format", choices=["vtu"], default="vtu",
                   help="VTK XML unstructured grids with a .pvd time collection")
    p.add_argument("-o", "--output", metavar="DIR", help="directory (default: beside the result)")
    p.set_defaults(func=cmd_export)
    p = sub.add_parser("sweep", help="run a parameter sweep on Dask; one combined netCDF")
    p.add_argument("sweep", help="the sweep file (TOML): a base case, a [grid] or [[case]] "
                                 "tables, what to collect (docs/sweeps.md)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler (tcp://host:8786) or its scheduler file; "
                        "default: a LocalCluster on this machine")
    p.add_argument("--workers", type=int, metavar="N",
                   help="LocalCluster worker processes (default: one per core, at most one "
                        "per case), each running one case at a time")
    p.add_argument("--threads-per-worker", type=int, metavar="T",
                   help="Numba threads per case (default: the cores shared among the workers "
                        "of each host)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of the base case, in every case (as tsph run --set)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("bands", help="find shear bands in a result's final field")
    p.add_argument("result", help="a 2D result file (netCDF4)")
    p.add_argument("--var", default="ebar_vp", help="the field whose ridges are the bands")
    p.add_argument("--time", type=float, help="snapshot nearest this time [s] (default: last)")
    p.add_argument("--threshold", type=float, default=0.5,
                   help="ridge threshold, fraction of the field's 99th percentile")
    p.add_argument("--json", action="store_true", help="print the bands as JSON")
    p.set_defaults(func=cmd_bands)
    p = sub.add_parser("plot", help="draw a particle field, or a probe's time history")
    p.add_argument("result", help="a result file (netCDF4)")
    p.add_argument("--var", help="variable name, e.g. stress_yy or ebar_vp")
    p.add_argument("--history", metavar="NAME[,NAME...]",
                   help="draw global series of the history group instead, e.g. "
                        "kinetic_energy,strain_energy,external_work")
    p.add_argument("--time", type=float, help="snapshot nearest this time [s] (default: last)")
    p.add_argument("--deformed", type=float, metavar="SCALE",
                   help="draw on the deformed configuration, displacement x SCALE")
    p.add_argument("--mirror", action="store_true", help="mirror about x = 0 (symmetry axis)")
    p.add_argument("--probe", help="plot this probe's time history instead")
    p.add_argument("--panel", action="store_true",
                   help="the seed's figure: ebar_vp on the deformed body (--deformed SCALE, "
                        "default 1) with the bands of tsph bands drawn over it")
    p.add_argument("--bands", action="store_true",
                   help="a combined sweep file: band inclination, width and peak ebar_vp "
                        "against a swept key")
    p.add_argument("--x", metavar="KEY", help="with --bands: the swept key on the x axis "
                                              "(default: the first)")
    p.add_argument("--hue", metavar="KEY", help="with --bands: one line per value of this "
                                                "swept key (default: the second)")
    p.add_argument("-o", "--output", help="PNG file")
    p.set_defaults(func=cmd_plot)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    global DEBUG
    DEBUG = args.debug
    import warnings

    warnings.showwarning = _show_warning  # one line, no source location
    from .registry import ModelError

    from .errors import OutputError

    try:
        return args.func(args)
    except (InputError, ModelError, OutputError) as exc:
        return _fail(EXIT_INPUT, str(exc))
    except KeyboardInterrupt:
        return _fail(130, "interrupted")
    except BrokenPipeError:  # output piped into head, say
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
