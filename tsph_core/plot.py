"""Figures from result files: particle fields and probe histories (matplotlib, PNG)."""
from __future__ import annotations

import matplotlib
import matplotlib.tri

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


def plot_field(path, var, png, time=None, deformed=None, mirror=False, ax=None):
    """Particles coloured by ``var`` at the snapshot nearest ``time`` (default: last).

    ``deformed`` draws them at ``x + deformed * displacement``; ``mirror``
    adds the image across x = 0 (a symmetry axis) for half-domain cases.
    """
    ds = _fields(path)
    if var not in ds:
        raise PlotError(f"{path}: no field {var!r}; fields are {sorted(ds.data_vars)}")
    try:
        snap = snapshot(ds, time, path)
    except ValueError as exc:
        raise PlotError(str(exc)) from None
    x = snap["x"].values.copy()
    y = snap["y"].values.copy() if "y" in snap.coords else np.zeros_like(x)
    if deformed:
        if "displacement_x" not in snap:
            raise PlotError(f"{path}: --deformed needs displacement in output.fields")
        x = x + deformed * snap["displacement_x"].values
        if "displacement_y" in snap:
            y = y + deformed * snap["displacement_y"].values
    c = snap[var].values
    if mirror:
        image = snap["x"].values > 0  # particles on the axis are not repeated
        x = np.concatenate([-x[image], x])
        y, c = np.concatenate([y[image], y]), np.concatenate([c[image], c])
    own = ax is None
    if own:
        span = (np.ptp(x) or 1.0, np.ptp(y) or 1.0)
        fig, ax = plt.subplots(figsize=(4 + 4 * span[0] / max(span), 1 + 5 * span[1] / max(span)))
    if "y" in snap.coords:
        # the lattice triangulated in the reference configuration, drawn
        # (possibly deformed) with values interpolated linearly in each triangle
        ref_x = snap["x"].values
        if mirror:
            ref_x = np.concatenate([-ref_x[image], ref_x])
        tri = matplotlib.tri.Triangulation(ref_x, snap["y"].values if not mirror else
                                           np.concatenate([snap["y"].values[image], snap["y"].values]))
        tri = matplotlib.tri.Triangulation(x, y, tri.triangles)
        scale, prefix = si_scale(c, ds[var].attrs.get("units", ""))
        cmap, limits = colour_map(c / scale)
        art = ax.tripcolor(tri, c / scale, shading="gouraud", cmap=cmap, **limits)
        ax.set_aspect("equal")
        ax.set_ylabel("y [m]")
        plt.colorbar(art, ax=ax, label=label(ds[var], scale, prefix))
    else:
        scale, prefix = si_scale(c, ds[var].attrs.get("units", ""))
        ax.plot(x, c / scale, ".-", ms=2)
        ax.set_ylabel(label(ds[var], scale, prefix))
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
