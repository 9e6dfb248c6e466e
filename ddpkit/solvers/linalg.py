"""Small dense linear algebra shared by the sweeps."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve (L L') X = B for a lower-triangular Cholesky factor L."""
    Y = solve_triangular(L, B, lower=True, check_finite=False)
    return solve_triangular(L.T, Y, lower=False, check_finite=False)
