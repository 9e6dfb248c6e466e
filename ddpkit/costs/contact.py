"""Contact residuals: contact forces, their friction and wrench cones, the centre of
pressure, the CoM velocity and the CoM velocity jump of an impulse; and the polyhedral
descriptions (lb <= A w <= ub) of the cones.

A contact node (contact dynamics, Budhiraja et al. 2018, "Differential dynamic programming
for multi-phase rigid contact dynamics", Humanoids; or an impulse node) puts its contact
forces on its workspace ``pin.Data`` as ``pin_data.contacts``, a ContactWorkspace: ``f``
(nc) the stacked forces (3D: the linear force; 6D: [linear, angular]), ``df_dx`` (nc, ndx)
and ``df_du`` (nc, nu) their derivatives, ``slices`` {frame id: slice into f}, ``sizes``
{frame id: 3 or 6}, ``impulse`` and, on an impulse node, ``dv`` = vnext - v with its
derivative ``ddv_dx``. Node i's values are there when its readers run (see
:mod:`ddpkit.costs.residual`): the readers here copy the frame's rows into the residual's
stack (``force``, ``dforce_dx``, ``dforce_du``) and the batch forms apply the cone's
matrix to whole stacks. A residual finds its frame's rows once (when its stack is made on
a workspace that has ``contacts``, else at the first reading, again if the workspace's
``contacts`` is replaced); a frame that is not among its node's contacts, or a node
without ``contacts`` (free dynamics), is a ValueError.

On a terminal contact node (u None) a force residual is zero, with zero Jacobians
(Crocoddyl's ``calc(data, x)`` of its contact residuals: a terminal node computes no
forces). An impulse node computes its impulses from x alone, so its force residuals read
them with or without u (Crocoddyl's calc(data, x) of an impulse node would give zero).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import (as_count, as_frame, as_instance, as_number, as_rotation,
                            as_vector, checked_property)
from ddpkit.costs.frames import _MultibodyResidual
from ddpkit.costs.residual import done_by_readers
from ddpkit.stack import Row, Stack
from ddpkit.state import StateMultibody

# --- cones ----------------------------------------------------------------------------------


def _as_facets(nf) -> int:
    nf = as_count(nf, "nf", 2)
    if nf % 2:
        raise ValueError(f"nf: expected an even number of facets >= 2, got {nf}")
    return nf


def _as_flag(value, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def _as_normal_bounds(min_nforce, max_nforce) -> tuple[float, float]:
    low = as_number(min_nforce, "min_nforce", strict=False)
    ok = (isinstance(max_nforce, (int, float, np.integer, np.floating))
          and not isinstance(max_nforce, bool) and not np.isnan(max_nforce))
    if not (ok and max_nforce >= low):
        raise ValueError(f"max_nforce: expected a number >= min_nforce = {low} (inf: no "
                         f"bound), got {max_nforce!r}")
    return low, float(max_nforce)


def _as_box(box) -> np.ndarray:
    box = as_vector(box, 2, "box")
    if (box <= 0).any():
        raise ValueError(f"box: expected a positive (length, width), got {box.tolist()}")
    return box


class _Inequalities:
    """A polyhedron lb <= A w <= ub, immutable once built (A, lb, ub read-only arrays):
    a residual keeps the A it was given, so a new description is a new object."""

    _built = False

    def _build(self, A: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> None:
        for array in (A, lb, ub, self.R):
            array.setflags(write=False)
        self.A, self.lb, self.ub = A, lb, ub
        self._built = True

    def __setattr__(self, name: str, value) -> None:
        if self._built:
            raise AttributeError(f"{type(self).__name__} is immutable: build a new one")
        super().__setattr__(name, value)

    @property
    def nsurf(self) -> np.ndarray:
        """The surface normal in the world, R's third column."""
        return self.R[:, 2].copy()


def _friction_rows(R: np.ndarray, mu: float, nf: int) -> np.ndarray:
    """The nf facets (nf, 3) of the linearised cone ‖f_t‖ <= mu f_n in the surface frame R:
    rows (R (±t_i - mu e_z))ᵀ with t_i = (cos θ_i, sin θ_i, 0), θ_i = 2π i / nf, in
    Crocoddyl's order (+t_0, -t_0, +t_1, ...)."""
    theta = 2.0 * np.pi / nf * np.arange(nf // 2)
    t = np.stack([np.cos(theta), np.sin(theta), np.zeros(nf // 2)], axis=1)
    v = np.empty((nf, 3))
    v[0::2], v[1::2] = t, -t
    v[:, 2] = -mu
    return v @ R.T


class FrictionCone(_Inequalities):
    """The Coulomb friction cone ‖f_t‖ <= mu f_n of a surface, linearised to ``nf`` facets,
    with min_nforce <= f_n <= max_nforce: lb <= A f <= ub, A (nf + 1, 3) (Crocoddyl's
    FrictionCone).

    ``R`` is the surface's orientation in the world (its third column the normal n);
    facet rows are (R (±t_i - mu' e_z))ᵀ (bounds -inf, 0) with mu' = mu cos(π/nf) for the
    inner approximation (the polygon inscribed in the cone), mu for the outer one; the last
    row nᵀ bounds the normal force. ``nf`` is even (Crocoddyl replaces an odd nf by 4), mu
    positive, 0 <= min_nforce <= max_nforce (max_nforce may be inf).
    """

    def __init__(self, R, mu: float, nf: int = 4, inner_appr: bool = True,
                 min_nforce: float = 0.0, max_nforce: float = np.inf) -> None:
        self.R = as_rotation(R, "R")
        self.mu = as_number(mu, "mu")
        self.nf = _as_facets(nf)
        self.inner_appr = _as_flag(inner_appr, "inner_appr")
        self.min_nforce, self.max_nforce = _as_normal_bounds(min_nforce, max_nforce)
        mu_facets = self.mu * np.cos(np.pi / self.nf) if self.inner_appr else self.mu
        A = np.vstack([_friction_rows(self.R, mu_facets, self.nf), self.R[:, 2]])
        lb = np.r_[np.full(self.nf, -np.inf), self.min_nforce]
        ub = np.r_[np.zeros(self.nf), self.max_nforce]
        self._build(A, lb, ub)

    def __repr__(self) -> str:
        return (f"FrictionCone(mu={self.mu}, nf={self.nf}, inner_appr={self.inner_appr}, "
                f"min_nforce={self.min_nforce}, max_nforce={self.max_nforce})")


def _cop_rows(R: np.ndarray, box: np.ndarray) -> np.ndarray:
    """The centre-of-pressure rows (4, 6) of a wrench w = [f, τ] on a rectangle of sides
    box = (L, W) in the surface frame R: |τ_x| <= (W/2) f_n and |τ_y| <= (L/2) f_n as
    [-(W/2) n, ±x], [-(L/2) n, ±y] with (x, y, n) R's columns."""
    half_length, half_width = 0.5 * box
    x, y, n = R.T
    return np.array([np.r_[-half_width * n, x], np.r_[-half_width * n, -x],
                     np.r_[-half_length * n, y], np.r_[-half_length * n, -y]])


class WrenchCone(_Inequalities):
    """The contact wrench cone of a rectangular support (Caron, Pham and Nakamura 2015,
    "Stability of surface contacts for humanoid robots: closed-form formulae of the contact
    wrench cone for rectangular support areas", ICRA), linearised: lb <= A w <= ub for the
    wrench w = [f, τ] in the contact frame, A (nf + 13, 6) (Crocoddyl's WrenchCone).

    Rows: the nf friction facets and the normal-force row of :class:`FrictionCone` (on f);
    the four centre-of-pressure rows of :class:`CoPSupport`; eight rows bounding the yaw
    torque, [(±W/2, ±L/2, -mu'(L + W)/2) Rᵀ, ±(∓mu', ∓mu', -1) Rᵀ]. ``box`` = (length,
    width) of the foot, positive; the other arguments as FrictionCone's.
    """

    def __init__(self, R, mu: float, box, nf: int = 4, inner_appr: bool = True,
                 min_nforce: float = 0.0, max_nforce: float = np.inf) -> None:
        self.R = as_rotation(R, "R")
        self.mu = as_number(mu, "mu")
        self.box = _as_box(box)
        self.nf = _as_facets(nf)
        self.inner_appr = _as_flag(inner_appr, "inner_appr")
        self.min_nforce, self.max_nforce = _as_normal_bounds(min_nforce, max_nforce)
        self.box.setflags(write=False)
        nf, R = self.nf, self.R
        mu = self.mu * np.cos(np.pi / nf) if self.inner_appr else self.mu
        A = np.zeros((nf + 13, 6))
        A[:nf, :3] = _friction_rows(R, mu, nf)
        A[nf, :3] = R[:, 2]
        A[nf + 1:nf + 5] = _cop_rows(R, self.box)
        half_length, half_width = 0.5 * self.box
        corners = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
        force = np.column_stack([half_width * corners[:, 0], half_length * corners[:, 1],
                                 np.full(4, -mu * (half_length + half_width))])
        torque = np.column_stack([-mu * corners[:, 0], -mu * corners[:, 1], -np.ones(4)])
        A[nf + 5:nf + 9] = np.hstack([force @ R.T, torque @ R.T])
        A[nf + 9:] = np.hstack([force @ R.T, -torque @ R.T])
        lb = np.full(nf + 13, -np.inf)
        ub = np.zeros(nf + 13)
        lb[nf], ub[nf] = self.min_nforce, self.max_nforce
        self._build(A, lb, ub)

    def __repr__(self) -> str:
        return (f"WrenchCone(mu={self.mu}, box={self.box.tolist()}, nf={self.nf}, "
                f"inner_appr={self.inner_appr}, min_nforce={self.min_nforce}, "
                f"max_nforce={self.max_nforce})")


class CoPSupport(_Inequalities):
    """The centre of pressure of a wrench w = [f, τ] inside a rectangular support of sides
    ``box`` = (length, width) in the surface frame ``R``: A w <= 0, A (4, 6) (Crocoddyl's
    CoPSupport; the CoP rows of :class:`WrenchCone`)."""

    def __init__(self, R, box) -> None:
        self.R = as_rotation(R, "R")
        self.box = _as_box(box)
        self.box.setflags(write=False)
        self._build(_cop_rows(self.R, self.box), np.full(4, -np.inf), np.zeros(4))

    def __repr__(self) -> str:
        return f"CoPSupport(box={self.box.tolist()})"


# --- contact force residuals ----------------------------------------------------------------


class _Binding:
    """Where a residual's contact sits in its node's ContactWorkspace (found once)."""

    __slots__ = ("workspace", "rows", "impulse")

    def __init__(self) -> None:
        self.workspace, self.rows, self.impulse = None, None, False


class _ContactResidual(_MultibodyResidual):
    """A residual of the force (wrench) of the contact on ``frame`` (a name or id): its
    readers copy the contact's first ``nread`` force components and their derivative rows
    into ``force`` (n, nread), ``dforce_dx`` (n, nread, ndx), ``dforce_du`` (n, nread, nu);
    ``SIZES`` are the contact sizes it accepts."""

    SIZES: tuple = (3, 6)

    def __init__(self, state: StateMultibody, frame, nr: int, nread: int, nu: int) -> None:
        as_instance(state, StateMultibody, "state", "a ddpkit StateMultibody")
        super().__init__(state, nr, as_count(nu, "nu", 0))
        self.frame_id = as_frame(self.pin_model, frame)
        self.frame_name = self.pin_model.frames[self.frame_id].name
        self._nread = nread

    def __repr__(self) -> str:
        return f"{type(self).__name__}(frame={self.frame_name!r}, nu={self.nu})"

    def _views(self, stack: Stack) -> dict:
        """The arrays the readers fill, as fields of the stack (shapes or views)."""
        k = self._nread
        return dict(force=(k,), dforce_dx=(k, self.state.ndx), dforce_du=(k, self.nu))

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        stack = super().create_stack(n, pin_data, **views)
        for name, value in self._views(stack).items():
            stack.add(name, value)
        stack.contact = _Binding()
        if getattr(pin_data, "contacts", None) is not None:
            self._bind(stack.contact, pin_data)
        return stack

    def _bind(self, binding: _Binding, pin_data) -> None:
        """Find the frame's rows in ``pin_data.contacts``, or raise ValueError."""
        workspace, name = getattr(pin_data, "contacts", None), type(self).__name__
        if workspace is None:
            raise ValueError(f"pin_data: {name} reads its node's contact forces "
                             "(pin_data.contacts, set by a contact or impulse dynamics "
                             "node); this node has none (free dynamics?)")
        if self.frame_id not in workspace.slices:
            frames = [self.pin_model.frames[fid].name for fid in workspace.slices]
            raise ValueError(f"frame: {self.frame_name!r} is not among this node's "
                             f"contacts {frames}")
        self._check_size(workspace.sizes[self.frame_id])
        start = workspace.slices[self.frame_id].start
        binding.rows = slice(start, start + self._nread)
        binding.workspace, binding.impulse = workspace, bool(workspace.impulse)

    def _check_size(self, size: int) -> None:
        if size not in self.SIZES:
            expected = " or ".join(f"{s}D" for s in self.SIZES)
            raise ValueError(f"frame: {self.frame_name!r} is a {size}D contact, "
                             f"{type(self).__name__} expects a {expected} contact")

    def _contact(self, rdata: Row, pin_data) -> tuple:
        """(workspace, rows) of the node's contact on the frame."""
        binding, workspace = rdata.contact, getattr(pin_data, "contacts", None)
        if workspace is None or workspace is not binding.workspace:
            self._bind(binding, pin_data)
        return binding.workspace, binding.rows

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.force, the contact's force (its first nread components)."""
        workspace, rows = self._contact(rdata, pin_data)
        rdata.force[:] = workspace.f[rows]

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.dforce_dx and rdata.dforce_du, the force's derivative rows."""
        workspace, rows = self._contact(rdata, pin_data)
        rdata.dforce_dx[:] = workspace.df_dx[rows]
        rdata.dforce_du[:] = workspace.df_du[rows]

    @staticmethod
    def _terminal(stack: Stack, us, *fields: str) -> bool:
        """On a terminal contact node (us None, no impulses) zero ``fields``; return True
        there."""
        if us is not None or stack.contact.impulse:
            return False
        for name in fields:
            getattr(stack, name)[:] = 0.0
        return True


class ResidualContactForce(_ContactResidual):
    """r = f - f_ref, the force of the contact on ``frame`` (3: linear, of a 3D contact) or
    its wrench (6: [linear, angular], of a 6D contact) in the contact's reference frame;
    Rx = ∂f/∂x, Ru = ∂f/∂u (Crocoddyl's ResidualModelContactForce).

    ``f_ref`` sets the size: 3 values, or 6 (a 6-vector or a pin.Force).
    """

    def __init__(self, state: StateMultibody, frame, f_ref, nu: int) -> None:
        if isinstance(f_ref, pin.Force):
            f_ref = f_ref.vector
        size = np.size(f_ref)
        if size not in (3, 6):
            raise ValueError(f"f_ref: expected 3 values (a 3D contact's force) or 6 (a 6D "
                             f"contact's wrench, or a pin.Force), got shape "
                             f"{np.shape(f_ref)}")
        super().__init__(state, frame, size, size, nu)
        self.f_ref = f_ref

    f_ref = checked_property("f_ref", lambda self, value: as_vector(
        value.vector if isinstance(value, pin.Force) else value, self.nr, "f_ref"),
        "The reference force (3) or wrench (6), in the contact's reference frame.")

    def _views(self, stack: Stack) -> dict:
        # Rx, Ru are the force's derivative rows themselves: the readers write them.
        return dict(force=(self.nr,), dforce_dx=stack.Rx, dforce_du=stack.Ru)

    def _check_size(self, size: int) -> None:
        if size != self.nr:
            raise ValueError(f"f_ref: has {self.nr} values, but frame {self.frame_name!r} "
                             f"is a {size}D contact")

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        if not self._terminal(stack, us, "r"):
            np.subtract(stack.force, self._f_ref, out=stack.r)

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        self._terminal(stack, us, "Rx", "Ru")  # else the readers wrote them


class _ConeResidual(_ContactResidual):
    """r = A w of a polyhedral description (``cone``) of the contact's force or wrench w;
    Rx = A ∂w/∂x, Ru = A ∂w/∂u."""

    CONE: type = _Inequalities

    def __init__(self, state: StateMultibody, frame, cone, nu: int) -> None:
        as_instance(cone, self.CONE, "cone", f"a ddpkit {self.CONE.__name__}")
        super().__init__(state, frame, cone.A.shape[0], cone.A.shape[1], nu)
        self._cone = cone

    @property
    def cone(self):
        """The description lb <= A w <= ub (immutable: a new one needs a new residual)."""
        return self._cone

    def calc_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        if not self._terminal(stack, us, "r"):
            # Node by node (a 1-row product each): the same rounding at any stack size.
            np.matmul(stack.force[:, None], self._cone.A.T, out=stack.r[:, None])

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        if not self._terminal(stack, us, "Rx", "Ru"):
            A = self._cone.A
            np.matmul(A, stack.dforce_dx, out=stack.Rx)
            np.matmul(A, stack.dforce_du, out=stack.Ru)


class ResidualContactFrictionCone(_ConeResidual):
    """r = A f (nf + 1) of a :class:`FrictionCone` on the linear force f of the contact on
    ``frame`` (a 3D contact, or a 6D one's linear part, as Crocoddyl's
    ResidualModelContactFrictionCone); bound it with ``ActivationQuadBarrier(cone.lb,
    cone.ub)``."""

    CONE = FrictionCone


class ResidualContactWrenchCone(_ConeResidual):
    """r = A w (nf + 13) of a :class:`WrenchCone` on the wrench w = [f, τ] of the 6D contact
    on ``frame`` (Crocoddyl's ResidualModelContactWrenchCone)."""

    CONE = WrenchCone
    SIZES = (6,)


class ResidualContactCoPPosition(_ConeResidual):
    """r = A w (4) of a :class:`CoPSupport` on the wrench w of the 6D contact on ``frame``:
    r <= 0 keeps its centre of pressure in the support (Crocoddyl's
    ResidualModelContactCoPPosition)."""

    CONE = CoPSupport
    SIZES = (6,)

    def __init__(self, state: StateMultibody, frame, cop_support: CoPSupport,
                 nu: int) -> None:
        as_instance(cop_support, CoPSupport, "cop_support", "a ddpkit CoPSupport")
        super().__init__(state, frame, cop_support, nu)

    @property
    def cop_support(self) -> CoPSupport:
        """The support (same as ``cone``)."""
        return self._cone


# --- centre of mass -------------------------------------------------------------------------


class ResidualCoMVelocity(_MultibodyResidual):
    """r = ċ(q, v) - v_ref (3, world frame), ċ = Jcom(q) v; Rx = [∂ċ/∂q, Jcom].

    ċ and Jcom are the node's (need "com"). ∂ċ/∂q is Pinocchio's
    getCenterOfMassVelocityDerivatives, which reads the subtree centres of mass of
    ``centerOfMass(q, v)``; the node's ``jacobianCenterOfMass`` has replaced them when the
    calc_diff readers run, so the reader recomputes them in a Data of its own (one per
    stack). Crocoddyl has no such residual.
    """

    needs = frozenset({"com"})

    def __init__(self, state: StateMultibody, v_ref, nu: int | None = None) -> None:
        super().__init__(state, 3, nu)
        self.v_ref = v_ref

    v_ref = checked_property("v_ref", lambda self, value: as_vector(value, 3, "v_ref"),
                             "The reference velocity of the centre of mass in the world.")

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        stack = super().create_stack(n, pin_data, **views)
        stack.com_data = self.pin_model.createData()
        return stack

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """r = ċ - v_ref itself (a view of the stack's row)."""
        np.subtract(pin_data.vcom[0], self._v_ref, out=rdata.r)

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """Rx = [∂ċ/∂q, Jcom] itself."""
        model, own, nq, nv = self.pin_model, rdata.com_data, self.state.nq, self.state.nv
        pin.centerOfMass(model, own, xs[i, :nq], xs[i, nq:])
        rdata.Rx[:, :nv] = pin.getCenterOfMassVelocityDerivatives(model, own)
        rdata.Rx[:, nv:] = pin_data.Jcom

    calc_batch = calc_diff_batch = done_by_readers


class ResidualImpulseCoM(_MultibodyResidual):
    """r = Jcom(q) (vnext - v) (3), the jump of the CoM velocity at an impulse node;
    Rx = [∂(Jcom Δv)/∂q|Δv + Jcom ∂Δv/∂q, Jcom ∂Δv/∂v] with Δv = vnext - v and its
    derivative from the node's ``pin_data.contacts`` (``dv``, ``ddv_dx``); nu = 0
    (Crocoddyl's ResidualModelImpulseCoM).

    The node's kinematics are at v, not Δv, so the CoM terms are computed in a Data of
    the residual's own (``centerOfMass(q, Δv)``, as Crocoddyl does in its own Data): it
    needs nothing of the node's kinematics.
    """

    def __init__(self, state: StateMultibody) -> None:
        super().__init__(state, 3, 0)

    def create_stack(self, n: int, pin_data: pin.Data | None = None, **views) -> Stack:
        stack = super().create_stack(n, pin_data, **views)
        nv = self.state.nv
        stack.add("Jcom", (3, nv))
        stack.add("dvcom_dq", (3, nv))
        stack.add("ddv_dx", (nv, self.state.ndx))
        stack.com_data = self.pin_model.createData()
        return stack

    def _jump(self, rdata: Row, q: np.ndarray, pin_data):
        """The node's workspace after ``centerOfMass(q, Δv)`` in the residual's Data."""
        workspace = getattr(pin_data, "contacts", None)
        if workspace is None or getattr(workspace, "dv", None) is None:
            raise ValueError("pin_data: ResidualImpulseCoM reads the velocity jump of an "
                             "impulse node (pin_data.contacts.dv); this node is not one")
        pin.centerOfMass(self.pin_model, rdata.com_data, q, workspace.dv)
        return workspace

    def read_calc(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """r = Jcom Δv itself (the CoM velocity of Δv)."""
        self._jump(rdata, xs[i, :self.state.nq], pin_data)
        rdata.r[:] = rdata.com_data.vcom[0]

    def read_calc_diff(self, rdata: Row, i, xs, us, pin_data: pin.Data) -> None:
        """rdata.dvcom_dq = ∂(Jcom Δv)/∂q at fixed Δv, rdata.Jcom, rdata.ddv_dx."""
        workspace = self._jump(rdata, xs[i, :self.state.nq], pin_data)
        model, own = self.pin_model, rdata.com_data
        rdata.dvcom_dq[:] = pin.getCenterOfMassVelocityDerivatives(model, own)
        rdata.Jcom[:] = pin.jacobianCenterOfMass(model, own, False)
        rdata.ddv_dx[:] = workspace.ddv_dx

    calc_batch = done_by_readers

    def calc_diff_batch(self, stack: Stack, xs: np.ndarray, us: np.ndarray | None) -> None:
        np.matmul(stack.Jcom, stack.ddv_dx, out=stack.Rx)
        stack.Rx[:, :, :self.state.nv] += stack.dvcom_dq
