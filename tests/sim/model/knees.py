"""Knees the model tests build: the compression case's knee, and that knee settled under load."""

from __future__ import annotations

import mujoco

from schemas import KneeModelSpec
from sim.geometry.parts import KneeGeometry
from sim.model.assembly import AssembledKnee, assemble_knee
from sim.model.knee import TIBIA_DOFS


def compression_knee(
    spec: KneeModelSpec, geometry: KneeGeometry, *, menisci: bool = True, compiled: bool = True
) -> AssembledKnee:
    """The knee as the compression case holds it (tibial flexion locked), without gravity."""
    return assemble_knee(
        spec=spec,
        menisci=menisci,
        geometry=geometry,
        tibia_dofs=[d for d in TIBIA_DOFS if d != "flexion"],
        gravity=False,
        compiled=compiled,
    )


def settled_under_load(knee: AssembledKnee, *, load_N: float = 600.0, steps: int = 200) -> mujoco.MjData:
    """Step the knee ``steps`` times with ``load_N`` N axial on the tibia (world +z); returns the state."""
    m, d = knee.knee.model, mujoco.MjData(knee.knee.model)
    knee.forces.external_xfrc[knee.knee.tibia_body, 2] = load_N
    with knee.forces.installed():
        for _ in range(steps):
            mujoco.mj_step(m, d)
    return d
