"""The penetration guard: a run fails with a diagnosis when any contact goes deeper than the spec's bound.

Compliant contact never stops a body: past a few millimetres eq 2-2 forces are implausible (327 × 3^2.07 ≈ 3,200 N
on one patch), and past the signed-distance grids' band (5 mm behind an open cartilage surface,
``sim.model.assembly.GRID_BAND_M``) a sample reads "far outside" and the force vanishes — the bodies then pass
through each other silently (*measured*, issue 10: ``contact.law = "distributed"`` once let the tibia sink 41 mm
with 0 N of TF force). ``run_steps`` calls :func:`check_penetration` after every chunk for the force field that
is installed as MuJoCo's passive callback, so every scenario that steps through it is guarded.

A closed cartilage shell's signed distance is deepest at mid-thickness (2 mm for the parametric knee's 4 mm
cartilage): a sample pushed past it reads shallower again, so the guard also fails a patch whose δ passes
``READABLE_FRACTION`` of the deepest value its grid holds (*measured*: the distributed run above peaked at
1.94 mm, then read 0 while the tibia passed through).

Passing through between two checks is caught as well: every cartilage / patello-femoral patch's samples are looked up
in a signed-distance grid of the opposing *bone* (built once per force field, 2 mm, disk-cached); a sample more
than ``PASS_THROUGH_MARGIN_M`` inside it fails the run (*measured*: a parametric flexion with the cartilage damping
at 0 let the tibia pass through the femur within one 20 ms chunk, 34 mm, and end "passed").

Depths checked: every cartilage / patello-femoral patch's δ (lumped: max sample penetration; distributed: the
same, per patch) and every quasi-static meniscus element's femur and tibia contact, whose δ is the eq 2-3 law
inverted, δ = (F / k)^(1/e) (the quasi-static solve carries no damping term).
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from sim.contact.sdf import SignedDistanceGrid
from sim.errors import SimulationDiverged

READABLE_FRACTION = 0.8
"""A patch fails once its δ passes this fraction of the deepest penetration its grid can report."""

PASS_THROUGH_MARGIN_M = 1e-3
"""A cartilage sample more than this deep inside the opposing *bone* has passed through the cartilage between the
chunks the depth check sees (a fast collapse can carry samples past the shell's mid-thickness within one chunk, and
the depth read there only falls); 1 mm clears the thinnest mesh cartilage at the depth bound."""
_BONE_GRID_SPACING_M = 2e-3
_bone_grids: weakref.WeakKeyDictionary[Any, dict[int, SignedDistanceGrid]] = weakref.WeakKeyDictionary()


def deepest_contact(forces: Any) -> tuple[str, float]:
    """(name, depth m) of the deepest contact of a ``KneeForceField``'s last evaluation ("", 0.0 if none)."""
    name, depth, _ = _deepest(forces)
    return name, depth


def _deepest(forces: Any) -> tuple[str, float, float]:
    """(name, depth m, the grid's readable limit m or inf) of the deepest contact, relative to its own limit."""
    snap = forces.last
    name, depth, limit = "", 0.0, np.inf
    c = snap.contact
    if c is not None and len(c.penetration_m):
        readable = getattr(forces.contact, "deepest_readable_m", None)
        i = int(np.argmax(c.penetration_m))
        if c.penetration_m[i] > depth:
            name, depth = f"contact patch '{c.names[i]}'", float(c.penetration_m[i])
            limit = float(readable[i]) if readable is not None and readable[i] > 0 else np.inf
        if readable is not None:
            # a patch near its grid's limit is about to pass through, whatever its depth
            frac = np.asarray(c.penetration_m) / np.where(np.asarray(readable) > 0, readable, np.inf)
            j = int(np.argmax(frac))
            if frac[j] > READABLE_FRACTION:
                return f"contact patch '{c.names[j]}'", float(c.penetration_m[j]), float(readable[j])
    qs, state = forces.menisci, snap.menisci
    if qs is not None and state is not None:
        for patch in qs.patches:
            force = state.femur_force_N if patch.on_femur else state.tibia_force_N
            if not len(force):
                continue
            i = int(np.argmax(force))
            d = float((max(force[i], 0.0) / patch.stiffness) ** (1.0 / patch.exponent))
            if d > depth:
                target = "femoral" if patch.on_femur else "tibial"
                name, depth = f"meniscus element '{qs.names[i]}' on the {target} cartilage", d
                limit = float(max(-np.min(patch.grid.distance_m), 0.0)) or np.inf
    return name, depth, limit


def check_penetration(*, callback: Any, time_s: float, data: Any = None) -> None:
    """Raise SimulationDiverged when the installed force field's deepest contact exceeds its spec's
    ``contact.max_penetration_mm``, or (given the ``mujoco.MjData`` it steps) a patch has passed through
    (:func:`check_pass_through`); anything else installed as the passive callback is ignored."""
    from sim.model.forcefield import KneeForceField  # the force field imports the stepping helpers

    if not isinstance(callback, KneeForceField) or callback.evaluations == 0:
        return
    bound_m = callback.knee.spec.contact.max_penetration_mm * 1e-3
    name, depth, limit = _deepest(callback)
    if depth > bound_m or depth > READABLE_FRACTION * limit:
        why = (
            f"more than contact.max_penetration_mm = {bound_m * 1e3:g} mm"
            if depth > bound_m
            else f"{100 * depth / limit:.0f} % of the {limit * 1e3:.2f} mm its signed-distance grid can report (half "
            "a closed cartilage shell): deeper, it reads shallower and then 0"
        )
        raise SimulationDiverged(
            time_s=time_s,
            diagnosis=f"{name} penetrates {depth * 1e3:.2f} mm, {why}: the contact cannot hold the load (bodies "
            "start interpenetrating, the load is too high for the contact law, or the contact law is mis-set) — the "
            "run would pass through silently",
        )
    if data is not None:
        check_pass_through(callback=callback, data=data, time_s=time_s)


def check_pass_through(*, callback: Any, data: Any, time_s: float) -> None:
    """Raise SimulationDiverged when any sample of a cartilage / patello-femoral patch lies more than
    ``PASS_THROUGH_MARGIN_M`` inside the bone of the body its patch presses on (``callback``: a
    ``KneeForceField``; ``data``: the ``mujoco.MjData`` it steps, after ``mj_forward`` or a step; the bones' grids
    are built on first use)."""
    contact = getattr(callback, "contact", None)
    if contact is None:
        return
    grids = _bone_grids.get(callback)
    if grids is None:
        knee = callback.knee
        bones = {knee.femur_body: knee.geometry.femur_bone, knee.tibia_body: knee.geometry.tibia_bone}
        grids = {
            body: SignedDistanceGrid.from_mesh(
                mesh=mesh, spacing_m=_BONE_GRID_SPACING_M, band_m=5e-3, name=f"bone of body {body}"
            )
            for body, mesh in bones.items()
        }
        _bone_grids[callback] = grids
    for patch in contact.patches:
        grid = grids.get(patch.body_b)
        if grid is None:
            continue
        ra, rb = data.xmat[patch.body_a].reshape(3, 3), data.xmat[patch.body_b].reshape(3, 3)
        world = patch.points_a_m @ ra.T + data.xpos[patch.body_a]
        inside = -float(np.min(grid.distance((world - data.xpos[patch.body_b]) @ rb)))
        if inside > PASS_THROUGH_MARGIN_M:
            bone = "femur" if patch.body_b == callback.knee.femur_body else "tibia"
            raise SimulationDiverged(
                time_s=time_s,
                diagnosis=f"contact patch '{patch.name}' has samples {inside * 1e3:.1f} mm inside the {bone}'s bone: "
                "they passed through the cartilage between two checks (a collapse too fast for the depth check) — "
                "the run would go on with the bones interpenetrating",
            )
