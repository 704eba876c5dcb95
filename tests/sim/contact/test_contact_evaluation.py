"""ContactModel's fast lumped path: against the straightforward algorithm, and culled against unculled."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import pytest
import trimesh

from sim.contact.patches import ContactModel, ContactPatch, ContactResult
from sim.contact.sdf import SignedDistanceGrid
from sim.forces.contact_law import (
    CARTILAGE_CARTILAGE_TABLE_3_2,
    MENISCUS_CARTILAGE_TABLE_3_2,
    ContactLawParameters,
    contact_damping,
    contact_force,
    contact_stiffness,
)

Install = Callable[[Callable[[mujoco.MjModel, mujoco.MjData], None]], None]
Warnings = Callable[[mujoco.MjData], dict[str, int]]
RADIUS_M = 0.02
SOFT = ContactLawParameters(stiffness_N_per_mm_pow_e=60.0, exponent=1.5, damping_Ns_per_mm=0.05, d_max_mm=0.2)
RESULT_FIELDS = (
    "penetration_m",
    "penetration_rate_m_s",
    "force_N",
    "point_m",
    "normal",
    "stiffness_N_per_m",
    "damping_Ns_per_m",
)


@pytest.fixture(scope="module")
def grids(tmp_path_factory: pytest.TempPathFactory) -> dict[str, SignedDistanceGrid]:
    """A closed sphere, an open cap of it (3 mm band, masked behind it and beyond the rim), a closed slab, and
    an open flat sheet (z = 0, faces up, 3 mm band): 1 mm grids."""
    cache = tmp_path_factory.mktemp("sdf")
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=RADIUS_M)
    keep = sphere.triangles_center[:, 2] > RADIUS_M * np.cos(np.radians(60.0))
    cap = sphere.submesh([np.flatnonzero(keep)], append=True)
    assert isinstance(cap, trimesh.Trimesh)
    slab = trimesh.creation.box(extents=[0.06, 0.06, 0.008])
    slab.apply_translation([0.0, 0.0, -0.004])
    sheet = trimesh.Trimesh(
        vertices=[[-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.05, 0.05, 0.0], [-0.05, 0.05, 0.0]],
        faces=[[0, 1, 2], [0, 2, 3]],
    )
    sheet = sheet.subdivide().subdivide()
    return {
        "sphere": SignedDistanceGrid.from_mesh(mesh=sphere, cache_dir=cache),
        "cap": SignedDistanceGrid.from_mesh(mesh=cap, band_m=3e-3, cache_dir=cache),
        "slab": SignedDistanceGrid.from_mesh(mesh=slab, cache_dir=cache),
        "sheet": SignedDistanceGrid.from_mesh(mesh=sheet, band_m=3e-3, cache_dir=cache),
    }


def _free_bodies(count: int, *, timestep_s: float = 1e-3, gravity: float = 0.0) -> mujoco.MjModel:
    bodies = "".join(
        f'<body name="b{i}"><freejoint/><inertial pos="0.002 0 0" mass="0.2" diaginertia="2e-5 2e-5 2e-5"/>'
        "</body>"
        for i in range(count)
    )
    return mujoco.MjModel.from_xml_string(
        f'<mujoco><option timestep="{timestep_s}" integrator="implicitfast" gravity="0 0 -{gravity}"/>'
        f"<worldbody>{bodies}</worldbody></mujoco>"
    )


def _interpolant_gradient(grid: SignedDistanceGrid, index: np.ndarray) -> np.ndarray:
    """(n, 3) gradient of the trilinear distance at (3, n) fractional indices, per index unit: the interpolant is
    linear along each axis within a cell, so its derivative along an axis is its value on the cell's far face
    minus its value on the near face (both by ``map_coordinates``)."""
    out = np.empty((index.shape[1], 3))
    for axis in range(3):
        near, far = index.copy(), index.copy()
        near[axis] = np.floor(index[axis])
        far[axis] = near[axis] + 1.0
        out[:, axis] = grid.distance_at(far) - grid.distance_at(near)
    return out


def _reference(
    patches: list[ContactPatch], grids: dict[str, SignedDistanceGrid], data: mujoco.MjData, nbody: int
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The lumped algorithm patch by patch, with map_coordinates and the checked public law functions."""
    n = len(patches)
    out = {name: np.zeros(n) for name in RESULT_FIELDS if name not in ("point_m", "normal")}
    out["point_m"] = np.full((n, 3), np.nan)
    out["normal"] = np.full((n, 3), np.nan)
    wrench = np.zeros((nbody, 6))
    xmat = data.xmat.reshape(-1, 3, 3)
    rootid = data.model.body_rootid

    def velocity(body: int, point: np.ndarray) -> np.ndarray:
        spin, linear = data.cvel[body, :3], data.cvel[body, 3:]
        return np.asarray(linear + np.cross(spin, point - data.subtree_com[rootid[body]]))

    for i, p in enumerate(patches):
        grid = grids[p.grid]
        world = p.points_a_m @ xmat[p.body_a].T + data.xpos[p.body_a]
        index = grid.index_coordinates((world - data.xpos[p.body_b]) @ xmat[p.body_b])
        penetration = -grid.distance_at(index)
        hit = penetration > 0.0
        out["penetration_m"][i] = max(float(penetration.max()), 0.0)
        if not hit.any():
            continue
        weight = penetration[hit]
        centroid = (index[:, hit] * weight).sum(axis=1) / weight.sum()
        # the force's direction: the penetration-weighted mean of the samples' unit distance gradients (the
        # trilinear interpolant's own derivative, here by central differences within the cell)
        gradients = _interpolant_gradient(grid, index[:, hit])
        units = gradients / np.linalg.norm(gradients, axis=1, keepdims=True)
        mean = (units * weight[:, None]).sum(axis=0)
        point = xmat[p.body_b] @ (centroid * grid.spacing_m + grid.origin_m) + data.xpos[p.body_b]
        normal = xmat[p.body_b] @ (mean / np.linalg.norm(mean))
        # δ̇: the rate of δ, i.e. the deepest sample's normal velocity (gradient at that sample)
        deepest = index[:, int(np.argmax(penetration))]
        deep_gradient = _interpolant_gradient(grid, deepest[:, None])[0]
        deep_point = xmat[p.body_b] @ (deepest * grid.spacing_m + grid.origin_m) + data.xpos[p.body_b]
        deep_normal = xmat[p.body_b] @ (deep_gradient / np.linalg.norm(deep_gradient))
        rate = -float((velocity(p.body_a, deep_point) - velocity(p.body_b, deep_point)) @ deep_normal)
        law = {
            "stiffness": p.law.stiffness_si,
            "exponent": p.law.exponent,
            "damping_Ns_per_m": p.law.damping_Ns_per_m,
            "d_max_m": p.law.d_max_m,
        }
        delta = out["penetration_m"][i]
        force = float(contact_force(delta, rate, **law))
        out["penetration_rate_m_s"][i] = rate
        out["force_N"][i] = force
        out["stiffness_N_per_m"][i] = contact_stiffness(delta, rate, **law)
        out["damping_Ns_per_m"][i] = contact_damping(
            delta, damping_Ns_per_m=p.law.damping_Ns_per_m, d_max_m=p.law.d_max_m
        )
        out["point_m"][i], out["normal"][i] = point, normal
        for body, sign in ((p.body_a, 1.0), (p.body_b, -1.0)):
            wrench[body, :3] += sign * force * normal
            wrench[body, 3:] += sign * np.cross(point - data.xipos[body], force * normal)
    wrench[0] = 0.0
    return out, wrench


def _near(rng: np.random.Generator, surface: np.ndarray, normal: np.ndarray, spread_m: float) -> np.ndarray:
    return np.asarray(surface + normal * rng.uniform(-spread_m, spread_m, (len(surface), 1)))


def _layout(rng: np.random.Generator) -> tuple[mujoco.MjModel, list[ContactPatch]]:
    """Six free bodies; patches on all four grids, several laws, samples within ~1 mm of their targets (some
    behind the open cap's band or past its rim, some far away)."""
    model = _free_bodies(6)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # all bodies at the origin, identity: body frames = world at rest
    direction = rng.standard_normal((300, 3))
    direction[:, 2] = -np.abs(direction[:, 2])
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    on_sphere = _near(rng, RADIUS_M * direction, direction, 5e-4)
    up = rng.standard_normal((200, 3))
    up[:, 2] = np.abs(up[:, 2]) + 0.6
    up /= np.linalg.norm(up, axis=1)[:, None]
    on_cap = np.concatenate(
        [_near(rng, RADIUS_M * up[:150], up[:150], 1e-3), (RADIUS_M - 5e-3) * up[150:]]  # last: behind band
    )
    sphere, cap, far = (
        ContactPatch(name=name, body_a=body, points_a_m=points, body_b=target, grid=grid, law=law)
        for name, body, points, target, grid, law in (
            ("sphere", 1, on_sphere, 0, "sphere", CARTILAGE_CARTILAGE_TABLE_3_2),
            ("cap", 3, on_cap, 1, "cap", SOFT),
            ("far", 3, on_cap + np.array([0.0, 0.0, 0.02]), 1, "cap", SOFT),
        )
    )
    patches = [sphere, cap, far]
    for e, body in enumerate((4, 5, 6)):
        square = np.column_stack([rng.uniform(-0.02, 0.02, (29, 2)), rng.uniform(-5e-4, 5e-4, 29)])
        for grid, target, law, lift in (("slab", 2, MENISCUS_CARTILAGE_TABLE_3_2, 0.0), ("sheet", 0, SOFT, 1e-4)):
            patches.append(
                ContactPatch(
                    name=f"element_{e}_{grid}",
                    body_a=body,
                    points_a_m=square + np.array([0.0, 0.0, lift]),
                    body_b=target,
                    grid=grid,
                    law=law,
                )
            )
    return model, patches


def _random_state(model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator, size: float) -> None:
    """Small random rotations and offsets about the rest pose (size 1: ≈ 1 mm, 0.03 rad), random velocities."""
    for body in range(model.nbody - 1):
        q = np.array([1.0, *(rng.normal(0.0, 0.015 * size, 3))])
        data.qpos[7 * body : 7 * body + 3] = rng.normal(0.0, 3e-4 * size, 3)
        data.qpos[7 * body + 3 : 7 * body + 7] = q / np.linalg.norm(q)
    data.qvel[:] = rng.normal(0.0, 0.05, model.nv)
    mujoco.mj_forward(model, data)


def _assert_results_close(result: ContactResult, expected: dict[str, np.ndarray]) -> None:
    for name in RESULT_FIELDS:
        actual = getattr(result, name)
        np.testing.assert_array_equal(np.isnan(actual), np.isnan(expected[name]), err_msg=name)
        scale = max(float(np.nanmax(np.abs(expected[name]))), 1e-30)
        np.testing.assert_allclose(actual, expected[name], rtol=1e-9, atol=1e-11 * scale, err_msg=name)


@pytest.mark.parametrize(
    ("cull_margin_m", "compiled"), [(1.5e-3, False), (None, False), (None, True), (1.5e-3, True), (0.3e-3, True)]
)
def test_lumped_evaluation_equals_the_straightforward_algorithm(
    grids: dict[str, SignedDistanceGrid], cull_margin_m: float | None, compiled: bool
) -> None:
    """Poses jump around and creep (culled lookups in between); every evaluation matches the reference, for the
    NumPy path (culled or not) and the compiled lookup (whose culling also drops samples farther than L × margin
    from the surface on the exact distance grids; the banded ones keep the clearance test alone)."""
    rng = np.random.default_rng(7)
    model, patches = _layout(rng)
    data = mujoco.MjData(model)
    contact = ContactModel(
        patches=patches, grids=grids, model=model, cull_margin_m=cull_margin_m, compiled=compiled
    )
    if compiled and cull_margin_m is not None:
        assert np.isfinite(contact._patch_far_penetration).any()  # the distance test is on (L = √3 grids)
    in_contact = 0
    for step in range(24):
        if step % 6 == 0:
            _random_state(model, data, rng, size=1.0)
        else:  # creep: ~0.05 mm per evaluation
            mujoco.mj_integratePos(model, data.qpos, np.full(model.nv, 0.05), 1e-3)
            mujoco.mj_forward(model, data)
        result = contact.apply(model, data)
        expected, wrench = _reference(patches, grids, data, model.nbody)
        _assert_results_close(result, expected)
        np.testing.assert_allclose(contact.applied_wrench, wrench, rtol=1e-9, atol=1e-11 * np.abs(wrench).max())
        in_contact += int(result.in_contact.sum())
        assert not result.in_contact[result.index("far")]
    assert in_contact > 24 * 5  # most patches touch at most poses


def _moving_contacts() -> tuple[mujoco.MjModel, list[ContactPatch]]:
    """A spinning ball thrown onto the open sheet (world) and a puck thrown onto a free slab, no gravity."""
    model = mujoco.MjModel.from_xml_string(
        """<mujoco><option timestep="5e-4" integrator="implicitfast" gravity="0 0 0"/><worldbody>
        <body name="ball" pos="-0.01 0 0.018"><freejoint/>
          <inertial pos="0 0 0" mass="0.2" diaginertia="2e-5 2e-5 2e-5"/></body>
        <body name="puck" pos="0.0 0.01 0.0615"><freejoint/>
          <inertial pos="0 0 0" mass="0.1" diaginertia="1e-5 1e-5 2e-5"/></body>
        <body name="slab" pos="0 0 0.06"><freejoint/>
          <inertial pos="0 0 -0.004" mass="0.5" diaginertia="1e-4 1e-4 2e-4"/></body>
        </worldbody></mujoco>"""
    )
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.015).vertices
    g = (np.arange(10) + 0.5) / 10 * 0.02 - 0.01
    x, y = np.meshgrid(g, g, indexing="ij")
    square = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    law = ContactLawParameters(stiffness_N_per_mm_pow_e=327.0, exponent=2.07, damping_Ns_per_mm=0.2)
    return model, [
        ContactPatch(name="ball", body_a=1, points_a_m=ball, body_b=0, grid="sheet", law=law),
        ContactPatch(name="puck", body_a=2, points_a_m=square, body_b=3, grid="slab", law=law),
    ]


@pytest.mark.parametrize("cull_margin_m", [0.3e-3, 1.5e-3])
def test_culled_evaluation_is_identical_to_the_full_lookup_at_every_step(
    grids: dict[str, SignedDistanceGrid],
    passive_callback: Install,
    mujoco_warnings: Warnings,
    cull_margin_m: float,
) -> None:
    model, patches = _moving_contacts()
    data = mujoco.MjData(model)
    data.qvel[:6] = [0.3, 0.1, -0.1, 5.0, -20.0, 3.0]  # ball: sliding, falling, spinning
    data.qvel[6:12] = [-0.1, 0.05, -0.08, 0.0, 0.0, 8.0]  # puck: onto the slab, spinning about z
    data.qvel[12:18] = [0.0, 0.0, 0.02, 1.0, 0.5, 0.0]  # slab: tumbling slowly towards the puck
    culled = ContactModel(patches=patches, grids=grids, model=model, cull_margin_m=cull_margin_m, compiled=False)
    full = ContactModel(patches=patches, grids=grids, model=model, cull_margin_m=None, compiled=False)
    looked_up: list[int] = []
    peak = np.zeros(2)

    def callback(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        expected = full.apply(m, d)
        expected_wrench = full.applied_wrench
        full.remove_applied(d)
        result = culled.apply(m, d)
        for name in RESULT_FIELDS:
            np.testing.assert_array_equal(getattr(result, name), getattr(expected, name), err_msg=name)
        np.testing.assert_array_equal(culled.applied_wrench, expected_wrench)
        looked_up.append(culled.looked_up_samples)
        peak[:] = np.maximum(peak, result.force_N)

    passive_callback(callback)
    for _ in range(600):
        mujoco.mj_step(model, data)

    assert np.all(peak > 1.0), peak  # both contacts happened ...
    assert data.qvel[2] > 0.0 and data.qvel[8] > 0.0  # ... and threw the ball and the puck back up
    counts = np.array(looked_up)
    assert np.mean(counts < culled.sample_count) > 0.5  # mostly culled ...
    assert len(np.unique(counts)) > 5  # ... with candidates refreshed as the bodies moved
    assert not mujoco_warnings(data)


@pytest.mark.parametrize("step_m", [2e-5, 1.3e-4, 7e-4])
def test_culled_evaluation_is_identical_when_driven_straight_into_the_surface(
    grids: dict[str, SignedDistanceGrid], step_m: float
) -> None:
    """Pure translation along the normal makes the move bound tight: a plate sinks through the slab's surface
    at a steady rate, with candidates refreshed only when the bound says so."""
    model = _free_bodies(1)
    data = mujoco.MjData(model)
    g = (np.arange(12) + 0.5) / 12 * 0.03 - 0.015
    x, y = np.meshgrid(g, g, indexing="ij")
    plate = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    # A second, tilted row of samples reaches the surface earlier than the plate.
    ramp = np.column_stack([np.linspace(-0.02, 0.02, 40), np.zeros(40), np.linspace(0.0, 4e-3, 40)])
    points = np.concatenate([plate, ramp])
    patches = [ContactPatch(name="plate", body_a=1, points_a_m=points, body_b=0, grid="sheet", law=SOFT)]
    culled = ContactModel(patches=patches, grids=grids, model=model, cull_margin_m=0.5e-3, compiled=False)
    full = ContactModel(patches=patches, grids=grids, model=model, cull_margin_m=None, compiled=False)
    data.qpos[3] = 1.0
    touched = 0
    looked_up = []
    for height in np.arange(6e-3, -2e-3, -step_m):
        data.qpos[2] = height
        mujoco.mj_forward(model, data)
        result, expected = culled.evaluate(model, data), full.evaluate(model, data)
        for name in RESULT_FIELDS:
            np.testing.assert_array_equal(getattr(result, name), getattr(expected, name), err_msg=name)
        touched += int(result.in_contact[0])
        looked_up.append(culled.looked_up_samples)
    assert touched > 0
    if step_m < 0.5e-3:  # else every step moves more than the margin: always a full lookup
        assert min(looked_up) < culled.sample_count


def test_compiled_lookup_equals_the_numpy_path_through_a_simulation(
    grids: dict[str, SignedDistanceGrid], passive_callback: Install, mujoco_warnings: Warnings
) -> None:
    """The ball and puck of the culling test, driven by the compiled model; the NumPy model (culled) reads the
    same states: results agree to round-off at every step, contacts happen and bounce back."""
    model, patches = _moving_contacts()
    data = mujoco.MjData(model)
    data.qvel[:6] = [0.3, 0.1, -0.1, 5.0, -20.0, 3.0]
    data.qvel[6:12] = [-0.1, 0.05, -0.08, 0.0, 0.0, 8.0]
    data.qvel[12:18] = [0.0, 0.0, 0.02, 1.0, 0.5, 0.0]
    compiled = ContactModel(patches=patches, grids=grids, model=model, cull_margin_m=0.3e-3, compiled=True)
    compiled_full = ContactModel(patches=patches, grids=grids, model=model, cull_margin_m=None, compiled=True)
    numpy_path = ContactModel(patches=patches, grids=grids, model=model, cull_margin_m=0.3e-3, compiled=False)
    peak = np.zeros(2)
    looked_up: list[int] = []

    def callback(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        expected = numpy_path.evaluate(m, d)
        full = compiled_full.evaluate(m, d)
        result = compiled.apply(m, d)
        looked_up.append(compiled.looked_up_samples)
        for name in RESULT_FIELDS:  # culling skips only samples that cannot penetrate: bit for bit
            np.testing.assert_array_equal(getattr(result, name), getattr(full, name), err_msg=name)
        for name in RESULT_FIELDS:
            actual, wanted = getattr(result, name), getattr(expected, name)
            np.testing.assert_array_equal(np.isnan(actual), np.isnan(wanted), err_msg=name)
            finite = np.abs(wanted[np.isfinite(wanted)])
            scale = max(float(finite.max()) if finite.size else 0.0, 1e-30)
            np.testing.assert_allclose(actual, wanted, rtol=1e-9, atol=1e-11 * scale, err_msg=name)
        peak[:] = np.maximum(peak, result.force_N)

    passive_callback(callback)
    for _ in range(600):
        mujoco.mj_step(model, data)
    assert np.all(peak > 1.0), peak
    assert data.qvel[2] > 0.0 and data.qvel[8] > 0.0
    counts = np.array(looked_up)
    assert np.mean(counts < compiled.sample_count) > 0.5  # mostly culled ...
    assert len(np.unique(counts)) > 5  # ... with candidates refreshed as the bodies moved
    assert not mujoco_warnings(data)
