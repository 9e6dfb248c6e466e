"""The augmented Lagrangian of box-bounded constraints lb <= g <= ub, on stacked nodes.

With multipliers lambda and a penalty rho > 0, each constraint row contributes the
Powell-Hestenes-Rockafellar term (Rockafellar 1973; Conn, Gould, Toint 1991, for bounds)

    phi(g) = rho/2 * dist(g + lambda/rho, [lb, ub])^2  -  |lambda|^2 / (2 rho),

whose gradient in g is the first-order multiplier estimate

    nu = rho * (z - clip(z, lb, ub)),   z = g + lambda/rho,

(nu = lambda + rho (g - c) on an equality g = c; max(0, lambda + rho (g - ub)) on an
upper bound) and whose second derivative is rho on the rows where z lies outside the
bounds (the active set; always on an equality) and 0 elsewhere. Through the Jacobians
Gx, Gu of a node the augmented cost l + sum phi has the Gauss-Newton derivatives

    Lx += Gx' nu,   Lu += Gu' nu,   Lxx += Gx' D Gx,   Lxu += Gx' D Gu,   Luu += Gu' D Gu,

D = rho diag(active), which is what a DDP backward pass needs (the curvature of g itself
is dropped, as the cost sums drop their residuals'). Padding rows (lb = -inf, ub = inf,
g = lambda = 0) contribute nothing.
"""

from __future__ import annotations

import numpy as np


def shifted(g: np.ndarray, lam: np.ndarray, rho: float) -> np.ndarray:
    """z = g + lambda / rho."""
    return g + lam / rho


def estimate(g: np.ndarray, lam: np.ndarray, rho: float, lb: np.ndarray,
             ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(nu, active): the multiplier estimate rho (z - clip(z, lb, ub)) and the rows whose
    penalty has curvature rho (z outside [lb, ub], or an equality)."""
    z = shifted(g, lam, rho)
    outside = z - np.clip(z, lb, ub)
    return rho * outside, (outside != 0.0) | (lb == ub)


def value(g: np.ndarray, lam: np.ndarray, rho: float, lb: np.ndarray,
          ub: np.ndarray) -> float:
    """sum over the rows of phi(g) + |lambda|^2 / (2 rho) = rho/2 dist(z, [lb, ub])^2: the
    term without its constant, which no comparison at fixed multipliers sees (and which
    keeps the merit cost + penalty at least the cost)."""
    if g.size == 0:
        return 0.0
    z = shifted(g, lam, rho)
    outside = z - np.clip(z, lb, ub)
    return float(0.5 * rho * np.sum(outside * outside))


def add_derivatives(problem, nu: np.ndarray, active: np.ndarray, rho: float) -> None:
    """Add the penalty's Gauss-Newton derivatives (the module docstring) to the problem's
    stacked cost derivatives, running nodes and terminal node, from its Gx, Gu."""
    add_rows(problem, problem.Gx, problem.Gu, nu, rho * active)


def add_rows(problem, Gx: np.ndarray, Gu: np.ndarray, v: np.ndarray, D: np.ndarray) -> None:
    """Add the terms v' G d + 1/2 d' G' diag(D) G d of rows G = [Gx Gu] (Gx (N+1, m, ndx),
    Gu (N, m, nu)) to the problem's stacked cost derivatives:
    Lx += Gx' v, Lu += Gu' v, Lxx += Gx' D Gx, Lxu += Gx' D Gu, Luu += Gu' D Gu."""
    add_gradient_rows(problem, Gx, Gu, v)
    add_curvature_rows(problem, Gx, Gu, D)


def add_gradient_rows(problem, Gx: np.ndarray, Gu: np.ndarray, v: np.ndarray) -> None:
    """The first-order part of :func:`add_rows`: Lx += Gx' v, Lu += Gu' v."""
    N = problem.N
    problem.Lx += np.matmul(Gx.transpose(0, 2, 1), v[:, :, None])[:, :, 0]
    if N and Gu.shape[2]:
        problem.Lu += np.matmul(Gu.transpose(0, 2, 1), v[:N, :, None])[:, :, 0]


def add_curvature_rows(problem, Gx: np.ndarray, Gu: np.ndarray, D: np.ndarray) -> None:
    """The second-order part of :func:`add_rows`: Lxx += Gx' D Gx, Lxu += Gx' D Gu,
    Luu += Gu' D Gu."""
    N = problem.N
    GxT = Gx.transpose(0, 2, 1)
    problem.Lxx += np.matmul(GxT, D[:, :, None] * Gx)
    if N and Gu.shape[2]:
        problem.Lxu += np.matmul(GxT[:N], D[:N, :, None] * Gu)
        problem.Luu += np.matmul(Gu.transpose(0, 2, 1), D[:N, :, None] * Gu)
