"""The knee's passive callback in one compiled call (private; ``sim.model.forcefield.KneeForceField``).

Each kernel strings together the compiled pieces the Python callback calls one by one (ligament bundles,
lumped cartilage contact, quasi-static menisci, implicit stabiliser) and does the small frame algebra between
them, so that a step pays one dispatch (:func:`knee_forces`, :func:`knee_forces_with_menisci`) instead of ~60
NumPy operations and kernel calls of 1–10 µs each (*measured*: that glue was about half of the 1 ms step).
``KneeForceField(fused=False)`` runs the same pieces from Python and stays the reference (a test steps both).
Units SI, world frame unless stated; ``data`` arrays are MuJoCo's (``xmat`` as (nbody, 9)).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

import sim.contact._kernels as _contact_kernels
import sim.forces._kernels as _ligament_kernels
import sim.forces._link_kernels as _link_kernels
import sim.model._qs_kernels as _qs_kernels
import sim.model._stabilizer_kernels as _stabilizer_kernels
from sim.contact._kernels import affine_maps, lumped_forces, lumped_sums, lumped_sums_culled
from sim.forces._kernels import ligament_arrays
from sim.kernel_cache import refresh_if_sources_changed
from sim.model._qs_kernels import chord_step, contact_blocks, evaluate, finish_step, levenberg_marquardt
from sim.model._stabilizer_kernels import _accumulate, add_point_terms

__all__ = ["KERNEL_SOURCES", "base_forces", "commit", "knee_forces", "knee_forces_with_menisci", "menisci_forces"]


@njit(cache=True)
def base_forces(
    data: tuple[Any, ...],
    external: np.ndarray,
    ligaments: tuple[Any, ...],
    stabiliser: tuple[Any, ...],
    contact: tuple[Any, ...],
    cull: bool,
    patch_terms: tuple[Any, ...],
    tension: np.ndarray,
    contact_out: np.ndarray,
    contact_wrench: np.ndarray,
    followers: tuple[Any, ...],
) -> int:
    """Start the step: zero the stabiliser's diagonals, ligament bundles, external loads, cartilage contact.

    Args:
        data: MuJoCo arrays (xpos, xmat, xipos, xaxis, xanchor, cvel, subtree_com, ten_J, ten_length,
            ten_velocity, qfrc_passive, xfrc_applied); qfrc_passive and xfrc_applied are written.
        external: (nbody, 6) external wrenches (force N, torque about the COM N·m); ``xfrc_applied`` = these.
        followers: (body ids (K,), points (K, 3) m and forces (K, 3) N in those bodies' frames): loads that follow
            their body, added to ``xfrc_applied`` in world (force, and its moment about the body's COM).
        ligaments: (tendon ids, k N, l0 m, eps1, c N·s/m, entries, rows, dofs, Jacobian entries (L, J), their
            dofs (L, J)) as ``LigamentBinder`` / ``KneeForceField`` hold them.
        stabiliser: (enabled, weight (nv,), k_diag (nv,), c_diag (nv,), is_hinge (njnt,)).
        contact: ``ContactModel.kernel_tables()``; cull: use its candidate culling.
        patch_terms: (joint ids, signs, dofs) (P, J) of each patch (caller order).
        tension: (L,) written, N. contact_out: (P, 14) as ``lumped_forces``; contact_wrench (nbody, 6) written.

    Returns:
        the number of contact samples looked up.
    """
    xpos, xmat, xipos, xaxis, xanchor, cvel, subtree_com, ten_j, ten_length, ten_velocity, qfrc, xfrc = data
    enabled, weight, k_diag, c_diag, is_hinge = stabiliser
    k_diag[:] = 0.0
    c_diag[:] = 0.0
    ids, k, l0, eps1, c, entries, rows, dofs, g_entries, g_dofs = ligaments
    t, slope, damping = ligament_arrays(ten_length[ids], ten_velocity[ids], k, l0, eps1, c)
    tension[:] = t
    for e in range(entries.shape[0]):
        qfrc[dofs[e]] -= ten_j[entries[e]] * t[rows[e]]
    if enabled:
        g = np.zeros(g_entries.shape[1])
        for b in range(g_entries.shape[0]):
            for j in range(g_entries.shape[1]):
                g[j] = ten_j[g_entries[b, j]] if g_entries[b, j] >= 0 else 0.0
            _accumulate(g_dofs[b], g, slope[b], damping[b], weight, k_diag, c_diag)
    xfrc[:, :] = external
    follower_body, follower_point, follower_force = followers
    for f in range(follower_body.shape[0]):
        b = follower_body[f]
        rb = xmat[b]
        fw = np.zeros(3)
        arm = np.zeros(3)
        for i in range(3):
            for j in range(3):
                fw[i] += rb[3 * i + j] * follower_force[f, j]
                arm[i] += rb[3 * i + j] * follower_point[f, j]
            arm[i] += xpos[b, i] - xipos[b, i]
        xfrc[b, 0] += fw[0]
        xfrc[b, 1] += fw[1]
        xfrc[b, 2] += fw[2]
        xfrc[b, 3] += arm[1] * fw[2] - arm[2] * fw[1]
        xfrc[b, 4] += arm[2] * fw[0] - arm[0] * fw[2]
        xfrc[b, 5] += arm[0] * fw[1] - arm[1] * fw[0]
    (
        body_a, body_b, inv_spacing, index_shift, affine, reference, radius, move_limit, points, bounds, cells,
        cell_base, cell_strides, cell_upper, clearance, node_base, node_strides, near_cells, far_penetration, candidate,
        sums, delta, order, rootid, origin, spacing, grid_shape, gradient_rows, law,
    ) = contact  # fmt: skip
    affine_maps(xpos, xmat, body_a, body_b, inv_spacing, index_shift, affine)
    if cull:
        looked_up = lumped_sums_culled(
            affine, reference, radius, move_limit, points, bounds, cells, cell_base, cell_strides, cell_upper,
            clearance, node_base, node_strides, near_cells, far_penetration, candidate, sums, delta,
        )  # fmt: skip
    else:
        lumped_sums(affine, points, bounds, cells, cell_base, cell_strides, cell_upper, sums, delta)
        looked_up = points.shape[0]
    contact_wrench[:, :] = 0.0
    lumped_forces(
        sums, delta, order, body_a, body_b, rootid, origin, spacing, grid_shape, node_strides, node_base,
        gradient_rows, law, xpos, xmat, xipos, cvel, subtree_com, contact_out, contact_wrench,
    )  # fmt: skip
    for b in range(xfrc.shape[0]):
        for i in range(6):
            xfrc[b, i] += contact_wrench[b, i]
    if enabled:
        joints, signs, patch_dofs = patch_terms
        mask = contact_out[:, 0] > 0.0
        add_point_terms(
            xaxis, xanchor, is_hinge, joints, signs, patch_dofs, contact_out[:, 3:6], contact_out[:, 6:9],
            contact_out[:, 9], contact_out[:, 10], mask, weight, k_diag, c_diag,
        )  # fmt: skip
    return looked_up


@njit(cache=True)
def menisci_forces(
    data: tuple[Any, ...],
    stabiliser: tuple[Any, ...],
    bodies: np.ndarray,
    qs: tuple[Any, ...],
    qs_terms: tuple[Any, ...],
    u: np.ndarray,
    u_reported: np.ndarray,
    femur_out: tuple[Any, ...],
    tibia_out: tuple[Any, ...],
    spring_out: tuple[Any, ...],
    scratch: tuple[Any, ...],
    femur_wrench: np.ndarray,
) -> tuple[int, int, float]:
    """The quasi-static menisci's solve and their load transfer (``KneeForceField._apply_menisci`` with
    ``QuasiStaticMenisci.solve``, compiled).

    Evaluates the elements at u for the current tibia-in-femur pose. In balance to within the residual limit: reports
    these forces and takes the (chord) Levenberg–Marquardt step towards the next equilibrium (u updated in place;
    the reported u goes to ``u_reported``). Out of balance: iterates to equilibrium first
    (:func:`~sim.model._qs_kernels.levenberg_marquardt`). Then passes the femur contacts'
    wrench on to the tibia (and its reaction to the femur) and adds the stabiliser's point terms.

    Args:
        bodies: (2,) tibia and femur body ids. qs: ``QuasiStaticMenisci.tracking_tables()``; qs_terms: (joint ids,
            signs, dofs, zero damping, (1,) fraction of their stiffness) of the femur contacts' stabiliser terms.
            scratch: (rot (N, 3, 3), gen (N, 6), blocks (N, 6, 6),
            r (6N,), step (N, 6), world points (N, 3), world normals (N, 3), pose (4, 4)).

    Returns:
        (status, iterations, max residual N): status 0 done, 2 matrix not positive definite (nothing written to
        MuJoCo; u unchanged).
    """
    xpos, xmat, xipos, xaxis, xanchor = data[0], data[1], data[2], data[3], data[4]
    xfrc = data[11]
    enabled, weight, k_diag, c_diag, is_hinge = stabiliser
    (
        com, femur_patch, tibia_patch, springs, base, elastic, band, lam, settings, factor, factor_state,
    ) = qs  # fmt: skip
    # qs: (rest COMs (N, 3), femur and tibia sample tables, springs, link matrix (band + 1, 6N) and row-banded
    #      (6N, band + 1), band, LM damping λ
    #      (1,), settings (8,) as levenberg_marquardt takes them, factor buffer, factor state (2,))
    limit = settings[0]
    rot, gen, blocks, r, step, points, normals, pose = scratch
    tib = bodies[0]
    fem = bodies[1]
    rt = xmat[tib]
    rf = xmat[fem]
    # tibia in femur: [Rfᵀ Rt | Rfᵀ (xt − xf)]
    for i in range(3):
        for j in range(3):
            pose[i, j] = rf[i] * rt[j] + rf[3 + i] * rt[3 + j] + rf[6 + i] * rt[6 + j]
        pose[i, 3] = (
            rf[i] * (xpos[tib, 0] - xpos[fem, 0])
            + rf[3 + i] * (xpos[tib, 1] - xpos[fem, 1])
            + rf[6 + i] * (xpos[tib, 2] - xpos[fem, 2])
        )
        pose[3, i] = 0.0
    pose[3, 3] = 1.0
    # The chord step reuses its factor (and needs no contact blocks) unless the factor is due to be renewed.
    reuse = factor_state[0] == 1 and factor_state[1] < int(settings[6])
    worst = evaluate(
        u, com, pose, femur_patch, tibia_patch, springs, elastic, band, rot, gen, blocks, femur_out, tibia_out,
        spring_out, r, femur_wrench, not reuse,
    )  # fmt: skip
    iterations = 1
    if worst > limit and reuse:  # out of balance: the iteration needs the blocks after all (from the outputs: no
        contact_blocks(u, com, femur_out, tibia_out, blocks)  # second lookup of every sample)
    if worst > limit:
        status, iterations, worst = levenberg_marquardt(
            u, com, pose, femur_patch, tibia_patch, springs, base, elastic, band, lam, settings, factor,
            factor_state, rot, gen, step, (blocks, r, femur_out, tibia_out, spring_out, femur_wrench), worst,
        )  # fmt: skip
        if status != 0:
            return status, iterations, worst
        u_reported[:, :] = u
    else:
        ok = chord_step(
            r, blocks, base, band, springs[0], springs[2], springs[6], spring_out[0], spring_out[1], spring_out[2],
            lam[0], True, int(settings[6]), factor, factor_state, settings[4], settings[5], step,
        )  # fmt: skip
        if not ok:
            return 2, iterations, worst
        u_reported[:, :] = u
        for e in range(u.shape[0]):
            for i in range(6):
                u[e, i] += step[e, i]
    finish_step(femur_patch, tibia_patch, springs, femur_out, tibia_out, spring_out)  # the dampers' reference
    # The femur's wrench on the elements, passed on to the tibia: world force and moment about the tibia origin.
    f = np.zeros(3)
    mo = np.zeros(3)
    for i in range(3):
        f[i] = rt[3 * i] * femur_wrench[0] + rt[3 * i + 1] * femur_wrench[1] + rt[3 * i + 2] * femur_wrench[2]
        mo[i] = rt[3 * i] * femur_wrench[3] + rt[3 * i + 1] * femur_wrench[4] + rt[3 * i + 2] * femur_wrench[5]
    for body, sign in ((tib, 1.0), (fem, -1.0)):
        if body == 0:
            continue  # the world takes no force
        ax = xpos[tib, 0] - xipos[body, 0]
        ay = xpos[tib, 1] - xipos[body, 1]
        az = xpos[tib, 2] - xipos[body, 2]
        xfrc[body, 0] += sign * f[0]
        xfrc[body, 1] += sign * f[1]
        xfrc[body, 2] += sign * f[2]
        xfrc[body, 3] += sign * (mo[0] + ay * f[2] - az * f[1])
        xfrc[body, 4] += sign * (mo[1] + az * f[0] - ax * f[2])
        xfrc[body, 5] += sign * (mo[2] + ax * f[1] - ay * f[0])
    joints, signs, dofs, zero, scale = qs_terms
    if enabled and scale[0] > 0.0:
        force, point, normal = femur_out[0], femur_out[2], femur_out[3]
        stiffness = femur_out[1] * scale[0]
        for e in range(u.shape[0]):
            for i in range(3):
                points[e, i] = (
                    rt[3 * i] * point[e, 0] + rt[3 * i + 1] * point[e, 1] + rt[3 * i + 2] * point[e, 2] + xpos[tib, i]
                )
                normals[e, i] = rt[3 * i] * normal[e, 0] + rt[3 * i + 1] * normal[e, 1] + rt[3 * i + 2] * normal[e, 2]
        add_point_terms(
            xaxis, xanchor, is_hinge, joints, signs, dofs, points, normals, stiffness, zero, force > 0.0, weight,
            k_diag, c_diag,
        )  # fmt: skip
    return 0, iterations, worst


@njit(cache=True)
def commit(qfrc_passive: np.ndarray, commit_tables: tuple[Any, ...], stabiliser: tuple[Any, ...]) -> None:
    """``ImplicitStabilizer.cancel_and_commit``: cancel MuJoCo's spring/damper forces of this step (set last step),
    then set the bound for the next step; model arrays are written in place.

    commit_tables: (qpos, qvel, jnt_stiffness, dof_damping, qpos_spring, joint ids, dofs, qpos addresses);
    stabiliser: as :func:`base_forces` takes it.
    """
    qpos, qvel, jnt_stiffness, dof_damping, qpos_spring, joint_ids, dof, qadr = commit_tables
    enabled, k_diag, c_diag = stabiliser[0], stabiliser[2], stabiliser[3]
    for i in range(joint_ids.shape[0]):
        j = joint_ids[i]
        v = dof[i]
        q = qadr[i]
        qfrc_passive[v] += jnt_stiffness[j] * (qpos[q] - qpos_spring[q]) + dof_damping[v] * qvel[v]
        if enabled:
            jnt_stiffness[j] = k_diag[v]
            dof_damping[v] = c_diag[v]


@njit(cache=True)
def knee_forces(base: tuple[Any, ...], commit_tables: tuple[Any, ...]) -> int:
    """:func:`base_forces` then :func:`commit`: the whole callback of a knee without menisci, one dispatch.

    ``base``: the arguments of :func:`base_forces`, in its order. Returns the number of contact samples looked up.
    """
    looked_up = base_forces(*base)
    commit(base[0][10], commit_tables, base[3])
    return looked_up


@njit(cache=True)
def knee_forces_with_menisci(
    base: tuple[Any, ...], commit_tables: tuple[Any, ...], menisci: tuple[Any, ...]
) -> tuple[int, int, int, float]:
    """:func:`base_forces`, :func:`menisci_forces` and, when the menisci solved, :func:`commit`: one dispatch.

    ``base``: the arguments of :func:`base_forces`; ``menisci``: those of :func:`menisci_forces` after its data and
    stabiliser (which are ``base``'s). Returns (samples looked up, menisci status, iterations, max residual N); with
    status ≠ 0 the caller finishes the step (the Python solve, which raises the solver's error, then the commit).
    """
    looked_up = base_forces(*base)
    status, iterations, worst = menisci_forces(base[0], base[3], *menisci)
    if status == 0:
        commit(base[0][10], commit_tables, base[3])
    return looked_up, status, iterations, worst


KERNEL_SOURCES = (
    Path(__file__),
    Path(_contact_kernels.__file__ or ""),
    Path(_ligament_kernels.__file__ or ""),
    Path(_link_kernels.__file__ or ""),
    Path(_qs_kernels.__file__ or ""),
    Path(_stabilizer_kernels.__file__ or ""),
)
"""Every source file the kernels of this module compile in (for callers' cache guards)."""

refresh_if_sources_changed(
    kernels=[base_forces, menisci_forces, commit, knee_forces, knee_forces_with_menisci],
    sources=list(KERNEL_SOURCES),
    name="forcefield_kernels",
)
