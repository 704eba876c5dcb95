"""Spec + geometry → the quasi-static meniscus system (sim/model/meniscus_qs.py).

Division into elements (thesis §2.2.1), eq 2-1 links, two tension-only springs per horn to the tibia, the
transverse ligament between the anterior horns, and eq 2-3 contact of every element with the femoral and tibial
cartilage.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import NDArray

from schemas import units
from schemas.knee import KneeModelSpec
from sim.contact.sdf import SignedDistanceGrid
from sim.forces.field_link import FieldLinks
from sim.forces.link6 import link_coefficients
from sim.geometry.meniscus_division import divide_meniscus
from sim.geometry.meniscus_seating import seat_meniscus
from sim.geometry.parts import KneeGeometry
from sim.model.build import _link_matrix, _surface_samples
from sim.model.knee import MeniscusElementInfo, Side
from sim.model.meniscus_qs import ElementPatches, QuasiStaticMenisci, SpringSet

FloatArray = NDArray[np.float64]


def _face_samples(
    mesh: trimesh.Trimesh, *, count: int, keep: Callable[[FloatArray], NDArray[np.bool_]], seed: int
) -> FloatArray:
    """An element face's contact samples (n, 3) m: ``count`` evenly spread over the faces whose normals pass
    ``keep``, plus the face's outline at their spacing √(area / count).

    Why the outline: the lumped law's δ is the deepest penetration over the face, and on a face tilted against
    the surface (an element strip under the side of a condyle) the deepest point lies on the face's edge, which
    even samples miss by up to a spacing — an error of order spacing × tilt that shrinks only as 1/√count
    (*measured*, issue 10: 16 → 256 even samples alone raised the menisci's share of an 800 N compression of the
    default knee from 48.1 to 49.5 %, and the outline another 1 %). With the outline and its corners sampled, the
    rest is the interior error ~s²/8R (s the spacing, R the relative radius): 16 or 24 → 256 samples change the
    share and the TF forces by ≤ 1 % on the parametric and the Smith 2019 knee (docs/ARCHITECTURE.md §2, "Meniscus
    samples per element face").
    """
    pts, area = _surface_samples(mesh, count=count, keep=keep, seed=seed)
    if len(pts) == 0:
        return pts
    faces = np.flatnonzero(keep(np.asarray(mesh.face_normals)))
    sub = mesh.submesh([faces], append=True)
    assert isinstance(sub, trimesh.Trimesh)
    spacing = float(np.sqrt(area / count))
    edges = sub.edges_sorted
    boundary = edges[trimesh.grouping.group_rows(edges, require_count=1)]
    ring = []
    for chain in _edge_chains(boundary):
        line = np.asarray(sub.vertices)[chain]
        # corners (the outline turns by > 30°: where the strip's radial cuts meet its rims) are samples, the
        # stretches between them are resampled at the spacing (a corner is the deepest point under a condyle
        # beyond it)
        closed = chain[0] == chain[-1]
        ahead = np.diff(line, axis=0)
        ahead /= np.maximum(np.linalg.norm(ahead, axis=1), 1e-15)[:, None]
        turn = np.einsum("ij,ij->i", ahead[:-1], ahead[1:]) < np.cos(np.radians(30.0))
        cuts = [0, *(np.flatnonzero(turn) + 1).tolist(), len(line) - 1]
        if closed and turn.any():  # start the loop at a corner: its seam is then one too
            first = cuts[1]
            chain = [*chain[first:-1], *chain[:first], chain[first]]
            line = np.asarray(sub.vertices)[chain]
            cuts = [0, *[c - first for c in cuts[2:-1]], *[c + len(line) - 1 - first for c in cuts[:1]]]
            cuts = sorted({0, *cuts, len(line) - 1})
        for a, b in itertools.pairwise(cuts):
            piece = line[a : b + 1]
            arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(piece, axis=0), axis=1))]
            m = max(int(np.ceil(arc[-1] / spacing)), 1)
            at = np.arange(m) * arc[-1] / m  # the far end is the next piece's start (or, if open, added below)
            ring.append(np.stack([np.interp(at, arc, piece[:, i]) for i in range(3)], axis=1))
        if not closed:
            ring.append(line[-1:])
    return np.vstack([pts, *ring]) if ring else pts


def _edge_chains(edges: NDArray[np.int64]) -> list[list[int]]:
    """Vertex chains (closed loops repeat their first vertex) of a set of boundary edges (E, 2)."""
    adjacency: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        adjacency.setdefault(a, []).append(b)
        adjacency.setdefault(b, []).append(a)
    unused = {tuple(sorted(e)) for e in edges.tolist()}
    chains = []
    ends = [v for v, nb in adjacency.items() if len(nb) == 1]  # open chains start at an end
    for start in [*ends, *adjacency]:
        while any(tuple(sorted((start, nb))) in unused for nb in adjacency[start]):
            chain = [start]
            current = start
            while True:
                step = next((nb for nb in adjacency[current] if tuple(sorted((current, nb))) in unused), None)
                if step is None:
                    break
                unused.discard(tuple(sorted((current, step))))
                chain.append(step)
                current = step
            chains.append(chain)
    return chains


def _lift_rest_overlaps(
    *, local_m: FloatArray, com_m: FloatArray, grid: SignedDistanceGrid, tibia_in_target: FloatArray
) -> tuple[FloatArray, tuple[int, float]]:
    """Move contact samples that lie inside the target cartilage at rest onto its surface (along the distance
    gradient), so that no element starts in contact; returns the samples (S, 3) and (how many moved, deepest m)."""
    R, p = tibia_in_target[:3, :3], tibia_in_target[:3, 3]
    pts = com_m + local_m
    query = pts @ R.T + p
    d = grid.distance(query)
    inside = d < 0.0
    if not inside.any():
        return local_m, (0, 0.0)
    g = grid.gradient_at(grid.index_coordinates(query[inside]))
    g /= np.maximum(np.linalg.norm(g, axis=1), 1e-12)[:, None]
    out = local_m.copy()
    out[inside] += (-d[inside])[:, None] * (g @ R)  # gradient in the target frame → tibia frame
    return out, (int(inside.sum()), float(-d[inside].min()))


@dataclass(frozen=True)
class HornStrand:
    """One strand of a horn spring: end face point (about the element's rest COM) → tibial site (SI)."""

    label: str
    """``<spring>_<top|bottom|centre>``, e.g. ``1_top``."""
    local_m: FloatArray
    """(3,) attachment on the horn element, about its rest COM, tibia axes, m."""
    site_m: FloatArray
    """(3,) tibial insertion site, tibia frame, m."""
    stiffness_N_per_m: float
    rest_length_m: float
    """Distance at rest (zero load at the unloaded, MRI / generated position)."""


def horn_end_face(
    *, mesh: trimesh.Trimesh, com_m: FloatArray, neighbour_com_m: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The free end face of a horn element and its in-face axes.

    The face is the part of the element's surface farthest along the chain's outward tangent t (from the
    neighbour's COM to this one's, horizontal): vertices within the last quarter of the element's extent along t.

    Returns:
        centre (3,), t (3,) outward tangent, w (3,) across the width (horizontal, ⟂ t), half-extents (2,) of the
        face along w and z (10–90 % quantiles), m.
    """
    t = np.asarray(com_m, dtype=np.float64) - np.asarray(neighbour_com_m, dtype=np.float64)
    t[2] = 0.0
    t /= np.linalg.norm(t)
    w = np.cross(np.array([0.0, 0.0, 1.0]), t)
    v = np.asarray(mesh.vertices, dtype=np.float64) - com_m
    s = v @ t
    face = v[s >= s.max() - 0.25 * (s.max() - s.min())]
    a, z = face @ w, face[:, 2]
    centre = com_m + face.mean(axis=0)
    half = 0.5 * np.array([np.ptp(np.quantile(a, [0.1, 0.9])), np.ptp(np.quantile(z, [0.1, 0.9]))])
    return centre, t, w, half


HORN_FOOTPRINT_RADIUS_M = 3.0e-3
"""Radius over which a horn spring's tibial end is spread, m: meniscal root attachments are footprints of roughly
30–140 mm² (Johannsen et al. 2012, posterior roots; LaPrade et al. 2014, anterior roots), not points; 3 mm
(28 mm² per spring) stays within the smallest. *Measured* (end element alone, 0.2 % pretension): the weakest
direction, a swing about the insertion region, is held by 4–17 N/mm, four of the six by ≥ 99 N/mm (2 mm: 2–6 N/mm;
a footprint of one point per spring leaves it to the pretension)."""
STRANDS_PER_SPRING = 3


def horn_strands(
    *,
    mesh: trimesh.Trimesh,
    com_m: FloatArray,
    neighbour_com_m: FloatArray,
    sites_m: list[FloatArray],
    stiffness_N_per_m: float,
) -> list[HornStrand]:
    """Horn springs anchored so that they hold the horn in all six directions (thesis §2.2.4, 2 × 1000 N/mm).

    Two springs on the element's centre of mass (the first build) act as a pivot: whatever rotates the horn
    about its centre is resisted by nothing (*measured*: horn elements moved ~1 mm while their springs stretched
    < 1 µm). Any set of tension-only strands holds a rigid body in all six directions only if there are at least
    six with independent lines of action; strands meeting in one tibial point leave the rotation about it free.
    So each spring is three strands of a third of its stiffness: from three points of the end face (the spring's
    side of the face across its width w, top and bottom, and the face's centre) to three points of its tibial
    insertion footprint (radius ``HORN_FOOTPRINT_RADIUS_M`` about the site, on the disc normal to the spring),
    each turned 90° about the spring's axis from its face point — a helix, so the strands also resist twisting
    the horn about the spring (nearly parallel strands would not); the two springs wind in opposite senses.
    Each spring's total tensile stiffness stays the spec's; the rest lengths are the rest
    distances (zero load at the unloaded position).

    Args:
        mesh: the horn element's closed mesh, tibia frame, m.
        com_m, neighbour_com_m: (3,) rest COMs of the horn element and of its one neighbour, m.
        sites_m: one (3,) tibial insertion site per spring, tibia frame, m.
        stiffness_N_per_m: each spring's tensile stiffness, N/m.
    """
    centre, _, w, half = horn_end_face(mesh=mesh, com_m=com_m, neighbour_com_m=neighbour_com_m)
    z = np.array([0.0, 0.0, 1.0])
    n = len(sites_m)
    across = np.array([(np.asarray(p) - centre) @ w for p in sites_m])
    rank = np.argsort(np.argsort(across, kind="stable"), kind="stable")  # sites in order across the width
    out = []
    for j, site in enumerate(sites_m):
        side = 0.0 if n == 1 else -1.0 + 2.0 * rank[j] / (n - 1)
        face = (
            ("top", centre + side * half[0] * w + half[1] * z),
            ("bottom", centre + side * half[0] * w - half[1] * z),
            ("centre", centre - 0.5 * side * half[0] * w),
        )
        site = np.asarray(site, dtype=np.float64)
        middle = np.mean([p for _, p in face], axis=0)
        axis = (site - middle) / np.linalg.norm(site - middle)
        e1 = w - (w @ axis) * axis
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        turn = 0.5 * np.pi if j % 2 == 0 else -0.5 * np.pi  # opposite helices: one spring tightens either way
        for label, point in face:
            r = point - middle
            angle = np.arctan2(r @ e2, r @ e1) + turn
            foot = site + HORN_FOOTPRINT_RADIUS_M * (np.cos(angle) * e1 + np.sin(angle) * e2)
            rest = max(float(np.linalg.norm(foot - point)), 1e-4)
            out.append(
                HornStrand(
                    label=f"{j + 1}_{label}",
                    local_m=point - np.asarray(com_m),
                    site_m=foot,
                    stiffness_N_per_m=stiffness_N_per_m / STRANDS_PER_SPRING,
                    rest_length_m=rest,
                )
            )
    return out


@dataclass(frozen=True)
class LinkInfo:
    """One eq 2-1 link as built: what reporting needs to evaluate its load (SI, tibia frame at rest)."""

    side: Side
    index: int
    """Joins arc elements ``index`` and ``index + 1`` of ``side``."""
    chain: tuple[int, int]
    """Chain (solver) indices of the two elements (a, b)."""
    coefficients: FloatArray
    """(6, 12) C: [θ r z a b c] of b relative to a = C [u_a; u_b] (``sim.forces.link6.link_coefficients``)."""
    stiffness: FloatArray
    """(6, 6) K of eq 2-1, SI (N/m, N·m/rad)."""
    point_m: FloatArray
    """(3,) link point at rest, m."""
    frame: FloatArray
    """(3, 3) columns θ (towards b), r (outward), z, tibia frame."""


@dataclass
class BuiltMenisci:
    """The solver plus what reporting needs (element info in arc order, meshes in the tibia frame)."""

    system: QuasiStaticMenisci
    elements: dict[Side, list[MeniscusElementInfo]]
    meshes: dict[Side, list[trimesh.Trimesh]]
    links: list[LinkInfo] = field(default_factory=list)
    """Every eq 2-1 link, medial then lateral, in arc order."""
    centres_m: dict[Side, FloatArray] = field(default_factory=dict)
    """(3,) geometric centre of each meniscus (the division's; radial directions are taken from it)."""
    notes: list[str] = field(default_factory=list)
    """What the build did to the input geometry (the mesh knees' seating step)."""

    def link_loads(self, *, u: FloatArray) -> FloatArray:
        """(L, 6) eq 2-1 load [Fθ Fr Fz Tθ Tr Tz] of every link (N, N·m) for element displacements u (N, 6).

        Fθ > 0 is circumferential (hoop) tension: element b pulled back towards a. The solver's FIELD links
        (``QuasiStaticMenisci.link_loads``: eq 2-1 in element a's current frame, exact for large rotations), in the
        order of :attr:`links`.
        """
        return self.system.link_loads(u=np.asarray(u, dtype=np.float64))

    def link_load_series(self, *, u: FloatArray) -> FloatArray:
        """(T, L, 6) :meth:`link_loads` for displacements u (T, N, 6) of T samples."""
        u = np.asarray(u, dtype=np.float64)
        if not self.links:
            return np.zeros((len(u), 0, 6))
        return np.stack([self.link_loads(u=frame) for frame in u])


def build_quasi_static_menisci(
    *, spec: KneeModelSpec, geometry: KneeGeometry, grids: dict[str, SignedDistanceGrid]
) -> BuiltMenisci:
    """Divide both menisci and assemble their links, springs and contact samples in banded chain order."""
    msp = spec.meniscus
    divisions = {}
    order: list[tuple[Side, int]] = []
    notes: list[str] = []
    femur_in_tibia = None
    if geometry.source != "parametric":  # the parametric knee is generated seated
        femur_in_tibia = geometry.femur_cartilage.copy()
        femur_in_tibia.apply_transform(np.linalg.inv(np.asarray(geometry.tibia_pose_in_femur, dtype=np.float64)))
    for side, mesh in (("medial", geometry.medial_meniscus), ("lateral", geometry.lateral_meniscus)):
        side_spec = msp.medial if side == "medial" else msp.lateral
        if femur_in_tibia is not None:
            mesh, report = seat_meniscus(
                mesh=mesh,
                femur_cartilage=femur_in_tibia,
                tibia_cartilage=geometry.tibia_cartilage,
                fill_gap_max_m=units.mm_to_m(msp.seating_fill_max_mm),
            )
            notes.append(report.note(side))
        div = divide_meniscus(mesh=mesh, n_elements=side_spec.n_elements, density_kg_m3=msp.density_kg_m3)
        divisions[side] = div
        n = len(div.elements)
        first_anterior = div.elements[0].com_m[1] > div.elements[-1].com_m[1]
        # Chain order: medial posterior → anterior, then lateral anterior → posterior (transverse ligament adjacent).
        arc = list(range(n))
        want_anterior_last = side == "medial"
        if first_anterior == want_anterior_last:
            arc.reverse()
        order.extend((side, i) for i in arc)  # type: ignore[misc]
    position = {key: g for g, key in enumerate(order)}
    n_total = len(order)
    com = np.zeros((n_total, 3))
    elements: dict[Side, list[MeniscusElementInfo]] = {"medial": [], "lateral": []}
    meshes: dict[Side, list[trimesh.Trimesh]] = {"medial": [], "lateral": []}
    for side in ("medial", "lateral"):
        div = divisions[side]
        n = len(div.elements)
        first_anterior = div.elements[0].com_m[1] > div.elements[-1].com_m[1]
        for i, el in enumerate(div.elements):
            g = position[(side, i)]  # type: ignore[index]
            com[g] = el.com_m
            horn = ""
            if i in (0, n - 1):
                horn = "anterior" if (i == 0) == first_anterior else "posterior"
            elements[side].append(  # type: ignore[index]
                MeniscusElementInfo(
                    side=side,  # type: ignore[arg-type]
                    index=i,
                    name=f"{side}_meniscus_{i:02d}",
                    mass_kg=float(el.mass_kg),
                    com_tibia_m=np.asarray(el.com_m, dtype=np.float64),
                    horn=horn,  # type: ignore[arg-type]
                    chain_index=g,
                )
            )
            meshes[side].append(el.mesh)  # type: ignore[index]

    # eq 2-1 links as FIELD elements (marker J at element a's centre, I at element b's: sim.forces.field_link), and
    # their tangent at rest assembled into one symmetric matrix over all 6N coordinates (the iteration matrix).
    kl = np.zeros((6 * n_total, 6 * n_total))
    pairs, frames, matrices = [], [], []
    links: list[LinkInfo] = []
    for side in ("medial", "lateral"):
        div = divisions[side]
        K = _link_matrix((msp.medial if side == "medial" else msp.lateral).link)
        for i, link in enumerate(div.links):
            a, b = div.elements[i], div.elements[i + 1]
            C = link_coefficients(center_a=a.com_m, center_b=b.com_m, link_point=b.com_m, link_frame=link.frame)
            block = C.T @ K @ C
            ga, gb = position[(side, i)], position[(side, i + 1)]  # type: ignore[index]
            idx = np.r_[6 * ga : 6 * ga + 6, 6 * gb : 6 * gb + 6]
            kl[np.ix_(idx, idx)] += block
            pairs.append((ga, gb))
            frames.append(np.asarray(link.frame, dtype=np.float64))
            matrices.append(K)
            links.append(
                LinkInfo(
                    side=side,  # type: ignore[arg-type]
                    index=i,
                    chain=(ga, gb),
                    coefficients=C,
                    stiffness=np.asarray(K, dtype=np.float64),
                    point_m=np.asarray(link.point_m, dtype=np.float64),
                    frame=np.asarray(link.frame, dtype=np.float64),
                )
            )
    field_links = FieldLinks.between(com_m=com, pairs=pairs, frames=frames, stiffness=matrices)

    # Horn attachments: each of the thesis's springs (springs_per_horn, 1000 N/mm, tension only) runs from the
    # horn's end face to its tibial insertion footprint as three strands (see horn_strands).
    hs = msp.horn_attachments
    s_el, s_loc, s_anchor_el, s_anchor, s_k, s_l0, s_names = [], [], [], [], [], [], []
    s_c: list[float] = []  # each strand's damper: the spring's, shared as its stiffness is (thesis: 0.5 N·s/mm)
    spring_k = units.n_per_mm_to_n_per_m(hs.spring.stiffness_N_per_mm)
    spring_c = units.ns_per_mm_to_ns_per_m(hs.spring.damping_Ns_per_mm)
    for side in ("medial", "lateral"):
        infos = elements[side]  # type: ignore[index]
        for i, info in enumerate(infos):
            if not info.horn:
                continue
            neighbour = infos[1 if i == 0 else len(infos) - 2]
            sites = [
                np.asarray(geometry.landmarks[f"{side}_{info.horn}_horn_{min(j, 2)}"].position_m)
                for j in range(1, hs.springs_per_horn + 1)
            ]
            for strand in horn_strands(
                mesh=meshes[side][i],  # type: ignore[index]
                com_m=info.com_tibia_m,
                neighbour_com_m=neighbour.com_tibia_m,
                sites_m=sites,
                stiffness_N_per_m=units.n_per_mm_to_n_per_m(hs.spring.stiffness_N_per_mm),
            ):
                s_el.append(info.chain_index)
                s_loc.append(strand.local_m)
                s_anchor_el.append(-1)
                s_anchor.append(strand.site_m)
                s_k.append(strand.stiffness_N_per_m)
                s_c.append(spring_c * strand.stiffness_N_per_m / spring_k if spring_k > 0 else 0.0)
                s_l0.append(strand.rest_length_m)
                s_names.append(f"horn_{side}_{info.horn}_{strand.label}")
    tl = msp.transverse_ligament
    if tl is not None:
        ends = []
        for side in ("medial", "lateral"):
            horn_el = next(e for e in elements[side] if e.horn == "anterior")  # type: ignore[index]
            end = geometry.landmarks.get(f"transverse_ligament.{side}")
            offset = (np.asarray(end.position_m) - horn_el.com_tibia_m) if end is not None else np.zeros(3)
            ends.append((horn_el, offset))
        (ma, mloc), (la, lloc) = ends
        s_el.append(la.chain_index)
        s_loc.append(lloc)
        s_anchor_el.append(ma.chain_index)
        s_anchor.append(mloc)
        s_k.append(units.n_per_mm_to_n_per_m(tl.stiffness_N_per_mm))
        s_c.append(units.ns_per_mm_to_ns_per_m(tl.damping_Ns_per_mm))
        s_l0.append(float(np.linalg.norm((la.com_tibia_m + lloc) - (ma.com_tibia_m + mloc))))
        s_names.append("transverse_ligament")
    springs = SpringSet(
        element=np.array(s_el, dtype=np.int64),
        local_m=np.array(s_loc).reshape(-1, 3),
        anchor_element=np.array(s_anchor_el, dtype=np.int64),
        anchor_local_m=np.array(s_anchor).reshape(-1, 3),
        stiffness_N_per_m=np.array(s_k),
        rest_length_m=np.array(s_l0),
        names=s_names,
        damping_Ns_per_m=np.array(s_c),
    )

    # Contact samples: superior faces against the femoral cartilage, inferior against the tibial cartilage.
    law = spec.contact.meniscus
    k_si = units.contact_stiffness_to_si(k_N_per_mm_pow_e=law.stiffness_N_per_mm_pow_e, exponent=law.exponent)
    patches = []
    for target, on_femur, keep in (
        ("femur_cartilage", True, lambda nrm: nrm[:, 2] > 0.3),
        ("tibia_cartilage", False, lambda nrm: nrm[:, 2] < -0.3),
    ):
        el_idx: list[np.ndarray] = []
        local_pts: list[np.ndarray] = []
        for side in ("medial", "lateral"):
            for info, mesh in zip(elements[side], meshes[side], strict=True):  # type: ignore[index]
                pts = _face_samples(
                    mesh,
                    count=spec.contact.element_samples,
                    keep=keep,
                    seed=info.chain_index + (0 if on_femur else 500),
                )
                if len(pts) == 0:  # keep every element represented (reduceat needs one sample each)
                    pts = np.asarray(info.com_tibia_m)[None, :]
                el_idx.append(np.full(len(pts), info.chain_index))
                local_pts.append(pts - info.com_tibia_m)
        e = np.concatenate(el_idx)
        loc = np.concatenate(local_pts)
        sort = np.argsort(e, kind="stable")
        e, loc = e[sort], loc[sort]
        if femur_in_tibia is not None:  # mesh knees: the pre-load step's last part, at the samples
            loc, lifted = _lift_rest_overlaps(
                local_m=loc,
                com_m=com[e],
                grid=grids[target],
                tibia_in_target=np.asarray(geometry.tibia_pose_in_femur, dtype=np.float64) if on_femur else np.eye(4),
            )
            if lifted[0]:
                notes.append(
                    f"{lifted[0]} {target} contact samples overlapping at rest (deepest {lifted[1] * 1e3:.2f} mm, "
                    "overlaps the seating's vertical columns do not reach, e.g. against a condyle's wall) moved onto "
                    "the surface"
                )
        starts = np.searchsorted(e, np.arange(n_total))
        patches.append(
            ElementPatches(
                grid=grids[target],
                on_femur=on_femur,
                element=e,
                local_m=loc,
                starts=starts,
                stiffness=k_si,
                exponent=law.exponent,
                damping_Ns_per_m=units.ns_per_mm_to_ns_per_m(law.damping_Ns_per_mm),
                d_max_m=units.mm_to_m(law.d_max_mm),
            )
        )
    system = QuasiStaticMenisci(
        com_m=com,
        links=field_links,
        link_stiffness=kl,
        patches=patches,
        springs=springs,
        names=[f"{s}_{i:02d}" for s, i in order],
        tether_N_per_m=units.n_per_mm_to_n_per_m(spec.numerics.meniscus_tether_N_per_mm),
        tether_Nm_per_rad=units.nmm_per_rad_to_nm_per_rad(spec.numerics.meniscus_tether_Nmm_per_rad),
        timestep_s=units.ms_to_s(spec.numerics.timestep_ms),
        residual_limit_N=spec.numerics.meniscus_balance_N,
        min_damping=spec.numerics.meniscus_lm_damping_floor,
    )
    return BuiltMenisci(
        system=system,
        elements=elements,
        meshes=meshes,
        links=links,
        centres_m={side: np.asarray(divisions[side].centre_m, dtype=np.float64) for side in divisions},  # type: ignore[misc]
        notes=notes,
    )
