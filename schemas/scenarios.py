"""Scenario specs (thesis units: mm, N, s, deg), one model per scenario kind."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.fields import FiniteFloat, StrictBool, Vec3MM

LoadN = Annotated[FiniteFloat, Field(ge=-1e5, le=1e5)]
DisplacementMM = Annotated[FiniteFloat, Field(ge=-1000, le=1000)]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DisplacementReference(_Spec):
    """A measured or FE displacement–load curve to score against (RMS and NRMS = RMS / reference range)."""

    load_N: list[LoadN] = Field(min_length=2, description="Applied load samples, N (increasing, within ±1e5 N).")
    displacement_x_mm: list[DisplacementMM] | None = Field(default=None, description="Medial–lateral displacement, mm.")
    displacement_y_mm: list[DisplacementMM] | None = Field(
        default=None, description="Anterior–posterior displacement, mm."
    )
    displacement_z_mm: list[DisplacementMM] | None = Field(
        default=None, description="Inferior–superior displacement, mm."
    )
    source: str = Field(default="", max_length=500, description="Where the curve comes from.")

    @model_validator(mode="after")
    def _lengths(self) -> DisplacementReference:
        n = len(self.load_N)
        if any(b <= a for a, b in zip(self.load_N, self.load_N[1:], strict=False)):
            raise ValueError("load_N must be strictly increasing")
        given = [c for c in (self.displacement_x_mm, self.displacement_y_mm, self.displacement_z_mm) if c is not None]
        if not given:
            raise ValueError("give at least one displacement component")
        if any(len(c) != n for c in given):
            raise ValueError("every displacement component must have as many samples as load_N")
        return self


class CompressionSpec(_Spec):
    """Thesis §2.2.2/3.2 loading case: femur fixed, tibial flexion locked at full extension, axial tibial load
    ramped 0 → 800 N in 1 s."""

    peak_load_N: FiniteFloat = Field(default=800.0, gt=0, le=10000, description="Peak axial compressive load, N.")
    ramp_time_s: FiniteFloat = Field(default=1.0, gt=0, le=60, description="Time of the linear ramp 0 → peak, s.")
    hold_time_s: FiniteFloat = Field(
        default=0.0,
        ge=0,
        le=60,
        description="Hold at the peak load after the ramp, s (creep; the 'at peak' figures are read at its end).",
    )
    settle_time_s: FiniteFloat = Field(
        default=0.1, ge=0, le=10, description="Unloaded settling before the ramp starts, s (not in the results' ramp)."
    )
    load_point_mm: Vec3MM = Field(
        default=[0.0, 0.0, -100.0],
        description="Load application point on the tibia, tibia frame (x lateral, y anterior, z superior), mm "
        "(within ±1000 mm).",
    )
    gravity: StrictBool = Field(default=False, description="Apply gravity (the FE loading case has none).")
    menisci: Literal["on", "off", "both"] = Field(
        default="both", description="Run with the menisci, without, or both (the model's own switch is overridden)."
    )
    record_rate_hz: FiniteFloat = Field(default=100.0, gt=1, le=2000, description="Output sample rate, Hz.")
    reference: DisplacementReference | None = Field(
        default=None, description="Optional reference curve (e.g. FE) for RMS/NRMS of the load-point displacement."
    )


# ---------------------------------------------------------------------------------------------- knee through flexion
class FlexionHistory(_Spec):
    """A prescribed flexion angle over time (linear between samples)."""

    time_s: list[Annotated[FiniteFloat, Field(ge=0, le=3600)]] = Field(
        min_length=2, max_length=100000, description="Sample times, s (from 0, increasing; ≤ 3600)."
    )
    flexion_deg: list[Annotated[FiniteFloat, Field(ge=-20, le=150)]] = Field(
        min_length=2, max_length=100000, description="Knee flexion at each time, deg (positive in flexion; −20…150)."
    )

    @model_validator(mode="after")
    def _shape(self) -> FlexionHistory:
        if len(self.time_s) != len(self.flexion_deg):
            raise ValueError("time_s and flexion_deg must have the same length")
        if self.time_s[0] != 0.0:
            raise ValueError("time_s must start at 0")
        if any(b <= a for a, b in zip(self.time_s, self.time_s[1:], strict=False)):
            raise ValueError("time_s must be strictly increasing")
        if any(not -20.0 <= f <= 150.0 for f in self.flexion_deg):
            raise ValueError("flexion_deg must lie within −20 … 150 deg")
        return self


class MeasuredKinematics(_Spec):
    """Measured kinematics to score against: the kinematics.csv columns, or an OpenSim .sto of 4×4 body transforms
    (16 row-major columns per body, named with the body name as prefix, all in one common frame)."""

    format: Literal["csv", "sto"] = Field(description="'csv' (kinematics.csv columns, mm/deg) or 'sto'.")
    path: str | None = Field(default=None, max_length=4096, description="File to read (local runs). Or give text.")
    text: str | None = Field(default=None, max_length=20_000_000, description="The file's content, inline.")
    femur_body: str = Field(default="femur_distal_r", max_length=200, description=".sto: femur body/frame name.")
    tibia_body: str = Field(default="tibia_proximal_r", max_length=200, description=".sto: tibia body/frame name.")
    patella_body: str = Field(default="patella_r", max_length=200, description=".sto: patella body/frame name.")
    axes: Literal["opensim", "knee"] = Field(
        default="opensim",
        description=".sto axes: 'opensim' (x anterior, y superior, z lateral; permuted into the knee frame) or 'knee'.",
    )
    length_unit: Literal["m", "mm"] = Field(default="m", description=".sto translation unit: m or mm.")
    source: str = Field(default="", max_length=500, description="Where the data come from.")

    @model_validator(mode="after")
    def _one_source(self) -> MeasuredKinematics:
        if (self.path is None) == (self.text is None):
            raise ValueError("give exactly one of path and text")
        return self


class StabilisingLoads(_Spec):
    """Small loads that seat the joint while it is moved (issue 11 defaults)."""

    axial_compression_N: FiniteFloat = Field(
        default=20.0, ge=0, le=2000, description="Compression along the tibia's long axis at load_point_mm, N."
    )
    quadriceps_bundle_N: FiniteFloat = Field(
        default=10.0, ge=0, le=1000, description="Tension in each quadriceps bundle, N."
    )
    load_point_mm: Vec3MM = Field(
        default=[0.0, 0.0, -100.0],
        description="Where the axial load acts on the tibia, tibia frame (x lateral, y anterior, z superior), mm.",
    )
    ramp_time_s: FiniteFloat = Field(
        default=0.2,
        gt=0,
        le=10,
        description="The loads rise linearly from zero over this time at the start (the slack patellar tendon must "
        "take up the quadriceps pull gradually), s.",
    )


class PassiveFlexionSpec(_Spec):
    """Femur fixed, tibial flexion about the femoral transepicondylar (x) axis prescribed (default 0 → 90 → 0° in
    10 s), the tibia's other five DoF and the patella free, small stabilising loads."""

    start_flexion_deg: FiniteFloat = Field(
        default=0.0, ge=-20, le=150, description="Flexion at the start and end, deg."
    )
    peak_flexion_deg: FiniteFloat = Field(default=90.0, ge=-20, le=150, description="Flexion at mid-cycle, deg.")
    cycle_time_s: FiniteFloat = Field(default=10.0, gt=0, le=600, description="Duration of start → peak → start, s.")
    history: FlexionHistory | None = Field(
        default=None, description="Prescribed flexion history instead of the start → peak → start cycle."
    )
    settle_time_s: FiniteFloat = Field(
        default=0.2, ge=0, le=10, description="Settling at the start angle under the stabilising loads, s."
    )
    loads: StabilisingLoads = Field(default_factory=StabilisingLoads, description="Stabilising loads.")
    gravity: StrictBool = Field(default=False, description="Apply gravity (off by default).")
    menisci: Literal["on", "off", "both"] = Field(default="both", description="Run with the menisci, without, or both.")
    record_rate_hz: FiniteFloat = Field(default=50.0, gt=1, le=1000, description="Output sample rate, Hz.")
    max_penetration_mm: FiniteFloat = Field(
        default=1.0,
        gt=0,
        le=10,
        description="Bound on any cartilage contact penetration, mm (reported; exceeding it "
        "is flagged in the metrics).",
    )
    measured: MeasuredKinematics | None = Field(
        default=None, description="Measured kinematics: RMS / NRMS per column at matching flexion angles."
    )

    @model_validator(mode="after")
    def _range(self) -> PassiveFlexionSpec:
        if self.history is None and self.peak_flexion_deg == self.start_flexion_deg:
            raise ValueError("peak_flexion_deg must differ from start_flexion_deg")
        return self


LaxityTest = Literal["anterior", "posterior", "varus", "valgus", "internal", "external"]


class LaxitySpec(_Spec):
    """Quasi-static laxity tests at fixed flexion angles: anterior/posterior drawer, varus/valgus and internal/external
    moments on the tibia, one at a time, each ramped from zero, held, and released."""

    flexion_angles_deg: list[Annotated[FiniteFloat, Field(ge=-20, le=150)]] = Field(
        default=[0.0, 30.0, 60.0, 90.0], min_length=1, max_length=20, description="Flexion angles tested, deg."
    )
    tests: list[LaxityTest] = Field(
        default=["anterior", "posterior", "varus", "valgus", "internal", "external"],
        min_length=1,
        description="Loads applied (one at a time) at every angle.",
    )
    drawer_force_N: FiniteFloat = Field(default=100.0, gt=0, le=1000, description="Anterior/posterior drawer force, N.")
    varus_valgus_moment_Nm: FiniteFloat = Field(default=10.0, gt=0, le=100, description="Varus/valgus moment, N·m.")
    internal_external_moment_Nm: FiniteFloat = Field(
        default=5.0, gt=0, le=100, description="Internal/external moment, N·m."
    )
    drawer_point_mm: Vec3MM = Field(
        default=[0.0, 0.0, -30.0],
        description="Where the drawer force acts on the tibia, tibia frame, mm (default: 30 mm below the origin).",
    )
    ramp_time_s: FiniteFloat = Field(default=0.5, gt=0, le=60, description="Ramp of each load from zero to full, s.")
    hold_time_s: FiniteFloat = Field(
        default=0.3,
        ge=0,
        le=60,
        description="Shortest hold at full load before it is read, s; the hold goes on until the tibia is still "
        "(still_rate_mm_per_s, still_rate_deg_per_s) or max_hold_time_s has passed.",
    )
    flexion_rate_deg_per_s: FiniteFloat = Field(
        default=45.0, gt=0, le=500, description="Rate at which the knee is moved between the test angles, deg/s."
    )
    settle_time_s: FiniteFloat = Field(
        default=0.3,
        ge=0,
        le=10,
        description="Shortest settling at each angle and after each release before the next test, s; goes on until "
        "the tibia is still or max_hold_time_s has passed.",
    )
    max_hold_time_s: FiniteFloat = Field(
        default=5.0,
        ge=0,
        le=120,
        description="Longest hold at full load and longest settling, s. A state read before the tibia is still is "
        "flagged in the metrics (still: false) with its creep rate.",
    )
    still_rate_mm_per_s: FiniteFloat = Field(
        default=0.05,
        gt=0,
        le=100,
        description="The tibia is still when its origin moves slower than this, mm/s (over 0.2 s, femur frame) …",
    )
    still_rate_deg_per_s: FiniteFloat = Field(
        default=0.05, gt=0, le=100, description="… and it turns slower than this, deg/s (over the same 0.2 s)."
    )
    loads: StabilisingLoads = Field(default_factory=StabilisingLoads, description="Stabilising loads.")
    gravity: StrictBool = Field(default=False, description="Apply gravity (off by default).")
    menisci: Literal["on", "off", "both"] = Field(default="off", description="Run with the menisci, without, or both.")
    record_rate_hz: FiniteFloat = Field(default=50.0, gt=1, le=1000, description="Output sample rate, Hz.")

    @model_validator(mode="after")
    def _holds(self) -> LaxitySpec:
        if self.max_hold_time_s < max(self.hold_time_s, self.settle_time_s):
            raise ValueError("max_hold_time_s must be at least hold_time_s and settle_time_s")
        return self


class LigamentEnvelopeSpec(_Spec):
    """Ligament zero-load lengths from an envelope of poses (thesis §2.1, §2.2.4): each bundle's longest
    insertion-to-insertion distance over the envelope × factor."""

    envelope: MeasuredKinematics = Field(description="The envelope's poses (kinematics.csv columns or an .sto).")
    factor: FiniteFloat = Field(
        default=0.85, gt=0, le=1.5, description="Zero-load length / longest length (thesis: 0.85)."
    )
