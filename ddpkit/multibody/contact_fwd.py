"""Contact forward dynamics: the acceleration of a multibody system whose contacts hold
some frames still, with the contact forces, evaluated on stacks of nodes.

The dynamics (Budhiraja et al. 2018, contact DDP; Crocoddyl's
DifferentialActionModelContactFwdDynamics) solve the KKT system of Gauss' principle::

    [M + diag(armature)  J^T] [ a]   [tau(x, u) - b(q, v)]
    [J                   0  ] [-f] = [-a0(q, v)          ]

with J the stacked contact Jacobians and a0 their drift with the Baumgarte terms
(:mod:`ddpkit.multibody.contacts`): ``pin.constraintDynamics`` (proximal settings of one
exact iteration, no damping: Crocoddyl's accelerations and forces to 1e-12). The
derivatives of a and f are ``pin.computeConstraintDynamicsDerivatives`` (Carpentier and
Mansard 2018, analytical derivatives of rigid body dynamics), chained with the actuation:
``Fx = da/dx + da/dtau dtau/dx``, ``Fu = da/dtau dtau/du``, and the same for f.

The node loop is FreeFwdDynamics' (:mod:`ddpkit.multibody.free_fwd`): one workspace
``pinocchio.Data`` per stack; node by node the Pinocchio calls, the contact forces into
``pin_data.contacts`` (a :class:`~ddpkit.multibody.contacts.ContactWorkspace`) and the
readers of the costs and of the constraints (a friction cone as a hard constraint reads
the forces there too); their batch phase after the loop. The workspace holds one node at a
time, so calc_diff solves node i's dynamics again before their derivatives.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_vector
from ddpkit._jit import njit
from ddpkit.multibody.actuation import ActuationModel
from ddpkit.multibody.contacts import ContactSet, ContactWorkspace
from ddpkit.multibody.free_fwd import (_NO_READERS, DifferentialActionModel, FreeFwdDynamics,
                                       _check_costs, check_actuation, node_loop, with_costs)
from ddpkit.multibody.kinematics import calc_calls, contact_calls, diff_calls
from ddpkit.stack import Stack
from ddpkit.state import StateMultibody

def proximal_settings(damping: float = 0.0) -> pin.ProximalSettings:
    """One proximal iteration from zero forces: the KKT solve with ``J M^-1 J^T`` damped
    by ``damping`` (Crocoddyl's JMinvJt_damping; 0 for its contact dynamics)."""
    return pin.ProximalSettings(1e-12, damping, 1)


def dynamics_model(pin_model: pin.Model, armature: np.ndarray) -> pin.Model:
    """The Pinocchio model whose algorithms include ``armature``: ``pin_model`` itself, or
    a copy whose ``armature`` is the model's plus ``armature`` (Pinocchio's CRBA, hence its
    constrained and impulse dynamics, add ``model.armature`` to M's diagonal; Crocoddyl
    adds its own armature on top of it)."""
    if not armature.any():
        return pin_model
    model = pin_model.copy()
    model.armature = pin_model.armature + armature
    return model


def check_armature(value, nv: int) -> np.ndarray:
    """``value`` (None: zeros) as nv non-negative rotor inertias, read-only."""
    arm = np.zeros(nv) if value is None else as_vector(value, nv, "armature")
    if (arm < 0).any():
        raise ValueError(f"armature: expected non-negative values, got {arm.tolist()}")
    arm.setflags(write=False)
    return arm


def check_contacts(contacts, state: StateMultibody) -> ContactSet:
    """``contacts`` if it is a ContactSet on ``state``'s model, else ValueError."""
    if not isinstance(contacts, ContactSet):
        raise ValueError(f"contacts: expected a ContactSet, got {type(contacts).__name__}")
    cstate = contacts.state
    if cstate is not state and (cstate.nx, cstate.ndx, cstate.pin_model.nframes) != (
            state.nx, state.ndx, state.pin_model.nframes):
        raise ValueError(f"contacts: built on a state with nx={cstate.nx}, ndx={cstate.ndx}, "
                         f"expected nx={state.nx}, ndx={state.ndx}")
    return contacts


class ConstrainedNode:
    """What the contact and impulse nodes share: the armature (held in the Pinocchio model
    their algorithms run on), the size of their stacked forces, and pickling without
    Pinocchio's proximal settings (made anew, with the class's KKT ``damping``)."""

    #: The damping of J M^-1 J^T in the KKT solve (Crocoddyl's JMinvJt_damping).
    damping = 0.0

    @property
    def armature(self) -> np.ndarray:
        """Rotor inertias (nv) added to the diagonal of the mass matrix."""
        return self._armature

    @armature.setter
    def armature(self, value) -> None:
        self._armature = check_armature(value, self.nv)
        self._dynamics_model = dynamics_model(self.pin_model, self._armature)

    @property
    def nc(self) -> int:
        """The size of the stacked contact forces (impulses at an impulse node)."""
        return self.contacts.nc

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["_prox"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._prox = proximal_settings(self.damping)


class ContactLayout:
    """A stack's Pinocchio constraints for the active contacts of a ContactSet at one
    version: ``models`` / ``datas`` (Pinocchio's vectors), and the 6D contacts whose wrench
    is rotated to world axes, as (frame id, slice)."""

    def __init__(self, contacts: ContactSet, impulse: bool) -> None:
        self.version = contacts.version
        self.models = pin.StdVec_RigidConstraintModel()
        self.datas = pin.StdVec_RigidConstraintData()
        slices, _ = contacts.layout()
        self.rotated = []
        for _, contact in contacts.active():
            cmodel = contact.constraint_model(impulse)
            self.models.append(cmodel)
            self.datas.append(cmodel.createData())
            if contact.rotated:
                self.rotated.append((contact.frame_id, slices[contact.frame_id]))

    def check(self, contacts: ContactSet) -> None:
        """ValueError if ``contacts`` changed since this layout was made."""
        if contacts.version != self.version:
            raise ValueError(
                f"contacts: the ContactSet changed (version {self.version} -> "
                f"{contacts.version}) after this stack was made; its force layout and the "
                "slices its costs resolved are stale: make a new stack (or problem)")


def rotate_wrenches(model: pin.Model, pdata: pin.Data, rotated: list, f: np.ndarray,
                    df_dx: np.ndarray | None, df_du: np.ndarray | None) -> None:
    """The 6D wrenches of ``rotated`` contacts, computed in their frame's axes, in world
    axes: ``f_w = diag(R, R) f``, ``df_w = diag(R, R) df - [[f_w_lin]x; [f_w_ang]x] Jw dq``
    with R = oRf and Jw the frame's world angular Jacobian (dR = [Jw dq]x R). Needs the
    node's oMi (and data.J for the derivatives)."""
    for fid, rows in rotated:
        R = pin.updateFramePlacement(model, pdata, fid).rotation
        if df_dx is None:
            _rotate_wrench(R, rows.start, f)
        else:
            Jw = pin.getFrameJacobian(model, pdata, fid, pin.LOCAL_WORLD_ALIGNED)[3:]
            _rotate_wrench_diff(R, Jw, rows.start, f, df_dx, df_du)


@njit(cache=True, error_model="numpy", nogil=True)
def _rotate_rows(R, a, start):
    """a[p] = R a[p] for the 3-row parts p = start..start+3 and start+3..start+6 of a
    (n, m): each column of each part rotated."""
    for p in (start, start + 3):
        for c in range(a.shape[1]):
            a0, a1, a2 = a[p, c], a[p + 1, c], a[p + 2, c]
            for r in range(3):
                a[p + r, c] = R[r, 0] * a0 + R[r, 1] * a1 + R[r, 2] * a2


@njit(cache=True, error_model="numpy", nogil=True)
def _rotate_wrench(R, start, f):
    """f_w = diag(R, R) f of the wrench f[start:start + 6]."""
    _rotate_rows(R, f.reshape(f.shape[0], 1), start)


@njit(cache=True, error_model="numpy", nogil=True)
def _rotate_wrench_diff(R, Jw, start, f, df_dx, df_du):
    """f_w = diag(R, R) f, df_w/dx = diag(R, R) df/dx - [[f_w_lin]x; [f_w_ang]x] [Jw, 0]
    and df_w/du = diag(R, R) df/du of the wrench rows start..start + 6."""
    _rotate_wrench(R, start, f)
    _rotate_rows(R, df_dx, start)
    _rotate_rows(R, df_du, start)
    for p in (start, start + 3):
        a0, a1, a2 = f[p], f[p + 1], f[p + 2]
        for c in range(Jw.shape[1]):  # [a]x Jw, column by column
            j0, j1, j2 = Jw[0, c], Jw[1, c], Jw[2, c]
            df_dx[p, c] -= a1 * j2 - a2 * j1
            df_dx[p + 1, c] -= a2 * j0 - a0 * j2
            df_dx[p + 2, c] -= a0 * j1 - a1 * j0


@njit(cache=True, error_model="numpy", nogil=True)
def _chain(i, da_dq, da_dv, da_dtau, dtau_du, dtau_dx, with_dtau_dx, Fx, Fu):
    """Node i's Fx[i] = [da_dq, da_dv] (+ da_dtau dtau_dx) and Fu[i] = da_dtau dtau_du."""
    nv, nu = da_dq.shape[1], dtau_du.shape[1]
    for r in range(da_dq.shape[0]):
        for c in range(nv):
            Fx[i, r, c] = da_dq[r, c]
            Fx[i, r, nv + c] = da_dv[r, c]
        for c in range(nu):
            s = 0.0
            for k in range(nv):
                s += da_dtau[r, k] * dtau_du[k, c]
            Fu[i, r, c] = s
        if with_dtau_dx:
            for c in range(2 * nv):
                s = 0.0
                for k in range(nv):
                    s += da_dtau[r, k] * dtau_dx[k, c]
                Fx[i, r, c] += s


@njit(cache=True, error_model="numpy", nogil=True)
def _store_derivatives(i, ddq_dq, ddq_dv, ddq_dtau, dl_dq, dl_dv, dl_dtau, dtau_du, dtau_dx,
                       with_dtau_dx, Fx, Fu, df_dx, df_du):
    """Node i's acceleration and force derivatives, chained with the actuation."""
    _chain(i, ddq_dq, ddq_dv, ddq_dtau, dtau_du, dtau_dx, with_dtau_dx, Fx, Fu)
    _chain(i, dl_dq, dl_dv, dl_dtau, dtau_du, dtau_dx, with_dtau_dx, df_dx, df_du)


class ContactPlan:
    """The forward pass's view of a stack's nodes (see ``_Euler.rollout``): the actuation
    is the constant ``tau = S u`` (the dynamics are affine in tau, solved by Pinocchio), so
    the integrator computes ``u`` and ``tau[i]`` compiled and calls :meth:`dynamics` for
    node i's acceleration, then the ``readers`` of the costs and the constraints;
    :meth:`finish` runs their batch phase. A stack keeps its plan while those readers stay
    the same."""

    def __init__(self, model: "ContactFwdDynamics", stack: Stack) -> None:
        self.model, self.stack = model, stack
        self.S = np.ascontiguousarray(model.actuation.constant_dtau_du)
        self.tau, self.acceleration = stack.actuation.tau, stack.xout
        self.pinocchio = stack.pinocchio
        self.calls, self.readers = model._loop(stack, "calc", running=True)
        self.layout = stack.contact_layout

    def dynamics(self, i: int, q: np.ndarray, v: np.ndarray) -> bool:
        """Node i's acceleration from tau[i] into ``acceleration[i]``, its forces into
        ``stack.f[i]`` (and the contacts workspace, with the kinematics, for the readers)."""
        model, pdata, layout = self.model, self.pinocchio, self.layout
        self.acceleration[i] = pin.constraintDynamics(
            model._dynamics_model, pdata, q, v, self.tau[i], layout.models, layout.datas,
            model._prox)
        forces = self.stack.f[i]
        forces[:] = pdata.lambda_c
        if layout.rotated:
            rotate_wrenches(model.pin_model, pdata, layout.rotated, forces, None, None)
        if self.readers:
            pdata.contacts.f[:] = forces
            self.calls(pdata, q, v)
        return True

    def finish(self, xs: np.ndarray, us: np.ndarray) -> None:
        """After the rollout through ``xs`` (n, nx) under ``us`` (n, nu): the costs and
        the constraints."""
        self.model._costs(self.stack, xs, us, "calc_batch")


class ContactFwdDynamics(ConstrainedNode, DifferentialActionModel):
    """Contact forward dynamics: the acceleration ``a`` and the contact forces ``f`` of
    the KKT system above, with cost ``l(x, u)``.

    Parameters
    ----------
    state: a :class:`~ddpkit.state.StateMultibody` (free-flyer or fixed base).
    actuation: an :class:`~ddpkit.multibody.actuation.ActuationModel` on the same model
        (sets nu).
    contacts: a :class:`~ddpkit.multibody.contacts.ContactSet` (its active contacts).
    costs: a ``ddpkit.costs.CostSum`` (None: zero cost); its residuals read the forces
        from ``pin_data.contacts``.
    armature: nv non-negative rotor inertias added to the diagonal of M (None: zero), on
        top of the Pinocchio model's own ``armature``, as Crocoddyl's ``armature``.
    u_lb, u_ub: optional control bounds (default unbounded).
    constraints: a :class:`~ddpkit.ConstraintSet` on the same state and nu (None: none),
        evaluated in the node loop with the costs; its residuals read the forces from
        ``pin_data.contacts`` too (a friction cone as a hard constraint).

    Besides the base fields, a stack has ``f`` (n, nc), ``df_dx`` (n, nc, ndx) and
    ``df_du`` (n, nc, nu). On a terminal node (u None) only the kinematics the costs and
    constraints need, the costs and the constraints are computed; the forces are zero
    there.
    """

    evaluates_constraints = True  # in the node loop, with the costs

    def __init__(self, state: StateMultibody, actuation: ActuationModel,
                 contacts: ContactSet, costs=None, armature=None, u_lb=None,
                 u_ub=None, constraints=None) -> None:
        check_actuation(state, actuation)
        super().__init__(state, actuation.nu, u_lb, u_ub, constraints)
        self.pin_model = state.pin_model
        self.actuation = actuation
        self.contacts = check_contacts(contacts, state)
        self.costs = _check_costs(costs, state, actuation.nu)
        self.armature = armature
        self._prox = proximal_settings(self.damping)

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        """The base fields (the cost derivatives those of the cost sum's stack ``costs``),
        ``f``, ``df_dx``, ``df_du``, the actuation's stack ``actuation``, and the
        workspace ``pinocchio`` with its ``contacts`` workspace (Pinocchio's contact
        constraints), and the constraint set's stack ``constraints`` (when there are
        constraints) reading it."""
        nc, ndx, nu = self.contacts.nc, self.state.ndx, self.nu
        pdata = self.pin_model.createData()
        layout = ContactLayout(self.contacts, impulse=False)
        pin.initConstraintDynamics(self._dynamics_model, pdata, layout.models, layout.datas)
        pdata.contacts = ContactWorkspace(self.contacts, nu)  # before the costs' stacks
        stack = with_costs(self.costs, n, pdata, views, super().create_stack, pin_data=pdata)
        stack.contact_layout = layout
        stack.add("f", (nc,))
        stack.add("df_dx", (nc, ndx))
        stack.add("df_du", (nc, nu))
        stack.add("actuation", self.actuation.create_stack(n))
        return stack

    def _loop(self, stack: Stack, phase: str, running: bool, with_cost: bool = True):
        """(calls, readers) of a pass: ``calls(data, q, v)`` node i's Pinocchio calls after
        its dynamics (on a terminal node all of them; see
        :mod:`ddpkit.multibody.kinematics`), then each reader ``fn(rows[i], i, xs, us,
        data)`` of the costs' and the constraints' ``readers``; (None, []) when there is
        neither."""
        parts = self._parts(stack, with_cost)
        if not parts:
            return None, _NO_READERS
        model, terminal = self.pin_model, calc_calls if phase == "calc" else diff_calls

        def make(needs: frozenset, frames: bool):
            if running:  # the kinematics the contact dynamics leave out
                return contact_calls(model, needs, frames, phase, impulse=False)
            return terminal(model, needs, frames, False)  # a terminal node: all of them
        return node_loop(stack, phase, parts, (phase, running), make)

    # What the node loop evaluates besides the dynamics, and its batch phase, as on a free
    # node: the costs and the constraints.
    _parts = FreeFwdDynamics._parts
    _costs = FreeFwdDynamics._costs

    def _terminal(self, stack: Stack, xs: np.ndarray, phase: str, with_cost: bool) -> None:
        """A terminal pass: no dynamics and no forces (zero), the kinematics the costs and
        constraints need node by node, then their batch phase."""
        pdata = stack.pinocchio
        workspace = pdata.contacts
        workspace.zero()
        stack.f[:] = 0.0
        if phase == "calc_diff":
            stack.df_dx[:], stack.df_du[:] = 0.0, 0.0
        FreeFwdDynamics._terminal(self, stack, xs, phase, with_cost)

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                   with_cost: bool = True) -> None:
        """Node by node: ``pin.constraintDynamics`` (a into ``xout``, f into ``f`` and the
        contacts workspace), the kinematics and readers of the costs and constraints;
        then their batch phase."""
        layout = stack.contact_layout
        layout.check(self.contacts)
        if us is None:
            return self._terminal(stack, xs, "calc", with_cost)
        nq, pdata = self.state.nq, stack.pinocchio
        calls, readers = self._loop(stack, "calc", True, with_cost)
        self.actuation.calc_batch(stack.actuation, xs, us)
        model, cmodels, cdatas, prox = (self._dynamics_model, layout.models, layout.datas,
                                        self._prox)
        dynamics, taus, accelerations, forces = (pin.constraintDynamics, stack.actuation.tau,
                                                 stack.xout, stack.f)
        workspace, rotated = pdata.contacts, layout.rotated
        wf = workspace.f
        for i, x in enumerate(xs):
            q, v = x[:nq], x[nq:]
            accelerations[i] = dynamics(model, pdata, q, v, taus[i], cmodels, cdatas, prox)
            forces[i] = pdata.lambda_c
            if rotated:
                rotate_wrenches(self.pin_model, pdata, rotated, forces[i], None, None)
            if readers:
                wf[:] = forces[i]
                calls(pdata, q, v)
                for fn, rows in readers:
                    fn(rows[i], i, xs, us, pdata)
        self._costs(stack, xs, us, "calc_batch", with_cost)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None,
                        with_cost: bool = True) -> None:
        """Node by node: ``pin.constraintDynamics`` again (the workspace holds one node),
        ``pin.computeConstraintDynamicsDerivatives`` chained with the actuation into
        ``Fx``, ``Fu``, ``df_dx``, ``df_du`` (and the contacts workspace), the kinematics
        and readers of the costs and constraints; then their batch phase."""
        layout = stack.contact_layout
        layout.check(self.contacts)
        if us is None:
            return self._terminal(stack, xs, "calc_diff", with_cost)
        nq, pdata = self.state.nq, stack.pinocchio
        calls, readers = self._loop(stack, "calc_diff", True, with_cost)
        actuation, astack = self.actuation, stack.actuation
        actuation.calc_diff_batch(astack, xs, us)
        model, cmodels, cdatas, prox = (self._dynamics_model, layout.models, layout.datas,
                                        self._prox)
        dynamics, derivatives = pin.constraintDynamics, pin.computeConstraintDynamicsDerivatives
        taus, dtau_du, dtau_dx, with_dtau_dx = (astack.tau, astack.dtau_du, astack.dtau_dx,
                                                actuation.depends_on_x)
        Fx, Fu, forces, df_dx, df_du = stack.Fx, stack.Fu, stack.f, stack.df_dx, stack.df_du
        workspace, rotated = pdata.contacts, layout.rotated
        for i, x in enumerate(xs):
            q, v = x[:nq], x[nq:]
            dynamics(model, pdata, q, v, taus[i], cmodels, cdatas, prox)
            derivatives(model, pdata, cmodels, cdatas, prox)
            _store_derivatives(i, pdata.ddq_dq, pdata.ddq_dv, pdata.ddq_dtau,
                               pdata.dlambda_dq, pdata.dlambda_dv, pdata.dlambda_dtau,
                               dtau_du[i], dtau_dx[i], with_dtau_dx, Fx, Fu, df_dx, df_du)
            forces[i] = pdata.lambda_c
            if rotated:
                rotate_wrenches(self.pin_model, pdata, rotated, forces[i], df_dx[i], df_du[i])
            if readers:
                workspace.f[:], workspace.df_dx[:], workspace.df_du[:] = (
                    forces[i], df_dx[i], df_du[i])
                calls(pdata, q, v)
                for fn, rows in readers:
                    fn(rows[i], i, xs, us, pdata)
        self._costs(stack, xs, us, "calc_diff_batch", with_cost)

    def quasi_static(self, x: np.ndarray) -> np.ndarray:
        """The controls that hold the robot still at x's configuration on its active
        contacts, as Crocoddyl's quasiStatic: u of the minimum-norm solution (u, f) of
        ``dtau_du u + J^T f = g(q) - tau(x, 0)`` at x = [q, 0] (gravity balanced by the
        actuation and the contact forces, J the contacts' Jacobians in their reference
        frames; Crocoddyl's pseudo-inverse, singular values below 1e-12 max(shape) s_max
        dropped)."""
        state = self.state
        q = state.check(x, "x")[:state.nq]
        model, nv, nu = self.pin_model, self.nv, self.nu
        data = model.createData()
        g = pin.computeGeneralizedGravity(model, data, q)
        x_still = np.concatenate([q, np.zeros(nv)])[None]
        astack, zero = self.actuation.create_stack(1), np.zeros((1, nu))
        self.actuation.calc_batch(astack, x_still, zero)
        self.actuation.calc_diff_batch(astack, x_still, zero)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        jacobians = [pin.getFrameJacobian(model, data, c.frame_id, c.reference_frame)[:c.nc]
                     for _, c in self.contacts.active()]
        A = np.hstack([astack.dtau_du[0]] + [J.T for J in jacobians])
        rcond = 1e-12 * max(A.shape)
        return (np.linalg.pinv(A, rcond=rcond) @ (g - astack.tau[0]))[:nu]

    def affine_plan(self, stack: Stack) -> ContactPlan | None:
        """The nodes' form for an integrator's forward pass (:class:`ContactPlan`: tau =
        S u, the acceleration solved node by node), or None when the actuation is not a
        constant ``tau = S u``."""
        stack.contact_layout.check(self.contacts)
        actuation = self.actuation
        if not actuation.computes_S_u or actuation.constant_dtau_du is None:
            return None
        plan = stack.__dict__.get("plan")  # a view of the stack has its own plan
        if plan is None or plan.stack is not stack or (
                plan.readers is not self._loop(stack, "calc", running=True)[1]):
            plan = stack.plan = ContactPlan(self, stack)
        return plan
