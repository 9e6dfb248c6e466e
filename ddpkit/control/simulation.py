"""Closed-loop simulation: an MPC controller (:func:`simulate_closed_loop`) or a solved
trajectory with its feedback gains (:func:`simulate_policy`) on a plant that may differ
from the model."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np

from ddpkit._checks import as_number
from ddpkit.action import ActionModel
from ddpkit.control.mpc import MPC
from ddpkit.problem import ShootingProblem
from ddpkit.policy import apply_policy
from ddpkit.solvers.result import SolverResult


@dataclass
class ClosedLoopResult:
    """The closed loop: ``xs`` (steps+1, nx) true states, ``us`` (steps, nu) applied
    controls, ``cost`` the task cost of the run (the horizon's first running model at each
    step plus its terminal model at the end), per-step solver ``stats``, and the feedback
    ``latencies`` (s) of a real-time-iteration run."""

    xs: np.ndarray
    us: np.ndarray
    cost: float
    stats: list = field(default_factory=list)
    latencies: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def solve_times(self) -> np.ndarray:
        """Wall time (s) of each control step."""
        return np.array([s.time for s in self.stats])

    @property
    def iterations(self) -> np.ndarray:
        """Solver iterations of each control step."""
        return np.array([s.iterations for s in self.stats])


class _Progress:
    """A one-line text progress bar on stderr."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled, self.shown = total, enabled, -1

    def update(self, done: int) -> None:
        """Show ``done`` of ``total`` steps (redrawn when the percentage changes)."""
        percent = 100 * done // self.total
        if self.enabled and percent != self.shown:
            self.shown = percent
            bar = "#" * (percent // 4)
            sys.stderr.write(f"\rclosed loop [{bar:<25}] {done}/{self.total}")
            if done == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()


def simulate_closed_loop(mpc: MPC, plant: ActionModel, x0, steps: int, *,
                         rti: bool = False, disturbance=None, control_disturbance=None,
                         noise_std: float = 0.0, rng: np.random.Generator | None = None,
                         progress: bool | None = None, before_step=None) -> ClosedLoopResult:
    """Run ``mpc`` for ``steps`` control steps on ``plant`` from ``x0``; returns a
    :class:`ClosedLoopResult`.

    ``plant`` is an action model standing for the real system (for example the model with
    a mass error); its time step is the control period. ``disturbance(step, x)`` returns a
    tangent vector added to the plant's next state (a push); ``control_disturbance(step)``
    a force added to the applied control; ``noise_std`` the standard deviation of
    tangent-space sensor noise, drawn from ``rng``. ``rti=True`` uses
    :meth:`MPC.prepare`/:meth:`MPC.feedback` instead of :meth:`MPC.step`. ``progress``
    shows a progress bar (default: for runs of 200 steps or more). ``before_step(step,
    mpc)``, if given, runs before each control step: the place to move references.
    """
    if not isinstance(plant, ActionModel):
        raise ValueError(f"plant: expected an ActionModel, got {type(plant).__name__}")
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ValueError(f"steps: expected a positive integer, got {steps!r}")
    noise_std = as_number(noise_std, "noise_std", strict=False)
    problem, state = mpc.problem, mpc.problem.state
    rng = np.random.default_rng() if rng is None else rng
    xs = np.empty((steps + 1, problem.nx))
    us = np.empty((steps, problem.nu))
    latencies = np.zeros(steps if rti else 0)
    xs[0] = state.check(x0, "x0")
    plant_data = plant.create_data()
    task = problem.running_models[0]
    task_data = task.create_data()
    final_data = problem.terminal_model.create_data()
    bar = _Progress(steps, steps >= 200 if progress is None else progress)
    cost, stats = 0.0, []
    for t in range(steps):
        measured = xs[t]
        if noise_std > 0:
            measured = state.integrate(xs[t], noise_std * rng.standard_normal(state.ndx))
        if before_step is not None:
            before_step(t, mpc)
        if rti:
            mpc.prepare(measured)
            u = mpc.feedback(measured)
            latencies[t] = mpc.feedback_latency
        else:
            u = mpc.step(measured)
        stats.append(mpc.last_stats)
        us[t] = u
        applied = u if control_disturbance is None else u + control_disturbance(t)
        task.calc(task_data, xs[t], u)
        cost += task_data.cost
        plant.calc(plant_data, xs[t], applied)
        xs[t + 1] = plant_data.xnext
        if disturbance is not None:
            xs[t + 1] = state.integrate(xs[t + 1], disturbance(t, xs[t + 1]))
        bar.update(t + 1)
    problem.terminal_model.calc(final_data, xs[-1], None)
    cost += final_data.cost
    return ClosedLoopResult(xs, us, float(cost), stats, latencies)


def simulate_policy(problem: ShootingProblem, result: SolverResult, x0,
                    feedback: bool = True, plant=None) -> tuple[np.ndarray, np.ndarray]:
    """Simulate ``u_k = u*_k + K_k (x_k ⊖ x*_k)`` (or ``u*_k`` when ``feedback=False``)
    from ``x0``; returns (xs, us).

    ``plant`` is a list of N action models standing for the real system (default: the
    problem's own running models). Nothing of ``problem``'s stored results is touched.
    """
    state = problem.state
    x = state.check(x0, "x0")
    plant = problem.running_models if plant is None else list(plant)
    if len(plant) != problem.N:
        raise ValueError(f"plant: expected {problem.N} action models, got {len(plant)}")
    xs, us = np.empty((problem.N + 1, problem.nx)), np.empty((problem.N, problem.nu))
    xs[0] = x
    datas = {}
    for k, model in enumerate(plant):
        if feedback:
            u = apply_policy(state, xs[k], result.xs[k], result.us[k], None, result.K[k])
        else:
            u = result.us[k].copy()
        data = datas.setdefault(id(model), model.create_data())
        model.calc(data, xs[k], u)
        us[k], xs[k + 1] = u, data.xnext
    return xs, us

