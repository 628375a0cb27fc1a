"""vicdmp._kernels' helpers that only other kernels call (compiled without a Python wrapper)."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numpy.linalg import LinAlgError

from vicdmp import _kernels as K


@numba.njit(cache=False)
def _lu_solve_of(A, Bt, X):  # pragma: no cover - compiled
    K._lu_solve(A, Bt, X)


def test_inner_kernel_called_from_python_raises_a_clear_error():
    with pytest.raises(TypeError, match="_seg_dist is compiled for the other kernels only"):
        K._seg_dist(np.zeros(12), 0, 6)


def test_lu_solve_on_its_stack_buffer_solves_and_rejects_singular_and_other_shapes():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6)) + 6 * np.eye(6)
    Bt = rng.normal(size=(7, 6))
    X = np.zeros((6, 7))
    _lu_solve_of(A, Bt, X)
    np.testing.assert_allclose(X, np.linalg.solve(A, Bt.T), rtol=0, atol=1e-12)
    A[3] = 0.0  # a zero pivot
    with pytest.raises(LinAlgError, match="singular"):
        _lu_solve_of(A, Bt, X)
    with pytest.raises(ValueError, match=r"A must be \(6, 6\) and Bt \(7, 6\)"):
        _lu_solve_of(np.eye(5), Bt[:, :5], np.zeros((5, 7)))
