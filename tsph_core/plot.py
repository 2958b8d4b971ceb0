"""Figures from result files: particle fields and probe histories (matplotlib, PNG)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from .recorder import snapshot  # noqa: E402


class PlotError(ValueError):
    pass


#: SI prefixes for axis ticks and labels: a stress in kPa or MPa, not "-300000"
_PREFIXES = [(1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m"), (1e-6, "\u00b5")]


def label(da, scale: float = 1.0, prefix: str = "") -> str:
    """``long_name [units]`` of a variable, with an SI prefix on the units."""
    units = da.attrs.get("units", "")
    units = "-" if units in ("", "1") and not prefix else f"{prefix}{units}"
    return f"{da.attrs.get('long_name', da.name)} [{units}]"


def si_scale(values, units: str) -> tuple[float, str]:
    """``(scale, prefix)`` so that values / scale are between 1 and 1000; units
    without dimension (``1``) and non-finite data keep a scale of 1."""
    v = np.asarray(values, dtype=float)
    peak = np.nanmax(np.abs(v)) if v.size and np.isfinite(v).any() else 0.0
    if units in ("", "1") or peak == 0.0:
        return 1.0, ""
    for scale, prefix in _PREFIXES:
        if peak >= scale:
            return scale, prefix
    return _PREFIXES[-1]


def colour_map(values) -> tuple[str, dict]:
    """A diverging map centred on zero for a field of both signs, viridis otherwise."""
    v = np.asarray(values, dtype=float)
    lo, hi = np.nanmin(v), np.nanmax(v)
    if lo < 0 < hi:
        m = max(-lo, hi)
        return "RdBu_r", {"vmin": -m, "vmax": m}
    return "viridis", {}


def _fields(path) -> xr.Dataset:
    try:
        return xr.open_dataset(path, group="fields", engine="netcdf4")
    except OSError as exc:
        raise PlotError(f"{path}: not a tsph result file ({exc})") from None


def _grid(snap, names):
    """The lattice ``(ny, nx)`` arrays of the snapshot's variables ``names``
    (``x`` and ``y`` among them), placed by the lattice indices ``i``, ``j``
    (found from the positions in a result written before they were recorded)."""
    if "i" in snap.coords:
        i, j = snap["i"].values, snap["j"].values
    else:
        x, y = snap["x"].values, snap["y"].values
        i = np.unique(np.round(x, 12), return_inverse=True)[1]
        j = np.unique(np.round(y, 12), return_inverse=True)[1]
    shape = (j.max() + 1, i.max() + 1)
    out = []
    for n in names:
        g = np.full(shape, np.nan)
        g[j, i] = snap[n].values
        out.append(g)
    return out


def _mirrored(g, sign=1.0):
    """A lattice array and its image across x = 0 (column 0 on the axis)."""
    return np.concatenate([sign * g[:, :0:-1], g], axis=1)


def cell_areas(x, y):
    """Signed areas of the two triangles of every lattice cell of the node
    arrays ``x``, ``y`` (ny, nx), split along the same diagonal: all positive
    while no cell is folded."""
    a = (x[:-1, 1:] - x[:-1, :-1]) * (y[1:, :-1] - y[:-1, :-1]) \
        - (x[1:, :-1] - x[:-1, :-1]) * (y[:-1, 1:] - y[:-1, :-1])
    b = (x[1:, :-1] - x[1:, 1:]) * (y[:-1, 1:] - y[1:, 1:]) \
        - (x[:-1, 1:] - x[1:, 1:]) * (y[1:, :-1] - y[1:, 1:])
    return np.concatenate([a.ravel(), b.ravel()])


def unfolded_scale(x, y, ux, uy, scale):
    """The largest displacement scale up to ``scale`` at which no lattice cell
    of ``x + s ux``, ``y + s uy`` folds (bisection; each area is quadratic in s)."""
    def ok(s):
        return bool(np.all(cell_areas(x + s * ux, y + s * uy) > 0.0))
    if ok(scale):
        return scale
    lo, hi = 0.0, scale
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def plot_field(path, var, png, time=None, deformed=None, mirror=False, ax=None, bands=None):
    """Particles coloured by ``var`` at the snapshot nearest ``time`` (default: last).

    In 2D the lattice cells are drawn, colour interpolated between their
    corner particles.  ``deformed`` draws them at ``x + deformed *
    displacement``; a scale at which a cell folds over (the corner zig-zag of
    docs/numerics.md does that) is reported with the largest one that does
    not.  ``mirror`` adds the image across x = 0 (a symmetry axis) for
    half-domain cases.  ``bands`` (of :func:`tsph_core.bands.find_bands`)
    are drawn as lines, carried by the displacement.
    """
    import warnings

    ds = _fields(path)
    if var not in ds:
        raise PlotError(f"{path}: no field {var!r}; fields are {sorted(ds.data_vars)}")
    try:
        snap = snapshot(ds, time, path)
    except ValueError as exc:
        raise PlotError(str(exc)) from None
    if deformed and "displacement_x" not in snap:
        raise PlotError(f"{path}: --deformed needs displacement in output.fields")
    c_all = snap[var].values
    scale, prefix = si_scale(c_all, ds[var].attrs.get("units", ""))
    own = ax is None
    if "y" not in snap.coords:
        if mirror:
            raise PlotError(f"{path}: --mirror needs a 2D result (it reflects across x = 0)")
        x = snap["x"].values + (deformed * snap["displacement_x"].values if deformed else 0.0)
        if own:
            fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(x, c_all / scale, ".-", ms=2)
        ax.set_ylabel(label(ds[var], scale, prefix))
    else:
        names = ["x", "y", var] + (["displacement_x", "displacement_y"] if deformed else [])
        grids = _grid(snap, names)
        x, y, c = grids[:3]
        if mirror:
            x, y, c = _mirrored(x, -1.0), _mirrored(y), _mirrored(c)
        if deformed:
            ux, uy = grids[3:]
            if mirror:
                ux, uy = _mirrored(ux, -1.0), _mirrored(uy)
            safe = unfolded_scale(x, y, ux, uy, deformed)
            if safe < deformed:
                warnings.warn(f"{path}: lattice cells fold over at displacement x {deformed:g}; "
                              f"the largest scale without a fold is {safe:.3g} (a fold is "
                              "the corner zig-zag of docs/numerics.md, or a scale too large)",
                              stacklevel=2)
            x, y = x + deformed * ux, y + deformed * uy
        if own:
            span = (np.nanmax(x) - np.nanmin(x) or 1.0, np.nanmax(y) - np.nanmin(y) or 1.0)
            fig, ax = plt.subplots(figsize=(4 + 4 * span[0] / max(span),
                                            1 + 5 * span[1] / max(span)))
        cmap, limits = colour_map(c / scale)
        art = ax.pcolormesh(x, y, c / scale, shading="gouraud", cmap=cmap, **limits)
        for b in bands or []:
            ends = np.array([[b.start_x, b.start_y], [b.end_x, b.end_y]])
            if deformed:  # carried by the displacement of the nearest particles
                for e in ends:
                    k = np.argmin(np.hypot(snap["x"].values - e[0], snap["y"].values - e[1]))
                    e += deformed * np.array([snap["displacement_x"].values[k],
                                              snap["displacement_y"].values[k]])
            for sign in ((1.0, -1.0) if mirror else (1.0,)):
                ax.plot(sign * ends[:, 0], ends[:, 1], "w--", lw=1.2)
        ax.set_aspect("equal")
        ax.set_ylabel("y [m]")
        plt.colorbar(art, ax=ax, label=label(ds[var], scale, prefix))
    ax.set_xlabel("x [m]")
    title = f"{ds[var].attrs.get('long_name', var)} at t = {float(snap.time):.4g} s"
    if deformed:
        title += f" (deformed, displacement x {deformed:g})"
    ax.set_title(title)
    if own:
        fig.tight_layout()
        fig.savefig(png, dpi=150)
        plt.close(fig)
    return png


def plot_panel(path, png, time=None, deformed=1.0, mirror=False):
    """A figure in the seed's style: ``ebar_vp`` on the deformed body (true
    scale by default), with the shear bands of ``tsph bands`` drawn over it."""
    from .bands import bands_of_result

    try:
        bands = bands_of_result(path, time=time)
    except (KeyError, ValueError) as exc:  # the message itself, not KeyError's repr of it
        raise PlotError(f"--panel: {exc.args[0] if exc.args else exc}") from None
    return plot_field(path, "ebar_vp", png, time=time, deformed=deformed, mirror=mirror,
                      bands=bands)


def plot_probe(path, var, probe, png):
    """Time history of ``var`` at the probe named ``probe``."""
    try:
        ds = xr.open_dataset(path, group="probes", engine="netcdf4")
    except OSError:
        raise PlotError(f"{path}: has no probes group") from None
    names = [str(p) for p in ds["probe"].values]
    if probe not in names:
        raise PlotError(f"{path}: no probe {probe!r}; probes are {names}")
    if var not in ds:
        raise PlotError(f"{path}: no probe variable {var!r}; variables are {sorted(ds.data_vars)}")
    series = ds[var].isel(probe=names.index(probe))
    return _lines(ds, [series], f"{ds[var].attrs.get('long_name', var)} at probe {probe}", png)


def plot_history(path, names, png):
    """Time histories of the global series ``names`` (the history group)."""
    try:
        ds = xr.open_dataset(path, group="history", engine="netcdf4")
    except OSError:
        raise PlotError(f"{path}: has no history group") from None
    missing = [n for n in names if n not in ds]
    if missing:
        raise PlotError(f"{path}: no history series {missing[0]!r}; series are "
                        f"{sorted(ds.data_vars)}")
    units = {ds[n].attrs.get("units", "") for n in names}
    if len(units) > 1:
        raise PlotError(f"{path}: --history {','.join(names)} mixes units {sorted(units)}; "
                        "plot one kind at a time")
    return _lines(ds, [ds[n] for n in names], ", ".join(names), png)


def _lines(ds, series, title, png):
    """Line plots against time with one SI-prefixed axis label."""
    scale, prefix = si_scale(np.concatenate([s.values.ravel() for s in series]),
                             series[0].attrs.get("units", ""))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for s in series:
        ax.plot(ds["time"].values, s.values / scale, label=s.attrs.get("long_name", s.name))
    ax.set_xlabel("time [s]")
    ax.set_ylabel(label(series[0], scale, prefix) if len(series) == 1
                  else f"[{prefix}{series[0].attrs.get('units', '')}]")
    if len(series) > 1:
        ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(png, dpi=150)
    plt.close(fig)
    return png


#: the band measures of a sweep drawn by :func:`plot_sweep_bands`, and how the
#: bands of one case are summarised
SWEEP_BAND_PANELS = (("band_inclination_deg", "mean"), ("band_width_m", "mean"),
                     ("band_peak", "max"))


def plot_sweep_bands(path, png, x=None, hue=None):
    """Band inclination, width (means over a case's bands) and peak
    ``ebar_vp`` (the largest) of a combined sweep file against the swept key
    ``x`` (default: the first), one line per value of ``hue`` (default: the
    second swept key, if any)."""
    try:
        tree = xr.open_datatree(path, engine="netcdf4")
    except OSError as exc:
        raise PlotError(f"{path}: not a netCDF file ({exc})") from None
    if tree.attrs.get("title") != "tsph sweep" or "bands" not in tree.children:
        raise PlotError(f"{path}: not a tsph sweep result with collected bands "
                        "(collect = [\"bands\"] in the sweep file)")
    ds = tree["bands"].to_dataset()
    keys = [k for k, c in ds.coords.items() if c.dims == ("case",) and k != "case"]
    x = x or keys[0]
    hue = hue if hue is not None else next((k for k in keys if k != x), None)
    for k in (x, hue):
        if k is not None and k not in keys:
            raise PlotError(f"{path}: {k!r} is not a swept key; swept keys are {keys}")
    groups = [None] if hue is None else list(dict.fromkeys(ds[hue].values.tolist()))
    fig, axes = plt.subplots(1, len(SWEEP_BAND_PANELS), figsize=(11, 3.4))
    for ax, (name, how) in zip(axes, SWEEP_BAND_PANELS):
        da = getattr(ds[name], how)("band", skipna=True, keep_attrs=True)
        for g in groups:
            sel = np.ones(ds.sizes["case"], bool) if g is None else ds[hue].values == g
            xv, yv = ds[x].values[sel], da.values[sel]
            order = np.argsort(xv)
            ax.plot(xv[order], yv[order], "o-", label=None if g is None else f"{hue} = {g:g}"
                    if isinstance(g, float) else f"{hue} = {g}")
        xv = np.asarray(ds[x].values, dtype=float)
        if np.all(xv > 0) and xv.max() > 10 * xv.min():
            ax.set_xscale("log")
        ax.set_xlabel(x)
        ax.set_ylabel(label(ds[name]))
        ax.set_title(f"{how} over a case's bands", fontsize=9)
    if hue is not None:
        axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=150)
    plt.close(fig)
    return png
