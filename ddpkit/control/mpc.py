"""Model predictive control around any solver of the DDP family.

Either :meth:`MPC.step` (a budgeted solve per control step, warm-started from the shifted
previous solution), or the real-time iteration: :meth:`MPC.prepare` before the measurement
arrives, then :meth:`MPC.feedback` once it is there. Nothing is reallocated per step.

Both watch for the failure a linear policy hides: a plan that no longer matches the
measurement (after a push, say) extrapolated to absurd controls. Such steps re-solve from
the measurement and are flagged in :attr:`StepStats.status`; no control they return is
ever non-finite.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ddpkit.problem import ShootingProblem
from ddpkit.solvers.ddp import FDDP, SolverDDPFamily
from ddpkit.solvers.forward import forward_pass
from ddpkit.solvers.result import SolverResult
from ddpkit.policy import control_law

TAILS = ("repeat", "zero")
STATE_SHIFTS = ("shift", "rollout")
#: :attr:`StepStats.status` values: the step ran as planned; the plan did not fit the
#: measurement and was re-solved from it; even that failed (the last finite control).
OK, RECOVERED, FALLBACK = "ok", "recovered", "fallback"


@dataclass
class StepStats:
    """One control step: solver iterations, wall time (s), converged flag, predicted cost,
    and ``status``, which says whether the control can be trusted.

    ``status`` is "ok" for a step that ran as planned, "recovered" when the plan no longer
    matched the measurement (or its policy was not finite) and the controller re-solved
    from the measurement within its budget, "fallback" when that failed too and the last
    finite control was returned. A flagged step is never ``converged``, so a monitor that
    reads ``converged`` alone cannot mistake a diverging controller for a working one.
    """

    iterations: int
    time: float
    converged: bool
    cost: float
    status: str = OK

    @property
    def flagged(self) -> bool:
        """Whether the step needed a recovery or a fallback (status other than "ok")."""
        return self.status != OK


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
    trust_radius: how far (tangent max-norm, each component divided by ``state_scale``)
        a measurement may lie from the prepared first state before :meth:`feedback`
        stops trusting the linear policy there and re-solves; None: no distance test.
    state_scale: the tangent components' scales for ``trust_radius`` (default ones).
    control_limit: the largest |u| entry :meth:`feedback` trusts from the linear policy
        of a solver without bounds (box solvers clamp instead); None: no magnitude test.
    solver_options: keyword options for the solver class.

    Divergence and recovery. A linear policy extrapolates: after a large push the
    real-time iteration's ``u_bar_0 + k_0 + K_0 (x ⊖ x_bar_0)`` can ask for absurd forces,
    and if the plan is never moved back to the measurement it drifts away while every
    step still looks converged. So each step checks that its plan fits the measurement,
    and recovers with a budgeted solve (``maxiter``, ``time_budget``) from the measurement
    when it does not:

    - :meth:`feedback` distrusts the prepared policy when the preparation left none (a
      failed backward pass), when the control it gives is not finite or beyond
      ``control_limit``, or when the measurement is beyond ``trust_radius``; it then
      solves from the measurement, warm-started from the cheapest rollout from it (of
      the policy, of the plan's controls open loop, of the default controls).
    - :meth:`prepare` re-solves from the model's prediction of the measured state under
      the applied control when neither the full policy step nor the line search can move
      the plan to the last measurement (the plan would otherwise be kept and drift).
    - :meth:`step` restarts cold when the warm start diverges from the measurement.

    Such steps are flagged in :attr:`StepStats.status` ("recovered") and are not
    ``converged``. If every solve fails, or a control is still not finite, the step
    returns the last finite control (clamped into the bounds for box solvers) with status
    "fallback": no control out of :meth:`step` or :meth:`feedback` is ever non-finite.

    Budget. A step runs at most ``maxiter`` iterations (linearisation, backward pass, line
    search). With a multiple-shooting solver and ``states="shift"`` the iterate reached by
    the last of them is not linearised again (Crocoddyl's count; the next warm start does
    not roll a policy out), so such a step is ``converged`` only when an iterate within
    the budget passed the stop test, and the stored gains are those of the plan's last
    linearisation.
    """

    def __init__(self, problem: ShootingProblem, solver=FDDP, *, maxiter: int = 10,
                 time_budget: float | None = None, tail="repeat", states: str = "shift",
                 shift: bool = True, warm_start: bool = True, initial_maxiter: int = 200,
                 trust_radius: float | None = None, state_scale=None,
                 control_limit: float | None = None,
                 solver_options: dict | None = None) -> None:
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected a ShootingProblem, got {type(problem).__name__}")
        if not problem.uniform_nu:
            raise ValueError("problem: the MPC shifts controls from node to node, so every "
                             f"node needs the same nu; got nus {sorted(set(problem.nus))}")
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
        for name, value in (("trust_radius", trust_radius), ("control_limit", control_limit)):
            if value is not None and not (isinstance(value, (int, float))
                                          and not isinstance(value, bool) and value > 0
                                          and np.isfinite(value)):
                raise ValueError(f"{name}: expected a positive number or None, got {value!r}")
        scale = np.ones(problem.ndx) if state_scale is None else np.array(state_scale,
                                                                          dtype=float)
        if scale.shape != (problem.ndx,) or not (np.isfinite(scale).all()
                                                 and (scale > 0).all()):
            raise ValueError(f"state_scale: expected {problem.ndx} positive finite scales, "
                             f"got {state_scale!r}")
        self.problem = problem
        self.maxiter, self.time_budget = int(maxiter), time_budget
        self.initial_maxiter = int(initial_maxiter)
        self.tail, self.states = tail, states
        self.shift, self.warm_start = bool(shift), bool(warm_start)
        self.trust_radius = None if trust_radius is None else float(trust_radius)
        self.control_limit = None if control_limit is None else float(control_limit)
        self._inv_scale = 1.0 / scale
        self.xs = np.zeros((problem.N + 1, problem.nx))
        self.us = np.zeros((problem.N, problem.nu))
        self.K = np.zeros((problem.N, problem.nu, problem.ndx))
        self._k = np.zeros((problem.N, problem.nu))  # the prepared feedforward steps
        self._xs_next = np.zeros_like(self.xs)
        self._us_next = np.zeros_like(self.us)
        self._no_k = np.zeros((problem.N, problem.nu))
        self._no_K = np.zeros_like(self.K)
        self._xs_try, self._us_try = np.zeros_like(self.xs), np.zeros_like(self.us)
        self._u_last = np.zeros(problem.nu)  # the last control returned (always finite)
        self._dx = np.zeros(problem.ndx)
        self._model_data = problem.running_models[0].create_data()  # for predictions
        self._initialised = False  # a plan is stored
        self._measured = None  # the last measurement given to feedback()
        self._prepared = False  # a policy from prepare() matches the stored plan
        self._direction = False  # the prepared (k, K) come from a successful backward pass
        self._mu = self.solver.mu0  # the real-time iteration's regularisation
        #: Statistics of the last control step (or preparation).
        self.last_stats: StepStats | None = None
        #: Seconds spent in the last call of :meth:`feedback`.
        self.feedback_latency = 0.0

    # -- receding horizon ---------------------------------------------------------------

    def reset(self, xs=None, us=None) -> None:
        """Forget the previous solution: the next step starts from the guess ``us`` (with
        ``xs``, default their rollout), or from the problem's default one."""
        self._initialised = self._prepared = self._direction = False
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
        xs, us, K, k = self.xs, self.us, self.K, self._k
        us[:-1] = us[1:].copy()
        xs[:-1] = xs[1:].copy()
        K[:-1] = K[1:].copy()
        k[:-1] = k[1:].copy()
        if callable(self.tail):
            us[-1] = self.problem.check_us(np.reshape(self.tail(xs[-1]), (1, -1)), "tail")[0]
        elif self.tail == "zero":
            us[-1] = 0.0
        model, data = self.problem.running_models[-1], self.problem.running_datas[-1]
        model.calc(data, xs[-2], us[-1])
        xs[-1] = data.xnext
        if self.solver.handles_constraints:
            self.solver.shift_multipliers()

    def step(self, x) -> np.ndarray:
        """Solve from the measured state ``x`` within the budget; return the control
        u = ū_0 + K_0 (x ⊖ x̄_0) (clamped like the forward pass for box solvers).

        A warm start that diverges from ``x`` is replaced by a cold start (status
        "recovered"); if both fail the last finite control is returned ("fallback")."""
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
        # The last iterate's policy feeds only a closed-loop rollout of the next guess.
        result, cold = self._solve(init_xs, init_us, policy=self.states == "rollout"
                                   or not solver.multiple_shooting)
        self._measured = None  # the plan has moved to x: no feedback measurement to replay
        if result is None:
            self._initialised = False  # no plan left: the next step starts cold
            return self._fallback(StepStats(0, 0.0, False, np.inf, FALLBACK))
        status = RECOVERED if cold else OK
        self.last_stats = StepStats(result.iterations, result.solve_time,
                                    bool(result.converged and not cold), result.cost, status)
        u = self._plan_control(problem.x0)
        self._shift()
        return u

    def _solve(self, init_xs, init_us, policy: bool = True) -> tuple[SolverResult | None,
                                                                     bool]:
        """A budgeted solve from problem.x0 and the guess, stored as the plan: (result,
        whether the guess diverged and a cold start replaced it); (None, True) if the cold
        start failed too or left non-finite numbers (then the plan is left alone).
        ``policy=False``: the plan's own k, K are not needed, so a solve that spends its
        budget skips the linearisation of its last iterate (``check_last=False``)."""
        solver, cold = self.solver, False
        if init_xs is not None and not solver.multiple_shooting:
            init_xs = None  # single shooting starts from the rollout of the controls
        # A constrained solver keeps its (shifted) multipliers and penalty: a budgeted
        # solve from zero multipliers would hardly see the constraints.
        warm = ({"init_multipliers": "current"} if solver.handles_constraints
                else {"check_last": policy})
        try:
            result = solver.solve(init_xs=init_xs, init_us=init_us, maxiter=self.maxiter,
                                  time_limit=self.time_budget, **warm)
        except ValueError:  # the warm start diverged from this state: start cold
            cold = True
            try:
                result = solver.solve(maxiter=self.maxiter, time_limit=self.time_budget,
                                      **warm)
            except ValueError:
                return None, True
        if not all(np.isfinite(a).all() for a in (result.xs, result.us, result.k, result.K)):
            return None, True
        self.xs[:], self.us[:], self.K[:], self._k[:] = result.xs, result.us, result.K, result.k
        self._initialised = True
        return result, cold

    def _plan_control(self, x) -> np.ndarray:
        """u = ū_0 + K_0 (x ⊖ x̄_0) of the stored plan (clamped for box solvers), or the
        fallback if that is not finite."""
        problem = self.problem
        u = np.empty(problem.nu)
        dx = self._deviation(x)
        if not control_law(self.us[0], self._no_k[0], self.K[0], dx, 1.0, problem.u_lb[0],
                           problem.u_ub[0], self.solver.box, u):
            self.last_stats.converged, self.last_stats.status = False, FALLBACK
            return self._fallback(self.last_stats)
        self._u_last[:] = u
        return u

    def _deviation(self, x: np.ndarray) -> np.ndarray:
        """x ⊖ x̄_0, the measurement's offset from the plan's first state (into a buffer:
        the batch form, without a point's concatenation of its q and v parts)."""
        self.problem.state.diff_batch(self.xs[0], x[None], self._dx[None])
        return self._dx

    def _fallback(self, stats: StepStats) -> np.ndarray:
        """The last finite control, clamped into the first node's bounds for box solvers,
        with ``stats`` (flagged "fallback") as the step's statistics."""
        stats.converged, stats.status = False, FALLBACK
        self.last_stats = stats
        u = self._u_last.copy()
        if self.solver.box:
            np.clip(u, self.problem.u_lb[0], self.problem.u_ub[0], out=u)
        return u

    def _closed_loop_guess(self) -> tuple[np.ndarray, np.ndarray]:
        """The shifted policy rolled out from problem.x0 (the shifted open-loop plan if that
        rollout leaves the finite numbers)."""
        cost = forward_pass(self.problem, self.xs, self.us, self._no_k, self.K, 0.0,
                            self._xs_next, self._us_next, clamp=self.solver.box)
        if np.isfinite(cost):
            return self._xs_next, self._us_next
        return None, self.us

    def _recovery_guess(self, full_step: bool = False) -> tuple[np.ndarray | None,
                                                                np.ndarray]:
        """The warm start of a recovery from problem.x0: the cheapest of the rollouts from
        it of the plan's policy (its full step if ``full_step``, else its feedback alone),
        of the plan's controls open loop and of the problem's default controls. Far from
        the plan a linear policy may extrapolate worse than either, and a budgeted solve
        is only as good as its start; (None, plan controls) if all three diverge."""
        problem, clamp = self.problem, self.solver.box
        best, trial = (self._xs_next, self._us_next), (self._xs_try, self._us_try)
        k, alpha = (self._k, 1.0) if full_step else (self._no_k, 0.0)
        lowest = forward_pass(problem, self.xs, self.us, k, self.K, alpha, *best,
                              clamp=clamp)
        for us in (self.us, problem.initial_us()):
            cost = forward_pass(problem, self.xs, us, self._no_k, self._no_K, 0.0, *trial,
                                clamp=clamp)
            if cost < lowest:
                lowest, best, trial = cost, trial, best
        return best if np.isfinite(lowest) else (None, self.us)

    # -- real-time iteration ------------------------------------------------------------

    def prepare(self, x_predicted=None) -> None:
        """The preparation phase of a real-time iteration, before the measurement: take the
        full step of the last policy from the last measurement, shift, linearise and run the
        backward pass around the predicted state. The first call solves the problem from
        ``x_predicted`` (default: ``problem.x0``) to start from a converged solution.

        If the plan cannot be moved to the last measurement it is re-solved, within the
        budget, from the model's prediction of that measurement under the control applied
        (status "recovered"): a kept plan would drift away from the real system."""
        problem, solver = self.problem, self.solver
        start = time.perf_counter()
        iterations, status = 1, OK
        if not self._initialised:
            if x_predicted is not None:
                problem.x0 = x_predicted
            result = solver.solve(maxiter=self.initial_maxiter)
            self.xs[:], self.us[:] = result.xs, result.us
            self._initialised = True
        elif self._measured is not None:
            problem.x0 = self._measured
            if self._policy_step():
                self._shift()
            else:
                iterations, status = self._resolve_predicted()
        problem.x0 = self.xs[0]
        solver.linearize(self.xs, self.us)
        # A policy whose expected change is not finite predicts nothing: none at all.
        ok = solver.compute_direction(self._mu) and np.isfinite(solver.expected_change(1.0))
        self._mu = solver.mu if ok else solver.mu0
        self._direction = ok
        if ok:
            self._k[:], self.K[:] = solver.k, solver.K
        self._prepared = True
        cost = float(problem.costs.sum())
        self.last_stats = StepStats(iterations, time.perf_counter() - start,
                                    bool(ok and status == OK and np.isfinite(cost)), cost,
                                    status)

    def _resolve_predicted(self) -> tuple[int, str]:
        """Shift, then solve from the model's prediction f(x, u) of the last measurement x
        under the last control u returned (iterations, status); keep the shifted plan if
        the solve fails."""
        model, data = self.problem.running_models[0], self._model_data
        model.calc(data, self._measured, self._u_last)
        predicted = data.xnext.copy()
        self._shift()
        self._mu = self.solver.mu0  # a fresh plan: restart the regularisation schedule
        if not np.isfinite(predicted).all():
            return 1, FALLBACK
        self.problem.x0 = predicted
        result, _ = self._solve(*self._recovery_guess())
        return (1, FALLBACK) if result is None else (1 + result.iterations, RECOVERED)

    def _policy_step(self) -> bool:
        """Move the plan to the full step (alpha = 1) of the last policy from the measured x0;
        if it diverges or raises the cost more than tenfold, to the solver's line search
        from the linearised point (gaps refreshed for the moved x0). False if that fails
        too or there is no policy: the plan does not fit the measurement any more."""
        solver, problem = self.solver, self.problem
        if not self._direction:
            return False
        problem.calc(self.xs, self.us)
        before = solver.merit()  # the cost, with a constrained solver's penalty
        full = forward_pass(problem, self.xs, self.us, self._k, self.K, 1.0,
                            self._xs_next, self._us_next, clamp=solver.box)
        if np.isfinite(full):
            full = solver.merit()
        step_xs, step_us = self._xs_next, self._us_next
        solver.reset_mu(self._mu)  # the schedule restarts at each step (Delta = 1)
        if not (np.isfinite(full) and full <= 10.0 * max(before, 1e-12)):
            try:
                solver.refresh_gaps()
                alpha, _ = solver.line_search(before)
            except RuntimeError:  # the last solve ended on a failed backward pass
                alpha = 0.0
            if alpha == 0.0:
                self._mu = solver.increase_mu()
                return False
            step_xs, step_us = solver.xs_try, solver.us_try
        self._mu = solver.decrease_mu()
        self.xs[:], self.us[:] = step_xs, step_us
        return True

    def feedback(self, x) -> np.ndarray:
        """The feedback phase at the measured state ``x``: returns ``u = u_bar_0 + k_0 + K_0
        (x ⊖ x_bar_0)`` from the last :meth:`prepare`, clamped to the bounds for box solvers.

        If that policy is not to be trusted at ``x`` (no policy, a non-finite control, one
        beyond ``control_limit``, or ``x`` beyond ``trust_radius``), the control comes from
        a budgeted solve from ``x`` instead ("recovered" in :attr:`last_stats`), or is the
        last finite one ("fallback"): never a non-finite control.

        Raises RuntimeError without a preparation since the last :meth:`reset` or
        :meth:`step` (the policy would be another plan's)."""
        if not self._prepared:
            raise RuntimeError("feedback: call prepare() first (after creating the MPC, "
                               "reset() or step(), there is no prepared policy)")
        start = time.perf_counter()
        problem = self.problem
        x = problem.state.check(x, "x")
        u = np.empty(problem.nu)
        if self._trusted(x, u):
            self._u_last[:] = u
        else:
            u = self._recover(x, start)
        self._measured = x
        self.feedback_latency = time.perf_counter() - start
        return u

    def _trusted(self, x: np.ndarray, u: np.ndarray) -> bool:
        """Evaluate the prepared policy at ``x`` into ``u``; whether it may be applied."""
        problem = self.problem
        if not self._direction:
            return False
        dx = self._deviation(x)
        if (self.trust_radius is not None
                and not np.abs(dx * self._inv_scale).max() <= self.trust_radius):
            return False
        if not control_law(self.us[0], self._k[0], self.K[0], dx, 1.0, problem.u_lb[0],
                           problem.u_ub[0], self.solver.box, u):
            return False
        return self.control_limit is None or np.abs(u).max() <= self.control_limit

    def _recover(self, x: np.ndarray, start: float) -> np.ndarray:
        """Solve from the measurement ``x`` within the budget, warm-started from the
        prepared policy's rollout from it, and return that plan's control (the fallback if
        the solve fails); the new plan and its policy replace the prepared ones."""
        problem = self.problem
        prepared = self.last_stats
        problem.x0 = x
        result, _ = self._solve(*self._recovery_guess(self._direction))
        spent = time.perf_counter() - start + (prepared.time if prepared else 0.0)
        if result is None:
            self._direction = False  # the next preparation re-solves
            return self._fallback(StepStats(1, spent, False, np.inf, FALLBACK))
        self._direction = True  # the solve's last policy belongs to the stored plan
        self._mu = self.solver.mu0
        self.last_stats = StepStats(1 + result.iterations, spent, False, result.cost,
                                    RECOVERED)
        return self._plan_control(x)
