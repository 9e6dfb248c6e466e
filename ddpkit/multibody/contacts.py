"""Rigid contacts of a multibody node, the set of them a node enforces, and what its costs
read of their forces.

A contact holds a frame of the robot still: a point contact (:class:`Contact3D`, nc = 3)
its origin, a placement contact (:class:`Contact6D`, nc = 6) its whole placement. The
contact dynamics (:mod:`ddpkit.multibody.contact_fwd`) enforce each one at the
acceleration level, ``J a + a0 = 0``, with the Baumgarte terms of Crocoddyl's
ContactModel3D / ContactModel6D in ``a0`` (Baumgarte 1972; Budhiraja et al. 2018, contact
DDP):

- 3D: ``a0 = a_classical + Kp R^T (p - ref) + Kd v_linear`` in the frame's own axes
  (R = oRf, p the frame's position; the rows rotated by R for ``pin.LOCAL_WORLD_ALIGNED``);
- 6D: ``a0 = spatial acceleration + Kp log6(ref^-1 oMf) + Kd v`` in the frame's axes.

``gains = (Kp, Kd)``; Crocoddyl's gaits use (0, 50). The impulse model
(:mod:`ddpkit.multibody.impulse`) enforces the same contacts at the velocity level and
ignores ``ref`` and ``gains``.

A :class:`ContactSet` stacks the forces of its active contacts in the order they were
added; :class:`ContactWorkspace` is what a node's costs read of them (the contract of
``pin_data.contacts``, see the class).
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_count, as_frame, as_instance, as_vector
from ddpkit.state import StateMultibody

#: The reference frames a contact's force (and constraint) may be expressed in.
REFERENCE_FRAMES = (pin.LOCAL, pin.LOCAL_WORLD_ALIGNED)


def _as_gains(gains) -> tuple[float, float]:
    """``gains`` as (Kp, Kd), two finite floats, or ValueError naming ``gains``."""
    try:
        values = as_vector(gains, 2, "gains")
    except ValueError as exc:
        raise ValueError(f"{exc} (expected (Kp, Kd), two finite numbers)") from None
    return float(values[0]), float(values[1])


class Contact:
    """Base of the rigid contacts: one frame of a :class:`~ddpkit.StateMultibody`'s model
    (``frame``: a name or an id), ``nc`` constraint rows, its force expressed in
    ``reference_frame`` (``pin.LOCAL`` or ``pin.LOCAL_WORLD_ALIGNED``), Baumgarte
    ``gains = (Kp, Kd)``. A contact is immutable: build a new one to change it."""

    nc: int = 0
    _TYPE: pin.ContactType

    def __init__(self, state: StateMultibody, frame, reference_frame, gains) -> None:
        self.state = as_instance(state, StateMultibody, "state", "a ddpkit StateMultibody")
        model = state.pin_model
        self._frame_id = as_frame(model, frame)
        if reference_frame not in REFERENCE_FRAMES:
            raise ValueError("reference_frame: expected pin.LOCAL or pin.LOCAL_WORLD_ALIGNED, "
                             f"got {reference_frame!r}")
        self._reference_frame = reference_frame
        self._gains = _as_gains(gains)

    frame_id = property(lambda self: self._frame_id, doc="The contact frame's id.")
    reference_frame = property(lambda self: self._reference_frame,
                               doc="The frame the force is expressed in.")
    gains = property(lambda self: self._gains, doc="The Baumgarte gains (Kp, Kd).")

    @property
    def frame_name(self) -> str:
        """The contact frame's name."""
        return self.state.pin_model.frames[self._frame_id].name

    @property
    def rotated(self) -> bool:
        """True when the force is given in world axes but the constraint is built in the
        frame's own axes (see :meth:`constraint_model`)."""
        return False

    def _placement(self) -> pin.SE3:
        """The placement the Baumgarte Kp term pulls the frame to (pin's joint2 placement)."""
        raise NotImplementedError

    def constraint_model(self, impulse: bool = False) -> pin.RigidConstraintModel:
        """This contact as a Pinocchio constraint between the frame and the world: on its
        parent joint at the frame's placement, against ``ref`` on the universe, with the
        Baumgarte gains (none for an ``impulse``)."""
        model = self.state.pin_model
        frame = model.frames[self._frame_id]
        local = pin.LOCAL if self.rotated else self._reference_frame
        cmodel = pin.RigidConstraintModel(self._TYPE, model, frame.parentJoint,
                                          frame.placement, 0, self._placement(), local)
        if not impulse:
            params = cmodel.m_baumgarte_parameters
            params.Kp, params.Kd = self._gains
            cmodel.setBaumgarteCorrectorParameters(params)
        return cmodel

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(frame={self.frame_name!r}, "
                f"reference_frame={self._reference_frame}, gains={self._gains})")


class Contact3D(Contact):
    """A point contact on ``frame``: its origin held still (nc = 3). ``ref`` (3, world) is
    the position the Baumgarte Kp term pulls it to (default zeros); the force is the
    linear force at the frame's origin in ``reference_frame`` (world axes by default).

    Crocoddyl's ``ContactModel3D(state, id, ref, reference_frame, nu, gains)``."""

    nc = 3
    _TYPE = pin.ContactType.CONTACT_3D

    def __init__(self, state: StateMultibody, frame, ref=None,
                 reference_frame: pin.ReferenceFrame = pin.LOCAL_WORLD_ALIGNED,
                 gains=(0.0, 0.0)) -> None:
        super().__init__(state, frame, reference_frame, gains)
        self._ref = np.zeros(3) if ref is None else as_vector(ref, 3, "ref")
        self._ref.setflags(write=False)

    ref = property(lambda self: self._ref, doc="The reference position (3, world).")

    def _placement(self) -> pin.SE3:
        return pin.SE3(np.eye(3), self._ref)


class Contact6D(Contact):
    """A placement contact on ``frame``: the frame held still (nc = 6). ``ref`` (a
    pin.SE3, default identity) is the placement the Baumgarte Kp term pulls it to; the
    force is the wrench [linear; angular] at the frame's origin in ``reference_frame``
    (the frame's own axes by default).

    Crocoddyl's ``ContactModel6D(state, id, ref, reference_frame, nu, gains)``. With
    ``pin.LOCAL_WORLD_ALIGNED`` the constraint is the same (its rows are rotated by
    diag(R, R)); it is built in the frame's axes and the wrench rotated to world axes,
    because Pinocchio 4.0.0's derivatives of a LOCAL_WORLD_ALIGNED 6D constraint are wrong
    for Kp != 0 (they differ from finite differences; the LOCAL ones agree)."""

    nc = 6
    _TYPE = pin.ContactType.CONTACT_6D

    def __init__(self, state: StateMultibody, frame, ref: pin.SE3 | None = None,
                 reference_frame: pin.ReferenceFrame = pin.LOCAL,
                 gains=(0.0, 0.0)) -> None:
        super().__init__(state, frame, reference_frame, gains)
        if ref is not None:
            as_instance(ref, pin.SE3, "ref", "a pinocchio.SE3")
        self._ref = pin.SE3.Identity() if ref is None else pin.SE3(ref)

    ref = property(lambda self: pin.SE3(self._ref),
                   doc="The reference placement (a copy of the pin.SE3).")

    @property
    def rotated(self) -> bool:
        """True in world axes: the constraint is built in the frame's axes, the wrench
        rotated."""
        return self._reference_frame == pin.LOCAL_WORLD_ALIGNED

    def _placement(self) -> pin.SE3:
        return pin.SE3(self._ref)


class ContactSet:
    """The contacts a node enforces, by name, in the order added; the forces of the active
    ones are stacked in that order (``f`` of size :attr:`nc`).

    ``version`` counts the changes (add, remove, set_active): a dynamics stack made at
    another version refuses to run (its force layout, and the slices its costs resolved,
    would be stale); make a new stack (or problem) after changing the set.
    """

    def __init__(self, state: StateMultibody) -> None:
        self.state = as_instance(state, StateMultibody, "state", "a ddpkit StateMultibody")
        self._contacts: dict[str, Contact] = {}
        self._active: dict[str, bool] = {}
        self.version = 0

    def add(self, name: str, contact: Contact, active: bool = True) -> None:
        """Add ``contact`` under ``name``; a frame carries at most one contact."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        if name in self._contacts:
            raise ValueError(f"name: a contact named {name!r} exists already")
        as_instance(contact, Contact, "contact", "a Contact3D or Contact6D")
        cstate = contact.state
        if cstate is not self.state and (
                cstate.pin_model.name, cstate.nx, cstate.ndx, cstate.pin_model.nframes) != (
                self.state.pin_model.name, self.state.nx, self.state.ndx,
                self.state.pin_model.nframes):
            raise ValueError(f"contact: built on another model ({cstate.pin_model.name!r}, "
                             f"nx={cstate.nx}), the set's is {self.state.pin_model.name!r} "
                             f"(nx={self.state.nx})")
        for other, c in self._contacts.items():
            if c.frame_id == contact.frame_id:
                raise ValueError(f"contact: frame {contact.frame_name!r} already carries the "
                                 f"contact {other!r}")
        self._contacts[name] = contact
        self._active[name] = bool(active)
        self.version += 1

    def _name(self, name: str) -> str:
        if name not in self._contacts:
            raise ValueError(f"name: no contact named {name!r} (contacts: "
                             f"{list(self._contacts)})")
        return name

    def set_active(self, name: str, active: bool) -> None:
        """Switch the contact ``name`` on or off."""
        self._active[self._name(name)] = bool(active)
        self.version += 1

    def remove(self, name: str) -> None:
        """Remove the contact ``name``."""
        del self._contacts[self._name(name)], self._active[name]
        self.version += 1

    @property
    def contacts(self) -> MappingProxyType:
        """Every contact by name, active or not (read-only; use add / remove)."""
        return MappingProxyType(self._contacts)

    def active(self) -> list[tuple[str, Contact]]:
        """The active (name, contact) pairs, in order."""
        return [(n, c) for n, c in self._contacts.items() if self._active[n]]

    @property
    def names(self) -> tuple[str, ...]:
        """The active contacts' names, in the order of the stacked forces."""
        return tuple(n for n, _ in self.active())

    @property
    def inactive(self) -> tuple[str, ...]:
        """The inactive contacts' names."""
        return tuple(n for n, on in self._active.items() if not on)

    @property
    def frames(self) -> tuple[int, ...]:
        """The active contacts' frame ids, in order."""
        return tuple(c.frame_id for _, c in self.active())

    @property
    def nc(self) -> int:
        """The size of the stacked force vector (active contacts)."""
        return sum(c.nc for _, c in self.active())

    def layout(self) -> tuple[dict, dict]:
        """({frame id: slice into f}, {frame id: 3 or 6}) of the active contacts."""
        slices, sizes, start = {}, {}, 0
        for _, c in self.active():
            slices[c.frame_id] = slice(start, start + c.nc)
            sizes[c.frame_id] = c.nc
            start += c.nc
        return slices, sizes

    def frame_of(self, frame_or_name) -> int:
        """The frame id of an active contact given by its contact name, frame name or
        frame id, or ValueError."""
        if isinstance(frame_or_name, str) and frame_or_name in self._contacts:
            if not self._active[frame_or_name]:
                raise ValueError(f"frame: the contact {frame_or_name!r} is inactive")
            return self._contacts[frame_or_name].frame_id
        fid = as_frame(self.state.pin_model, frame_or_name)
        if fid not in self.frames:
            raise ValueError(f"frame: {self.state.pin_model.frames[fid].name!r} carries no "
                             f"active contact (active: {list(self.names)})")
        return fid

    def slice(self, frame_or_name) -> slice:
        """Where the force of the contact on ``frame_or_name`` (a contact name, a frame
        name or id) lies in the stacked force vector."""
        return self.layout()[0][self.frame_of(frame_or_name)]

    def __repr__(self) -> str:
        return f"ContactSet({list(self.names)}, nc={self.nc})"


class ContactWorkspace:
    """What a node's costs read of its contact forces: ``pin_data.contacts``.

    A contact (or impulse) dynamics model sets it on its workspace ``pinocchio.Data`` when
    it makes a stack, before the cost sum's stack (so residual stacks may resolve
    :meth:`slice` then), and fills it in place with node i's values right before node i's
    readers run:

    - ``f`` (nc,): the stacked forces (3D: the linear force at the frame's origin in the
      contact's reference frame; 6D: the wrench [linear; angular]), on an impulse node the
      impulses; ``df_dx`` (nc, ndx) and ``df_du`` (nc, nu) their derivatives, filled
      before the calc_diff readers; on a terminal contact node all three are zero;
    - ``slices`` {frame id: slice into f}, ``sizes`` {frame id: 3 or 6}, ``names``
      {frame id: contact name};
    - ``impulse``: True on an impulse node, whose ``dv`` (nv,) is the velocity jump
      vnext - v and ``ddv_dx`` (nv, ndx) its derivative (None on a contact node).
    """

    def __init__(self, contacts: ContactSet, nu: int, impulse: bool = False) -> None:
        as_instance(contacts, ContactSet, "contacts", "a ContactSet")
        nu = as_count(nu, "nu", 0)
        state = contacts.state
        nc, ndx, nv = contacts.nc, state.ndx, state.nv
        self._model = state.pin_model
        slices, sizes = contacts.layout()
        self.slices, self.sizes = MappingProxyType(slices), MappingProxyType(sizes)
        self.names = MappingProxyType({c.frame_id: n for n, c in contacts.active()})
        self.nc, self.impulse = nc, bool(impulse)
        self.f, self.df_dx, self.df_du = np.zeros(nc), np.zeros((nc, ndx)), np.zeros((nc, nu))
        self.dv = np.zeros(nv) if impulse else None
        self.ddv_dx = np.zeros((nv, ndx)) if impulse else None

    def frame_of(self, frame) -> int:
        """The id of ``frame`` (a contact name, frame name or id) if it carries a contact
        here, else ValueError naming ``frame``."""
        if isinstance(frame, str):
            for fid, name in self.names.items():
                if name == frame:
                    return fid
        fid = as_frame(self._model, frame)
        if fid not in self.slices:
            raise ValueError(f"frame: {self._model.frames[fid].name!r} carries no contact on "
                             f"this node (contacts: {list(self.names.values())})")
        return fid

    def slice(self, frame) -> slice:
        """The slice of ``f`` (rows of ``df_dx``) of the contact on ``frame``."""
        return self.slices[self.frame_of(frame)]

    def zero(self) -> None:
        """No forces (a terminal node): f, df_dx, df_du (and dv, ddv_dx) set to zero."""
        for a in (self.f, self.df_dx, self.df_du, self.dv, self.ddv_dx):
            if a is not None:
                a[...] = 0.0

    def __repr__(self) -> str:
        kind = "impulses" if self.impulse else "forces"
        return f"ContactWorkspace({list(self.names.values())}, nc={self.nc}, {kind})"
