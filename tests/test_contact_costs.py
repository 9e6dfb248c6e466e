"""Contact costs: the cones' A, lb, ub against Crocoddyl's; the contact residuals'
formulas on a hand-made ContactWorkspace (the values a contact node leaves on
``pin_data.contacts``); the CoM velocity and impulse-CoM residuals against finite
differences; the quadratic barrier (with ActivationBounds' beta) against Crocoddyl's; and
ValueErrors on bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
import ddpkit.costs as dc
from conftest import robot_model
from ddpkit.action import relative_error

FEET = {"anymal": ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"),
        "talos_legs": ("left_sole_link", "right_sole_link")}
SIZE = {"anymal": 3, "talos_legs": 6}
NU = {"anymal": 12, "talos_legs": 12}
H = 1e-6


def random_rotation(rng) -> np.ndarray:
    return pin.exp3(rng.uniform(-2, 2, 3))


class Workspace:
    """What a contact node's ContactWorkspace holds at node i (the spec's contract): ``f``
    (nc), ``df_dx`` (nc, ndx), ``df_du`` (nc, nu) of the contacts {frame name: size} in
    that order, ``slices``, ``sizes``, ``impulse``, and ``dv``, ``ddv_dx`` (None off an
    impulse node)."""

    def __init__(self, model: pin.Model, contacts: dict, f, df_dx, df_du,
                 impulse: bool = False) -> None:
        self.model, self.slices, self.sizes, start = model, {}, {}, 0
        for name, size in contacts.items():
            fid = model.getFrameId(name)
            self.slices[fid], self.sizes[fid] = slice(start, start + size), size
            start += size
        assert len(f) == start
        self.f, self.df_dx, self.df_du = f, df_dx, df_du
        self.impulse, self.dv, self.ddv_dx = impulse, None, None

    @classmethod
    def random(cls, model: pin.Model, contacts: dict, ndx: int, nu: int, rng,
               impulse: bool = False) -> "Workspace":
        nc = sum(contacts.values())
        return cls(model, contacts, rng.standard_normal(nc), rng.standard_normal((nc, ndx)),
                   rng.standard_normal((nc, nu)), impulse)

    def slice(self, frame) -> slice:
        return self.slices[frame if isinstance(frame, int) else self.model.getFrameId(frame)]


def robot(name: str):
    return dk.StateMultibody(robot_model(name))


def run_loop(residual, pin_data, workspaces, xs, us):
    """A node loop over len(workspaces) nodes: node i's workspace on pin_data, then the
    readers; then the batch forms. Returns the residual's stack."""
    stack = residual.create_stack(len(xs), pin_data)
    for phase in ("calc", "calc_diff"):
        for i, workspace in enumerate(workspaces):
            pin_data.contacts = workspace
            getattr(residual, "read_" + phase)(stack.row(i), i, xs, us, pin_data)
        getattr(residual, phase + "_batch")(stack, xs, us)
    return stack


# --- cones ----------------------------------------------------------------------------------

@pytest.mark.parametrize("nf", [2, 4, 6, 16])
@pytest.mark.parametrize("inner_appr", [True, False])
def test_cones_match_crocoddyl(nf, inner_appr, rng):
    croc = pytest.importorskip("crocoddyl", reason="Crocoddyl is an optional peer for tests")
    for R in (np.eye(3), random_rotation(rng), random_rotation(rng)):
        mu, box = rng.uniform(0.1, 1.5), rng.uniform(0.05, 0.3, 2)
        low = rng.uniform(0, 5)
        for high in (low + rng.uniform(1, 100), np.inf):
            pairs = [(dc.FrictionCone(R, mu, nf, inner_appr, low, high),
                      croc.FrictionCone(R, mu, nf, inner_appr, low, high)),
                     (dc.WrenchCone(R, mu, box, nf, inner_appr, low, high),
                      croc.WrenchCone(R, mu, box, nf, inner_appr, low, high))]
            for ours, theirs in pairs:
                assert ours.A.shape == theirs.A.shape
                assert np.allclose(ours.A, theirs.A, rtol=0, atol=1e-15)
                assert np.array_equal(ours.lb, theirs.lb)
                assert np.array_equal(ours.ub, theirs.ub)
        ours, theirs = dc.CoPSupport(R, box), croc.CoPSupport(R, box)
        assert np.allclose(ours.A, theirs.A, rtol=0, atol=1e-15)
        assert np.array_equal(ours.lb, theirs.lb) and np.array_equal(ours.ub, theirs.ub)
    defaults = (dc.FrictionCone(np.eye(3), 0.7), croc.FrictionCone(np.eye(3), 0.7))
    assert np.array_equal(defaults[0].A, defaults[1].A)
    assert np.array_equal(defaults[0].ub, defaults[1].ub)


def test_friction_cone_geometry(rng):
    """Its facets contain the inscribed polygon: a force at angle φ on the boundary of the
    cone mu cos(π/nf) (inner) satisfies A f <= ub; the outer cone's facets touch the true
    cone along its edges t_i; the last row is the normal."""
    R, mu, nf = random_rotation(rng), 0.6, 8
    inner, outer = dc.FrictionCone(R, mu, nf), dc.FrictionCone(R, mu, nf, False)
    for phi in rng.uniform(0, 2 * np.pi, 20):
        f_inner = R @ np.array([mu * np.cos(np.pi / nf) * np.cos(phi),
                                mu * np.cos(np.pi / nf) * np.sin(phi), 1.0])
        assert (inner.A @ f_inner <= inner.ub + 1e-12).all()
        f_true = R @ np.array([mu * np.cos(phi), mu * np.sin(phi), 1.0])
        assert (outer.A @ f_true <= outer.ub + 1e-12).all()  # the cone inside the polygon
    edge = R @ np.array([mu, 0.0, 1.0])  # on the cone and on facet 0 of the outer one
    assert np.isclose((outer.A @ edge)[0], 0.0, atol=1e-12)
    assert np.allclose(inner.A[-1], R[:, 2]) and np.allclose(inner.nsurf, R[:, 2])
    assert inner.lb[-1] == 0 and inner.ub[-1] == np.inf


def test_wrench_cone_and_cop_geometry():
    """A vertical force at the centre of the foot lies strictly inside; a CoP beyond the
    edge of the foot (τ_x = W f_n) violates the CoP rows."""
    box = np.array([0.2, 0.1])
    cone, cop = dc.WrenchCone(np.eye(3), 0.7, box), dc.CoPSupport(np.eye(3), box)
    w = np.array([0, 0, 100.0, 0, 0, 0])
    assert (cone.A @ w <= 0).sum() == len(cone.A) - 1 and (cop.A @ w < 0).all()
    w_edge = np.array([0, 0, 100.0, 0.06 * 100.0, 0, 0])  # |τ_x| > (W/2) f_n = 5
    assert (cop.A @ w_edge > 0).any() and (cone.A @ w_edge > 0).any()
    assert np.array_equal(cone.A[cone.nf + 1:cone.nf + 5], cop.A)


def test_cones_are_immutable():
    cone = dc.FrictionCone(np.eye(3), 0.7)
    with pytest.raises(AttributeError, match="immutable"):
        cone.mu = 0.5
    with pytest.raises(ValueError):
        cone.A[0, 0] = 1.0


# --- activations ----------------------------------------------------------------------------

def test_quadratic_barrier_matches_crocoddyl_with_beta(rng):
    croc = pytest.importorskip("crocoddyl", reason="Crocoddyl is an optional peer for tests")
    cone = dc.FrictionCone(random_rotation(rng), 0.7, 4, True, 1.0, 50.0)
    lb = np.r_[-rng.uniform(0.2, 1, 3), -np.inf, 0.5]
    ub = np.r_[rng.uniform(0.2, 1, 3), 2.0, np.inf]
    for lo, hi in ((cone.lb, cone.ub), (lb, ub)):
        for beta in (1.0, 0.5, 0.0):
            ours = dc.ActivationQuadBarrier(lo, hi, beta)
            theirs = croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(lo, hi, beta))
            adata, cdata = ours.create_data(), theirs.createData()
            for _ in range(20):
                r = rng.uniform(-3, 3, len(lo)) * rng.integers(0, 2, len(lo))
                ours.calc(adata, r)
                ours.calc_diff(adata, r)
                theirs.calc(cdata, r)
                theirs.calcDiff(cdata, r)
                assert np.isclose(adata.a, cdata.a_value, rtol=1e-14, atol=1e-14)
                assert np.allclose(adata.Ar, cdata.Ar, rtol=0, atol=1e-14)
                assert np.array_equal(adata.Arr, cdata.Arr)


def test_barrier_beta_shrinks_finite_bounds():
    a = dc.ActivationQuadBarrier([-1.0, -np.inf, 1.0], [3.0, 2.0, 1.0], beta=0.5)
    assert np.array_equal(a.lb, [0.0, -np.inf, 1.0]) and np.array_equal(a.ub, [2.0, 2.0, 1.0])
    w = dc.ActivationWeightedQuadBarrier([-1.0], [1.0], [2.0], beta=0.25)
    assert np.array_equal(w.lb, [-0.25]) and w.beta == 0.25


# --- contact residuals on a hand-made workspace ---------------------------------------------

def contact_residuals(name: str, state, rng) -> dict:
    """Each contact residual on a contact of ``name``'s feet, with random references."""
    R, mu, box, nu = random_rotation(rng), rng.uniform(0.3, 1.0), np.array([0.2, 0.1]), NU[name]
    foot = FEET[name][1]
    residuals = {
        "force": dc.ResidualContactForce(state, foot, rng.standard_normal(SIZE[name]), nu),
        "friction": dc.ResidualContactFrictionCone(state, foot,
                                                   dc.FrictionCone(R, mu, 6, False), nu),
    }
    if SIZE[name] == 6:
        residuals["wrench"] = dc.ResidualContactWrenchCone(state, foot,
                                                           dc.WrenchCone(R, mu, box), nu)
        residuals["cop"] = dc.ResidualContactCoPPosition(state, foot, dc.CoPSupport(R, box),
                                                         nu)
    return residuals


def expected(kind: str, residual, workspace) -> tuple:
    """(r, Rx, Ru) by the definitions: the frame's force rows, A applied."""
    rows = workspace.slice(residual.frame_id)
    f, fx, fu = workspace.f[rows], workspace.df_dx[rows], workspace.df_du[rows]
    if kind == "force":
        return f - residual.f_ref, fx, fu
    if kind == "friction":  # on the linear force (a 6D contact's first three rows)
        f, fx, fu = f[:3], fx[:3], fu[:3]
    A = residual.cone.A
    return A @ f, A @ fx, A @ fu


@pytest.mark.parametrize("name", ["anymal", "talos_legs"])
def test_contact_residual_formulas(name, rng):
    state = robot(name)
    model, nu, n = state.pin_model, NU[name], 3
    contacts = {foot: SIZE[name] for foot in FEET[name]}
    workspaces = [Workspace.random(model, contacts, state.ndx, nu, rng) for _ in range(n)]
    xs = np.array([state.rand(rng) for _ in range(n)])
    us = rng.standard_normal((n, nu))
    pin_data = model.createData()
    for kind, residual in contact_residuals(name, state, rng).items():
        stack = run_loop(residual, pin_data, workspaces, xs, us)
        for i, workspace in enumerate(workspaces):
            r, Rx, Ru = expected(kind, residual, workspace)
            assert np.allclose(stack.r[i], r, rtol=0, atol=1e-12), kind
            assert np.allclose(stack.Rx[i], Rx, rtol=0, atol=1e-12), kind
            assert np.allclose(stack.Ru[i], Ru, rtol=0, atol=1e-12), kind
        # The per-node form: the workspace holds node 0 again.
        pin_data.contacts = workspaces[0]
        rdata = residual.create_data(pin_data)
        residual.calc(rdata, xs[0], us[0])
        residual.calc_diff(rdata, xs[0], us[0])
        r, Rx, _ = expected(kind, residual, workspaces[0])
        assert np.allclose(rdata.r, r) and np.allclose(rdata.Rx, Rx), kind
        # A terminal node: zero, as Crocoddyl's calc(data, x) of a contact residual.
        residual.calc(rdata, xs[0], None)
        residual.calc_diff(rdata, xs[0], None)
        assert not rdata.r.any() and not rdata.Rx.any(), kind


def test_contact_residuals_in_a_cost_sum(rng):
    """Through a CostSum's readers and Gauss-Newton sums: Lx = Σ w Rxᵀ Ar."""
    state = robot("anymal")
    model, nu = state.pin_model, 12
    pin_data = model.createData()
    pin_data.contacts = Workspace.random(model, {foot: 3 for foot in FEET["anymal"]},
                                         state.ndx, nu, rng)
    costs = dc.CostSum(state, nu)
    cones = {}
    for foot in FEET["anymal"]:
        cone = dc.FrictionCone(np.eye(3), 0.7, 4, False, 0.0, 20.0)
        cones[foot] = dc.ResidualContactFrictionCone(state, foot, cone, nu)
        costs.add(foot + "_cone", cones[foot], 10.0, dc.ActivationQuadBarrier(cone.lb, cone.ub))
    costs.add("LF_force", dc.ResidualContactForce(state, "LF_FOOT", [0, 0, 50.0], nu), 1e-3)
    cdata = costs.create_data(pin_data)
    x, u = state.rand(rng), rng.standard_normal(nu)
    costs.calc(cdata, x, u)
    costs.calc_diff(cdata, x, u)
    Lx, cost = np.zeros(state.ndx), 0.0
    for term in costs.terms.values():
        rdata = term.residual.create_data(pin_data)
        term.residual.calc(rdata, x, u)
        term.residual.calc_diff(rdata, x, u)
        adata = term.activation.create_data()
        term.activation.calc(adata, rdata.r)
        term.activation.calc_diff(adata, rdata.r)
        cost += term.weight * adata.a
        Lx += term.weight * rdata.Rx.T @ adata.Ar
    assert np.isclose(cdata.cost, cost, rtol=1e-12) and np.allclose(cdata.Lx, Lx, rtol=1e-12)


def test_contact_slice_found_once_and_again_for_a_new_workspace(rng):
    state = robot("anymal")
    model = state.pin_model
    residual = dc.ResidualContactForce(state, "RH_FOOT", np.zeros(3), 12)
    pin_data = model.createData()
    first = Workspace.random(model, dict.fromkeys(FEET["anymal"], 3), state.ndx, 12, rng)
    pin_data.contacts = first
    rdata = residual.create_data(pin_data)  # found at creation
    assert rdata.contact.rows == slice(9, 12)
    residual.calc(rdata, state.rand(rng), np.zeros(12))
    assert np.array_equal(rdata.r, first.f[9:12])
    # The node's contacts replaced (another phase): found again, in the new layout.
    second = Workspace.random(model, {"RH_FOOT": 3, "LF_FOOT": 3}, state.ndx, 12, rng)
    pin_data.contacts = second
    residual.calc(rdata, state.rand(rng), np.zeros(12))
    assert np.array_equal(rdata.r, second.f[0:3])
    # Made before the node had contacts: found lazily, at the first reading.
    late = model.createData()
    rdata = residual.create_data(late)
    late.contacts = first
    residual.calc(rdata, state.rand(rng), np.zeros(12))
    assert np.array_equal(rdata.r, first.f[9:12])


def test_contact_residual_errors_on_a_wrong_node(rng):
    state = robot("talos_legs")
    model, nu = state.pin_model, 12
    x, u = state.rand(rng), np.zeros(nu)
    free = model.createData()  # a free-dynamics node's workspace: no contacts
    residual = dc.ResidualContactFrictionCone(state, "left_sole_link",
                                              dc.FrictionCone(np.eye(3), 0.7), nu)
    rdata = residual.create_data(free)
    with pytest.raises(ValueError, match=r"^pin_data: .*pin_data\.contacts.*free dynamics"):
        residual.calc(rdata, x, u)
    one_foot = model.createData()
    one_foot.contacts = Workspace.random(model, {"right_sole_link": 6}, state.ndx, nu, rng)
    with pytest.raises(ValueError, match=r"^frame: 'left_sole_link' is not among this node's "
                                         r"contacts \['right_sole_link'\]"):
        residual.create_data(one_foot)
    points = model.createData()
    points.contacts = Workspace.random(model, {"left_sole_link": 3}, state.ndx, nu, rng)
    wrench = dc.ResidualContactWrenchCone(state, "left_sole_link",
                                          dc.WrenchCone(np.eye(3), 0.7, [0.2, 0.1]), nu)
    with pytest.raises(ValueError, match="^frame: 'left_sole_link' is a 3D contact, "
                                         "ResidualContactWrenchCone expects a 6D contact"):
        wrench.create_data(points)
    force6 = dc.ResidualContactForce(state, "left_sole_link", pin.Force.Zero(), nu)
    with pytest.raises(ValueError, match="^f_ref: has 6 values, but frame 'left_sole_link' "
                                         "is a 3D contact"):
        force6.create_data(points)
    com_jump = dc.ResidualImpulseCoM(state)
    with pytest.raises(ValueError, match=r"^pin_data: ResidualImpulseCoM reads the velocity "
                                         r"jump of an impulse node"):
        com_jump.calc(com_jump.create_data(points), x, np.zeros(0))


# --- centre of mass -------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["anymal", "talos_legs"])
def test_com_velocity_residual(name, rng):
    state = robot(name)
    model = state.pin_model
    residual = dc.ResidualCoMVelocity(state, rng.standard_normal(3), NU[name])
    assert residual.needs == {"com"} and residual.nr == 3
    x, u = state.rand(rng), rng.standard_normal(NU[name])
    check = dk.check_derivatives(residual, x, u, rng=rng)  # the node contract's kinematics
    assert check.ok
    data = model.createData()
    q, v = x[:state.nq], x[state.nq:]
    pin.centerOfMass(model, data, q, v)
    rdata = residual.create_data(data)
    residual.calc(rdata, x, u)
    assert np.allclose(rdata.r + residual.v_ref, pin.jacobianCenterOfMass(model, data, q) @ v)


def test_com_velocity_cost_on_a_running_node(rng):
    """On a free-dynamics running node the calc_diff readers run after the ABA derivatives
    and jacobianCenterOfMass (which replace the subtree CoMs that ∂ċ/∂q reads): the cost's
    Lx, Lu still match finite differences."""
    state = robot("anymal")
    actuation = dk.ActuationFloatingBase(state)
    costs = dc.CostSum(state, actuation.nu)
    costs.add("com_velocity", dc.ResidualCoMVelocity(state, [0.1, -0.2, 0.05], actuation.nu))
    costs.add("com", dc.ResidualCoMPosition(state, [0.0, 0.0, 0.4], actuation.nu))
    model = dk.FreeFwdDynamics(state, actuation, costs)
    check = dk.check_derivatives(model, state.rand(rng), rng.standard_normal(actuation.nu),
                                 hessians=False, rng=rng)
    assert check.ok, str(check)


def jump(state, W1, W2, q0, x):
    """A smooth stand-in for an impulse node's velocity jump Δv(x) = W1 (q ⊖ q0) + W2 v and
    its derivative [W1 ∂(q ⊖ q0)/∂q, W2]."""
    model, nq = state.pin_model, state.nq
    q, v = x[:nq], x[nq:]
    dv = W1 @ pin.difference(model, q0, q) + W2 @ v
    ddv_dx = np.hstack([W1 @ pin.dDifference(model, q0, q, pin.ARG1), W2])
    return dv, ddv_dx


@pytest.mark.parametrize("name", ["anymal", "talos_legs"])
def test_impulse_com_residual(name, rng):
    state = robot(name)
    model, nv = state.pin_model, state.nv
    W1, W2 = rng.standard_normal((nv, nv)), rng.standard_normal((nv, nv))
    q0 = state.rand(rng)[:state.nq]
    contacts = {foot: SIZE[name] for foot in FEET[name]}
    workspace = Workspace.random(model, contacts, state.ndx, 0, rng, impulse=True)
    pin_data = model.createData()
    pin_data.contacts = workspace
    residual = dc.ResidualImpulseCoM(state)
    assert residual.nu == 0 and residual.needs == frozenset()
    rdata, u = residual.create_data(pin_data), np.zeros(0)

    def r(x):
        workspace.dv, workspace.ddv_dx = jump(state, W1, W2, q0, x)
        residual.calc(rdata, x, u)
        return rdata.r.copy()

    x = state.rand(rng)
    value = r(x)
    residual.calc_diff(rdata, x, u)
    Jcom = pin.jacobianCenterOfMass(model, model.createData(), x[:state.nq])
    assert np.allclose(value, Jcom @ workspace.dv, rtol=0, atol=1e-12)
    Rx = np.array([(r(state.integrate(x, e)) - r(state.integrate(x, -e))) / (2 * H)
                   for e in np.eye(state.ndx) * H]).T
    assert relative_error(rdata.Rx, Rx) < 1e-7
    assert rdata.Ru.shape == (3, 0)


# --- end to end: on ddpkit's contact and impulse nodes, and against Crocoddyl's ----------

def contact_set(state, feet, six: bool) -> dk.ContactSet:
    """Crocoddyl's gait contacts on ``feet``: 3D in world axes or 6D in the foot's axes,
    gains (Kp, Kd) = (0, 50) (unused by an impulse)."""
    contacts = dk.ContactSet(state)
    for foot in feet:
        contacts.add(foot, dk.Contact6D(state, foot, gains=(0.0, 50.0)) if six
                     else dk.Contact3D(state, foot, gains=(0.0, 50.0)))
    return contacts


def crocoddyl_contacts(croc, cstate, feet, six: bool, nu: int):
    """Crocoddyl's ContactModelMultiple of :func:`contact_set`'s contacts."""
    contacts = croc.ContactModelMultiple(cstate, nu)
    for foot in feet:
        fid = cstate.pinocchio.getFrameId(foot)
        contacts.addContact(foot, croc.ContactModel6D(
            cstate, fid, pin.SE3.Identity(), pin.LOCAL, nu, np.array([0.0, 50.0])) if six
            else croc.ContactModel3D(cstate, fid, np.zeros(3), pin.LOCAL_WORLD_ALIGNED, nu,
                                     np.array([0.0, 50.0])))
    return contacts


def both_costs(croc, state, cstate, feet, six: bool, nu: int, rng):
    """The same contact cost terms as a ddpkit CostSum and, when ``croc`` is given, a
    Crocoddyl CostModelSum: per foot a friction cone (barrier), a force tracking term and,
    on 6D feet, a wrench cone and a CoP support (barriers)."""
    model, ours = state.pin_model, dc.CostSum(state, nu)
    theirs = None if croc is None else croc.CostModelSum(cstate, nu)
    R, box, k = random_rotation(rng) if six else np.eye(3), np.array([0.2, 0.1]), 6 if six else 3

    def add(name, residual, cresidual, weight, cone=None):
        barrier = None if cone is None else dc.ActivationQuadBarrier(cone.lb, cone.ub)
        ours.add(name, residual, weight, barrier)
        if croc is not None:
            activation = (croc.ActivationModelQuad(residual.nr) if cone is None else
                          croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(cone.lb,
                                                                                     cone.ub)))
            theirs.addCost(name, croc.CostModelResidual(cstate, activation, cresidual()),
                           weight)

    for foot in feet:
        fid = model.getFrameId(foot)
        cone = dc.FrictionCone(R, 0.7, 4, False, 5.0, 800.0)
        add(foot + "_cone", dc.ResidualContactFrictionCone(state, foot, cone, nu),
            lambda: croc.ResidualModelContactFrictionCone(
                cstate, fid, croc.FrictionCone(R, 0.7, 4, False, 5.0, 800.0), nu), 10.0, cone)
        f_ref = 50 * rng.standard_normal(6)
        add(foot + "_force", dc.ResidualContactForce(state, foot, f_ref[:k], nu),
            lambda: croc.ResidualModelContactForce(cstate, fid, pin.Force(f_ref), k, nu,
                                                   True), 1e-3)
        if six:
            wrench = dc.WrenchCone(R, 0.7, box, 4, True, 0.0, 800.0)
            add(foot + "_wrench", dc.ResidualContactWrenchCone(state, foot, wrench, nu),
                lambda: croc.ResidualModelContactWrenchCone(
                    cstate, fid, croc.WrenchCone(R, 0.7, box, 4, True, 0.0, 800.0), nu), 5.0,
                wrench)
            cop = dc.CoPSupport(R, box)
            add(foot + "_cop", dc.ResidualContactCoPPosition(state, foot, cop, nu),
                lambda: croc.ResidualModelContactCoPPosition(cstate, fid,
                                                             croc.CoPSupport(R, box), nu),
                3.0, cop)
    return ours, theirs


def random_point(state, nu, rng):
    """A state with moderate velocities and a control (the contact tests' points)."""
    x = state.rand(rng)
    x[state.nq:] *= 0.5
    return x, 5.0 * rng.standard_normal(nu)


def assert_relative(ours, theirs, tol=1e-9):
    ours, theirs = np.asarray(ours), np.asarray(theirs)
    scale = max(np.abs(theirs).max(initial=0.0), 1e-12)
    assert np.abs(ours - theirs).max(initial=0.0) <= tol * scale, (ours, theirs)


@pytest.mark.parametrize("name", ["anymal", "talos_legs"])
def test_contact_costs_on_a_contact_node_match_finite_differences(name, rng):
    """Every contact cost, the CoM velocity (whose ∂ċ/∂q the contact node's kinematics do
    not give) and the CoM position on a ContactFwdDynamics node, integrated: Lx, Lu of the
    one path against central differences of its cost; and the terminal node."""
    state, six, nu = robot(name), SIZE[name] == 6, NU[name]
    costs, _ = both_costs(None, state, None, FEET[name], six, nu, rng)
    costs.add("com_velocity", dc.ResidualCoMVelocity(state, [0.2, 0.0, 0.0], nu), 10.0)
    costs.add("com", dc.ResidualCoMPosition(state, [0.0, 0.0, 0.5], nu), 10.0)
    dam = dk.ContactFwdDynamics(state, dk.ActuationFloatingBase(state),
                                contact_set(state, FEET[name], six), costs)
    x, u = random_point(state, nu, rng)
    data = dam.create_data()
    dam.calc(data, x, u)
    assert data.cost > 1.0  # some cone or force term is active
    for model in (dam, dk.IntegratedSemiImplicitEuler(dam, 1e-2)):
        assert dk.check_derivatives(model, x, u, hessians=False, rng=rng).ok
    assert dk.check_derivatives(dam, x, terminal=True, hessians=False, rng=rng).ok


@pytest.mark.parametrize("name", ["anymal", "talos_legs"])
def test_contact_costs_match_crocoddyl(name, rng):
    """The same costs on ddpkit's ContactFwdDynamics and Crocoddyl's
    DifferentialActionModelContactFwdDynamics: cost, Lx, Lu on running nodes; cost and Lx
    on a terminal node (where Crocoddyl's contact residuals are zero)."""
    croc = pytest.importorskip("crocoddyl", reason="Crocoddyl is an optional peer for tests")
    state, six, nu = robot(name), SIZE[name] == 6, NU[name]
    cstate = croc.StateMultibody(state.pin_model)
    costs, ccosts = both_costs(croc, state, cstate, FEET[name], six, nu, rng)
    dam = dk.ContactFwdDynamics(state, dk.ActuationFloatingBase(state),
                                contact_set(state, FEET[name], six), costs)
    cdam = croc.DifferentialActionModelContactFwdDynamics(
        cstate, croc.ActuationModelFloatingBase(cstate),
        crocoddyl_contacts(croc, cstate, FEET[name], six, nu), ccosts, 0.0, True)
    data, cdata = dam.create_data(), cdam.createData()
    for _ in range(2):
        x, u = random_point(state, nu, rng)
        u *= 4.0  # forces outside the cones too
        dam.calc(data, x, u)
        dam.calc_diff(data, x, u)
        cdam.calc(cdata, x, u)
        cdam.calcDiff(cdata, x, u)
        assert cdata.cost > 1.0
        assert_relative(data.cost, cdata.cost)
        assert_relative(data.Lx, cdata.Lx)
        assert_relative(data.Lu, cdata.Lu)
        dam.calc(data, x)
        dam.calc_diff(data, x)
        cdam.calc(cdata, x)
        cdam.calcDiff(cdata, x)
        assert_relative(data.cost, cdata.cost)
        assert_relative(data.Lx, cdata.Lx)


@pytest.mark.parametrize("name", ["anymal", "talos_legs"])
def test_impulse_costs_match_crocoddyl_and_finite_differences(name, rng):
    """ResidualImpulseCoM, a force and a friction-cone residual on ddpkit's
    ImpulseFwdDynamics: Fx, Lx against central differences, and cost and Lx against
    Crocoddyl's ActionModelImpulseFwdDynamics (its force residuals in forward-dynamics
    mode, whose Jacobians follow the impulses)."""
    croc = pytest.importorskip("crocoddyl", reason="Crocoddyl is an optional peer for tests")
    state, six = robot(name), SIZE[name] == 6
    model, feet, k = state.pin_model, FEET[name][:2], SIZE[name]
    fid = model.getFrameId(feet[0])
    f_ref, cone = rng.standard_normal(6), dc.FrictionCone(np.eye(3), 0.7, 4, True, 0.5)
    costs = dc.CostSum(state, 0)
    costs.add("com", dc.ResidualImpulseCoM(state), 100.0)
    costs.add("force", dc.ResidualContactForce(state, feet[0], f_ref[:k], 0), 0.1)
    costs.add("cone", dc.ResidualContactFrictionCone(state, feet[0], cone, 0), 1.0,
              dc.ActivationQuadBarrier(cone.lb, cone.ub))
    node = dk.ImpulseFwdDynamics(state, contact_set(state, feet, six), costs)
    cstate = croc.StateMultibody(model)
    ccosts = croc.CostModelSum(cstate, 0)
    ccosts.addCost("com", croc.CostModelResidual(cstate, croc.ResidualModelImpulseCoM(cstate)),
                   100.0)
    ccosts.addCost("force", croc.CostModelResidual(cstate, croc.ResidualModelContactForce(
        cstate, fid, pin.Force(f_ref), k, 0, True)), 0.1)
    ccone = croc.FrictionCone(np.eye(3), 0.7, 4, True, 0.5)
    ccosts.addCost("cone", croc.CostModelResidual(
        cstate, croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(ccone.lb, ccone.ub)),
        croc.ResidualModelContactFrictionCone(cstate, fid, ccone, 0, True)), 1.0)
    impulses = croc.ImpulseModelMultiple(cstate)
    for foot in feet:
        foot_id = model.getFrameId(foot)
        impulses.addImpulse(foot, croc.ImpulseModel6D(cstate, foot_id, pin.LOCAL) if six
                            else croc.ImpulseModel3D(cstate, foot_id, pin.LOCAL_WORLD_ALIGNED))
    cnode = croc.ActionModelImpulseFwdDynamics(cstate, impulses, ccosts, 0.0, 1e-12, True)
    x, u = random_point(state, 0, rng)
    assert dk.check_derivatives(node, x, u, hessians=False, rng=rng).ok
    data, cdata = node.create_data(), cnode.createData()
    node.calc(data, x, u)
    node.calc_diff(data, x, u)
    cnode.calc(cdata, x, u)
    cnode.calcDiff(cdata, x, u)
    assert_relative(data.cost, cdata.cost)
    assert_relative(data.Lx, cdata.Lx)
    # Without a control (as a node of nu = 0 may be called) the impulses still count.
    node.calc(data, x)
    assert_relative(data.cost, cdata.cost)


# --- bad input ------------------------------------------------------------------------------

def bad_inputs():
    state = robot("talos_legs")
    R = np.eye(3)
    cone = dc.FrictionCone(R, 0.7)
    return [
        ("R", lambda: dc.FrictionCone(2 * np.eye(3), 0.7)),
        ("R", lambda: dc.WrenchCone(np.eye(2), 0.7, [0.2, 0.1])),
        ("R", lambda: dc.CoPSupport(np.diag([1.0, 1.0, -1.0]), [0.2, 0.1])),
        ("mu", lambda: dc.FrictionCone(R, 0.0)),
        ("mu", lambda: dc.FrictionCone(R, -0.5)),
        ("mu", lambda: dc.WrenchCone(R, np.nan, [0.2, 0.1])),
        ("nf", lambda: dc.FrictionCone(R, 0.7, 3)),
        ("nf", lambda: dc.FrictionCone(R, 0.7, 0)),
        ("nf", lambda: dc.WrenchCone(R, 0.7, [0.2, 0.1], 4.0)),
        ("inner_appr", lambda: dc.FrictionCone(R, 0.7, 4, "yes")),
        ("min_nforce", lambda: dc.FrictionCone(R, 0.7, 4, True, -1.0)),
        ("max_nforce", lambda: dc.FrictionCone(R, 0.7, 4, True, 5.0, 1.0)),
        ("max_nforce", lambda: dc.WrenchCone(R, 0.7, [0.2, 0.1], 4, True, 0.0, np.nan)),
        ("box", lambda: dc.WrenchCone(R, 0.7, [0.2, 0.0])),
        ("box", lambda: dc.CoPSupport(R, [0.2, 0.1, 0.3])),
        ("box", lambda: dc.CoPSupport(R, [0.2, np.inf])),
        ("beta", lambda: dc.ActivationQuadBarrier([0.0], [1.0], 1.5)),
        ("beta", lambda: dc.ActivationWeightedQuadBarrier([0.0], [1.0], [1.0], -0.1)),
        ("state", lambda: dc.ResidualContactForce(dk.StateVector(3), 0, np.zeros(3), 1)),
        ("frame", lambda: dc.ResidualContactForce(state, "no_such_frame", np.zeros(3), 12)),
        ("f_ref", lambda: dc.ResidualContactForce(state, "left_sole_link", np.zeros(4), 12)),
        ("f_ref", lambda: dc.ResidualContactForce(state, "left_sole_link",
                                                  [0.0, np.nan, 1.0], 12)),
        ("nu", lambda: dc.ResidualContactForce(state, "left_sole_link", np.zeros(3), -1)),
        ("cone", lambda: dc.ResidualContactFrictionCone(state, "left_sole_link",
                                                        dc.CoPSupport(R, [0.2, 0.1]), 12)),
        ("cone", lambda: dc.ResidualContactWrenchCone(state, "left_sole_link", cone, 12)),
        ("cop_support", lambda: dc.ResidualContactCoPPosition(state, "left_sole_link", cone,
                                                              12)),
        ("v_ref", lambda: dc.ResidualCoMVelocity(state, np.zeros(2), 12)),
        ("state", lambda: dc.ResidualImpulseCoM(dk.StateVector(4))),
        ("pin_data", lambda: dc.ResidualContactFrictionCone(state, "left_sole_link", cone,
                                                            12).create_data(None)),
    ]


@pytest.mark.parametrize("argument, build", bad_inputs(),
                         ids=[f"{i}-{a}" for i, (a, _) in enumerate(bad_inputs())])
def test_bad_input_raises_value_error_naming_the_argument(argument, build):
    with pytest.raises(ValueError, match=f"^{argument}: "):
        build()
