"""Cost library: residual Jacobians and activation derivatives against finite differences
on the manifold, Crocoddyl's residuals at the same points, CostSum's Gauss-Newton assembly,
and ValueErrors on bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
import ddpkit.costs as dc
from conftest import robot_model
from ddpkit.action import relative_error

ROBOTS = ("panda", "hector", "solo12")
FRAME = {"panda": "panda_hand", "hector": "base_link", "solo12": "FL_FOOT"}
NU = {"panda": 7, "hector": 4, "solo12": 12}
KINDS = ("state", "control", "placement", "translation", "rotation", "velocity_local",
         "velocity_lwa", "com")
H = 1e-6  # central differences: truncation ~H², rounding ~1e-16/H, both far below TOL
TOL = 1e-7  # relative to max(1, max |J|)


def random_se3(rng) -> pin.SE3:
    return pin.SE3(pin.exp3(rng.uniform(-2, 2, 3)), rng.standard_normal(3))


def make_residual(kind: str, state: dk.StateMultibody, frame, nu: int, rng):
    """A residual of ``kind`` with a random reference."""
    if kind == "state":
        return dc.ResidualState(state, state.rand(rng), nu)
    if kind == "control":
        return dc.ResidualControl(state, nu, rng.standard_normal(nu))
    if kind == "placement":
        return dc.ResidualFramePlacement(state, frame, random_se3(rng), nu)
    if kind == "translation":
        return dc.ResidualFrameTranslation(state, frame, rng.standard_normal(3), nu)
    if kind == "rotation":
        return dc.ResidualFrameRotation(state, frame, pin.exp3(rng.uniform(-2, 2, 3)), nu)
    if kind == "velocity_local":
        return dc.ResidualFrameVelocity(state, frame, pin.Motion(rng.standard_normal(6)),
                                        pin.LOCAL, nu)
    if kind == "velocity_lwa":
        return dc.ResidualFrameVelocity(state, frame, rng.standard_normal(6),
                                        pin.LOCAL_WORLD_ALIGNED, nu)
    if kind == "com":
        return dc.ResidualCoMPosition(state, rng.standard_normal(3), nu)
    raise AssertionError(kind)


class Node:
    """What a node guarantees (the kinematics contract of ddpkit.costs.residual)."""

    def __init__(self, state: dk.StateMultibody, needs: frozenset, rng) -> None:
        self.model, self.needs = state.pin_model, needs
        self.nq = state.nq
        self.a = rng.standard_normal(state.nv)  # the node's acceleration; r never depends on it

    def before_calc(self, data: pin.Data, x: np.ndarray) -> None:
        q, v = x[:self.nq], x[self.nq:]
        pin.forwardKinematics(self.model, data, q, v)
        pin.updateFramePlacements(self.model, data)
        if "com" in self.needs:
            pin.centerOfMass(self.model, data, q, v)

    def before_calc_diff(self, data: pin.Data, x: np.ndarray) -> None:
        q, v = x[:self.nq], x[self.nq:]
        if "jacobians" in self.needs:
            pin.computeJointJacobians(self.model, data, q)
        if "velocity_derivatives" in self.needs:
            pin.computeForwardKinematicsDerivatives(self.model, data, q, v, self.a)
        if "com" in self.needs:
            pin.jacobianCenterOfMass(self.model, data, q)


def residual_fd(residual, node: Node, x, u):
    """(Rx, Ru) by central differences: x ⊕ ±h e_i on the manifold, u ± h e_j."""
    state = residual.state
    data = node.model.createData()
    rdata = residual.create_data(data)

    def r(x_, u_):
        node.before_calc(data, x_)
        residual.calc(rdata, x_, u_)
        return rdata.r.copy()

    Rx = np.zeros((residual.nr, state.ndx))
    for i, e in enumerate(np.eye(state.ndx) * H):
        Rx[:, i] = (r(state.integrate(x, e), u) - r(state.integrate(x, -e), u)) / (2 * H)
    Ru = np.zeros((residual.nr, residual.nu))
    for j, e in enumerate(np.eye(residual.nu) * H):
        Ru[:, j] = (r(x, u + e) - r(x, u - e)) / (2 * H)
    return Rx, Ru


def evaluate(residual, node: Node, x, u, data=None):
    """rdata after calc and calc_diff at (x, u) on fresh Pinocchio data, as a node does."""
    data = node.model.createData() if data is None else data
    rdata = residual.create_data(data)
    node.before_calc(data, x)
    residual.calc(rdata, x, u)
    node.before_calc_diff(data, x)
    residual.calc_diff(rdata, x, u)
    return rdata


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    name = request.param
    return name, dk.StateMultibody(robot_model(name))


# --- residuals ------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", KINDS)
def test_residual_jacobians_match_finite_differences(robot, kind, rng):
    name, state = robot
    nu = NU[name]
    for _ in range(3):
        residual = make_residual(kind, state, FRAME[name], nu, rng)
        node = Node(state, residual.needs, rng)
        x, u = state.rand(rng), rng.standard_normal(nu)
        rdata = evaluate(residual, node, x, u)
        assert rdata.r.shape == (residual.nr,)
        Rx, Ru = residual_fd(residual, node, x, u)
        assert relative_error(rdata.Rx, Rx) < TOL, (kind, relative_error(rdata.Rx, Rx))
        assert relative_error(rdata.Ru, Ru) < TOL, (kind, relative_error(rdata.Ru, Ru))
        if kind != "control":
            assert not rdata.Ru.any()


def test_residual_values(rng):
    """Hand-checkable values: each residual is zero at its own reference, as defined."""
    state = dk.StateMultibody(robot_model("hector"))
    x = state.rand(rng)
    node = Node(state, dc.KINEMATICS, rng)
    data = state.pin_model.createData()
    node.before_calc(data, x)
    fid = state.pin_model.getFrameId("base_link")
    oMf = data.oMf[fid]
    v_local = pin.getFrameVelocity(state.pin_model, data, fid, pin.LOCAL)
    zero_at_ref = [
        dc.ResidualState(state, x, 4),
        dc.ResidualFramePlacement(state, "base_link", oMf, 4),
        dc.ResidualFrameTranslation(state, fid, oMf.translation, 4),
        dc.ResidualFrameRotation(state, "base_link", oMf.rotation, 4),
        dc.ResidualFrameVelocity(state, "base_link", v_local, pin.LOCAL, 4),
        dc.ResidualCoMPosition(state, data.com[0], 4),
    ]
    for residual in zero_at_ref:
        rdata = residual.create_data(data)
        residual.calc(rdata, x, None)  # none of them needs u: fine on a terminal node
        assert np.allclose(rdata.r, 0, atol=1e-12), residual
    # log6(M_ref^-1 M) with M = M_ref exp(xi) is xi (Crocoddyl's convention, not M^-1 M_ref).
    xi = np.array([0.1, -0.2, 0.3, 0.2, 0.1, -0.3])
    residual = dc.ResidualFramePlacement(state, "base_link", oMf * pin.exp6(-xi), 4)
    rdata = residual.create_data(data)
    residual.calc(rdata, x, None)
    assert np.allclose(rdata.r, xi)
    # ResidualState's default reference is state.zero().
    residual = dc.ResidualState(state, nu=4)
    rdata = residual.create_data(None)
    residual.calc(rdata, x, None)
    assert np.allclose(rdata.r, state.diff(state.zero(), x))
    control = dc.ResidualControl(state, 4, [1, 2, 3, 4])
    cdata = control.create_data(None)
    control.calc(cdata, x, np.array([1.0, 1.0, 1.0, 1.0]))
    assert np.allclose(cdata.r, [0, -1, -2, -3])
    with pytest.raises(ValueError, match="^u: ResidualControl"):
        control.calc(cdata, x, None)


def test_residuals_on_a_vector_state(rng):
    state = dk.StateVector(3)
    residual = dc.ResidualState(state, [1.0, 2.0, 3.0], nu=2)
    rdata = residual.create_data()
    x = rng.standard_normal(3)
    residual.calc(rdata, x, None)
    residual.calc_diff(rdata, x, None)
    assert np.allclose(rdata.r, x - [1, 2, 3]) and np.allclose(rdata.Rx, np.eye(3))
    assert rdata.Ru.shape == (3, 2) and not rdata.Ru.any()
    costs = dc.CostSum(state, 2)
    costs.add("x", residual, 2.0)
    costs.add("u", dc.ResidualControl(state, 2), 0.5, dc.ActivationWeightedQuad([1.0, 3.0]))
    assert costs.needs == frozenset()
    cdata = costs.create_data()  # no Pinocchio data for a vector state
    u = rng.standard_normal(2)
    costs.calc(cdata, x, u)
    costs.calc_diff(cdata, x, u)
    assert np.isclose(cdata.cost, np.sum((x - [1, 2, 3]) ** 2) + 0.25 * (u[0] ** 2 + 3 * u[1] ** 2))
    assert np.allclose(cdata.Lx, 2 * (x - [1, 2, 3])) and np.allclose(cdata.Lxx, 2 * np.eye(3))
    assert np.allclose(cdata.Lu, 0.5 * np.array([1, 3]) * u) and not cdata.Lxu.any()
    assert np.allclose(cdata.Luu, np.diag([0.5, 1.5]))


def test_frame_by_name_or_id(rng):
    state = dk.StateMultibody(robot_model("solo12"))
    fid = state.pin_model.getFrameId("FL_FOOT")
    a = dc.ResidualFrameTranslation(state, "FL_FOOT", np.zeros(3), 12)
    b = dc.ResidualFrameTranslation(state, np.int64(fid), np.zeros(3), 12)
    assert a.frame_id == b.frame_id == fid and b.frame_name == "FL_FOOT"


def test_residuals_run_no_whole_model_algorithm(monkeypatch, rng):
    """Residuals only query what the node computed (one Pinocchio pass per node)."""
    state = dk.StateMultibody(robot_model("solo12"))
    residuals = [make_residual(kind, state, "FL_FOOT", 12, rng) for kind in KINDS]
    node = Node(state, dc.KINEMATICS, rng)
    x, u = state.rand(rng), rng.standard_normal(12)
    data = state.pin_model.createData()
    node.before_calc(data, x)
    node.before_calc_diff(data, x)

    def forbidden(*args, **kwargs):
        raise AssertionError("a residual ran a whole-model Pinocchio algorithm")

    for algo in ("forwardKinematics", "framesForwardKinematics", "updateFramePlacements",
                 "computeJointJacobians", "computeForwardKinematicsDerivatives",
                 "centerOfMass", "jacobianCenterOfMass", "aba", "rnea", "crba",
                 "computeAllTerms"):
        monkeypatch.setattr(pin, algo, forbidden)
    for residual in residuals:
        rdata = residual.create_data(data)
        residual.calc(rdata, x, u)
        residual.calc_diff(rdata, x, u)


def test_residual_needs():
    state = dk.StateMultibody(robot_model("panda"))
    assert dc.ResidualState(state, nu=7).needs == frozenset()
    assert dc.ResidualControl(state, 7).needs == frozenset()
    assert dc.ResidualFramePlacement(state, "panda_hand", pin.SE3.Identity(), 7).needs == {
        "frames", "jacobians"}
    assert dc.ResidualFrameVelocity(state, "panda_hand", np.zeros(6)).needs == {
        "frames", "velocity_derivatives"}
    assert dc.ResidualCoMPosition(state, np.zeros(3), 7).needs == {"com"}


# --- Crocoddyl as a peer --------------------------------------------------------------------

def crocoddyl_residual(croc, kind: str, residual, cstate, nu: int):
    """Crocoddyl's ResidualModel* with the same references as ``residual``."""
    if kind == "state":
        return croc.ResidualModelState(cstate, residual.x_ref, nu)
    if kind == "control":
        return croc.ResidualModelControl(cstate, residual.u_ref)
    fid = getattr(residual, "frame_id", None)
    if kind == "placement":
        return croc.ResidualModelFramePlacement(cstate, fid, residual.M_ref, nu)
    if kind == "translation":
        return croc.ResidualModelFrameTranslation(cstate, fid, residual.p_ref, nu)
    if kind == "rotation":
        return croc.ResidualModelFrameRotation(cstate, fid, residual.R_ref, nu)
    if kind.startswith("velocity"):
        return croc.ResidualModelFrameVelocity(cstate, fid, pin.Motion(residual.motion_ref),
                                               residual.reference, nu)
    if kind == "com":
        return croc.ResidualModelCoMPosition(cstate, residual.c_ref, nu)
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", KINDS)
def test_residuals_match_crocoddyl(robot, kind, rng):
    croc = pytest.importorskip("crocoddyl", reason="Crocoddyl is an optional peer for tests")
    name, state = robot
    nu = NU[name]
    cstate = croc.StateMultibody(state.pin_model)
    for _ in range(2):
        residual = make_residual(kind, state, FRAME[name], nu, rng)
        node = Node(state, residual.needs, rng)
        x, u = state.rand(rng), rng.standard_normal(nu)
        ours = evaluate(residual, node, x, u)
        cresidual = crocoddyl_residual(croc, kind, residual, cstate, nu)
        cpin = state.pin_model.createData()
        theirs = cresidual.createData(croc.DataCollectorMultibody(cpin))
        node.before_calc(cpin, x)
        cresidual.calc(theirs, x, u)
        node.before_calc_diff(cpin, x)
        cresidual.calcDiff(theirs, x, u)
        expected = np.array(theirs.Rx)
        if kind == "velocity_lwa":
            # Crocoddyl takes Pinocchio 4.0.0's LOCAL_WORLD_ALIGNED dv/dq, whose linear rows
            # lack [w]x J_lin (w the world-aligned angular velocity) and so differ from finite
            # differences; ours passes the finite-difference test above. Everything else agrees.
            nv = state.nv
            expected[:3, :nv] += pin.skew(ours.r[3:] + residual.motion_ref[3:]) @ ours.Rx[:3, nv:]
        assert np.allclose(ours.r, theirs.r, rtol=0, atol=1e-10), kind
        assert np.allclose(ours.Rx, expected, rtol=0, atol=1e-10), kind
        assert np.allclose(ours.Ru, theirs.Ru, rtol=0, atol=1e-10), kind


# --- activations ----------------------------------------------------------------------------

def activations(rng, n=6):
    lb = -rng.uniform(0.2, 1.0, n)
    ub = rng.uniform(0.2, 1.0, n)
    w = rng.uniform(0.5, 2.0, n)
    lb_inf, ub_inf = lb.copy(), ub.copy()
    lb_inf[0], ub_inf[1] = -np.inf, np.inf
    return {
        "quad": dc.ActivationQuad(n),
        "weighted_quad": dc.ActivationWeightedQuad(w),
        "barrier": dc.ActivationQuadBarrier(lb, ub),
        "barrier_inf": dc.ActivationQuadBarrier(lb_inf, ub_inf),
        "weighted_barrier": dc.ActivationWeightedQuadBarrier(lb, ub, w),
    }


def points_around_bounds(activation, rng):
    """Residuals with every entry inside, below or above its bounds, away from the kinks."""
    n = activation.nr
    lb = getattr(activation, "lb", np.full(n, -1.0))
    ub = getattr(activation, "ub", np.full(n, 1.0))
    lb, ub = np.where(np.isfinite(lb), lb, -1.0), np.where(np.isfinite(ub), ub, 1.0)
    for _ in range(4):
        side = rng.integers(0, 3, n)  # 0 below lb, 1 inside, 2 above ub
        below = lb - rng.uniform(0.01, 1.0, n)
        inside = lb + (ub - lb) * rng.uniform(0.02, 0.98, n)
        above = ub + rng.uniform(0.01, 1.0, n)
        yield np.choose(side, [below, inside, above])


@pytest.mark.parametrize("kind", ["quad", "weighted_quad", "barrier", "barrier_inf",
                                  "weighted_barrier"])
def test_activation_derivatives_match_finite_differences(kind, rng):
    activation = activations(rng)[kind]
    adata, probe = activation.create_data(), activation.create_data()

    def a(r):
        activation.calc(probe, r)
        return probe.a

    def Ar(r):
        activation.calc(probe, r)
        activation.calc_diff(probe, r)
        return probe.Ar.copy()

    eye = np.eye(activation.nr) * H
    for r in points_around_bounds(activation, rng):
        activation.calc(adata, r)
        activation.calc_diff(adata, r)
        grad = np.array([(a(r + e) - a(r - e)) / (2 * H) for e in eye])
        hess = np.array([(Ar(r + e) - Ar(r - e)) / (2 * H) for e in eye]).T
        assert relative_error(adata.Ar, grad) < TOL
        assert relative_error(adata.Arr, hess) < TOL


def test_activation_values(rng):
    r = np.array([-2.0, 0.5, 3.0])
    adata = dc.ActivationQuadBarrier([-1, -1, -1], [1, 1, 1]).create_data()
    barrier = dc.ActivationQuadBarrier([-1, -1, -1], [1, 1, 1])
    barrier.calc(adata, r)
    barrier.calc_diff(adata, r)
    assert np.isclose(adata.a, 0.5 * (1.0 + 4.0))
    assert np.allclose(adata.Ar, [-1, 0, 2]) and np.allclose(adata.Arr, np.diag([1, 0, 1]))
    weighted = dc.ActivationWeightedQuad([1.0, 2.0, 0.0])
    wdata = weighted.create_data()
    weighted.calc(wdata, r)
    assert np.isclose(wdata.a, 0.5 * (4.0 + 0.5))
    # A residual on a bound counts as active (Crocoddyl's choice), lb == ub is a plain quadratic.
    tight = dc.ActivationQuadBarrier([0.0], [0.0])
    tdata = tight.create_data()
    for value in (-1.0, 0.0, 2.0):
        tight.calc(tdata, np.array([value]))
        tight.calc_diff(tdata, np.array([value]))
        assert np.isclose(tdata.a, 0.5 * value ** 2) and tdata.Arr[0, 0] == 1.0


def test_activations_match_crocoddyl(rng):
    croc = pytest.importorskip("crocoddyl", reason="Crocoddyl is an optional peer for tests")
    n = 6
    lb, ub, w = -rng.uniform(0.2, 1, n), rng.uniform(0.2, 1, n), rng.uniform(0.5, 2, n)
    pairs = [
        (dc.ActivationQuad(n), croc.ActivationModelQuad(n)),
        (dc.ActivationWeightedQuad(w), croc.ActivationModelWeightedQuad(w)),
        (dc.ActivationQuadBarrier(lb, ub),
         croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(lb, ub))),
        # Crocoddyl's weighted barrier is 1/2 ||w o excess||^2 (weights squared, unlike its
        # WeightedQuad) with an Arr of w o active that is not the Hessian of its own a; ours
        # is 1/2 sum w excess^2 like WeightedQuad: compare a and Ar with Crocoddyl at sqrt(w).
        (dc.ActivationWeightedQuadBarrier(lb, ub, w),
         croc.ActivationModelWeightedQuadraticBarrier(croc.ActivationBounds(lb, ub),
                                                      np.sqrt(w))),
    ]
    for ours, theirs in pairs:
        adata, cdata = ours.create_data(), theirs.createData()
        for r in points_around_bounds(ours, rng):
            ours.calc(adata, r)
            ours.calc_diff(adata, r)
            theirs.calc(cdata, r)
            theirs.calcDiff(cdata, r)
            assert np.isclose(adata.a, cdata.a_value, rtol=0, atol=1e-12)
            assert np.allclose(adata.Ar, cdata.Ar, rtol=0, atol=1e-12)
            if not isinstance(ours, dc.ActivationWeightedQuadBarrier):
                assert np.allclose(adata.Arr, cdata.Arr, rtol=0, atol=1e-12)


# --- CostSum --------------------------------------------------------------------------------

def build_costs(state, nu, frame, rng) -> dc.CostSum:
    n = state.ndx
    costs = dc.CostSum(state, nu)
    costs.add("state", dc.ResidualState(state, state.rand(rng), nu), 0.5,
              dc.ActivationWeightedQuad(rng.uniform(0, 2, n)))
    costs.add("control", dc.ResidualControl(state, nu, rng.standard_normal(nu)), 0.1)
    costs.add("placement", make_residual("placement", state, frame, nu, rng), 3.0,
              dc.ActivationQuadBarrier(-0.3 * np.ones(6), 0.3 * np.ones(6)))
    costs.add("velocity", make_residual("velocity_lwa", state, frame, nu, rng), 0.7,
              dc.ActivationWeightedQuadBarrier(-np.ones(6), np.ones(6), rng.uniform(0, 2, 6)))
    costs.add("com", make_residual("com", state, frame, nu, rng), 2.0)
    costs.add("off", make_residual("translation", state, frame, nu, rng), 1e3, active=False)
    return costs


@pytest.mark.parametrize("name", ["panda", "hector"])
def test_cost_sum(name, rng):
    state = dk.StateMultibody(robot_model(name))
    nu = NU[name]
    costs = build_costs(state, nu, FRAME[name], rng)
    assert list(costs.terms) == ["state", "control", "placement", "velocity", "com", "off"]
    assert costs.needs == {"frames", "jacobians", "velocity_derivatives", "com"}
    node = Node(state, costs.needs, rng)
    data = state.pin_model.createData()
    cdata = costs.create_data(data)
    x, u = state.rand(rng), rng.standard_normal(nu)
    node.before_calc(data, x)
    costs.calc(cdata, x, u)
    node.before_calc_diff(data, x)
    costs.calc_diff(cdata, x, u)

    # Value and Gauss-Newton blocks, term by term from the terms' own data.
    expected = dict(cost=0.0, Lx=0, Lu=0, Lxx=0, Lxu=0, Luu=0)
    for term in costs.terms.values():
        if not term.active:
            continue
        rd, ad = cdata.terms[term.name].residual, cdata.terms[term.name].activation
        # The term's arrays are views into CostSum's stacks: check them against fresh data.
        fresh = evaluate(term.residual, node, x, u)
        assert np.array_equal(rd.r, fresh.r) and np.array_equal(rd.Rx, fresh.Rx)
        assert np.array_equal(rd.Ru, fresh.Ru)
        probe = term.activation.create_data()
        term.activation.calc(probe, rd.r)
        term.activation.calc_diff(probe, rd.r)
        assert np.array_equal(ad.Ar, probe.Ar) and np.array_equal(ad.Arr, probe.Arr)
        assert np.isclose(cdata.terms[term.name].cost, term.weight * probe.a)
        w = term.weight
        expected["cost"] += w * probe.a
        expected["Lx"] = expected["Lx"] + w * rd.Rx.T @ ad.Ar
        expected["Lu"] = expected["Lu"] + w * rd.Ru.T @ ad.Ar
        expected["Lxx"] = expected["Lxx"] + w * rd.Rx.T @ ad.Arr @ rd.Rx
        expected["Lxu"] = expected["Lxu"] + w * rd.Rx.T @ ad.Arr @ rd.Ru
        expected["Luu"] = expected["Luu"] + w * rd.Ru.T @ ad.Arr @ rd.Ru
    assert cdata.cost > 0 and np.isclose(cdata.cost, expected["cost"], rtol=1e-12)
    for key in ("Lx", "Lu", "Lxx", "Lxu", "Luu"):
        assert np.allclose(getattr(cdata, key), expected[key], rtol=1e-12, atol=1e-12), key
    assert np.allclose(cdata.Lxx, cdata.Lxx.T, atol=1e-12)

    # Lx, Lu against central differences of the cost.
    probe_data = state.pin_model.createData()
    probe = costs.create_data(probe_data)

    def cost(x_, u_):
        node.before_calc(probe_data, x_)
        costs.calc(probe, x_, u_)
        return probe.cost

    Lx = [(cost(state.integrate(x, e), u) - cost(state.integrate(x, -e), u)) / (2 * H)
          for e in np.eye(state.ndx) * H]
    Lu = [(cost(x, u + e) - cost(x, u - e)) / (2 * H) for e in np.eye(nu) * H]
    assert relative_error(cdata.Lx, np.array(Lx)) < TOL
    assert relative_error(cdata.Lu, np.array(Lu)) < TOL

    # Switching a term on and off changes the value by exactly that term.
    costs.set_active("off", True)
    node.before_calc(data, x)
    costs.calc(cdata, x, u)
    assert np.isclose(cdata.cost, expected["cost"] + cdata.terms["off"].cost)
    assert cdata.terms["off"].cost > 0
    com_cost = cdata.terms["com"].cost
    costs.set_active("com", False)
    costs.set_active("off", False)
    assert "com" not in costs.needs
    costs.calc(cdata, x, u)
    assert np.isclose(cdata.cost, expected["cost"] - com_cost)
    assert "com" not in cdata.terms  # a node's terms are the active ones
    # Back to the first active set (the stacks are laid out anew): the same derivatives.
    costs.set_active("com", True)
    node.before_calc(data, x)
    costs.calc(cdata, x, u)
    node.before_calc_diff(data, x)
    costs.calc_diff(cdata, x, u)
    assert np.isclose(cdata.cost, expected["cost"], rtol=1e-12)
    for key in ("Lx", "Lu", "Lxx", "Lxu", "Luu"):
        assert np.allclose(getattr(cdata, key), expected[key], rtol=1e-12, atol=1e-12), key
    costs.remove("velocity")
    assert list(costs.terms) == ["state", "control", "placement", "com", "off"]
    assert "velocity_derivatives" not in costs.needs
    costs.calc(cdata, x, u)
    assert "velocity" not in cdata.terms


def test_cost_sum_terminal_and_late_terms(rng):
    """u is None on a terminal node: Lu Lxu Luu stay zero, a control term raises."""
    state = dk.StateMultibody(robot_model("hector"))
    costs = dc.CostSum(state, 4)
    data = state.pin_model.createData()
    cdata = costs.create_data(data)
    # Terms added after create_data get their data on first use.
    costs.add("goal", dc.ResidualFramePlacement(state, "base_link", random_se3(rng), 4), 3.0)
    x = state.rand(rng)
    node = Node(state, costs.needs, rng)
    node.before_calc(data, x)
    costs.calc(cdata, x, None)
    node.before_calc_diff(data, x)
    costs.calc_diff(cdata, x, None)
    assert cdata.cost > 0 and cdata.Lx.any() and cdata.Lxx.any()
    assert not (cdata.Lu.any() or cdata.Lxu.any() or cdata.Luu.any())
    costs.add("u", dc.ResidualControl(state, 4))
    with pytest.raises(ValueError, match="^u: "):
        costs.calc(cdata, x, None)
    # A re-added name gets fresh data of the new residual's size.
    costs.remove("goal")
    costs.add("goal", dc.ResidualFrameTranslation(state, "base_link", np.zeros(3), 4))
    costs.set_active("u", False)
    costs.calc(cdata, x, None)
    assert cdata.terms["goal"].residual.r.shape == (3,)
    assert np.isclose(cdata.cost, 0.5 * np.sum(data.oMf[state.pin_model.getFrameId(
        "base_link")].translation ** 2))


# --- bad input ------------------------------------------------------------------------------

def bad_inputs():
    panda = dk.StateMultibody(robot_model("panda"))
    costs = dc.CostSum(panda, 7)
    costs.add("x", dc.ResidualState(panda, nu=7))
    return [
        ("frame", lambda: dc.ResidualFramePlacement(panda, "no_such_frame", pin.SE3(), 7)),
        ("frame", lambda: dc.ResidualFrameTranslation(panda, 10_000, np.zeros(3), 7)),
        ("frame", lambda: dc.ResidualFrameTranslation(panda, 1.5, np.zeros(3), 7)),
        ("M_ref", lambda: dc.ResidualFramePlacement(panda, "panda_hand", np.eye(4), 7)),
        ("p_ref", lambda: dc.ResidualFrameTranslation(panda, "panda_hand", np.zeros(2), 7)),
        ("R_ref", lambda: dc.ResidualFrameRotation(panda, "panda_hand", np.eye(2), 7)),
        ("R_ref", lambda: dc.ResidualFrameRotation(panda, "panda_hand", 2 * np.eye(3), 7)),
        ("motion_ref", lambda: dc.ResidualFrameVelocity(panda, "panda_hand", np.zeros(3))),
        ("reference", lambda: dc.ResidualFrameVelocity(panda, "panda_hand", np.zeros(6),
                                                       pin.WORLD)),
        ("c_ref", lambda: dc.ResidualCoMPosition(panda, [0.0, np.nan, 0.0], 7)),
        ("x_ref", lambda: dc.ResidualState(panda, np.zeros(3), 7)),
        ("u_ref", lambda: dc.ResidualControl(panda, 7, np.zeros(6))),
        ("nu", lambda: dc.ResidualControl(panda, 0)),
        ("nu", lambda: dc.ResidualState(dk.StateVector(3))),
        ("state", lambda: dc.ResidualFrameTranslation(dk.StateVector(3), 0, np.zeros(3), 1)),
        ("state", lambda: dc.CostSum("panda", 7)),
        ("pin_data", lambda: dc.ResidualCoMPosition(panda, np.zeros(3), 7).create_data(None)),
        ("nr", lambda: dc.ActivationQuad(0)),
        ("weights", lambda: dc.ActivationWeightedQuad([1.0, -1.0])),
        ("weights", lambda: dc.ActivationWeightedQuadBarrier([0, 0], [1, 1], [1.0])),
        ("lb, ub", lambda: dc.ActivationQuadBarrier([0.0, 2.0], [1.0, 1.0])),
        ("ub", lambda: dc.ActivationQuadBarrier([0.0, 0.0], [1.0])),
        ("lb", lambda: dc.ActivationQuadBarrier([np.nan], [1.0])),
        ("name", lambda: costs.add("x", dc.ResidualState(panda, nu=7))),
        ("name", lambda: costs.set_active("nope", False)),
        ("name", lambda: costs.remove("nope")),
        ("residual", lambda: costs.add("y", dc.ResidualControl(panda, 3))),
        ("residual", lambda: costs.add("y", "not a residual")),
        ("weight", lambda: costs.add("y", dc.ResidualState(panda, nu=7), -1.0)),
        ("weight", lambda: costs.add("y", dc.ResidualState(panda, nu=7), np.nan)),
        ("activation", lambda: costs.add("y", dc.ResidualState(panda, nu=7), 1.0,
                                         dc.ActivationQuad(3))),
    ]


@pytest.mark.parametrize("argument, build", bad_inputs(),
                         ids=[f"{i}-{a}" for i, (a, _) in enumerate(bad_inputs())])
def test_bad_input_raises_value_error_naming_the_argument(argument, build):
    with pytest.raises(ValueError, match=f"^{argument}: "):
        build()


def test_exact_hessian_adds_the_residual_curvature():
    from ddpkit.problems.double_pendulum import double_pendulum

    x, u = np.array([0.3, -0.7, 0.2, 0.1]), np.array([0.4])
    exact = double_pendulum(N=2).running_models[0]
    gauss_newton = double_pendulum(N=2, exact_hessian=False).running_models[0]
    check = dk.check_derivatives(exact, x, u)
    assert check.ok, check
    d_exact, d_gn = exact.create_data(), gauss_newton.create_data()
    for model, data in ((exact, d_exact), (gauss_newton, d_gn)):
        model.calc(data, x, u)
        model.calc_diff(data, x, u)
    assert np.abs(d_exact.Lxx - d_gn.Lxx).max() > 1e-7  # the curvature Gauss-Newton drops
    np.testing.assert_array_equal(d_exact.Lx, d_gn.Lx)
    assert exact._exact_costs() and not gauss_newton._exact_costs()


def test_exact_hessian_needs_every_residual_to_write_it():
    """Revolute joints' frame translations and a free-flyer's state residual write their
    curvature; a frame rotation, or a translation on a free-flyer's chain, do not."""
    state = dk.StateMultibody(pin.buildSampleModelManipulator())
    costs = dk.CostSum(state, state.nv, exact_hessian=True)
    costs.add("u", dk.ResidualControl(state, state.nv))  # affine: no curvature
    frame = state.pin_model.nframes - 1
    costs.add("hand", dk.ResidualFrameTranslation(state, frame, np.zeros(3)))
    with pytest.raises(ValueError, match="residual: ResidualFrameRotation writes no "
                                         "calc_hessian_batch"):
        costs.add("tilt", dk.ResidualFrameRotation(state, frame, np.eye(3)))
    humanoid = dk.StateMultibody(pin.buildSampleModelHumanoid())  # a free flyer
    loose = dk.CostSum(humanoid, humanoid.nv)
    loose.add("q", dk.ResidualState(humanoid))  # the free-flyer's log6: written
    loose.add("hand", dk.ResidualFrameTranslation(humanoid, humanoid.pin_model.nframes - 1,
                                                  np.zeros(3)))
    with pytest.raises(ValueError, match="ResidualFrameTranslation writes no"):
        loose.exact_hessian = True
    assert not loose.exact_hessian
    loose.remove("hand")
    loose.exact_hessian = True
    assert loose.exact_hessian
