"""Activations a(r): the scalar a cost term makes of its residual, with Ar and Arr.

Every activation here has a diagonal Hessian; its off-diagonal entries stay zero.
Constant parts (Arr of the quadratic activations) are written once by ``create_data``, and
``calc_diff`` writes Ar and Arr in place (a CostSum binds them to views into its stacks).
"""

from __future__ import annotations

import numpy as np

from ddpkit._slots import ScalarSlot
from ddpkit._checks import as_vector
from ddpkit.costs.residual import check_count


class ActivationData:
    """Value ``a``, gradient ``Ar`` (nr,) and Hessian ``Arr`` (nr, nr) of an activation.

    ``a`` is stored in a one-element array (``_a``) that a CostSum may rebind to a view
    into its stacks, so that a batched evaluation fills every node's ``a`` at once.
    """

    def __init__(self, activation: Activation) -> None:
        self._a = np.zeros(1)
        self.Ar = np.zeros(activation.nr)
        self.Arr = np.zeros((activation.nr, activation.nr))

    a = ScalarSlot()


class Activation:
    """Base class of activations a: R^nr -> R, with Ar = ∂a/∂r and Arr = ∂²a/∂r².

    :meth:`calc_batch` and :meth:`calc_diff_batch` evaluate a run of nodes on stacked
    residuals; their defaults call the per-node methods on each node's data.
    """

    #: True when Arr is diagonal at every r (a CostSum's batched Gauss-Newton products
    #: then use its diagonal only). A subclass claims it explicitly.
    diagonal_hessian = False

    def __init__(self, nr: int) -> None:
        self.nr = check_count(nr, "nr", 1)

    def calc_batch(self, adatas: list, r: np.ndarray, a: np.ndarray) -> None:
        """:meth:`calc` on n nodes: ``r`` (n, nr) their residuals, ``a`` (n,) receives the
        values. ``adatas`` are the nodes' data objects (whose ``a`` may be views of ``a``)."""
        for i, adata in enumerate(adatas):
            self.calc(adata, r[i])
            a[i] = adata.a

    def calc_diff_batch(self, adatas: list, r: np.ndarray, Ar: np.ndarray,
                        Arr: np.ndarray) -> None:
        """:meth:`calc_diff` on n nodes into ``Ar`` (n, nr) and ``Arr`` (n, nr, nr), of
        which the nodes' ``Ar`` and ``Arr`` are views (a CostSum binds them so)."""
        for i, adata in enumerate(adatas):
            self.calc_diff(adata, r[i])
            Ar[i] = adata.Ar  # a no-op copy when adata's arrays are views of the stacks
            Arr[i] = adata.Arr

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

    diagonal_hessian = True

    def create_data(self) -> ActivationData:
        adata = ActivationData(self)
        adata.Arr[:] = np.eye(self.nr)
        return adata

    def calc(self, adata: ActivationData, r: np.ndarray) -> None:
        adata.a = 0.5 * float(r @ r)

    def calc_diff(self, adata: ActivationData, r: np.ndarray) -> None:
        adata.Ar[:] = r

    def calc_batch(self, adatas: list, r: np.ndarray, a: np.ndarray) -> None:
        if type(self).calc is not ActivationQuad.calc:
            return super().calc_batch(adatas, r, a)
        np.einsum("ij,ij->i", r, r, out=a)
        a *= 0.5

    def calc_diff_batch(self, adatas: list, r: np.ndarray, Ar: np.ndarray,
                        Arr: np.ndarray) -> None:
        if type(self).calc_diff is not ActivationQuad.calc_diff:
            return super().calc_diff_batch(adatas, r, Ar, Arr)
        Ar[:] = r


class ActivationWeightedQuad(Activation):
    """a(r) = ½ rᵀ diag(w) r, with weights w >= 0."""

    diagonal_hessian = True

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

    def calc_batch(self, adatas: list, r: np.ndarray, a: np.ndarray) -> None:
        if type(self).calc is not ActivationWeightedQuad.calc:
            return super().calc_batch(adatas, r, a)
        np.einsum("ij,ij->i", r, self.weights * r, out=a)
        a *= 0.5

    def calc_diff_batch(self, adatas: list, r: np.ndarray, Ar: np.ndarray,
                        Arr: np.ndarray) -> None:
        if type(self).calc_diff is not ActivationWeightedQuad.calc_diff:
            return super().calc_diff_batch(adatas, r, Ar, Arr)
        np.multiply(self.weights, r, out=Ar)


class ActivationQuadBarrier(Activation):
    """a(r) = ½ ‖max(0, r - ub)‖² + ½ ‖min(0, r - lb)‖² (zero inside [lb, ub]).

    Crocoddyl's ActivationModelQuadraticBarrier with ActivationBounds(lb, ub): bounds may be
    infinite (no bound on that side), and Arr counts a residual on a bound as active.
    """

    diagonal_hessian = True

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

    def calc_batch(self, adatas: list, r: np.ndarray, a: np.ndarray) -> None:
        if type(self).calc is not ActivationQuadBarrier.calc:
            return super().calc_batch(adatas, r, a)
        excess = r - np.clip(r, self.lb, self.ub)
        np.einsum("ij,ij->i", excess, self.weights * excess, out=a)
        a *= 0.5

    def calc_diff_batch(self, adatas: list, r: np.ndarray, Ar: np.ndarray,
                        Arr: np.ndarray) -> None:
        if type(self).calc_diff is not ActivationQuadBarrier.calc_diff:
            return super().calc_diff_batch(adatas, r, Ar, Arr)
        excess = r - np.clip(r, self.lb, self.ub)
        np.multiply(self.weights, excess, out=Ar)
        active = (r <= self.lb) | (r >= self.ub)
        diag = np.arange(self.nr)
        Arr[:, diag, diag] = self.weights * active

    def __repr__(self) -> str:
        return f"{type(self).__name__}(lb={self.lb.tolist()}, ub={self.ub.tolist()})"


class ActivationWeightedQuadBarrier(ActivationQuadBarrier):
    """a(r) = ½ Σ w_i (max(0, r_i - ub_i)² + min(0, r_i - lb_i)²), with weights w >= 0."""

    def __init__(self, lb, ub, weights) -> None:
        super().__init__(lb, ub)
        self.weights = as_weights(weights, self.nr)
