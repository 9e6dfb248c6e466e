"""States on manifolds: the difference ``x1 ⊖ x0`` and the step ``x ⊕ dx``.

A state has ``nx`` coordinates and a tangent space of size ``ndx``. Every difference of
states goes through :meth:`State.diff` and every step through :meth:`State.integrate`,
so solvers and costs never subtract quaternions.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit import se3
from ddpkit._checks import as_instance, as_vector


def _vector_space(model: pin.Model) -> bool:
    """True when Pinocchio's integrate and difference on the configurations of ``model``
    are exactly q + dq and q1 - q0 (checked at a few points; nq = nv is assumed)."""
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, dq = rng.uniform(-1.0, 1.0, model.nq), rng.uniform(-1.0, 1.0, model.nv)
        if not (np.array_equal(pin.integrate(model, q, dq), q + dq)
                and np.array_equal(pin.difference(model, q, q + dq), (q + dq) - q)):
            return False
    return True


class State:
    """Abstract state manifold of dimension ``nx`` with tangent dimension ``ndx``."""

    def __init__(self, nx: int, ndx: int) -> None:
        self.nx = int(nx)
        self.ndx = int(ndx)

    def zero(self) -> np.ndarray:
        """The origin of the manifold."""
        raise NotImplementedError

    def rand(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """A random point of the manifold."""
        raise NotImplementedError

    def diff(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """Tangent vector ``x1 ⊖ x0`` (size ndx)."""
        raise NotImplementedError

    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """The point ``x ⊕ dx``."""
        raise NotImplementedError

    def Jdiff(self, x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of ``x1 ⊖ x0`` with respect to x0 and x1 (tangent to tangent)."""
        raise NotImplementedError

    def Jintegrate(self, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of ``x ⊕ dx`` with respect to x and dx (tangent to tangent)."""
        raise NotImplementedError

    def check(self, x, name: str = "x") -> np.ndarray:
        """Return ``x`` as a float vector of size nx on the manifold, or raise ValueError."""
        return as_vector(x, self.nx, name)

    #: True when ⊕ and ⊖ are plain + and - (then Jdiff and Jintegrate are ± identities).
    euclidean = False
    #: True when :meth:`check` tests a point for more than its size and finiteness (a
    #: trajectory's check then tests each point); a subclass that redefines check claims it.
    checks_points = False
    #: True when ⊕ and ⊖ are Pinocchio's integrate and difference on q and + and - on v,
    #: so that a compiled kernel or ``pin.dIntegrate`` may do them in their stead.
    pinocchio_ops = False
    # Stacks of points are (n, nx) / (n, ndx) arrays: the library's states vectorise the
    # batch forms; a subclass that redefines a point operation gets the loops below instead.
    _POINT_OPS = {"diff": ("diff_batch",), "integrate": ("integrate_batch",),
                  "Jdiff": (), "Jintegrate": ("Jintegrate_batch",)}

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if cls.__module__ == __name__:
            return
        if "check" in cls.__dict__ and "checks_points" not in cls.__dict__:
            cls.checks_points = True
        redefined = cls._POINT_OPS.keys() & cls.__dict__.keys()
        for name in redefined:
            for batch in cls._POINT_OPS[name]:
                if batch not in cls.__dict__:
                    setattr(cls, batch, getattr(State, batch))
        if redefined:
            for claim in ("euclidean", "pinocchio_ops"):
                if claim not in cls.__dict__:
                    setattr(cls, claim, False)

    def diff_batch(self, x0s: np.ndarray, x1s: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out[i] = x1s[i] ⊖ x0s[i]``; x0s may also be one point (nx,). Returns out."""
        x0s = np.broadcast_to(x0s, x1s.shape)
        for i in range(x1s.shape[0]):
            out[i] = self.diff(x0s[i], x1s[i])
        return out

    def integrate_batch(self, xs: np.ndarray, dxs: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out[i] = xs[i] ⊕ dxs[i]``. Returns out."""
        for i in range(xs.shape[0]):
            out[i] = self.integrate(xs[i], dxs[i])
        return out

    def Jintegrate_batch(self, xs: np.ndarray, dxs: np.ndarray, Jx: np.ndarray,
                         Jdx: np.ndarray) -> None:
        """``(Jx[i], Jdx[i]) = Jintegrate(xs[i], dxs[i])``, stacks of shape (n, ndx, ndx)."""
        for i in range(xs.shape[0]):
            Jx[i], Jdx[i] = self.Jintegrate(xs[i], dxs[i])


class StateVector(State):
    """Euclidean state of dimension n: ⊖ and ⊕ are plain subtraction and addition."""

    euclidean = True

    def __init__(self, n: int) -> None:
        if int(n) != n or n < 1:
            raise ValueError(f"n: expected a positive integer, got {n!r}")
        super().__init__(n, n)

    def zero(self) -> np.ndarray:
        return np.zeros(self.nx)

    def rand(self, rng: np.random.Generator | None = None) -> np.ndarray:
        rng = np.random.default_rng() if rng is None else rng
        return rng.standard_normal(self.nx)

    def diff(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        return np.asarray(x1, dtype=float) - x0

    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=float) + dx

    def Jdiff(self, x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eye = np.eye(self.ndx)
        return -eye, eye

    def Jintegrate(self, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eye = np.eye(self.ndx)
        return eye, eye.copy()

    def diff_batch(self, x0s: np.ndarray, x1s: np.ndarray, out: np.ndarray) -> np.ndarray:
        return np.subtract(x1s, x0s, out=out)

    def integrate_batch(self, xs: np.ndarray, dxs: np.ndarray, out: np.ndarray) -> np.ndarray:
        return np.add(xs, dxs, out=out)

    def Jintegrate_batch(self, xs: np.ndarray, dxs: np.ndarray, Jx: np.ndarray,
                         Jdx: np.ndarray) -> None:
        Jx[:] = np.eye(self.ndx)
        Jdx[:] = np.eye(self.ndx)


class StateMultibody(State):
    """State ``x = [q, v]`` of a Pinocchio model: q on the configuration Lie group, v in R^nv.

    ``diff`` and ``integrate`` use ``pinocchio.difference`` / ``pinocchio.integrate`` on q,
    and their Jacobians ``pinocchio.dDifference`` / ``pinocchio.dIntegrate``.
    """

    pinocchio_ops = True

    def __init__(self, pin_model: pin.Model) -> None:
        self.pin_model = as_instance(pin_model, pin.Model, "pin_model", "a pinocchio.Model")
        self.nq = pin_model.nq
        self.nv = pin_model.nv
        super().__init__(self.nq + self.nv, 2 * self.nv)
        self._lower = np.where(np.isfinite(pin_model.lowerPositionLimit),
                               pin_model.lowerPositionLimit, -np.pi)
        self._upper = np.where(np.isfinite(pin_model.upperPositionLimit),
                               pin_model.upperPositionLimit, np.pi)
        # rand draws in [-pi, pi] where the limits are absurdly wide (free flyers, continuous
        # joints); limits of +-DBL_MAX overflow the difference.
        with np.errstate(over="ignore"):
            wide = (self._upper - self._lower) > 1e3
        self._lower[wide], self._upper[wide] = -np.pi, np.pi
        #: True when every joint's configuration is a vector space (revolute, prismatic...:
        #: not free flyers, spherical or continuous joints), so that pin.integrate is q + dq,
        #: pin.difference q1 - q0 and their Jacobians identities.
        self.configuration_euclidean = (
            all(pin_model.joints[j].nq == pin_model.joints[j].nv
                for j in range(1, pin_model.njoints)) and _vector_space(pin_model))
        #: True when the configuration is a lone free flyer (nq = 7, a free body): the
        #: point and batch operations then run the compiled kernels of :mod:`ddpkit.se3`.
        #: Not with joints after it: their last bits differ from Pinocchio's, which changes
        #: the iterations of the legged gaits (Talos walking FDDP: 16 -> 18).
        self.free_flyer = (not self.configuration_euclidean and pin_model.nq == 7
                           and se3.free_flyer_layout(pin_model))
        self._work = np.empty(7)  # the kernels' scratch

    def zero(self) -> np.ndarray:
        return np.concatenate([pin.neutral(self.pin_model), np.zeros(self.nv)])

    def rand(self, rng: np.random.Generator | None = None) -> np.ndarray:
        rng = np.random.default_rng() if rng is None else rng
        # Not pin.randomConfiguration: it draws from Pinocchio's global generator, not rng.
        q = pin.integrate(self.pin_model, pin.neutral(self.pin_model),
                          rng.uniform(-1.0, 1.0, self.nv))
        for j in range(1, self.pin_model.njoints):
            joint = self.pin_model.joints[j]
            if joint.nq == joint.nv:  # Euclidean joint: draw within its limits
                i = joint.idx_q
                q[i:i + joint.nq] = rng.uniform(self._lower[i:i + joint.nq],
                                                self._upper[i:i + joint.nq])
        return np.concatenate([q, rng.standard_normal(self.nv)])

    def diff(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        nq = self.nq
        return np.concatenate([self.difference_q(x0[:nq], x1[:nq]), x1[nq:] - x0[nq:]])

    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        nq, nv = self.nq, self.nv
        return np.concatenate([self.integrate_q(x[:nq], dx[:nv]), x[nq:] + dx[nv:]])

    def integrate_q(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The configuration q ⊕ dq (a new array): Pinocchio's integrate, or on a free
        flyer its kernel (the one the batch forms run, so that both agree to the bit)."""
        if not self.free_flyer:
            return pin.integrate(self.pin_model, q, dq)
        out = np.empty(self.nq)
        se3.integrate_one(q, dq, out, self._work)
        return out

    def difference_q(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """The tangent vector q1 ⊖ q0 of two configurations (see :meth:`integrate_q`)."""
        if not self.free_flyer:
            return pin.difference(self.pin_model, q0, q1)
        out = np.empty(self.nv)
        se3.difference_one(q0, q1, out, self._work)
        return out

    def Jdiff(self, x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._with_v_blocks(pin.dDifference(self.pin_model, x0[:self.nq], x1[:self.nq]),
                             -np.eye(self.nv))

    def Jintegrate(self, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._with_v_blocks(pin.dIntegrate(self.pin_model, x[:self.nq], dx[:self.nv]),
                             np.eye(self.nv))

    def _with_v_blocks(self, Jq: tuple, Jv0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Two (ndx, ndx) Jacobians: the q blocks Jq, and Jv0 and I on v."""
        nv = self.nv
        J0, J1 = np.zeros((self.ndx, self.ndx)), np.zeros((self.ndx, self.ndx))
        J0[:nv, :nv], J1[:nv, :nv] = Jq
        J0[nv:, nv:] = Jv0
        J1[nv:, nv:] = np.eye(nv)
        return J0, J1

    @property
    def euclidean(self) -> bool:
        return self.configuration_euclidean and self.pinocchio_ops

    def diff_batch(self, x0s: np.ndarray, x1s: np.ndarray, out: np.ndarray) -> np.ndarray:
        nq, nv = self.nq, self.nv
        if self.configuration_euclidean:
            return np.subtract(x1s, x0s, out=out)
        if self.free_flyer:
            se3.difference(x0s[..., :nq].reshape(-1, nq), x1s[:, :nq], out[:, :nv])
            np.subtract(x1s[:, nq:], x0s[..., nq:], out=out[:, nv:])
            return out
        model, difference = self.pin_model, pin.difference
        if x0s.ndim == 1:  # one x0 for every x1
            q0 = x0s[:nq]
            out[:, :nv] = [difference(model, q0, q1) for q1 in x1s[:, :nq]]
        else:
            out[:, :nv] = [difference(model, q0, q1)
                           for q0, q1 in zip(x0s[:, :nq], x1s[:, :nq])]
        np.subtract(x1s[:, nq:], x0s[..., nq:], out=out[:, nv:])
        return out

    def integrate_batch(self, xs: np.ndarray, dxs: np.ndarray, out: np.ndarray) -> np.ndarray:
        nq, nv = self.nq, self.nv
        if self.configuration_euclidean:
            return np.add(xs, dxs, out=out)
        if self.free_flyer:
            se3.integrate(xs[:, :nq], dxs[:, :nv], out[:, :nq])
            np.add(xs[:, nq:], dxs[:, nv:], out=out[:, nq:])
            return out
        model, integrate = self.pin_model, pin.integrate
        out[:, :nq] = np.array([integrate(model, q, dq)
                                for q, dq in zip(xs[:, :nq], dxs[:, :nv])])
        np.add(xs[:, nq:], dxs[:, nv:], out=out[:, nq:])
        return out

    def Jintegrate_batch(self, xs: np.ndarray, dxs: np.ndarray, Jx: np.ndarray,
                         Jdx: np.ndarray) -> None:
        nv = self.nv
        Jx[:], Jdx[:] = 0.0, 0.0
        diag = np.arange(nv, 2 * nv)
        Jx[:, diag, diag] = 1.0
        Jdx[:, diag, diag] = 1.0
        self.dintegrate_batch(xs, dxs, Jx[:, :nv, :nv], Jdx[:, :nv, :nv])

    def dintegrate_batch(self, xs: np.ndarray, dxs: np.ndarray, Jq: np.ndarray,
                         Jdq: np.ndarray) -> None:
        """The configuration blocks of :meth:`Jintegrate` (``pin.dIntegrate`` of
        ``q ⊕ dq``): ``Jq[i]`` (nv, nv) with respect to q_i, ``Jdq[i]`` to dq_i, for the
        points ``xs[i]`` (only their q is read) and steps ``dxs[i]`` (only dq)."""
        nq, nv = self.nq, self.nv
        if self.configuration_euclidean:
            Jq[:], Jdq[:] = np.eye(nv), np.eye(nv)
            return
        if self.free_flyer:
            se3.dintegrate(xs[:, :nq], dxs[:, :nv], Jq, Jdq)
            return
        model, dintegrate = self.pin_model, pin.dIntegrate
        J = np.array([dintegrate(model, q, dq) for q, dq in zip(xs[:, :nq], dxs[:, :nv])])
        Jq[:], Jdq[:] = J[:, 0], J[:, 1]

    def ddifference_batch(self, x0s: np.ndarray, x1s: np.ndarray, J: np.ndarray) -> None:
        """The configuration block of :meth:`Jdiff`'s second Jacobian (``pin.dDifference``
        of ``q1 ⊖ q0`` with respect to q1): ``J[i]`` (nv, nv) for the points ``x1s[i]``,
        from ``x0s`` (n, nx) or one point (nx,) for all; only their q is read."""
        nq = self.nq
        if self.configuration_euclidean:
            J[:] = np.eye(self.nv)
        elif self.free_flyer:
            se3.ddifference1(x0s[..., :nq].reshape(-1, nq), x1s[:, :nq], J)
        else:
            model, ddifference = self.pin_model, pin.dDifference
            q0s = np.broadcast_to(x0s[..., :nq], (len(x1s), nq))
            J[:] = np.array([ddifference(model, q0, q1, pin.ARG1)
                             for q0, q1 in zip(q0s, x1s[:, :nq])])

    @property
    def checks_points(self) -> bool:
        """True with quaternions or unit complex numbers to be normalised."""
        return not self.configuration_euclidean

    def check(self, x, name: str = "x") -> np.ndarray:
        x = as_vector(x, self.nx, name)
        if not pin.isNormalized(self.pin_model, x[:self.nq], 1e-6):
            raise ValueError(f"{name}: the configuration is off its manifold "
                             "(a quaternion or unit complex number is not normalised)")
        return x
