#!/usr/bin/env python
"""A user residual written per node against the built-in residual it mirrors.

The Panda reaching problem twice: once with the library's ``ResidualFrameTranslation`` for
the hand (running and terminal nodes), once with the same residual written per node by a
user, reading the node's kinematics from ``rdata.pinocchio`` as the documented contract
says (``oMf`` and ``pin.getFrameJacobian``). Both run inside the same node loop, so they
should cost about the same. FDDP from the builder's guess, the two solves interleaved;
prints the median time per iteration of each and their ratio.

    python scripts/bench_user_residual.py [--repeat 7]
"""

import argparse
import os
import statistics
import sys
import time

for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import ddpkit as dk  # noqa: E402
from ddpkit import problems  # noqa: E402


class UserHandTranslation(dk.Residual):
    """r = p_hand(q) - p_ref, written per node as a user would."""

    needs = frozenset({"frames", "jacobians"})

    def __init__(self, state, frame_id, p_ref, nu):
        super().__init__(state, 3, nu)
        self.frame_id, self.p_ref = frame_id, np.array(p_ref, dtype=float)

    def calc(self, rdata, x, u):
        rdata.r[:] = rdata.pinocchio.oMf[self.frame_id].translation - self.p_ref

    def calc_diff(self, rdata, x, u):
        J = pin.getFrameJacobian(self.state.pin_model, rdata.pinocchio, self.frame_id,
                                 pin.LOCAL_WORLD_ALIGNED)
        rdata.Rx[:, :self.state.nv] = J[:3]


def with_user_residual(problem: dk.ShootingProblem) -> dk.ShootingProblem:
    """The same problem, its "hand" terms replaced by :class:`UserHandTranslation`."""
    info = problem.info
    for model in (problem.running_models[0], problem.terminal_model):
        costs = model.differential.costs
        term = costs.terms["hand"]
        costs.remove("hand")
        costs.add("hand", UserHandTranslation(problem.state, info.frame_id, info.target,
                                              problem.nu), term.weight)
    return problem


def ms_per_iteration(problem: dk.ShootingProblem) -> tuple[float, int, float]:
    solver = dk.FDDP(problem)
    start = time.perf_counter()
    result = solver.solve(maxiter=100)
    elapsed = time.perf_counter() - start
    return 1e3 * elapsed / max(1, result.iterations), result.iterations, result.cost


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="interleaved rounds (7)")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be a positive integer")
    builtin, user = problems.panda_reaching(), with_user_residual(problems.panda_reaching())
    sides = {"built-in": builtin, "user (per node)": user}
    times = {name: [] for name in sides}
    runs = {name: ms_per_iteration(p) for name, p in sides.items()}  # warm-up
    for _ in range(args.repeat):
        for name, problem in sides.items():
            runs[name] = ms_per_iteration(problem)
            times[name].append(runs[name][0])
    print("Panda reaching, FDDP: the hand's translation residual, built-in against per node")
    print(f"{'residual':>18} {'iterations':>10} {'final cost':>18} {'ms/iteration':>13}")
    for name in sides:
        _, iterations, cost = runs[name]
        print(f"{name:>18} {iterations:>10d} {cost:>18.12g} "
              f"{statistics.median(times[name]):>13.3f}")
    ratio = statistics.median(times["user (per node)"]) / statistics.median(times["built-in"])
    same = abs(runs["built-in"][2] - runs["user (per node)"][2]) <= 1e-9 * runs["built-in"][2]
    print(f"ratio user / built-in: {ratio:.3f}x (target <= 1.3x: "
          f"{'PASS' if ratio <= 1.3 else 'FAIL'}); same optimum: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
