"""Action models: analytic derivatives against NumDiff, and the checker itself."""

import numpy as np
import pytest

import ddpkit as dk


def lq_model(rng, n=4, m=2):
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    Q = rng.standard_normal((n, n))
    R = rng.standard_normal((m, m))
    return dk.LQModel(A, B, Q=Q @ Q.T, R=R @ R.T + np.eye(m), c=rng.standard_normal(n),
                      S=0.1 * rng.standard_normal((n, m)), q=rng.standard_normal(n),
                      r=rng.standard_normal(m))


@pytest.mark.parametrize("integrator", ["semi-implicit", "euler"])
def test_cartpole_derivatives(integrator, rng):
    model = dk.CartPoleModel(dt=0.02, integrator=integrator, Q=[1.0, 2.0, 3.0, 4.0], R=0.5,
                             x_ref=[0.1, 0.2, 0.3, 0.4])
    for _ in range(5):
        x = rng.uniform(-4, 4, 4)
        u = rng.uniform(-20, 20, 1)
        check = dk.check_derivatives(model, x, u)
        assert check.ok
        assert set(check.errors) == {"Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"}
    dk.check_derivatives(model, rng.uniform(-4, 4, 4), terminal=True)


def test_cartpole_equations():
    """The seed's equations at a hand-checked point: hanging, at rest, pushed by u = 1."""
    model = dk.CartPoleModel(dt=0.1, integrator="euler")
    pdd, thetadd = model.acceleration(np.pi, 0.0, 1.0)
    # D = M; pdd = u / M; thetadd = -u cos(pi) / (l M) = u / (l M)
    assert np.isclose(pdd, 1.0) and np.isclose(thetadd, 1.0)
    data = model.create_data()
    model.calc(data, np.array([0.0, np.pi, 0.0, 0.0]), np.array([1.0]))
    assert np.allclose(data.xnext, [0.0, np.pi, 0.1, 0.1])
    semi = dk.CartPoleModel(dt=0.1, integrator="semi-implicit")
    semi.calc(data, np.array([0.0, np.pi, 0.0, 0.0]), np.array([1.0]))
    assert np.allclose(data.xnext, [0.01, np.pi + 0.01, 0.1, 0.1])


def test_lq_derivatives(rng):
    model = lq_model(rng)
    dk.check_derivatives(model, rng=rng)
    dk.check_derivatives(model, terminal=True, rng=rng)


def test_batch_equals_node_by_node(rng):
    for model in (lq_model(rng), dk.CartPoleModel(Q=[1, 2, 3, 4], R=0.3)):
        problem = dk.ShootingProblem(model.state.rand(rng), [model] * 6, model)
        us = rng.standard_normal((6, model.nu))
        xs = problem.rollout(us)
        problem.calc_diff(xs, us)  # batched path
        data = model.create_data()
        for k in range(6):
            model.calc(data, xs[k], us[k])
            model.calc_diff(data, xs[k], us[k])
            assert np.isclose(problem.costs[k], data.cost)
            for name in dk.action.DERIVATIVES:
                assert np.allclose(getattr(problem, name)[k], getattr(data, name)), name


class WrongCartPole(dk.CartPoleModel):
    """A cart-pole with a deliberately wrong Fu: the checker must notice."""

    def calc_diff(self, data, x, u=None):
        super().calc_diff(data, x, u)
        if u is not None:
            data.Fu[3] *= 1.01


def test_check_derivatives_detects_an_error(rng):
    with pytest.raises(AssertionError, match="Fu"):
        dk.check_derivatives(WrongCartPole(), rng=rng)
    check = dk.check_derivatives(WrongCartPole(), rng=rng, raise_error=False)
    assert not check.ok and check.errors["Fu"] > 1e-5 and check.errors["Fx"] < 1e-8
    assert check.failed == ["Fu"] and check.worst["Fu"].index == (3, 0)


def test_numdiff_is_a_model(rng):
    model = dk.CartPoleModel(R=0.1, Q=np.eye(4))
    nd = dk.NumDiff(model)
    d1, d2 = model.create_data(), nd.create_data()
    x, u = rng.standard_normal(4), rng.standard_normal(1)
    model.calc(d1, x, u)
    nd.calc(d2, x, u)
    assert np.allclose(d1.xnext, d2.xnext) and np.isclose(d1.cost, d2.cost)


def test_bad_model_input():
    with pytest.raises(ValueError, match="u_lb, u_ub"):
        dk.CartPoleModel(u_lb=[1.0], u_ub=[-1.0])
    with pytest.raises(ValueError, match="u_lb"):
        dk.CartPoleModel(u_lb=[1.0, 2.0])
    with pytest.raises(ValueError, match="dt"):
        dk.CartPoleModel(dt=0.0)
    with pytest.raises(ValueError, match="integrator"):
        dk.CartPoleModel(integrator="rk45")
    with pytest.raises(ValueError, match="Q"):
        dk.CartPoleModel(Q=[1.0, 2.0])
    with pytest.raises(ValueError, match="B"):
        dk.LQModel(np.eye(2), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="state"):
        dk.ActionModel("not a state", 1)
    with pytest.raises(ValueError, match="nu"):
        dk.ActionModel(dk.StateVector(2), -1)
