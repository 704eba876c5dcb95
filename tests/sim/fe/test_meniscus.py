"""The FE meniscus reference (sim/fe/meniscus.py) on the analytic wedge ring and on Smith 2019."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation
from skfem import MeshTet

from sim.fe.meniscus import (
    FEResult,
    arc_extent_deg,
    dynamic_ramp_response,
    horn_angular_ranges,
    peripheral_load_point,
    polar_angles_deg,
    solve_meniscus_static,
    solve_meniscus_static_on_mesh,
)
from sim.fe.mesh import c_shaped_wedge_ring, tetrahedralize_surface

CENTRE = np.zeros(3)
AXIS = np.array([0.0, 0.0, 1.0])
OUTWARD = np.array([1.0, 0.0, 0.0])  # the ring's mid-arc periphery faces +x: a tensile (outward) pull


@pytest.fixture(scope="module")
def ring() -> trimesh.Trimesh:
    return c_shaped_wedge_ring()  # 270° arc, radii 10–20 mm, height 7 mm → 1.5 mm, gap facing −x


@pytest.fixture(scope="module")
def ring_meshes(ring: trimesh.Trimesh) -> dict[float, MeshTet]:
    return {h: tetrahedralize_surface(surface=ring, element_size_m=h) for h in (3e-3, 2e-3, 1.5e-3)}


@pytest.fixture(scope="module")
def load_point(ring: trimesh.Trimesh) -> np.ndarray:
    return peripheral_load_point(surface=ring, centre_m=np.array([0.0, 0.0, 0.0035]), direction=OUTWARD)


def _solve(mesh: MeshTet, load_point: np.ndarray, **kwargs: object) -> FEResult:
    arguments: dict[str, object] = {
        "mesh": mesh,
        "centre_m": CENTRE,
        "axis": AXIS,
        "load_point_m": load_point,
        "load_direction": OUTWARD,
    }
    arguments.update(kwargs)
    return solve_meniscus_static_on_mesh(**arguments)  # type: ignore[arg-type]


def test_peripheral_load_point(load_point: np.ndarray) -> None:
    np.testing.assert_allclose(load_point, [0.020, 0.0, 0.0035], atol=1e-9)


def test_horns_are_the_ends_of_the_c(ring: trimesh.Trimesh) -> None:
    angles = polar_angles_deg(points_m=ring.vertices, centre_m=CENTRE, axis=AXIS)
    np.testing.assert_allclose(angles, np.degrees(np.arctan2(ring.vertices[:, 1], ring.vertices[:, 0])) % 360)
    assert arc_extent_deg(points_m=ring.vertices, centre_m=CENTRE, axis=AXIS) == pytest.approx(270.0)
    first, second = horn_angular_ranges(
        points_m=ring.vertices, centre_m=CENTRE, axis=AXIS, horn_span_deg=10.0
    )
    np.testing.assert_allclose(first, (225.0, 235.0), atol=1e-5)  # the arc starts at −135°, counter-clockwise
    np.testing.assert_allclose(second, (125.0, 135.0), atol=1e-5)


def test_horn_selection_by_ranges_or_mask_is_the_same(
    ring_meshes: dict[float, MeshTet], load_point: np.ndarray
) -> None:
    mesh = ring_meshes[3e-3]
    auto = _solve(mesh, load_point, element_order=1)
    explicit = _solve(
        mesh, load_point, element_order=1, horn_fixed=[(225.0 - 1e-6, 235.0), (125.0, 135.0 + 1e-6)]
    )

    def mask(points: np.ndarray) -> np.ndarray:
        a = np.degrees(np.arctan2(points[:, 1], points[:, 0]))
        return np.abs(a) >= 125.0 - 1e-9

    by_mask = _solve(mesh, load_point, element_order=1, horn_fixed=mask)
    np.testing.assert_array_equal(auto.fixed_node_mask, explicit.fixed_node_mask)
    np.testing.assert_array_equal(auto.fixed_node_mask, by_mask.fixed_node_mask)
    assert auto.fixed_node_mask.sum() > 10
    np.testing.assert_allclose(auto.displacement_m[auto.fixed_node_mask], 0.0)
    assert by_mask.load_point_displacement_m == pytest.approx(auto.load_point_displacement_m, rel=1e-12)


def test_mesh_convergence_on_the_wedge_ring(
    ring_meshes: dict[float, MeshTet], load_point: np.ndarray
) -> None:
    """P2: the load-point displacement changes < 2 % between the two finest meshes (P1 changes 8 % there)."""
    results = [_solve(mesh, load_point) for mesh in ring_meshes.values()]
    displacement = [r.load_point_displacement_m for r in results]
    section = [r.section_displacement_m for r in results]
    assert all(d > 0 for d in displacement), "an outward pull moves the periphery outward"
    assert abs(displacement[-1] - displacement[-2]) / displacement[-1] < 0.02, displacement
    assert abs(section[-1] - section[-2]) / section[-1] < 0.01, section
    # the patch mean includes the local stretch under the load, so it exceeds the section mean
    assert displacement[-1] > section[-1]


@pytest.mark.parametrize("order", [1, 2])
def test_reactions_balance_the_applied_load(
    ring_meshes: dict[float, MeshTet], load_point: np.ndarray, order: int
) -> None:
    direction = np.array([1.0, 0.3, -0.2]) / np.linalg.norm([1.0, 0.3, -0.2])
    # The coarsest mesh: a load normalised with a quadrature other than its own is 1 % off there (P2).
    result = _solve(
        ring_meshes[3e-3], load_point, element_order=order, load_direction=direction, load_N=100.0
    )
    applied = 100.0 * direction
    assert np.linalg.norm(result.reaction_force_N + applied) <= 0.005 * 100.0
    np.testing.assert_allclose(result.load_direction, direction)
    assert result.load_point_displacement_m == pytest.approx(
        result.load_point_displacement_vector_m @ direction
    )


def test_ramp_history_is_linear_in_the_load(
    ring_meshes: dict[float, MeshTet], load_point: np.ndarray
) -> None:
    result = _solve(
        ring_meshes[3e-3], load_point, element_order=1, load_N=100.0, ramp_duration_s=1.0, n_time=11
    )
    np.testing.assert_allclose(result.time_s, np.linspace(0, 1, 11))
    np.testing.assert_allclose(result.load_history_N, np.linspace(0, 100, 11))
    np.testing.assert_allclose(
        result.load_point_displacement_history_m, np.linspace(0, 1, 11) * result.load_point_displacement_m
    )
    half = _solve(ring_meshes[3e-3], load_point, element_order=1, load_N=50.0)
    assert half.load_point_displacement_m == pytest.approx(0.5 * result.load_point_displacement_m, rel=1e-10)
    assert result.compliance_m_per_N == pytest.approx(result.load_point_displacement_m / 100.0)


def test_ramp_is_quasi_static(ring_meshes: dict[float, MeshTet], load_point: np.ndarray) -> None:
    """Newmark transient of the undamped ring under the 1 s ramp stays within 1/(ω₁T) of the static line."""
    mesh = ring_meshes[3e-3]
    static = _solve(mesh, load_point, element_order=1, check_dynamics=True)
    assert static.first_natural_frequency_Hz is not None and static.quasi_static_error_bound is not None
    assert static.first_natural_frequency_Hz > 100.0
    assert static.quasi_static_error_bound < 2e-3
    period = 1.0 / static.first_natural_frequency_Hz
    t, u = dynamic_ramp_response(
        mesh=mesh,
        centre_m=CENTRE,
        axis=AXIS,
        load_point_m=load_point,
        load_direction=OUTWARD,
        element_order=1,
        time_step_s=period / 16,
    )
    quasi_static = static.load_point_displacement_m * t / t[-1]
    deviation = np.abs(u - quasi_static).max() / static.load_point_displacement_m
    assert deviation < 2.0 * static.quasi_static_error_bound
    assert deviation > 0.1 * static.quasi_static_error_bound, "the transient is resolved, not filtered out"


def test_rigidly_moving_the_problem_moves_the_solution(
    ring_meshes: dict[float, MeshTet], load_point: np.ndarray
) -> None:
    """Cylindrical material axes and horn angles follow the centre and axis, whatever their orientation."""
    mesh = ring_meshes[3e-3]
    reference = _solve(mesh, load_point)
    q = Rotation.from_rotvec([0.4, -1.1, 0.7]).as_matrix()
    shift = np.array([0.01, -0.03, 0.02])
    moved = solve_meniscus_static_on_mesh(
        mesh=MeshTet(q @ mesh.p + shift[:, None], mesh.t),
        centre_m=shift,
        axis=q @ AXIS,
        load_point_m=q @ load_point + shift,
        load_direction=q @ OUTWARD,
    )
    np.testing.assert_array_equal(moved.fixed_node_mask, reference.fixed_node_mask)
    scale = np.abs(reference.displacement_m).max()
    np.testing.assert_allclose(moved.displacement_m, reference.displacement_m @ q.T, atol=1e-8 * scale)
    assert moved.load_point_displacement_m == pytest.approx(reference.load_point_displacement_m, rel=1e-8)


def test_rejects_a_load_point_off_the_surface(ring_meshes: dict[float, MeshTet]) -> None:
    with pytest.raises(ValueError, match="from the mesh surface"):
        _solve(ring_meshes[3e-3], np.array([0.04, 0.0, 0.0035]), element_order=1)
    with pytest.raises(ValueError, match="selects no mesh vertex"):
        _solve(ring_meshes[3e-3], np.array([0.02, 0.0, 0.0035]), horn_fixed=[(170.0, 190.0)])


@pytest.mark.smith
def test_smith2019_medial_meniscus(smith2019: Path) -> None:
    """The thesis's set-up on a real meniscus: horns at the ends of a ~280° arc, a medial peripheral pull."""
    surface = trimesh.load(smith2019 / "Geometry" / "smith2019-R-medial-meniscus.stl")
    assert isinstance(surface, trimesh.Trimesh)
    centre = surface.center_mass
    up = np.array([0.0, 1.0, 0.0])  # OpenSim y is superior
    medial = np.array([0.0, 0.0, -1.0])  # OpenSim z is right: medial for the right knee
    assert 270.0 < arc_extent_deg(points_m=surface.vertices, centre_m=centre, axis=up) < 290.0
    point = peripheral_load_point(surface=surface, centre_m=centre, direction=medial)
    result = solve_meniscus_static(
        surface=surface,
        centre_m=centre,
        axis=up,
        load_point_m=point,
        load_direction=medial,
        element_size_m=2e-3,
    )
    assert np.linalg.norm(result.reaction_force_N + 100.0 * medial) < 0.5
    assert 1e-3 < result.load_point_displacement_m < 3e-2
    assert result.fixed_node_mask.sum() > 20


@pytest.mark.smith
def test_a_mesh_too_coarse_for_a_horn_is_refused_naming_the_field(smith2019: Path) -> None:
    """The calibration clamps each horn element's angular span; a 4 mm FE mesh of the Smith 2019 medial meniscus
    has no vertex in one of them (a 2 mm arc): refused naming fe_element_size_mm and the size that fits, instead
    of an FE with one horn free (or the bare 'selects no mesh vertex')."""
    from sim.calibration.meniscus_case import FESettings, build_case, solve_fe_reference
    from sim.errors import GeometryError
    from sim.geometry.smith2019 import convert
    from sim.model.geometry_source import load_geometry

    spec = convert(folder=smith2019)
    case = build_case(side="medial", surface=load_geometry(spec=spec).medial_meniscus, n_elements=29)
    with pytest.raises(GeometryError, match=r"fe_element_size_mm = 4 is too coarse.*use an element size ≤ 2\.\d mm"):
        solve_fe_reference(case=case, settings=FESettings(element_size_m=4e-3, element_order=1))
