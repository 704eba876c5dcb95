"""Convert the Smith 2019 / Lenhart 2015 OpenSim-JAM knee folder into a KneeModelSpec (the converter, not the data).

Usage: ``python -m sim.geometry.smith2019 ../shared/data/knee_jam_smith2019 --out smith2019.json`` then
``kneesim run compression --spec smith2019.json``. Mesh paths in the spec are absolute paths into the folder.

What is taken from where (all points converted to the knee frame: knee = (osim z, osim x, osim y)):
- meshes: ``Geometry/smith2019-R-*.stl`` (metres), each in its body frame; menisci in the tibia frame (their
  OpenSim bodies hang on the tibia with zero offset);
- rest pose: knee coordinates all 0 (femur_distal_r and tibia_proximal_r coincide; SOURCE.md: the cartilage then
  touches within 0.1 mm); patella at the default ``pf_r`` translation (its rotations default to 0);
- ligaments: every Blankevoort bundle of ``smith2019_blankevoort_ligaments.csv`` between femur, tibia and patella
  (k in N per unit strain = eq 2-4's k, slack length = l0), first and last path point (wrap objects are dropped);
  ACL*/PCL*/LCL*/MCL* keep their groups, PFL is the popliteofibular ligament, pCAP/mPFL/lPFL are "other";
- patellar tendon: the PT* bundles; horn attachments: meniscus_*_AHORN1-2 / PHORN1-2 tibial ends; transverse
  ligament: meniscus_medial/lateral_TRANSVLIG1 meniscal ends; the coronary ligaments (COR*) have no counterpart in
  the thesis and are dropped (stated in the spec name's notes);
- quadriceps: 4 bundles from the patella base (highest patella-bone points, spread medio-laterally) to a clamp point
  150 mm up the femoral shaft axis.
"""

from __future__ import annotations

import argparse
import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh

from schemas.knee import (
    KneeModelSpec,
    LigamentBundle,
    MeshGeometry,
    MeshPart,
    Point,
    Pose,
    TendonBundle,
)

OSIM_TO_KNEE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Rows: knee x = osim z (right = lateral for the right knee), knee y = osim x (anterior), knee z = osim y (up)."""
FRAMES = {
    "/bodyset/femur_distal_r": "femur",
    "/bodyset/tibia_proximal_r": "tibia",
    "/bodyset/patella_r": "patella",
    "/bodyset/meniscus_medial_r": "tibia",
    "/bodyset/meniscus_lateral_r": "tibia",
}
PART_FILES = {
    "femur_bone": "smith2019-R-femur-bone.stl",
    "femur_cartilage": "smith2019-R-femur-cartilage.stl",
    "tibia_bone": "smith2019-R-tibia-bone.stl",
    "tibia_cartilage": "smith2019-R-tibia-cartilage.stl",
    "patella_bone": "smith2019-R-patella-bone.stl",
    "patella_cartilage": "smith2019-R-patella-cartilage.stl",
    "medial_meniscus": "smith2019-R-medial-meniscus.stl",
    "lateral_meniscus": "smith2019-R-lateral-meniscus.stl",
}
QUAD_CLAMP_HEIGHT_M = 0.150


def _knee_mm(xyz_m: list[float]) -> list[float]:
    return (OSIM_TO_KNEE @ np.asarray(xyz_m, dtype=float) * 1e3).round(6).tolist()


def _group(name: str) -> str:
    for prefix in ("ACL", "PCL", "LCL", "MCL"):
        if name.startswith(prefix):
            return prefix
    return "PFL" if name.startswith("PFL") else "other"


def patella_translation_m(osim: Path) -> np.ndarray:
    """Default pf_r translation (patella_r origin in femur_distal_r), OpenSim axes, m."""
    root = ET.parse(osim).getroot()
    joint = next(j for j in root.iter("CustomJoint") if j.get("name") == "pf_r")
    values = {c.get("name"): float(c.findtext("default_value") or 0.0) for c in joint.iter("Coordinate")}
    if any(abs(values.get(c, 0.0)) > 1e-12 for c in ("pf_flex_r", "pf_rot_r", "pf_tilt_r")):
        raise ValueError("pf_r rotations are not 0 at default: the patella rest pose is not a pure translation")
    return np.array([values["pf_tx_r"], values["pf_ty_r"], values["pf_tz_r"]])


def convert(*, folder: Path, name: str = "smith2019-right-knee") -> KneeModelSpec:
    """Build the KneeModelSpec of the Smith 2019 knee in ``folder`` (see the module docstring)."""
    folder = Path(folder).resolve()
    geo_dir = folder / "Geometry"
    rot = OSIM_TO_KNEE.tolist()
    parts = {
        part: MeshPart(path=str(geo_dir / fname), units="m", pose=Pose(rotation=rot))
        for part, fname in PART_FILES.items()
    }
    landmarks: dict[str, Point] = {}
    ligaments: list[LigamentBundle] = []
    tendons: list[TendonBundle] = []
    with (folder / "smith2019_blankevoort_ligaments.csv").open() as fh:
        for row in csv.DictReader(fh):
            bundle = row["name"]
            a_frame, b_frame = row["p1_frame"], row["pN_frame"]
            if a_frame not in FRAMES or b_frame not in FRAMES:
                continue  # e.g. ITB (pelvis → tibia_r): outside the knee model
            a = Point(body=FRAMES[a_frame], position_mm=_knee_mm([float(row[f"p1_{c}"]) for c in "xyz"]))  # type: ignore[arg-type]
            b = Point(body=FRAMES[b_frame], position_mm=_knee_mm([float(row[f"pN_{c}"]) for c in "xyz"]))  # type: ignore[arg-type]
            k = float(row["linear_stiffness_N"])
            l0_mm = float(row["slack_length_m"]) * 1e3
            if bundle.startswith("meniscus_"):
                side = "medial" if "_medial_" in bundle else "lateral"
                kind = bundle.rsplit("_", 1)[1]
                if kind.startswith(("AHORN", "PHORN")):
                    horn = "anterior" if kind.startswith("A") else "posterior"
                    landmarks[f"{side}_{horn}_horn_{kind[-1]}"] = a  # tibial end
                elif kind.startswith("TRANSVLIG"):
                    landmarks["transverse_ligament.medial"] = a if a_frame.endswith("medial_r") else b
                    landmarks["transverse_ligament.lateral"] = b if b_frame.endswith("lateral_r") else a
                continue
            if bundle.startswith("PT"):
                tendons.append(
                    TendonBundle(name=bundle, stiffness_N=k, zero_load_length_mm=l0_mm, origin=a, insertion=b)
                )
                continue
            ligaments.append(
                LigamentBundle(
                    name=bundle,
                    ligament=_group(bundle),  # type: ignore[arg-type]
                    stiffness_N=k,
                    zero_load_length_mm=l0_mm,
                    origin=a,
                    insertion=b,
                )
            )
    p_osim = patella_translation_m(folder / "smith2019.osim")
    patella_pose = Pose(translation_mm=(OSIM_TO_KNEE @ p_osim * 1e3).tolist())
    # Quadriceps: patella base = highest points of the patella bone (knee frame), spread over its width.
    pb = trimesh.load_mesh(geo_dir / PART_FILES["patella_bone"])
    verts = np.asarray(pb.vertices) @ OSIM_TO_KNEE.T
    top = verts[verts[:, 2] > verts[:, 2].max() - 3e-3]
    xs = np.quantile(top[:, 0], [0.15, 0.38, 0.62, 0.85])
    femur_up = np.array([0.0, 0.0, QUAD_CLAMP_HEIGHT_M])
    for i, x in enumerate(xs, start=1):
        near = top[np.argmin(np.abs(top[:, 0] - x))]
        landmarks[f"quadriceps_tendon_{i}.insertion"] = Point(body="patella", position_mm=(near * 1e3).tolist())
        clamp = femur_up + p_osim @ OSIM_TO_KNEE.T * np.array([1.0, 1.0, 0.0]) + np.array([x, 0.0, 0.0])
        landmarks[f"quadriceps_tendon_{i}.origin"] = Point(body="femur", position_mm=(clamp * 1e3).tolist())
    base = KneeModelSpec()
    return KneeModelSpec.model_validate(
        {
            **base.model_dump(),
            "name": name,
            "geometry": MeshGeometry(
                parts=parts,  # type: ignore[arg-type]
                tibia_pose_in_femur=Pose(),
                patella_pose_in_femur=patella_pose,
                landmarks=landmarks,
            ).model_dump(),
            "ligaments": [b.model_dump() for b in ligaments],
            "extensor": {**base.extensor.model_dump(), "patellar_tendon": [t.model_dump() for t in tendons]},
            # the meniscus law calibrated to the published load share on this knee (schemas.knee presets)
            "contact": {
                **base.contact.model_dump(exclude={"meniscus"}),
                "meniscus_preset": "calibrated-load-share-smith2019",
            },
        }
    )


def main(argv: list[str] | None = None) -> None:
    """CLI: write the converted spec as JSON."""
    parser = argparse.ArgumentParser(description="Smith 2019 knee folder → KneeModelSpec JSON")
    parser.add_argument("folder", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    spec = convert(folder=args.folder)
    args.out.write_text(json.dumps(spec.model_dump(mode="json"), indent=1))
    print(args.out)


if __name__ == "__main__":
    main()
