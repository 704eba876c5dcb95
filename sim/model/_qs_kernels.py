"""Compiled (numba) pieces of the quasi-static meniscus solve (private; ``sim.model.meniscus_qs``).

Each kernel mirrors a NumPy method of :class:`sim.model.meniscus_qs.QuasiStaticMenisci` that stays as its
reference (tested to round-off): the NumPy versions spend their time in the overhead of many small array
operations per element and spring, not in arithmetic (*measured*: ~0.9 ms of a 1 ms knee step, against ~0.1 ms
here). Units SI; generalised coordinates per element [t (m), φ (rad)] in the tibia frame.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

import sim.contact._kernels as _contact_kernels
import sim.forces._link_kernels as _link_kernels
from sim.contact._kernels import add_element_block, element_contacts, element_lever
from sim.forces._link_kernels import field_link_wrenches
from sim.kernel_cache import refresh_if_sources_changed

__all__ = [
    "assemble_banded",
    "block_factor",
    "block_solve",
    "chord_step",
    "contact_blocks",
    "evaluate",
    "finish_step",
    "levenberg_marquardt",
    "rotation_matrices",
    "spring_forces",
]


@njit(cache=True)
def rotation_matrices(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: (N, 3) rotation vectors (rad) → (N, 3, 3) rotation matrices (identity below 1e-12 rad)."""
    out = np.empty((phi.shape[0], 3, 3))
    rotations_of_elements(phi, 0, out)
    return out


@njit(cache=True)
def rotations_of_elements(u: np.ndarray, first: int, out: np.ndarray) -> None:
    """:func:`rotation_matrices` of the rotation vectors u[:, first:first + 3] (rad) into ``out`` (N, 3, 3)."""
    for e in range(u.shape[0]):
        for i in range(3):
            for j in range(3):
                out[e, i, j] = 0.0
        p0, p1, p2 = u[e, first], u[e, first + 1], u[e, first + 2]
        theta = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        out[e, 0, 0] = 1.0
        out[e, 1, 1] = 1.0
        out[e, 2, 2] = 1.0
        if theta < 1e-12:
            continue
        kx, ky, kz = p0 / theta, p1 / theta, p2 / theta
        s = math.sin(theta)
        c = 1.0 - math.cos(theta)
        # R = I + s K + c K², K the cross-product matrix of the unit axis; K² = k kᵀ − I.
        out[e, 0, 0] += c * (kx * kx - 1.0)
        out[e, 1, 1] += c * (ky * ky - 1.0)
        out[e, 2, 2] += c * (kz * kz - 1.0)
        out[e, 0, 1] = -s * kz + c * kx * ky
        out[e, 1, 0] = s * kz + c * kx * ky
        out[e, 0, 2] = s * ky + c * kx * kz
        out[e, 2, 0] = -s * ky + c * kx * kz
        out[e, 1, 2] = -s * kx + c * ky * kz
        out[e, 2, 1] = s * kx + c * ky * kz


@njit(cache=True, inline="always")
def _rotated(r: np.ndarray, v: np.ndarray, m: int) -> tuple[float, float, float]:
    """r @ v[m] for a 3×3 r and (M, 3) v."""
    x, y, z = v[m, 0], v[m, 1], v[m, 2]
    return (
        r[0, 0] * x + r[0, 1] * y + r[0, 2] * z,
        r[1, 0] * x + r[1, 1] * y + r[1, 2] * z,
        r[2, 0] * x + r[2, 1] * y + r[2, 2] * z,
    )


@njit(cache=True)
def spring_forces(
    u: np.ndarray,
    rot: np.ndarray,
    com: np.ndarray,
    element: np.ndarray,
    local: np.ndarray,
    anchor_element: np.ndarray,
    anchor_local: np.ndarray,
    stiffness: np.ndarray,
    rest_length: np.ndarray,
    damping: np.ndarray,
    inv_dt: np.ndarray,
    length_prev: np.ndarray,
    gen: np.ndarray,
    tension: np.ndarray,
    gb: np.ndarray,
    ga: np.ndarray,
    lengths: np.ndarray,
) -> None:
    """Tension-only horn / transverse springs with their parallel dampers (``QuasiStaticMenisci._springs``).

    Spring m joins end a (a point fixed on the tibia when ``anchor_element[m] < 0``, else a point of that
    element) to end b on ``element[m]``. Writes tension (M,) N and the generalised directions gb, ga (M, 6) of
    ends b and a (∂(length)/∂u is −g; the force on end b is +T gb), and adds T·g to ``gen`` (N, 6). A taut spring
    pulls T = k (L − L0) + c (L − length_prev) · inv_dt[0], clipped at 0 (c: damping (M,) N·s/m; inv_dt[0] = 1/Δt
    of the backward difference, 0 = no damping). lengths (M,): written, m.
    """
    rate_scale = inv_dt[0]
    for m in range(element.shape[0]):
        e = element[m]
        bx, by, bz = _rotated(rot[e], local, m)
        pbx = com[e, 0] + u[e, 0] + bx
        pby = com[e, 1] + u[e, 1] + by
        pbz = com[e, 2] + u[e, 2] + bz
        a = anchor_element[m]
        if a < 0:
            ax = ay = az = 0.0
            pax, pay, paz = anchor_local[m, 0], anchor_local[m, 1], anchor_local[m, 2]
        else:
            ax, ay, az = _rotated(rot[a], anchor_local, m)
            pax = com[a, 0] + u[a, 0] + ax
            pay = com[a, 1] + u[a, 1] + ay
            paz = com[a, 2] + u[a, 2] + az
        dx, dy, dz = pax - pbx, pay - pby, paz - pbz
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        inv = 1.0 / max(length, 1e-12)
        nx, ny, nz = dx * inv, dy * inv, dz * inv
        stretch = length - rest_length[m]
        lengths[m] = length
        t = 0.0
        if stretch > 0.0:
            t = stiffness[m] * stretch + damping[m] * (length - length_prev[m]) * rate_scale
            if t < 0.0:
                t = 0.0
        tension[m] = t
        gb[m, 0], gb[m, 1], gb[m, 2] = nx, ny, nz
        gb[m, 3], gb[m, 4], gb[m, 5] = by * nz - bz * ny, bz * nx - bx * nz, bx * ny - by * nx
        ga[m, 0], ga[m, 1], ga[m, 2] = -nx, -ny, -nz
        ga[m, 3], ga[m, 4], ga[m, 5] = -(ay * nz - az * ny), -(az * nx - ax * nz), -(ax * ny - ay * nx)
        for i in range(6):
            gen[e, i] += t * gb[m, i]
        if a >= 0:
            for i in range(6):
                gen[a, i] += t * ga[m, i]


@njit(cache=True, inline="always")
def _add_upper(ab: np.ndarray, band: int, row: int, col: int, value: float) -> None:
    """ab += value at symmetric entry (row, col), stored once in the upper band (row ≤ col)."""
    if row <= col:
        ab[band + row - col, col] += value


@njit(cache=True)
def assemble_banded(
    base: np.ndarray,
    band: int,
    blocks: np.ndarray,
    element: np.ndarray,
    anchor_element: np.ndarray,
    stiffness: np.ndarray,
    tension: np.ndarray,
    gb: np.ndarray,
    ga: np.ndarray,
    damping: float,
) -> np.ndarray:
    """Upper banded (band + 1, 6N) Levenberg–Marquardt matrix: base + contact blocks + taut springs' k g gᵀ, its
    diagonal × (1 + damping) (``QuasiStaticMenisci._step`` before the solve).

    Args:
        base: (band + 1, 6N) links + tethers, upper banded storage (``scipy.linalg.solveh_banded`` layout).
        blocks: (N, 6, 6) per-element contact stiffness. Springs as :func:`spring_forces` wrote them.
    """
    ab = base.copy()
    n = blocks.shape[0]
    for e in range(n):
        for i in range(6):
            for j in range(i, 6):
                ab[band + i - j, 6 * e + j] += blocks[e, i, j]
    for m in range(element.shape[0]):
        if tension[m] <= 0.0:
            continue
        k = stiffness[m]
        b = element[m]
        a = anchor_element[m]
        for i in range(6):
            for j in range(6):
                _add_upper(ab, band, 6 * b + i, 6 * b + j, k * gb[m, i] * gb[m, j])
        if a >= 0:
            for i in range(6):
                for j in range(6):
                    _add_upper(ab, band, 6 * a + i, 6 * a + j, k * ga[m, i] * ga[m, j])
                    # the cross terms (a, b) and (b, a): one of the two lies in the upper triangle
                    _add_upper(ab, band, 6 * a + i, 6 * b + j, k * ga[m, i] * gb[m, j])
                    _add_upper(ab, band, 6 * b + j, 6 * a + i, k * gb[m, j] * ga[m, i])
    scale = 1.0 + damping
    for c in range(ab.shape[1]):
        ab[band, c] *= scale
    return ab


@njit(cache=True)
def row_banded_matvec(f: np.ndarray, band: int, x: np.ndarray, y: np.ndarray) -> None:
    """y = A x for the symmetric A held row-banded: f (n, band + 1), A[i, j] (j − band ≤ i ≤ j) at
    f[j, band + i − j] (LAPACK's upper band storage transposed: each column's band contiguous in memory)."""
    n = x.shape[0]
    for j in range(n):
        y[j] = 0.0
    for j in range(n):
        xj = x[j]
        acc = f[j, band] * xj
        for i in range(max(0, j - band), j):
            v = f[j, band + i - j]
            y[i] += v * xj
            acc += v * x[i]
        y[j] += acc


@njit(cache=True)
def block_factor(ab: np.ndarray, band: int, factor: np.ndarray) -> bool:
    """Block Cholesky A = L Lᵀ of the menisci's block-tridiagonal matrix (6×6 blocks, one per element: links and
    springs couple chain neighbours only; ``QuasiStaticMenisci`` checks this), read from upper banded storage ab
    (band + 1, 6N) (LAPACK layout, as :func:`assemble_banded` writes it).

    factor (2N, 6, 6) is written: [:N] the lower-triangular diagonal blocks L_e, [N:] the sub-diagonal blocks
    M_e = L[e + 1, e]. Per element: S = A_ee − M_{e−1} M_{e−1}ᵀ, L_e = chol(S), M_e = A[e + 1, e] L_e⁻ᵀ. The same
    ~22 k multiply-adds as a banded factorisation, but on fixed 6×6 loops the compiler unrolls (*measured* here:
    scalar banded loops of ≤ 11 terms ran ~100 µs, LAPACK ``dpbtrf`` ~60 µs). Returns False when a pivot is not
    positive.
    """
    n = factor.shape[0] // 2
    s = np.empty((6, 6))
    for e in range(n):
        c = 6 * e
        for p in range(6):
            for q in range(p, 6):
                v = ab[band + p - q, c + q]  # A[c + p, c + q], p ≤ q
                if e > 0:
                    for k in range(6):
                        v -= factor[n + e - 1, p, k] * factor[n + e - 1, q, k]
                s[p, q] = v
                s[q, p] = v
        for j in range(6):
            d = s[j, j]
            for k in range(j):
                d -= factor[e, j, k] * factor[e, j, k]
            if not d > 0.0:
                return False
            d = math.sqrt(d)
            factor[e, j, j] = d
            inv = 1.0 / d
            for i in range(j + 1, 6):
                v = s[i, j]
                for k in range(j):
                    v -= factor[e, i, k] * factor[e, j, k]
                factor[e, i, j] = v * inv
                factor[e, j, i] = 0.0
        if e + 1 < n:
            for r in range(6):  # row r of M_e solves L_e m = (row r of A[e + 1, e])
                for q in range(6):
                    v = ab[band + q - 6 - r, c + 6 + r]  # A[c + q, c + 6 + r]
                    for k in range(q):
                        v -= factor[e, q, k] * factor[n + e, r, k]
                    factor[n + e, r, q] = v / factor[e, q, q]
    return True


@njit(cache=True)
def block_solve(factor: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """x = A⁻¹ b (6N,) from the :func:`block_factor` of A: L y = b, then Lᵀ x = y, block by block."""
    n = factor.shape[0] // 2
    t = np.empty(6)
    for e in range(n):  # y_e = L_e⁻¹ (b_e − M_{e−1} y_{e−1})
        c = 6 * e
        for p in range(6):
            v = b[c + p]
            if e > 0:
                for k in range(6):
                    v -= factor[n + e - 1, p, k] * x[c - 6 + k]
            t[p] = v
        for p in range(6):
            v = t[p]
            for k in range(p):
                v -= factor[e, p, k] * x[c + k]
            x[c + p] = v / factor[e, p, p]
    for e in range(n - 1, -1, -1):  # x_e = L_e⁻ᵀ (y_e − M_eᵀ x_{e+1})
        c = 6 * e
        for p in range(6):
            v = x[c + p]
            if e + 1 < n:
                for r in range(6):
                    v -= factor[n + e, r, p] * x[c + 6 + r]
            t[p] = v
        for p in range(5, -1, -1):
            v = t[p]
            for k in range(p + 1, 6):
                v -= factor[e, k, p] * x[c + k]
            x[c + p] = v / factor[e, p, p]


@njit(cache=True)
def chord_step(
    r: np.ndarray,
    blocks: np.ndarray,
    base: np.ndarray,
    band: int,
    element: np.ndarray,
    anchor_element: np.ndarray,
    stiffness: np.ndarray,
    tension: np.ndarray,
    gb: np.ndarray,
    ga: np.ndarray,
    damping: float,
    reuse: bool,
    refactor_every: int,
    factor: np.ndarray,
    state: np.ndarray,
    max_step_m: float,
    max_step_rad: float,
    step: np.ndarray,
) -> bool:
    """The Levenberg–Marquardt step of ``QuasiStaticMenisci._step`` (compiled): (J + λ diag J) Δu = r, capped.

    ``state`` (2,) int64 = [factor held (0/1), times reused]: with ``reuse`` a held factor younger than
    ``refactor_every`` serves again (chord step); else the matrix is assembled (:func:`assemble_banded`) and
    factored into ``factor`` (2N, 6, 6) (:func:`block_factor`). r (6N,) N / N·m; step (N, 6) written, m / rad.
    Returns False when the matrix is not
    positive definite (the factor is dropped).
    """
    if reuse and state[0] == 1 and state[1] < refactor_every:
        state[1] += 1
    else:
        ab = assemble_banded(base, band, blocks, element, anchor_element, stiffness, tension, gb, ga, damping)
        if not block_factor(ab, band, factor):
            state[0] = 0
            return False
        state[0] = 1
        state[1] = 0
    flat = step.reshape(-1)
    block_solve(factor, r, flat)
    biggest = 0.0
    turn = 0.0
    for e in range(step.shape[0]):
        for i in range(3):
            biggest = max(biggest, abs(step[e, i]))
            turn = max(turn, abs(step[e, 3 + i]))
    shrink = min(1.0, max_step_m / max(biggest, 1e-300), max_step_rad / max(turn, 1e-300))
    if shrink < 1.0:
        for i in range(flat.shape[0]):
            flat[i] *= shrink
    return True


@njit(cache=True)
def _element_contacts(
    u: np.ndarray,
    rot: np.ndarray,
    com: np.ndarray,
    patch: tuple[Any, ...],
    to_grid: np.ndarray,
    gen: np.ndarray,
    blocks: np.ndarray,
    out: tuple[Any, ...],
    with_blocks: bool,
) -> None:
    """:func:`sim.contact._kernels.element_contacts` with a patch's tables and outputs as tuples."""
    element_contacts(
        u, rot, com, patch[0], patch[1], to_grid, patch[2], patch[3], patch[4], patch[5], patch[6], patch[7],
        patch[8], patch[9], patch[10], gen, blocks, out[0], out[1], out[2], out[3], patch[11], patch[12], patch[13],
        patch[14], patch[15], patch[16], patch[17], patch[18], patch[19], out[4], with_blocks, patch[20], patch[21],
    )  # fmt: skip


@njit(cache=True)
def contact_blocks(
    u: np.ndarray, com: np.ndarray, femur_out: tuple[Any, ...], tibia_out: tuple[Any, ...], blocks: np.ndarray
) -> None:
    """The contact blocks (N, 6, 6) of an evaluation that left them out (``evaluate(..., with_blocks=False)``),
    from its per-element outputs (force, dF/dδ, point, normal, depth): Σ over the femur then the tibia contacts of
    dF/dδ·g gᵀ with g = [n, (point − c) × n], c = com + t — through the same two kernels as
    :func:`sim.contact._kernels.element_contacts` (``element_lever``, ``add_element_block``), so the blocks are its
    own bit for bit, without looking a sample up again (an in-balance step that turns out of balance needs them
    for its iteration)."""
    blocks[:, :, :] = 0.0
    for out in (femur_out, tibia_out):
        slope, point, normal, depth = out[1], out[2], out[3], out[4]
        for el in range(u.shape[0]):
            if not depth[el] > 0.0:
                continue
            g = element_lever(
                point[el, 0], point[el, 1], point[el, 2],
                com[el, 0] + u[el, 0], com[el, 1] + u[el, 1], com[el, 2] + u[el, 2],
                normal[el, 0], normal[el, 1], normal[el, 2],
            )  # fmt: skip
            add_element_block(blocks, el, slope[el], g)


@njit(cache=True)
def evaluate(
    u: np.ndarray,
    com: np.ndarray,
    tibia_in_femur: np.ndarray,
    femur_patch: tuple[Any, ...],
    tibia_patch: tuple[Any, ...],
    springs: tuple[Any, ...],
    elastic: tuple[Any, ...],
    band: int,
    rot: np.ndarray,
    gen: np.ndarray,
    blocks: np.ndarray,
    femur_out: tuple[Any, ...],
    tibia_out: tuple[Any, ...],
    spring_out: tuple[Any, ...],
    r: np.ndarray,
    femur_wrench: np.ndarray,
    with_blocks: bool = True,
) -> float:
    """``QuasiStaticMenisci._evaluate`` in one call: residual r (6N,) = contact + spring + FIELD link generalised
    forces − tether·u at u (N, 6), the contact blocks, the per-patch info and the springs' tensions/Jacobians;
    returns max |r| (N). elastic: (tether diagonal (6N,), the link tables of ``FieldLinks.kernel_tables``, link
    loads out (L, 6)) — the links exact for large rotations (``sim.forces._link_kernels``).

    Patches as tuples (local, bounds, origin, inv_spacing, cells, cell_strides, shape, gradient_rows,
    node_strides, stiffness, exponent, culling state: reference, radius, move limit, reach per cell, slack,
    damping: B N·s/m, d_max m, inv_dt (2,) [1/Δt in use, 1/Δt], depth of the last step (N,), node clearance
    (nodes,) cells, near cells), their outputs (force,
    slope, point, normal, depth); springs (element, local, anchor_element, anchor_local, stiffness, rest_length,
    stiffness + damping/Δt, damping, inv_dt (2,), lengths of the last step) and their outputs (tension, gb, ga,
    length). The dampers act through backward differences against the last finished step (:func:`finish_step`).
    rot, gen, blocks: scratch (N, 3, 3), (N, 6), (N, 6, 6). femur_wrench (6,): force N and moment about the tibia
    origin N·m of the femur contacts on the elements, tibia frame (``MeniscusState.femur_wrench_on_tibia_frame``).
    with_blocks: False leaves ``blocks`` untouched (stale) — for a chord step that reuses its factor.
    """
    n = u.shape[0]
    rotations_of_elements(u, 3, rot)
    gen[:, :] = 0.0
    if with_blocks:
        blocks[:, :, :] = 0.0
    _element_contacts(u, rot, com, femur_patch, tibia_in_femur, gen, blocks, femur_out, with_blocks)
    _element_contacts(u, rot, com, tibia_patch, np.eye(4), gen, blocks, tibia_out, with_blocks)
    spring_out[0][:] = 0.0
    if springs[0].shape[0]:
        spring_forces(
            u, rot, com, springs[0], springs[1], springs[2], springs[3], springs[4], springs[5], springs[7],
            springs[8], springs[9], gen, spring_out[0], spring_out[1], spring_out[2], spring_out[3],
        )  # fmt: skip
    tether = elastic[0]
    field_link_wrenches(
        u, rot, com, elastic[1], elastic[2], elastic[3], elastic[4], elastic[5], elastic[6], gen, elastic[7]
    )
    flat = u.reshape(-1)
    g = gen.reshape(-1)
    worst = 0.0
    for i in range(6 * n):
        r[i] = g[i] - tether[i] * flat[i]
        worst = max(worst, abs(r[i]))
    force, point, normal = femur_out[0], femur_out[2], femur_out[3]
    femur_wrench[:] = 0.0
    for e in range(n):
        f = force[e]
        if f > 0.0:
            fx, fy, fz = f * normal[e, 0], f * normal[e, 1], f * normal[e, 2]
            px, py, pz = point[e, 0], point[e, 1], point[e, 2]
            femur_wrench[0] += fx
            femur_wrench[1] += fy
            femur_wrench[2] += fz
            femur_wrench[3] += py * fz - pz * fy
            femur_wrench[4] += pz * fx - px * fz
            femur_wrench[5] += px * fy - py * fx
    return worst


@njit(cache=True)
def levenberg_marquardt(
    u: np.ndarray,
    com: np.ndarray,
    pose: np.ndarray,
    femur_patch: tuple[Any, ...],
    tibia_patch: tuple[Any, ...],
    springs: tuple[Any, ...],
    base: np.ndarray,
    elastic: tuple[Any, ...],
    band: int,
    lam: np.ndarray,
    settings: np.ndarray,
    factor: np.ndarray,
    factor_state: np.ndarray,
    rot: np.ndarray,
    gen: np.ndarray,
    step: np.ndarray,
    current: tuple[Any, ...],
    residual: float,
) -> tuple[int, int, float]:
    """The out-of-balance branch of ``QuasiStaticMenisci.solve`` (compiled, same rule): Levenberg–Marquardt steps
    from u, each kept only if it lowers the residual norm; λ (``lam`` (1,)) shrinks ×4 on success and grows ×8 on
    failure, never below settings' λ floor; up to settings' max_iterations, extended one by one (up to
    max_iterations_hard) while out of balance.

    ``current`` = (blocks, r, femur out, tibia out, spring out, femur wrench): the evaluation at u on entry, the
    accepted one on return (the trial evaluations use buffers of their own). settings (8,) = [residual limit N,
    max_iterations, max_iterations_hard, tolerance m, max step m, max step rad, refactor_every, λ floor]. u (N, 6) is
    updated only on success.

    Returns:
        (status, iterations, max residual N): status 0 done, 2 matrix not positive definite (u unchanged).
    """
    residual_limit = settings[0]
    max_iterations = int(settings[1])
    hard = int(settings[2])
    tolerance = settings[3]
    blocks, r, femur_out, tibia_out, spring_out, wrench = current
    n = u.shape[0]
    m = spring_out[0].shape[0]
    t_blocks = np.empty_like(blocks)
    t_r = np.empty_like(r)
    t_femur = (np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty(n))
    t_tibia = (np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty(n))
    t_spring = (np.empty(m), np.empty((m, 6)), np.empty((m, 6)), np.empty(m))
    t_wrench = np.empty(6)
    work = u.copy()
    trial_u = np.empty_like(u)
    norm = math.sqrt(np.sum(r * r))
    iterations = 0
    limit = max_iterations
    while iterations < limit:
        iterations += 1
        ok = chord_step(
            r, blocks, base, band, springs[0], springs[2], springs[6], spring_out[0], spring_out[1], spring_out[2],
            lam[0], False, int(settings[6]), factor, factor_state, settings[4], settings[5], step,
        )  # fmt: skip
        if not ok:
            return 2, iterations, residual
        biggest = 0.0
        for e in range(u.shape[0]):
            for i in range(3):
                biggest = max(biggest, abs(step[e, i]))
        trial_u[:, :] = work + step
        worst = evaluate(
            trial_u, com, pose, femur_patch, tibia_patch, springs, elastic, band, rot, gen, t_blocks, t_femur,
            t_tibia, t_spring, t_r, t_wrench,
        )  # fmt: skip
        norm_t = math.sqrt(np.sum(t_r * t_r))
        if norm_t <= norm:
            work[:, :] = trial_u
            norm = norm_t
            residual = worst
            blocks[...] = t_blocks
            r[:] = t_r
            femur_out[0][:] = t_femur[0]
            femur_out[1][:] = t_femur[1]
            femur_out[2][:, :] = t_femur[2]
            femur_out[3][:, :] = t_femur[3]
            femur_out[4][:] = t_femur[4]
            tibia_out[0][:] = t_tibia[0]
            tibia_out[1][:] = t_tibia[1]
            tibia_out[2][:, :] = t_tibia[2]
            tibia_out[3][:, :] = t_tibia[3]
            tibia_out[4][:] = t_tibia[4]
            spring_out[0][:] = t_spring[0]
            spring_out[1][:, :] = t_spring[1]
            spring_out[2][:, :] = t_spring[2]
            spring_out[3][:] = t_spring[3]
            wrench[:] = t_wrench
            lam[0] = max(lam[0] / 4.0, settings[7])
            if biggest < tolerance or residual <= 0.2 * residual_limit:
                break
        else:
            lam[0] = min(lam[0] * 8.0, 1e6)
        if iterations == limit and residual > residual_limit and limit < hard:
            limit += 1  # out of balance: keep iterating (bounded) rather than carry a large residual on
    u[:, :] = work
    return 0, iterations, residual


@njit(cache=True)
def finish_step(
    femur_patch: tuple[Any, ...],
    tibia_patch: tuple[Any, ...],
    springs: tuple[Any, ...],
    femur_out: tuple[Any, ...],
    tibia_out: tuple[Any, ...],
    spring_out: tuple[Any, ...],
) -> None:
    """End of a time step: the reported state's contact depths and spring lengths become the dampers' reference
    for the next step's backward differences, and the dampers act from then on (inv_dt[0] = inv_dt[1]; springs'
    iteration stiffness k + c/Δt)."""
    femur_patch[19][:] = femur_out[4]
    tibia_patch[19][:] = tibia_out[4]
    femur_patch[18][0] = femur_patch[18][1]
    tibia_patch[18][0] = tibia_patch[18][1]
    springs[9][:] = spring_out[3]
    inv_dt = springs[8]
    inv_dt[0] = inv_dt[1]
    for m in range(springs[4].shape[0]):
        springs[6][m] = springs[4][m] + springs[7][m] * inv_dt[0]


refresh_if_sources_changed(
    kernels=[_element_contacts, evaluate, levenberg_marquardt, contact_blocks],
    sources=[Path(__file__), Path(_contact_kernels.__file__ or ""), Path(_link_kernels.__file__ or "")],
    name="qs_kernels",
)
