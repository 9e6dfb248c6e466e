"""check_derivatives: per-block relative errors that catch small wrong blocks, a readable
table, and every family of the library (action, differential models, residuals, states)."""

import numpy as np
import pinocchio as pin
import pytest

import ddpkit as dk
from ddpkit.action import DerivativeCheck, block_error, relative_error

from conftest import robot_model


class SmallWeightCartPole(dk.CartPoleModel):
    """A cart-pole with a control weight of 1e-6 whose calc_diff writes -Lu (and so
    -Luu's gradient differences): a sign error in a block of ~1e-6 entries."""

    def __init__(self):
        super().__init__(Q=[1.0, 2.0, 3.0, 4.0], R=1e-6)

    def calc_diff(self, data, x, u=None):
        super().calc_diff(data, x, u)
        if u is not None:
            data.Lu[:] *= -1.0


def test_flipped_small_block_fails_and_names_its_entry(rng):
    x, u = rng.standard_normal(4), np.array([0.3])
    right = dk.CartPoleModel(Q=[1.0, 2.0, 3.0, 4.0], R=1e-6)
    assert relative_error(-1e-6 * u, 1e-6 * u) < 1e-6  # the old measure let it through
    check = dk.check_derivatives(SmallWeightCartPole(), x, u, hessians=False,
                                 raise_error=False)
    assert not check.ok and check.failed == ["Lu"]
    assert check.errors["Lu"] == pytest.approx(2.0, rel=1e-6)
    worst = check.worst["Lu"]
    assert worst.label == "Lu[0]" and worst.index == (0,)
    assert worst.analytic == pytest.approx(-3e-7) and worst.numeric == pytest.approx(3e-7)
    table = str(check)
    assert "FAIL" in table.splitlines()[0]
    assert any(line.startswith("Lu ") and "FAIL" in line and "Lu[0]" in line
               for line in table.splitlines())
    with pytest.raises(AssertionError, match=r"Lu\[0\]"):
        dk.check_derivatives(SmallWeightCartPole(), x, u)
    good = dk.check_derivatives(right, x, u)
    assert good.ok and "FAIL" not in str(good) and good.errors["Lu"] < 1e-6


def test_flipped_small_weight_pendulum_of_the_tutorial(rng):
    class Pendulum(dk.ActionModel):
        def __init__(self, r):
            super().__init__(dk.StateVector(2), nu=1)
            self.dt, self.r = 0.02, r

        def calc(self, data, x, u=None):
            data.cost = 0.0 if u is None else self.dt * 0.5 * self.r * u[0] ** 2
            if u is not None:
                a = -9.81 * np.sin(x[0]) - 0.1 * x[1] + u[0]
                w = x[1] + self.dt * a
                data.xnext[:] = x[0] + self.dt * w, w

        def calc_diff(self, data, x, u=None):
            dt = self.dt
            data.Fx[1] = [dt * -9.81 * np.cos(x[0]), 1.0 - dt * 0.1]
            data.Fx[0] = [1.0, 0.0] + dt * data.Fx[1]
            data.Fu[:, 0] = [dt * dt, dt]
            data.Lu[:] = -dt * self.r * u  # the sign error
            data.Luu[:] = dt * self.r

    check = dk.check_derivatives(Pendulum(1e-6), rng=rng, raise_error=False)
    assert check.failed[0] == "Lu" and check.errors["Lu"] == pytest.approx(2.0)
    assert check.errors["Fx"] < 1e-6 and check.errors["Fu"] < 1e-6


def test_block_error_is_relative_with_an_absolute_floor():
    assert block_error(np.array([1e-6]), np.array([-1e-6]), 1e-12) == pytest.approx(2.0)
    assert block_error(np.array([3e-12]), np.zeros(1), 1e-12) == pytest.approx(3.0)
    assert block_error(np.zeros((2, 0)), np.zeros((2, 0)), 1e-12) == 0.0
    assert np.isnan(block_error(np.array([np.nan]), np.ones(1), 1e-12))


def test_an_exactly_zero_block_is_compared_absolutely(rng):
    class LeakyLu(dk.CartPoleModel):  # no control cost, but a Lu of 1e-9
        def calc_diff(self, data, x, u=None):
            super().calc_diff(data, x, u)
            if u is not None:
                data.Lu[:] = 1e-9

    model = LeakyLu(Q=[1.0, 1.0, 1.0, 1.0], R=0.0)
    check = dk.check_derivatives(model, rng=rng, raise_error=False)
    assert "Lu" in check.failed and check.errors["Lu"] > 1e2
    assert dk.check_derivatives(dk.CartPoleModel(Q=[1, 1, 1, 1], R=0.0), rng=rng).ok


def test_a_wrong_hessian_and_a_wrong_jacobian_entry(rng):
    class WrongLuu(dk.CartPoleModel):
        def calc_diff(self, data, x, u=None):
            super().calc_diff(data, x, u)
            if u is not None:
                data.Luu[:] *= 1.01

    check = dk.check_derivatives(WrongLuu(R=0.3), rng=rng, raise_error=False)
    assert check.failed == ["Luu"] and check.errors["Luu"] == pytest.approx(0.01, rel=1e-3)

    class WrongFx(dk.CartPoleModel):
        def calc_diff(self, data, x, u=None):
            super().calc_diff(data, x, u)
            if u is not None:
                data.Fx[2, 1] += 1e-3

    check = dk.check_derivatives(WrongFx(), rng=rng, raise_error=False)
    assert check.failed == ["Fx"] and check.worst["Fx"].label == "Fx[2, 1]"


@pytest.mark.parametrize("robot", ["panda", "hector", "solo12"])
def test_integrated_free_dynamics_on_robots(robot, rng):
    state = dk.StateMultibody(robot_model(robot))
    actuation = (dk.ActuationFloatingBase(state) if robot == "solo12"
                 else dk.ActuationFull(state))  # hector: a free-flyer alone
    nu = actuation.nu
    costs = dk.CostSum(state, nu)
    costs.add("state", dk.ResidualState(state, state.zero(), nu), 1e-2)
    costs.add("control", dk.ResidualControl(state, nu), 1e-3)
    dynamics = dk.FreeFwdDynamics(state, actuation, costs)
    check = dk.check_derivatives(dynamics, rng=rng, hessians=False)
    assert set(check.errors) == {"Fx", "Fu", "Lx", "Lu"}
    assert check.analytic["Fx"].shape == (state.nv, state.ndx)
    for integrator in (dk.IntegratedEuler, dk.IntegratedSemiImplicitEuler, dk.IntegratedRK4):
        assert dk.check_derivatives(integrator(dynamics, 0.01), rng=rng, hessians=False).ok
    final = dk.CostSum(state, nu)
    final.add("state", dk.ResidualState(state, state.zero(), nu), 10.0)
    terminal = dk.FreeFwdDynamics(state, actuation, final)
    assert set(dk.check_derivatives(terminal, terminal=True, hessians=False,
                                    rng=rng).errors) == {"Lx"}
    assert dk.check_derivatives(state, rng=rng).ok


def test_a_wrong_differential_model_fails(rng):
    state = dk.StateMultibody(pin.buildSampleModelManipulator())

    class Wrong(dk.FreeFwdDynamics):
        def calc_diff(self, data, x, u=None, with_cost=True):
            super().calc_diff(data, x, u, with_cost)
            if u is not None:
                data.Fu[2, 3] *= -1.0

    model = Wrong(state, dk.ActuationFull(state))
    check = dk.check_derivatives(model, rng=rng, hessians=False, raise_error=False)
    assert check.failed == ["Fu"] and check.worst["Fu"].label == "Fu[2, 3]"


def _residuals(state, nu):
    pin_model = state.pin_model
    frame = pin_model.frames[pin_model.nframes - 1].name
    M_ref = pin.SE3(pin.utils.rotate("x", 0.4), np.array([0.1, 0.2, 0.3]))
    return [dk.ResidualState(state, state.rand(np.random.default_rng(3)), nu),
            dk.ResidualControl(state, nu, np.ones(nu)),
            dk.ResidualFramePlacement(state, frame, M_ref, nu),
            dk.ResidualFrameTranslation(state, frame, [0.1, 0.2, 0.3], nu),
            dk.ResidualFrameRotation(state, frame, M_ref.rotation, nu),
            dk.ResidualFrameVelocity(state, frame, np.ones(6), pin.LOCAL, nu),
            dk.ResidualFrameVelocity(state, frame, np.ones(6), pin.LOCAL_WORLD_ALIGNED, nu),
            dk.ResidualCoMPosition(state, [0.0, 0.1, 0.2], nu),
            dk.ResidualCoMVelocity(state, [0.1, 0.0, -0.2], nu)]


#: The residuals of a contact (or impulse) node's forces: they read pin_data.contacts,
#: which a residual's check does not make; tests/test_contact_costs.py checks them there.
CONTACT_RESIDUALS = {dk.ResidualContactForce, dk.ResidualContactFrictionCone,
                     dk.ResidualContactWrenchCone, dk.ResidualContactCoPPosition,
                     dk.ResidualImpulseCoM}


@pytest.mark.parametrize("robot", ["panda", "solo12"])
def test_every_residual_on_a_multibody_state(robot, rng):
    state = dk.StateMultibody(robot_model(robot))
    residuals = _residuals(state, 6)
    classes = {type(r) for r in residuals}
    public = {getattr(dk.costs, n) for n in dk.costs.__all__}
    assert {c for c in public if isinstance(c, type) and issubclass(c, dk.Residual)
            and c is not dk.Residual} == classes | CONTACT_RESIDUALS
    for residual in residuals:
        check = dk.check_derivatives(residual, rng=rng)
        assert set(check.errors) == {"Rx", "Ru"}, residual
        if not isinstance(residual, dk.ResidualControl):
            assert np.max(np.abs(check.analytic["Rx"])) > 1e-3, residual


def test_a_wrong_user_residual_fails(rng):
    state = dk.StateMultibody(robot_model("panda"))
    frame = state.pin_model.getFrameId("panda_hand")

    class Height(dk.Residual):
        needs = frozenset({"frames", "jacobians"})

        def __init__(self, sign):
            super().__init__(state, 1, 7)
            self.sign = sign

        def calc(self, rdata, x, u):
            rdata.r[0] = rdata.pinocchio.oMf[frame].translation[2]

        def calc_diff(self, rdata, x, u):
            J = pin.getFrameJacobian(state.pin_model, rdata.pinocchio, frame,
                                     pin.LOCAL_WORLD_ALIGNED)
            rdata.Rx[0, :7] = self.sign * J[2]

    assert dk.check_derivatives(Height(1.0), rng=rng).ok
    check = dk.check_derivatives(Height(-1.0), rng=rng, raise_error=False)
    assert check.failed == ["Rx"] and check.errors["Rx"] == pytest.approx(2.0, rel=1e-6)


def test_states_and_their_wrong_jacobians(rng):
    assert dk.check_derivatives(dk.StateVector(3), rng=rng).ok

    class WrongState(dk.StateVector):
        def Jintegrate(self, x, dx):
            Jx, Jdx = super().Jintegrate(x, dx)
            Jdx[1, 1] = 0.5
            return Jx, Jdx

    check = dk.check_derivatives(WrongState(3), rng=rng, raise_error=False)
    assert check.failed == ["Jintegrate_dx"]
    assert check.worst["Jintegrate_dx"].label == "Jintegrate_dx[1, 1]"


def test_lq_cartpole_and_terminal_nodes(rng):
    from test_action import lq_model

    for model in (lq_model(rng), dk.CartPoleModel(Q=[1, 2, 3, 4], R=0.1)):
        check = dk.check_derivatives(model, rng=rng)
        assert isinstance(check, DerivativeCheck) and check.ok
        terminal = dk.check_derivatives(model, terminal=True, rng=rng)
        assert set(terminal.errors) == {"Lx", "Lxx"}


def test_bad_input_is_refused():
    model = dk.CartPoleModel()
    with pytest.raises(ValueError, match="obj: expected an ActionModel"):
        dk.check_derivatives("cartpole")
    with pytest.raises(ValueError, match="obj:.*got CostSum"):
        dk.check_derivatives(dk.CostSum(dk.StateVector(2), 1))
    with pytest.raises(ValueError, match="x:"):
        dk.check_derivatives(model, x=np.zeros(3))
    with pytest.raises(ValueError, match="u:"):
        dk.check_derivatives(model, u=np.zeros(2))
    with pytest.raises(ValueError, match="tol:"):
        dk.check_derivatives(model, tol=-1.0)
    with pytest.raises(ValueError, match="u: a State"):
        dk.check_derivatives(dk.StateVector(2), u=np.zeros(1))
