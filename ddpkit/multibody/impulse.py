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
``ddv_dx``, and the costs' readers right after node i's Pinocchio calls. The impulses
depend on x alone, so a node without control (u None) is evaluated the same way.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from ddpkit._checks import as_number
from ddpkit.action import ActionModel
from ddpkit.multibody.contact_fwd import (ContactLayout, check_armature, check_contacts,
                                          dynamics_model, proximal_settings, rotate_wrenches)
from ddpkit.multibody.contacts import ContactSet, ContactWorkspace
from ddpkit.multibody.free_fwd import _check_costs
from ddpkit.multibody.kinematics import contact_calls
from ddpkit.stack import Stack
from ddpkit.state import StateMultibody

_NO_READERS: list = []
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


class ImpulseFwdDynamics(ActionModel):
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
        Crocoddyl's ``armature`` (an addition to the spec's signature, for a gait whose
        contact nodes have armature).

    A stack has the action fields (Fu, Lu, Lxu, Luu with nu = 0), ``f`` (n, nc) the
    impulses and ``df_dx`` (n, nc, ndx).
    """

    def __init__(self, state: StateMultibody, contacts: ContactSet, costs=None,
                 r_coeff: float = 0.0, armature=None) -> None:
        if not isinstance(state, StateMultibody):
            raise ValueError(f"state: expected a StateMultibody, got {type(state).__name__}")
        super().__init__(state, 0)
        self.nv = state.nv
        self.pin_model = state.pin_model
        self.contacts = check_contacts(contacts, state)
        self.costs = _check_costs(costs, state, 0)
        self.r_coeff = as_number(r_coeff, "r_coeff", strict=False)
        self.armature = armature
        self._prox = proximal_settings(JMINVJT_DAMPING)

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
        """The size of the stacked impulses."""
        return self.contacts.nc

    def __getstate__(self) -> dict:
        """Pickled without Pinocchio's proximal settings (not picklable), made anew."""
        state = self.__dict__.copy()
        del state["_prox"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._prox = proximal_settings(JMINVJT_DAMPING)

    def quasi_static(self, x: np.ndarray) -> np.ndarray:
        """No controls (nu = 0): an empty vector (Crocoddyl's impulse quasiStatic does
        nothing)."""
        self.state.check(x, "x")
        return np.zeros(0)

    def create_stack(self, n: int, **views: np.ndarray) -> Stack:
        """The action fields (the cost derivatives those of the cost sum's stack
        ``costs``), ``f`` and ``df_dx``, and the workspace ``pinocchio`` with its
        ``contacts`` workspace (impulse=True) and the constraints."""
        nc, ndx = self.contacts.nc, self.state.ndx
        pdata = self.pin_model.createData()
        layout = ContactLayout(self.contacts, impulse=True)
        pin.initConstraintDynamics(self._dynamics_model, pdata, layout.models, layout.datas)
        pdata.contacts = ContactWorkspace(self.contacts, 0, impulse=True)
        if self.costs is not None:
            cstack = self.costs.create_stack(n, pdata)
            views = dict(dict(cost=cstack.cost, Lx=cstack.Lx, Lu=cstack.Lu, Lxx=cstack.Lxx,
                              Lxu=cstack.Lxu, Luu=cstack.Luu), **views)
        stack = super().create_stack(n, **views)
        if self.costs is not None:
            stack.add("costs", cstack)
        stack.pinocchio, stack.contact_layout = pdata, layout
        stack.add("f", (nc,))
        stack.add("df_dx", (nc, ndx))
        return stack

    def _loop(self, stack: Stack, phase: str):
        """(calls, readers): node i's Pinocchio calls after its impulse dynamics (see
        :mod:`ddpkit.multibody.kinematics`), then the costs' readers."""
        if self.costs is None:
            return None, _NO_READERS
        costs = self.costs
        needs, frames = costs.needs, costs.frames_in_loop
        readers = costs.readers(stack.costs, phase)
        loops = stack.__dict__.setdefault("loops", {})
        key = (phase, needs, frames)
        calls = loops.get(key)
        if calls is None:
            calls = loops[key] = contact_calls(self.pin_model, needs, frames, phase,
                                               impulse=True)
        return calls, readers

    def _costs(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None,
               method: str) -> None:
        """The costs' batch phase, copied into the stack's own cost fields when a caller
        (the problem) gave them as views: this node is the action model itself, with no
        integrator in between to scale them."""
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
        ``f`` and the contacts workspace, with dv), the costs' kinematics and readers;
        then the costs' batch phase."""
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
        contacts workspace), the costs' kinematics and readers; then the costs' batch
        phase."""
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
