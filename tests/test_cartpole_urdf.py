"""The cart-pole URDF (ddpkit/models/cartpole.urdf) matches docs/problems.md, cart-pole swing-up.

Checks, with Pinocchio's ABA, that the URDF reproduces the analytic cart-pole
equations (theta = 0 upright, positive u pushes the cart to +x and makes theta
decrease) and that one semi-implicit Euler step agrees with the analytic one.
"""

import numpy as np
import pytest

from ddpkit.models import CARTPOLE_URDF

pin = pytest.importorskip("pinocchio")

URDF = CARTPOLE_URDF

M_CART, M_POLE, LENGTH, GRAVITY = 1.0, 0.1, 1.0, 9.81
DT = 0.02


def analytic_acc(q, v, u):
    """Accelerations [p_dd, theta_dd] of docs/problems.md, cart-pole swing-up."""
    th, om = q[1], v[1]
    s, c = np.sin(th), np.cos(th)
    den = M_CART + M_POLE * s * s
    p_dd = (u + M_POLE * s * (LENGTH * om * om - GRAVITY * c)) / den
    th_dd = (-u * c - M_POLE * LENGTH * om * om * c * s + (M_CART + M_POLE) * GRAVITY * s) / (
        LENGTH * den
    )
    return np.array([p_dd, th_dd])


@pytest.fixture(scope="module")
def model():
    assert URDF.is_file(), URDF
    return pin.buildModelFromUrdf(str(URDF))


def _samples(n=200, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = np.array([rng.uniform(-3.0, 3.0), rng.uniform(-2 * np.pi, 2 * np.pi)])
        v = rng.uniform(-5.0, 5.0, size=2)
        u = rng.uniform(-30.0, 30.0)
        yield q, v, u


def test_dimensions_and_joints(model):
    assert model.nq == 2 and model.nv == 2
    assert model.names[1] == "cart_joint" and model.names[2] == "pole_joint"
    assert model.idx_vs[model.getJointId("cart_joint")] == 0
    assert model.idx_vs[model.getJointId("pole_joint")] == 1
    np.testing.assert_allclose(model.gravity.linear, [0.0, 0.0, -GRAVITY])
    np.testing.assert_allclose(model.damping, 0.0)
    np.testing.assert_allclose(model.friction, 0.0)
    np.testing.assert_allclose(model.armature, 0.0)
    assert np.all(model.effortLimit >= 1000.0)
    assert model.lowerPositionLimit[0] <= -1000.0 and model.upperPositionLimit[0] >= 1000.0


def test_masses(model):
    cart = model.inertias[model.getJointId("cart_joint")]
    pole = model.inertias[model.getJointId("pole_joint")]
    assert cart.mass == pytest.approx(M_CART)
    assert pole.mass == pytest.approx(M_POLE)
    np.testing.assert_allclose(pole.lever, [0.0, 0.0, LENGTH])
    np.testing.assert_allclose(pole.inertia, np.zeros((3, 3)), atol=1e-12)


def test_tip_kinematics(model):
    data = model.createData()
    pole_id = model.getJointId("pole_joint")
    for q, _, _ in _samples(50, seed=1):
        pin.forwardKinematics(model, data, q)
        tip = data.oMi[pole_id].act(np.array([0.0, 0.0, LENGTH]))
        expected = [q[0] + LENGTH * np.sin(q[1]), 0.0, LENGTH * np.cos(q[1])]
        np.testing.assert_allclose(tip, expected, rtol=0, atol=1e-14)


def test_sign_conventions(model):
    data = model.createData()
    # Upright at rest, positive force: cart accelerates to +x, theta decreases.
    a = pin.aba(model, data, np.zeros(2), np.zeros(2), np.array([1.0, 0.0]))
    assert a[0] > 0.0 and a[1] < 0.0
    # Upright is unstable: a small positive tilt grows.
    a = pin.aba(model, data, np.array([0.0, 0.1]), np.zeros(2), np.zeros(2))
    assert a[1] > 0.0


def test_aba_matches_analytic(model):
    data = model.createData()
    for q, v, u in _samples():
        a = pin.aba(model, data, q, v, np.array([u, 0.0]))
        np.testing.assert_allclose(a, analytic_acc(q, v, u), rtol=1e-12, atol=1e-12)


def test_semi_implicit_euler_step(model):
    data = model.createData()
    for q, v, u in _samples(seed=2):
        a = pin.aba(model, data, q, v, np.array([u, 0.0]))
        v_next = v + DT * a
        q_next = pin.integrate(model, q, DT * v_next)

        a_ref = analytic_acc(q, v, u)
        v_ref = v + DT * a_ref
        q_ref = q + DT * v_ref
        np.testing.assert_allclose(
            np.concatenate([q_next, v_next]), np.concatenate([q_ref, v_ref]), rtol=0, atol=1e-10
        )


def test_visual_geometry(model):
    geom = pin.buildGeomFromUrdf(model, str(URDF), pin.GeometryType.VISUAL)
    kinds = sorted(type(g.geometry).__name__ for g in geom.geometryObjects)
    assert kinds == ["Box", "Box", "Cylinder", "Sphere"]
