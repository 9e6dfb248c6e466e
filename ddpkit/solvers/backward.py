"""The one backward pass of the DDP family: a Riccati-like sweep from node N-1 down to 0.

At each node, with V' the value function of the next node (seed §3.9.2):

    Qx  = Lx  + Fx' Vx'             Qu  = Lu  + Fu' Vx'
    Qxx = Lxx + Fx' Vxx' Fx         Qux = Lxu' + Fu' Vxx' Fx        Quu = Luu + Fu' Vxx' Fu
    k = -Quu^-1 Qu                  K = -Quu^-1 Qux
    Vx  = Qx  + K' Quu k + K' Qu + Qux' k
    Vxx = Qxx + K' Quu K + K' Qux + Qux' K          (then symmetrised)

Options select the members of the family:
- ``hessian_terms``: a callback adding the dynamics' second-order terms lambda·fxx, lambda·fux,
  lambda·fuu with lambda = Vx' (exact DDP); without it the sweep is Gauss-Newton (iLQR).
- ``gaps``: multiple shooting (FDDP): Vx' is taken at the gap-corrected next state,
  Vx' + Vxx' gap_{k+1}.
- ``bounds``: box-constrained controls (BoxDDP, BoxFDDP): k solves the projected-Newton box
  QP of Tassa, Mansard and Todorov 2014 within [u_lb - u_bar, u_ub - u_bar], and K is
  the feedback on its free subspace (zero rows for the clamped controls).
- ``regularisation``: "state" puts mu on Vxx' in the gains (Tassa 2012: Quu + mu Fu'Fu,
  Qux + mu Fu'Fx), "control" puts mu on Quu. The value update uses the unregularised Q, so
  V is the value of the computed policy under the true quadratic model.
"""

from __future__ import annotations

import numpy as np

from ddpkit.solvers.boxqp import box_qp
from ddpkit.solvers.linalg import cho_solve


class BackwardPass:
    """Workspace and sweep for a problem of N nodes, state tangent ndx, control nu.

    After :meth:`run`, ``k`` ``K`` ``Vx`` ``Vxx`` ``Qu`` ``Quu`` hold the sweep's results and
    ``d1 = sum k'Qu``, ``d2 = sum k'Quu k`` the terms of the expected change of the cost.
    """

    def __init__(self, N: int, ndx: int, nu: int, regularisation: str = "state") -> None:
        if regularisation not in ("state", "control"):
            raise ValueError("regularisation: expected 'state' or 'control', "
                             f"got {regularisation!r}")
        self.regularisation = regularisation
        self.N, self.ndx, self.nu = N, ndx, nu
        self.k = np.zeros((N, nu))
        self.K = np.zeros((N, nu, ndx))
        self.Vx = np.zeros((N + 1, ndx))
        self.Vxx = np.zeros((N + 1, ndx, ndx))
        self.Qu = np.zeros((N, nu))
        self.Quu = np.zeros((N, nu, nu))
        self.d1 = 0.0
        self.d2 = 0.0
        self.active = 0
        self.failed_node = -1

    def run(self, problem, mu: float, gaps: np.ndarray | None = None,
            hessian_terms=None, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """Sweep over ``problem``'s stacked derivatives; False if some Quu is not positive
        definite (``failed_node`` says where), in which case the caller raises mu."""
        Fx, Fu, Lx, Lu = problem.Fx, problem.Fu, problem.Lx, problem.Lu
        Lxx, Lxu, Luu = problem.Lxx, problem.Lxu, problem.Luu
        k, K, Vx, Vxx = self.k, self.K, self.Vx, self.Vxx
        state_reg = self.regularisation == "state" and mu > 0
        Vx[-1] = Lx[-1]
        Vxx[-1] = Lxx[-1]
        d1 = d2 = 0.0
        self.active = 0
        for t in range(self.N - 1, -1, -1):
            Vx_next = Vx[t + 1] if gaps is None else Vx[t + 1] + Vxx[t + 1] @ gaps[t + 1]
            FxT_Vxx = Fx[t].T @ Vxx[t + 1]
            FuT_Vxx = Fu[t].T @ Vxx[t + 1]
            Qx = Lx[t] + Fx[t].T @ Vx_next
            Qu = Lu[t] + Fu[t].T @ Vx_next
            Qxx = Lxx[t] + FxT_Vxx @ Fx[t]
            Qux = Lxu[t].T + FuT_Vxx @ Fx[t]
            Quu = Luu[t] + FuT_Vxx @ Fu[t]
            if hessian_terms is not None:
                Hxx, Hux, Huu = hessian_terms(t, Vx_next)
                Qxx, Qux, Quu = Qxx + Hxx, Qux + Hux, Quu + Huu
            Quu_reg, Qux_reg = Quu, Qux
            if state_reg:
                Quu_reg = Quu + mu * (Fu[t].T @ Fu[t])
                Qux_reg = Qux + mu * (Fu[t].T @ Fx[t])
            elif mu > 0:
                Quu_reg = Quu + mu * np.eye(self.nu)
            if bounds is None:
                ok = self._free_gains(t, Quu_reg, Qu, Qux_reg)
            else:
                ok = self._box_gains(t, Quu_reg, Qu, Qux_reg, bounds[0][t], bounds[1][t])
            if not ok:
                self.failed_node = t
                return False
            Quu_k = Quu @ k[t]
            Vx[t] = Qx + K[t].T @ (Quu_k + Qu) + Qux.T @ k[t]
            KT_Quu = K[t].T @ Quu
            Vxx_t = Qxx + KT_Quu @ K[t] + K[t].T @ Qux + Qux.T @ K[t]
            Vxx[t] = 0.5 * (Vxx_t + Vxx_t.T)
            self.Qu[t] = Qu
            self.Quu[t] = Quu
            d1 += k[t] @ Qu
            d2 += k[t] @ Quu_k
        self.d1, self.d2 = float(d1), float(d2)
        self.failed_node = -1
        return True

    def _free_gains(self, t, Quu, Qu, Qux) -> bool:
        """k = -Quu^-1 Qu, K = -Quu^-1 Qux by Cholesky; False if Quu is not PD."""
        try:
            L = np.linalg.cholesky(Quu)
        except np.linalg.LinAlgError:
            return False
        gains = cho_solve(L, np.column_stack([Qu, Qux]))
        if not np.isfinite(gains).all():
            return False
        self.k[t] = -gains[:, 0]
        self.K[t] = -gains[:, 1:]
        return True

    def _box_gains(self, t, Quu, Qu, Qux, lower, upper) -> bool:
        """k from the box QP warm-started at the previous k; K on the free subspace."""
        qp = box_qp(Quu, Qu, lower, upper, x0=self.k[t])
        if qp.L is None or not np.isfinite(qp.x).all():
            return False
        self.k[t] = qp.x
        self.K[t] = 0.0
        if qp.free.any():
            self.K[t][qp.free] = -cho_solve(qp.L, Qux[qp.free])
        self.active += int((~qp.free).sum())
        return True
