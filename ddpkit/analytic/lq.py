"""Linear-quadratic action model: x+ = A x + B u + c with a quadratic cost.

    l(x, u) = 1/2 x^T Q x + x^T S u + 1/2 u^T R u + q^T x + r^T u

Its derivatives are exact, its dynamics Hessian is zero, and DDP solves it in one step.
"""

from __future__ import annotations

import numpy as np

from ddpkit._checks import as_matrix
from ddpkit.action import ActionModel
from ddpkit.stack import Stack
from ddpkit.state import StateVector


class LQModel(ActionModel):
    """x+ = A x + B u + c, l = 1/2 x'Qx + x'Su + 1/2 u'Ru + q'x + r'u (all but A, B optional).

    As a terminal model only ``Q`` and ``q`` matter: see :meth:`terminal`. ``constraints``
    is an optional :class:`~ddpkit.ConstraintSet` of the node (on a ``StateVector(n)``
    with ``m`` controls).
    """

    exact_cost_hessian = True  # quadratic costs
    evaluates_constraints = True  # in calc_batch and calc_diff_batch

    def __init__(self, A, B, Q=None, R=None, c=None, S=None, q=None, r=None,
                 u_lb=None, u_ub=None, constraints=None) -> None:
        A = np.atleast_2d(np.array(A, dtype=float))
        n = A.shape[0]
        B = np.array(B, dtype=float)
        B = B.reshape(-1, 1) if B.ndim == 1 else B
        m = B.shape[-1]
        super().__init__(StateVector(n), m, u_lb, u_ub, constraints)
        self.A = as_matrix(A, (n, n), "A")
        self.B = as_matrix(B, (n, m), "B")
        self.c = np.zeros(n) if c is None else as_matrix(c, (n,), "c")
        self.Q = np.zeros((n, n)) if Q is None else as_matrix(Q, (n, n), "Q")
        self.R = np.zeros((m, m)) if R is None else as_matrix(R, (m, m), "R")
        self.S = np.zeros((n, m)) if S is None else as_matrix(S, (n, m), "S")
        self.q = np.zeros(n) if q is None else as_matrix(q, (n,), "q")
        self.r = np.zeros(m) if r is None else as_matrix(r, (m,), "r")
        if not np.allclose(self.Q, self.Q.T) or not np.allclose(self.R, self.R.T):
            raise ValueError("Q, R: expected symmetric matrices")

    @classmethod
    def terminal(cls, Q, q=None, constraints=None) -> "LQModel":
        """A cost-only model ``1/2 x'Qx + q'x`` for the terminal node (its ``constraints``
        on a state of the size of Q, with no control)."""
        Q = np.atleast_2d(np.array(Q, dtype=float))
        n = Q.shape[0]
        return cls(np.eye(n), np.zeros((n, 0)), Q=Q, q=q, constraints=constraints)

    def dynamics_hessian(self, data, x, u, lam):
        """Linear dynamics: the second-order terms are zero."""
        n, m = self.state.ndx, self.nu
        return np.zeros((n, n)), np.zeros((m, n)), np.zeros((m, m))

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None) -> None:
        stack.cost[:] = 0.5 * np.einsum("ki,ij,kj->k", xs, self.Q, xs) + xs @ self.q
        self.calc_constraints(stack, xs, us)
        if us is None:
            return
        stack.xnext[:] = xs @ self.A.T + us @ self.B.T + self.c
        stack.cost[:] += (np.einsum("ki,ij,kj->k", xs, self.S, us)
                          + 0.5 * np.einsum("ki,ij,kj->k", us, self.R, us) + us @ self.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray,
                        us: np.ndarray | None = None) -> None:
        self.calc_diff_constraints(stack, xs, us)
        stack.Lxx[:] = self.Q
        if us is None:
            stack.Lx[:] = xs @ self.Q + self.q
            return
        stack.Fx[:] = self.A
        stack.Fu[:] = self.B
        stack.Lx[:] = xs @ self.Q + us @ self.S.T + self.q
        stack.Lu[:] = us @ self.R + xs @ self.S + self.r
        stack.Lxu[:] = self.S
        stack.Luu[:] = self.R
