"""Activations a(r): the scalar a cost term makes of its residual, with Ar and Arr.

Every activation here has a diagonal Hessian; its off-diagonal entries stay zero.
Constant parts (Arr of the quadratic activations) are written once by ``create_data``, and
``calc_diff`` writes Ar and Arr in place (a CostSum binds them to views into its stacks).
"""

from __future__ import annotations

import numpy as np

from ddpkit._checks import as_vector
from ddpkit.costs.residual import check_count


class ActivationData:
    """Value ``a``, gradient ``Ar`` (nr,) and Hessian ``Arr`` (nr, nr) of an activation."""

    def __init__(self, activation: Activation) -> None:
        self.a = 0.0
        self.Ar = np.zeros(activation.nr)
        self.Arr = np.zeros((activation.nr, activation.nr))


class Activation:
    """Base class of activations a: R^nr -> R, with Ar = ∂a/∂r and Arr = ∂²a/∂r²."""

    def __init__(self, nr: int) -> None:
        self.nr = check_count(nr, "nr", 1)

    def create_data(self) -> ActivationData:
        """A fresh data object for one node."""
        return ActivationData(self)

    def calc(self, adata: ActivationData, r: np.ndarray) -> None:
        """Fill ``adata.a``."""
        raise NotImplementedError

    def calc_diff(self, adata: ActivationData, r: np.ndarray) -> None:
        """Fill ``adata.Ar`` and ``adata.Arr`` (after :meth:`calc` at the same r)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(nr={self.nr})"


def as_weights(weights, size: int | None = None) -> np.ndarray:
    """Non-negative finite weights as a new vector (of ``size`` if given), or raise."""
    n = np.size(weights) if size is None else size
    w = as_vector(weights, n, "weights")
    if w.size == 0:
        raise ValueError("weights: expected at least one weight")
    if (w < 0).any():
        raise ValueError(f"weights: expected non-negative weights, negative at index "
                         f"{np.flatnonzero(w < 0).tolist()}")
    return w


class ActivationQuad(Activation):
    """a(r) = ½ ‖r‖²."""

    def create_data(self) -> ActivationData:
        adata = ActivationData(self)
        adata.Arr[:] = np.eye(self.nr)
        return adata

    def calc(self, adata: ActivationData, r: np.ndarray) -> None:
        adata.a = 0.5 * float(r @ r)

    def calc_diff(self, adata: ActivationData, r: np.ndarray) -> None:
        adata.Ar[:] = r


class ActivationWeightedQuad(Activation):
    """a(r) = ½ rᵀ diag(w) r, with weights w >= 0."""

    def __init__(self, weights) -> None:
        w = as_weights(weights)
        super().__init__(w.size)
        self.weights = w

    def create_data(self) -> ActivationData:
        adata = ActivationData(self)
        adata.Arr[:] = np.diag(self.weights)
        return adata

    def calc(self, adata: ActivationData, r: np.ndarray) -> None:
        adata.a = 0.5 * float(r @ (self.weights * r))

    def calc_diff(self, adata: ActivationData, r: np.ndarray) -> None:
        np.multiply(self.weights, r, out=adata.Ar)


class ActivationQuadBarrier(Activation):
    """a(r) = ½ ‖max(0, r - ub)‖² + ½ ‖min(0, r - lb)‖² (zero inside [lb, ub]).

    Crocoddyl's ActivationModelQuadraticBarrier with ActivationBounds(lb, ub): bounds may be
    infinite (no bound on that side), and Arr counts a residual on a bound as active.
    """

    def __init__(self, lb, ub) -> None:
        n = np.size(lb)
        if n == 0:
            raise ValueError("lb: expected at least one bound")
        lb = as_vector(lb, n, "lb", allow_inf=True)
        ub = as_vector(ub, n, "ub", allow_inf=True)
        if (lb > ub).any():
            raise ValueError(f"lb, ub: expected lb <= ub, violated at index "
                             f"{np.flatnonzero(lb > ub).tolist()}")
        if (lb == np.inf).any() or (ub == -np.inf).any():
            raise ValueError("lb, ub: a lower bound of +inf or an upper bound of -inf "
                             "leaves no feasible residual")
        super().__init__(n)
        self.lb, self.ub = lb, ub
        self.weights = np.ones(n)

    def calc(self, adata: ActivationData, r: np.ndarray) -> None:
        # r - clip(r, lb, ub) is max(0, r - ub) + min(0, r - lb) when lb <= ub.
        excess = r - np.clip(r, self.lb, self.ub)
        adata.a = 0.5 * float(excess @ (self.weights * excess))

    def calc_diff(self, adata: ActivationData, r: np.ndarray) -> None:
        excess = r - np.clip(r, self.lb, self.ub)
        np.multiply(self.weights, excess, out=adata.Ar)
        active = (r <= self.lb) | (r >= self.ub)
        np.fill_diagonal(adata.Arr, self.weights * active)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(lb={self.lb.tolist()}, ub={self.ub.tolist()})"


class ActivationWeightedQuadBarrier(ActivationQuadBarrier):
    """a(r) = ½ Σ w_i (max(0, r_i - ub_i)² + min(0, r_i - lb_i)²), with weights w >= 0."""

    def __init__(self, lb, ub, weights) -> None:
        super().__init__(lb, ub)
        self.weights = as_weights(weights, self.nr)
