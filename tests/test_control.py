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


# ------------------------------------------------ contracts pinned down by mutation testing (benchmarks/mutation.py)

def _spd6(seed: int, scale: float = 100.0) -> np.ndarray:
    A = np.random.default_rng(seed).normal(size=(6, 6))
    return scale * (A @ A.T + 0.5 * np.eye(6))


def test_fixed_rules_of_a_full_stiffness_matrix():
    """For a full (6, 6) K: D = sqrt(2K) and D = 2 sqrt(K) as principal matrix square roots."""
    K = _spd6(0)
    D1, D2 = damping_matrix(K, "sqrt2k"), damping_matrix(K, "2sqrtk")
    np.testing.assert_allclose(D1 @ D1, 2.0 * K, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(D2 @ D2, 4.0 * K, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(D1, scipy.linalg.sqrtm(2.0 * K).real, rtol=1e-9, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(D1) > 0)
    # a positive semi-definite K (one zero mode) keeps a real root
    w, V = np.linalg.eigh(K)
    w[0] = 0.0
    K0 = (V * w) @ V.T
    D0 = damping_matrix(0.5 * (K0 + K0.T), "sqrt2k")
    assert np.all(np.isfinite(D0))
    np.testing.assert_allclose(D0 @ D0, K0 + K0, atol=1e-8)


def test_inertia_rule_of_a_full_stiffness_and_inertia_is_modal_critical_damping():
    """D = 2ζ S C^{-1/2} S: in the modes of K φ = ω² Λ φ, Φᵀ D Φ = diag(2 ζ ω) (Φᵀ Λ Φ = I)."""
    K, Lam = _spd6(1), _spd6(2, scale=1.0)
    for zeta in (0.7, 1.0):
        D = damping_matrix(K, "inertia", zeta=zeta, Lambda=Lam)
        w2, Phi = scipy.linalg.eigh(K, Lam)
        np.testing.assert_allclose(Phi.T @ D @ Phi, np.diag(2 * zeta * np.sqrt(w2)), rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(damping_matrix(K, "inertia", zeta=zeta, Lambda_inv=np.linalg.inv(Lam)), D,
                                   rtol=1e-10, atol=1e-10)
    assert np.all(damping_matrix(K, "inertia", zeta=0.0, Lambda=Lam) == 0.0)  # ζ = 0 is allowed: no damping
    assert damping_matrix(np.diag(np.arange(6.0)), "2sqrtk")[0, 0] == 0.0  # a zero diagonal entry of a matrix K


def test_inertia_rule_with_a_zero_stiffness_direction_stays_finite():
    K = np.array([0.0, 300.0, 300.0, 10.0, 10.0, 10.0])
    Lam = _spd6(3, scale=1.0)
    D = damping_matrix(K, "inertia", Lambda=Lam)
    assert np.all(np.isfinite(D))
    assert np.abs(D[0]).max() < 1e-3 * np.abs(D).max()  # no damping along the free direction
    w2, Phi = scipy.linalg.eigh(np.diag(K), Lam)
    np.testing.assert_allclose(np.diag(Phi.T @ D @ Phi)[1:], 2 * np.sqrt(w2[1:]), rtol=1e-6)


def test_damping_checks_name_the_problem():
    with pytest.raises(ValueError, match=r"^K: expected a symmetric \(6, 6\) matrix$"):
        damping_matrix(np.triu(_spd6(0)), "sqrt2k")
    sym = _spd6(0)
    nearly = sym.copy()
    nearly[0, 1] += 1e-12 * np.abs(sym).max()  # within round-off of symmetric
    assert np.all(np.isfinite(damping_matrix(nearly, "sqrt2k")))
    big = sym * 1e6
    off = big.copy()
    off[0, 1] += 1e-6 * np.abs(big).max()  # asymmetric far beyond round-off, even for large K
    with pytest.raises(ValueError, match="symmetric"):
        damping_matrix(off, "sqrt2k")
    small = np.eye(6) * 1e-3
    small[0, 1] = 5e-9  # absolute asymmetry 5e-9 (> 1e-9 · max(1, |K|)): refused
    with pytest.raises(ValueError, match="symmetric"):
        damping_matrix(small, "sqrt2k")
    with pytest.raises(ValueError, match=r"^K: expected shape \(6,\) or \(6, 6\), got \(3,\)$"):
        damping_matrix(np.ones(3), "sqrt2k")
    assert damping_matrix(np.zeros(6), "sqrt2k").sum() == 0.0 and damping_matrix(np.full(6, 0.5), "2sqrtk")[0, 0] \
        == pytest.approx(2 * np.sqrt(0.5))  # zero and below-one stiffness are valid
    with pytest.raises(ValueError, match=r"^zeta: expected a value >= 0, got -0.1$"):
        damping_matrix(np.ones(6), "inertia", zeta=-0.1, Lambda=np.eye(6))
    with pytest.raises(ValueError, match=r"^Lambda: the 'inertia' rule needs Lambda or Lambda_inv, got neither$"):
        damping_matrix(np.ones(6), "inertia")
    with pytest.raises(ValueError, match=r"^Lambda: expected shape \(6, 6\), got \(3, 3\)$"):
        damping_matrix(np.ones(6), "inertia", Lambda=np.eye(3))
    with pytest.raises(ValueError, match=r"^Lambda_inv: expected shape \(6, 6\), got \(3, 3\)$"):
        damping_matrix(np.ones(6), "inertia", Lambda_inv=np.eye(3))
    import inspect
    assert inspect.signature(damping_matrix).parameters["zeta"].default == 1.0  # critical unless told otherwise
    np.testing.assert_allclose(damping_matrix(np.full(6, 4.0), "inertia", Lambda=np.eye(6)), 4.0 * np.eye(6))


def test_nullspace_damping_and_the_limit_torque_enter_with_their_signs():
    """With J = 0 (no task) the torque is the null-space term itself: k (q_null − q) − d v + τ_limit + τ_ff."""
    rng = np.random.default_rng(4)
    J = np.zeros((6, 7))
    J[:, :6] = np.eye(6)  # a task on joints 0-5 only; joint 6 is pure null space
    M = np.eye(7)
    q, v = rng.normal(size=7), rng.normal(size=7)
    q_null, lim = rng.normal(size=7), rng.normal(size=7)
    tau, n = vic_torque(J, M, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros((6, 6)), np.zeros(7), q, v, q_null,
                        2.0, 0.5, np.full(7, 1e3), tau_limit=lim)
    assert n == 0
    assert tau[6] == pytest.approx(2.0 * (q_null[6] - q[6]) - 0.5 * v[6] + lim[6], rel=1e-12)
    np.testing.assert_allclose(tau[:6], 0.0, atol=1e-12)  # projected out of the task joints
    # at exactly the effort limit a torque is not counted as saturated
    tau_at, n_at = vic_torque(J, M, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros((6, 6)), np.zeros(7), q, v,
                              q_null, 2.0, 0.5, np.abs(tau) + (np.abs(tau) == 0), tau_limit=lim)
    assert n_at == 0 and np.array_equal(tau_at, tau)


def test_small_angle_series_match_the_closed_forms():
    """Just below the series threshold the series give the angle to double precision (their second-order terms,
    ~1e-13 relative there, are checked by this tolerance)."""
    p = np.zeros(3)
    for theta in (5e-7, 9e-7, 2e-6):
        q_d = quat_from_rotvec(np.array([theta, 0.0, 0.0]))
        q = np.array([1.0, 0.0, 0.0, 0.0])
        e = pose_error(p, q, p, q_d, "rotvec")
        assert e[3] == pytest.approx(theta, rel=1e-15, abs=0.0) and e[4] == e[5] == 0.0
        em = pose_error_matrix(p, np.eye(3), p, matrix_from_quat(q_d), "rotvec")
        assert em[3] == pytest.approx(theta, rel=1e-15, abs=0.0)
    # the sign of the error quaternion is chosen for the short way, also for w exactly 0 (a half turn)
    half = pose_error(p, np.array([1.0, 0.0, 0.0, 0.0]), p, np.array([0.0, 0.0, 1.0, 0.0]), "rotvec")
    assert np.abs(half[3:]).tolist() == pytest.approx([0.0, np.pi, 0.0])
    with pytest.raises(ValueError, match=r"^p: expected shape \(3,\)"):
        pose_error(np.zeros(2), q, p, q_d)
    for bad, name in (((p, q, np.zeros(2), q_d), "p_d"), ((p, np.zeros(3), p, q_d), "q"),
                      ((p, q, p, np.zeros(3)), "q_d")):
        with pytest.raises(ValueError, match=rf"^{name}: expected shape"):
            pose_error(*bad)
    out = np.full(6, np.nan)
    assert pose_error_matrix(p, np.eye(3), p, np.eye(3), out=out) is out and np.all(out == 0.0)
    assert np.array_equal(pose_error_matrix(p, np.eye(3), p, matrix_from_quat(q_d)),
                          pose_error_matrix(p, np.eye(3), p, matrix_from_quat(q_d), "rotvec"))


def test_symmetry_tolerance_scales_with_the_stiffness():
    """A full K is symmetric up to 1e-9 · max(1, max|K|) in absolute terms (round-off of a rotated stiffness)."""
    for scale in (1.0, 1000.0):
        K = scale * np.diag([1.0, 0.9, 0.8, 0.7, 0.6, 0.5])
        near = K.copy()
        near[0, 1] = 0.9e-9 * scale  # below the tolerance: accepted as symmetric
        np.testing.assert_allclose(damping_matrix(near, "2sqrtk"), damping_matrix(K, "2sqrtk"), atol=1e-6)
        far = K.copy()
        far[0, 1] = 1.5e-9 * scale  # beyond it
        with pytest.raises(ValueError, match="expected a symmetric"):
            damping_matrix(far, "2sqrtk")


def test_fixed_rules_of_a_rank_deficient_stiffness_matrix_are_finite():
    """A full stiffness with zero eigenvalues (no stiffness in some directions) whose eigen decomposition
    returns them a few ulps below zero still gives the square root of its non-negative part."""
    k = np.array([800.0, 500.0, 0.0, 0.0, 0.0, 0.0])
    for seed in range(50):  # a rotation whose zero eigenvalues come out below 0 (most do)
        Q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(6, 6)))
        K = (Q * k) @ Q.T
        K = 0.5 * (K + K.T)
        if np.linalg.eigh(0.5 * (2.0 * K + (2.0 * K).T))[0].min() < 0.0:
            break
    assert np.linalg.eigh(0.5 * (2.0 * K + (2.0 * K).T))[0].min() < 0.0  # the round-off this test is about
    expected = (Q * np.sqrt(2.0 * k)) @ Q.T
    D = damping_matrix(K, "sqrt2k")
    assert np.all(np.isfinite(D))
    np.testing.assert_allclose(D, expected, atol=1e-6)


def test_inertia_rule_clamps_c_eigenvalues_at_1e_12_of_the_largest():
    """Modes of C = S Λ⁻¹ S below 1e-12 · its largest eigenvalue are damped as if at that floor; modes above it
    get 2ζ sqrt(k λ) exactly, also when every stiffness is below 1."""
    lam = np.ones(6)
    # all C eigenvalues (= k here) below 1; the smallest mode 1e-11 of the largest: above the floor
    k = np.array([1e-2, 1e-2, 1e-2, 1e-2, 1e-2, 1e-13])
    D = damping_matrix(k, "inertia", zeta=1.0, Lambda=np.diag(lam))
    np.testing.assert_allclose(np.diag(D), 2.0 * np.sqrt(k * lam), rtol=1e-9)
    # a large mode with small ones next to it: the floor is 1e-12 of the largest, not of the next ones
    k = np.array([1e3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-11])
    D = damping_matrix(k, "inertia", zeta=1.0, Lambda=np.diag(lam))
    floor = 1e-12 * 1e3
    expected = 2.0 * np.sqrt(k * lam)
    expected[5] = 2.0 * k[5] / np.sqrt(floor)  # 2ζ S² / sqrt(floor) for the clamped mode
    np.testing.assert_allclose(np.diag(D), expected, rtol=1e-9)
