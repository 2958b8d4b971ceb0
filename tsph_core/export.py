"""ParaView output: a result's field snapshots as a VTK XML time series.

``export_vtu(result, out_dir)`` writes one ``.vtu`` (VTK XML unstructured
grid) per snapshot and a ``.pvd`` collection with the snapshot times, which
ParaView opens as one time series.  The real particles are the points, at
their reference positions (ParaView's "Warp by vector" on the displacement
draws the deformed body); in 2D the lattice is the cells, quads (VTK type
9) joining neighbouring particles, so that ParaView draws surfaces and
contours; in 1D segments (type 3).  Every recorded field and state
variable is point data under its own name, in float64.

The files are written here, not through meshio or VTK: the format is a
short, documented XML with base64 arrays (VTK file formats, "XML File
Formats", uncompressed binary with a UInt64 header), which keeps both out
of the runtime dependencies; tests/test_export.py reads them back with
meshio, an independent reader.
"""
from __future__ import annotations

import base64
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .recorder import open_result

VTK_LINE, VTK_QUAD = 3, 9


def lattice_cells(x: np.ndarray, y: np.ndarray | None) -> tuple[np.ndarray, int]:
    """Cells joining the lattice's neighbouring particles: ``(connectivity, type)``,
    connectivity ``(ncells, 4)`` quads counter-clockwise in 2D, ``(ncells, 2)``
    segments in 1D.  The lattice is recovered from the reference positions."""
    if y is None:
        order = np.argsort(x)
        return np.column_stack([order[:-1], order[1:]]), VTK_LINE
    xs, i = np.unique(np.round(x, 12), return_inverse=True)
    ys, j = np.unique(np.round(y, 12), return_inverse=True)
    index = np.full((ys.size, xs.size), -1)
    index[j, i] = np.arange(x.size)
    if (index < 0).any():
        raise ValueError("the particles do not fill a rectangular lattice")
    a, b = index[:-1, :-1], index[:-1, 1:]
    c, d = index[1:, 1:], index[1:, :-1]
    return np.column_stack([a.ravel(), b.ravel(), c.ravel(), d.ravel()]), VTK_QUAD


def _array(values: np.ndarray, name: str | None = None, components: int = 1) -> str:
    """A DataArray in VTK's inline binary format: base64 of a UInt64 byte
    count, then base64 of the little-endian data."""
    kind = {"f": "Float64", "i": "Int64", "u": "UInt8"}[values.dtype.kind]
    data = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("<")).tobytes()
    header = np.array([len(data)], dtype="<u8").tobytes()
    encoded = base64.b64encode(header).decode() + base64.b64encode(data).decode()
    named = f" Name={quoteattr(name)}" if name else ""
    vector = f' NumberOfComponents="{components}"' if components > 1 else ""
    return f'<DataArray type="{kind}"{named}{vector} format="binary">{encoded}</DataArray>'



def write_vtu(path, points: np.ndarray, cells: np.ndarray, cell_type: int,
              point_data: dict[str, np.ndarray]) -> None:
    """One VTK XML unstructured grid: ``points`` (n, 3), ``cells`` (m, k)."""
    n, m = points.shape[0], cells.shape[0]
    offsets = np.arange(1, m + 1, dtype=np.int64) * cells.shape[1]
    data = "".join(_array(np.asarray(v, dtype=np.float64), k) for k, v in point_data.items())
    Path(path).write_text(
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n<UnstructuredGrid>\n'
        f'<Piece NumberOfPoints="{n}" NumberOfCells="{m}">\n'
        f"<PointData>{data}</PointData>\n"
        f"<Points>{_array(points.astype(np.float64), components=3)}</Points>\n"
        "<Cells>"
        f"{_array(cells.astype(np.int64).ravel(), 'connectivity')}"
        f"{_array(offsets, 'offsets')}"
        f"{_array(np.full(m, cell_type, dtype=np.uint8), 'types')}"
        "</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")


def export_vtu(result, out_dir=None) -> Path:
    """Write the field snapshots of ``result`` as ``DIR/NAME_NNNN.vtu`` and
    ``DIR/NAME.pvd`` (default DIR: beside the result); returns the ``.pvd``."""
    result = Path(result)
    out = Path(out_dir) if out_dir else result.parent
    out.mkdir(parents=True, exist_ok=True)
    with open_result(result) as tree:
        ds = tree["fields"].ds.load()
    if ds.sizes["time"] == 0:
        raise ValueError(f"{result}: no complete snapshot to export")
    x = ds["x"].values
    y = ds["y"].values if "y" in ds.coords else None
    cells, cell_type = lattice_cells(x, y)
    points = np.column_stack([x, np.zeros_like(x) if y is None else y, np.zeros_like(x)])
    names = [v for v in ds.data_vars if ds[v].dims == ("time", "particle")]
    stem = result.stem
    entries = []
    for k, t in enumerate(ds["time"].values):
        name = f"{stem}_{k:04d}.vtu"
        write_vtu(out / name, points, cells, cell_type,
                  {v: ds[v].values[k] for v in names})
        entries.append(f'<DataSet timestep="{float(t)!r}" part="0" file={quoteattr(name)}/>')
    pvd = out / f"{stem}.pvd"
    pvd.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0">\n'
                   "<Collection>\n" + "\n".join(entries) + "\n</Collection>\n</VTKFile>\n")
    return pvd
