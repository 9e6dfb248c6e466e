"""Contact forward dynamics and impulse dynamics (ddpkit.multibody.contact_fwd, .impulse):
derivatives against finite differences on ANYmal, Talos' legs, solo12 and the Panda, and
the same nodes against Crocoddyl's DifferentialActionModelContactFwdDynamics and
ActionModelImpulseFwdDynamics (Budhiraja et al. 2018)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from conftest import robot_model
from ddpkit.multibody.contacts import REFERENCE_FRAMES

LWA, LOCAL = pin.LOCAL_WORLD_ALIGNED, pin.LOCAL
#: The contact frames, contact size and reference frame of each robot's test node.
ROBOTS = {
    "anymal": (("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"), 3, LWA),
    "talos_legs": (("left_sole_link", "right_sole_link"), 6, LOCAL),
    "solo12": (("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"), 3, LWA),
    "panda": (("panda_hand",), 3, LWA),  # a fixed base
}
GAINS = (0.0, 50.0)  # Crocoddyl's gaits


# -- builders ---------------------------------------------------------------------------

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
        """State and (on running nodes) control regularisation and a frame translation."""
        nu, state = self.nu, self.state
        costs = dk.CostSum(state, nu)
        costs.add("state", dk.ResidualState(state, self.x_ref, nu), 0.5)
        if nu and not terminal:
            costs.add("control", dk.ResidualControl(state, nu), 1e-2)
        costs.add("foot", dk.ResidualFrameTranslation(state, self.frames[0], self.p_ref, nu),
                  3.0)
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


@pytest.mark.parametrize("name", ["anymal", "talos_legs"])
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
    # Crocoddyl damps J M^-1 J^T by 1e-12, Pinocchio's proximal solve does not: ~1e-11.
    for ours, theirs, what in ((data.xnext, cdata.xnext, "xnext"), (data.f, f, "impulses"),
                               (data.Fx, cdata.Fx, "Fx"), (data.df_dx, df_dx, "df_dx"),
                               (data.cost, cdata.cost, "cost"), (data.Lx, cdata.Lx, "Lx"),
                               (data.Lxx, cdata.Lxx, "Lxx")):
        assert_close(ours, theirs, 1e-8, what)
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
