"""Quaternion log/exp maps, products, slerp and conversions.

All quaternions are unit quaternions in (w, x, y, z) order (MuJoCo's order), as
arrays of shape (..., 4). Every function broadcasts over leading dimensions.
Conversions to the (x, y, z, w) order of pinocchio and scipy happen only in
:func:`xyzw_from_wxyz` / :func:`wxyz_from_xyzw`.

The log map follows Ude et al. (2014) and METHOD.md section 2:

.. math:: \\log q = \\arccos(w) \\frac{v}{\\lVert v \\rVert}, \\qquad
          \\exp u = (\\cos\\lVert u\\rVert, \\sin\\lVert u\\rVert \\frac{u}{\\lVert u\\rVert})

so that ``2 * log(q)`` is the rotation vector (axis times angle).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "qmul",
    "qconj",
    "qlog",
    "qexp",
    "qnormalize",
    "make_continuous",
    "align_sign",
    "slerp",
    "rotvec_from_quat",
    "quat_from_rotvec",
    "quat_from_matrix",
    "matrix_from_quat",
    "xyzw_from_wxyz",
    "wxyz_from_xyzw",
    "quat_angle",
    "quat_mean",
    "qmul1",
    "qconj1",
    "qlog1",
    "qexp1",
    "qnormalize1",
    "qlog_mul_conj1",
    "qexp_mul1",
]

#: Below this norm of the vector part / tangent vector the small-angle branch
#: (sinc series) is used; the first neglected term is O(eps^4) ~ 1e-24.
_SMALL = 1e-6


def qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p * q``.

    Parameters
    ----------
    p, q : ndarray, shape (..., 4)
        Quaternions (w, x, y, z); broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugate ``q̄`` (the inverse of a unit quaternion), shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def qnormalize(q: np.ndarray) -> np.ndarray:
    """Scale quaternions to unit norm, shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def qlog(q: np.ndarray) -> np.ndarray:
    """Quaternion logarithm ``log q = arccos(w) v/|v|`` (HALF the rotation vector).

    Parameters
    ----------
    q : ndarray, shape (..., 4)
        Unit quaternions (w, x, y, z).

    Returns
    -------
    u : ndarray, shape (..., 3)
        Tangent vectors, ``|u| = angle / 2`` in [0, pi]. ``u = 0`` for the identity.

    Notes
    -----
    Uses ``atan2(|v|, w)``, which equals ``arccos(w)`` for unit q and stays
    accurate near w = ±1 (where arccos loses half its digits). For |v| below
    ``_SMALL`` the factor ``atan2(|v|, w)/|v|`` is replaced by its series
    ``1/w - |v|^2/(3 w^3)`` (used near w = +1 only).
    """
    q = np.asarray(q, dtype=float)
    w = q[..., 0]
    v = q[..., 1:]
    nv = np.linalg.norm(v, axis=-1)
    small = (nv < _SMALL) & (w > 0.0)
    safe_nv = np.where(nv == 0.0, 1.0, nv)
    safe_w = np.where(small, w, 1.0)
    # Near w = -1 with v = 0 the axis is undefined; v * factor is then 0, which
    # is exp-equivalent (exp(0) = -q up to sign, the same rotation).
    factor = np.where(small, 1.0 / safe_w - nv**2 / (3.0 * safe_w**3), np.arctan2(nv, w) / safe_nv)
    return v * factor[..., None]


def qexp(u: np.ndarray) -> np.ndarray:
    """Quaternion exponential ``exp u = (cos|u|, sin|u| u/|u|)``.

    Parameters
    ----------
    u : ndarray, shape (..., 3)
        Tangent vectors (half rotation vectors).

    Returns
    -------
    ndarray, shape (..., 4)
        Unit quaternions (w, x, y, z); the identity for u = 0.
    """
    u = np.asarray(u, dtype=float)
    nu = np.linalg.norm(u, axis=-1)
    small = nu < _SMALL
    safe = np.where(small, 1.0, nu)
    # sin(x)/x with its Taylor series 1 - x^2/6 below _SMALL.
    sinc = np.where(small, 1.0 - nu**2 / 6.0, np.sin(safe) / safe)
    return np.concatenate([np.cos(nu)[..., None], u * sinc[..., None]], axis=-1)


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of unit quaternions.

    The sign of q is chosen so that w >= 0 (shortest rotation), then ``2 log q``.
    Shape (..., 4) -> (..., 3).
    """
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0.0, -q, q)
    return 2.0 * qlog(q)


def quat_from_rotvec(r: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation vector, ``exp(r / 2)``; (..., 3) -> (..., 4)."""
    return qexp(0.5 * np.asarray(r, dtype=float))


def quat_angle(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle in [0, pi] between orientations p and q (double cover aware)."""
    d = np.abs(np.sum(np.asarray(p, float) * np.asarray(q, float), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def make_continuous(Q: np.ndarray) -> np.ndarray:
    """Flip signs along a sequence so that ``q_t · q_{t-1} >= 0`` (double cover).

    Parameters
    ----------
    Q : ndarray, shape (n_steps, 4)

    Returns
    -------
    ndarray, shape (n_steps, 4)
        A copy with the same rotations and no sign jumps.
    """
    Q = np.array(Q, dtype=float, copy=True)
    if len(Q) < 2:
        return Q
    dots = np.sum(Q[1:] * Q[:-1], axis=-1)
    # Each negative dot toggles the sign of every later sample.
    flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0.0, -1.0, 1.0))])
    return Q * flips[:, None]


def align_sign(Q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Flip each quaternion of Q (shape (..., 4)) so that ``q · q_ref >= 0``."""
    Q = np.asarray(Q, dtype=float)
    s = np.sign(np.sum(Q * np.asarray(q_ref, dtype=float), axis=-1, keepdims=True))
    return Q * np.where(s == 0.0, 1.0, s)


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc.

    Parameters
    ----------
    q0, q1 : ndarray, shape (..., 4)
        End orientations, broadcast against each other and ``s``.
    s : ndarray, shape (...)
        Interpolation parameter in [0, 1].

    Returns
    -------
    ndarray, shape (..., 4)
        ``exp(s log(q1 q̄0)) q0``; equals q0 at s = 0 and ±q1 at s = 1.
    """
    q0 = np.asarray(q0, dtype=float)
    q1 = align_sign(np.asarray(q1, dtype=float), q0)
    s = np.asarray(s, dtype=float)[..., None]
    return qmul(qexp(s * qlog(qmul(q1, qconj(q0)))), q0)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), w >= 0, from rotation matrices (..., 3, 3).

    Uses scipy's robust (Shepperd-type) conversion.
    """
    R = np.asarray(R, dtype=float)
    shape = R.shape[:-2]
    from scipy.spatial.transform import Rotation  # scipy (~0.25 s to import) only where it is used

    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(canonical=True)
    return wxyz_from_xyzw(q).reshape(*shape, 4)


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def xyzw_from_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder (w, x, y, z) -> (x, y, z, w), the order of pinocchio and scipy."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def wxyz_from_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder (x, y, z, w) -> (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def quat_mean(Q: np.ndarray) -> np.ndarray:
    """Average orientation (Markley et al. 2007): the principal eigenvector of ``Σ q qᵀ``.

    Parameters
    ----------
    Q : ndarray, shape (n, 4)

    Returns
    -------
    ndarray, shape (4,)
        Unit quaternion with w >= 0; insensitive to the signs of the inputs.
    """
    Q = np.asarray(Q, dtype=float).reshape(-1, 4)
    M = Q.T @ Q
    _, vecs = np.linalg.eigh(M)
    q = vecs[:, -1]
    return q if q[0] >= 0 else -q


# ---------------------------------------------------------------------- one quaternion, plain floats
# Hot loops (the DMP integration) step ONE quaternion at a time, where a numpy call
# costs ~1 µs whatever the size. These take and return tuples of Python floats and
# evaluate the same expressions, in the same order, as the batch functions above, so
# they agree with them to the last bit except where numpy's SIMD atan2/pow differ from
# libm's by an ulp (qlog1). tests/test_quaternion.py checks them against the batch API.
def qmul1(p, q) -> tuple[float, float, float, float]:
    """Hamilton product ``p * q`` of one pair, each 4 floats (w, x, y, z); see :func:`qmul`."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def qconj1(q) -> tuple[float, float, float, float]:
    """Conjugate of one quaternion, 4 floats (w, x, y, z); see :func:`qconj`."""
    w, x, y, z = q
    return (w, -x, -y, -z)


def qnormalize1(q) -> tuple[float, float, float, float]:
    """One quaternion scaled to unit norm, 4 floats; see :func:`qnormalize`."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def qlog1(q) -> tuple[float, float, float]:
    """Logarithm of one unit quaternion (4 floats) -> 3 floats, half the rotation vector; see :func:`qlog`."""
    w, x, y, z = q
    nv = math.sqrt(x * x + y * y + z * z)
    if nv < _SMALL and w > 0.0:
        f = 1.0 / w - nv * nv / (3.0 * w**3)  # series of atan2(|v|, w)/|v| (see qlog)
    else:
        f = math.atan2(nv, w) / (nv if nv != 0.0 else 1.0)
    return (x * f, y * f, z * f)


def qexp1(u) -> tuple[float, float, float, float]:
    """Exponential of one tangent vector (3 floats) -> unit quaternion (4 floats); see :func:`qexp`."""
    ux, uy, uz = u
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    # sin(x)/x with its Taylor series 1 - x^2/6 below _SMALL.
    s = 1.0 - nu * nu / 6.0 if nu < _SMALL else math.sin(nu) / nu
    return (math.cos(nu), ux * s, uy * s, uz * s)


def qlog_mul_conj1(p, q) -> tuple[float, float, float]:
    """``log(p * q̄)`` of one pair of unit quaternions (4 floats each) -> 3 floats.

    Fused :func:`qlog1` ∘ :func:`qmul1` ∘ :func:`qconj1` (one call in hot loops);
    ``2 log(p * q̄)`` is the rotation vector from q to p in base axes.
    """
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    qx, qy, qz = -qx, -qy, -qz
    w = pw * qw - px * qx - py * qy - pz * qz
    x = pw * qx + px * qw + py * qz - pz * qy
    y = pw * qy - px * qz + py * qw + pz * qx
    z = pw * qz + px * qy - py * qx + pz * qw
    nv = math.sqrt(x * x + y * y + z * z)
    if nv < _SMALL and w > 0.0:
        f = 1.0 / w - nv * nv / (3.0 * w**3)
    else:
        f = math.atan2(nv, w) / (nv if nv != 0.0 else 1.0)
    return (x * f, y * f, z * f)


def qexp_mul1(u, q) -> tuple[float, float, float, float]:
    """``exp(u) * q`` renormalised, for one tangent vector (3 floats) and unit quaternion (4 floats).

    Fused :func:`qnormalize1` ∘ :func:`qmul1` ∘ :func:`qexp1`: the exponential-map
    step of an orientation integrator (``u = Δt ω / 2`` in base axes).
    """
    ux, uy, uz = u
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    s = 1.0 - nu * nu / 6.0 if nu < _SMALL else math.sin(nu) / nu
    pw, px, py, pz = math.cos(nu), ux * s, uy * s, uz * s
    qw, qx, qy, qz = q
    w = pw * qw - px * qx - py * qy - pz * qz
    x = pw * qx + px * qw + py * qz - pz * qy
    y = pw * qy - px * qz + py * qw + pz * qx
    z = pw * qz + px * qy - py * qx + pz * qw
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)
