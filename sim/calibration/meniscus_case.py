"""The meniscus calibration case of one side: discrete-element twin and FE reference under identical loading.

Thesis §2.2.1: "Identical boundary conditions were defined for finite element and multibody models such that
elements at the horn attachment sites of each meniscus were fixed and a single force was applied along the
periphery of the tissue ... A medial load was applied to the medial meniscus and a lateral load applied to the
lateral meniscus. Displacement along the axis of force was measured as a function of time."

What "identical" means here:

* the meniscus is divided with ``sim.geometry.meniscus_division.divide_meniscus`` (as the knee model does);
  the first and last elements of the arc are the horn elements: fixed in the twin, and in the FE model every
  node inside their angular spans (about the division's centre and axis) is clamped;
* the force acts at the periphery point where a ray from the division's centre along the force direction (−x
  medial, +x lateral in the knee frame) last leaves the meniscus surface; in the twin it is fixed to the
  element whose angular span holds that point, in the FE model it is spread over a small patch about it;
* the FE cylindrical material axes (θ, r, z) are about the same centre and axis;
* the displacement compared is the load point's along the force: the FE patch's kernel-weighted mean, the
  twin's material point on the loaded element.
"""

from __future__ import annotations

import time
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
import trimesh
from numpy.typing import NDArray

from sim.calibration.meniscus_twin import TwinGeometry, element_chain
from sim.errors import GeometryError

FloatArray = NDArray[np.float64]
Side = Literal["medial", "lateral"]

LOAD_DIRECTION: dict[str, FloatArray] = {
    "medial": np.array([-1.0, 0.0, 0.0]),
    "lateral": np.array([1.0, 0.0, 0.0]),
}
"""Thesis: medial meniscus loaded medially, lateral laterally (knee frame, x lateral)."""


@dataclass(frozen=True)
class FESettings:
    """FE reference settings (``sim.fe.solve_meniscus_static`` arguments, SI)."""

    element_size_m: float = 1.0e-3
    element_order: int = 2
    load_patch_radius_m: float = 3.0e-3
    fibre_shear_modulus_Pa: float = 57.7e6


@dataclass
class FEReference:
    """The FE solution the twin is calibrated against (linear, so u(t) = u(F_end) · F(t)/F_end).

    Attributes:
        peak_displacement_m: load-point displacement along the force at the end of the ramp, m.
        section_displacement_m: mean displacement along the force of the section about the load point, m.
        nodes_m: (n, 3) mesh vertices, m.
        surface_faces: (f, 3) boundary triangles (vertex indices).
        nodal_displacement_m: (n, 3) vertex displacement at the end of the ramp, m.
        fixed_nodes: (n,) vertices clamped at the horns.
        n_dofs: unknowns; element_order: 1 or 2.
        reaction_force_N: (3,) sum of the horn reactions, N (≈ −F).
        wall_time_s: mesh + assembly + solve, s.
        notes: material and mesh facts.
    """

    peak_displacement_m: float
    section_displacement_m: float
    nodes_m: FloatArray
    surface_faces: NDArray[np.int64]
    nodal_displacement_m: FloatArray
    fixed_nodes: NDArray[np.bool_]
    n_dofs: int
    element_order: int
    reaction_force_N: FloatArray
    wall_time_s: float
    notes: list[str] = field(default_factory=list)


@dataclass
class MeniscusCase:
    """One side's calibration case.

    Attributes:
        side: "medial" or "lateral".
        twin: the twin geometry (horn elements fixed, load case set).
        fe: the FE reference (None until solved).
        element_meshes: the discrete elements' closed meshes, tibia frame, m.
        surface: the whole meniscus surface, m.
        centre_m, axis: the division's centre and axis.
        element_angles_deg: (n, 2) angular span (start, end) of each element about the centre, deg, in the
            polar convention of ``sim.fe.polar_angles_deg`` (counter-clockwise about the axis).
        horn_elements: indices of the fixed elements.
        notes: geometry facts.
    """

    side: Side
    twin: TwinGeometry
    fe: FEReference | None
    element_meshes: list[trimesh.Trimesh]
    surface: trimesh.Trimesh
    centre_m: FloatArray
    axis: FloatArray
    element_angles_deg: FloatArray
    horn_elements: tuple[int, ...]
    notes: list[str] = field(default_factory=list)

    def fe_curve_m(self, time_s: FloatArray) -> FloatArray:
        """Reference displacement along the force at ``time_s`` (linear ramp), m."""
        if self.fe is None:
            raise ValueError("the FE reference has not been solved")
        t = np.asarray(time_s, dtype=float)
        return self.fe.peak_displacement_m * np.clip(t / self.twin.ramp_time_s, 0.0, 1.0)

    def fe_element_displacement_m(self) -> FloatArray:
        """(n, 3) mean FE vertex displacement inside each element's angular span at the end of the ramp, m."""
        if self.fe is None:
            raise ValueError("the FE reference has not been solved")
        angles = _polar_deg(self.fe.nodes_m, self.centre_m, self.axis)
        out = np.zeros((len(self.element_meshes), 3))
        for i, (a0, a1) in enumerate(self.element_angles_deg):
            inside = _in_span(angles, a0, a1)
            if inside.any():
                out[i] = self.fe.nodal_displacement_m[inside].mean(axis=0)
        return out


def _attr(obj: Any, *names: str, default: Any = None) -> Any:
    for name in names:
        if hasattr(obj, name):
            return getattr(obj, name)
    return default


def _polar_basis(axis: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The in-plane basis of ``sim.fe.polar_angles_deg`` (0° along +x projected, 90° = axis × that)."""
    from sim.fe import polar_angles_deg

    # Derive the basis from the FE convention itself so that both agree by construction.
    e1 = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = e1 - (e1 @ axis) * axis
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    check = polar_angles_deg(points_m=np.array([e2]), centre_m=np.zeros(3), axis=axis)[0]
    if not np.isclose(check, 90.0, atol=1e-6):  # pragma: no cover - guards a convention change in sim.fe
        raise RuntimeError(f"sim.fe.polar_angles_deg convention changed (e2 at {check}°)")
    return e1, e2


def _polar_deg(points: FloatArray, centre: FloatArray, axis: FloatArray) -> FloatArray:
    e1, e2 = _polar_basis(axis)
    d = np.asarray(points, dtype=float).reshape(-1, 3) - centre
    return np.asarray(np.degrees(np.arctan2(d @ e2, d @ e1)) % 360.0)


def _in_span(angles: FloatArray, start: float, end: float, pad: float = 1e-6) -> NDArray[np.bool_]:
    """Angles within the counter-clockwise span start → end (deg), padded by ``pad``."""
    width = (end - start) % 360.0
    return np.asarray((angles - start + pad) % 360.0 <= width + 2 * pad)


def _element_span(mesh: trimesh.Trimesh, centre: FloatArray, axis: FloatArray) -> tuple[float, float]:
    """(start, end) counter-clockwise angular span of a wedge element's vertices, deg."""
    angles = _polar_deg(np.asarray(mesh.vertices), centre, axis)
    a = np.sort(angles)
    gaps = np.diff(np.concatenate([a, [a[0] + 360.0]]))
    i = int(np.argmax(gaps))
    start = float(a[(i + 1) % a.size])
    return start, (start + 360.0 - float(gaps[i])) % 360.0


def build_case(
    *,
    side: Side,
    surface: trimesh.Trimesh,
    n_elements: int,
    density_kg_m3: float = 1100.0,
    load_N: float = 100.0,
    ramp_time_s: float = 1.0,
    n_time: int = 101,
    label: str = "",
) -> MeniscusCase:
    """Divide the meniscus and set up the twin's load case (no FE yet).

    Args:
        side: "medial" (force −x) or "lateral" (+x).
        surface: closed meniscus surface in the tibia frame (knee axes), m.
        n_elements: discrete elements (thesis: 29 medial, 32 lateral).
        density_kg_m3: meniscus density (thesis: 1100).
        load_N, ramp_time_s, n_time: the load ramp and its sampling.
        label: free text for the records.
    """
    from sim.fe import peripheral_load_point
    from sim.geometry.meniscus_division import divide_meniscus

    if side not in LOAD_DIRECTION:
        raise ValueError(f"side must be 'medial' or 'lateral', got {side!r}")
    axis = np.array([0.0, 0.0, 1.0])
    division = divide_meniscus(mesh=surface, n_elements=n_elements, density_kg_m3=density_kg_m3, axis=tuple(axis))
    elements = list(division.elements)
    links = list(division.links)
    centre = np.asarray(
        _attr(division, "centre_m", "center_m", "centre", "center", default=surface.centroid), dtype=float
    ).reshape(3)
    meshes = [e.mesh for e in elements]
    spans = np.array([_element_span(m, centre, axis) for m in meshes])
    horn_flags = [bool(_attr(e, "is_horn", "horn", default=False)) for e in elements]
    if not any(horn_flags):
        horn_flags = [i in (0, len(elements) - 1) for i in range(len(elements))]
    direction = LOAD_DIRECTION[side]
    load_point = peripheral_load_point(surface=surface, centre_m=centre, direction=direction)
    load_angle = float(_polar_deg(load_point[None, :], centre, axis)[0])
    holding = [i for i, (a0, a1) in enumerate(spans) if _in_span(np.array([load_angle]), a0, a1)[0]]
    if holding:
        load_element = holding[0]
    else:  # the ray leaves through a gap between spans (round-off): nearest element centre
        load_element = int(np.argmin([np.linalg.norm(np.asarray(e.com_m) - load_point) for e in elements]))
    if horn_flags[load_element]:
        raise ValueError(f"the {side} load point falls on a fixed horn element ({load_element}); cannot load it")
    chain, twin_links = element_chain(
        coms_m=[e.com_m for e in elements],
        masses_kg=[e.mass_kg for e in elements],
        inertias_kg_m2=[e.inertia_kg_m2 for e in elements],
        # FIELD semantics (sim.forces.field_link): marker I at the centre of element i + 1, as in the knee model.
        link_points_m=[elements[i + 1].com_m for i in range(len(links))],
        link_frames=[_attr(link, "frame", "frame_matrix") for link in links],
        fixed=horn_flags,
    )
    twin = TwinGeometry(
        elements=chain,
        links=twin_links,
        load_element=load_element,
        load_point_m=load_point,
        load_direction=direction,
        load_N=load_N,
        ramp_time_s=ramp_time_s,
        n_time=n_time,
        label=label or f"{side} meniscus",
    )
    total_mass = float(sum(e.mass_kg for e in elements))
    return MeniscusCase(
        side=side,
        twin=twin,
        fe=None,
        element_meshes=meshes,
        surface=surface,
        centre_m=centre,
        axis=axis,
        element_angles_deg=spans,
        horn_elements=tuple(i for i, f in enumerate(horn_flags) if f),
        notes=[
            f"{len(elements)} elements, {total_mass * 1e6:.1f} mg in all, horn elements "
            f"{[i for i, f in enumerate(horn_flags) if f]} fixed; load on element {load_element} at "
            f"{np.round(load_point * 1e3, 2).tolist()} mm along {direction.tolist()}",
        ],
    )


def solve_fe_reference(*, case: MeniscusCase, settings: FESettings | None = None) -> MeniscusCase:
    """Solve the FE reference of ``case`` (horn element spans clamped, same load point and direction)."""
    from sim.fe import MENISCUS_MATERIAL, solve_meniscus_static

    s = settings or FESettings()
    start = time.perf_counter()
    spans = [case.element_angles_deg[i] for i in case.horn_elements]
    centre, axis = case.centre_m, case.axis

    def horn_mask(vertices: FloatArray) -> NDArray[np.bool_]:
        angles = _polar_deg(vertices, centre, axis)
        mask = np.zeros(angles.shape[0], dtype=bool)
        for a0, a1 in spans:
            inside = _in_span(angles, float(a0), float(a1))
            if not inside.any():  # a horn left free would be a different load case, silently
                radial = vertices - centre - np.outer((vertices - centre) @ axis, axis)
                mean_radius_m = float(np.linalg.norm(radial, axis=1).mean())
                arc_mm = np.deg2rad((float(a1) - float(a0)) % 360.0) * mean_radius_m * 1e3
                raise GeometryError(
                    part=f"{case.side}_meniscus",
                    problem=f"fe_element_size_mm = {s.element_size_m * 1e3:g} is too coarse: no FE vertex lies in the "
                    f"horn element's span {float(a0):.1f}…{float(a1):.1f}° (an arc of ≈ {arc_mm:.1f} mm at the "
                    f"meniscus's mean radius), so that horn could not be clamped; use an element size ≤ "
                    f"{arc_mm:.1f} mm",
                )
            mask |= inside
        return mask

    material = replace(MENISCUS_MATERIAL, fibre_shear_modulus_Pa=s.fibre_shear_modulus_Pa)
    g = case.twin
    result = solve_meniscus_static(
        surface=case.surface,
        centre_m=centre,
        axis=axis,
        load_point_m=g.load_point_m,
        load_direction=g.load_direction,
        horn_fixed=horn_mask,
        load_N=g.load_N,
        material=material,
        element_size_m=s.element_size_m,
        element_order=s.element_order,
        load_patch_radius_m=s.load_patch_radius_m,
        ramp_duration_s=g.ramp_time_s,
        n_time=g.n_time,
    )
    mesh = result.mesh
    faces = np.asarray(mesh.facets[:, mesh.boundary_facets()].T, dtype=np.int64)
    fe = FEReference(
        peak_displacement_m=float(result.load_point_displacement_m),
        section_displacement_m=float(result.section_displacement_m),
        nodes_m=np.asarray(result.nodes_m),
        surface_faces=faces,
        nodal_displacement_m=np.asarray(result.displacement_m),
        fixed_nodes=np.asarray(result.fixed_node_mask),
        n_dofs=int(result.n_dofs),
        element_order=int(result.element_order),
        reaction_force_N=np.asarray(result.reaction_force_N),
        wall_time_s=time.perf_counter() - start,
        notes=[
            f"P{result.element_order} tetrahedra, {result.tetrahedra.shape[0]} elements, "
            f"{result.n_dofs} dofs, target edge {s.element_size_m * 1e3:g} mm; "
            f"load patch radius {s.load_patch_radius_m * 1e3:g} mm",
            f"material: E_θ {material.fibre_modulus_Pa / 1e6:g} MPa, "
            f"E_r = E_z {material.transverse_modulus_Pa / 1e6:g} MPa, "
            f"ν_θr = ν_θz {material.fibre_poisson_ratio:g}, ν_rz {material.transverse_poisson_ratio:g}, "
            f"G_θr = G_θz {material.fibre_shear_modulus_Pa / 1e6:g} MPa, "
            f"G_rz {material.transverse_shear_modulus_Pa / 1e6:.3g} MPa",
            f"{int(result.fixed_node_mask.sum())} of {result.nodes_m.shape[0]} vertices clamped (horn element spans)",
        ],
    )
    return replace(case, fe=fe)


@dataclass(frozen=True)
class CaseInput:
    """Picklable input of :func:`prepare_case_task` (one side)."""

    side: Side
    surface: trimesh.Trimesh
    n_elements: int
    density_kg_m3: float
    load_N: float
    ramp_time_s: float
    n_time: int
    fe: FESettings
    label: str = ""


@dataclass(frozen=True)
class NoContext:
    """Recipe of tasks that need no shared context."""

    @property
    def key(self) -> Hashable:
        """Constant key."""
        return "no-context"

    def build(self) -> None:
        """Nothing to build."""
        return None


def prepare_case_task(_context: None, item: CaseInput) -> MeniscusCase:
    """Pool task: divide one meniscus and solve its FE reference."""
    case = build_case(
        side=item.side,
        surface=item.surface,
        n_elements=item.n_elements,
        density_kg_m3=item.density_kg_m3,
        load_N=item.load_N,
        ramp_time_s=item.ramp_time_s,
        n_time=item.n_time,
        label=item.label,
    )
    return solve_fe_reference(case=case, settings=item.fe)


def smith2019_meniscus_surface(*, path: str, osim_to_knee: Sequence[Sequence[float]] | None = None) -> trimesh.Trimesh:
    """Load a Smith 2019 meniscus STL (metres, OpenSim tibia frame, y up) into knee axes (x lateral, y
    anterior, z up).

    knee = (osim_z, osim_x, osim_y) (docs/ARCHITECTURE.md §1.2).
    """
    R = np.asarray(
        osim_to_knee if osim_to_knee is not None else [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        dtype=float,
    )
    mesh = trimesh.load(path, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh):  # pragma: no cover - force="mesh" guarantees it
        raise ValueError(f"{path}: not a triangle mesh")
    out = trimesh.Trimesh(vertices=np.asarray(mesh.vertices) @ R.T, faces=np.asarray(mesh.faces), process=True)
    if not out.is_watertight:
        raise ValueError(f"{path}: the meniscus mesh is not closed (watertight)")
    return out
