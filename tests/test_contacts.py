"""Contact forward dynamics and impulse dynamics (ddpkit.multibody.contact_fwd, .impulse):
derivatives against finite differences on ANYmal, Talos' legs, solo12 and the Panda, and
the same nodes against Crocoddyl's DifferentialActionModelContactFwdDynamics and
ActionModelImpulseFwdDynamics (Budhiraja et al. 2018)."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from ddpkit.problems._common import _kinematic_model

LWA, LOCAL = pin.LOCAL_WORLD_ALIGNED, pin.LOCAL
#: The contact frames, contact size and reference frame of each robot's test node.
ROBOTS = {
    "anymal": (("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"), 3, LWA),
    "talos_legs": (("left_sole_link", "right_sole_link"), 6, LOCAL),
    "solo12": (("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"), 3, LWA),
    "panda": (("panda_hand",), 3, LWA),  # a fixed base
}
GAINS = (0.0, 50.0)  # Crocoddyl's gaits
FORCE_WEIGHT = 1e-3


# -- builders ---------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def robot_model(name: str) -> pin.Model:
    """The robot's kinematic model as example-robot-data builds it, without its meshes."""
    return _kinematic_model(name)


class ForceResidual(dk.Residual):
    """A user residual written per node, r = f (all of the node's stacked forces), read
    from pin_data.contacts: Rx = df_dx, Ru = df_du."""

    def __init__(self, state, nc, nu):
        super().__init__(state, nc, nu)

    def calc(self, rdata, x, u):
        rdata.r[:] = rdata.pinocchio.contacts.f

    def calc_diff(self, rdata, x, u):
        rdata.Rx[:] = rdata.pinocchio.contacts.df_dx
        rdata.Ru[:] = rdata.pinocchio.contacts.df_du


class Node:
    """One robot's contact node: state, actuation, contacts and cost sums (ddpkit)."""

    def __init__(self, name, gains=GAINS, kind=None, reference=None, refs=None,
                 impulse=False):
        frames, default_kind, default_ref = ROBOTS[name]
        self.name, self.frames = name, frames
        self.kind, self.reference = kind or default_kind, reference or default_ref
        self.gains = gains
        self.state = dk.StateMultibody(robot_model(name))
        fixed = self.state.pin_model.joints[1].shortname() != "JointModelFreeFlyer"
        self.actuation = (dk.ActuationFull(self.state) if fixed
                          else dk.ActuationFloatingBase(self.state))
        self.nu = 0 if impulse else self.actuation.nu
        self.refs = refs if refs is not None else [None] * len(frames)
        self.contacts = dk.ContactSet(self.state)
        for frame, ref in zip(frames, self.refs):
            cls = dk.Contact3D if self.kind == 3 else dk.Contact6D
            self.contacts.add(frame + "_contact", cls(self.state, frame, ref, self.reference,
                                                      gains))
        rng = np.random.default_rng(3)
        self.x_ref = self.state.rand(rng)
        self.p_ref = rng.standard_normal(3)

    def costs(self, terminal=False):
        """State and (on running nodes) control regularisation, a frame translation and
        the forces (impulses) squared, read from pin_data.contacts."""
        nu, state = self.nu, self.state
        costs = dk.CostSum(state, nu)
        costs.add("state", dk.ResidualState(state, self.x_ref, nu), 0.5)
        if nu and not terminal:
            costs.add("control", dk.ResidualControl(state, nu), 1e-2)
        costs.add("foot", dk.ResidualFrameTranslation(state, self.frames[0], self.p_ref, nu),
                  3.0)
        costs.add("force", ForceResidual(state, self.contacts.nc, nu), FORCE_WEIGHT)
        return costs

    def dynamics(self, armature=None, terminal=False):
        return dk.ContactFwdDynamics(self.state, self.actuation, self.contacts,
                                     self.costs(terminal), armature=armature)

    def impulse_model(self, armature=None):
        return dk.ImpulseFwdDynamics(self.state, self.contacts, self.costs(), 0.0, armature)

    # -- Crocoddyl's same node ---------------------------------------------------------

    def crocoddyl_costs(self, croc, cstate, nu, terminal=False):
        costs = croc.CostModelSum(cstate, nu)
        res = croc.ResidualModelState(cstate, self.x_ref, nu)
        costs.addCost("state", croc.CostModelResidual(cstate, res), 0.5)
        if nu and not terminal:
            costs.addCost("control", croc.CostModelResidual(
                cstate, croc.ResidualModelControl(cstate, nu)), 1e-2)
        fid = self.state.pin_model.getFrameId(self.frames[0])
        res = croc.ResidualModelFrameTranslation(cstate, fid, self.p_ref, nu)
        costs.addCost("foot", croc.CostModelResidual(cstate, res), 3.0)
        for frame in self.frames:  # on a terminal node both read zero forces
            fid = self.state.pin_model.getFrameId(frame)
            res = croc.ResidualModelContactForce(cstate, fid, pin.Force.Zero(), self.kind,
                                                 nu, True)
            costs.addCost(frame + "_force", croc.CostModelResidual(cstate, res),
                          FORCE_WEIGHT)
        return costs

    def crocoddyl_dynamics(self, croc, armature=None, terminal=False):
        cstate = croc.StateMultibody(self.state.pin_model)
        fixed = isinstance(self.actuation, dk.ActuationFull)
        actuation = (croc.ActuationModelFull(cstate) if fixed
                     else croc.ActuationModelFloatingBase(cstate))
        nu = actuation.nu
        contacts = croc.ContactModelMultiple(cstate, nu)
        for frame, ref in zip(self.frames, self.refs):
            fid = self.state.pin_model.getFrameId(frame)
            gains = np.array(self.gains)
            if self.kind == 3:
                ref = np.zeros(3) if ref is None else ref
                contact = croc.ContactModel3D(cstate, fid, ref, self.reference, nu, gains)
            else:
                ref = pin.SE3.Identity() if ref is None else ref
                contact = croc.ContactModel6D(cstate, fid, ref, self.reference, nu, gains)
            contacts.addContact(frame + "_contact", contact)
        dam = croc.DifferentialActionModelContactFwdDynamics(
            cstate, actuation, contacts, self.crocoddyl_costs(croc, cstate, nu, terminal),
            0.0, True)
        if armature is not None:
            dam.armature = armature
        return dam

    def crocoddyl_impulse(self, croc, armature=None):
        cstate = croc.StateMultibody(self.state.pin_model)
        impulses = croc.ImpulseModelMultiple(cstate)
        for frame in self.frames:
            fid = self.state.pin_model.getFrameId(frame)
            cls = croc.ImpulseModel3D if self.kind == 3 else croc.ImpulseModel6D
            impulses.addImpulse(frame + "_contact", cls(cstate, fid, self.reference))
        model = croc.ActionModelImpulseFwdDynamics(
            cstate, impulses, self.crocoddyl_costs(croc, cstate, 0), 0.0, 1e-12, True)
        if armature is not None:
            model.armature = armature
        return model


def crocoddyl_forces(node: Node, multibody, impulse=False):
    """Crocoddyl's forces (f, df_dx, df_du) in our stacking order (Crocoddyl's is by name)."""
    items = (multibody.impulses.impulses if impulse else multibody.contacts.contacts)
    f, dfx, dfu = [], [], []
    for frame in node.frames:
        d = items[frame + "_contact"]
        f.append(d.f.linear if node.kind == 3 else d.f.vector)
        dfx.append(d.df_dx)
        if not impulse:
            dfu.append(d.df_du)
    return np.concatenate(f), np.vstack(dfx), (None if impulse else np.vstack(dfu))


def forces_by_differences(model, x, u, h=1e-6):
    """Central differences of the node's forces f(x ⊕ dx, u + du) (ndx + nu columns)."""
    state, data = model.state, model.create_data()
    z = state.ndx + model.nu
    cols = []
    for k in range(z):
        dz = np.zeros(z)
        dz[k] = h
        fs = []
        for s in (1.0, -1.0):
            model.calc(data, state.integrate(x, s * dz[:state.ndx]),
                       None if u is None else u + s * dz[state.ndx:])
            fs.append(data.f.copy())
        cols.append((fs[0] - fs[1]) / (2 * h))
    return np.array(cols).T


def assert_close(a, b, tol, what):
    scale = max(1.0, float(np.max(np.abs(b)))) if np.size(b) else 1.0
    err = float(np.max(np.abs(np.asarray(a) - b))) / scale if np.size(b) else 0.0
    assert err < tol, f"{what}: relative error {err:.2e}"


def random_point(node, rng, model=None):
    x = node.state.rand(rng)
    x[node.state.nq:] *= 0.5
    return x, rng.standard_normal(node.nu) * 5.0


# -- (a) derivatives against finite differences ------------------------------------------

@pytest.mark.parametrize("name", ["anymal", "talos_legs", "solo12", "panda"])
def test_contact_dynamics_derivatives(name, rng):
    """Fx, Fu, Lx, Lu of the differential and the integrated model, and df_dx, df_du."""
    node = Node(name)
    dam = node.dynamics()
    x, u = random_point(node, rng)
    dk.check_derivatives(dam, x, u, hessians=False)
    dk.check_derivatives(dk.IntegratedSemiImplicitEuler(dam, 1e-2), x, u, hessians=False)
    data = dam.create_data()
    dam.calc(data, x, u)
    dam.calc_diff(data, x, u)
    D = forces_by_differences(dam, x, u)
    ndx = node.state.ndx
    assert_close(data.df_dx, D[:, :ndx], 1e-6, "df_dx")
    assert_close(data.df_du, D[:, ndx:], 1e-6, "df_du")


@pytest.mark.parametrize("integrator", [dk.IntegratedEuler, dk.IntegratedRK4])
def test_other_integrators_of_contact_dynamics(integrator, rng):
    node = Node("solo12")
    dk.check_derivatives(integrator(node.dynamics(), 1e-2), *random_point(node, rng),
                         hessians=False)


def test_no_contact_is_free_dynamics(rng):
    """With no active contact the KKT system is M a = tau - b: FreeFwdDynamics' node."""
    node = Node("solo12")
    contacts = dk.ContactSet(node.state)
    contacts.add("foot", dk.Contact3D(node.state, "FL_FOOT"), active=False)
    armature = np.full(node.state.nv, 0.1)
    ours = dk.ContactFwdDynamics(node.state, node.actuation, contacts, armature=armature)
    free = dk.FreeFwdDynamics(node.state, node.actuation, armature=armature)
    x, u = random_point(node, rng)
    datas = [ours.create_data(), free.create_data()]
    for model, data in zip((ours, free), datas):
        model.calc(data, x, u)
        model.calc_diff(data, x, u)
    for name in ("xout", "Fx", "Fu"):
        assert_close(getattr(datas[0], name), getattr(datas[1], name), 1e-9, name)
    assert datas[0].f.shape == (0,)


@pytest.mark.parametrize("name", ["anymal", "talos_legs", "solo12"])
def test_impulse_dynamics_derivatives(name, rng):
    node = Node(name, impulse=True)
    model = node.impulse_model()
    x, _ = random_point(node, rng)
    dk.check_derivatives(model, x, np.zeros(0), hessians=False)
    data = model.create_data()
    model.calc(data, x, np.zeros(0))
    model.calc_diff(data, x, np.zeros(0))
    assert data.Fu.shape == (node.state.ndx, 0) and data.Lu.shape == (0,)
    assert_close(data.df_dx, forces_by_differences(model, x, np.zeros(0)), 1e-6, "df_dx")


@pytest.mark.parametrize("kind, reference", [(3, LOCAL), (6, LWA)])
def test_other_reference_frames_and_Kp(kind, reference, rng):
    """The reference frames not covered above, with Kp != 0 and references: 6D in world
    axes is built in the frame's axes and rotated (Pinocchio 4.0.0's own LWA derivatives
    are wrong for Kp != 0)."""
    name = "anymal" if kind == 3 else "talos_legs"
    frames = ROBOTS[name][0]
    refs = ([rng.standard_normal(3) for _ in frames] if kind == 3
            else [pin.SE3(pin.rpy.rpyToMatrix(*rng.standard_normal(3)),
                          rng.standard_normal(3)) for _ in frames])
    node = Node(name, gains=(7.0, 3.0), kind=kind, reference=reference, refs=refs)
    dam = node.dynamics()
    x, u = random_point(node, rng)
    dk.check_derivatives(dam, x, u, hessians=False)
    data = dam.create_data()
    dam.calc(data, x, u)
    dam.calc_diff(data, x, u)
    D = forces_by_differences(dam, x, u)
    assert_close(np.hstack([data.df_dx, data.df_du]), D, 1e-6, "df")
    impulse = Node(name, kind=kind, reference=reference, impulse=True).impulse_model()
    dk.check_derivatives(impulse, x, np.zeros(0), hessians=False)


# -- (b, d, f, g) the contact node against Crocoddyl -------------------------------------

def compare_contact_node(croc, node, rng, armature=None):
    """Our node and Crocoddyl's at one random point: the differential models' xout, forces,
    Fx, Fu, df_dx, df_du, cost, Lx, Lu; the Euler nodes' xnext, Fx, Fu, cost and cost
    derivatives; the terminal nodes' cost, Lx, Lxx (forces zero)."""
    dam, cdam = node.dynamics(armature), node.crocoddyl_dynamics(croc, armature)
    x, u = random_point(node, rng)
    data, cdata = dam.create_data(), cdam.createData()
    dam.calc(data, x, u)
    dam.calc_diff(data, x, u)
    cdam.calc(cdata, x, u)
    cdam.calcDiff(cdata, x, u)
    f, df_dx, df_du = crocoddyl_forces(node, cdata.multibody)
    for ours, theirs, what in ((data.xout, cdata.xout, "xout"), (data.f, f, "f"),
                               (data.Fx, cdata.Fx, "Fx"), (data.Fu, cdata.Fu, "Fu"),
                               (data.df_dx, df_dx, "df_dx"), (data.df_du, df_du, "df_du"),
                               (data.cost, cdata.cost, "cost"), (data.Lx, cdata.Lx, "Lx"),
                               (data.Lu, cdata.Lu, "Lu"), (data.Lxx, cdata.Lxx, "Lxx")):
        assert_close(ours, theirs, 1e-9, what)
    dt = 1e-2
    iam, ciam = dk.IntegratedSemiImplicitEuler(dam, dt), croc.IntegratedActionModelEuler(cdam, dt)
    idata, cidata = iam.create_data(), ciam.createData()
    iam.calc(idata, x, u)
    iam.calc_diff(idata, x, u)
    ciam.calc(cidata, x, u)
    ciam.calcDiff(cidata, x, u)
    assert_close(node.state.diff(cidata.xnext, idata.xnext), 0.0, 1e-12, "xnext")
    for name in ("cost", "Fx", "Fu", "Lx", "Lu", "Lxx", "Lxu", "Luu"):
        assert_close(getattr(idata, name), getattr(cidata, name), 1e-9, name)
    # The terminal node: the costs of x alone, no forces.
    term, cterm = node.dynamics(armature, terminal=True), node.crocoddyl_dynamics(
        croc, armature, terminal=True)
    tdata, ctdata = term.create_data(), cterm.createData()
    term.calc(tdata, x)
    term.calc_diff(tdata, x)
    cterm.calc(ctdata, x)
    cterm.calcDiff(ctdata, x)
    for name in ("cost", "Lx", "Lxx"):
        assert_close(getattr(tdata, name), getattr(ctdata, name), 1e-9, f"terminal {name}")
    assert not tdata.f.any() and not tdata.pinocchio.contacts.f.any()


@pytest.mark.parametrize("name", ["anymal", "talos_legs", "panda"])
def test_contact_node_matches_crocoddyl(name, rng):
    croc = pytest.importorskip("crocoddyl")
    compare_contact_node(croc, Node(name), rng)


@pytest.mark.parametrize("kind, reference", [(3, LWA), (3, LOCAL), (6, LOCAL), (6, LWA)])
def test_baumgarte_Kp_matches_crocoddyl(kind, reference, rng):
    """Kp != 0 with non-trivial references: Crocoddyl's Kp (p - ref) (3D, in the frame's
    axes) and Kp log6(ref^-1 oMf) (6D) are Pinocchio's corrector against ref."""
    croc = pytest.importorskip("crocoddyl")
    name = "anymal" if kind == 3 else "talos_legs"
    frames = ROBOTS[name][0]
    refs = ([rng.standard_normal(3) for _ in frames] if kind == 3
            else [pin.SE3(pin.rpy.rpyToMatrix(*rng.standard_normal(3)),
                          rng.standard_normal(3)) for _ in frames])
    compare_contact_node(croc, Node(name, gains=(30.0, 8.0), kind=kind, reference=reference,
                                    refs=refs), rng)


@pytest.mark.parametrize("name", ["talos_legs", "solo12"])
def test_armature_matches_crocoddyl(name, rng):
    """Crocoddyl adds its armature to M's diagonal, on top of the model's own (Talos' model
    has 0.1 on its joints)."""
    croc = pytest.importorskip("crocoddyl")
    node = Node(name)
    armature = np.random.default_rng(5).uniform(0.05, 0.5, node.state.nv)
    compare_contact_node(croc, node, rng, armature)


# -- (c) the impulse node against Crocoddyl ----------------------------------------------

@pytest.mark.parametrize("name, reference", [("anymal", LWA), ("anymal", LOCAL),
                                             ("talos_legs", LOCAL), ("talos_legs", LWA)])
def test_impulse_node_matches_crocoddyl(name, reference, rng):
    croc = pytest.importorskip("crocoddyl")
    node = Node(name, reference=reference, impulse=True)
    model, cmodel = node.impulse_model(), node.crocoddyl_impulse(croc)
    x, u = random_point(node, rng)[0], np.zeros(0)
    data, cdata = model.create_data(), cmodel.createData()
    model.calc(data, x, u)
    model.calc_diff(data, x, u)
    cmodel.calc(cdata, x, u)
    cmodel.calcDiff(cdata, x, u)
    f, df_dx, _ = crocoddyl_forces(node, cdata.multibody, impulse=True)
    for ours, theirs, what in ((data.xnext, cdata.xnext, "xnext"), (data.f, f, "impulses"),
                               (data.Fx, cdata.Fx, "Fx"), (data.df_dx, df_dx, "df_dx"),
                               (data.cost, cdata.cost, "cost"), (data.Lx, cdata.Lx, "Lx"),
                               (data.Lxx, cdata.Lxx, "Lxx")):
        assert_close(ours, theirs, 1e-9, what)
    workspace = data.pinocchio.contacts
    nq = node.state.nq
    np.testing.assert_allclose(workspace.dv, data.xnext[nq:] - x[nq:], atol=1e-12)
    assert workspace.impulse and workspace.df_du.shape == (len(f), 0)


def test_impulse_armature_matches_crocoddyl_and_finite_differences(rng):
    """With armature the next velocity and the impulses equal Crocoddyl's; its dv+/dv
    block, a_partial_dtau M with M from computeRNEADerivatives (no armature), does not
    (Crocoddyl 3.2.1): ours is checked against finite differences instead."""
    croc = pytest.importorskip("crocoddyl")
    node = Node("talos_legs", impulse=True)
    armature = np.random.default_rng(5).uniform(0.05, 0.5, node.state.nv)
    model, cmodel = node.impulse_model(armature), node.crocoddyl_impulse(croc, armature)
    x, u = random_point(node, rng)[0], np.zeros(0)
    data, cdata = model.create_data(), cmodel.createData()
    model.calc(data, x, u)
    model.calc_diff(data, x, u)
    cmodel.calc(cdata, x, u)
    cmodel.calcDiff(cdata, x, u)
    assert_close(data.xnext, cdata.xnext, 1e-8, "xnext")
    assert_close(data.f, crocoddyl_forces(node, cdata.multibody, True)[0], 1e-8, "impulses")
    nv = node.state.nv
    assert_close(data.Fx[:, :nv], cdata.Fx[:, :nv], 1e-8, "Fx (q columns)")
    dk.check_derivatives(model, x, u, hessians=False)


# -- the node loop: kinematics contract and the contacts workspace, node by node -------------

class Probe(dk.Residual):
    """A per-node user residual, r = 0, that records what its node's workspace holds when
    its calc and calc_diff run: kinematics and ``pin_data.contacts``."""

    def __init__(self, state, nu):
        super().__init__(state, 1, nu)
        self.needs = dk.multibody.NEEDS
        model = state.pin_model
        self.frames = sorted({model.nframes - 1, model.nframes // 2})

    def _snap(self, d, diff):
        model = self.state.pin_model
        snap = {"oMi": np.array([M.homogeneous for M in d.oMi[1:]]),
                "v": np.array([m.vector for m in d.v[1:]]),
                "oMf": np.array([M.homogeneous for M in d.oMf]),
                "com": d.com[0].copy(), "vcom": d.vcom[0].copy(), "f": d.contacts.f.copy()}
        if d.contacts.impulse:
            snap["dv"] = d.contacts.dv.copy()
        if diff:
            snap.update(J=d.J.copy(), Jcom=d.Jcom.copy(), df_dx=d.contacts.df_dx.copy(),
                        df_du=d.contacts.df_du.copy(), vd=np.array([
                            np.hstack(pin.getFrameVelocityDerivatives(model, d, f, rf))
                            for f in self.frames for rf in (LOCAL, pin.WORLD, LWA)]))
            if d.contacts.impulse:
                snap["ddv_dx"] = d.contacts.ddv_dx.copy()
        return snap

    def calc(self, rdata, x, u):
        rdata.at_calc = self._snap(rdata.pinocchio, False)

    def calc_diff(self, rdata, x, u):
        rdata.at_diff = self._snap(rdata.pinocchio, True)


def reference_kinematics(probe: Probe, x):
    """What the contract promises, by the calls it names, on fresh data."""
    model, nq = probe.state.pin_model, probe.state.nq
    q, v = x[:nq], x[nq:]
    d, fkd = model.createData(), model.createData()
    pin.forwardKinematics(model, d, q, v)
    pin.updateFramePlacements(model, d)
    pin.centerOfMass(model, d, q, v)
    pin.computeJointJacobians(model, d, q)
    pin.jacobianCenterOfMass(model, d, q)
    pin.computeForwardKinematicsDerivatives(model, fkd, q, v, np.zeros(model.nv))
    return {"oMi": np.array([M.homogeneous for M in d.oMi[1:]]),
            "v": np.array([m.vector for m in d.v[1:]]),
            "oMf": np.array([M.homogeneous for M in d.oMf]), "com": d.com[0],
            "vcom": d.vcom[0], "J": d.J, "Jcom": d.Jcom, "vd": np.array([
                np.hstack(pin.getFrameVelocityDerivatives(model, fkd, f, rf))
                for f in probe.frames for rf in (LOCAL, pin.WORLD, LWA)])}


@pytest.mark.parametrize("kind", ["running", "terminal", "impulse"])
def test_node_loop_contract(kind, rng):
    """On a stack of three nodes, each node's readers see that node's kinematics (the
    contract of ddpkit.multibody.kinematics) and its forces, their derivatives (and for an
    impulse its velocity jump) in pin_data.contacts: those the stack stores for it; a
    terminal contact node has zero forces."""
    node = Node("solo12", impulse=(kind == "impulse"))
    nu = node.nu
    costs = dk.CostSum(node.state, nu)
    costs.add("probe", Probe(node.state, nu), 0.0)
    if kind == "impulse":
        model = dk.ImpulseFwdDynamics(node.state, node.contacts, costs)
    else:
        model = dk.ContactFwdDynamics(node.state, node.actuation, node.contacts, costs)
    n = 3
    xs = np.array([random_point(node, rng)[0] for _ in range(n)])
    us = None if kind == "terminal" else rng.standard_normal((n, nu))
    stack = model.create_stack(n)
    model.calc_batch(stack, xs, us)
    model.calc_diff_batch(stack, xs, us)
    rows = stack.costs.terms.by_name["probe"].residual.nodes
    nq = node.state.nq
    for i in range(n):
        ref = reference_kinematics(costs.terms["probe"].residual, xs[i])
        ref.update(f=stack.f[i], df_dx=stack.df_dx[i])
        if kind != "impulse":
            ref["df_du"] = stack.df_du[i]
        else:
            ref.update(dv=stack.xnext[i, nq:] - xs[i, nq:], df_du=np.zeros((node.contacts.nc, 0)),
                       ddv_dx=stack.Fx[i, node.state.nv:] - np.eye(2 * node.state.nv)[
                           node.state.nv:])
        for phase, snap in (("calc", rows[i].at_calc), ("calc_diff", rows[i].at_diff)):
            for key, value in snap.items():
                np.testing.assert_allclose(value, ref[key], atol=1e-9,
                                           err_msg=f"node {i} {phase} {key}")
        if kind == "terminal":
            assert not stack.f[i].any() and not stack.df_dx[i].any()
        else:
            assert np.abs(stack.f[i]).max() > 1e-3


def test_stack_equals_its_nodes(rng):
    """A stack of nodes gives each node what a lone node at its point gives."""
    node = Node("anymal")
    dam = node.dynamics()
    n = 4
    xs = np.array([random_point(node, rng)[0] for _ in range(n)])
    us = rng.standard_normal((n, node.nu))
    stack = dam.create_stack(n)
    dam.calc_batch(stack, xs, us)
    dam.calc_diff_batch(stack, xs, us)
    lone = dam.create_data()
    for i in range(n):
        dam.calc(lone, xs[i], us[i])
        dam.calc_diff(lone, xs[i], us[i])
        for name in ("xout", "f", "cost", "Fx", "Fu", "df_dx", "df_du", "Lx", "Lu", "Lxx"):
            np.testing.assert_array_equal(getattr(stack.row(i), name), getattr(lone, name),
                                          err_msg=name)


def test_inactive_contact_is_left_out(rng):
    """An inactive contact is not enforced and has no rows in f."""
    node = Node("anymal")
    full = dk.ContactSet(node.state)
    fewer = dk.ContactSet(node.state)
    for k, frame in enumerate(node.frames):
        full.add(frame, dk.Contact3D(node.state, frame, gains=GAINS), active=(k != 1))
        if k != 1:
            fewer.add(frame, dk.Contact3D(node.state, frame, gains=GAINS))
    assert full.nc == 9 and full.names == ("LF_FOOT", "LH_FOOT", "RH_FOOT")
    assert full.inactive == ("RF_FOOT",) and len(full.contacts) == 4
    fid = node.state.pin_model.getFrameId("LH_FOOT")
    assert full.slice("LH_FOOT") == full.slice(fid) == slice(3, 6)
    assert full.frames == fewer.frames
    x, u = random_point(node, rng)
    datas = []
    for contacts in (full, fewer):
        dam = dk.ContactFwdDynamics(node.state, node.actuation, contacts)
        data = dam.create_data()
        dam.calc(data, x, u)
        dam.calc_diff(data, x, u)
        datas.append(data)
        workspace = data.pinocchio.contacts
        assert workspace.slice("LH_FOOT") == workspace.slice(fid) == slice(3, 6)
        assert workspace.sizes[fid] == 3 and workspace.names[fid] == "LH_FOOT"
    for name in ("xout", "f", "Fx", "Fu", "df_dx"):
        np.testing.assert_allclose(getattr(datas[0], name), getattr(datas[1], name),
                                   atol=1e-12)


# -- quasi-static controls ----------------------------------------------------------------

@pytest.mark.parametrize("name", ["anymal", "talos_legs", "panda"])
def test_quasi_static_holds_the_robot_still(name):
    """u = quasi_static(x) gives zero acceleration at zero velocity, and equals
    Crocoddyl's quasiStatic (the minimum-norm actuation and forces balancing gravity)."""
    node = Node(name)
    model = node.state.pin_model
    configurations = model.referenceConfigurations
    q = next((configurations[k] for k in ("standing", "half_sitting") if k in configurations),
             pin.neutral(model))
    x = np.concatenate([q, np.zeros(model.nv)])
    dam = node.dynamics()
    u = dam.quasi_static(x)
    data = dam.create_data()
    dam.calc(data, x, u)
    np.testing.assert_allclose(data.xout, 0.0, atol=1e-9)
    assert np.allclose(dk.IntegratedSemiImplicitEuler(dam, 0.01).quasi_static(x), u)
    croc = pytest.importorskip("crocoddyl")
    cdam = node.crocoddyl_dynamics(croc)
    np.testing.assert_allclose(u, cdam.quasiStatic(cdam.createData(), x), atol=1e-9)
    impulse = Node(name, impulse=True).impulse_model()
    assert impulse.quasi_static(x).shape == (0,)


# -- integrated nodes in a problem ----------------------------------------------------------

def test_problem_of_contact_nodes_rolls_out_and_solves():
    """ANYmal standing on its four feet: the quasi-static controls keep it still through
    the generic Euler rollout, and FDDP from there keeps a low cost."""
    node = Node("anymal")
    x0 = np.concatenate([node.state.pin_model.referenceConfigurations["standing"],
                         np.zeros(node.state.nv)])
    node.x_ref, node.p_ref = x0.copy(), None
    costs = dk.CostSum(node.state, node.nu)
    costs.add("state", dk.ResidualState(node.state, x0, node.nu), 1.0)
    costs.add("control", dk.ResidualControl(node.state, node.nu), 1e-4)
    dam = dk.ContactFwdDynamics(node.state, node.actuation, node.contacts, costs)
    terminal_costs = dk.CostSum(node.state, node.nu)
    terminal_costs.add("state", dk.ResidualState(node.state, x0, node.nu), 10.0)
    terminal = dk.ContactFwdDynamics(node.state, node.actuation, node.contacts,
                                     terminal_costs)
    N, dt = 10, 1e-2
    problem = dk.ShootingProblem(x0, [dk.IntegratedSemiImplicitEuler(dam, dt)] * N,
                                 dk.IntegratedSemiImplicitEuler(terminal, dt))
    us = problem.quasi_static()
    xs = problem.rollout(us)
    np.testing.assert_allclose(xs, np.tile(x0, (N + 1, 1)), atol=1e-9)
    problem.calc_diff(xs, us)
    assert np.isfinite(problem.Fx).all() and np.isfinite(problem.Lxx).all()
    result = dk.FDDP(problem).solve(xs, us, maxiter=5)
    assert np.isfinite(result.cost) and result.cost <= problem.calc(xs, us) + 1e-9


def generic_forward_pass(problem, *args):
    """forward_pass with each model's rollout replaced by ActionModel's per-node loop."""
    from ddpkit.action import ActionModel
    from ddpkit.solvers.forward import forward_pass

    models = {id(m): m for m in problem.running_models}.values()
    for model in models:
        model.rollout = ActionModel.rollout.__get__(model)
    try:
        return forward_pass(problem, *args)
    finally:
        for model in models:
            del model.rollout


@pytest.mark.parametrize("name, clamp, integrator", [
    ("anymal", False, dk.IntegratedSemiImplicitEuler), ("anymal", True, dk.IntegratedEuler),
    ("panda", True, dk.IntegratedSemiImplicitEuler)])
def test_forward_pass_matches_the_per_node_loop(name, clamp, integrator, rng):
    """The Euler forward pass on contact nodes (tau = S u compiled, the acceleration from
    pin.constraintDynamics node by node, the costs after the loop) against ActionModel's
    per-node loop: feedback, gaps closed at alpha < 1, clamped controls; on a Lie group
    (ANYmal) and a Euclidean configuration (the Panda)."""
    from ddpkit.solvers.forward import forward_pass

    node = Node(name)
    model = integrator(node.dynamics(), 1e-2)
    model.u_lb, model.u_ub = -5.0 * np.ones(node.nu), 5.0 * np.ones(node.nu)
    terminal = integrator(node.dynamics(terminal=True), 1e-2)
    N = 6
    x0 = random_point(node, rng)[0]
    problem = dk.ShootingProblem(x0, [model] * N, terminal)
    us = problem.quasi_static() + rng.standard_normal((N, node.nu))
    xs = problem.rollout(us)
    xs = np.array([node.state.integrate(x, 1e-3 * rng.standard_normal(node.state.ndx))
                   for x in xs])
    problem.calc(xs, us)
    gaps = problem.gaps(xs)
    k = 0.5 * rng.standard_normal((N, node.nu))
    K = 0.05 * rng.standard_normal((N, node.nu, node.state.ndx))
    (run_model, _, _, stack), = problem.runs
    assert run_model.differential.affine_plan(stack.differential) is not None
    for alpha, g in ((1.0, None), (0.5, gaps)):
        ref_xs, ref_us = np.zeros_like(xs), np.zeros_like(us)
        ref = generic_forward_pass(problem, xs, us, k, K, alpha, ref_xs, ref_us, g, clamp)
        ref_costs, ref_f = problem.costs.copy(), stack.differential.f.copy()
        xs_out, us_out = np.zeros_like(xs), np.zeros_like(us)
        cost = forward_pass(problem, xs, us, k, K, alpha, xs_out, us_out, g, clamp)
        assert cost == pytest.approx(ref, rel=1e-12)
        np.testing.assert_allclose(xs_out, ref_xs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(us_out, ref_us, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(problem.costs, ref_costs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(stack.differential.f, ref_f, rtol=1e-12, atol=1e-10)
        if clamp:
            assert (np.abs(us_out) <= 5.0).all()


def test_models_pickle(rng):
    """Problems travel pickled (solve_many): contact and impulse models rebuild."""
    import pickle

    node, impulse = Node("anymal"), Node("anymal", impulse=True)
    x, u = random_point(node, rng)
    for model, uu in ((dk.IntegratedSemiImplicitEuler(node.dynamics(np.full(18, 0.1)), 0.01),
                       u), (impulse.impulse_model(), np.zeros(0))):
        copy = pickle.loads(pickle.dumps(model))
        a, b = model.create_data(), copy.create_data()
        for m, d in ((model, a), (copy, b)):
            m.calc(d, x, uu)
            m.calc_diff(d, x, uu)
        for name in ("xnext", "cost", "Fx", "Fu", "Lx", "Lxx"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# -- bad input ------------------------------------------------------------------------------

def test_bad_input_is_refused_by_name():
    node = Node("anymal")
    state = node.state
    cases = [
        (lambda: dk.Contact3D(state, "no_such_frame"), "frame"),
        (lambda: dk.Contact3D(state, 10 ** 6), "frame"),
        (lambda: dk.Contact3D(state, 2.5), "frame"),
        (lambda: dk.Contact3D(state, "LF_FOOT", gains=(1.0,)), "gains"),
        (lambda: dk.Contact3D(state, "LF_FOOT", gains=(np.nan, 1.0)), "gains"),
        (lambda: dk.Contact3D(state, "LF_FOOT", gains="ab"), "gains"),
        (lambda: dk.Contact3D(state, "LF_FOOT", reference_frame=pin.WORLD), "reference_frame"),
        (lambda: dk.Contact3D(state, "LF_FOOT", ref=np.zeros(2)), "ref"),
        (lambda: dk.Contact6D(state, "LF_FOOT", ref=np.eye(4)), "ref"),
        (lambda: dk.Contact3D(dk.StateVector(4), "LF_FOOT"), "state"),
        (lambda: node.contacts.add("LF_FOOT_contact", dk.Contact3D(state, "LF_FOOT")), "name"),
        (lambda: node.contacts.add("again", dk.Contact3D(state, "LF_FOOT")), "contact"),
        (lambda: node.contacts.add("x", "not a contact"), "contact"),
        (lambda: node.contacts.slice("base"), "frame"),
        (lambda: node.contacts.set_active("nope", False), "name"),
        (lambda: dk.ContactFwdDynamics(state, node.actuation, "contacts"), "contacts"),
        (lambda: dk.ContactFwdDynamics(state, node.actuation, node.contacts,
                                       dk.CostSum(state, 3)), "costs"),
        (lambda: dk.ContactFwdDynamics(state, node.actuation, node.contacts,
                                       armature=-np.ones(state.nv)), "armature"),
        (lambda: dk.ContactFwdDynamics(state, node.actuation, node.contacts,
                                       armature=np.ones(3)), "armature"),
        (lambda: dk.ContactFwdDynamics(dk.StateVector(4), node.actuation, node.contacts),
         "state"),
        (lambda: dk.ImpulseFwdDynamics(state, node.contacts, node.costs()), "costs"),
        (lambda: dk.ImpulseFwdDynamics(state, node.contacts, r_coeff=-1.0), "r_coeff"),
        (lambda: node.dynamics().create_data().pinocchio.contacts.slice("base"), "frame"),
    ]
    for make, name in cases:
        with pytest.raises(ValueError, match=rf"^{name}:"):
            make()


def test_changed_contact_set_refuses_stale_stacks(rng):
    """A stack keeps its force layout: after the set changes it raises instead of
    computing with stale slices."""
    node = Node("anymal")
    dam = node.dynamics()
    impulse = Node("anymal", impulse=True)
    impulse.contacts = node.contacts
    imodel = impulse.impulse_model()
    data, idata = dam.create_data(), imodel.create_data()
    x, u = random_point(node, rng)
    dam.calc(data, x, u)
    node.contacts.set_active("RF_FOOT_contact", False)
    for call in (lambda: dam.calc(data, x, u), lambda: dam.calc_diff(data, x, u),
                 lambda: dam.calc(data, x), lambda: imodel.calc(idata, x, np.zeros(0))):
        with pytest.raises(ValueError, match="^contacts: the ContactSet changed"):
            call()
    dam = dk.ContactFwdDynamics(node.state, node.actuation, node.contacts)
    fresh = dam.create_data()  # a new stack, laid out for the new set
    dam.calc(fresh, x, u)
    assert fresh.f.shape == (9,)
