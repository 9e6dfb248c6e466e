"""Box solvers of ddpkit and Crocoddyl 3.2.1 side by side, in one run: writes docs/box_solvers.md.

    python scripts/box_comparison.py [--repeat 5]

The reference problems (docs/problems.md), each solved from its initial guess (xs = [x0]*(N+1)):
the quadrotor with 0.1 <= u <= 5 (us = 0), Panda reaching with |u| <= effortLimit
(us = g(q0)), the cart-pole swing-up with |u| <= 10 (us = 0). Crocoddyl's cart-pole is the
URDF model with the exact Python actuation tau = [u, 0]. Every final iterate, whichever
library found it, is also measured by ddpkit: its projected gradient (a KKT residual).
"""

from __future__ import annotations

import argparse

from _tables import DOCS, markdown_table, median_times, sci

import numpy as np  # noqa: E402  (after _tables has set OPENBLAS_NUM_THREADS)

import ddpkit as dk  # noqa: E402
from benchmarks import crocoddyl_problems as cp  # noqa: E402
from ddpkit.problems import distance_to_target  # noqa: E402

MAXITER = 1000
CROCODDYL_DEFAULT = {"FDDP": 1e-9, "BoxFDDP": 5e-5, "BoxDDP": 5e-5}  # th_stop, 3.2.1
QUAD, PANDA, CARTPOLE = "quadrotor 0.1 ≤ u ≤ 5", "Panda \\|u\\| ≤ effortLimit", \
    "cart-pole \\|u\\| ≤ 10"
#: problem: (ddpkit builder, Crocoddyl builder) of the box (True) or free (False) variant.
PROBLEMS = {
    QUAD: (lambda box: dk.problems.quadrotor(bounded=box),
           lambda box: cp.quadrotor(bounded=box)),
    PANDA: (lambda box: dk.problems.panda_reaching(bounded=box),
            lambda box: cp.panda_reaching(bounded=box)),
    CARTPOLE: (lambda box: dk.problems.cartpole_swingup(weights="seed",
                                                        u_bound=10.0 if box else None),
               lambda box: cp.cartpole(u_bound=10.0 if box else None)),
}
SOLVERS = {"FDDP": dk.FDDP, "BoxFDDP": dk.BoxFDDP, "BoxDDP": dk.BoxDDP}
ALL = {"box_bounds": "all"}
#: id: (problem, library, solver, options), options being Crocoddyl's th_stop (None: its
#: default) or ddpkit's keyword options. Table rows in this order.
RUNS = {
    "q_croc": (QUAD, "Crocoddyl", "BoxFDDP", None),
    "q_croc9": (QUAD, "Crocoddyl", "BoxFDDP", 1e-9),
    "qd_croc": (QUAD, "Crocoddyl", "BoxDDP", None),
    "qd_croc9": (QUAD, "Crocoddyl", "BoxDDP", 1e-9),
    "q": (QUAD, "ddpkit", "BoxFDDP", {}),
    "q_all": (QUAD, "ddpkit", "BoxFDDP", ALL),
    "qd": (QUAD, "ddpkit", "BoxDDP", {}),
    "qd_all": (QUAD, "ddpkit", "BoxDDP", ALL),
    "p_croc_free": (PANDA, "Crocoddyl", "FDDP", None),
    "p_croc": (PANDA, "Crocoddyl", "BoxFDDP", None),
    "p_croc9": (PANDA, "Crocoddyl", "BoxFDDP", 1e-9),
    "p_free": (PANDA, "ddpkit", "FDDP", {}),
    "p": (PANDA, "ddpkit", "BoxFDDP", {}),
    "p_all": (PANDA, "ddpkit", "BoxFDDP", ALL),
    "c_croc": (CARTPOLE, "Crocoddyl", "BoxFDDP", None),
    "c_croc9": (CARTPOLE, "Crocoddyl", "BoxFDDP", 1e-9),
    "c": (CARTPOLE, "ddpkit", "BoxFDDP", {}),
    "c_all": (CARTPOLE, "ddpkit", "BoxFDDP", ALL),
}


def prepare(name, library, solver, options):
    """One row's solve, a function of no argument, and its ``describe(result)``: the row
    (its time is added later), with the final iterate measured by ddpkit."""
    box = solver.startswith("Box")
    problem = PROBLEMS[name][0](box)
    if library == "Crocoddyl":
        guess = PROBLEMS[name][1](box)
        text = f"th_stop {options or CROCODDYL_DEFAULT[solver]:.0e}" + (
            "" if options else " (default)")

        def solve():
            return cp.solve(*guess, solver.lower(), maxiter=MAXITER, th_stop=options)

        def unpack(res):
            return (np.array(res["xs"]), np.array(res["us"]), res["iterations"],
                    res["converged"], res["cost"], res["stop"], None)
    else:
        # Crocoddyl's guess (zero thrust for the quadrotor, not the builder's hover thrust)
        guess = np.tile(problem.x0, (problem.N + 1, 1)), np.array(PROBLEMS[name][1](box)[2])
        text = ", ".join(f'{k}="{v}"' for k, v in options.items()) or "default"

        def solve():
            return SOLVERS[solver](problem, **options).solve(*guess, maxiter=MAXITER)

        def unpack(res):
            return (res.xs, res.us, res.iterations, res.converged, res.cost,
                    res.history.stop[-1], res.history.active[0])

    def describe(res):
        xs, us, iterations, converged, cost, stop, first_active = unpack(res)
        check = (dk.BoxFDDP if box else dk.FDDP)(problem).solve(xs, us, maxiter=0)
        return dict(problem=name, library=library, solver=solver, options=text,
                    iterations=iterations, converged=converged, cost=cost, stop=stop,
                    grad=check.history.qu_inf[0], recost=check.cost,
                    first_active=first_active,
                    distance=(distance_to_target(problem, xs[-1])
                              if problem.info.target is not None else None))

    return solve, describe


def table(rows):
    header = ["problem", "library", "solver", "options", "iterations", "final cost",
              "stop", "projected gradient", "distance to target (mm)", "time (ms)"]
    cells = [[r["problem"], r["library"], r["solver"], r["options"],
              f"{r['iterations']}{'' if r['converged'] else ' (max)'}", f"{r['cost']:.10f}",
              sci(r["stop"]), sci(r["grad"]),
              "–" if r["distance"] is None else f"{1e3 * r['distance']:.2f}",
              f"{1e3 * r['time']:.1f}"] for r in rows]
    return markdown_table(header, cells, "llll" + "r" * 6)


def document(rows, repeat):
    """The page, ``rows`` being the measured rows by id."""
    q_croc, q_croc9, qd_croc, qd_croc9 = (rows[i] for i in ("q_croc", "q_croc9", "qd_croc",
                                                             "qd_croc9"))
    q, q_all, qd, qd_all = (rows[i] for i in ("q", "q_all", "qd", "qd_all"))
    p_croc_free, p_croc, p_croc9 = rows["p_croc_free"], rows["p_croc"], rows["p_croc9"]
    p_free, p, p_all = rows["p_free"], rows["p"], rows["p_all"]
    c_croc, c_croc9, c, c_all = (rows[i] for i in ("c_croc", "c_croc9", "c", "c_all"))
    optimum = q["cost"]
    agreement = max(abs(r["recost"] / r["cost"] - 1) for r in rows.values())

    def ms(r):
        return f"{1e3 * r['time']:.0f} ms"

    def per(r):
        return f"{1e3 * r['time'] / r['iterations']:.1f} ms"

    return f"""# Box solvers: ddpkit against Crocoddyl

`python scripts/box_comparison.py` regenerates this page: every row below comes from one
run, on one machine, of ddpkit and Crocoddyl 3.2.1 (single-threaded wheel, `pin==4.0.0`),
each solver starting from the reference initial guess (docs/problems.md)
(`xs = [x0]*(N+1)`; `us = 0` for the quadrotor and the cart-pole, `us = g(q0)` for Panda),
with at most {MAXITER} iterations. The FDDP rows solve Panda without the box, for
reference. Crocoddyl's cart-pole is the URDF model with the exact
Python actuation `tau = [u, 0]` (`benchmarks/crocoddyl_problems.py`), so its time
includes a Python callback per node; its other problems are all C++.

{table(rows.values())}

- *iterations*: backward passes followed by a line search (Crocoddyl's `iter + 1`);
  "(max)" if the solver hit the iteration limit.
- *stop*: `|d1 + d2/2|`, the expected cost change of a full step, at the final iterate. Both
  libraries stop on it: Crocoddyl when `stop < th_stop` (its default `th_stop` is 5e-5 for
  the box solvers, 1e-9 for FDDP), ddpkit when `stop <= tol_stop·max(1, |cost|)`
  (`tol_stop` = 1e-9) **and** the projected gradient is at most `tol_grad` (1e-6).
- *projected gradient*: `‖u − clip(u − Qu, u_lb, u_ub)‖∞` (plain `‖Qu‖∞` without a
  box) at the final iterate, evaluated by ddpkit (one backward pass) for both libraries' results,
  so it is one KKT measure for every row. The two libraries' models agree: ddpkit's cost
  of each final iterate differs from the reported one by at most {agreement:.0e}
  (relative).
- *distance to target*: the quadrotor's base, or Panda's hand, at the last node.
- *time*: median CPU time of {repeat} solves (process time of the solve call, solver
  construction included; the machine was shared, and wall-clock time would also count the
  waits for a core). The rows are timed in turn, {repeat} rounds, so that a change of load
  affects them alike. Absolute times on this busy machine are well above those of
  docs/problems.md; compare rows with each other.

## ddpkit's "active" box bounds

At every node the backward pass of a box solver minimises the quadratic model of Q over
the feedforward step k, subject to bounds, with the projected-Newton QP of Tassa, Mansard
and Todorov (2014); the feedback K acts on the free controls only (zero rows for the
clamped ones). The forward pass applies `u + alpha k + K dx` and, in both libraries,
clamps it into the box. The two formulations differ in which steps k the QP bounds
(`SolverDDPFamily.step_bounds` and `SolverDDPFamily.compute_direction` in `ddpkit/solvers/ddp.py`):

- **`box_bounds="all"`: Tassa 2014 and Crocoddyl.** Every k_k lies in
  `[u_lb − u_k, u_ub − u_k]`, at every node. (Crocoddyl 3.2.1 does so once the iterate is
  feasible; while gaps are open its BoxFDDP computes FDDP's unbounded gains and only
  clamps in the forward pass. ddpkit's `"all"` bounds k from the first iteration.)
- **`box_bounds="active"` (ddpkit's default).** Only the controls that already sit at a
  bound are bounded, plus those that the linearised closed-loop rollout of the new policy
  predicts past one: after a backward pass, `dx_0 = gap_0`,
  `dx_(k+1) = Fx dx_k + Fu du_k + gap_(k+1)` with `du_k = k_k + K_k dx_k` gives the
  predicted control `u_k + du_k` of a full step; every control predicted outside
  `[u_lb, u_ub]` and not yet bounded joins the bounded set, and the backward pass runs
  again (at most `N·nu` times, in practice two or three) until the prediction adds none.
  All other controls step freely, and the forward pass clamps the applied control.

The reason: the box constrains the applied control `u + k + K dx`, not k. Away from the
bounds, the feedback `K dx` cancels much of the feedforward k along the rollout, so a box
on k alone forbids steps whose applied controls stay well inside the limits — it shortens
useful steps at nodes where no bound is anywhere near active.

## Conclusions

- **Quadrotor, BoxFDDP.** Crocoddyl's default tolerance stops after
  {q_croc['iterations']} iterations at cost {q_croc['cost']:.7f},
  {100 * (q_croc['cost'] / optimum - 1):.2f} % above the optimum ({optimum:.7f}), with a
  projected gradient of {q_croc['grad']:.1e}. At `th_stop` 1e-9 it takes
  {q_croc9['iterations']} iterations and still stops above the optimum, at
  {q_croc9['cost']:.10f} with a projected gradient of {q_croc9['grad']:.1e}: its `stop`
  ({q_croc9['stop']:.1e}) falls below the threshold while the iterate is not yet
  stationary, and Crocoddyl tests nothing else.
  ddpkit's BoxFDDP reaches the optimum (projected gradient {q['grad']:.1e}) in
  {q['iterations']} iterations; the Tassa/Crocoddyl formulation (`box_bounds="all"`) needs
  {q_all['iterations']} to the same point: the "active" bounds save
  {q_all['iterations'] - q['iterations']} iterations here.
- **Quadrotor, BoxDDP.** Crocoddyl's BoxDDP ends {1e3 * qd_croc['distance']:.0f} mm from
  the target at its default tolerance ({qd_croc['iterations']} iterations, cost
  {qd_croc['cost']:.4f}) and {1e3 * qd_croc9['distance']:.0f} mm at 1e-9
  ({qd_croc9['iterations']} iterations, cost {qd_croc9['cost']:.4f}, projected gradient
  {qd_croc9['grad']:.1e}): a genuine local minimum, ten times the optimal cost, where its
  path led (ddpkit's solvers started there stay there). ddpkit's BoxDDP from the same guess
  (single shooting from the infeasible guess: each step a rollout from x0, tested against
  its model, or else a step that closes a fraction of the gaps) reaches the optimum,
  {1e3 * qd['distance']:.2f} mm from the target, with either formulation: the "active"
  default takes {qd['iterations']} iterations, `"all"` {qd_all['iterations']}. What avoids
  Crocoddyl's local minimum is the path, not the formulation of the bounds.
- **Panda, effort limits.** No limit is active at the optimum. Crocoddyl's BoxFDDP needs
  {p_croc['iterations']} iterations at its default tolerance (stopping at
  {p_croc['cost']:.7f}, projected gradient {p_croc['grad']:.1e}) and
  {p_croc9['iterations']} at 1e-9, against {p_croc_free['iterations']} for its FDDP.
  ddpkit's BoxFDDP takes {p['iterations']} iterations, as many as ddpkit's FDDP
  ({p_free['iterations']}), to the same cost; with `"all"` it needs {p_all['iterations']}.
  This is the case the "active" bounds are made for: in the first backward pass `"all"`
  clamps {p_all['first_active']} steps k at their bounds (the default
  {p['first_active']}), although no control of the default's iterates ever reaches a
  limit, and the line search then needs α < 1 where the default takes full steps.
- **Cart-pole, \\|u\\| ≤ 10** (about 22 nodes at the bound). Crocoddyl's BoxFDDP stops
  after {c_croc['iterations']} iterations at its default tolerance
  ({c_croc['cost']:.8f}) and after {c_croc9['iterations']} at 1e-9
  ({c_croc9['cost']:.8f}); ddpkit's takes {c['iterations']} with the default and
  {c_all['iterations']} with `"all"`, to the same optimum: here the two formulations are
  on a par, and the default's iterations are dearer ({per(c)} against {per(c_all)}): after
  every backward pass it predicts the controls of the step by a loop over the nodes in
  Python, and it repeats the backward pass when the prediction adds bounds.
- **Time.** Per solve: quadrotor BoxFDDP {ms(q_croc9)} for Crocoddyl at `th_stop` 1e-9
  against {ms(q)} for ddpkit, Panda BoxFDDP {ms(p_croc9)} against {ms(p)}, cart-pole
  BoxFDDP {ms(c_croc9)} against {ms(c)}; per iteration {per(q_croc9)} against {per(q)},
  {per(p_croc9)} against {per(p)}, {per(c_croc9)} against {per(c)}. These CPU times vary,
  by up to several times, from one run of this script to the next with the machine's load;
  the iteration counts, costs and gradients do not.
"""


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="solves per row (median time)")
    repeat = parser.parse_args().repeat
    prepared = {i: prepare(*spec) for i, spec in RUNS.items()}
    results, seconds = median_times([solve for solve, _ in prepared.values()], repeat)
    rows = {i: dict(describe(res), time=t) for (i, (_, describe)), res, t in
            zip(prepared.items(), results, seconds)}
    for r in rows.values():
        print(f"{r['problem']:<28} {r['library']:<9} {r['solver']:<8} {r['options']:<24} "
              f"{r['iterations']:>5} {r['cost']:.10f} {1e3 * r['time']:8.1f} ms")
    (DOCS / "box_solvers.md").write_text(document(rows, repeat), encoding="utf-8")
    print(f"wrote {DOCS / 'box_solvers.md'}")
