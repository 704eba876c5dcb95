"""The contact samples of a meniscus element face find its deepest point (issue 10: no numerical knob sets the
answer). The lumped law's δ is the deepest penetration over the face; here a rigid sphere (a condyle, R = 25 mm)
presses on a flat 6 × 4 mm element face, and the closed form is R − the distance from the sphere's centre to the
nearest face point — on the face's edge when the centre lies beyond it (a strip under the side of a condyle)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from schemas import KneeModelSpec
from sim.model.meniscus_build import _face_samples

R = 0.025
HALF = np.array([0.003, 0.002])  # the face's half extents, m
TOP = 0.001  # the face's height (the element a 2 mm slab), m


def _element() -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=[2 * HALF[0], 2 * HALF[1], 2 * TOP])
    return trimesh.Trimesh(vertices=box.vertices, faces=box.faces).subdivide().subdivide()


def _force_error(points: np.ndarray) -> float:
    """The relative error of Σ δ^2.07 (the lumped law's force, summed) with δ = max over the samples against the
    closed form, over 63 sphere centres inside and beyond the face's edges and corners (the deepest point 0.5 mm
    into the sphere in every case) — as the elements of a compressed meniscus stand under a condyle."""
    sampled, exact = 0.0, 0.0
    for cx in np.linspace(-1.6, 1.6, 9) * HALF[0]:
        for cy in np.linspace(-1.6, 1.6, 7) * HALF[1]:
            nearest = np.clip([cx, cy], -HALF, HALF)
            depth = 0.0005
            gap = np.hypot(*(np.array([cx, cy]) - nearest))
            centre = np.array([cx, cy, TOP + np.sqrt((R - depth) ** 2 - gap**2)])
            sampled += float(np.max(R - np.linalg.norm(points - centre, axis=1))) ** 2.07
            exact += depth**2.07
    return sampled / exact - 1.0


def test_the_default_samples_find_the_deepest_point_of_an_element_face() -> None:
    """Σ force within 1 % of the closed form at the default count. *Measured*: −0.65 % (24 samples + the outline;
    16 + outline −1.5 %, 36 −0.6 %); the even samples alone (the former layout) −10.9 % at 16, −5.8 % at 24 and
    still −1.0 % at 256 (their error at the edges falls as the spacing, ~1/√count) — they fail."""
    count = KneeModelSpec().contact.element_samples
    points = _face_samples(_element(), count=count, keep=lambda n: n[:, 2] > 0.3, seed=0)
    assert np.allclose(points[:, 2], TOP)
    assert abs(_force_error(points)) <= 0.01


@pytest.mark.parametrize("count", [16, 36])
def test_the_outline_samples_lie_on_the_face_edge_at_the_even_spacing(count: int) -> None:
    """The outline: the rectangle's perimeter, its 4 corners included, at steps ≤ √(area / count) (none off the
    edge), after the ``count`` even samples."""
    points = _face_samples(_element(), count=count, keep=lambda n: n[:, 2] > 0.3, seed=0)
    edge = points[count:]
    on_edge = np.isclose(np.abs(edge[:, 0]), HALF[0]) | np.isclose(np.abs(edge[:, 1]), HALF[1])
    assert on_edge.all() and np.all(np.abs(edge[:, :2]) <= HALF + 1e-12)
    corners = np.array([[sx * HALF[0], sy * HALF[1]] for sx in (-1, 1) for sy in (-1, 1)])
    assert all(np.min(np.linalg.norm(edge[:, :2] - c, axis=1)) < 1e-12 for c in corners)
    spacing = np.sqrt(4 * HALF[0] * HALF[1] / count)
    steps = np.sort(np.linalg.norm(edge[:, None, :2] - edge[None, :, :2], axis=2), axis=1)[:, 1]
    assert steps.max() <= spacing + 1e-12
    assert len(edge) <= 4 * HALF.sum() / spacing + 8
