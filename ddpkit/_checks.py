"""Input validation shared by every layer: clear errors that name the argument."""

from __future__ import annotations

from operator import attrgetter

import numpy as np


def as_vector(value, size: int, name: str, allow_inf: bool = False) -> np.ndarray:
    """Return ``value`` as a new float vector of ``size`` entries, or raise ValueError."""
    if np.iscomplexobj(value):
        raise ValueError(f"{name}: expected real numbers, got complex values")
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
    if isinstance(values, np.ndarray) and values.ndim == 2 and values.dtype.kind in "biuf":
        arr = values.astype(float)  # a real matrix (what the solvers pass): one copy
    else:
        if np.iscomplexobj(values) or any(np.iscomplexobj(v) for v in values):
            raise ValueError(f"{name}: expected real numbers, got complex values")
        try:
            arr = np.array([np.asarray(v, dtype=float).reshape(-1) for v in values],
                           dtype=float)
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


def as_number(value, name: str, minimum: float = 0.0, strict: bool = True,
              what: str | None = None) -> float:
    """``value`` as a finite float > minimum (>= when not ``strict``), or raise ValueError
    ("{name}: expected {what}, got ..."; ``what`` defaults to "a positive finite number" or
    "a non-negative finite number" for a minimum of 0)."""
    if what is None:
        what = (("a positive" if strict else "a non-negative") + " finite number"
                if minimum == 0 else f"a finite number {'>' if strict else '>='} {minimum}")
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not (ok and np.isfinite(value) and (value > minimum if strict else value >= minimum)):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return float(value)


def as_dt(value) -> float:
    """A time step: a positive finite float (a string or other number-like is converted)."""
    try:
        dt = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"dt: expected a positive time step, got {value!r}") from None
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a positive time step, got {value!r}")
    return dt


def as_count(value, name: str, minimum: int = 0) -> int:
    """``value`` as an int >= minimum, or raise ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        what = {0: "a non-negative integer", 1: "a positive integer"}.get(
            minimum, f"an integer >= {minimum}")
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return int(value)


def as_instance(value, kind: type, name: str, what: str | None = None):
    """``value`` if it is a ``kind``, or raise ValueError naming ``name``."""
    if not isinstance(value, kind):
        raise ValueError(f"{name}: expected {what or 'a ' + kind.__name__}, "
                         f"got {type(value).__name__}")
    return value


def as_matrix(value, shape: tuple, name: str) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (a copy), or raise ValueError."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a matrix of shape {shape}, got {value!r}") from None
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    return arr


def as_weights(weights, size: int | None = None) -> np.ndarray:
    """Non-negative finite weights as a new vector (of ``size`` if given), or raise."""
    w = as_vector(weights, np.size(weights) if size is None else size, "weights")
    if w.size == 0:
        raise ValueError("weights: expected at least one weight")
    if (w < 0).any():
        raise ValueError(f"weights: expected non-negative weights, negative at index "
                         f"{np.flatnonzero(w < 0).tolist()}")
    return w


def as_rotation(value, name: str) -> np.ndarray:
    """``value`` as a 3x3 rotation matrix (a copy), or raise ValueError."""
    try:
        R = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a 3x3 rotation matrix, got {value!r}") from None
    if R.shape != (3, 3):
        raise ValueError(f"{name}: expected a 3x3 rotation matrix, got shape {R.shape}")
    if not (np.isfinite(R).all() and np.allclose(R.T @ R, np.eye(3), atol=1e-6)
            and np.linalg.det(R) > 0):
        raise ValueError(f"{name}: not a rotation matrix (R^T R != I or det R != 1)")
    return R


def as_frame(model, frame, name: str = "frame") -> int:
    """The id of ``frame`` (a name or an id) in the pinocchio ``model``, or raise."""
    if isinstance(frame, str):
        if not model.existFrame(frame):
            raise ValueError(f"{name}: no frame named {frame!r} in model {model.name!r}")
        return model.getFrameId(frame)
    if isinstance(frame, (int, np.integer)) and not isinstance(frame, bool):
        if not 0 <= frame < model.nframes:
            raise ValueError(f"{name}: id {frame} is not in [0, {model.nframes}) "
                             f"for model {model.name!r}")
        return int(frame)
    raise ValueError(f"{name}: expected a frame name or id, got {frame!r}")


def as_choice(value, choices, name: str):
    """``value`` if it is one of ``choices``, or raise ValueError listing them."""
    if value not in choices:
        raise ValueError(f"{name}: expected one of {list(choices)}, got {value!r}")
    return value


def unwritten(model, node: str, batch: str) -> NotImplementedError:
    """The error of a model whose class writes neither form of the pair (node, batch)."""
    return NotImplementedError(f"{type(model).__name__} writes neither {node} nor {batch}")


def checked_property(name: str, check, doc: str) -> property:
    """A property kept as ``_name``, set to ``check(self, value)`` (which validates)."""
    attr = "_" + name
    return property(attrgetter(attr), lambda self, value: setattr(self, attr, check(self, value)),
                    doc=doc)
