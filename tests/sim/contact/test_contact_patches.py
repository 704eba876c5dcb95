"""ContactModel in MuJoCo: sphere-on-plane closed form, action = reaction, velocities, distributed mode."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import pytest
import trimesh

from sim.contact.patches import ContactModel, ContactPatch, surface_samples
from sim.contact.sdf import SignedDistanceGrid
from sim.forces.contact_law import CARTILAGE_CARTILAGE_TABLE_3_2, ContactLawParameters, stiffness_to_si

Install = Callable[[Callable[[mujoco.MjModel, mujoco.MjData], None]], None]
Warnings = Callable[[mujoco.MjData], dict[str, int]]
RADIUS_M = 0.02
GRAVITY = 9.81


def _slide_ball(*, timestep_s: float, integrator: str, height_m: float) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(
        f"""<mujoco><option timestep="{timestep_s}" integrator="{integrator}" gravity="0 0 -{GRAVITY}"/>
        <worldbody><body name="ball" pos="0 0 {height_m}"><joint name="z" type="slide" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="1" diaginertia="1e-4 1e-4 1e-4"/></body></worldbody></mujoco>"""
    )


@pytest.mark.parametrize(
    ("timestep_s", "integrator", "damping_Ns_per_mm"),
    [
        # Table 3.2's B = 5 Ns/mm is explicit here: on 1 kg it needs dt < 2m/B = 0.4 ms (diverges at 1 ms).
        (1e-3, "implicitfast", 0.5),
        (2e-4, "discrete", 5.0),
    ],
)
def test_sphere_cap_on_slab_settles_at_the_closed_form_penetration(
    slab_grid: SignedDistanceGrid,
    sphere_cap: np.ndarray,
    passive_callback: Install,
    mujoco_warnings: Warnings,
    timestep_s: float,
    integrator: str,
    damping_Ns_per_mm: float,
) -> None:
    law = ContactLawParameters(
        stiffness_N_per_mm_pow_e=327.0, exponent=2.07, damping_Ns_per_mm=damping_Ns_per_mm
    )
    model = _slide_ball(timestep_s=timestep_s, integrator=integrator, height_m=RADIUS_M + 0.5e-3)
    data = mujoco.MjData(model)
    patch = ContactPatch(name="cap", body_a=1, points_a_m=sphere_cap, body_b=0, grid="slab", law=law)
    contact = ContactModel(patches=[patch], grids={"slab": slab_grid}, model=model)
    last = []
    passive_callback(lambda m, d: last.append(contact.apply(m, d)))

    for _ in range(round(1.5 / timestep_s)):
        mujoco.mj_step(model, data)

    weight = 1.0 * GRAVITY
    k_si = stiffness_to_si(k_N_per_mm_pow_e=327.0, exponent=2.07)
    expected = (weight / k_si) ** (1.0 / 2.07)  # 0.184 mm
    result = last[-1]
    assert result.penetration_m[0] == pytest.approx(expected, rel=0.01)
    assert -(data.qpos[0] + 0.5e-3) == pytest.approx(expected, rel=0.01)  # the pole sample's depth
    assert result.force_N[0] == pytest.approx(weight, rel=1e-3)
    np.testing.assert_allclose(result.normal[0], [0.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(result.point_m[0, :2], 0.0, atol=1e-9)
    assert abs(result.penetration_rate_m_s[0]) < 1e-6
    # dF/dδ of k δ^e at equilibrium is e W / δ.
    assert result.stiffness_N_per_m[0] == pytest.approx(2.07 * weight / expected, rel=0.03)
    assert result.damping_Ns_per_m[0] == pytest.approx(damping_Ns_per_mm * 1e3)
    np.testing.assert_allclose(data.xfrc_applied[1, :3], [0.0, 0.0, result.force_N[0]], atol=1e-9)
    assert not mujoco_warnings(data)


def test_forces_on_the_two_bodies_are_equal_and_opposite_and_conserve_momentum(
    slab_grid: SignedDistanceGrid,
    sphere_cap: np.ndarray,
    passive_callback: Install,
    mujoco_warnings: Warnings,
) -> None:
    # Two free bodies, no gravity: a sphere cap flies at an off-centre spot of a free slab and bounces off.
    model = mujoco.MjModel.from_xml_string(
        """<mujoco><option timestep="5e-4" integrator="implicitfast" gravity="0 0 0"/><worldbody>
        <body name="ball" pos="0.015 0.005 0.0215"><freejoint/>
          <inertial pos="0 0 0" mass="1" diaginertia="2e-4 2e-4 2e-4"/></body>
        <body name="slab" pos="0 0 0"><freejoint/>
          <inertial pos="0 0 0" mass="2" diaginertia="1e-3 1e-3 2e-3"/></body>
        </worldbody></mujoco>"""
    )
    data = mujoco.MjData(model)
    data.qvel[:3] = [0.0, 0.0, -0.2]
    data.qvel[3:6] = [1.0, -2.0, 0.5]  # spinning, so the contact point velocity needs ω × r
    law = ContactLawParameters(stiffness_N_per_mm_pow_e=327.0, exponent=2.07, damping_Ns_per_mm=0.5)
    patch = ContactPatch(name="cap", body_a=1, points_a_m=sphere_cap, body_b=2, grid="slab", law=law)
    contact = ContactModel(patches=[patch], grids={"slab": slab_grid}, model=model)
    mujoco.mj_forward(model, data)
    mujoco.mj_subtreeVel(model, data)
    momentum0 = data.subtree_linvel[0].copy() * 3.0
    angular0 = data.subtree_angmom[0].copy()

    peak = 0.0

    def callback(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        nonlocal peak
        result = contact.apply(m, d)
        peak = max(peak, float(result.force_N[0]))
        wrench = contact.applied_wrench
        np.testing.assert_allclose(wrench[1, :3], -wrench[2, :3], atol=1e-9)
        # Torques about each COM balance too: total moment about the world origin is zero.
        moment = sum(wrench[b, 3:] + np.cross(d.xipos[b], wrench[b, :3]) for b in (1, 2))
        np.testing.assert_allclose(moment, 0.0, atol=1e-9)

    passive_callback(callback)
    for _ in range(400):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    mujoco.mj_subtreeVel(model, data)

    assert peak > 10.0  # there was a collision ...
    assert data.qvel[8] < -0.03  # ... that pushed the slab away (6 dofs of the ball, then the slab's)
    np.testing.assert_allclose(data.subtree_linvel[0] * 3.0, momentum0, atol=1e-9)
    np.testing.assert_allclose(data.subtree_angmom[0], angular0, atol=1e-6 * float(np.linalg.norm(angular0)))
    assert not mujoco_warnings(data)


def _advanced(model: mujoco.MjModel, data: mujoco.MjData, h: float) -> mujoco.MjData:
    """A copy of the state moved on by h seconds at its velocities (positions integrated, forward computed)."""
    qpos = data.qpos.copy()
    mujoco.mj_integratePos(model, qpos, data.qvel, h)
    later = mujoco.MjData(model)
    later.qpos[:], later.qvel[:] = qpos, data.qvel
    mujoco.mj_forward(model, later)
    return later


def test_penetration_rate_is_the_time_derivative_of_penetration(slab_grid: SignedDistanceGrid) -> None:
    # A single sample on a child body of a moving, spinning free root: cvel's reference point (the root's
    # subtree COM) differs from the body, so a wrong convention shows as a wrong rate.
    model = mujoco.MjModel.from_xml_string(
        """<mujoco><worldbody>
        <body name="root" pos="0.01 0 0.03"><freejoint/><inertial pos="0.005 0 0" mass="1" diaginertia="1 1
        1"/>
          <body name="arm" pos="0 0.01 0"><joint type="hinge" axis="1 0 0" pos="0 -0.005 0"/>
            <inertial pos="0 0.01 0" mass="0.3" diaginertia="0.1 0.1 0.1"/></body></body>
        </worldbody></mujoco>"""
    )
    data = mujoco.MjData(model)
    data.qvel[:] = [0.02, -0.01, -0.05, 0.8, -0.6, 0.4, 2.0]
    law = CARTILAGE_CARTILAGE_TABLE_3_2
    patch = ContactPatch(
        name="tip", body_a=2, points_a_m=np.array([[0.0, 0.02, -0.0305]]), body_b=0, grid="slab", law=law
    )
    contact = ContactModel(patches=[patch], grids={"slab": slab_grid}, model=model)
    mujoco.mj_forward(model, data)
    result = contact.evaluate(model, data)
    assert result.penetration_m[0] > 0.0

    h = 1e-7
    moved = contact.evaluate(model, _advanced(model, data, h))

    finite_difference = (moved.penetration_m[0] - result.penetration_m[0]) / h
    assert result.penetration_rate_m_s[0] == pytest.approx(finite_difference, rel=1e-4, abs=1e-8)
    assert abs(result.penetration_rate_m_s[0]) > 1e-3


@pytest.mark.parametrize("compiled", [True, False])
def test_lumped_penetration_rate_follows_the_deepest_sample_of_a_tilting_patch(
    slab_grid: SignedDistanceGrid, compiled: bool
) -> None:
    # A flat 20 × 20 mm pad, tilted about x so its +y edge dips into the slab, rolls further about x while it
    # slides along x: δ (the deepest sample's depth) grows at ω × (edge's lever), whereas the penetration-weighted
    # centroid, nearer the pad's middle, moves into the slab more slowly. δ̇ must be the rate of δ — with the
    # centroid's normal velocity the eq 2-2 damper reads a wrong (here ~40 % low) rate.
    model = mujoco.MjModel.from_xml_string(
        """<mujoco><worldbody><body name="pad" pos="0 0 0.0005"><freejoint/>
        <inertial pos="0 0 0" mass="1" diaginertia="1e-4 1e-4 1e-4"/></body></worldbody></mujoco>"""
    )
    data = mujoco.MjData(model)
    tilt = np.radians(4.0)
    data.qpos[3:7] = [np.cos(-tilt / 2), np.sin(-tilt / 2), 0.0, 0.0]  # +y edge down
    data.qvel[:] = [0.03, 0.0, 0.0, -0.5, 0.0, 0.0]  # slide along x, roll the +y edge further down
    g = np.linspace(-0.01, 0.01, 11)
    pad = np.array([[x, y, 0.0] for x in g for y in g])
    patch = ContactPatch(
        name="pad", body_a=1, points_a_m=pad, body_b=0, grid="slab", law=CARTILAGE_CARTILAGE_TABLE_3_2
    )
    contact = ContactModel(patches=[patch], grids={"slab": slab_grid}, model=model, compiled=compiled)
    mujoco.mj_forward(model, data)
    result = contact.evaluate(model, data)
    assert result.penetration_m[0] > 1e-4

    h = 1e-6
    later = contact.evaluate(model, _advanced(model, data, h))
    finite_difference = (later.penetration_m[0] - result.penetration_m[0]) / h
    # the deepest row sits 10 mm from the pad's centre line: δ̇ = ω × 10 mm × cos(tilt) = 5 mm/s
    assert finite_difference == pytest.approx(0.5 * 0.01 * np.cos(tilt), rel=1e-3)
    assert result.penetration_rate_m_s[0] == pytest.approx(finite_difference, rel=1e-3)


def test_apply_replaces_its_own_contribution_and_keeps_other_forces(
    slab_grid: SignedDistanceGrid, sphere_cap: np.ndarray
) -> None:
    model = _slide_ball(timestep_s=1e-3, integrator="implicitfast", height_m=RADIUS_M - 0.2e-3)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    patch = ContactPatch(
        name="cap", body_a=1, points_a_m=sphere_cap, body_b=0, grid="slab", law=CARTILAGE_CARTILAGE_TABLE_3_2
    )
    contact = ContactModel(patches=[patch], grids={"slab": slab_grid}, model=model)
    external = np.array([1.0, 2.0, -3.0, 0.1, 0.2, 0.3])
    data.xfrc_applied[1] = external

    first = contact.apply(model, data)
    contact.apply(model, data)  # same state again: no accumulation
    force = first.force_N[0]
    assert force > 0.0
    np.testing.assert_allclose(
        data.xfrc_applied[1], external + np.array([0.0, 0.0, force, 0.0, 0.0, 0.0]), atol=1e-9
    )

    contact.remove_applied(data)
    np.testing.assert_allclose(data.xfrc_applied[1], external, atol=1e-12)


def _flat_square(*, side_m: float, count: int) -> np.ndarray:
    g = (np.arange(count) + 0.5) / count * side_m - side_m / 2
    x, y = np.meshgrid(g, g, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def test_distributed_equals_lumped_under_uniform_penetration_and_maps_pressure(
    slab_grid: SignedDistanceGrid,
) -> None:
    model = mujoco.MjModel.from_xml_string(
        """<mujoco><worldbody><body name="plate" pos="0 0 -0.0002"><joint type="slide" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody></mujoco>"""
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    law = CARTILAGE_CARTILAGE_TABLE_3_2
    uniform = ContactPatch(
        name="plate", body_a=1, points_a_m=_flat_square(side_m=0.02, count=10), body_b=0, grid="slab", law=law
    )
    lumped = ContactModel(patches=[uniform], grids={"slab": slab_grid}, model=model).evaluate(model, data)
    distributed = ContactModel(
        patches=[uniform], grids={"slab": slab_grid}, model=model, mode="distributed"
    ).evaluate(model, data)

    assert lumped.force_N[0] == pytest.approx(law.stiffness_si * 2e-4**law.exponent, rel=1e-6)
    assert distributed.force_N[0] == pytest.approx(lumped.force_N[0], rel=1e-9)
    np.testing.assert_allclose(distributed.normal[0], [0.0, 0.0, 1.0], atol=1e-9)
    assert distributed.sample_force_N is not None and distributed.sample_point_m is not None
    np.testing.assert_allclose(distributed.sample_force_N, lumped.force_N[0] / 100, rtol=1e-9)
    np.testing.assert_allclose(distributed.sample_point_m[:, 2], -2e-4, atol=1e-12)

    # Only half of the samples penetrate: the distributed force halves, the lumped one does not.
    half = _flat_square(side_m=0.02, count=10)
    half[half[:, 0] > 0.0, 2] = 1e-3
    step = ContactPatch(name="plate", body_a=1, points_a_m=half, body_b=0, grid="slab", law=law)
    step_lumped = ContactModel(patches=[step], grids={"slab": slab_grid}, model=model).evaluate(model, data)
    step_distributed = ContactModel(
        patches=[step], grids={"slab": slab_grid}, model=model, mode="distributed"
    ).evaluate(model, data)
    assert step_lumped.force_N[0] == pytest.approx(lumped.force_N[0], rel=1e-9)
    assert step_distributed.force_N[0] == pytest.approx(lumped.force_N[0] / 2, rel=1e-9)
    assert step_distributed.point_m[0, 0] == pytest.approx(-0.005, abs=1e-9)  # centre of pressure
    assert step_lumped.point_m[0, 0] == pytest.approx(-0.005, abs=1e-9)  # penetration-weighted centroid


def test_results_follow_the_caller_order_across_grids(
    slab_grid: SignedDistanceGrid, sphere_cap: np.ndarray
) -> None:
    model = _slide_ball(timestep_s=1e-3, integrator="implicitfast", height_m=RADIUS_M - 0.1e-3)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    points = sphere_cap
    deeper = points - [0.0, 0.0, 0.1e-3]
    law = CARTILAGE_CARTILAGE_TABLE_3_2
    patches = [
        ContactPatch(name="a", body_a=1, points_a_m=points, body_b=0, grid="slab", law=law),
        ContactPatch(name="b", body_a=1, points_a_m=deeper, body_b=0, grid="other", law=law),
        ContactPatch(
            name="c",
            body_a=1,
            points_a_m=deeper + np.array([0.0, 0.0, 0.3e-3]),
            body_b=0,
            grid="slab",
            law=law,
        ),
    ]
    result = ContactModel(
        patches=patches, grids={"slab": slab_grid, "other": slab_grid}, model=model
    ).evaluate(model, data)
    assert result.names == ("a", "b", "c")
    np.testing.assert_allclose(result.penetration_m, [0.1e-3, 0.2e-3, 0.0], atol=1e-12)
    assert result.index("b") == 1
    assert np.all(np.isnan(result.point_m[2])) and not result.in_contact[2]


def test_surface_samples_share_the_area() -> None:
    mesh = trimesh.creation.box(extents=[0.02, 0.02, 0.02])
    points, areas = surface_samples(mesh=mesh, count=200, seed=3)
    assert points.shape[1] == 3 and 0 < len(points) <= 200
    assert areas.sum() == pytest.approx(mesh.area)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"body_a": 7}, "body_a must be a body id"),
        ({"grid": "nowhere"}, "grid 'nowhere'"),
        ({"points_a_m": np.zeros((0, 3))}, "points_a_m"),
        ({"body_b": 1}, "must differ"),
        ({"point_areas_m2": np.ones(3)}, "point_areas_m2"),
    ],
)
def test_bad_patches_are_refused_with_the_field_named(
    slab_grid: SignedDistanceGrid, sphere_cap: np.ndarray, change: dict[str, object], message: str
) -> None:
    model = _slide_ball(timestep_s=1e-3, integrator="implicitfast", height_m=0.05)
    fields: dict[str, object] = {
        "name": "cap",
        "body_a": 1,
        "points_a_m": sphere_cap,
        "body_b": 0,
        "grid": "slab",
        "law": CARTILAGE_CARTILAGE_TABLE_3_2,
    }
    fields.update(change)
    with pytest.raises(ValueError, match=message):
        ContactModel(patches=[ContactPatch(**fields)], grids={"slab": slab_grid}, model=model)  # type: ignore[arg-type]
