"""The constraint multipliers of a constrained solver, (N+1, ng) padded to the widest
node: their check as a warm start and their shift along a receding horizon."""

from __future__ import annotations

import time

import numpy as np

from ddpkit.solvers.kkt import kkt_residual
from ddpkit.solvers.result import SolverResult


class ConstraintMultipliers:
    """For a solver of the DDP family with ``problem`` and ``multipliers`` (N+1, ng);
    the solver says which multipliers it returns (:meth:`_returned_multipliers`) and
    whether its KKT residual projects onto the box (``_kkt_box``)."""

    def _result(self, xs, us, k, K, iterations, converged, status, history,
                start) -> SolverResult:
        """The result at (xs, us): cost, violation and multipliers re-evaluated there,
        and the KKT residual computed anew (:func:`ddpkit.solvers.kkt.kkt_residual`)."""
        problem = self.problem
        cost = problem.calc(xs, us)
        viol = self.violation()
        nu = self._returned_multipliers()
        kkt = kkt_residual(problem, xs, us, nu, box=self._kkt_box).value
        if converged and not (kkt <= self.tol_kkt and viol <= self.tol_constraint):
            converged = False  # never say converged when the fresh evaluation disagrees
            status = (f"not converged: at the returned iterate violation {viol:.2e}, "
                      f"KKT residual {kkt:.2e}")
        return SolverResult(xs=xs.copy(), us=problem.per_node(us), k=problem.per_node(k),
                            K=problem.per_node(K), cost=cost, iterations=iterations,
                            converged=converged, status=status, history=history,
                            solve_time=time.perf_counter() - start,
                            gaps=float(np.abs(problem.gaps(xs)).max()),
                            multipliers=problem.per_node_constraints(nu), violation=viol,
                            kkt=kkt)

    def shift_multipliers(self) -> None:
        """Move the running nodes' multipliers one node earlier, the last running node
        keeping its own (a receding horizon's shift, for nodes that share one constraint
        layout); the terminal node's stay."""
        lam = self.multipliers
        lam[:-2] = lam[1:-1].copy()

    def _start_multipliers(self, init_multipliers) -> tuple[np.ndarray, bool]:
        """(the multipliers a solve starts from, whether they are the solver's
        ``"current"`` ones: a receding horizon's warm start) for ``init_multipliers``."""
        if isinstance(init_multipliers, str) and init_multipliers == "current":
            return self.multipliers.copy(), True
        return self._check_multipliers(init_multipliers), False

    def _check_multipliers(self, multipliers) -> np.ndarray:
        """``multipliers`` (N+1 arrays of each node's size, or (N+1, ng)) padded, or
        zeros for None; ValueError naming the argument otherwise."""
        problem = self.problem
        lam = np.zeros((problem.N + 1, problem.ng))
        if multipliers is None:
            return lam
        if isinstance(multipliers, str):
            raise ValueError(f"init_multipliers: expected N+1 arrays or 'current', got "
                             f"{multipliers!r}")
        if isinstance(multipliers, np.ndarray) and multipliers.shape == lam.shape:
            lam[:] = multipliers
        else:
            try:
                count = len(multipliers)
            except TypeError:
                raise ValueError("init_multipliers: expected N+1 arrays, one per node") from None
            if count != problem.N + 1:
                raise ValueError(f"init_multipliers: expected {problem.N + 1} arrays (one "
                                 f"per node), got {count}")
            for k, (m, c) in enumerate(zip(multipliers, problem.ngs)):
                m = np.asarray(m, dtype=float).reshape(-1)
                if m.size != c:
                    raise ValueError(f"init_multipliers[{k}]: expected {c} values, "
                                     f"got {m.size}")
                lam[k, :c] = m
        if not np.isfinite(lam).all():
            raise ValueError("init_multipliers: contains NaN or infinite values")
        return lam
