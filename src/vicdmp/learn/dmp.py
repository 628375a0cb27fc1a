"""Extended DMP: position, orientation (Ude 2014) and stiffness primitives on one phase."""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

import vicdmp
from vicdmp.config import enum
from vicdmp.errors import InputError
from vicdmp.fileio import load_npz, save_npz
from vicdmp.quaternion import _SMALL as _SMALL_ANGLE
from vicdmp.quaternion import align_sign, make_continuous, qconj, qexp, qlog, qmul, qnormalize

__all__ = ["CanonicalSystem", "DMP", "QuaternionDMP", "ExtendedDMP", "Rollout", "FORMAT_VERSION", "GOAL_SCALINGS",
           "STIFFNESS_SCALINGS", "spatial_map", "range_map"]

log = logging.getLogger(__name__)

#: How a rollout's pose follows new goals (see ExtendedDMP.rollout): the paper's per-axis
#: forcing-term scaling, none, or spatial (one rotation and one uniform scale).
GOAL_SCALINGS = enum("goal_scaling")
#: How the stiffness profile follows new start and goal values (see ExtendedDMP.rollout).
STIFFNESS_SCALINGS = enum("stiffness_scaling")

#: Version of the skill.npz layout written by :meth:`ExtendedDMP.save`.
FORMAT_VERSION = 1

#: Relative tolerance on the spacing of a "uniform" time grid.
_GRID_RTOL = 1e-6
#: Rollout grids whose steps agree to this relative tolerance (linspace: ~1e-13) are
#: integrated with the block-vectorised recurrence (the step error it neglects is
#: ~1e-16 relative); other grids step by step.
_UNIFORM_RTOL = 1e-9


class CanonicalSystem:
    """Phase ``τ ẋ = −α_x x``, x(0) = 1, and the normalised Gaussian basis in phase.

    The phase is evaluated in closed form, ``x(t) = exp(−α_x t / τ)``, so every
    primitive driven by it is synchronised exactly. Centres are evenly spaced
    in time over [0, τ]: ``c_s = exp(−α_x s / (S − 1))``, s = 0..S−1. Widths:
    ``ψ_s(x) = exp(−h_s (x − c_s)²)``, ``h_s = 1 / (2 σ_s²)`` with
    ``σ_s = width_factor · |c_{s+1} − c_s|`` (the last basis reuses the last
    spacing), so neighbouring bases overlap by the same fraction everywhere.

    Parameters
    ----------
    alpha_x : float
        Decay; ``x(τ) = exp(−α_x)``.
    n_basis : int
        S, basis functions per dimension.
    width_factor : float
        Standard deviation of a basis in units of the local spacing of centres.
    """

    def __init__(self, alpha_x: float = 4.0, n_basis: int = 100, width_factor: float = 1.5) -> None:
        if not alpha_x > 0:
            raise ValueError(f"dmp.alpha_x: expected > 0, got {alpha_x}")
        if int(n_basis) != n_basis or n_basis < 2:
            raise ValueError(f"dmp.n_basis: expected an integer >= 2, got {n_basis}")
        if not width_factor > 0:
            raise ValueError(f"dmp.width_factor: expected > 0, got {width_factor}")
        self.alpha_x = float(alpha_x)
        self.n_basis = int(n_basis)
        self.width_factor = float(width_factor)
        self.centres = np.exp(-self.alpha_x * np.linspace(0.0, 1.0, self.n_basis))
        spacing = np.abs(np.diff(self.centres))
        sigma = self.width_factor * np.append(spacing, spacing[-1])
        self.widths = 1.0 / (2.0 * sigma**2)

    def phase(self, t: np.ndarray, tau: float) -> np.ndarray:
        """Phase x at times ``t`` (s, from the start), shape (n,), for duration ``tau``."""
        return np.exp(-self.alpha_x * np.asarray(t, dtype=float) / tau)

    def features(self, x: np.ndarray) -> np.ndarray:
        """Regressors of the forcing term ``ψ_s(x) / Σ ψ(x) · x``, shape (n, S).

        The normalisation subtracts the largest exponent first (log-sum-exp),
        so a phase between widely spaced centres cannot give 0/0.
        """
        x = np.asarray(x, dtype=float).reshape(-1, 1)
        e = -self.widths * (x - self.centres) ** 2
        psi = np.exp(e - e.max(axis=1, keepdims=True))
        return psi / psi.sum(axis=1, keepdims=True) * x


#: Rows per block when the features of a rollout grid are evaluated (cache-sized blocks;
#: each row is computed independently, so the result equals one call on the whole grid).
_FEATURE_BLOCK = 256


def _grid_features(canonical: CanonicalSystem, t: np.ndarray, tau: float) -> np.ndarray:
    """Forcing-term regressors on a rollout grid, shape (n, S), cached for the last (t, τ).

    The three primitives of an :class:`ExtendedDMP` share the canonical system and
    the grid, so one rollout evaluates the basis once instead of three times. The
    cache holds one grid per canonical system; the array is read-only.
    """
    t = np.asarray(t, dtype=float)
    key = (float(tau), t.shape, t.tobytes())
    cached = getattr(canonical, "_grid_cache", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    x = canonical.phase(t, tau)
    Phi = np.concatenate([canonical.features(x[i:i + _FEATURE_BLOCK]) for i in range(0, len(x), _FEATURE_BLOCK)])
    Phi.flags.writeable = False
    canonical._grid_cache = (key, Phi)
    return Phi


def _solve_weights(Phi: np.ndarray, F: np.ndarray, regularization: float) -> np.ndarray:
    """Ridge least squares ``θ = (ΦᵀΦ + λ I)⁻¹ Φᵀ F``, one solve for every column of F.

    λ = ``regularization`` times the mean diagonal of ΦᵀΦ, so the ridge term is
    independent of the number of samples. Returns shape (n_dims, S).
    """
    gram = Phi.T @ Phi
    lam = regularization * np.trace(gram) / gram.shape[0]
    gram[np.diag_indices_from(gram)] += lam
    import scipy.linalg  # only fitting needs it: a rollout job skips its import

    return scipy.linalg.solve(gram, Phi.T @ F, assume_a="pos").T


def _check_grid(t: Any, name: str = "t") -> tuple[np.ndarray, float, float]:
    """Validate a uniform increasing time grid; return (t from 0, duration τ, step dt)."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 3:
        raise InputError(f"{name}: expected shape (n,) with n >= 3, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InputError(f"{name}: expected finite times")
    tau = float(t[-1] - t[0])
    dt = tau / (len(t) - 1)
    if not dt > 0 or np.max(np.abs(np.diff(t) - dt)) > _GRID_RTOL * dt:
        raise InputError(f"{name}: expected a uniform, increasing grid, got steps in "
                         f"[{np.min(np.diff(t))}, {np.max(np.diff(t))}] s")
    return t - t[0], tau, dt


def _check_array(a: Any, n: int, d: int, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape != (n, d):
        raise InputError(f"{name}: expected shape ({n}, {d}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        row = int(np.flatnonzero(~np.all(np.isfinite(a), axis=1))[0])
        raise InputError(f"{name}: expected finite values, got NaN/inf at row {row}")
    return a


def _rollout_grid(tau: float, dt: float) -> np.ndarray:
    """Grid over [0, τ] with step close to ``dt`` and the last sample exactly at τ."""
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau: expected a duration > 0 s, got {tau}")
    if not (np.isfinite(dt) and 0 < dt <= tau):
        raise ValueError(f"dt: expected 0 < dt <= tau = {tau} s, got {dt}")
    n = int(round(tau / dt)) + 1
    return np.linspace(0.0, tau, max(n, 2))


class _Fitted:
    """Shared parameters and goal-scaling rule of the primitives."""

    #: Names of the fitted arrays saved by :meth:`state`.
    _STATE = ("weights", "y0", "goal", "z0", "fixed", "fixed_scale", "demo_scale")

    def __init__(self, n_dims: int, canonical: CanonicalSystem, alpha: float, beta: float | None,
                 regularization: float, amplitude_eps: float) -> None:
        if not alpha > 0:
            raise ValueError(f"dmp.alpha: expected > 0, got {alpha}")
        if not regularization >= 0:
            raise ValueError(f"dmp.regularization: expected >= 0, got {regularization}")
        if not amplitude_eps >= 0:
            raise ValueError(f"dmp.amplitude_eps: expected >= 0, got {amplitude_eps}")
        self.n_dims = int(n_dims)
        self.canonical = canonical
        self.alpha = float(alpha)
        self.beta = self.alpha / 4.0 if beta is None else float(beta)
        self.regularization = float(regularization)
        self.amplitude_eps = float(amplitude_eps)
        self.weights: np.ndarray | None = None

    def _set_scaling(self, delta: np.ndarray, amplitude: np.ndarray) -> None:
        """Choose per dimension between goal scaling and a fixed scale (pitfall 3).

        A dimension is *fixed* when ``|g − y0| <= amplitude_eps · amplitude``
        (amplitude: the demonstration's range in that dimension). Its forcing
        term is then scaled by the demonstration's amplitude (1 if the
        dimension never moves) in every rollout, whatever the new start and
        goal: dividing the forcing target by a near-zero ``g − y0`` would blow
        the weights up, and a new goal would multiply the shape by
        ``(g' − y0') / (g − y0)``. Goal-scaled dimensions use ``g − y0`` as usual.
        """
        self.fixed = np.abs(delta) <= self.amplitude_eps * amplitude
        self.fixed_scale = np.where(amplitude > 0, amplitude, 1.0)
        self.demo_scale = np.where(self.fixed, self.fixed_scale, delta)
        if np.any(self.fixed):
            log.info("%s: dimensions %s have goal ~ start; fixed amplitude scaling",
                     type(self).__name__, np.flatnonzero(self.fixed).tolist())

    def _scale(self, delta: np.ndarray, scaling: str = "goal") -> np.ndarray:
        """Forcing-term scale G of a rollout toward a goal at ``delta = g − y0``.

        ``goal`` (METHOD.md §5): ``G = g − y0`` per dimension, the fixed
        amplitude where the demonstration's goal equals its start (pitfall 3).
        ``none``: the demonstration's own scale whatever the new goal, so the
        learned shape is kept and the new goal only moves the attractor (the
        forcing term is not stretched, mirrored or amplified by a new goal).
        """
        if scaling == "none":
            return self.demo_scale
        return np.where(self.fixed, self.fixed_scale, delta)

    def _basis_forcing(self, t: np.ndarray, tau: float) -> np.ndarray:
        """The unscaled forcing term ``Φ Wᵀ`` (n, n_dims) on a rollout grid (the rollout multiplies it by G),
        kept for the last grid and weights: the trials of a job roll one primitive out on one grid toward
        their own goals, and the product was most of a rollout's cost besides the recurrence."""
        Phi = _grid_features(self.canonical, t, tau)  # the same array while the grid is the same
        kept = getattr(self, "_forcing", None)
        if kept is None or kept[0] is not Phi or not np.array_equal(kept[1], self.weights):
            kept = self._forcing = (Phi, self.weights.copy(), Phi @ self.weights.T)
        return kept[2]

    def _check_fitted(self) -> None:
        if self.weights is None:
            raise RuntimeError(f"{type(self).__name__}: call fit() before rollout()")

    def state(self, prefix: str) -> dict[str, np.ndarray]:
        """Fitted arrays, keys prefixed (for one .npz)."""
        self._check_fitted()
        return {prefix + k: np.asarray(getattr(self, k)) for k in self._STATE}

    def load_state(self, arrays: Mapping[str, np.ndarray], prefix: str) -> None:
        for k in self._STATE:
            setattr(self, k, np.array(arrays[prefix + k]))


class DMP(_Fitted):
    """Discrete DMP on R^n (positions, stiffness): a spring-damper towards g plus a learnt forcing term.

    .. math:: τ ż = α(β(g − y) − z) + G f(x), \\qquad τ ẏ = z, \\qquad G = diag(g − y_0)

    (Ijspeert et al. 2013; METHOD.md §5), β = α/4 (critically damped).

    Parameters
    ----------
    n_dims : int
    canonical : CanonicalSystem
        Phase and basis, shared with the other primitives of a skill.
    alpha : float
        Gain α, 1/s in units of τ.
    beta : float, optional
        Default α/4.
    regularization : float
        Ridge term, relative to the mean diagonal of the regressors' Gram matrix.
    amplitude_eps : float
        Goal-scaling threshold (see ``_set_scaling``).
    """

    def fit(self, t: np.ndarray, Y: np.ndarray, Yd: np.ndarray | None = None,
            Ydd: np.ndarray | None = None) -> "DMP":
        """Learn the weights from a demonstration on a uniform grid.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Uniform times, s; τ = t[-1] − t[0].
        Y : ndarray, shape (n, n_dims)
        Yd, Ydd : ndarray, shape (n, n_dims), optional
            Velocity and acceleration; default second-order finite differences.

        Notes
        -----
        Forcing target, acceleration included (the paper omits it):
        ``f = G⁻¹ (τ² ÿ − α(β(g − y) − τ ẏ))``, then one ridge solve for all dimensions.
        """
        t, tau, dt = _check_grid(t)
        Y = _check_array(Y, len(t), self.n_dims, "Y")
        n = len(t)
        Yd = np.gradient(Y, dt, axis=0, edge_order=2) if Yd is None else _check_array(Yd, n, self.n_dims, "Yd")
        Ydd = np.gradient(Yd, dt, axis=0, edge_order=2) if Ydd is None else _check_array(Ydd, n, self.n_dims, "Ydd")
        self.y0, self.goal = Y[0].copy(), Y[-1].copy()
        self.z0 = tau * Yd[0]
        self._set_scaling(self.goal - self.y0, np.ptp(Y, axis=0))
        F = (tau**2 * Ydd - self.alpha * (self.beta * (self.goal - Y) - tau * Yd)) / self.demo_scale
        Phi = self.canonical.features(self.canonical.phase(t, tau))
        self.weights = _solve_weights(Phi, F, self.regularization)
        return self

    def rollout(self, t: np.ndarray, tau: float, y0: np.ndarray | None = None,
                goal: np.ndarray | None = None, scaling: str = "goal") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate on the grid ``t`` (s, from 0) for duration ``tau`` (semi-implicit Euler).

        Parameters
        ----------
        t : ndarray, shape (n,)
            Increasing times from 0.
        tau : float
            Temporal scaling, s.
        y0, goal : ndarray, shape (n_dims,), optional
            Start and goal; default the demonstration's.
        scaling : {"goal", "none"}
            Forcing-term scaling toward a new goal (see :meth:`_scale`).

        Returns
        -------
        Y, Yd, Ydd : ndarray, shape (n, n_dims)
            Position, velocity ``z/τ`` and acceleration ``ż/τ``.

        Notes
        -----
        The start velocity is the demonstration's, in phase units and with
        the goal scaling applied (``z0' = z0 G'/G``), so that for goal-scaled
        dimensions the rollout is exactly the demonstration's rollout mapped
        by ``g' + G'/G (y − g)``.

        On a uniform grid the recurrence is evaluated block-vectorised
        (:func:`_integrate_linear_uniform`, equal to the step-by-step loop to
        ~1e-14 relative); other grids step by step in plain floats.
        """
        self._check_fitted()
        y = (self.y0 if y0 is None else np.asarray(y0, float)).copy()
        g = self.goal if goal is None else np.asarray(goal, float)
        G = self._scale(g - y, scaling)
        z = self.z0 * G / self.demo_scale
        F = self._basis_forcing(t, tau) * G
        dts = np.diff(t)
        ab, a, tau = self.alpha * self.beta, self.alpha, float(tau)
        h = float(t[-1] - t[0]) / max(len(t) - 1, 1)
        if len(t) > 1 and np.max(np.abs(dts - h)) <= _UNIFORM_RTOL * h:
            Y, Z, Zd = _integrate_linear_uniform(F, h, y, z, g, ab, a, tau)
        else:
            # Non-uniform grid: the recurrence step by step, one plain-float loop per
            # (decoupled) dimension.
            dts = dts.tolist()
            cols = [_integrate_linear(F[:, d].tolist(), dts, float(y[d]), float(z[d]), float(g[d]), ab, a, tau)
                    for d in range(self.n_dims)]
            Y, Z, Zd = (np.array([c[j] for c in cols]).T for j in range(3))
        return Y, Z / tau, Zd / tau


class QuaternionDMP(_Fitted):
    """Orientation DMP on unit quaternions (Ude, Nemec, Petrič, Morimoto 2014).

    .. math:: τ \\dot η = α(β\\, 2\\log(q_g * \\bar q) − η) + G_q f(x), \\qquad
              τ \\dot q = \\tfrac12 η * q, \\qquad G_q = diag(2 \\log(q_g * \\bar q_0))

    η = τ ω, ω the angular velocity in the base frame (rad/s). The paper
    prints "2 log q_g − q_0" for G_q (METHOD.md §5). The orientation is
    advanced with the exponential map, ``q_{k+1} = exp(Δt/(2τ) η) * q_k``,
    never by adding.
    """

    def __init__(self, canonical: CanonicalSystem, alpha: float, beta: float | None,
                 regularization: float, amplitude_eps: float) -> None:
        super().__init__(3, canonical, alpha, beta, regularization, amplitude_eps)

    def fit(self, t: np.ndarray, Q: np.ndarray) -> "QuaternionDMP":
        """Learn the weights from orientations ``Q`` (n, 4) (w, x, y, z) on a uniform grid ``t``.

        The sequence is made sign-continuous first. ω = 2 (q̇ * q̄)_xyz and ω̇
        come from second-order finite differences. Forcing target:
        ``f = G_q⁻¹ (τ² ω̇ − α(β 2 log(q_g * q̄) − τ ω))``.
        """
        t, tau, dt = _check_grid(t)
        Q = _check_array(Q, len(t), 4, "Q")
        norms = np.linalg.norm(Q, axis=1)
        if np.max(np.abs(norms - 1.0)) > 1e-6:
            row = int(np.argmax(np.abs(norms - 1.0)))
            raise InputError(f"Q: expected unit quaternions, got norm {norms[row]} at row {row}")
        Q = make_continuous(qnormalize(Q))
        Qd = np.gradient(Q, dt, axis=0, edge_order=2)
        omega = 2.0 * qmul(Qd, qconj(Q))[:, 1:]
        omega_d = np.gradient(omega, dt, axis=0, edge_order=2)
        self.y0, self.goal = Q[0].copy(), Q[-1].copy()
        self.z0 = tau * omega[0]
        R = self._goal_error(self.goal, Q)
        self._set_scaling(R[0], np.ptp(R, axis=0))
        F = (tau**2 * omega_d - self.alpha * (self.beta * R - tau * omega)) / self.demo_scale
        Phi = self.canonical.features(self.canonical.phase(t, tau))
        self.weights = _solve_weights(Phi, F, self.regularization)
        return self

    @staticmethod
    def _goal_error(q_goal: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """Rotation vector ``2 log(q_g * q̄)`` from q to the goal, shape (..., 3)."""
        return 2.0 * qlog(qmul(q_goal, qconj(Q)))

    def rollout(self, t: np.ndarray, tau: float, q0: np.ndarray | None = None,
                q_goal: np.ndarray | None = None, scaling: str = "goal") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate on the grid ``t`` (s, from 0) for duration ``tau``.

        Parameters
        ----------
        t : ndarray, shape (n,)
        tau : float
        q0, q_goal : ndarray, shape (4,), optional
            Unit quaternions (w, x, y, z); default the demonstration's. The
            goal's sign is aligned with q0 (the attractor takes the short way).
        scaling : {"goal", "none"}
            Forcing-term scaling toward a new goal (see :meth:`DMP._scale`).

        Returns
        -------
        Q : ndarray, shape (n, 4)
            Unit quaternions, sign-continuous from q0.
        Omega, Omega_d : ndarray, shape (n, 3)
            Angular velocity ``η/τ`` (rad/s, base frame) and acceleration.
        """
        self._check_fitted()
        q = qnormalize(self.y0 if q0 is None else np.asarray(q0, float))
        qg = align_sign(qnormalize(self.goal if q_goal is None else np.asarray(q_goal, float)), q)
        G = self._scale(self._goal_error(qg, q), scaling)
        eta = self.z0 * G / self.demo_scale
        F = self._basis_forcing(t, tau) * G
        from vicdmp import _kernels  # numba only where a quaternion DMP is integrated

        # The loop in compiled code: the expressions of vicdmp.quaternion's single-quaternion
        # helpers (qlog_mul_conj1, qexp_mul1) in the same order; the exponential-map step's
        # renormalisation removes the ~1e-16 per-step drift of a product of unit quaternions.
        n = len(t)
        F = np.ascontiguousarray(F, dtype=float)
        Q, E, Ed = np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
        tau = float(tau)
        _kernels.quat_dmp_integrate(np.ascontiguousarray(qg, dtype=float), np.ascontiguousarray(q, dtype=float),
                                    np.ascontiguousarray(eta, dtype=float), F, np.diff(np.asarray(t, float)),
                                    float(self.alpha * self.beta), float(self.alpha), tau, _SMALL_ANGLE, Q, E, Ed)
        return Q, E / tau, Ed / tau


def spatial_map(d_demo: np.ndarray, d_new: np.ndarray) -> tuple[np.ndarray, float]:
    """Rotation R (3, 3) and uniform scale s with ``s R d_demo = d_new``; R the smallest such rotation.

    Spatial generalization of a DMP (Koutras and Doulgeri 2020; Ginesi et al.
    2021): the demonstrated start→goal vector is turned onto the new one about
    their common normal and stretched by ``|d_new| / |d_demo|``, so the whole
    path keeps its shape up to that rotation and scale. For opposite vectors the
    rotation is the half turn about an axis normal to ``d_demo``.

    Raises
    ------
    ValueError
        If either vector is (nearly) zero: the map is then undefined.
    """
    a, b = np.asarray(d_demo, float), np.asarray(d_new, float)
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-9 or nb < 1e-9:
        raise ValueError(
            f"spatial scaling: expected start and goal apart in the demonstration and the new rollout, "
            f"got |g - y0| = {na:.3g} (demo), {nb:.3g} (new)"
        )
    ua, ub = a / na, b / nb
    axis = np.cross(ua, ub)
    sin, cos = float(np.linalg.norm(axis)), float(np.dot(ua, ub))
    if sin < 1e-12:
        if cos > 0:
            return np.eye(3), nb / na
        # Half turn about any normal of ua.
        n = np.cross(ua, np.eye(3)[int(np.argmin(np.abs(ua)))])
        n /= np.linalg.norm(n)
        return 2.0 * np.outer(n, n) - np.eye(3), nb / na
    k = axis / sin
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R = np.eye(3) + sin * Kx + (1.0 - cos) * (Kx @ Kx)
    return R, nb / na


def range_map(K: np.ndarray, k0_new: np.ndarray, kg_new: np.ndarray) -> np.ndarray:
    """Map a stiffness profile affinely, per direction, onto the range its new start and goal span.

    The profile's range ``[min K, max K]`` is mapped by an increasing affine
    map onto ``[min(k0', kg'), max(k0', kg')]``: the shape is kept (a dip stays
    a dip, the extrema keep their order and times), the profile stays inside
    the new values, and a start or goal that is the profile's minimum or
    maximum lands exactly on its new value. A direction whose profile is
    constant becomes constant at ``min(k0', kg')``. The paper's scaling by
    ``(kg' − k0') / (kg − k0)`` instead mirrors the profile when the sign of
    goal − start changes and amplifies it when the difference shrinks.

    Parameters
    ----------
    K : ndarray, shape (n, d)
    k0_new, kg_new : ndarray, shape (d,)
    """
    K = np.asarray(K, float)
    lo_new = np.minimum(k0_new, kg_new)
    hi_new = np.maximum(k0_new, kg_new)
    lo, hi = K.min(axis=0), K.max(axis=0)
    span = hi - lo
    slope = np.divide(hi_new - lo_new, span, out=np.zeros_like(span), where=span > 0)
    return lo_new + (K - lo) * slope


def _spatial_orientation(Q: np.ndarray, q0_demo: np.ndarray, qg_demo: np.ndarray, q0: np.ndarray,
                         qg: np.ndarray) -> np.ndarray:
    """Orientation path mapped by :func:`spatial_map` in the goal-error tangent space.

    With ``u(t) = 2 log(q_g * q̄(t))`` the demonstrated path's rotation vector
    to its goal, the new path is ``q'(t) = exp(−u'(t)/2) * q_g'``,
    ``u' = s R u`` with ``s R u(0) = 2 log(q_g' * q̄_0')``: it starts at q0' and
    ends at q_g' exactly.
    """
    U = 2.0 * qlog(qmul(qg_demo, qconj(Q)))
    R, s = spatial_map(2.0 * qlog(qmul(qg_demo, qconj(q0_demo))), 2.0 * qlog(qmul(qg, qconj(q0))))
    return make_continuous(qnormalize(qmul(qexp(-0.5 * s * U @ R.T), np.broadcast_to(qg, U.shape[:-1] + (4,)))))


@dataclass
class Rollout:
    """A generated skill, sampled on a uniform grid.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time from the start, s.
    P, V, A : ndarray, shape (n, 3)
        Position (m), velocity (m/s), acceleration (m/s²), base frame.
    Q : ndarray, shape (n, 4)
        Orientation, unit quaternions (w, x, y, z).
    Omega : ndarray, shape (n, 3)
        Angular velocity, rad/s, base frame.
    K : ndarray, shape (n, 6)
        Stiffness (kx, ky, kz in N/m; krx, kry, krz in N·m/rad), after clamping.
    n_clamped : int
        Number of stiffness entries (samples × directions) clamped to the bounds.
    """

    t: np.ndarray
    P: np.ndarray
    V: np.ndarray
    A: np.ndarray
    Q: np.ndarray
    Omega: np.ndarray
    K: np.ndarray
    n_clamped: int


class ExtendedDMP:
    """Position, orientation and stiffness DMPs driven by one canonical system.

    Parameters
    ----------
    n_basis : int
        Basis functions per dimension (config dmp.n_basis).
    alpha : float
        Transformation gain α of every primitive; β = α/4 (dmp.alpha).
    alpha_x : float
        Canonical decay (dmp.alpha_x).
    width_factor : float
        Basis width relative to the spacing of centres (dmp.width_factor).
    regularization : float
        Relative ridge term (dmp.regularization).
    amplitude_eps : float
        Goal-scaling threshold, fraction of the demonstration's range (dmp.amplitude_eps).

    Attributes
    ----------
    position : DMP
        On p, 3 dimensions.
    orientation : QuaternionDMP
    stiffness : DMP
        On k, 6 dimensions.
    T, dt : float
        Duration and step of the fitted demonstration, s (after :meth:`fit`).
    provenance : dict
        What :meth:`load` read (empty for a fresh object).
    """

    def __init__(self, n_basis: int = 100, alpha: float = 48.0, alpha_x: float = 4.0,
                 width_factor: float = 1.5, regularization: float = 1e-8,
                 amplitude_eps: float = 0.1) -> None:
        self.canonical = CanonicalSystem(alpha_x, n_basis, width_factor)
        kw = dict(canonical=self.canonical, alpha=alpha, beta=None,
                  regularization=regularization, amplitude_eps=amplitude_eps)
        self.position = DMP(3, **kw)
        self.orientation = QuaternionDMP(**kw)
        self.stiffness = DMP(6, **kw)
        self.params = dict(n_basis=int(n_basis), alpha=float(alpha), alpha_x=float(alpha_x),
                           width_factor=float(width_factor), regularization=float(regularization),
                           amplitude_eps=float(amplitude_eps))
        self.T: float | None = None
        self.dt: float | None = None
        self.provenance: dict[str, Any] = {}

    @classmethod
    def from_config(cls, params: Mapping[str, Any]) -> "ExtendedDMP":
        """Build from the ``dmp`` config section (unknown keys are ignored)."""
        keys = ("n_basis", "alpha", "alpha_x", "width_factor", "regularization", "amplitude_eps")
        return cls(**{k: params[k] for k in keys if k in params})

    def fit(self, t: np.ndarray, P: np.ndarray, Q: np.ndarray, K: np.ndarray) -> "ExtendedDMP":
        """Fit the three primitives to one demonstration (e.g. the GMR reference).

        Parameters
        ----------
        t : ndarray, shape (n,)
            Uniform grid, s.
        P : ndarray, shape (n, 3)
            Positions, m.
        Q : ndarray, shape (n, 4)
            Unit quaternions (w, x, y, z).
        K : ndarray, shape (n, 6)
            Stiffness, N/m and N·m/rad.

        Returns
        -------
        self
        """
        t_rel, tau, dt = _check_grid(t)
        n = len(t_rel)
        self.position.fit(t_rel, _check_array(P, n, 3, "P"))
        self.orientation.fit(t_rel, Q)
        K = _check_array(K, n, 6, "K")
        if np.any(K <= 0):
            log.warning("demonstrated stiffness has %d non-positive entries", int(np.sum(K <= 0)))
        self.stiffness.fit(t_rel, K)
        self.T, self.dt = tau, dt
        return self

    def rollout(self, dt: float | None = None, tau: float | None = None,
                p0: np.ndarray | None = None, p_goal: np.ndarray | None = None,
                q0: np.ndarray | None = None, q_goal: np.ndarray | None = None,
                k0: np.ndarray | None = None, k_goal: np.ndarray | None = None,
                k_bounds: tuple[Any, Any] | None = None, goal_scaling: str = "goal",
                stiffness_scaling: str | None = None) -> Rollout:
        """Generate the skill; the defaults reproduce the demonstration.

        Parameters
        ----------
        dt : float, optional
            Step, s (default: the fitted step). The grid is ``linspace(0, τ, n)``
            with n = round(τ/dt) + 1, so it ends exactly at τ.
        tau : float, optional
            Duration, s (default: the demonstration's T); stretches time.
        p0, p_goal : ndarray, shape (3,), optional
        q0, q_goal : ndarray, shape (4,), optional
            Unit quaternions (w, x, y, z).
        k0, k_goal : ndarray, shape (6,), optional
        k_bounds : (lower, upper), optional
            Scalars or shape (6,) each; the generated stiffness is clamped into
            them and the clamped entries are counted (a warning is logged).
            Default: lower bound 0 (stiffness stays non-negative), no upper.
        goal_scaling : {"goal", "none"}
            How the forcing terms follow new goals: ``goal`` scales them by
            ``g − y0`` per dimension (METHOD.md §5, the paper's DMP), ``none``
            keeps the demonstration's scale (the learned shape is kept; no
            stretching, mirroring or amplification when a goal moves across or
            near the start), ``spatial`` runs the demonstration's own rollout and
            maps it by the rotation and uniform scale that turn its start→goal
            vector onto the new one (:func:`spatial_map`; for the orientation in
            the tangent space of its goal error), so start and goal are met
            exactly and the path keeps its shape up to rotation and scale.
        stiffness_scaling : {"goal", "none", "range"}, optional
            How the stiffness follows ``k0``/``k_goal``: ``goal`` and ``none``
            as above, ``range`` maps the learned profile affinely onto the range
            of the new values (:func:`range_map`; without new values the
            learned profile). Default: ``none`` with
            ``goal_scaling="none"``, else ``goal``.

        Returns
        -------
        Rollout
        """
        if goal_scaling not in GOAL_SCALINGS:
            raise ValueError(f"goal_scaling: expected one of {GOAL_SCALINGS}, got {goal_scaling!r}")
        if stiffness_scaling is None:
            stiffness_scaling = "none" if goal_scaling == "none" else "goal"
        if stiffness_scaling not in STIFFNESS_SCALINGS:
            raise ValueError(f"stiffness_scaling: expected one of {STIFFNESS_SCALINGS}, got {stiffness_scaling!r}")
        if self.T is None:
            raise RuntimeError("ExtendedDMP: call fit() or load() before rollout()")
        dt = self.dt if dt is None else float(dt)
        tau = self.T if tau is None else float(tau)
        t = _rollout_grid(tau, dt)
        p0 = None if p0 is None else _check_vector(p0, 3, "p0")
        p_goal = None if p_goal is None else _check_vector(p_goal, 3, "p_goal")
        q0 = None if q0 is None else _check_quat(q0, "q0")
        q_goal = None if q_goal is None else _check_quat(q_goal, "q_goal")
        k0 = None if k0 is None else _check_vector(k0, 6, "k0")
        k_goal = None if k_goal is None else _check_vector(k_goal, 6, "k_goal")
        lo, hi = _check_bounds(k_bounds)
        if goal_scaling == "spatial":
            P, V, A = self.position.rollout(t, tau)
            p0_new = self.position.y0 if p0 is None else p0
            R, s = spatial_map(self.position.goal - self.position.y0,
                               (self.position.goal if p_goal is None else p_goal) - p0_new)
            P, V, A = p0_new + s * (P - self.position.y0) @ R.T, s * V @ R.T, s * A @ R.T
            Q, _, _ = self.orientation.rollout(t, tau)
            qd0, qdg = qnormalize(self.orientation.y0), qnormalize(self.orientation.goal)
            q0_new = qd0 if q0 is None else qnormalize(q0)
            qg_new = align_sign(qnormalize(qdg if q_goal is None else q_goal), q0_new)
            if q0 is not None or q_goal is not None:
                Q = _spatial_orientation(Q, qd0, align_sign(qdg, qd0), q0_new, qg_new)
            # ω = 2 q̇ q̄ (base frame) of the mapped path.
            Omega = 2.0 * qmul(np.gradient(Q, t, axis=0, edge_order=2), qconj(Q))[:, 1:]
        else:
            P, V, A = self.position.rollout(t, tau, p0, p_goal, goal_scaling)
            Q, Omega, _ = self.orientation.rollout(t, tau, q0, q_goal, goal_scaling)
        if stiffness_scaling == "range" and (k0 is not None or k_goal is not None):
            K_raw, _, _ = self.stiffness.rollout(t, tau)
            K_raw = range_map(K_raw, self.stiffness.y0 if k0 is None else k0,
                              self.stiffness.goal if k_goal is None else k_goal)
        else:
            K_raw, _, _ = self.stiffness.rollout(t, tau, k0, k_goal, stiffness_scaling)
        K = np.clip(K_raw, lo, hi)
        n_clamped = int(np.count_nonzero(K != K_raw))
        if n_clamped:
            log.warning("stiffness clamped to its bounds at %d of %d entries (raw range %.3g .. %.3g)",
                        n_clamped, K.size, K_raw.min(), K_raw.max())
        return Rollout(t=t, P=P, V=V, A=A, Q=Q, Omega=Omega, K=K, n_clamped=n_clamped)

    def save(self, path: str | os.PathLike, provenance: Mapping[str, Any] | None = None) -> None:
        """Write the fitted skill to ONE .npz, atomically.

        Contents: ``format_version``, ``vicdmp_version``, the parameters
        (``n_basis``, ``alpha``, ``alpha_x``, ``width_factor``, ``regularization``,
        ``amplitude_eps``), ``T``, ``dt``, per primitive (prefixes ``p_``,
        ``q_``, ``k_``) ``weights`` (n_dims, S), ``y0`` and ``goal`` (start and
        goal), ``z0`` (start velocity in phase units), ``fixed``,
        ``fixed_scale``, ``demo_scale`` (goal-scaling rule), and
        ``provenance``: a JSON string of ``provenance``.
        """
        if self.T is None:
            raise RuntimeError("ExtendedDMP: nothing to save, call fit() first")
        arrays: dict[str, Any] = {
            "format_version": np.array(FORMAT_VERSION),
            "vicdmp_version": np.array(vicdmp.__version__),
            "T": np.array(self.T),
            "dt": np.array(self.dt),
            "provenance": np.array(json.dumps(dict(provenance or {}), sort_keys=True, default=_json_default)),
        }
        arrays.update({k: np.array(v) for k, v in self.params.items()})
        arrays.update(self.position.state("p_"))
        arrays.update(self.orientation.state("q_"))
        arrays.update(self.stiffness.state("k_"))
        save_npz(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ExtendedDMP":
        """Restore a skill written by :meth:`save`; its rollouts are bit-identical."""
        z = load_npz(path)
        version = int(z["format_version"]) if "format_version" in z and z["format_version"].shape == () else -1
        if version != FORMAT_VERSION:
            raise InputError(f"{path}: expected skill format_version {FORMAT_VERSION}, got {version}")
        keys = ["T", "dt", "provenance", "n_basis", "alpha", "alpha_x", "width_factor", "regularization",
                "amplitude_eps", *(p + k for p in ("p_", "q_", "k_") for k in _Fitted._STATE)]
        missing = [k for k in keys if k not in z]
        if missing:
            raise InputError(f"{path}: not a complete skill file, missing arrays {missing}")
        try:
            provenance = json.loads(str(z["provenance"]))
        except ValueError as exc:
            raise InputError(f"{path}: array 'provenance' is not valid JSON ({exc})") from exc
        obj = cls(n_basis=int(z["n_basis"]), alpha=float(z["alpha"]), alpha_x=float(z["alpha_x"]),
                  width_factor=float(z["width_factor"]), regularization=float(z["regularization"]),
                  amplitude_eps=float(z["amplitude_eps"]))
        obj.position.load_state(z, "p_")
        obj.orientation.load_state(z, "q_")
        obj.stiffness.load_state(z, "k_")
        obj.T, obj.dt = float(z["T"]), float(z["dt"])
        obj.provenance = provenance
        return obj


def _integrate_linear(F: list, dts: list, y: float, z: float, g: float, ab: float, a: float,
                      tau: float) -> tuple[list, list, list]:
    """Semi-implicit Euler of one DMP dimension in plain floats (hot loop of :meth:`DMP.rollout`).

    ``ż = (αβ(g − y) − α z + F_k)/τ``, then ``z ← z + Δt ż``, ``y ← y + Δt z/τ``;
    returns the lists y_k, z_k, ż_k (k = 0..n−1, n = len(F) = len(dts) + 1).
    """
    Y, Z, Zd = [y], [z], []
    add_y, add_z, add_zd = Y.append, Z.append, Zd.append
    for h, f in zip(dts, F):
        zd = (ab * (g - y) - a * z + f) / tau
        add_zd(zd)
        z = z + h * zd
        y = y + h * z / tau
        add_y(y)
        add_z(z)
    add_zd((ab * (g - y) - a * z + F[-1]) / tau)
    return Y, Z, Zd


def _integrate_linear_uniform(F: np.ndarray, h: float, y0: np.ndarray, z0: np.ndarray, g: np.ndarray,
                              ab: float, a: float, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The recurrence of :func:`_integrate_linear` on a uniform grid, vectorised by blocks.

    With ``x = y − g`` the step is linear and time-invariant,
    ``s_{k+1} = A s_k + B F_k`` for ``s = (x, z)``, so the rollout is the sum of a
    zero-input and a zero-state response (superposition). The grid is cut into
    ``L ≈ √n`` blocks of ``L`` steps: the zero-state response of every block is
    iterated for all blocks at once (``L`` numpy steps on (blocks, n_dims) arrays),
    the columns of ``A^j`` come from the same recurrence started at unit states,
    and the block start states are chained in ``n/L`` steps. Same recurrence, only
    the order of the additions differs: equal to the step-by-step loop to ~1e-14
    relative (tests/test_dmp.py checks 1e-12), ~10x faster for n = 11 001.

    Parameters
    ----------
    F : ndarray, shape (n, n_dims)
        Scaled forcing term ``G f(x_k)``.
    h : float
        Time step, s.
    y0, z0, g : ndarray, shape (n_dims,)
        Start position and (phase-unit) velocity, goal.
    ab, a, tau : float
        αβ, α and τ.

    Returns
    -------
    Y, Z, Zd : ndarray, shape (n, n_dims)
        y_k, z_k and ż_k.
    """
    n, d = F.shape
    L = max(1, math.isqrt(n))
    nb = -(-n // L)
    Fb = np.zeros((nb * L, d))
    Fb[:n] = F
    Fb = Fb.reshape(nb, L, d)
    # Zero-state response inside every block, all blocks at once.
    PX = np.empty((L, nb, d))
    PZ = np.empty((L, nb, d))
    px = np.zeros((nb, d))
    pz = np.zeros((nb, d))
    for j in range(L):
        PX[j] = px
        PZ[j] = pz
        pz = pz + h * ((-ab * px - a * pz + Fb[:, j]) / tau)
        px = px + h * pz / tau
    # Zero-input response: H[j] = A^j, its columns from the unit states (x, z) = (1, 0), (0, 1).
    H = np.empty((L + 1, 2, 2))
    for col, (x, z) in enumerate(((1.0, 0.0), (0.0, 1.0))):
        for j in range(L + 1):
            H[j, 0, col] = x
            H[j, 1, col] = z
            z = z + h * ((-ab * x - a * z) / tau)
            x = x + h * z / tau
    # Block start states, chained: s_{(b+1)L} = A^L s_{bL} + (zero-state response at L).
    Sx = np.empty((nb, d))
    Sz = np.empty((nb, d))
    x = np.asarray(y0, dtype=float) - g
    z = np.asarray(z0, dtype=float)
    (a00, a01), (a10, a11) = H[L].tolist()
    for b in range(nb):
        Sx[b] = x
        Sz[b] = z
        x, z = a00 * x + a01 * z + px[b], a10 * x + a11 * z + pz[b]
    Hj = H[:L, :, :, None, None]
    X = (Hj[:, 0, 0] * Sx + Hj[:, 0, 1] * Sz + PX).transpose(1, 0, 2).reshape(nb * L, d)[:n]
    Z = (Hj[:, 1, 0] * Sx + Hj[:, 1, 1] * Sz + PZ).transpose(1, 0, 2).reshape(nb * L, d)[:n]
    Y = X + g
    return Y, Z, (ab * (g - Y) - a * Z + F) / tau


def _check_vector(v: Any, d: int, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (d,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected {d} finite values, got {v.tolist()}")
    return v


def _check_quat(q: Any, name: str) -> np.ndarray:
    q = _check_vector(q, 4, name)
    if abs(np.linalg.norm(q) - 1.0) > 1e-6:
        raise ValueError(f"{name}: expected a unit quaternion (w, x, y, z), got norm {np.linalg.norm(q)}")
    return q


def _check_bounds(k_bounds: Any) -> tuple[np.ndarray, np.ndarray]:
    if k_bounds is None:
        return np.zeros(6), np.full(6, np.inf)
    try:
        lo, hi = k_bounds
    except (TypeError, ValueError):
        raise ValueError(f"k_bounds: expected (lower, upper), got {k_bounds!r}") from None
    lo = np.broadcast_to(np.asarray(lo, dtype=float), (6,))
    hi = np.broadcast_to(np.asarray(hi, dtype=float), (6,))
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo >= hi):
        raise ValueError(f"k_bounds: expected lower < upper in every direction, got {lo.tolist()}, {hi.tolist()}")
    return lo, hi


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"provenance: not JSON serialisable: {type(o).__name__}")
