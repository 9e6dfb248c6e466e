"""SQP with interior-point Riccati QPs: the constraints lb <= g_k(x_k, u_k) <= ub_k of every
node (and the control box) met by sequential quadratic programming in multiple shooting.

At each iterate (xs, us) the problem is linearised once (the DDP family's
:meth:`~ddpkit.solvers.ddp.SolverDDPFamily.linearize`: Fx, Fu, the gaps, the costs'
Gauss-Newton Lxx ... Luu, the constraints' g, Gx, Gu) and the QP of
:mod:`ddpkit.solvers.qp` (every constraint row linearised, active or not; the box as
rows du in [u_lb - u, u_ub - u]) is solved by a primal-dual interior point whose Newton
steps are the family's backward pass plus a linear rollout. Every row, at a bound or
not, is in each QP, so that a step cannot jump across rows its model did not see: the
failure of an augmented Lagrangian whose model holds only the rows active at the
linearisation, when the friction cones switch along a step (solo12 at mu = 0.1).

The step is the family's forward pass u = u_bar + alpha k + K (x ⊖ x_bar), the gaps
closed by a fraction alpha, with K the feedback of the QP's last Newton step (it holds the
rows active at the QP's solution, whose curvature z/s is large) and k = du - K dx, so that
the rollout's linearisation at alpha is alpha (dx, du). Backtracking from alpha = 1 takes
the first trial that passes Armijo's test on the l1 merit

    phi = cost + penalty h,   h = sum |gaps| + sum dist(g, [lb, ub]),

(Nocedal and Wright 2006, section 18.3; its slope grad(cost)' d - penalty h, the penalty
kept above 1.1 times the largest multiplier of the QP and of the dynamics) or, by
default, the filter of Fletcher and Leyffer (2002) with the switching rule of Waechter and
Biegler (2006): a trial that improves the cost or h on every (cost, h) pair of the
iterates so far, and from a point feasible to within h_min one whose cost falls by
Armijo's test. The constraint multipliers are the QP's.

A solve converges when, with the gaps closed (``tol_gap``), the violation (inf-norm) is
at most ``tol_constraint`` and the KKT residual (:mod:`ddpkit.solvers.kkt`, from the
derivatives of costs and constraints with the QP's multipliers) at most ``tol_kkt``.
"""

from __future__ import annotations

import time

import numpy as np

from ddpkit._checks import as_choice, as_count, as_number
from ddpkit.problem import ShootingProblem
from ddpkit.solvers import penalty
from ddpkit.solvers.ddp import SolverDDPFamily, _read_only
from ddpkit.solvers.forward import forward_pass
from ddpkit.solvers.kkt import adjoint_gradient, kkt_from_derivatives
from ddpkit.solvers.multipliers import ConstraintMultipliers
from ddpkit.solvers.qp import QPRows, linear_rollout, solve_qp
from ddpkit.solvers.result import SolverResult, SQPHistory

_COST_DERIVATIVES = ("Lx", "Lu", "Lxx", "Lxu", "Luu")
#: Armijo's fraction of the merit's predicted decrease.
ARMIJO = 1e-4
#: The filter's margin of an acceptable pair (cost, infeasibility).
FILTER_MARGIN = 1e-5
#: Waechter and Biegler's switching rule: the exponents of the cost's slope and of the
#: infeasibility, and their factor (IPOPT's s_phi, s_theta, delta).
SWITCH_COST, SWITCH_INFEASIBILITY, SWITCH_DELTA = 2.3, 1.1, 1.0
#: Far from the solution a QP is solved to this fraction of the iterate's KKT residual
#: (an inexact SQP: Dembo, Eisenstat and Steihaug's forcing terms), near it to tol_kkt / 10.
INEXACT_QP = 1e-3


class SQP(ConstraintMultipliers, SolverDDPFamily):
    """SQP with interior-point Riccati QPs (the module docstring) on ``problem``, whose
    nodes may carry :class:`~ddpkit.ConstraintSet` s and a control box.

    Keyword options, besides those of the DDP family (``tol_gap``, ``mu0``, ``mu_min``,
    ``regularisation``, ``alphas`` ...; the others are not used):

    - ``tol_constraint`` (1e-6): the largest violation (inf-norm) of a converged solve;
    - ``tol_kkt`` (1e-4): the largest KKT residual (absolute) of a converged solve;
    - ``qp_maxiter`` (60): the interior point's Newton steps per QP at most. Its QPs are
      solved to a tenth of the solve's tolerances: primal residual tol_constraint / 10,
      dual residual tol_kkt / 10 (or, when larger, a thousandth of the iterate's KKT
      residual: inexact QPs far from the solution), complementarity mean(s z) <= the
      dual tolerance squared (so that min(z, s) is within it on every row).
    - ``line_search`` ("filter"): a trial step is taken when it passes Armijo's test on
      the l1 merit or, with "filter", when it improves the cost or the infeasibility on
      every (cost, infeasibility) pair of the iterates so far (Fletcher and Leyffer 2002;
      mim-solvers' SQP); "merit": Armijo's test alone.

    :meth:`solve` returns a :class:`~ddpkit.solvers.result.SolverResult` with the
    ``multipliers`` of the constraints, the ``violation`` and ``kkt`` of the returned
    iterate and an :class:`~ddpkit.solvers.result.SQPHistory`.
    """

    handles_constraints = True
    multiple_shooting = True

    def __init__(self, problem: ShootingProblem, *, tol_constraint: float = 1e-6,
                 tol_kkt: float = 1e-4, qp_maxiter: int = 60, line_search: str = "filter",
                 **options) -> None:
        super().__init__(problem, tol_kkt=tol_kkt, **options)
        self.tol_constraint = as_number(tol_constraint, "tol_constraint")
        self.tol_kkt = as_number(tol_kkt, "tol_kkt")  # > 0: the QPs' tolerances follow it
        self.qp_maxiter = as_count(qp_maxiter, "qp_maxiter", 1)
        self.line_search_kind = as_choice(line_search, ("filter", "merit"), "line_search")
        N, ng = problem.N, problem.ng
        #: The constraint multipliers (N+1, ng) of the last QP (shifted by MPC).
        self.multipliers = np.zeros((N + 1, ng))
        self._pure = {name: np.zeros_like(getattr(problem, name))
                      for name in _COST_DERIVATIVES}
        #: Whether the problem bounds its controls: the box is rows of the QP, and the
        #: forward pass (and MPC's feedback) clamps the controls into it.
        self.box = problem.has_bounds
        self._lb, self._ub = problem.constraint_bounds()
        self._penalty, self._filter, self._h_min, self._slope_cost = 0.0, [], None, 0.0
        self._qp = self._lam = None

    # -- one iteration's pieces ---------------------------------------------------------

    def linearize(self, xs: np.ndarray, us: np.ndarray, recalc: bool = True) -> None:
        """The derivatives at (xs, us) (:meth:`SolverDDPFamily.linearize`), the constraint
        bounds read anew, the costs' own derivatives kept aside (the QP adds its rows' to
        the problem's stacks)."""
        super().linearize(xs, us, recalc)
        self._lb, self._ub = self.problem.constraint_bounds()
        for name, pure in self._pure.items():
            np.copyto(pure, getattr(self.problem, name))

    def qp_rows(self) -> QPRows:
        """The QP's rows at the linearised point: the constraints lb - g <= Gx dx + Gu du
        <= ub - g and, when the problem bounds its controls, u_lb - u <= du <= u_ub - u."""
        self._require("linearize")
        p, us = self.problem, self._us
        rows = QPRows(p.Gx, p.Gu, self._lb - p.g, self._ub - p.g)
        if not p.has_bounds:
            return rows
        N, nu, ndx = p.N, p.nu, p.ndx
        eye = np.broadcast_to(np.eye(nu), (N, nu, nu))
        lo = np.full((N + 1, nu), -np.inf)
        hi = np.full((N + 1, nu), np.inf)
        lo[:N], hi[:N] = p.u_lb - us, p.u_ub - us
        return QPRows(np.concatenate([rows.Gx, np.zeros((N + 1, nu, ndx))], axis=1),
                      np.concatenate([rows.Gu, eye], axis=1),
                      np.concatenate([rows.lo, lo], axis=1),
                      np.concatenate([rows.hi, hi], axis=1))

    def solve_qp(self, rows: QPRows, kkt: float = 0.0):
        """The QP at the linearised point (:func:`ddpkit.solvers.qp.solve_qp`), and the
        dynamics' multipliers (N+1, ndx) at its solution; its dual tolerance is a tenth
        of tol_kkt, or a thousandth of the iterate's KKT residual ``kkt`` when larger."""
        model = _QPModel(self, rows)
        tol_dual = max(0.1 * self.tol_kkt, INEXACT_QP * kkt)
        qp = solve_qp(model, rows, tol_mu=tol_dual * tol_dual,
                      tol_primal=0.1 * self.tol_constraint, tol_dual=tol_dual,
                      maxiter=self.qp_maxiter)
        model.dual_residual(*model.gradient(qp.dxs, qp.dus), qp.multipliers)
        model.restore()
        return qp, model.lam

    def infeasibility(self, xs: np.ndarray) -> float:
        """sum |gaps| + sum dist(g, [lb, ub]) at the problem's last evaluation (at xs)."""
        h = float(np.abs(self.problem.gaps(xs)).sum())
        g = self.problem.g
        if g.size:
            h += float(np.maximum(np.maximum(self._lb - g, g - self._ub), 0.0).sum())
        return h

    def violation(self) -> float:
        """The largest constraint violation at the problem's last evaluation."""
        g = self.problem.g
        if g.size == 0:
            return 0.0
        return float(np.maximum(np.maximum(self._lb - g, g - self._ub), 0.0).max())

    def kkt(self, us: np.ndarray, nu: np.ndarray):
        """The KKT residual at the linearised point with constraint multipliers nu."""
        p, pure = self.problem, self._pure
        box = (p.u_lb, p.u_ub) if p.has_bounds else (None, None)
        return kkt_from_derivatives(p.Fx, p.Fu, pure["Lx"], pure["Lu"], p.Gx, p.Gu, p.g,
                                    self._lb, self._ub, nu, us, *box)

    def compute_direction(self, mu: float | None = None) -> bool:
        """The QP's step at the linearised point (:meth:`solve_qp`, with the current
        multipliers' KKT residual setting its tolerance) as the policy of the forward pass:
        K the feedback of its last Newton step, k = du - K dx, whose linearised rollout at
        alpha is alpha (dx, du); the expected change is the QP's model, grad' d alpha +
        d' H d alpha^2 / 2. ``mu`` restarts the regularisation's schedule there. False if
        the QP's step is not finite."""
        self._require("linearize")
        if mu is not None:
            self.reset_mu(mu)
        self._direction = False
        if not self._finite:
            return False
        kkt = self.kkt(self._us, self.multipliers).value
        qp, lam = self.solve_qp(self.qp_rows(), kkt if np.isfinite(kkt) else 0.0)
        if not all(np.isfinite(a).all() for a in (qp.dxs, qp.dus, qp.multipliers, lam)):
            return False
        bp, pure = self.backward, self._pure
        bp.k[:] = qp.dus - np.matmul(bp.K, qp.dxs[:-1, :, None])[:, :, 0]
        self._qp, self._lam = qp, lam
        self._d1 = float(np.sum(pure["Lx"] * qp.dxs) + np.sum(pure["Lu"] * qp.dus))
        qx, qu = cost_gradient(pure, qp.dxs, qp.dus)  # d' H d from H d + q
        self._d2 = float(np.sum((qx - pure["Lx"]) * qp.dxs)
                         + np.sum((qu - pure["Lu"]) * qp.dus))
        self._direction = True
        return True

    @property
    def qp(self):
        """The :class:`~ddpkit.solvers.qp.QPResult` of the last :meth:`compute_direction`."""
        return self._qp

    def try_step(self, alpha: float) -> float:
        """The forward pass of the QP's policy at ``alpha`` into :attr:`xs_try`,
        :attr:`us_try` (the controls clamped into the box); its cost, inf if it
        diverged."""
        self._require("compute_direction")
        return forward_pass(self.problem, self._xs, self._us, self.backward.k,
                            self.backward.K, alpha, self._xs_try, self._us_try,
                            self._gaps, clamp=self.box)

    def merit(self) -> float:
        """cost + penalty sum dist(g, [lb, ub]) at the problem's last evaluation: the l1
        merit without the gaps (which the forward pass closes), at the current penalty."""
        g = self.problem.g
        h = (float(np.maximum(np.maximum(self._lb - g, g - self._ub), 0.0).sum())
             if g.size else 0.0)
        return float(self.problem.costs.sum()) + self._penalty * h

    def _trial(self, alpha: float) -> tuple[float, float]:
        """(cost, infeasibility) of :meth:`try_step` at ``alpha``."""
        cost = self.try_step(alpha)
        if not np.isfinite(cost):
            return np.inf, np.inf
        with np.errstate(all="ignore"):
            h = self.infeasibility(self._xs_try)
        return (cost, h) if np.isfinite(h) else (np.inf, np.inf)

    # -- the loop -----------------------------------------------------------------------

    def initial_guess(self, init_xs, init_us) -> tuple[np.ndarray, np.ndarray]:
        """The family's guess (:meth:`SolverDDPFamily.initial_guess`), its controls clipped
        into the box (whose rows the QPs hold)."""
        xs, us = super().initial_guess(init_xs, init_us)
        return xs, np.clip(us, self.problem.u_lb, self.problem.u_ub)

    def solve(self, init_xs=None, init_us=None, maxiter: int = 100,
              verbose: bool | None = None, callback=None, time_limit: float | None = None,
              init_multipliers=None) -> SolverResult:
        """Solve from the initial guess (:meth:`initial_guess`, the controls clipped into
        the box) and the multipliers ``init_multipliers`` (N+1 arrays of each node's ng_k,
        default zeros; ``"current"``: the solver's :attr:`multipliers`, a receding
        horizon's warm start), which only the first iterate's KKT test reads (each QP
        gives its own); ``maxiter`` bounds the QPs, the other arguments as
        :meth:`SolverDDPFamily.solve`."""
        maxiter, time_limit, verbose, start = self._solve_options(maxiter, time_limit, verbose)
        problem = self.problem
        xs, us, cost = self._guess(init_xs, init_us)
        self.multipliers[:] = self._start_multipliers(init_multipliers)[0]
        self._penalty, self._filter, self._h_min = 0.0, [], None
        history = SQPHistory()
        if verbose:
            print(SQPHistory.header())
        if callback is not None:
            callback(0, _read_only(xs), _read_only(us))
        bp = self.backward
        good_k, good_K = np.zeros_like(bp.k), np.zeros_like(bp.K)
        status, converged, iterations = "", False, 0
        for it in range(maxiter + 1):
            self.linearize(xs, us, recalc=False)  # problem.calc ran last at (xs, us)
            cost, viol = float(problem.costs.sum()), self.violation()
            kkt = self.kkt(us, self.multipliers).value
            row = dict(cost=cost, stop=np.inf, qu_inf=np.inf, alpha=0.0, mu=self.mu,
                       gaps=self._gap_norm, active=0, violation=viol, kkt=kkt,
                       penalty=self._penalty, qp_iters=0)
            if (self._gap_norm <= self.tol_gap and viol <= self.tol_constraint
                    and kkt <= self.tol_kkt):
                status, converged = (f"converged: violation {viol:.2e} <= tol_constraint, "
                                     f"KKT residual {kkt:.2e} <= tol_kkt"), True
            elif it == maxiter:
                status = "maximum number of iterations reached"
            elif time_limit is not None and time.perf_counter() - start > time_limit:
                status = "time limit reached"
            if not status and not self._finite:
                status = "non-finite derivatives at the iterate"
            if status:
                history.append(**row)
                break
            if not self.compute_direction():
                status = "non-finite QP step" + ("" if self._qp is None
                                                 else f" ({self._qp.status})")
                history.append(**row)
                break
            qp = self._qp
            row.update(qp_iters=qp.iterations, mu=self.mu, stop=self._d1)
            good_k[:], good_K[:] = bp.k, bp.K
            alpha, xs_new, us_new = self._line_search(xs, us, cost)
            row.update(alpha=alpha, penalty=self._penalty)
            history.append(**row)
            if alpha == 0.0:
                status = (f"line search failed ({self.line_search_kind})"
                          + ("" if qp.solved else f", {qp.status}"))
                break
            if verbose:
                print(history.row(len(history) - 1))
            iterations += 1
            xs, us = xs_new, us_new
            self.multipliers[:] = qp.multipliers[:, :problem.ng]
            if callback is not None:
                callback(iterations, _read_only(xs), _read_only(us))
        if verbose:
            print(history.row(len(history) - 1))
            print(status)
        return self._result(xs, us, good_k, good_K, iterations, converged, status, history,
                            start)

    def _line_search(self, xs, us, cost):
        """Backtracking over ``alphas`` on the l1 merit (the module docstring): (alpha,
        xs, us) of the accepted step, (0, xs, us) when none passes."""
        h0 = self.infeasibility(xs)
        scale = max(float(np.abs(self._qp.multipliers).max(initial=0.0)),
                    float(np.abs(self._lam[1:]).max(initial=0.0)))
        self._penalty = max(self._penalty, 1.1 * scale)
        merit0 = cost + self._penalty * h0
        self._slope_cost = self._d1
        slope = self._slope_cost - self._penalty * h0
        if self._h_min is None:  # the filter's feasibility level, from the first point
            self._h_min = max(self.tol_constraint, 1e-4 * h0)
        self._filter.append((cost, h0))
        for alpha in self.alphas:
            trial_cost, h = self._trial(alpha)
            merit = trial_cost + self._penalty * h
            if merit <= merit0 + ARMIJO * alpha * min(slope, 0.0) or (
                    self.line_search_kind == "filter"
                    and self._acceptable(trial_cost, h, cost, h0, alpha)):
                xs_new, self._xs_try = self._xs_try, xs  # the buffers swap
                us_new, self._us_try = self._us_try, us
                return float(alpha), xs_new, us_new
        return 0.0, xs, us

    def _acceptable(self, cost: float, h: float, cost0: float, h0: float,
                    alpha: float) -> bool:
        """The filter's test of a trial (cost, h) from (cost0, h0) (Fletcher and Leyffer
        2002, with the switching rule of Waechter and Biegler 2006): where the model
        promises a cost decrease that outweighs the infeasibility, alpha (-slope)^2.3 >
        h0^1.1, or from a point feasible to within h_min, the cost must fall by Armijo's
        test (else a small h0 would let any cost through); otherwise the pair must improve
        on every pair of the filter, the cost or h by a margin FILTER_MARGIN h_j."""
        slope = self._slope_cost
        if h0 <= self._h_min or (slope < 0.0 and alpha * (-slope) ** SWITCH_COST
                                 > SWITCH_DELTA * h0 ** SWITCH_INFEASIBILITY):
            return cost <= cost0 + ARMIJO * alpha * min(slope, 0.0)
        return all(cost <= c - FILTER_MARGIN * hj or h <= (1.0 - FILTER_MARGIN) * hj
                   for c, hj in self._filter)

    def _returned_multipliers(self) -> np.ndarray:
        """The multipliers at the returned iterate: the last QP's."""
        return self.multipliers

    @property
    def _kkt_box(self) -> bool:
        return self.problem.has_bounds


def cost_gradient(L: dict, dxs: np.ndarray, dus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """H d + q of the quadratic model of stacked cost derivatives ``L`` (Lx, Lu, Lxx, Lxu,
    Luu) at the step d = (dxs, dus): (qx (N+1, ndx), qu (N, nu))."""
    qx = L["Lx"] + np.matmul(L["Lxx"], dxs[:, :, None])[:, :, 0]
    qx[:-1] += np.matmul(L["Lxu"], dus[:, :, None])[:, :, 0]
    qu = (L["Lu"] + np.matmul(L["Luu"], dus[:, :, None])[:, :, 0]
          + np.matmul(L["Lxu"].transpose(0, 2, 1), dxs[:-1, :, None])[:, :, 0])
    return qx, qu


class _QPModel:
    """The QP's cost and dynamics at the solver's linearised point, as
    :func:`ddpkit.solvers.qp.solve_qp` asks for them: the Newton steps are backward
    passes on the problem's stacks (the costs' derivatives plus the rows' terms) and
    linear rollouts."""

    def __init__(self, solver: SQP, rows: QPRows) -> None:
        self.solver, self.rows = solver, rows
        self.p, self.pure = solver.problem, solver._pure
        p = self.p
        self.lam, self.r = np.empty((p.N + 1, p.ndx)), np.empty((p.N, p.nu))
        self._D = None  # the curvature in the problem's stacks (None: the costs' own)

    def _backward(self, Lx, Lu, w, D, gaps):
        """The policy of the LQ with gradient (Lx, Lu) + C' w and curvature + C' D C; the
        stacks' curvature is kept when D is the last call's (Mehrotra's corrector after
        its predictor: the backward pass only reads them)."""
        p, pure, solver, rows = self.p, self.pure, self.solver, self.rows
        np.copyto(p.Lx, Lx)
        np.copyto(p.Lu, Lu)
        penalty.add_gradient_rows(p, rows.Gx, rows.Gu, w)
        if self._D is None or not np.array_equal(D, self._D):
            for name in ("Lxx", "Lxu", "Luu"):
                np.copyto(getattr(p, name), pure[name])
            penalty.add_curvature_rows(p, rows.Gx, rows.Gu, D)
            self._D = D.copy()
        mu = solver.mu0
        while not solver.backward.run(p, mu, gaps):
            mu = max(10.0 * mu, solver.mu_min)
            if mu > solver.mu_max:
                return None
        return solver.backward.k, solver.backward.K

    def start(self):
        """The Gauss-Newton step of the costs alone (the rows left out), gaps closed."""
        gaps = self.solver._gaps
        zero = np.zeros_like(self.rows.lo)
        policy = self._backward(self.pure["Lx"], self.pure["Lu"], zero, zero, gaps)
        if policy is None:
            return np.zeros((self.p.N + 1, self.p.ndx)), np.zeros((self.p.N, self.p.nu))
        return linear_rollout(self.p.Fx, self.p.Fu, *policy, gaps)

    def gradient(self, dxs, dus):
        return cost_gradient(self.pure, dxs, dus)

    def newton_step(self, qx, qu, w, D):
        policy = self._backward(qx, qu, w, D, None)
        if policy is None:
            return None
        return linear_rollout(self.p.Fx, self.p.Fu, *policy, None)

    def dual_residual(self, qx, qu, nu) -> float:
        p = self.p
        adjoint_gradient(p.Fx, p.Fu, qx, qu, self.rows.Gx, self.rows.Gu, nu, self.lam,
                         self.r)
        return float(np.abs(self.r).max(initial=0.0))

    def restore(self) -> None:
        """The problem's stacks hold the costs' derivatives again."""
        for name, L in self.pure.items():
            np.copyto(getattr(self.p, name), L)
        self._D = None
