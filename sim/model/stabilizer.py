"""Implicit stabilisation of forces computed in Python (contact, nonlinear ligaments).

Why: MuJoCo's ``discrete`` integrator treats joint and tendon stiffness/damping implicitly (effective metric
M + hD + h²K), but forces written from Python are explicit. A meniscus element of ~30 mg pressed by the
meniscus law at 1 mm (dF/dδ ≈ 2×10⁵ N/m) is explicitly stable only for dt ≲ 2/√(k/m) ≈ 25 µs
(ARCHITECTURE §2 "Stability budget").

How: the exact force stays explicit (written to ``qfrc_passive`` / ``xfrc_applied``), and MuJoCo is handed a
*diagonal* joint stiffness and damping that bounds the Jacobian of those forces from above. MuJoCo's own spring
and damper forces from that diagonal are cancelled exactly in the same callback, so only the h²K and hD terms of
the effective metric remain: the equilibrium is unchanged, the step becomes a damped Newton-like update. The
values MuJoCo uses in step n are the ones set during step n−1 (measured: setting ``jnt_stiffness`` inside the
passive callback takes effect from the next step), which is why every update also primes the next step.

The bound: each force element contributes a rank-1 stiffness k·g gᵀ over the joints it acts on (g = ∂δ/∂q).
With positive weights s_i, g gᵀ ⪯ diag(s_i |g_i| Σ_j |g_j| / s_j) (scaled Gershgorin). Choosing s_i = 1/√M_ii
keeps the bound tight on heavy joints (the tibia sees almost exactly its own k g_i²) and puts the surplus on the
light meniscus elements, whose inertia is negligible anyway (their effective mass grows by h²·surplus).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim.model._stabilizer_kernels import add_point_terms, add_rank1_terms

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass
class ImplicitStabilizer:
    """Accumulates rank-1 stiffness/damping terms and hands their diagonal bound to MuJoCo.

    Only joints listed in ``joint_ids`` (slides and hinges, one DoF each) are touched; their model stiffness,
    damping and spring reference must otherwise be zero (real springs are tendons in kneesim).
    """

    model: mujoco.MjModel
    joint_ids: IntArray
    enabled: bool = True
    _dof: IntArray = field(init=False)
    _weight: FloatArray = field(init=False)
    _k_diag: FloatArray = field(init=False)
    _c_diag: FloatArray = field(init=False)
    _is_hinge: NDArray[np.bool_] = field(init=False)

    def __post_init__(self) -> None:
        self.joint_ids = np.asarray(self.joint_ids, dtype=np.int64)
        self._dof = self.model.jnt_dofadr[self.joint_ids].astype(np.int64)
        m_diag = np.asarray(self.model.dof_M0)[self._dof]
        if np.any(m_diag <= 0):
            raise ValueError("stabilised joints need positive inertia (dof_M0 > 0)")
        self._weight = np.zeros(self.model.nv)
        self._weight[self._dof] = 1.0 / np.sqrt(m_diag)
        self._k_diag = np.zeros(self.model.nv)
        self._c_diag = np.zeros(self.model.nv)
        self._is_hinge = np.asarray(self.model.jnt_type == int(mujoco.mjtJoint.mjJNT_HINGE))

    def share_weight(self, *, dofs: IntArray, hinge_lever_m: float | None = None) -> None:
        """Give ``dofs`` (of one rigid body) one common weight, that of their heaviest DoF; with ``hinge_lever_m``
        (m) its hinges get that weight × the lever instead.

        The default s_i = 1/√M_ii puts a light DoF's share of the bound on that DoF; for a bone's hinges that is
        wrong: the patella's hinges (4e-6 kg·m²) then carry ~4000× their true contact stiffness, against ~3× with one
        weight per body, and the patella barely turns (measured: 0.015° in 0.25 s under 0.05 N·m at rest, and no
        patellar flexion when the knee flexes). Stability is unaffected: any positive weights give an upper bound.

        Why the lever: a term's entries are m/m on slides and m/rad on hinges, |g_hinge| ≈ r |g_slide| for a
        force acting r from the hinges' anchor. The bound s_i |g_i| Σ_j |g_j| / s_j is tight (≈ the number of
        DoFs × g_i²) when s_i ∝ |g_i|, i.e. s_hinge = r · s_slide; one common weight instead bounds a hinge by
        ≈ |g_hinge| · Σ|g_slide| ≈ g_hinge² / r — for the patella (r ≈ 15 mm) ~100× its stiffness. That surplus is
        not only metric: with the cancellation of :meth:`cancel_and_commit` the implicit spring leaves a damping
        h·K_bound on every DoF (MuJoCo's step solves with −K(q + h v_next), the cancellation adds back K q only),
        ~20 N·m·s/rad on the patellar flexion hinge at dt 1 ms — the patella then crept towards its flexed
        equilibrium with a ~3 s time constant (measured, Smith knee: 5.5° after a 1 s ramp to 30° of knee flexion,
        still creeping at 3°/s; 27.7° at equilibrium with the lever).
        """
        dofs = np.asarray(dofs, dtype=np.int64)
        shared = self._weight[dofs].min()
        self._weight[dofs] = shared
        if hinge_lever_m is not None:
            if not hinge_lever_m > 0:
                raise ValueError(f"hinge_lever_m must be > 0, got {hinge_lever_m!r}")
            hinges = np.zeros(self.model.nv, dtype=bool)
            hinges[self._dof[self._is_hinge[self.joint_ids]]] = True
            self._weight[dofs[hinges[dofs]]] = shared * hinge_lever_m

    def begin(self) -> None:
        """Start collecting the terms of this step."""
        self._k_diag[:] = 0.0
        self._c_diag[:] = 0.0

    def add_rank1(self, *, dofs: IntArray, g: FloatArray, stiffness: FloatArray, damping: FloatArray) -> None:
        """Add Σ_p k_p g_p g_pᵀ (and c_p g_p g_pᵀ) in bounded diagonal form.

        dofs: (P, J) dof indices each term acts on (−1 = padding); g: (P, J) ∂δ/∂q entries (m/m or m/rad);
        stiffness: (P,) N/m; damping: (P,) N·s/m.
        """
        if not self.enabled or len(stiffness) == 0:
            return
        valid = dofs >= 0
        safe = np.where(valid, dofs, 0)
        w = np.where(valid, self._weight[safe], 0.0)
        absg = np.where(valid, np.abs(g), 0.0)
        # s_i |g_i| Σ_j |g_j| / s_j with s = w (= 1/√M): Σ_j |g_j|/w_j, skipping joints outside the set (w = 0).
        inv_w = np.divide(1.0, w, out=np.zeros_like(w), where=w > 0)
        row = (absg * inv_w).sum(axis=1)
        bound = w * absg * row[:, None]
        np.add.at(self._k_diag, safe[valid], (bound * stiffness[:, None])[valid])
        np.add.at(self._c_diag, safe[valid], (bound * damping[:, None])[valid])

    def add_rank1_compiled(
        self, *, dofs: IntArray, g: FloatArray, stiffness: FloatArray, damping: FloatArray
    ) -> None:
        """:meth:`add_rank1` by the compiled kernel (same arguments; ``sim.model._stabilizer_kernels``)."""
        if self.enabled and len(stiffness):
            add_rank1_terms(dofs, g, stiffness, damping, self._weight, self._k_diag, self._c_diag)

    def add_point_terms(
        self,
        *,
        data: mujoco.MjData,
        joint_ids: IntArray,
        signs: FloatArray,
        dofs: IntArray,
        points: FloatArray,
        directions: FloatArray,
        stiffness: FloatArray,
        damping: FloatArray,
        mask: NDArray[np.bool_],
    ) -> None:
        """``add_rank1(g=point_jacobian_rows(...))`` for the terms where ``mask`` (P,) holds, compiled.

        joint_ids, signs, dofs: (P, J); points (P, 3) world m; directions (P, 3) unit; stiffness N/m and
        damping N·s/m (P,). Rows outside the mask may hold NaN.
        """
        if self.enabled:
            add_point_terms(
                data.xaxis,
                data.xanchor,
                self._is_hinge,
                joint_ids,
                signs,
                dofs,
                points,
                directions,
                stiffness,
                damping,
                mask,
                self._weight,
                self._k_diag,
                self._c_diag,
            )

    def cancel_and_commit(self, *, data: mujoco.MjData) -> None:
        """Cancel MuJoCo's spring/damper forces of this step, then set the bound for the next step."""
        m = self.model
        dof = self._dof
        qadr = m.jnt_qposadr[self.joint_ids]
        # MuJoCo added −k(q − q_spring) − c·v with the values set last step: add them back.
        data.qfrc_passive[dof] += (
            m.jnt_stiffness[self.joint_ids] * (data.qpos[qadr] - m.qpos_spring[qadr])
            + m.dof_damping[dof] * data.qvel[dof]
        )
        if self.enabled:
            m.jnt_stiffness[self.joint_ids] = self._k_diag[dof]
            m.dof_damping[dof] = self._c_diag[dof]

    def reset_model(self) -> None:
        """Zero the stabiliser's stiffness/damping in the model (e.g. before export)."""
        self.model.jnt_stiffness[self.joint_ids] = 0.0
        self.model.dof_damping[self._dof] = 0.0


def point_jacobian_rows(
    *,
    data: mujoco.MjData,
    model: mujoco.MjModel,
    joint_ids: IntArray,
    signs: FloatArray,
    points: FloatArray,
    directions: FloatArray,
) -> FloatArray:
    """g_j = sign_j · ∂(point·direction)/∂q_j for slide/hinge joints, vectorised.

    joint_ids: (P, J) joint ids (−1 padding); signs: (P, J) +1 for the body carrying the point, −1 for the other;
    points: (P, 3) world m; directions: (P, 3) unit. Returns (P, J).
    """
    valid = joint_ids >= 0
    jid = np.where(valid, joint_ids, 0)
    axis = data.xaxis[jid]  # (P, J, 3)
    anchor = data.xanchor[jid]
    is_hinge = (model.jnt_type[jid] == int(mujoco.mjtJoint.mjJNT_HINGE))[..., None]
    lever = points[:, None, :] - anchor
    cross = np.empty_like(lever)  # np.cross costs ~50 µs of overhead per call at these sizes
    cross[..., 0] = axis[..., 1] * lever[..., 2] - axis[..., 2] * lever[..., 1]
    cross[..., 1] = axis[..., 2] * lever[..., 0] - axis[..., 0] * lever[..., 2]
    cross[..., 2] = axis[..., 0] * lever[..., 1] - axis[..., 1] * lever[..., 0]
    dp = np.where(is_hinge, cross, axis)
    g = np.einsum("pjk,pk->pj", dp, directions) * signs
    return np.where(valid, g, 0.0)
