"""The fused compiled callback (sim.model._forcefield_kernels) against the kernel-by-kernel callback, the block
Cholesky of the meniscus system against a dense solve, and the numba cache guard."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from schemas import KneeModelSpec
from sim.geometry.parts import KneeGeometry
from sim.kernel_cache import refresh_if_sources_changed
from sim.model._qs_kernels import assemble_banded, block_factor, block_solve
from sim.model.assembly import AssembledKnee
from sim.model.stabilizer import ImplicitStabilizer, point_jacobian_rows
from sim.scenarios.sampling import element_quaternions
from tests.sim.model.knees import compression_knee, settled_under_load


def _run(knee: AssembledKnee, *, fused: bool, kick_at: int | None) -> dict[str, Any]:
    """150 steps under a 500 N axial load ramped on over 0.1 s; at ``kick_at`` the meniscus elements are displaced
    by up to ~0.3 mm, which puts them out of balance (the iterating branch of the solve)."""
    forces = knee.forces
    forces.fused = fused
    m, d = knee.knee.model, mujoco.MjData(knee.knee.model)
    out: dict[str, list[Any]] = {"qpos": [], "tf": [], "lig": [], "femur": [], "iterations": [], "residual": []}
    kick = np.random.default_rng(7).normal(scale=1e-4, size=(61, 6)) * np.r_[np.ones(3), np.full(3, 0.02)]
    with forces.installed():
        mujoco.mj_forward(m, d)
        for step in range(150):
            forces.external_xfrc[knee.knee.tibia_body, 2] = 500.0 * min(1.0, step / 100)
            if step == kick_at and forces.menisci is not None:
                forces.menisci.u = forces.menisci.u + kick[: forces.menisci.n_elements]
            mujoco.mj_step(m, d)
            snap = forces.last
            assert snap.contact is not None
            out["qpos"].append(d.qpos.copy())
            out["tf"].append(snap.contact.force_N.copy())
            out["lig"].append(snap.ligament_tension_N.copy())
            if snap.menisci is not None:
                out["femur"].append(snap.menisci.femur_force_N.copy())
                out["iterations"].append(snap.menisci.iterations)
                out["residual"].append(snap.menisci.residual_N)
    return {key: np.array(value) for key, value in out.items()}


def test_fused_callback_follows_the_kernel_by_kernel_callback(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    """Same knee, same loads: the one-call compiled callback and the Python-orchestrated compiled callback give the
    same motion, contact, ligament and meniscus forces, including a step where the menisci are knocked out of
    balance and the (compiled vs Python) Levenberg–Marquardt iteration runs."""
    runs = [
        _run(compression_knee(default_spec, parametric_geometry), fused=fused, kick_at=120) for fused in (True, False)
    ]
    fast, slow = runs
    assert fast["iterations"][120] > 1  # the kicked step took the iterating path
    assert slow["tf"][-1].max() > 50.0 and slow["femur"][-1].max() > 0.0  # cartilage and menisci carry load
    np.testing.assert_array_equal(fast["iterations"], slow["iterations"])
    np.testing.assert_allclose(fast["qpos"], slow["qpos"], rtol=0, atol=1e-10)  # m / rad
    np.testing.assert_allclose(fast["tf"], slow["tf"], rtol=0, atol=1e-7 * slow["tf"].max())
    np.testing.assert_allclose(fast["lig"], slow["lig"], rtol=0, atol=1e-7 * max(slow["lig"].max(), 1.0))
    # Element forces follow δ^3.37 at sub-millimetre δ: round-off of the two iterations (norms and sums taken in
    # another order) shows at ~1e-6 of the largest element force after the kick, far below the 0.25 N balance.
    np.testing.assert_allclose(fast["femur"], slow["femur"], rtol=0, atol=1e-5 * slow["femur"].max())
    np.testing.assert_allclose(fast["residual"], slow["residual"], rtol=0, atol=1e-5)


def test_fused_callback_without_menisci(default_spec: KneeModelSpec, parametric_geometry: KneeGeometry) -> None:
    """The knee without menisci: the fused path (ligaments, cartilage, stabiliser) equals the kernel-by-kernel one."""
    fast, slow = (
        _run(compression_knee(default_spec, parametric_geometry, menisci=False), fused=fused, kick_at=None)
        for fused in (True, False)
    )
    np.testing.assert_allclose(fast["qpos"], slow["qpos"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast["tf"], slow["tf"], rtol=0, atol=1e-9 * slow["tf"].max())


def test_block_cholesky_solves_the_assembled_meniscus_system(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    """The loaded knee's Levenberg–Marquardt matrix (links, tethers, contact blocks, taut springs): the block
    factor's solve equals a dense solve of the same matrix (K⁻¹F), and a matrix that is not positive definite
    is refused."""
    knee = compression_knee(default_spec, parametric_geometry)
    qs = knee.forces.menisci
    assert qs is not None
    settled_under_load(knee)
    pose = knee.forces._qs_scratch[7]
    ev = qs._evaluate(qs.u, pose)
    jac = ev.springs
    ab = assemble_banded(
        qs._kl_banded, qs._band, ev.blocks, qs._spring_element, qs._spring_anchor, qs._spring_k_eff,
        jac.tension, jac.gb, jac.ga, 1e-3,
    )  # fmt: skip
    n = ab.shape[1]
    dense = np.zeros((n, n))
    for off in range(qs._band + 1):
        idx = np.arange(off, n)
        dense[idx - off, idx] = ab[qs._band - off, off:]
        dense[idx, idx - off] = ab[qs._band - off, off:]
    assert np.any(ev.blocks != 0.0) and np.any(jac.tension > 0.0)
    factor = np.zeros((2 * qs.n_elements, 6, 6))
    assert block_factor(ab, qs._band, factor)
    rhs = np.random.default_rng(3).normal(size=n)
    x = np.empty(n)
    block_solve(factor, rhs, x)
    expected = np.linalg.solve(dense, rhs)
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    bad = ab.copy()
    bad[qs._band, 6 * 30 + 2] = -1.0  # a negative diagonal entry
    assert not block_factor(bad, qs._band, factor)


def test_element_quaternions_equal_mujoco_rotation_composition() -> None:
    """Vectorised q_tibia ⊗ q(φ) equals MuJoCo's matrix → quaternion of R_tibia R(φ) (sign fixed w ≥ 0)."""
    from sim.model.meniscus_qs import rotation_vectors_to_matrices

    rng = np.random.default_rng(1)
    phi = rng.normal(scale=0.3, size=(20, 3))
    phi[0] = 0.0
    q_tibia = rng.normal(size=4)
    q_tibia /= np.linalg.norm(q_tibia)
    r_tibia = np.zeros(9)
    mujoco.mju_quat2Mat(r_tibia, q_tibia)
    expected = np.zeros((20, 4))
    for i, rot in enumerate(rotation_vectors_to_matrices(phi)):
        mujoco.mju_mat2Quat(expected[i], (r_tibia.reshape(3, 3) @ rot).ravel())
    expected *= np.where(expected[:, :1] < 0.0, -1.0, 1.0)
    np.testing.assert_allclose(element_quaternions(tibia_quat=q_tibia, phi=phi), expected, rtol=0, atol=1e-14)


class _FakeCache:
    def __init__(self, path: Path) -> None:
        self.cache_path = str(path)
        self.flushes = 0

    def flush(self) -> None:
        self.flushes += 1


class _FakeKernel:
    __name__ = "kernel"

    def __init__(self, path: Path) -> None:
        self._cache = _FakeCache(path)


def test_kernel_cache_is_flushed_when_a_dependency_changes(tmp_path: Path) -> None:
    """Numba keys a cache on the kernel's own file only: the guard flushes when any listed source changes."""
    source = tmp_path / "dep.py"
    source.write_text("x = 1\n")
    kernel = _FakeKernel(tmp_path / "cache")
    assert refresh_if_sources_changed(kernels=[kernel], sources=[source], name="t")  # no stamp yet
    assert not refresh_if_sources_changed(kernels=[kernel], sources=[source], name="t")
    source.write_text("x = 2\n")
    assert refresh_if_sources_changed(kernels=[kernel], sources=[source], name="t")
    assert kernel._cache.flushes == 2


def test_sampler_derived_series_equal_the_snapshots(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    """The sampler keeps raw snapshots and derives its series at the end: TF force sums, element forces, horn
    tensions and element poses (quaternion rotation) equal what the snapshots and rotation matrices give directly."""
    from sim.scenarios.sampling import KneeSampler

    knee = compression_knee(default_spec, parametric_geometry)
    qs = knee.forces.menisci
    assert qs is not None
    sampler = KneeSampler(knee=knee, capacity=10)
    m, d = knee.knee.model, mujoco.MjData(knee.knee.model)
    tib = knee.knee.tibia_body
    knee.forces.external_xfrc[tib, 2] = 300.0
    kinds = np.array([p.kind for p in knee.knee.patches])
    chain = [e.chain_index for e in knee.knee.elements["medial"]]
    horn = [qs.springs.names.index(n) for n in sampler.names["horn_N"]]
    expected: dict[str, list[Any]] = {"tf_medial_N": [], "medial_element_femur_N": [], "horn_N": [], "element_pos": []}
    with knee.forces.installed():
        for _ in range(3):
            for _ in range(20):
                mujoco.mj_step(m, d)
            sampler.sample(data=d, extra={})
            snap = knee.forces.last
            assert snap.contact is not None and snap.menisci is not None
            expected["tf_medial_N"].append(snap.contact.force_N[kinds == "tf_medial"].sum())
            expected["medial_element_femur_N"].append(snap.menisci.femur_force_N[chain])
            expected["horn_N"].append(snap.menisci.spring_force_N[horn])
            pos, _ = qs.element_poses(state=snap.menisci)
            expected["element_pos"].append(pos @ d.xmat[tib].reshape(3, 3).T + d.xpos[tib])
    assert np.max(expected["tf_medial_N"]) > 10.0
    for name, values in expected.items():
        np.testing.assert_allclose(sampler.array(name), np.array(values), rtol=0, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("motion", ["creep and jump", "straight into the femur"])
def test_culled_element_lookup_is_identical_to_the_full_lookup(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry, motion: str
) -> None:
    """The loaded knee's elements creep and jump, or are pushed steadily up into the femur (the per-sample bound
    then tight: samples reach the surface as the move does; culled lookups in between, full ones when an element
    moved by the margin): the culled compiled lookup gives the full lookup's forces, points and stiffness bit for
    bit."""
    from sim.contact._kernels import element_contacts
    from sim.model._qs_kernels import rotation_matrices

    knee = compression_knee(default_spec, parametric_geometry)
    qs = knee.forces.menisci
    assert qs is not None
    settled_under_load(knee)
    pose = knee.forces._qs_scratch[7].copy()
    femur = qs.patches[qs._femur_patch]
    assert np.isfinite(femur.reach_per_cell_m)  # the parametric grids are exact distance fields
    n = qs.n_elements
    rng = np.random.default_rng(11)
    state = (np.full((n, 3, 4), np.nan), np.full(len(femur.element), -np.inf))
    skipped = 0
    u = qs.u.copy()
    for step in range(40):
        if motion == "creep and jump":
            scale = 3e-4 if step % 10 == 0 else 2e-5
            u = u + rng.normal(scale=scale, size=u.shape) * np.r_[np.ones(3), np.full(3, 0.05)]
        else:  # 0.03 mm per lookup along +z (tibia frame, towards the femur): 1.2 mm in all, past two full lookups
            u[:, 2] += 3e-5
        rot = rotation_matrices(np.ascontiguousarray(u[:, 3:]))
        results = []
        for culled in (True, False):
            out = (np.zeros((n, 6)), np.zeros((n, 6, 6)), np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 3)))
            t = femur.tables
            looked_up = element_contacts(
                u, rot, qs.com_m, femur.local_m, femur.bounds, pose, femur.grid.origin_m, 1.0 / femur.grid.spacing_m,
                t.cells, t.cell_strides, femur.shape, t.gradient_rows, femur.node_strides, float(femur.stiffness),
                float(femur.exponent), *out,
                state[0] if culled else np.full((n, 3, 4), np.nan), femur.radius_m, femur.move_limit_cells,
                femur.reach_per_cell_m if culled else np.inf,
                state[1] if culled else np.full(len(femur.element), -np.inf),
                float(femur.damping_Ns_per_m), float(femur.d_max_m), femur.inv_dt, femur.depth_prev, np.empty(n),
                True, t.clearance, femur.near_cells if culled else np.inf,
            )  # fmt: skip
            results.append(out)
            if culled:
                skipped += len(femur.element) - looked_up
            else:
                assert looked_up == len(femur.element)
        for a, b in zip(*results, strict=True):
            np.testing.assert_array_equal(a, b)
        assert results[1][2].max() > 0.0  # elements are in contact
    assert skipped > 40 * 50  # the culling does skip samples


@pytest.mark.parametrize("fused", [True, False])
def test_follower_load_equals_the_same_wrench_given_in_world(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry, fused: bool
) -> None:
    """A load fixed in the tibia frame (force f at point p) writes the same xfrc_applied as the world wrench
    [R f, (R p + x − x_com) × R f] given as an external load, on a tilted tibia."""
    knee = compression_knee(default_spec, parametric_geometry, menisci=False)
    forces = knee.forces
    forces.fused = fused
    m, d = knee.knee.model, mujoco.MjData(knee.knee.model)
    d.qpos[:] = d.qpos + np.random.default_rng(4).normal(scale=0.02, size=m.nq)
    mujoco.mj_forward(m, d)
    tib = knee.knee.tibia_body
    point, force = np.array([0.004, -0.01, -0.15]), np.array([12.0, -30.0, 600.0])
    k = forces.add_follower_load(body=tib, point_local_m=point)
    forces.follower_force_local_N[k] = force
    forces(m, d)
    with_follower = d.xfrc_applied.copy()
    rot = d.xmat[tib].reshape(3, 3)
    world = rot @ force
    forces.follower_force_local_N[k] = 0.0
    forces.external_xfrc[tib, :3] = world
    forces.external_xfrc[tib, 3:] = np.cross(rot @ point + d.xpos[tib] - d.xipos[tib], world)
    forces(m, d)
    np.testing.assert_allclose(with_follower, d.xfrc_applied, rtol=0, atol=1e-9)
    assert np.abs(world).max() > 500.0


def test_reference_force_field_refuses_the_fused_path(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    """The NumPy reference (compiled=False) runs kernel-free; asking it to fuse is an error, not a silent switch."""
    knee = compression_knee(default_spec, parametric_geometry, compiled=False)
    assert not knee.forces.fused
    with pytest.raises(ValueError, match="cannot run fused"):
        knee.forces.fused = True


def test_meniscus_stabiliser_fraction_scales_the_menisci_terms(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    """numerics.meniscus_stabiliser_fraction: the femur contacts of the menisci enter the bones' stabiliser bound
    × the fraction (0 by default: none). Same state, one evaluation at 0 and at 1: the difference of the diagonal
    is the NumPy reference bound of that evaluation's femur contacts (as if fixed on the tibia), and it is not
    small on the tibia's hinges (what held the tibia back in laxity and flexion)."""
    knee = compression_knee(default_spec, parametric_geometry)
    d = settled_under_load(knee, load_N=500.0, steps=200)
    forces = knee.forces
    m = knee.knee.model
    forces.fused = False
    start = copy.deepcopy(forces.menisci)
    diagonal, states = {}, {}
    for fraction in (0.0, 1.0):
        forces.menisci = copy.deepcopy(start)
        forces._qs_stabiliser_fraction[0] = fraction
        d2 = copy.copy(d)
        mujoco.mj_forward(m, d2)  # no callback installed: kinematics and Jacobians of this state
        forces(m, d2)
        diagonal[fraction] = forces.stabilizer._k_diag.copy()
        states[fraction] = forces.last.menisci
    state = states[1.0]
    assert state is not None and states[0.0] is not None
    np.testing.assert_array_equal(state.femur_force_N, states[0.0].femur_force_N)  # same evaluation
    touch = state.femur_force_N > 0
    assert touch.sum() > 20
    tib = knee.knee.tibia_body
    rot = d2.xmat[tib].reshape(3, 3)
    reference = ImplicitStabilizer(model=m, joint_ids=forces.stabilizer.joint_ids)
    reference._weight[:] = forces.stabilizer._weight
    reference.begin()
    g = point_jacobian_rows(
        data=d2,
        model=m,
        joint_ids=forces._qs_joints[touch],
        signs=forces._qs_signs[touch],
        points=state.femur_points_tibia_m[touch] @ rot.T + d2.xpos[tib],
        directions=state.femur_normals_tibia[touch] @ rot.T,
    )
    reference.add_rank1(
        dofs=forces._qs_dofs[touch], g=g, stiffness=state.femur_stiffness_N_per_m[touch], damping=np.zeros(touch.sum())
    )
    np.testing.assert_allclose(diagonal[1.0] - diagonal[0.0], reference._k_diag, rtol=1e-8, atol=1e-6)
    hinges = m.jnt_dofadr[[knee.knee.tibia_joints[j] for j in ("adduction", "rotation")]]
    assert np.all(reference._k_diag[hinges] > diagonal[0.0][hinges])  # more than all the other terms together
