"""Augmented-Lagrangian DDP: the constraints lb <= g_k(x_k, u_k) <= ub of every node, met
by a sequence of penalised problems that the DDP family solves.

The problem

    min sum_k l_k(x_k, u_k) + l_N(x_N)  s.t.  x_{k+1} = f_k(x_k, u_k),
        lb_k <= g_k(x_k, u_k) <= ub_k,  u_lb <= u_k <= u_ub

is solved by a bound-constrained Lagrangian method (Conn, Gould, Toint 1991, LANCELOT;
Nocedal and Wright 2006, section 17.4), as the outer loops of ALTRO (Howell, Jackson,
Manchester 2019) and ProxDDP (Jallet et al. 2025) solve theirs. With multipliers lambda
and a penalty rho, each inner problem adds to the cost the augmented-Lagrangian term phi
of :mod:`ddpkit.solvers.penalty` and keeps the dynamics and the control box as they are,
so that FDDP's multiple shooting, or the box solvers' projected-Newton QP (Box-FDDP),
solves it. There is no second backward pass: the penalty's Gauss-Newton derivatives are
added to the problem's stacked Lx ... Luu after each linearisation, and the line search
measures the augmented cost (the merit).

An inner problem is solved when the gradient of the augmented cost (the stationarity of
the KKT residual with nu, the multipliers' estimate; not the backward pass's Qu, which
away from a fixed point holds the policy's corrections) is at most omega, with the gaps
closed. Then, with viol = ||dist(g, [lb, ub])||_inf:

- if viol <= tau viol_last (tau = 0.25; viol_last the violation of the last multiplier
  update) or viol <= tol_constraint: the multipliers take their first-order estimate,
  lambda <- nu = rho (z - clip(z, lb, ub)), z = g + lambda / rho;
- else the penalty grows, rho <- 10 rho, and the multipliers are kept;

and the next inner tolerance is omega = max(tol_kkt, viol): the inner problems are
solved only as accurately as the constraints are met (the inexact inner solves of
Conn, Gould, Toint). The solve converges when viol <= ``tol_constraint`` and the KKT
residual (:mod:`ddpkit.solvers.kkt`, from the derivatives of the costs and constraints
and the adjoint recursion, not from the backward pass) is at most ``tol_kkt``, with the
gaps closed.
"""

from __future__ import annotations

import time

import numpy as np

from ddpkit._checks import as_number
from ddpkit.problem import ShootingProblem
from ddpkit.solvers import penalty
from ddpkit.solvers.ddp import SolverDDPFamily, _read_only
from ddpkit.solvers.kkt import KKTResidual, kkt_from_derivatives
from ddpkit.solvers.multipliers import ConstraintMultipliers
from ddpkit.solvers.result import ConstrainedHistory, SolverResult

_COST_DERIVATIVES = ("Lx", "Lu", "Lxx", "Lxu", "Luu")
#: At most this many multiplier or penalty updates at one iterate before a step.
MAX_UPDATES_PER_ITERATE = 20


class AugLagDDP(ConstraintMultipliers, SolverDDPFamily):
    """Augmented-Lagrangian DDP (the module docstring) on ``problem``, whose nodes carry
    :class:`~ddpkit.ConstraintSet` s.

    Keyword options, besides those of the DDP family (``tol_gap``, ``mu0``, ``alphas``,
    ``regularisation`` ...; ``tol_grad`` and ``tol_stop`` are not used, and ``tol_kkt``
    is absolute here):

    - ``multiple_shooting`` (True): the inner solver is FDDP (False: iLQR's single
      shooting, from the rollout of the controls);
    - ``box`` (default: whether the problem bounds its controls): the controls' box is
      kept by the box solvers' QP (Box-FDDP, Box-DDP) rather than as constraints;
    - ``tol_constraint`` (1e-6): the largest violation (inf-norm) of a converged solve;
    - ``tol_kkt`` (1e-4): the largest KKT residual of a converged solve;
    - ``rho0`` (10), ``rho_factor`` (10), ``rho_max`` (1e10): the penalty's start, growth
      and limit (the solve stops, not converged, beyond it);
    - ``tau`` (0.25): the factor by which the violation must fall from one multiplier
      update to the next (else the penalty grows);
    - ``tol_cost`` (1e-12): an accepted step that changes the merit by less than this
      (relative) ends the inner solve as a stall would.

    :meth:`solve` returns a :class:`~ddpkit.solvers.result.SolverResult` with the
    ``multipliers`` of the constraints, the ``violation`` and ``kkt`` of the returned
    iterate and a :class:`~ddpkit.solvers.result.ConstrainedHistory`. The public steps of
    the family work on the augmented problem: :meth:`linearize` adds the penalty's
    derivatives at the current multipliers, :meth:`try_step` and :meth:`merit` give the
    merit, :meth:`update_multipliers` takes the first-order estimate (an outer update by
    hand), :meth:`set_penalty` and :meth:`shift_multipliers` (which ``MPC`` calls at each
    shift) serve a receding horizon.
    """

    handles_constraints = True

    def __init__(self, problem: ShootingProblem, *, multiple_shooting: bool = True,
                 box: bool | None = None, tol_constraint: float = 1e-6,
                 tol_kkt: float = 1e-4, rho0: float = 10.0, rho_factor: float = 10.0,
                 rho_max: float = 1e10, tau: float = 0.25, **options) -> None:
        super().__init__(problem, **options)
        self.multiple_shooting = bool(multiple_shooting)
        self.box = problem.has_bounds if box is None else bool(box)
        self.tol_constraint = as_number(tol_constraint, "tol_constraint")
        self.tol_kkt = as_number(tol_kkt, "tol_kkt")
        self.rho0 = as_number(rho0, "rho0")
        self.rho_factor = as_number(rho_factor, "rho_factor", 1.0)
        self.rho_max = as_number(rho_max, "rho_max")
        if self.rho_max < self.rho0:
            raise ValueError(f"rho_max: expected at least rho0 = {self.rho0:g}, got {rho_max!r}")
        self.tau = as_number(tau, "tau")
        if self.tau >= 1.0:
            raise ValueError(f"tau: expected a factor in (0, 1), got {tau!r}")
        N, ng = problem.N, problem.ng
        #: The multipliers lambda (N+1, ng) of the current augmented Lagrangian.
        self.multipliers = np.zeros((N + 1, ng))
        #: The current penalty.
        self.rho = self.rho0
        self._nu = np.zeros((N + 1, ng))  # the estimate at the linearised point
        self._active = np.zeros((N + 1, ng), dtype=bool)
        self._pure = {name: np.zeros_like(getattr(problem, name))
                      for name in _COST_DERIVATIVES}
        self._lb, self._ub = problem.constraint_bounds()

    # -- the augmented problem ----------------------------------------------------------

    def penalty(self) -> float:
        """The augmented-Lagrangian term at the problem's last evaluation (its ``g``)."""
        return penalty.value(self.problem.g, self.multipliers, self.rho, self._lb, self._ub)

    def merit(self) -> float:
        """The augmented cost at the problem's last evaluation: cost + penalty (what the
        line search compares with)."""
        return float(self.problem.costs.sum()) + self.penalty()

    def linearize(self, xs: np.ndarray, us: np.ndarray, recalc: bool = True) -> None:
        """The derivatives at (xs, us) (:meth:`SolverDDPFamily.linearize`), the constraint
        bounds read anew, and the penalty's derivatives at the current multipliers and
        penalty added to the problem's Lx ... Luu (the costs' own are kept aside)."""
        super().linearize(xs, us, recalc)
        self._lb, self._ub = self.problem.constraint_bounds()
        for name, pure in self._pure.items():
            np.copyto(pure, getattr(self.problem, name))
        self._augment()

    def _augment(self) -> None:
        """Lx ... Luu = the costs' + the penalty's at the current multipliers and rho."""
        p = self.problem
        for name, pure in self._pure.items():
            np.copyto(getattr(p, name), pure)
        self._nu, self._active = penalty.estimate(p.g, self.multipliers, self.rho,
                                                  self._lb, self._ub)
        penalty.add_derivatives(p, self._nu, self._active, self.rho)
        self._direction = False

    def update_multipliers(self) -> None:
        """lambda <- nu, the first-order estimate at the linearised point, and the
        penalty's derivatives there updated (the next :meth:`compute_direction` uses
        them)."""
        self._require("linearize")
        self.multipliers[:] = self._nu
        self._augment()

    def set_penalty(self, rho: float) -> None:
        """A new penalty rho, the derivatives at the linearised point updated (if any)."""
        self.rho = as_number(rho, "rho")
        if self._xs is not None:
            self._augment()

    def try_step(self, alpha: float, close_gaps: bool | None = None) -> float:
        """The forward pass of :meth:`SolverDDPFamily.try_step`; returns the merit (cost
        plus penalty) of the trial point, inf if it diverged."""
        cost = super().try_step(alpha, close_gaps)
        if not np.isfinite(cost):
            return np.inf
        merit = cost + self.penalty()
        return merit if np.isfinite(merit) else np.inf

    def violation(self) -> float:
        """The largest constraint violation at the problem's last evaluation."""
        g = self.problem.g
        if g.size == 0:
            return 0.0
        return float(np.maximum(np.maximum(self._lb - g, g - self._ub), 0.0).max())

    def kkt(self, us: np.ndarray) -> KKTResidual:
        """The KKT residual at the linearised point with the estimate nu, from the costs'
        own derivatives (kept aside by :meth:`linearize`) and the adjoint recursion."""
        p, pure = self.problem, self._pure
        box = (p.u_lb, p.u_ub) if self.box else (None, None)
        return kkt_from_derivatives(p.Fx, p.Fu, pure["Lx"], pure["Lu"], p.Gx, p.Gu, p.g,
                                    self._lb, self._ub, self._nu, us, *box)

    # -- the loop -----------------------------------------------------------------------

    def solve(self, init_xs=None, init_us=None, maxiter: int = 500,
              verbose: bool | None = None, callback=None, time_limit: float | None = None,
              init_multipliers=None) -> SolverResult:
        """Solve from the initial guess (:meth:`initial_guess`) and the multipliers
        ``init_multipliers`` (N+1 arrays of each node's ng_k, default zeros) at the
        penalty ``rho0``, or, with ``init_multipliers="current"``, from the solver's
        current :attr:`multipliers` and penalty (a receding horizon's warm start);
        ``maxiter`` bounds the iterations (a backward pass and a line search), the other
        arguments as :meth:`SolverDDPFamily.solve`."""
        maxiter, time_limit, verbose, start = self._solve_options(maxiter, time_limit, verbose)
        problem, bp = self.problem, self.backward
        lam0, current = self._start_multipliers(init_multipliers)
        rho0 = self.rho if current else self.rho0
        xs, us, cost = self._guess(init_xs, init_us)
        bp.k[:] = 0.0
        self.multipliers[:] = lam0
        self._lb, self._ub = problem.constraint_bounds()
        self._start_schedule(rho0)
        self.reset_mu()
        history = ConstrainedHistory()
        if verbose:
            print(ConstrainedHistory.header())
        if callback is not None:
            callback(0, _read_only(xs), _read_only(us))
        status, converged, fresh, iterations, outer, stuck = "", False, True, 0, 0, False
        good_k, good_K = np.zeros_like(bp.k), np.zeros_like(bp.K)
        kkt = KKTResidual(np.inf, np.inf, 0.0)
        for it in range(maxiter + 1):
            self.linearize(xs, us, recalc=not fresh)
            cost, viol = float(problem.costs.sum()), self.violation()
            for updates in range(MAX_UPDATES_PER_ITERATE + 1):
                ok = self.compute_direction()
                row = dict(cost=cost, stop=np.inf, qu_inf=np.inf, alpha=0.0, mu=self.mu,
                           gaps=self._gap_norm, active=0, violation=viol, kkt=np.inf,
                           rho=self.rho, outer=outer)
                if not ok:
                    status = (f"regularisation mu exceeded mu_max = {self.mu_max:g}"
                              if self._finite else "non-finite derivatives at the iterate")
                    break
                good_k[:], good_K[:] = bp.k, bp.K
                kkt = self.kkt(us)
                # The gradient of the augmented cost: the Lagrangian's with nu (the backward
                # pass's Qu is not a gradient away from a fixed point: V'x holds the policy).
                grad = kkt.stationarity
                row.update(stop=abs(self.expected_change(1.0)),
                           qu_inf=self.gradient_norm(us), active=bp.active, kkt=kkt.value)
                closed = self._gap_norm <= self.tol_gap
                if closed and viol <= self.tol_constraint and kkt.value <= self.tol_kkt:
                    status, converged = (f"converged: violation {viol:.2e} <= tol_constraint,"
                                         f" KKT residual {kkt.value:.2e} <= tol_kkt"), True
                    break
                if it == maxiter:
                    status = "maximum number of iterations reached"
                    break
                if time_limit is not None and time.perf_counter() - start > time_limit:
                    status = "time limit reached"
                    break
                if updates == MAX_UPDATES_PER_ITERATE or not (stuck or (
                        closed and grad <= self._omega)):
                    break  # the inner problem goes on: a step
                # The inner problem is solved (or cannot progress): an outer update.
                history.append(**row)
                if verbose:
                    print(history.row(len(history) - 1))
                outer, stuck = outer + 1, False
                if not self._outer_update(viol):
                    status = f"penalty rho beyond rho_max = {self.rho_max:g}"
                    row.update(rho=self.rho, outer=outer)
                    break
                self._augment()
            if not status:
                merit = cost + self.penalty()
                alpha, new_merit = self.line_search(merit)
                row["alpha"] = alpha
                iterations += 1
            history.append(**row)
            if verbose:
                print(history.row(len(history) - 1))
            if status:
                break
            if alpha > 0:
                xs, us = self._take_step(xs, us, alpha)
                fresh = True
                stuck = abs(new_merit - merit) < self.tol_cost * max(1.0, abs(merit))
                if callback is not None:
                    callback(iterations, _read_only(xs), _read_only(us))
            else:
                fresh = False
                if self.increase_mu() > self.mu_max:  # no progress on this inner problem
                    self.reset_mu()
                    if stuck:
                        status = f"line search failed with mu beyond mu_max = {self.mu_max:g}"
                        break
                    stuck = True
        if verbose:
            print(status)
        return self._result(xs, us, good_k, good_K, iterations, converged, status, history,
                            start)

    def _returned_multipliers(self) -> np.ndarray:
        """The multipliers at the returned iterate: the penalty's estimate from its
        constraint values (:func:`penalty.estimate`)."""
        return penalty.estimate(self.problem.g, self.multipliers, self.rho, self._lb,
                                self._ub)[0]

    @property
    def _kkt_box(self) -> bool:
        return self.box

    def _start_schedule(self, rho: float) -> None:
        """The outer loop's start: the penalty ``rho``, no violation to compare with yet,
        the inner tolerance omega = 1."""
        self.rho, self._omega, self._last_violation = rho, 1.0, np.inf

    def _outer_update(self, viol: float) -> bool:
        """After an inner solve at violation ``viol``: the multipliers' first-order update
        if the violation fell below tau times the last one at which they were updated (or
        within tol_constraint), else the penalty times rho_factor (False beyond rho_max);
        the next inner tolerance is omega = max(tol_kkt, viol)."""
        if viol <= self.tau * self._last_violation or viol <= self.tol_constraint:
            self.multipliers[:] = self._nu
            self._last_violation = viol
        else:
            self.rho *= self.rho_factor
            if self.rho > self.rho_max:
                return False
        self._omega = max(self.tol_kkt, viol)
        return True
