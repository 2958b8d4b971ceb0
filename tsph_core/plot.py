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
        art = ax.tripcolor(tri, c, shading="gouraud", cmap="viridis")
        ax.set_aspect("equal")
        ax.set_ylabel("y [m]")
        plt.colorbar(art, ax=ax, label=f"{var} [{ds[var].attrs.get('units', '')}]")
    else:
        ax.plot(x, c, ".-", ms=2)
        ax.set_ylabel(f"{var} [{ds[var].attrs.get('units', '')}]")
    ax.set_xlabel("x [m]")
    title = f"{var} at t = {float(snap.time):.4g} s"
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
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(ds["time"].values, series.values)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{var} [{ds[var].attrs.get('units', '')}]")
    ax.set_title(f"{var} at probe {probe}")
    fig.tight_layout()
    fig.savefig(png, dpi=150)
    plt.close(fig)
    return png
