"""The multi-load-case field fit recovers planted link parameters from displacement fields the twin itself made
(an independent solve at known parameters), reports them as identified, and shows the one-case fit is not; the
mechanism ratio separates Table 3.1's near-mechanism from a chain stiff in bending."""

from __future__ import annotations

import numpy as np
import pytest

from sim.calibration.meniscus_field_fit import LoadCase, fit_link_field, from_coordinates, to_coordinates
from sim.calibration.meniscus_twin import QuasiStaticTwin
from tests.sim.calibration.conftest import ring_twin

PLANTED = np.array([400.0, 250.0, 300.0, 40.0, -30.0, 20.0, 9000.0, 3000.0, 6000.0])  # N/mm, N·mm/rad
TABLE_MEDIAL = np.array([320, 270, 330, 82.5, 82.5, 25, 25, 25, 22.5])


def _cases(twin: QuasiStaticTwin, params: np.ndarray) -> list[LoadCase]:
    g = twin.geometry
    radial = g.load_direction
    axis = np.array([0.0, 0.0, 1.0])
    out = []
    for name, d in (("radial", radial), ("vertical", -axis), ("circumferential", np.cross(axis, radial))):
        q = twin.solve_point_load(params, element=g.load_element, point_m=g.load_point_m, force_N=g.load_N * d)
        moved = twin.element_displacements(q)
        rot = moved[g.load_element, 3:]
        point = moved[g.load_element, :3] + np.cross(rot, g.load_point_m - g.elements[g.load_element].com_m)
        out.append(LoadCase(name, d, g.load_N, moved[:, :3], float(d @ point)))
    return out


def test_coordinates_round_trip() -> None:
    np.testing.assert_allclose(from_coordinates(to_coordinates(PLANTED)), PLANTED, rtol=1e-12)


def test_three_load_cases_recover_planted_parameters() -> None:
    twin = QuasiStaticTwin(ring_twin(n_elements=12))
    result = fit_link_field(twin=twin, cases=_cases(twin, PLANTED), initial=TABLE_MEDIAL)
    assert result.residual_nrms_percent < 1e-3
    for case in result.cases:
        assert abs(float(case["load_point_error_percent"])) < 1e-3
    # The torsional terms, which make or break the chain's bending, come back to 1 %.
    np.testing.assert_allclose(result.parameters[6:], PLANTED[6:], rtol=0.01)
    assert np.all(result.interval_95[:, 0] <= result.interval_95[:, 1])
    assert np.isfinite(result.condition_number) and result.condition_number > 1.0


def test_one_load_case_leaves_the_parameters_unidentified() -> None:
    twin = QuasiStaticTwin(ring_twin(n_elements=12))
    radial_only = _cases(twin, PLANTED)[:1]
    one = fit_link_field(twin=twin, cases=radial_only, initial=TABLE_MEDIAL)
    three = fit_link_field(twin=twin, cases=_cases(twin, PLANTED), initial=TABLE_MEDIAL)
    assert abs(float(one.cases[0]["load_point_error_percent"])) < 0.5  # the thesis's objective is met …
    assert one.condition_number > 10.0 * three.condition_number  # … but far less determined


def test_mechanism_ratio_flags_table_3_1() -> None:
    twin = QuasiStaticTwin(ring_twin(n_elements=12))
    assert twin.mechanism_ratio(TABLE_MEDIAL) < 0.05
    bending = PLANTED.copy()
    bending[6:] *= 10.0
    assert twin.mechanism_ratio(bending) > 0.1
    stiff = TABLE_MEDIAL.copy()
    stiff[6:] *= 1e6
    assert twin.mechanism_ratio(stiff) > 0.99  # rotations locked in effect


def test_mechanism_ratio_bound_holds_against_the_data() -> None:
    """Data planted from a softer chain than the bound allows: the bounded fit ends at the bound (the one-sided
    penalty outweighs the data), the unbounded one recovers the planted chain."""
    twin = QuasiStaticTwin(ring_twin(n_elements=12))
    planted_ratio = twin.mechanism_ratio(PLANTED)
    bound = 2.0 * planted_ratio
    cases = _cases(twin, PLANTED)
    free = fit_link_field(twin=twin, cases=cases, initial=TABLE_MEDIAL)
    bounded = fit_link_field(twin=twin, cases=cases, initial=TABLE_MEDIAL, min_mechanism_ratio=bound)
    assert twin.mechanism_ratio(free.parameters) == pytest.approx(planted_ratio, rel=0.01)
    assert bound * 0.98 <= twin.mechanism_ratio(bounded.parameters) <= bound * 1.05
    assert bounded.residual_nrms_percent > free.residual_nrms_percent  # the bound costs fit
    assert any("mechanism ratio bound" in note for note in bounded.notes)
