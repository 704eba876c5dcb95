"""Compiled stepping of a knee: n steps of ``mj_step`` with the fused force callback in one call (private;
``sim.model.forcefield.KneeForceField.advance``).

Each step is ``mj_step1`` (no callback installed) → the fused kernels → ``mj_fwdVelocity`` → ``mj_step2``. Why the
middle call (*measured* on MuJoCo 4.0.1, discrete integrator): the velocity stage builds the implicit metric from
the joint stiffness and damping right after the passive callback, so ``mj_step`` uses the stabiliser bound the
callback just wrote, while a bare ``mj_step1``/``mj_step2`` split would use the previous step's. Running the velocity
stage again after the kernels rebuilds the metric with the new bound; it also recomputes ``qfrc_passive`` (MuJoCo's
springs and dampers with the new values), so the kernels' ``qfrc_passive`` is put back before ``mj_step2``. The
result is the callback's step bit for bit (a test steps both). The loop calls MuJoCo's C functions through their
addresses (``sim.mujoco_native``), so it is cached on disk like the other kernels.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

import sim.model._forcefield_kernels as _forcefield_kernels
from sim.kernel_cache import refresh_if_sources_changed
from sim.model._forcefield_kernels import knee_forces, knee_forces_with_menisci

__all__ = [
    "STOP_DONE",
    "STOP_MENISCI",
    "STOP_UNHEALTHY",
    "advance_knee",
    "advance_knee_with_menisci",
    "call_c",
    "finish_step",
    "healthy",
]

STOP_DONE = 0
"""All steps taken."""
STOP_MENISCI = 1
"""The compiled meniscus solve failed in the returned step, after ``mj_step1`` and the base forces: the caller
finishes that step (the Python solve, the commit, ``mj_step2``)."""
STOP_UNHEALTHY = 2
"""A MuJoCo warning or a non-finite qpos/qvel after the returned number of steps: the caller diagnoses."""


@intrinsic
def _call_c(typingctx: Any, function: Any, model: Any, data: Any) -> Any:
    """Call the C function at address ``function`` as ``void f(const mjModel*, mjData*)`` (addresses as ints)."""
    if not all(isinstance(t, types.Integer) for t in (function, model, data)):
        return None
    signature = types.void(function, model, data)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        pointer = ir.IntType(8).as_pointer()
        kind = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        target = builder.inttoptr(args[0], kind.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], pointer), builder.inttoptr(args[2], pointer)])
        return context.get_dummy_value()

    return signature, codegen


call_c = cast(Callable[[int, int, int], None], _call_c)
"""``call_c(function, model, data)`` from compiled code (typed for mypy as numba calls it)."""


@njit(cache=True)
def healthy(qpos: np.ndarray, qvel: np.ndarray, warnings: np.ndarray) -> bool:
    """No MuJoCo warning counted and a finite state."""
    return bool(np.all(warnings == 0) and np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)))


@njit(cache=True)
def finish_step(fwd_velocity: int, step2: int, model: int, mjdata: int, qfrc: np.ndarray, keep: np.ndarray) -> None:
    """After the force kernels of a step: the velocity stage again (the implicit metric with the new stabiliser
    bound), the kernels' ``qfrc_passive`` (``qfrc``) restored over its recomputation, then ``mj_step2``."""
    keep[:] = qfrc
    call_c(fwd_velocity, model, mjdata)
    qfrc[:] = keep
    call_c(step2, model, mjdata)


@njit(cache=True)
def advance_knee(
    native: tuple[int, int, int, int, int],
    steps: int,
    schedule: np.ndarray,
    watch: tuple[Any, ...],
    forces: tuple[Any, ...],
) -> tuple[int, int, int]:
    """Take ``steps`` steps of a knee without menisci (:func:`~sim.model._forcefield_kernels.knee_forces`).

    Args:
        native: (mj_step1, mj_fwdVelocity, mj_step2, mjModel*, mjData*) addresses.
        schedule: (steps, K, 3) follower forces of each step (N, body frames; written to the follower forces of
            ``forces`` before the step), or (0, K, 3) to keep the current ones.
        watch: (qpos, qvel, warning counters) of the data, checked after every step, and an (nv,) buffer.
        forces: the arguments of ``knee_forces`` (base tuple, commit tables).

    Returns:
        (steps done, stop code ``STOP_*``, samples looked up in the last evaluation).
    """
    step1, fwd_velocity, step2, model, mjdata = native
    qpos, qvel, warnings, passive = watch
    looked_up = 0
    for i in range(steps):
        if schedule.shape[0] > 0:
            forces[0][10][2][:, :] = schedule[i]
        call_c(step1, model, mjdata)
        looked_up = knee_forces(*forces)
        finish_step(fwd_velocity, step2, model, mjdata, forces[0][0][10], passive)
        if not healthy(qpos, qvel, warnings):
            return i + 1, STOP_UNHEALTHY, looked_up
    return steps, STOP_DONE, looked_up


@njit(cache=True)
def advance_knee_with_menisci(
    native: tuple[int, int, int, int, int],
    steps: int,
    schedule: np.ndarray,
    watch: tuple[Any, ...],
    forces: tuple[Any, ...],
) -> tuple[int, int, int, int, int, float]:
    """Take ``steps`` steps of a knee with quasi-static menisci; as :func:`advance_knee` with ``forces`` the
    arguments of :func:`~sim.model._forcefield_kernels.knee_forces_with_menisci`.

    Returns:
        (steps done, stop code ``STOP_*``, samples looked up, menisci status, iterations, max residual N) of the
        last evaluation. With ``STOP_MENISCI`` the returned step is half taken (see there).
    """
    step1, fwd_velocity, step2, model, mjdata = native
    qpos, qvel, warnings, passive = watch
    looked_up, status, iterations, worst = 0, 0, 0, 0.0
    for i in range(steps):
        if schedule.shape[0] > 0:
            forces[0][10][2][:, :] = schedule[i]
        call_c(step1, model, mjdata)
        looked_up, status, iterations, worst = knee_forces_with_menisci(*forces)
        if status != 0:
            return i, STOP_MENISCI, looked_up, status, iterations, worst
        finish_step(fwd_velocity, step2, model, mjdata, forces[0][0][10], passive)
        if not healthy(qpos, qvel, warnings):
            return i + 1, STOP_UNHEALTHY, looked_up, status, iterations, worst
    return steps, STOP_DONE, looked_up, status, iterations, worst


refresh_if_sources_changed(
    kernels=[healthy, finish_step, advance_knee, advance_knee_with_menisci],
    sources=[Path(__file__), *_forcefield_kernels.KERNEL_SOURCES],
    name="stepping_kernels",
)
