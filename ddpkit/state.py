"""States on manifolds: the difference ``x1 ⊖ x0`` and the step ``x ⊕ dx``.

A state has ``nx`` coordinates and a tangent space of size ``ndx``. Every difference of
states goes through :meth:`State.diff` and every step through :meth:`State.integrate`,
so solvers and costs never subtract quaternions.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ddpkit._checks import as_vector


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


class StateVector(State):
    """Euclidean state of dimension n: ⊖ and ⊕ are plain subtraction and addition."""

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


class StateMultibody(State):
    """State ``x = [q, v]`` of a Pinocchio model: q on the configuration Lie group, v in R^nv.

    ``diff`` and ``integrate`` use ``pinocchio.difference`` / ``pinocchio.integrate`` on q,
    and their Jacobians ``pinocchio.dDifference`` / ``pinocchio.dIntegrate``.
    """

    def __init__(self, pin_model: pin.Model) -> None:
        if not isinstance(pin_model, pin.Model):
            raise ValueError(f"pin_model: expected a pinocchio.Model, got {type(pin_model).__name__}")
        self.pin_model = pin_model
        self.nq = pin_model.nq
        self.nv = pin_model.nv
        super().__init__(self.nq + self.nv, 2 * self.nv)
        self._lower = np.where(np.isfinite(pin_model.lowerPositionLimit),
                               pin_model.lowerPositionLimit, -np.pi)
        self._upper = np.where(np.isfinite(pin_model.upperPositionLimit),
                               pin_model.upperPositionLimit, np.pi)
        # Joints whose limits are absurdly wide (free flyers, continuous joints) draw in [-pi, pi].
        wide = (self._upper - self._lower) > 1e3
        self._lower[wide], self._upper[wide] = -np.pi, np.pi

    def zero(self) -> np.ndarray:
        return np.concatenate([pin.neutral(self.pin_model), np.zeros(self.nv)])

    def rand(self, rng: np.random.Generator | None = None) -> np.ndarray:
        rng = np.random.default_rng() if rng is None else rng
        # Pinocchio's own sampler draws from its global seed; sample a tangent step instead.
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
        return np.concatenate([pin.difference(self.pin_model, x0[:nq], x1[:nq]),
                               x1[nq:] - x0[nq:]])

    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        nq, nv = self.nq, self.nv
        return np.concatenate([pin.integrate(self.pin_model, x[:nq], dx[:nv]),
                               x[nq:] + dx[nv:]])

    def Jdiff(self, x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nq, nv = self.nq, self.nv
        J0, J1 = np.zeros((self.ndx, self.ndx)), np.zeros((self.ndx, self.ndx))
        J0[:nv, :nv], J1[:nv, :nv] = pin.dDifference(self.pin_model, x0[:nq], x1[:nq])
        J0[nv:, nv:] = -np.eye(nv)
        J1[nv:, nv:] = np.eye(nv)
        return J0, J1

    def Jintegrate(self, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nq, nv = self.nq, self.nv
        Jx, Jdx = np.zeros((self.ndx, self.ndx)), np.zeros((self.ndx, self.ndx))
        Jx[:nv, :nv], Jdx[:nv, :nv] = pin.dIntegrate(self.pin_model, x[:nq], dx[:nv])
        Jx[nv:, nv:] = np.eye(nv)
        Jdx[nv:, nv:] = np.eye(nv)
        return Jx, Jdx

    def check(self, x, name: str = "x") -> np.ndarray:
        x = as_vector(x, self.nx, name)
        if not pin.isNormalized(self.pin_model, x[:self.nq], 1e-6):
            raise ValueError(f"{name}: the configuration is off its manifold "
                             "(a quaternion or unit complex number is not normalised)")
        return x
