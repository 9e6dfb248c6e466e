"""The costs on one evaluation path: the node loop contract (readers right after each
node's Pinocchio calls in one workspace, then the batch phase), per-node user residuals,
re-layout of a stack when the active terms change, and the claims a subclass loses."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
import ddpkit.costs as dc
from conftest import robot_model

N = 5


class Translation(dc.Residual):
    """ResidualFrameTranslation written per node, reading the node's workspace itself."""

    needs = frozenset({"frames", "jacobians"})

    def __init__(self, state, frame, p_ref, nu):
        super().__init__(state, 3, nu)
        self.model, self.fid, self.p_ref = state.pin_model, state.pin_model.getFrameId(frame), \
            np.asarray(p_ref, float)

    def calc(self, rdata, x, u):
        rdata.r[:] = rdata.pinocchio.oMf[self.fid].translation - self.p_ref

    def calc_diff(self, rdata, x, u):
        J = pin.getFrameJacobian(self.model, rdata.pinocchio, self.fid, pin.LOCAL_WORLD_ALIGNED)
        rdata.Rx[:, :self.state.nv] = J[:3]


def node_loop(costs, stack, state, xs, us):
    """What a multibody node does: node by node its Pinocchio calls in the one workspace
    ``stack.pinocchio`` and the costs' readers, then the batch phase (read=False)."""
    model, pdata, nq = state.pin_model, stack.pinocchio, state.nq
    for phase in ("calc", "calc_diff"):
        readers = costs.readers(stack, phase)
        for i, x in enumerate(xs):
            q, v = x[:nq], x[nq:]
            if phase == "calc":
                pin.crba(model, pdata, q, pin.Convention.WORLD)
                pin.nonLinearEffects(model, pdata, q, v)
                if costs.frames_in_loop:
                    pin.updateFramePlacements(model, pdata)
                if "com" in costs.needs:
                    pin.centerOfMass(model, pdata, q, v)
            elif us is not None:
                pin.computeABADerivatives(model, pdata, q, v, us[i])  # also data.J
            else:  # a terminal node
                pin.computeForwardKinematicsDerivatives(model, pdata, q, v, 0 * v)
            if phase == "calc_diff" and "com" in costs.needs:
                pin.jacobianCenterOfMass(model, pdata, q)
            for read, rows in readers:
                read(rows[i], i, xs, us, pdata)
        getattr(costs, phase + "_batch")(stack, xs, us, read=False)


def per_node(costs, state, x, u):
    """One node on its own data (read=True), with the kinematics computed beforehand."""
    model, nq = state.pin_model, state.nq
    pdata = model.createData()
    cdata = costs.create_data(pdata)
    pin.forwardKinematics(model, pdata, x[:nq], x[nq:])
    pin.updateFramePlacements(model, pdata)
    if "com" in costs.needs:
        pin.centerOfMass(model, pdata, x[:nq], x[nq:])
    costs.calc(cdata, x, u)
    pin.computeForwardKinematicsDerivatives(model, pdata, x[:nq], x[nq:], np.zeros(state.nv))
    if "com" in costs.needs:
        pin.jacobianCenterOfMass(model, pdata, x[:nq])
    costs.calc_diff(cdata, x, u)
    return cdata


@pytest.fixture(scope="module")
def panda():
    return dk.StateMultibody(robot_model("panda"))


def point(state, rng, n=N, nu=7):
    return np.array([state.rand(rng) for _ in range(n)]), rng.standard_normal((n, nu))


def test_per_node_residual_matches_the_built_in(panda, rng):
    p_ref = rng.standard_normal(3)
    ours, theirs = dc.CostSum(panda, 7), dc.CostSum(panda, 7)
    ours.add("goal", Translation(panda, "panda_hand", p_ref, 7), 2.0)
    theirs.add("goal", dc.ResidualFrameTranslation(panda, "panda_hand", p_ref, 7), 2.0)
    x_ref = panda.rand(rng)
    for costs in (ours, theirs):
        costs.add("x", dc.ResidualState(panda, x_ref, 7), 0.3)
    assert Translation.reads_in_loop == (True, True) and Translation.reads_pinocchio
    assert ours.frames_in_loop and not theirs.frames_in_loop
    xs, us = point(panda, rng)
    stacks = [c.create_stack(N, panda.pin_model.createData()) for c in (ours, theirs)]
    for costs, stack in zip((ours, theirs), stacks):
        node_loop(costs, stack, panda, xs, us)
    a, b = stacks
    ra, rb = a.terms.by_name["goal"].residual, b.terms.by_name["goal"].residual
    assert np.allclose(ra.r, rb.r, rtol=0, atol=1e-12)
    assert np.allclose(ra.Rx, rb.Rx, rtol=0, atol=1e-12)
    assert np.allclose(a.Lx, b.Lx, rtol=0, atol=1e-10)
    assert np.allclose(a.Lxx, b.Lxx, rtol=0, atol=1e-10)
    assert np.allclose(a.cost, b.cost, rtol=1e-14)
    for i in range(N):  # read=True on each node's own data: the same
        for costs, stack in zip((ours, theirs), stacks):
            cdata = per_node(costs, panda, xs[i], us[i])
            assert np.allclose(cdata.terms["goal"].residual.Rx, stack.Rx[i, :3], atol=1e-12)
            assert np.allclose(cdata.Lx, stack.Lx[i], atol=1e-10)
            assert np.allclose(cdata.Lxx, stack.Lxx[i], atol=1e-10)
            assert cdata.cost == pytest.approx(stack.cost[i], rel=1e-13)


def rich(state, rng):
    costs = dc.CostSum(state, 7)
    costs.add("x", dc.ResidualState(state, state.rand(rng), 7), 0.3,
              dc.ActivationWeightedQuad(rng.uniform(0.5, 2, state.ndx)))
    costs.add("u", dc.ResidualControl(state, 7), 0.1)
    costs.add("placement", dc.ResidualFramePlacement(
        state, "panda_hand", pin.SE3(pin.exp3(rng.uniform(-1, 1, 3)), rng.standard_normal(3)),
        7), 2.0)
    costs.add("rotation", dc.ResidualFrameRotation(state, "panda_hand", np.eye(3), 7), 0.5)
    costs.add("lwa", dc.ResidualFrameVelocity(state, "panda_hand", rng.standard_normal(6),
                                              pin.LOCAL_WORLD_ALIGNED, 7), 0.7,
              dc.ActivationQuadBarrier(-np.ones(6), np.ones(6)))
    costs.add("com", dc.ResidualCoMPosition(state, rng.standard_normal(3), 7), 0.9)
    return costs


def test_node_loop_matches_per_node_and_leaves_out_constant_residuals(panda, rng):
    costs = rich(panda, rng)
    stack = costs.create_stack(N, panda.pin_model.createData())
    read = [[rows[0].stack for _, rows in costs.readers(stack, p)] for p in ("calc", "calc_diff")]
    nodes = {name: t.residual for name, t in stack.terms.by_name.items()}
    assert [s is nodes["x"] or s is nodes["u"] for s in read[0] + read[1]] == [False] * 8
    assert dc.ResidualState.reads_in_loop == dc.ResidualControl.reads_in_loop == (False, False)
    xs, us = point(panda, rng)
    node_loop(costs, stack, panda, xs, us)
    for i in range(N):
        cdata = per_node(costs, panda, xs[i], us[i])
        assert cdata.cost == pytest.approx(stack.cost[i], rel=1e-12)
        for name in ("Lx", "Lu", "Lxx", "Lxu", "Luu"):
            assert np.allclose(getattr(cdata, name), getattr(stack, name)[i],
                               rtol=1e-10, atol=1e-10), name
        assert set(cdata.terms) == set(costs.terms)
    # A terminal node: no control term, u None, Lu Lxu Luu zero.
    costs.set_active("u", False)
    node_loop(costs, stack, panda, xs, None)
    assert stack.Lx.any() and not (stack.Lu.any() or stack.Lxu.any() or stack.Luu.any())


def test_changes_of_the_terms_relay_the_stack_out(panda, rng):
    costs = dc.CostSum(panda, 7)
    costs.add("x", dc.ResidualState(panda, panda.rand(rng), 7))
    stack = costs.create_stack(N, panda.pin_model.createData())
    kept = stack.cost, stack.g, stack.H
    xs, us = point(panda, rng)
    version = costs.version
    costs.add("u", dc.ResidualControl(panda, 7), 0.5)
    costs.add("goal", dc.ResidualFrameTranslation(panda, "panda_hand", np.zeros(3), 7))
    costs.set_active("goal", False)
    costs.terms["x"].weight = 2.0  # read at each evaluation, no re-layout
    assert costs.version == version + 3
    node_loop(costs, stack, panda, xs, us)
    assert stack.r.shape == (N, panda.ndx + 7) and list(stack.terms.by_name) == ["x", "u"]
    assert (stack.cost, stack.g, stack.H) == kept  # the dynamics model shares them
    expected = 0.5 * 2.0 * np.sum([panda.diff(costs.terms["x"].residual.x_ref, x) ** 2
                                   for x in xs], axis=1) + 0.25 * np.sum(us ** 2, axis=1)
    assert np.allclose(stack.cost, expected)
    costs.terms["goal"].active = True
    costs.remove("u")
    node_loop(costs, stack, panda, xs, us)
    assert list(stack.row(2).terms) == ["x", "goal"] and stack.Z.shape[1] == panda.ndx + 3
    assert stack.row(2).terms["goal"].residual.r.shape == (3,)
    assert np.allclose(stack.Lu, 0)


def test_claims_of_a_parent_are_dropped_by_a_subclass_rewriting_it(panda):
    class Scaled(dc.ResidualControl):
        def calc_diff(self, rdata, x, u):
            rdata.Ru[:] = 2 * np.eye(self.nu)

    class Renamed(dc.ResidualControl):
        """Its parent's equations: its claims stand."""

    class Soft(dc.ActivationQuad):
        def calc_diff(self, adata, r):
            adata.Ar[:] = r
            adata.Arr[:] = np.eye(self.nr) + 0.1

    assert dc.ResidualControl(panda, 7).constant_jacobians and Renamed(panda, 7).constant_jacobians
    assert not Scaled(panda, 7).constant_jacobians
    assert dc.ResidualState(panda, nu=7).constant_jacobians  # revolute joints: Euclidean
    hector = dk.StateMultibody(robot_model("hector"))
    assert not dc.ResidualState(hector, nu=4).constant_jacobians  # a free flyer
    assert dc.ResidualState(dk.StateVector(3), nu=1).constant_jacobians
    assert dc.ActivationQuad.diagonal_hessian and not Soft.diagonal_hessian
    # The rewritten calc_diff is used and Soft's dense Hessian goes through the dense sums.
    costs = dc.CostSum(panda, 7)
    costs.add("u", Scaled(panda, 7), 1.0, Soft(7))
    cdata = costs.create_data(panda.pin_model.createData())
    x, u = panda.zero(), np.arange(7.0)
    costs.calc(cdata, x, u)
    costs.calc_diff(cdata, x, u)
    assert np.allclose(cdata.Luu, 4 * (np.eye(7) + 0.1))
    assert np.allclose(cdata.Lu, 2 * u)


def test_a_class_writes_one_form_of_each_pair():
    with pytest.raises(TypeError, match="defines both calc and calc_batch"):
        class Both(dc.Residual):
            def calc(self, rdata, x, u):
                pass

            def calc_batch(self, stack, xs, us):
                pass
    with pytest.raises(TypeError, match="defines both calc_diff and calc_diff_batch"):
        class BothActivation(dc.Activation):
            def calc_diff(self, adata, r):
                pass

            def calc_diff_batch(self, stack, r):
                pass


def test_per_node_cost_sum_subclass_runs_whole_in_the_loop(panda, rng):
    class Doubled(dc.CostSum):
        def calc(self, cdata, x, u=None):
            super().calc(cdata, x, u)
            cdata.cost *= 2.0

    costs, plain = Doubled(panda, 7), dc.CostSum(panda, 7)
    for c in (costs, plain):
        c.add("goal", dc.ResidualFrameTranslation(panda, "panda_hand", np.ones(3), 7))
    assert costs.frames_in_loop and not plain.frames_in_loop
    xs, us = point(panda, rng)
    stacks = [c.create_stack(N, panda.pin_model.createData()) for c in (costs, plain)]
    for c, stack in zip((costs, plain), stacks):
        node_loop(c, stack, panda, xs, us)
    assert np.allclose(stacks[0].cost, 2 * stacks[1].cost) and stacks[1].cost.all()
    assert np.array_equal(stacks[0].Lx, stacks[1].Lx)


def test_user_activation_per_node_and_vector_state(rng):
    class Quartic(dc.Activation):
        def calc(self, adata, r):
            adata.a = 0.25 * float(np.sum(r ** 4))

        def calc_diff(self, adata, r):
            adata.Ar[:] = r ** 3
            adata.Arr[:] = np.diag(3 * r ** 2)

    state = dk.StateVector(3)
    costs = dc.CostSum(state, 2)
    costs.add("x", dc.ResidualState(state, np.ones(3), 2), 2.0, Quartic(3))
    costs.add("u", dc.ResidualControl(state, 2), 0.5)
    stack = costs.create_stack(4)
    xs, us = rng.standard_normal((4, 3)), rng.standard_normal((4, 2))
    costs.calc_batch(stack, xs, us)
    costs.calc_diff_batch(stack, xs, us)
    e = xs - 1
    assert np.allclose(stack.cost, 0.5 * np.sum(e ** 4, 1) + 0.25 * np.sum(us ** 2, 1))
    assert np.allclose(stack.Lx, 2 * e ** 3) and np.allclose(stack.Lu, 0.5 * us)
    assert stack.row(1).terms["x"].activation.a == pytest.approx(0.25 * np.sum(e[1] ** 4))
