"""The compiled stepping loop (KneeForceField.advance, sim.model._stepping_kernels) against mj_step with the
passive callback: the same trajectory bit for bit, early exit on a bad state, the chunked run_steps."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import pytest

from schemas import KneeModelSpec
from sim.errors import Cancelled, SimulationDiverged
from sim.geometry.parts import KneeGeometry
from sim.model.assembly import AssembledKnee
from sim.mujoco_native import native_stepping
from sim.simulate import SolverStats, check_state, run_steps
from tests.sim.model.knees import compression_knee

STEPS = 150
CHUNK = 10
KICK_AT = 120


def _knee(spec: KneeModelSpec, geometry: KneeGeometry, *, menisci: bool) -> AssembledKnee:
    knee = compression_knee(spec, geometry, menisci=menisci)
    knee.forces.add_follower_load(body=knee.knee.tibia_body, point_local_m=np.array([0.002, -0.001, -0.12]))
    return knee


def _schedule() -> np.ndarray:
    """(STEPS, 1, 3) follower force per step: 500 N axial ramped on over 0.1 s with a small shear, N."""
    ramp = np.minimum(1.0, np.arange(1, STEPS + 1) / 100)
    out = np.zeros((STEPS, 1, 3))
    out[:, 0, 0] = 20.0 * ramp
    out[:, 0, 2] = 500.0 * ramp
    return out


def _kick(knee: AssembledKnee) -> None:
    """Displace the meniscus elements by up to ~0.3 mm: out of balance, the iterating branch of the solve."""
    qs = knee.forces.menisci
    if qs is not None:
        kick = (
            np.random.default_rng(7).normal(scale=1e-4, size=(qs.n_elements, 6)) * np.r_[np.ones(3), np.full(3, 0.02)]
        )
        qs.u = qs.u + kick


def _snapshot(knee: AssembledKnee, d: mujoco.MjData) -> dict[str, Any]:
    snap = knee.forces.last
    assert snap.contact is not None
    out = {"qpos": d.qpos.copy(), "qvel": d.qvel.copy(), "tf": snap.contact.force_N.copy()}
    out["lig"] = snap.ligament_tension_N.copy()
    if snap.menisci is not None:
        out["femur"] = snap.menisci.femur_force_N.copy()
        out["iterations"] = snap.menisci.iterations
    return out


def _run(knee: AssembledKnee, *, loop: bool) -> list[dict[str, Any]]:
    """The schedule in chunks of CHUNK steps (by the compiled loop or by mj_step with the callback), the menisci
    kicked at KICK_AT; a snapshot after every chunk."""
    m, d = knee.knee.model, mujoco.MjData(knee.knee.model)
    forces, out = knee.forces, []
    with forces.installed():
        mujoco.mj_forward(m, d)
        for start in range(0, STEPS, CHUNK):
            first = start
            if start == KICK_AT:
                _kick(knee)
                if not loop and forces.menisci is not None:  # the kicked step, alone: it took the iterating branch
                    _steps(knee, d, start, start + 1, loop=False)
                    menisci = forces.last.menisci
                    assert menisci is not None and menisci.iterations > 1
                    first = start + 1
            _steps(knee, d, first, start + CHUNK, loop=loop)
            out.append(_snapshot(knee, d))
        assert mujoco.get_mjcb_passive() is forces  # the callback is back in place after each loop
    assert forces.evaluations == STEPS + 1  # the priming forward + one evaluation per step
    return out


def _steps(knee: AssembledKnee, d: mujoco.MjData, start: int, stop: int, *, loop: bool) -> None:
    """Steps start … stop − 1 of the schedule, by the compiled loop or by mj_step with the callback."""
    schedule = _schedule()
    if loop:
        knee.forces.advance(data=d, steps=stop - start, follower_forces=schedule[start:stop])
        return
    for step in range(start, stop):
        knee.forces.follower_force_local_N[:] = schedule[step]
        mujoco.mj_step(knee.knee.model, d)


needs_native = pytest.mark.skipif(native_stepping() is None, reason="MuJoCo's library not found among the loaded")


@needs_native
@pytest.mark.parametrize("menisci", [True, False], ids=["with_menisci", "without_menisci"])
def test_compiled_loop_is_the_callback_trajectory_bit_for_bit(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry, menisci: bool
) -> None:
    """mj_step1 → fused kernels → mj_fwdVelocity → mj_step2 in one compiled loop equals mj_step with the fused
    passive callback exactly (states, contact, ligament and element forces), through a follower-load ramp and a
    step that knocks the menisci out of balance (the Levenberg–Marquardt branch inside the loop)."""
    slow = _run(_knee(default_spec, parametric_geometry, menisci=menisci), loop=False)
    fast = _run(_knee(default_spec, parametric_geometry, menisci=menisci), loop=True)
    assert slow[-1]["tf"].max() > 50.0  # the cartilage carries the load
    if menisci:  # the kicked step iterated in the callback run (checked there): the loop must have too to match
        assert slow[-1]["femur"].max() > 0.0
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_compiled_loop_without_native_entry_points_steps_from_python(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry, monkeypatch: pytest.MonkeyPatch
) -> None:
    """KNEESIM_NATIVE_STEPPING=0: advance() steps with mj_step and the callback, and gives the same trajectory."""
    monkeypatch.setenv("KNEESIM_NATIVE_STEPPING", "0")
    assert native_stepping() is None
    slow = _run(_knee(default_spec, parametric_geometry, menisci=False), loop=False)
    fast = _run(_knee(default_spec, parametric_geometry, menisci=False), loop=True)
    np.testing.assert_array_equal(fast[-1]["qpos"], slow[-1]["qpos"])


@needs_native
def test_compiled_loop_stops_at_a_bad_state_and_the_check_names_it(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    """A non-finite velocity: MuJoCo warns in the first step; the loop leaves after that step (it does not run the
    other 49 on garbage) and the state check raises with a diagnosis."""
    knee = _knee(default_spec, parametric_geometry, menisci=True)
    m, d = knee.knee.model, mujoco.MjData(knee.knee.model)
    with knee.forces.installed():
        mujoco.mj_forward(m, d)
        d.qvel[2] = np.nan
        knee.forces.advance(data=d, steps=50)
    assert d.time == pytest.approx(m.opt.timestep)
    with pytest.raises(SimulationDiverged, match="MuJoCo warnings"):
        check_state(m, d)


def test_advance_rejects_a_schedule_of_the_wrong_shape(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    knee = _knee(default_spec, parametric_geometry, menisci=False)
    d = mujoco.MjData(knee.knee.model)
    with pytest.raises(ValueError, match=r"follower_forces must have shape \(5, 1, 3\)"):
        knee.forces.advance(data=d, steps=5, follower_forces=np.zeros((4, 1, 3)))


def test_run_steps_in_chunks_calls_after_step_at_chunk_ends_and_polls_cancel() -> None:
    """run_steps(advance=…, chunk=…): chunks cover the steps exactly once, after_step sees each chunk's last step,
    and a cancel request stops the run between chunks."""
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint type='slide'/><geom size='.1' mass='1'/></body></worldbody></mujoco>"
    )
    d = mujoco.MjData(m)
    taken: list[tuple[int, int]] = []
    seen: list[int] = []

    def advance(start: int, count: int) -> None:
        taken.append((start, count))
        for _ in range(count):
            mujoco.mj_step(m, d)

    stats = SolverStats(timestep_s=m.opt.timestep, integrator="euler")
    kwargs: dict[str, Any] = {"model": m, "data": d, "stats": stats, "progress": lambda f, s: None, "stage": "test"}
    run_steps(n_steps=95, advance=advance, chunk=10, after_step=seen.append, cancelled=lambda: False, **kwargs)
    assert taken == [(i, 10) for i in range(0, 90, 10)] + [(90, 5)]
    assert seen == [9, 19, 29, 39, 49, 59, 69, 79, 89, 94]
    assert stats.steps == 95 and d.time == pytest.approx(95 * m.opt.timestep)
    with pytest.raises(Cancelled):
        run_steps(n_steps=1000, advance=advance, chunk=10, cancelled=lambda: True, **kwargs)
    assert stats.steps == 95 + 10  # one chunk, then the poll saw the request


def _fail_menisci_after_50_steps(knee: AssembledKnee, *, loop: bool) -> tuple[str, float]:
    """50 loaded steps, then the link matrix the compiled factorisation reads is made negative definite: the
    compiled solve fails (status 2) at the next refactorisation and the Python solve takes over, which raises.
    Returns (the error's message, the time it was raised at)."""
    m, d = knee.knee.model, mujoco.MjData(knee.knee.model)
    forces = knee.forces
    assert forces.menisci is not None
    with forces.installed():
        mujoco.mj_forward(m, d)
        _steps(knee, d, 0, 50, loop=loop)
        forces.menisci._kl_banded *= -1.0
        with pytest.raises(np.linalg.LinAlgError) as caught:
            _steps(knee, d, 50, 100, loop=loop)
        assert mujoco.get_mjcb_passive() is forces  # restored after the error too
    return str(caught.value), float(d.time)


@needs_native
def test_a_failed_compiled_meniscus_solve_is_finished_in_python_as_in_the_callback(
    default_spec: KneeModelSpec, parametric_geometry: KneeGeometry
) -> None:
    """The loop's half-taken step (STOP_MENISCI) goes to the Python solve, which reports the same error at the same
    step as with the callback; the loop does not run on."""
    slow = _fail_menisci_after_50_steps(_knee(default_spec, parametric_geometry, menisci=True), loop=False)
    fast = _fail_menisci_after_50_steps(_knee(default_spec, parametric_geometry, menisci=True), loop=True)
    assert "not positive definite" in fast[0]
    assert fast == slow
