"""Constraints as data: ConstraintSet's layout and checks, every model's g, Gx, Gu (against
finite differences), their evaluation in the multibody node loop and the forward pass,
and the problem's stacks of them."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from conftest import robot_model


def cart_limits(nu: int = 1, cart: float = 0.8, force: float | None = 20.0):
    """|p| <= cart on the cart-pole state (row 0 of x) and |u| <= force."""
    state = dk.StateVector(4)
    cs = dk.ConstraintSet(state, nu)
    cs.add("cart", dk.ResidualState(state, np.zeros(4), nu), lb=[-cart] + [-np.inf] * 3,
           ub=[cart] + [np.inf] * 3)
    if force is not None:
        cs.add("force", dk.ResidualControl(state, nu), lb=-force, ub=force)
    return cs


def panda_sets(state, nu, frame, height=0.3):
    """Joint position and velocity limits and the hand above z = height."""
    model = state.pin_model
    cs = dk.ConstraintSet(state, nu)
    cs.add("joints", dk.ResidualState(state, state.zero(), nu),
           lb=np.r_[model.lowerPositionLimit, -model.velocityLimit],
           ub=np.r_[model.upperPositionLimit, model.velocityLimit])
    cs.add("plane", dk.ResidualFrameTranslation(state, frame, np.zeros(3), nu),
           lb=[-np.inf, -np.inf, height])
    return cs


# -- the set ---------------------------------------------------------------------------------

def test_set_lays_rows_out_in_order_of_add():
    cs = cart_limits()
    assert cs.ng == 5 and list(cs.constraints) == ["cart", "force"]
    assert cs.constraints["force"].rows == slice(4, 5)
    np.testing.assert_array_equal(cs.lb, [-0.8, -np.inf, -np.inf, -np.inf, -20.0])
    np.testing.assert_array_equal(cs.ub, [0.8, np.inf, np.inf, np.inf, 20.0])
    np.testing.assert_allclose(cs.violation(np.array([1.0, 5, 5, 5, -21])),
                                  [0.2, 0, 0, 0, 1.0])
    assert not cs.lb.flags.writeable


@pytest.mark.parametrize("kwargs, argument", [
    (dict(lb=1.0, ub=0.0), "lb, ub"),
    (dict(lb=[np.nan, 0, 0, 0]), "lb"),
    (dict(ub=[0.0, 0, 0]), "ub"),
    (dict(lb=np.inf), "lb"),
    (dict(ub=-np.inf), "ub"),
    (dict(), "lb, ub"),
    (dict(lb="low"), "lb"),
])
def test_bad_bounds_name_the_argument(kwargs, argument):
    state = dk.StateVector(4)
    cs = dk.ConstraintSet(state, 1)
    with pytest.raises(ValueError, match=f"^{argument}:"):
        cs.add("x", dk.ResidualState(state, np.zeros(4), 1), **kwargs)
    assert cs.ng == 0 and cs.version == 0  # nothing added


def test_bad_constraint_input_names_the_argument():
    state = dk.StateVector(4)
    cs = dk.ConstraintSet(state, 1)
    cs.add("x", dk.ResidualState(state, np.zeros(4), 1), lb=-1.0)
    with pytest.raises(ValueError, match="^name:"):
        cs.add("x", dk.ResidualState(state, np.zeros(4), 1), lb=-1.0)
    with pytest.raises(ValueError, match="^name:"):
        cs.add("", dk.ResidualState(state, np.zeros(4), 1), lb=-1.0)
    with pytest.raises(ValueError, match="^residual:.*another state"):
        cs.add("other", dk.ResidualState(dk.StateVector(3), np.zeros(3), 1), lb=-1.0)
    with pytest.raises(ValueError, match="^residual:.*nu"):
        cs.add("u", dk.ResidualControl(state, 2), lb=-1.0)
    with pytest.raises(ValueError, match="^residual:"):
        cs.add("r", np.eye(4), lb=-1.0)
    with pytest.raises(ValueError, match="^name:"):
        cs.set_bounds("missing", lb=0.0)
    with pytest.raises(ValueError, match="^constraints:.*nu"):
        dk.CartPoleModel(constraints=dk.ConstraintSet(state, 2))
    with pytest.raises(ValueError, match="^constraints:.*another state"):
        dk.CartPoleModel(constraints=dk.ConstraintSet(dk.StateVector(3), 1))
    with pytest.raises(ValueError, match="^constraints:"):
        dk.LQModel(np.eye(4), np.ones((4, 1)), constraints=[cs])


def test_a_residual_on_another_robot_is_refused():
    panda = dk.StateMultibody(robot_model("panda"))
    arm = dk.StateMultibody(pin.buildSampleModelManipulator())
    cs = dk.ConstraintSet(panda, 7)
    with pytest.raises(ValueError, match="^residual:.*another state"):
        cs.add("q", dk.ResidualState(arm, arm.zero(), 7), lb=-1.0)


def test_a_stack_of_a_changed_set_refuses_to_run():
    cs = cart_limits(force=None)
    model = dk.CartPoleModel(constraints=cs)
    data = model.create_data()
    cs.add("force", dk.ResidualControl(model.state, 1), lb=-1.0, ub=1.0)
    with pytest.raises(ValueError, match="^constraints:.*changed"):
        model.calc(data, np.zeros(4), np.zeros(1))
    problem_cs = cart_limits(force=None)
    problem = dk.ShootingProblem(np.zeros(4), [dk.CartPoleModel(constraints=problem_cs)] * 3,
                                 dk.CartPoleModel())
    problem_cs.add("force", dk.ResidualControl(model.state, 1), lb=-1.0, ub=1.0)
    with pytest.raises(ValueError, match="^constraints:.*build the ShootingProblem again"):
        problem.constraint_bounds()


# -- models ----------------------------------------------------------------------------------

def test_cartpole_fills_g_and_its_jacobians_match_differences(rng):
    model = dk.CartPoleModel(constraints=cart_limits())
    data = model.create_data()
    x, u = rng.standard_normal(4), rng.standard_normal(1)
    model.calc(data, x, u)
    np.testing.assert_array_equal(data.g, np.r_[x, u])
    for m in (model, dk.NumDiff(model)):
        check = dk.check_derivatives(m, x, u, rng=rng, hessians=False)
        assert {"Gx", "Gu"} <= check.errors.keys()


def test_a_wrong_jacobian_fails_the_check(rng):
    class Wrong(dk.ResidualState):
        """r = x with Rx = 2 I: a sign or factor error the check must catch."""

        def calc_diff_batch(self, stack, xs, us):
            stack.Rx[:] = 2 * np.eye(4)

    state = dk.StateVector(4)
    cs = dk.ConstraintSet(state, 1)
    cs.add("x", Wrong(state, np.zeros(4), 1), lb=-1.0)
    check = dk.check_derivatives(dk.CartPoleModel(constraints=cs), rng=rng, hessians=False,
                                 raise_error=False)
    assert check.failed == ["Gx"]


def test_lq_terminal_constraints_have_no_control(rng):
    state = dk.StateVector(2)
    cs = dk.ConstraintSet(state, 0)
    cs.add("x", dk.ResidualState(state, np.zeros(2), 0), lb=0.0, ub=0.0)
    terminal = dk.LQModel.terminal(np.eye(2), constraints=cs)
    data = terminal.create_data()
    x = rng.standard_normal(2)
    terminal.calc(data, x)
    terminal.calc_diff(data, x)
    np.testing.assert_array_equal(data.g, x)
    np.testing.assert_array_equal(data.Gx, np.eye(2))
    dk.check_derivatives(terminal, x, terminal=True, rng=rng)


def test_a_control_constraint_on_a_terminal_node_says_so():
    model = dk.CartPoleModel(constraints=cart_limits())
    with pytest.raises(ValueError, match="^u:.*terminal"):
        model.calc(model.create_data(), np.zeros(4))


def test_a_user_model_gets_its_constraints_evaluated(rng, monkeypatch):
    """A model written per node, without a word about constraints: the base class
    evaluates them after its calc and calc_diff, in both forms, once."""
    class Drift(dk.ActionModel):
        def __init__(self, constraints):
            super().__init__(dk.StateVector(4), 1, constraints=constraints)

        def calc(self, data, x, u=None):
            data.cost = 0.5 * float(x @ x)
            if u is not None:
                data.xnext[:] = x + 0.1 * np.r_[x[2:], u[0], 0.0]

        def calc_diff(self, data, x, u=None):
            data.Lx[:], data.Lxx[:] = x, np.eye(4)
            if u is not None:
                data.Fx[:] = np.eye(4) + 0.1 * np.eye(4, k=2)
                data.Fu[:] = 0.0
                data.Fu[2, 0] = 0.1

    model = Drift(cart_limits())
    calls, original = [], dk.ConstraintSet.calc_batch
    monkeypatch.setattr(dk.ConstraintSet, "calc_batch", lambda self, *args, **kwargs: (
        calls.append(1), original(self, *args, **kwargs)))
    stack = model.create_stack(3)
    xs, us = rng.standard_normal((3, 4)), rng.standard_normal((3, 1))
    model.calc_batch(stack, xs, us)
    assert len(calls) == 1  # once for the stack, not once per node besides
    np.testing.assert_array_equal(stack.g, np.c_[xs, us])
    dk.check_derivatives(model, rng=rng)
    problem = dk.ShootingProblem(np.zeros(4), [model] * 4, Drift(cart_limits(force=None)))
    xs = problem.rollout(np.ones((4, 1)))
    np.testing.assert_allclose(problem.g[:4], np.c_[xs[:4], np.ones(4)])
    np.testing.assert_allclose(problem.g[4, :4], xs[4])


# -- multibody -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def panda():
    return dk.problems.panda_reaching(N=6)


def constrained_panda(panda, integrator=dk.IntegratedSemiImplicitEuler, on_integrator=False):
    diff = panda.running_models[0].differential
    state, nu, frame = panda.state, diff.nu, panda.info.frame_id
    running_cs, terminal_cs = panda_sets(state, nu, frame), panda_sets(state, nu, frame)
    if on_integrator:
        running = integrator(diff, 0.01, constraints=running_cs)
    else:
        running = integrator(dk.FreeFwdDynamics(state, diff.actuation, diff.costs,
                                                constraints=running_cs), 0.01)
    terminal_costs = panda.terminal_model.differential.costs
    terminal = integrator(dk.FreeFwdDynamics(state, diff.actuation, terminal_costs,
                                             constraints=terminal_cs), 0.01)
    return dk.ShootingProblem(panda.x0, [running] * panda.N, terminal)


def hand_heights(problem, xs):
    """The height of the problem's frame at each state, by Pinocchio directly."""
    model, frame = problem.state.pin_model, problem.info.frame_id
    data = model.createData()
    out = []
    for x in xs:
        pin.framesForwardKinematics(model, data, x[:model.nq])
        out.append(data.oMf[frame].translation[2])
    return np.array(out)


@pytest.mark.parametrize("integrator", [dk.IntegratedSemiImplicitEuler, dk.IntegratedRK4])
@pytest.mark.parametrize("on_integrator", [False, True])
def test_multibody_constraints_in_the_node_loop(panda, rng, integrator, on_integrator):
    problem = constrained_panda(panda, integrator, on_integrator)
    problem.info = panda.info
    N, nq = problem.N, problem.state.nq
    assert list(problem.ngs) == [17] * (N + 1)
    us = np.tile(panda.info.quasi_static, (N, 1)) + rng.standard_normal((N, 7))
    xs = problem.rollout(us)  # the forward pass evaluates them too
    g_rollout = problem.g.copy()
    problem.calc(xs, us)
    np.testing.assert_allclose(problem.g, g_rollout, atol=1e-14)
    np.testing.assert_allclose(problem.g[:, :14], np.c_[xs[:, :nq], xs[:, nq:]], atol=1e-14)
    np.testing.assert_allclose(problem.g[:, 16], hand_heights(problem, xs), atol=1e-14)
    lb, ub = problem.constraint_bounds()
    assert np.isinf(lb[:, 14:16]).all() and (lb[:, 16] == 0.3).all()
    problem.calc_diff(xs, us)
    running, data = problem.running_models[2], problem.running_datas[2]
    running.calc_diff(data, xs[2], us[2])  # a node's own evaluation gives the same
    np.testing.assert_allclose(problem.Gx[2], data.Gx)
    check = dk.check_derivatives(running, xs[2], us[2], hessians=False, rng=rng)
    assert check.errors["Gx"] < 1e-6 and check.errors["Gu"] == 0.0
    dk.check_derivatives(problem.terminal_model, xs[-1], terminal=True, hessians=False,
                         rng=rng)


def test_integrator_and_differential_constraints_exclude_each_other(panda):
    diff = panda.running_models[0].differential
    cs = panda_sets(panda.state, 7, panda.info.frame_id)
    with_set = dk.FreeFwdDynamics(panda.state, diff.actuation, diff.costs, constraints=cs)
    with pytest.raises(ValueError, match="^constraints:.*one of the two"):
        dk.IntegratedEuler(with_set, 0.01, constraints=cs)


def test_a_per_node_user_residual_reads_the_workspace_in_the_loop(panda, rng):
    class Height(dk.Residual):
        """The hand's height, written per node on the node's workspace."""

        needs = frozenset({"frames", "jacobians"})

        def __init__(self, state, frame):
            super().__init__(state, 1, 7)
            self.frame = frame

        def calc(self, rdata, x, u):
            rdata.r[0] = rdata.pinocchio.oMf[self.frame].translation[2]

        def calc_diff(self, rdata, x, u):
            J = pin.getFrameJacobian(self.state.pin_model, rdata.pinocchio, self.frame,
                                     pin.LOCAL_WORLD_ALIGNED)
            rdata.Rx[0, :7] = J[2]

    diff, frame = panda.running_models[0].differential, panda.info.frame_id
    cs = dk.ConstraintSet(panda.state, 7)
    cs.add("height", Height(panda.state, frame), lb=0.3)
    running = dk.IntegratedSemiImplicitEuler(diff, 0.01, constraints=cs)
    problem = dk.ShootingProblem(panda.x0, [running] * 5, panda.terminal_model)
    problem.info = panda.info
    us = np.tile(panda.info.quasi_static, (5, 1)) + rng.standard_normal((5, 7))
    xs = problem.rollout(us)
    np.testing.assert_allclose(problem.g[:5, 0], hand_heights(problem, xs[:5]), atol=1e-14)
    assert problem.g[5].size == 1 and problem.ngs[-1] == 0
    dk.check_derivatives(running, xs[1], us[1], hessians=False, rng=rng)


def test_problem_pads_nodes_with_fewer_constraints():
    window = dk.ConstraintSet(dk.StateVector(4), 1)
    window.add("cart", dk.ResidualState(dk.StateVector(4), np.zeros(4), 1),
               lb=[0.1, -np.inf, -np.inf, -np.inf])
    plain, constrained = dk.CartPoleModel(), dk.CartPoleModel(constraints=window)
    problem = dk.ShootingProblem(np.zeros(4), [plain, constrained, plain], dk.CartPoleModel())
    assert list(problem.ngs) == [0, 4, 0, 0] and problem.ng == 4
    lb, ub = problem.constraint_bounds()
    assert np.isneginf(lb[[0, 2, 3]]).all() and np.isposinf(ub).all()
    assert lb[1, 0] == 0.1
    xs = problem.rollout(np.ones((3, 1)))
    np.testing.assert_allclose(problem.g[1], xs[1])
    assert not problem.g[[0, 2, 3]].any()
    assert problem.constraint_violation() == pytest.approx(0.1 - xs[1, 0])
    window.set_bounds("cart", lb=[-1.0, -np.inf, -np.inf, -np.inf])
    assert problem.constraint_violation() == 0.0
    assert [g.size for g in problem.per_node_constraints(problem.g)] == [0, 4, 0, 0]


def test_a_subclass_of_a_loop_model_keeps_its_loop_evaluation(panda, rng):
    """A FreeFwdDynamics subclass that rewrites calc_batch around super()'s: the node loop
    has evaluated the constraints, so the base class does not evaluate them again (on a
    workspace that holds the last node only); one that runs no node loop at all is told
    to."""
    diff = panda.running_models[0].differential
    cs = panda_sets(panda.state, 7, panda.info.frame_id)

    class Logged(dk.FreeFwdDynamics):
        def calc_batch(self, stack, xs, us=None, with_cost=True):
            super().calc_batch(stack, xs, us, with_cost)

        def calc_diff_batch(self, stack, xs, us=None, with_cost=True):
            super().calc_diff_batch(stack, xs, us, with_cost)

    class Loopless(dk.FreeFwdDynamics):
        def calc_batch(self, stack, xs, us=None, with_cost=True):
            stack.xout[:] = 0.0

    model = dk.IntegratedSemiImplicitEuler(
        Logged(panda.state, diff.actuation, diff.costs, constraints=cs), 0.01)
    problem = dk.ShootingProblem(panda.x0, [model] * 5, panda.terminal_model)
    problem.info = panda.info
    us = np.tile(panda.info.quasi_static, (5, 1)) + rng.standard_normal((5, 7))
    evaluations = problem.runs[0][3].differential.constraints.evaluations
    before = evaluations[0]
    xs = problem.rollout(us)  # node by node (no compiled pass for a rewritten calc)
    problem.calc(xs, us)  # the run at once
    assert evaluations[0] - before == 5 + 1  # each once: in the loop, not again after it
    np.testing.assert_allclose(problem.g[:5, 16], hand_heights(problem, xs[:5]), atol=1e-14)
    loopless = Loopless(panda.state, diff.actuation, diff.costs, constraints=cs)
    stack = loopless.create_stack(3)
    with pytest.raises(NotImplementedError, match="^constraints: Loopless.*node loop"):
        loopless.calc_batch(stack, np.tile(panda.x0, (3, 1)), np.zeros((3, 7)))
