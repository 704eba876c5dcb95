"""Compiled (numba) inner loops of the contact lookups (private; ARCHITECTURE §2 "Compliant contact").

The NumPy paths in ``sim.contact.patches`` and ``sim.model.meniscus_qs`` stay the reference: every kernel here
computes the same quantities (same trilinear tables of ``sim.contact._lookup``, same clipping, same reductions)
and a test compares the two to round-off. Why compiled: a 1 ms knee step evaluates ~4,400 contact samples in
~40 small patches; in NumPy each patch costs tens of array operations of ~1–5 µs overhead each, which, not the
arithmetic, was ~2 ms of the step (*measured*, benchmarks/knee_step.py). One loop over the samples costs
~20 ns per sample.

Index conventions as ``sim.contact._lookup``: a grid's *shifted* fractional index is (x − origin) / h + 1; cell
(i, j, l) of the shifted space has row ``base + i sᵢ + j sⱼ + l sₗ`` of the combined cell table; cell indices are
clipped to [0, n] per axis (NaN → 0), which lands off-grid points on the sentinel ring (no penetration).

Kernels are compiled on first call and cached on disk (``cache=True``: ``NUMBA_CACHE_DIR`` or ``__pycache__``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["affine_maps", "element_contacts", "lumped_forces", "lumped_sums", "lumped_sums_culled"]


@njit(cache=True, inline="always")
def _clip_cell(value: float, upper: float) -> float:
    """Cell index clipped to [0, upper]; NaN → 0 (the sentinel), as ``_lookup.clip_cells``."""
    if value >= upper:
        return upper
    if value >= 0.0:
        return value
    return 0.0


@njit(cache=True, inline="always")
def _cell(
    base: float, strides: np.ndarray, upper: np.ndarray, u0: float, u1: float, u2: float
) -> tuple[int, float, float, float]:
    """(row of the cell table, in-cell fractions fx, fy, fz) of shifted fractional index (u0, u1, u2)."""
    c0 = math.floor(u0)
    c1 = math.floor(u1)
    c2 = math.floor(u2)
    row = int(
        base
        + strides[0] * _clip_cell(c0, upper[0])
        + strides[1] * _clip_cell(c1, upper[1])
        + strides[2] * _clip_cell(c2, upper[2])
    )
    return row, u0 - c0, u1 - c1, u2 - c2


@njit(cache=True, inline="always")
def _penetration(
    cells: np.ndarray, base: float, strides: np.ndarray, upper: np.ndarray, u0: float, u1: float, u2: float
) -> float:
    """Trilinear penetration (m) at shifted fractional index (u0, u1, u2) of one grid (``_lookup.penetration``)."""
    row, fx, fy, fz = _cell(base, strides, upper, u0, u1, u2)
    c = cells[row]
    low = c[0] + c[3] * fz + (c[2] + c[6] * fz) * fy
    high = (c[1] + c[5] * fz + (c[4] + c[7] * fz) * fy) * fx
    return low + high


@njit(cache=True, inline="always")
def _distance_gradient(
    cells: np.ndarray, base: float, strides: np.ndarray, upper: np.ndarray, u0: float, u1: float, u2: float
) -> tuple[float, float, float]:
    """Gradient of the cell's trilinear *distance* (−penetration) at shifted index (u0, u1, u2), per index unit
    (``_lookup.cell_gradients``): the derivative of the interpolant ``_penetration`` evaluates, so δ̇ from it is
    the time derivative of the penetration read."""
    row, fx, fy, fz = _cell(base, strides, upper, u0, u1, u2)
    c = cells[row]
    return (
        -(c[1] + c[4] * fy + c[5] * fz + c[7] * fy * fz),
        -(c[2] + c[4] * fx + c[6] * fz + c[7] * fx * fz),
        -(c[3] + c[5] * fx + c[6] * fy + c[7] * fx * fy),
    )


@njit(cache=True, inline="always")
def _gradient(
    nodes: np.ndarray,
    base: int,
    shape: np.ndarray,
    strides: np.ndarray,
    g0: float,
    g1: float,
    g2: float,
    zero_off_grid: bool,
) -> tuple[float, float, float]:
    """Trilinear gradient field (``nodes`` (n, 3), node-major) at (unshifted) fractional node index g.

    ``zero_off_grid``: zero outside [0, n − 1] per axis (``grid.gradient_at``, ``map_coordinates`` with
    ``mode="constant"``); else the cell is clipped into the grid and extrapolated
    (``ContactModel._gradient_columns``; lumped centroids lie inside their grid anyway).
    """
    if zero_off_grid and not (0.0 <= g0 <= shape[0] - 1 and 0.0 <= g1 <= shape[1] - 1 and 0.0 <= g2 <= shape[2] - 1):
        return 0.0, 0.0, 0.0
    i = int(min(max(math.floor(g0), 0.0), shape[0] - 2.0))
    j = int(min(max(math.floor(g1), 0.0), shape[1] - 2.0))
    k = int(min(max(math.floor(g2), 0.0), shape[2] - 2.0))
    fx = g0 - i
    fy = g1 - j
    fz = g2 - k
    out0 = 0.0
    out1 = 0.0
    out2 = 0.0
    for di in range(2):
        wx = fx if di else 1.0 - fx
        for dj in range(2):
            wy = fy if dj else 1.0 - fy
            for dk in range(2):
                w = wx * wy * (fz if dk else 1.0 - fz)
                node = base + (i + di) * strides[0] + (j + dj) * strides[1] + (k + dk) * strides[2]
                out0 += w * nodes[node, 0]
                out1 += w * nodes[node, 1]
                out2 += w * nodes[node, 2]
    return out0, out1, out2


@njit(cache=True, inline="always")
def _grid_index(a: np.ndarray, points: np.ndarray, s: int) -> tuple[float, float, float]:
    """Shifted grid index a · [points[s], 1] of sample s under the (3, 4) map a."""
    x = points[s, 0]
    y = points[s, 1]
    z = points[s, 2]
    return (
        a[0, 0] * x + a[0, 1] * y + a[0, 2] * z + a[0, 3],
        a[1, 0] * x + a[1, 1] * y + a[1, 2] * z + a[1, 3],
        a[2, 0] * x + a[2, 1] * y + a[2, 2] * z + a[2, 3],
    )


@njit(cache=True, inline="always")
def _patch_sums(
    p: int,
    a: np.ndarray,
    points: np.ndarray,
    patch_start: np.ndarray,
    cells: np.ndarray,
    cell_base: np.ndarray,
    cell_strides: np.ndarray,
    cell_upper: np.ndarray,
    candidate: np.ndarray,
    only_candidates: bool,
    sums: np.ndarray,
    delta: np.ndarray,
) -> int:
    """Σw, Σw·u, the deepest sample's u, Σw·n̂ (n̂ the unit gradient of the cell's trilinear distance at the
    sample), the deepest sample's n̂ and max w of patch p over its samples (only the flagged ones if
    ``only_candidates``), written to ``sums[:, p]`` (rows 0, 1–3, 4–6, 7–9, 10–12) and ``delta[p]``; returns the
    number of samples looked up."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    deepest = 0.0
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    n0 = 0.0
    n1 = 0.0
    n2 = 0.0
    e0 = 0.0
    e1 = 0.0
    e2 = 0.0
    looked_up = 0
    for s in range(patch_start[p], patch_start[p + 1]):
        if only_candidates and not candidate[s]:
            continue
        looked_up += 1
        u0, u1, u2 = _grid_index(a, points, s)
        w = _penetration(cells, cell_base[p], cell_strides[p], cell_upper[p], u0, u1, u2)
        if w > 0.0:
            s0 += w
            s1 += w * u0
            s2 += w * u1
            s3 += w * u2
            g0, g1, g2 = _distance_gradient(cells, cell_base[p], cell_strides[p], cell_upper[p], u0, u1, u2)
            inv = 1.0 / max(math.sqrt(g0 * g0 + g1 * g1 + g2 * g2), 1e-300)
            n0 += w * inv * g0
            n1 += w * inv * g1
            n2 += w * inv * g2
            if w > deepest:
                deepest = w
                d0 = u0
                d1 = u1
                d2 = u2
                e0 = inv * g0
                e1 = inv * g1
                e2 = inv * g2
    for i, value in enumerate((s0, s1, s2, s3, d0, d1, d2, n0, n1, n2, e0, e1, e2)):
        sums[i, p] = value
    delta[p] = deepest
    return looked_up


@njit(cache=True)
def lumped_sums(
    affine: np.ndarray,
    points: np.ndarray,
    patch_start: np.ndarray,
    cells: np.ndarray,
    cell_base: np.ndarray,
    cell_strides: np.ndarray,
    cell_upper: np.ndarray,
    sums: np.ndarray,
    delta: np.ndarray,
) -> None:
    """Per patch p: Σw, Σw·u (u the shifted index), the deepest sample's u, Σw·n̂ and the deepest sample's n̂ (n̂
    the unit gradient of the cell's trilinear distance) into ``sums`` (13, P) and δ = max w into ``delta`` (P,).

    Args:
        affine: (P, 3, 4) body-A point (m) → shifted grid index of the patch's grid, per patch.
        points: (S, 3) samples in body A's frame, m, grouped by patch.
        patch_start: (P + 1,) first sample of each patch, and S.
        cells: (rows, 8) combined cell-coefficient table of all grids.
        cell_base: (P,) first row of each patch's grid; cell_strides (P, 3); cell_upper (P, 3) = grid shape.
    """
    no_flags = np.zeros(0, dtype=np.bool_)
    for p in range(affine.shape[0]):
        _patch_sums(
            p, affine[p], points, patch_start, cells, cell_base, cell_strides, cell_upper, no_flags, False, sums, delta
        )


@njit(cache=True)
def lumped_sums_culled(
    affine: np.ndarray,
    reference: np.ndarray,
    radius: np.ndarray,
    move_limit: np.ndarray,
    points: np.ndarray,
    patch_start: np.ndarray,
    cells: np.ndarray,
    cell_base: np.ndarray,
    cell_strides: np.ndarray,
    cell_upper: np.ndarray,
    clearance: np.ndarray,
    node_base: np.ndarray,
    node_strides: np.ndarray,
    near_cells: np.ndarray,
    far_penetration: np.ndarray,
    candidate: np.ndarray,
    sums: np.ndarray,
    delta: np.ndarray,
) -> int:
    """:func:`lumped_sums` looking up only candidate samples (``ContactModel``'s culling, compiled).

    A patch whose transform moved a sample by up to its margin since its last full lookup (bound: translation +
    ‖ΔR‖_F × the largest sample radius, in cells; NaN reference = never looked up) is looked up in full, and its
    samples' candidate flags are renewed: a sample is a candidate when the clearance (cells to the nearest
    danger cell) of its nearest node is below ``near_cells`` (margin + √3/2) and, where the grid's trilinear field
    is L-Lipschitz (L from its node values) and the sample's margin ball lies inside the grid, its distance is at
    most L × margin (penetration ≥ ``far_penetration``: a sample farther than that cannot reach the surface before
    the next full lookup). Other patches look up their candidates only. Skipped samples provably read no
    penetration, so the sums equal :func:`lumped_sums`'s exactly (same order of addition).

    Args beyond :func:`lumped_sums`: reference (P, 3, 4) the affine maps of the last full lookups (updated);
    radius (P,) the largest sample distance from body A's origin, m; move_limit (P,) cells; clearance (nodes,)
        cells; node_base (P,), node_strides (P, 3) of each patch's grid; near_cells (P,); far_penetration (P,) m
        (−inf: no distance test); candidate (S,) flags (updated).

    Returns:
        the number of samples looked up.
    """
    looked_up = 0
    for p in range(affine.shape[0]):
        a = affine[p]
        rot = 0.0
        move = 0.0
        for i in range(3):
            for j in range(3):
                rot += (a[i, j] - reference[p, i, j]) ** 2
            move += (a[i, 3] - reference[p, i, 3]) ** 2
        bound = math.sqrt(rot) * radius[p] + math.sqrt(move)
        refresh = not (bound < move_limit[p])
        if refresh:
            for i in range(3):
                for j in range(4):
                    reference[p, i, j] = a[i, j]
            upper = cell_upper[p]
            for s in range(patch_start[p], patch_start[p + 1]):
                u0, u1, u2 = _grid_index(a, points, s)
                # nearest node of the unshifted index u − 1, clipped into the grid (shape − 1 = upper − 1)
                n0 = _clip_cell(math.floor(u0 - 0.5), upper[0] - 1.0)
                n1 = _clip_cell(math.floor(u1 - 0.5), upper[1] - 1.0)
                n2 = _clip_cell(math.floor(u2 - 0.5), upper[2] - 1.0)
                node = node_base[p] + int(n0) * node_strides[p, 0]
                node += int(n1) * node_strides[p, 1] + int(n2) * node_strides[p, 2]
                near = clearance[node] < near_cells[p]
                ball = move_limit[p] + 1.0  # cells: the margin ball, and the sentinel ring kept at a cell's distance
                inside = min(u0, u1, u2) >= 1.0 + ball
                inside = inside and u0 <= upper[0] - ball and u1 <= upper[1] - ball and u2 <= upper[2] - ball
                if near and inside:
                    w = _penetration(cells, cell_base[p], cell_strides[p], upper, u0, u1, u2)
                    near = w >= far_penetration[p]
                candidate[s] = near
        looked_up += _patch_sums(
            p, a, points, patch_start, cells, cell_base, cell_strides, cell_upper, candidate, not refresh, sums, delta
        )
    return looked_up


@njit(cache=True, inline="always")
def element_lever(
    px: float, py: float, pz: float, cx: float, cy: float, cz: float, nx: float, ny: float, nz: float
) -> tuple[float, float, float, float, float, float]:
    """g = [n, (p − c) × n] of a contact force along n at point p on an element whose centre is c (6,)."""
    ax = px - cx
    ay = py - cy
    az = pz - cz
    return (nx, ny, nz, ay * nz - az * ny, az * nx - ax * nz, ax * ny - ay * nx)


@njit(cache=True, inline="always")
def add_element_block(
    blocks: np.ndarray, el: int, k: float, g: tuple[float, float, float, float, float, float]
) -> None:
    """blocks[el] += k g gᵀ (the contact's rank-1 stiffness on its element, (6, 6))."""
    for i in range(6):
        for j in range(6):
            blocks[el, i, j] += k * g[i] * g[j]


@njit(cache=True)
def element_contacts(
    u: np.ndarray,
    rot: np.ndarray,
    com: np.ndarray,
    local: np.ndarray,
    starts: np.ndarray,
    to_grid: np.ndarray,
    origin: np.ndarray,
    inv_spacing: float,
    cells: np.ndarray,
    cell_strides: np.ndarray,
    shape: np.ndarray,
    gradient_nodes: np.ndarray,
    node_strides: np.ndarray,
    stiffness: float,
    exponent: float,
    gen: np.ndarray,
    blocks: np.ndarray,
    force: np.ndarray,
    slope: np.ndarray,
    point: np.ndarray,
    normal: np.ndarray,
    reference: np.ndarray,
    radius: np.ndarray,
    move_limit: float,
    reach_per_cell: float,
    slack: np.ndarray,
    damping: float,
    d_max: float,
    inv_dt: np.ndarray,
    depth_prev: np.ndarray,
    depth: np.ndarray,
    with_blocks: bool,
    clearance: np.ndarray,
    near_cells: float,
) -> int:
    """Lumped contact of every meniscus element against one grid (``QuasiStaticMenisci._contacts``, one patch).

    Per element e: samples p = com + t + R·local (tibia frame) go to the grid frame by ``to_grid``; δ = max
    penetration, point = penetration-weighted centroid, normal = the grid's distance gradient at that centroid
    (back in tibia axes, normalised; as the lumped cartilage patches of ``ContactModel``: one gradient lookup per
    element instead of one per penetrating sample, whose 8 scattered node reads dominated the lookup's memory
    traffic — *measured* 180 → 115 µs per evaluation of both menisci); the point is computed from the centroid
    grid index (the sample → index map is affine, composed once per element). F = k δ^e and dF/dδ = k e δ^(e−1);
    the generalised force F·g, g = [n, (point − c) × n], is added to ``gen[e]`` and the rank-1 stiffness
    dF/dδ·g gᵀ to ``blocks[e]``.

    Args:
        u: (N, 6) element displacements [t m, φ rad]; rot (N, 3, 3) their rotations; com (N, 3) rest COMs, m.
        local: (S, 3) samples about their element's rest COM, m, sorted by element; starts (N + 1,) per element.
        to_grid: (4, 4) tibia → grid-body transform (identity for a tibia-frame grid).
        origin (3,) m, inv_spacing 1/m, cells/cell_strides/shape/gradient_nodes/node_strides: the grid's tables
            (gradient_nodes node-major (n, 3): ``GridTables.gradient_rows``).
        stiffness: k in N/m^e; exponent: e.
        gen (N, 6), blocks (N, 6, 6): accumulated into. force, slope (N,), point, normal (N, 3): written
        (NaN point/normal out of contact).
        reference (N, 3, 4), radius (N,) m, move_limit cells, reach_per_cell m, slack (S,) m: exact culling per
            element and sample. An element whose sample → index map moved by B < ``move_limit`` cells since its
            last full lookup (``reference``, updated; NaN: never; B = ‖ΔM‖_F × radius + ‖Δt‖ bounds every
            sample's move) looks up only the samples whose ``slack`` (their distance from the surface at that
            full lookup, m; −inf: always look up) is at most ``reach_per_cell`` × B (+ round-off room):
            ``reach_per_cell`` = L·h, L the Lipschitz constant of the grid's trilinear field (inf: no distance
            culling), so a skipped sample's penetration is still ≤ −(slack − L·h·B) < 0. The bound grows with
            the move instead of being the margin's from the start, so just after a full lookup only samples
            about as close as the move look up again. And, needing no Lipschitz bound (grids with masked nodes):
            a sample whose nearest node has a ``clearance`` (cells to the nearest cell where the trilinear
            distance can be ≤ 0, ``sim.contact._lookup``; (nodes,)) of at least ``near_cells`` (margin + √3/2)
            stays out of every such cell until its element has moved by the margin (slack +inf). Skipped samples
            provably read no penetration (max(pen, 0) adds exact zeros): the result is the full lookup's, bit for
            bit.
        damping: B of eq 2-3, N·s/m, reached at d_max (m) through STEP(δ, 0, 0, d_max, B); inv_dt (1,): 1/Δt of
            the backward difference δ̇ = (δ − depth_prev) / Δt, 1/s (0: no damping, e.g. before the first step).
            The law is F = k δ^e + B(δ) δ̇, clipped at 0; its slope k e δ^(e−1) + B(δ)/Δt + B′(δ) δ̇ (≥ 0 in
            ``blocks``). depth (N,): written, each element's δ (0 out of contact), m.
        with_blocks: accumulate ``blocks`` (False: left untouched; a chord step that reuses its factor needs none).

    Returns:
        the number of samples looked up.
    """
    n = u.shape[0]
    ball = move_limit + 1.0
    rate_scale = inv_dt[0]  # cells: the margin ball, and the sentinel ring kept at a cell's distance
    upper = shape.astype(np.float64)
    r = to_grid
    m = np.empty((3, 4))
    h = 1.0 / inv_spacing
    looked_up = 0
    for el in range(n):
        cx = com[el, 0] + u[el, 0]
        cy = com[el, 1] + u[el, 1]
        cz = com[el, 2] + u[el, 2]
        # shifted grid index of sample l of this element: m[:, :3] l + m[:, 3], m = [Rg Re | Rg c + tg − origin] / h
        # (+ 1 on the offset: the shifted index); one 3×4 map per element, 9 multiply-adds per sample
        for i in range(3):
            for j in range(3):
                m[i, j] = (r[i, 0] * rot[el, 0, j] + r[i, 1] * rot[el, 1, j] + r[i, 2] * rot[el, 2, j]) * inv_spacing
            m[i, 3] = (r[i, 0] * cx + r[i, 1] * cy + r[i, 2] * cz + r[i, 3] - origin[i]) * inv_spacing + 1.0
        m00, m01, m02, m03 = m[0, 0], m[0, 1], m[0, 2], m[0, 3]
        m10, m11, m12, m13 = m[1, 0], m[1, 1], m[1, 2], m[1, 3]
        m20, m21, m22, m23 = m[2, 0], m[2, 1], m[2, 2], m[2, 3]
        turned = 0.0
        moved = 0.0
        for i in range(3):
            for j in range(3):
                turned += (m[i, j] - reference[el, i, j]) ** 2
            moved += (m[i, 3] - reference[el, i, 3]) ** 2
        bound = math.sqrt(turned) * radius[el] + math.sqrt(moved)
        refresh = not (bound < move_limit)
        if refresh:
            for i in range(3):
                for j in range(4):
                    reference[el, i, j] = m[i, j]
        reach = reach_per_cell * (bound + 1e-6) + 1e-9  # m; the room covers round-off in the bound and lookups
        wsum = 0.0
        deepest = 0.0
        q0 = 0.0
        q1 = 0.0
        q2 = 0.0
        for s in range(starts[el], starts[el + 1]):
            if not refresh and slack[s] > reach:
                continue
            looked_up += 1
            lx = local[s, 0]
            ly = local[s, 1]
            lz = local[s, 2]
            g0 = m00 * lx + m01 * ly + m02 * lz + m03
            g1 = m10 * lx + m11 * ly + m12 * lz + m13
            g2 = m20 * lx + m21 * ly + m22 * lz + m23
            pen = _penetration(cells, 0.0, cell_strides, upper, g0, g1, g2)
            if refresh:
                # nearest node of the unshifted index g − 1, clipped into the grid (as lumped_sums_culled)
                n0 = _clip_cell(math.floor(g0 - 0.5), upper[0] - 1.0)
                n1 = _clip_cell(math.floor(g1 - 0.5), upper[1] - 1.0)
                n2 = _clip_cell(math.floor(g2 - 0.5), upper[2] - 1.0)
                node = int(n0) * node_strides[0] + int(n1) * node_strides[1] + int(n2) * node_strides[2]
                # the move ball (and the sentinel ring a cell beyond it) inside the grid: the Lipschitz bound holds
                inside = min(g0, g1, g2) >= 1.0 + ball
                inside = inside and g0 <= upper[0] - ball and g1 <= upper[1] - ball and g2 <= upper[2] - ball
                if clearance[node] >= near_cells:
                    slack[s] = np.inf
                elif inside and reach_per_cell < np.inf:
                    slack[s] = -pen
                else:
                    slack[s] = -np.inf
            w = max(pen, 0.0)
            wsum += w
            q0 += w * g0
            q1 += w * g1
            q2 += w * g2
            deepest = max(deepest, w)
        if deepest > 0.0:
            c0 = q0 / wsum - 1.0
            c1 = q1 / wsum - 1.0
            c2 = q2 / wsum - 1.0
            d0, d1, d2 = _gradient(gradient_nodes, 0, shape, node_strides, c0, c1, c2, True)
            nx = r[0, 0] * d0 + r[1, 0] * d1 + r[2, 0] * d2
            ny = r[0, 1] * d0 + r[1, 1] * d1 + r[2, 1] * d2
            nz = r[0, 2] * d0 + r[1, 2] * d1 + r[2, 2] * d2
            # centroid back to the tibia frame: Rgᵀ (c h + origin − tg)
            v0 = c0 * h + origin[0] - r[0, 3]
            v1 = c1 * h + origin[1] - r[1, 3]
            v2 = c2 * h + origin[2] - r[2, 3]
            px = r[0, 0] * v0 + r[1, 0] * v1 + r[2, 0] * v2
            py = r[0, 1] * v0 + r[1, 1] * v1 + r[2, 1] * v2
            pz = r[0, 2] * v0 + r[1, 2] * v1 + r[2, 2] * v2
            length = math.sqrt(nx * nx + ny * ny + nz * nz)
            if length > 0.0:
                nx /= length
                ny /= length
                nz /= length
            power = deepest ** (exponent - 1.0)
            f = stiffness * deepest * power
            k = stiffness * exponent * power
            if damping > 0.0 and rate_scale > 0.0:
                sd = min(max(deepest / d_max, 0.0), 1.0)
                rate = (deepest - depth_prev[el]) * rate_scale
                b = damping * sd * sd * (3.0 - 2.0 * sd)
                f += b * rate
                k += b * rate_scale + 6.0 * damping * sd * (1.0 - sd) / d_max * rate
                if f < 0.0:  # separating faster than the spring pushes: no pull (eq 2-3 is compressive only)
                    f = 0.0
                    k = 0.0
                k = max(k, 0.0)
            g = element_lever(px, py, pz, cx, cy, cz, nx, ny, nz)
            for i in range(6):
                gen[el, i] += f * g[i]
            if with_blocks:
                add_element_block(blocks, el, k, g)
            force[el] = f
            slope[el] = k
            point[el, 0] = px
            point[el, 1] = py
            point[el, 2] = pz
            normal[el, 0] = nx
            normal[el, 1] = ny
            normal[el, 2] = nz
            depth[el] = deepest
        else:
            depth[el] = 0.0
            force[el] = 0.0
            slope[el] = 0.0
            for i in range(3):
                point[el, i] = np.nan
                normal[el, i] = np.nan
    return looked_up


@njit(cache=True, inline="always")
def _rotate(r: np.ndarray, x: float, y: float, z: float) -> tuple[float, float, float]:
    """The row-major 3 × 3 rotation ``r`` (9,) applied to (x, y, z)."""
    return (
        r[0] * x + r[1] * y + r[2] * z,
        r[3] * x + r[4] * y + r[5] * z,
        r[6] * x + r[7] * y + r[8] * z,
    )


@njit(cache=True)
def lumped_forces(
    sums: np.ndarray,
    delta: np.ndarray,
    caller: np.ndarray,
    body_a: np.ndarray,
    body_b: np.ndarray,
    rootid: np.ndarray,
    origin: np.ndarray,
    spacing: np.ndarray,
    grid_shape: np.ndarray,
    node_strides: np.ndarray,
    node_base: np.ndarray,
    gradient_nodes: np.ndarray,
    law: np.ndarray,
    xpos: np.ndarray,
    xmat: np.ndarray,
    xipos: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    out: np.ndarray,
    wrench: np.ndarray,
) -> None:
    """The lumped contact of every patch from its reductions (``ContactModel._lumped`` after the lookup).

    Per internal patch p (results at caller position ``caller[p]``): centroid index = Σw·u / Σw − 1 and normal = the
    penetration-weighted mean of the samples' unit gradients (body B frame, normalised), both to world: the force's
    point and direction. δ̇ is the rate of
    δ (the deepest sample's depth): −n_d·(v_A − v_B)(p_d) at the deepest sample p_d with the gradient n_d there, from
    ``cvel`` (rotation, translation about the root's subtree COM) — not the centroid's normal velocity, which reads
    tangential sliding over a curved patch as δ̇ (measured: −28 mm/s while δ grew at +12 mm/s, the eq 2-2 damper then
    cancelling the elastic force); eq 2-2/2-3 with law[p] = (k N/m^e, e, B N·s/m, d_max m).

    Args:
        sums: (13, P) Σw, Σw·u, the deepest sample's u, Σw·n̂, the deepest sample's n̂ from :func:`lumped_sums`;
            delta (P,) m.
        origin (P, 3) m, spacing (P,) m, grid_shape (P, 3), node_strides (P, 3), node_base (P,): the patch's grid;
            gradient_nodes (nodes, 3) node-major gradients of all grids.
        xpos, xmat (nbody, 9), xipos, cvel (nbody, 6), subtree_com: MuJoCo data arrays.
        out: (P, 14) written per caller patch: δ, δ̇, F, point (3), normal (3), dF/dδ, B(δ), in-contact flag,
            spare (2); NaN point/normal out of contact.
        wrench: (nbody, 6) force N and torque about each body's COM N·m, world; accumulated into (zero it first).
    """
    for p in range(delta.shape[0]):
        c = caller[p]
        d = delta[p]
        if not d > 0.0:
            for i in range(14):
                out[c, i] = 0.0
            for i in range(3, 9):
                out[c, i] = np.nan
            continue
        inv = 1.0 / max(sums[0, p], 1e-300)
        g0 = sums[1, p] * inv - 1.0
        g1 = sums[2, p] * inv - 1.0
        g2 = sums[3, p] * inv - 1.0
        # the force's direction: the penetration-weighted mean of the samples' unit distance gradients (the
        # gradient at the centroid, a chord point of a curved patch deeper than its samples, can point anywhere)
        n0, n1, n2 = sums[7, p], sums[8, p], sums[9, p]
        length = max(math.sqrt(n0 * n0 + n1 * n1 + n2 * n2), 1e-300)
        n0 /= length
        n1 /= length
        n2 /= length
        h = spacing[p]
        l0 = g0 * h + origin[p, 0]
        l1 = g1 * h + origin[p, 1]
        l2 = g2 * h + origin[p, 2]
        b = body_b[p]
        a = body_a[p]
        r = xmat[b]
        px, py, pz = _rotate(r, l0, l1, l2)
        px += xpos[b, 0]
        py += xpos[b, 1]
        pz += xpos[b, 2]
        nx, ny, nz = _rotate(r, n0, n1, n2)
        # δ̇ of δ = the deepest sample's depth: that sample's normal velocity, from its grid point and the unit
        # gradient of its cell's distance (the centroid's would read tangential sliding into δ̇ on a curved patch)
        q0 = sums[4, p] - 1.0
        q1 = sums[5, p] - 1.0
        q2 = sums[6, p] - 1.0
        m0, m1, m2 = sums[10, p], sums[11, p], sums[12, p]
        k0 = q0 * h + origin[p, 0]
        k1 = q1 * h + origin[p, 1]
        k2 = q2 * h + origin[p, 2]
        dx, dy, dz = _rotate(r, k0, k1, k2)
        dx += xpos[b, 0]
        dy += xpos[b, 1]
        dz += xpos[b, 2]
        mx, my, mz = _rotate(r, m0, m1, m2)
        # velocity of each body at that point: v + ω × (point − subtree_com[root])
        vn = 0.0
        for body, sign in ((a, 1.0), (b, -1.0)):
            root = rootid[body]
            wx, wy, wz = cvel[body, 0], cvel[body, 1], cvel[body, 2]
            rx = dx - subtree_com[root, 0]
            ry = dy - subtree_com[root, 1]
            rz = dz - subtree_com[root, 2]
            vx = cvel[body, 3] + wy * rz - wz * ry
            vy = cvel[body, 4] + wz * rx - wx * rz
            vz = cvel[body, 5] + wx * ry - wy * rx
            vn += sign * (mx * vx + my * vy + mz * vz)
        rate = -vn
        k, e, damping_max, dmax = law[p, 0], law[p, 1], law[p, 2], law[p, 3]
        power = d ** (e - 1.0)
        elastic = k * d * power
        s = min(max(d / dmax, 0.0), 1.0)
        damping = damping_max * s * s * (3.0 - 2.0 * s)
        total = elastic + damping * rate
        if total >= 0.0:
            force = total
            slope = k * e * power + 6.0 * damping_max * s * (1.0 - s) / dmax * rate
        else:
            force = 0.0
            slope = 0.0
        out[c, 0] = d
        out[c, 1] = rate
        out[c, 2] = force
        out[c, 3] = px
        out[c, 4] = py
        out[c, 5] = pz
        out[c, 6] = nx
        out[c, 7] = ny
        out[c, 8] = nz
        out[c, 9] = slope
        out[c, 10] = damping
        out[c, 11] = 1.0
        out[c, 12] = 0.0
        out[c, 13] = 0.0
        fx, fy, fz = force * nx, force * ny, force * nz
        for body, sign in ((a, 1.0), (b, -1.0)):
            if body == 0:
                continue  # the world takes no force
            ax = px - xipos[body, 0]
            ay = py - xipos[body, 1]
            az = pz - xipos[body, 2]
            wrench[body, 0] += sign * fx
            wrench[body, 1] += sign * fy
            wrench[body, 2] += sign * fz
            wrench[body, 3] += sign * (ay * fz - az * fy)
            wrench[body, 4] += sign * (az * fx - ax * fz)
            wrench[body, 5] += sign * (ax * fy - ay * fx)


@njit(cache=True)
def affine_maps(
    xpos: np.ndarray,
    xmat: np.ndarray,
    body_a: np.ndarray,
    body_b: np.ndarray,
    inv_spacing: np.ndarray,
    index_shift: np.ndarray,
    out: np.ndarray,
) -> None:
    """Per patch p the (3, 4) map from body-A points (m) to shifted grid indices of body B's grid:
    [Rbᵀ Ra | Rbᵀ (xa − xb)] / h + [0 | 1 − origin / h] (``ContactModel._transform``); xmat (nbody, 9)."""
    for p in range(body_a.shape[0]):
        a = body_a[p]
        b = body_b[p]
        rb = xmat[b]
        ra = xmat[a]
        h = inv_spacing[p]
        for i in range(3):
            for j in range(3):
                out[p, i, j] = h * (rb[i] * ra[j] + rb[3 + i] * ra[3 + j] + rb[6 + i] * ra[6 + j])
            dx = xpos[a, 0] - xpos[b, 0]
            dy = xpos[a, 1] - xpos[b, 1]
            dz = xpos[a, 2] - xpos[b, 2]
            out[p, i, 3] = h * (rb[i] * dx + rb[3 + i] * dy + rb[6 + i] * dz) + index_shift[p, i]
