"""Seated menisci (issue 10, item 4): the mesh knees' pre-load step against a closed form, and the clearances of
both built-in knees at rest (per element: the smallest signed distance of its face samples to the cartilage)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from schemas import KneeModelSpec
from sim.geometry.meniscus_seating import seat_meniscus
from sim.geometry.parts import KneeGeometry
from sim.geometry.smith2019 import convert
from sim.model.assembly import contact_grids
from sim.model.geometry_source import load_geometry
from sim.model.meniscus_build import BuiltMenisci, build_quasi_static_menisci
from sim.scenarios.meniscus_metrics import element_clearances_m, facing_cartilage, facing_samples

MM = 1e-3


def _slab(z_lo: float, z_hi: float, size: float = 0.04) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=[size, size, z_hi - z_lo])
    box.apply_translation([0.0, 0.0, 0.5 * (z_lo + z_hi)])
    return box


def test_seating_a_block_between_plates_matches_the_closed_form() -> None:
    """A 10 × 10 × 6 mm block floating 1 mm above the tibia plate and reaching 2 mm into the femur plate ends
    with its underside on the tibia, its top on the femur and 10 × 10 × (gap) mm³ of volume."""
    block = trimesh.creation.box(extents=[0.01, 0.01, 0.006])
    block = block.subdivide().subdivide()  # vertices inside the faces, so that columns are sampled
    block.apply_translation([0.0, 0.0, 0.001 + 0.003])  # bottom at z = 1 mm, top at 7 mm
    tibia = _slab(-0.004, 0.0)  # top at 0
    femur = _slab(0.005, 0.009)  # underside at 5 mm: the block overlaps it by 2 mm, floats 1 mm above the tibia
    seated, report = seat_meniscus(mesh=block, femur_cartilage=femur, tibia_cartilage=tibia)
    z = np.asarray(seated.vertices)[:, 2]
    assert z.min() == pytest.approx(0.0, abs=1e-9)
    assert z.max() == pytest.approx(0.005, abs=1e-9)
    assert seated.is_watertight
    assert seated.volume == pytest.approx(0.01 * 0.01 * 0.005, rel=1e-9)
    assert report.settle_shift_median_mm == pytest.approx(-1.0, abs=1e-6)
    assert report.overlap_removed_max_mm == pytest.approx(1.0, abs=1e-6)  # 7 − 1 (settled) = 6 mm top, femur at 5


def test_seating_leaves_a_seated_block_alone() -> None:
    block = trimesh.creation.box(extents=[0.01, 0.01, 0.004]).subdivide()
    block.apply_translation([0.0, 0.0, 0.002])
    seated, report = seat_meniscus(mesh=block, femur_cartilage=_slab(0.005, 0.009), tibia_cartilage=_slab(-0.004, 0.0))
    np.testing.assert_allclose(seated.vertices, block.vertices, atol=1e-12)
    assert report.columns_compressed == 0


def test_seating_fills_a_gap_up_to_the_bound_and_keeps_a_wider_one() -> None:
    """A 10 × 10 × 3 mm block on the tibia plate, its top 2 mm below the femur plate: with a 2.5 mm bound it is
    stretched to the femur (volume 10 × 10 × 5 mm³); with a 1.5 mm bound it is left as it is."""
    block = trimesh.creation.box(extents=[0.01, 0.01, 0.003]).subdivide().subdivide()
    block.apply_translation([0.0, 0.0, 0.0015])  # bottom on the tibia (z = 0), top at 3 mm
    femur, tibia = _slab(0.005, 0.009), _slab(-0.004, 0.0)
    filled, report = seat_meniscus(mesh=block, femur_cartilage=femur, tibia_cartilage=tibia, fill_gap_max_m=2.5e-3)
    z = np.asarray(filled.vertices)[:, 2]
    assert z.min() == pytest.approx(0.0, abs=1e-9)
    assert z.max() == pytest.approx(0.005, abs=1e-9)
    assert filled.is_watertight
    assert filled.volume == pytest.approx(0.01 * 0.01 * 0.005, rel=1e-9)
    assert report.gap_filled_max_mm == pytest.approx(2.0, abs=1e-6)
    assert report.columns_filled > 0 and report.columns_compressed == 0
    kept, report = seat_meniscus(mesh=block, femur_cartilage=femur, tibia_cartilage=tibia, fill_gap_max_m=1.5e-3)
    np.testing.assert_allclose(kept.vertices, block.vertices, atol=1e-12)
    assert report.columns_filled == 0


def _rest_clearances(spec: KneeModelSpec, geometry: KneeGeometry) -> tuple[dict, dict, BuiltMenisci]:
    built = build_quasi_static_menisci(spec=spec, geometry=geometry, grids=contact_grids(spec=spec, geometry=geometry))
    pose = np.asarray(geometry.tibia_pose_in_femur)
    seen = facing_samples(built=built, geometry=geometry, tibia_in_femur=pose)
    return (
        element_clearances_m(built=built, tibia_in_femur=pose, facing=seen),
        facing_cartilage(built=built, facing=seen),
        built,
    )


def test_parametric_menisci_fill_the_gap_at_rest(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    """Median (over the elements facing cartilage) of each element's smallest clearance ≤ 0.1 mm on both faces, no
    overlap deeper than 0.2 mm (before the seated shape: 0.27 mm medial, 1.12 mm lateral to the femur)."""
    clearance, facing, _ = _rest_clearances(default_spec, parametric_geometry)
    for side in ("medial", "lateral"):
        for face in ("femur", "tibia"):
            smallest = clearance[side][face][facing[side][face], 0]
            assert facing[side][face].sum() >= 0.8 * len(facing[side][face]), (side, face)
            assert abs(np.median(smallest)) <= 0.1 * MM, (side, face, np.median(smallest))
            assert smallest.min() > -0.2 * MM, (side, face, smallest.min())
            assert np.quantile(smallest, 0.9) < 0.1 * MM, (side, face)  # nearly every element touches


def test_smith2019_menisci_are_seated_by_the_pre_load_step(smith2019: Path) -> None:
    """Mesh knee: on the tibial cartilage (median |clearance| ≤ 0.1 mm), no femoral overlap deeper than 0.2 mm
    (before: −3.9 mm overlap, 0.54 mm median float), and touching the femoral cartilage where the gap was a
    segmentation gap (≤ 4 mm filled): median of the elements' smallest femur clearance ≤ 0.1 mm (before filling:
    medial 0.3 mm, most elements of both menisci 0.3–6 mm away)."""
    spec = convert(folder=smith2019)
    clearance, facing, built = _rest_clearances(spec, load_geometry(spec=spec))
    assert sum("seated" in n for n in built.notes) == 2, built.notes
    for side in ("medial", "lateral"):
        tib = clearance[side]["tibia"][facing[side]["tibia"], 0]
        assert abs(np.median(tib)) <= 0.1 * MM, (side, np.median(tib))
        assert tib.min() > -0.2 * MM
        fem = clearance[side]["femur"][:, 0]
        assert np.nanmin(fem) > -0.2 * MM, (side, np.nanmin(fem))
        assert np.nanmedian(fem) <= 0.1 * MM, (side, np.nanmedian(fem))
    assert sum("filled in" in n for n in built.notes) == 2, built.notes
