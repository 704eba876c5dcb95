"""Seating a mesh meniscus in the joint before it is divided: the pre-load step of mesh knees (issue 10, item 4).

Segmented menisci do not sit in the model's joint: on the Smith 2019 knee at its rest pose they overlap the femoral
cartilage by up to 3.9 mm (≈ 1,800 N per element under eq 2-3, F = 19 δ^3.37) and float a median 0.54 mm above
the tibial cartilage (*measured*, issue 10). The segmentations of the three tissues were made independently;
in the living knee the meniscus is pressed onto the tibia and deformed by the femur. This step does that to the
geometry, once, before the radial division (thesis §2.2.1):

1. **settle** — every vertex moves vertically by the gap between the meniscus's underside and the tibial
   cartilage top in its vertical column: z += z_tibia(x, y) − z_bottom(x, y). The underside then lies on the
   tibial cartilage wherever there is cartilage below (columns without cartilage take the nearest column's
   shift);
2. **resolve overlaps** — where the settled top lies above the femoral cartilage's underside, the column is
   compressed towards its (settled) bottom: z ← z_b + (z − z_b)·s with s = (z_femur − z_b)/(z_top − z_b), never
   thinner than ``min_thickness_m``;
3. **fill segmentation gaps** — where the settled top lies below the femoral cartilage's underside by at most
   ``fill_gap_max_m`` (spec: ``meniscus.seating_fill_max_mm``, 4 mm), the column is stretched the same way up to
   it (s > 1). The meniscus fills the joint space wherever the femur is over it (the parametric knee is built so);
   the three segmentations leave gaps of 0.3–3.5 mm there on the Smith 2019 knee, and wider gaps (the anterior
   horns in extension, 5–6 mm) are anatomy and are kept. *Measured* (Smith 2019, 800 N compression): meniscus
   share 7.2 % without filling, 24.5 % filling ≤ 2 mm, 35.5 % ≤ 4 mm, 37.3 % ≤ 8 mm (k = 100 N/mm^2.07).

The maps move vertices only along z and keep each column's order (a vertical shear and a per-column positive
scale), so a closed mesh stays closed; its volume (hence mass) changes by what the overlap held and the gaps
add, which is reported. Columns come from vertical ray casts through every vertex (trimesh). The parametric knee is
generated seated and skips this step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

FloatArray = NDArray[np.float64]
UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SeatingReport:
    """What the seating did to one meniscus (mm, cm³)."""

    settle_shift_median_mm: float
    settle_shift_max_abs_mm: float
    overlap_removed_max_mm: float
    columns_compressed: int
    columns_filled: int
    gap_filled_max_mm: float
    volume_before_cm3: float
    volume_after_cm3: float

    def note(self, side: str) -> str:
        return (
            f"{side} meniscus seated (pre-load step, sim/geometry/meniscus_seating.py): settled onto the tibial "
            f"cartilage by a median {self.settle_shift_median_mm:+.2f} mm (max |{self.settle_shift_max_abs_mm:.2f}| "
            f"mm), femoral overlap up to {self.overlap_removed_max_mm:.2f} mm removed in {self.columns_compressed} "
            f"vertex columns, gaps to the femoral cartilage up to {self.gap_filled_max_mm:.2f} mm filled in "
            f"{self.columns_filled} columns, volume {self.volume_before_cm3:.3f} → {self.volume_after_cm3:.3f} cm³"
        )


def _column_hits(mesh: trimesh.Trimesh, xy: FloatArray, z0: float, z1: float) -> tuple[FloatArray, FloatArray]:
    """Lowest and highest z where vertical lines through ``xy`` (n, 2) meet ``mesh`` between z0 and z1 (NaN:
    none)."""
    n = len(xy)
    origins = np.c_[xy, np.full(n, z0)]
    dirs = np.tile(UP, (n, 1))
    loc, ray, _ = mesh.ray.intersects_location(ray_origins=origins, ray_directions=dirs, multiple_hits=True)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    if len(ray):
        z = loc[:, 2]
        ok = z <= z1
        np.minimum.at(lo, ray[ok], z[ok])
        np.maximum.at(hi, ray[ok], z[ok])
    lo[~np.isfinite(lo)] = np.nan
    hi[~np.isfinite(hi)] = np.nan
    return lo, hi


def _fill_nearest(values: FloatArray, xy: FloatArray) -> FloatArray:
    """Replace NaNs by the value at the nearest (in x, y) finite point; all-NaN → zeros."""
    ok = np.isfinite(values)
    if ok.all():
        return values
    if not ok.any():
        return np.zeros_like(values)
    _, j = cKDTree(xy[ok]).query(xy[~ok])
    out = values.copy()
    out[~ok] = values[ok][j]
    return out


def seat_meniscus(
    *,
    mesh: trimesh.Trimesh,
    femur_cartilage: trimesh.Trimesh,
    tibia_cartilage: trimesh.Trimesh,
    min_thickness_m: float = 0.5e-3,
    fill_gap_max_m: float = 0.0,
) -> tuple[trimesh.Trimesh, SeatingReport]:
    """Settle ``mesh`` onto the tibial cartilage and compress it out of the femoral cartilage (module doc).

    Args:
        mesh: closed meniscus mesh, tibia frame, m.
        femur_cartilage: femoral cartilage in the tibia frame at the rest pose, m.
        tibia_cartilage: tibial cartilage, tibia frame, m.
        min_thickness_m: no column is compressed below this height, m.
        fill_gap_max_m: a column whose settled top lies below the femoral underside by at most this gap is
            stretched to touch it (step 3 of the module doc), m; 0: no filling.

    Returns:
        The seated copy and what was done.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64).copy()
    xy = v[:, :2]
    z_lo_mesh = float(v[:, 2].min())
    z_hi_mesh = float(v[:, 2].max())
    span = z_hi_mesh - z_lo_mesh
    bottom, top = _column_hits(mesh, xy, z_lo_mesh - 0.01, z_hi_mesh + 0.01)
    # a vertex the ray misses (on a vertical wall, numerically) is its own column
    bottom = np.where(np.isfinite(bottom), np.minimum(bottom, v[:, 2]), v[:, 2])
    top = np.where(np.isfinite(top), np.maximum(top, v[:, 2]), v[:, 2])
    # tibial cartilage top below each column (within a meniscus height), femoral underside above it
    _, tib_top = _column_hits(tibia_cartilage, xy, z_lo_mesh - span, z_hi_mesh)
    tib_top = np.where(tib_top <= bottom + span, tib_top, np.nan)
    shift = _fill_nearest(tib_top - bottom, xy)
    v[:, 2] += shift
    bottom, top = bottom + shift, top + shift
    fem_low, _ = _column_hits(femur_cartilage, xy, z_lo_mesh - span, z_hi_mesh + 2 * span)
    fem_low = np.where(fem_low > bottom, fem_low, np.nan)  # the underside above the settled bottom
    height = np.maximum(top - bottom, 1e-9)
    target = np.maximum(fem_low - bottom, min_thickness_m)
    scale = np.where(np.isfinite(fem_low) & (top > fem_low), np.minimum(target / height, 1.0), 1.0)
    gap = fem_low - top
    filled = np.isfinite(fem_low) & (gap > 0.0) & (gap <= fill_gap_max_m)
    scale = np.where(filled, (fem_low - bottom) / height, scale)
    v[:, 2] = bottom + (v[:, 2] - bottom) * scale
    seated = trimesh.Trimesh(vertices=v, faces=np.asarray(mesh.faces), process=False)
    compressed = scale < 1.0
    report = SeatingReport(
        columns_filled=int(filled.sum()),
        gap_filled_max_mm=float(np.max(np.where(filled, gap, 0.0), initial=0.0) * 1e3),
        settle_shift_median_mm=float(np.median(shift) * 1e3),
        settle_shift_max_abs_mm=float(np.max(np.abs(shift)) * 1e3),
        overlap_removed_max_mm=float(np.max(np.where(compressed, (top - fem_low), 0.0), initial=0.0) * 1e3),
        columns_compressed=int(compressed.sum()),
        volume_before_cm3=float(mesh.volume * 1e6),
        volume_after_cm3=float(seated.volume * 1e6),
    )
    return seated, report
