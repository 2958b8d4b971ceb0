"""Shear-band measurement on a particle field (``ebar_vp`` by default).

Method (docs/paper.md, "Measuring the bands"):

1. **Ridge points.**  On every lattice row (fixed y) take the interior
   local maxima of the field along x that exceed ``threshold`` times the
   row's maximum (and a tenth of the field's 99th percentile, so that
   rows without a band give nothing).  A maximum must stand out: the row
   must fall below half of it somewhere.
2. **Lines.**  A Hough transform of the ridge points (angle step 0.5 deg,
   offset step one spacing) finds straight bands one at a time, strongest
   first; each takes the points within 1.5 spacings of its line, one per
   row, and its neighbourhood in (angle, offset) is suppressed.  Crossing
   bands are found as separate lines, and the points where they cross
   belong to both.
3. **Measures.**  Lines with at least ``min_rows`` points are kept.  A
   least-squares line ``x = a + b y`` gives the inclination to the
   horizontal, ``atan(1 / |b|)``; rows whose ridge is more than 1.5 times
   the band's median width (where two bands merge), and points that lie
   on two lines, are left out of the fit and of the width.  Each line's
   points are re-selected about its own fit (a few sweeps), so that
   mirror-image bands measure alike.  The start point is the band's end
   nearest the top or bottom face; ``axis_y`` is the height at which the
   fitted line meets x = 0 (the symmetry axis of a half sample).  The
   width is the full width at half maximum of the field across the band:
   the horizontal half-maximum width on each row, by linear interpolation,
   times ``sin(inclination)``; the median over the band's rows.  The peak
   is the band's largest value.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr


@dataclass
class Band:
    start_x: float
    start_y: float
    end_x: float
    end_y: float
    inclination_deg: float
    width_m: float
    width_spacings: float
    peak: float
    rows: int
    axis_y: float = float("nan")


def _lattice(x, y, values):
    xs, ys = np.unique(np.round(x, 12)), np.unique(np.round(y, 12))
    grid = np.full((ys.size, xs.size), np.nan)
    grid[np.searchsorted(ys, np.round(y, 12)), np.searchsorted(xs, np.round(x, 12))] = values
    return xs, ys, grid


def _row_peaks(row, level):
    """Local maxima above ``level`` that stand out of the row: the field
    falls below half the peak somewhere on the row (a ridge, not a slope)."""
    n = row.size
    out = []
    floor = np.min(row)
    for i in range(n):
        left = row[i - 1] if i > 0 else -np.inf
        right = row[i + 1] if i < n - 1 else -np.inf
        if row[i] >= level and row[i] > left and row[i] >= right and floor < 0.5 * row[i]:
            out.append(i)
    return out


def _half_width(row, i, xs):
    """Full width at half maximum of the peak at index i along the row."""
    half = 0.5 * row[i]
    j = i
    while j > 0 and row[j - 1] > half:
        j -= 1
    k = i
    while k < row.size - 1 and row[k + 1] > half:
        k += 1
    cut_left, cut_right = j == 0, k == row.size - 1
    if cut_left and cut_right:
        return float(xs[-1] - xs[0])
    left = xs[0] if cut_left else \
        xs[j - 1] + (half - row[j - 1]) / (row[j] - row[j - 1]) * (xs[j] - xs[j - 1])
    right = xs[-1] if cut_right else \
        xs[k] + (row[k] - half) / (row[k] - row[k + 1]) * (xs[k + 1] - xs[k])
    # a band cut by a side of the body (or a symmetry axis) is measured on
    # its visible half
    if cut_left:
        return 2.0 * (right - xs[i])
    if cut_right:
        return 2.0 * (xs[i] - left)
    return right - left


def _nearest_per_row(dist, rows, tol):
    """Indices of the points within ``tol`` of a line, one per row (the
    nearest): a band crosses each row once."""
    near = dist <= tol
    out = []
    for r in np.unique(rows[near]):
        cand = np.flatnonzero(near & (rows == r))
        out.append(cand[np.argmin(dist[cand])])
    return np.array(out, dtype=int)


def _refine(pts, rows, inl, h, tol=1.5, sweeps=3):
    """Re-select a line's points about its least-squares fit ``x = a + b y``
    rather than about the Hough cell, whose offset bins are not mirror
    symmetric; a few sweeps make mirror-image bands measure alike."""
    for _ in range(sweeps):
        if len(inl) < 3:
            break
        b, a = np.polyfit(pts[inl, 1], pts[inl, 0], 1)
        # horizontal distance times cos(angle) = distance normal to the line
        dist = np.abs(pts[:, 0] - (a + b * pts[:, 1])) / np.hypot(1.0, b)
        new = _nearest_per_row(dist, rows, tol * h)
        if np.array_equal(new, inl):
            break
        inl = new
    return inl


def find_bands(x, y, values, threshold=0.5, min_rows=6):
    """Bands in a field on a rectangular lattice; returns a list of :class:`Band`."""
    xs, ys, grid = _lattice(np.asarray(x), np.asarray(y), np.asarray(values))
    h = float(np.min(np.diff(xs)))
    scale = np.nanpercentile(grid, 99)
    # 1. ridge points: interior row maxima above the threshold
    pts, rows, vals = [], [], []
    for j, yv in enumerate(ys):
        row = grid[j]
        level = max(threshold * np.max(row), 0.1 * scale)
        for i in _row_peaks(row, level):
            if 0 < i < row.size - 1:
                pts.append((xs[i], yv))
                rows.append(j)
                vals.append(row[i])
    if len(pts) < min_rows:
        return []
    pts, rows, vals = np.array(pts), np.array(rows), np.array(vals)
    # 2. straight lines through the ridge points (Hough transform): a line at
    # angle theta to the horizontal has normal offset rho = -x sin + y cos
    thetas = np.radians(np.arange(5.0, 175.0, 0.5))
    rho = -np.outer(pts[:, 0], np.sin(thetas)) + np.outer(pts[:, 1], np.cos(thetas))
    rho_bins = np.arange(rho.min() - h, rho.max() + 2 * h, h)
    acc = np.zeros((thetas.size, rho_bins.size))
    for t in range(thetas.size):
        k = np.clip(np.searchsorted(rho_bins, rho[:, t]), 0, rho_bins.size - 1)
        np.add.at(acc[t], k, 1.0)
    lines = []
    taken = np.zeros(len(pts), dtype=bool)
    while True:
        t, k = np.unravel_index(np.argmax(acc), acc.shape)
        if acc[t, k] < min_rows:
            break
        # points already on a stronger line stay available: where two bands
        # cross, the crossing belongs to both (taking it from the weaker one
        # makes the measurement of mirror-image bands asymmetric)
        inl = _nearest_per_row(np.abs(rho[:, t] - rho_bins[k]), rows, 1.5 * h)
        inl = _refine(pts, rows, inl, h)
        if len(inl) >= min_rows:
            lines.append(np.array(inl))
            taken[inl] = True
        # suppress this line and its neighbours in (theta, rho)
        dt = int(round(np.radians(8.0) / (thetas[1] - thetas[0])))
        acc[max(t - dt, 0):t + dt + 1, max(k - 3, 0):k + 4] = 0.0
        # remove the votes of the points now taken
        for q in np.flatnonzero(taken):
            for tt in range(thetas.size):
                kk = min(np.searchsorted(rho_bins, rho[q, tt]), rho_bins.size - 1)
                acc[tt, kk] = max(acc[tt, kk] - 1.0, 0.0)
    # 3. measures
    bands = []
    mid = 0.5 * (ys[0] + ys[-1])
    shared = np.bincount(np.concatenate(lines), minlength=len(pts)) > 1 if lines \
        else np.zeros(len(pts), dtype=bool)
    for inl in lines:
        p = pts[inl]
        order = np.argsort(p[:, 1])
        p, r, own = p[order], rows[inl][order], ~shared[inl][order]
        widths = np.array([_half_width(grid[j], int(np.argmin(abs(xs - px))), xs)
                           for (px, _), j in zip(p, r)])
        # rows where two bands merge (a crossing, or bands meeting) show one
        # wide ridge, and points on two lines belong to neither alone: leave
        # them out of the line fit and the width
        clean = (widths <= 1.5 * np.median(widths)) & own
        if clean.sum() < 3:
            clean[:] = True
        slope, icpt = np.polyfit(p[clean, 1], p[clean, 0], 1)
        incl = float(np.degrees(np.arctan2(1.0, abs(slope))))
        ends = p[[0, -1]]
        start, end = (ends[0], ends[1]) if abs(ends[0, 1] - mid) >= abs(ends[1, 1] - mid) \
            else (ends[1], ends[0])
        width = float(np.median(widths[clean])) * np.sin(np.radians(incl))
        peak = float(np.max(vals[inl]))
        axis_y = float(-icpt / slope) if slope != 0.0 else float("nan")
        bands.append(Band(float(start[0]), float(start[1]), float(end[0]), float(end[1]), incl,
                          width, width / h, peak, len(p), axis_y))
    return sorted(bands, key=lambda b: (b.start_y, b.start_x))


def bands_of_result(path, var="ebar_vp", time=None, **kw):
    """Bands in the ``fields`` group of a result file, at the last snapshot by default."""
    from .recorder import snapshot

    with xr.open_dataset(path, group="fields", engine="netcdf4") as ds:
        snap = snapshot(ds, time, path).load()
    if var not in snap:
        raise KeyError(f"{path}: no field {var!r}")
    if "y" not in snap.coords:
        raise ValueError(f"{path}: band measurement needs a 2D result")
    return find_bands(snap["x"].values, snap["y"].values, snap[var].values, **kw)


def table(bands) -> str:
    lines = [f"{'band':>4} {'start x':>8} {'start y':>8} {'end x':>7} {'end y':>7} "
             f"{'incl. [deg]':>11} {'width [m]':>9} {'[spacings]':>10} {'peak':>7}"]
    for k, b in enumerate(bands, 1):
        lines.append(f"{k:>4} {b.start_x:>8.3f} {b.start_y:>8.3f} {b.end_x:>7.3f} {b.end_y:>7.3f} "
                     f"{b.inclination_deg:>11.1f} {b.width_m:>9.4f} {b.width_spacings:>10.1f} "
                     f"{b.peak:>7.3f}")
    return "\n".join(lines)


__all__ = ["Band", "find_bands", "bands_of_result", "table", "asdict"]
