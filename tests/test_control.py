"""Tests of vicdmp.sim.control: pose error, damping rules, impedance torque."""

import numpy as np
import pytest
import scipy.linalg

from vicdmp.sim.control import damping_matrix, pose_error, pose_error_matrix, vic_torque
from vicdmp.quaternion import matrix_from_quat, qmul, qnormalize, quat_from_rotvec


def _random_quat(rng):
    return qnormalize(rng.normal(size=4))


def _spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n))


def test_pose_error_zero_at_target():
    rng = np.random.default_rng(0)
    q = _random_quat(rng)
    p = rng.normal(size=3)
    for mode in ("rotvec", "quatvec"):
        np.testing.assert_allclose(pose_error(p, q, p, q, mode), 0.0, atol=1e-15)
        np.testing.assert_allclose(pose_error(p, q, p, -q, mode), 0.0, atol=1e-15)  # double cover


def test_rotvec_magnitude_is_the_angle_and_quatvec_about_half():
    rng = np.random.default_rng(1)
    q = _random_quat(rng)
    for angle in (1e-8, 1e-3, 0.3, 1.5, 3.0):
        axis = qnormalize(np.r_[0.0, rng.normal(size=3)])[1:]
        q_d = qmul(quat_from_rotvec(angle * axis), q)  # rotation applied in the base frame
        e = pose_error(np.zeros(3), q, np.zeros(3), q_d, "rotvec")
        np.testing.assert_allclose(e[3:], angle * axis, rtol=1e-9, atol=1e-15)
        e_q = pose_error(np.zeros(3), q, np.zeros(3), -q_d, "quatvec")
        np.testing.assert_allclose(e_q[3:], np.sin(angle / 2) * axis, rtol=1e-9, atol=1e-15)
        if angle < 1e-2:
            np.testing.assert_allclose(e_q[3:], 0.5 * e[3:], rtol=1e-5)


def test_pose_error_position_sign():
    q = np.array([1.0, 0, 0, 0])
    e = pose_error([0, 0, 0], q, [0.1, -0.2, 0.3], q)
    np.testing.assert_allclose(e[:3], [0.1, -0.2, 0.3])


def test_fast_pose_error_equals_reference():
    rng = np.random.default_rng(2)
    for _ in range(50):
        q, q_d = _random_quat(rng), _random_quat(rng)
        if abs(np.dot(q, q_d)) < 0.1:  # angle near pi: the matrix form is ill-conditioned there
            continue
        p, p_d = rng.normal(size=3), rng.normal(size=3)
        for mode in ("rotvec", "quatvec"):
            fast = pose_error_matrix(p, matrix_from_quat(q), p_d, matrix_from_quat(q_d), mode)
            np.testing.assert_allclose(fast, pose_error(p, q, p_d, q_d, mode), atol=1e-10)


def test_pose_error_rejects_bad_mode_and_shapes():
    q = np.array([1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="mode"):
        pose_error(np.zeros(3), q, np.zeros(3), q, "euler")
    with pytest.raises(ValueError, match="p_d"):
        pose_error(np.zeros(3), q, np.zeros(2), q)


K6 = np.array([200.0, 550.0, 300.0, 10.0, 20.0, 15.0])


@pytest.mark.parametrize("rule", ["sqrt2k", "2sqrtk", "inertia"])
def test_damping_is_symmetric_positive_definite(rule):
    rng = np.random.default_rng(3)
    Lam = _spd(rng, 6, 0.5)
    for K in (K6, _spd(rng, 6, 50.0)):
        D = damping_matrix(K, rule, zeta=0.8, Lambda=Lam)
        np.testing.assert_allclose(D, D.T, atol=1e-9)
        assert np.linalg.eigvalsh(D).min() > 0


def test_fixed_rules_values():
    np.testing.assert_allclose(np.diag(damping_matrix(K6, "sqrt2k")), np.sqrt(2 * K6))
    np.testing.assert_allclose(np.diag(damping_matrix(K6, "2sqrtk")), 2 * np.sqrt(K6))


def test_inertia_rule_with_unit_inertia_is_2zeta_sqrtk():
    for zeta in (0.7, 1.0):
        D = damping_matrix(K6, "inertia", zeta=zeta, Lambda=np.eye(6))
        np.testing.assert_allclose(D, np.diag(2 * zeta * np.sqrt(K6)), atol=1e-10)
    lam = np.array([2.0, 3.0, 4.0, 0.1, 0.2, 0.05])
    D = damping_matrix(K6, "inertia", zeta=1.0, Lambda_inv=np.diag(1 / lam))
    np.testing.assert_allclose(D, np.diag(2 * np.sqrt(K6 * lam)), atol=1e-10)


def test_inertia_rule_damps_every_mode_critically():
    rng = np.random.default_rng(4)
    Lam = _spd(rng, 6, 0.3)
    K = np.diag(K6)
    D = damping_matrix(K6, "inertia", zeta=1.0, Lambda=Lam)
    # Generalized modes K φ = ω² Λ φ with Φᵀ Λ Φ = I: Φᵀ D Φ must be diag(2 ω).
    w2, Phi = scipy.linalg.eigh(K, Lam)
    np.testing.assert_allclose(Phi.T @ D @ Phi, np.diag(2 * np.sqrt(w2)), atol=1e-8)


def test_damping_errors():
    with pytest.raises(ValueError, match="rule"):
        damping_matrix(K6, "critical")
    with pytest.raises(ValueError, match="Lambda"):
        damping_matrix(K6, "inertia")
    with pytest.raises(ValueError, match="K"):
        damping_matrix(-K6, "2sqrtk")


def _arm(rng):
    J = rng.normal(size=(6, 7))
    M = _spd(rng, 7, 0.2)
    return J, M


def test_vic_torque_task_and_nullspace():
    rng = np.random.default_rng(5)
    J, M = _arm(rng)
    e, edot = rng.normal(size=6) * 0.01, rng.normal(size=6) * 0.01
    K = K6
    D = damping_matrix(K, "2sqrtk")
    tau_ff = rng.normal(size=7)
    q, v, q_n = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
    lim = np.full(7, 1e6)
    tau, n_sat = vic_torque(J, M, e, edot, K, D, tau_ff, q, v, q_n, 10.0, 2.0, lim)
    assert n_sat == 0
    tau_task = J.T @ (K * e + D @ edot)
    # The null-space part produces no end-effector acceleration: J M⁻¹ τ_null = 0.
    np.testing.assert_allclose(J @ np.linalg.solve(M, tau - tau_task - tau_ff), 0.0, atol=1e-9)
    # Zero error, velocity and posture error: the feed-forward only.
    tau0, _ = vic_torque(J, M, np.zeros(6), np.zeros(6), np.diag(K), D, tau_ff, q, np.zeros(7), q, 10.0, 2.0, lim)
    np.testing.assert_allclose(tau0, tau_ff, atol=1e-12)


def test_vic_torque_saturation_counted():
    rng = np.random.default_rng(6)
    J, M = _arm(rng)
    lim = np.array([87.0] * 4 + [12.0] * 3)
    tau_ff = np.array([100.0, 0, 0, -90.0, 13.0, 0, 0])
    z6, z7 = np.zeros(6), np.zeros(7)
    tau, n_sat = vic_torque(J, M, z6, z6, K6, np.eye(6), tau_ff, z7, z7, z7, 0.0, 0.0, lim)
    assert n_sat == 3
    np.testing.assert_allclose(tau, [87.0, 0, 0, -87.0, 12.0, 0, 0])


def test_limit_avoidance_pushes_out_of_the_band_only():
    from vicdmp.sim.control import limit_avoidance

    lo, hi = np.full(7, -1.0), np.full(7, 2.0)
    q = np.array([-0.95, -0.5, 0.0, 1.9, 1.95, 2.0, 1.0])
    tau = limit_avoidance(q, lo, hi, margin=0.1, stiffness=20.0)
    np.testing.assert_allclose(tau, [20 * 0.05, 0, 0, 0.0, -20 * 0.05, -20 * 0.1, 0], atol=1e-12)
    np.testing.assert_array_equal(limit_avoidance(q, lo, hi, margin=0.0, stiffness=20.0), np.zeros(7))
