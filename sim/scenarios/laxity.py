"""Scenario ``laxity`` — quasi-static laxity tests of the knee at fixed flexion angles (issue 11; thesis §2.1).

Femur fixed; tibial flexion prescribed (sim/scenarios/flexion_drive.py), the other five tibial DoF and the patella
free, the passive-flexion stabilising loads on. At each angle (default 0, 30, 60, 90°) the knee settles, then each
load is ramped from zero, held, read, and released, one at a time: anterior / posterior drawer (±100 N along the
tibia's y axis at ``drawer_point_mm``), varus / valgus (±10 N·m about the tibia's y axis), internal / external
(±5 N·m about its z axis). N·m are SI already (no conversion). Every hold (at full load, and the settling before
each test) lasts at least its spec time and then until the tibia is still — origin slower than
``still_rate_mm_per_s`` and rotation slower than ``still_rate_deg_per_s`` over 0.2 s — at most ``max_hold_time_s``:
with the menisci the knee creeps for seconds under a 5 N·m moment (Smith 2019, 30°: internal rotation 4.5° after
the former fixed 0.5 s ramp + 0.3 s hold, 10.3° with 3× those times, 14.9° with 10×; without menisci 13.2 / 12.4°),
so a fixed hold read the damping, not the laxity. A state read while still creeping is listed with its rate
(``readings_not_still``). The envelope is each load's change of tibial pose from the unloaded state before it;
every bundle's length and force are kept over the whole test (its samples are the envelope of poses
``kneesim ligaments from-envelope`` takes: ``envelope.csv``).

Published intact-knee laxity the metrics set beside the model's (``PUBLISHED_LAXITY``; different loads and methods,
so they bound the order of magnitude, not a target):
- Komzák M. et al. 2013, The Knee 20:551–555 (intact cadaver knees, navigation): at 30° flexion total AP translation
  5.8 mm (KT-1000 arthrometer), internal rotation 12.1°, external rotation 10.1°.
- Okazaki K. et al. 2006, Knee Surg Sports Traumatol Arthrosc (PMID 16721527; 50 normal knees, stress radiographs):
  varus 4.9° and valgus 2.4° in extension; varus 4.8° and valgus 1.7° in flexion.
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
from schemas.scenarios import LaxitySpec
from sim.errors import KneeSimError
from sim.kinematics import KinematicsTable, relative_pose
from sim.model.assembly import AssembledKnee
from sim.record import RecordingContent, write_recording
from sim.scenarios.base import CancelledFn, ProgressFn, Scenario, never_cancelled, no_progress
from sim.scenarios.flexion_drive import (
    SeatedKnee,
    drive_chunk,
    ramp_in_loads,
    sampled_kinematics,
    seat_knee,
)
from sim.scenarios.flexion_plots import plot_envelope
from sim.scenarios.passive_flexion import _finite, _write_json, add_kinematics_scalars
from sim.scenarios.sampling import KneeSampler
from sim.scenarios.variants import knee_builder, run_menisci_variants
from sim.simulate import SolverStats, run_steps

FloatArray = NDArray[np.float64]
PUBLISHED_LAXITY: list[dict[str, Any]] = [
    {
        "quantity": "total AP translation (anterior + posterior)",
        "flexion_deg": 30.0,
        "value": 5.8,
        "unit": "mm",
        "source": "Komzák et al. 2013, The Knee 20:551-555 (intact cadaver knees, KT-1000)",
    },
    {
        "quantity": "internal rotation",
        "flexion_deg": 30.0,
        "value": 12.1,
        "unit": "deg",
        "source": "Komzák et al. 2013, The Knee 20:551-555 (intact cadaver knees, navigation)",
    },
    {
        "quantity": "external rotation",
        "flexion_deg": 30.0,
        "value": 10.1,
        "unit": "deg",
        "source": "Komzák et al. 2013, The Knee 20:551-555 (intact cadaver knees, navigation)",
    },
    {
        "quantity": "internal-external range",
        "flexion_deg": 30.0,
        "value": 22.2,
        "unit": "deg",
        "source": "Komzák et al. 2013, The Knee 20:551-555 (12.1 internal + 10.1 external; model: loaded to loaded)",
    },
    {
        "quantity": "varus rotation",
        "flexion_deg": 0.0,
        "value": 4.9,
        "unit": "deg",
        "source": "Okazaki et al. 2006, KSSTA, PMID 16721527 (normal knees, stress radiographs, extension)",
    },
    {
        "quantity": "valgus rotation",
        "flexion_deg": 0.0,
        "value": 2.4,
        "unit": "deg",
        "source": "Okazaki et al. 2006, KSSTA, PMID 16721527 (normal knees, stress radiographs, extension)",
    },
    {
        "quantity": "varus-valgus range",
        "flexion_deg": 0.0,
        "value": 7.3,
        "unit": "deg",
        "source": "Okazaki et al. 2006, KSSTA, PMID 16721527 (4.9 varus + 2.4 valgus; model: loaded to loaded)",
    },
]
SIGNS = {"anterior": 1.0, "posterior": -1.0, "varus": 1.0, "valgus": -1.0, "internal": 1.0, "external": -1.0}


@dataclass
class LaxityReading:
    """One test at one angle: the unloaded and loaded states (kinematics rows, bundle lengths and forces)."""

    test: str
    flexion_deg: float
    load: float
    """Applied force (N) or moment (N·m), signed."""
    unloaded: dict[str, float]
    loaded: dict[str, float]
    ap_translation_mm: float
    """Tibia origin displacement along the unloaded tibia's y (anterior) axis, mm."""
    lengths_mm: FloatArray
    forces_N: FloatArray
    hold: Stillness
    """How the loaded state was reached (hold length, creep rate when read)."""
    settle: Stillness
    """How the unloaded state before the test was reached."""


@dataclass(frozen=True)
class Stillness:
    """A hold that lasts until the tibia is still: its length and the creep rate over its last window."""

    seconds: float
    rate_mm_per_s: float
    rate_deg_per_s: float
    still: bool

    def doc(self) -> dict[str, Any]:
        return {
            "seconds": self.seconds,
            "creep_rate_mm_per_s": self.rate_mm_per_s,
            "creep_rate_deg_per_s": self.rate_deg_per_s,
            "still": self.still,
        }


STILL_WINDOW_S = 0.2
"""Window over which the creep rate is measured, s."""


@dataclass
class LaxityVariant:
    """One run (with or without menisci)."""

    menisci: bool
    samples: KneeSampler
    kinematics: KinematicsTable
    readings: list[LaxityReading]
    stats: SolverStats
    max_tracking_error_deg: float
    ligament_names: list[str]
    notes: list[str] = field(default_factory=list)

    def envelope(self) -> dict[str, Any]:
        """The laxity envelope: per test and angle the tibia's change of pose from unloaded, bundle lengths/forces."""
        rows = []
        for r in self.readings:
            rows.append(
                {
                    "test": r.test,
                    "flexion_deg": r.flexion_deg,
                    "load": r.load,
                    "load_unit": "N" if r.test in ("anterior", "posterior") else "N·m",
                    "ap_translation_mm": r.ap_translation_mm,
                    "varus_rotation_deg": r.loaded["tibia_ry_deg"] - r.unloaded["tibia_ry_deg"],
                    "internal_rotation_deg": r.loaded["tibia_rz_deg"] - r.unloaded["tibia_rz_deg"],
                    "flexion_change_deg": r.loaded["tibia_rx_deg"] - r.unloaded["tibia_rx_deg"],
                    "unloaded_kinematics": r.unloaded,
                    "loaded_kinematics": r.loaded,
                    "bundle_length_mm": dict(zip(self.ligament_names, r.lengths_mm.tolist(), strict=True)),
                    "bundle_force_N": dict(zip(self.ligament_names, r.forces_N.tolist(), strict=True)),
                    "hold": r.hold.doc(),
                    "settle_before": r.settle.doc(),
                }
            )
        return {"tests": rows}


def _summary(env: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per angle: total AP (mm), varus, valgus, internal, external (deg, positive magnitudes, each from the unloaded
    state before its test), and the internal–external and varus–valgus ranges between the two loaded poses (deg)."""
    out: dict[str, dict[str, float]] = {}
    for r in env["tests"]:
        key = f"{r['flexion_deg']:g}"
        row = out.setdefault(key, {})
        t = r["test"]
        if t in ("anterior", "posterior"):
            row[f"{t}_translation_mm"] = abs(r["ap_translation_mm"])
        elif t in ("varus", "valgus"):
            row[f"{t}_rotation_deg"] = abs(r["varus_rotation_deg"])
        else:
            row[f"{t}_rotation_deg"] = abs(r["internal_rotation_deg"])
    loaded: dict[tuple[str, str], dict[str, float]] = {}
    for r in env["tests"]:
        loaded[(f"{r['flexion_deg']:g}", r["test"])] = r["loaded_kinematics"]
    for key, row in out.items():
        if "anterior_translation_mm" in row and "posterior_translation_mm" in row:
            row["total_ap_translation_mm"] = row["anterior_translation_mm"] + row["posterior_translation_mm"]
        # Loaded to loaded: independent of where the unloaded knee rests in its neutral zone (with the menisci it
        # comes to rest slowly and not always at the same pose: ARCHITECTURE "Slow creep").
        for a, b, column, name in (
            ("internal", "external", "tibia_rz_deg", "internal_external_range_deg"),
            ("varus", "valgus", "tibia_ry_deg", "varus_valgus_range_deg"),
        ):
            if (key, a) in loaded and (key, b) in loaded:
                row[name] = loaded[(key, a)][column] - loaded[(key, b)][column]
    return out


@dataclass
class LaxityResult:
    """All variants plus what they were run with."""

    model: KneeModelSpec
    scenario: LaxitySpec
    variants: list[LaxityVariant]
    recording_source: AssembledKnee | None = None

    def metrics(self) -> dict[str, Any]:
        """The metrics document (units in the keys)."""
        sc = self.scenario
        out: dict[str, Any] = {
            "scenario": "laxity",
            "description": "quasi-static drawer, varus-valgus and internal-external tests at fixed flexion angles",
            "model_name": self.model.name,
            "flexion_angles_deg": sc.flexion_angles_deg,
            "drawer_force_N": sc.drawer_force_N,
            "varus_valgus_moment_Nm": sc.varus_valgus_moment_Nm,
            "internal_external_moment_Nm": sc.internal_external_moment_Nm,
            "published_intact_laxity": PUBLISHED_LAXITY,
            "variants": {},
        }
        for v in self.variants:
            key = "with_menisci" if v.menisci else "without_menisci"
            env = v.envelope()
            summary = _summary(env)
            comparison = []
            for ref in PUBLISHED_LAXITY:
                row = summary.get(f"{ref['flexion_deg']:g}", {})
                name = {
                    "total AP translation (anterior + posterior)": "total_ap_translation_mm",
                    "internal rotation": "internal_rotation_deg",
                    "external rotation": "external_rotation_deg",
                    "varus rotation": "varus_rotation_deg",
                    "valgus rotation": "valgus_rotation_deg",
                    "internal-external range": "internal_external_range_deg",
                    "varus-valgus range": "varus_valgus_range_deg",
                }[ref["quantity"]]
                if name in row:
                    comparison.append({**ref, "model": row[name]})
            out["variants"][key] = {
                "envelope": env,
                "summary": summary,
                "against_published": comparison,
                "max_flexion_tracking_error_deg": v.max_tracking_error_deg,
                "readings_not_still": _not_still(v.readings),
                "solver": v.stats.as_dict(),
                "notes": v.notes,
            }
        return out


def _not_still(readings: list[LaxityReading]) -> list[dict[str, Any]]:
    """The loaded or unloaded states read before the tibia was still (quasi-static in name only), with their creep."""
    out = []
    for r in readings:
        for state, hold in (("loaded", r.hold), ("unloaded", r.settle)):
            if not hold.still:
                out.append({"test": r.test, "flexion_deg": r.flexion_deg, "state": state, **hold.doc()})
    return out


def run(
    model: KneeModelSpec,
    scenario: LaxitySpec,
    *,
    progress: ProgressFn = no_progress,
    cancelled: CancelledFn = never_cancelled,
    model_dir: Path | None = None,
) -> LaxityResult:
    """Run the laxity tests for each requested menisci variant."""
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
    return LaxityResult(model=model, scenario=scenario, variants=variants, recording_source=keep)


class _Tester:
    """Steps a seated knee through the moves, holds and load ramps of the laxity protocol, sampling as it goes."""

    def __init__(
        self,
        *,
        seated: SeatedKnee,
        scenario: LaxitySpec,
        progress: ProgressFn,
        cancelled: CancelledFn,
        stats: SolverStats,
        sampler: KneeSampler,
        label: str,
        total_steps: int,
        span: tuple[float, float],
    ) -> None:
        self.s = seated
        self.sc = scenario
        self.progress = progress
        self.cancelled = cancelled
        self.stats = stats
        self.sampler = sampler
        self.label = label
        self.total = max(total_steps, 1)
        self.span = span
        self.done = 0
        k = seated.knee
        self.dt = float(k.knee.model.opt.timestep)
        self.every = max(1, round(1.0 / (scenario.record_rate_hz * self.dt)))
        self.angle = 0.0
        self.drawer = k.forces.add_follower_load(
            body=k.knee.tibia_body, point_local_m=np.asarray(scenario.drawer_point_mm) * units.MM
        )
        self.followers = k.forces.follower_force_local_N
        self.load_fn: Any = None

    def _set_load(self, test: str | None, value: float) -> None:
        k = self.s.knee
        tib = k.knee.tibia_body
        d = self.s.data
        self.followers[self.drawer] = 0.0
        k.forces.external_xfrc[tib, 3:] = 0.0
        if test is None or value == 0.0:
            return
        rot = d.xmat[tib].reshape(3, 3)
        if test in ("anterior", "posterior"):
            self.followers[self.drawer] = (0.0, value, 0.0)
        elif test in ("varus", "valgus"):
            k.forces.external_xfrc[tib, 3:] = rot[:, 1] * value
        else:
            k.forces.external_xfrc[tib, 3:] = rot[:, 2] * value

    def step(
        self,
        *,
        seconds: float,
        angle_to: float | None = None,
        test: str | None = None,
        load_from: float = 0.0,
        load_to: float = 0.0,
        stage: str = "",
    ) -> None:
        """Step ``seconds``: flexion linear from the current angle to ``angle_to`` (None: hold), the load of ``test``
        linear from ``load_from`` to ``load_to``; a sample at every record interval."""
        n = max(1, round(seconds / self.dt))
        a_from = self.angle
        a_to = self.angle if angle_to is None else angle_to
        d = self.s.data
        k = self.s.knee
        drive = self.s.drive

        def advance(first: int, count: int) -> None:
            u0, u1 = first / n, (first + count) / n
            a0, a1 = a_from + (a_to - a_from) * u0, a_from + (a_to - a_from) * u1
            drive.set(data=d, flexion_deg=a0, rate_deg_s=(a1 - a0) / (count * self.dt), next_flexion_deg=a1)
            self._set_load(test, load_from + (load_to - load_from) * u1)
            k.forces.advance(data=d, steps=count)

        def record(i: int) -> None:
            if (i + 1) % self.every == 0 or i == n - 1:
                mujoco.mj_fwdPosition(k.knee.model, d)  # poses at the state's own time (passive_flexion.py)
                self.sampler.sample(data=d, extra={"ligament_length_m": d.ten_length[k.knee.ligament_tendons].copy()})

        # holds that last until the tibia is still can outrun the planned total: the bar then waits at the end
        lo = self.span[0] + (self.span[1] - self.span[0]) * min(1.0, self.done / self.total)
        hi = self.span[0] + (self.span[1] - self.span[0]) * min(1.0, (self.done + n) / self.total)
        run_steps(
            model=k.knee.model,
            data=d,
            n_steps=n,
            advance=advance,
            chunk=drive_chunk(every=self.every),
            after_step=record,
            stats=self.stats,
            progress=self.progress,
            cancelled=self.cancelled,
            stage=f"{stage} ({self.label})",
            progress_span=(lo, hi),
        )
        self.done += n
        self.angle = a_to

    def _tibia_pose(self) -> tuple[FloatArray, FloatArray]:
        """Tibia origin (3,) m and rotation (3, 3) in the femur frame."""
        k = self.s.knee.knee
        d = self.s.data
        origin, rot = relative_pose(
            femur_pos=d.xpos[k.femur_body][None],
            femur_rot=d.xmat[k.femur_body].reshape(1, 3, 3),
            body_pos=d.xpos[k.tibia_body][None],
            body_rot=d.xmat[k.tibia_body].reshape(1, 3, 3),
        )
        return origin[0], rot[0]

    def hold_until_still(self, *, min_s: float, test: str | None, load: float, stage: str) -> Stillness:
        """Hold the flexion and the load of ``test`` (None: unloaded) for at least ``min_s``, then until the tibia
        moves slower than the spec's still rates over :data:`STILL_WINDOW_S`, at most ``max_hold_time_s``."""
        sc = self.sc
        window = max(min(STILL_WINDOW_S, sc.max_hold_time_s), self.dt)
        first = max(min_s - window, 0.0)
        if first > 0:
            self.step(seconds=first, test=test, load_from=load, load_to=load, stage=stage)
        held = first
        while True:
            p0, r0 = self._tibia_pose()
            self.step(seconds=window, test=test, load_from=load, load_to=load, stage=stage)
            held += window
            p1, r1 = self._tibia_pose()
            cos = np.clip((np.trace(r0.T @ r1) - 1.0) / 2.0, -1.0, 1.0)
            rate_mm = float(np.linalg.norm(p1 - p0)) / units.MM / window
            rate_deg = float(np.degrees(np.arccos(cos))) / window
            still = rate_mm <= sc.still_rate_mm_per_s and rate_deg <= sc.still_rate_deg_per_s
            if still or held + window > sc.max_hold_time_s + 1e-9:
                return Stillness(seconds=held, rate_mm_per_s=rate_mm, rate_deg_per_s=rate_deg, still=still)

    def state(self) -> tuple[dict[str, float], FloatArray, FloatArray, FloatArray]:
        """(kinematics row of the last sample, tibia origin m, tibia y axis, bundle lengths mm / forces N)."""
        kin = sampled_kinematics(sampler=self.sampler)
        row = {c: float(kin.columns[c][-1]) for c in kin.columns}
        k = self.s.knee.knee
        d = self.s.data
        lengths = d.ten_length[k.ligament_tendons] / units.MM
        forces = self.s.knee.forces.last.ligament_tension_N.copy()
        return (
            row,
            np.array(d.xpos[k.tibia_body]),
            np.array(d.xmat[k.tibia_body].reshape(3, 3)[:, 1]),
            (np.stack([lengths, forces])),
        )


def _run_variant(
    *,
    knee: AssembledKnee,
    scenario: LaxitySpec,
    progress: ProgressFn,
    cancelled: CancelledFn,
    span: tuple[float, float],
    label: str,
) -> LaxityVariant:
    seated = seat_knee(knee=knee, loads=scenario.loads)
    m = knee.knee.model
    dt = float(m.opt.timestep)
    stats = SolverStats(timestep_s=dt, integrator=knee.knee.spec.numerics.integrator)
    stats.notes.extend(knee.knee.notes)
    stats.notes.append("flexion prescribed kinematically on the tibial flexion hinge (sim/scenarios/flexion_drive.py)")
    angles = list(scenario.flexion_angles_deg)
    per_test = 2 * scenario.ramp_time_s + scenario.hold_time_s + scenario.settle_time_s
    moves = sum(abs(b - a) for a, b in zip([0.0, *angles], angles, strict=False)) / scenario.flexion_rate_deg_per_s
    total_s = moves + len(angles) * (scenario.settle_time_s + len(scenario.tests) * per_test) + scenario.settle_time_s
    every = max(1, round(1.0 / (scenario.record_rate_hz * dt)))
    sampler = KneeSampler(knee=knee, capacity=int(total_s / dt) // every + 10 * len(angles) * len(scenario.tests) + 10)
    tester = _Tester(
        seated=seated,
        scenario=scenario,
        progress=progress,
        cancelled=cancelled,
        stats=stats,
        sampler=sampler,
        label=label,
        total_steps=round(total_s / dt),
        span=span,
    )
    readings = []
    with knee.forces.installed():
        knee.forces.advance(data=seated.data, steps=0)
        ramp_in_loads(seated=seated, seconds=scenario.loads.ramp_time_s, flexion_deg=0.0)
        tester.step(seconds=max(scenario.settle_time_s, dt), stage="settling")
        seated.drive.max_tracking_error_deg = 0.0
        for angle in angles:
            if angle != tester.angle:
                tester.step(
                    seconds=abs(angle - tester.angle) / scenario.flexion_rate_deg_per_s,
                    angle_to=angle,
                    stage=f"flexing to {angle:g}°",
                )
            settled = tester.hold_until_still(
                min_s=scenario.settle_time_s, test=None, load=0.0, stage=f"settling at {angle:g}°"
            )
            for test in scenario.tests:
                unloaded, origin0, y0, _ = tester.state()
                magnitude = (
                    scenario.drawer_force_N
                    if test in ("anterior", "posterior")
                    else scenario.varus_valgus_moment_Nm
                    if test in ("varus", "valgus")
                    else scenario.internal_external_moment_Nm
                )
                load = SIGNS[test] * magnitude
                tester.step(seconds=scenario.ramp_time_s, test=test, load_to=load, stage=f"{test} at {angle:g}°")
                held = tester.hold_until_still(
                    min_s=scenario.hold_time_s, test=test, load=load, stage=f"{test} hold at {angle:g}°"
                )
                loaded, origin1, _, lf = tester.state()
                readings.append(
                    LaxityReading(
                        test=test,
                        flexion_deg=angle,
                        load=load,
                        unloaded=unloaded,
                        loaded=loaded,
                        ap_translation_mm=float((origin1 - origin0) @ y0 / units.MM),
                        lengths_mm=lf[0],
                        forces_N=lf[1],
                        hold=held,
                        settle=settled,
                    )
                )
                tester.step(
                    seconds=scenario.ramp_time_s,
                    test=test,
                    load_from=load,
                    load_to=0.0,
                    stage=f"releasing {test} at {angle:g}°",
                )
                settled = tester.hold_until_still(
                    min_s=scenario.settle_time_s, test=None, load=0.0, stage=f"settling at {angle:g}°"
                )
        seated.drive.check(seated.data)
    notes = []
    creeping = _not_still(readings)
    if creeping:
        notes.append(
            f"{len(creeping)} state(s) read while the tibia still moved faster than {scenario.still_rate_mm_per_s:g} "
            f"mm/s or {scenario.still_rate_deg_per_s:g} deg/s after max_hold_time_s = {scenario.max_hold_time_s:g} s "
            "(readings_not_still): those figures are not the quasi-static laxity"
        )
    return LaxityVariant(
        menisci=knee.knee.menisci,
        samples=sampler,
        kinematics=sampled_kinematics(sampler=sampler),
        readings=readings,
        stats=stats,
        max_tracking_error_deg=seated.drive.max_tracking_error_deg,
        ligament_names=knee.knee.ligament_names,
        notes=notes,
    )


def write_outputs(result: LaxityResult, *, out_dir: Path) -> list[Path]:
    """metrics.json, envelope.csv (every sample's kinematics: the pose envelope), kinematics.csv, recording, PNG."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = _finite(result.metrics())
    written = [_write_json(out_dir / "metrics.json", metrics)]
    primary = result.variants[0]
    written.append(primary.kinematics.to_csv(path=out_dir / "kinematics.csv"))
    written.append(primary.kinematics.to_csv(path=out_dir / "envelope.csv"))
    if result.recording_source is None:
        raise KneeSimError("no model to record")
    content = RecordingContent(times_s=primary.samples.times_s)
    primary.samples.fill_recording(content=content)
    add_kinematics_scalars(content=content, table=primary.kinematics, measured=None)
    content.text["metrics"] = "```json\n" + json.dumps(metrics, indent=1)[:20000] + "\n```"
    written.append(write_recording(content=content, path=out_dir / "recording.rrd"))
    key = "with_menisci" if primary.menisci else "without_menisci"
    written.extend(plot_envelope(envelope=metrics["variants"][key]["envelope"], out_dir=out_dir))
    return written


SCENARIO = Scenario(
    kind="laxity", spec_type=LaxitySpec, run=run, write_outputs=write_outputs, runs_exports=True
)
