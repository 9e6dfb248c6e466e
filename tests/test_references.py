"""References per node: nodes that differ only in their costs' references share one model
(one stack) and take each node's reference from ShootingProblem.set_reference."""

import pickle

import numpy as np
import pytest

import ddpkit as dk

TARGET, MOVED = np.array([0.4, 0.2, 0.4]), np.array([0.3, -0.1, 0.5])


@pytest.fixture
def point():
    problem = dk.problems.panda_reaching(target=TARGET, N=5)
    rng = np.random.default_rng(3)
    xs = np.tile(problem.x0, (problem.N + 1, 1)) + 0.1 * rng.standard_normal((6, problem.nx))
    us = rng.standard_normal((problem.N, problem.nu))
    return problem, xs, us


def test_a_node_reference_is_that_node_s_alone(point):
    problem, xs, us = point
    moved = dk.problems.panda_reaching(target=MOVED, N=5)
    assert len(problem.runs) == 1
    problem.set_reference(2, "hand", MOVED)
    problem.set_reference(5, "hand", MOVED)  # the terminal node
    problem.calc(xs, us)
    moved.calc(xs, us)
    unmoved = dk.problems.panda_reaching(target=TARGET, N=5)
    unmoved.calc(xs, us)
    expected = np.where(np.isin(np.arange(6), [2, 5]), moved.costs, unmoved.costs)
    np.testing.assert_allclose(problem.costs, expected, rtol=1e-14)
    np.testing.assert_array_equal(problem.reference(2, "hand"), MOVED)
    np.testing.assert_array_equal(problem.reference(1, "hand"), TARGET)
    problem.calc_diff(xs, us)
    moved.calc_diff(xs, us)
    np.testing.assert_allclose(problem.Lx[2], moved.Lx[2], rtol=1e-12)


def test_node_references_survive_pickling_and_a_new_layout(point):
    problem, xs, us = point
    problem.set_reference(3, "hand", MOVED)
    total = problem.calc(xs, us)
    copy = pickle.loads(pickle.dumps(problem))
    assert copy.calc(xs, us) == total
    np.testing.assert_array_equal(copy.reference(3, "hand"), MOVED)
    costs = problem.running_models[0].differential.costs
    costs.set_active("control", False)  # the terms are laid out anew
    costs.set_active("control", True)
    assert problem.calc(xs, us) == total


def test_setting_the_residual_s_reference_sets_every_node(point):
    problem, xs, us = point
    problem.set_reference(3, "hand", MOVED)
    residual = problem.running_models[0].differential.costs.terms["hand"].residual
    residual.p_ref = MOVED
    for k in range(problem.N + 1):
        np.testing.assert_array_equal(problem.reference(k, "hand"), MOVED)


def test_bad_references_raise_value_errors(point):
    problem, _, _ = point
    with pytest.raises(ValueError, match="k: expected a node in 0..5"):
        problem.set_reference(6, "hand", MOVED)
    with pytest.raises(ValueError, match="term: node 1 has no active cost term named 'foot'"):
        problem.set_reference(1, "foot", MOVED)
    with pytest.raises(ValueError, match="term: .*keeps no reference per node"):
        problem.set_reference(1, "state", problem.x0)
    with pytest.raises(ValueError, match="value"):
        problem.set_reference(1, "hand", [1.0, 2.0])


def test_a_gait_shares_one_model_per_phase():
    problem = dk.problems.quadruped_gait(robot="anymal", gait="walking")
    plan = problem.info.plan
    assert len(problem.runs) < 12
    for k, knot in enumerate(plan[:-1]):
        if knot.com is not None:
            np.testing.assert_array_equal(problem.reference(k, "com"), knot.com)
