"""The laxity holds last until the tibia is still: checked on a synthetic exponential creep with a closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas import LaxitySpec
from sim.scenarios.laxity import STILL_WINDOW_S, _Tester


class _Creep(_Tester):
    """A tester whose tibia creeps along x as A (1 − exp(−t / τ)); stepping only advances the clock."""

    def __init__(self, *, scenario: LaxitySpec, amplitude_mm: float, tau_s: float) -> None:  # no knee needed
        self.sc = scenario
        self.dt = 1e-3
        self.t = 0.0
        self.amplitude_m = amplitude_mm * 1e-3
        self.tau_s = tau_s

    def step(self, *, seconds: float, **_: object) -> None:  # type: ignore[override]
        self.t += max(1, round(seconds / self.dt)) * self.dt

    def _tibia_pose(self) -> tuple[np.ndarray, np.ndarray]:
        x = self.amplitude_m * (1.0 - math.exp(-self.t / self.tau_s))
        return np.array([x, 0.0, 0.0]), np.eye(3)


def _expected_end_s(*, amplitude_mm: float, tau_s: float, rate_mm_per_s: float, min_s: float) -> float:
    """First window end t (windows of w from max(min_s − w, 0)) whose mean rate A (e^{−(t−w)/τ} − e^{−t/τ}) / w is
    at most the still rate: e^{−t/τ} = rate·w / (A (e^{w/τ} − 1))."""
    w = STILL_WINDOW_S
    t_star = -tau_s * math.log(rate_mm_per_s * w / (amplitude_mm * (math.exp(w / tau_s) - 1.0)))
    first = max(min_s - w, 0.0)
    return first + max(1, math.ceil((t_star - first) / w - 1e-9)) * w


@pytest.mark.parametrize(("amplitude_mm", "tau_s"), [(2.0, 0.5), (5.0, 1.2)])
def test_hold_ends_when_the_creep_rate_falls_below_the_still_rate(amplitude_mm: float, tau_s: float) -> None:
    sc = LaxitySpec(hold_time_s=0.3, max_hold_time_s=20.0, still_rate_mm_per_s=0.05)
    tester = _Creep(scenario=sc, amplitude_mm=amplitude_mm, tau_s=tau_s)
    held = tester.hold_until_still(min_s=sc.hold_time_s, test=None, load=0.0, stage="test")
    expected = _expected_end_s(amplitude_mm=amplitude_mm, tau_s=tau_s, rate_mm_per_s=0.05, min_s=0.3)
    assert held.still
    assert held.seconds == pytest.approx(expected, abs=2e-3)
    assert tester.t == pytest.approx(expected, abs=2e-3)
    assert held.rate_mm_per_s <= 0.05
    assert held.rate_deg_per_s == 0.0
    # the window before the last was still too fast: the hold did not stop early
    w = STILL_WINDOW_S
    before = amplitude_mm * (math.exp(-(held.seconds - 2 * w) / tau_s) - math.exp(-(held.seconds - w) / tau_s)) / w
    assert before > 0.05 or held.seconds <= 0.3 + 1e-9


def test_a_hold_that_never_gets_still_stops_at_the_maximum_and_says_so() -> None:
    sc = LaxitySpec(hold_time_s=0.3, max_hold_time_s=1.0, still_rate_mm_per_s=0.05)
    tester = _Creep(scenario=sc, amplitude_mm=50.0, tau_s=10.0)  # 5 mm/s at the start, 4.5 mm/s at 1 s
    held = tester.hold_until_still(min_s=sc.hold_time_s, test=None, load=0.0, stage="test")
    assert not held.still
    # windows end at 0.3, 0.5, 0.7, 0.9 s; one more would pass the 1 s maximum
    assert held.seconds == pytest.approx(0.9, abs=2e-3)
    assert held.rate_mm_per_s == pytest.approx(50.0 * (math.exp(-0.7 / 10.0) - math.exp(-0.9 / 10.0)) / 0.2, rel=1e-3)


def test_max_hold_shorter_than_the_minimum_is_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match="max_hold_time_s"):
        LaxitySpec(hold_time_s=2.0, max_hold_time_s=1.0)


def test_summary_ranges_are_loaded_to_loaded_and_ignore_the_neutral() -> None:
    """Internal rotation read from a neutral that crept to 4° and external from one at 12°: the per-test figures
    carry the neutral's drift, the loaded-to-loaded range does not."""
    from sim.scenarios.laxity import _summary

    def row(test: str, unloaded_rz: float, loaded_rz: float, loaded_ry: float = 0.0) -> dict[str, object]:
        return {
            "test": test,
            "flexion_deg": 30.0,
            "ap_translation_mm": 0.0,
            "varus_rotation_deg": loaded_ry,
            "internal_rotation_deg": loaded_rz - unloaded_rz,
            "loaded_kinematics": {"tibia_rz_deg": loaded_rz, "tibia_ry_deg": loaded_ry},
        }

    env = {
        "tests": [
            row("internal", 4.0, 19.0),
            row("external", 12.0, -16.0),
            row("varus", 0.0, 0.0, 3.0),
            row("valgus", 0.0, 0.0, -2.5),
        ]
    }
    summary = _summary(env)["30"]
    assert summary["internal_rotation_deg"] == pytest.approx(15.0)
    assert summary["external_rotation_deg"] == pytest.approx(28.0)
    assert summary["internal_external_range_deg"] == pytest.approx(35.0)
    assert summary["varus_valgus_range_deg"] == pytest.approx(5.5)
