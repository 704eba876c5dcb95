"""Precomputed tables behind ``ContactModel``'s fast trilinear lookups (private; ARCHITECTURE §2 "Compliant contact").

``map_coordinates(order=1)`` costs ~45 ns per point (measured), too much for ~6,000 samples per 1 ms step. Here
each grid cell stores the 8 coefficients of its trilinear interpolant of the *penetration* (−distance) (~2×
cheaper on the 6,000-sample benchmark, benchmarks/contact_eval.py),

    p(fx, fy, fz) = c0 + c1 fx + c2 fy + c3 fz + c4 fx fy + c5 fx fz + c6 fy fz + c7 fx fy fz,

so a lookup is one 64-byte row gather and 14 element-wise operations. Cells are indexed in a *shifted* index space
(grid index + 1) with one ring of sentinel cells that read −``OUTSIDE_DISTANCE_M`` (not penetrating), so any
clipped cell index is valid and off-grid points need no mask. Like ``map_coordinates(mode="constant")`` a point
is off-grid when any index is < 0 or > n − 1, except that a point exactly on a grid's upper face (index n − 1)
reads off-grid here instead of the face value (≥ the padding away from the surface, never penetrating).

Candidate culling needs a *conservative* test that a sample cannot penetrate: ``clearance`` holds, for every node,
the exact distance (in cells) to the union of the closed "danger" cells (cells with a corner closer than
``DANGER_TOLERANCE_M`` to or behind the surface — only there can the interpolant be ≤ 0). Trilinear values are
convex combinations of corner values, so a point outside every danger cell reads ≥ the tolerance (> round-off)
and does not penetrate; masked nodes (``OUTSIDE_DISTANCE_M``) and jumps at the band of open surfaces are handled
by the same rule, with no Lipschitz assumption on the grid.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

from sim.contact.sdf import OUTSIDE_DISTANCE_M, FloatArray, SignedDistanceGrid

__all__ = [
    "DANGER_TOLERANCE_M",
    "GridTables",
    "cell_gradients",
    "clip_cells",
    "corner_offsets",
    "evaluate_cells",
    "grid_tables",
    "penetration",
]

DANGER_TOLERANCE_M = 1e-9
"""A cell is "danger" when a corner distance is below this; far above the ~1e-15 m round-off of an evaluation."""

# Corner order of the cell coefficients (di, dj, dl) and their monomials: see the module docstring.
_CORNERS = [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]


@dataclass(frozen=True, eq=False)
class GridTables:
    """Lookup tables of one ``SignedDistanceGrid`` (shared by every ``ContactModel`` using the grid).

    Attributes:
        shape: nodes per axis (nx, ny, nz).
        cells: ((nx+1)(ny+1)(nz+1), 8) penetration coefficients per shifted cell (c0..c7, see module doc).
        cell_strides: (3,) float row strides of ``cells`` per shifted axis index.
        gradient_nodes: (3, nx·ny·nz) the grid's gradient field, flattened (a view; for the lumped normal).
        gradient_rows: (nx·ny·nz, 3) the same, node-major (one cache line per node for the compiled lookups).
        node_strides: (3,) int node strides (ny·nz, nz, 1).
        clearance: (nx·ny·nz,) distance in cells from each node to the nearest danger cell (inf if none).
    """

    shape: tuple[int, int, int]
    cells: FloatArray
    cell_strides: FloatArray
    gradient_nodes: FloatArray
    gradient_rows: FloatArray
    node_strides: NDArray[np.intp]
    clearance: FloatArray


_CACHE: weakref.WeakKeyDictionary[SignedDistanceGrid, GridTables] = weakref.WeakKeyDictionary()


def grid_tables(grid: SignedDistanceGrid) -> GridTables:
    """The tables of ``grid``, built on first use (~0.1 s for 360k nodes) and cached while the grid lives."""
    tables = _CACHE.get(grid)
    if tables is None:
        tables = _build(grid)
        _CACHE[grid] = tables
    return tables


def _build(grid: SignedDistanceGrid) -> GridTables:
    distance = np.asarray(grid.distance_m, dtype=np.float64)
    nx, ny, nz = distance.shape
    if min(nx, ny, nz) < 2:
        raise ValueError(f"grid needs at least 2 nodes per axis, got shape {distance.shape}")
    pen = -distance
    corner = {
        (i, j, k): pen[i : nx - 1 + i, j : ny - 1 + j, k : nz - 1 + k] for (i, j, k) in _CORNERS
    }
    c000, c001, c010, c011 = corner[0, 0, 0], corner[0, 0, 1], corner[0, 1, 0], corner[0, 1, 1]
    c100, c101, c110, c111 = corner[1, 0, 0], corner[1, 0, 1], corner[1, 1, 0], corner[1, 1, 1]
    cells = np.zeros((nx + 1, ny + 1, nz + 1, 8))
    cells[..., 0] = -OUTSIDE_DISTANCE_M
    inner = cells[1:nx, 1:ny, 1:nz]
    inner[..., 0] = c000
    inner[..., 1] = c100 - c000
    inner[..., 2] = c010 - c000
    inner[..., 3] = c001 - c000
    inner[..., 4] = c110 - c100 - c010 + c000
    inner[..., 5] = c101 - c100 - c001 + c000
    inner[..., 6] = c011 - c010 - c001 + c000
    inner[..., 7] = c111 - c110 - c101 - c011 + c100 + c010 + c001 - c000

    # Danger cells: a corner within the tolerance of (or behind) the surface. Their corner nodes are the
    # nearest points of those closed cells to any node, so a node EDT to them is the distance to the cells.
    near = distance < DANGER_TOLERANCE_M
    danger_cell = np.zeros((nx - 1, ny - 1, nz - 1), dtype=bool)
    for i, j, k in _CORNERS:
        danger_cell |= near[i : nx - 1 + i, j : ny - 1 + j, k : nz - 1 + k]
    danger_node = np.zeros_like(near)
    for i, j, k in _CORNERS:
        danger_node[i : nx - 1 + i, j : ny - 1 + j, k : nz - 1 + k] |= danger_cell
    if danger_node.any():
        clearance = np.asarray(distance_transform_edt(~danger_node), dtype=np.float64).ravel()
    else:
        clearance = np.full(nx * ny * nz, np.inf)

    gradient = np.asarray(grid.gradient, dtype=np.float64)
    return GridTables(
        shape=(nx, ny, nz),
        cells=cells.reshape(-1, 8),
        cell_strides=np.array([(ny + 1) * (nz + 1), nz + 1, 1], dtype=np.float64),
        gradient_nodes=gradient.reshape(3, -1),
        gradient_rows=np.ascontiguousarray(gradient.reshape(3, -1).T),
        node_strides=np.array([ny * nz, nz, 1], dtype=np.intp),
        clearance=clearance,
    )


def corner_offsets(node_strides: NDArray[np.intp]) -> NDArray[np.intp]:
    """(8,) node-index offsets of a cell's corners, corner (i, j, k) at position 4i + 2j + k."""
    return np.array([i * node_strides[0] + j * node_strides[1] + k for (i, j, k) in _CORNERS], dtype=np.intp)


def clip_cells(index: FloatArray, upper: FloatArray | float) -> FloatArray:
    """Clip integral ``index`` in place to [0, upper]; NaN (a NaN pose) becomes 0, the sentinel, silently."""
    np.fmax(index, 0.0, out=index)
    np.fmin(index, upper, out=index)
    return index


def evaluate_cells(cells: FloatArray, row: FloatArray, fraction: FloatArray) -> FloatArray:
    """Penetration (m) from the cell table rows ``row`` (float, (n,)) at in-cell ``fraction`` (3, n).

    Element-wise only — a sample's value does not depend on which others are evaluated with it.
    """
    c = np.take(cells, row.astype(np.intp), axis=0, mode="clip")
    fx, fy, fz = fraction
    # c0 + c1 fx + c2 fy + c3 fz + c4 fx fy + c5 fx fz + c6 fy fz + c7 fx fy fz, nested (14 operations).
    low = c[:, 3] * fz
    low += c[:, 0]
    t = c[:, 6] * fz
    t += c[:, 2]
    t *= fy
    low += t
    high = c[:, 5] * fz
    high += c[:, 1]
    t = c[:, 7] * fz
    t += c[:, 4]
    t *= fy
    high += t
    high *= fx
    low += high
    return low


def cell_gradients(cells: FloatArray, row: FloatArray, fraction: FloatArray) -> FloatArray:
    """(3, n) gradient of the trilinear *distance* (−penetration) of the cells ``row`` at in-cell ``fraction``
    (3, n), per index unit: the derivative of what :func:`evaluate_cells` evaluates."""
    c = np.take(cells, row.astype(np.intp), axis=0, mode="clip")
    fx, fy, fz = fraction
    return -np.stack(
        [
            c[:, 1] + c[:, 4] * fy + c[:, 5] * fz + c[:, 7] * fy * fz,
            c[:, 2] + c[:, 4] * fx + c[:, 6] * fz + c[:, 7] * fx * fz,
            c[:, 3] + c[:, 5] * fx + c[:, 6] * fy + c[:, 7] * fx * fy,
        ]
    )


def penetration(tables: GridTables, index: FloatArray) -> FloatArray:
    """−(trilinear signed distance) at (3, n) fractional grid indices of one grid, m (see the module doc)."""
    shifted = index + 1.0
    cell = np.floor(shifted)
    fraction = shifted - cell
    clip_cells(cell, np.array(tables.shape, dtype=np.float64)[:, None])
    return evaluate_cells(tables.cells, tables.cell_strides @ cell, fraction)
