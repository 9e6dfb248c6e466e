"""The one backward pass of the DDP family: a Riccati-like sweep from node N-1 down to 0.

At each node, with V' the value function of the next node:

    Qx  = Lx  + Fx' Vx'             Qu  = Lu  + Fu' Vx'
    Qxx = Lxx + Fx' Vxx' Fx         Qux = Lxu' + Fu' Vxx' Fx        Quu = Luu + Fu' Vxx' Fu
    k = -Quu^-1 Qu                  K = -Quu^-1 Qux
    Vx  = Qx  + K' Quu k + K' Qu + Qux' k
    Vxx = Qxx + K' Quu K + K' Qux + Qux' K          (then symmetrised)

The sweep itself is the compiled kernel :func:`ddpkit.solvers.kernels.backward_sweep`;
the options of :meth:`BackwardPass.run` select the members of the family:

- ``regularisation`` "state" is Tassa's V'xx + mu I in Qxx, Qux and Quu (a trust region on
  the next state: mu -> inf keeps K), "control" puts mu I on Quu alone. The regularised Q
  gives both the gains and the value update, which keeps the sweep's curvature positive.
- ``gaps`` (FDDP): Vx' is taken at the gap-corrected next state, Vx' + Vxx' gap_{k+1}.
- ``bounds`` (BoxDDP, BoxFDDP): k solves the box QP of each node within the step bounds,
  warm-started at the previous k; K is the feedback on its free subspace.
- ``hessian_terms`` (DDP): a callback ``(t, lambda) -> (Hxx, Hux, Huu)``, lambda = Vx',
  giving the dynamics' second-order terms lambda·fxx, lambda·fux, lambda·fuu and the cost
  curvature a Gauss-Newton cost Hessian drops (``ActionModel.second_order_terms``);
  ``(N, None)`` gives the terminal node's. They are added to Lxx, Lxu, Luu, so the sweep
  runs node by node; without them the whole horizon is one kernel call, and so it is when
  the callback's ``linear`` = (H0, W, T) gives them as H0 + Σ_k (W lambda)_k T_k
  (:func:`ddpkit.solvers.kernels.exact_sweep`).
"""

from __future__ import annotations

import numpy as np

from ddpkit.solvers import kernels

_EMPTY = np.empty((0, 0))


class BackwardPass:
    """Workspace and sweep for a problem of N nodes, state tangent ndx, control nu, with
    ``regularisation`` "state" or "control".

    After :meth:`run`, ``k`` ``K`` ``Vx`` ``Vxx`` ``Qu`` ``Quu`` hold the sweep's results,
    ``d1 = sum k'Qu`` and ``d2 = sum k'Quu k`` the terms of the expected change of the cost,
    and ``active`` the number of clamped controls.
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
        self.d1 = self.d2 = 0.0
        self.active = 0
        self.failed_node = -1
        # One node's cost blocks with the exact-Hessian terms added, and the next node's V.
        self._node = {name: np.zeros(shape) for name, shape in (
            ("Lx", (2, ndx)), ("Lxx", (2, ndx, ndx)), ("Lxu", (1, ndx, nu)),
            ("Luu", (1, nu, nu)))}

    def run(self, problem, mu: float, gaps: np.ndarray | None = None,
            hessian_terms=None, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """Sweep over ``problem``'s stacked derivatives with regularisation ``mu``, ``gaps``
        (N+1, ndx), the DDP ``hessian_terms`` callback and step ``bounds`` (lower, upper)
        (N, nu), each None when unused. False if some Quu is not positive definite
        (``failed_node`` says where), in which case the caller raises mu."""
        linear = getattr(hessian_terms, "linear", None)
        if hessian_terms is None:
            ok, node, d1, d2, active = self._sweep(problem, slice(0, self.N), mu, gaps, bounds)
        elif linear is not None:
            ok, node, d1, d2, active = self._sweep_linear(problem, mu, gaps, bounds, *linear)
        else:
            ok, node, d1, d2, active = self._sweep_exact(problem, mu, gaps, bounds,
                                                         hessian_terms)
        self.failed_node = node
        # A policy that overflowed (finite derivatives, huge gains) fails like a factor.
        ok = ok and np.isfinite(self.k).all() and np.isfinite(self.K).all()
        if ok:
            self.d1, self.d2, self.active = d1, d2, active
        return bool(ok)

    def _sweep(self, problem, nodes: slice, mu, gaps, bounds, Lx=None, Lxx=None, Lxu=None,
               Luu=None):
        """The kernel over the window ``nodes`` = [a, b), its cost blocks optionally replaced."""
        a, b = nodes.start, nodes.stop
        s, s1 = slice(a, b), slice(a, b + 1)
        with_gaps, with_box = gaps is not None, bounds is not None
        ok, node, d1, d2, active = kernels.backward_sweep(
            problem.Fx[s], problem.Fu[s], problem.Lx[s1] if Lx is None else Lx, problem.Lu[s],
            problem.Lxx[s1] if Lxx is None else Lxx, problem.Lxu[s] if Lxu is None else Lxu,
            problem.Luu[s] if Luu is None else Luu, float(mu),
            self.regularisation == "control", gaps[s1] if with_gaps else _EMPTY, with_gaps,
            bounds[0][s] if with_box else None, bounds[1][s] if with_box else None,
            with_box, self.k[s], self.K[s], self.Vx[s1], self.Vxx[s1], self.Qu[s],
            self.Quu[s])
        return ok, (node + a if node >= 0 else -1), d1, d2, active

    def _sweep_linear(self, problem, mu, gaps, bounds, H0, W, T):
        """:meth:`_sweep_exact` in one kernel call, for terms H0 + Σ_k (W lambda)_k T_k
        (:func:`ddpkit.solvers.kernels.exact_sweep`)."""
        with_gaps, with_box = gaps is not None, bounds is not None
        return kernels.exact_sweep(
            problem.Fx, problem.Fu, problem.Lx, problem.Lu, problem.Lxx, problem.Lxu,
            problem.Luu, H0, W, T, float(mu), self.regularisation == "control",
            gaps if with_gaps else _EMPTY, with_gaps, bounds[0] if with_box else _EMPTY,
            bounds[1] if with_box else _EMPTY, with_box, self.k, self.K, self.Vx, self.Vxx,
            self.Qu, self.Quu)

    def _sweep_exact(self, problem, mu, gaps, bounds, hessian_terms):
        """Node by node with the exact-Hessian terms; where they make Quu indefinite, that
        node falls back to Gauss-Newton."""
        w = self._node
        self.Vx[-1] = problem.Lx[-1]
        self.Vxx[-1] = problem.Lxx[-1] + hessian_terms(self.N, None)[0]
        d1 = d2 = 0.0
        active = 0
        for t in range(self.N - 1, -1, -1):
            lam = self.Vx[t + 1]
            if gaps is not None:
                lam = lam + self.Vxx[t + 1] @ gaps[t + 1]
            Hxx, Hux, Huu = hessian_terms(t, lam)
            w["Lx"][0], w["Lx"][1] = problem.Lx[t], self.Vx[t + 1]
            w["Lxx"][0] = problem.Lxx[t] + Hxx
            w["Lxx"][1] = self.Vxx[t + 1]
            w["Lxu"][0] = problem.Lxu[t] + Hux.T
            w["Luu"][0] = problem.Luu[t] + Huu
            ok, node, d1_t, d2_t, active_t = self._sweep(problem, slice(t, t + 1), mu, gaps,
                                                         bounds, **w)
            if not ok:
                w["Lxx"][0], w["Lxu"][0], w["Luu"][0] = (problem.Lxx[t], problem.Lxu[t],
                                                         problem.Luu[t])
                ok, node, d1_t, d2_t, active_t = self._sweep(problem, slice(t, t + 1), mu,
                                                             gaps, bounds, **w)
            if not ok:
                return False, node, d1, d2, active
            d1, d2, active = d1 + d1_t, d2 + d2_t, active + active_t
        return True, -1, d1, d2, active
