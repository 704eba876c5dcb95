"""Scenario ``passive-flexion`` — the knee flexed passively (issue 11; thesis §2.3 kinematics, Figs 3.3–3.4).

Femur fixed; the tibia's flexion about the femoral transepicondylar (x) axis prescribed (default 0 → 90 → 0° in
10 s, sim/scenarios/flexion_drive.py), its other five DoF and the patella free; stabilising loads: 20 N axial
compression on the tibia and 10 N in each quadriceps bundle, gravity off; with and without the menisci. Outputs
over flexion: tibia and patella poses relative to the femur (``kinematics.csv``), ligament and tendon forces, TF
medial/lateral and PF contact forces, meniscus element positions; RMS / NRMS against measured kinematics.

Published passive-flexion couplings the metrics compare with (``reference_couplings``), both from the OpenSim
Rajagopal 2016 model (Rajagopal A. et al., IEEE Trans Biomed Eng 63(10):2068–2079, 2016; ``walker_knee_r`` after
Walker P.S. et al. 1988, J Biomech Eng 110:110–117, and the ``patellofemoral_r`` coupling spline):
tibial internal rotation 8.6° at 30°, 13.2° at 60°, 14.9° at 90° of flexion; patellar flexion (relative to the femur)
14.5° at 30°, 42.8° at 60°, 72.4° at 90°, i.e. ≈ 0.8° of patellar flexion per degree of knee flexion at 90°.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from schemas import units
from schemas.knee import KneeModelSpec
from schemas.scenarios import PassiveFlexionSpec
from sim.errors import KneeSimError
from sim.kinematics import POSE_COLUMNS, KinematicsTable, compare_kinematics, interpolate_on_flexion
from sim.measured import load_measured
from sim.model.assembly import AssembledKnee
from sim.record import RecordingContent, write_recording
from sim.scenarios.base import CancelledFn, ProgressFn, Scenario, never_cancelled, no_progress
from sim.scenarios.flexion_drive import (
    cycle_flexion,
    drive_chunk,
    ramp_in_loads,
    sampled_kinematics,
    seat_knee,
)
from sim.scenarios.flexion_plots import plot_kinematics, plot_over_flexion
from sim.scenarios.sampling import KneeSampler
from sim.scenarios.variants import knee_builder, run_menisci_variants
from sim.simulate import SolverStats, run_steps

FloatArray = NDArray[np.float64]
CHECK_ANGLES_DEG = (0.0, 30.0, 60.0, 90.0)
REFERENCE_COUPLINGS: dict[str, dict[str, float]] = {
    "tibia_internal_rotation_deg": {"30": 8.6, "60": 13.2, "90": 14.9},
    "patella_flexion_deg": {"30": 14.5, "60": 42.8, "90": 72.4},
}
REFERENCE_SOURCE = (
    "Rajagopal et al. 2016 (IEEE TBME 63:2068) OpenSim model: walker_knee_r tibial rotation (after Walker et al. "
    "1988, J Biomech Eng 110:110) and patellofemoral_r coupling, read at 30/60/90 deg of knee flexion"
)


def prescribed_flexion(*, scenario: PassiveFlexionSpec, t_s: FloatArray) -> FloatArray:
    """The prescribed flexion (deg) at times ``t_s`` (s from the start of the cycle)."""
    h = scenario.history
    if h is not None:
        return np.interp(t_s, h.time_s, h.flexion_deg)
    return cycle_flexion(
        t_s=t_s, start_deg=scenario.start_flexion_deg, peak_deg=scenario.peak_flexion_deg, cycle_s=scenario.cycle_time_s
    )


def cycle_duration_s(scenario: PassiveFlexionSpec) -> float:
    """Length of the prescribed motion, s."""
    return float(scenario.history.time_s[-1]) if scenario.history is not None else scenario.cycle_time_s


@dataclass
class FlexionVariant:
    """One run (with or without menisci) sampled at the record rate."""

    menisci: bool
    samples: KneeSampler
    kinematics: KinematicsTable
    prescribed_deg: FloatArray
    """(T,) prescribed flexion at the samples, deg."""
    stats: SolverStats
    max_tracking_error_deg: float
    ligament_names: list[str]
    ligament_groups: list[str]
    patch_kinds: list[str]
    notes: list[str] = field(default_factory=list)

    def penetration_mm(self) -> dict[str, float]:
        """Largest cartilage penetration over the run per contact kind (tf_medial, tf_lateral, pf), mm."""
        pen = self.samples.array("penetration_m")
        kinds = np.array(self.patch_kinds)
        return {
            kind: float(pen[:, kinds == kind].max(initial=0.0) / units.MM)
            for kind in ("tf_medial", "tf_lateral", "pf")
            if (kinds == kind).any()
        }


def _rising_value(table: KinematicsTable, column: str, angle: float) -> float | None:
    f = table.flexion_deg
    peak = int(np.argmax(f))
    rising = slice(0, peak + 1)
    fr = f[rising]
    if not (fr.min() - 0.01 <= angle <= fr.max() + 0.01):  # the drive reaches a prescribed peak within ~0.002°
        return None
    order = np.argsort(fr)
    return float(np.interp(angle, fr[order], np.asarray(table.columns[column])[rising][order]))


def _slope(x: FloatArray, y: FloatArray) -> float | None:
    if np.ptp(x) < 1.0:
        return None
    return float(np.polyfit(x, y, 1)[0])


@dataclass
class PassiveFlexionResult:
    """Both variants plus what they were run with."""

    model: KneeModelSpec
    scenario: PassiveFlexionSpec
    variants: list[FlexionVariant]
    measured: KinematicsTable | None = None
    recording_source: AssembledKnee | None = None

    def metrics(self) -> dict[str, Any]:
        """The metrics document (units in the keys)."""
        sc = self.scenario
        out: dict[str, Any] = {
            "scenario": "passive-flexion",
            "description": "femur fixed; tibial flexion about the femoral transepicondylar (x) axis prescribed, the "
            "other five tibial DoF and the patella free; stabilising loads (issue 11)",
            "model_name": self.model.name,
            "flexion_prescription": (
                {"history_samples": len(sc.history.time_s)}
                if sc.history is not None
                else {
                    "start_flexion_deg": sc.start_flexion_deg,
                    "peak_flexion_deg": sc.peak_flexion_deg,
                    "cycle_time_s": sc.cycle_time_s,
                }
            ),
            "stabilising_loads": sc.loads.model_dump(),
            "kinematics_convention": "R(femur→body) = Rx(−rx)·Ry(ry)·Rz(rz), body-fixed x-y-z; rx + flexion, "
            "ry + adduction (varus), rz + internal rotation; positions = body frame origin in the femur frame, mm",
            "reference_couplings": {"values": REFERENCE_COUPLINGS, "source": REFERENCE_SOURCE},
            "variants": {},
        }
        for v in self.variants:
            key = "with_menisci" if v.menisci else "without_menisci"
            kin = v.kinematics
            s = v.samples
            lig = s.array("ligament_N")
            f = kin.flexion_deg
            peak = int(np.argmax(f))
            pen = v.penetration_mm()
            at_angles: dict[str, dict[str, float]] = {}
            for a in CHECK_ANGLES_DEG:
                row = {c: _rising_value(kin, c, a) for c in POSE_COLUMNS}
                if all(val is not None for val in row.values()):
                    at_angles[f"{a:g}"] = {c: float(val) for c, val in row.items() if val is not None}
            rise = slice(0, peak + 1)
            doc: dict[str, Any] = {
                "max_flexion_tracking_error_deg": float(np.max(np.abs(f - v.prescribed_deg))),
                "max_hinge_drift_between_resets_deg": v.max_tracking_error_deg,
                "max_penetration_mm": pen,
                "penetration_bound_mm": sc.max_penetration_mm,
                "penetration_within_bound": bool(max(pen.values(), default=0.0) <= sc.max_penetration_mm),
                "kinematics_on_flexing_branch": at_angles,
                "screw_home": {
                    "tibia_internal_rotation_change_0_to_peak_deg": float(kin.columns["tibia_rz_deg"][peak])
                    - float(kin.columns["tibia_rz_deg"][0]),
                    "tibia_anterior_translation_change_0_to_peak_mm": float(kin.columns["tibia_y_mm"][peak])
                    - float(kin.columns["tibia_y_mm"][0]),
                    "internal_rotation_per_flexion_deg_per_deg": _slope(f[rise], kin.columns["tibia_rz_deg"][rise]),
                    "internal_rotation_increases_with_flexion": bool(
                        kin.columns["tibia_rz_deg"][peak] > kin.columns["tibia_rz_deg"][0]
                    ),
                },
                "patella": {
                    "patellar_flexion_per_knee_flexion": _slope(f[rise], kin.columns["patella_rx_deg"][rise]),
                    "patellar_flexion_change_0_to_peak_deg": float(kin.columns["patella_rx_deg"][peak])
                    - float(kin.columns["patella_rx_deg"][0]),
                },
                "ligament_force_max_N": {n: float(lig[:, i].max()) for i, n in enumerate(v.ligament_names)},
                "tibiofemoral_contact_force_medial_max_N": float(s.array("tf_medial_N").max()),
                "tibiofemoral_contact_force_lateral_max_N": float(s.array("tf_lateral_N").max()),
                "patellofemoral_contact_force_max_N": float(s.array("pf_N").max()),
                "peak_flexion_deg": float(f[peak]),
                "solver": v.stats.as_dict(),
            }
            ref_rows = {}
            for name, col in (
                ("tibia_internal_rotation_deg", "tibia_rz_deg"),
                ("patella_flexion_deg", "patella_rx_deg"),
            ):
                rows = {}
                for angle_key, ref in REFERENCE_COUPLINGS[name].items():
                    val = _rising_value(kin, col, float(angle_key))
                    base = _rising_value(kin, col, 0.0)
                    if val is not None and base is not None:
                        rows[angle_key] = {"model_change_from_0_deg": val - base, "reference_deg": ref}
                ref_rows[name] = rows
            doc["against_reference_couplings"] = ref_rows
            if v.menisci and "_element_u" in s._data:
                doc["meniscus_equilibrium_max_residual_N"] = float(s.array("meniscus_residual_N").max())
                pos = s.array("element_pos")
                # travel in the femur frame: mostly the tibia's own motion (~40 mm at 90° for elements ~25 mm from
                # the flexion axis), not how far an element leaves its place on the tibia — that is the next figure
                doc["meniscus_element_travel_in_femur_frame_max_mm"] = float(
                    np.max(np.linalg.norm(pos - pos[:1], axis=-1)) / units.MM
                )
                u = s.array("_element_u")[:, :, :3]  # element COM displacement from rest, tibia frame, m
                on_tibia = np.linalg.norm(u, axis=-1)
                worst = int(np.argmax(on_tibia.max(axis=0)))
                doc["meniscus_element_displacement_on_tibia_max_mm"] = float(on_tibia.max() / units.MM)
                doc["meniscus_element_displacement_on_tibia_worst_element"] = worst
            if self.measured is not None:
                doc["measured_error"] = compare_kinematics(predicted=kin, measured=self.measured)
                doc["measured_error_units"] = (
                    "rms in mm (x/y/z columns) or deg (r* columns); nrms in % of measured range"
                )
                doc["measured_source"] = sc.measured.source if sc.measured is not None else ""
            doc["notes"] = v.notes
            out["variants"][key] = doc
        return out


def run(
    model: KneeModelSpec,
    scenario: PassiveFlexionSpec,
    *,
    progress: ProgressFn = no_progress,
    cancelled: CancelledFn = never_cancelled,
    model_dir: Path | None = None,
) -> PassiveFlexionResult:
    """Run the passive flexion cycle for each requested menisci variant."""
    measured = load_measured(spec=scenario.measured) if scenario.measured is not None else None
    variants, keep = run_menisci_variants(
        menisci=scenario.menisci,
        build=knee_builder(
            model=model,
            model_dir=model_dir,
            gravity=scenario.gravity,
            progress=progress,
        ),
        run_variant=lambda knee, span, label: _run_variant(
            knee=knee, scenario=scenario, progress=progress, cancelled=cancelled, span=span, label=label
        ),
        progress=progress,
    )
    progress(1.0, "done")
    return PassiveFlexionResult(
        model=model, scenario=scenario, variants=variants, measured=measured, recording_source=keep
    )


def _run_variant(
    *,
    knee: AssembledKnee,
    scenario: PassiveFlexionSpec,
    progress: ProgressFn,
    cancelled: CancelledFn,
    span: tuple[float, float],
    label: str,
) -> FlexionVariant:
    seated = seat_knee(knee=knee, loads=scenario.loads)
    m, d, drive = knee.knee.model, seated.data, seated.drive
    dt = m.opt.timestep
    field_ = knee.forces
    stats = SolverStats(timestep_s=dt, integrator=knee.knee.spec.numerics.integrator)
    stats.notes.extend(knee.knee.notes)
    stats.notes.append(
        f"flexion prescribed kinematically on the tibial flexion hinge (armature {m.dof_armature[drive.dof_adr]:g} "
        "kg·m², angle and rate reset every sample interval); the other five tibial DoF and the patella free"
    )
    every = max(1, round(1.0 / (scenario.record_rate_hz * dt)))
    chunk = drive_chunk(every=every)
    n_settle = round(scenario.settle_time_s / dt)
    duration = cycle_duration_s(scenario)
    n_cycle = max(1, round(duration / dt))
    sampler = KneeSampler(knee=knee, capacity=n_cycle // every + 2)
    tendons = knee.knee.ligament_tendons
    start = float(prescribed_flexion(scenario=scenario, t_s=np.array([0.0]))[0])
    prescribed: list[float] = []

    def extra(target: float) -> dict[str, Any]:
        # After mj_step the poses are those the step started from (one step behind qpos and d.time): bring them
        # (and the tendon lengths) up to the state's own time first, so that a sample's pose and time agree.
        mujoco.mj_fwdPosition(m, d)
        snap = field_.last
        pen = snap.contact.penetration_m if snap.contact is not None else np.zeros(len(knee.knee.patches))
        return {"penetration_m": pen, "ligament_length_m": d.ten_length[tendons].copy(), "target_deg": target}

    def settle(_: int, count: int) -> None:
        drive.set(data=d, flexion_deg=start, rate_deg_s=0.0, next_flexion_deg=start)
        field_.advance(data=d, steps=count)

    def move(first: int, count: int) -> None:
        t0, t1 = first * dt, (first + count) * dt
        a0, a1 = prescribed_flexion(scenario=scenario, t_s=np.array([t0, t1]))
        drive.set(data=d, flexion_deg=float(a0), rate_deg_s=float(a1 - a0) / (t1 - t0), next_flexion_deg=float(a1))
        field_.advance(data=d, steps=count)

    with field_.installed():
        field_.advance(data=d, steps=0)  # loads the compiled stepping loop before the timed steps
        ramp_in_loads(seated=seated, seconds=scenario.loads.ramp_time_s, flexion_deg=start)
        if n_settle:
            run_steps(
                model=m,
                data=d,
                n_steps=n_settle,
                advance=settle,
                chunk=chunk,
                stats=stats,
                progress=progress,
                cancelled=cancelled,
                stage=f"settling ({label})",
                progress_span=(span[0], span[0] + 0.05 * (span[1] - span[0])),
            )
        drive.set(data=d, flexion_deg=start, rate_deg_s=0.0, next_flexion_deg=start)
        t_start = float(d.time)
        drive.max_tracking_error_deg = 0.0
        mujoco.mj_forward(m, d)
        sampler.sample(data=d, extra=extra(start))
        prescribed.append(start)

        def record(i: int) -> None:
            if (i + 1) % every == 0 or i == n_cycle - 1:
                target = float(prescribed_flexion(scenario=scenario, t_s=np.array([(i + 1) * dt]))[0])
                sampler.sample(data=d, extra=extra(target))
                prescribed.append(target)

        run_steps(
            model=m,
            data=d,
            n_steps=n_cycle,
            advance=move,
            chunk=chunk,
            after_step=record,
            stats=stats,
            progress=progress,
            cancelled=cancelled,
            stage=f"flexing ({label})",
            progress_span=(span[0] + 0.05 * (span[1] - span[0]), span[1]),
        )
        drive.check(d)
    sampler.time_origin_s = t_start
    return FlexionVariant(
        menisci=knee.knee.menisci,
        samples=sampler,
        kinematics=sampled_kinematics(sampler=sampler),
        prescribed_deg=np.asarray(prescribed),
        stats=stats,
        max_tracking_error_deg=drive.max_tracking_error_deg,
        ligament_names=knee.knee.ligament_names,
        ligament_groups=knee.knee.ligament_groups,
        patch_kinds=[p.kind for p in knee.knee.patches],
    )


def _write_json(path: Path, doc: dict[str, Any]) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=False, default=float))
    tmp.replace(path)
    return path


def write_outputs(result: PassiveFlexionResult, *, out_dir: Path) -> list[Path]:
    """metrics.json, kinematics.csv (first variant; the others as kinematics_<variant>.csv), recording.rrd, PNGs."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [_write_json(out_dir / "metrics.json", _finite(result.metrics()))]
    for i, v in enumerate(result.variants):
        tag = "with_menisci" if v.menisci else "without_menisci"
        name = "kinematics.csv" if i == 0 else f"kinematics_{tag}.csv"
        written.append(v.kinematics.to_csv(path=out_dir / name))
    if result.recording_source is None:
        raise KneeSimError("no model to record")
    primary = result.variants[0]
    content = RecordingContent(times_s=primary.samples.times_s)
    primary.samples.fill_recording(content=content)
    add_kinematics_scalars(content=content, table=primary.kinematics, measured=result.measured)
    content.text["metrics"] = "```json\n" + json.dumps(_finite(result.metrics()), indent=1)[:20000] + "\n```"
    content.scalars["flexion/prescribed_deg"] = primary.prescribed_deg
    written.append(write_recording(content=content, path=out_dir / "recording.rrd"))
    written.extend(plot_kinematics(variants=result.variants, measured=result.measured, out_dir=out_dir))
    written.extend(plot_over_flexion(variants=result.variants, out_dir=out_dir))
    return written


def add_kinematics_scalars(
    *, content: RecordingContent, table: KinematicsTable, measured: KinematicsTable | None
) -> None:
    """Every kinematics column as a plot (``kinematics_<body>/<column>``), the measured curves overlaid at the
    prediction's flexion angles (NaN where the measurement does not reach)."""
    for col in ("flexion_deg", *POSE_COLUMNS):
        body = col.split("_")[0] if col != "flexion_deg" else "tibia"
        content.scalars[f"kinematics_{body}/{col}"] = np.asarray(table.columns[col])
        if measured is not None and col != "flexion_deg":
            content.scalars[f"kinematics_{body}/measured_{col}"] = interpolate_on_flexion(
                table=measured, flexion_deg=table.flexion_deg, column=col
            )


def _finite(doc: Any) -> Any:
    """NaN/Inf → None, recursively (metrics.json is strict JSON)."""
    if isinstance(doc, dict):
        return {k: _finite(v) for k, v in doc.items()}
    if isinstance(doc, list | tuple):
        return [_finite(v) for v in doc]
    if isinstance(doc, float | np.floating):
        return float(doc) if np.isfinite(doc) else None
    return doc


SCENARIO = Scenario(
    kind="passive-flexion", spec_type=PassiveFlexionSpec, run=run, write_outputs=write_outputs, runs_exports=True
)
