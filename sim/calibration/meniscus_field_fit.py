"""Fit of the nine eq 2-1 link parameters to the FE displacement *field* under several load cases (beyond the
thesis's fit, §2.2.1).

The thesis matched one number — the load-point displacement along a radial 100 N pull — with nine parameters, so
the parameters are not identified (a one-dimensional family fits equally well) and the torsional ones, which the
radial pull hardly engages when the chain is stiff in bending, may come out anywhere; with Table 3.1's T the
chain is a near-mechanism (``sim.calibration.chain_stiffness``). Here every free element's FE displacement (the
mean FE vertex displacement of its angular span, ``MeniscusCase.fe_element_displacement_m``) is matched under
three load cases at the same peripheral point — the thesis's radial pull, a vertical (inferior) push and a
circumferential pull — together with each case's load-point displacement along its force.

Parametrisation (so every trial matrix is admissible): x = [ln K_θ, ln K_r, ln K_z, ρ_θr, ρ_θz, ρ_rz, ln T_θ,
ln T_r, ln T_z] with K_ij = ρ_ij √(K_i K_j), |ρ| ≤ 0.9. Bounded least squares (scipy, trust-region reflective) on
the linear quasi-static twin (``QuasiStaticTwin``, FIELD link at small displacement), residuals of each case
scaled by that case's largest FE element displacement so the cases weigh alike.

Identification: at the optimum the Jacobian J of the scaled residuals in x gives the condition number of JᵀJ's
square root (ratio of J's extreme singular values) and the covariance s² (JᵀJ)⁻¹ with s² the residual variance;
the report gives each parameter's 95 % interval (a multiplicative factor for the log-parametrised ones).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from sim.calibration.meniscus_case import FESettings, MeniscusCase, solve_fe_reference
from sim.calibration.meniscus_twin import QuasiStaticTwin, point_jacobian
from sim.calibration.parameters import LINK_PARAMETERS, is_positive_definite

FloatArray = NDArray[np.float64]

__all__ = [
    "FieldFitResult",
    "LoadCase",
    "field_load_cases",
    "fit_link_field",
    "from_coordinates",
    "to_coordinates",
]

_RHO_MAX = 0.9
_MECHANISM_WEIGHT = 3.0
_LOG = np.array([0, 1, 2, 6, 7, 8])
_RHO = np.array([3, 4, 5])
_PAIRS = ((0, 1), (0, 2), (1, 2))  # K_θr, K_θz, K_rz join these diagonal entries


@dataclass(frozen=True)
class LoadCase:
    """One FE load case of the calibration geometry.

    Attributes:
        name: "radial" (the thesis's), "vertical" or "circumferential".
        direction: (3,) unit force direction, tibia frame.
        load_N: force at the end of the ramp, N.
        element_displacement_m: (n, 3) FE mean displacement of every element's span, m (fixed horns ≈ 0).
        load_point_displacement_m: FE load-point displacement along ``direction``, m.
    """

    name: str
    direction: FloatArray
    load_N: float
    element_displacement_m: FloatArray
    load_point_displacement_m: float


@dataclass
class FieldFitResult:
    """Fitted parameters (thesis units, ``LINK_PARAMETERS`` order) and how well they are determined.

    Attributes:
        parameters: (9,) K (N/mm) and T (N·mm/rad).
        cases: per load case: RMS (mm) and NRMS (% of the FE range) of the element displacements, and the
            load-point displacement of FE and twin (mm) with their difference (%).
        condition_number: ratio of the largest to the smallest singular value of the scaled-residual Jacobian in
            the fit coordinates.
        interval_95: (9, 2) 95 % interval of each parameter, thesis units.
        relative_std: (9,) standard deviation relative to the value (log-parametrised: σ of ln p).
        residual_nrms_percent: RMS of all scaled residuals × 100.
        notes: how the fit ran.
    """

    parameters: FloatArray
    cases: list[dict[str, float | str]]
    condition_number: float
    interval_95: FloatArray
    relative_std: FloatArray
    residual_nrms_percent: float
    notes: list[str] = field(default_factory=list)

    def table(self) -> list[dict[str, float | str]]:
        """One row per parameter: name, value, 95 % interval (thesis units), relative σ."""
        return [
            {
                "parameter": name,
                "value": float(self.parameters[i]),
                "low_95": float(self.interval_95[i, 0]),
                "high_95": float(self.interval_95[i, 1]),
                "relative_std": float(self.relative_std[i]),
            }
            for i, name in enumerate(LINK_PARAMETERS)
        ]


def to_coordinates(params: Sequence[float] | FloatArray) -> FloatArray:
    """(9,) thesis-unit parameters → fit coordinates x (logs of the stiffnesses, coupling ratios ρ)."""
    p = np.asarray(params, dtype=float).reshape(9)
    x = np.empty(9)
    x[_LOG] = np.log(p[_LOG])
    for slot, (i, j) in zip(_RHO, _PAIRS, strict=True):
        x[slot] = np.clip(p[slot] / np.sqrt(p[i] * p[j]), -_RHO_MAX, _RHO_MAX)
    return x


def from_coordinates(x: FloatArray) -> FloatArray:
    """Fit coordinates x (9,) → thesis-unit parameters (9,)."""
    p = np.empty(9)
    p[_LOG] = np.exp(x[_LOG])
    for slot, (i, j) in zip(_RHO, _PAIRS, strict=True):
        p[slot] = x[slot] * np.sqrt(p[i] * p[j])
    return p


def field_load_cases(*, case: MeniscusCase, settings: FESettings | None = None) -> list[LoadCase]:
    """The three FE load cases at the case's peripheral load point: its radial pull (the thesis's; reused when
    ``case.fe`` is solved), an inferior push (−axis) and a circumferential pull (axis × radial)."""
    g = case.twin
    radial = np.asarray(g.load_direction, dtype=float)
    axis = np.asarray(case.axis, dtype=float)
    circumferential = np.cross(axis, radial)
    circumferential /= np.linalg.norm(circumferential)
    out = []
    for name, direction in (("radial", radial), ("vertical", -axis), ("circumferential", circumferential)):
        solved = case if (name == "radial" and case.fe is not None) else None
        if solved is None:
            loaded = replace(case, twin=replace(g, load_direction=direction))
            solved = solve_fe_reference(case=loaded, settings=settings)
        assert solved.fe is not None
        out.append(
            LoadCase(
                name=name,
                direction=direction,
                load_N=float(g.load_N),
                element_displacement_m=solved.fe_element_displacement_m(),
                load_point_displacement_m=float(solved.fe.peak_displacement_m),
            )
        )
    return out


def fit_link_field(
    *,
    twin: QuasiStaticTwin,
    cases: Sequence[LoadCase],
    initial: Sequence[float] | FloatArray,
    load_point_weight: float = 3.0,
    thesis_case_weight: float = 10.0,
    prior_decades: float = 3.0,
    min_mechanism_ratio: float = 0.0,
) -> FieldFitResult:
    """Least-squares fit of the nine parameters to the FE element displacements of ``cases``.

    Args:
        twin: the quasi-static twin of the case's geometry (its load element and point are used for every case).
        cases: FE load cases (:func:`field_load_cases`), at least one.
        initial: (9,) starting parameters, thesis units (e.g. Table 3.1 or the DOE's optimum).
        load_point_weight: weight of each case's load-point displacement residual relative to one element
            component.
        thesis_case_weight: the same weight for the first case (the thesis's radial pull: its load-point
            displacement is what Table 3.1 matched, and what the shipped links must reproduce within 5 %).
        prior_decades: a weak pull of every coordinate towards the start (one residual per coordinate, 1e-3 at
            this many decades away, against ~1e-2 per data residual): parameters the data determine are not moved by
            it, the ones they leave undetermined stay near the start instead of drifting to a bound. The reported
            intervals come from the data residuals alone.
        min_mechanism_ratio: a design bound on :meth:`QuasiStaticTwin.mechanism_ratio` of the result (0: none).
            The element displacements of three load cases fix the chain's stiff modes but leave its softest
            rotation mode loosely determined (the default medial chain fits at 0.096); the bound keeps the shipped
            chain from being a near-mechanism (issue 10: ≥ 0.1) by a one-sided penalty residual,
            ``_MECHANISM_WEIGHT × (bound − ratio) / bound`` while the ratio is below it, which outweighs the data
            residuals (≈ 1e-2 each) at a shortfall of a fraction of a percent. Not part of the reported
            identification (the intervals come from the data residuals alone).
    """
    if not cases:
        raise ValueError("fit_link_field needs at least one load case")
    g = twin.geometry
    free = np.array(g.free_elements)
    scales = [max(float(np.max(np.abs(c.element_displacement_m[free]))), 1e-12) for c in cases]
    point = point_jacobian(com_m=g.elements[g.load_element].com_m, point_m=g.load_point_m)  # (3, 6)

    def predict(p: FloatArray) -> list[tuple[FloatArray, float]]:
        """Per case: element COM translations (n, 3) m and the load-point displacement along the force, m."""
        out = []
        for c in cases:
            q = twin.solve_point_load(p, element=g.load_element, point_m=g.load_point_m, force_N=c.load_N * c.direction)
            moved = twin.element_displacements(q)
            out.append((moved[:, :3], float(c.direction @ (point @ moved[g.load_element]))))
        return out

    weights = [thesis_case_weight] + [load_point_weight] * (len(cases) - 1)
    n_data = sum(3 * len(free) + 1 for _ in cases)

    def residual(x: FloatArray) -> FloatArray:
        p = from_coordinates(x)
        if not is_positive_definite(p):
            return np.full(n_data, 1e3)
        parts = []
        for c, scale, weight, (translations, along) in zip(cases, scales, weights, predict(p), strict=True):
            parts.append(((translations[free] - c.element_displacement_m[free]) / scale).ravel())
            parts.append(np.array([weight * (along - c.load_point_displacement_m) / scale]))
        return np.concatenate(parts)

    x0 = _best_scaled_start(residual, to_coordinates(initial))
    prior_scale = np.where(np.isin(np.arange(9), _LOG), prior_decades * np.log(10.0), 1.0)
    # Weak: 1e-3 per coordinate against data residuals of ~1e-2 each (scaled displacement errors of ~1 %).
    prior_weight = 1e-3

    def mechanism_shortfall(x: FloatArray) -> FloatArray:
        if min_mechanism_ratio <= 0.0:
            return np.zeros(0)
        p = from_coordinates(x)
        ratio = twin.mechanism_ratio(p) if is_positive_definite(p) else 0.0
        return np.array([_MECHANISM_WEIGHT * max(0.0, min_mechanism_ratio - ratio) / min_mechanism_ratio])

    def objective(x: FloatArray) -> FloatArray:
        return np.concatenate([residual(x), prior_weight * (x - x0) / prior_scale, mechanism_shortfall(x)])

    lower = np.full(9, -np.inf)
    upper = np.full(9, np.inf)
    lower[_RHO], upper[_RHO] = -_RHO_MAX, _RHO_MAX
    # The spec's ranges (schemas.knee.MeniscusLink): K ≤ 1e7 N/mm, T ≤ 1e10 N·mm/rad.
    lower[_LOG] = np.log(1e-3)
    upper[_LOG] = np.log(np.array([1e7, 1e7, 1e7, 1e10, 1e10, 1e10]))
    fit = scipy.optimize.least_squares(objective, x0, bounds=(lower, upper), max_nfev=2000)
    p = from_coordinates(fit.x)
    jac = np.asarray(fit.jac)[:n_data]  # the data's Jacobian: identification is the data's, not the prior's
    singular = np.linalg.svd(jac, compute_uv=False)
    condition = float(singular[0] / max(singular[-1], 1e-300))
    data_residual = np.asarray(fit.fun)[:n_data]
    dof = max(n_data - 9, 1)
    variance = float(data_residual @ data_residual) / dof
    cov = variance * np.linalg.pinv(jac.T @ jac)
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    interval = np.empty((9, 2))
    rel = np.empty(9)
    spread = np.minimum(1.96 * sigma[_LOG], 50.0)  # e^50: undetermined (the interval is then meaningless)
    interval[_LOG, 0] = p[_LOG] * np.exp(-spread)
    interval[_LOG, 1] = p[_LOG] * np.exp(spread)
    rel[_LOG] = sigma[_LOG]
    for slot, (i, j) in zip(_RHO, _PAIRS, strict=True):
        root = np.sqrt(p[i] * p[j])
        interval[slot] = (fit.x[slot] - 1.96 * sigma[slot]) * root, (fit.x[slot] + 1.96 * sigma[slot]) * root
        rel[slot] = sigma[slot] * root / max(abs(p[slot]), 1e-300)
    rows: list[dict[str, float | str]] = []
    for c, (translations, along) in zip(cases, predict(p), strict=True):
        err = translations[free] - c.element_displacement_m[free]
        rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
        span = float(np.ptp(np.linalg.norm(c.element_displacement_m[free], axis=1)))
        rows.append(
            {
                "case": c.name,
                "element_rms_mm": rms * 1e3,
                "element_nrms_percent": 100.0 * rms / max(span, 1e-300),
                "fe_load_point_mm": c.load_point_displacement_m * 1e3,
                "twin_load_point_mm": along * 1e3,
                "load_point_error_percent": 100.0 * (along - c.load_point_displacement_m) / c.load_point_displacement_m,
            }
        )
    return FieldFitResult(
        parameters=p,
        cases=rows,
        condition_number=condition,
        interval_95=interval,
        relative_std=rel,
        residual_nrms_percent=100.0 * float(np.sqrt(np.mean(data_residual**2))),
        notes=[
            f"{len(cases)} load cases ({', '.join(c.name for c in cases)}), {len(free)} free elements each; "
            f"{fit.nfev} twin evaluations; least_squares status {fit.status}: {fit.message}",
            *(
                [f"mechanism ratio bound {min_mechanism_ratio:g}: the result has {twin.mechanism_ratio(p):.4f}"]
                if min_mechanism_ratio > 0.0
                else []
            ),
        ],
    )


def _best_scaled_start(residual: Callable[[FloatArray], FloatArray], x0: FloatArray) -> FloatArray:
    """The start of the least squares: ``x0`` with its translational and torsional stiffnesses scaled by common
    factors (10⁻¹…10¹ and 10⁰…10⁵, a grid of 18 twin evaluations) to the smallest residual. The starting values
    (Table 3.1, or the DOE's one-number optimum) may be orders of magnitude off in T; a local fit from there stalls
    in the chain's near-mechanism (tested)."""
    best, best_cost = x0, float(np.sum(residual(x0) ** 2))
    for k_scale in (0.1, 1.0, 10.0):
        for t_scale in (1.0, 10.0, 1e2, 1e3, 1e4, 1e5):
            x = x0.copy()
            x[[0, 1, 2]] += np.log(k_scale)
            x[[6, 7, 8]] += np.log(t_scale)
            cost = float(np.sum(residual(x) ** 2))
            if cost < best_cost:
                best, best_cost = x, cost
    return best
