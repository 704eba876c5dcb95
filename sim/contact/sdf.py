"""Signed-distance grids of contact target surfaces (ARCHITECTURE §2 "Compliant contact").

MuJoCo convexifies mesh geoms, so the concave cartilage and meniscus contact of the thesis (eq 2-2/2-3) is
computed here: each target surface gets a regular grid of signed distances in its own body frame, looked up
trilinearly.

Sign convention: negative inside the body (behind an open surface), positive outside (on the side its faces
point to). Distances and coordinates are metres.

Closed meshes are signed by the generalised winding number; open surfaces (real cartilage meshes have a rim)
by the angle-weighted pseudonormal of consistently wound faces, and only inside a band: a point more than
``band_m`` (up to ``band_m`` + √3 grid cells) behind the surface, or whose closest surface point lies on the
rim (outside the surface's normal extrusion, beyond its edge), reads as not penetrating. Trilinear lookup
therefore shrinks an open surface by up to one grid cell at its rim.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.ndimage import map_coordinates

from sim.errors import GeometryError

__all__ = ["OUTSIDE_DISTANCE_M", "SignedDistanceGrid", "default_cache_dir"]

OUTSIDE_DISTANCE_M = 1.0
"""Distance reported outside the grid and outside an open surface's band (m): far from any contact."""

_FORMAT_VERSION = 1
"""Bump when the grid construction changes, so stale cache files are not reused."""
_RIM_BARYCENTRIC_TOL = 1e-7
"""A closest point whose barycentric coordinate is below this lies on an edge/vertex of its face."""

FloatArray = NDArray[np.float64]


def default_cache_dir() -> Path:
    """``$KNEESIM_CACHE_DIR/sdf`` when that variable is set, else ``~/.cache/kneesim/sdf``."""
    root = os.environ.get("KNEESIM_CACHE_DIR")
    return Path(root) / "sdf" if root else Path.home() / ".cache" / "kneesim" / "sdf"


@dataclass(frozen=True, eq=False)
class SignedDistanceGrid:
    """Signed distance to one surface on a regular grid in the surface's body frame.

    Node ``(i, j, l)`` sits at ``origin_m + spacing_m * (i, j, l)``.

    Attributes:
        origin_m: (3,) position of node (0, 0, 0) in the body frame, m.
        spacing_m: grid spacing, m.
        distance_m: (nx, ny, nz) signed distance at the nodes, m; negative inside / behind the surface,
            ``OUTSIDE_DISTANCE_M`` where masked (open surface: behind the band or beyond the rim).
        gradient: (3, nx, ny, nz) gradient of the unmasked signed distance (``np.gradient``), dimensionless,
            ≈ unit length; points out of the body (to the side the faces point to).
        band_m: half-width of the band kept around an open surface, m; ``None`` for a closed mesh.
        is_open: True when the mesh has boundary edges.
        key: hex digest identifying mesh and parameters (the cache key).
    """

    origin_m: FloatArray
    spacing_m: float
    distance_m: FloatArray
    gradient: FloatArray
    band_m: float | None
    is_open: bool
    key: str

    @property
    def shape(self) -> tuple[int, int, int]:
        """Number of nodes per axis (nx, ny, nz)."""
        nx, ny, nz = self.distance_m.shape
        return (nx, ny, nz)

    @classmethod
    def from_mesh(
        cls,
        *,
        mesh: trimesh.Trimesh,
        spacing_m: float = 1e-3,
        padding_m: float = 5e-3,
        band_m: float | None = 5e-3,
        flip: bool = False,
        cache_dir: Path | str | None = None,
        use_cache: bool = True,
        name: str = "mesh",
    ) -> SignedDistanceGrid:
        """Build (or load from the disk cache) the grid of ``mesh`` over its bounding box plus ``padding_m``.

        Args:
            mesh: the target surface in its body frame, metres. Stored facet normals are ignored; normals
                follow
                the vertex order, made consistent with trimesh (closed meshes are also turned outward).
            spacing_m: grid spacing, m (1 mm measured adequate: 374k nodes around the Smith 2019 femur
                cartilage).
            padding_m: margin added to the bounding box on every side, m.
            band_m: for an open surface, the half-width of the band kept (nodes farther behind the surface
                read
                ``OUTSIDE_DISTANCE_M``); ignored for closed meshes (signed everywhere). Must be set for open
                ones.
            flip: reverse the face orientation first (for a surface whose faces point into the body).
            cache_dir: where ``.npz`` grids are cached; default ``default_cache_dir()``.
            use_cache: read and write the cache.
            name: what error messages call the mesh.

        Raises:
            GeometryError: empty/degenerate mesh, inconsistent winding that cannot be fixed, no band for an
                open
                surface.
            ValueError: non-positive spacing or negative padding.
        """
        if not spacing_m > 0.0:
            raise ValueError(f"spacing_m must be > 0, got {spacing_m!r}")
        if not padding_m >= 0.0:
            raise ValueError(f"padding_m must be >= 0, got {padding_m!r}")
        vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        if len(faces) == 0 or not np.all(np.isfinite(vertices)):
            raise GeometryError(part=name, problem="mesh has no faces or non-finite vertices")
        params = {"spacing_m": spacing_m, "padding_m": padding_m, "band_m": band_m, "flip": flip}
        key = _cache_key(vertices, faces, params)
        directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        path = directory / f"{key}.npz"
        if use_cache:
            cached = _load(path, key)
            if cached is not None:
                return cached
        grid = _build(
            vertices,
            faces,
            spacing_m=spacing_m,
            padding_m=padding_m,
            band_m=band_m,
            flip=flip,
            key=key,
            name=name,
        )
        if use_cache:
            _save_atomically(grid, path)
        return grid

    def index_coordinates(self, points_m: FloatArray) -> FloatArray:
        """(n, 3) points in the body frame, m → (3, n) fractional node indices (the layout map_coordinates
        wants)."""
        return np.ascontiguousarray(((points_m - self.origin_m) / self.spacing_m).T)

    def distance(self, points_m: FloatArray) -> FloatArray:
        """Trilinear signed distance at (n, 3) body-frame points, m → (n,) m (``OUTSIDE_DISTANCE_M``
        off-grid)."""
        points = _check_points(points_m)
        return self.distance_at(self.index_coordinates(points))

    def distance_at(self, coordinates: FloatArray) -> FloatArray:
        """Trilinear signed distance at (3, n) fractional node indices → (n,) m."""
        return map_coordinates(
            self.distance_m, coordinates, order=1, mode="constant", cval=OUTSIDE_DISTANCE_M, prefilter=False
        )

    def lipschitz_constant(self) -> float:
        """Lipschitz constant (m/m) of the trilinear distance field: each gradient component within a cell is a
        bilinear mix of that axis's node differences / h, so |∇| ≤ ‖(max |Δ_x|, max |Δ_y|, max |Δ_z|)‖ / h (√3 for
        an exact distance field; masked nodes at ``OUTSIDE_DISTANCE_M`` make it large)."""
        d = np.asarray(self.distance_m, dtype=np.float64)
        steps = [float(np.abs(np.diff(d, axis=axis)).max()) if d.shape[axis] > 1 else 0.0 for axis in range(3)]
        return float(np.sqrt(np.sum(np.square(steps)))) / float(self.spacing_m)

    def gradient_at(self, coordinates: FloatArray) -> FloatArray:
        """Trilinear distance gradient at (3, n) fractional node indices → (n, 3), zero off-grid (not
        normalised)."""
        out = np.empty((coordinates.shape[1], 3))
        for axis in range(3):
            out[:, axis] = map_coordinates(
                self.gradient[axis], coordinates, order=1, mode="constant", cval=0.0, prefilter=False
            )
        return out

    def sample(self, points_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Signed distance and its gradient at (n, 3) body-frame points, m.

        Returns:
            distance: (n,) m, negative inside / behind the surface, ``OUTSIDE_DISTANCE_M`` off-grid or masked.
            gradient: (n, 3) dimensionless, ≈ unit, pointing out of the body, in the body frame; zero
                off-grid.
        """
        points = _check_points(points_m)
        coordinates = self.index_coordinates(points)
        return self.distance_at(coordinates), self.gradient_at(coordinates)


def _check_points(points_m: FloatArray) -> FloatArray:
    points = np.asarray(points_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_m must have shape (n, 3), got {points.shape}")
    return points


def _cache_key(vertices: FloatArray, faces: NDArray[np.int64], params: Mapping[str, object]) -> str:
    digest = hashlib.sha256()
    digest.update(vertices.tobytes())
    digest.update(faces.tobytes())
    digest.update(json.dumps({**params, "version": _FORMAT_VERSION}, sort_keys=True).encode())
    return digest.hexdigest()[:32]


def _prepared_mesh(
    vertices: FloatArray, faces: NDArray[np.int64], *, flip: bool, name: str
) -> trimesh.Trimesh:
    # process=True merges the duplicated vertices of STL triangle soups so neighbours share edges; stored
    # facet
    # normals are not passed on (the Smith 2019 femur cartilage's are wrong: median dot with the winding 0.3).
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0 or mesh.area <= 0.0:
        raise GeometryError(part=name, problem="mesh has zero area")
    trimesh.repair.fix_winding(mesh)
    if not mesh.is_winding_consistent:
        raise GeometryError(part=name, problem="face winding is inconsistent and could not be fixed")
    if mesh.is_watertight:
        trimesh.repair.fix_inversion(mesh)
    if flip:
        mesh.invert()
    return mesh


def _build(
    vertices: FloatArray,
    faces: NDArray[np.int64],
    *,
    spacing_m: float,
    padding_m: float,
    band_m: float | None,
    flip: bool,
    key: str,
    name: str,
) -> SignedDistanceGrid:
    mesh = _prepared_mesh(vertices, faces, flip=flip, name=name)
    is_open = not mesh.is_watertight
    if is_open and (band_m is None or not band_m > 0.0):
        raise GeometryError(part=name, problem=f"open surface needs a band_m > 0, got {band_m!r}")
    V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    low = V.min(axis=0) - padding_m
    counts = np.ceil((V.max(axis=0) + padding_m - low) / spacing_m).astype(int) + 1
    axes = [low[i] + spacing_m * np.arange(counts[i]) for i in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    if not is_open:
        signed, _, _, _ = igl.signed_distance(
            nodes, V, F, sign_type=igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_WINDING_NUMBER
        )
        raw = signed
        masked = signed.copy()
    else:
        assert band_m is not None
        # Nodes are kept to √3 h past the band so every grid cell holding a point within the band has all its
        # corners (1-Lipschitz distance), and queried one more cell out for np.gradient. Bounding the query is
        # ~4x faster (measured on the femur cartilage); libigl returns NaN beyond the bounds.
        keep = band_m + np.sqrt(3.0) * spacing_m
        bound = keep + 1.5 * spacing_m
        signed, facet, closest, _ = igl.signed_distance(
            nodes,
            V,
            F,
            sign_type=igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_PSEUDONORMAL,
            lower_bound=-bound,
            upper_bound=bound,
        )
        known = np.isfinite(signed)
        raw = np.where(known, signed, bound)
        on_rim = np.zeros(len(nodes), dtype=bool)
        on_rim[known] = _closest_point_on_rim(mesh, facet[known], closest[known])
        masked = np.where(on_rim, np.abs(raw), raw)
        masked[~known | (masked < -keep)] = OUTSIDE_DISTANCE_M

    shape = tuple(int(c) for c in counts)
    raw_grid = raw.reshape(shape)
    gradient = np.stack(np.gradient(raw_grid, spacing_m), axis=0)
    return SignedDistanceGrid(
        origin_m=low,
        spacing_m=float(spacing_m),
        distance_m=np.ascontiguousarray(masked.reshape(shape)),
        gradient=np.ascontiguousarray(gradient),
        band_m=float(band_m) if is_open and band_m is not None else None,
        is_open=is_open,
        key=key,
    )


def _closest_point_on_rim(
    mesh: trimesh.Trimesh, facet: NDArray[np.int64], closest: FloatArray
) -> NDArray[np.bool_]:
    """True where the closest surface point lies on a boundary edge or boundary vertex of the open mesh."""
    edges = np.sort(mesh.edges, axis=1)
    unique_edges, inverse, edge_count = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    boundary_edge = (edge_count == 1)[inverse.ravel()].reshape(-1, 3)  # mesh.edges: face k → rows 3k..3k+2
    boundary_vertices = np.zeros(len(mesh.vertices), dtype=bool)
    boundary_vertices[unique_edges[edge_count == 1].ravel()] = True
    # trimesh's edge j of face (v0, v1, v2) is (v_j, v_{j+1}); the vertex opposite it is v_{j+2}.
    edge_of_opposite = boundary_edge[:, [1, 2, 0]]  # column k: is the edge opposite vertex k a boundary edge
    vertex_on_boundary = boundary_vertices[mesh.faces]

    barycentric = trimesh.triangles.points_to_barycentric(mesh.triangles[facet], closest)
    on_edge = (barycentric < _RIM_BARYCENTRIC_TOL) & edge_of_opposite[facet]
    at_vertex = (barycentric > 1.0 - _RIM_BARYCENTRIC_TOL) & vertex_on_boundary[facet]
    result: NDArray[np.bool_] = np.any(on_edge | at_vertex, axis=1)
    return result


def _save_atomically(grid: SignedDistanceGrid, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(
                handle,
                origin_m=grid.origin_m,
                distance_m=grid.distance_m,
                gradient=grid.gradient,
                spacing_m=np.float64(grid.spacing_m),
                band_m=np.float64(np.nan if grid.band_m is None else grid.band_m),
                is_open=np.bool_(grid.is_open),
                key=np.str_(grid.key),
            )
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _load(path: Path, key: str) -> SignedDistanceGrid | None:
    """The cached grid, or None when absent, unreadable or for another key (then it is rebuilt)."""
    try:
        with np.load(path, allow_pickle=False) as stored:
            if str(stored["key"]) != key:
                return None
            band = float(stored["band_m"])
            distance = np.ascontiguousarray(stored["distance_m"], dtype=np.float64)
            gradient = np.ascontiguousarray(stored["gradient"], dtype=np.float64)
            origin = np.asarray(stored["origin_m"], dtype=np.float64)
            if distance.ndim != 3 or gradient.shape != (3, *distance.shape) or origin.shape != (3,):
                return None
            return SignedDistanceGrid(
                origin_m=origin,
                spacing_m=float(stored["spacing_m"]),
                distance_m=distance,
                gradient=gradient,
                band_m=None if np.isnan(band) else band,
                is_open=bool(stored["is_open"]),
                key=key,
            )
    except (OSError, KeyError, ValueError, EOFError):
        return None
