"""The reference cart-pole swing-up on the analytic model."""

from __future__ import annotations

import numpy as np

from ddpkit.analytic import CartPoleModel
from ddpkit.problem import ShootingProblem
from ddpkit.problems.info import ProblemInfo

#: The reference weights: terminal diag(100, 100, 10, 10), control 0.01. Their optimum
#: (cost 25.65760487) stops short of upright, at theta_N ~ 0.199 rad.
SEED_WEIGHTS = {"terminal": (100.0, 100.0, 10.0, 10.0), "control": 0.01}
#: Terminal weights raised on theta and omega, so that the optimum ends upright.
UPRIGHT_WEIGHTS = {"terminal": (1e3, 1e4, 1e2, 1e3), "control": 0.01}


def cartpole_swingup(N: int = 100, dt: float = 0.02, weights: str = "upright",
                     terminal_weights=None, control_weight: float | None = None,
                     integrator: str = "semi-implicit", u_bound: float | None = None,
                     x0=(0.0, np.pi, 0.0, 0.0)) -> ShootingProblem:
    """Swing the pole up from hanging (x0 = [0, pi, 0, 0]) to upright at rest in N steps.

    Each running node costs ``½ control · u²`` and the terminal node ``½ xᵀ diag(Q) x``
    (theta = 0 upright). ``weights="seed"`` gives the reference problem's weights exactly
    (:data:`SEED_WEIGHTS`: Q = (100, 100, 10, 10), control 0.01); ``"upright"`` (default,
    :data:`UPRIGHT_WEIGHTS`: Q = (1e3, 1e4, 1e2, 1e3)) raises the terminal weights on theta
    and omega so that the optimum ends upright. ``terminal_weights`` (4 values) and
    ``control_weight`` override either set. ``u_bound`` adds the box |u| <= u_bound for the
    box solvers. The initial guess is x0 and zero force at every node.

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
    problem.default_xs = "x0"
    weights_used = {"terminal": tuple(float(w) for w in np.ravel(Qf)), "control": float(R)}
    problem.info = ProblemInfo(name="cartpole_swingup", dt=running.dt, weights=weights_used)
    return problem
