"""Exact DDP's second-order terms of a free-dynamics Euler node, without differences of
whole nodes.

Exact DDP adds to a node's Q the dynamics' curvature contracted with lam = V'x at the next
node, the Hessian at z = 0 of ``z = (dq, dv, du) -> lam' (f(x ⊕ dx, u + du) ⊖ f(x, u))``.
For the Euler step ``v+ = v + dt a``, ``q+ = q ⊕ dt w`` (w = v+ semi-implicit, v explicit)
of the free dynamics a(q, v, tau) with tau = S u, the pieces are:

- ``a_zz``, the second derivatives of the acceleration (:func:`acceleration_hessians`),
  from those of RNEA at the fixed acceleration (one-sided differences of Pinocchio's
  analytic RNEA derivatives along the configuration: nv + 1 calls a node; the velocity
  Hessian from dM/dq, Hamel's equations) by differentiating RNEA(q, v, a) = tau
  twice; a is linear in tau (a_tt = a_tv = 0). They do not depend on lam, so a whole run
  is done before the backward pass, against 2 (ndx + nu) calc + calc_diff calls of the
  node otherwise. A free body (one rigid body on a free-flyer: M constant) has them in
  closed form, without Pinocchio calls (:func:`free_body_hessians`).
- the weight of a_zz: ``dt lam_v + dt^2 G_eta' lam_q`` (semi-implicit; ``dt lam_v``
  explicit), G_eta = d(q ⊕ eta)/d eta at eta0 = dt w (the identity on Euclidean joints);
- the curvature of the configuration's Lie group, ``E' Gamma(lam_q) E`` with
  E = d(dq, eta)/dz: zero on Euclidean joints; on a free-flyer's SE(3) block, from
  G(dq, eta) = log6(exp6(-eta0) exp6(dq) exp6(eta)) = alpha + D + ½[alpha, D] + O(3)
  (Baker-Campbell-Hausdorff, alpha = Ad(exp6(eta0))^-1 dq, D(eta) =
  log6(exp6(-eta0) exp6(eta))): Gamma_q,eta[i, j] = ½ lam·[Ad^-1 e_i, Jr e_j] and
  Gamma_eta,eta = sym(lam·dJr/deta_j e_i) (the antisymmetric part of D's second
  derivative cancels), Jr = Jexp6(eta0), lam·dJr from Jr's series
  (:func:`~ddpkit.costs.curvature.exp_jacobian_contraction`).

Every piece is linear in lam, so a run's terms are tensors made once a backward pass,
H(lam) = H0 + Σ_k (W lam)_k T_k (:class:`LinearTerms`): the nv acceleration terms, and
on a free-flyer the 6 of Gamma(e_p) (:func:`free_flyer_tensors`), which the compiled
sweep contracts node by node (:func:`ddpkit.solvers.kernels.exact_sweep`).

Models this does not cover (an actuation that depends on x, spherical joints, contact
dynamics, RK4, residuals without curvature) keep the generic differences of
:meth:`ddpkit.ActionModel.second_order_terms`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from ddpkit._jit import njit

from ddpkit.costs.curvature import (exp_jacobian_series, free_flyer_joint, row_times_ad_unit,
                                    series_contraction)

#: Step of the one-sided differences along configurations, near the square root of the
#: machine epsilon, where truncation (O(h)) and rounding (O(eps / h)) errors balance: the
#: contraction then agrees with central differences of whole nodes to about 2e-7 relative
#: (central differences here would give 1e-9 at twice the Pinocchio calls).
H_Q = 4e-8


def free_flyer_block(model: pin.Model) -> int | None:
    """The first velocity index of the model's free-flyer when every other joint is flat,
    -1 when all joints are flat, None otherwise (:func:`free_flyer_joint`)."""
    joint = free_flyer_joint(model)
    if joint is None:
        return None
    return model.idx_vs[joint] if joint else -1


def acceleration_hessians(model: pin.Model, data: pin.Data, qs: np.ndarray, vs: np.ndarray,
                          accelerations: np.ndarray, Fx: np.ndarray, Minvs: np.ndarray,
                          out: np.ndarray, ff: int = -1, euclidean: bool = False) -> None:
    """``out[i]`` (nv, 3 nv, 3 nv): the second derivatives of the free acceleration
    a(q ⊕ dq, v + dv, tau) in (dq, dv, tau) at node i, from its configuration and velocity
    (qs[i], vs[i]), acceleration a, its Jacobian ``Fx[i]`` = da/d(dq, dv) and
    ``Minvs[i]`` = M^-1 (the node's calc_diff), on a model of flat joints and a free-flyer
    at velocity index ``ff`` (-1: none); ``euclidean`` when q ⊕ dq = q + dq. ``data`` is
    scratch.

    Differentiating RNEA(q, v, a(q, v, tau)) = tau twice (M = dRNEA/da, M_,i = dM/dz_i,
    zero along velocities): M a_ij = -(RNEA_ij + M_,i a_j + M_,j a_i) and
    M a_tau_i,q_j = -M_,q_j M^-1 e_i, with RNEA_ij at the fixed a. RNEA_qq, RNEA_qv and
    M_,q come from one-sided differences of Pinocchio's analytic RNEA derivatives along
    each q ⊕ h e_j (:data:`H_Q`; nv + 1 calls a node with the node's own). RNEA's
    velocity terms are Hamel's (Lagrange's in the joint rates, plus the free-flyer's body
    twist's Lie bracket), whose Hessian RNEA_vv[k, a, b] = dM_ka/dq_b + dM_kb/dq_a - dM_ab/dq_k
    - [ad(e_a)' (M e_b) + ad(e_b)' (M e_a)]_k (the bracket on the free-flyer's rows and
    columns only) needs no further call."""
    n, nv = qs.shape[0], model.nv
    plus = np.empty((nv, nv, 3 * nv))
    base = np.empty((nv, 3 * nv))
    derivatives, integrate = pin.computeRNEADerivatives, pin.integrate
    steps = H_Q * np.eye(nv)
    for i in range(n):
        q, v, a = qs[i], vs[i], accelerations[i]
        _put_row(base, *derivatives(model, data, q, v, a))
        q_plus = q + steps if euclidean else [integrate(model, q, step) for step in steps]
        for j in range(nv):
            _put_row(plus[j], *derivatives(model, data, q_plus[j], v, a))
        _assemble(plus, base, Fx[i], Minvs[i], H_Q, ff, out[i])


def is_free_body(model: pin.Model) -> bool:
    """Whether ``model`` is one rigid body on a free-flyer (joint 1, its only joint)."""
    return model.njoints == 2 and model.joints[1].shortname() == "JointModelFreeFlyer"


def free_body_hessians(model: pin.Model, Fx: np.ndarray, Minv: np.ndarray,
                       out: np.ndarray, cache: dict | None = None) -> None:
    """:func:`acceleration_hessians` of a free body (:func:`is_free_body`) in closed form,
    without Pinocchio calls: ``out[i]`` (6, 18, 18) from the nodes' da/d(dq, dv) ``Fx``
    (n, 6, 12) and M^-1 = (I + diag(armature))^-1 (6, 6), constant.

    With I the body's spatial inertia, a = M^-1 (tau - I a_g(q) - v ×* (I v)), a_g the
    gravity as a body acceleration: a_g(q ⊕ dq) = exp(-ad dq) a_g, so
    d a_g = -ad(dq) a_g and d² a_g/dq_i dq_j = ½ (ad(e_i) C_j + ad(e_j) C_i) with
    C_j = ad(e_j) a_g = B^-1 Fx[:, j] (B = M^-1 I, Fx_q = -B ad(a_g)); the velocity term
    is quadratic, a_vv[:, a, b] = -M^-1 (e_a ×* I e_b + e_b ×* I e_a); M is constant, so
    every other block is zero. ``cache`` (a dict) keeps the constants between calls
    with the same M^-1."""
    cache = {} if cache is None else cache
    if "Minv" not in cache or not np.array_equal(cache["Minv"], Minv):
        inertia = np.array(model.inertias[1].matrix())
        B = Minv @ inertia
        cache.update(Minv=Minv.copy(), B=B, Binv=np.linalg.inv(B),
                     Avv=_velocity_hessian(Minv, inertia))
    _free_body(Fx, cache["B"], cache["Binv"], cache["Avv"], out)


def _velocity_hessian(Minv: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """(6, 6, 6): -M^-1 (e_a ×* I e_b + e_b ×* I e_a) over (a, b)."""
    def cross_dual(v, f):  # v ×* f = [w × f_v, w × f_w + v_v × f_v]
        return np.concatenate([np.cross(v[3:], f[:3]),
                               np.cross(v[3:], f[3:]) + np.cross(v[:3], f[:3])])
    e = np.eye(6)
    b = np.array([[cross_dual(e[a], inertia[:, c]) + cross_dual(e[c], inertia[:, a])
                   for c in range(6)] for a in range(6)])  # (a, b, k)
    return -np.einsum("kl,abl->kab", Minv, b)


@njit(cache=True, error_model="numpy")
def _free_body(Fx, B, Binv, Avv, out):
    """out[i] from Fx[i], B = M^-1 I, its inverse and the velocity block Avv (see
    :func:`free_body_hessians`)."""
    C = np.empty((6, 6))
    S = np.empty(6)
    unit = np.eye(6)
    D = np.empty((6, 6, 6))  # D[:, i, j] = ad(e_i) C_j
    for n in range(Fx.shape[0]):
        A = out[n]
        A[:] = 0.0
        for r in range(6):
            for j in range(6):
                acc = 0.0
                for t in range(6):
                    acc += Binv[r, t] * Fx[n, t, j]
                C[r, j] = acc
        for i in range(6):
            for j in range(6):
                _bracket(unit, C, 0, i, j, S)
                for r in range(6):
                    D[r, i, j] = S[r]
        for k in range(6):
            for i in range(6):
                for j in range(6):
                    acc = 0.0
                    for r in range(6):
                        acc += B[k, r] * (D[r, i, j] + D[r, j, i])
                    A[k, i, j] = -0.5 * acc
                    A[k, 6 + i, 6 + j] = Avv[k, i, j]


@njit(cache=True, error_model="numpy")
def _put_row(row, dtau_dq, dtau_dv, M):
    """row (nv, 3 nv) = [dtau_dq, dtau_dv, M]."""
    nv = M.shape[0]
    for r in range(nv):
        for c in range(nv):
            row[r, c] = dtau_dq[r, c]
            row[r, nv + c] = dtau_dv[r, c]
            row[r, 2 * nv + c] = M[r, c]


@njit(cache=True, error_model="numpy")
def _assemble(plus, base, Fx, Minv, h, ff, A):
    """A (nv, 3nv, 3nv) from RNEA's derivatives [dtau_dq, dtau_dv, M] at q ⊕ h e_j
    (plus[j]) and at the node (base), and a's Jacobian Fx and M^-1 there, the
    free-flyer at velocity index ``ff`` (-1: none) (see :func:`acceleration_hessians`).
    The configuration block of RNEA's Hessian is symmetrised: its antisymmetric part is
    the chart's (d Jintegrate at 0 is -½ ad)."""
    nv = Minv.shape[0]
    nx = 2 * nv
    R = np.zeros((nv, nx, nx))  # RNEA's second derivatives at the fixed a, then B
    dM = np.empty((nv, nv, nv))  # dM[:, :, j] = dM/dq_j
    for k in range(nv):
        for j in range(nv):
            for c in range(3 * nv):
                d = (plus[j, k, c] - base[k, c]) / h
                if c < nv:
                    R[k, c, j] += 0.5 * d
                    R[k, j, c] += 0.5 * d
                elif c < nx:
                    R[k, c, j] = d
                    R[k, j, c] = d
                else:
                    dM[k, c - nx, j] = d
    for k in range(nv):  # Hamel's velocity Hessian
        for a in range(nv):
            for b in range(nv):
                R[k, nv + a, nv + b] = dM[k, a, b] + dM[k, b, a] - dM[a, b, k]
    if ff >= 0:
        m, col = np.empty(6), np.empty(6)
        for a in range(6):
            for b in range(nv):
                for r in range(6):
                    m[r] = base[ff + r, nx + b]
                row_times_ad_unit(m, a, col)  # ad(e_a)' (M e_b)
                for r in range(6):
                    R[ff + r, nv + ff + a, nv + b] -= col[r]
                    R[ff + r, nv + b, nv + ff + a] -= col[r]
    # B_ij = R_ij + M_,i a_j + M_,j a_i (M_,i zero along velocities); loops ordered so
    # that the innermost runs along contiguous rows
    P = np.zeros((nv, nv, nx))  # P[k, i, j] = Σ_l dM[k, l, i] Fx[l, j]
    for k in range(nv):
        for i in range(nv):
            for l in range(nv):
                c = dM[k, l, i]
                for j in range(nx):
                    P[k, i, j] += c * Fx[l, j]
    for k in range(nv):
        for i in range(nv):
            for j in range(nx):
                R[k, i, j] += P[k, i, j]
                R[k, j, i] += P[k, i, j]
    A[:] = 0.0
    for k in range(nv):
        for l in range(nv):
            c = Minv[k, l]
            for i in range(nx):
                for j in range(nx):
                    A[k, i, j] -= c * R[l, i, j]
    # a_tau_i,q_j = -(M^-1 dM/dq_j M^-1)[:, i]
    T = np.empty((nv, nv))
    for j in range(nv):
        for k in range(nv):
            for i in range(nv):
                acc = 0.0
                for l in range(nv):
                    acc += dM[k, l, j] * Minv[l, i]
                T[k, i] = acc
        for k in range(nv):
            for i in range(nv):
                acc = 0.0
                for l in range(nv):
                    acc += Minv[k, l] * T[l, i]
                A[k, nx + i, j] = -acc
                A[k, j, nx + i] = -acc


@njit(cache=True, error_model="numpy")
def control_hessians(A, S, out):
    """``out`` (n, nv, 2nv + nu, 2nv + nu): the (dq, dv, du) second derivatives of
    a(q, v, S u) from ``A`` (n, nv, 3nv, 3nv) over (dq, dv, tau): the x block as it is,
    the (u, x) block S' A_tau,x and its mirror, a zero (u, u) block (a is linear in tau)."""
    n, nv, nu = A.shape[0], A.shape[1], S.shape[1]
    nx = 2 * nv
    for i in range(n):
        for k in range(nv):
            for a in range(nx):
                for b in range(nx):
                    out[i, k, a, b] = A[i, k, a, b]
            for u in range(nu):
                for b in range(nx):
                    acc = 0.0
                    for t in range(nv):
                        acc += S[t, u] * A[i, k, nx + t, b]
                    out[i, k, nx + u, b] = acc
                    out[i, k, b, nx + u] = acc
                for w in range(nu):
                    out[i, k, nx + u, nx + w] = 0.0


@njit(cache=True, error_model="numpy")
def free_flyer_tensors(Fx, Fu, Jq, Jdq, etas, dt, semi, ff, W, T):
    """The Euler chain of free-flyer nodes in the form linear in lam,
    H(lam) = Σ_k (W lam)_k T_k (see the module docstring): on entry T[:, :nv] holds the
    acceleration's second derivatives a_zz (n, nv, nz, nz); written are W (n, nv + 6, 2nv),
    its first nv rows the weights of a_zz (dt lam_v, plus dt² Jdq' lam_q semi-implicit),
    its last 6 selecting lam's free-flyer block, and T[:, nv + p] = E' Gamma(e_p) E, the
    Lie group's curvature along each of them. Fx (n, nv, 2nv), Fu (n, nv, nu) da/dx,
    da/du; ``ff`` the free-flyer's first velocity index, Jq = d(q ⊕ eta)/dq and
    Jdq = d/deta at the steps eta0 = etas[i] (n, nv); ``semi`` the semi-implicit step."""
    n, nv, nz = Fx.shape[0], Fx.shape[1], T.shape[2]
    nu = nz - 2 * nv
    E = np.zeros((12, nz))  # d(dq, eta)/dz on the free-flyer block
    G = np.zeros((6, 12, 12))  # Gamma(e_p)
    CE, SE = np.empty((6, nz)), np.empty((6, nz))
    Y = np.empty((6, 6))
    unit = np.zeros(6)
    br = np.empty(6)
    for i in range(n):
        W[i] = 0.0
        for k in range(nv):
            W[i, k, nv + k] = dt
            if semi:
                for r in range(nv):
                    W[i, k, r] = dt * dt * Jdq[i, r, k]
        for p in range(6):
            W[i, nv + p, ff + p] = 1.0
        E[:] = 0.0
        for r in range(6):  # dq rows select z; eta rows dt (dv + dt da)
            E[r, ff + r] = 1.0
            E[6 + r, nv + ff + r] = dt
            if semi:
                for c in range(2 * nv):
                    E[6 + r, c] += dt * dt * Fx[i, ff + r, c]
                for c in range(nu):
                    E[6 + r, 2 * nv + c] += dt * dt * Fu[i, ff + r, c]
        eta0 = etas[i, ff:ff + 6].copy()
        G[:] = 0.0
        for a in range(6):
            for b in range(6):
                # ½ [Ad^-1 e_a, Jr e_b], Ad^-1 e_a = Jq[:, a], Jr e_b = Jdq[:, b]
                _bracket(Jq[i], Jdq[i], ff, ff + a, ff + b, br)
                for p in range(6):
                    G[p, a, 6 + b] += 0.5 * br[p]
                    G[p, 6 + b, a] += 0.5 * br[p]
        A, Q = exp_jacobian_series(eta0)
        for p in range(6):
            unit[:] = 0.0
            unit[p] = 1.0
            series_contraction(A, Q, unit, Y)
            for a in range(6):
                for b in range(6):
                    G[p, 6 + a, 6 + b] = 0.5 * (Y[a, b] + Y[b, a])
        for p in range(6):  # E' G E = Sel' C Ee + (Sel' C Ee)' + Ee' S Ee, G = [[0, C], [C', S]]
            Tp = T[i, nv + p]
            Tp[:] = 0.0
            for a in range(6):
                for b in range(nz):
                    ce = 0.0
                    se = 0.0
                    for c in range(6):
                        ce += G[p, a, 6 + c] * E[6 + c, b]
                        se += G[p, 6 + a, 6 + c] * E[6 + c, b]
                    CE[a, b] = ce
                    SE[a, b] = se
            for a in range(6):
                for b in range(nz):
                    Tp[ff + a, b] += CE[a, b]
                    Tp[b, ff + a] += CE[a, b]
            for r in range(6):
                for a in range(nz):
                    e = E[6 + r, a]
                    if e != 0.0:
                        for b in range(nz):
                            Tp[a, b] += e * SE[r, b]


@njit(cache=True, error_model="numpy")
def _bracket(X, Y, o, i, j, out):
    """out = [x, y] for the twists x = X[o:o+6, i], y = Y[o:o+6, j] ([linear; angular]):
    [x, y] = (wx × vy + vx × wy, wx × wy)."""
    vx0, vx1, vx2, wx0, wx1, wx2 = X[o, i], X[o + 1, i], X[o + 2, i], X[o + 3, i], \
        X[o + 4, i], X[o + 5, i]
    vy0, vy1, vy2, wy0, wy1, wy2 = Y[o, j], Y[o + 1, j], Y[o + 2, j], Y[o + 3, j], \
        Y[o + 4, j], Y[o + 5, j]
    out[3] = wx1 * wy2 - wx2 * wy1
    out[4] = wx2 * wy0 - wx0 * wy2
    out[5] = wx0 * wy1 - wx1 * wy0
    out[0] = wx1 * vy2 - wx2 * vy1 + vx1 * wy2 - vx2 * wy1
    out[1] = wx2 * vy0 - wx0 * vy2 + vx2 * wy0 - vx0 * wy2
    out[2] = wx0 * vy1 - wx1 * vy0 + vx0 * wy1 - vx1 * wy0


def euler_terms(integrator, stack, xs: np.ndarray, us: np.ndarray | None):
    """Exact DDP's terms of the nodes of an Euler integrator's ``stack`` at (xs, us) (us
    None: a terminal node), after calc_diff there, as ``terms(i, lam) -> (Hxx, Hux,
    Huu)`` (see :meth:`ddpkit.ActionModel.second_order_batch`), a :class:`LinearTerms`;
    None when the node is not free dynamics of a linear actuation on joints this module
    covers, or its cost sum has a residual without curvature.

    Armature (M + diag(armature)) a = tau - b adds a term linear in a to RNEA, so the
    second derivatives of RNEA and M are unchanged and M^-1 is the node's
    (M + diag(armature))^-1."""
    from ddpkit.multibody.free_fwd import FreeFwdDynamics  # imports this module's layer
    diff, dstack = integrator.differential, stack.differential
    if type(diff) is not FreeFwdDynamics:
        return None
    actuation, costs = diff.actuation, diff.costs
    S = actuation.constant_dtau_du
    if S is None or actuation.depends_on_x:
        return None
    ff = free_flyer_block(diff.pin_model)
    if ff is None or (costs is not None and not (costs.exact_hessian or costs.has_curvature)):
        return None
    n, ndx, nq = xs.shape[0], integrator.state.ndx, integrator.state.nq
    running = us is not None
    nz = ndx + (integrator.nu if running else 0)
    work = _workspace(stack, diff.pin_model, n, nz, ff)
    Hc = work["Hc"]
    Hc[:] = 0.0
    if costs is not None and not costs.exact_hessian:
        costs.curvature_batch(dstack.costs, xs, us, Hc)
        if running:
            Hc *= integrator.dt
    if not running:
        return LinearTerms(Hc, ndx)
    T = work["T"]
    S = np.ascontiguousarray(S, dtype=float)
    # tau = u on every joint without a free-flyer (a fixed arm): T is A itself
    direct = ff < 0 and S.shape == (diff.nv, diff.nv) and np.array_equal(S, np.eye(diff.nv))
    A = T if direct else work["A"]
    if is_free_body(diff.pin_model):
        free_body_hessians(diff.pin_model, dstack.Fx, dstack.Minv[0], A, work["free_body"])
    else:
        acceleration_hessians(diff.pin_model, work["data"], xs[:, :nq], xs[:, nq:],
                              dstack.xout, dstack.Fx, dstack.Minv, A, ff,
                              integrator.state.configuration_euclidean)
    if not direct:
        control_hessians(A, S, T)
    dt, semi, nv = integrator.dt, integrator.semi_implicit, diff.nv
    W = work["W"]
    if ff < 0:  # lam' f_zz = Σ_k w_k a_zz[k], w = dt lam_v (+ dt² lam_q)
        W[:] = 0.0
        W[:, :, nv:] = dt * np.eye(nv)
        if semi:
            W[:, :, :nv] = dt * dt * np.eye(nv)
    else:
        free_flyer_tensors(dstack.Fx, dstack.Fu, stack.Jq, stack.Jdq, stack.dx, dt, semi, ff,
                           W, T)
    return LinearTerms(Hc, ndx, W, T)


class LinearTerms:
    """Exact DDP's terms of a run's nodes when they are linear in lam,
    H_i(lam) = H0[i] + Σ_k (W[i] lam)_k T[i, k] (H0 (n, nz, nz), W (n, nk, ndx),
    T (n, nk, nz, nz), nk = nv, plus 6 with a free-flyer; a terminal run has H0 alone): called as ``terms(i, lam)``, or
    swept whole by :func:`ddpkit.solvers.kernels.exact_sweep` (``linear``)."""

    def __init__(self, H0: np.ndarray, ndx: int, W: np.ndarray | None = None,
                 T: np.ndarray | None = None) -> None:
        self.linear, self.ndx = (H0, W, T), ndx

    def __call__(self, i: int, lam: np.ndarray | None):
        H0, W, T = self.linear
        ndx = self.ndx
        if W is None:
            return H0[i][:ndx, :ndx], None, None
        H = H0[i] + np.tensordot(W[i] @ lam, T[i], axes=1)
        return H[:ndx, :ndx], H[ndx:, :ndx], H[ndx:, ndx:]


def _workspace(stack, model: pin.Model, n: int, nz: int, ff: int) -> dict:
    """The stack's scratch arrays of these terms (made once) and a Pinocchio workspace:
    nv terms of the acceleration, and 6 of the Lie group with a free-flyer."""
    work = stack.__dict__.get("second_order")
    nv = model.nv
    nk = nv + (6 if ff >= 0 else 0)
    if work is None or work["T"].shape != (n, nk, nz, nz):
        work = stack.second_order = dict(
            Hc=np.zeros((n, nz, nz)), A=np.zeros((n, nv, 3 * nv, 3 * nv)),
            T=np.zeros((n, nk, nz, nz)), W=np.zeros((n, nk, 2 * nv)),
            data=model.createData(), free_body={})
    return work
