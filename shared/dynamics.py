"""Leg and whole-robot dynamics of the hexapod (paper Section VI, eq. 23-37, re-derived).

Pure numpy, closed form, vectorised over any leading batch shape (legs, time steps).
Units SI; frames as in `shared.robot` (B body, L_i leg frame of eq. 5-7, z_L = z_B).

One leg (a 3-dof serial chain on a fixed base, the paper's model):
  `leg_mass_matrix(q) -> M (..., 3, 3)`
  `leg_coriolis_matrix(q, qd) -> C (..., 3, 3)`   Christoffel form: C qd is the Coriolis and
                                                   centrifugal vector, and dM/dt - 2C is skew
  `leg_coriolis(q, qd) -> C qd (..., 3)`
  `leg_gravity(q, g_L) -> g (..., 3)`             dU/dq for a gravity vector g_L in L
  `leg_inverse_dynamics(q, qd, qdd, g_L, f_L)`    tau = M qdd + C qd + g - J^T f_L
                                                   (f_L: force of the ground on the foot, in L)
Whole robot (stance legs carry the body, quasi-static, `robot_joint_torques`): the weight of
the whole robot plus its acceleration is shared over the stance feet (weighted least-norm
force distribution that balances force and moment about the centre of mass), then each leg
needs tau = M qdd + C qd + g(q, g_eff) - J^T f.

The model (paper eq. 23-24, as intended): each link is a thin homogeneous rod on its DH x axis,
centre of mass mid-link, inertia m L^2 / 12 about the axes across the rod and none along it.
With r2 = l1 + l2 c2 / 2 and r3 = l1 + l2 c2 + l3 c23 / 2 the horizontal distances of the femur
and tibia centres of mass from the coxa axis (eq. 5-7's convention: positive q2, q3 lower the
foot, p_z = d1 - l2 s2 - l3 s23), the Lagrangian gives

  M11 = m1 l1^2 / 3 + m2 r2^2 + m2 l2^2 c2^2 / 12 + m3 r3^2 + m3 l3^2 c23^2 / 12
  M22 = m2 l2^2 / 3 + m3 (l2^2 + l3^2 / 3 + l2 l3 c3)
  M23 = M32 = m3 (l3^2 / 3 + l2 l3 c3 / 2)
  M33 = m3 l3^2 / 3
  M12 = M21 = M13 = M31 = 0

(the coxa turns about the vertical; femur and tibia move in the vertical leg plane, so their
velocities from q1 and from q2, q3 are orthogonal, and a rod's inertia couples neither), and
with A2 = dM11/dq2 = -m2 l2 r2 s2 - m2 l2^2 c2 s2 / 6 - m3 r3 (2 l2 s2 + l3 s23) - m3 l3^2 c23 s23 / 6,
A3 = dM11/dq3 = -m3 l3 r3 s23 - m3 l3^2 c23 s23 / 6 and h = m3 l2 l3 s3:

  tau1 = M11 qdd1 + A2 qd1 qd2 + A3 qd1 qd3
  tau2 = M22 qdd2 + M23 qdd3 - A2 qd1^2 / 2 - h qd2 qd3 - h qd3^2 / 2 + g2
  tau3 = M32 qdd2 + M33 qdd3 - A3 qd1^2 / 2 + h qd2^2 / 2 + g3
  g1 = 0, g2 = -g (m2 l2 c2 / 2 + m3 l2 c2 + m3 l3 c23 / 2), g3 = -g m3 l3 c23 / 2

Nothing depends on q1: gravity is along the coxa axis, so turning the coxa changes neither the
kinetic nor the potential energy's form. Checked against Drake (tests/sim/test_drake_dynamics.py:
CalcMassMatrix, CalcGravityGeneralizedForces, CalcInverseDynamics on a fixed base, 1e-9 relative).

Misprints in the paper, and the corrected terms (eq. 5-7's sign convention throughout):
  eq. 23  ^1p_c1 = [-l1/2, -d_i/2, 0]: the coxa link is the rod l1 along x_1 (eq. 24 says so);
          the -d/2 is spurious (and disagrees with eq. 26's d1/2). Correct: [-l1/2, 0, 0]. The
          height of the coxa's centre of mass never changes, so it drops out of the dynamics.
  eq. 24  ^2I and ^3I = m l^2/12 diag(1, 1, 0) put the rod along z; femur and tibia lie along
          their x axes like the coxa: diag(0, 1, 1).
  eq. 25  I_1 has -s^2 q1 on the diagonal (a negative inertia) and I_2, I_3 are not R I R^T.
          Correct: I_k = m_k l_k^2 / 12 (1 - x_k x_k^T), x_1 = (c1, s1, 0),
          x_2 = (c1 c2, s1 c2, -s2), x_3 = (c1 c23, s1 c23, -s23).
  eq. 26  z of p_c2 and p_c3 printed d1 + l2 s2 / 2 and d1 + l2 s2 + l3 s23 / 2: the sign is
          opposite to eq. 7 (the same joint angles lower the foot there). Correct:
          d1 - l2 s2 / 2 and d1 - l2 s2 - l3 s23 / 2 (eq. 30 and 32's third rows follow suit:
          -l2 c2 / 2, -l2 c2 - l3 c23 / 2, -l3 c23 / 2).
  eq. 31  J_w2, J_w3 put the femur/tibia axis on (0, 1, 0) for every q1; it is (-s1, c1, 0).
  eq. 35  (tau1) the q1-dependent terms -m2 l1 l2 c(2q1) s2 / 2 and -m2 l2^2 c(2q1) s2 c2 / 2
          in the qd1 qd2 coefficient, m3 l3 s(2q1) qd2 qd3, and -m3 l3^2 s1 c1 qd2^2 / 12,
          -m3 l3^2 s1 c1 qd3^2 / 12 do not exist (0). In M11, m2 l2^2 (1/12 + c^2 q2 / 4) and
          m3 l3^2 (1/12 + c^2 q23 / 4) are m2 l2^2 c^2 q2 / 3 and m3 l3^2 c^2 q23 / 3 (the rod's
          own inertia about the vertical also scales with c^2). The qd1 qd2 coefficient is A2:
          its -m2 l2^2 c2 s2 / 2 is -2 m2 l2^2 c2 s2 / 3, -m3 l3^2 s23 c23 / 2 is -2 m3 l3^2 s23 c23 / 3;
          the qd1 qd3 coefficient's -m3 l3^2 s23 c23 / 2 is -2 m3 l3^2 s23 c23 / 3. M11's factor
          is printed with qd1^2 where qdd1 is meant (eq. 36-37 likewise print qd for qdd).
  eq. 36  (tau2) the qdd1 term (m2 l1 l2 s1 c1 s2 + m2 l2^2 s1 c1 s2 c2 / 2) is 0 (M21 = 0); in M22,
          m3 l3^2 (1/4 + s^2 q1 / 12) is m3 l3^2 / 3; M23 is printed m3 l3^2 s^2 q1 / 12 for
          m3 (l3^2 / 3 + l2 l3 c3 / 2). In the qd1^2 coefficient (-A2 / 2 = m2 l1 l2 s2 / 2
          + m2 l2^2 c2 s2 / 3 + m3 l1 l2 s2 + m3 l1 l3 s23 / 2 + m3 l2^2 c2 s2 + m3 l2 l3 s(q2 + q23) / 2
          + m3 l3^2 c23 s23 / 3): the c(2q1) terms do not exist, m2 l2^2 c2 s2 / 4 is / 3,
          m3 l3^2 c23 s23 / 4 is / 3, m3 l1 l2 s23 / 2 is m3 l1 l3 s23 / 2, and the printed signs
          are those of eq. 26's convention. The qd1 qd2 and qd1 qd3 terms are 0. The -m3 l2 l3 s3
          qd2 qd3 term is right; a -m3 l2 l3 s3 qd3^2 / 2 term is missing. Gravity: with eq. 7's
          convention the terms are -g (m2 l2 c2 / 2 + m3 l2 c2 + m3 l3 c23 / 2) (printed +).
  eq. 37  (tau3) M32 is printed m3 l2 l3 c3 / 2 + l3^2 (1/4 + s^2 q1 / 12) (m3 missing, q1
          spurious): m3 (l3^2 / 3 + l2 l3 c3 / 2); the M33 qdd3 term m3 l3^2 qdd3 / 3 is missing;
          m3 l2 l3 s3 qd2 / 2 is m3 l2 l3 s3 qd2^2 / 2; the qd1 qd2, qd1 qd3 (m3 l3^2 s1 c1 / 6) and
          qd2 qd3 (m3 l2 l3 s3 / 4) terms are 0; the qd1^2 term -A3 / 2 = m3 l1 l3 s23 / 2
          + m3 l2 l3 c2 s23 / 2 + m3 l3^2 s23 c23 / 3 is missing; gravity is -g m3 l3 c23 / 2.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from shared.robot import GRAVITY_MPS2, N_LEGS, LegGeometry, Robot, default_robot

G_L_DEFAULT = np.array([0.0, 0.0, -GRAVITY_MPS2])   # gravity in L (and B) with the body level


class DynamicsError(ValueError):
    """A load that cannot be computed: non-finite input, or a stance that cannot carry the body."""


@dataclass(frozen=True)
class LegParams:
    """Geometry (DH, m) and link masses (kg) of one leg, as the dynamics needs them."""

    l1: float
    l2: float
    l3: float
    d1: float
    m1: float
    m2: float
    m3: float

    @classmethod
    def from_robot(cls, robot: Robot | None = None) -> "LegParams":
        r = default_robot() if robot is None else robot
        m1, m2, m3 = r.mass.link_kg
        return cls(r.leg.l1, r.leg.l2, r.leg.l3, r.leg.d1, m1, m2, m3)


@functools.lru_cache(maxsize=16)
def _geometry(p: LegParams) -> LegGeometry:
    return LegGeometry(coxa_length_m=p.l1, coxa_offset_m=p.d1, femur_length_m=p.l2, tibia_length_m=p.l3,
                       coxa_twist_deg=-90.0)


def _params(p: LegParams | None) -> LegParams:
    return LegParams.from_robot() if p is None else p


def _trig(q):
    q = np.asarray(q, dtype=float)
    q2, q3 = q[..., 1], q[..., 2]
    return np.cos(q2), np.sin(q2), np.cos(q3), np.sin(q3), np.cos(q2 + q3), np.sin(q2 + q3)


def leg_mass_matrix(q, params: LegParams | None = None) -> np.ndarray:
    """M(q) of one leg (see the module docstring). q (..., 3) -> (..., 3, 3)."""
    p = _params(params)
    c2, s2, c3, s3, c23, s23 = _trig(q)
    r2 = p.l1 + 0.5 * p.l2 * c2
    r3 = p.l1 + p.l2 * c2 + 0.5 * p.l3 * c23
    M = np.zeros(np.shape(q)[:-1] + (3, 3))
    M[..., 0, 0] = (p.m1 * p.l1 ** 2 / 3.0 + p.m2 * r2 ** 2 + p.m2 * p.l2 ** 2 * c2 ** 2 / 12.0
                    + p.m3 * r3 ** 2 + p.m3 * p.l3 ** 2 * c23 ** 2 / 12.0)
    M[..., 1, 1] = p.m2 * p.l2 ** 2 / 3.0 + p.m3 * (p.l2 ** 2 + p.l3 ** 2 / 3.0 + p.l2 * p.l3 * c3)
    M[..., 1, 2] = M[..., 2, 1] = p.m3 * (p.l3 ** 2 / 3.0 + 0.5 * p.l2 * p.l3 * c3)
    M[..., 2, 2] = p.m3 * p.l3 ** 2 / 3.0
    return M


def _dM11(p: LegParams, q):
    """(A2, A3) = dM11/dq2, dM11/dq3."""
    c2, s2, c3, s3, c23, s23 = _trig(q)
    r2 = p.l1 + 0.5 * p.l2 * c2
    r3 = p.l1 + p.l2 * c2 + 0.5 * p.l3 * c23
    A2 = (-p.m2 * p.l2 * r2 * s2 - p.m2 * p.l2 ** 2 * c2 * s2 / 6.0
          - p.m3 * r3 * (2.0 * p.l2 * s2 + p.l3 * s23) - p.m3 * p.l3 ** 2 * c23 * s23 / 6.0)
    A3 = -p.m3 * p.l3 * r3 * s23 - p.m3 * p.l3 ** 2 * c23 * s23 / 6.0
    return A2, A3, p.m3 * p.l2 * p.l3 * s3


def leg_coriolis_matrix(q, qd, params: LegParams | None = None) -> np.ndarray:
    """C(q, qd) (Christoffel symbols of the first kind): C qd = Coriolis + centrifugal torques.

    With this C, dM/dt - 2 C is skew-symmetric. q, qd (..., 3) -> (..., 3, 3).
    """
    p = _params(params)
    qd = np.asarray(qd, dtype=float)
    A2, A3, h = _dM11(p, q)
    d1, d2, d3 = qd[..., 0], qd[..., 1], qd[..., 2]
    C = np.zeros(np.broadcast_shapes(np.shape(q), qd.shape)[:-1] + (3, 3))
    C[..., 0, 0] = 0.5 * (A2 * d2 + A3 * d3)
    C[..., 0, 1] = 0.5 * A2 * d1
    C[..., 0, 2] = 0.5 * A3 * d1
    C[..., 1, 0] = -0.5 * A2 * d1
    C[..., 1, 1] = -0.5 * h * d3
    C[..., 1, 2] = -0.5 * h * d2 - 0.5 * h * d3
    C[..., 2, 0] = -0.5 * A3 * d1
    C[..., 2, 1] = 0.5 * h * d2
    return C


def leg_coriolis(q, qd, params: LegParams | None = None) -> np.ndarray:
    """C(q, qd) qd, the Coriolis and centrifugal torques (..., 3)."""
    p = _params(params)
    qd = np.asarray(qd, dtype=float)
    A2, A3, h = _dM11(p, q)
    d1, d2, d3 = qd[..., 0], qd[..., 1], qd[..., 2]
    out = np.empty(np.broadcast_shapes(np.shape(q), qd.shape))
    out[..., 0] = A2 * d1 * d2 + A3 * d1 * d3
    out[..., 1] = -0.5 * A2 * d1 * d1 - h * d2 * d3 - 0.5 * h * d3 * d3
    out[..., 2] = -0.5 * A3 * d1 * d1 + 0.5 * h * d2 * d2
    return out


def leg_com_positions(q, params: LegParams | None = None) -> np.ndarray:
    """Centres of mass of coxa, femur, tibia in L (eq. 26 corrected): q (..., 3) -> (..., 3, 3).

    The coxa's is mid-rod in the femur-axis plane (z = d1).
    """
    p = _params(params)
    q = np.asarray(q, dtype=float)
    c1, s1 = np.cos(q[..., 0]), np.sin(q[..., 0])
    c2, s2, c3, s3, c23, s23 = _trig(q)
    rho = np.stack([0.5 * p.l1 + 0 * c2, p.l1 + 0.5 * p.l2 * c2, p.l1 + p.l2 * c2 + 0.5 * p.l3 * c23], axis=-1)
    z = np.stack([p.d1 + 0 * c2, p.d1 - 0.5 * p.l2 * s2, p.d1 - p.l2 * s2 - 0.5 * p.l3 * s23], axis=-1)
    return np.stack([rho * c1[..., None], rho * s1[..., None], z], axis=-1)


def leg_com_jacobians(q, params: LegParams | None = None) -> np.ndarray:
    """d p_ck / dq of each link's centre of mass in L: q (..., 3) -> (..., 3 links, 3, 3)."""
    p = _params(params)
    q = np.asarray(q, dtype=float)
    c1, s1 = np.cos(q[..., 0]), np.sin(q[..., 0])
    c2, s2, c3, s3, c23, s23 = _trig(q)
    zero = np.zeros_like(c2)
    rho = np.stack([0.5 * p.l1 + zero, p.l1 + 0.5 * p.l2 * c2, p.l1 + p.l2 * c2 + 0.5 * p.l3 * c23], axis=-1)
    # d rho / d(q2, q3) and d z / d(q2, q3), per link
    drho2 = np.stack([zero, -0.5 * p.l2 * s2, -p.l2 * s2 - 0.5 * p.l3 * s23], axis=-1)
    drho3 = np.stack([zero, zero, -0.5 * p.l3 * s23], axis=-1)
    dz2 = np.stack([zero, -0.5 * p.l2 * c2, -p.l2 * c2 - 0.5 * p.l3 * c23], axis=-1)
    dz3 = np.stack([zero, zero, -0.5 * p.l3 * c23], axis=-1)
    c1e, s1e = c1[..., None], s1[..., None]
    # rows x, y, z of each link's Jacobian, entries (..., link)
    row_x = np.stack([-s1e * rho, c1e * drho2, c1e * drho3], axis=-1)     # (..., link, joint)
    row_y = np.stack([c1e * rho, s1e * drho2, s1e * drho3], axis=-1)
    row_z = np.stack([zero[..., None] + 0 * rho, dz2, dz3], axis=-1)
    return np.stack([row_x, row_y, row_z], axis=-2)                      # (..., link, row, joint)


def leg_gravity(q, g_L=None, params: LegParams | None = None) -> np.ndarray:
    """g(q) = dU/dq = -sum_k m_k J_ck^T g_L, for gravity g_L (..., 3) in L (default level body).

    With g_L = (0, 0, -g): g1 = 0, g2 = -g (m2 l2 c2 / 2 + m3 l2 c2 + m3 l3 c23 / 2),
    g3 = -g m3 l3 c23 / 2. A tilted or accelerating body passes its effective gravity in L.

    Computed from the mass-weighted sums of `leg_com_jacobians`' entries (the links' reach rho_k
    and height z_k and their derivatives): with R = sum m_k rho_k, D_j = sum m_k d rho_k / dq_j,
    Z_j = sum m_k d z_k / dq_j and the horizontal gravity along and across the leg,
    g1 = -R (c1 g_y - s1 g_x), g_j = -(D_j (c1 g_x + s1 g_y) + Z_j g_z) for j = 2, 3.
    """
    p = _params(params)
    q = np.asarray(q, dtype=float)
    g_L = G_L_DEFAULT if g_L is None else np.asarray(g_L, dtype=float)
    c1, s1 = np.cos(q[..., 0]), np.sin(q[..., 0])
    c2, s2, _c3, _s3, c23, s23 = _trig(q)
    k2 = (0.5 * p.m2 + p.m3) * p.l2                 # the femur's own half and the tibia it carries
    k3 = 0.5 * p.m3 * p.l3
    R = (0.5 * p.m1 + p.m2 + p.m3) * p.l1 + k2 * c2 + k3 * c23
    gx, gy, gz = g_L[..., 0], g_L[..., 1], g_L[..., 2]
    along = c1 * gx + s1 * gy                       # horizontal gravity along the leg's plane
    out = np.empty(np.broadcast_shapes(q.shape, g_L.shape))
    out[..., 0] = -R * (c1 * gy - s1 * gx)
    out[..., 1] = (k2 * s2 + k3 * s23) * along + (k2 * c2 + k3 * c23) * gz
    out[..., 2] = k3 * (s23 * along + c23 * gz)
    return out


def leg_inverse_dynamics(q, qd, qdd, g_L=None, f_L=None, params: LegParams | None = None) -> np.ndarray:
    """Joint torques of one leg: tau = M qdd + C qd + g(q) - J^T f_L.

    f_L: force the ground exerts on the foot (..., 3), in L; None for a leg in the air.
    """
    from shared.kinematics import leg_jacobian

    p = _params(params)
    q = np.asarray(q, dtype=float)
    tau = (np.einsum("...ij,...j->...i", leg_mass_matrix(q, p), np.asarray(qdd, dtype=float))
           + leg_coriolis(q, qd, p) + leg_gravity(q, g_L, p))
    if f_L is not None:
        J = leg_jacobian(q, _geometry(p))
        tau = tau - np.einsum("...ij,...i->...j", J, np.asarray(f_L, dtype=float))
    return tau


# ------------------------------------------------------------------ whole robot

@dataclass(frozen=True)
class RobotLoad:
    """Result of `robot_joint_torques`. Forces on the feet from the ground, in B (N)."""

    tau_Nm: np.ndarray          # (..., 18) joint torques, JOINT_NAMES order
    f_B: np.ndarray             # (..., 6, 3) ground force on each foot, in B (0 for swing legs)
    com_B: np.ndarray           # (..., 3) whole-robot centre of mass in B
    residual_N: np.ndarray      # (...,) |wrench the stance feet cannot supply| (0: balanced)
    min_normal_N: np.ndarray    # (...,) smallest normal force over the stance feet
    max_friction_use: np.ndarray  # (...,) largest |f_t| / f_n over the stance feet


def robot_com_B(q18, robot: Robot | None = None) -> np.ndarray:
    """Whole-robot centre of mass in B: body (at B's origin) plus every link (..., 3).

    sum over legs l and links k of m_k (p_BL + R_BL p_ck) = sum_l R_BL (sum_k m_k p_ck)
    + (m1 + m2 + m3) sum_l p_BL: one rotation per leg of its links' mass-weighted sum."""
    r = default_robot() if robot is None else robot
    p = LegParams.from_robot(r)
    q = np.asarray(q18, dtype=float).reshape(np.shape(q18)[:-1] + (N_LEGS, 3))
    pc_L = leg_com_positions(q, p)                                     # (..., 6, 3 links, 3)
    mc_L = p.m1 * pc_L[..., 0, :] + p.m2 * pc_L[..., 1, :] + p.m3 * pc_L[..., 2, :]    # (..., 6, 3)
    legs_B = np.einsum("lij,...lj->...i", r.R_BL, mc_L) + (p.m1 + p.m2 + p.m3) * r.p_BL_B.sum(axis=0)
    return legs_B / r.mass.total_kg


def distribute_weight(p_BF_B, stance, com_B, force_B, moment_B=None, tangential_weight: float = 10.0):
    """Ground forces on the stance feet that supply `force_B` (and `moment_B` about the CoM).

    Weighted least-norm: minimises sum(w |f_t|^2 + |f_n|^2) (n = z_B, w = tangential_weight)
    subject to sum f_i = force_B and sum (p_i - com) x f_i = moment_B. Swing feet carry 0.
    p_BF_B (..., 6, 3), stance (..., 6) bool, com_B (..., 3), force_B (..., 3).
    Returns (f_B (..., 6, 3), residual (...,)): residual > 0 where the stance cannot balance
    the wrench (fewer than three feet, or the line of two feet).
    """
    p = np.asarray(p_BF_B, dtype=float)
    batch = p.shape[:-2]
    stance = np.broadcast_to(np.asarray(stance, dtype=bool), batch + (N_LEGS,))
    r = p - np.asarray(com_B, dtype=float)[..., None, :]
    force = np.broadcast_to(np.asarray(force_B, dtype=float), batch + (3,))
    moment = np.zeros(batch + (3,)) if moment_B is None else np.broadcast_to(np.asarray(moment_B, dtype=float), batch + (3,))
    w = np.concatenate([force, moment], axis=-1)                       # (..., 6)
    # A (..., 6, 18): columns per foot [I; [r]x], zeroed for swing feet
    A = np.zeros(batch + (6, N_LEGS, 3))
    A[..., 0, :, 0] = A[..., 1, :, 1] = A[..., 2, :, 2] = 1.0
    rx, ry, rz = r[..., 0], r[..., 1], r[..., 2]
    A[..., 3, :, 1], A[..., 3, :, 2] = -rz, ry
    A[..., 4, :, 0], A[..., 4, :, 2] = rz, -rx
    A[..., 5, :, 0], A[..., 5, :, 1] = -ry, rx
    A *= stance[..., None, :, None]
    A = A.reshape(batch + (6, 3 * N_LEGS))
    AW = A * _w_inverse(tangential_weight)                              # A W^-1
    G = AW @ np.swapaxes(A, -1, -2)                                     # A W^-1 A^T (..., 6, 6)
    # pseudo-inverse solve (rank-deficient for < 3 feet): lambda = G^+ w, f = W^-1 A^T lambda
    # G is symmetric: G^+ from its eigenvectors, dropping eigenvalues up to 1e-10 of the largest
    # (numpy's pinv(G, rcond=1e-10, hermitian=True), without its sorting and sign bookkeeping)
    ev, V = np.linalg.eigh(G)
    mag = np.abs(ev)
    keep = mag > 1e-10 * mag.max(axis=-1, keepdims=True)
    inv_ev = np.divide(1.0, ev, out=np.zeros_like(ev), where=keep)
    lam = V @ ((inv_ev[..., None] * np.swapaxes(V, -1, -2)) @ w[..., None])      # (..., 6, 1)
    f = np.swapaxes(AW, -1, -2) @ lam                                   # (..., 18, 1)
    resid = np.linalg.norm((A @ f)[..., 0] - w, axis=-1)
    return f.reshape(batch + (N_LEGS, 3)), resid


@functools.lru_cache(maxsize=8)
def _w_inverse(tangential_weight: float) -> np.ndarray:
    """The diagonal of W^-1 for the 18 foot-force components (x, y tangential; z normal)."""
    w = np.tile([1.0 / tangential_weight, 1.0 / tangential_weight, 1.0], N_LEGS)
    w.setflags(write=False)
    return w


def robot_joint_torques(q18, qd18=None, qdd18=None, stance=None, robot: Robot | None = None, *,
                        g_B=None, a_B=None, moment_B=None, tangential_weight: float = 10.0) -> RobotLoad:
    """Joint torques the 18 servos need for this motion, the stance legs carrying the robot.

    q18, qd18, qdd18 (..., 18): joint angles, rates, accelerations (JOINT_NAMES order).
    stance (..., 6) bool: legs on the ground (default: all six).
    g_B: gravity in B (default (0, 0, -9.81): level body); a_B: the body's linear
    acceleration in B (default 0); moment_B: extra moment about the CoM the feet must supply
    (e.g. I_body alpha; default 0).

    Quasi-static: the body is a base moving with acceleration a_B but no angular velocity;
    every mass feels g_eff = g_B - a_B; the feet supply F = -m_total g_eff (the total weight
    and the robot's acceleration) and the moment about the CoM, shared by `distribute_weight`;
    each leg adds its own M qdd + C qd + g(q, g_eff). tau = that - J^T f_L for stance legs.
    """
    from shared.kinematics import body_fk

    r = default_robot() if robot is None else robot
    p = LegParams.from_robot(r)
    q = np.asarray(q18, dtype=float)
    batch = q.shape[:-1]
    qd = np.zeros_like(q) if qd18 is None else np.asarray(qd18, dtype=float)
    qdd = np.zeros_like(q) if qdd18 is None else np.asarray(qdd18, dtype=float)
    stance = np.ones(batch + (N_LEGS,), dtype=bool) if stance is None else np.broadcast_to(
        np.asarray(stance, dtype=bool), batch + (N_LEGS,))
    for name, a in (("q", q), ("qd", qd), ("qdd", qdd)):
        if a.shape[-1:] != (3 * N_LEGS,) or not np.all(np.isfinite(a)):
            raise DynamicsError(f"{name} must be finite with 18 joints, got shape {a.shape}")
    g_B = G_L_DEFAULT if g_B is None else np.asarray(g_B, dtype=float)
    a_B = np.zeros(3) if a_B is None else np.asarray(a_B, dtype=float)
    g_eff_B = np.broadcast_to(g_B - a_B, batch + (3,))
    if not np.all(np.isfinite(g_eff_B)):
        raise DynamicsError("gravity or body acceleration is not finite")

    p_BF_B = body_fk(q, r)                                              # (..., 6, 3)
    com = robot_com_B(q, r)
    f_B, resid = distribute_weight(p_BF_B, stance, com, -r.mass.total_kg * g_eff_B, moment_B, tangential_weight)

    ql = q.reshape(batch + (N_LEGS, 3))
    f_L = np.einsum("lji,...lj->...li", r.R_BL, f_B)                    # R_BL^T f_B
    g_L = np.einsum("lji,...j->...li", r.R_BL, g_eff_B)                 # gravity in each leg frame
    tau = leg_inverse_dynamics(ql, qd.reshape(ql.shape), qdd.reshape(ql.shape), g_L, f_L, p)

    n = -g_eff_B / np.maximum(np.linalg.norm(g_eff_B, axis=-1, keepdims=True), 1e-12)   # "up"
    fn = np.einsum("...li,...i->...l", f_B, n)
    ft = np.linalg.norm(f_B - fn[..., None] * n[..., None, :], axis=-1)
    big = np.where(stance, fn, np.inf)
    min_normal = np.min(big, axis=-1)
    use = np.where(stance, ft / np.maximum(fn, 1e-9), 0.0)
    use = np.where(stance & (fn <= 0.0), np.inf, use)
    return RobotLoad(tau_Nm=tau.reshape(batch + (3 * N_LEGS,)), f_B=f_B, com_B=com, residual_N=resid,
                     min_normal_N=min_normal, max_friction_use=np.max(use, axis=-1))


__all__ = ["LegParams", "DynamicsError", "RobotLoad", "leg_mass_matrix", "leg_coriolis_matrix", "leg_coriolis",
           "leg_gravity", "leg_com_positions", "leg_com_jacobians", "leg_inverse_dynamics", "robot_com_B",
           "distribute_weight", "robot_joint_torques", "G_L_DEFAULT"]
