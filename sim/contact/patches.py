"""Lumped (and distributed) compliant contact between sampled surfaces and signed-distance grids.

Thesis 2.2.2–2.2.3: each contact pair (TF medial, TF lateral, PF, every meniscus element × femur and × tibia)
is one force F = k δ^e + STEP(δ, 0, 0, d_max, B) δ̇ (eq 2-2/2-3, ``sim.forces.contact_law``) acting along the
patch normal. Per patch, with the sample points p_i of body A looked up in the grid of body B (penetration p_i
= −distance_i):

* δ = max_i p_i (≥ 0);
* contact point = penetration-weighted centroid of the penetrating samples;
* normal n = the grid gradient at that point, normalised, in world, pointing out of B (see ``ContactModel``);
* δ̇ = −(v_A − v_B)(point) · n, the rate at which A moves into B;
* +F n acts on A at the point, −F n on B.

The distributed option (for pressure maps) gives every penetrating sample its own force F_i = law(p_i, ṗ_i) ·
a_i / A along its own gradient, where a_i is the sample's area share and A the patch total: it equals the
lumped force when all samples penetrate equally and falls with the contact fraction otherwise.

Forces are applied by adding to ``data.xfrc_applied`` inside ``mujoco.set_mjcb_passive`` (ARCHITECTURE §2:
written there they act in the same step). Frames: world unless a name says otherwise; SI units throughout.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import mujoco
import numpy as np
import trimesh
from numpy.typing import NDArray

from sim.contact._kernels import affine_maps, lumped_forces, lumped_sums, lumped_sums_culled
from sim.contact._lookup import cell_gradients, clip_cells, evaluate_cells, grid_tables
from sim.contact._lookup import corner_offsets as corner_offsets_of
from sim.contact.sdf import FloatArray, SignedDistanceGrid
from sim.forces._checks import check_non_negative, check_positive
from sim.forces.contact_law import ContactLawParameters, _contact_law_arrays

__all__ = ["ContactModel", "ContactPatch", "ContactResult", "surface_samples"]

IntArray = NDArray[np.intp]
ContactMode = Literal["lumped", "distributed"]


def sample_even(mesh: trimesh.Trimesh, count: int, *, seed: int, radius_m: float | None = None) -> NDArray[np.float64]:
    """``trimesh.sample.sample_surface_even`` without its log warning when it returns fewer than ``count``
    points (expected on small pieces; callers check the count themselves). Returns (n, 3) points, n ≤ count."""
    logger = logging.getLogger("trimesh.sample")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        points, _ = trimesh.sample.sample_surface_even(mesh, count, radius=radius_m, seed=seed)
    finally:
        logger.setLevel(level)
    return np.asarray(points, dtype=np.float64)


def surface_samples(
    *, mesh: trimesh.Trimesh, count: int, seed: int = 0, radius_m: float | None = None
) -> tuple[FloatArray, FloatArray]:
    """Roughly evenly spaced points on ``mesh`` (``trimesh.sample.sample_surface_even``), with area shares.

    Args:
        mesh: the sampled surface, in the frame of the body that carries it, m.
        count: points requested; rejection sampling may return fewer (never zero: raises instead).
        seed: random seed, for reproducible models.
        radius_m: minimum spacing, m (trimesh's default when None).

    Returns:
        points_m: (n, 3) m, n ≤ count.
        areas_m2: (n,) m², the mesh area shared equally (what ``ContactPatch.point_areas_m2`` expects).
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count!r}")
    points = sample_even(mesh, count, seed=seed, radius_m=radius_m)
    if len(points) == 0:
        raise ValueError(f"sample_surface_even returned no points for count={count}")
    return points, np.full(len(points), float(mesh.area) / len(points))


@dataclass(frozen=True, eq=False)
class ContactPatch:
    """One lumped contact: sample points on body A pressing into the signed-distance grid of body B.

    Attributes:
        name: e.g. ``"tf_medial"``, ``"meniscus_medial_07_femur"``.
        body_a: MuJoCo body id carrying the sample points.
        points_a_m: (n, 3) sample points in body A's frame (``xpos``/``xmat``, not the inertial frame), m.
        body_b: MuJoCo body id carrying the target surface (0 = world).
        grid: key of the target's ``SignedDistanceGrid`` in the grids mapping of ``ContactModel``; the grid
            is in
            body B's frame.
        law: eq 2-2/2-3 parameters (e.g. ``CARTILAGE_CARTILAGE_TABLE_3_2``).
        point_areas_m2: (n,) area each sample stands for, m² (only their ratios matter: distributed mode);
            equal shares when None.
    """

    name: str
    body_a: int
    points_a_m: FloatArray
    body_b: int
    grid: str
    law: ContactLawParameters
    point_areas_m2: FloatArray | None = None


@dataclass(frozen=True, eq=False)
class ContactResult:
    """Per-patch contact state of one evaluation, in the order of ``ContactModel.patches``.

    Attributes:
        names: (P,) patch names.
        penetration_m: (P,) δ ≥ 0, m.
        penetration_rate_m_s: (P,) δ̇, m/s (positive = approaching); 0 out of contact.
        force_N: (P,) F ≥ 0, N (distributed: magnitude of the resultant of the sample forces).
        point_m: (P, 3) world contact point, m (distributed: force-weighted centre of pressure); NaN out of
            contact.
        normal: (P, 3) world unit normal out of body B (the force on A is +force_N·normal); NaN out of
            contact.
        stiffness_N_per_m: (P,) dF/dδ at the current state, N/m (distributed: for a uniform shift of all
            samples) — for an implicit stabiliser.
        damping_Ns_per_m: (P,) dF/dδ̇ = B(δ) at the current state, N·s/m (the eq 2-2 damper ramp) — explicit
            damping is stable only for dt < 2 m / B.
        sample_patch: distributed mode only: (N,) patch index of every sample (samples of a patch are
            contiguous).
        sample_penetration_m: distributed only: (N,) per-sample penetration, m, clipped at 0.
        sample_force_N: distributed only: (N,) per-sample force, N (pressure = force / area share).
        sample_point_m: distributed only: (N, 3) world sample positions, m.
    """

    names: tuple[str, ...]
    penetration_m: FloatArray
    penetration_rate_m_s: FloatArray
    force_N: FloatArray
    point_m: FloatArray
    normal: FloatArray
    stiffness_N_per_m: FloatArray
    damping_Ns_per_m: FloatArray
    sample_patch: IntArray | None = None
    sample_penetration_m: FloatArray | None = None
    sample_force_N: FloatArray | None = None
    sample_point_m: FloatArray | None = None

    @property
    def in_contact(self) -> NDArray[np.bool_]:
        """(P,) True where the patch penetrates."""
        return np.asarray(self.penetration_m > 0.0)

    def index(self, name: str) -> int:
        """Position of patch ``name`` in the arrays."""
        return self.names.index(name)


_CHUNK = 32
"""Sample slots per transform chunk: all chunks go through one batched (3, 4) @ (4, 32) matmul (a 29-sample meniscus
patch fills one chunk); the unused slots of a patch's last chunk hold the zero vector, which maps to shifted index
(0, 0, 0) — a sentinel cell that reads as not penetrating — whatever the pose."""

_SUBSET_FRACTION = 2.0 / 3.0
"""Culling looks up only the candidate slots when they are fewer than this fraction of all slots, else all of
them (the gather of the subset then costs about what it saves); both give identical results."""

_RECHECK_EVERY = 16
"""While the candidates are that many (all slots are looked up, exact whatever the bound), the bound is checked
and the candidates re-derived only every this many evaluations, so that they can shrink again."""

DEFAULT_CULL_MARGIN_M = 0.5e-3
"""Default candidate-culling margin (see ``ContactModel``). On the parametric knee (TF + PF, 2,400 samples, 1 mm
grid) 52 / 61 / 71 % of the samples are clearance candidates at 0.5 / 1.0 / 1.5 mm (measured): that bound adds up
to ~1.9 grid cells to the margin (the danger cells reach a cell out of the surface; nearest-node rounding √3/2).
The compiled lookup also drops candidates farther than L × margin from the surface (L = √3, the Lipschitz
constant of an exact distance grid): in the 800 N compression it looks up 705 samples per step on average at
0.5 mm (1,072 at 1.0 mm; 1,525 with the clearance test alone at 1.0 mm, *measured*), and a full lookup (patch
moved by the margin) is rare."""

_SQRT3_HALF = 0.5 * np.sqrt(3.0)


@dataclass(frozen=True, eq=False)
class _GridBlock:
    """The contiguous run of sample slots (internal order) looked up in one grid, with that grid's layout."""

    slot_start: int
    slot_stop: int
    cell_upper: FloatArray  # (3, 1) largest shifted cell index per axis (the upper sentinel layer)
    cell_strides: FloatArray  # (3,) row strides of the grid's cell table
    cell_offset: float  # first row of the grid in the model's cell table
    node_upper: FloatArray  # (3, 1) largest node index per axis
    node_strides: FloatArray  # (3,)
    node_offset: int  # first node of the grid in the model's node arrays
    near_cells: float  # culling: a node clearance (cells) below this keeps a sample as a candidate


class ContactModel:
    """Evaluates a set of ``ContactPatch`` for an ``MjData`` and applies the forces through ``xfrc_applied``.

    Use inside the passive callback (kinematics and ``cvel`` are current there, and forces written to
    ``xfrc_applied`` act in the same step)::

        contact = ContactModel(patches=..., grids=..., model=model)
        mujoco.set_mjcb_passive(lambda m, d: contact.apply(m, d))

    ``apply`` owns only its own contribution to ``xfrc_applied``: each call subtracts what the previous call
    added and adds the new forces, so other code may add its own forces with ``+=`` but must not assign rows
    of contact bodies. Call ``remove_applied(data)`` before ``mj_resetData``/``mj_resetDataKeyframe`` or before
    handing the model another ``MjData``. One ``ContactModel`` serves one ``MjData`` at a time.

    Lumped normal: the grid gradient at the penetration-weighted centroid of the penetrating samples (one
    lookup per patch; the mean of the per-sample gradients cost ~3 lookups per penetrating sample, measured
    ~0.5 ms for 3,000 of them, for a second-order difference on a smooth target).

    Cost (lumped; the knee step budget is ~250 µs, ARCHITECTURE §2): all sample slots are transformed by one
    batched matmul, looked up in per-cell trilinear coefficient tables (``sim.contact._lookup``: equal to
    ``map_coordinates(order=1)`` to round-off, ~2× cheaper), reduced per patch over contiguous slots, and the
    law runs once for all patches with per-patch parameters (checked here, at construction). The tables take
    ~100 bytes per grid node, built on first use (~0.1 s for 360k nodes) and shared by the models using a grid.

    Candidate culling (lumped mode): most samples are far from the surface they could touch. A full lookup of a
    patch also finds which of its samples lie within ``cull_margin_m`` of a grid cell where the trilinear
    distance can be ≤ 0 (``sim.contact._lookup``); later evaluations look up only those candidates until the
    patch's sample→grid transform has moved a sample by up to the margin (translation + ‖ΔR‖_F × the largest
    sample radius), when the patch is looked up in full again. Samples left out provably read positive
    distances, so the result is identical (bit for bit) to looking everything up.
    """

    def __init__(
        self,
        *,
        patches: Sequence[ContactPatch],
        grids: Mapping[str, SignedDistanceGrid],
        model: mujoco.MjModel,
        mode: ContactMode = "lumped",
        cull_margin_m: float | None = DEFAULT_CULL_MARGIN_M,
        compiled: bool = True,
    ) -> None:
        """Check the patches against ``model`` and precompute the sample layout.

        Args:
            patches: at least one; names unique.
            grids: target grids by the keys ``ContactPatch.grid`` names.
            model: the MuJoCo model whose body ids the patches use.
            mode: ``"lumped"`` (thesis, default) or ``"distributed"`` (per-sample forces, for pressure maps).
            cull_margin_m: candidate-culling margin in m (> 0), or None to look up every sample every time.
                Only the lumped mode culls; results do not depend on it, only the cost does (a larger margin
                keeps more candidates but refreshes them less often).
            compiled: lumped mode only: the lookup, culling and forces run in compiled loops
                (``sim.contact._kernels``, several times cheaper); False runs the NumPy path (the reference; both
                agree to round-off, and culled and full compiled lookups bit for bit, tested).

        Raises:
            ValueError: naming the patch and field at fault.
        """
        if mode not in ("lumped", "distributed"):
            raise ValueError(f"mode must be 'lumped' or 'distributed', got {mode!r}")
        if len(patches) == 0:
            raise ValueError("patches must not be empty")
        if cull_margin_m is not None and not (np.isfinite(cull_margin_m) and cull_margin_m > 0.0):
            raise ValueError(f"cull_margin_m must be > 0 or None, got {cull_margin_m!r}")
        self.mode: ContactMode = mode
        self.patches: tuple[ContactPatch, ...] = tuple(patches)
        self.names: tuple[str, ...] = tuple(p.name for p in self.patches)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"patch names must be unique, got {self.names}")
        self._nbody = int(model.nbody)
        self.deepest_readable_m: tuple[float, ...] = tuple(
            float(max(-np.min(grids[p.grid].distance_m), 0.0)) if p.grid in grids else 0.0 for p in self.patches
        )
        """(P,) the deepest penetration each patch's grid can report, m (half a closed cartilage shell's thickness;
        an open surface's band): a sample pushed farther reads shallower again, then outside (sim/penetration.py)."""
        for patch in self.patches:
            _check_patch(patch, grids=grids, nbody=self._nbody)

        # Internal order groups the patches by grid so each grid's samples are one contiguous block; results
        # are returned in the caller's order.
        grid_names = list(dict.fromkeys(p.grid for p in self.patches))
        order = sorted(range(len(self.patches)), key=lambda i: grid_names.index(self.patches[i].grid))
        ordered = [self.patches[i] for i in order]
        npatch = len(ordered)
        self._order = np.asarray(order, dtype=np.intp)  # internal position → caller index
        self._to_caller = np.argsort(self._order)  # caller index → internal position
        self._identity_order = bool(np.array_equal(self._order, np.arange(npatch)))
        points = [np.asarray(p.points_a_m, dtype=np.float64) for p in ordered]
        shares = []
        for p, pts in zip(ordered, points, strict=True):
            raw = np.ones(len(pts)) if p.point_areas_m2 is None else np.asarray(p.point_areas_m2, dtype=np.float64)
            shares.append(raw / raw.sum())
        self._counts = np.array([len(p) for p in points], dtype=np.intp)
        self._starts = np.concatenate([[0], np.cumsum(self._counts)[:-1]]).astype(np.intp)
        self._sample_count = int(self._counts.sum())
        self._share = np.concatenate(shares)
        self._sample_patch = np.repeat(np.arange(npatch, dtype=np.intp), self._counts)
        self._body_a = np.array([p.body_a for p in ordered], dtype=np.intp)
        self._body_b = np.array([p.body_b for p in ordered], dtype=np.intp)
        rootid = np.asarray(model.body_rootid, dtype=np.intp)
        self._rootid = rootid
        self._root_a, self._root_b = rootid[self._body_a], rootid[self._body_b]

        # Sample slots: each patch takes whole chunks of _CHUNK slots; samples are homogeneous (x, y, z, 1)
        # in body A's frame, padding slots are zero.
        chunks = -(-self._counts // _CHUNK)
        self._slot_start = (_CHUNK * np.concatenate([[0], np.cumsum(chunks)[:-1]])).astype(np.intp)
        nslot = int(_CHUNK * chunks.sum())
        self._slot_bounds = np.append(self._slot_start, nslot).astype(np.intp)
        self._slot_patch = np.repeat(np.arange(npatch, dtype=np.intp), np.diff(self._slot_bounds))  # incl. padding
        self._chunk_patch = np.repeat(np.arange(npatch, dtype=np.intp), chunks)
        self._real_slots = np.concatenate(
            [start + np.arange(n, dtype=np.intp) for start, n in zip(self._slot_start, self._counts, strict=True)]
        )
        homogeneous = np.zeros((nslot, 4))
        homogeneous[self._real_slots, :3] = np.concatenate(points)
        homogeneous[self._real_slots, 3] = 1.0
        self._samples_h = np.ascontiguousarray(homogeneous.reshape(-1, _CHUNK, 4).transpose(0, 2, 1))
        self._u_chunks = np.empty((3, len(self._chunk_patch), _CHUNK))
        self._u = self._u_chunks.reshape(3, nslot)  # shifted fractional grid indices of every slot
        self._affine_rhs = np.empty((npatch, 3, 4))

        # Grid blocks and the per-patch grid layout; one combined cell/node table for all grids.
        self._blocks: list[_GridBlock] = []
        origin = np.empty((npatch, 3))
        spacing = np.empty(npatch)
        gradient_layout = np.empty((7, npatch))  # per patch: node upper cell index (3), node strides (3), offset
        corner_offsets = np.empty((8, npatch), dtype=np.intp)
        cells, gradient_nodes, clearance = [], [], []
        cell_rows = node_rows = 0
        for name in grid_names:
            members = [i for i, p in enumerate(ordered) if p.grid == name]
            grid = grids[name]
            tables = grid_tables(grid)
            shape = np.array(tables.shape, dtype=np.float64)
            origin[members] = grid.origin_m
            spacing[members] = grid.spacing_m
            gradient_layout[:3, members] = (shape - 2.0)[:, None]
            gradient_layout[3:6, members] = tables.node_strides[:, None]
            gradient_layout[6, members] = node_rows
            corner_offsets[:, members] = corner_offsets_of(tables.node_strides)[:, None]
            near = np.inf if cull_margin_m is None else cull_margin_m / grid.spacing_m + _SQRT3_HALF
            self._blocks.append(
                _GridBlock(
                    slot_start=int(self._slot_bounds[members[0]]),
                    slot_stop=int(self._slot_bounds[members[-1] + 1]),
                    cell_upper=shape[:, None],
                    cell_strides=tables.cell_strides,
                    cell_offset=float(cell_rows),
                    node_upper=(shape - 1.0)[:, None],
                    node_strides=tables.node_strides.astype(np.float64),
                    node_offset=node_rows,
                    near_cells=near,
                )
            )
            cells.append(tables.cells)
            gradient_nodes.append(tables.gradient_nodes)
            clearance.append(tables.clearance)
            cell_rows += len(tables.cells)
            node_rows += len(tables.clearance)
        self._cells = cells[0] if len(cells) == 1 else np.concatenate(cells)
        self._gradient_nodes = gradient_nodes[0] if len(cells) == 1 else np.concatenate(gradient_nodes, axis=1)
        self._gradient_rows = np.ascontiguousarray(self._gradient_nodes.T)  # node-major, compiled path
        self._clearance = clearance[0] if len(cells) == 1 else np.concatenate(clearance)
        self._full_bounds = [(b.slot_start, b.slot_stop, b) for b in self._blocks]
        self._patch_origin, self._patch_spacing = origin, spacing
        self._patch_inv_spacing = 1.0 / spacing
        self._index_shift = 1.0 - origin * self._patch_inv_spacing[:, None]
        self._law = np.array(
            [[p.law.stiffness_si, p.law.exponent, p.law.damping_Ns_per_m, p.law.d_max_m] for p in ordered]
        )

        # The lumped evaluation works per patch in the caller's order, vectors as (3, P) columns.
        caller = self._to_caller
        self._caller_body_a, self._caller_body_b = self._body_a[caller], self._body_b[caller]
        self._caller_origin = np.ascontiguousarray(origin[caller].T)
        self._caller_spacing = spacing[caller]
        self._caller_law = np.ascontiguousarray(self._law[caller].T)  # (4, P): k, e, B, d_max
        self._gradient_layout = np.ascontiguousarray(gradient_layout[:, caller])
        self._corner_offsets = np.ascontiguousarray(corner_offsets[:, caller])
        self._weighted = np.empty((4, nslot))
        bodies = np.unique(np.concatenate([self._body_a, self._body_b]))
        self._bodies = bodies[bodies != 0]  # the world takes no force
        self._body_rows = slice(int(self._bodies[0]), int(self._bodies[-1]) + 1)
        # (nbody, P) +1 at body A, −1 at body B: relative velocities (V @ D) and per-body sums of the patch
        # forces (D @ F, world row zeroed) are small matmuls. Internal order for the distributed mode.
        self._difference = np.zeros((self._nbody, npatch))
        self._difference[self._caller_body_a, np.arange(npatch)] += 1.0
        self._difference[self._caller_body_b, np.arange(npatch)] -= 1.0
        self._caller_incidence = self._difference.copy()
        self._caller_incidence[0] = 0.0
        self._incidence = self._caller_incidence[:, self._order]
        self._applied = np.zeros((self._nbody, 6))

        # Culling state: per patch the transform at its last full lookup (NaN: never) and its largest sample
        # radius; per sample whether it was a candidate then.
        self._cull = cull_margin_m is not None and mode == "lumped"
        limits = {name: culling_limits(grid=grids[name], margin_m=cull_margin_m) for name in {p.grid for p in ordered}}
        self._move_limit = np.array([limits[p.grid][0] for p in ordered])  # cells, per patch
        self._radius = np.array([float(np.sqrt((pts * pts).sum(axis=1)).max()) for pts in points])
        self._reference = np.full((npatch, 3, 4), np.nan)
        self._candidate = np.zeros(self._sample_count, dtype=bool)
        self._candidate_slots = np.zeros(0, dtype=np.intp)
        self._unchecked = _RECHECK_EVERY  # evaluations since the last bound check
        self._looked_up = 0
        # Compiled lumped lookup: real samples only (internal order), per-patch grid layout.
        self._compiled = compiled and mode == "lumped"
        self._points = np.ascontiguousarray(np.concatenate(points))
        self._patch_bounds = np.append(self._starts, self._sample_count).astype(np.int64)
        block_of = [next(b for b in self._blocks if b.slot_start <= s < b.slot_stop) for s in self._slot_start]
        self._patch_cell_base = np.array([b.cell_offset for b in block_of], dtype=np.float64)
        self._patch_cell_strides = np.ascontiguousarray([b.cell_strides for b in block_of], dtype=np.float64)
        self._patch_cell_upper = np.ascontiguousarray([b.cell_upper[:, 0] for b in block_of], dtype=np.float64)
        self._sums = np.empty((13, npatch))  # Σw, Σw·u, the deepest sample's u, Σw·n̂, the deepest's n̂
        self._delta = np.empty(npatch)
        self._patch_grid_shape = np.ascontiguousarray([b.node_upper[:, 0] + 1.0 for b in block_of], dtype=np.float64)
        self._patch_node_strides = np.ascontiguousarray([b.node_strides for b in block_of], dtype=np.int64)
        self._patch_node_base = np.array([b.node_offset for b in block_of], dtype=np.int64)
        self._patch_near_cells = np.array([b.near_cells for b in block_of], dtype=np.float64)
        self._patch_move_limit = self._move_limit.copy()
        self._patch_far_penetration = np.array([limits[p.grid][1] for p in ordered])  # compiled distance test, m
        self._law_c = np.ascontiguousarray(self._law)
        self._order_i64 = self._order.astype(np.int64)
        self._rootid_i64 = self._rootid.astype(np.int64)
        self._body_a_i64 = self._body_a.astype(np.int64)
        self._body_b_i64 = self._body_b.astype(np.int64)
        self._compiled_out = np.empty((npatch, 14))
        self._affine_out = np.empty((npatch, 3, 4))
        self._index_shift = np.ascontiguousarray(self._index_shift)

    @property
    def sample_count(self) -> int:
        """Total number of sample points over all patches."""
        return self._sample_count

    @property
    def looked_up_samples(self) -> int:
        """Samples looked up by the last evaluation (< ``sample_count`` when culling skipped far ones)."""
        return self._looked_up

    # ------------------------------------------------------------------ public evaluation

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> ContactResult:
        """Contact state and forces for the current kinematics of ``data``; does not touch ``xfrc_applied``.

        Needs ``xpos``, ``xmat``, ``xipos``, ``subtree_com`` and ``cvel`` current (as in the passive callback
        or after ``mj_forward``).
        """
        result, _ = self._evaluate(data)
        return result

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> ContactResult:
        """``evaluate`` and write the forces: ``xfrc_applied`` += new contact wrench − previous contribution.

        Wrenches are (force N, torque N·m about the body's centre of mass ``xipos``), world frame, as MuJoCo
        expects of ``xfrc_applied``.
        """
        result, wrench = self._evaluate(data)
        rows = self._body_rows  # other rows in the range get + 0.0: unchanged
        data.xfrc_applied[rows] += wrench[rows] - self._applied[rows]
        self._applied = wrench
        return result

    def remove_applied(self, data: mujoco.MjData) -> None:
        """Subtract this model's last contribution from ``data.xfrc_applied`` and forget it."""
        rows = self._bodies
        data.xfrc_applied[rows] -= self._applied[rows]
        self._applied = np.zeros_like(self._applied)

    def forget_applied(self) -> None:
        """Forget the last contribution without touching any data (e.g. after ``mj_resetData`` zeroed it)."""
        self._applied = np.zeros_like(self._applied)

    @property
    def applied_wrench(self) -> FloatArray:
        """(nbody, 6) what the last ``apply`` added to ``xfrc_applied`` (force N, torque about COM N·m;
        world)."""
        return self._applied.copy()

    # ------------------------------------------------------------------ internals

    def _evaluate(self, data: mujoco.MjData) -> tuple[ContactResult, FloatArray]:
        affine, Rb = self._transform(data)
        if self.mode == "distributed":
            return self._distributed(data, Rb)
        return self._lumped(data, affine)

    def _transform(self, data: mujoco.MjData) -> tuple[FloatArray, FloatArray]:
        """Fill ``self._u`` with the shifted fractional grid index of every slot; (P, 3, 4) affine maps, Rb.

        u = (Rbᵀ (Ra s + xa − xb) − origin) / h + 1 per patch, as one batched matmul over the chunks.
        """
        if self._compiled:  # the compiled lookup transforms its samples itself; Rb is not needed
            affine_maps(
                data.xpos,
                data.xmat,
                self._body_a_i64,
                self._body_b_i64,
                self._patch_inv_spacing,
                self._index_shift,
                self._affine_out,
            )
            return self._affine_out, self._affine_out
        xpos = data.xpos
        xmat = data.xmat.reshape(-1, 3, 3)
        Rb = xmat[self._body_b]
        rhs = self._affine_rhs
        rhs[:, :, :3] = xmat[self._body_a]
        rhs[:, :, 3] = xpos[self._body_a] - xpos[self._body_b]
        affine = np.matmul(Rb.transpose(0, 2, 1) * self._patch_inv_spacing[:, None, None], rhs)
        affine[:, :, 3] += self._index_shift  # 1 − origin / h
        np.matmul(affine[self._chunk_patch], self._samples_h, out=self._u_chunks.transpose(1, 0, 2))
        return affine, Rb

    def _penetration(self, u: FloatArray, bounds: Sequence[tuple[int, int, _GridBlock]]) -> FloatArray:
        """Trilinear penetration (−distance, m) at (3, n) shifted indices ``u``; ``bounds``: the columns of each
        grid block. Element-wise only (no reductions), so a sample's value does not depend on which other
        samples are looked up with it."""
        row, frac = self._cell_rows(u, bounds)
        return evaluate_cells(self._cells, row, frac)

    @staticmethod
    def _cell_rows(u: FloatArray, bounds: Sequence[tuple[int, int, _GridBlock]]) -> tuple[FloatArray, FloatArray]:
        """(cell-table rows (n,), in-cell fractions (3, n)) of (3, n) shifted indices ``u``, per grid block."""
        floor = np.floor(u)
        frac = u - floor
        row = np.empty(u.shape[1])
        for lo, hi, block in bounds:
            if hi > lo:
                cell = floor[:, lo:hi]
                clip_cells(cell, block.cell_upper)
                np.dot(block.cell_strides, cell, out=row[lo:hi])
                if block.cell_offset:
                    row[lo:hi] += block.cell_offset
        return row, frac

    def _candidates(self, u: FloatArray, slots: IntArray) -> NDArray[np.bool_]:
        """Which samples at (3, n) shifted indices ``u`` (sorted ``slots``) lie within the culling margin of a
        danger cell: the clearance of the nearest node minus its distance (≤ √3/2 cells) is a lower bound."""
        node = np.rint(u) - 1.0
        index = np.empty(u.shape[1])
        near = np.empty(u.shape[1], dtype=bool)
        for block in self._blocks:
            lo, hi = np.searchsorted(slots, [block.slot_start, block.slot_stop])
            if hi > lo:
                seg = node[:, lo:hi]
                clip_cells(seg, block.node_upper)  # the nearest node of the projection on the box
                np.dot(block.node_strides, seg, out=index[lo:hi])
                clearance = np.take(self._clearance, index[lo:hi].astype(np.intp) + block.node_offset, mode="clip")
                near[lo:hi] = clearance < block.near_cells
        return near

    def _lumped_lookup(self, affine: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per-patch (internal order) Σw, Σw·u, the deepest slot's u, Σw·n̂ and the deepest slot's n̂ (13, P) and
        δ = max w (P,), w = max(penetration, 0) per slot.

        Culled or not, the arrays reduced are the same (slots not looked up provably have w = 0), so the sums
        are identical bit for bit.
        """
        if self._compiled and self._cull:
            self._looked_up = lumped_sums_culled(affine, *self._culled_lookup_tables())
            return self._sums.copy(), self._delta.copy()
        if self._compiled:
            self._looked_up = self._sample_count
            lumped_sums(
                affine,
                self._points,
                self._patch_bounds,
                self._cells,
                self._patch_cell_base,
                self._patch_cell_strides,
                self._patch_cell_upper,
                self._sums,
                self._delta,
            )
            return self._sums.copy(), self._delta.copy()
        u = self._u
        weighted = self._weighted
        many = len(self._candidate_slots) >= _SUBSET_FRACTION * u.shape[1]
        if not self._cull or (many and self._unchecked < _RECHECK_EVERY):
            self._unchecked += 1
            self._looked_up = self._sample_count
            np.fmax(self._penetration(u, self._full_bounds), 0.0, out=weighted[0])
        else:
            self._unchecked = 0
            moved = affine - self._reference
            rotation = moved[:, :, :3]
            translation = moved[:, :, 3]
            bound = np.sqrt(np.einsum("pij,pij->p", rotation, rotation)) * self._radius
            bound += np.sqrt(np.einsum("pi,pi->p", translation, translation))
            stale = np.flatnonzero(~(bound < self._move_limit))  # NaN (never looked up) is stale too
            if len(stale):
                flag = np.zeros(len(bound), dtype=bool)
                flag[stale] = True
                refresh = flag[self._sample_patch]
                slots = self._real_slots[self._candidate | refresh]
            else:
                slots = self._candidate_slots
            self._looked_up = len(slots)
            if len(slots) >= _SUBSET_FRACTION * u.shape[1]:
                np.fmax(self._penetration(u, self._full_bounds), 0.0, out=weighted[0])
            else:
                edges = np.searchsorted(slots, [[b.slot_start, b.slot_stop] for b in self._blocks])
                bounds = [(int(lo), int(hi), b) for (lo, hi), b in zip(edges, self._blocks, strict=True)]
                weighted[0] = 0.0
                weighted[0, slots] = np.fmax(self._penetration(np.take(u, slots, axis=1), bounds), 0.0)
            if len(stale):
                fresh = self._real_slots[refresh]
                self._candidate[refresh] = self._candidates(np.take(u, fresh, axis=1), fresh)
                self._candidate_slots = self._real_slots[self._candidate]
                self._reference[stale] = affine[stale]
        np.multiply(u, weighted[0], out=weighted[1:])
        npatch = len(self._slot_start)
        sums = np.zeros((13, npatch))
        sums[:4] = np.add.reduceat(weighted, self._slot_start, axis=1)
        delta = np.maximum.reduceat(weighted[0], self._slot_start)
        hit = np.flatnonzero(weighted[0] > 0.0)
        if len(hit):
            # unit gradients of the cells' trilinear distance at the penetrating slots
            unit = np.zeros((3, u.shape[1]))
            gradient = self._distance_gradients(u)[:, hit]
            unit[:, hit] = gradient / np.maximum(np.sqrt(np.einsum("kn,kn->n", gradient, gradient)), 1e-300)
            hit_patch = self._slot_patch[hit]
            for axis in range(3):
                sums[7 + axis] = np.bincount(hit_patch, weights=weighted[0, hit] * unit[axis, hit], minlength=npatch)
            for p, (lo, n) in enumerate(zip(self._slot_start, self._counts, strict=True)):
                # the first slot of the patch reaching its δ (the compiled loop keeps the first strict maximum)
                if delta[p] > 0.0 and n:
                    deepest = lo + int(np.argmax(weighted[0, lo : lo + n]))
                    sums[4:7, p] = u[:, deepest]
                    sums[10:13, p] = unit[:, deepest]
        return sums, delta

    def _distance_gradients(self, u: FloatArray) -> FloatArray:
        """(3, n) gradient of each slot's cell's trilinear distance at shifted indices ``u`` (3, n), per index unit
        (all slots, every grid block): the derivative of the interpolant :meth:`_penetration` evaluates."""
        row, frac = self._cell_rows(u, self._full_bounds)
        return cell_gradients(self._cells, row, frac)

    def _lumped(self, data: mujoco.MjData, affine: FloatArray) -> tuple[ContactResult, FloatArray]:
        sums, delta = self._lumped_lookup(affine)
        if self._compiled:
            return self._lumped_compiled(data, sums, delta)
        if not self._identity_order:
            sums, delta = sums[:, self._to_caller], delta[self._to_caller]
        contact = delta > 0.0
        if not contact.any():
            return self._empty_result(), np.zeros((self._nbody, 6))
        # From here on every patch at once, in the caller's order, vectors as (3, P) columns; patches out of
        # contact carry finite stand-ins (δ = 0 gives F = 0) and are masked at the end.
        nbody = self._nbody
        npatch = len(delta)
        index = sums[1:4] / np.maximum(sums[0], 1e-300) - 1.0  # penetration-weighted centroid, grid index
        deepest = sums[4:7] - 1.0  # the deepest sample, grid index
        mean_normal = sums[7:10]  # Σ w n̂: the force's direction (the centroid's gradient can point anywhere)
        mean_length = np.sqrt(np.einsum("kp,kp->p", mean_normal, mean_normal))
        local = np.empty((npatch, 3, 4))
        local[:, :, 0] = (index * self._caller_spacing + self._caller_origin).T
        local[:, :, 1] = (mean_normal / np.maximum(mean_length, 1e-300)).T
        local[:, :, 2] = (deepest * self._caller_spacing + self._caller_origin).T
        local[:, :, 3] = sums[10:13].T  # the deepest sample's unit normal
        body_b = self._caller_body_b
        world = np.matmul(data.xmat.reshape(-1, 3, 3)[body_b], local)
        point = world[:, :, 0] + data.xpos[body_b]
        normal = world[:, :, 1]
        deep_point = world[:, :, 2] + data.xpos[body_b]
        deep_normal = world[:, :, 3]

        # δ̇ of δ (the deepest sample's depth) = −n_d·(v_A − v_B)(p_d) at the deepest sample p_d, n_d the gradient
        # there (the centroid's normal velocity would read tangential sliding over a curved patch as δ̇), with
        # v(p) = v0 + ω × p, v0 = v − ω × subtree_com[root] per body (cvel is about the root's subtree COM);
        # n·(Δω × p) = Δω·(p × n). The force acts at the centroid along the mean normal; p × n gives its moments.
        cvel = data.cvel
        spin = cvel[:, :3].T
        crossed = _cross_columns(
            np.concatenate([spin, point.T, deep_point.T], axis=1),
            np.concatenate([data.subtree_com[self._rootid].T, normal.T, deep_normal.T], axis=1),
        )
        velocity = np.empty((6, nbody))
        np.subtract(cvel[:, 3:].T, crossed[:, :nbody], out=velocity[:3])
        velocity[3:] = spin
        arm = np.empty((6, npatch))  # [n; p × n]
        arm[:3] = normal.T
        arm[3:] = crossed[:, nbody : nbody + npatch]
        deep_arm = np.empty((6, npatch))
        deep_arm[:3] = deep_normal.T
        deep_arm[3:] = crossed[:, nbody + npatch :]
        rate = -np.einsum("kp,kp->p", deep_arm, velocity @ self._difference)
        k, e, B, dmax = self._caller_law
        force, slope, damping = _contact_law_arrays(delta, rate, k, e, B, dmax)

        wrench = self._caller_incidence @ (arm * force).T  # force and moment about the world origin
        wrench[:, 3:] -= _cross_columns(data.xipos.T, wrench[:, :3].T).T  # torque about each body's COM
        outside = np.where(contact, 0.0, np.nan)[:, None]
        result = ContactResult(
            names=self.names,
            penetration_m=delta,
            penetration_rate_m_s=rate * contact,
            force_N=force,
            point_m=point + outside,
            normal=normal + outside,
            stiffness_N_per_m=slope,
            damping_Ns_per_m=damping,
        )
        return result, wrench

    def _lumped_compiled(
        self, data: mujoco.MjData, sums: FloatArray, delta: FloatArray
    ) -> tuple[ContactResult, FloatArray]:
        """:meth:`_lumped` after the lookup, by the compiled kernel (``sim.contact._kernels.lumped_forces``)."""
        if not np.any(delta > 0.0):
            return self._empty_result(), np.zeros((self._nbody, 6))
        out = self._compiled_out
        wrench = np.zeros((self._nbody, 6))
        lumped_forces(
            sums,
            delta,
            self._order_i64,
            self._body_a_i64,
            self._body_b_i64,
            self._rootid_i64,
            self._patch_origin,
            self._patch_spacing,
            self._patch_grid_shape,
            self._patch_node_strides,
            self._patch_node_base,
            self._gradient_rows,
            self._law_c,
            data.xpos,
            data.xmat,
            data.xipos,
            data.cvel,
            data.subtree_com,
            out,
            wrench,
        )
        return self.result_from_table(out), wrench

    def result_from_table(self, out: FloatArray) -> ContactResult:
        """A :class:`ContactResult` (own copies) from the (P, 14) per-patch table ``lumped_forces`` writes."""
        return ContactResult(
            names=self.names,
            penetration_m=out[:, 0].copy(),
            penetration_rate_m_s=out[:, 1].copy(),
            force_N=out[:, 2].copy(),
            point_m=out[:, 3:6].copy(),
            normal=out[:, 6:9].copy(),
            stiffness_N_per_m=out[:, 9].copy(),
            damping_Ns_per_m=out[:, 10].copy(),
        )

    @property
    def fusable(self) -> bool:
        """Whether :meth:`kernel_tables` serves a compiled caller (lumped law, compiled lookup)."""
        return self._compiled

    @property
    def culls(self) -> bool:
        """Whether the lookup culls far samples (then ``kernel_tables`` carries the culling state)."""
        return self._cull

    def _culled_lookup_tables(self) -> tuple[Any, ...]:
        """The arguments of ``lumped_sums_culled`` after the affine maps: samples, grid tables, culling state (updated
        in place) and the sums it writes."""
        return (
            self._reference,
            self._radius,
            self._patch_move_limit,
            self._points,
            self._patch_bounds,
            self._cells,
            self._patch_cell_base,
            self._patch_cell_strides,
            self._patch_cell_upper,
            self._clearance,
            self._patch_node_base,
            self._patch_node_strides,
            self._patch_near_cells,
            self._patch_far_penetration,
            self._candidate,
            self._sums,
            self._delta,
        )

    def kernel_tables(self) -> tuple[object, ...]:
        """The arrays the compiled lumped evaluation reads and updates (``sim.model._forcefield_kernels``), in
        its order; the culling state in it is this model's own (updated in place by the caller)."""
        return (
            self._body_a_i64,
            self._body_b_i64,
            self._patch_inv_spacing,
            self._index_shift,
            self._affine_out,
            *self._culled_lookup_tables(),
            self._order_i64,
            self._rootid_i64,
            self._patch_origin,
            self._patch_spacing,
            self._patch_grid_shape,
            self._gradient_rows,
            self._law_c,
        )

    def record_external_evaluation(self, *, wrench: FloatArray, looked_up: int) -> None:
        """Book an evaluation a compiled caller made with :meth:`kernel_tables` and added to ``xfrc_applied``
        after resetting it (as ``forget_applied`` + ``apply``): wrench (nbody, 6), samples looked up."""
        self._applied = wrench
        self._looked_up = looked_up

    def _empty_result(self) -> ContactResult:
        npatch = len(self._body_a)
        zeros = np.zeros(npatch)
        nan3 = np.full((npatch, 3), np.nan)
        return ContactResult(
            names=self.names,
            penetration_m=zeros,
            penetration_rate_m_s=zeros.copy(),
            force_N=zeros.copy(),
            point_m=nan3,
            normal=nan3.copy(),
            stiffness_N_per_m=zeros.copy(),
            damping_Ns_per_m=zeros.copy(),
        )

    def _distributed(self, data: mujoco.MjData, Rb: FloatArray) -> tuple[ContactResult, FloatArray]:
        npatch = len(self._body_a)
        self._looked_up = self._sample_count
        penetration = self._penetration(self._u, self._full_bounds)[self._real_slots]
        u = np.take(self._u, self._real_slots, axis=1) - 1.0  # (3, N) grid indices, samples in order
        delta = np.maximum(np.maximum.reduceat(penetration, self._starts), 0.0)
        hit = np.flatnonzero(penetration > 0.0)
        weight = penetration[hit]
        hit_patch = self._sample_patch[hit]
        total = np.asarray(np.bincount(hit_patch, weights=weight, minlength=npatch), dtype=np.float64)
        contact = np.flatnonzero(total > 0.0)
        wrench = np.zeros((self._nbody, 6))
        if len(contact) == 0:
            result = replace(self._empty_result(), penetration_m=delta[self._to_caller])
            zeros = np.zeros(len(penetration))
            return self._with_samples(result, data, u, Rb, zeros, zeros.copy()), wrench

        u_hit = u[:, hit]
        gradient_b = self._gradient_columns(u_hit, self._order[hit_patch]).T
        unit_b = gradient_b / np.maximum(np.linalg.norm(gradient_b, axis=1), 1e-300)[:, None]
        x_b = u_hit.T * self._patch_spacing[hit_patch, None] + self._patch_origin[hit_patch]
        Rh = Rb[hit_patch]
        x_world = (Rh @ x_b[:, :, None])[:, :, 0] + data.xpos[self._body_b[hit_patch]]
        n_world = (Rh @ unit_b[:, :, None])[:, :, 0]
        sample_rate = -np.einsum("ni,ni->n", self._relative_velocity(data, hit_patch, x_world), n_world)
        k, e, B, dmax = self._law[hit_patch].T
        sample_force, sample_slope, sample_damping = _contact_law_arrays(weight, sample_rate, k, e, B, dmax)
        share = self._share[hit]
        sample_force, sample_slope, sample_damping = (
            sample_force * share,
            sample_slope * share,
            sample_damping * share,
        )

        def per_patch(values: FloatArray) -> FloatArray:
            return np.asarray(np.bincount(hit_patch, weights=values, minlength=npatch), dtype=np.float64)

        f_i = sample_force[:, None] * n_world
        resultant = np.column_stack([per_patch(f_i[:, axis]) for axis in range(3)])
        moment = np.column_stack([per_patch(c) for c in _cross(x_world, f_i).T])
        force = np.linalg.norm(resultant, axis=1)
        force_sum = per_patch(sample_force)
        rate = np.zeros(npatch)
        rate[contact] = per_patch(weight * sample_rate)[contact] / total[contact]
        point = np.full((npatch, 3), np.nan)
        normal = np.full((npatch, 3), np.nan)
        # Penetrating: penetration-weighted centroid and normal; loaded: centre of pressure and the
        # resultant's direction (the damper can cancel the spring while the bodies separate).
        for axis in range(3):
            point[contact, axis] = per_patch(weight * x_world[:, axis])[contact] / total[contact]
            normal[contact, axis] = per_patch(weight * n_world[:, axis])[contact]
        normal[contact] /= np.maximum(np.linalg.norm(normal[contact], axis=1), 1e-300)[:, None]
        loaded = np.flatnonzero(force > 0.0)
        for axis in range(3):
            point[loaded, axis] = per_patch(sample_force * x_world[:, axis])[loaded] / force_sum[loaded]
        normal[loaded] = resultant[loaded] / force[loaded, None]

        self._accumulate(wrench, data, np.arange(npatch), resultant, moment)
        result = self._result(delta, rate, force, point, normal, per_patch(sample_slope), per_patch(sample_damping))
        penetration_all = np.zeros(len(penetration))
        penetration_all[hit] = weight
        force_all = np.zeros(len(penetration))
        force_all[hit] = sample_force
        return self._with_samples(result, data, u, Rb, penetration_all, force_all), wrench

    def _gradient_columns(self, index: FloatArray, patch: IntArray | None = None) -> FloatArray:
        """(3, n) trilinear grid gradient (body B frame) at (3, n) grid indices of caller patches ``patch``
        (None: every patch, in order).

        Points are inside their grid (centroids and penetrating samples are); the cell is clipped anyway.
        """
        layout = self._gradient_layout if patch is None else self._gradient_layout[:, patch]
        offsets = self._corner_offsets if patch is None else self._corner_offsets[:, patch]
        cell = np.ones((4, index.shape[1]))  # row 3: multiplies the grid's node offset
        np.floor(index, out=cell[:3])
        clip_cells(cell[:3], layout[:3])
        fraction = index - cell[:3]
        node = np.einsum("kp,kp->p", cell, layout[3:7])
        values = np.take(self._gradient_nodes, node.astype(np.intp) + offsets, axis=1, mode="clip")  # (3, 8, n)
        g = np.empty((2, 3, index.shape[1]))
        g[1] = fraction
        np.subtract(1.0, fraction, out=g[0])
        weights = g[:, 0, None, None, :] * g[None, :, 1, None, :] * g[None, None, :, 2, :]  # (2, 2, 2, n)
        return np.asarray(np.einsum("cp,kcp->kp", weights.reshape(8, -1), values))

    def _relative_velocity(self, data: mujoco.MjData, patch: IntArray, point: FloatArray) -> FloatArray:
        """(n, 3) velocity of body A minus body B at world ``point`` (n, 3) for internal patches ``patch``.

        ``cvel`` = (ω, v) with v the velocity of the point at ``subtree_com`` of the body's root (MuJoCo's
        com-based velocity), so v(p) = v + ω × (p − subtree_com[root]).
        """
        cvel, com = data.cvel, data.subtree_com
        va = cvel[self._body_a[patch]]
        vb = cvel[self._body_b[patch]]
        arm_a = point - com[self._root_a[patch]]
        arm_b = point - com[self._root_b[patch]]
        return np.asarray(va[:, 3:] - vb[:, 3:] + _cross(va[:, :3], arm_a) - _cross(vb[:, :3], arm_b))

    def _accumulate(
        self,
        wrench: FloatArray,
        data: mujoco.MjData,
        patch: IntArray,
        force_a: FloatArray,
        moment_a: FloatArray,
    ) -> None:
        """Add +force on A and −force on B of internal patches ``patch`` to ``wrench`` (nbody, 6).

        ``moment_a`` is the moment of each force on A about the world origin (x × f), so a body's torque about
        its centre of mass is Σ moment − xipos × Σ force (the torque MuJoCo expects in ``xfrc_applied``).
        """
        incidence = self._incidence[:, patch]
        force = incidence @ force_a
        wrench[:, :3] += force
        wrench[:, 3:] += incidence @ moment_a - _cross(data.xipos, force)

    def _with_samples(
        self,
        result: ContactResult,
        data: mujoco.MjData,
        u: FloatArray,
        Rb: FloatArray,
        penetration: FloatArray,
        force: FloatArray,
    ) -> ContactResult:
        sp = self._sample_patch
        x_b = u.T * self._patch_spacing[sp, None] + self._patch_origin[sp]
        x_world = (Rb[sp] @ x_b[:, :, None])[:, :, 0] + data.xpos[self._body_b[sp]]
        return replace(
            result,
            sample_patch=self._order[sp],
            sample_penetration_m=penetration,
            sample_force_N=force,
            sample_point_m=x_world,
        )

    def _result(
        self,
        delta: FloatArray,
        rate: FloatArray,
        force: FloatArray,
        point: FloatArray,
        normal: FloatArray,
        slope: FloatArray,
        damping: FloatArray,
    ) -> ContactResult:
        arrays = (delta, rate, force, point, normal, slope, damping)
        if not self._identity_order:
            arrays = tuple(a[self._to_caller] for a in arrays)  # type: ignore[assignment]
        delta, rate, force, point, normal, slope, damping = arrays
        return ContactResult(
            names=self.names,
            penetration_m=delta,
            penetration_rate_m_s=rate,
            force_N=force,
            point_m=point,
            normal=normal,
            stiffness_N_per_m=slope,
            damping_Ns_per_m=damping,
        )


def culling_limits(*, grid: SignedDistanceGrid, margin_m: float | None) -> tuple[float, float]:
    """The exact culling's limits for one grid (``ContactModel``, and the meniscus element lookups).

    Returns:
        move limit (cells): a set of samples is looked up in full again once a sample may have moved this far
            (just under the margin, room for round-off in the bound); inf without culling.
        far penetration (m): a sample whose penetration was below it then — farther than L × that move from the
            surface, L the Lipschitz constant of the grid's trilinear field — cannot reach the surface before;
            −inf (no distance test) without culling or when the grid is not ≈ √3-Lipschitz (masked nodes at the
            large outside value).
    """
    if margin_m is None:
        return float(np.inf), float(-np.inf)
    move_cells = margin_m / grid.spacing_m * (1.0 - 1e-9) - 1e-6
    lipschitz = grid.lipschitz_constant()
    far = -(lipschitz * move_cells * grid.spacing_m + 1e-9) if lipschitz < 2.0 else -np.inf
    return float(move_cells), float(far)


def culling_reach_per_cell(*, grid: SignedDistanceGrid, margin_m: float | None) -> float:
    """L·h (m of distance per grid cell moved), L the Lipschitz constant of the grid's trilinear field: the most a
    sample's distance can change per cell it moves (the meniscus element lookups' per-sample culling bound,
    ``sim.contact._kernels.element_contacts``); inf (no distance culling) without culling or when the grid is not
    ≈ √3-Lipschitz, as :func:`culling_limits`."""
    if margin_m is None:
        return float(np.inf)
    lipschitz = grid.lipschitz_constant()
    return float(lipschitz * grid.spacing_m) if lipschitz < 2.0 else float(np.inf)


def _check_patch(patch: ContactPatch, *, grids: Mapping[str, SignedDistanceGrid], nbody: int) -> None:
    where = f"patch {patch.name!r}"
    points = np.asarray(patch.points_a_m)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"{where}: points_a_m must have shape (n >= 1, 3), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{where}: points_a_m must be finite")
    for field_name in ("body_a", "body_b"):
        body = getattr(patch, field_name)
        if not 0 <= body < nbody:
            raise ValueError(f"{where}: {field_name} must be a body id in [0, {nbody}), got {body!r}")
    if patch.body_a == patch.body_b:
        raise ValueError(f"{where}: body_a and body_b must differ, both are {patch.body_a}")
    if patch.grid not in grids:
        raise ValueError(f"{where}: grid {patch.grid!r} is not among the grids {sorted(grids)}")
    if patch.point_areas_m2 is not None:
        areas = np.asarray(patch.point_areas_m2, dtype=np.float64)
        valid = areas.shape == (len(points),) and bool(np.all(np.isfinite(areas)) and np.all(areas >= 0))
        if not valid or areas.sum() <= 0:
            raise ValueError(
                f"{where}: point_areas_m2 must be (n,) finite, >= 0, not all zero; got shape {areas.shape}"
            )
    # The evaluation uses the unchecked array law: check its parameters here, once.
    law = patch.law
    try:
        check_non_negative(law.stiffness_si, name="law stiffness")
        check_positive(law.exponent, name="law exponent")
        check_non_negative(law.damping_Ns_per_m, name="law damping_Ns_per_m")
        check_positive(law.d_max_m, name="law d_max_m")
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None


_EPSILON = np.zeros((3, 3, 3))
_EPSILON[0, 1, 2] = _EPSILON[1, 2, 0] = _EPSILON[2, 0, 1] = 1.0
_EPSILON[0, 2, 1] = _EPSILON[2, 1, 0] = _EPSILON[1, 0, 2] = -1.0
_LEVI_CIVITA = _EPSILON.reshape(3, 9)


def _cross_columns(a: FloatArray, b: FloatArray) -> FloatArray:
    """Column-wise a × b of (3, n) arrays: ε (3, 9) @ (a ⊗ b) (9, n), two calls for any n (the ±1 and 0 weights
    make it the usual a1 b2 − a2 b1, ... exactly)."""
    return np.asarray(_LEVI_CIVITA @ (a[:, None, :] * b[None, :, :]).reshape(9, -1))


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a × b of (n, 3) arrays (np.cross costs ~15 µs per call in moveaxis bookkeeping, measured)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a1 * b2 - a2 * b1
    out[:, 1] = a2 * b0 - a0 * b2
    out[:, 2] = a0 * b1 - a1 * b0
    return out
