"""The built knee: structure, masses, a warning-free second of stepping."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from schemas import KneeModelSpec
from sim.contact.sdf import SignedDistanceGrid
from sim.geometry.meniscus_division import divide_meniscus
from sim.geometry.parts import KneeGeometry
from sim.model.assembly import assemble_knee
from sim.model.knee import TIBIA_DOFS
from tests.conftest import assert_no_mujoco_warnings

NO_FLEXION = tuple(d for d in TIBIA_DOFS if d != "flexion")


def test_structure_of_the_default_knee(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry, parametric_grids: dict[str, SignedDistanceGrid]
) -> None:
    knee = assemble_knee(spec=default_spec, geometry=parametric_geometry, grids=parametric_grids)
    k = knee.knee
    assert [len(k.elements[s]) for s in ("medial", "lateral")] == [29, 32]
    assert len(k.tibia_joints) == 6 and len(k.patella_joints) == 6  # free relative to the femur, no knee joint
    assert sorted(set(k.ligament_groups)) == ["ACL", "LCL", "MCL", "PCL", "PT"]
    assert [k.ligament_groups.count(g) for g in ("ACL", "PCL", "LCL", "MCL", "PT")] == [2, 2, 3, 3, 3]
    assert len(k.quadriceps_actuators) == 4
    assert knee.menisci_qs is not None
    springs = knee.menisci_qs.system.springs.names
    horn = [n for n in springs if n.startswith("horn_")]
    assert len(horn) == 24  # 2 springs × 4 horns, each spring 3 strands (sim/model/meniscus_build.py)
    assert len({n.rsplit("_", 1)[0] for n in horn}) == 8
    assert "transverse_ligament" in springs
    # mass = volume × 1100 kg/m³, summed over the elements = the meniscus mass
    for side, mesh in (
        ("medial", parametric_geometry.medial_meniscus),
        ("lateral", parametric_geometry.lateral_meniscus),
    ):
        total = sum(e.mass_kg for e in k.elements[side])  # type: ignore[index]
        assert total == pytest.approx(mesh.volume * 1100.0, rel=0.01)


def test_elements_sum_to_the_meniscus_volume(parametric_geometry: KneeGeometry) -> None:
    div = divide_meniscus(mesh=parametric_geometry.lateral_meniscus, n_elements=32)
    assert sum(e.volume_m3 for e in div.elements) == pytest.approx(
        parametric_geometry.lateral_meniscus.volume, rel=0.01
    )


def test_one_second_without_warnings(
    parametric_geometry: KneeGeometry, parametric_grids: dict[str, SignedDistanceGrid]
) -> None:
    # menagerie-style: step 1 s under gravity with random quadriceps force; any MuJoCo warning fails.
    spec = KneeModelSpec()
    knee = assemble_knee(spec=spec, geometry=parametric_geometry, grids=parametric_grids, gravity=True)
    m = knee.knee.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    residuals = []
    with knee.forces.installed():
        mujoco.mj_forward(m, d)
        for step in range(1000):
            d.ctrl[:] = -rng.uniform(0.0, 20.0, size=m.nu)
            mujoco.mj_step(m, d)
            if step >= 900:
                snap = knee.forces.last.menisci
                assert snap is not None
                residuals.append(snap.residual_N)
    assert_no_mujoco_warnings(d)
    assert np.all(np.isfinite(d.qpos))
    # the knee holds together: the tibia stays within 2 cm of its rest pose under its own weight
    assert np.linalg.norm(d.xpos[knee.knee.tibia_body] - m.body_pos[knee.knee.tibia_body]) < 0.02
    # the menisci keep up with the tibia swinging under gravity (flexion free, ~0.06 rad/s) and a new random
    # quadriceps force every step. *Measured*: median 0.6–0.8 N, max 1.2 N over the last 100 steps — the stall
    # test (steps < 1 µm) stops iterations above the 0.25 N limit while the target moves; with the menisci's
    # terms in the bones' stabiliser (meniscus_stabiliser_fraction 1) the damped tibia hardly moved and the
    # residual stayed 0.05 N.
    assert np.median(residuals) <= 1.0 and max(residuals) < 2.0
