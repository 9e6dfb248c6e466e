"""Model predictive control around any solver of the DDP family.

Either :meth:`MPC.step` (a budgeted solve per control step, warm-started from the shifted
previous solution), or the real-time iteration: :meth:`MPC.prepare` before the measurement
arrives, then :meth:`MPC.feedback` once it is there. Nothing is reallocated per step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ddpkit.problem import ShootingProblem
from ddpkit.solvers.ddp import FDDP, SolverDDPFamily
from ddpkit.solvers.forward import forward_pass
from ddpkit.policy import apply_policy, control_law

TAILS = ("repeat", "zero")
STATE_SHIFTS = ("shift", "rollout")


@dataclass
class StepStats:
    """One control step: solver iterations, wall time (s), converged flag, predicted cost."""

    iterations: int
    time: float
    converged: bool
    cost: float


class MPC:
    """Receding-horizon controller on ``problem`` (its x0 is moved to each measurement).

    Parameters
    ----------
    problem: the horizon's ShootingProblem, reused at every step.
    solver: a solver class of the family (default FDDP) or an instance bound to ``problem``.
    maxiter: iteration budget per control step.
    time_budget: wall-time budget per control step in seconds (None: no limit).
    tail: the control of the new last node after a shift: "repeat" the last control,
        "zero", or a callable ``policy(x) -> u`` evaluated at the last predicted state.
    states: "shift" the predicted states with the controls (the start of multiple-shooting
        solvers, the measured state first), or "rollout" the shifted policy
        ``u_k + K_k (x ⊖ x_k)`` in closed loop from the measured state (always done for
        single-shooting solvers: an open-loop rollout of an unstable system would diverge).
    shift: False keeps the horizon in place (a static problem: each step iterates on the
        same problem, as a check of the real-time iteration's contraction).
    warm_start: False solves every step from the problem's default guess (cold start).
    initial_maxiter: iterations of the first solve of a real-time-iteration run, which
        starts it from a converged solution.
    solver_options: keyword options for the solver class.
    """

    def __init__(self, problem: ShootingProblem, solver=FDDP, *, maxiter: int = 10,
                 time_budget: float | None = None, tail="repeat", states: str = "shift",
                 shift: bool = True, warm_start: bool = True, initial_maxiter: int = 200,
                 solver_options: dict | None = None) -> None:
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected a ShootingProblem, got {type(problem).__name__}")
        if isinstance(solver, SolverDDPFamily):
            if solver.problem is not problem:
                raise ValueError("solver: the solver instance is bound to another problem")
            self.solver = solver
        elif isinstance(solver, type) and issubclass(solver, SolverDDPFamily):
            self.solver = solver(problem, **(solver_options or {}))
        else:
            raise ValueError(f"solver: expected a DDP-family solver class or instance, got "
                             f"{solver!r}")
        if isinstance(maxiter, bool) or int(maxiter) != maxiter or maxiter < 1:
            raise ValueError(f"maxiter: expected a positive integer, got {maxiter!r}")
        if time_budget is not None and not time_budget > 0:
            raise ValueError(f"time_budget: expected a positive number of seconds, got "
                             f"{time_budget!r}")
        if not callable(tail) and tail not in TAILS:
            raise ValueError(f"tail: expected one of {TAILS} or a callable policy, got {tail!r}")
        if states not in STATE_SHIFTS:
            raise ValueError(f"states: expected one of {STATE_SHIFTS}, got {states!r}")
        self.problem = problem
        self.maxiter, self.time_budget = int(maxiter), time_budget
        self.initial_maxiter = int(initial_maxiter)
        self.tail, self.states = tail, states
        self.shift, self.warm_start = bool(shift), bool(warm_start)
        self.xs = np.zeros((problem.N + 1, problem.nx))
        self.us = np.zeros((problem.N, problem.nu))
        self.K = np.zeros((problem.N, problem.nu, problem.ndx))
        self._xs_next = np.zeros_like(self.xs)
        self._us_next = np.zeros_like(self.us)
        self._no_k = np.zeros((problem.N, problem.nu))
        self._initialised = False  # a plan is stored
        self._measured = None  # the last measurement given to feedback()
        self._prepared = False  # a policy from prepare() matches the stored plan
        self._mu = self.solver.mu0  # the real-time iteration's regularisation
        #: Statistics of the last control step (or preparation).
        self.last_stats: StepStats | None = None
        #: Seconds spent in the last call of :meth:`feedback`.
        self.feedback_latency = 0.0

    # -- receding horizon ---------------------------------------------------------------

    def reset(self, xs=None, us=None) -> None:
        """Forget the previous solution: the next step starts from the guess ``us`` (with
        ``xs``, default their rollout), or from the problem's default one."""
        self._initialised = self._prepared = False
        self._measured = None
        if us is not None:
            self.us[:] = self.problem.check_us(us, "us")
            self.xs[:] = (self.problem.check_xs(xs, "xs") if xs is not None
                          else self.problem.rollout(self.us))
            self._initialised = True

    def _shift(self) -> None:
        """Advance the stored solution by one node (the warm start of the next step)."""
        if not self.shift:
            return
        xs, us, K = self.xs, self.us, self.K
        us[:-1] = us[1:].copy()
        xs[:-1] = xs[1:].copy()
        K[:-1] = K[1:].copy()
        if callable(self.tail):
            us[-1] = self.problem.check_us(np.reshape(self.tail(xs[-1]), (1, -1)), "tail")[0]
        elif self.tail == "zero":
            us[-1] = 0.0
        model, data = self.problem.running_models[-1], self.problem.running_datas[-1]
        model.calc(data, xs[-2], us[-1])
        xs[-1] = data.xnext

    def step(self, x) -> np.ndarray:
        """Solve from the measured state ``x`` within the budget; return the control
        u = ū_0 + K_0 (x ⊖ x̄_0) (clamped like the forward pass for box solvers)."""
        problem, solver = self.problem, self.solver
        self._prepared = False  # the plan moves on: a prepared policy no longer fits it
        problem.x0 = x
        init_xs, init_us = None, None
        if self._initialised and self.warm_start:
            init_xs, init_us = self.xs, self.us
            if self.states == "rollout" or not solver.multiple_shooting:
                init_xs, init_us = self._closed_loop_guess()
            else:
                self.xs[0] = problem.x0
        try:
            result = solver.solve(init_xs=init_xs, init_us=init_us, maxiter=self.maxiter,
                                  time_limit=self.time_budget)
        except ValueError:  # the warm start diverged from this state: start cold
            result = solver.solve(maxiter=self.maxiter, time_limit=self.time_budget)
        self.xs[:], self.us[:], self.K[:] = result.xs, result.us, result.K
        self._initialised = True
        self.last_stats = StepStats(result.iterations, result.solve_time, result.converged,
                                    result.cost)
        bounds = (problem.u_lb[0], problem.u_ub[0]) if solver.box else None
        u = apply_policy(problem.state, problem.x0, result.xs[0], result.us[0], None,
                         result.K[0], bounds=bounds)
        self._shift()
        return u

    def _closed_loop_guess(self) -> tuple[np.ndarray, np.ndarray]:
        """The shifted policy rolled out from problem.x0 (the shifted open-loop plan if that
        rollout leaves the finite numbers)."""
        cost = forward_pass(self.problem, self.xs, self.us, self._no_k, self.K, 0.0,
                            self._xs_next, self._us_next, clamp=self.solver.box)
        if np.isfinite(cost):
            return self._xs_next, self._us_next
        return None, self.us

    # -- real-time iteration ------------------------------------------------------------

    def prepare(self, x_predicted=None) -> None:
        """The preparation phase of a real-time iteration, before the measurement: take the
        full step of the last policy from the last measurement, shift, linearise and run the
        backward pass around the predicted state. The first call solves the problem from
        ``x_predicted`` (default: ``problem.x0``) to start from a converged solution."""
        problem, solver = self.problem, self.solver
        start = time.perf_counter()
        if not self._initialised:
            if x_predicted is not None:
                problem.x0 = x_predicted
            result = solver.solve(maxiter=self.initial_maxiter)
            self.xs[:], self.us[:] = result.xs, result.us
            self._initialised = True
        elif self._measured is not None:
            problem.x0 = self._measured
            self._policy_step()
            self._shift()
        problem.x0 = self.xs[0]
        solver.linearize(self.xs, self.us)
        ok = solver.compute_direction(self._mu)
        self._mu = solver.mu if ok else solver.mu0
        self._prepared = True
        self.last_stats = StepStats(1, time.perf_counter() - start, ok,
                                    float(problem.costs.sum()))

    def _policy_step(self) -> None:
        """Move the plan to the full step (alpha = 1) of the last policy from the measured x0;
        if it diverges or raises the cost more than tenfold, to the solver's line search
        from the linearised point (gaps refreshed for the moved x0); if that fails too,
        keep the plan."""
        solver, problem = self.solver, self.problem
        before = problem.calc(self.xs, self.us)
        full = forward_pass(problem, self.xs, self.us, solver.k, solver.K, 1.0,
                            self._xs_next, self._us_next, clamp=solver.box)
        step_xs, step_us = self._xs_next, self._us_next
        solver.reset_mu(self._mu)  # the schedule restarts at each step (Delta = 1)
        if not (np.isfinite(full) and full <= 10.0 * max(before, 1e-12)):
            solver.refresh_gaps()
            alpha, _ = solver.line_search(before)
            if alpha == 0.0:  # keep the trajectory, prepare the next step more cautiously
                self._mu = solver.increase_mu()
                return
            step_xs, step_us = solver.xs_try, solver.us_try
        self._mu = solver.decrease_mu()
        self.xs[:], self.us[:] = step_xs, step_us

    def feedback(self, x) -> np.ndarray:
        """The feedback phase at the measured state ``x``: returns ``u = u_bar_0 + k_0 + K_0
        (x ⊖ x_bar_0)`` from the last :meth:`prepare`, clamped to the bounds for box solvers.

        Raises RuntimeError without a preparation since the last :meth:`reset` or
        :meth:`step` (the policy would be another plan's)."""
        if not self._prepared:
            raise RuntimeError("feedback: call prepare() first (after creating the MPC, "
                               "reset() or step(), there is no prepared policy)")
        start = time.perf_counter()
        problem, solver = self.problem, self.solver
        x = problem.state.check(x, "x")
        u = np.empty(problem.nu)
        dx = problem.state.diff(self.xs[0], x)
        if not control_law(self.us[0], solver.k[0], solver.K[0], dx, 1.0, problem.u_lb[0],
                           problem.u_ub[0], solver.box, u):
            u[:] = self.us[0]  # a failed preparation: fall back to the plan
            if solver.box:
                np.clip(u, problem.u_lb[0], problem.u_ub[0], out=u)
        self._measured = x
        self.feedback_latency = time.perf_counter() - start
        return u
