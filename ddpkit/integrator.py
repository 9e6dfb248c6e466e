"""Integrators: discrete-time action models from a continuous-time model and a step dt.

Each integrator writes the next state as one step on the manifold, ``x+ = x ⊕ dx(x, u)``,
so its Jacobians come from one chain rule shared by all of them::

    Fx = Jx + Jdx ddx/dx,    Fu = Jdx ddx/du,    (Jx, Jdx) = state.Jintegrate(x, dx)

Costs: a running node costs ``dt * l(x, u)`` (the left rectangle rule, for every
integrator, RK4 included) and the terminal node ``l(x)`` unscaled. Each node may have its
own dt: build one integrator per distinct step, sharing the differential model.
"""

from __future__ import annotations

import numpy as np

from ddpkit.action import ActionData, ActionModel
from ddpkit.multibody import DifferentialActionData, DifferentialActionModel

#: RK4 stage times as fractions of dt, and the weights of the stage slopes.
RK4_C = (0.0, 0.5, 0.5, 1.0)
RK4_W = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0


class IntegratedActionModel(ActionModel):
    """Base of the integrators: ``x+ = x ⊕ dx(x, u)`` from a DifferentialActionModel,
    running cost ``dt * l(x, u)``, terminal cost ``l(x)``.

    The wrapped model is ``.differential``; the control bounds are its bounds.
    """

    def __init__(self, diff_model: DifferentialActionModel, dt: float) -> None:
        if not isinstance(diff_model, DifferentialActionModel):
            raise ValueError("diff_model: expected a DifferentialActionModel, "
                             f"got {type(diff_model).__name__}")
        self.differential = diff_model  # first: the u_lb / u_ub setters write to it
        super().__init__(diff_model.state, diff_model.nu, diff_model.u_lb, diff_model.u_ub)
        self.nv = diff_model.nv
        self.dt = dt

    # The bounds live on the differential model, so both always agree.
    @property
    def u_lb(self) -> np.ndarray:
        return self.differential.u_lb

    @u_lb.setter
    def u_lb(self, value: np.ndarray) -> None:
        self.differential.u_lb = value

    @property
    def u_ub(self) -> np.ndarray:
        return self.differential.u_ub

    @u_ub.setter
    def u_ub(self, value: np.ndarray) -> None:
        self.differential.u_ub = value

    @property
    def dt(self) -> float:
        """The time step of this node (positive)."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        try:
            dt = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"dt: expected a positive time step, got {value!r}") from None
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: expected a positive time step, got {value!r}")
        self._dt = dt

    def create_data(self) -> ActionData:
        data = ActionData(self)
        ndx = self.state.ndx
        data.dx = np.zeros(ndx)             # the step x+ = x ⊕ dx
        data.Dx = np.zeros((ndx, ndx))      # ddx/dx
        data.Du = np.zeros((ndx, self.nu))  # ddx/du
        return data

    def _step(self, data: ActionData, x: np.ndarray) -> None:
        """xnext = x ⊕ data.dx."""
        data.xnext[:] = self.state.integrate(x, data.dx)

    def _step_diff(self, data: ActionData, x: np.ndarray) -> None:
        """Fx, Fu of xnext = x ⊕ dx from ddx/dx (data.Dx) and ddx/du (data.Du)."""
        Jx, Jdx = self.state.Jintegrate(x, data.dx)
        np.matmul(Jdx, data.Dx, out=data.Fx)
        data.Fx += Jx
        np.matmul(Jdx, data.Du, out=data.Fu)

    def _cost(self, data: ActionData, ddata: DifferentialActionData, terminal: bool) -> None:
        data.cost = ddata.cost if terminal else self._dt * ddata.cost

    def _cost_diff(self, data: ActionData, ddata: DifferentialActionData,
                   terminal: bool) -> None:
        if terminal:
            data.Lx[:] = ddata.Lx
            data.Lxx[:] = ddata.Lxx
            return
        dt = self._dt
        np.multiply(ddata.Lx, dt, out=data.Lx)
        np.multiply(ddata.Lu, dt, out=data.Lu)
        np.multiply(ddata.Lxx, dt, out=data.Lxx)
        np.multiply(ddata.Lxu, dt, out=data.Lxu)
        np.multiply(ddata.Luu, dt, out=data.Luu)


class _Euler(IntegratedActionModel):
    """Shared Euler step ``dx = dt [w; a]``, with w = v (explicit) or v + dt a (semi-implicit)."""

    semi_implicit = False

    def create_data(self) -> ActionData:
        data = super().create_data()
        data.differential = self.differential.create_data()
        return data

    def calc(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        ddata = data.differential
        self.differential.calc(ddata, x, u)
        if u is None:
            data.xnext[:] = x
            self._cost(data, ddata, terminal=True)
            return
        nv, dt, dx = self.nv, self._dt, data.dx
        v = x[x.shape[0] - nv:]
        np.multiply(ddata.xout, dt, out=dx[nv:])  # dt a
        if self.semi_implicit:
            np.add(v, dx[nv:], out=dx[:nv])       # v+ = v + dt a
            dx[:nv] *= dt
        else:
            np.multiply(v, dt, out=dx[:nv])
        self._step(data, x)
        self._cost(data, ddata, terminal=False)

    def calc_diff(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        ddata = data.differential
        self.differential.calc_diff(ddata, x, u)
        if u is None:
            self._cost_diff(data, ddata, terminal=True)
            return
        nv, dt, Dx, Du = self.nv, self._dt, data.Dx, data.Du
        np.multiply(ddata.Fx, dt, out=Dx[nv:])
        np.multiply(ddata.Fu, dt, out=Du[nv:])
        if self.semi_implicit:                    # d(dt v+) = dt (dv + dt da)
            np.multiply(Dx[nv:], dt, out=Dx[:nv])
            np.multiply(Du[nv:], dt, out=Du[:nv])
        else:
            Dx[:nv] = 0.0
            Du[:nv] = 0.0
        Dx[:nv, nv:][np.diag_indices(nv)] += dt   # d(dt v)/dv
        self._step_diff(data, x)
        self._cost_diff(data, ddata, terminal=False)


class IntegratedEuler(_Euler):
    """Explicit Euler: ``q+ = q ⊕ dt v``, ``v+ = v + dt a``."""

    semi_implicit = False


class IntegratedSemiImplicitEuler(_Euler):
    """Semi-implicit (symplectic) Euler, Crocoddyl's IntegratedActionModelEuler:
    ``v+ = v + dt a``, ``q+ = q ⊕ dt v+``."""

    semi_implicit = True


class IntegratedRK4(IntegratedActionModel):
    """Classical RK4 on the manifold, as Crocoddyl's IntegratedActionModelRK (four):
    ``k_i = [v(y_i); a(y_i, u)]``, ``y_i = x ⊕ c_i dt k_(i-1)``,
    ``x+ = x ⊕ dt (k_1 + 2 k_2 + 2 k_3 + k_4) / 6``.

    The running cost is ``dt * l(x, u)`` (not Crocoddyl's RK4 quadrature of l over the
    stages): the objective does not change with the integrator, one cost evaluation per
    node suffices, and its Hessians stay exact. The stages' data are
    ``data.differential[0..3]``; only stage 0 evaluates the cost.
    """

    def create_data(self) -> ActionData:
        data = super().create_data()
        nx, ndx, nu = self.state.nx, self.state.ndx, self.nu
        data.differential = [self.differential.create_data() for _ in RK4_C]
        data.y = np.zeros((4, nx))            # stage states
        data.k = np.zeros((4, ndx))           # stage slopes [v; a]
        data.dk_dx = np.zeros((4, ndx, ndx))
        data.dk_du = np.zeros((4, ndx, nu))
        data.dy_dx = np.zeros((ndx, ndx))     # scratch: d y_i / dx, d y_i / du
        data.dy_du = np.zeros((ndx, nu))
        return data

    def calc(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        diff, ddatas = self.differential, data.differential
        if u is None:
            diff.calc(ddatas[0], x, None)
            data.xnext[:] = x
            self._cost(data, ddatas[0], terminal=True)
            return
        nv, dt, y, k = self.nv, self._dt, data.y, data.k
        y[0] = x
        for i in range(4):
            if i > 0:
                y[i] = self.state.integrate(x, (RK4_C[i] * dt) * k[i - 1])
            diff.calc(ddatas[i], y[i], u, with_cost=(i == 0))
            k[i, :nv] = y[i, y.shape[1] - nv:]
            k[i, nv:] = ddatas[i].xout
        np.dot(RK4_W, k, out=data.dx)
        data.dx *= dt
        self._step(data, x)
        self._cost(data, ddatas[0], terminal=False)

    def calc_diff(self, data: ActionData, x: np.ndarray, u: np.ndarray | None = None) -> None:
        diff, ddatas = self.differential, data.differential
        if u is None:
            diff.calc_diff(ddatas[0], x, None)
            self._cost_diff(data, ddatas[0], terminal=True)
            return
        nv, dt = self.nv, self._dt
        dy_dx, dy_du, dk_dx, dk_du = data.dy_dx, data.dy_du, data.dk_dx, data.dk_du
        dy_dx[:] = np.eye(self.state.ndx)
        dy_du[:] = 0.0
        for i in range(4):
            ddata = ddatas[i]
            diff.calc_diff(ddata, data.y[i], u, with_cost=(i == 0))
            if i > 0:  # y_i = x ⊕ h k_(i-1), h = c_i dt
                h = RK4_C[i] * dt
                Jx, Jdx = self.state.Jintegrate(x, h * data.k[i - 1])
                np.matmul(Jdx, dk_dx[i - 1], out=dy_dx)
                dy_dx *= h
                dy_dx += Jx
                np.matmul(Jdx, dk_du[i - 1], out=dy_du)
                dy_du *= h
            # k_i = [v(y_i); a(y_i, u)]: the velocity rows of dy, then a's chain rule.
            dk_dx[i, :nv] = dy_dx[nv:]
            np.matmul(ddata.Fx, dy_dx, out=dk_dx[i, nv:])
            dk_du[i, :nv] = dy_du[nv:]
            np.matmul(ddata.Fx, dy_du, out=dk_du[i, nv:])
            dk_du[i, nv:] += ddata.Fu
        np.einsum("i,ijk->jk", RK4_W, dk_dx, out=data.Dx)
        data.Dx *= dt
        np.einsum("i,ijk->jk", RK4_W, dk_du, out=data.Du)
        data.Du *= dt
        self._step_diff(data, x)
        self._cost_diff(data, ddatas[0], terminal=False)
