"""The DDP-family main loop: derivatives, backward pass, line search, regularisation.

One loop and one backward pass serve every solver; a solver class only states its
configuration (class attributes ``exact_hessian``, ``multiple_shooting``, ``box``).
"""

from __future__ import annotations

import time

import numpy as np

from ddpkit.problem import ShootingProblem
from ddpkit.solvers.backward import BackwardPass
from ddpkit.solvers.forward import forward_pass
from ddpkit.solvers.result import History, SolverResult


def _positive(value, name: str, allow_zero: bool = False) -> float:
    ok = value >= 0 if allow_zero else value > 0
    if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value) and ok):
        what = "a non-negative" if allow_zero else "a positive"
        raise ValueError(f"{name}: expected {what} finite number, got {value!r}")
    return float(value)


class SolverDDPFamily:
    """Shared machinery of ILQR, DDP, FDDP, BoxDDP and BoxFDDP.

    Keyword options (all configurable per solver instance):

    - ``tol_grad`` (1e-6): converged when ||Qu||_inf falls below it.
    - ``tol_cost`` (1e-12): converged when an accepted step changes the cost by less than
      ``tol_cost * max(1, |cost|)``; 0 disables this test.
    - ``regularisation`` ("state"): Tassa's V'xx + mu I, or "control" for Quu + mu I.
    - ``mu0`` (0), ``mu_min`` (1e-6), ``mu_max`` (1e10), ``Delta0`` (2): the quadratic
      schedule of Tassa 2012 (seed §3.9.6).
    - ``alphas`` (1, 1/2, ..., 2^-10): the backtracking steps.
    - ``z_min``, ``z_max`` (0.1, 10): a step is accepted when the ratio z of actual to
      expected decrease lies strictly between them.
    - ``verbose`` (False): print one row per iteration.
    """

    exact_hessian = False
    multiple_shooting = False
    box = False

    def __init__(self, problem: ShootingProblem, *, tol_grad: float = 1e-6,
                 tol_cost: float = 1e-12, regularisation: str = "state", mu0: float = 0.0,
                 mu_min: float = 1e-6, mu_max: float = 1e10, Delta0: float = 2.0,
                 alphas=None, z_min: float = 0.1, z_max: float = 10.0,
                 verbose: bool = False) -> None:
        if not isinstance(problem, ShootingProblem):
            raise ValueError(f"problem: expected a ShootingProblem, got {type(problem).__name__}")
        self.problem = problem
        self.tol_grad = _positive(tol_grad, "tol_grad", allow_zero=True)
        self.tol_cost = _positive(tol_cost, "tol_cost", allow_zero=True)
        self.mu0 = _positive(mu0, "mu0", allow_zero=True)
        self.mu_min = _positive(mu_min, "mu_min")
        self.mu_max = _positive(mu_max, "mu_max")
        self.Delta0 = _positive(Delta0, "Delta0")
        if self.Delta0 <= 1:
            raise ValueError(f"Delta0: expected a factor greater than 1, got {Delta0!r}")
        self.alphas = (2.0 ** -np.arange(11) if alphas is None
                       else np.array([_positive(a, "alphas") for a in alphas]))
        self.z_min, self.z_max = float(z_min), float(z_max)
        if not 0 <= self.z_min < self.z_max:
            raise ValueError(f"z_min, z_max: expected 0 <= z_min < z_max, got {z_min}, {z_max}")
        self.verbose = bool(verbose)
        self.backward = BackwardPass(problem.N, problem.ndx, problem.nu, regularisation)
        self._xs_try = np.zeros((problem.N + 1, problem.nx))
        self._us_try = np.zeros((problem.N, problem.nu))

    # -- the pieces of one iteration, each replaceable by a configuration ---------------

    def initial_guess(self, init_xs, init_us) -> tuple[np.ndarray, np.ndarray]:
        """Checked copies of the guess; defaults: ``problem.initial_us()`` and its rollout."""
        problem = self.problem
        us = problem.initial_us() if init_us is None else problem.check_us(init_us, "init_us")
        if init_xs is not None:
            xs = problem.check_xs(init_xs, "init_xs")
            if self.multiple_shooting:
                return xs, us.copy()
        return problem.rollout(us), us.copy()

    def hessian_terms(self, xs, us):
        """Callback for the backward pass adding lambda·f_xx etc. (None: Gauss-Newton)."""
        return None

    def gaps(self, xs) -> np.ndarray | None:
        """Defects of the current iterate (None for single shooting)."""
        return None

    def expected_change(self, alpha: float) -> float:
        """Model prediction of cost(alpha) - cost: alpha d1 + alpha^2 d2 / 2."""
        bp = self.backward
        return alpha * bp.d1 + 0.5 * alpha * alpha * bp.d2

    def accept(self, dV: float, dV_exp: float, cost: float) -> bool:
        """The ratio test z = dV / dV_exp in (z_min, z_max); when both changes are below the
        cost's rounding level, any step that does not raise the cost is accepted."""
        if not np.isfinite(dV):
            return False
        noise = 1e-13 * max(1.0, abs(cost))
        if -dV_exp <= noise:
            return dV <= noise
        z = dV / dV_exp
        return self.z_min < z < self.z_max

    # -- the loop -----------------------------------------------------------------------

    def _raise_mu(self, mu: float, Delta: float) -> tuple[float, float]:
        Delta = max(self.Delta0, Delta * self.Delta0)
        return max(self.mu_min, mu * Delta), Delta

    def _lower_mu(self, mu: float, Delta: float) -> tuple[float, float]:
        Delta = min(1.0 / self.Delta0, Delta / self.Delta0)
        mu = mu * Delta
        return (mu if mu >= self.mu_min else 0.0), Delta

    def solve(self, init_xs=None, init_us=None, maxiter: int = 100,
              verbose: bool | None = None) -> SolverResult:
        """Solve from the initial guess; returns a :class:`SolverResult`."""
        if isinstance(maxiter, bool) or int(maxiter) != maxiter or maxiter < 0:
            raise ValueError(f"maxiter: expected a non-negative integer, got {maxiter!r}")
        verbose = self.verbose if verbose is None else verbose
        start = time.perf_counter()
        problem, bp = self.problem, self.backward
        xs, us = self.initial_guess(init_xs, init_us)
        cost = problem.calc(xs, us)
        if not np.isfinite(cost):
            raise ValueError("init_xs, init_us: the initial guess has a non-finite cost")
        mu, Delta = self.mu0, 1.0
        history = History()
        status, converged, stalled, fresh = "", False, False, True
        iterations = 0
        if verbose:
            print(History.header())
        for it in range(maxiter + 1):
            problem.calc_diff(xs, us, recalc=not fresh)
            gaps = self.gaps(xs)
            gap_norm = 0.0 if gaps is None else float(np.abs(gaps).max())
            hessian = self.hessian_terms(xs, us)
            mu_used = mu
            while not bp.run(problem, mu, gaps, hessian):
                mu, Delta = self._raise_mu(mu, Delta)
                mu_used = mu
                if mu > self.mu_max:
                    status = f"regularisation mu exceeded mu_max = {self.mu_max:g}"
                    break
            row = dict(cost=cost, stop=np.inf, qu_inf=np.inf, alpha=0.0, mu=mu_used,
                       gaps=gap_norm, active=0)
            if not status:
                row.update(stop=float((bp.Qu ** 2).sum()), qu_inf=self.gradient_norm(xs, us))
                status, converged = self._stop_test(row["qu_inf"], gap_norm, stalled,
                                                    it == maxiter)
            if status:
                self._record(history, row, verbose)
                break
            alpha, new_cost = self._line_search(xs, us, gaps, cost)
            iterations += 1
            row["alpha"] = alpha
            self._record(history, row, verbose)
            if alpha > 0:
                xs, self._xs_try = self._xs_try, xs
                us, self._us_try = self._us_try, us
                stalled = abs(cost - new_cost) < self.tol_cost * max(1.0, abs(cost))
                cost, fresh = new_cost, True
                mu, Delta = self._lower_mu(mu, Delta)
            else:
                fresh = False
                mu, Delta = self._raise_mu(mu, Delta)
                if mu > self.mu_max:
                    status = f"line search failed with mu beyond mu_max = {self.mu_max:g}"
                    break
        if not fresh:
            cost = problem.calc(xs, us)
        if verbose:
            print(status)
        return SolverResult(xs=xs.copy(), us=us.copy(), k=bp.k.copy(), K=bp.K.copy(),
                            cost=cost, iterations=iterations, converged=converged,
                            status=status, history=history,
                            solve_time=time.perf_counter() - start)

    def _stop_test(self, qu_inf: float, gap_norm: float, stalled: bool,
                   last: bool) -> tuple[str, bool]:
        """(status, converged), status empty while the solver should go on."""
        if qu_inf <= self.tol_grad and gap_norm <= 1e-12:
            return f"converged: ||Qu||_inf = {qu_inf:.2e} <= tol_grad", True
        if stalled:
            return "converged: relative cost change below tol_cost", True
        if last:
            return "maximum number of iterations reached", False
        return "", False

    def _line_search(self, xs, us, gaps, cost) -> tuple[float, float]:
        """Backtracking over alphas: (accepted alpha or 0, its cost)."""
        bp = self.backward
        for alpha in self.alphas:
            trial = forward_pass(self.problem, xs, us, bp.k, bp.K, alpha, self._xs_try,
                                 self._us_try, gaps, clamp=self.box)
            if self.accept(trial - cost, self.expected_change(alpha), cost):
                return float(alpha), trial
        return 0.0, cost

    @staticmethod
    def _record(history: History, row: dict, verbose: bool) -> None:
        history.append(**row)
        if verbose:
            print(history.row(len(history) - 1))

    def gradient_norm(self, xs, us) -> float:
        """||Qu||_inf of the last backward pass (projected on the free set with bounds)."""
        return float(np.abs(self.backward.Qu).max()) if self.backward.Qu.size else 0.0


class ILQR(SolverDDPFamily):
    """iLQR: Gauss-Newton DDP (the dynamics Hessian dropped), single shooting, free controls.

    The Gauss-Newton Hessian ``Fx' Vxx' Fx`` keeps Quu positive definite whenever
    Luu is, which makes iLQR the robust default (seed §3.9.3).
    """
