"""Steps/s and real-time factor of the knee with menisci in the compression scenario, against the thesis.

Thesis §3.5: ADAMS needed 30 s of compute per simulated second for the tibio-menisco-femoral model (0.01 s step).
Target here: ≥ 4× real time (≤ 0.25 s wall per simulated second, ≥ 120× the thesis).
Prints ratios measured in this one run; never used as a test gate (the machine is noisy).

    .venv/bin/python benchmarks/knee_step.py [--spec SPEC.json] [--repeats N] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from schemas import CompressionSpec, KneeModelSpec
from sim.model.assembly import assemble_knee
from sim.model.forcefield import KneeForceField
from sim.model.geometry_source import load_geometry
from sim.model.knee import TIBIA_DOFS
from sim.scenarios.compression import run
from sim.scenarios.step_refinement import step_refinement
from sim.simulate import SolverStats
from sim.threads import single_blas_thread

THESIS_COMPUTE_S_PER_SIM_S = 30.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--spec", help="KneeModelSpec JSON (default: parametric knee)")
    parser.add_argument("--profile", action="store_true", help="print where the time goes")
    parser.add_argument("--repeats", type=int, default=5, help="scenario runs to time each way (default 5)")
    args = parser.parse_args()
    spec = KneeModelSpec.model_validate_json(Path(args.spec).read_text()) if args.spec else KneeModelSpec()

    # The host's speed varies by tens of % from minute to minute: show each run, and interleave the two ways of
    # stepping (the compiled loop, the default; the passive callback from Python) so that their ratio is measured
    # under the same conditions.
    ways = {"compiled loop": "1", "Python callback": "0"}
    runs: dict[str, list[tuple[SolverStats, float]]] = {way: [] for way in ways}
    for _ in range(args.repeats):
        for way, switch in ways.items():
            os.environ["KNEESIM_NATIVE_STEPPING"] = switch
            t0 = time.perf_counter()
            result = run(spec, CompressionSpec(menisci="on"))
            runs[way].append((result.variants[0].stats, time.perf_counter() - t0))
    os.environ.pop("KNEESIM_NATIVE_STEPPING")
    solver = runs["compiled loop"][0][0]
    print(f"model: {spec.name}; elements {spec.meniscus.medial.n_elements}+{spec.meniscus.lateral.n_elements}")
    print(f"dt {solver.timestep_s * 1e3:.2f} ms, integrator {solver.integrator}, steps {solver.steps}")
    medians = {}
    for way, way_runs in runs.items():
        factors = []
        print(f"stepping by the {way}:")
        for n, (stats, whole) in enumerate(way_runs, start=1):
            wall_per_sim = stats.wall_time_s / stats.simulated_time_s
            factors.append(1 / wall_per_sim)
            print(
                f"  run {n}: {stats.steps / stats.wall_time_s:,.0f} steps/s, {wall_per_sim:.3f} s wall per simulated "
                f"s, real-time factor {1 / wall_per_sim:.2f}× (target ≥ 4×), vs thesis (ADAMS, 30 s/s) "
                f"{THESIS_COMPUTE_S_PER_SIM_S / wall_per_sim:.0f}× faster (target ≥ 120×); whole scenario incl. "
                f"geometry + model build {whole:.2f} s"
            )
        medians[way] = float(np.median(factors))
        print(
            f"  real-time factor: median {medians[way]:.2f}×, best {max(factors):.2f}×, worst {min(factors):.2f}× "
            f"of {len(factors)} runs; median vs thesis {THESIS_COMPUTE_S_PER_SIM_S * medians[way]:.0f}×"
        )
    ratio = medians["compiled loop"] / medians["Python callback"]
    print(f"compiled loop / Python callback (medians, this run): {ratio:.2f}×")

    # One step under load (600 N on the tibia), in this thread's CPU time (less sensitive to the other core's load
    # than wall time; medians of single steps): the whole step and the force callback, fused (one compiled call, the
    # default); then the same kernels called one by one from Python (fused=False), timed part by part.
    geometry = load_geometry(spec=spec)
    knee = assemble_knee(
        spec=spec, menisci=True, geometry=geometry, tibia_dofs=[d for d in TIBIA_DOFS if d != "flexion"], gravity=False
    )
    m = knee.knee.model
    d = mujoco.MjData(m)
    forces = knee.forces
    forces.external_xfrc[knee.knee.tibia_body, 2] = 600.0
    n = 500
    with forces.installed(), single_blas_thread():
        mujoco.mj_forward(m, d)
        for _ in range(300):  # settle under the load
            mujoco.mj_step(m, d)
        step = _median_time(lambda: mujoco.mj_step(m, d), n)
        cb = _median_time(lambda: forces(m, d), n)  # the callback alone, at the same state
        forces.fused = False
        parts = _time_parts(forces)
        step_unfused = _median_time(lambda: mujoco.mj_step(m, d), n)
        for key in parts:
            parts[key] = 0.0
        for _ in range(n):
            mujoco.mj_step(m, d)
        forces.fused = True
        # The compiled loop (no Python per step), 10 steps a call as the compression scenario records.
        loop_step = _median_time(lambda: forces.advance(data=d, steps=10), n // 10) / 10
    split = {key: round(value / n * 1e6, 1) for key, value in parts.items()}
    print(
        json.dumps(
            {
                "nv": m.nv,
                "ntendon": m.ntendon,
                "contact_patches": len(knee.knee.patches),
                "contact_samples": knee.contact.sample_count,
                "step_cpu_us_compiled_loop": round(loop_step * 1e6, 1),
                "step_cpu_us": round(step * 1e6, 1),
                "forces_callback_us": round(cb * 1e6, 1),
                "mujoco_and_call_us": round((step - cb) * 1e6, 1),
                "step_cpu_us_kernel_by_kernel": round(step_unfused * 1e6, 1),
                "kernel_by_kernel_split_us": split,
            }
        )
    )
    print(
        f"one step (CPU time of this thread): compiled loop {loop_step * 1e6:.0f} µs -> {1e-3 / loop_step:.2f}× real "
        f"time at dt 1 ms; mj_step with the fused callback {step * 1e6:.0f} µs -> {1e-3 / step:.2f}×"
    )
    # Issue 10 item 9: does the step set the answer? The compression at dt and at dt / 4 (figures at peak load),
    # and at dt with the meniscus balance limit / 5: what the solver's own tolerance resolves.
    check = step_refinement(model=spec, scenario=CompressionSpec(), refine=4, tighten=5.0)
    print(
        f"time step check: {check['timestep_ms']:g} ms against {check['fine_timestep_ms']:g} ms (target ≤ 2 %); "
        f"'tolerance' = the same {check['timestep_ms']:g} ms run with the meniscus balance limit "
        f"{check['tight_meniscus_balance_N']:g} N"
    )
    print(f"  {'figure':34s} {'dt':>10s} {'dt / 4':>10s}     step diff  tolerance diff")
    for name, row in check["figures"].items():
        flag = (
            ""
            if row["difference_percent"] <= 2.0
            else ("  (step ≤ tolerance)" if row["step_within_tolerance"] else "  STEP-LIMITED")
        )
        print(
            f"  {name:34s} {row['coarse']:10.4f} {row['fine']:10.4f} {row['unit']:3s} "
            f"{row['difference_percent']:6.2f} %  {row['tolerance_difference_percent']:6.2f} %{flag}"
        )
    print(f"  largest step difference {check['max_difference_percent']:.2f} %")
    if args.profile:
        prof = cProfile.Profile(time.thread_time)
        with forces.installed():
            prof.enable()
            for _ in range(300):
                mujoco.mj_step(m, d)
            prof.disable()
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(15)
        print(s.getvalue())
    assert np.isfinite(d.qpos).all()


def _median_time(call: Callable[[], object], n: int) -> float:
    """Median thread-CPU seconds of ``n`` calls."""
    times = np.empty(n)
    for i in range(n):
        t = time.thread_time()
        call()
        times[i] = time.thread_time() - t
    return float(np.median(times))


def _time_parts(forces: KneeForceField) -> dict[str, float]:
    """Wrap the force field's parts with thread-CPU timers (seconds, accumulated); returns the totals dict."""
    totals: dict[str, float] = {}

    def wrap(owner: object, name: str, key: str) -> None:
        inner = getattr(owner, name)
        totals[key] = 0.0

        def timed(*args: object, **kwargs: object) -> object:
            start = time.thread_time()
            try:
                return inner(*args, **kwargs)
            finally:
                totals[key] += time.thread_time() - start

        setattr(owner, name, timed)

    assert forces.ligaments is not None and forces.contact is not None and forces.menisci is not None
    wrap(forces.ligaments, "apply_with_slopes", "ligaments")
    wrap(forces.contact, "apply", "cartilage_contact_tf_pf")
    wrap(forces.menisci, "_evaluate", "menisci_evaluate")
    wrap(forces.menisci, "_step", "menisci_newton_step")
    wrap(forces.menisci, "solve", "menisci_solve_total")
    wrap(forces.stabilizer, "cancel_and_commit", "stabiliser_commit")
    return totals


if __name__ == "__main__":
    main()
