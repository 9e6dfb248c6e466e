"""Timing of ANYmal's four-contact node: ddpkit's ContactFwdDynamics against Crocoddyl's
DifferentialActionModelContactFwdDynamics, both integrated by semi-implicit Euler, with a
gait-like cost sum of eight terms (Crocoddyl's quadruped swing-foot model: the CoM, four
friction cones, state and control regularisation, state bounds).

Three measurements, each the best of several repeats, interleaved ddpkit / Crocoddyl:
one node's calc + calc_diff; a problem of N such nodes (calc + calc_diff per node); and
FDDP iterations on that problem (a standing robot pushed sideways). Crocoddyl runs one
thread. Until ddpkit.costs has the contact residuals, the friction cones are a stand-in
residual r = A f with the same size and the same node-loop reads (a reader copying the
foot's rows of pin_data.contacts, a batch product), so the comparison stays like for like.

    python scripts/bench_contact_node.py [--nodes 100] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

import ddpkit as dk  # noqa: E402

FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
MU, DT = 0.7, 1e-2


def cone_matrix(mu: float = MU) -> np.ndarray:
    """A four-facet pyramid and the unilateral row, as Crocoddyl's FrictionCone(I, mu, 4,
    False) (the outer pyramid): rows [±1, 0, -mu], [0, ±1, -mu] and [0, 0, 1]."""
    return np.array([[1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu], [0, 0, 1.0]])


class ForceRows(dk.Residual):
    """Stand-in friction cone residual r = A f (5) of one contact's force."""

    def __init__(self, state, frame, A, nu):
        super().__init__(state, A.shape[0], nu)
        self.frame, self.A = frame, A

    def create_stack(self, n, pin_data=None, **views):
        stack = super().create_stack(n, pin_data, **views)
        stack.rows_of_f = pin_data.contacts.slice(self.frame)
        stack.add("f", (3,))
        stack.add("df_dx", (3, self.state.ndx))
        stack.add("df_du", (3, self.nu))
        return stack

    def read_calc(self, rdata, i, xs, us, pin_data):
        rdata.f[:] = pin_data.contacts.f[rdata.rows_of_f]

    def read_calc_diff(self, rdata, i, xs, us, pin_data):
        rows = rdata.rows_of_f
        rdata.df_dx[:] = pin_data.contacts.df_dx[rows]
        rdata.df_du[:] = pin_data.contacts.df_du[rows]

    def calc_batch(self, stack, xs, us):
        np.matmul(stack.f, self.A.T, out=stack.r)

    def calc_diff_batch(self, stack, xs, us):
        np.matmul(self.A, stack.df_dx, out=stack.Rx)
        np.matmul(self.A, stack.df_du, out=stack.Ru)


def friction_cone(state, frame, nu):
    """ddpkit's friction cone residual when it exists, else the stand-in."""
    if hasattr(dk.costs, "ResidualContactFrictionCone"):
        cone = dk.costs.FrictionCone(np.eye(3), MU, 4, False)
        return (dk.costs.ResidualContactFrictionCone(state, frame, cone, nu),
                np.asarray(cone.lb), np.asarray(cone.ub))
    lb, ub = np.array([-np.inf] * 4 + [0.0]), np.array([0.0] * 4 + [np.inf])
    return ForceRows(state, frame, cone_matrix(), nu), lb, ub


def weights(nv: int) -> np.ndarray:
    return np.array([0.0] * 3 + [500.0] * 3 + [0.01] * (nv - 6) + [10.0] * 6
                    + [1.0] * (nv - 6)) ** 2


def ddpkit_node(model, x0, com_ref):
    state = dk.StateMultibody(model)
    actuation = dk.ActuationFloatingBase(state)
    nu = actuation.nu
    contacts = dk.ContactSet(state)
    for foot in FEET:
        contacts.add(foot + "_contact", dk.Contact3D(state, foot, gains=(0.0, 50.0)))
    costs = dk.CostSum(state, nu)
    costs.add("comTrack", dk.ResidualCoMPosition(state, com_ref, nu), 1e6)
    for foot in FEET:
        residual, lb, ub = friction_cone(state, foot, nu)
        costs.add(foot + "_frictionCone", residual, 1e1, dk.ActivationQuadBarrier(lb, ub))
    costs.add("stateReg", dk.ResidualState(state, x0, nu), 1e1,
              dk.ActivationWeightedQuad(weights(state.nv)))
    costs.add("ctrlReg", dk.ResidualControl(state, nu), 1e-1)
    lb = np.concatenate([state._lower[1:state.nv + 1], -model.velocityLimit])
    ub = np.concatenate([state._upper[1:state.nv + 1], model.velocityLimit])
    costs.add("stateBounds", dk.ResidualState(state, nu=nu), 1e3,
              dk.ActivationQuadBarrier(lb, ub))
    dam = dk.ContactFwdDynamics(state, actuation, contacts, costs)
    terminal = dk.CostSum(state, nu)
    terminal.add("stateReg", dk.ResidualState(state, x0, nu), 1e3,
                 dk.ActivationWeightedQuad(weights(state.nv)))
    return (dk.IntegratedSemiImplicitEuler(dam, DT), dk.IntegratedSemiImplicitEuler(
        dk.ContactFwdDynamics(state, actuation, contacts, terminal), DT))


def crocoddyl_node(croc, model, x0, com_ref):
    state = croc.StateMultibody(model)
    actuation = croc.ActuationModelFloatingBase(state)
    nu = actuation.nu
    contacts = croc.ContactModelMultiple(state, nu)
    for foot in FEET:
        fid = model.getFrameId(foot)
        contacts.addContact(foot + "_contact", croc.ContactModel3D(
            state, fid, np.zeros(3), pin.LOCAL_WORLD_ALIGNED, nu, np.array([0.0, 50.0])))
    costs = croc.CostModelSum(state, nu)
    costs.addCost("comTrack", croc.CostModelResidual(
        state, croc.ResidualModelCoMPosition(state, com_ref, nu)), 1e6)
    for foot in FEET:
        cone = croc.FrictionCone(np.eye(3), MU, 4, False)
        costs.addCost(foot + "_frictionCone", croc.CostModelResidual(
            state, croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(cone.lb, cone.ub)),
            croc.ResidualModelContactFrictionCone(state, model.getFrameId(foot), cone, nu)),
            1e1)
    costs.addCost("stateReg", croc.CostModelResidual(
        state, croc.ActivationModelWeightedQuad(weights(model.nv)),
        croc.ResidualModelState(state, x0, nu)), 1e1)
    costs.addCost("ctrlReg", croc.CostModelResidual(
        state, croc.ResidualModelControl(state, nu)), 1e-1)
    lb = np.concatenate([state.lb[1:state.nv + 1], state.lb[-state.nv:]])
    ub = np.concatenate([state.ub[1:state.nv + 1], state.ub[-state.nv:]])
    costs.addCost("stateBounds", croc.CostModelResidual(
        state, croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(lb, ub)),
        croc.ResidualModelState(state, nu)), 1e3)
    dam = croc.DifferentialActionModelContactFwdDynamics(state, actuation, contacts, costs,
                                                         0.0, True)
    terminal = croc.CostModelSum(state, nu)
    terminal.addCost("stateReg", croc.CostModelResidual(
        state, croc.ActivationModelWeightedQuad(weights(model.nv)),
        croc.ResidualModelState(state, x0, nu)), 1e3)
    tdam = croc.DifferentialActionModelContactFwdDynamics(state, actuation, contacts,
                                                          terminal, 0.0, True)
    return (croc.IntegratedActionModelEuler(dam, DT),
            croc.IntegratedActionModelEuler(tdam, DT))


def best(fn, repeats: int, number: int) -> float:
    """The best time of one call of fn, in seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - start) / number)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    import crocoddyl as croc
    import example_robot_data as erd

    model = erd.load("anymal").model
    q0 = model.referenceConfigurations["standing"].copy()
    x0 = np.concatenate([q0, np.zeros(model.nv)])
    data = model.createData()
    com_ref = pin.centerOfMass(model, data, q0) + np.array([0.05, 0.0, 0.0])
    ours, our_terminal = ddpkit_node(model, x0, com_ref)
    theirs, their_terminal = crocoddyl_node(croc, model, x0, com_ref)
    rng = np.random.default_rng(0)
    x = x0.copy()
    x[model.nq:] = 0.1 * rng.standard_normal(model.nv)
    u = ours.quasi_static(x0) + rng.standard_normal(ours.nu)

    d, cd = ours.create_data(), theirs.createData()
    ours.calc(d, x, u)
    ours.calc_diff(d, x, u)
    theirs.calc(cd, x, u)
    theirs.calcDiff(cd, x, u)
    assert abs(d.cost - cd.cost) < 1e-6 * max(1.0, abs(cd.cost)), (d.cost, cd.cost)
    slipping = u + 30.0 * rng.standard_normal(ours.nu)  # some cone rows active
    ours.calc(d, x, slipping)
    theirs.calc(cd, x, slipping)
    assert abs(d.cost - cd.cost) < 1e-6 * max(1.0, abs(cd.cost)), (d.cost, cd.cost)
    rows = []
    for label, a, b in (
            ("one node calc", lambda: ours.calc(d, x, u), lambda: theirs.calc(cd, x, u)),
            ("one node calc_diff", lambda: ours.calc_diff(d, x, u),
             lambda: theirs.calcDiff(cd, x, u))):
        rows.append((label, best(a, args.repeats, 2000), best(b, args.repeats, 2000)))

    N = args.nodes
    problem = dk.ShootingProblem(x0, [ours] * N, our_terminal)
    cproblem = croc.ShootingProblem(x0, [theirs] * N, their_terminal)
    cproblem.nthreads = 1  # Crocoddyl's default is its build's thread count (2 here)
    xs = np.tile(x, (N + 1, 1))
    us = np.tile(u, (N, 1))
    cxs, cus = list(xs), list(us)
    rows.append((f"problem calc, per node (N={N})",
                 best(lambda: problem.calc(xs, us), args.repeats, 20) / N,
                 best(lambda: cproblem.calc(cxs, cus), args.repeats, 20) / N))
    rows.append((f"problem calc_diff, per node (N={N})",
                 best(lambda: problem.calc_diff(xs, us, recalc=False), args.repeats, 20) / N,
                 best(lambda: cproblem.calcDiff(cxs, cus), args.repeats, 20) / N))

    # FDDP from a sideways push, both from the same quasi-static guess.
    x_push = x0.copy()
    x_push[model.nq + 1] = 0.3
    problem.x0, cproblem.x0 = x_push, x_push
    us0 = problem.quasi_static()
    xs0 = np.tile(x_push, (N + 1, 1))
    iters = 5

    def ours_solve():
        return dk.FDDP(problem).solve(xs0, us0, maxiter=iters)

    def theirs_solve():
        solver = croc.SolverFDDP(cproblem)
        solver.solve(list(xs0), list(us0), iters, False)
        return solver

    ours_solve(), theirs_solve()
    t_ours, t_theirs = [], []
    for _ in range(max(2, args.repeats // 2)):
        start = time.perf_counter()
        r = ours_solve()
        t_ours.append((time.perf_counter() - start) / max(r.iterations, 1))
        start = time.perf_counter()
        s = theirs_solve()
        t_theirs.append((time.perf_counter() - start) / max(s.iter, 1))
    rows.append((f"FDDP per iteration (N={N})", min(t_ours), min(t_theirs)))
    cone = ours.differential.costs.terms["LF_FOOT_frictionCone"].residual
    print(f"ANYmal, 4 contacts (3D, LOCAL_WORLD_ALIGNED, gains (0, 50)), 8 cost terms; "
          f"friction cones: {type(cone).__name__}")
    print(f"{'':40} {'ddpkit':>12} {'Crocoddyl':>12} {'ratio':>7}")
    for label, a, b in rows:
        unit, scale = ("ms", 1e3) if a > 1e-3 else ("us", 1e6)
        print(f"{label:40} {a * scale:9.2f} {unit} {b * scale:9.2f} {unit} {a / b:7.2f}")
    print(f"FDDP costs after {iters} iterations: ddpkit {r.cost:.6g}, Crocoddyl {s.cost:.6g}")


if __name__ == "__main__":
    main()
