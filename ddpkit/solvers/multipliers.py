"""The constraint multipliers of a constrained solver, (N+1, ng) padded to the widest
node: their check as a warm start and their shift along a receding horizon."""

from __future__ import annotations

import numpy as np


class ConstraintMultipliers:
    """For a solver of the DDP family with ``problem`` and ``multipliers`` (N+1, ng)."""

    def shift_multipliers(self) -> None:
        """Move the running nodes' multipliers one node earlier, the last running node
        keeping its own (a receding horizon's shift, for nodes that share one constraint
        layout); the terminal node's stay."""
        lam = self.multipliers
        lam[:-2] = lam[1:-1].copy()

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
