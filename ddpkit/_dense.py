"""Small dense linear algebra, compiled (numba): the Cholesky factor and solves that the
backward sweep, the box QP and the multibody dynamics (``M a = tau - b``) share.

Loops rather than LAPACK: the matrices are small (nu, nv of a robot), the callers are
compiled kernels, and LAPACK's per-call overhead would dominate.
"""

from __future__ import annotations

import numpy as np

from ddpkit._jit import njit


@njit(cache=True, error_model="numpy", nogil=True)
def cholesky(A, n, L):
    """Lower Cholesky factor of the leading n x n block of A (read from its lower
    triangle, as LAPACK potrf 'L') into L[:n, :n]; False if A is not positive definite
    (a pivot <= 0 or NaN, LAPACK's test)."""
    for j in range(n):
        s = A[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True, error_model="numpy", nogil=True)
def cho_solve_inplace(L, n, B, m):
    """Overwrite B[:n, :m] with (L L')^-1 B[:n, :m] (forward then back substitution,
    all columns at once)."""
    for i in range(n):
        for p in range(i):
            a = L[i, p]
            for c in range(m):
                B[i, c] -= a * B[p, c]
        d = L[i, i]
        for c in range(m):
            B[i, c] = B[i, c] / d
    for i in range(n - 1, -1, -1):
        for p in range(i + 1, n):
            a = L[p, i]
            for c in range(m):
                B[i, c] -= a * B[p, c]
        d = L[i, i]
        for c in range(m):
            B[i, c] = B[i, c] / d


@njit(cache=True, error_model="numpy", nogil=True)
def inverse_from_factor(L, out):
    """out = (L L')^-1 from the lower Cholesky factor L (n = out's size)."""
    n = out.shape[0]
    for r in range(n):
        for c in range(n):
            out[r, c] = 1.0 if r == c else 0.0
    cho_solve_inplace(L, n, out, n)
