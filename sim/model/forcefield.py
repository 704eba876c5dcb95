"""The knee's Python-side forces, evaluated inside MuJoCo's passive callback each step.

Ligament and patellar-tendon bundles (eq 2-4/2-5), compliant contact (eq 2-2/2-3) and external loads are
written in the same step they are computed for (``mjcb_passive`` runs after kinematics, before the integrator:
ARCHITECTURE §2). Their stiffness goes to MuJoCo as an implicit stabiliser (sim/model/stabilizer.py).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim.contact.patches import ContactModel, ContactResult
from sim.forces.ligament import LigamentBinder
from sim.model._forcefield_kernels import commit, knee_forces, knee_forces_with_menisci
from sim.model._stepping_kernels import (
    STOP_MENISCI,
    STOP_UNHEALTHY,
    advance_knee,
    advance_knee_with_menisci,
    finish_step,
    healthy,
)
from sim.model.knee import KneeModel
from sim.model.meniscus_qs import MeniscusState, QuasiStaticMenisci
from sim.model.stabilizer import ImplicitStabilizer, point_jacobian_rows
from sim.mujoco_native import native_stepping
from sim.vectors import cross

FloatArray = NDArray[np.float64]


@dataclass
class ForceSnapshot:
    """Forces of the last evaluation (SI)."""

    ligament_tension_N: FloatArray
    contact: ContactResult | None
    menisci: MeniscusState | None = None


PATELLA_HINGE_LEVER_FACTOR = 2.0
"""The patella's stabiliser hinge lever over its RMS attachment-site radius (ImplicitStabilizer.share_weight).
*Measured* on the Smith 2019 knee, 10 s 0 → 90 → 0° without menisci: 1× lets the patella chatter on the trochlea
on the way back from 90° (PF force jumping 55 ↔ 244 N between 20 ms samples, mean jump 4.1 N, PF penetration
1.03 mm); 2× calms it (mean jump 1.4 N, PF ≤ 141 N, 0.71 mm) and lags ≤ 3° (patellar flexion at 60°: 39.1° rising,
42.4° falling); 5× lags 8°; the common weight (∞) held the patella at 6° at 60°."""


def _site_lever_m(model: mujoco.MjModel, body: int) -> float:
    """RMS distance (m) of the sites on ``body`` (its ligament and tendon attachments) from its frame origin."""
    pos = np.asarray(model.site_pos)[np.asarray(model.site_bodyid) == body]
    if len(pos) == 0:
        raise ValueError(f"body {body} carries no sites to take a lever from")
    return float(np.sqrt(np.mean(np.einsum("ij,ij->i", pos, pos))))


def _chain_joints(model: mujoco.MjModel, body: int) -> list[int]:
    """Joints of ``body`` and all its ancestors (up to the world)."""
    out: list[int] = []
    while body > 0:
        start, n = model.body_jntadr[body], model.body_jntnum[body]
        out.extend(range(start, start + n))
        body = model.body_parentid[body]
    return out


class KneeForceField:
    """Evaluates all Python-side forces for one knee model; install with :meth:`installed`."""

    def __init__(
        self,
        *,
        knee: KneeModel,
        contact: ContactModel | None,
        menisci: QuasiStaticMenisci | None = None,
        compiled: bool = True,
        fused: bool = True,
    ) -> None:
        """``compiled``: stabiliser terms by the compiled kernels (False: the NumPy reference path). ``fused`` (with
        ``compiled`` and compiled contact/menisci): the whole callback in three compiled calls
        (``sim.model._forcefield_kernels``; False: the same kernels called one by one from Python)."""
        m = knee.model
        self.compiled = compiled
        self.menisci = menisci
        self.knee = knee
        self.model = m
        self.contact = contact
        self.external_xfrc = np.zeros((m.nbody, 6))
        """External wrenches [force, torque about the body COM] in world, N and N·m; scenarios write here."""
        self.follower_body = np.zeros(0, dtype=np.int64)
        """(K,) bodies carrying follower loads (:meth:`add_follower_load`)."""
        self.follower_point_local_m = np.zeros((0, 3))
        """(K, 3) their points of application in the body frames, m."""
        self.follower_force_local_N = np.zeros((0, 3))
        """(K, 3) their forces in the body frames, N (scenarios set these each step)."""
        self.ligaments = (
            LigamentBinder(
                m,
                tendon_ids=knee.ligament_tendons.tolist(),
                stiffness_N=knee.ligament_stiffness_N,
                zero_load_length_m=knee.ligament_zero_load_m,
                eps1=float(knee.ligament_eps1[0]),
                damping_Ns_per_m=knee.ligament_damping_Ns_per_m,
            )
            if len(knee.ligament_tendons)
            else None
        )
        if len(set(knee.ligament_eps1.tolist())) > 1:
            raise ValueError("all ligament bundles must share one eps1 in this version")
        one_dof = (int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE))
        stab_joints = [j for j in range(m.njnt) if int(m.jnt_type[j]) in one_dof]
        self.stabilizer = ImplicitStabilizer(
            model=m, joint_ids=np.array(stab_joints, dtype=np.int64), enabled=knee.spec.numerics.implicit_contact
        )
        # One stabiliser weight per bone (ImplicitStabilizer.share_weight): with 1/√M per DoF the tibia's hinges
        # carried ~500× their contact stiffness as implicit damping and the compartment split moved 4 % between
        # dt 1 and 0.25 ms (with one weight: 0.06 %); the patella's hinges ~4000× (it barely turned in flexion).
        # The patella's hinges: weight × a lever (share_weight), else their implicit damping h·K_bound holds its
        # flexion back. The lever: PATELLA_HINGE_LEVER_FACTOR × the RMS distance of its attachment sites from its
        # origin (17 mm parametric, 19 mm Smith).
        if knee.tibia_joints:
            self.stabilizer.share_weight(dofs=m.jnt_dofadr[list(knee.tibia_joints.values())])
        if knee.patella_joints:
            self.stabilizer.share_weight(
                dofs=m.jnt_dofadr[list(knee.patella_joints.values())],
                hinge_lever_m=PATELLA_HINGE_LEVER_FACTOR * _site_lever_m(m, knee.patella_body),
            )
        # Ligament Jacobian structure (static sparsity).
        ids = knee.ligament_tendons
        self._lig_rowadr = m.ten_J_rowadr[ids].astype(np.int64)
        self._lig_rownnz = m.ten_J_rownnz[ids].astype(np.int64)
        width = int(self._lig_rownnz.max()) if len(ids) else 0
        self._lig_entries = np.full((len(ids), width), -1, dtype=np.int64)
        for i, (a, c) in enumerate(zip(self._lig_rowadr, self._lig_rownnz, strict=True)):
            self._lig_entries[i, :c] = np.arange(a, a + c)
        self._lig_dofs = np.where(self._lig_entries >= 0, m.ten_J_colind[np.maximum(self._lig_entries, 0)], -1)
        # Contact patches: joints each patch acts through (+ on body a's chain, − on body b's, shared ones cancel).
        if contact is not None:
            rows_j, rows_s = [], []
            for a, b in ((p.body_a, p.body_b) for p in contact.patches):
                ja, jb = _chain_joints(m, int(a)), _chain_joints(m, int(b))
                shared = set(ja) & set(jb)
                js = [j for j in ja if j not in shared] + [j for j in jb if j not in shared]
                ss = [1.0] * len([j for j in ja if j not in shared]) + [-1.0] * len([j for j in jb if j not in shared])
                rows_j.append(js)
                rows_s.append(ss)
            width = max((len(r) for r in rows_j), default=0)
            self._patch_joints = np.full((len(rows_j), width), -1, dtype=np.int64)
            self._patch_signs = np.zeros((len(rows_j), width))
            for i, (js, ss) in enumerate(zip(rows_j, rows_s, strict=True)):
                self._patch_joints[i, : len(js)] = js
                self._patch_signs[i, : len(ss)] = ss
            self._patch_dofs = np.where(self._patch_joints >= 0, m.jnt_dofadr[np.maximum(self._patch_joints, 0)], -1)
            self._patch_B = np.array([p.law.damping_Ns_per_m for p in contact.patches])
            self._patch_dmax = np.array([p.law.d_max_m for p in contact.patches])
        if menisci is not None:
            tj = _chain_joints(m, knee.tibia_body)
            fj = _chain_joints(m, knee.femur_body)
            shared = set(tj) & set(fj)
            js = [j for j in tj if j not in shared] + [j for j in fj if j not in shared]
            signs = [1.0] * len([j for j in tj if j not in shared]) + [-1.0] * len([j for j in fj if j not in shared])
            n = menisci.n_elements
            self._qs_joints = np.tile(np.array(js, dtype=np.int64), (n, 1))
            self._qs_signs = np.tile(np.array(signs), (n, 1))
            self._qs_dofs = m.jnt_dofadr[self._qs_joints].astype(np.int64)
            self._qs_zero_damping = np.zeros(n)
            self._qs_stabiliser_fraction = np.array([float(knee.spec.numerics.meniscus_stabiliser_fraction)])
        self._last = ForceSnapshot(ligament_tension_N=np.zeros(len(ids)), contact=None)
        self._pending: tuple[NDArray[np.float64], MeniscusState | None, bool] | None = None
        self.evaluations = 0
        self._fusable = bool(
            compiled
            and self.ligaments is not None
            and contact is not None
            and contact.fusable
            and (menisci is None or menisci.compiled)
        )
        if self._fusable:
            self._setup_fused()
        self._fused = False
        self.fused = fused and self._fusable

    @property
    def fused(self) -> bool:
        """Whether the callback runs as one compiled call (else the same kernels one by one from Python)."""
        return self._fused

    @fused.setter
    def fused(self, value: bool) -> None:
        if value and not self._fusable:
            raise ValueError(
                "this force field cannot run fused: it needs the compiled path, ligaments, a lumped compiled contact "
                "model and compiled (quasi-static) menisci"
            )
        self._fused = bool(value)

    def add_follower_load(self, *, body: int, point_local_m: FloatArray) -> int:
        """A load fixed in ``body``'s frame at a body-fixed point (it turns with the body); returns its index k.
        Set its force (N, body frame) in ``follower_force_local_N[k]``; it is applied each step in world, with its
        moment about the body's COM, on top of ``external_xfrc``. Adding a load replaces the arrays: hold views into
        them only after the last one is added."""
        self.follower_body = np.append(self.follower_body, np.int64(body))
        point = np.asarray(point_local_m, dtype=np.float64).reshape(1, 3)
        self.follower_point_local_m = np.ascontiguousarray(np.vstack([self.follower_point_local_m, point]))
        self.follower_force_local_N = np.ascontiguousarray(np.vstack([self.follower_force_local_N, np.zeros((1, 3))]))
        return len(self.follower_body) - 1

    def _apply_followers(self, d: mujoco.MjData) -> None:
        """Add the follower loads to ``xfrc_applied`` (the NumPy path; the fused kernel does the same)."""
        for b, point, force in zip(
            self.follower_body, self.follower_point_local_m, self.follower_force_local_N, strict=True
        ):
            rot = d.xmat[b].reshape(3, 3)
            world = rot @ force
            d.xfrc_applied[b, :3] += world
            d.xfrc_applied[b, 3:] += cross(rot @ point + d.xpos[b] - d.xipos[b], world)

    @property
    def last(self) -> ForceSnapshot:
        """Forces of the last evaluation (built on first access after a fused evaluation; own copies)."""
        if self._pending is not None:
            tension, qs_state, tracked = self._pending
            self._pending = None
            if tracked:
                assert self.menisci is not None
                qs_state = self.menisci.tracked_state(
                    u=self._qs_u_reported,
                    femur=self._qs_femur_out,
                    tibia=self._qs_tibia_out,
                    tension=self._qs_spring_out[0],
                    femur_wrench=self._qs_femur_wrench,
                    residual_N=self._qs_residual,
                    iterations=self._qs_iterations,
                )
            assert self.contact is not None
            self._last = ForceSnapshot(
                ligament_tension_N=tension.copy(),
                contact=self.contact.result_from_table(self._contact_out),
                menisci=qs_state,
            )
        return self._last

    @last.setter
    def last(self, snapshot: ForceSnapshot) -> None:
        self._pending = None
        self._last = snapshot

    def _setup_fused(self) -> None:
        """Static tables and output buffers of the fused callback."""
        m = self.model
        assert self.ligaments is not None and self.contact is not None
        lig = self.ligaments
        self._lig_tables = (
            lig.tendon_ids,
            lig.stiffness_N,
            lig.zero_load_length_m,
            float(lig.eps1),
            lig.damping_Ns_per_m,
            lig._entries.astype(np.int64),
            lig._rows.astype(np.int64),
            lig._dofs,
            self._lig_entries,
            self._lig_dofs,
        )
        self._tension_out = np.zeros(len(lig.tendon_ids))
        npatch = len(self.contact.patches)
        self._contact_out = np.zeros((npatch, 14))
        self._contact_wrench = np.zeros((m.nbody, 6))
        self._patch_terms = (self._patch_joints, self._patch_signs, self._patch_dofs)
        stab = self.stabilizer
        self._model_arrays = (m.jnt_stiffness, m.dof_damping, m.qpos_spring)
        self._commit_ids = (
            stab.joint_ids,
            stab._dof,
            m.jnt_qposadr[stab.joint_ids].astype(np.int64),
        )
        self._contact_tables = self.contact.kernel_tables()  # its arrays are updated in place, never replaced
        self._views_of: mujoco.MjData | None = None
        self._views: tuple[NDArray[np.float64], ...] = ()
        self._commit_tables: tuple[Any, ...] = ()
        if self.menisci is not None:
            qs = self.menisci
            n = qs.n_elements
            ms = len(qs.springs.element)
            self._bodies = np.array([self.knee.tibia_body, self.knee.femur_body], dtype=np.int64)
            self._qs_terms = (
                self._qs_joints,
                self._qs_signs,
                self._qs_dofs,
                self._qs_zero_damping,
                self._qs_stabiliser_fraction,
            )
            self._qs_u_reported = np.zeros((n, 6))
            # (force, dF/dδ, point, normal, depth) per element; (tension, gb, ga, length) per spring
            self._qs_femur_out = (np.zeros(n), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))
            self._qs_tibia_out = (np.zeros(n), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))
            self._qs_spring_out = (np.zeros(ms), np.zeros((ms, 6)), np.zeros((ms, 6)), np.zeros(ms))
            self._qs_scratch = (
                np.zeros((n, 3, 3)),
                np.zeros((n, 6)),
                np.zeros((n, 6, 6)),
                np.zeros(6 * n),
                np.zeros((n, 6)),
                np.zeros((n, 3)),
                np.zeros((n, 3)),
                np.eye(4),
            )
            self._qs_femur_wrench = np.zeros(6)
            self._qs_residual = 0.0
            self._qs_iterations = 1

    def _data_views(self, d: mujoco.MjData) -> tuple[NDArray[np.float64], ...]:
        """The MuJoCo arrays the fused kernels read and write (views, cached per ``MjData``)."""
        if d is not self._views_of:
            self._commit_tables = (d.qpos, d.qvel, *self._model_arrays, *self._commit_ids)
            self._views = (
                d.xpos,
                d.xmat,
                d.xipos,
                d.xaxis,
                d.xanchor,
                d.cvel,
                d.subtree_com,
                d.ten_J,
                d.ten_length,
                d.ten_velocity,
                d.qfrc_passive,
                d.xfrc_applied,
            )
            self._views_of = d
        return self._views

    def _stabiliser_tables(self) -> tuple[Any, ...]:
        """(enabled, weight, k_diag, c_diag, is_hinge) of the stabiliser, as the fused kernels take them."""
        stab = self.stabilizer
        return (stab.enabled, stab._weight, stab._k_diag, stab._c_diag, stab._is_hinge)

    def _fused_arguments(self, d: mujoco.MjData) -> tuple[Any, ...]:
        """The arguments of ``knee_forces`` (no menisci: base, commit tables) or ``knee_forces_with_menisci`` (and
        the menisci's) for data ``d``."""
        assert self.contact is not None
        base = (
            self._data_views(d),
            self.external_xfrc,
            self._lig_tables,
            self._stabiliser_tables(),
            self._contact_tables,
            self.contact.culls,
            self._patch_terms,
            self._tension_out,
            self._contact_out,
            self._contact_wrench,
            (self.follower_body, self.follower_point_local_m, self.follower_force_local_N),
        )
        if self.menisci is None:
            return base, self._commit_tables
        qs = self.menisci
        menisci = (
            self._bodies,
            qs.tracking_tables(),
            self._qs_terms,
            qs.u,
            self._qs_u_reported,
            self._qs_femur_out,
            self._qs_tibia_out,
            self._qs_spring_out,
            self._qs_scratch,
            self._qs_femur_wrench,
        )
        return base, self._commit_tables, menisci

    def _book_fused(
        self,
        m: mujoco.MjModel,
        d: mujoco.MjData,
        *,
        looked_up: int,
        status: int = 0,
        iterations: int = 1,
        residual: float = 0.0,
        evaluations: int = 1,
    ) -> None:
        """Book the last of ``evaluations`` fused evaluations; with a failed compiled meniscus solve (status ≠ 0)
        finish its step's forces in Python (the solve raises the solver's error or recovers; then the commit)."""
        assert self.contact is not None
        qs_state: MeniscusState | None = None
        tracked = False
        if self.menisci is not None:
            self.menisci.after_tracking()
            if status == 0:
                tracked = True
                self._qs_residual = float(residual)
                self._qs_iterations = int(iterations)
            else:
                qs_state = self._apply_menisci(m, d)
                commit(d.qfrc_passive, self._commit_tables, self._stabiliser_tables())
        self.contact.record_external_evaluation(wrench=self._contact_wrench, looked_up=int(looked_up))
        self._pending = (self._tension_out, qs_state, tracked)
        self.evaluations += evaluations

    def _call_fused(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The callback in one compiled call; an out-of-balance meniscus step falls back to the full iteration."""
        args = self._fused_arguments(d)
        if self.menisci is None:
            self._book_fused(m, d, looked_up=knee_forces(*args))
            return
        looked_up, status, iterations, residual = knee_forces_with_menisci(*args)
        self._book_fused(m, d, looked_up=looked_up, status=status, iterations=iterations, residual=residual)

    def advance(self, *, data: mujoco.MjData, steps: int, follower_forces: FloatArray | None = None) -> None:
        """Take ``steps`` MuJoCo steps of ``data`` with these forces.

        Args:
            data: the state, advanced in place (of this field's model).
            steps: how many steps.
            follower_forces: (steps, K, 3) forces of the K follower loads in each step, N, body frames
                (:meth:`add_follower_load`); None keeps ``follower_force_local_N`` as it is.

        When fused, the steps run in one compiled loop (``mj_step1`` → forces → ``mj_fwdVelocity`` → ``mj_step2``,
        no Python per step: ``sim.model._stepping_kernels`` says why the velocity stage runs twice), which leaves
        the loop early on a MuJoCo warning or a non-finite state (the caller's checks then diagnose it); otherwise
        ``mj_step`` with the callback installed. Both give the same trajectory (tested). Any installed passive
        callback is restored afterwards. ``steps=0`` takes no step but loads the compiled loop (from numba's disk
        cache, ~0.1 s), so that a timed run that follows does not pay for it.
        """
        k = len(self.follower_body)
        if follower_forces is None:
            schedule = np.zeros((0, k, 3))
        else:
            schedule = np.ascontiguousarray(follower_forces, dtype=np.float64)
            if schedule.shape != (steps, k, 3):
                raise ValueError(f"follower_forces must have shape {(steps, k, 3)}, not {schedule.shape}")
        native = native_stepping() if self.fused else None
        m = self.model
        # The C pointers of the model and data (the bindings' ``_address``; without it, step from Python).
        model_pointer, data_pointer = getattr(m, "_address", None), getattr(data, "_address", None)
        if native is None or model_pointer is None or data_pointer is None:
            with self.installed():
                for i in range(steps):
                    if schedule.shape[0]:
                        self.follower_force_local_N[:] = schedule[i]
                    mujoco.mj_step(self.model, data)
            return
        addresses = (native.step1, native.fwd_velocity, native.step2, int(model_pointer), int(data_pointer))
        watch = (data.qpos, data.qvel, data.warning.number, np.zeros(m.nv))
        previous = mujoco.get_mjcb_passive()
        mujoco.set_mjcb_passive(None)
        try:
            done = 0
            while True:  # at least one call: ``steps=0`` loads the compiled loop (e.g. before a timed run)
                args = self._fused_arguments(data)
                if self.menisci is None:
                    n, stop, looked_up = advance_knee(addresses, steps - done, schedule[done:], watch, args)
                    status, iterations, residual = 0, 1, 0.0
                else:
                    n, stop, looked_up, status, iterations, residual = advance_knee_with_menisci(
                        addresses, steps - done, schedule[done:], watch, args
                    )
                done += n
                half_taken = stop == STOP_MENISCI
                if n or half_taken:
                    self._book_fused(
                        m,
                        data,
                        looked_up=looked_up,
                        status=status,
                        iterations=iterations,
                        residual=residual,
                        evaluations=n + int(half_taken),
                    )
                if half_taken:  # the Python solve finished the forces of step ``done``: its second half
                    finish_step(*addresses[1:], data.qfrc_passive, watch[3])
                    done += 1
                    if not healthy(data.qpos, data.qvel, data.warning.number):
                        return
                elif stop == STOP_UNHEALTHY:
                    return
                if done >= steps:
                    return
        finally:
            mujoco.set_mjcb_passive(previous)

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The passive callback body."""
        if self.fused:
            self._call_fused(m, d)
            return
        stab = self.stabilizer
        stab.begin()
        tension = np.zeros(0)
        if self.ligaments is not None:
            tension, kl, cl = self.ligaments.apply_with_slopes(d)
            g = np.where(self._lig_entries >= 0, d.ten_J[np.maximum(self._lig_entries, 0)], 0.0)
            if self.compiled:
                stab.add_rank1_compiled(dofs=self._lig_dofs, g=g, stiffness=kl, damping=cl)
            else:
                stab.add_rank1(dofs=self._lig_dofs, g=g, stiffness=kl, damping=cl)
        d.xfrc_applied[:] = self.external_xfrc
        self._apply_followers(d)
        state = None
        if self.contact is not None:
            self.contact.forget_applied()  # xfrc_applied was just reset to the external loads
            state = self.contact.apply(m, d)
            touching = state.in_contact
            if self.compiled:
                stab.add_point_terms(
                    data=d,
                    joint_ids=self._patch_joints,
                    signs=self._patch_signs,
                    dofs=self._patch_dofs,
                    points=state.point_m,
                    directions=state.normal,
                    stiffness=state.stiffness_N_per_m,
                    damping=state.damping_Ns_per_m,
                    mask=touching,
                )
            elif touching.any():
                g = point_jacobian_rows(
                    data=d,
                    model=m,
                    joint_ids=self._patch_joints[touching],
                    signs=self._patch_signs[touching],
                    points=state.point_m[touching],
                    directions=state.normal[touching],
                )
                x = np.clip(state.penetration_m[touching] / self._patch_dmax[touching], 0.0, 1.0)
                damping = self._patch_B[touching] * x * x * (3.0 - 2.0 * x)  # STEP(δ, 0, 0, d_max, B), eq 2-2
                stab.add_rank1(
                    dofs=self._patch_dofs[touching], g=g, stiffness=state.stiffness_N_per_m[touching], damping=damping
                )
        qs_state = self._apply_menisci(m, d) if self.menisci is not None else None
        stab.cancel_and_commit(data=d)
        self.last = ForceSnapshot(ligament_tension_N=tension, contact=state, menisci=qs_state)
        self.evaluations += 1

    def _apply_menisci(self, m: mujoco.MjModel, d: mujoco.MjData) -> MeniscusState:
        """Solve the quasi-static menisci and pass the femur's load through them to the tibia."""
        assert self.menisci is not None
        k = self.knee
        tib, fem = k.tibia_body, k.femur_body
        R_t = d.xmat[tib].reshape(3, 3)
        R_f = d.xmat[fem].reshape(3, 3)
        t_in_f = np.eye(4)
        t_in_f[:3, :3] = R_f.T @ R_t
        t_in_f[:3, 3] = R_f.T @ (d.xpos[tib] - d.xpos[fem])
        state = self.menisci.solve(tibia_in_femur=t_in_f)
        # In equilibrium the elements hand the femur contact wrench on to the tibia (and its reaction to the femur).
        force = R_t @ state.femur_wrench_on_tibia_frame[:3]
        moment_origin = R_t @ state.femur_wrench_on_tibia_frame[3:]
        d.xfrc_applied[tib, :3] += force
        d.xfrc_applied[tib, 3:] += moment_origin + cross(d.xpos[tib] - d.xipos[tib], force)
        if fem > 0:
            d.xfrc_applied[fem, :3] -= force
            d.xfrc_applied[fem, 3:] -= moment_origin + cross(d.xpos[tib] - d.xipos[fem], force)
        # The femur contacts' stiffness in the bones' stabiliser only by numerics.meniscus_stabiliser_fraction (0):
        # as a term on the bones it treats each element as fixed on the tibia, which the quasi-static elements are
        # not (ARCHITECTURE §2.7).
        fraction = float(self._qs_stabiliser_fraction[0])
        if fraction == 0.0:  # the default: no terms, and none of their point transforms
            return state
        touching = state.femur_force_N > 0
        if self.compiled:
            self.stabilizer.add_point_terms(
                data=d,
                joint_ids=self._qs_joints,
                signs=self._qs_signs,
                dofs=self._qs_dofs,
                points=state.femur_points_tibia_m @ R_t.T + d.xpos[tib],
                directions=state.femur_normals_tibia @ R_t.T,
                stiffness=state.femur_stiffness_N_per_m * fraction,
                damping=self._qs_zero_damping,
                mask=touching,
            )
        elif touching.any():
            pts = state.femur_points_tibia_m[touching] @ R_t.T + d.xpos[tib]
            nrm = state.femur_normals_tibia[touching] @ R_t.T
            g = point_jacobian_rows(
                data=d,
                model=m,
                joint_ids=self._qs_joints[touching],
                signs=self._qs_signs[touching],
                points=pts,
                directions=nrm,
            )
            self.stabilizer.add_rank1(
                dofs=self._qs_dofs[touching],
                g=g,
                stiffness=state.femur_stiffness_N_per_m[touching] * fraction,
                damping=np.zeros(int(touching.sum())),
            )
        return state

    @contextmanager
    def installed(self) -> Iterator[KneeForceField]:
        """Install as MuJoCo's (process-global) passive callback for the duration of the block."""
        previous = mujoco.get_mjcb_passive()
        mujoco.set_mjcb_passive(self)
        try:
            yield self
        finally:
            mujoco.set_mjcb_passive(previous)
