"""Quasi-static discrete-element menisci: each step, the elements take the static equilibrium of their links,
horn springs, transverse ligament and contact for the current bone poses (ARCHITECTURE §2, "eliminate the
elements' inertia").

Why: the elements weigh milligrams (Smith 2019: 4.5–62 mg) against ~3×10⁵ N/m links and contact. As MuJoCo
bodies they need the ``discrete`` integrator, whose effective-metric PCG then dominates the step (*measured* here:
1.6 ms of MuJoCo per 1 ms step for 61 elements, plus the iterations raised 10× to converge). Their inertia carries
~0.01 N against 10–40 N of contact in the KKS walk, so dropping it changes nothing measurable while the bones
stay fully dynamic. (The earlier dynamic-element variant was removed: its solve stopped converging after ~0.5 s.)
Damping acts all the same: eq 2-3's B(δ) on the contacts and the horn / transverse dampers enter through backward
differences against the last finished step (K + B/Δt in the Newton system; ``timestep_s``).

Unknowns: u (N, 6) per element — translation t (m) and rotation vector φ (rad) of the element about its rest
centre of mass, in the tibia frame (the coordinates of the eq 2-1 link coefficients, ``sim.forces.link6``).
Elements are ordered medial posterior → anterior, then lateral anterior → posterior, so the transverse ligament
joins neighbours and the whole system is one band (half-bandwidth 11): a modified Newton iteration with a banded
Cholesky solve, warm-started from the previous step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
from numpy.typing import NDArray

from sim.contact._lookup import GridTables, grid_tables, penetration
from sim.contact.patches import DEFAULT_CULL_MARGIN_M, culling_limits, culling_reach_per_cell
from sim.contact.sdf import SignedDistanceGrid
from sim.forces.contact_law import _contact_law_arrays
from sim.forces.field_link import FieldLinks, field_link_wrenches
from sim.model._qs_kernels import (
    chord_step,
    evaluate,
)
from sim.vectors import cross

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass
class ElementPatches:
    """Contact samples of all elements against one target grid (femur or tibia cartilage)."""

    grid: SignedDistanceGrid
    on_femur: bool
    """True: the grid is in the femur frame (needs the tibia→femur transform); False: tibia frame."""
    element: IntArray
    """(S,) element index of each sample."""
    local_m: FloatArray
    """(S, 3) sample positions about the element's rest COM, tibia axes, m."""
    starts: IntArray
    """(N,) first sample of each element (samples sorted by element; every element has ≥ 1)."""
    stiffness: float
    exponent: float
    tables: GridTables = field(init=False)
    bounds: IntArray = field(init=False)
    """(N + 1,) ``starts`` and the sample count: element e owns samples bounds[e]:bounds[e + 1]."""
    shape: IntArray = field(init=False)
    """(3,) grid nodes per axis."""
    node_strides: IntArray = field(init=False)
    """(3,) node strides of the flattened gradient field."""
    cull_margin_m: float = DEFAULT_CULL_MARGIN_M
    """Culling of the compiled lookup (``sim.contact._kernels.element_contacts``): an element is looked up in full
    again once it may have moved by this; in between, a sample is skipped while its distance from the surface at
    the last full lookup exceeds L × the move since (exact; off when the grid is not L ≈ √3-Lipschitz)."""
    reference: FloatArray = field(init=False)
    """(N, 3, 4) each element's sample → grid-index map at its last full lookup (NaN: none yet)."""
    radius_m: FloatArray = field(init=False)
    """(N,) largest sample distance from each element's rest COM, m."""
    slack_m: FloatArray = field(init=False)
    """(S,) each sample's distance from the surface at its element's last full lookup, m (−inf: always looked
    up — off the grid's interior, or no distance culling)."""
    damping_Ns_per_m: float = 0.0
    """B of eq 2-3 (N·s/m), reached at ``d_max_m`` through STEP(δ, 0, 0, d_max, B); 0 = undamped."""
    d_max_m: float = 1e-4
    depth_prev: FloatArray = field(init=False)
    """(N,) each element's δ at the end of the last time step, m (the damper's backward difference)."""
    inv_dt: FloatArray = field(init=False)
    """(2,) [1/Δt in use (0 until a step has finished), 1/Δt] of the damper, 1/s."""
    move_limit_cells: float = field(init=False)
    reach_per_cell_m: float = field(init=False)
    """L·h: the most a sample's distance changes per grid cell it moves, m (inf: no distance culling)."""
    near_cells: float = field(init=False)
    """Clearance (cells) a sample's nearest node needs for the sample to be skipped until the next full lookup."""

    def __post_init__(self) -> None:
        self.tables = grid_tables(self.grid)  # shared fast trilinear tables (sim/contact/_lookup.py)
        self.reference = np.full((len(self.starts), 3, 4), np.nan)
        self.radius_m = np.maximum.reduceat(np.linalg.norm(self.local_m, axis=1), self.starts)
        self.slack_m = np.full(len(self.element), -np.inf)
        self.move_limit_cells, _ = culling_limits(grid=self.grid, margin_m=self.cull_margin_m)
        self.reach_per_cell_m = culling_reach_per_cell(grid=self.grid, margin_m=self.cull_margin_m)
        # clearance test: a node this many cells from every cell that can read ≤ 0 keeps its samples out of contact
        # until they have moved by the margin (nearest-node rounding √3/2; as ContactModel's)
        margin_cells = np.inf if self.cull_margin_m is None else self.cull_margin_m / self.grid.spacing_m
        self.near_cells = float(margin_cells + 0.5 * np.sqrt(3.0))
        self.bounds = np.append(self.starts, len(self.element)).astype(np.int64)
        self.local_m = np.ascontiguousarray(self.local_m, dtype=np.float64)
        self.shape = np.asarray(self.tables.shape, dtype=np.int64)
        self.node_strides = self.tables.node_strides.astype(np.int64)
        self.depth_prev = np.zeros(len(self.starts))
        self.inv_dt = np.zeros(2)


@dataclass
class SpringSet:
    """Tension-only linear springs from tibia points (or another element) to element points."""

    element: IntArray
    """(M,) element carrying end b."""
    local_m: FloatArray
    """(M, 3) end b on the element, about its rest COM, m."""
    anchor_element: IntArray
    """(M,) element carrying end a, or −1 for a point fixed on the tibia."""
    anchor_local_m: FloatArray
    """(M, 3) end a: about that element's COM, or tibia-frame position when anchor_element = −1, m."""
    stiffness_N_per_m: FloatArray
    rest_length_m: FloatArray
    names: list[str]
    damping_Ns_per_m: FloatArray | None = None
    """(M,) parallel dampers (thesis §2.2.4: 0.5 N·s/mm per horn spring and the transverse ligament), N·s/m;
    None = undamped."""


@dataclass
class MeniscusState:
    """Result of one equilibrium solve (SI)."""

    u: FloatArray
    """(N, 6) element displacement [t, φ] in the tibia frame."""
    femur_force_N: FloatArray
    """(N,) lumped element–femur contact force magnitude."""
    tibia_force_N: FloatArray
    """(N,) lumped element–tibia contact force magnitude."""
    femur_wrench_on_tibia_frame: FloatArray
    """(6,) total force (N) and moment about the tibia origin (N·m) the femur contacts put on the elements,
    tibia frame: in equilibrium this is what the menisci pass from the femur to the tibia."""
    femur_stiffness_N_per_m: FloatArray
    """(N,) dF/dδ of the element–femur contacts."""
    femur_points_tibia_m: FloatArray
    """(N, 3) contact points (NaN out of contact), tibia frame."""
    femur_normals_tibia: FloatArray
    """(N, 3) unit normals (force on the element = +F n), tibia frame."""
    tibia_points_tibia_m: FloatArray
    tibia_normals_tibia: FloatArray
    spring_force_N: FloatArray
    """(M,) tension of each horn / transverse spring."""
    iterations: int
    residual_N: float


def rotation_vectors_to_matrices(phi: FloatArray) -> FloatArray:
    """Rodrigues: (N, 3) rotation vectors → (N, 3, 3) rotation matrices."""
    theta = np.linalg.norm(phi, axis=1)
    small = theta < 1e-12
    safe = np.where(small, 1.0, theta)
    k = phi / safe[:, None]
    kx = np.zeros((len(phi), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2] = -k[:, 2], k[:, 1]
    kx[:, 1, 0], kx[:, 1, 2] = k[:, 2], -k[:, 0]
    kx[:, 2, 0], kx[:, 2, 1] = -k[:, 1], k[:, 0]
    s = np.where(small, 0.0, np.sin(theta))[:, None, None]
    c = np.where(small, 0.0, 1.0 - np.cos(theta))[:, None, None]
    return np.eye(3)[None] + s * kx + c * (kx @ kx)


@dataclass
class _SpringJacobian:
    """What the compiled spring kernel leaves for the stiffness assembly: tensions (M,) N, gb/ga (M, 6)."""

    tension: FloatArray
    gb: FloatArray
    ga: FloatArray
    length: FloatArray
    """(M,) spring lengths, m."""


_SpringStiffness = list[tuple[IntArray, FloatArray]] | _SpringJacobian
_PatchInfo = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
"""(force N, dF/dδ N/m, point m, normal, depth δ m) per element."""


class _Evaluation(NamedTuple):
    """One evaluation at u: residual (6N,) N / N·m, contact blocks (N, 6, 6), spring stiffness, tensions (M,) N,
    per-patch info (force N, dF/dδ N/m, point m, normal), the femur contacts' wrench on the elements (6,) (tibia
    frame, moment about its origin) and max |residual| N."""

    residual: FloatArray
    blocks: FloatArray
    springs: _SpringStiffness
    tension: FloatArray
    info: list[_PatchInfo]
    femur_wrench: FloatArray
    worst: float
    lengths: FloatArray
    """(M,) spring lengths at u, m (the dampers' reference once the step is finished)."""


@dataclass
class QuasiStaticMenisci:
    """Both menisci as one banded static system; call :meth:`solve` with the tibia-in-femur pose each step."""

    com_m: FloatArray
    """(N, 3) rest centres of mass, tibia frame."""
    links: FieldLinks
    """The eq 2-1 links in FIELD form (``sim.forces.field_link``): their forces are exact for large rotations."""
    link_stiffness: FloatArray
    """(6N, 6N) the links' tangent at rest, Σ Cᵀ K C with the link point at element b's centre (dense here; solved
    in banded form): the iteration matrix. The residual uses the exact FIELD forces, so the equilibrium does not
    depend on it."""
    patches: list[ElementPatches]
    springs: SpringSet
    names: list[str]
    tether_N_per_m: float = 10.0
    """Numerical: each element is tied to its rest pose by this tiny stiffness (0.01 N/mm; ≈ 0.01 N at 1 mm
    against 10–40 N of contact) so the unloaded chain, held only by tension-only horn springs, has no null mode."""
    tether_Nm_per_rad: float = 1e-4
    timestep_s: float = 0.0
    """Δt of the backward differences through which the contact and spring dampers act (K + B/Δt in the Newton
    system); 0 = undamped (a static solve)."""
    tolerance_m: float = 1e-6
    """Out of balance, the iterations stop once a step moves no element by more than this (a stall: the lumped law's
    deepest sample switching); m. Through the calibrated links' stiffness 1 µm is ~1 N: with the former λ floor 1e-6
    the default compression stopped up to 1.3 N out of balance (0.24 N with ``min_damping`` 0.03). *Measured* then:
    1e-8 keeps every step within residual_limit_N (max 0.249 N; share 47.5 vs 48.1 %, TF < 0.1 %) but makes the
    Smith 2019 passive flexion with menisci 6.5× slower (1e-7: 3×), so the stall test stays at 1 µm."""
    max_iterations: int = 4
    max_iterations_hard: int = 40
    residual_limit_N: float = 0.25
    """Balance accepted per step (N, largest generalised-force component on any element); above it the solver
    iterates (up to max_iterations, then up to max_iterations_hard while still out of balance)."""
    max_step_rad: float = 0.02
    max_step_m: float = 5e-4
    min_damping: float = 0.03
    """Floor of the Levenberg–Marquardt damping λ (the matrix's diagonal × (1 + λ)), in the iteration and in the
    tracking step. *Measured* (parametric compression, with menisci, 800 N): with the former floor 1e-6 the tracking
    steps overshot in the chain's near-mechanism modes and 58 % of the steps started out of balance (≥ 0.25 N, most
    on a lateral element's moment: the lateral links' twist is 1.2 × 10⁵ N·m/rad), 2.5 evaluations per step; at 0.01 /
    0.03 / 0.1, 7 / 5 / 91 % out of balance (1.16 / 1.11 / 2.0 evaluations): 0.1 under-relaxes the tracking (every
    step lags by ~0.37 N). λ changes the path to an equilibrium, not the equilibrium: ARCHITECTURE §2.9 and
    ``tests/sim/scenarios/test_meniscus_function.py`` give the figures against a tightly balanced reference."""
    refactor_every: int = 4
    """In balance, the tracking step reuses the last Cholesky factor this many times before refactoring (a chord
    step: the matrix changes little per time step; 0 = refactor every step). Out of balance it always refactors."""
    compiled: bool = True
    """Use the compiled kernels (``sim.model._qs_kernels``, ``sim.contact._kernels``); False: the NumPy reference."""
    u: FloatArray = field(init=False)
    _lambda: float = field(init=False, default=1e-3)
    _factor: FloatArray | None = field(init=False, default=None)
    _factor_age: int = field(init=False, default=0)
    _band: int = field(init=False, default=11)

    def __post_init__(self) -> None:
        n = len(self.com_m)
        self.u = np.zeros((n, 6))
        self._lambda = max(self._lambda, self.min_damping)
        k = self.link_stiffness
        nz = np.nonzero(k)
        self._band = max(int(np.max(np.abs(nz[0] - nz[1]))) if len(nz[0]) else 0, 11)
        self._check_block_tridiagonal()
        tether = np.tile(np.r_[np.full(3, self.tether_N_per_m), np.full(3, self.tether_Nm_per_rad)], n)
        self._tether = np.ascontiguousarray(tether, dtype=np.float64)
        self._kl_banded = self._banded(k + np.diag(tether))
        self._link_load = np.zeros((self.links.n_links, 6))
        self._elastic = (self._tether, *self.links.kernel_tables(), self._link_load)
        # Diagonal 6×6 blocks in banded storage: element e, (i ≤ j) → ab[b + i − j, 6e + j].
        ii, jj = np.triu_indices(6)
        self._blk_i, self._blk_j = ii, jj
        self._blk_rows = self._band + ii - jj
        self._blk_cols = 6 * np.arange(n)[:, None] + jj[None, :]
        sp = self.springs
        self._spring_element = np.asarray(sp.element, dtype=np.int64)
        self._spring_anchor = np.asarray(sp.anchor_element, dtype=np.int64)
        self._spring_local = np.ascontiguousarray(sp.local_m, dtype=np.float64).reshape(-1, 3)
        self._spring_anchor_local = np.ascontiguousarray(sp.anchor_local_m, dtype=np.float64).reshape(-1, 3)
        self._spring_k = np.ascontiguousarray(sp.stiffness_N_per_m, dtype=np.float64)
        self._spring_rest = np.ascontiguousarray(sp.rest_length_m, dtype=np.float64)
        damping = sp.damping_Ns_per_m if sp.damping_Ns_per_m is not None else np.zeros(len(sp.element))
        self._spring_c = np.ascontiguousarray(damping, dtype=np.float64).reshape(-1)
        self._spring_k_eff = self._spring_k.copy()
        """k + c/Δt once the dampers act (:meth:`_finish_step`): the springs' iteration stiffness."""
        self._spring_inv_dt = np.zeros(2)
        self._spring_length_prev = np.zeros(len(sp.element))
        rate = 1.0 / self.timestep_s if self.timestep_s > 0.0 else 0.0
        self._spring_inv_dt[1] = rate if np.any(self._spring_c > 0.0) else 0.0
        for p in self.patches:
            p.inv_dt[1] = rate if p.damping_Ns_per_m > 0.0 else 0.0
        if sorted(p.on_femur for p in self.patches) != [False, True]:
            raise ValueError("the quasi-static menisci take one femur and one tibia sample set")
        self._femur_patch = next(i for i, p in enumerate(self.patches) if p.on_femur)
        self._tibia_patch = next(i for i, p in enumerate(self.patches) if not p.on_femur)
        self._kernel_patches = tuple(
            (
                p.local_m,
                p.bounds,
                np.ascontiguousarray(p.grid.origin_m, dtype=np.float64),
                float(1.0 / p.grid.spacing_m),
                p.tables.cells,
                p.tables.cell_strides,
                p.shape,
                p.tables.gradient_rows,
                p.node_strides,
                float(p.stiffness),
                float(p.exponent),
                p.reference,
                p.radius_m,
                float(p.move_limit_cells),
                float(p.reach_per_cell_m),
                p.slack_m,
                float(p.damping_Ns_per_m),
                float(p.d_max_m),
                p.inv_dt,
                p.depth_prev,
                p.tables.clearance,
                float(p.near_cells),
            )
            for p in (self.patches[self._femur_patch], self.patches[self._tibia_patch])
        )
        self._kernel_springs = (
            self._spring_element,
            self._spring_local,
            self._spring_anchor,
            self._spring_anchor_local,
            self._spring_k,
            self._spring_rest,
            self._spring_k_eff,
            self._spring_c,
            self._spring_inv_dt,
            self._spring_length_prev,
        )
        self._scratch_rot = np.zeros((n, 3, 3))
        self._scratch_gen = np.zeros((n, 6))
        self._factor_buffer = np.zeros((2 * n, 6, 6))  # block Cholesky factor (_qs_kernels.block_factor)
        self._factor_state = np.zeros(2, dtype=np.int64)
        self._lambda_buffer = np.zeros(1)
        self._settings_buffer = np.zeros(8)

    def _check_block_tridiagonal(self) -> None:
        """The compiled solver factors the system block-tridiagonally (6×6 blocks): links and two-element springs
        must join chain neighbours only (``sim.model.meniscus_build`` orders the elements so)."""
        rows, cols = np.nonzero(self.link_stiffness)
        far_links = np.abs(rows // 6 - cols // 6) > 1
        pairs = [
            (int(a), int(b)) for a, b in zip(self.springs.anchor_element, self.springs.element, strict=True) if a >= 0
        ]
        far_springs = [pair for pair in pairs if abs(pair[0] - pair[1]) > 1]
        if far_links.any() or far_springs:
            raise ValueError(
                "meniscus links/springs must join chain neighbours (block-tridiagonal system: elements in chain "
                "order); "
                f"links beyond neighbours: {int(far_links.sum())}, springs: {far_springs}"
            )

    @property
    def n_elements(self) -> int:
        """Number of elements."""
        return len(self.com_m)

    def _contacts_numpy(
        self, u: FloatArray, rot: FloatArray, tibia_in_femur: FloatArray
    ) -> tuple[FloatArray, FloatArray, list[_PatchInfo]]:
        """Generalised contact forces (N, 6), rank-1 stiffness blocks (N, 6, 6) and per-patch info at u, in NumPy: the
        reference of the compiled lookups (``sim.contact._kernels.element_contacts``; equal to round-off, tested)."""
        n = self.n_elements
        gen = np.zeros((n, 6))
        blocks = np.zeros((n, 6, 6))
        info = []
        R_tf, p_tf = tibia_in_femur[:3, :3], tibia_in_femur[:3, 3]
        for patch in self.patches:
            e = patch.element
            lever = np.einsum("sij,sj->si", rot[e], patch.local_m)  # sample offset from the displaced COM
            pts = self.com_m[e] + u[e, :3] + lever  # tibia frame
            query = pts @ R_tf.T + p_tf if patch.on_femur else pts
            coords = patch.grid.index_coordinates(query)
            pen = np.maximum(penetration(patch.tables, coords), 0.0)
            delta = np.maximum.reduceat(pen, patch.starts)
            w = pen
            wsum = np.add.reduceat(w, patch.starts)
            touching = delta > 0.0
            safe = np.where(touching, wsum, 1.0)
            point = np.stack([np.add.reduceat(w * pts[:, i], patch.starts) for i in range(3)], axis=1) / safe[:, None]
            # normal: the distance gradient at the penetration-weighted centroid (grid axes → tibia axes)
            centre = point @ R_tf.T + p_tf if patch.on_femur else point
            grad = patch.grid.gradient_at(patch.grid.index_coordinates(centre))
            normal = grad @ R_tf if patch.on_femur else grad
            nn = np.linalg.norm(normal, axis=1)
            normal = normal / np.where(nn > 0, nn, 1.0)[:, None]
            rate = (delta - patch.depth_prev) * patch.inv_dt[0]
            force, kc, b_delta = _contact_law_arrays(
                delta,
                rate,
                np.full(n, patch.stiffness),
                np.full(n, patch.exponent),
                np.full(n, patch.damping_Ns_per_m),
                np.full(n, patch.d_max_m),
            )
            kc = np.where(force > 0.0, kc + b_delta * patch.inv_dt[0], 0.0)  # + B(δ)/Δt of the backward difference
            force = np.where(touching, force, 0.0)
            kc = np.where(touching, np.maximum(kc, 0.0), 0.0)
            arm = point - (self.com_m + u[:, :3])
            g = np.concatenate([normal, cross(arm, normal)], axis=1)  # ∂(normal motion)/∂u
            g = np.where(touching[:, None], g, 0.0)
            gen += force[:, None] * g
            blocks += kc[:, None, None] * g[:, :, None] * g[:, None, :]
            info.append(
                (
                    force,
                    kc,
                    np.where(touching[:, None], point, np.nan),
                    np.where(touching[:, None], normal, np.nan),
                    np.where(touching, delta, 0.0),
                )
            )
        return gen, blocks, info

    def _springs(
        self, u: FloatArray, rot: FloatArray
    ) -> tuple[FloatArray, list[tuple[IntArray, FloatArray]], FloatArray, FloatArray]:
        """Generalised spring forces (N, 6), stiffness blocks [(dof indices (k,), matrix (k, k))], tensions (M,),
        lengths (M,) m; a taut spring's damper adds c (L − L_prev)/Δt (tension clipped at 0) and c/Δt to its
        stiffness."""
        s = self.springs
        n = self.n_elements
        gen = np.zeros((n, 6))
        kmat: list[tuple[IntArray, FloatArray]] = []
        if len(s.element) == 0:
            return gen, kmat, np.zeros(0), np.zeros(0)
        b_arm = np.einsum("mij,mj->mi", rot[s.element], s.local_m)
        pb = self.com_m[s.element] + u[s.element, :3] + b_arm
        fixed = s.anchor_element < 0
        ae = np.where(fixed, 0, s.anchor_element)
        a_arm = np.einsum("mij,mj->mi", rot[ae], s.anchor_local_m)
        pa = np.where(fixed[:, None], s.anchor_local_m, self.com_m[ae] + u[ae, :3] + a_arm)
        d = pa - pb
        length = np.linalg.norm(d, axis=1)
        direction = d / np.maximum(length, 1e-12)[:, None]
        stretch = length - s.rest_length_m
        taut = stretch > 0
        rate = (length - self._spring_length_prev) * self._spring_inv_dt[0]
        tension = np.where(taut, np.maximum(s.stiffness_N_per_m * stretch + self._spring_c * rate, 0.0), 0.0)
        taut = tension > 0
        gb = np.concatenate([direction, cross(b_arm, direction)], axis=1)  # pulls b towards a
        ga = -np.concatenate([direction, cross(a_arm, direction)], axis=1)
        np.add.at(gen, s.element, tension[:, None] * gb)
        np.add.at(gen, ae, np.where(fixed, 0.0, tension)[:, None] * ga)
        for m in np.flatnonzero(taut):
            ib = np.arange(6 * s.element[m], 6 * s.element[m] + 6)
            if fixed[m]:
                kmat.append((ib, self._spring_k_eff[m] * np.outer(gb[m], gb[m])))
            else:
                ia = np.arange(6 * ae[m], 6 * ae[m] + 6)
                gab = np.concatenate([ga[m], gb[m]])
                kmat.append((np.concatenate([ia, ib]), self._spring_k_eff[m] * np.outer(gab, gab)))
        return gen, kmat, tension, length

    def _banded(self, k: FloatArray) -> FloatArray:
        """Upper banded storage of a symmetric matrix for scipy.linalg.solveh_banded."""
        b = self._band
        n = k.shape[0]
        ab = np.zeros((b + 1, n))
        for off in range(b + 1):
            ab[b - off, off:] = np.diagonal(k, offset=off)
        return ab

    def _add_block(self, ab: FloatArray, idx: IntArray, block: FloatArray) -> None:
        """ab += block at (idx, idx), upper triangle only."""
        i, j = np.meshgrid(idx, idx, indexing="ij")
        upper = i <= j
        np.add.at(ab, (self._band + i[upper] - j[upper], j[upper]), block[upper])

    def _evaluate(self, u: FloatArray, tibia_in_femur: FloatArray) -> _Evaluation:
        """Residual, contact blocks, spring stiffness, tensions, per-patch info and femur wrench at u (N, 6)."""
        if self.compiled:
            return self._evaluate_compiled(u, tibia_in_femur)
        rot = rotation_vectors_to_matrices(u[:, 3:])
        gen_c, blocks, info = self._contacts_numpy(u, rot, tibia_in_femur)
        gen_s, k_s, tension, lengths = self._springs(u, rot)
        gen_l, _ = field_link_wrenches(links=self.links, com_m=self.com_m, u=u, rot=rot)
        r = gen_c.ravel() + gen_s.ravel() + gen_l.ravel() - self._tether * u.ravel()
        f_force, f_pt, f_n = info[self._femur_patch][0], info[self._femur_patch][2], info[self._femur_patch][3]
        on = f_force > 0.0  # points and normals are NaN elsewhere
        fvec = f_n[on] * f_force[on, None]
        wrench = np.concatenate([fvec.sum(axis=0), cross(f_pt[on], fvec).sum(axis=0)])
        return _Evaluation(r, blocks, k_s, tension, info, wrench, float(np.max(np.abs(r))), lengths)

    def _evaluate_compiled(self, u: FloatArray, tibia_in_femur: FloatArray) -> _Evaluation:
        """:meth:`_evaluate` in one compiled call (``sim.model._qs_kernels.evaluate``: rotations, both sample sets'
        lumped contacts ``sim.contact._kernels.element_contacts``, springs, links)."""
        n = self.n_elements
        m = len(self._spring_element)
        outs = tuple((np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty(n)) for _ in range(2))
        jac = _SpringJacobian(tension=np.empty(m), gb=np.empty((m, 6)), ga=np.empty((m, 6)), length=np.empty(m))
        blocks = np.empty((n, 6, 6))
        r = np.empty(6 * n)
        wrench = np.empty(6)
        worst = evaluate(
            np.ascontiguousarray(u, dtype=np.float64),
            self.com_m,
            np.ascontiguousarray(tibia_in_femur, dtype=np.float64),
            self._kernel_patches[0],
            self._kernel_patches[1],
            self._kernel_springs,
            self._elastic,
            self._band,
            self._scratch_rot,
            self._scratch_gen,
            blocks,
            outs[0],
            outs[1],
            (jac.tension, jac.gb, jac.ga, jac.length),
            r,
            wrench,
        )
        info: list[_PatchInfo] = [outs[0], outs[1]] if self._femur_patch == 0 else [outs[1], outs[0]]
        return _Evaluation(r, blocks, jac, jac.tension, info, wrench, float(worst), jac.length)

    def _matrix(self, blocks: FloatArray, k_s: list[tuple[IntArray, FloatArray]], n: int) -> FloatArray:
        """The Levenberg–Marquardt matrix J + λ diag J (links, tethers, contact blocks, taut springs), upper banded
        (the NumPy reference; the compiled path assembles it in ``sim.model._qs_kernels.assemble_banded``)."""
        ab = self._kl_banded.copy()
        ab[self._blk_rows[None, :].repeat(n, 0), self._blk_cols] += blocks[:, self._blk_i, self._blk_j]
        for idx, block in k_s:
            self._add_block(ab, idx, block)
        ab[self._band] *= 1.0 + self._lambda
        return ab

    def _step(
        self, r: FloatArray, blocks: FloatArray, k_s: _SpringStiffness, n: int, *, reuse: bool = False
    ) -> FloatArray:
        """Levenberg–Marquardt step (J + λ diag J) Δu = r in banded form, capped at max_step_m / max_step_rad.

        ``reuse``: a chord step with the factor of a recent matrix (refactored every ``refactor_every`` reuses);
        only for the in-balance tracking step, where the matrix changes little from one time step to the next.
        """
        if isinstance(k_s, _SpringJacobian):
            return self._step_compiled(r, blocks, k_s, n, reuse=reuse)
        if reuse and self._factor is not None and self._factor_age < self.refactor_every:
            self._factor_age += 1
        else:
            factor, info = scipy.linalg.lapack.dpbtrf(self._matrix(blocks, k_s, n), lower=0, overwrite_ab=1)
            if info != 0:
                self._factor = None
                raise np.linalg.LinAlgError(f"meniscus stiffness not positive definite (dpbtrf info {info})")
            self._factor, self._factor_age = factor, 0
        x, info = scipy.linalg.lapack.dpbtrs(self._factor, r, lower=0)
        if info != 0:
            raise np.linalg.LinAlgError(f"meniscus step solve failed (dpbtrs info {info})")
        step = np.asarray(x).reshape(n, 6)
        biggest = float(np.max(np.abs(step[:, :3])))
        turn = float(np.max(np.abs(step[:, 3:])))
        shrink = min(1.0, self.max_step_m / max(biggest, 1e-300), self.max_step_rad / max(turn, 1e-300))
        return np.asarray(step * shrink)

    def _step_compiled(
        self, r: FloatArray, blocks: FloatArray, k_s: _SpringJacobian, n: int, *, reuse: bool
    ) -> FloatArray:
        """:meth:`_step` by the compiled kernel (``sim.model._qs_kernels.chord_step``: banded Cholesky of our own,
        same factor-reuse rule); the factor lives in ``_factor_buffer``."""
        state = self._factor_state
        state[0] = 0 if self._factor is None else 1
        state[1] = self._factor_age
        step = np.empty((n, 6))
        ok = chord_step(
            r,
            blocks,
            self._kl_banded,
            self._band,
            self._spring_element,
            self._spring_anchor,
            self._spring_k_eff,
            k_s.tension,
            k_s.gb,
            k_s.ga,
            self._lambda,
            reuse,
            self.refactor_every,
            self._factor_buffer,
            state,
            self.max_step_m,
            self.max_step_rad,
            step,
        )
        self._factor = self._factor_buffer if state[0] else None
        self._factor_age = int(state[1])
        if not ok:
            raise np.linalg.LinAlgError("meniscus stiffness not positive definite (banded Cholesky)")
        return step

    def solve(self, *, tibia_in_femur: FloatArray) -> MeniscusState:
        """Static equilibrium of all elements for the tibia pose in the femur frame (4×4, m).

        Levenberg–Marquardt on the residual (Σ forces on every element): the lumped law's deepest sample can
        switch between iterations, so a plain Newton step may cycle; a step is kept only if it lowers the
        residual, and the damping λ carries over to the next call (warm start).
        """
        n = self.n_elements
        u = self.u.copy()  # warm start from the last step's equilibrium
        r, blocks, k_s, tension, info, wrench, residual, lengths = self._evaluate(u, tibia_in_femur)
        iterations = 0
        if residual <= self.residual_limit_N:
            # In balance to within residual_limit_N: report these forces, and take one damped Newton step towards
            # the next step's equilibrium without paying for a trial evaluation (the bones move little per step).
            step = self._step(r, blocks, k_s, n, reuse=True)
            self.u = u + step
            iterations = 1
        else:
            norm = float(np.linalg.norm(r))
            limit = self.max_iterations
            while iterations < limit:
                iterations += 1
                step = self._step(r, blocks, k_s, n)
                biggest = float(np.max(np.abs(step[:, :3])))
                trial = u + step
                trial_eval = self._evaluate(trial, tibia_in_femur)
                norm_t = float(np.linalg.norm(trial_eval.residual))
                if norm_t <= norm:
                    u, norm = trial, norm_t
                    r, blocks, k_s, tension, info, wrench, residual, lengths = trial_eval
                    self._lambda = max(self._lambda / 4.0, self.min_damping)
                    if biggest < self.tolerance_m or residual <= 0.2 * self.residual_limit_N:
                        break
                else:
                    self._lambda = min(self._lambda * 8.0, 1e6)
                if iterations == limit and residual > self.residual_limit_N and limit < self.max_iterations_hard:
                    limit += 1  # out of balance: keep iterating (bounded) rather than carry a large residual on
            self.u = u
        self._finish_step(info=info, lengths=lengths)
        f_force, f_k, f_pt, f_n = info[self._femur_patch][:4]
        t_force, _, t_pt, t_n = info[self._tibia_patch][:4]
        return MeniscusState(
            u=u.copy(),
            femur_force_N=f_force,
            tibia_force_N=t_force,
            femur_wrench_on_tibia_frame=wrench,
            femur_stiffness_N_per_m=f_k,
            femur_points_tibia_m=f_pt,
            femur_normals_tibia=f_n,
            tibia_points_tibia_m=t_pt,
            tibia_normals_tibia=t_n,
            spring_force_N=tension,
            iterations=iterations,
            residual_N=residual,
        )

    def _finish_step(self, *, info: list[_PatchInfo], lengths: FloatArray) -> None:
        """End of a time step (the NumPy twin of ``sim.model._qs_kernels.finish_step``): the reported depths and
        spring lengths become the dampers' reference, and the dampers act from the next step on."""
        for patch, patch_info in zip(self.patches, info, strict=True):
            patch.depth_prev[:] = patch_info[4]
            patch.inv_dt[0] = patch.inv_dt[1]
        self._spring_length_prev[:] = lengths
        self._spring_inv_dt[0] = self._spring_inv_dt[1]
        self._spring_k_eff[:] = self._spring_k + self._spring_c * self._spring_inv_dt[0]

    def tracking_tables(self) -> tuple[object, ...]:
        """What the compiled tracking step (``sim.model._forcefield_kernels.menisci_forces``) reads and updates, in
        its order: the solver's own arrays (u is passed separately) and its current settings."""
        state = self._factor_state
        state[0] = 0 if self._factor is None else 1
        state[1] = self._factor_age
        self._lambda_buffer[0] = self._lambda
        settings = self._settings_buffer
        settings[0] = self.residual_limit_N
        settings[1] = self.max_iterations
        settings[2] = self.max_iterations_hard
        settings[3] = self.tolerance_m
        settings[4] = self.max_step_m
        settings[5] = self.max_step_rad
        settings[6] = self.refactor_every
        settings[7] = self.min_damping
        return (
            self.com_m,
            self._kernel_patches[0],
            self._kernel_patches[1],
            self._kernel_springs,
            self._kl_banded,
            self._elastic,
            self._band,
            self._lambda_buffer,
            settings,
            self._factor_buffer,
            state,
        )

    def after_tracking(self) -> None:
        """Take over the factor state a compiled tracking step left in the arrays of :meth:`tracking_tables`."""
        self._factor = self._factor_buffer if self._factor_state[0] else None
        self._factor_age = int(self._factor_state[1])
        self._lambda = float(self._lambda_buffer[0])

    def tracked_state(
        self,
        *,
        u: FloatArray,
        femur: _PatchInfo,
        tibia: _PatchInfo,
        tension: FloatArray,
        femur_wrench: FloatArray,
        residual_N: float,
        iterations: int,
    ) -> MeniscusState:
        """The :class:`MeniscusState` of a compiled tracking step from its output arrays (copied)."""
        return MeniscusState(
            u=u.copy(),
            femur_force_N=femur[0].copy(),
            tibia_force_N=tibia[0].copy(),
            femur_wrench_on_tibia_frame=femur_wrench.copy(),
            femur_stiffness_N_per_m=femur[1].copy(),
            femur_points_tibia_m=femur[2].copy(),
            femur_normals_tibia=femur[3].copy(),
            tibia_points_tibia_m=tibia[2].copy(),
            tibia_normals_tibia=tibia[3].copy(),
            spring_force_N=tension.copy(),
            iterations=iterations,
            residual_N=residual_N,
        )

    def link_loads(self, *, u: FloatArray) -> FloatArray:
        """(L, 6) eq 2-1 load of every link at u (N, 6): F_θ (tension > 0), F_r, F_z (N) and M_θ, M_r, M_z (N·m)
        in each link's current frame (``sim.forces.field_link.field_link_wrenches``)."""
        _, load = field_link_wrenches(
            links=self.links, com_m=self.com_m, u=u, rot=rotation_vectors_to_matrices(u[:, 3:])
        )
        return load

    def element_poses(self, *, state: MeniscusState) -> tuple[FloatArray, FloatArray]:
        """Element COM positions (N, 3) and rotations (N, 3, 3) in the tibia frame."""
        return self.com_m + state.u[:, :3], rotation_vectors_to_matrices(state.u[:, 3:])
