"""Leg dynamics (paper eq. 23-37, re-derived) and the whole-robot load, without Drake.

The Drake cross-checks are in tests/sim/test_drake_dynamics.py; here the closed form is checked
against an independent numeric Lagrangian of the thin-rod model, and the standing torques
against a hand calculation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.dynamics import (DynamicsError, LegParams, distribute_weight, leg_com_positions, leg_coriolis,
                             leg_coriolis_matrix, leg_gravity, leg_inverse_dynamics, leg_mass_matrix, robot_com_B,
                             robot_joint_torques)
from shared.kinematics import body_ik, leg_fk
from shared.robot import GRAVITY_MPS2, TRIPOD_A, TRIPOD_B, default_robot, joint_index

ROBOT = default_robot()
P = LegParams.from_robot(ROBOT)
G = GRAVITY_MPS2
M_TOTAL = ROBOT.mass.total_kg


# ---------------------------------------------------------------- an independent Lagrangian

def _rod_axes(q):
    """Unit vectors along coxa, femur, tibia in L (DH x axes)."""
    q1, q2, q3 = q
    c1, s1 = math.cos(q1), math.sin(q1)
    return [np.array([c1, s1, 0.0]),
            np.array([c1 * math.cos(q2), s1 * math.cos(q2), -math.sin(q2)]),
            np.array([c1 * math.cos(q2 + q3), s1 * math.cos(q2 + q3), -math.sin(q2 + q3)])]


def _kinetic_energy(q, qd, h=1e-6):
    """Thin rods: 1/2 m |v_c|^2 + 1/2 w^T I_c w, velocities by central differences of positions."""
    q, qd = np.asarray(q, float), np.asarray(qd, float)
    v = (leg_com_positions(q + h * qd, P) - leg_com_positions(q - h * qd, P)) / (2 * h)   # (3 links, 3)
    q1, q2, q3 = q
    axis_y = np.array([-math.sin(q1), math.cos(q1), 0.0])          # femur / tibia axis in L
    z = np.array([0.0, 0.0, 1.0])
    w = [qd[0] * z, qd[0] * z + qd[1] * axis_y, qd[0] * z + (qd[1] + qd[2]) * axis_y]
    T = 0.0
    for m, L, x, vk, wk in zip((P.m1, P.m2, P.m3), (P.l1, P.l2, P.l3), _rod_axes(q), v, w):
        I = m * L * L / 12.0 * (np.eye(3) - np.outer(x, x))
        T += 0.5 * m * vk @ vk + 0.5 * wk @ I @ wk
    return T


def _potential_energy(q):
    return G * np.array([P.m1, P.m2, P.m3]) @ leg_com_positions(np.asarray(q, float), P)[:, 2]


def _lagrange_torques(q, qd, qdd, h=1e-4):
    """tau = d/dt dT/dqd - dT/dq + dU/dq, all by finite differences of the energies."""
    q, qd, qdd = (np.asarray(a, float) for a in (q, qd, qdd))
    I3 = np.eye(3)

    def dT_dqd(qq, vv):
        # T is quadratic in qd: a central difference of any step is exact (step 1)
        return np.array([(_kinetic_energy(qq, vv + e) - _kinetic_energy(qq, vv - e)) / 2.0 for e in I3])

    ddt = (dT_dqd(q + h * qd, qd + h * qdd) - dT_dqd(q - h * qd, qd - h * qdd)) / (2 * h)
    dT_dq = np.array([(_kinetic_energy(q + h * e, qd) - _kinetic_energy(q - h * e, qd)) / (2 * h) for e in I3])
    dU_dq = np.array([(_potential_energy(q + h * e) - _potential_energy(q - h * e)) / (2 * h) for e in I3])
    return ddt - dT_dq + dU_dq


def test_eq33_mass_matrix_is_the_kinetic_energy_of_the_thin_rods():
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 3), rng.normal(0, 2, 3)
        assert 0.5 * qd @ leg_mass_matrix(q, P) @ qd == pytest.approx(_kinetic_energy(q, qd), rel=1e-7)


def test_eq35_37_corrected_equal_the_numeric_lagrange_equations():
    rng = np.random.default_rng(2)
    for _ in range(10):
        q, qd, qdd = rng.uniform(-3, 3, 3), rng.normal(0, 2, 3), rng.normal(0, 10, 3)
        expected = _lagrange_torques(q, qd, qdd)
        got = leg_inverse_dynamics(q, qd, qdd, params=P)
        # finite differences leave ~1e-6 relative; the misprints of eq. 35-37 are O(1) terms
        assert np.abs(got - expected).max() < 1e-5 * np.abs(expected).max()


def test_eq35_37_leg_dynamics_do_not_depend_on_the_coxa_angle():
    """Gravity lies along the coxa axis: the printed s q_i1, c q_i1, c(2 q_i1) terms cannot exist."""
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.uniform(-3, 3, 3), rng.normal(0, 2, 3), rng.normal(0, 10, 3)
    ref = leg_inverse_dynamics(q, qd, qdd, params=P)
    for q1 in np.linspace(-3, 3, 7):
        q2 = q.copy()
        q2[0] = q1
        np.testing.assert_allclose(leg_inverse_dynamics(q2, qd, qdd, params=P), ref, atol=1e-15)
        M = leg_mass_matrix(q2, P)
        assert M[0, 1] == M[0, 2] == M[1, 0] == M[2, 0] == 0.0


def test_mass_matrix_is_symmetric_positive_definite_and_its_corrected_entries():
    rng = np.random.default_rng(4)
    q = rng.uniform(-3, 3, (100, 3))
    M = leg_mass_matrix(q, P)
    np.testing.assert_allclose(M, np.swapaxes(M, -1, -2), atol=0)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    c3 = np.cos(q[:, 2])
    # eq. 36-37 corrected: M22, M23, M33
    np.testing.assert_allclose(M[:, 1, 1], P.m2 * P.l2 ** 2 / 3 + P.m3 * (P.l2 ** 2 + P.l3 ** 2 / 3 + P.l2 * P.l3 * c3))
    np.testing.assert_allclose(M[:, 1, 2], P.m3 * (P.l3 ** 2 / 3 + P.l2 * P.l3 * c3 / 2))
    np.testing.assert_allclose(M[:, 2, 2], P.m3 * P.l3 ** 2 / 3)


def test_coriolis_vector_is_the_coriolis_matrix_times_qd():
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-3, 3, (50, 3)), rng.normal(0, 3, (50, 3))
    np.testing.assert_allclose(leg_coriolis(q, qd, P), np.einsum("...ij,...j->...i", leg_coriolis_matrix(q, qd, P), qd),
                               atol=1e-16)


def test_eq36_37_gravity_terms_hand_calculation():
    """Positive q2, q3 lower the foot (eq. 7): gravity pulls the leg toward positive q."""
    q = np.array([0.3, 0.4, 0.9])
    c2, c23 = math.cos(0.4), math.cos(1.3)
    g2 = -G * (P.m2 * P.l2 * c2 / 2 + P.m3 * P.l2 * c2 + P.m3 * P.l3 * c23 / 2)
    g3 = -G * P.m3 * P.l3 * c23 / 2
    np.testing.assert_allclose(leg_gravity(q, params=P), [0.0, g2, g3], atol=1e-15)


def test_dynamics_vectorise_over_legs_and_time():
    rng = np.random.default_rng(6)
    q, qd, qdd = rng.uniform(-3, 3, (4, 6, 3)), rng.normal(0, 2, (4, 6, 3)), rng.normal(0, 5, (4, 6, 3))
    batch = leg_inverse_dynamics(q, qd, qdd, params=P)
    assert batch.shape == (4, 6, 3)
    np.testing.assert_allclose(batch[2, 3], leg_inverse_dynamics(q[2, 3], qd[2, 3], qdd[2, 3], params=P), atol=1e-16)


# ---------------------------------------------------------------- whole robot: hand calculation

def _hand_standing_torques(q_leg, n_stance: int):
    """Femur and tibia torques of a stance leg, by hand: each foot carries m g / n_stance; the
    femur holds that force on the horizontal lever femur axis -> foot, less the moments of its
    own links' weights (mid-link); the tibia the same from the knee. Coxa: 0 (vertical axis)."""
    q1, q2, q3 = q_leg
    l2, l3 = P.l2, P.l3
    F = M_TOTAL * G / n_stance
    lever_femur = l2 * math.cos(q2) + l3 * math.cos(q2 + q3)        # femur axis -> foot, horizontal
    lever_tibia = l3 * math.cos(q2 + q3)                             # knee -> foot
    femur = (F * lever_femur
             - P.m2 * G * (l2 * math.cos(q2) / 2)                    # femur weight at mid-femur
             - P.m3 * G * (l2 * math.cos(q2) + l3 * math.cos(q2 + q3) / 2))   # tibia weight at mid-tibia
    tibia = F * lever_tibia - P.m3 * G * (l3 * math.cos(q2 + q3) / 2)
    return 0.0, femur, tibia


def test_standing_on_six_legs_torques_equal_the_hand_calculation():
    q = body_ik(ROBOT.neutral_feet_B, ROBOT)
    load = robot_joint_torques(q, robot=ROBOT)
    for leg in range(1, 7):
        i = joint_index(leg, "coxa")
        np.testing.assert_allclose(load.tau_Nm[i:i + 3], _hand_standing_torques(q[i:i + 3], 6), atol=1e-12)
    np.testing.assert_allclose(load.f_B[:, 2], M_TOTAL * G / 6, rtol=1e-12)
    np.testing.assert_allclose(load.f_B[:, :2], 0.0, atol=1e-12)
    # the numbers: femur 0.227 N.m (24 % of the HS-645MG's stall torque), tibia 0.086 N.m
    assert load.tau_Nm[1] == pytest.approx(0.227, abs=1e-3)
    assert load.tau_Nm[2] == pytest.approx(0.086, abs=1e-3)


@pytest.mark.parametrize("tripod,other", [(TRIPOD_A, TRIPOD_B), (TRIPOD_B, TRIPOD_A)])
def test_standing_on_a_tripod_torques_equal_the_hand_calculation(tripod, other):
    q = body_ik(ROBOT.neutral_feet_B, ROBOT)
    stance = np.array([leg in tripod for leg in range(1, 7)])
    load = robot_joint_torques(q, stance=stance, robot=ROBOT)
    for leg in tripod:
        i = joint_index(leg, "coxa")
        np.testing.assert_allclose(load.tau_Nm[i:i + 3], _hand_standing_torques(q[i:i + 3], 3), atol=1e-12)
    for leg in other:              # legs in the air hold their own weight only
        i = joint_index(leg, "coxa")
        np.testing.assert_allclose(load.tau_Nm[i:i + 3], leg_gravity(q[i:i + 3], params=P), atol=1e-15)
    # tripod stance: the femur needs 0.489 N.m, just over the HS-645MG's continuous 0.47
    assert load.tau_Nm[joint_index(tripod[0], "femur")] == pytest.approx(0.489, abs=1e-3)
    assert load.tau_Nm[joint_index(tripod[0], "femur")] > ROBOT.continuous_torque_Nm[1]
    assert load.tau_Nm[joint_index(tripod[0], "femur")] < 0.6 * ROBOT.stall_torque_Nm[1]


def test_body_acceleration_up_loads_the_feet_like_more_gravity():
    q = body_ik(ROBOT.neutral_feet_B, ROBOT)
    a = 2.0
    load = robot_joint_torques(q, a_B=[0, 0, a], robot=ROBOT)
    np.testing.assert_allclose(load.f_B[:, 2], M_TOTAL * (G + a) / 6, rtol=1e-12)
    heavy = robot_joint_torques(q, g_B=[0, 0, -(G + a)], robot=ROBOT)
    np.testing.assert_allclose(load.tau_Nm, heavy.tau_Nm, atol=1e-15)


def test_forward_acceleration_needs_traction_and_shifts_load_to_the_rear():
    q = body_ik(ROBOT.neutral_feet_B, ROBOT)
    load = robot_joint_torques(q, a_B=[1.0, 0, 0], robot=ROBOT)
    np.testing.assert_allclose(load.f_B[:, 0].sum(), M_TOTAL * 1.0, rtol=1e-12)
    # the centre of mass is above the feet: accelerating forward loads the rear legs (x < 0)
    front, rear = ROBOT.neutral_feet_B[:, 0] > 0.01, ROBOT.neutral_feet_B[:, 0] < -0.01
    assert load.f_B[rear, 2].mean() > load.f_B[front, 2].mean()
    assert load.residual_N < 1e-9


def test_wider_stance_needs_more_femur_torque_and_a_lower_body_more_tibia_torque():
    stance = np.array([leg in TRIPOD_A for leg in range(1, 7)])
    femur, tibia = joint_index(1, "femur"), joint_index(1, "tibia")
    base = robot_joint_torques(body_ik(ROBOT.feet_at(0.105, 0.09), ROBOT), stance=stance).tau_Nm
    wide = robot_joint_torques(body_ik(ROBOT.feet_at(0.14, 0.09), ROBOT), stance=stance).tau_Nm
    low = robot_joint_torques(body_ik(ROBOT.feet_at(0.105, 0.05), ROBOT), stance=stance).tau_Nm
    assert wide[femur] > 1.4 * base[femur]
    assert low[tibia] > 1.8 * base[tibia]
    assert abs(low[femur] - base[femur]) < 0.05 * base[femur]      # the femur's lever is the reach


def test_two_legs_cannot_carry_the_body_and_the_residual_says_so():
    q = body_ik(ROBOT.neutral_feet_B, ROBOT)
    load = robot_joint_torques(q, stance=[1, 0, 1, 0, 0, 0], robot=ROBOT)
    assert load.residual_N > 1.0             # the CoM is off the line of feet 1 and 3
    on_line = robot_joint_torques(q, stance=[1, 0, 0, 1, 0, 0], robot=ROBOT)
    assert on_line.residual_N < 1e-9         # ... but on the line of the opposite feet 1 and 4


def test_centre_of_mass_outside_the_support_needs_a_pulling_foot():
    feet = ROBOT.neutral_feet_B.copy()
    q = body_ik(feet, ROBOT)
    # legs 1, 2, 6 (front half) carry the body: the centre of mass sits behind their triangle
    load = robot_joint_torques(q, stance=[1, 1, 0, 0, 0, 1], robot=ROBOT)
    assert load.min_normal_N < 0.0


def test_force_distribution_balances_force_and_moment_about_the_com():
    rng = np.random.default_rng(8)
    p = ROBOT.neutral_feet_B + rng.normal(0, 0.01, (6, 3))
    com = np.array([0.005, -0.003, -0.01])
    F = np.array([0.3, -0.2, 19.6])
    Mo = np.array([0.01, -0.02, 0.005])
    stance = np.array([1, 1, 0, 1, 1, 1], bool)
    f, resid = distribute_weight(p, stance, com, F, Mo)
    assert resid < 1e-10
    np.testing.assert_allclose(f.sum(axis=0), F, atol=1e-10)
    np.testing.assert_allclose(np.cross(p - com, f).sum(axis=0), Mo, atol=1e-10)
    assert np.all(f[~stance] == 0)


def test_whole_robot_com_is_near_the_body_centre_when_standing():
    q = body_ik(ROBOT.neutral_feet_B, ROBOT)
    com = robot_com_B(q, ROBOT)
    np.testing.assert_allclose(com[:2], 0.0, atol=1e-15)
    # the links sit near the femur-axis plane: the CoM is within a few mm of B
    assert abs(com[2]) < 0.005


def test_non_finite_joint_angles_raise_a_dynamics_error():
    q = body_ik(ROBOT.neutral_feet_B, ROBOT)
    q[4] = np.nan
    with pytest.raises(DynamicsError):
        robot_joint_torques(q)
    with pytest.raises(DynamicsError):
        robot_joint_torques(q[:17])


def test_foot_force_enters_as_minus_j_transpose_f():
    q = np.array([0.1, -0.3, 1.4])
    f = np.array([0.5, -0.2, 3.0])
    h = 1e-7
    # virtual work: a foot force f does work f . dp, so the joints need -J^T f to hold it
    J = np.stack([(leg_fk(q + h * e, ROBOT.leg) - leg_fk(q - h * e, ROBOT.leg)) / (2 * h) for e in np.eye(3)], axis=-1)
    diff = leg_inverse_dynamics(q, np.zeros(3), np.zeros(3), f_L=f, params=P) - leg_gravity(q, params=P)
    np.testing.assert_allclose(diff, -J.T @ f, atol=1e-8)


def test_gravity_and_com_closed_forms_equal_their_definitions_for_any_gravity():
    """leg_gravity is -sum_k m_k J_ck^T g_L (leg_com_jacobians) and robot_com_B the mass-weighted
    mean of every link's centre in B, for tilted and accelerating gravity and a batch of poses."""
    from shared.dynamics import leg_com_jacobians
    from shared.kinematics import feet_L_to_B

    rng = np.random.default_rng(11)
    q = rng.uniform(-1.5, 1.5, (7, 6, 3))
    g_L = rng.normal(0.0, 6.0, (7, 6, 3))
    m = np.array([P.m1, P.m2, P.m3])
    want = -np.einsum("k,...kij,...i->...j", m, leg_com_jacobians(q, P), g_L)
    np.testing.assert_allclose(leg_gravity(q, g_L, P), want, rtol=1e-12, atol=1e-12)
    pc_B = np.stack([feet_L_to_B(leg_com_positions(q, P)[..., k, :], ROBOT) for k in range(3)], axis=-2)
    com = np.einsum("k,...lki->...i", m, pc_B) / M_TOTAL
    np.testing.assert_allclose(robot_com_B(q.reshape(7, 18), ROBOT), com, rtol=1e-12, atol=1e-15)


def test_force_distribution_on_two_feet_is_the_least_norm_one_with_a_residual():
    """Two feet cannot balance a moment about the line through them: the pseudo-inverse keeps
    the eigen-directions it can supply (the same f as a least-squares solve) and says what is left."""
    p = ROBOT.neutral_feet_B.copy()
    stance = np.array([1, 0, 0, 1, 0, 0], bool)
    com = np.array([0.01, 0.02, 0.0])
    F = np.array([0.0, 0.0, 19.6])
    f, resid = distribute_weight(p, stance, com, F, tangential_weight=1.0)
    A = np.zeros((6, 6))
    for j, i in enumerate(np.flatnonzero(stance)):
        A[:3, 3 * j:3 * j + 3] = np.eye(3)
        rx, ry, rz = p[i] - com
        A[3:, 3 * j:3 * j + 3] = [[0, -rz, ry], [rz, 0, -rx], [-ry, rx, 0]]
    x = np.linalg.lstsq(A, np.concatenate([F, np.zeros(3)]), rcond=None)[0]
    np.testing.assert_allclose(f[stance].ravel(), x, atol=1e-9)
    assert resid > 0.1 and np.all(f[~stance] == 0)
