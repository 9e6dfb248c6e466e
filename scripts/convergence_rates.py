"""Seed §3.9.14: the convergence rates of ILQR and DDP where the residual does not vanish
at the optimum. Writes docs/convergence.md and docs/convergence_rates.png.

    python scripts/convergence_rates.py        # about two minutes, most of it on Panda

Both solvers run with tol_grad = 1e-10 and tol_cost = 0, and e_k = ||Qu||_inf of iterate k
(``history.qu_inf``) is the error. Problems: the cart-pole with its "seed" weights (``weights="seed"``, its
optimum stops 0.2 rad short of upright), from zero controls; Panda reaching a target out of
reach, from the reference guess for ILQR and, for both solvers, from ILQR's iterate WARM.
"""

from __future__ import annotations

from _tables import DOCS, markdown_table, median_times, sci

import matplotlib  # noqa: E402  (after _tables has set OPENBLAS_NUM_THREADS)

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ddpkit as dk  # noqa: E402
from ddpkit.problems import distance_to_target  # noqa: E402

TOL = 1e-10
PANDA_TARGET = (1.5, 0.0, 0.4)  # 1.50 m from the shoulder (0.333 m up), 1.55 m from the base
WARM, PANDA_MAXITER, DDP_PANDA_MAXITER = 60, 1500, 40


def solver_run(solver, problem, us=None, maxiter=300):
    """A solve by ``solver`` with tol_grad = TOL, tol_cost = 0 from the controls ``us``
    (None: the problem's default), as a function of no argument."""
    return lambda: solver(problem, tol_grad=TOL, tol_cost=0.0).solve(init_us=us,
                                                                    maxiter=maxiter)


def rows(runs, show):
    """Table rows k, then e_k, e_(k+1)/e_k, e_(k+1)/e_k^2 of every run, at the ks of
    ``show``; "–" where a run has no such iterate."""
    out = []
    for k in show:
        row = [k]
        for e in runs:
            ok = k + 1 < len(e)
            row += [sci(e[k]) if k < len(e) else "–", sci(e[k + 1] / e[k]) if ok else "–",
                    sci(e[k + 1] / e[k] ** 2) if ok else "–"]
        out.append(row)
    return out


def header(names):
    return ["k"] + [f"{n} {c}" for n in names for c in ("e_k", "e_(k+1)/e_k", "e_(k+1)/e_k²")]


def rate(e, lo=0.0, hi=np.inf):
    """The mean linear rate, the geometric mean of e_(k+1)/e_k, from the first iterate with
    e_k <= hi to the last with e_k > lo."""
    first, last = np.flatnonzero(e <= hi)[0], np.flatnonzero(e > lo)[-1]
    return (e[last] / e[first]) ** (1.0 / (last - first))


def reached(e, offset=0):
    """Iterations until e_k <= TOL (counted from ``offset``), or None."""
    below = np.flatnonzero(e <= TOL)
    return None if below.size == 0 else int(below[0]) + offset


def terminal_curvature(problem, x):
    """Eigenvalues of the joint-position block of the terminal cost's Hessian at ``x``:
    the Gauss-Newton one the solvers use, and the exact one (central differences of the
    gradient)."""
    model, data, nq = problem.terminal_model, problem.terminal_data, problem.info.robot_model.nv

    def gradient(dx):
        xp = problem.state.integrate(x, dx)
        model.calc(data, xp)
        model.calc_diff(data, xp)
        return data.Lx.copy()

    gradient(np.zeros(problem.ndx))
    gauss_newton, h = data.Lxx[:nq, :nq].copy(), 1e-6
    exact = np.array([(gradient(h * e) - gradient(-h * e))[:nq] / (2 * h)
                      for e in np.eye(problem.ndx)[:nq]])
    return np.linalg.eigvalsh(gauss_newton), np.linalg.eigvalsh(0.5 * (exact + exact.T))


def plot(panels, path):
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.6))
    for ax, (title, runs) in zip(axes, panels):
        lo = min(e[e > 0].min() for e in runs.values())
        hi = max(e.max() for e in runs.values())
        for (label, e), marker in zip(runs.items(), "os^"):
            long = len(e) > 200  # thousands of iterates: dots only
            ax.loglog(e[:-1], e[1:], marker=marker, ms=1.5 if long else 3.5,
                      lw=0 if long else 0.8, label=label)
        ref = np.geomspace(lo, hi)
        ax.loglog(ref, ref, "k--", lw=0.8, label="slope 1: $e_{k+1} = e_k$")
        ax.loglog(ref, ref ** 2, "k:", lw=1.0, label="slope 2: $e_{k+1} = e_k^2$")
        ax.set(xlim=(lo / 2, 2 * hi), ylim=(lo / 2, 2 * hi), title=title,
               xlabel=r"$e_k = \|Q_u\|_\infty$ at iterate $k$", ylabel=r"$e_{k+1}$")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary(entries):
    """The summary table: (solver, start, e, seconds) per entry; e counts from its start."""
    cells = []
    for name, start, e, seconds in entries:
        n = reached(e)
        cells.append([name, start, n if n is not None else f"not reached in {len(e) - 1}",
                      sci(e[-1]), f"{seconds:.2f} s", f"{1e3 * seconds / (len(e) - 1):.1f} ms"])
    return markdown_table(["solver", "from", "iterations to e ≤ 1e-10", "final e", "CPU time",
                           "per iteration"], cells, "ll" + "r" * 4)


def main():
    cartpole = dk.problems.cartpole_swingup(weights="seed")
    (c_ilqr, c_ddp), (tc_ilqr, tc_ddp) = median_times(
        [solver_run(dk.ILQR, cartpole), solver_run(dk.DDP, cartpole)], repeat=5)
    ec_ilqr, ec_ddp = (np.array(r.history.qu_inf) for r in (c_ilqr, c_ddp))

    panda = dk.problems.panda_reaching(target=PANDA_TARGET)
    (warm,), (t_warm,) = median_times([solver_run(dk.ILQR, panda, maxiter=WARM)], 1)
    (p_ilqr, p_ddp), (tp_ilqr, tp_ddp) = median_times(
        [solver_run(dk.ILQR, panda, warm.us, PANDA_MAXITER - WARM),
         solver_run(dk.DDP, panda, warm.us, DDP_PANDA_MAXITER)], 1)
    ep_ilqr, ep_ddp = (np.array(r.history.qu_inf) for r in (p_ilqr, p_ddp))
    ep_full = np.concatenate([warm.history.qu_inf[:-1], ep_ilqr])  # ILQR from the guess
    gauss_newton, exact = terminal_curvature(panda, p_ilqr.xs[-1])
    gap = distance_to_target(panda, p_ilqr.xs[-1])

    plot([("cart-pole, seed weights", {"ILQR": ec_ilqr, "DDP": ec_ddp}),
          (f"Panda, target {PANDA_TARGET} (out of reach)",
           {"ILQR from the guess": ep_full, f"DDP from ILQR iterate {WARM}": ep_ddp})],
         DOCS / "convergence_rates.png")

    n_c, n_ci, n_p, n_pi = len(ec_ddp) - 1, len(ec_ilqr) - 1, len(ep_ddp) - 1, len(ep_ilqr) - 1
    show_c = sorted(set(range(n_c + 2)) | set(range(0, n_ci, 5)) | {n_ci})
    show_p = sorted(set(range(11)) | set(range(0, n_p + 1, 5)) | set(range(n_p - 5, n_p + 1))
                    | set(range(0, n_pi, 250)) | {n_pi})
    tail = ec_ddp[ec_ddp < 1e-2]
    quad_bound = (tail[1:] / tail[:-1] ** 2).max()
    per_c = (tc_ddp / n_c) / (tc_ilqr / n_ci)
    faster = "DDP's" if tc_ddp < tc_ilqr else "ILQR's"
    alphas = np.array(warm.history.alpha[:-1])
    text = f"""# Convergence rates of ILQR and DDP

`python scripts/convergence_rates.py` regenerates this page and its plot.

The error of iterate k is e_k = ‖Qu‖∞ (`result.history.qu_inf`), the largest entry of the
gradient of the cost with respect to the controls, which vanishes at a minimum. Near a
minimum a solver converges

- **linearly** when e_(k+1)/e_k tends to a constant c < 1: on the log-log plot of e_(k+1)
  against e_k, a line of slope 1 below e_(k+1) = e_k by the factor c;
- **superlinearly** when e_(k+1)/e_k tends to 0;
- **quadratically** when e_(k+1)/e_k² stays bounded: slope 2, the number of correct
  digits doubles at every iteration.

ILQR is Gauss-Newton: its Q leaves out the dynamics' second-order terms λ·f_xx, λ·f_ux and
λ·f_uu, with λ = V'x the costate. Where the residual does not vanish at the optimum, λ does
not either, so ILQR takes Newton steps with a Hessian that misses a fixed part of the true
one: it converges linearly, the faster the smaller that part. The costs' Hessians are
Gauss-Newton too (`Lxx = Rxᵀ Arr Rx`, the residuals' second derivatives left out), in ddpkit
as in Crocoddyl. DDP adds both missing parts (each model's `second_order_terms`: the
dynamics' λ·f terms and, for Gauss-Newton costs, the cost curvature, by differences of the
analytic gradients): with the exact Hessian, Newton's method converges quadratically.

Every run below has `tol_grad=1e-10, tol_cost=0` (no stop on a stalled cost), so it
iterates until e_k ≤ 1e-10 and the expected change `stop` ≤ 1e-9·|cost|, or until its
iteration limit. Times are CPU times on a shared machine (cart-pole: median of 5 solves;
Panda: one solve).

![e_(k+1) against e_k for ILQR and DDP on the two problems](convergence_rates.png)

## Cart-pole, seed weights

`cartpole_swingup(weights="seed")`, from zero controls. The optimum (cost
{c_ddp.cost:.8f}) ends at θ_N = {c_ddp.xs[-1][1]:.3f} rad, short of upright: the terminal
residual, hence λ, does not vanish. The costs are quadratic, so the only Hessian terms that
ILQR misses are the dynamics' ones, which DDP has exactly (the analytic cart-pole's
`dynamics_hessian`): DDP is Newton's method here.

{summary([("ILQR", "zero controls", ec_ilqr, tc_ilqr), ("DDP", "zero controls", ec_ddp, tc_ddp)])}

{markdown_table(header(["ILQR", "DDP"]), rows([ec_ilqr, ec_ddp], show_c))}

ILQR's e_(k+1)/e_k settles at {rate(ec_ilqr, hi=1e-4):.3f} once e_k is below 1e-4: linear
convergence. Once DDP's e_k is below 1e-2, its e_(k+1)/e_k falls towards 0 while
e_(k+1)/e_k² stays below {quad_bound:.0f}: quadratic convergence. DDP reaches 1e-10 in
{reached(ec_ddp)} iterations against ILQR's {reached(ec_ilqr)}, but each of its iterations
costs {per_c:.0f} times one of ILQR's (the dynamics' Hessian at every node, and a node-by-node
sweep instead of one compiled call), so {faster} solve is the faster one:
{tc_ddp:.2f} s for DDP, {tc_ilqr:.2f} s for ILQR.

## Panda, a target out of reach

`panda_reaching(target={PANDA_TARGET})`: 1.50 m from the shoulder (joint 2, 0.333 m above
the base) and 1.55 m from the base, far beyond the arm's reach. The optimum stretches the arm
towards it and the hand stops {gap:.3f} m short (cost {p_ilqr.cost:.6f}, nearly all of it
the terminal 1e4·½‖p(q) − p*‖²). From the reference guess ILQR takes short steps (median
accepted α = 1/{1 / np.median(alphas[alphas > 0]):.0f}); DDP, at {tp_ddp / n_p:.1f} s per
iteration, starts from ILQR's iterate {WARM} (e = {ep_ilqr[0]:.2e}), and so does a second ILQR
run. Below, k counts from there.

{summary([("ILQR", "the reference guess", ep_full, t_warm + tp_ilqr),
          ("ILQR", f"ILQR iterate {WARM}", ep_ilqr, tp_ilqr),
          ("DDP", f"ILQR iterate {WARM}", ep_ddp, tp_ddp)])}

{markdown_table(header(["ILQR", "DDP"]), rows([ep_ilqr, ep_ddp], show_p))}

ILQR converges linearly with a rate close to 1 ({rate(ep_ilqr, lo=1e-5):.4f} per iteration,
the geometric mean while e_k > 1e-5). The residual that does not vanish is in a cost: the
Gauss-Newton Hessian of the terminal cost, 1e4·JᵀJ with J the hand's Jacobian, leaves out
1e4·Σ_i r_i ∇²p_i (r = p(q) − p*, ‖r‖ = {gap:.2f} m), and with the arm stretched J is
singular along the reach, so the missing term dominates. The eigenvalues of the
joint-position block of the terminal cost's Hessian at ILQR's last iterate:

{markdown_table(["Hessian"] + [f"λ{i + 1}" for i in range(len(exact))],
                [["Gauss-Newton (ILQR)"] + [sci(v) for v in gauss_newton],
                 ["exact (DDP: differences of the gradient)"] + [sci(v) for v in exact]])}

The Gauss-Newton model sees almost no curvature in directions where the true cost has
curvature between 1 and 1e3, so ILQR's steps overshoot there and the line search cuts them
short. DDP, with the exact Hessian of costs and dynamics, converges quadratically once close
(e_(k+1)/e_k² bounded over its last iterations, down to {ep_ddp[-1]:.1e}), each of its
iterations {(tp_ddp / n_p) / (tp_ilqr / n_pi):.0f} times dearer than ILQR's: the second
derivatives come from 2·(ndx + nu) = 42 evaluations of the analytic first derivatives per
node.
"""
    (DOCS / "convergence.md").write_text(text, encoding="utf-8")
    print(f"wrote {DOCS / 'convergence.md'} and {DOCS / 'convergence_rates.png'}")


if __name__ == "__main__":
    main()
