"""The compression scenario: static force balance on the tibia, outputs, recording and metrics."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import mujoco
import numpy as np
import pytest

from schemas import CompressionSpec, KneeModelSpec
from sim.model.assembly import assemble_knee
from sim.model.knee import TIBIA_DOFS
from sim.scenarios.compression import run, write_outputs
from tests.conftest import REPO, assert_no_mujoco_warnings

NO_FLEXION = tuple(d for d in TIBIA_DOFS if d != "flexion")


def test_tibia_is_in_static_equilibrium_at_peak_load(parametric_geometry, parametric_grids) -> None:  # type: ignore[no-untyped-def]
    """Σ F on the tibia = 0: applied load = TF contact + meniscus + ligament forces (closed form: statics)."""
    spec = KneeModelSpec()
    knee = assemble_knee(
        spec=spec, geometry=parametric_geometry, grids=parametric_grids, gravity=False, tibia_dofs=NO_FLEXION
    )
    m = knee.knee.model
    d = mujoco.MjData(m)
    tib = knee.knee.tibia_body
    peak = 800.0
    with knee.forces.installed():
        mujoco.mj_forward(m, d)
        for i in range(900):
            load = peak * min(1.0, (i + 1) / 500)
            knee.forces.external_xfrc[tib, :3] = d.xmat[tib].reshape(3, 3)[:, 2] * load
            mujoco.mj_step(m, d)
    assert_no_mujoco_warnings(d)
    snap = knee.forces.last
    assert snap.contact is not None and snap.menisci is not None
    c = snap.contact
    tf = sum(
        np.nan_to_num(c.normal[i]) * c.force_N[i] for i, p in enumerate(knee.knee.patches) if p.kind.startswith("tf_")
    )
    R_t = d.xmat[tib].reshape(3, 3)
    menisci = R_t @ snap.menisci.femur_wrench_on_tibia_frame[:3]
    lig = np.zeros(3)
    for name, tension, group in zip(
        knee.knee.ligament_names, snap.ligament_tension_N, knee.knee.ligament_groups, strict=True
    ):
        if group == "PT":
            continue  # patella side; the patella is unloaded here
        o = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{name}_origin")]
        ins = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{name}_insertion")]
        lig += tension * (o - ins) / np.linalg.norm(o - ins)  # pulls the tibia insertion towards the femur
    applied = R_t[:, 2] * peak
    # The contact forces act on the tibia as −(force on the femur side); TF normals point out of the femur,
    # the force on the tibia (body a) is +F·n.
    total = applied + tf + menisci + lig
    assert np.linalg.norm(total) < 0.02 * peak, f"unbalanced force on the tibia: {total} N"
    assert np.linalg.norm(d.qvel[:3]) < 1e-3  # translations at rest (m/s); IE rotation still creeps slowly


def test_compression_outputs(tmp_path: Path) -> None:
    scenario = CompressionSpec(menisci="both", ramp_time_s=0.3, settle_time_s=0.05, peak_load_N=400.0)
    result = run(KneeModelSpec(), scenario)
    assert [v.menisci for v in result.variants] == [True, False]
    for v in result.variants:
        disp = v.displacement_mm()
        assert disp.shape[1] == 3 and np.all(np.isfinite(disp))
        assert v.load_N[-1] == pytest.approx(400.0)
        assert disp[-1, 2] > 0.2  # the tibia moves up into the femur by a fraction of a mm or more
        assert v.stats.warnings == {}
    # The 400 N pass through the cartilage (and, with menisci, the menisci too): axial balance within a fraction.
    tf = {v.menisci: v.samples.array("tf_medial_N")[-1] + v.samples.array("tf_lateral_N")[-1] for v in result.variants}
    assert 300.0 < tf[False] < 500.0
    menisci_axial = result.metrics()["variants"]["with_menisci"]["meniscus_axial_load_at_peak_N"]["total"]
    assert 300.0 < tf[True] + menisci_axial < 500.0
    assert tf[True] < tf[False]  # the menisci take part of it
    with_m = result.variants[0]
    for side, n in (("medial", 29), ("lateral", 32)):
        assert with_m.samples.array(f"{side}_element_tibia_N").shape[1] == n
    paths = write_outputs(result, out_dir=tmp_path)
    names = {p.name for p in paths}
    assert {"metrics.json", "recording.rrd", "displacement_vs_load.png", "tf_contact_force.png"} <= names
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    w = metrics["variants"]["with_menisci"]
    assert len(w["meniscus_medial_element_tibia_contact_at_peak_N"]) == 29
    assert w["solver"]["integrator"] == "discrete" and w["solver"]["steps"] > 0
    # Quasi-static elements stay in balance: within 2 N at the worst step of a fast (0.3 s) ramp — the solver accepts
    # 0.25 N and stalls above it for a step where the lumped law's deepest sample switches (measured: 1.4 N).
    assert w["meniscus_equilibrium_max_residual_N"] < 2.0
    assert "menisci_effect" in metrics
    rerun = REPO / ".venv" / "bin" / "rerun"
    exe = str(rerun) if rerun.exists() else "rerun"
    verify = subprocess.run([exe, "rrd", "verify", str(tmp_path / "recording.rrd")], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr


def test_recording_holds_meshes_poses_and_scalars(tmp_path: Path) -> None:
    import rerun as rr

    result = run(KneeModelSpec(), CompressionSpec(menisci="on", ramp_time_s=0.05, settle_time_s=0.0))
    write_outputs(result, out_dir=tmp_path)
    chunks = rr.chunk.RrdReader(str(tmp_path / "recording.rrd")).stream().to_chunks()
    paths = {str(c.entity_path) for c in chunks}
    assert "/world/tibia/bone/mesh" in paths
    assert any(p.startswith("/world/tibia") for p in paths)
    assert any("medial_meniscus_00" in p for p in paths)
    assert any(p.startswith("/plots/contact") for p in paths)


def test_reference_curve_gives_rms_and_nrms() -> None:
    ref = {"load_N": [0.0, 100.0, 200.0], "displacement_z_mm": [0.0, 0.2, 0.4], "source": "synthetic"}
    scenario = CompressionSpec.model_validate(
        {"menisci": "off", "ramp_time_s": 0.2, "settle_time_s": 0.02, "peak_load_N": 200.0, "reference": ref}
    )
    metrics = run(KneeModelSpec(), scenario).metrics()
    err = metrics["variants"]["without_menisci"]["reference_error_mm"]["z"]
    assert err["rms"] >= 0 and err["samples"] == 3
    assert err["nrms_percent"] == pytest.approx(100 * err["rms"] / 0.4)


def test_divergence_stops_with_a_diagnosis() -> None:
    """Without the implicit stabiliser, the cartilage damper (5 N·s/mm) is explicitly unstable at 5 ms on the
    patella (2m/B ≈ 11 µs): the run must stop with a diagnosis, not hang or write garbage."""
    from sim.errors import SimulationDiverged

    spec = KneeModelSpec.model_validate({"numerics": {"implicit_contact": False, "timestep_ms": 5.0}})
    with pytest.raises(SimulationDiverged) as info:
        run(spec, CompressionSpec(menisci="off", ramp_time_s=0.5, settle_time_s=0.0))
    message = str(info.value)
    assert "likely" in message and "mass" in message
    assert info.value.time_s < 0.5
