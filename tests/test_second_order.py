"""Exact DDP's second-order terms on free-dynamics Euler nodes (ddpkit.multibody.second_order)
against the generic central differences of whole nodes (ActionModel.second_order_terms), and
the residuals' curvature kernels against differences of their Jacobians."""

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from conftest import robot_model
from ddpkit.costs.curvature import (add_log6_hessians, column_ancestors,
                                    exp_jacobian_contraction, log6_hessian, translation_hessian)
from ddpkit.multibody.second_order import euler_terms


def random_point(problem, rng, spread=0.3):
    state = problem.state
    xs = np.array([state.integrate(problem.x0, spread * rng.standard_normal(state.ndx))
                   for _ in range(problem.N + 1)])
    us = problem.initial_us() + 0.5 * rng.standard_normal((problem.N, problem.nu))
    return xs, us


def assert_terms_match_differences(problem, rng, nodes=(0, 7)):
    """Every run's batch terms (not the generic fallback) equal the central differences of
    whole nodes at random points and multipliers, running and terminal nodes."""
    xs, us = random_point(problem, rng)
    problem.calc_diff(xs, us)
    model, a, b, stack = problem.runs[0]
    terms = euler_terms(model, stack, xs[a:b], us[a:b])
    assert terms is not None
    for i in nodes:
        lam = rng.standard_normal(problem.ndx)
        exact = [t.copy() for t in terms(i, lam)]
        reference = dk.ActionModel.second_order_terms(model, problem.running_datas[a + i],
                                                      xs[a + i], us[a + i], lam)
        for name, e, r in zip(("Hxx", "Hux", "Huu"), exact, reference):
            assert np.abs(e - r).max() <= 1e-6 * max(1.0, np.abs(r).max()), (i, name)
    terminal = euler_terms(problem.terminal_model, problem.terminal_stack, xs[-1:], None)
    reference = dk.ActionModel.second_order_terms(problem.terminal_model, problem.terminal_data,
                                                  xs[-1], None, None)[0]
    scale = max(1.0, np.abs(reference).max())
    assert np.abs(terminal(0, None)[0] - reference).max() <= 1e-6 * scale


@pytest.mark.parametrize("integrator", ["semi-implicit", "euler"])
def test_panda_terms_match_differences(integrator, rng):
    assert_terms_match_differences(dk.problems.panda_reaching(N=10, integrator=integrator), rng)


@pytest.mark.parametrize("integrator", ["semi-implicit", "euler"])
def test_quadrotor_terms_match_differences(integrator, rng):
    """A free-flyer: the SE(3) curvature of the step and of the state and placement costs."""
    assert_terms_match_differences(dk.problems.quadrotor(N=10, integrator=integrator), rng)


def test_panda_with_armature_terms_match_differences(rng):
    problem = dk.problems.panda_reaching(N=10)
    problem.running_models[0].differential.armature = np.linspace(0.1, 0.4, 7)
    assert_terms_match_differences(problem, rng)


def test_quadrotor_with_armature_terms_match_differences(rng):
    """The free body's closed form with M = I + diag(armature)."""
    problem = dk.problems.quadrotor(N=10)
    problem.running_models[0].differential.armature = np.linspace(0.01, 0.06, 6)
    assert_terms_match_differences(problem, rng)


def test_floating_base_with_joints_terms_match_differences(rng):
    """solo12: a free-flyer and 12 revolute joints (Hamel's velocity terms couple them)."""
    model = robot_model("solo12")
    state = dk.StateMultibody(model)
    actuation = dk.ActuationFloatingBase(state)
    x0 = np.concatenate([model.referenceConfigurations["standing"], np.zeros(model.nv)])
    costs = dk.CostSum(state, actuation.nu)
    costs.add("state", dk.costs.ResidualState(state, x0, actuation.nu), 1.0)
    costs.add("control", dk.costs.ResidualControl(state, actuation.nu), 1e-3)
    terminal = dk.CostSum(state, actuation.nu)
    terminal.add("state", dk.costs.ResidualState(state, x0, actuation.nu), 10.0)
    running = dk.IntegratedSemiImplicitEuler(dk.FreeFwdDynamics(state, actuation, costs), 0.01)
    last = dk.IntegratedSemiImplicitEuler(dk.FreeFwdDynamics(state, actuation, terminal), 0.01)
    problem = dk.ShootingProblem(x0, [running] * 3, last)
    assert_terms_match_differences(problem, rng, nodes=(0, 2))


def test_models_outside_the_closed_forms_keep_the_generic_terms(rng):
    """RK4 has no batch terms (the generic per-node ones are used); a residual without
    curvature (a frame translation on a free-flyer) sends its node to the generic ones."""
    rk4 = dk.problems.panda_reaching(N=3, integrator="rk4")
    xs, us = random_point(rk4, rng)
    rk4.calc_diff(xs, us)
    model, a, b, stack = rk4.runs[0]
    lam = rng.standard_normal(rk4.ndx)
    batch = model.second_order_batch(stack, xs[a:b], us[a:b])(1, lam)
    generic = model.second_order_terms(rk4.running_datas[1], xs[1], us[1], lam)
    assert all(np.array_equal(p, q) for p, q in zip(batch, generic))
    quad = dk.problems.quadrotor(N=3)
    costs = quad.running_models[0].differential.costs
    costs.add("window", dk.costs.ResidualFrameTranslation(quad.state, quad.info.frame_id,
                                                          np.zeros(3), quad.nu), 1.0)
    xs, us = random_point(quad, rng)
    quad.calc_diff(xs, us)
    model, a, b, stack = quad.runs[0]
    assert euler_terms(model, stack, xs[a:b], us[a:b]) is None


def test_translation_hessian_matches_jacobian_differences(rng):
    problem = dk.problems.panda_reaching(N=1)
    model, fid = problem.info.robot_model, problem.info.frame_id
    data = model.createData()

    def jacobian(q):
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        return pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED).copy()

    q, w, h = pin.randomConfiguration(model), rng.standard_normal(3), 1e-6
    J, p = jacobian(q), data.oMf[fid].translation.copy()
    H = np.zeros((1, model.nv, model.nv))
    translation_hessian(J[None], p[None], column_ancestors(model), w[None], H)
    steps = h * np.eye(model.nv)
    reference = np.array([w @ (jacobian(q + e)[:3] - jacobian(q - e)[:3]) / (2 * h)
                          for e in steps]).T
    np.testing.assert_allclose(H[0], 0.5 * (reference + reference.T), atol=1e-8)


def test_log6_hessian_matches_value_differences(rng):
    E, w, h = pin.SE3.Random(), rng.standard_normal(6), 1e-3

    def phi(d):
        return w @ pin.log6(E * pin.exp6(d)).vector

    steps = h * np.eye(6)
    reference = np.array([[(phi(a + b) - phi(a - b) - phi(b - a) + phi(-a - b)) / (4 * h * h)
                           for b in steps] for a in steps])
    np.testing.assert_allclose(log6_hessian(E, w), reference, atol=1e-5)


@pytest.mark.parametrize("translation", [1.0, 10.0])
def test_log6_hessians_match_pinocchios_jlog6(translation, rng):
    """The batch kernel (Jr and its inverse from the series) against the same formula with
    Pinocchio's Jlog6, -Jlog6' Y(Jlog6' w) Jlog6 symmetrised, through a Jacobian J."""
    n, m = 5, 8
    Es = [pin.SE3(pin.exp3(rng.uniform(-3, 3) * pin.utils.rand(3).ravel() / 2),
                  translation * rng.standard_normal(3)) for _ in range(n)]
    w, J = rng.standard_normal((n, 6)), rng.standard_normal((6, m))
    H = np.zeros((n, m + 2, m + 2))
    add_log6_hessians(np.array([pin.log6(E).vector for E in Es]), w, J, 2, H)
    for i, E in enumerate(Es):
        Jinv, Y = pin.Jlog6(E), np.empty((6, 6))
        exp_jacobian_contraction(pin.log6(E).vector, Jinv.T @ w[i], Y)
        Hl = -Jinv.T @ Y @ Jinv
        reference = J.T @ (0.5 * (Hl + Hl.T)) @ J
        assert not H[i, :2].any() and not H[i, :, :2].any()
        np.testing.assert_allclose(H[i, 2:, 2:], reference, rtol=1e-10,
                                   atol=1e-11 * np.abs(reference).max())


@pytest.mark.parametrize("scale", [3.0, 1.0, 1e-2, 0.0])
def test_exp_jacobian_contraction_matches_differences(scale, rng):
    """Against Jexp6's differences at a moderate step (its closed form loses digits near 0,
    where the series is used instead)."""
    eta, u = scale * rng.standard_normal(6), rng.standard_normal(6)
    Y = np.zeros((6, 6))
    exp_jacobian_contraction(eta, u, Y)
    h = 1e-3
    reference = np.stack([u @ (pin.Jexp6(eta + e) - pin.Jexp6(eta - e)) / (2 * h)
                          for e in h * np.eye(6)], axis=-1)
    np.testing.assert_allclose(Y, reference, atol=1e-6 * max(1.0, scale ** 2))


def reference_contraction(A, lam, dt, semi, Fx, Fu, ff, Jq, Jdq, eta0):
    """Plain numpy: the Hessian (nz, nz) of lam' (f(x ⊕ dx, u + du) ⊖ f(x, u)) of one Euler
    node from the acceleration's second derivatives A (nv, nz, nz), as the node-by-node
    contraction had it before the tensors (ddpkit.multibody.second_order's docstring)."""
    nv, nz = Fx.shape[0], A.shape[1]
    w = dt * lam[nv:] + (dt * dt * Jdq.T @ lam[:nv] if semi else 0.0)
    H = np.tensordot(w, A, axes=1)
    if ff < 0:
        return H
    s, t = slice(ff, ff + 6), slice(nv + ff, nv + ff + 6)
    E = np.zeros((12, nz))
    E[:6, s], E[6:, t] = np.eye(6), dt * np.eye(6)
    if semi:
        E[6:, :2 * nv] += dt * dt * Fx[s]
        E[6:, 2 * nv:] += dt * dt * Fu[s]

    def bracket(x, y):  # [x, y] of twists [linear; angular]
        return np.concatenate([np.cross(x[3:], y[:3]) + np.cross(x[:3], y[3:]),
                               np.cross(x[3:], y[3:])])

    l6, Y = lam[s], np.empty((6, 6))
    exp_jacobian_contraction(eta0[s].copy(), l6.copy(), Y)
    G = np.zeros((12, 12))
    G[:6, 6:] = [[0.5 * l6 @ bracket(Jq[s, ff + i], Jdq[s, ff + j]) for j in range(6)]
                 for i in range(6)]
    G[6:, :6] = G[:6, 6:].T
    G[6:, 6:] = 0.5 * (Y + Y.T)
    return H + E.T @ G @ E


@pytest.mark.parametrize("integrator", ["semi-implicit", "euler"])
def test_quadrotor_tensors_equal_the_node_contraction(integrator, rng):
    """The free-flyer's terms as tensors linear in lambda (free_flyer_tensors) equal the
    node-by-node contraction of the same acceleration derivatives."""
    problem = dk.problems.quadrotor(N=6, integrator=integrator)
    xs, us = random_point(problem, rng)
    problem.calc_diff(xs, us)
    model, a, b, stack = problem.runs[0]
    terms = euler_terms(model, stack, xs[a:b], us[a:b])
    H0, W, T = terms.linear
    nv, ndx, dstack = model.state.nv, model.state.ndx, stack.differential
    for i in range(b - a):
        lam = rng.standard_normal(ndx)
        H = np.block([[terms(i, lam)[0], terms(i, lam)[1].T], list(terms(i, lam)[1:])])
        reference = H0[i] + reference_contraction(
            T[i, :nv], lam, model.dt, model.semi_implicit, dstack.Fx[i], dstack.Fu[i], 0,
            stack.Jq[i], stack.Jdq[i], stack.dx[i])
        np.testing.assert_allclose(H, reference, rtol=1e-10, atol=1e-10 * np.abs(H).max())


@pytest.mark.parametrize("builder", [dk.problems.panda_reaching, dk.problems.quadrotor])
def test_compiled_exact_sweep_equals_the_node_by_node_one(builder, rng):
    """Terms linear in lambda (Panda, the quadrotor's free-flyer) go through
    kernels.exact_sweep in one call: the same gains and value function as the node-by-node
    sweep with the same terms, with and without gaps."""
    from ddpkit.solvers.backward import BackwardPass
    problem = builder(N=10)
    us = problem.initial_us() + 0.3 * rng.standard_normal((problem.N, problem.nu))
    xs = problem.rollout(us)
    solver = dk.DDP(problem)
    problem.calc_diff(xs, us)
    terms = solver._hessian_terms(xs, us)
    assert terms.linear is not None
    per_node = lambda t, lam: terms(t, lam)  # noqa: E731 (no ``linear``: node by node)
    for gaps in (None, 1e-2 * rng.standard_normal((problem.N + 1, problem.ndx))):
        runs = []
        for callback in (terms, per_node):
            sweep = BackwardPass(problem.N, problem.ndx, problem.nu)
            assert sweep.run(problem, 1.0, gaps, callback)
            runs.append(sweep)
        compiled, reference = runs
        for name in ("k", "K", "Vx", "Vxx", "Quu"):
            np.testing.assert_allclose(getattr(compiled, name), getattr(reference, name),
                                       rtol=1e-10, atol=1e-10, err_msg=name)
        assert compiled.d1 == pytest.approx(reference.d1, rel=1e-10)


def test_runs_with_fewer_linear_terms_are_padded_with_zeros():
    """Runs with nv and nv + 6 terms (a free-flyer) join one horizon: the shorter's
    missing terms are zero, so its H(lambda) is unchanged."""
    from types import SimpleNamespace
    from ddpkit.solvers.ddp import _linear_terms
    rng = np.random.default_rng(0)
    nz, ndx = 5, 4
    short = (rng.standard_normal((2, nz, nz)), rng.standard_normal((2, 3, ndx)),
             rng.standard_normal((2, 3, nz, nz)))
    long = (rng.standard_normal((2, nz, nz)), rng.standard_normal((2, 5, ndx)),
            rng.standard_normal((2, 5, nz, nz)))
    terminal = SimpleNamespace(linear=(rng.standard_normal((1, ndx, ndx)), None, None))
    runs = [(0, 1, SimpleNamespace(linear=short)), (2, 1, SimpleNamespace(linear=long))]
    H0, W, T = _linear_terms(runs, terminal, SimpleNamespace(nu=1, ndx=ndx))
    lam = rng.standard_normal(ndx)
    for t, (part, i) in enumerate([(short, 0), (short, 1), (long, 0), (long, 1)]):
        expected = part[0][i] + np.tensordot(part[1][i] @ lam, part[2][i], axes=1)
        np.testing.assert_allclose(H0[t] + np.tensordot(W[t] @ lam, T[t], axes=1), expected,
                                   rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(H0[-1, :ndx, :ndx], terminal.linear[0][0])


@pytest.mark.parametrize("armature", [0.0, 0.3])
def test_free_body_hessians_match_differences_of_aba_derivatives(armature, rng):
    """The free body's closed form against central differences of Pinocchio's analytic
    ABA derivatives (with armature in the model's own), at random points."""
    from ddpkit.multibody.second_order import free_body_hessians, is_free_body
    model = dk.problems.quadrotor(N=1).info.robot_model.copy()
    assert is_free_body(model)
    model.armature = armature * np.arange(1.0, 7.0)
    data = model.createData()

    def jacobian(q, v, tau):
        pin.computeABADerivatives(model, data, q, v, tau)
        return np.hstack([data.ddq_dq, data.ddq_dv]).copy()

    for _ in range(3):
        q, v, tau = pin.randomConfiguration(model), rng.standard_normal(6), rng.standard_normal(6)
        M = pin.crba(model, data, q)  # with the armature
        Minv = np.linalg.inv(np.triu(M) + np.triu(M, 1).T)
        A = np.zeros((1, 6, 18, 18))
        free_body_hessians(model, jacobian(q, v, tau)[None], Minv, A)
        h, reference = 1e-5, np.zeros((6, 12, 12))
        for j, e in enumerate(h * np.eye(6)):
            reference[:, :, j] = (jacobian(pin.integrate(model, q, e), v, tau)
                                  - jacobian(pin.integrate(model, q, -e), v, tau)) / (2 * h)
            reference[:, :, 6 + j] = (jacobian(q, v + e, tau) - jacobian(q, v - e, tau)) / (2 * h)
        reference = 0.5 * (reference + reference.transpose(0, 2, 1))  # the chart's part goes
        np.testing.assert_allclose(A[0, :, :12, :12], reference, atol=1e-7)
        assert not A[0, :, 12:].any() and not A[0, :, :, 12:].any()  # M is constant
