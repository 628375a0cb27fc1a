"""Properties of vicdmp.quaternion: log/exp round trips, products, slerp, conversions, mean."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from vicdmp import quaternion as qt

settings.register_profile("vicdmp", max_examples=60, deadline=None)
settings.load_profile("vicdmp")

_finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_quats(draw):
    v = draw(arrays(np.float64, 4, elements=_finite))
    n = np.linalg.norm(v)
    if n < 1e-3:
        v, n = np.array([1.0, 0.0, 0.0, 0.0]), 1.0
    return v / n


@st.composite
def tangents(draw, max_norm=np.pi - 1e-3):
    u = draw(arrays(np.float64, 3, elements=st.floats(-4.0, 4.0, allow_nan=False)))
    n = np.linalg.norm(u)
    if n > max_norm:
        u = u / n * max_norm * draw(st.floats(0.0, 1.0))
    return u


def _same_rotation(p, q, atol=1e-9):
    return min(np.abs(p - q).max(), np.abs(p + q).max()) < atol


@given(unit_quats())
def test_exp_log_is_identity_up_to_sign(q):
    assert _same_rotation(qt.qexp(qt.qlog(q)), q)


@given(tangents())
def test_log_exp_is_identity_inside_the_ball(u):
    np.testing.assert_allclose(qt.qlog(qt.qexp(u)), u, atol=1e-9)


def test_log_exp_small_angle_branch():
    for eps in (0.0, 1e-12, 1e-8, 1e-6, 2e-6, 1e-4):
        u = np.array([eps, -0.5 * eps, 0.25 * eps])
        q = qt.qexp(u)
        np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-15)
        np.testing.assert_allclose(qt.qlog(q), u, atol=1e-15, rtol=1e-9)


@given(unit_quats(), unit_quats(), unit_quats())
def test_qmul_associative_and_inverse(p, q, r):
    np.testing.assert_allclose(qt.qmul(qt.qmul(p, q), r), qt.qmul(p, qt.qmul(q, r)), atol=1e-12)
    np.testing.assert_allclose(qt.qmul(q, qt.qconj(q)), [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(qt.qmul(qt.qconj(q), q), [1, 0, 0, 0], atol=1e-12)


@given(unit_quats(), unit_quats())
def test_qmul_matches_matrix_product(p, q):
    np.testing.assert_allclose(
        qt.matrix_from_quat(qt.qmul(p, q)), qt.matrix_from_quat(p) @ qt.matrix_from_quat(q), atol=1e-12
    )


@given(unit_quats(), unit_quats())
def test_slerp_endpoints_and_constant_angular_speed(q0, q1):
    s = np.linspace(0.0, 1.0, 11)
    Q = qt.slerp(q0, q1, s)
    np.testing.assert_allclose(Q[0], q0, atol=1e-12)
    assert _same_rotation(Q[-1], q1)
    np.testing.assert_allclose(np.linalg.norm(Q, axis=1), 1.0, atol=1e-12)
    steps = qt.quat_angle(Q[1:], Q[:-1])
    np.testing.assert_allclose(steps, qt.quat_angle(q0, q1) / 10.0, atol=1e-7)


def test_slerp_takes_the_shorter_arc():
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q1 = -qt.quat_from_rotvec([0.0, 0.0, 0.5])  # same rotation as +, opposite sign
    mid = qt.slerp(q0, q1, 0.5)
    np.testing.assert_allclose(qt.quat_angle(mid, q0), 0.25, atol=1e-12)


def test_make_continuous_removes_sign_jumps_and_keeps_rotations():
    rng = np.random.default_rng(0)
    Q = qt.quat_from_rotvec(np.cumsum(rng.normal(0, 0.05, (200, 3)), axis=0))
    flips = rng.choice([-1.0, 1.0], size=200)
    Qc = qt.make_continuous(Q * flips[:, None])
    assert np.all(np.sum(Qc[1:] * Qc[:-1], axis=1) >= 0)
    assert _same_rotation(Qc[0], Q[0])
    np.testing.assert_allclose(np.abs(np.sum(Qc * Q, axis=1)), 1.0, atol=1e-12)


def test_align_sign():
    rng = np.random.default_rng(1)
    Q = qt.qnormalize(rng.normal(size=(50, 4)))
    ref = qt.qnormalize(rng.normal(size=4))
    A = qt.align_sign(Q, ref)
    assert np.all(A @ ref >= 0)
    np.testing.assert_allclose(np.abs(A), np.abs(Q))


@given(unit_quats())
def test_matrix_round_trip_and_scipy(q):
    R = qt.matrix_from_quat(q)
    np.testing.assert_allclose(R, Rotation.from_quat(qt.xyzw_from_wxyz(q)).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert _same_rotation(qt.quat_from_matrix(R), q, atol=1e-9)
    assert qt.quat_from_matrix(R)[0] >= 0


@given(unit_quats())
def test_rotvec_matches_scipy(q):
    r = qt.rotvec_from_quat(q)
    r_scipy = Rotation.from_quat(qt.xyzw_from_wxyz(q)).as_rotvec()
    if np.linalg.norm(r) < np.pi - 1e-6:  # at exactly pi both signs are valid
        np.testing.assert_allclose(r, r_scipy, atol=1e-9)
    assert _same_rotation(qt.quat_from_rotvec(r), q)
    np.testing.assert_allclose(r, 2.0 * qt.qlog(q if q[0] >= 0 else -q), atol=1e-12)


def test_order_conversions_are_inverse():
    q = np.array([0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(qt.xyzw_from_wxyz(q), [0.2, 0.3, 0.4, 0.1])
    np.testing.assert_array_equal(qt.wxyz_from_xyzw(qt.xyzw_from_wxyz(q)), q)


@pytest.mark.parametrize("seed", range(5))
def test_quat_mean_of_symmetric_cloud_is_its_centre(seed):
    rng = np.random.default_rng(seed)
    centre = qt.qnormalize(rng.normal(size=4))
    d = rng.normal(0.0, 0.2, (100, 3))
    U = np.concatenate([d, -d])  # symmetric about the centre in its tangent space
    Q = qt.qmul(qt.qexp(U), centre)
    Q *= rng.choice([-1.0, 1.0], size=(len(Q), 1))  # signs must not matter
    m = qt.quat_mean(Q)
    assert m[0] >= 0
    assert abs(m @ centre) == pytest.approx(1.0, abs=1e-12)  # angle via arccos is only sqrt(eps) accurate


def test_quat_angle_double_cover():
    q = qt.quat_from_rotvec([0.3, 0.0, 0.0])
    assert qt.quat_angle(q, -q) == pytest.approx(0.0, abs=1e-7)
    assert qt.quat_angle(q, [1, 0, 0, 0]) == pytest.approx(0.3)


# ---------------------------------------------------------------------- single-quaternion float helpers
def _cases_for_single_helpers():
    rng = np.random.default_rng(7)
    Q = qt.qnormalize(rng.normal(size=(300, 4)))
    Q[:5] = [[1, 0, 0, 0], [-1, 0, 0, 0], [0, 1, 0, 0], [1, 1e-8, -2e-8, 3e-9], [-1, 1e-8, 0, 0]]
    Q[:5] = qt.qnormalize(Q[:5])
    U = rng.normal(size=(300, 3)) * rng.choice([1e-9, 1e-3, 1.0, 3.0], size=(300, 1))
    U[0] = 0.0
    return Q, U


def test_single_quaternion_helpers_equal_the_batch_functions():
    Q, U = _cases_for_single_helpers()
    P = np.roll(Q, 1, axis=0)
    tol = dict(rtol=0, atol=1e-15)
    for p, q, u in zip(P, Q, U):
        tp, tq, tu = tuple(p.tolist()), tuple(q.tolist()), tuple(u.tolist())
        np.testing.assert_allclose(qt.qmul1(tp, tq), qt.qmul(p, q), **tol)
        np.testing.assert_array_equal(qt.qconj1(tq), qt.qconj(q))
        np.testing.assert_allclose(qt.qnormalize1(tuple((2.5 * q).tolist())), qt.qnormalize(2.5 * q), **tol)
        np.testing.assert_allclose(qt.qlog1(tq), qt.qlog(q), **tol)
        np.testing.assert_allclose(qt.qexp1(tu), qt.qexp(u), **tol)
        # The fused forms equal their compositions.
        np.testing.assert_allclose(qt.qlog_mul_conj1(tp, tq), qt.qlog(qt.qmul(p, qt.qconj(q))), **tol)
        np.testing.assert_allclose(qt.qexp_mul1(tu, tq), qt.qnormalize(qt.qmul(qt.qexp(u), q)), **tol)
        assert all(isinstance(c, float) for c in qt.qexp_mul1(tu, tq))


def test_single_quaternion_helpers_round_trip():
    _, U = _cases_for_single_helpers()
    for u in U[np.linalg.norm(U, axis=1) < np.pi]:
        np.testing.assert_allclose(qt.qlog1(qt.qexp1(tuple(u.tolist()))), u, atol=1e-12)


def _small_rotation(nv, axis=(0.6, -0.48, 0.64)):
    """Unit quaternion with vector part of norm ``nv`` (< _SMALL: the series branches) along ``axis``."""
    v = nv * np.asarray(axis) / np.linalg.norm(axis)
    return np.concatenate([[np.sqrt(1.0 - nv**2)], v])


@pytest.mark.parametrize("nv", [1e-9, 3e-7, 9.9e-7])
def test_small_angle_series_keep_full_relative_precision(nv):
    """Below _SMALL the log and exp series must agree with atan2(|v|, w)/|v| and sin|u|/|u| to a few ulp
    RELATIVE to the tiny vector part (the absolute tolerances above cannot see the series' second term)."""
    q = _small_rotation(nv)
    u_ref = q[1:] * np.arctan2(nv, q[0]) / nv
    one = (1.0, 0.0, 0.0, 0.0)
    tol = dict(rtol=4e-16, atol=0)
    np.testing.assert_allclose(qt.qlog(q), u_ref, **tol)
    np.testing.assert_allclose(qt.qlog1(tuple(q.tolist())), u_ref, **tol)
    # q * identity-conjugate is exact, so the fused form sees exactly q (and its inverse for swapped arguments).
    np.testing.assert_allclose(qt.qlog_mul_conj1(tuple(q.tolist()), one), u_ref, **tol)
    np.testing.assert_allclose(qt.qlog_mul_conj1(one, tuple(q.tolist())), -u_ref, **tol)
    u = u_ref
    nu = np.linalg.norm(u)
    v_ref = u * np.sin(nu) / nu
    np.testing.assert_allclose(qt.qexp(u)[1:], v_ref, **tol)
    np.testing.assert_allclose(qt.qexp1(tuple(u.tolist()))[1:], v_ref, **tol)
    np.testing.assert_allclose(qt.qexp_mul1(tuple(u.tolist()), one)[1:], v_ref, **tol)


def test_make_continuous_short_sequences_and_copy():
    q = qt.quat_from_rotvec([0.2, -0.1, 0.3])
    np.testing.assert_array_equal(qt.make_continuous(np.stack([q, -q])), np.stack([q, q]))  # two samples flip too
    one = q[None, :].copy()
    out = qt.make_continuous(one)
    out[0, 0] = 7.0
    assert one[0, 0] == q[0]  # a copy even when nothing is flipped


def test_batch_shapes_of_matrix_and_order_conversions():
    rng = np.random.default_rng(3)
    Q = qt.qnormalize(rng.normal(size=(2, 5, 4)))
    Q[..., 0] = np.abs(Q[..., 0])
    R = qt.matrix_from_quat(Q)
    assert R.shape == (2, 5, 3, 3)
    Qr = qt.quat_from_matrix(R)
    assert Qr.shape == (2, 5, 4)
    np.testing.assert_allclose(Qr, Q, atol=1e-12)
    X = qt.xyzw_from_wxyz(Q)
    assert X.shape == (2, 5, 4)
    np.testing.assert_array_equal(X[..., 3], Q[..., 0])
    np.testing.assert_array_equal(X[..., :3], Q[..., 1:])
    np.testing.assert_array_equal(qt.wxyz_from_xyzw(X), Q)


def test_align_sign_keeps_orthogonal_quaternions_unchanged():
    ref = np.array([1.0, 0.0, 0.0, 0.0])
    Q = np.array([[0.0, 0.6, 0.0, 0.8], [-0.6, 0.0, 0.8, 0.0]])  # q · ref = 0 and < 0
    np.testing.assert_array_equal(qt.align_sign(Q, ref), [[0.0, 0.6, 0.0, 0.8], [0.6, -0.0, -0.8, -0.0]])


def test_exp_step_renormalises_a_drifted_quaternion():
    """qexp_mul1 is the integrator step: it must remove norm drift of its input, component by component."""
    q = qt.qnormalize(np.array([0.3, -0.5, 0.7, 0.4]))
    u = (0.01, -0.02, 0.005)
    out = qt.qexp_mul1(u, tuple((1.001 * q).tolist()))
    assert abs(np.linalg.norm(out) - 1.0) < 1e-15
    np.testing.assert_allclose(out, qt.qmul(qt.qexp(np.array(u)), q), rtol=0, atol=1e-15)


def test_the_identity_and_zero_tangents_raise_no_floating_point_error():
    """The placeholders of the branches not taken keep 0/0 out of the identity's log and exp."""
    U = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [5e-7, 0.0, 0.0]])
    Q = np.array([[1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.8, 0.6, 0.0, 0.0]])
    with np.errstate(all="raise"):
        E = qt.qexp(U)
        L = qt.qlog(Q)
        R = qt.rotvec_from_quat(Q)
        P = qt.quat_from_rotvec(U)
    np.testing.assert_array_equal(E[0], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(L[:2], np.zeros((2, 3)))
    np.testing.assert_allclose(R[2], [2.0 * np.arctan2(0.6, 0.8), 0.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(P[1], qt.qexp(0.5 * U[1]), rtol=1e-15)
