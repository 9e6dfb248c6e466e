"""The one control law u = ū + α k + K (x ⊖ x̄) (clipped for box solvers): the compiled
kernel against plain numpy at random points, its fixed summation order, and its use from
other compiled code."""

import numpy as np
import pinocchio as pin
import pytest
from numba import njit

import ddpkit as dk
from ddpkit.policy import apply_policy, control_law


def ordered_reference(u_bar, k, K, dx, alpha, lb, ub, clamp):
    """The documented order, in plain Python floats."""
    out = np.empty(len(u_bar))
    for r in range(len(u_bar)):
        s = 0.0
        for c in range(len(dx)):
            s += float(K[r, c]) * float(dx[c])
        u = (float(u_bar[r]) + alpha * float(k[r])) + s
        out[r] = min(max(u, lb[r]), ub[r]) if clamp else u
    return out


@pytest.mark.parametrize("clamp", [False, True])
@pytest.mark.parametrize("nu, ndx", [(1, 4), (3, 7), (4, 12)])
def test_control_law_matches_numpy(nu, ndx, clamp, rng):
    for _ in range(20):
        u_bar, k = rng.standard_normal(nu), rng.standard_normal(nu)
        K, dx = rng.standard_normal((nu, ndx)), rng.standard_normal(ndx)
        alpha = float(rng.choice([1.0, 0.5, 2.0 ** -7, 0.0]))
        lb, ub = -rng.uniform(0.1, 1.0, nu), rng.uniform(0.1, 1.0, nu)
        out = np.full(nu, np.nan)
        assert control_law(u_bar, k, K, dx, alpha, lb, ub, clamp, out)
        expected = u_bar + alpha * k + K @ dx
        if clamp:
            expected = np.clip(expected, lb, ub)
            assert np.all((out >= lb) & (out <= ub))
        np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-13)
        # the documented floating-point order, exactly
        assert np.array_equal(out, ordered_reference(u_bar, k, K, dx, alpha, lb, ub, clamp))


def test_control_law_clamps_only_when_asked(rng):
    u_bar, k, K, dx = np.full(2, 5.0), np.zeros(2), np.zeros((2, 3)), np.zeros(3)
    lb, ub, out = -np.ones(2), np.ones(2), np.empty(2)
    control_law(u_bar, k, K, dx, 1.0, lb, ub, False, out)
    assert np.array_equal(out, u_bar)
    control_law(u_bar, k, K, dx, 1.0, lb, ub, True, out)
    assert np.array_equal(out, ub)


def test_control_law_reports_a_diverged_policy():
    K = np.array([[np.nan, 0.0]])
    out = np.empty(1)
    assert not control_law(np.zeros(1), np.zeros(1), K, np.ones(2), 1.0, -np.ones(1),
                           np.ones(1), True, out)
    assert control_law(np.zeros(1), np.zeros(1), np.zeros((1, 2)), np.ones(2), 1.0,
                       -np.ones(1), np.ones(1), True, out)


@njit(cache=False)
def _rows(us, k, K, dxs, alpha, out):
    empty = np.zeros(0)
    ok = True
    for i in range(us.shape[0]):
        ok = control_law(us[i], k[i], K[i], dxs[i], alpha, empty, empty, False, out[i]) and ok
    return ok


def test_control_law_is_callable_from_compiled_code(rng):
    N, nu, ndx = 5, 2, 4
    us, k = rng.standard_normal((N, nu)), rng.standard_normal((N, nu))
    K, dxs = rng.standard_normal((N, nu, ndx)), rng.standard_normal((N, ndx))
    out = np.empty((N, nu))
    assert _rows(us, k, K, dxs, 0.25, out)
    expected = us + 0.25 * k + np.einsum("nij,nj->ni", K, dxs)
    np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("with_bounds", [False, True])
def test_apply_policy_on_a_lie_group(with_bounds, rng):
    state = dk.StateMultibody(pin.buildSampleModelHumanoid())
    nu = 3
    for _ in range(5):
        x_bar, x = state.rand(rng), state.rand(rng)
        u_bar, k = rng.standard_normal(nu), rng.standard_normal(nu)
        K = rng.standard_normal((nu, state.ndx))
        bounds = (-np.full(nu, 0.5), np.full(nu, 0.5)) if with_bounds else None
        u = apply_policy(state, x, x_bar, u_bar, k, K, 0.5, bounds)
        expected = u_bar + 0.5 * k + K @ state.diff(x_bar, x)
        if with_bounds:
            expected = np.clip(expected, *bounds)
        np.testing.assert_allclose(u, expected, rtol=1e-13, atol=1e-13)
        # no feedforward: k = None is the zero step
        np.testing.assert_allclose(apply_policy(state, x, x_bar, u_bar, None, K),
                                   u_bar + K @ state.diff(x_bar, x), rtol=1e-13, atol=1e-13)


def test_apply_policy_checks_shapes():
    state = dk.StateVector(3)
    with pytest.raises(ValueError, match="K"):
        apply_policy(state, np.zeros(3), np.zeros(3), np.zeros(2), None, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="k"):
        apply_policy(state, np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3),
                     np.zeros((2, 3)))
