"""The DDP-family main loop: derivatives, backward pass, line search, regularisation.

One loop and one backward pass serve every solver; a solver class only sets the class
attributes ``exact_hessian``, ``multiple_shooting`` and ``box``:

| class     | Hessian        | shooting | controls |
|-----------|----------------|----------|----------|
| ILQR      | Gauss-Newton   | single   | free     |
| DDP       | exact          | single   | free     |
| FDDP      | Gauss-Newton   | multiple | free     |
| BoxDDP    | Gauss-Newton   | single   | box      |
| BoxFDDP   | Gauss-Newton   | multiple | box      |
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from ddpkit._checks import as_count, as_number
from ddpkit.problem import ShootingProblem
from ddpkit.solvers import kernels, kkt
from ddpkit.solvers.backward import BackwardPass
from ddpkit.solvers.forward import forward_pass
from ddpkit.solvers.result import History, SolverResult

_EMPTY = np.empty((0, 0))
_EPS = float(np.finfo(float).eps)


def _read_only(array: np.ndarray) -> np.ndarray:
    """A read-only view of ``array``."""
    view = array.view()
    view.flags.writeable = False
    return view


class SolverDDPFamily:
    """Shared machinery of ILQR, DDP, FDDP, BoxDDP and BoxFDDP on ``problem``.

    Keyword options:

    - ``tol_grad`` (1e-6), ``tol_kkt`` (1e-4) and ``tol_stop`` (1e-9): converged when,
      with the gaps closed, ||Qu||_inf <= tol_grad, the KKT residual ``kkt``
      (:meth:`kkt_norm`, the Lagrangian's control gradient; for box solvers both
      projected, ||u - clip(u - g)||_inf) <= tol_kkt * s, and ``stop`` <= tol_stop *
      max(1, |cost|). ``s = max(1, max |lam|)`` is the size of the dynamics' multipliers
      (IPOPT's scaling of dual infeasibility: with weights of 1e8, as in the gait
      problems, the KKT residual bottoms out at rounding far above 1e-4). ``stop`` =
      |d1 + d2/2| is the expected change of a full step (Crocoddyl's th_stop measure): it
      keeps badly scaled problems (tiny weights, hence tiny gradients) from stopping
      early. Qu alone is not enough: it is the gradient through the feedback gains, and
      on an unstable system (the Panda's arm, a double pendulum) ||Qu|| = 1e-8 can sit
      beside a KKT residual of 1e-4 to 1 at an iterate that more iterations still
      improve; the KKT residual carries those gains' terms Kᵀ Qu, amplified along the
      horizon, hence its own, larger tolerance.
    - ``tol_cost`` (1e-12): stop, NOT converged, when an accepted step changes the cost by
      less than ``tol_cost * max(1, |cost|)`` and the KKT residual by less than a factor
      0.9 while the first-order test above fails (a stall: the status says so); 0
      disables this test. Near a Gauss-Newton solution the cost changes by the square of
      the gradient: the cost alone would stop runs whose KKT residual still falls.
    - ``tol_gap`` (1e-9): the largest gap entry that counts as a closed gap.
    - ``regularisation`` ("state"): Tassa's V'xx + mu I, or "control" for Quu + mu I.
    - ``mu0`` (``mu_min``), ``mu_min`` (1e-9), ``mu_max`` (1e10), ``Delta0`` (2): the
      quadratic schedule of Tassa 2012 (:meth:`increase_mu`, :meth:`decrease_mu`) with
      ``mu_min`` a floor that mu never goes below (Crocoddyl's 1e-9), and
      ``alpha_small`` (0.01): an accepted step of alpha <= alpha_small raises mu as a
      failure would (as Crocoddyl does below its th_stepinc), so that a run of tiny steps,
      the sign of a poor quadratic model, cannot go on with mu stuck at its floor.
    - ``alphas`` (1, 1/2, ..., 2^-10): the backtracking steps.
    - ``z_min``, ``z_max`` (0.1, 10): a step is accepted when the ratio z of actual to
      expected decrease lies strictly between them. When the model predicts an increase
      (closing gaps may cost), a step is accepted if the actual increase is at most
      ``z_increase`` (2) times the predicted one.
    - ``box_bounds`` ("active"): which controls the box solvers' backward pass bounds, see
      :meth:`step_bounds`.
    - ``verbose`` (False): print one row per iteration.

    :meth:`solve` loops over the public steps (Crocoddyl's calcDiff / computeDirection /
    tryStep), which MPC and benchmarks also call directly: :meth:`linearize`,
    :meth:`compute_direction`, :meth:`try_step` or :meth:`line_search`, then
    :meth:`decrease_mu` after a step or :meth:`increase_mu` after a failure.
    """

    exact_hessian = False
    multiple_shooting = False
    box = False
    #: Whether the solver meets the nodes' constraints (``AugLagDDP``); the others
    #: ignore them, with a warning when the solver is made.
    handles_constraints = False

    def __init__(self, problem: ShootingProblem, *, tol_grad: float = 1e-6,
                 tol_kkt: float = 1e-4, tol_cost: float = 1e-12, tol_stop: float = 1e-9, tol_gap: float = 1e-9,
                 regularisation: str = "state", mu0: float | None = None,
                 mu_min: float = 1e-9, mu_max: float = 1e10, Delta0: float = 2.0,
                 alphas=None, alpha_small: float = 0.01, z_min: float = 0.1,
                 z_max: float = 10.0, z_increase: float = 2.0, box_bounds: str = "active",
                 verbose: bool = False) -> None:
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected a ShootingProblem, got {type(problem).__name__}")
        self.problem = problem
        if problem.has_constraints and not self.handles_constraints:
            warnings.warn(f"constraints ignored: use ddpkit.AugLagDDP to meet them, "
                          f"{type(self).__name__} solves the problem without its nodes' "
                          "ConstraintSets", stacklevel=2)
        self.tol_grad = as_number(tol_grad, "tol_grad", strict=False)
        self.tol_kkt = as_number(tol_kkt, "tol_kkt", strict=False)
        self.tol_cost = as_number(tol_cost, "tol_cost", strict=False)
        self.tol_stop = as_number(tol_stop, "tol_stop", strict=False)
        self.tol_gap = as_number(tol_gap, "tol_gap", strict=False)
        self.mu_min = as_number(mu_min, "mu_min")
        self.mu0 = self.mu_min if mu0 is None else as_number(mu0, "mu0", strict=False)
        self.mu_max = as_number(mu_max, "mu_max")
        if self.mu_max < max(self.mu_min, self.mu0):
            raise ValueError(f"mu_max: expected at least mu_min and mu0, got {mu_max!r}")
        self.alpha_small = as_number(alpha_small, "alpha_small", strict=False)
        self.Delta0 = as_number(Delta0, "Delta0")
        if self.Delta0 <= 1:
            raise ValueError(f"Delta0: expected a factor greater than 1, got {Delta0!r}")
        self.alphas = (2.0 ** -np.arange(11) if alphas is None
                       else np.array([as_number(a, "alphas") for a in alphas]))
        if self.alphas.size == 0:
            raise ValueError("alphas: expected at least one step length, got none")
        self.z_min, self.z_max = float(z_min), float(z_max)
        if not 0 <= self.z_min < self.z_max:
            raise ValueError(f"z_min, z_max: expected 0 <= z_min < z_max, got {z_min}, {z_max}")
        self.z_increase = as_number(z_increase, "z_increase")
        if box_bounds not in ("active", "all"):
            raise ValueError(f"box_bounds: expected 'active' or 'all', got {box_bounds!r}")
        self.box_bounds = box_bounds
        self.verbose = bool(verbose)
        self.backward = BackwardPass(problem.N, problem.ndx, problem.nu, regularisation)
        self._xs_try = np.zeros((problem.N + 1, problem.nx))
        self._us_try = np.zeros((problem.N, problem.nu))
        # The adjoint recursion's multipliers and control gradient, and no constraint rows:
        # the family's KKT residual ignores the nodes' constraints, as its solvers do.
        N, ndx, nu = problem.N, problem.ndx, problem.nu
        self._lam, self._grad_L = np.zeros((N + 1, ndx)), np.zeros((N, nu))
        self._no_rows = (np.zeros((N + 1, 0, ndx)), np.zeros((N, 0, nu)), np.zeros((N + 1, 0)))
        self._scale = 1.0
        # The expected change d0 + alpha d1 + alpha^2 d2 / 2 of try_step, and (d1, d2) of
        # the step that closes a fraction alpha of the gaps (multiple shooting's).
        self._d0 = self._d1 = self._d2 = 0.0
        self._d_closing = (0.0, 0.0)
        self._k, self._K = _read_only(self.backward.k), _read_only(self.backward.K)
        #: The regularisation and its schedule's factor (Tassa 2012), see increase_mu.
        self.mu, self.Delta = self.mu0, 1.0
        # The linearised point, its gaps (None when closed or single shooting) and their
        # largest entry, and whether compute_direction left a policy for it.
        self._xs = self._us = self._gaps = None
        self._gap_norm = 0.0
        # Single shooting's own iterate when it is a rollout from x0 (the rollout of the
        # guess, an accepted rollout step): its gaps are known to vanish, not computed.
        self._rollout = None
        self._partial = False  # whether the last accepted step kept a part of the gaps
        self._direction = self._finite = False

    # -- the pieces of one iteration that the configuration selects ---------------------

    def initial_guess(self, init_xs, init_us) -> tuple[np.ndarray, np.ndarray]:
        """Checked copies (xs, us) of the guess; controls default to ``problem.initial_us()``
        (clipped into the box for box solvers). Every solver starts from ``init_xs`` when
        given, feasible or not; without it multiple shooting starts from
        ``problem.initial_xs(us)`` and single shooting from the rollout of us."""
        problem = self.problem
        us = problem.initial_us() if init_us is None else problem.check_us(init_us, "init_us")
        if self.box:
            us = np.clip(us, problem.u_lb, problem.u_ub)
        if init_xs is not None:
            return problem.check_xs(init_xs, "init_xs").copy(), us.copy()
        if self.multiple_shooting:
            return problem.initial_xs(us), us.copy()
        return problem.rollout(us), us.copy()

    def _hessian_terms(self, xs, us):
        """The backward pass's callback for lambda·f_xx etc. (None: Gauss-Newton)."""
        if not self.exact_hessian:
            return None
        problem = self.problem
        # Each run's terms at once (what does not depend on lam), then node by node.
        node_terms, runs = [None] * problem.N, []
        for model, a, b, stack in problem.runs:
            run = (a, model.nu, model.second_order_batch(stack, xs[a:b], us[a:b, :model.nu]))
            node_terms[a:b] = [run] * (b - a)
            runs.append(run)
        terminal = problem.terminal_model.second_order_batch(problem.terminal_stack,
                                                             xs[-1:], None)

        def terms(t, lam):
            if t == problem.N:
                return terminal(0, None)
            a, m, run_terms = node_terms[t]
            Hxx, Hux, Huu = run_terms(t - a, lam)
            if m == problem.nu:
                return Hxx, Hux, Huu
            Hux_p, Huu_p = np.zeros((problem.nu, problem.ndx)), np.zeros((problem.nu,) * 2)
            Hux_p[:m], Huu_p[:m, :m] = Hux, Huu  # none on the padding
            return Hxx, Hux_p, Huu_p

        terms.linear = _linear_terms(runs, terminal, problem)  # then one compiled sweep
        return terms

    def step_bounds(self, us: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounds (lower, upper) of the control step k in the backward pass at controls
        ``us`` (None without a box).

        "all" (Tassa, Mansard, Todorov 2014; Crocoddyl): k_k in [u_lb - u_k, u_ub - u_k].
        "active" (default): only the controls at a bound are bounded; the forward pass
        clamps the applied u + alpha k + K dx. Away from the bounds the feedback K dx
        cancels much of k, so a box on k would forbid steps well inside the limits.
        """
        if not self.box:
            return None
        lower, upper = self.problem.u_lb - us, self.problem.u_ub - us
        if self.box_bounds == "active":
            at_bound = (lower >= 0.0) | (upper <= 0.0)
            lower = np.where(at_bound, lower, -np.inf)
            upper = np.where(at_bound, upper, np.inf)
        return lower, upper

    def _expected_terms(self, gaps) -> None:
        """The expected changes: d0, d1, d2 of :meth:`try_step` (:meth:`expected_change`)
        and, with gaps, (d1, d2) of the step closing a fraction alpha of them.

        Without gaps, Tassa's d1 = sum k'Qu, d2 = sum k'Quu k, d0 = 0. With gaps, along the
        linearised rollout dx_{k+1} = Fx dx_k + Fu du_k + b gap_{k+1}, du_k = a k_k +
        K_k dx_k, dx_0 = b gap_0, the cost's quadratic model is
            q(a, b) = a g_k + b g_g + (a^2 H_kk + 2 a b H_kg + b^2 H_gg) / 2
        (:func:`kernels.expected_terms` gives g and H at (a, b) = (1, 1), (1, 0), (0, 1)).
        Multiple shooting closes a fraction alpha of every gap: q(alpha, alpha). Single
        shooting closes them all at any alpha (its rollout starts at x0): q(alpha, 1).
        """
        bp, p = self.backward, self.problem
        self._d0, self._d1, self._d2 = 0.0, bp.d1, bp.d2
        if gaps is None:
            return
        terms = (p.Fx, p.Fu, p.Lx, p.Lu, p.Lxx, p.Lxu, p.Luu)
        d1, d2 = (float(d) for d in kernels.expected_terms(*terms, bp.k, bp.K, gaps))
        self._d_closing = (d1, d2)
        if self.multiple_shooting:
            self._d1, self._d2 = d1, d2
            return
        g_k, H_kk = (float(d) for d in kernels.expected_terms(
            *terms, bp.k, bp.K, np.zeros_like(gaps)))
        g_g, H_gg = (float(d) for d in kernels.expected_terms(
            *terms, np.zeros_like(bp.k), bp.K, gaps))
        H_kg = 0.5 * (d2 - H_kk - H_gg)
        self._d0, self._d1, self._d2 = g_g + 0.5 * H_gg, g_k + H_kg, H_kk

    def merit(self) -> float:
        """What :meth:`line_search` compares trial costs with, at the problem's last
        evaluation: its total cost (a constrained solver adds its penalty)."""
        return float(self.problem.costs.sum())

    def expected_change(self, alpha: float) -> float:
        """Model prediction of cost(alpha) - cost of :meth:`try_step`: d0 + alpha d1 +
        alpha^2 d2 / 2, where d0, the change of closing every gap, is 0 but for single
        shooting from an infeasible point."""
        return self._d0 + alpha * self._d1 + 0.5 * alpha * alpha * self._d2

    def accept(self, dV: float, dV_exp: float, cost: float) -> bool:
        """Whether a step of actual change ``dV`` and predicted change ``dV_exp`` from
        ``cost`` passes the ratio test (``z_min``, ``z_max``, ``z_increase``); below the
        cost's rounding level any step that does not raise the cost passes."""
        if not np.isfinite(dV):
            return False
        noise = 64 * _EPS * max(1.0, abs(cost))  # the sum's rounding
        if abs(dV_exp) <= noise:
            return dV <= noise
        if dV_exp > 0:
            return dV <= self.z_increase * dV_exp
        return self.z_min < dV / dV_exp < self.z_max

    def gradient_norm(self, us) -> float:
        """||Qu||_inf of the last backward pass; with a box, the projected gradient
        ||u - clip(u - Qu, u_lb, u_ub)||_inf at controls ``us``."""
        return self._projected_norm(self.backward.Qu, us)

    def kkt_norm(self, us) -> float:
        """The KKT residual's control part at the linearised point, independent of the
        backward pass: ||Lu_t + Fu_t' lam_{t+1}||_inf with the dynamics' multipliers
        lam_N = Lx_N, lam_t = Lx_t + Fx_t' lam_{t+1} (projected onto the box for box
        solvers, at controls ``us``); with the gaps (:attr:`gap_norm`), the whole KKT
        residual of the discretised problem."""
        self._require("linearize")
        p = self.problem
        kkt.adjoint_gradient(p.Fx, p.Fu, p.Lx, p.Lu, *self._no_rows, self._lam, self._grad_L)
        self._scale = max(1.0, float(np.abs(self._lam).max()))
        return self._projected_norm(self._grad_L, us)

    @property
    def multiplier_scale(self) -> float:
        """max(1, max |lam|) of the last :meth:`kkt_norm`: the gradients' tolerances scale."""
        return self._scale

    def _projected_norm(self, g: np.ndarray, us) -> float:
        if g.size == 0:
            return 0.0
        if self.box:
            g = us - np.clip(us - g, self.problem.u_lb, self.problem.u_ub)
        return float(np.abs(g).max())

    # -- the steps ----------------------------------------------------------------------

    @property
    def k(self) -> np.ndarray:
        """Feedforward steps k_k (N, nu) of the last :meth:`compute_direction` (read-only)."""
        return self._k

    @property
    def K(self) -> np.ndarray:
        """Feedback gains K_k (N, nu, ndx) of the last :meth:`compute_direction`
        (read-only)."""
        return self._K

    @property
    def expected_terms(self) -> tuple[float, float]:
        """(d1, d2) of the last :meth:`compute_direction`: a step alpha is expected to
        change the cost by alpha d1 + alpha^2 d2 / 2 (:meth:`expected_change`, which adds
        the change of closing the gaps for single shooting from an infeasible point)."""
        return self._d1, self._d2

    @property
    def xs_try(self) -> np.ndarray:
        """States of the last :meth:`try_step` (read-only; overwritten by the next one)."""
        return _read_only(self._xs_try)

    @property
    def us_try(self) -> np.ndarray:
        """Controls of the last :meth:`try_step` (read-only; overwritten by the next one)."""
        return _read_only(self._us_try)

    @property
    def gap_norm(self) -> float:
        """Largest gap entry at the linearised point (0 at a rollout)."""
        return self._gap_norm

    def reset_mu(self, mu: float | None = None) -> None:
        """Restart the regularisation schedule at ``mu`` (default ``mu0``), Delta = 1."""
        self.mu = self.mu0 if mu is None else as_number(mu, "mu", strict=False)
        self.Delta = 1.0

    def increase_mu(self) -> float:
        """Tassa's quadratic increase, after a failed backward pass or line search:
        Delta = max(Delta0, Delta Delta0), mu = max(mu_min, mu Delta). Returns mu, which
        may pass mu_max (the caller's test of giving up)."""
        self.Delta = max(self.Delta0, self.Delta * self.Delta0)
        self.mu = max(self.mu_min, self.mu * self.Delta)
        return self.mu

    def decrease_mu(self) -> float:
        """Tassa's quadratic decrease, after an accepted step: Delta = min(1/Delta0,
        Delta/Delta0), mu = max(mu_min, mu Delta) (the floor: near the solution these are
        Newton steps all the same). Returns mu."""
        self.Delta = min(1.0 / self.Delta0, self.Delta / self.Delta0)
        self.mu = max(self.mu_min, self.mu * self.Delta)
        return self.mu

    def linearize(self, xs: np.ndarray, us: np.ndarray, recalc: bool = True) -> None:
        """Derivatives at (xs, us) and, for multiple shooting, the gaps f(x_k, u_k) ⊖ x_{k+1}:
        the point of the next :meth:`compute_direction` and :meth:`try_step`.

        ``recalc=False`` skips the model values when ``problem.calc`` has just run at exactly
        (xs, us). The arrays are referenced, not copied: leave them alone until the next
        linearisation. Single shooting too takes the gaps of an infeasible point (a state
        guess) into its backward pass."""
        self.problem.calc_diff(xs, us, recalc=recalc)
        self._xs, self._us = xs, us
        self._direction, self._finite = False, True
        self.refresh_gaps()

    def refresh_gaps(self) -> None:
        """Recompute the gaps at the linearised point without new derivatives: after
        ``problem.x0`` moved (the measurement of a real-time iteration), gap_0 = x0 ⊖ x_0
        changed while the linearisation is still the one to use."""
        self._require("linearize")
        if self._xs is self._rollout:
            self._gap_norm, self._gaps = 0.0, None
            return
        gaps = self.problem.gaps(self._xs)
        self._gap_norm = float(np.abs(gaps).max())
        if not np.isfinite(self._gap_norm):
            self._finite = False
        # A rollout's gaps are zero, or the rounding of a model whose rollout kernel is
        # not its calc: single shooting takes gaps within tol_gap for none.
        closed = self._gap_norm <= (0.0 if self.multiple_shooting else self.tol_gap)
        self._gaps = None if closed else gaps

    def compute_direction(self, mu: float | None = None) -> bool:
        """The backward pass at the linearised point; True once it succeeded.

        ``mu`` restarts the schedule there (:meth:`reset_mu`); None continues from the
        current ``mu`` and ``Delta``. While some Quu is not positive definite, mu is raised
        (:meth:`increase_mu`); False when it passes ``mu_max`` (with the exact Hessian,
        once the Gauss-Newton pass too has passed it: the exact terms far from a minimum
        may leave no positive-definite pass at any mu). On success the policy is in
        :attr:`k`, :attr:`K`, the expected change in :attr:`expected_terms`, and ``mu`` is
        the mu used (box bounds are handled inside)."""
        self._require("linearize")
        if mu is not None:
            self.reset_mu(mu)
        if not self._finite:
            return False
        us, gaps = self._us, self._gaps
        hessian, bounds = self._hessian_terms(self._xs, us), self.step_bounds(us)
        while not self._run_backward(us, self.mu, gaps, hessian, bounds):
            # Non-finite derivatives poison the pass (its policy is checked finite): no mu
            # can help, so stop. Checked only here, off the path of a pass that succeeds.
            if not self._derivatives_finite():
                self._finite = False
                return False
            if self.increase_mu() > self.mu_max:
                if hessian is None:
                    return False
                # Far from a minimum the exact terms (large multipliers lambda) can leave
                # the value function indefinite at any mu: this point takes the
                # Gauss-Newton step, from the schedule's start.
                hessian = None
                self.reset_mu()
        p = self.problem  # node 0's Lx and Lxx feed no gain: the pass cannot tell
        if not (np.isfinite(p.Lx[0]).all() and np.isfinite(p.Lxx[0]).all()):
            self._finite = False
            return False
        self._expected_terms(gaps)
        self._direction = True
        return True

    def _derivatives_finite(self) -> bool:
        p = self.problem
        return all(np.isfinite(a).all() for a in (p.Fx, p.Fu, p.Lx, p.Lu, p.Lxx, p.Lxu, p.Luu))

    def try_step(self, alpha: float, close_gaps: bool | None = None) -> float:
        """One forward pass u_k = ū_k + alpha k_k + K_k (x_k ⊖ x̄_k) from the linearised point
        (clamped for box solvers) into :attr:`xs_try`, :attr:`us_try`: closing a fraction
        alpha of each gap if ``close_gaps`` (default: multiple shooting), else a rollout
        from x0 (every gap closed). Returns its cost, inf if it diverged."""
        self._require("compute_direction")
        if close_gaps is None:
            close_gaps = self.multiple_shooting
        gaps = self._gaps if close_gaps else None
        return forward_pass(self.problem, self._xs, self._us, self.backward.k,
                            self.backward.K, alpha, self._xs_try, self._us_try, gaps,
                            clamp=self.box)

    def line_search(self, cost: float) -> tuple[float, float]:
        """Backtracking over ``alphas`` from the linearised point, whose cost is ``cost``:
        (the first alpha that :meth:`accept` passes, its cost), with its trajectory in
        :attr:`xs_try`, :attr:`us_try`; (0, cost) if none passes.

        From an infeasible point (a state guess) single shooting tries at each alpha its
        rollout from x0, feasible, then, if that fails the test, the step of multiple
        shooting that closes a fraction alpha of the gaps: where every rollout diverges (an
        unstable system far from the guess) the iterate moves towards feasibility all the
        same."""
        closing = not self.multiple_shooting and self._gaps is not None
        self._partial = False
        for alpha in self.alphas:
            trial = self.try_step(alpha)
            if self.accept(trial - cost, self.expected_change(alpha), cost):
                return float(alpha), trial
            if closing:
                trial = self.try_step(alpha, close_gaps=True)
                d1, d2 = self._d_closing
                if self.accept(trial - cost, alpha * d1 + 0.5 * alpha * alpha * d2, cost):
                    self._partial = True
                    return float(alpha), trial
        return 0.0, cost

    def _require(self, step: str) -> None:
        """Raise RuntimeError unless ``step`` has run at the current point."""
        if self._xs is None or (step == "compute_direction" and not self._direction):
            raise RuntimeError(f"call {step}() first: the step needs its result")

    # -- the loop -----------------------------------------------------------------------

    def solve(self, init_xs=None, init_us=None, maxiter: int = 100,
              verbose: bool | None = None, callback=None,
              time_limit: float | None = None, check_last: bool = True) -> SolverResult:
        """Solve from the initial guess (:meth:`initial_guess`); returns a
        :class:`SolverResult`.

        ``maxiter`` bounds the iterations, ``verbose`` (default: the option) prints the
        history. ``callback(iteration, xs, us)``, if given, sees every iterate (read-only
        views), the initial guess as iteration 0. ``time_limit`` (seconds) stops the solver
        before an iteration that would start past it (the MPC budget).

        ``check_last=False`` returns as soon as the ``maxiter``-th iteration has run (for
        ``maxiter`` > 0), without linearising the iterate it reached: that iterate gets no
        stop test, no history row and no policy of its own, so the result is not
        ``converged`` and its ``k``, ``K`` are the previous iterate's. Crocoddyl counts so
        (``maxiter`` linearisations): a budgeted MPC step of 2 iterations saves one
        linearisation and backward pass of three.
        """
        maxiter, time_limit, verbose, start = self._solve_options(maxiter, time_limit, verbose)
        problem, bp = self.problem, self.backward
        xs, us, cost = self._guess(init_xs, init_us)
        self._rollout = xs if init_xs is None and not self.multiple_shooting else None
        bp.k[:] = 0.0  # the box QP warm-starts from k
        self.reset_mu()
        history = History()
        status, converged, stalled, fresh, iterations = "", False, False, True, 0
        kkt_before = np.inf  # the KKT residual where the last accepted step started
        if verbose:
            print(History.header())
        if callback is not None:
            callback(0, _read_only(xs), _read_only(us))
        good_k, good_K = np.zeros_like(bp.k), np.zeros_like(bp.K)
        for it in range(maxiter + 1):
            if it == maxiter > 0 and not check_last:
                status = "maximum number of iterations reached"
                break
            self.linearize(xs, us, recalc=not fresh)
            ok = self.compute_direction()
            if ok:
                good_k[:], good_K[:] = bp.k, bp.K
            row = dict(cost=cost, stop=np.inf, qu_inf=np.inf, kkt=np.inf, alpha=0.0,
                       mu=self.mu, gaps=self._gap_norm, active=0)
            if not ok:
                status = (f"regularisation mu exceeded mu_max = {self.mu_max:g}" if self._finite
                          else "non-finite derivatives at the iterate")
            else:
                row.update(stop=abs(self.expected_change(1.0)), qu_inf=self.gradient_norm(us),
                           kkt=self.kkt_norm(us), active=bp.active)
                out_of_time = (time_limit is not None
                               and time.perf_counter() - start > time_limit)
                stuck = stalled and row["kkt"] > 0.9 * kkt_before
                status, converged = self._stop_test(row, stuck, it == maxiter, out_of_time)
            if not status:
                alpha, new_cost = self.line_search(cost)
                row["alpha"] = alpha
                iterations += 1
            history.append(**row)
            if verbose:
                print(history.row(len(history) - 1))
            if status:
                break
            if alpha > 0:
                xs, us = self._take_step(xs, us, alpha)
                stalled = abs(cost - new_cost) < self.tol_cost * max(1.0, abs(cost))
                kkt_before = row["kkt"]
                cost, fresh = new_cost, True
                if callback is not None:
                    callback(iterations, _read_only(xs), _read_only(us))
            else:
                fresh = False
                if self.increase_mu() > self.mu_max:
                    status = f"line search failed with mu beyond mu_max = {self.mu_max:g}"
                    break
        if not fresh:
            cost = problem.calc(xs, us)
        if verbose:
            print(status)
        if ok:  # else the last backward pass failed: keep the last policy computed
            good_k, good_K = bp.k.copy(), bp.K.copy()
        self._rollout = None  # the buffers are the solver's again: no rollout known
        return SolverResult(xs=xs.copy(), us=problem.per_node(us),
                            k=problem.per_node(good_k), K=problem.per_node(good_K),
                            cost=cost, iterations=iterations, converged=converged,
                            status=status, history=history,
                            solve_time=time.perf_counter() - start,
                            gaps=float(np.abs(problem.gaps(xs)).max()))

    def _solve_options(self, maxiter, time_limit, verbose) -> tuple[int, float | None, bool,
                                                                    float]:
        """A solve's checked ``maxiter`` and ``time_limit``, its ``verbose`` (default: the
        option) and its start time."""
        maxiter = as_count(maxiter, "maxiter", 0)
        if time_limit is not None:
            time_limit = as_number(time_limit, "time_limit")
        return maxiter, time_limit, self.verbose if verbose is None else verbose, \
            time.perf_counter()

    def _guess(self, init_xs, init_us) -> tuple[np.ndarray, np.ndarray, float]:
        """(xs, us, cost) of the initial guess (:meth:`initial_guess`); ValueError when its
        cost is not finite."""
        xs, us = self.initial_guess(init_xs, init_us)
        with np.errstate(all="ignore"):  # a diverging guess is reported here, not warned
            cost = self.problem.calc(xs, us)
        if not np.isfinite(cost):
            raise ValueError("init_xs, init_us: the initial guess has a non-finite cost")
        return xs, us, cost

    def _take_step(self, xs: np.ndarray, us: np.ndarray,
                   alpha: float) -> tuple[np.ndarray, np.ndarray]:
        """After an accepted step of ``alpha``: the trial becomes the iterate (the buffers
        swap) and mu follows the schedule, raised after a small step (a poor model)."""
        xs, self._xs_try = self._xs_try, xs
        self._rollout = None if self.multiple_shooting or self._partial else xs
        us, self._us_try = self._us_try, us
        if alpha <= self.alpha_small:
            self.increase_mu()
        else:
            self.decrease_mu()
        return xs, us

    def _run_backward(self, us, mu, gaps, hessian, bounds) -> bool:
        """One backward pass; with "active" box bounds, repeated (at most nu N times) with
        the controls the linearised closed-loop rollout predicts past a bound now bounded."""
        bp, p = self.backward, self.problem
        active = bounds is not None and self.box_bounds == "active"
        if active:
            lower, upper = bounds[0].copy(), bounds[1].copy()
            bounds, hit = (lower, upper), np.zeros((p.N, p.nu), dtype=bool)
        for _ in range(p.N * p.nu + 1):
            if not bp.run(p, mu, gaps, hessian, bounds):
                return False
            if not active or not kernels.predicted_violations(
                    p.Fx, p.Fu, bp.k, bp.K, _EMPTY if gaps is None else gaps,
                    gaps is not None, us, p.u_lb, p.u_ub, lower, hit):
                return True
            lower[hit] = (p.u_lb - us)[hit]
            upper[hit] = (p.u_ub - us)[hit]
        return True

    def _stop_test(self, row: dict, stalled: bool, last: bool,
                   out_of_time: bool = False) -> tuple[str, bool]:
        """(status, converged) of an iteration's ``row``; the status is empty to go on."""
        closed, s = row["gaps"] <= self.tol_gap, self._scale
        if (closed and row["qu_inf"] <= self.tol_grad and row["kkt"] <= self.tol_kkt * s
                and row["stop"] <= self.tol_stop * max(1.0, abs(row["cost"]))):
            return (f"converged: ||Qu||_inf = {row['qu_inf']:.2e} <= tol_grad, KKT "
                    f"{row['kkt']:.2e} <= tol_kkt s (s = {s:.2g}), "
                    f"stop = {row['stop']:.2e}"), True
        if closed and stalled:
            return ("stalled, not converged: relative cost change below tol_cost and "
                    "the KKT residual no longer falling, "
                    f"||Qu||_inf = {row['qu_inf']:.2e}, KKT {row['kkt']:.2e}"), False
        if last:
            return "maximum number of iterations reached", False
        if out_of_time:
            return "time limit reached", False
        return "", False


class ILQR(SolverDDPFamily):
    """iLQR: Gauss-Newton DDP (the dynamics Hessian dropped), single shooting, free controls.

    The Gauss-Newton Hessian ``Fx' Vxx' Fx`` keeps Quu positive definite whenever
    Luu is, which makes iLQR the robust default.
    """


class DDP(SolverDDPFamily):
    """DDP with the exact Hessian, single shooting, free controls: Q adds the dynamics'
    lambda·f_xx, lambda·f_ux, lambda·f_uu with lambda = V'x and, where a cost's Hessian is
    Gauss-Newton, the curvature it drops (each run's ``second_order_batch``, by default
    each node's ``second_order_terms``). Newton's method on the controls: quadratic
    convergence near a minimum, also where the residual does not vanish. At a point where
    these terms leave no positive-definite backward pass at any mu (far from a minimum,
    with large multipliers) the iteration takes the Gauss-Newton step."""

    exact_hessian = True


class FDDP(SolverDDPFamily):
    """Feasibility-driven DDP (Mastalli et al. 2020): Gauss-Newton, multiple shooting.

    It accepts an infeasible guess (``init_xs`` need not be a rollout): the backward pass
    takes the gaps f(x_k, u_k) ⊖ x_{k+1} into account and the forward pass closes a
    fraction alpha of them."""

    multiple_shooting = True


class BoxDDP(SolverDDPFamily):
    """Box-DDP (Tassa, Mansard, Todorov 2014): Gauss-Newton, single shooting, controls in
    [u_lb, u_ub] through a projected-Newton QP per node; iterates never leave the box."""

    box = True


class BoxFDDP(SolverDDPFamily):
    """Box-FDDP: FDDP's multiple shooting with Box-DDP's control bounds."""

    multiple_shooting = True
    box = True


def _linear_terms(runs, terminal, problem):
    """(H0 (N+1, nz, nz), W, T) over the horizon for :func:`kernels.exact_sweep` when the
    terms of every run, given as (start, nu, terms), and the terminal's are linear in
    lambda (a ``linear`` attribute) and every run has all of the problem's controls; else
    None."""
    if any(getattr(terms, "linear", None) is None for _, _, terms in runs) or \
            getattr(terminal, "linear", None) is None:
        return None
    if any(m != problem.nu for _, m, _ in runs):
        return None
    parts = [terms.linear for _, _, terms in runs]  # problem.runs are in node order
    H0 = np.concatenate([H0 for H0, _, _ in parts] + [np.zeros((1,) + parts[0][0].shape[1:])])
    H0[-1, :problem.ndx, :problem.ndx] = terminal.linear[0][0]
    if len(parts) == 1:
        return H0, parts[0][1], parts[0][2]
    nk = max(W.shape[1] for _, W, _ in parts)  # runs with fewer terms padded with zeros

    def padded(X):
        return np.pad(X, [(0, 0), (0, nk - X.shape[1])] + [(0, 0)] * (X.ndim - 2))
    return (H0, np.concatenate([padded(W) for _, W, _ in parts]),
            np.concatenate([padded(T) for _, _, T in parts]))
