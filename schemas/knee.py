"""KneeModelSpec: every parameter of thesis chapter 2.2, with the thesis's values as defaults.

Units are the thesis's (mm, N, s, deg, N/mm, N·s/mm, N·mm/rad) and are stated in every field's description;
``schemas.units`` converts them to SI in one place when the model is built.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from schemas.calibrated import CALIBRATED_LINKS
from schemas.fields import FiniteFloat, RotationRow, StrictBool, StrictInt, Vec3MM

Body = Literal["femur", "tibia", "patella"]
PartName = Literal[
    "femur_bone",
    "femur_cartilage",
    "tibia_bone",
    "tibia_cartilage",
    "patella_bone",
    "patella_cartilage",
    "medial_meniscus",
    "lateral_meniscus",
]
REQUIRED_MESH_PARTS: tuple[str, ...] = (
    "femur_bone",
    "femur_cartilage",
    "tibia_bone",
    "tibia_cartilage",
    "patella_bone",
    "patella_cartilage",
    "medial_meniscus",
    "lateral_meniscus",
)


DISTRIBUTED_CONTACT_CONTEXT = "allow_distributed_contact"
"""Validation-context key that lets an internal caller (the contact calibration's reference model) use
``contact.law = "distributed"``: ``KneeModelSpec.model_validate(data, context={DISTRIBUTED_CONTACT_CONTEXT: True})``."""


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Point(_Spec):
    """A point fixed on a body, in that body's frame (knee frame: x lateral, y anterior, z superior)."""

    body: Body = Field(description="Body the point is fixed to.")
    position_mm: Vec3MM = Field(description="Position in the body frame, mm (within ±1000 mm).")

    @field_validator("position_mm")
    @classmethod
    def _finite(cls, v: list[float]) -> list[float]:
        if not all(np.isfinite(v)):
            raise ValueError("position must be finite")
        return v


class Pose(_Spec):
    """A rigid pose of a child frame in a parent frame."""

    translation_mm: Vec3MM = Field(
        default=[0.0, 0.0, 0.0], description="Origin of the child in the parent, mm (within ±1000 mm)."
    )
    rotation: list[RotationRow] = Field(
        default=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        min_length=3,
        max_length=3,
        description="3×3 rotation matrix (rows), child axes expressed in the parent; must be orthonormal, det +1.",
    )

    @field_validator("rotation")
    @classmethod
    def _orthonormal(cls, v: list[list[float]]) -> list[list[float]]:
        r = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(r)) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6):
            raise ValueError("rotation must be an orthonormal 3×3 matrix")
        if np.linalg.det(r) < 0:
            raise ValueError("rotation must be proper (det +1), not a reflection")
        return v


# ---------------------------------------------------------------------------------------------- geometry


class ParametricGeometry(_Spec):
    """The built-in parametric right knee (needs no data). Proportions measured on the Smith 2019 knee."""

    source: Literal["parametric"] = "parametric"
    scale: FiniteFloat = Field(
        default=1.0, gt=0.5, lt=2.0, description="Uniform scale of all dimensions (1 = the measured knee)."
    )
    cartilage_thickness_mm: FiniteFloat = Field(
        default=4.0, gt=0.5, le=8.0, description="Articular cartilage thickness, mm (thesis §2.2.2: ~4 mm)."
    )


class MeshPart(_Spec):
    """One uploaded mesh (STL/OBJ/PLY) and how to place it in its body frame."""

    path: str = Field(min_length=1, description="Mesh file path (or stored upload name).")
    units: Literal["m", "mm"] = Field(default="m", description="Length unit of the file's coordinates.")
    pose: Pose = Field(default_factory=Pose, description="Pose of the file's frame in the part's body frame.")


class MeshGeometry(_Spec):
    """User meshes, one per part, each in its body frame (menisci in the tibia frame)."""

    source: Literal["mesh"] = "mesh"
    parts: dict[PartName, MeshPart] = Field(
        description="Meshes per part: every part (bone and cartilage of femur, tibia, patella; both menisci)."
    )
    tibia_pose_in_femur: Pose = Field(
        default_factory=Pose, description="Rest pose of the tibia frame in the femur frame."
    )
    patella_pose_in_femur: Pose = Field(
        default_factory=Pose, description="Rest pose of the patella frame in the femur frame."
    )
    landmarks: dict[str, Point] = Field(
        default_factory=dict,
        description="Named points (ligament origins/insertions '<bundle>.origin', horn sites, tendon ends), mm.",
    )

    @field_validator("parts")
    @classmethod
    def _required_parts(cls, v: dict[str, MeshPart]) -> dict[str, MeshPart]:
        missing = [p for p in REQUIRED_MESH_PARTS if p not in v]
        if missing:
            raise ValueError(f"missing required mesh parts: {', '.join(missing)}")
        return v


Geometry = Annotated[ParametricGeometry | MeshGeometry, Field(discriminator="source")]

# ---------------------------------------------------------------------------------------------- menisci


class MeniscusLink(_Spec):
    """The 6×6 neighbour-link stiffness of eq 2-1 (local θ circumferential, r radial, z axial)."""

    K_theta_N_per_mm: FiniteFloat = Field(gt=0, le=1e7, description="K_θ, N/mm.")
    K_r_N_per_mm: FiniteFloat = Field(gt=0, le=1e7, description="K_r, N/mm.")
    K_z_N_per_mm: FiniteFloat = Field(gt=0, le=1e7, description="K_z, N/mm.")
    K_theta_r_N_per_mm: FiniteFloat = Field(ge=-1e7, le=1e7, description="K_θr coupling, N/mm.")
    K_theta_z_N_per_mm: FiniteFloat = Field(ge=-1e7, le=1e7, description="K_θz coupling, N/mm.")
    K_r_z_N_per_mm: FiniteFloat = Field(ge=-1e7, le=1e7, description="K_rz coupling, N/mm.")
    T_theta_Nmm_per_rad: FiniteFloat = Field(gt=0, le=1e10, description="T_θ torsional stiffness, N·mm/rad.")
    T_r_Nmm_per_rad: FiniteFloat = Field(gt=0, le=1e10, description="T_r torsional stiffness, N·mm/rad.")
    T_z_Nmm_per_rad: FiniteFloat = Field(gt=0, le=1e10, description="T_z torsional stiffness, N·mm/rad.")

    @model_validator(mode="after")
    def _positive_definite(self) -> MeniscusLink:
        k = np.array(
            [
                [self.K_theta_N_per_mm, self.K_theta_r_N_per_mm, self.K_theta_z_N_per_mm],
                [self.K_theta_r_N_per_mm, self.K_r_N_per_mm, self.K_r_z_N_per_mm],
                [self.K_theta_z_N_per_mm, self.K_r_z_N_per_mm, self.K_z_N_per_mm],
            ]
        )
        if np.linalg.eigvalsh(k).min() <= 0:
            raise ValueError("translational block of eq 2-1 must be positive definite (couplings too large)")
        return self


# Table 3.1, "Optimal" columns.
LATERAL_LINK_OPTIMAL = MeniscusLink(
    K_theta_N_per_mm=360,
    K_r_N_per_mm=294,
    K_z_N_per_mm=330,
    K_theta_r_N_per_mm=22.5,
    K_theta_z_N_per_mm=27.5,
    K_r_z_N_per_mm=75.5,
    T_theta_Nmm_per_rad=67.5,
    T_r_Nmm_per_rad=27.5,
    T_z_Nmm_per_rad=71,
)
MEDIAL_LINK_OPTIMAL = MeniscusLink(
    K_theta_N_per_mm=320,
    K_r_N_per_mm=270,
    K_z_N_per_mm=330,
    K_theta_r_N_per_mm=82.5,
    K_theta_z_N_per_mm=82.5,
    K_r_z_N_per_mm=25,
    T_theta_Nmm_per_rad=25,
    T_r_Nmm_per_rad=25,
    T_z_Nmm_per_rad=22.5,
)
# Table 3.1, "Initial" columns (the DOE's starting point).
LINK_INITIAL = MeniscusLink(
    K_theta_N_per_mm=200,
    K_r_N_per_mm=200,
    K_z_N_per_mm=200,
    K_theta_r_N_per_mm=50,
    K_theta_z_N_per_mm=50,
    K_r_z_N_per_mm=50,
    T_theta_Nmm_per_rad=50,
    T_r_Nmm_per_rad=50,
    T_z_Nmm_per_rad=50,
)


class Meniscus(_Spec):
    """One discrete-element meniscus (thesis §2.2.1)."""

    n_elements: StrictInt = Field(ge=2, le=200, description="Number of radial pieces the meniscus is sectioned into.")
    link: MeniscusLink = Field(description="Eq 2-1 stiffness joining every pair of neighbours (same on one side).")


class TensionSpring(_Spec):
    """A 1-D linear spring, tension only, with a parallel damper (thesis §2.2.4)."""

    stiffness_N_per_mm: FiniteFloat = Field(gt=0, le=1e7, description="Tensile stiffness, N/mm (0 in compression).")
    damping_Ns_per_mm: FiniteFloat = Field(default=0.5, ge=0, le=1e5, description="Parallel damper, N·s/mm.")


class HornAttachments(_Spec):
    """Horn attachments: two springs per horn, zero-load length at the unloaded (MRI) position."""

    springs_per_horn: StrictInt = Field(default=2, ge=1, le=4, description="Springs per horn attachment.")
    spring: TensionSpring = Field(
        default=TensionSpring(stiffness_N_per_mm=1000.0, damping_Ns_per_mm=0.5),
        description="Each spring: 1000 N/mm in tension (total 2000 N/mm per horn, Donahue 2002), 0.5 N·s/mm.",
    )


CALIBRATED_MEDIAL_LINK = MeniscusLink.model_validate(CALIBRATED_LINKS["medial"])
CALIBRATED_LATERAL_LINK = MeniscusLink.model_validate(CALIBRATED_LINKS["lateral"])
LINK_PRESETS: dict[str, tuple[MeniscusLink, MeniscusLink]] = {
    "calibrated-parametric": (CALIBRATED_MEDIAL_LINK, CALIBRATED_LATERAL_LINK),
    "thesis-table-3.1": (MEDIAL_LINK_OPTIMAL, LATERAL_LINK_OPTIMAL),
}
"""Named (medial, lateral) link sets: the project's calibration of the default parametric knee (schemas/calibrated.py,
``python -m sim.calibration.ship``), and Table 3.1's optimal values — with the FIELD link those leave the chain a
near-mechanism (mechanism ratio ~0.001: it folds and spins on T ≈ 25–70 N·mm/rad) and the menisci carry ~5 % of an
800 N compression."""
_N_ELEMENTS = {"medial": 29, "lateral": 32}


class Menisci(_Spec):
    """Both menisci, their tibial attachments and the transverse ligament."""

    density_kg_m3: FiniteFloat = Field(
        default=1100.0, ge=100, le=20000, description="Meniscus density, kg/m³ (Fithian 1990), 100–20000."
    )
    link_preset: Literal["calibrated-parametric", "thesis-table-3.1"] = Field(
        default="calibrated-parametric",
        description="Where the eq 2-1 links of a side that gives none come from: 'calibrated-parametric' (the "
        "project's FE field calibration of the default knee) or 'thesis-table-3.1' (Table 3.1 optimal).",
    )
    medial: Meniscus = Field(description="Medial meniscus: 29 elements; links from link_preset unless given.")
    lateral: Meniscus = Field(description="Lateral meniscus: 32 elements; links from link_preset unless given.")
    horn_attachments: HornAttachments = Field(default_factory=HornAttachments)
    transverse_ligament: TensionSpring | None = Field(
        default=TensionSpring(stiffness_N_per_mm=200.0, damping_Ns_per_mm=0.5),
        description="Transverse ligament joining the anterior horns (200 N/mm tension only); null to omit.",
    )
    @model_validator(mode="before")
    @classmethod
    def _links_from_preset(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        preset = data.get("link_preset", "calibrated-parametric")
        links = LINK_PRESETS.get(preset) if isinstance(preset, str) else None
        if links is None:
            return data  # the Literal check names the field
        data = dict(data)
        for side, link in zip(("medial", "lateral"), links, strict=True):
            given = data.get(side)
            if given is None:
                data[side] = {"n_elements": _N_ELEMENTS[side], "link": link}
            elif isinstance(given, dict) and "link" not in given:
                data[side] = {"n_elements": _N_ELEMENTS[side], **given, "link": link}
        return data

    link_damping_time_ms: FiniteFloat = Field(
        default=1.0,
        ge=0,
        le=100,
        description="Numerical: each eq 2-1 link carries damping = stiffness × this time, ms (the thesis gives none;"
        " it only removes element vibration in quasi-static runs).",
    )
    seating_fill_max_mm: FiniteFloat = Field(
        default=4.0,
        ge=0,
        le=20,
        description="Mesh knees' pre-load step (sim/geometry/meniscus_seating.py): where a meniscus's top lies below "
        "the femoral cartilage by at most this gap at rest, it is raised to touch it (segmentation gaps; larger "
        "gaps — e.g. the anterior horns in extension, 5–6 mm on the Smith 2019 knee — are anatomy and kept), mm; 0 "
        "settles and resolves overlaps only. The parametric knee is generated seated and ignores it.",
    )


# ---------------------------------------------------------------------------------------------- ligaments


class LigamentBundle(_Spec):
    """A ligament bundle as a 1-D nonlinear spring (eq 2-4/2-5) with a parallel damper."""

    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$", description="Bundle name, e.g. 'ACL_anterior'.")
    ligament: Literal["ACL", "PCL", "LCL", "MCL", "PFL", "other"] = Field(description="Ligament it belongs to.")
    stiffness_N: FiniteFloat = Field(gt=0, le=1e8, description="k of eq 2-4: force per unit strain, N.")
    zero_load_length_mm: FiniteFloat | None = Field(
        default=None, gt=0, le=1000, description="l0 of eq 2-5, mm. Give this or max_laxity_length_mm."
    )
    max_laxity_length_mm: FiniteFloat | None = Field(
        default=None,
        gt=0,
        le=1000,
        description="Longest insertion distance over a laxity envelope, mm; l0 = 0.85 × this (thesis §2.2.4).",
    )
    eps1: FiniteFloat = Field(default=0.03, gt=0, lt=0.5, description="Toe-region strain ε1 of eq 2-4 (Li 1999: 0.03).")
    damping_Ns_per_mm: FiniteFloat = Field(default=0.5, ge=0, le=1e5, description="Parallel damper, N·s/mm.")
    origin: Point | None = Field(default=None, description="Origin; null → the geometry's '<name>.origin'.")
    insertion: Point | None = Field(default=None, description="Insertion; null → the geometry's '<name>.insertion'.")

    @model_validator(mode="after")
    def _one_length(self) -> LigamentBundle:
        if (self.zero_load_length_mm is None) == (self.max_laxity_length_mm is None):
            raise ValueError("give exactly one of zero_load_length_mm and max_laxity_length_mm")
        return self

    def zero_load_length(self) -> float:
        """l0 in mm: given, or 0.85 × the laxity-envelope maximum."""
        if self.zero_load_length_mm is not None:
            return self.zero_load_length_mm
        assert self.max_laxity_length_mm is not None
        return 0.85 * self.max_laxity_length_mm


def _table_2_1() -> list[LigamentBundle]:
    """Table 2.1: stiffness parameter (N) and experimental zero-load length (mm) of the ten bundles."""
    rows = [
        ("ACL_anterior", "ACL", 5000, 31.2),
        ("ACL_posterior", "ACL", 5000, 24.0),
        ("PCL_anterior", "PCL", 9000, 24.8),
        ("PCL_posterior", "PCL", 9000, 30.4),
        ("LCL_anterior", "LCL", 2000, 47.2),
        ("LCL_central", "LCL", 2000, 45.6),
        ("LCL_posterior", "LCL", 2000, 48.8),
        ("MCL_anterior", "MCL", 2750, 72.8),
        ("MCL_central", "MCL", 2750, 80.8),
        ("MCL_posterior", "MCL", 2750, 82.4),
    ]
    return [LigamentBundle(name=n, ligament=g, stiffness_N=k, zero_load_length_mm=l0) for n, g, k, l0 in rows]  # type: ignore[arg-type]


class TendonBundle(_Spec):
    """A patellar-tendon bundle (Blankevoort law, patella apex → tibial tuberosity)."""

    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$")
    stiffness_N: FiniteFloat = Field(gt=0, le=1e8, description="Force per unit strain, N.")
    zero_load_length_mm: FiniteFloat | None = Field(
        default=None,
        gt=0,
        le=1000,
        description="Zero-load length, mm; null → the rest (full-extension) insertion distance.",
    )
    eps1: FiniteFloat = Field(default=0.03, gt=0, lt=0.5, description="Toe-region strain.")
    damping_Ns_per_mm: FiniteFloat = Field(default=0.5, ge=0, le=1e5, description="Parallel damper, N·s/mm.")
    origin: Point | None = None
    insertion: Point | None = None


class ExtensorMechanism(_Spec):
    """Patellar tendon (3 bundles, wrapping over the tibia) and quadriceps tendon (4 bundles to the actuator)."""

    patellar_tendon: list[TendonBundle] = Field(
        default_factory=lambda: [TendonBundle(name=f"patellar_tendon_{i}", stiffness_N=6000.0) for i in (1, 2, 3)],
        min_length=1,
        description="Bundles; 6000 N per unit strain each = the 6 × 3000 N fibres of Smith 2019 lumped into 3 "
        "(Piazza & Delp 2001's curve is not given numerically in the thesis).",
    )
    wrap_radius_mm: FiniteFloat = Field(
        default=12.0,
        gt=0,
        le=200,
        description="Radius of the tibial wrapping cylinder the patellar tendon passes over, mm.",
    )
    quadriceps_bundles: StrictInt = Field(
        default=4, ge=1, le=8, description="Quadriceps tendon bundles sharing the force."
    )


# ---------------------------------------------------------------------------------------------- contact


class ContactLaw(_Spec):
    """Compliant contact F = k δ^e + STEP(δ, 0, 0, d_max, B) δ̇ (eq 2-2/2-3)."""

    stiffness_N_per_mm_pow_e: FiniteFloat = Field(gt=0, le=1e8, description="k, N/mm^e.")
    exponent: FiniteFloat = Field(ge=1.0, le=5.0, description="e, dimensionless.")
    damping_Ns_per_mm: FiniteFloat = Field(ge=0, le=1e5, description="B, maximum damping, N·s/mm.")
    d_max_mm: FiniteFloat = Field(
        default=0.1, gt=0, le=5.0, description="Penetration at which damping reaches B, mm (ADAMS-style ramp)."
    )


MENISCUS_CONTACT_PRESETS: dict[str, ContactLaw] = {
    "calibrated-load-share": ContactLaw(stiffness_N_per_mm_pow_e=100.0, exponent=2.07, damping_Ns_per_mm=0.1),
    "thesis-table-3.2": ContactLaw(stiffness_N_per_mm_pow_e=19.0, exponent=3.37, damping_Ns_per_mm=0.1),
    "calibrated-load-share-smith2019": ContactLaw(
        stiffness_N_per_mm_pow_e=200.0, exponent=2.07, damping_Ns_per_mm=0.1
    ),
}
"""Named meniscus–cartilage laws (eq 2-3). Table 3.2's optimum (fitted in the thesis to one FE z curve) leaves the
menisci of the default knee 11 % of an 800 N compression; the calibrated law keeps the cartilage law's exponent
(2.07, Table 3.2) and takes the k of a scan over 19…1000 N/mm^e that meets the published load share (Walker &
Erkman 1975; Shrive et al. 1978; Seedhom & Hargreaves 1979; Ahmed & Burke 1983: about half the compressive load in
extension, the lateral meniscus carrying at least as much as the medial) and the thesis's z reduction (Table 3.2
RMS/NRMS: ≈ 0.33 mm). 'calibrated-load-share-smith2019' is the same scan on the Smith 2019 knee (the converter
``sim.geometry.smith2019`` selects it; ``benchmarks/meniscus_contact_scan.py --spec KNEE --k 100 200 300 500``,
menisci seated with ``seating_fill_max_mm`` = 4): share 38.4 / 47.5 / 53.1 / 59.6 %, lateral > medial throughout,
z change −0.38 / −0.43 / −0.46 / −0.50 mm; 200 N/mm^e is in the band and nearest the thesis's z. Scans at the
default ``element_samples`` (24 + the faces' outlines; the parametric knee: 19@3.37 / 100 / 327 / 1000 → 11.3 /
50.3 / 70.5 / 83.7 %, z −0.18 / −0.37 / −0.50 / −0.61 mm); at the former 16 even samples both presets read their
share 3–7 % lower (48.1 %, 43.6 %), which the sampling, not the law, decided."""


class Contact(_Spec):
    """Contact pairs: TF medial/lateral and PF use the cartilage law; meniscus elements × femur/tibia use the
    meniscus law."""

    @model_validator(mode="before")
    @classmethod
    def _meniscus_from_preset(cls, data: Any) -> Any:
        if isinstance(data, dict) and "meniscus" not in data:
            preset = data.get("meniscus_preset", "calibrated-load-share")
            if isinstance(preset, str) and preset in MENISCUS_CONTACT_PRESETS:
                data = {**data, "meniscus": MENISCUS_CONTACT_PRESETS[preset]}
        return data

    cartilage: ContactLaw = Field(
        default=ContactLaw(stiffness_N_per_mm_pow_e=327.0, exponent=2.07, damping_Ns_per_mm=5.0),
        description="Cartilage–cartilage (Table 3.2 optimal: 327 N/mm^e, 2.07, 5 N·s/mm).",
    )
    meniscus_preset: Literal["calibrated-load-share", "thesis-table-3.2", "calibrated-load-share-smith2019"] = Field(
        default="calibrated-load-share",
        description="Where the meniscus law comes from when `meniscus` is not given: 'calibrated-load-share' "
        "(100 N/mm^e, 2.07, 0.1 N·s/mm: the menisci carry 50 % of an 800 N compression of the default knee, "
        "lateral ≥ medial, and cut the load-point z by 0.37 mm — published intact shares ~50 %, thesis ≈ 0.33 mm; "
        "benchmarks/meniscus_contact_scan.py), 'thesis-table-3.2' (19 N/mm^e, 3.37, 0.1 N·s/mm: 11 % of the load) or "
        "'calibrated-load-share-smith2019' (200 N/mm^e, 2.07, 0.1 N·s/mm: the same scan on the Smith 2019 knee, 47 % "
        "of the load; the Smith 2019 converter selects it).",
    )
    meniscus: ContactLaw = Field(
        description="Meniscus–cartilage law (eq 2-3); default from meniscus_preset.",
    )
    patellofemoral: ContactLaw | None = Field(
        default=None, description="Patello-femoral law; null → the cartilage law (the thesis uses eq 2-2 for all)."
    )
    law: Literal["lumped", "distributed"] = Field(
        default="lumped",
        description="lumped: one force per patch at the max penetration (seed-faithful). distributed (per-sample "
        "forces) is refused here: with the lumped laws of Table 3.2 it carries a fraction of the load and lets the "
        "tibia pass through the femur; it is internal to the contact calibration's reference, which gives it "
        "per-sample laws.",
    )
    grid_spacing_mm: FiniteFloat = Field(default=1.0, gt=0.1, le=5.0, description="Signed-distance grid spacing, mm.")
    cartilage_samples: StrictInt = Field(
        default=800,
        ge=50,
        le=50000,
        description="Surface samples per cartilage patch (800 ≈ 1.6 mm spacing on a plateau: the lumped law's "
        "max-penetration error against a condyle of radius ≥ 20 mm is s²/8R ≈ 0.02 mm).",
    )
    element_samples: StrictInt = Field(
        default=24,
        ge=4,
        le=2000,
        description="Surface samples per meniscus element face, evenly spread, plus the face's outline (corners "
        "included) at their spacing (sim/model/meniscus_build.py). 24: the 800 N compression's meniscus share and TF "
        "forces within 0.7 % of 256 samples on the parametric and the Smith 2019 knee (16: 1.0 %).",
    )

    @field_validator("law")
    @classmethod
    def _distributed_is_internal(cls, value: str, info: ValidationInfo) -> str:
        # *Measured* (issue 10): compression at 800 N with law = "distributed" and the default laws — the per-sample
        # forces add up to 140 N at 1.9 mm, the tibia sinks through the femoral cartilage shell and ends 41 mm up
        # with 0 N of contact. Only callers that pass their own per-sample laws may ask for it (context flag).
        if value == "distributed" and not (info.context or {}).get(DISTRIBUTED_CONTACT_CONTEXT):
            raise ValueError(
                "contact.law 'distributed' is not available for runs: with the lumped (Table 3.2) laws it cannot "
                "hold the joint; use 'lumped'"
            )
        return value

    max_penetration_mm: FiniteFloat = Field(
        default=3.0,
        gt=0,
        le=4.5,
        description="A run fails with a diagnosis when any contact (cartilage, patella, meniscus element) penetrates "
        "deeper than this, mm (eq 2-2 at 3 mm is ≈ 3,200 N on one patch; the grids' 5 mm band must not be crossed).",
    )


# ---------------------------------------------------------------------------------------------- bodies, numerics


class Bodies(_Spec):
    """Masses of the moving bones (their geometry is partial, so masses are given, not computed)."""

    tibia_mass_kg: FiniteFloat = Field(
        default=2.74, gt=0, le=100, description="Tibia + shank, kg (Winter: 0.0465 × 59 kg, the cadaver's mass)."
    )
    patella_mass_kg: FiniteFloat = Field(default=0.028, gt=0, le=100, description="Patella, kg.")


class Numerics(_Spec):
    """Integrator settings; stated in every metrics document."""

    timestep_ms: FiniteFloat = Field(default=1.0, gt=0.01, le=10.0, description="Integration step, ms.")
    integrator: Literal["discrete", "implicitfast"] = Field(
        default="discrete",
        description="MuJoCo integrator; 'discrete' makes joint/tendon stiffness implicit (ARCHITECTURE §2).",
    )
    implicit_contact: StrictBool = Field(
        default=True,
        description="Hand MuJoCo the contact/ligament stiffness as an implicit term (exact explicit force, "
        "implicit stabilisation); without it light meniscus elements need dt ≲ 0.02 ms.",
    )
    meniscus_stabiliser_fraction: FiniteFloat = Field(
        default=0.0,
        ge=0.0,
        le=1.0,
        description="Numerical: fraction of the menisci's femur-contact stiffness handed to the bones' implicit "
        "stabiliser, dimensionless. 0 (default): none — as a term on the bones it treats every element as fixed on "
        "the tibia, which the quasi-static elements are not, and its implicit damping h·K held the tibia back "
        "(Smith 2019, 30°, 5 N·m internal rotation: 5.6° at the end of the 0.5 s ramp with 1, 15.4° with 0; the "
        "held readings agree). 1: the former bound (a margin for long steps at high load).",
    )
    meniscus_dynamics: Literal["quasi-static"] = Field(
        default="quasi-static",
        description="How the meniscus elements move: each step they take the static equilibrium of links, springs and "
        "contact for the current bone poses (their milligram inertia dropped). The only value: the experimental "
        "'dynamic' variant (every element a MuJoCo body with 6 joints) was removed — with 61 linked elements MuJoCo "
        "4.0.1's solve stopped converging after ~0.5 s and it was slow. Kept so that stored specs validate.",
    )
    meniscus_tether_N_per_mm: FiniteFloat = Field(
        default=0.001,
        gt=0,
        le=10,
        description="Numerical regularisation of the quasi-static menisci: each element is tied to its rest pose by "
        "this translational stiffness, N/mm (0.001 N/mm: 0.001 N at 1 mm against 10–100 N of contact), so the "
        "unloaded "
        "chain, held only by tension-only horn springs, has no null mode. Results change < 1 % for ×0.1 … ×10 "
        "(tests/sim/scenarios/test_meniscus_function.py).",
    )
    meniscus_tether_Nmm_per_rad: FiniteFloat = Field(
        default=0.01, gt=0, le=1e4, description="Rotational part of the same tether, N·mm/rad."
    )
    meniscus_balance_N: FiniteFloat = Field(
        default=0.25,
        ge=0.001,
        le=10,
        description="Numerical tolerance of the quasi-static menisci: out-of-balance force accepted on any element per "
        "step (largest generalised-force component), N; above it the solver iterates. Share and TF forces change "
        "< 1 % for ÷5 (tests/sim/scenarios/test_meniscus_function.py); a tighter balance costs iterations.",
    )
    meniscus_lm_damping_floor: FiniteFloat = Field(
        default=0.03,
        ge=1e-6,
        le=1.0,
        description="Numerical: the smallest Levenberg–Marquardt damping λ of the quasi-static menisci's solve (the "
        "iteration matrix's diagonal × (1 + λ)), dimensionless. It sets the path to each step's equilibrium, not the "
        "equilibrium: at 0.03 ~5 % of the steps of the parametric 800 N compression start out of balance (58 % at "
        "the former 1e-6, which overshot in the chain's near-mechanism modes; 0.1 under-relaxes the tracking), and "
        "share and TF forces stay within 0.5 %, z within 0.01 mm and AP within 0.05 mm of a tightly balanced solve "
        "(ARCHITECTURE §2.9; tests/sim/scenarios/test_meniscus_function.py).",
    )

    @field_validator("meniscus_dynamics", mode="before")
    @classmethod
    def _dynamic_removed(cls, v: object) -> object:
        if v == "dynamic":
            raise ValueError(
                "the 'dynamic' meniscus variant was removed (it stopped converging after ~0.5 s with 61 linked "
                "elements); the menisci are quasi-static: use 'quasi-static' or leave the field out"
            )
        return v

    @model_validator(mode="before")
    @classmethod
    def _drop_mass_scale(cls, data: object) -> object:
        """``meniscus_mass_scale`` scaled the element masses of the removed dynamic variant (the quasi-static
        elements have no inertia): stored specs that carry it still validate; its value is checked, then dropped."""
        if isinstance(data, dict) and "meniscus_mass_scale" in data:
            data = dict(data)
            v = data.pop("meniscus_mass_scale")
            if isinstance(v, bool) or not isinstance(v, int | float) or not 1.0 <= v <= 1e4:
                raise ValueError("meniscus_mass_scale (no longer used; accepted for stored specs) must be in [1, 1e4]")
        return data


class KneeModelSpec(_Spec):
    """A subject-specific multibody knee (thesis §2.2): bones, cartilage contact, discrete-element menisci,
    ligament bundles and the extensor mechanism. Every field has the thesis's value as its default."""

    name: str = Field(default="parametric-right-knee", max_length=200, description="Free-text model name.")
    geometry: Geometry = Field(default_factory=ParametricGeometry, description="Where the shapes come from.")
    menisci: StrictBool = Field(default=True, description="Include the discrete-element menisci.")
    meniscus: Menisci = Field(
        default_factory=lambda: Menisci.model_validate({}), description="Meniscus parameters (used when menisci=true)."
    )
    ligaments: list[LigamentBundle] = Field(
        default_factory=_table_2_1, description="Ligament bundles (default: Table 2.1, ten bundles)."
    )
    extensor: ExtensorMechanism = Field(default_factory=ExtensorMechanism)
    contact: Contact = Field(default_factory=lambda: Contact.model_validate({}))
    bodies: Bodies = Field(default_factory=Bodies)
    numerics: Numerics = Field(default_factory=Numerics)

    @field_validator("ligaments")
    @classmethod
    def _unique_names(cls, v: list[LigamentBundle]) -> list[LigamentBundle]:
        names = [b.name for b in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate ligament bundle names: {', '.join(dup)}")
        return v
