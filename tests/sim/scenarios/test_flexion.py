"""Passive flexion and laxity: the prescribed flexion is tracked, the other DoF move, the loads act in the right
directions, measured kinematics come back with the planted offsets, zero-load lengths from an envelope."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from schemas import KneeModelSpec, LaxitySpec, PassiveFlexionSpec
from schemas.scenarios import MeasuredKinematics
from sim.kinematics import COLUMNS, POSE_COLUMNS, KinematicsTable, rotation_from_euler, write_sto_text
from sim.ligaments.envelope import envelope_lengths, spec_with_lengths
from sim.measured import load_measured
from sim.model.geometry_source import load_geometry
from sim.scenarios import REGISTRY
from sim.scenarios.laxity import LaxityResult
from sim.scenarios.laxity import run as run_laxity
from sim.scenarios.passive_flexion import PassiveFlexionResult, run, write_outputs

CYCLE = PassiveFlexionSpec(
    menisci="off", peak_flexion_deg=40.0, cycle_time_s=3.0, settle_time_s=0.05, record_rate_hz=10
)


@pytest.fixture(scope="module")
def flexed() -> PassiveFlexionResult:
    return run(KneeModelSpec(), CYCLE)


def test_flexion_tracks_the_prescription_and_the_other_dofs_are_free(flexed: PassiveFlexionResult) -> None:
    v = flexed.variants[0]
    assert v.stats.warnings == {}
    # Read back from the tibia's pose (Euler decomposition), not from the driven joint.
    err = np.abs(v.kinematics.flexion_deg - v.prescribed_deg)
    assert err.max() < 0.1, err.max()
    assert v.prescribed_deg.max() == pytest.approx(40.0)
    # About the femoral x axis through the flexion axis (the parametric femur's origin), the plateau centre, 22 mm
    # below it, swings forward: at 40° its y grows by ≈ 22 sin 40° ≈ 14 mm if the tibia rolled on a circle; it must
    # at least move, and its varus / rotation must not stay locked at zero.
    c = v.kinematics.columns
    assert np.ptp(c["tibia_y_mm"]) > 1.0 and np.ptp(c["tibia_z_mm"]) > 0.2
    assert np.ptp(c["tibia_ry_deg"]) > 0.01 and np.ptp(c["tibia_rz_deg"]) > 0.01
    pen = v.penetration_mm()
    assert set(pen) == {"tf_medial", "tf_lateral", "pf"}
    assert max(pen.values()) < CYCLE.max_penetration_mm


def test_patella_flexes_with_the_knee(flexed: PassiveFlexionResult) -> None:
    # The patella rides the trochlea: from 0° to 30° of knee flexion it flexes relative to the femur by 14.5° in the
    # Rajagopal 2016 model's patellofemoral coupling (REFERENCE_COUPLINGS, after in-vivo data) and never by more than
    # the knee (its tendon ties its apex to the tibia). Band: 0.4–1.1 × the knee's 30°. Before the patella's
    # stabiliser hinges were weighted by its lever it flexed 3.3° here (measured) and 3.5° on the Smith knee.
    v = flexed.variants[0]
    c = v.kinematics.columns
    f = v.kinematics.flexion_deg
    peak = int(np.argmax(f))
    at30 = float(np.interp(30.0, f[: peak + 1], c["patella_rx_deg"][: peak + 1]))
    change = at30 - float(c["patella_rx_deg"][0])
    assert 0.4 * 30.0 <= change <= 1.1 * 30.0, change
    doc = flexed.metrics()["variants"]["without_menisci"]["against_reference_couplings"]["patella_flexion_deg"]
    assert doc["30"]["model_change_from_0_deg"] == pytest.approx(change, abs=0.5)


def test_smith2019_patella_tracks_the_trochlea(smith2019: Path) -> None:
    # The Smith 2019 knee (converter), 0 → 60 → 0° in 4 s without menisci. Rajagopal 2016's coupling
    # (REFERENCE_COUPLINGS): 14.5° / 42.8° of patellar flexion at 30° / 60° of knee flexion, i.e. 0.48 / 0.71 × the
    # knee. Bands: 0.4–1.1 × at 30°, 0.5–1.0 × at 60°; and the patella must come back (within 5° of where it started)
    # when the knee extends again. Before the fix (stabiliser lever weights) it flexed 3.5° / 5.8° and ended 14°
    # extended, hooked under the distal femur.
    from sim.geometry.smith2019 import convert

    spec = PassiveFlexionSpec(
        menisci="off", peak_flexion_deg=60.0, cycle_time_s=4.0, settle_time_s=0.5, record_rate_hz=10
    )  # the 0.5 s settle lets the patella leave its MRI pose for its loaded one (~13° flexed) before the knee moves
    result = run(convert(folder=smith2019), spec)
    v = result.variants[0]
    assert v.stats.warnings == {}
    assert max(v.penetration_mm().values()) < spec.max_penetration_mm
    c = v.kinematics.columns
    f = v.kinematics.flexion_deg
    peak = int(np.argmax(f))
    rx = np.asarray(c["patella_rx_deg"])
    change = {a: float(np.interp(a, f[: peak + 1], rx[: peak + 1])) - float(rx[0]) for a in (30.0, 60.0)}
    assert 0.4 * 30.0 <= change[30.0] <= 1.1 * 30.0, change
    assert 0.5 * 60.0 <= change[60.0] <= 1.0 * 60.0, change
    assert abs(float(rx[-1]) - float(rx[0])) < 5.0, (rx[0], rx[-1])


def test_outputs_and_kinematics_csv(flexed: PassiveFlexionResult, tmp_path: Path) -> None:
    paths = {p.name for p in write_outputs(flexed, out_dir=tmp_path)}
    assert {
        "metrics.json",
        "kinematics.csv",
        "recording.rrd",
        "kinematics_tibia.png",
        "kinematics_patella.png",
    } <= paths
    lines = (tmp_path / "kinematics.csv").read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS)
    assert len(lines) == 1 + len(flexed.variants[0].kinematics)
    doc = json.loads((tmp_path / "metrics.json").read_text())["variants"]["without_menisci"]
    assert doc["max_flexion_tracking_error_deg"] < 0.1
    assert doc["penetration_within_bound"] is True
    assert set(doc["kinematics_on_flexing_branch"]) == {"0", "30"}


def _offset_table(table: KinematicsTable, planted: dict[str, float]) -> KinematicsTable:
    cols = {c: np.array(v, dtype=float) for c, v in table.columns.items()}
    for c, off in planted.items():
        cols[c] = cols[c] + off
    return KinematicsTable(columns=cols)


def test_measured_csv_and_sto_give_back_the_planted_offsets(flexed: PassiveFlexionResult, tmp_path: Path) -> None:
    predicted = flexed.variants[0].kinematics
    planted = {"tibia_y_mm": 1.5, "tibia_rz_deg": -2.0, "patella_z_mm": 0.7}
    measured_csv = _offset_table(predicted, planted).to_csv(path=tmp_path / "measured.csv")
    # The .sto: 4×4 transforms in OpenSim axes (m) of a femur displaced and turned in the lab frame.
    shifted = _offset_table(predicted, planted).columns
    n = len(predicted)
    femur = np.tile(np.eye(4), (n, 1, 1))
    femur[:, :3, :3] = rotation_from_euler(rx_deg=np.full(n, 10.0), ry_deg=np.zeros(n), rz_deg=np.full(n, 25.0))
    femur[:, :3, 3] = (0.2, -0.1, 0.9)
    bodies = {"femur_distal_r": femur}
    for body, name in (("tibia", "tibia_proximal_r"), ("patella", "patella_r")):
        rel = np.tile(np.eye(4), (n, 1, 1))
        rel[:, :3, :3] = rotation_from_euler(
            rx_deg=shifted[f"{body}_rx_deg"], ry_deg=shifted[f"{body}_ry_deg"], rz_deg=shifted[f"{body}_rz_deg"]
        )
        rel[:, :3, 3] = np.column_stack([shifted[f"{body}_{a}_mm"] for a in "xyz"]) * 1e-3
        bodies[name] = femur @ rel
    sto = write_sto_text(times_s=predicted.columns["time_s"], transforms=bodies)
    for spec in (
        MeasuredKinematics(format="csv", path=str(measured_csv), source="synthetic"),
        MeasuredKinematics(format="sto", text=sto, source="synthetic"),
    ):
        result = PassiveFlexionResult(
            model=flexed.model,
            scenario=flexed.scenario.model_copy(update={"measured": spec}),
            variants=flexed.variants,
            measured=load_measured(spec=spec),
        )
        err = result.metrics()["variants"]["without_menisci"]["measured_error"]
        for c in POSE_COLUMNS:
            assert err[c]["rms"] == pytest.approx(abs(planted.get(c, 0.0)), abs=2e-5), (spec.format, c)
        assert err["tibia_y_mm"]["nrms_percent"] == pytest.approx(100 * 1.5 / np.ptp(shifted["tibia_y_mm"]), rel=1e-3)


def test_run_with_menisci_reports_element_positions() -> None:
    spec = CYCLE.model_copy(update={"menisci": "on", "peak_flexion_deg": 15.0, "cycle_time_s": 2.0})
    result = run(KneeModelSpec(), spec)
    v = result.variants[0]
    assert v.stats.warnings == {}
    assert np.abs(v.kinematics.flexion_deg - v.prescribed_deg).max() < 0.1
    assert v.samples.array("element_pos").shape[1:] == (61, 3)
    doc = result.metrics()["variants"]["with_menisci"]
    # Load-bearing menisci (10–40 N per element) lag their equilibrium while the knee flexes: measured 1.8 N at
    # 15°/s with the shipped laws (0.2–0.6 N in the compression); a known limit of the per-step solve.
    assert doc["meniscus_equilibrium_max_residual_N"] < 2.5
    # How far an element leaves its rest place on the tibia, from the world positions and the tibia's pose (MuJoCo's
    # quaternion → matrix), against the metric the scenario derives from the solver's own displacements.
    pos = v.samples.array("element_pos")
    tib = v.samples.knee.knee.tibia_body
    xpos, xquat = v.samples.array("xpos")[:, tib - 1], v.samples.array("xquat")[:, tib - 1]
    worst = 0.0
    for t in range(len(pos)):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, xquat[t])
        local = (pos[t] - xpos[t]) @ rot.reshape(3, 3)
        worst = max(worst, float(np.linalg.norm(local - v.samples.qs.com_m, axis=1).max()))
    assert doc["meniscus_element_displacement_on_tibia_max_mm"] == pytest.approx(worst * 1e3, rel=1e-6, abs=1e-6)
    assert doc["meniscus_element_travel_in_femur_frame_max_mm"] > doc["meniscus_element_displacement_on_tibia_max_mm"]


@pytest.fixture(scope="module")
def laxity() -> LaxityResult:
    spec = LaxitySpec(
        flexion_angles_deg=[20.0],
        tests=["anterior", "posterior", "internal", "varus"],
        ramp_time_s=0.15,
        hold_time_s=0.1,
        settle_time_s=0.1,
        max_hold_time_s=0.3,  # directions only: the parametric knee keeps creeping (internal rotation drift)
        record_rate_hz=50,
        menisci="off",
    )
    return run_laxity(KneeModelSpec(), spec)


def test_laxity_loads_move_the_tibia_their_way(laxity: LaxityResult) -> None:
    v = laxity.variants[0]
    assert v.stats.warnings == {}
    assert v.max_tracking_error_deg < 0.1
    rows = {r["test"]: r for r in v.envelope()["tests"]}
    assert rows["anterior"]["ap_translation_mm"] > 0.2
    assert rows["posterior"]["ap_translation_mm"] < -0.2
    assert rows["internal"]["internal_rotation_deg"] > 0.1
    assert rows["varus"]["varus_rotation_deg"] > 0.05
    # The ACL is the primary restraint to anterior drawer: its bundles carry more under it than unloaded.
    names = v.ligament_names
    acl = [i for i, n in enumerate(names) if n.startswith("ACL")]
    unloaded = rows["posterior"]["bundle_force_N"]
    assert sum(rows["anterior"]["bundle_force_N"][names[i]] for i in acl) > sum(unloaded[names[i]] for i in acl)
    summary = laxity.metrics()["variants"]["without_menisci"]["summary"]["20"]
    assert summary["total_ap_translation_mm"] == pytest.approx(
        rows["anterior"]["ap_translation_mm"] - rows["posterior"]["ap_translation_mm"]
    )


def test_envelope_lengths_match_mujocos_tendon_lengths(laxity: LaxityResult) -> None:
    """The envelope method rebuilds each bundle's length from the kinematics table (Euler angles, origins) and the
    spec's landmarks; MuJoCo measured the same straight tendons independently at every sample."""
    v = laxity.variants[0]
    model = laxity.model
    geometry = load_geometry(spec=model)
    lengths = envelope_lengths(spec=model, geometry=geometry, table=v.kinematics, factor=0.85)
    mujoco_mm = v.samples.array("ligament_length_m") * 1e3
    n_lig = len(model.ligaments)
    np.testing.assert_allclose(lengths.max_length_mm, mujoco_mm[:, :n_lig].max(axis=0), atol=1e-3)
    np.testing.assert_allclose(lengths.zero_load_length_mm, 0.85 * lengths.max_length_mm)
    updated = spec_with_lengths(spec=model, lengths=lengths)
    assert [b.zero_load_length() for b in updated.ligaments] == pytest.approx(lengths.zero_load_length_mm.tolist())
    assert updated.model_dump(exclude={"ligaments"}) == model.model_dump(exclude={"ligaments"})


def test_envelope_closed_form(tmp_path: Path) -> None:
    """One bundle femur (0, 0, 0) → tibia (0, 0, −30) mm; the tibia translated by (0, 0, −t) for t in 0…4 mm and
    flexed 90° once: longest = 34 mm at t = 4 (the flexed pose puts the point at (0, −30, 0))."""
    spec = KneeModelSpec.model_validate(
        {
            "ligaments": [
                {
                    "name": "TEST",
                    "ligament": "other",
                    "stiffness_N": 1000,
                    "zero_load_length_mm": 20,
                    "origin": {"body": "femur", "position_mm": [0, 0, 0]},
                    "insertion": {"body": "tibia", "position_mm": [0, 0, -30]},
                }
            ]
        }
    )
    t = np.array([0.0, 1.0, 4.0, 2.0, 0.0])
    cols = {c: np.zeros(len(t)) for c in COLUMNS}
    cols["tibia_z_mm"] = -t
    cols["tibia_rx_deg"] = np.array([0, 0, 0, 0, 90.0])
    cols["flexion_deg"] = cols["tibia_rx_deg"]
    path = KinematicsTable(columns=cols).to_csv(path=tmp_path / "env.csv")
    lengths = envelope_lengths(
        spec=spec,
        geometry=load_geometry(spec=spec),
        table=load_measured(spec=MeasuredKinematics(format="csv", path=str(path))),
    )
    assert lengths.max_length_mm[0] == pytest.approx(34.0)
    assert lengths.zero_load_length_mm[0] == pytest.approx(0.85 * 34.0)
    assert int(lengths.pose_index_of_max[0]) == 2
    # The same through the command line.
    spec_path = tmp_path / "knee.json"
    spec_path.write_text(spec.model_dump_json())
    out = tmp_path / "knee2.json"
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli", "ligaments", "from-envelope", str(path), "--spec", str(spec_path),
         "--out", str(out), "--factor", "0.9"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    updated = KneeModelSpec.model_validate_json(out.read_text())
    assert updated.ligaments[0].zero_load_length_mm == pytest.approx(0.9 * 34.0)


def test_new_kinds_are_registered() -> None:
    assert {"passive-flexion", "laxity", "ligaments-from-envelope"} <= set(REGISTRY)
    assert REGISTRY["passive-flexion"].spec_type is PassiveFlexionSpec


def test_kneesim_run_passive_flexion(tmp_path: Path) -> None:
    scenario = tmp_path / "scenario.json"
    scenario.write_text(
        json.dumps({"peak_flexion_deg": 10, "cycle_time_s": 0.2, "settle_time_s": 0.0, "record_rate_hz": 20})
    )
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli", "run", "passive-flexion", "--scenario", str(scenario),
         "--menisci", "off", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    header = (out / "kinematics.csv").read_text().splitlines()[0]
    assert header == ",".join(COLUMNS)
    assert list(json.loads((out / "metrics.json").read_text())["variants"]) == ["without_menisci"]
