"""The implicit stabiliser: exact equilibrium (closed forms) where the explicit force alone diverges."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.model.stabilizer import ImplicitStabilizer, point_jacobian_rows
from tests.conftest import assert_no_mujoco_warnings

K_MENISCUS = 19.0 * 1000**3.37  # Table 3.2 meniscus law in SI (N/m^e)
E_MENISCUS = 3.37


def _slider(mass: float, dt: float) -> mujoco.MjModel:
    xml = f"""<mujoco><option timestep="{dt}" integrator="discrete" gravity="0 0 0"/>
    <worldbody><body name="b"><joint name="z" type="slide" axis="0 0 1"/>
    <geom type="sphere" size="0.003" mass="{mass}" contype="0" conaffinity="0"/></body></worldbody></mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def _run(mass: float, dt: float, *, stabilise: bool, weight: float = 10.0, steps: int = 800) -> mujoco.MjData:
    m = _slider(mass, dt)
    d = mujoco.MjData(m)
    stab = ImplicitStabilizer(model=m, joint_ids=np.array([0]), enabled=stabilise)

    def cb(m_: mujoco.MjModel, d_: mujoco.MjData) -> None:
        stab.begin()
        delta = max(-d_.qpos[0], 0.0)
        force = K_MENISCUS * delta**E_MENISCUS
        d_.qfrc_passive[0] += force - weight
        k = K_MENISCUS * E_MENISCUS * max(delta, 2e-4) ** (E_MENISCUS - 1)
        stab.add_rank1(dofs=np.array([[0]]), g=np.array([[-1.0]]), stiffness=np.array([k]), damping=np.array([50.0]))
        stab.cancel_and_commit(data=d_)

    mujoco.set_mjcb_passive(cb)
    try:
        mujoco.mj_forward(m, d)
        for _ in range(steps):
            mujoco.mj_step(m, d)
    finally:
        mujoco.set_mjcb_passive(None)
    return d


def test_light_element_settles_at_closed_form_penetration() -> None:
    # A 35 mg meniscus element pressed by 10 N onto the meniscus law: δ = (W/k)^(1/e) = 0.8266 mm.
    d = _run(3.5e-5, 1e-3, stabilise=True)
    assert_no_mujoco_warnings(d)
    expected = (10.0 / K_MENISCUS) ** (1 / E_MENISCUS)
    assert -d.qpos[0] == pytest.approx(expected, rel=1e-6)
    assert expected == pytest.approx(0.8266e-3, rel=1e-3)


def test_same_case_diverges_without_stabiliser() -> None:
    d = _run(3.5e-5, 1e-3, stabilise=False, steps=50)
    diverged = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0 or abs(d.qpos[0]) > 1e-2
    assert diverged, "the explicit meniscus law on a 35 mg body at 1 ms should be unstable"


def test_stabiliser_adds_no_force_at_rest() -> None:
    # With the body held still, the stabiliser's spring and damper must cancel exactly.
    m = _slider(1.0, 1e-3)
    d = mujoco.MjData(m)
    stab = ImplicitStabilizer(model=m, joint_ids=np.array([0]))
    m.jnt_stiffness[0] = 1e6
    m.dof_damping[0] = 1e3
    d.qpos[0] = 0.01
    d.qvel[0] = 0.5
    mujoco.mj_forward(m, d)
    before = d.qfrc_passive.copy()
    assert before[0] == pytest.approx(-1e6 * 0.01 - 1e3 * 0.5)
    stab.begin()
    stab.cancel_and_commit(data=d)
    assert d.qfrc_passive[0] == pytest.approx(0.0, abs=1e-9)


def test_diagonal_bound_dominates_the_rank1_matrix() -> None:
    # For random g and masses, diag bound − g gᵀ must be positive semi-definite (scaled Gershgorin).
    rng = np.random.default_rng(0)
    xml = (
        "<mujoco><worldbody>"
        + "".join(
            f'<body><joint type="slide" axis="1 0 0"/><geom size=".01" mass="{mass}"/></body>'
            for mass in (2.7, 3e-5, 0.03, 1.0)
        )
        + "</worldbody></mujoco>"
    )
    m = mujoco.MjModel.from_xml_string(xml)
    stab = ImplicitStabilizer(model=m, joint_ids=np.arange(4))
    for _ in range(20):
        g = rng.normal(size=(1, 4))
        stab.begin()
        stab.add_rank1(dofs=np.arange(4)[None, :], g=g, stiffness=np.array([1.0]), damping=np.array([0.0]))
        bound = np.diag(stab._k_diag)
        assert np.linalg.eigvalsh(bound - g.T @ g).min() > -1e-12


def test_point_jacobian_rows_match_mj_jac() -> None:
    xml = """<mujoco><worldbody><body name="t" pos="0.01 0.02 0.03">
      <joint name="a" type="slide" axis="1 0 0"/><joint name="b" type="slide" axis="0 1 0"/>
      <joint name="c" type="hinge" axis="1 0 0"/><joint name="d" type="hinge" axis="0 0 1"/>
      <geom size=".01" mass="1"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[:] = [0.001, -0.002, 0.3, -0.2]
    mujoco.mj_forward(m, d)
    point = np.array([0.02, 0.05, -0.01])
    n = np.array([0.3, -0.4, 0.866])
    n /= np.linalg.norm(n)
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jacp, None, point, 1)
    g = point_jacobian_rows(
        data=d,
        model=m,
        joint_ids=np.array([[0, 1, 2, 3]]),
        signs=np.ones((1, 4)),
        points=point[None],
        directions=n[None],
    )
    np.testing.assert_allclose(g[0], n @ jacp, atol=1e-12)


def test_stabiliser_stiffness_leaves_a_damping_h_times_k() -> None:
    # Why the patella's hinges need a tight bound (ImplicitStabilizer.share_weight): a free 28 g slider pushed by a
    # constant 1 N with a stabiliser stiffness K but no real spring does not accelerate freely; MuJoCo's step uses
    # −K(q + h·v_next) and the cancellation adds back K·q only, leaving −h·K·v: the slider creeps at v = F / (h·K).
    dt, k_bound, force = 1e-3, 2.0e4, 1.0
    xml = f"""<mujoco><option timestep="{dt}" integrator="discrete" gravity="0 0 0"/>
    <worldbody><body name="b"><joint name="x" type="slide" axis="1 0 0"/>
    <geom type="sphere" size="0.01" mass="0.028" contype="0" conaffinity="0"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    stab = ImplicitStabilizer(model=m, joint_ids=np.array([0]))

    def cb(m_: mujoco.MjModel, d_: mujoco.MjData) -> None:
        stab.begin()
        d_.qfrc_passive[0] += force
        stab.add_rank1(dofs=np.array([[0]]), g=np.array([[1.0]]), stiffness=np.array([k_bound]), damping=np.zeros(1))
        stab.cancel_and_commit(data=d_)

    mujoco.set_mjcb_passive(cb)
    try:
        mujoco.mj_forward(m, d)
        for _ in range(2000):
            mujoco.mj_step(m, d)
    finally:
        mujoco.set_mjcb_passive(None)
    assert_no_mujoco_warnings(d)
    assert d.qvel[0] == pytest.approx(force / (dt * k_bound), rel=0.02)  # 0.05 m/s, not 1/0.028 · 2 s = 71 m/s


def test_hinge_lever_makes_the_bound_tight_on_a_bodys_hinges() -> None:
    # One body with three slides and three hinges; a point force 15 mm from its anchor along y, acting along z:
    # g = (0, 0, 1, r, 0, 0) (∂(p·z)/∂θx = r). Scaled Gershgorin with weights w: bound_i = w_i |g_i| Σ_j |g_j| / w_j.
    xml = """<mujoco><option integrator="discrete" gravity="0 0 0"/><worldbody><body name="b">
    <joint name="tx" type="slide" axis="1 0 0"/><joint name="ty" type="slide" axis="0 1 0"/>
    <joint name="tz" type="slide" axis="0 0 1"/><joint name="rx" type="hinge" axis="1 0 0"/>
    <joint name="ry" type="hinge" axis="0 1 0"/><joint name="rz" type="hinge" axis="0 0 1"/>
    <inertial pos="0 0 0" mass="0.028" diaginertia="4e-6 4e-6 4e-6"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    r, k = 0.015, 1.0e5
    g = np.array([[0.0, 0.0, 1.0, r, 0.0, 0.0]])
    dofs = np.arange(6)[None, :]
    bounds = {}
    for lever in (None, r):
        stab = ImplicitStabilizer(model=m, joint_ids=np.arange(6))
        stab.share_weight(dofs=np.arange(6), hinge_lever_m=lever)
        stab.begin()
        stab.add_rank1(dofs=dofs, g=g, stiffness=np.array([k]), damping=np.zeros(1))
        bounds[lever] = stab._k_diag.copy()
    true_hinge = k * r**2  # the rank-1 term's own diagonal entry on rx
    # One common weight: bound_rx = r (1 + r) k ≈ k r: 1/r + 1 ≈ 68× the true entry.
    assert bounds[None][3] == pytest.approx(k * r * (1.0 + r))
    assert bounds[None][3] / true_hinge > 60
    # Hinge weight = slide weight × r: bound_rx = r·r (1/1 + r/r) k = 2 k r², bound_tz = 1 · (1 + r/r) k = 2 k.
    assert bounds[r][3] == pytest.approx(2.0 * true_hinge)
    assert bounds[r][2] == pytest.approx(2.0 * k)
    assert np.all(bounds[r][[0, 1, 4, 5]] == 0.0)
