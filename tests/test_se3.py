"""The compiled SE(3) kernels (ddpkit.se3) against Pinocchio at random points, to 1e-12."""

import numpy as np
import pinocchio as pin
import pytest

from ddpkit import se3
from ddpkit.state import StateMultibody

TOL = 1e-12
#: Step sizes: the Taylor branches near the identity, then ordinary and large steps.
SCALES = (1e-9, 1e-5, 0.03, 0.1, 1.0)
#: Rotation angles where Pinocchio's Jlog6 (and log3's angle) are ill-conditioned: just
#: above its Taylor threshold eps^(1/4), beta = 1/t^2 - sin t / (2 t (1 - cos t)) cancels
#: (its rounding is about eps / t^2), and log3's angle near the identity comes from
#: sqrt(3 - trace R), whose last bit depends on the order of the additions.
WINDOW = (1.3e-4, 1e-2)


def _free_flyer(extra: int = 0) -> pin.Model:
    """A free flyer, then ``extra`` revolute joints (vector-space configurations)."""
    model = pin.Model()
    parent = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    for k in range(extra):
        parent = model.addJoint(parent, pin.JointModelRY(), pin.SE3.Random(), f"j{k}")
    return model


def _points(model, rng, count=300):
    """(q0, dq, q1 = q0 ⊕ dq) with steps of every scale, rotations below 2.5 rad."""
    for k in range(count):
        q0 = pin.integrate(model, pin.neutral(model), rng.uniform(-3.0, 3.0, model.nv))
        dq = rng.uniform(-1.0, 1.0, model.nv) * SCALES[k % len(SCALES)]
        yield q0, dq, pin.integrate(model, q0, dq)


@pytest.mark.parametrize("extra", [0, 2])
def test_configuration_operations_match_pinocchio(extra):
    model = _free_flyer(extra)
    assert se3.free_flyer_layout(model)
    rng = np.random.default_rng(extra)
    nq, nv = model.nq, model.nv
    for q0, dq, q1 in _points(model, rng):
        out, d, work = np.empty(nq), np.empty(nv), np.empty(7)
        se3.integrate_one(q0, dq, out, work)
        np.testing.assert_allclose(out, q1, rtol=0, atol=TOL)
        se3.difference_one(q0, q1, d, work)
        np.testing.assert_allclose(d, pin.difference(model, q0, q1), rtol=0, atol=TOL)
        Jq, Jdq, J1 = (np.full((1, nv, nv), np.nan) for _ in range(3))
        se3.dintegrate(q0[None], dq[None], Jq, Jdq)
        A, B = pin.dIntegrate(model, q0, dq)
        np.testing.assert_allclose(Jq[0], A, rtol=0, atol=TOL)
        np.testing.assert_allclose(Jdq[0], B, rtol=0, atol=TOL)
        se3.ddifference1(q0[None], q1[None], J1)
        np.testing.assert_allclose(J1[0], pin.dDifference(model, q0, q1, pin.ARG1), rtol=0,
                                   atol=TOL)


def test_jlog6_in_the_ill_conditioned_window():
    """Between eps^(1/4) and 0.01 rad two correct evaluations of Pinocchio's formula differ
    by its rounding, about eps / t^2 times the entries (1e-8 at t = 1.3e-4): our Jlog6 is
    within that bound of Pinocchio's, and its log6 within 1e-12."""
    rng = np.random.default_rng(5)
    for _ in range(300):
        angle = np.exp(rng.uniform(*np.log(WINDOW)))
        axis = rng.normal(size=3)
        M = pin.SE3(pin.exp3(angle * axis / np.linalg.norm(axis)), rng.uniform(-2, 2, 3))
        log, J = np.empty(6), np.empty((6, 6))
        se3.log6(M.rotation, M.translation, log)
        np.testing.assert_allclose(log, pin.log6(M).vector, rtol=0, atol=TOL)
        se3.jlog6(M.rotation, M.translation, J)
        bound = TOL + 8 * np.finfo(float).eps / angle ** 2 * (1 + np.abs(M.translation).max())
        np.testing.assert_allclose(J, pin.Jlog6(M), rtol=0, atol=bound)


def test_log6_and_jlog6_match_pinocchio():
    """Below the window (Pinocchio's Taylor branches) and above it, to 1e-12."""
    rng = np.random.default_rng(3)
    for k in range(500):
        angle = rng.uniform(1e-10, 1e-4) if k % 3 == 0 else rng.uniform(WINDOW[1], 2.5)
        axis = rng.normal(size=3)
        M = pin.SE3(pin.exp3(angle * axis / np.linalg.norm(axis)), rng.uniform(-2, 2, 3))
        log, J = np.empty(6), np.empty((6, 6))
        se3.log6(M.rotation, M.translation, log)
        np.testing.assert_allclose(log, pin.log6(M).vector, rtol=0, atol=TOL)
        se3.jlog6(M.rotation, M.translation, J)
        np.testing.assert_allclose(J, pin.Jlog6(M), rtol=0, atol=TOL)


def test_state_batch_operations_use_the_kernels():
    """StateMultibody's batch forms on a free body agree with Pinocchio's per-point forms
    (the kernels are selected; with joints after the free flyer Pinocchio's are kept)."""
    assert not StateMultibody(_free_flyer(1)).free_flyer
    model = _free_flyer()
    state = StateMultibody(model)
    assert state.free_flyer
    nq = model.nq
    rng = np.random.default_rng(4)
    n = 7
    xs = np.array([state.rand(rng) for _ in range(n)])
    dxs = rng.uniform(-1.0, 1.0, (n, state.ndx))
    out = np.empty_like(xs)
    state.integrate_batch(xs, dxs, out)
    for i in range(n):
        np.testing.assert_allclose(out[i, :nq], pin.integrate(model, xs[i, :nq],
                                                              dxs[i, :6]), rtol=0, atol=TOL)
    np.testing.assert_array_equal(out, [state.integrate(x, dx) for x, dx in zip(xs, dxs)])
    d = np.empty((n, state.ndx))
    state.diff_batch(xs[0], out, d)
    np.testing.assert_allclose(d[:, :6], [pin.difference(model, xs[0, :nq], x[:nq])
                                          for x in out], rtol=0, atol=TOL)
    np.testing.assert_array_equal(d, [state.diff(xs[0], x) for x in out])
    J = np.empty((n, state.nv, state.nv))
    state.ddifference_batch(xs[0], out, J)
    np.testing.assert_allclose(J, [pin.dDifference(model, xs[0, :nq], x[:nq], pin.ARG1)
                                   for x in out], rtol=0, atol=TOL)
    Jx, Jdx = np.empty((n, state.ndx, state.ndx)), np.empty((n, state.ndx, state.ndx))
    state.Jintegrate_batch(xs, dxs, Jx, Jdx)
    for i in range(n):
        A, B = state.Jintegrate(xs[i], dxs[i])  # Pinocchio's dIntegrate
        np.testing.assert_allclose(Jx[i], A, rtol=0, atol=TOL)
        np.testing.assert_allclose(Jdx[i], B, rtol=0, atol=TOL)


def test_layout_rejects_other_models():
    model = pin.Model()
    model.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "arm")
    assert not se3.free_flyer_layout(model)
    spherical = _free_flyer()
    spherical.addJoint(1, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    assert not se3.free_flyer_layout(spherical)
    assert not StateMultibody(spherical).free_flyer
