"""The compiled free rigid body (ddpkit.multibody.freeflyer) against Pinocchio, and its
automatic selection in FreeFwdDynamics (the quadrotor) against the Pinocchio path."""

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from ddpkit import problems
from ddpkit.multibody import freeflyer
from ddpkit.solvers.forward import forward_pass

TOL = 1e-12


def _body_model(seed: int) -> pin.Model:
    """One body on a free flyer: the quadrotor's inertia at the origin (seed 0), else a
    random inertia, joint placement and a frame off the body."""
    model = pin.Model()
    rng = np.random.default_rng(seed)
    placement = pin.SE3.Identity() if seed == 0 else pin.SE3(
        pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    model.addJoint(0, pin.JointModelFreeFlyer(), placement, "base")
    inertia = (pin.Inertia(1.477, np.zeros(3), np.diag([0.01152, 0.01152, 0.0218]))
               if seed == 0 else pin.Inertia.FromEllipsoid(rng.uniform(0.5, 2.0),
                                                           *rng.uniform(0.1, 1.0, 3)))
    if seed:
        inertia.lever = rng.normal(size=3) * 0.2
    model.appendBodyToJoint(1, inertia, pin.SE3.Identity())
    model.addFrame(pin.Frame("tool", 1, 0, pin.SE3(pin.exp3(rng.normal(size=3)),
                                                   rng.normal(size=3)), pin.FrameType.OP_FRAME))
    return model


def _scaled(actual, desired):
    """|actual - desired| / max(1, |desired|): the entries of I⁻¹ reach 1e2."""
    return np.abs(actual - desired).max() / max(1.0, np.abs(desired).max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dynamics_match_pinocchio(seed):
    model = _body_model(seed)
    data, body = model.createData(), freeflyer.FreeBody.of(model)
    assert body is not None
    rng = np.random.default_rng(seed)
    n = 50
    qs = np.array([pin.integrate(model, pin.neutral(model), rng.uniform(-3, 3, 6))
                   for _ in range(n)])
    xs = np.hstack([qs, 3.0 * rng.normal(size=(n, 6))])
    b, R, p = np.empty((n, 6)), np.empty((n, 3, 3)), np.empty((n, 3))
    freeflyer.stack_nle(body.params, xs, b, R, p)
    Fx, Minv = np.empty((n, 6, 12)), np.empty((n, 6, 6))
    freeflyer.stack_derivatives(body.params, body.M, body.Minv, xs, Fx, Minv)
    kinematics = freeflyer.BodyKinematics(body, R, p)
    fid = model.getFrameId("tool")
    oMf = np.empty((n, 4, 4))
    kinematics.frame_placements(fid, oMf)
    for i, x in enumerate(xs):
        q, v = x[:7], x[7:]
        assert _scaled(body.M, pin.crba(model, data, q, pin.Convention.WORLD)) <= TOL
        assert _scaled(b[i], pin.nonLinearEffects(model, data, q, v)) <= TOL
        pin.forwardKinematics(model, data, q)
        assert _scaled(R[i], data.oMi[1].rotation) <= TOL
        assert _scaled(p[i], data.oMi[1].translation) <= TOL
        assert _scaled(oMf[i], pin.updateFramePlacement(model, data, fid).homogeneous) <= TOL
        pin.computeJointJacobians(model, data, q)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
        assert _scaled(kinematics.frame_jacobian(fid), J) <= TOL
        da_dq, da_dv, M_inv = pin.computeABADerivatives(model, data, q, v, rng.normal(size=6))
        assert _scaled(Fx[i, :, :6], da_dq) <= TOL
        assert _scaled(Fx[i, :, 6:], da_dv) <= TOL
        assert _scaled(Minv[i], np.triu(M_inv) + np.triu(M_inv, 1).T) <= TOL


def test_only_a_lone_free_flyer_without_armature_qualifies():
    assert freeflyer.FreeBody.of(_body_model(0)) is not None
    arm = _body_model(1)
    arm.addJoint(1, pin.JointModelRX(), pin.SE3.Identity(), "arm")
    assert freeflyer.FreeBody.of(arm) is None
    rotor = _body_model(0)
    rotor.armature = np.full(6, 0.1)
    assert freeflyer.FreeBody.of(rotor) is None


def _pinocchio_path(problem):
    """The same problem with the compiled path switched off (every node on Pinocchio)."""
    for model, _, _, _ in problem.runs:
        model.differential._body = None
    problem.terminal_model.differential._body = None
    return problem


@pytest.mark.parametrize("bounded", [False, True])
def test_quadrotor_compiled_path_matches_pinocchio_path(bounded):
    """The quadrotor takes the compiled path, and calc, calc_diff and a forward pass agree
    with Pinocchio's node loop on the same problem, at a solver's iterate."""
    fast = problems.quadrotor(bounded=bounded)
    slow = _pinocchio_path(problems.quadrotor(bounded=bounded))
    model, _, _, stack = fast.runs[0]
    assert model.differential.free_body(stack.differential) is not None
    assert slow.runs[0][0].differential.free_body(slow.runs[0][3].differential) is None
    solver = (dk.BoxFDDP if bounded else dk.FDDP)(fast)
    result = solver.solve(maxiter=3)
    xs, us = result.xs, np.array(result.us)
    for p in (fast, slow):
        p.calc(xs, us)
        p.calc_diff(xs, us, recalc=False)
    for name in ("xnext", "costs", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert _scaled(a, b) <= 1e-11, name
    solver.linearize(xs, us)
    assert solver.compute_direction()
    gaps = fast.gaps(xs)
    outs = []
    for p in (fast, slow):
        xs_try, us_try = np.empty_like(xs), np.empty_like(us)
        cost = forward_pass(p, xs, us, solver.k, solver.K, 0.5, xs_try, us_try, gaps,
                            clamp=bounded)
        outs.append((cost, xs_try, us_try))
    assert abs(outs[0][0] - outs[1][0]) <= 1e-12 * abs(outs[1][0])
    assert _scaled(outs[0][1], outs[1][1]) <= 1e-12
    assert _scaled(outs[0][2], outs[1][2]) <= 1e-12


def test_a_node_of_its_own_keeps_pinocchio_workspace():
    """A node's own data (a stack of one) runs Pinocchio, so data.pinocchio holds it."""
    problem = problems.quadrotor()
    model = problem.running_models[0]
    data = model.create_data()
    x = problem.state.rand(np.random.default_rng(0))
    x[7:] = 0.0
    model.calc(data, x, problem.initial_us()[0])
    oMi = data.differential.pinocchio.oMi[1]
    np.testing.assert_allclose(oMi.translation, x[:3], atol=1e-15)
