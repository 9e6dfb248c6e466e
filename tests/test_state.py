"""States on manifolds: diff/integrate are inverse, and their Jacobians match finite
differences taken in the tangent space."""

import numpy as np
import pytest

import ddpkit as dk
from conftest import robot_model


def states():
    return [dk.StateVector(5)] + [dk.StateMultibody(robot_model(n))
                                  for n in ("panda", "hector", "solo12")]


def numeric_jacobian(f, x, state, h=1e-7):
    """d f(x ⊕ dx) / d dx at 0, with f valued in a tangent space."""
    f0 = f(x)
    J = np.zeros((f0.size, state.ndx))
    for i in range(state.ndx):
        e = np.zeros(state.ndx)
        e[i] = h
        J[:, i] = (f(state.integrate(x, e)) - f(state.integrate(x, -e))) / (2 * h)
    return J


@pytest.mark.parametrize("state", states(), ids=lambda s: f"{type(s).__name__}{s.nx}")
def test_diff_integrate_are_inverse(state, rng):
    for _ in range(3):
        x0, x1 = state.rand(rng), state.rand(rng)
        dx = state.diff(x0, x1)
        assert dx.shape == (state.ndx,)
        assert np.allclose(state.diff(x1, state.integrate(x0, dx)), 0, atol=1e-10)
        assert np.allclose(state.diff(x0, x0), 0, atol=1e-12)
    assert state.zero().shape == (state.nx,)


@pytest.mark.parametrize("state", states(), ids=lambda s: f"{type(s).__name__}{s.nx}")
def test_jdiff_matches_finite_differences(state, rng):
    for _ in range(3):
        # Nearby points: far apart, a quaternion difference wraps and FD loses accuracy.
        x0 = state.rand(rng)
        x1 = state.integrate(x0, 0.5 * rng.standard_normal(state.ndx))
        J0, J1 = state.Jdiff(x0, x1)
        assert np.allclose(J0, numeric_jacobian(lambda x: state.diff(x, x1), x0, state),
                           atol=1e-6)
        assert np.allclose(J1, numeric_jacobian(lambda x: state.diff(x0, x), x1, state),
                           atol=1e-6)


@pytest.mark.parametrize("state", states(), ids=lambda s: f"{type(s).__name__}{s.nx}")
def test_jintegrate_matches_finite_differences(state, rng):
    for _ in range(3):
        x, dx = state.rand(rng), 0.5 * rng.standard_normal(state.ndx)
        x_ref = state.integrate(x, dx)
        Jx, Jdx = state.Jintegrate(x, dx)
        num_x = numeric_jacobian(lambda y: state.diff(x_ref, state.integrate(y, dx)), x, state)
        h = 1e-7
        num_dx = np.column_stack([
            (state.diff(x_ref, state.integrate(x, dx + h * e))
             - state.diff(x_ref, state.integrate(x, dx - h * e))) / (2 * h)
            for e in np.eye(state.ndx)])
        assert np.allclose(Jx, num_x, atol=1e-6)
        assert np.allclose(Jdx, num_dx, atol=1e-6)


def test_multibody_state_checks_its_manifold():
    state = dk.StateMultibody(robot_model("hector"))
    x = state.zero()
    x[3:7] = [0.0, 0.0, 0.0, 2.0]  # a quaternion of norm 2
    with pytest.raises(ValueError, match="x0.*manifold"):
        state.check(x, "x0")
    with pytest.raises(ValueError, match="x0.*size 13"):
        state.check(np.zeros(12), "x0")
    with pytest.raises(ValueError, match="pin_model"):
        dk.StateMultibody("hector")
    with pytest.raises(ValueError, match="n:"):
        dk.StateVector(0)


def test_unbounded_joint_limits_raise_no_warning():
    """Limits of +-DBL_MAX (Pinocchio's sample humanoid) must not overflow in rand's setup."""
    import warnings

    import pinocchio as pin

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        state = dk.StateMultibody(pin.buildSampleModelHumanoid())
    x = state.rand(np.random.default_rng(0))
    assert np.isfinite(x).all() and state.check(x).shape == (state.nx,)
