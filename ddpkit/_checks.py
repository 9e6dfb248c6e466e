"""Input validation shared by every layer: clear errors that name the argument."""

from __future__ import annotations

import numpy as np


def as_vector(value, size: int, name: str, allow_inf: bool = False) -> np.ndarray:
    """Return ``value`` as a new float vector of ``size`` entries, or raise ValueError."""
    try:
        arr = np.array(value, dtype=float).reshape(-1) if np.ndim(value) <= 1 else None
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a vector of {size} numbers, got {value!r}") from None
    if arr is None or arr.size != size:
        shape = np.shape(value)
        raise ValueError(f"{name}: expected a vector of size {size}, got shape {shape}")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if bad.any():
        what = "NaN" if allow_inf else "NaN or infinite values"
        raise ValueError(f"{name}: contains {what} at index {np.flatnonzero(bad).tolist()}")
    return arr


def as_trajectory(values, count: int, size: int, name: str) -> np.ndarray:
    """Return a (count, size) float array built from a sequence of vectors, or raise."""
    try:
        arr = np.array([np.asarray(v, dtype=float).reshape(-1) for v in values], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {count} vectors of size {size}") from None
    if arr.shape != (count, size):
        raise ValueError(f"{name}: expected {count} vectors of size {size}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    return arr


def as_bounds(lb, ub, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Control bounds as two vectors (infinite where absent); raise unless lb <= ub."""
    lb = np.full(size, -np.inf) if lb is None else as_vector(lb, size, "u_lb", allow_inf=True)
    ub = np.full(size, np.inf) if ub is None else as_vector(ub, size, "u_ub", allow_inf=True)
    if (lb > ub).any():
        i = np.flatnonzero(lb > ub).tolist()
        raise ValueError(f"u_lb, u_ub: expected u_lb <= u_ub, violated at index {i}")
    return lb, ub
