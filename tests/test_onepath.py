"""One evaluation path: every model is written once, per node or for a stack, and the other
form is derived when its class is defined. Checked here: the contract itself (TypeError for
both forms, derived forms, claims dropped by a subclass), a node as a batch of one against
the problem's stacks on Panda, hector and solo12 (the same numbers to ~1e-12), user
subclasses written per node evaluated through their own methods everywhere (calc, calc_diff,
the forward pass, FDDP), a per-node user residual inside the node loop, and the compiled
forward pass against the generic loop."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
import ddpkit.costs as dc
from conftest import robot_model
from ddpkit.action import ActionModel
from ddpkit.multibody.actuation import (ActuationFloatingBase, ActuationFull, ActuationSelect,
                              ActuationThrusters, LinearActuation, Thruster)
from ddpkit.multibody.integrators import IntegratedEuler, IntegratedRK4, IntegratedSemiImplicitEuler
from ddpkit.multibody import FreeFwdDynamics
from ddpkit.solvers.forward import forward_pass

ROBOTS = ("panda", "hector", "solo12")
INTEGRATORS = {"euler": IntegratedEuler, "semi-implicit": IntegratedSemiImplicitEuler,
               "rk4": IntegratedRK4}
FRAME = {"panda": "panda_hand", "hector": "base_link", "solo12": "FL_FOOT"}
N = 6
TOL = 1e-12
RESULTS = ("xnext", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu")


def hector_thrusters() -> list[Thruster]:
    d, c = 0.1525, 1e-6 / 6.6e-5
    layout = [((d, 0, 0), "ccw"), ((0, d, 0), "cw"), ((-d, 0, 0), "ccw"), ((0, -d, 0), "cw")]
    return [Thruster(pin.SE3(np.eye(3), np.array(p, dtype=float)), c, s) for p, s in layout]


def actuation_of(name: str, state: dk.StateMultibody):
    if name == "hector":
        return ActuationThrusters(state, hector_thrusters())
    if name == "solo12":
        return ActuationFloatingBase(state)
    return ActuationFull(state)


def rich_costs(state: dk.StateMultibody, nu: int, frame: str, rng,
               terminal: bool = False) -> dc.CostSum:
    """Every residual and activation of the library in one sum (no control on terminal
    nodes), with random references."""
    nv = state.nv
    costs = dc.CostSum(state, nu)
    costs.add("state", dc.ResidualState(state, state.rand(rng), nu), 0.3,
              dc.ActivationWeightedQuad(rng.uniform(0.5, 2.0, state.ndx)))
    costs.add("placement", dc.ResidualFramePlacement(
        state, frame, pin.SE3(pin.exp3(rng.uniform(-1, 1, 3)), rng.standard_normal(3)), nu), 2.0)
    costs.add("translation", dc.ResidualFrameTranslation(state, frame, rng.standard_normal(3),
                                                         nu), 1.5)
    costs.add("rotation", dc.ResidualFrameRotation(state, frame, pin.exp3(rng.uniform(-1, 1, 3)),
                                                   nu), 0.7)
    costs.add("velocity_local", dc.ResidualFrameVelocity(state, frame, rng.standard_normal(6),
                                                         pin.LOCAL, nu), 0.4)
    costs.add("velocity_lwa", dc.ResidualFrameVelocity(state, frame, rng.standard_normal(6),
                                                       pin.LOCAL_WORLD_ALIGNED, nu), 0.2)
    costs.add("com", dc.ResidualCoMPosition(state, rng.standard_normal(3), nu), 0.9)
    costs.add("velocity_barrier", dc.ResidualState(state, state.zero(), nu), 1.1,
              dc.ActivationWeightedQuadBarrier(np.r_[np.full(nv, -np.inf), -0.3 * np.ones(nv)],
                                               np.r_[np.full(nv, np.inf), 0.3 * np.ones(nv)],
                                               rng.uniform(0.5, 2.0, state.ndx)))
    if not terminal:
        costs.add("control", dc.ResidualControl(state, nu, rng.standard_normal(nu)), 0.05)
        costs.add("control_barrier", dc.ResidualControl(state, nu), 0.5,
                  dc.ActivationQuadBarrier(-0.5 * np.ones(nu), 0.5 * np.ones(nu)))
    return costs


def rich_problem(name: str, integrator: str, rng, armature: bool = False, actuation=None,
                 n: int = N) -> dk.ShootingProblem:
    state = dk.StateMultibody(robot_model(name))
    actuation = actuation_of(name, state) if actuation is None else actuation(state)
    nu, frame = actuation.nu, FRAME[name]
    arm = rng.uniform(0.05, 0.5, state.nv) if armature else None
    Integrator = INTEGRATORS[integrator]
    running = Integrator(FreeFwdDynamics(state, actuation, rich_costs(state, nu, frame, rng),
                                         armature=arm), 0.01)
    terminal = Integrator(FreeFwdDynamics(state, actuation,
                                          rich_costs(state, nu, frame, rng, terminal=True),
                                          armature=arm), 0.01)
    return dk.ShootingProblem(state.zero(), [running] * n, terminal)


def random_point(problem: dk.ShootingProblem, rng, scale: float = 0.5):
    xs = np.array([problem.state.rand(rng) for _ in range(problem.N + 1)])
    xs[:, problem.state.nq:] *= scale
    us = scale * rng.standard_normal((problem.N, problem.nu))
    return xs, us


def per_node(problem: dk.ShootingProblem, xs, us) -> dict:
    """Every node evaluated on fresh data by the per-node calc and calc_diff."""
    out = {name: [] for name in RESULTS + ("cost",)}
    for k, model in enumerate(problem.running_models + [problem.terminal_model]):
        data = model.create_data()
        u = us[k] if k < problem.N else None
        model.calc(data, xs[k], u)
        model.calc_diff(data, xs[k], u)
        out["cost"].append(data.cost)
        for name in RESULTS:
            if k < problem.N or name in ("Lx", "Lxx"):
                out[name].append(np.array(getattr(data, name)))
    return {name: np.array(values) for name, values in out.items()}


def assert_close(actual, expected, tol=TOL, what=""):
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, what
    scale = max(1.0, float(np.abs(expected).max())) if expected.size else 1.0
    err = float(np.abs(actual - expected).max()) / scale if expected.size else 0.0
    assert err <= tol, f"{what}: relative error {err:.2e} > {tol:.0e}"


def assert_matches_per_node(problem, xs, us, tol=TOL):
    ref = per_node(problem, xs, us)
    cost = problem.calc(xs, us)
    problem.calc_diff(xs, us, recalc=False)
    assert_close(problem.costs, ref["cost"], tol, "costs")
    assert cost == pytest.approx(ref["cost"].sum(), rel=tol, abs=tol)
    assert_close(problem.xnext, ref["xnext"], tol, "xnext")
    for name in ("Fx", "Fu", "Lu", "Lxu", "Luu"):
        assert_close(getattr(problem, name), ref[name], tol, name)
    for name in ("Lx", "Lxx"):
        assert_close(getattr(problem, name), ref[name], tol, name)
    return ref


# -- a node as a batch of one, against the problem's stacks -------------------------------------------

@pytest.mark.parametrize("integrator", list(INTEGRATORS))
@pytest.mark.parametrize("name", ROBOTS)
def test_batched_calc_and_calc_diff_match_per_node(name, integrator, rng):
    problem = rich_problem(name, integrator, rng)
    for _ in range(2):
        assert_matches_per_node(problem, *random_point(problem, rng))


@pytest.mark.parametrize("integrator", ["euler", "semi-implicit"])
@pytest.mark.parametrize("name", ROBOTS)
def test_batched_with_armature(name, integrator, rng):
    problem = rich_problem(name, integrator, rng, armature=True)
    assert_matches_per_node(problem, *random_point(problem, rng))


@pytest.mark.parametrize("name, build", [
    ("panda", lambda s: ActuationSelect(s, ["panda_joint5", "panda_joint2"])),
    ("solo12", lambda s: ActuationSelect(s, ["root_joint", "HR_KFE"])),
    ("panda", lambda s: LinearActuation(s, np.random.default_rng(3).standard_normal((7, 4)))),
])
def test_batched_with_other_actuations(name, build, rng):
    problem = rich_problem(name, "semi-implicit", rng, actuation=build)
    assert_matches_per_node(problem, *random_point(problem, rng))


@pytest.mark.parametrize("integrator", list(INTEGRATORS))
def test_reference_problems_match_per_node(integrator, rng):
    for build in (dk.problems.panda_reaching, dk.problems.quadrotor):
        problem = build(N=7, integrator=integrator)
        assert_matches_per_node(problem, *random_point(problem, rng))


def test_batched_leaves_each_nodes_data_as_the_per_node_path(rng):
    """After a batched calc and calc_diff every node's own data (next state, cost,
    acceleration, term costs, residuals, activation values) hold what calc gives."""
    problem = rich_problem("solo12", "semi-implicit", rng)
    xs, us = random_point(problem, rng)
    problem.calc(xs, us)
    problem.calc_diff(xs, us, recalc=False)
    model = problem.running_models[0]
    for k, data in enumerate(problem.running_datas):
        fresh = model.create_data()
        model.calc(fresh, xs[k], us[k])
        model.calc_diff(fresh, xs[k], us[k])
        assert data.cost == pytest.approx(fresh.cost, rel=TOL)
        assert_close(data.xnext, fresh.xnext)
        assert_close(data.dx, fresh.dx)
        assert_close(data.Dx, fresh.Dx)
        d, f = data.differential, fresh.differential
        assert d.cost == pytest.approx(f.cost, rel=TOL)
        for name in ("xout", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
            assert_close(getattr(d, name), getattr(f, name), what=name)
        assert_close(d.actuation.tau, f.actuation.tau)
        assert d.costs.cost == pytest.approx(f.costs.cost, rel=TOL)
        for term, tdata in d.costs.terms.items():
            other = f.costs.terms[term]
            assert tdata.cost == pytest.approx(other.cost, rel=TOL, abs=1e-14), term
            assert tdata.activation.a == pytest.approx(other.activation.a, rel=TOL, abs=1e-14)
            assert_close(tdata.residual.r, other.residual.r, what=term)
            assert_close(tdata.residual.Rx, other.residual.Rx, what=term)
            assert_close(tdata.activation.Ar, other.activation.Ar, what=term)
            assert_close(tdata.activation.Arr, other.activation.Arr, what=term)


def test_per_node_calls_between_batched_calls(rng):
    """A per-node calc on a node (as the forward pass and DDP do) writes through the same
    stacks that the batched calc_diff reads."""
    problem = rich_problem("hector", "semi-implicit", rng)
    xs, us = random_point(problem, rng)
    problem.calc(xs, us)
    xs2, us2 = random_point(problem, rng)
    for k, (model, data) in enumerate(zip(problem.running_models, problem.running_datas)):
        model.calc(data, xs2[k], us2[k])
    problem.terminal_model.calc(problem.terminal_data, xs2[-1], None)
    problem.calc_diff(xs2, us2, recalc=False)
    ref = per_node(problem, xs2, us2)
    for name in ("Fx", "Fu", "Lx", "Lxx", "Lxu", "Luu"):
        assert_close(getattr(problem, name), ref[name], what=name)


def test_batched_follows_term_changes(rng):
    """Switching terms off and on, adding and removing terms and changing weights between
    batched calls (and per-node calls) lays the stacks out anew."""
    problem = rich_problem("panda", "semi-implicit", rng)
    costs = problem.running_models[0].differential.costs
    state = problem.state
    xs, us = random_point(problem, rng)
    assert_matches_per_node(problem, xs, us)
    costs.set_active("placement", False)
    costs.terms["rotation"].weight = 5.0
    assert_matches_per_node(problem, xs, us)
    model, data = problem.running_models[2], problem.running_datas[2]
    costs.set_active("placement", True)
    model.calc(data, xs[2], us[2])  # node 2 laid out on its own
    costs.set_active("placement", False)
    costs.set_active("placement", True)
    assert_matches_per_node(problem, xs, us)
    costs.terms["com"].active = False
    costs.add("late", dc.ResidualState(state, state.rand(rng), problem.nu), 0.8)
    assert_matches_per_node(problem, xs, us)
    costs.remove("late")
    costs.remove("translation")
    costs.add("translation", dc.ResidualFrameTranslation(state, "panda_hand", np.ones(3),
                                                         problem.nu), 3.0)
    assert_matches_per_node(problem, xs, us)
    for name in list(costs.terms):
        costs.set_active(name, False)
    assert_matches_per_node(problem, xs, us)


class Doubled(dc.ResidualFrameTranslation):
    """A user's residual: its own calc and calc_diff, so the batched defaults loop."""

    def calc(self, rdata, x, u):
        super().calc(rdata, x, u)
        rdata.r *= 2.0

    def calc_diff(self, rdata, x, u):
        super().calc_diff(rdata, x, u)
        rdata.Rx *= 2.0


class Cubic(dc.Activation):
    """A user's activation a = sum r^4 / 4 + r_0 r_1 (off-diagonal Hessian)."""

    def calc(self, adata, r):
        adata.a = 0.25 * float(np.sum(r ** 4)) + r[0] * r[1]

    def calc_diff(self, adata, r):
        adata.Ar[:] = r ** 3
        adata.Ar[0] += r[1]
        adata.Ar[1] += r[0]
        adata.Arr[:] = np.diag(3 * r ** 2)
        adata.Arr[0, 1] = adata.Arr[1, 0] = 1.0


def test_user_residuals_and_activations_take_the_default_loops(rng):
    state = dk.StateMultibody(robot_model("panda"))
    actuation = ActuationFull(state)
    costs = dc.CostSum(state, 7)
    costs.add("doubled", Doubled(state, "panda_hand", rng.standard_normal(3), 7), 1.0,
              Cubic(3))
    costs.add("control", dc.ResidualControl(state, 7), 0.1)
    model = IntegratedSemiImplicitEuler(FreeFwdDynamics(state, actuation, costs), 0.02)
    terminal = IntegratedSemiImplicitEuler(FreeFwdDynamics(state, actuation), 0.02)
    problem = dk.ShootingProblem(state.zero(), [model] * N, terminal)
    assert_matches_per_node(problem, *random_point(problem, rng))


class ShiftedEuler(IntegratedSemiImplicitEuler):
    """A user's integrator with its own calc and calc_diff (a constant added to the cost)."""

    def calc(self, data, x, u=None):
        super().calc(data, x, u)
        data.cost += 1.0

    def calc_diff(self, data, x, u=None):
        super().calc_diff(data, x, u)
        data.Lx += 0.5


class DampedDynamics(FreeFwdDynamics):
    """A user's dynamics: its own calc (a damped acceleration) and calc_diff."""

    def calc(self, data, x, u=None, with_cost=True):
        super().calc(data, x, u, with_cost)
        if u is not None:
            data.xout -= 0.1 * x[self.state.nq:]

    def calc_diff(self, data, x, u=None, with_cost=True):
        super().calc_diff(data, x, u, with_cost)
        if u is not None:
            data.Fx[:, self.nv:] -= 0.1 * np.eye(self.nv)


class ScaledCosts(dc.CostSum):
    """A user's cost sum with its own calc and calc_diff (everything doubled)."""

    def calc(self, cdata, x, u=None):
        super().calc(cdata, x, u)
        cdata.cost *= 2.0

    def calc_diff(self, cdata, x, u=None):
        super().calc_diff(cdata, x, u)
        for name in ("Lx", "Lu", "Lxx", "Lxu", "Luu"):
            getattr(cdata, name)[...] *= 2.0


@pytest.mark.parametrize("name", ["panda", "hector"])
def test_subclasses_with_their_own_calc_keep_it(name, rng):
    """A subclass that redefines calc / calc_diff at any level is evaluated through its
    own methods by the batched paths and the forward pass."""
    state = dk.StateMultibody(robot_model(name))
    actuation = actuation_of(name, state)
    nu, frame = actuation.nu, FRAME[name]

    def scaled(terminal=False):
        costs = ScaledCosts(state, nu)
        costs.add("state", dc.ResidualState(state, state.rand(rng), nu), 0.3)
        costs.add("goal", dc.ResidualFrameTranslation(state, frame, np.ones(3), nu), 1.0)
        if not terminal:
            costs.add("control", dc.ResidualControl(state, nu), 0.1)
        return costs

    for model in (ShiftedEuler(FreeFwdDynamics(state, actuation, scaled()), 0.01),
                  IntegratedSemiImplicitEuler(DampedDynamics(state, actuation, scaled()), 0.01),
                  IntegratedEuler(FreeFwdDynamics(state, actuation, scaled()), 0.01)):
        terminal = IntegratedEuler(FreeFwdDynamics(state, actuation, scaled(True)), 0.01)
        problem = dk.ShootingProblem(state.zero(), [model] * N, terminal)
        xs, us = random_point(problem, rng, scale=0.3)
        assert_matches_per_node(problem, xs, us)
        us = 0.3 * rng.standard_normal((problem.N, problem.nu))
        rolled = problem.rollout(us)
        x = problem.x0.copy()
        for k in range(problem.N):
            data = model.create_data()
            model.calc(data, x, us[k])
            assert problem.costs[k] == pytest.approx(data.cost, rel=TOL)
            assert_close(rolled[k + 1], data.xnext, what="rollout")
            x = data.xnext.copy()


def test_costs_must_be_a_cost_sum():
    state = dk.StateMultibody(robot_model("panda"))
    with pytest.raises(ValueError, match="costs: expected a ddpkit.costs.CostSum"):
        FreeFwdDynamics(state, ActuationFull(state), object())


def test_several_runs_and_models(rng):
    """Runs of different models (and dt) in one problem: each run is its own batch."""
    state = dk.StateMultibody(robot_model("hector"))
    actuation = actuation_of("hector", state)
    dyn = FreeFwdDynamics(state, actuation, rich_costs(state, 4, "base_link", rng))
    a, b = IntegratedSemiImplicitEuler(dyn, 0.01), IntegratedSemiImplicitEuler(dyn, 0.03)
    c = IntegratedEuler(FreeFwdDynamics(state, actuation), 0.02)
    terminal = IntegratedSemiImplicitEuler(
        FreeFwdDynamics(state, actuation, rich_costs(state, 4, "base_link", rng, True)), 0.01)
    problem = dk.ShootingProblem(state.zero(), [a] * 3 + [b] * 2 + [c] * 2 + [a] * 2, terminal)
    assert len(problem.runs) == 4
    assert_matches_per_node(problem, *random_point(problem, rng))


# -- the forward pass ------------------------------------------------------------------------

def default_rollout(problem, xs, us, k, K, alpha, gaps, clamp):
    """forward_pass with every model's rollout replaced by ActionModel's generic loop."""
    saved = []
    for model in {id(m): m for m in problem.running_models}.values():
        saved.append((model, model.__dict__.get("rollout")))
        model.rollout = ActionModel.rollout.__get__(model)
    try:
        xs_out, us_out = np.zeros_like(xs), np.zeros_like(us)
        cost = forward_pass(problem, xs, us, k, K, alpha, xs_out, us_out, gaps, clamp)
        return cost, xs_out, us_out, problem.costs.copy(), problem.xnext.copy()
    finally:
        for model, method in saved:
            del model.rollout
            if method is not None:
                model.rollout = method


@pytest.mark.parametrize("clamp", [False, True])
@pytest.mark.parametrize("integrator", ["euler", "semi-implicit"])
@pytest.mark.parametrize("name", ROBOTS)
def test_compiled_rollout_matches_the_per_node_loop(name, integrator, clamp, rng):
    problem = rich_problem(name, integrator, rng)
    for m in {id(m): m for m in problem.running_models}.values():
        m.u_lb, m.u_ub = -0.4 * np.ones(problem.nu), 0.4 * np.ones(problem.nu)
    assert_rollout_matches_the_per_node_loop(problem, rng, clamp)


def assert_rollout_matches_the_per_node_loop(problem, rng, clamp=False):
    """The compiled forward pass of a fresh problem on the same models against ActionModel's
    per-node loop, at three alphas, then calc_diff at its point against per-node data."""
    problem = dk.ShootingProblem(problem.x0, problem.running_models, problem.terminal_model)
    state = problem.state
    x0 = state.rand(rng)
    x0[state.nq:] *= 0.1
    problem.x0 = x0
    us = 0.3 * rng.standard_normal((problem.N, problem.nu))
    xs = problem.rollout(us)  # a trajectory with small gaps, as FDDP's iterates
    xs = np.array([state.integrate(x, 1e-3 * rng.standard_normal(state.ndx)) for x in xs])
    problem.calc(xs, us)
    gaps = problem.gaps(xs)
    k = 0.1 * rng.standard_normal((problem.N, problem.nu))
    K = 0.01 * rng.standard_normal((problem.N, problem.nu, problem.ndx))
    for alpha, g in ((1.0, None), (0.5, gaps), (0.25, gaps)):
        ref = default_rollout(problem, xs, us, k, K, alpha, g, clamp)
        xs_out, us_out = np.zeros_like(xs), np.zeros_like(us)
        cost = forward_pass(problem, xs, us, k, K, alpha, xs_out, us_out, g, clamp)
        assert cost == pytest.approx(ref[0], rel=TOL)
        assert_close(xs_out, ref[1], what="xs")
        assert_close(us_out, ref[2], what="us")
        assert_close(problem.costs, ref[3], what="costs")
        assert_close(problem.xnext, ref[4], what="xnext")
        for kk, data in enumerate(problem.running_datas):
            assert data.cost == pytest.approx(problem.costs[kk], rel=TOL)
        # calc_diff right after the rollout (recalc=False) sees the rollout's point.
        problem.calc_diff(xs_out, us_out, recalc=False)
        fresh = per_node(problem, xs_out, us_out)
        for n in ("Fx", "Fu", "Lx", "Lxx", "Lxu", "Luu"):
            assert_close(getattr(problem, n), fresh[n], tol=1e-11, what=n)


@pytest.mark.parametrize("build", [dk.problems.panda_reaching, dk.problems.quadrotor])
def test_rollout_reports_non_finite_states(build):
    problem = build(N=5)
    xs = np.array([problem.x0] * 6)
    us = np.full((5, problem.nu), 1e300)
    problem.calc(xs, us)
    k, K = np.zeros((5, problem.nu)), np.zeros((5, problem.nu, problem.ndx))
    assert forward_pass(problem, xs, us, k, K, 1.0, xs.copy(), us.copy()) == np.inf
    with np.errstate(all="ignore"):
        rolled = problem.rollout(us)
    assert not (np.isfinite(rolled).all() and np.isfinite(problem.costs).all())


@pytest.mark.parametrize("integrator", ["euler", "semi-implicit"])
@pytest.mark.parametrize("name", ROBOTS)
def test_problem_rollout_matches_node_by_node_calc(name, integrator, rng):
    """problem.rollout (a forward pass without feedback, where xs is xs_out itself) gives
    the states and costs of calc node after node."""
    problem = rich_problem(name, integrator, rng)
    x0 = problem.state.rand(rng)
    x0[problem.state.nq:] *= 0.1
    problem.x0 = x0
    us = 0.3 * rng.standard_normal((problem.N, problem.nu))
    xs = problem.rollout(us)
    model = problem.running_models[0]
    x = x0.copy()
    for k in range(problem.N):
        data = model.create_data()
        model.calc(data, x, us[k])
        assert problem.costs[k] == pytest.approx(data.cost, rel=TOL)
        assert_close(problem.xnext[k], data.xnext, what="xnext")
        assert_close(xs[k + 1], data.xnext, what="xs")
        x = data.xnext.copy()


# -- solvers: a per-node subclass solves as the stacks do --------------------------------------------------

class PerNodeSemiImplicit(IntegratedSemiImplicitEuler):
    """The integrator written per node by a user (calling the library's node forms): its
    batch forms become loops over its calc and calc_diff, its rollout the generic loop."""

    def calc(self, data, x, u=None):
        super().calc(data, x, u)

    def calc_diff(self, data, x, u=None):
        super().calc_diff(data, x, u)


def per_node_problem(problem: dk.ShootingProblem) -> dk.ShootingProblem:
    def convert(model):
        return PerNodeSemiImplicit(model.differential, model.dt)
    run = convert(problem.running_models[0])
    per = dk.ShootingProblem(problem.x0, [run] * problem.N, convert(problem.terminal_model))
    per.default_us = problem.default_us
    return per


@pytest.mark.parametrize("build", [dk.problems.panda_reaching, dk.problems.quadrotor])
def test_fddp_iterations_and_cost_unchanged(build):
    problem = build()
    reference = per_node_problem(build())
    guess = ([problem.x0] * (problem.N + 1), problem.initial_us())
    ours = dk.FDDP(problem).solve(*guess, maxiter=200)
    theirs = dk.FDDP(reference).solve(*guess, maxiter=200)
    assert ours.converged and theirs.converged
    assert ours.iterations == theirs.iterations
    assert ours.cost == pytest.approx(theirs.cost, rel=1e-10)
    np.testing.assert_allclose(ours.xs, theirs.xs, atol=1e-8)


# -- states on stacks -----------------------------------------------------------------

@pytest.mark.parametrize("name", ROBOTS + ("vector",))
def test_state_batch_helpers_match_the_per_point_methods(name, rng):
    state = dk.StateVector(5) if name == "vector" else dk.StateMultibody(robot_model(name))
    n = 4
    x0s = np.array([state.rand(rng) for _ in range(n)])
    x1s = np.array([state.rand(rng) for _ in range(n)])
    dxs = rng.standard_normal((n, state.ndx))
    out = np.zeros((n, state.ndx))
    state.diff_batch(x0s, x1s, out)
    assert_close(out, [state.diff(a, b) for a, b in zip(x0s, x1s)])
    state.diff_batch(x0s[0], x1s, out)
    assert_close(out, [state.diff(x0s[0], b) for b in x1s])
    xout = np.zeros((n, state.nx))
    state.integrate_batch(x0s, dxs, xout)
    assert_close(xout, [state.integrate(a, d) for a, d in zip(x0s, dxs)])
    Jx, Jdx = np.zeros((n, state.ndx, state.ndx)), np.zeros((n, state.ndx, state.ndx))
    state.Jintegrate_batch(x0s, dxs, Jx, Jdx)
    for i in range(n):
        ref = state.Jintegrate(x0s[i], dxs[i])
        assert_close(Jx[i], ref[0])
        assert_close(Jdx[i], ref[1])


def test_euclidean_flags():
    assert dk.StateVector(3).euclidean
    assert dk.StateMultibody(robot_model("panda")).euclidean
    assert not dk.StateMultibody(robot_model("hector")).euclidean
    assert not dk.StateMultibody(robot_model("solo12")).euclidean

    class Odd(dk.StateVector):
        def integrate(self, x, dx):
            return super().integrate(x, 2 * dx)

    odd = Odd(2)
    assert not odd.euclidean and not odd.pinocchio_ops
    out = np.zeros((1, 2))
    odd.integrate_batch(np.zeros((1, 2)), np.ones((1, 2)), out)
    assert out.tolist() == [[2.0, 2.0]]  # the subclass's own integrate


class ResidualHandHeight(dc.Residual):
    """A user's residual that reads the node's own pinocchio data in calc and calc_diff."""

    needs = frozenset({"frames", "jacobians"})

    def __init__(self, state, nu):
        super().__init__(state, 1, nu)
        self.fid = state.pin_model.getFrameId("panda_hand")

    def calc(self, rdata, x, u):
        rdata.r[0] = rdata.pinocchio.oMf[self.fid].translation[2]

    def calc_diff(self, rdata, x, u):
        J = pin.getFrameJacobian(self.state.pin_model, rdata.pinocchio, self.fid,
                                 pin.LOCAL_WORLD_ALIGNED)
        rdata.Rx[0, :self.state.nv] = J[2]


def test_a_per_node_residual_runs_inside_the_node_loop(rng):
    """A user residual written per node (reading rdata.pinocchio) runs right after each
    node's Pinocchio calls, in the stack's one workspace: the results match the per-node
    path and the built-in translation residual's z row, through calc, calc_diff and the
    forward pass; no node keeps a pinocchio.Data of its own."""
    problem = rich_problem("panda", "semi-implicit", rng)
    costs = problem.running_models[0].differential.costs
    costs.add("height", ResidualHandHeight(problem.state, problem.nu), 0.7)
    costs.add("hand", dc.ResidualFrameTranslation(problem.state, "panda_hand", np.zeros(3),
                                                  problem.nu), 0.0)
    xs, us = random_point(problem, rng)
    assert_matches_per_node(problem, xs, us)
    (model, _, _, stack), = problem.runs
    for k, data in enumerate(problem.running_datas):
        terms = data.differential.costs.terms
        assert terms["height"].residual.r[0] == terms["hand"].residual.r[2]
        np.testing.assert_array_equal(terms["height"].residual.Rx[0],
                                      terms["hand"].residual.Rx[2])
        assert data.differential.pinocchio is stack.differential.pinocchio
    assert_rollout_matches_the_per_node_loop(problem, rng)
    costs.set_active("height", False)
    assert_matches_per_node(problem, xs, us)


def test_a_class_writes_one_form_of_each_method():
    with pytest.raises(TypeError, match="defines both calc and calc_batch"):
        class Both(ActionModel):
            def calc(self, data, x, u=None):
                pass

            def calc_batch(self, stack, xs, us=None):
                pass
    with pytest.raises(TypeError, match="defines both calc_diff and calc_diff_batch"):
        class BothResidual(dc.Residual):
            def calc_diff(self, rdata, x, u):
                pass

            def calc_diff_batch(self, stack, xs, us):
                pass


def test_data_fields_are_views_that_cannot_be_rebound():
    model = dk.CartPoleModel()
    data = model.create_data()
    with pytest.raises(AttributeError, match="write it in place"):
        data.Fx = np.eye(4)
    data.Fx[:] = np.eye(4)
    data.cost = 3.0
    assert data.cost == 3.0 and data.stack.cost[0] == 3.0
    data.note = "a node's own scratch"
    assert data.note == "a node's own scratch"


class HeavyCartPole(dk.CartPoleModel):
    """A user's cart-pole written per node: the library's dynamics, ten times the cost."""

    def calc(self, data, x, u=None):
        super().calc(data, x, u)
        data.cost *= 10.0

    def calc_diff(self, data, x, u=None):
        super().calc_diff(data, x, u)
        for name in ("Lx", "Lu", "Lxx", "Lxu", "Luu"):
            getattr(data, name)[...] *= 10.0


class ShiftedLQ(dk.LQModel):
    """A user's LQ model written per node: the next state shifted by one."""

    def calc(self, data, x, u=None):
        super().calc(data, x, u)
        if u is not None:
            data.xnext += 1.0


def test_analytic_subclasses_are_solved_as_written():
    """A user subclass of CartPoleModel or LQModel that writes calc / calc_diff is what the
    problem evaluates, rolls out and line-searches (its parent's compiled rollout and
    exact second-order terms are dropped at definition)."""
    assert HeavyCartPole.rollout is ActionModel.rollout
    assert HeavyCartPole.dynamics_hessian is ActionModel.dynamics_hessian
    assert not HeavyCartPole.exact_cost_hessian
    running, terminal = HeavyCartPole(R=0.01), HeavyCartPole(Q=[1e3, 1e4, 1e2, 1e3], R=0.0)
    problem = dk.ShootingProblem([0.0, np.pi, 0.0, 0.0], [running] * 60, terminal)
    result = dk.FDDP(problem, tol_grad=1e-4).solve(maxiter=300)  # ten times the cost
    assert result.converged, result.status
    own = 0.0
    for k in range(problem.N):
        data = running.create_data()
        running.calc(data, result.xs[k], result.us[k])
        np.testing.assert_allclose(data.xnext, result.xs[k + 1], atol=1e-9)
        own += data.cost
    data = terminal.create_data()
    terminal.calc(data, result.xs[-1])
    assert result.cost == pytest.approx(own + data.cost, rel=1e-12)
    A, B = np.eye(2), np.array([[0.0], [1.0]])
    lq = dk.ShootingProblem(np.zeros(2), [ShiftedLQ(A, B, Q=np.eye(2), R=np.eye(1))] * 5,
                            dk.LQModel.terminal(np.eye(2)))
    xs = lq.rollout(np.zeros((5, 1)))
    np.testing.assert_allclose(xs[:, 0], np.arange(6.0))


class DoubledFull(ActuationFull):
    """A user's actuation with its own calc (tau = 2 u): not the compiled tau = S u."""

    def calc(self, data, x, u):
        data.tau[:] = 2.0 * u

    def calc_diff(self, data, x, u):
        data.dtau_du[:] = 2.0 * np.eye(self.nv)


@pytest.mark.parametrize("name, actuation, compiled", [
    ("panda", ActuationFull, True), ("hector", None, True), ("solo12", None, True),
    ("panda", lambda s: ActuationSelect(s, ["panda_joint2", "panda_joint4"]), True),
    ("panda", DoubledFull, False)])
def test_forward_pass_compiles_tau_equal_S_u(name, actuation, compiled, rng):
    """Every linear actuation of the library takes the compiled forward pass (a plan), a
    subclass with its own calc the per-node one; both match the per-node loop."""
    problem = rich_problem(name, "semi-implicit", rng, actuation=actuation)
    problem.calc(*random_point(problem, rng))
    (model, _, _, stack), = problem.runs
    plan = model.differential.affine_plan(stack.differential)
    assert (plan is not None) == compiled
    assert_rollout_matches_the_per_node_loop(problem, rng)
