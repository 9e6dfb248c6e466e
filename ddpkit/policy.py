"""Running a solved trajectory as a controller: open loop or with the DDP feedback gains."""

from __future__ import annotations

import numpy as np

from ddpkit.problem import ShootingProblem
from ddpkit.solvers.policy import apply_policy
from ddpkit.solvers.result import SolverResult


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
        if feedback:  # u_k = u*_k + K_k (x_k ⊖ x*_k): the control law without a step k
            u = apply_policy(state, xs[k], result.xs[k], result.us[k], None, result.K[k])
        else:
            u = result.us[k].copy()
        data = datas.setdefault(id(model), model.create_data())
        model.calc(data, xs[k], u)
        us[k], xs[k + 1] = u, data.xnext
    return xs, us
