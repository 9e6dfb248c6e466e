"""The cart-pole swing-up of BENCHMARKS.md §3 on the analytic model."""

from __future__ import annotations

import numpy as np

from ddpkit.analytic import CartPoleModel
from ddpkit.problem import ShootingProblem
from ddpkit.problems.info import ProblemInfo

#: The seed's weights: terminal diag(100, 100, 10, 10), control 0.01. Their optimum
#: (cost 25.65760487) stops short of upright, at theta_N ~ 0.199 rad.
SEED_WEIGHTS = {"terminal": (100.0, 100.0, 10.0, 10.0), "control": 0.01}
#: Weights that reach upright: see docs.
UPRIGHT_WEIGHTS = {"terminal": (1e3, 1e4, 1e2, 1e3), "control": 0.01}


def cartpole_swingup(N: int = 100, dt: float = 0.02, weights: str = "upright",
                     terminal_weights=None, control_weight: float | None = None,
                     integrator: str = "semi-implicit", u_bound: float | None = None,
                     x0=(0.0, np.pi, 0.0, 0.0)) -> ShootingProblem:
    """Swing the pole up from hanging (x0 = [0, pi, 0, 0]) to upright at rest in N steps.

    ``weights="seed"`` gives the seed's weights exactly (BENCHMARKS.md §3);
    ``"upright"`` (default) raises the terminal weights on theta and omega so that the
    optimum ends upright. ``terminal_weights`` (4 values) and ``control_weight`` override
    either set. ``u_bound`` adds the box |u| <= u_bound for the box solvers.

    ``problem.info`` (a :class:`ProblemInfo`) gives its ``name``, ``dt`` and the
    ``weights`` used ("terminal", 4 values, and "control"); no robot model: the display
    draws the analytic cart-pole with :func:`ddpkit.viz.cartpole_models`.
    """
    sets = {"seed": SEED_WEIGHTS, "upright": UPRIGHT_WEIGHTS}
    if weights not in sets:
        raise ValueError(f"weights: expected one of {sorted(sets)}, got {weights!r}")
    if int(N) != N or N < 1:
        raise ValueError(f"N: expected a positive integer, got {N!r}")
    Qf = sets[weights]["terminal"] if terminal_weights is None else terminal_weights
    R = sets[weights]["control"] if control_weight is None else control_weight
    bounds = {} if u_bound is None else {"u_lb": [-u_bound], "u_ub": [u_bound]}
    running = CartPoleModel(dt=dt, integrator=integrator, R=R, **bounds)
    terminal = CartPoleModel(dt=dt, integrator=integrator, Q=Qf, R=0.0)
    problem = ShootingProblem(np.asarray(x0, dtype=float), [running] * int(N), terminal)
    problem.default_xs = "x0"  # BENCHMARKS.md's guess: x0 at every node, zero force
    weights_used = {"terminal": tuple(float(w) for w in np.ravel(Qf)), "control": float(R)}
    problem.info = ProblemInfo(name="cartpole_swingup", dt=running.dt, weights=weights_used)
    return problem
