"""A run never passes through silently (issue 10, item 8): the distributed law is refused for runs, and any contact
deeper than the bound fails the run with a diagnosis naming the patch."""

from __future__ import annotations

import mujoco
import pytest
from pydantic import ValidationError

from schemas import KneeModelSpec
from schemas.knee import DISTRIBUTED_CONTACT_CONTEXT
from schemas.scenarios import CompressionSpec
from sim.contact.sdf import SignedDistanceGrid
from sim.errors import SimulationDiverged
from sim.geometry.parts import KneeGeometry
from sim.model.assembly import assemble_knee
from sim.penetration import check_pass_through
from sim.scenarios import compression

SHORT = CompressionSpec(ramp_time_s=0.3, settle_time_s=0.05, menisci="off")


def _with_contact(**contact: object) -> dict:
    data = KneeModelSpec().model_dump(mode="json")
    data["contact"].update(contact)
    return data


def test_distributed_law_is_refused_naming_the_field() -> None:
    with pytest.raises(ValidationError) as err:
        KneeModelSpec.model_validate(_with_contact(law="distributed"))
    locs = [e["loc"] for e in err.value.errors()]
    assert ("contact", "law") in locs
    # the contact calibration's reference may still build it, explicitly
    spec = KneeModelSpec.model_validate(_with_contact(law="distributed"), context={DISTRIBUTED_CONTACT_CONTEXT: True})
    assert spec.contact.law == "distributed"


def test_distributed_run_fails_with_a_diagnosis_instead_of_passing_through() -> None:
    """Before the guard this run ended with the tibia 41 mm up through the femur and 0 N of contact, 'succeeded'."""
    spec = KneeModelSpec.model_validate(_with_contact(law="distributed"), context={DISTRIBUTED_CONTACT_CONTEXT: True})
    with pytest.raises(SimulationDiverged) as err:
        compression.run(spec, SHORT.model_copy(update={"peak_load_N": 800.0}))
    assert "tf_" in err.value.diagnosis and "penetrates" in err.value.diagnosis


def test_a_contact_too_soft_for_the_load_fails_naming_the_patch() -> None:
    """k = 5 N/mm^e: 400 N per compartment needs δ = (400/5)^(1/2.07) ≈ 8 mm, far past the 3 mm bound."""
    soft = {"stiffness_N_per_mm_pow_e": 5.0, "exponent": 2.07, "damping_Ns_per_mm": 5.0}
    spec = KneeModelSpec.model_validate(_with_contact(cartilage=soft))
    with pytest.raises(SimulationDiverged) as err:
        compression.run(spec, SHORT)
    assert "contact patch 'tf_" in err.value.diagnosis


def test_the_default_compression_stays_within_the_bound() -> None:
    """The guard does not fire on the default case (800 N: δ ≈ 1.1 mm per compartment)."""
    result = compression.run(KneeModelSpec(), SHORT)
    assert result.variants[0].load_N[-1] == pytest.approx(800.0)


def test_cartilage_samples_inside_the_opposing_bone_fail_the_run(
    default_spec: KneeModelSpec,
    parametric_geometry: KneeGeometry,
    parametric_grids: dict[str, SignedDistanceGrid],
) -> None:
    """A collapse fast enough to carry samples past the cartilage shell's mid-thickness between two checks reads
    shallower and then 0 (measured: a flexion with the cartilage damping at 0 ended 'passed', the tibia 34 mm into
    the femur): the guard also looks the samples up in the opposing bone."""
    knee = assemble_knee(
        spec=default_spec, menisci=False, geometry=parametric_geometry, grids=parametric_grids, gravity=False
    )
    m = knee.knee.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    check_pass_through(callback=knee.forces, data=d, time_s=0.0)  # at rest every sample is outside the bones
    z = int(m.jnt_qposadr[knee.knee.tibia_joints["tz"]])
    d.qpos[z] += 3.5e-3  # within the cartilage (4 mm): a depth the depth check reads, not a pass-through
    mujoco.mj_forward(m, d)
    check_pass_through(callback=knee.forces, data=d, time_s=0.0)
    d.qpos[z] += 4.0e-3  # 7.5 mm up: the tibial cartilage's top reaches into the femur's bone
    mujoco.mj_forward(m, d)
    with pytest.raises(SimulationDiverged) as err:
        check_pass_through(callback=knee.forces, data=d, time_s=0.0)
    assert "contact patch 'tf_" in err.value.diagnosis and "inside the femur's bone" in err.value.diagnosis
