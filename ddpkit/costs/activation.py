"""Activations a(r): the scalar a cost term makes of its residual, with Ar and Arr.

Results are rows of a stack (:meth:`Activation.create_stack`: ``a`` (n,), ``Ar`` (n, nr),
``Arr`` (n, nr, nr), views into a cost sum's stacks). The built-ins write the batch forms
on stacked residuals r (n, nr) and have diagonal Hessians; a constant Arr is written once
by ``create_stack``.
"""

from __future__ import annotations

import numpy as np
from ddpkit._jit import njit

from ddpkit._checks import as_count, as_number, as_vector, as_weights, unwritten
from ddpkit.stack import OnePath, Row, Stack, inherited_unless


class Activation(OnePath):
    """Base class of activations a: R^nr -> R, with Ar = ∂a/∂r and Arr = ∂²a/∂r².

    A subclass writes the batch pair ``calc_batch(stack, r)`` / ``calc_diff_batch`` or
    the per-node pair ``calc(adata, r)`` / ``calc_diff`` (the other is derived).
    """

    PAIRS = (("calc", "calc_batch"), ("calc_diff", "calc_diff_batch"))
    #: True when Arr is diagonal at every r (a cost sum's Gauss-Newton sums then use its
    #: diagonal only). A subclass that rewrites calc_diff claims it again explicitly.
    diagonal_hessian = False

    def __init__(self, nr: int) -> None:
        self.nr = as_count(nr, "nr", 1)

    def create_stack(self, n: int, **views) -> Stack:
        """Results of n nodes: ``a`` (n,), ``Ar`` (n, nr), ``Arr`` (n, nr, nr), each
        allocated or given as a view in ``views``."""
        return Stack(n, **{"a": (), "Ar": (self.nr,), "Arr": (self.nr, self.nr), **views})

    def create_data(self) -> Row:
        """One node's data: a row of a stack of one."""
        return self.create_stack(1).row(0)

    def calc(self, adata: Row, r: np.ndarray) -> None:
        """Fill ``adata.a``."""
        raise unwritten(self, "calc", "calc_batch")

    def calc_diff(self, adata: Row, r: np.ndarray) -> None:
        """Fill ``adata.Ar`` and ``adata.Arr`` (after :meth:`calc` at the same r)."""
        raise unwritten(self, "calc_diff", "calc_diff_batch")

    def calc_batch(self, stack: Stack, r: np.ndarray) -> None:
        """``stack.a`` of the residuals ``r`` (n, nr)."""
        raise unwritten(self, "calc", "calc_batch")

    def calc_diff_batch(self, stack: Stack, r: np.ndarray) -> None:
        """``stack.Ar`` and ``stack.Arr`` (after :meth:`calc_batch` at the same r)."""
        raise unwritten(self, "calc_diff", "calc_diff_batch")

    @classmethod
    def defined(cls, written: frozenset) -> None:
        inherited_unless(cls, written, {"calc_diff", "calc_diff_batch"}, "diagonal_hessian",
                         False)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(nr={self.nr})"


class ActivationQuad(Activation):
    """a(r) = ½ ‖r‖²; Ar = r, Arr = I.

    The weighted and barrier activations reuse it: a = ½ eᵀ diag(w) e, Ar = w ∘ e of the
    excess e (r itself here) with w = ``weights`` (1 when None); Arr = diag(w) is written
    by create_stack."""

    diagonal_hessian = True
    weights = None

    def _excess(self, r: np.ndarray) -> np.ndarray:
        return r

    def _weighted(self, e: np.ndarray) -> np.ndarray:
        return e if self.weights is None else self.weights * e

    def create_stack(self, n: int, **views) -> Stack:
        stack = super().create_stack(n, **views)
        stack.Arr[:] = np.eye(self.nr) if self.weights is None else np.diag(self.weights)
        return stack

    def calc_batch(self, stack: Stack, r: np.ndarray) -> None:
        _half_weighted_squares(self._excess(r), _NO_WEIGHTS if self.weights is None
                               else self.weights, stack.a)

    def calc_diff_batch(self, stack: Stack, r: np.ndarray) -> None:
        stack.Ar[:] = self._weighted(self._excess(r))


_NO_WEIGHTS = np.zeros(0)


@njit(cache=True, error_model="numpy")
def _half_weighted_squares(e, w, a):
    """a[i] = ½ Σ_j e[i, j] (w[j] e[i, j]) (w empty: all ones), one compiled pass."""
    for i in range(e.shape[0]):
        s = 0.0
        for j in range(e.shape[1]):
            s += e[i, j] * (e[i, j] if w.shape[0] == 0 else w[j] * e[i, j])
        a[i] = 0.5 * s


class ActivationWeightedQuad(ActivationQuad):
    """a(r) = ½ rᵀ diag(w) r, with weights w >= 0; Ar = w ∘ r, Arr = diag(w)."""

    def __init__(self, weights) -> None:
        w = as_weights(weights)
        super().__init__(w.size)
        self.weights = w


class ActivationQuadBarrier(ActivationQuad):
    """a(r) = ½ ‖max(0, r - ub)‖² + ½ ‖min(0, r - lb)‖² (zero inside [lb, ub]).

    Crocoddyl's ActivationModelQuadraticBarrier with ActivationBounds(lb, ub, beta): bounds
    may be infinite (no bound on that side), and Arr counts a residual on a bound as active.
    ``beta`` in [0, 1] shrinks each finite pair of bounds about its middle m = (lb + ub)/2
    to m ∓ beta (ub - lb)/2 (a pair with an infinite side is kept); ``lb`` and ``ub`` are
    the bounds applied. With beta = 1 the given bounds are kept as given (Crocoddyl
    recomputes them as m ∓ d, equal up to rounding).
    """

    diagonal_hessian = True  # claimed again: calc_diff_batch is rewritten

    def __init__(self, lb, ub, beta: float = 1.0) -> None:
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
        beta = as_number(beta, "beta", strict=False, what="a number in [0, 1]")
        if beta > 1:
            raise ValueError(f"beta: expected a number in [0, 1], got {beta!r}")
        if beta != 1:
            finite = np.isfinite(lb) & np.isfinite(ub)
            m, d = 0.5 * (lb[finite] + ub[finite]), 0.5 * (ub[finite] - lb[finite])
            lb[finite], ub[finite] = m - beta * d, m + beta * d
        super().__init__(n)
        self.lb, self.ub, self.beta = lb, ub, beta
        self.weights = np.ones(n)

    def _excess(self, r: np.ndarray) -> np.ndarray:
        # r - clip(r, lb, ub) is max(0, r - ub) + min(0, r - lb) when lb <= ub.
        return r - np.clip(r, self.lb, self.ub)

    def calc_diff_batch(self, stack: Stack, r: np.ndarray) -> None:
        super().calc_diff_batch(stack, r)
        active = (r <= self.lb) | (r >= self.ub)
        diag = np.arange(self.nr)
        stack.Arr[:, diag, diag] = self.weights * active

    def __repr__(self) -> str:
        beta = "" if self.beta == 1 else f", beta={self.beta}"
        return f"{type(self).__name__}(lb={self.lb.tolist()}, ub={self.ub.tolist()}{beta})"


class ActivationWeightedQuadBarrier(ActivationQuadBarrier):
    """a(r) = ½ Σ w_i (max(0, r_i - ub_i)² + min(0, r_i - lb_i)²), with weights w >= 0;
    ``beta`` as :class:`ActivationQuadBarrier`'s."""

    def __init__(self, lb, ub, weights, beta: float = 1.0) -> None:
        super().__init__(lb, ub, beta)
        self.weights = as_weights(weights, self.nr)
