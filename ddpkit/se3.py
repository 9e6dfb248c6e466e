"""Compiled SE(3) kernels for free-flyer configurations, over a stack of points at once.

A free-flyer joint's configuration is ``q = [p, quat]`` (the quaternion's coefficients
x, y, z, w, as Pinocchio stores them) on SE(3), its velocity ``v = [v_lin, w]`` in the body
frame. Pinocchio's ``integrate`` is ``M(q) exp6(dq)``, its ``difference`` ``log6(M(q0)⁻¹
M(q1))``, and their Jacobians ``dIntegrate`` / ``dDifference`` follow from Jexp6 and
Jlog6. One Pinocchio call per point costs about a microsecond of Python; these kernels do
a whole stack in one call, with the formulas of Pinocchio 4 (its Taylor expansions near
the identity included), so that they agree with it to rounding (tests/test_se3.py pins
each of them to Pinocchio at random points). Near a half-turn, log3 is ill-conditioned in
Pinocchio's own formula: there the two differ by more (1e-11 within 0.005 rad of pi).

:func:`free_flyer_layout` says whether a model's configuration is a free flyer followed
by vector-space joints, which these kernels handle; ``StateMultibody`` runs them for a lone
free flyer (the quadrotor).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from ddpkit._jit import njit

_EPS = float(np.finfo(float).eps)
#: Pinocchio's TaylorSeriesExpansion precision of degrees 2 and 3: eps^(1/3), eps^(1/4).
_PREC2 = _EPS ** (1.0 / 3.0)
_PREC3 = _EPS ** 0.25


# -- quaternions and rotations ------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def quat_matrix(q, R):
    """R (3, 3) = the rotation of the quaternion q = (x, y, z, w) (Eigen's formula)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    R[0, 0] = 1.0 - (tyy + tzz)
    R[0, 1] = txy - twz
    R[0, 2] = txz + twy
    R[1, 0] = txy + twz
    R[1, 1] = 1.0 - (txx + tzz)
    R[1, 2] = tyz - twx
    R[2, 0] = txz - twy
    R[2, 1] = tyz + twx
    R[2, 2] = 1.0 - (txx + tyy)


@njit(cache=True, error_model="numpy")
def _quat_mul(ax, ay, az, aw, bx, by, bz, bw):
    """The Hamilton product a b of two quaternions (coefficients x, y, z, w), a tuple."""
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by + ay * bw + az * bx - ax * bz,
            aw * bz + az * bw + ax * by - ay * bx,
            aw * bw - ax * bx - ay * by - az * bz)


@njit(cache=True, error_model="numpy")
def _quat_rotate(x, y, z, w, v0, v1, v2):
    """q v q⁻¹ for q = (x, y, z, w), Eigen's ``q * v``: with u = 2 q.vec × v,
    v + w u + q.vec × u, a tuple (q⁻¹ v q: pass -x, -y, -z)."""
    ux = 2.0 * (y * v2 - z * v1)
    uy = 2.0 * (z * v0 - x * v2)
    uz = 2.0 * (x * v1 - y * v0)
    return (v0 + w * ux + (y * uz - z * uy), v1 + w * uy + (z * ux - x * uz),
            v2 + w * uz + (x * uy - y * ux))


@njit(cache=True, error_model="numpy")
def _exp3_quat(w, out):
    """The unit quaternion of the rotation vector w (pinocchio::quaternion::exp3)."""
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    t = np.sqrt(t2 + _EPS * _EPS)
    if t2 > _PREC3:
        s = np.sin(0.5 * t) / t
        out[3] = np.cos(0.5 * t)
    else:
        t2_2 = t2 / 4.0
        s = 0.5 * (1.0 - t2_2 / 6.0 + t2_2 * t2_2 / 120.0)
        out[3] = 1.0 - t2_2 / 2.0 + t2_2 * t2_2 / 24.0
    for k in range(3):
        out[k] = s * w[k]


@njit(cache=True, error_model="numpy")
def _log3_quat(q, out):
    """The rotation vector of the unit quaternion q (pinocchio::quaternion::log3); returns
    the angle theta."""
    n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2]
    norm = np.sqrt(n2 + _EPS * _EPS)
    sign = 1.0 if q[3] >= 0.0 else -1.0
    qw = sign * q[3]
    theta_2 = np.arctan2(norm, qw)
    y_x = norm / qw
    y_x_sq = n2 / (qw * qw)
    if n2 < _PREC2:
        theta = 2.0 * (1.0 - y_x_sq / 3.0) * y_x
    else:
        theta = 2.0 * theta_2
    th2_2 = theta * theta / 4.0
    if n2 < _PREC2:
        inv_sinc = 2.0 * (1.0 + th2_2 / 6.0 + 7.0 / 360.0 * th2_2 * th2_2)
    else:
        inv_sinc = theta / np.sin(theta_2)
    for k in range(3):
        out[k] = inv_sinc * sign * q[k]
    return theta


@njit(cache=True, error_model="numpy")
def _cross3(a0, a1, a2, b0, b1, b2):
    """a × b as a tuple."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, error_model="numpy")
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, error_model="numpy")
def _log6_quat(q, p, out):
    """log6 of the placement (q, p), q a unit quaternion (Pinocchio's log6 on a
    quaternion): out = [p - ½ w × p + beta w × (w × p), w], w = log3(q)."""
    w = out[3:]
    theta = _log3_quat(q, w)
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    sign = 1.0 if q[3] >= 0.0 else -1.0
    ct_2 = sign * q[3]
    st_2 = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + _EPS * _EPS)
    if theta <= _PREC3:
        beta = (1.0 / 3.0 - t2 / 4.0 / 45.0) / 4.0
    else:
        beta = 1.0 / t2 - ct_2 / st_2 * 0.5 / theta
    wp = _cross3(w[0], w[1], w[2], p[0], p[1], p[2])
    wwp = _cross3(w[0], w[1], w[2], wp[0], wp[1], wp[2])
    for k in range(3):
        out[k] = p[k] - 0.5 * wp[k] + beta * wwp[k]


@njit(cache=True, error_model="numpy")
def _exp6_quat(nu, p, q):
    """exp6 of the twist nu = [v, w] as a translation p and a unit quaternion q
    (pinocchio::quaternion::exp6)."""
    v, w = nu[:3], nu[3:]
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + _EPS * _EPS
    t = np.sqrt(t2)
    st, ct = np.sin(t), np.cos(t)
    inv_t2 = 1.0 / t2
    if t < _PREC3:
        alpha_wxv = 0.5 - t2 / 24.0
        alpha_w2 = 1.0 / 6.0 - t2 / 120.0
    else:
        alpha_wxv = (1.0 - ct) * inv_t2
        alpha_w2 = (t - st) * inv_t2 / t
    wv = _cross3(w[0], w[1], w[2], v[0], v[1], v[2])
    wwv = _cross3(w[0], w[1], w[2], wv[0], wv[1], wv[2])
    for k in range(3):
        p[k] = v[k] + alpha_wxv * wv[k] + alpha_w2 * wwv[k]
    _exp3_quat(w, q)


# -- SE(3) on rotation matrices (the log of a placement and the Jacobians) ----------------

@njit(cache=True, error_model="numpy")
def _theta_axis(i0, val, R, axis):
    """Pinocchio's internal::compute_theta_axis: the angle and axis of R from its
    diagonal entry i0 (near a rotation of pi)."""
    i1, i2 = (i0 + 1) % 3, (i0 + 2) % 3
    s = np.sqrt(val + _EPS + _EPS * _EPS) * (1.0 if R[i2, i1] >= R[i1, i2] else -1.0)
    axis[i0] = s / 2.0
    axis[i1] = 1.0 / (2.0 * s) * (R[i1, i0] + R[i0, i1])
    axis[i2] = 1.0 / (2.0 * s) * (R[i2, i0] + R[i0, i2])
    w = 1.0 / (2.0 * s) * (R[i2, i1] - R[i1, i2])
    norm = np.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    angle = 2.0 * np.arctan2(norm, w)
    for k in range(3):
        axis[k] /= norm
    return angle


@njit(cache=True, error_model="numpy")
def log3(R, out):
    """The rotation vector of R (3, 3) into out (3,), Pinocchio's log3 (R renormalised
    first: columns c0, c1 normalised, c2 = c0 × c1, c0 = c1 × c2; the branches near 0
    and pi); returns the angle theta."""
    n0 = np.sqrt(R[0, 0] * R[0, 0] + R[1, 0] * R[1, 0] + R[2, 0] * R[2, 0])
    n1 = np.sqrt(R[0, 1] * R[0, 1] + R[1, 1] * R[1, 1] + R[2, 1] * R[2, 1])
    c0 = (R[0, 0] / n0, R[1, 0] / n0, R[2, 0] / n0)
    c1 = (R[0, 1] / n1, R[1, 1] / n1, R[2, 1] / n1)
    c2 = _cross3(c0[0], c0[1], c0[2], c1[0], c1[1], c1[2])
    c0 = _cross3(c1[0], c1[1], c1[2], c2[0], c2[1], c2[2])
    tr = c0[0] + c1[1] + c2[2]
    cos_value = (tr - 1.0) / 2.0
    prec = _PREC2
    if cos_value >= -1.0 + prec:
        if tr <= 3.0 - prec:
            theta = np.arccos(cos_value) if tr >= -1.0 + prec else \
                np.pi - np.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
        else:
            theta = np.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
        a0 = 0.5 * (c1[2] - c2[1])
        a1 = 0.5 * (c2[0] - c0[2])
        a2 = 0.5 * (c0[1] - c1[0])
        n2 = a0 * a0 + a1 * a1 + a2 * a2
        if theta >= prec:
            t = theta / np.sin(theta)
        else:
            t = 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0
        out[0], out[1], out[2] = t * a0, t * a1, t * a2
        return theta
    Rn = np.empty((3, 3))  # near a half-turn
    for k in range(3):
        Rn[k, 0], Rn[k, 1], Rn[k, 2] = c0[k], c1[k], c2[k]
    val = np.empty(3)
    for k in range(3):
        val[k] = 2.0 * Rn[k, k] - tr + 1.0
    i0 = (0 if val[0] >= val[2] else 2) if val[0] >= val[1] else (1 if val[1] >= val[2] else 2)
    axis = np.empty(3)
    theta = _theta_axis(i0, val[i0], Rn, axis)
    for k in range(3):
        out[k] = theta * axis[k]
    return theta


@njit(cache=True, error_model="numpy")
def _jlog3(theta, w, J):
    """Pinocchio's Jlog3 (3, 3) of the rotation vector w of angle theta, into J."""
    st, ct = np.sin(theta), np.cos(theta)
    st_1mct = st / (1.0 - ct)
    if theta < _PREC3:
        alpha = 1.0 / 12.0 + theta * theta / 720.0
        diag = 0.5 * (2.0 - theta * theta / 6.0)
    else:
        alpha = 1.0 / (theta * theta) - st_1mct / (2.0 * theta)
        diag = 0.5 * (theta * st_1mct)
    for r in range(3):
        for c in range(3):
            J[r, c] = alpha * w[r] * w[c]
        J[r, r] += diag
    J[0, 1] -= 0.5 * w[2]
    J[0, 2] += 0.5 * w[1]
    J[1, 0] += 0.5 * w[2]
    J[1, 2] -= 0.5 * w[0]
    J[2, 0] -= 0.5 * w[1]
    J[2, 1] += 0.5 * w[0]


@njit(cache=True, error_model="numpy")
def log6(R, p, out):
    """log6 of the placement (R, p) into out (6,) = [v, w] (Pinocchio's log6)."""
    w = out[3:]
    a0 = 0.5 * (R[2, 1] - R[1, 2])
    a1 = 0.5 * (R[0, 2] - R[2, 0])
    a2 = 0.5 * (R[1, 0] - R[0, 1])
    t2 = a0 * a0 + a1 * a1 + a2 * a2
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    theta = log3(R, w)
    st, ct = np.sin(theta), np.cos(theta)
    if tr >= 3.0 - _PREC2:
        alpha = 1.0 - t2 / 12.0 - t2 * t2 / 720.0
        beta = 1.0 / 12.0 + t2 / 720.0
    else:
        alpha = theta * st / (2.0 * (1.0 - ct))
        beta = 1.0 / (theta * theta) - st / (2.0 * theta * (1.0 - ct))
    wp = _cross3(w[0], w[1], w[2], p[0], p[1], p[2])
    wTp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    for k in range(3):
        out[k] = alpha * p[k] - 0.5 * wp[k] + beta * wTp * w[k]


@njit(cache=True, error_model="numpy")
def jlog6(R, p, J):
    """Pinocchio's Jlog6 (6, 6) of the placement (R, p), into J."""
    w = np.empty(3)
    t = log3(R, w)
    A = np.empty((3, 3))
    _jlog3(t, w, A)
    t2 = t * t
    tinv = 1.0 / t
    t2inv = tinv * tinv
    st, ct = np.sin(t), np.cos(t)
    inv_2_2ct = 1.0 / (2.0 * (1.0 - ct))
    if t < _PREC3:
        beta = 1.0 / 12.0 + t2 / 720.0
        beta_dot_over_theta = 1.0 / 360.0
    else:
        beta = t2inv - st * tinv * inv_2_2ct
        beta_dot_over_theta = -2.0 * t2inv * t2inv + (1.0 + st * tinv) * t2inv * inv_2_2ct
    wTp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    C = np.empty((3, 3))
    for r in range(3):
        v3 = (beta_dot_over_theta * wTp) * w[r] - (t2 * beta_dot_over_theta + 2.0 * beta) * p[r]
        for c in range(3):
            C[r, c] = v3 * w[c] + beta * w[r] * p[c]
        C[r, r] += wTp * beta
    C[0, 1] -= 0.5 * p[2]
    C[0, 2] += 0.5 * p[1]
    C[1, 0] += 0.5 * p[2]
    C[1, 2] -= 0.5 * p[0]
    C[2, 0] -= 0.5 * p[1]
    C[2, 1] += 0.5 * p[0]
    for r in range(3):
        for c in range(3):
            J[r, c] = A[r, c]
            J[r + 3, c + 3] = A[r, c]
            J[r + 3, c] = 0.0
            s = 0.0
            for k in range(3):
                s += C[r, k] * A[k, c]
            J[r, c + 3] = s


@njit(cache=True, error_model="numpy")
def _jexp3(r, J):
    """Pinocchio's Jexp3 (3, 3) of the rotation vector r, into J."""
    n2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    n = np.sqrt(n2)
    n_inv = 1.0 / n
    n2_inv = n_inv * n_inv
    sn, cn = np.sin(n), np.cos(n)
    if n < _PREC3:
        a = 1.0 - n2 / 6.0
        b = -1.0 / 2.0 - n2 / 24.0
        c = 1.0 / 6.0 - n2 / 120.0
    else:
        a = sn * n_inv
        b = -(1.0 - cn) * n2_inv
        c = n2_inv * (1.0 - a)
    for i in range(3):
        for j in range(3):
            J[i, j] = c * r[i] * r[j]
        J[i, i] += a
    J[0, 1] += -b * r[2]
    J[1, 0] += b * r[2]
    J[0, 2] += b * r[1]
    J[2, 0] += -b * r[1]
    J[1, 2] += -b * r[0]
    J[2, 1] += b * r[0]


@njit(cache=True, error_model="numpy")
def _jexp6(nu, J):
    """Pinocchio's Jexp6 (6, 6) of the twist nu = [v, w], into J."""
    v, w = nu[:3], nu[3:]
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    t = np.sqrt(t2)
    tinv = 1.0 / t
    t2inv = tinv * tinv
    st, ct = np.sin(t), np.cos(t)
    inv_2_2ct = 1.0 / (2.0 * (1.0 - ct))
    if t < _PREC3:
        beta = 1.0 / 12.0 + t2 / 720.0
        beta_dot_over_theta = 1.0 / 360.0
    else:
        beta = t2inv - st * tinv * inv_2_2ct
        beta_dot_over_theta = -2.0 * t2inv * t2inv + (1.0 + st * tinv) * t2inv * inv_2_2ct
    A = np.empty((3, 3))
    _jexp3(w, A)
    p = np.empty(3)
    for k in range(3):
        p[k] = A[0, k] * v[0] + A[1, k] * v[1] + A[2, k] * v[2]
    wTp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    C = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            C[r, c] = ((beta_dot_over_theta * wTp) * w[r] * w[c]
                       - (t2 * beta_dot_over_theta + 2.0 * beta) * p[r] * w[c]
                       + beta * w[r] * p[c])
        C[r, r] += wTp * beta
    C[0, 1] -= 0.5 * p[2]
    C[0, 2] += 0.5 * p[1]
    C[1, 0] += 0.5 * p[2]
    C[1, 2] -= 0.5 * p[0]
    C[2, 0] -= 0.5 * p[1]
    C[2, 1] += 0.5 * p[0]
    for r in range(3):
        for c in range(3):
            J[r, c] = A[r, c]
            J[r + 3, c + 3] = A[r, c]
            J[r + 3, c] = 0.0
            s = 0.0
            for k in range(3):
                s += A[r, k] * C[k, c]
            J[r, c + 3] = -s


@njit(cache=True, error_model="numpy")
def _exp6_matrix(nu, R, p):
    """Pinocchio's exp6 of the twist nu = [v, w] as a rotation matrix R and translation p."""
    v, w = nu[:3], nu[3:]
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + _EPS * _EPS
    t = np.sqrt(t2)
    st, ct = np.sin(t), np.cos(t)
    inv_t2 = 1.0 / t2
    if t < _PREC3:
        alpha_wxv = 0.5 - t2 / 24.0
        alpha_v = 1.0 - t2 / 6.0
        alpha_w = 1.0 / 6.0 - t2 / 120.0
        diagonal = 1.0 - t2 / 2.0
    else:
        alpha_wxv = (1.0 - ct) * inv_t2
        alpha_v = st / t
        alpha_w = (1.0 - alpha_v) * inv_t2
        diagonal = ct
    wv = np.empty(3)
    _cross(w, v, wv)
    wTv = w[0] * v[0] + w[1] * v[1] + w[2] * v[2]
    for k in range(3):
        p[k] = alpha_v * v[k] + (alpha_w * wTv) * w[k] + alpha_wxv * wv[k]
        for c in range(3):
            R[k, c] = alpha_wxv * w[k] * w[c]
        R[k, k] += diagonal
    R[0, 1] -= alpha_v * w[2]
    R[1, 0] += alpha_v * w[2]
    R[0, 2] += alpha_v * w[1]
    R[2, 0] -= alpha_v * w[1]
    R[1, 2] -= alpha_v * w[0]
    R[2, 1] += alpha_v * w[0]


# -- the configuration's batch operations: a free flyer in q[:7], vector spaces after ------

@njit(cache=True, error_model="numpy")
def integrate_one(q, dq, out, work):
    """out = q ⊕ dq (Pinocchio's integrate): the free flyer M(q) exp6(dq[:6]), its
    quaternion made the nearest to q's and normalised to first order; q[7:] + dq[6:].
    ``work`` is scratch of 7 entries (not out: q may be out)."""
    _exp6_quat(dq[:6], work[:3], work[3:7])
    x, y, z, w = q[3], q[4], q[5], q[6]
    r = _quat_rotate(x, y, z, w, work[0], work[1], work[2])
    res = _quat_mul(x, y, z, w, work[3], work[4], work[5], work[6])
    sign = -1.0 if res[0] * x + res[1] * y + res[2] * z + res[3] * w < 0.0 else 1.0
    n2 = res[0] * res[0] + res[1] * res[1] + res[2] * res[2] + res[3] * res[3]
    alpha = (3.0 - n2) / 2.0
    for k in range(7, q.shape[0]):
        out[k] = q[k] + dq[k - 1]
    for k in range(3):
        out[k] = r[k] + q[k]
    for k in range(4):
        out[3 + k] = sign * res[k] * alpha


@njit(cache=True, error_model="numpy")
def _relative(q0, q1):
    """M(q0)⁻¹ M(q1): the quaternion conj(quat0) quat1 and the translation
    t = quat0⁻¹ (p1 - p0), tuples (what Pinocchio's difference and dDifference build)."""
    x, y, z, w = q0[3], q0[4], q0[5], q0[6]
    t = _quat_rotate(-x, -y, -z, w, q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2])
    return _quat_mul(-x, -y, -z, w, q1[3], q1[4], q1[5], q1[6]), t


@njit(cache=True, error_model="numpy")
def difference_one(q0, q1, out, work):
    """out = q1 ⊖ q0 (Pinocchio's difference): log6(M(q0)⁻¹ M(q1)) on the free flyer,
    q1[7:] - q0[7:] after; ``work`` scratch of 7 entries."""
    qd, t = _relative(q0, q1)
    for k in range(4):
        work[k] = qd[k]
    for k in range(3):
        work[4 + k] = t[k]
    _log6_quat(work[:4], work[4:7], out[:6])
    for k in range(7, q0.shape[0]):
        out[k - 1] = q1[k] - q0[k]


@njit(cache=True, error_model="numpy")
def integrate(qs, dqs, out):
    """out[i] = qs[i] ⊕ dqs[i] for every node."""
    work = np.empty(7)
    for i in range(qs.shape[0]):
        integrate_one(qs[i], dqs[i], out[i], work)


@njit(cache=True, error_model="numpy")
def difference(q0s, q1s, out):
    """out[i] = q1s[i] ⊖ q0s[i] for every node (q0s of one row: the same q0 for all)."""
    work = np.empty(7)
    one = q0s.shape[0] == 1
    for i in range(q1s.shape[0]):
        difference_one(q0s[0 if one else i], q1s[i], out[i], work)


@njit(cache=True, error_model="numpy")
def _identity_tail(J, nv):
    """J (nv, nv) = diag(J[:6, :6], I): zero the off-diagonal blocks, I after the free flyer."""
    for r in range(nv):
        for c in range(nv):
            if r >= 6 or c >= 6:
                J[r, c] = 1.0 if r == c else 0.0


@njit(cache=True, error_model="numpy")
def dintegrate(qs, dqs, Jq, Jdq):
    """Pinocchio's dIntegrate of q ⊕ dq for every node: Jq[i] with respect to q (the free
    flyer's Ad(exp6(dq)⁻¹)), Jdq[i] with respect to dq (its Jexp6); identity after it."""
    nv = dqs.shape[1]
    R, p = np.empty((3, 3)), np.empty(3)
    for i in range(qs.shape[0]):
        _exp6_matrix(dqs[i, :6], R, p)
        J = Jq[i]
        _identity_tail(J, nv)
        # Ad(M⁻¹) = [[Rᵀ, -Rᵀ [p]x], [0, Rᵀ]]
        px = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
        for r in range(3):
            for c in range(3):
                J[r, c] = R[c, r]
                J[r + 3, c + 3] = R[c, r]
                J[r + 3, c] = 0.0
                J[r, c + 3] = -(R[0, r] * px[0, c] + R[1, r] * px[1, c] + R[2, r] * px[2, c])
        _identity_tail(Jdq[i], nv)
        _jexp6(dqs[i, :6], Jdq[i])


@njit(cache=True, error_model="numpy")
def ddifference1(q0s, q1s, J):
    """Pinocchio's dDifference of q1 ⊖ q0 with respect to q1 for every node: the free
    flyer's Jlog6(M(q0)⁻¹ M(q1)), identity after it (q0s of one row: the same q0)."""
    nv = J.shape[1]
    R, t = np.empty((3, 3)), np.empty(3)
    one = q0s.shape[0] == 1
    for i in range(q1s.shape[0]):
        _identity_tail(J[i], nv)
        qd, tt = _relative(q0s[0 if one else i], q1s[i])
        quat_matrix(np.array(qd), R)
        for k in range(3):
            t[k] = tt[k]
        jlog6(R, t, J[i])


def free_flyer_layout(model: pin.Model) -> bool:
    """True when ``model``'s configuration is a free flyer (joint 1, q[:7], v[:6]) followed
    by joints whose configurations are vector spaces (nq = nv), so that the kernels of this
    module give its integrate and difference; checked against Pinocchio at a few points."""
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
        return False
    if model.joints[1].idx_q != 0 or model.joints[1].idx_v != 0:
        return False
    if any(model.joints[j].nq != model.joints[j].nv for j in range(2, model.njoints)):
        return False
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = pin.integrate(model, pin.neutral(model), rng.uniform(-1.0, 1.0, model.nv))
        dq = rng.uniform(-1.0, 1.0, model.nv)
        out, d, work = np.empty(model.nq), np.empty(model.nv), np.empty(7)
        integrate_one(q, dq, out, work)
        difference_one(q, out, d, work)
        if not (np.allclose(out, pin.integrate(model, q, dq), rtol=0.0, atol=1e-12)
                and np.allclose(d, pin.difference(model, q, out), rtol=0.0, atol=1e-12)):
            return False
    return True
