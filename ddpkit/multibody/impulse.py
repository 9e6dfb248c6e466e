"""Impulse dynamics: the velocity jump of a multibody system when contacts are made, a
discrete node with no control, evaluated on stacks of nodes.

At a touch-down the contacts' frames stop at once (Budhiraja et al. 2018, contact DDP
with impacts; Crocoddyl's ActionModelImpulseFwdDynamics)::

    [M + diag(armature)  J^T] [ v+]   [(M + diag(armature)) v]
    [J                   0  ] [-Λ ] = [-e J v                ]

with Λ the contact impulses and e the restitution coefficient: ``pin.impulseDynamics``
(one proximal iteration, J M^-1 J^T damped by 1e-12 as Crocoddyl's impulse model: its
velocities and impulses to 1e-14). The next state is ``x+ = [q, v+]``; its Jacobian
``Fx = [[I, 0], [dv+/dq, dv+/dv]]`` and the impulses' derivatives come from
``pin.computeImpulseDynamicsDerivatives`` (Carpentier and Mansard 2018). The cost is
l(x), not scaled by any time step.

The node loop is ContactFwdDynamics' (:mod:`ddpkit.multibody.contact_fwd`): one
workspace ``pinocchio.Data``, its ``contacts`` workspace holding node i's impulses
(``f``), their derivatives (``df_dx``), the velocity jump ``dv = v+ - v`` and
``ddv_dx``, and the readers of the costs and of the constraints right after node i's Pinocchio calls. The impulses
depend on x alone, so a node without control (u None) is evaluated the same way.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_number
from ddpkit._jit import njit
from ddpkit.action import ActionModel
from ddpkit.multibody.contact_fwd import (ConstrainedNode, ContactLayout, check_contacts,
                                          proximal_settings, rotate_wrenches)
from ddpkit.multibody.contacts import ContactSet, ContactWorkspace
from ddpkit.multibody.free_fwd import _NO_READERS, _check_costs, node_loop, with_costs
from ddpkit.multibody.kinematics import contact_calls
from ddpkit.stack import Stack
from ddpkit.state import StateMultibody

#: The damping of J M^-1 J^T, Crocoddyl's JMinvJt_damping for impulses.
JMINVJT_DAMPING = 1e-12


@njit(cache=True, error_model="numpy", nogil=True)
def _store_derivatives(i, ddv_dq, ddv_dv, dl_dq, dl_dv, Fx, df_dx, ddv_dx):
    """Node i's Fx[i] = [[I, 0], [ddv_dq, I + ddv_dv]], df_dx[i] = [dl_dq, dl_dv] and
    ddv_dx = [ddv_dq, ddv_dv] (dv = v+ - v)."""
    nv, nc = ddv_dq.shape[0], dl_dq.shape[0]
    for r in range(nv):
        for c in range(nv):
            Fx[i, r, c] = 1.0 if r == c else 0.0
            Fx[i, r, nv + c] = 0.0
            Fx[i, nv + r, c] = ddv_dq[r, c]
            Fx[i, nv + r, nv + c] = ddv_dv[r, c] + 1.0 if r == c else ddv_dv[r, c]
            ddv_dx[r, c] = ddv_dq[r, c]
            ddv_dx[r, nv + c] = ddv_dv[r, c]
    for r in range(nc):
        for c in range(nv):
            df_dx[i, r, c] = dl_dq[r, c]
            df_dx[i, r, nv + c] = dl_dv[r, c]


class ImpulseFwdDynamics(ConstrainedNode, ActionModel):
    """The impulse node ``x+ = [q, v+(q, v)]`` of the system above (nu = 0), with cost l(x).

    Parameters
    ----------
    state: a :class:`~ddpkit.state.StateMultibody`.
    contacts: a :class:`~ddpkit.multibody.contacts.ContactSet`; its active contacts are
        made at this node (their ``ref`` and ``gains`` do not apply to impulses).
    costs: a ``ddpkit.costs.CostSum`` with nu = 0 (None: zero cost); its residuals read
        the impulses from ``pin_data.contacts``.
    r_coeff: the restitution coefficient e >= 0 (0: the frames stop).
    armature: nv non-negative rotor inertias added to M's diagonal (None: zero), as
        Crocoddyl's ``armature``: a gait whose contact nodes have armature has it at its
        impulses too.
    constraints: a :class:`~ddpkit.ConstraintSet` on the same state with nu = 0 (None:
        none), evaluated in the node loop with the costs; its residuals read the impulses
        from ``pin_data.contacts``.

    A stack has the action fields (Fu, Lu, Lxu, Luu with nu = 0, the constraints' g, Gx,
    Gu), ``f`` (n, nc) the impulses and ``df_dx`` (n, nc, ndx).
    """

    damping = JMINVJT_DAMPING
    evaluates_constraints = True  # in the node loop, with the costs

    def __init__(self, state: StateMultibody, contacts: ContactSet, costs=None,
                 r_coeff: float = 0.0, armature=None, constraints=None) -> None:
        if not isinstance(state, StateMultibody):
            raise ValueError(f"state: expected a StateMultibody, got {type(state).__name__}")
        super().__init__(state, 0, constraints=constraints)
        self.nv = state.nv
        self.pin_model = state.pin_model
        self.contacts = check_contacts(contacts, state)
        self.costs = _check_costs(costs, state, 0)
        self.r_coeff = as_number(r_coeff, "r_coeff", strict=False)
        self.armature = armature
        self._prox = proximal_settings(self.damping)

    def quasi_static(self, x: np.ndarray) -> np.ndarray:
        """No controls (nu = 0): an empty vector (Crocoddyl's impulse quasiStatic does
        nothing)."""
        self.state.check(x, "x")
        return np.zeros(0)

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        """The action fields (the cost derivatives those of the cost sum's stack
        ``costs``), ``f`` and ``df_dx``, and the workspace ``pinocchio`` with its
        ``contacts`` workspace (impulse=True), and the constraints' stack ``constraints``
        (when there are constraints) reading it."""
        nc, ndx = self.contacts.nc, self.state.ndx
        pdata = self.pin_model.createData()
        layout = ContactLayout(self.contacts, impulse=True)
        pin.initConstraintDynamics(self._dynamics_model, pdata, layout.models, layout.datas)
        pdata.contacts = ContactWorkspace(self.contacts, 0, impulse=True)
        stack = with_costs(self.costs, n, pdata, views, super().create_stack, pin_data=pdata)
        stack.contact_layout = layout
        stack.add("f", (nc,))
        stack.add("df_dx", (nc, ndx))
        return stack

    def _parts(self, stack: Stack) -> list:
        """(model, its stack) of what the node loop evaluates besides the dynamics: the
        cost sum and the constraint set, those that exist."""
        parts = [] if self.costs is None else [(self.costs, stack.costs)]
        if "constraints" in stack.fields:
            parts.append((self.constraints, stack.constraints))
        return parts

    def _loop(self, stack: Stack, phase: str):
        """(calls, readers): node i's Pinocchio calls after its impulse dynamics (see
        :mod:`ddpkit.multibody.kinematics`), then the readers of the costs and the
        constraints; (None, []) when there is neither."""
        parts = self._parts(stack)
        if not parts:
            return None, _NO_READERS
        return node_loop(stack, phase, parts, (phase,), lambda needs, frames: contact_calls(
            self.pin_model, needs, frames, phase, impulse=True))

    def _costs(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
               method: str) -> None:
        """The batch phase of the costs, copied into the stack's own cost fields when a
        caller (the problem) gave them as views (this node is the action model itself, with
        no integrator in between to scale them), and of the constraints."""
        if "constraints" in stack.fields:
            getattr(self.constraints, method)(stack.constraints, xs, us, read=False)
        if self.costs is None:
            if method == "calc_batch":
                stack.cost[:] = 0.0
            return
        cstack = stack.costs
        getattr(self.costs, method)(cstack, xs, us, read=False)
        for name in (("cost",) if method == "calc_batch" else ("Lx", "Lxx")):
            ours = getattr(stack, name)
            if ours is not getattr(cstack, name):
                ours[:] = getattr(cstack, name)

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None = None) -> None:
        """Node by node: ``pin.impulseDynamics`` (x+ into ``xnext``, the impulses into
        ``f`` and the contacts workspace, with dv), the kinematics and readers of the
        costs and constraints; then their batch phase."""
        layout = stack.contact_layout
        layout.check(self.contacts)
        nq, pdata = self.state.nq, stack.pinocchio
        calls, readers = self._loop(stack, "calc")
        model, cmodels, cdatas, prox, e = (self._dynamics_model, layout.models,
                                           layout.datas, self._prox, self.r_coeff)
        dynamics, xnext, impulses = pin.impulseDynamics, stack.xnext, stack.f
        workspace, rotated = pdata.contacts, layout.rotated
        for i, x in enumerate(xs):
            q, v = x[:nq], x[nq:]
            xnext[i, :nq] = q
            xnext[i, nq:] = dynamics(model, pdata, q, v, cmodels, cdatas, e, prox)
            impulses[i] = pdata.impulse_c
            if rotated:
                rotate_wrenches(self.pin_model, pdata, rotated, impulses[i], None, None)
            if readers:
                workspace.f[:] = impulses[i]
                np.subtract(xnext[i, nq:], v, out=workspace.dv)
                calls(pdata, q, v)
                for fn, rows in readers:
                    fn(rows[i], i, xs, us, pdata)
        self._costs(stack, xs, us, "calc_batch")

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray,
                        us: np.ndarray | None = None) -> None:
        """Node by node: ``pin.impulseDynamics`` again and
        ``pin.computeImpulseDynamicsDerivatives`` into ``Fx`` and ``df_dx`` (and the
        contacts workspace), the kinematics and readers of the costs and constraints;
        then their batch phase."""
        layout = stack.contact_layout
        layout.check(self.contacts)
        nq, pdata = self.state.nq, stack.pinocchio
        calls, readers = self._loop(stack, "calc_diff")
        model, cmodels, cdatas, prox, e = (self._dynamics_model, layout.models,
                                           layout.datas, self._prox, self.r_coeff)
        dynamics, derivatives = pin.impulseDynamics, pin.computeImpulseDynamicsDerivatives
        Fx, impulses, df_dx = stack.Fx, stack.f, stack.df_dx
        workspace, rotated = pdata.contacts, layout.rotated
        no_du = np.zeros((self.contacts.nc, 0))
        for i, x in enumerate(xs):
            q, v = x[:nq], x[nq:]
            vnext = dynamics(model, pdata, q, v, cmodels, cdatas, e, prox)
            pdata.dvc_dq[:] = 0.0  # Pinocchio 4.0.0's derivatives add into it, uncleared
            derivatives(model, pdata, cmodels, cdatas, e, prox)
            _store_derivatives(i, pdata.ddq_dq, pdata.ddq_dv, pdata.dlambda_dq,
                               pdata.dlambda_dv, Fx, df_dx, workspace.ddv_dx)
            impulses[i] = pdata.impulse_c
            if rotated:
                rotate_wrenches(self.pin_model, pdata, rotated, impulses[i], df_dx[i], no_du)
            if readers:
                workspace.f[:], workspace.df_dx[:] = impulses[i], df_dx[i]
                np.subtract(vnext, v, out=workspace.dv)
                calls(pdata, q, v)
                for fn, rows in readers:
                    fn(rows[i], i, xs, us, pdata)
        self._costs(stack, xs, us, "calc_diff_batch")
