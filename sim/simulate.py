"""Stepping with the checks every kneesim run needs: MuJoCo warnings, NaN/blow-up diagnosis, progress, cancel."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from sim.errors import Cancelled, SimulationDiverged
from sim.penetration import check_penetration
from sim.threads import single_blas_thread

if TYPE_CHECKING:  # the scenarios import this module: no import of theirs at run time
    from sim.scenarios.base import CancelledFn, ProgressFn

WARNING_NAMES = {i: mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING))}


@dataclass
class SolverStats:
    """Solver statistics reported in every metrics document."""

    timestep_s: float
    integrator: str
    steps: int = 0
    simulated_time_s: float = 0.0
    wall_time_s: float = 0.0
    warnings: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second (> 1 is faster than real time)."""
        return self.simulated_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def as_dict(self) -> dict[str, object]:
        """JSON form, units in the keys."""
        return {
            "timestep_ms": self.timestep_s * 1e3,
            "integrator": self.integrator,
            "steps": self.steps,
            "simulated_time_s": self.simulated_time_s,
            "wall_time_s": self.wall_time_s,
            "realtime_factor": self.realtime_factor,
            "compute_s_per_simulated_s": (self.wall_time_s / self.simulated_time_s) if self.simulated_time_s else None,
            "mujoco_warnings": self.warnings,
            "notes": self.notes,
        }


def warning_counts(data: mujoco.MjData) -> dict[str, int]:
    """Non-zero MuJoCo warning counters by name."""
    numbers = data.warning.number  # all counters in one array (indexing the struct list costs µs per entry)
    if not numbers.any():
        return {}
    return {name: int(numbers[i]) for i, name in WARNING_NAMES.items() if numbers[i]}


def diagnose(model: mujoco.MjModel, data: mujoco.MjData, *, reason: str) -> str:
    """Name the likely culprit of a blow-up: the body of the worst DoF, its mass, and what usually causes it."""
    bad = ~np.isfinite(data.qacc) | ~np.isfinite(data.qvel)
    dof = int(np.argmax(bad)) if bad.any() else int(np.argmax(np.abs(data.qacc)))
    body = int(model.dof_bodyid[dof])
    name = model.body(body).name or f"body {body}"
    mass = float(model.body_mass[body])
    hint = (
        "check the load magnitude, ligament zero-load lengths (over-tight bundles) and that the bones start "
        "in contact, not interpenetrating"
    )
    return f"{reason}; worst DoF {dof} on '{name}' (mass {mass:.3g} kg): likely {hint}"


def check_state(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Raise SimulationDiverged on any MuJoCo warning or a non-finite state."""
    warnings = warning_counts(data)
    if warnings:
        raise SimulationDiverged(
            time_s=float(data.time), diagnosis=diagnose(model, data, reason=f"MuJoCo warnings {warnings}")
        )
    if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
        raise SimulationDiverged(
            time_s=float(data.time), diagnosis=diagnose(model, data, reason="NaN/Inf in the state")
        )


def run_steps(
    *,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    n_steps: int,
    advance: Callable[[int, int], None],
    chunk: int = 1,
    after_step: Callable[[int], None] | None = None,
    stats: SolverStats,
    progress: ProgressFn,
    cancelled: CancelledFn,
    stage: str,
    progress_span: tuple[float, float] = (0.0, 1.0),
) -> None:
    """Step ``n_steps`` times in chunks of ``chunk`` steps, with warning/NaN checks after every chunk; polls
    ``cancelled()`` and reports progress ~every 1 %.

    ``advance(start, count)`` takes steps start … start + count − 1, inputs included (e.g.
    ``KneeForceField.advance``, one compiled loop); after_step(i) records outputs after each chunk, i its last step.
    """
    if chunk < 1:
        raise ValueError(f"chunk must be at least 1 step, not {chunk}")
    t0 = time.perf_counter()
    report_every = max(1, n_steps // 100)
    lo, hi = progress_span
    done = 0
    try:
        with single_blas_thread():  # the per-step banded solves are faster on one thread (sim/threads.py)
            while done < n_steps:
                count = min(chunk, n_steps - done)
                advance(done, count)
                done += count
                if after_step is not None:
                    after_step(done - 1)
                check_state(model, data)
                check_penetration(callback=mujoco.get_mjcb_passive(), time_s=float(data.time), data=data)
                if (done - count) // report_every != done // report_every:
                    if cancelled():
                        raise Cancelled(f"cancelled at t = {data.time:.3f} s during {stage}")
                    progress(lo + (hi - lo) * done / n_steps, stage)
        check_state(model, data)
    finally:
        stats.steps += done
        stats.wall_time_s += time.perf_counter() - t0
        stats.simulated_time_s = float(data.time)
        stats.warnings = warning_counts(data)
