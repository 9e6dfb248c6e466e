"""The first-order optimality (KKT) residual of a constrained shooting problem.

For ``min sum_k l_k(x_k, u_k) + l_N(x_N)`` subject to ``x_{k+1} = f_k(x_k, u_k)``, the
constraints ``lb_k <= g_k(x_k, u_k) <= ub_k`` and the control box ``u_lb <= u_k <= u_ub``,
the Lagrangian with dynamics multipliers ``lambda_k`` and constraint multipliers ``nu_k``

    L = sum_k l_k + nu_k' g_k + lambda_{k+1}' (f_k(x_k, u_k) ⊖ x_{k+1})   (+ terminal)

is stationary in every x_k (k >= 1) exactly when the adjoint recursion holds, which
defines the dynamics multipliers from the derivatives alone (no backward pass):

    lambda_N = Lx_N + Gx_N' nu_N,     lambda_k = Lx_k + Gx_k' nu_k + Fx_k' lambda_{k+1},

(the defect's derivative in x_{k+1} is -I once the gaps are closed). What is left is the
gradient in the controls,

    r_k = Lu_k + Gu_k' nu_k + Fu_k' lambda_{k+1},

measured, where controls are boxed, as the projected gradient ``u - clip(u - r, u_lb,
u_ub)`` (zero exactly when r_k's sign fits the bound it presses on). The multipliers of
the constraints must point outwards (nu >= 0 where only the upper bound can bind, <= 0
where only the lower one can) and be complementary to the slacks; the complementarity
residual of a row is ``min(|nu|, |g - bound on nu's side|)`` (zero when either is).

The KKT residual is the larger of the two inf-norms (Nocedal and Wright, Numerical
Optimization, 2006, ch. 12 and 17).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddpkit._jit import njit

_JIT = dict(cache=True, error_model="numpy", nogil=True)


@dataclass(frozen=True)
class KKTResidual:
    """The parts of the KKT residual: ``stationarity`` (inf-norm of the projected
    gradient of the Lagrangian in the controls), ``complementarity`` and ``sign`` (the
    largest multiplier pointing inwards, which the solver's projection never gives);
    ``value`` is the largest of the three."""

    stationarity: float
    complementarity: float
    sign: float

    @property
    def value(self) -> float:
        return max(self.stationarity, self.complementarity, self.sign)


@njit(**_JIT)
def adjoint_gradient(Fx, Fu, Lx, Lu, Gx, Gu, nu, lam, r):
    """The adjoint recursion of the module docstring: lam (N+1, ndx), the dynamics
    multipliers, and r (N, nu), the gradient of the Lagrangian in the controls, from the
    stacked derivatives and the constraint multipliers nu (N+1, ng); written in place."""
    N, ndx, nu_size = Fx.shape[0], Fx.shape[1], Fu.shape[2]
    ng = Gx.shape[1]
    for i in range(ndx):
        s = Lx[N, i]
        for c in range(ng):
            s += Gx[N, c, i] * nu[N, c]
        lam[N, i] = s
    for k in range(N - 1, -1, -1):
        for j in range(nu_size):
            s = Lu[k, j]
            for c in range(ng):
                s += Gu[k, c, j] * nu[k, c]
            for i in range(ndx):
                s += Fu[k, i, j] * lam[k + 1, i]
            r[k, j] = s
        for j in range(ndx):
            s = Lx[k, j]
            for c in range(ng):
                s += Gx[k, c, j] * nu[k, c]
            for i in range(ndx):
                s += Fx[k, i, j] * lam[k + 1, i]
            lam[k, j] = s


def complementarity(g: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                    nu: np.ndarray) -> tuple[float, float]:
    """(complementarity, sign) residuals of multipliers ``nu`` at constraint values ``g``
    with bounds ``lb``, ``ub`` (all (N+1, ng)): per row min(|nu|, |g - bound|) with the
    bound on nu's side, and how far nu points inwards (nu > 0 with no upper bound,
    nu < 0 with no lower bound)."""
    if g.size == 0:
        return 0.0, 0.0
    with np.errstate(invalid="ignore"):
        slack = np.where(nu > 0, np.abs(g - ub), np.where(nu < 0, np.abs(g - lb), 0.0))
    slack = np.where(np.isfinite(slack), slack, np.abs(nu))  # an infinite bound: the sign
    comp = np.minimum(np.abs(nu), slack)
    inwards = np.where(nu > 0, np.where(np.isfinite(ub), 0.0, nu),
                       np.where(np.isfinite(lb), 0.0, -nu))
    return float(comp.max()), float(np.maximum(inwards, 0.0).max())


def projected(us: np.ndarray, r: np.ndarray, u_lb: np.ndarray | None,
              u_ub: np.ndarray | None) -> np.ndarray:
    """The projected gradient ``u - clip(u - r, u_lb, u_ub)`` (r itself without a box)."""
    if u_lb is None:
        return r
    return us - np.clip(us - r, u_lb, u_ub)


def kkt_from_derivatives(Fx, Fu, Lx, Lu, Gx, Gu, g, lb, ub, nu, us, u_lb=None,
                         u_ub=None) -> KKTResidual:
    """The KKT residual from stacked derivatives (those of the costs alone, without any
    penalty), constraint values g with bounds, multipliers nu and controls us; u_lb,
    u_ub (N, nu) when the controls are boxed."""
    N, ndx = Fx.shape[0], Fx.shape[1]
    lam, r = np.empty((N + 1, ndx)), np.empty((N, Fu.shape[2]))
    adjoint_gradient(Fx, Fu, Lx, Lu, Gx, Gu, nu, lam, r)
    stationarity = float(np.abs(projected(us, r, u_lb, u_ub)).max()) if r.size else 0.0
    comp, sign = complementarity(g, lb, ub, nu)
    if not np.isfinite(stationarity):
        stationarity = np.inf
    return KKTResidual(stationarity, comp, sign)


def kkt_residual(problem, xs: np.ndarray, us: np.ndarray, multipliers,
                 box: bool | None = None) -> KKTResidual:
    """The KKT residual of ``problem`` at (xs, us) with the constraint ``multipliers``
    (N+1 arrays of each node's ng_k, or an (N+1, ng) array), computed from scratch: it
    evaluates the problem and its derivatives there (overwriting its stacks) and runs the
    adjoint recursion of the module docstring. ``box`` (default: whether the problem has
    control bounds) projects the gradient on the control box."""
    xs, us = problem.check_xs(xs), problem.check_us(us)
    nu = np.zeros((problem.N + 1, problem.ng))
    if isinstance(multipliers, np.ndarray) and multipliers.shape == nu.shape:
        nu[:] = multipliers
    else:
        if len(multipliers) != problem.N + 1:
            raise ValueError(f"multipliers: expected {problem.N + 1} arrays (one per node), "
                             f"got {len(multipliers)}")
        for k, (m, c) in enumerate(zip(multipliers, problem.ngs)):
            m = np.asarray(m, dtype=float).reshape(-1)
            if m.size != c:
                raise ValueError(f"multipliers[{k}]: expected {c} values, got {m.size}")
            nu[k, :c] = m
    if not np.isfinite(nu).all():
        raise ValueError("multipliers: contains NaN or infinite values")
    box = problem.has_bounds if box is None else bool(box)
    problem.calc_diff(xs, us)
    lb, ub = problem.constraint_bounds()
    p = problem
    return kkt_from_derivatives(p.Fx, p.Fu, p.Lx, p.Lu, p.Gx, p.Gu, p.g, lb, ub, nu, us,
                                p.u_lb if box else None, p.u_ub if box else None)


def warm_up() -> None:
    """Compile (or load from numba's cache) :func:`adjoint_gradient` on tiny arrays of
    the production types."""
    N, ndx, nu, ng = 2, 2, 1, 1
    adjoint_gradient(np.zeros((N, ndx, ndx)), np.zeros((N, ndx, nu)), np.zeros((N + 1, ndx)),
                     np.zeros((N, nu)), np.zeros((N + 1, ng, ndx)), np.zeros((N, ng, nu)),
                     np.zeros((N + 1, ng)), np.zeros((N + 1, ndx)), np.zeros((N, nu)))
