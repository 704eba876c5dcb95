"""Does the time step change the answer? The compression case at the model's step against a finer one.

The figures a compression answers with — tibiofemoral force per compartment, the load point's anterior–posterior
displacement, the ligament group forces and the menisci's share of the load, all at the peak load — are compared
between the model's ``numerics.timestep_ms`` and that step divided by ``refine``. Differences are relative to the
fine run's value, with a floor for figures near zero (1 N for forces, 0.1 mm for displacements, 1 % of the load
for the share) so that a force of 0.01 N changing to 0.02 N does not read as 100 %.

A third run at the model's step with the meniscus solve's balance limit (``numerics.meniscus_balance_N``) divided
by ``tighten`` measures how well the solver's own tolerance resolves each figure: where the tolerance moves a
figure as much as the step does (the load point's transverse displacement at full extension, a slack ligament's
force: directions the frictionless joint hardly restrains), the step difference is below what the numerics
resolve at all, and a smaller step would not make that figure more certain.
"""

from __future__ import annotations

from typing import Any

from schemas import CompressionSpec, KneeModelSpec
from sim.scenarios.compression import CompressionResult, run

__all__ = ["compression_figures", "step_refinement"]

_FLOORS = {"N": 1.0, "mm": 0.1, "%": 1.0}


def compression_figures(result: CompressionResult) -> dict[str, tuple[float, str]]:
    """The with-menisci variant's figures at peak load: name → (value, unit)."""
    metrics = result.metrics()
    doc = metrics["variants"].get("with_menisci") or next(iter(metrics["variants"].values()))
    out: dict[str, tuple[float, str]] = {
        "tf_medial": (doc["tibiofemoral_contact_force_medial_at_peak_N"], "N"),
        "tf_lateral": (doc["tibiofemoral_contact_force_lateral_at_peak_N"], "N"),
        "load_point_x": (doc["load_point_displacement_at_peak_mm"]["x"], "mm"),
        "load_point_y_anterior_posterior": (doc["load_point_displacement_at_peak_mm"]["y"], "mm"),
        "load_point_z": (doc["load_point_displacement_at_peak_mm"]["z"], "mm"),
    }
    for group, force in doc["ligament_force_by_group_at_peak_N"].items():
        out[f"ligament_{group}"] = (force, "N")
    share = doc.get("meniscus_axial_load_share_at_peak_pct")
    if share:
        out["meniscus_share"] = (share["total"], "%")
        out["meniscus_share_medial"] = (share["medial"], "%")
        out["meniscus_share_lateral"] = (share["lateral"], "%")
    return out


def _difference_percent(value: float, reference: float, unit: str) -> float:
    return 100.0 * abs(value - reference) / max(abs(reference), _FLOORS[unit])


def step_refinement(
    *, model: KneeModelSpec, scenario: CompressionSpec, refine: int = 4, tighten: float | None = None
) -> dict[str, Any]:
    """Run ``scenario`` (with menisci) at the model's step and at step / ``refine``; the figures and their
    differences (% of the fine value, floored as the module says). With ``tighten`` also at the model's step with
    the meniscus balance limit / ``tighten``: each figure's ``tolerance_difference_percent`` (of the tight run's
    value) and ``step_within_tolerance`` (the step moves it no more than the solver tolerance does)."""
    coarse_dt = model.numerics.timestep_ms

    def with_numerics(**update: float) -> KneeModelSpec:
        return model.model_copy(update={"numerics": model.numerics.model_copy(update=update)})

    one = scenario.model_copy(update={"menisci": "on"})
    coarse = compression_figures(run(model, one))
    fine = compression_figures(run(with_numerics(timestep_ms=coarse_dt / refine), one))
    tight = None
    if tighten is not None:
        tight = compression_figures(
            run(with_numerics(meniscus_balance_N=model.numerics.meniscus_balance_N / tighten), one)
        )
    rows: dict[str, dict[str, Any]] = {}
    for name, (value, unit) in fine.items():
        other = coarse[name][0]
        row: dict[str, Any] = {
            "unit": unit,
            "coarse": other,
            "fine": value,
            "difference_percent": _difference_percent(other, value, unit),
        }
        if tight is not None:
            row["tight_tolerance"] = tight[name][0]
            row["tolerance_difference_percent"] = _difference_percent(other, tight[name][0], unit)
            row["step_within_tolerance"] = row["difference_percent"] <= row["tolerance_difference_percent"]
        rows[name] = row
    out: dict[str, Any] = {
        "timestep_ms": coarse_dt,
        "fine_timestep_ms": coarse_dt / refine,
        "figures": rows,
        "max_difference_percent": max(float(r["difference_percent"]) for r in rows.values()),
    }
    if tighten is not None:
        out["tight_meniscus_balance_N"] = model.numerics.meniscus_balance_N / tighten
    return out
