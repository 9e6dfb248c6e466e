"""The numba kernels against plain numpy reference implementations (tests/reference_sweep.py)
of the backward pass, the box QP and FDDP's expected change."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from ddpkit.solvers import kernels, kkt
from reference_sweep import NumpyBackwardPass as BackwardPass
from reference_sweep import box_qp
from reference_sweep import expected_terms as reference_expected_terms

RTOL = 1e-12
SHAPES = [(5, 4, 1), (30, 14, 7), (20, 12, 4)]


def _spd(rng, n, scale=1.0):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T / n + 0.1 * np.eye(n))


def make_problem(rng, N, ndx, nu):
    """Stacked derivatives of a random, well-scaled LQ problem."""
    Fx = np.eye(ndx) + 0.1 * rng.standard_normal((N, ndx, ndx))
    Fu = 0.3 * rng.standard_normal((N, ndx, nu))
    Lx = rng.standard_normal((N + 1, ndx))
    Lu = rng.standard_normal((N, nu))
    Lxx = np.stack([_spd(rng, ndx) for _ in range(N + 1)])
    Lxu = 0.05 * rng.standard_normal((N, ndx, nu))
    Luu = np.stack([_spd(rng, nu) for _ in range(N)])
    return SimpleNamespace(N=N, ndx=ndx, nu=nu, Fx=Fx, Fu=Fu, Lx=Lx, Lu=Lu, Lxx=Lxx,
                           Lxu=Lxu, Luu=Luu)


def outputs(p):
    return (np.zeros((p.N, p.nu)), np.zeros((p.N, p.nu, p.ndx)), np.zeros((p.N + 1, p.ndx)),
            np.zeros((p.N + 1, p.ndx, p.ndx)), np.zeros((p.N, p.nu)),
            np.zeros((p.N, p.nu, p.nu)))


def run_both(p, mu, reg, gaps, bounds, k0):
    """(BackwardPass after run, its return value, kernel outputs, kernel return tuple)."""
    bp = BackwardPass(p.N, p.ndx, p.nu, reg)
    bp.k[:] = k0
    ok = bp.run(p, mu, gaps, None, bounds)
    k, K, Vx, Vxx, Qu, Quu = out = outputs(p)
    k[:] = k0
    empty = np.empty((0, 0))
    res = kernels.backward_sweep(
        p.Fx, p.Fu, p.Lx, p.Lu, p.Lxx, p.Lxu, p.Luu, mu, reg == "control",
        empty if gaps is None else gaps, gaps is not None,
        empty if bounds is None else bounds[0], empty if bounds is None else bounds[1],
        bounds is not None, k, K, Vx, Vxx, Qu, Quu)
    return bp, ok, out, res


def assert_close(a, b, name):
    """max |a - b| <= RTOL * max |b| (relative to the array's scale)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(np.abs(b).max(initial=0.0), 1e-300)
    err = np.abs(a - b).max(initial=0.0)
    assert err <= RTOL * scale, f"{name}: max error {err:.3e}, scale {scale:.3e}"


def box_bounds(rng, p):
    """Step bounds that clamp a fair share of the controls (the free steps here are O(1))."""
    lower = -rng.uniform(0.02, 0.6, (p.N, p.nu))
    upper = rng.uniform(0.02, 0.6, (p.N, p.nu))
    return lower, upper


# (regularisation, mu): with mu = 0 both modes are the same unregularised sweep.
REGS = [("state", 0.0), ("state", 0.3), ("control", 0.3)]
CASES = [(shape, reg, mu, with_gaps, with_box)
         for shape, (reg, mu), with_gaps, with_box in itertools.product(
             range(len(SHAPES)), REGS, (False, True), (False, True))]


@pytest.mark.parametrize("shape, reg, mu, with_gaps, with_box", CASES)
def test_backward_sweep_matches_numpy(shape, reg, mu, with_gaps, with_box):
    N, ndx, nu = SHAPES[shape]
    rng = np.random.default_rng(1000 * shape + 7 * with_gaps + 3 * with_box + int(10 * mu))
    p = make_problem(rng, N, ndx, nu)
    gaps = 0.1 * rng.standard_normal((N + 1, ndx)) if with_gaps else None
    bounds = box_bounds(rng, p) if with_box else None
    k0 = 0.3 * rng.standard_normal((N, nu)) if with_box else np.zeros((N, nu))
    bp, ok, (k, K, Vx, Vxx, Qu, Quu), (ok_k, failed, d1, d2, active) = run_both(
        p, mu, reg, gaps, bounds, k0)
    assert ok and ok_k and failed == -1 and bp.failed_node == -1
    for name, a, b in (("k", k, bp.k), ("K", K, bp.K), ("Vx", Vx, bp.Vx),
                       ("Vxx", Vxx, bp.Vxx), ("Qu", Qu, bp.Qu), ("Quu", Quu, bp.Quu),
                       ("d1", d1, bp.d1), ("d2", d2, bp.d2)):
        assert_close(a, b, name)
    assert active == bp.active
    if with_box:
        assert 0 < active < N * nu  # the bounds clamp some controls, not all
    else:
        assert active == 0


@pytest.mark.parametrize("shape", range(len(SHAPES)))
@pytest.mark.parametrize("with_box", (False, True))
def test_non_positive_definite_fails_at_the_same_node(shape, with_box):
    N, ndx, nu = SHAPES[shape]
    rng = np.random.default_rng(77 + shape)
    p = make_problem(rng, N, ndx, nu)
    bad = N // 2
    p.Luu[bad] = -100.0 * np.eye(nu)
    bounds = box_bounds(rng, p) if with_box else None
    bp, ok, (k, K, Vx, Vxx, Qu, Quu), (ok_k, failed, d1, d2, active) = run_both(
        p, 0.0, "state", None, bounds, np.zeros((N, nu)))
    assert not ok and not ok_k
    assert failed == bp.failed_node == bad
    above = slice(bad + 1, None)  # the nodes swept before the failure agree too
    for name, a, b in (("k", k, bp.k), ("K", K, bp.K), ("Vx", Vx, bp.Vx),
                       ("Vxx", Vxx, bp.Vxx), ("Qu", Qu, bp.Qu), ("Quu", Quu, bp.Quu)):
        assert_close(a[above], b[above], name)
    assert active == bp.active
    assert not k[: bad + 1].any() and not Vx[: bad + 1].any()  # untouched below


def test_non_finite_gains_fail():
    rng = np.random.default_rng(5)
    p = make_problem(rng, 6, 4, 2)
    p.Lu[3, 0] = np.inf
    bp, ok, _, (ok_k, failed, *_rest) = run_both(p, 0.0, "state", None, None,
                                                  np.zeros((6, 2)))
    assert not ok and not ok_k and failed == bp.failed_node == 3


@pytest.mark.parametrize("shape", range(len(SHAPES)))
@pytest.mark.parametrize("with_box", (False, True))
def test_expected_terms_matches_numpy(shape, with_box):
    N, ndx, nu = SHAPES[shape]
    rng = np.random.default_rng(300 + shape)
    p = make_problem(rng, N, ndx, nu)
    gaps = 0.1 * rng.standard_normal((N + 1, ndx))
    bounds = box_bounds(rng, p) if with_box else None
    bp, ok, _, _ = run_both(p, 0.1, "state", gaps, bounds, np.zeros((N, nu)))
    assert ok
    ref = reference_expected_terms(p, bp.k, bp.K, gaps)
    got = kernels.expected_terms(p.Fx, p.Fu, p.Lx, p.Lu, p.Lxx, p.Lxu, p.Luu, bp.k, bp.K,
                                 gaps)
    assert_close(got[0], ref[0], "d1")
    assert_close(got[1], ref[1], "d2")


@pytest.mark.parametrize("n", (1, 4, 7, 12))
def test_box_qp_matches_numpy(n):
    rng = np.random.default_rng(n)
    for trial in range(20):
        H = _spd(rng, n)
        if trial == 0:
            H = -H  # not positive definite on the free set: both fail
        g = rng.standard_normal(n)
        lb, ub = -rng.uniform(0.05, 1.0, n), rng.uniform(0.05, 1.0, n)
        x0 = rng.standard_normal(n)
        ref = box_qp(H, g, lb, ub, x0=x0)
        x = x0.copy()
        free, idx = np.zeros(n, bool), np.zeros(n, np.int64)
        L, work, vec = np.zeros((n, n)), np.zeros((n, n)), np.zeros((4, n))
        ok, nf = kernels.box_qp(H, g, lb, ub, x, free, idx, L, work, vec)
        assert ok == (ref.L is not None)
        assert_close(x, ref.x, "x")
        if ok:
            assert (free == ref.free).all() and nf == ref.free.sum()
            assert_close(L[:nf, :nf], ref.L, "L")


@pytest.mark.parametrize("with_gaps", (False, True))
def test_sweep_without_bounds_is_the_same_with_none(with_gaps):
    """Bounds None (what the solvers without bounds pass) and the flag use_box False run
    the same code: identical outputs."""
    N, ndx, nu = SHAPES[1]
    rng = np.random.default_rng(5 + with_gaps)
    p = make_problem(rng, N, ndx, nu)
    gaps = 0.1 * rng.standard_normal((N + 1, ndx)) if with_gaps else np.empty((0, 0))
    runs = []
    for bound in (np.empty((0, 0)), None):
        out = outputs(p)
        res = kernels.backward_sweep(p.Fx, p.Fu, p.Lx, p.Lu, p.Lxx, p.Lxu, p.Luu, 0.3, False,
                                     gaps, with_gaps, bound, bound, False, *out)
        runs.append((res, out))
    (res_flag, out_flag), (res_none, out_none) = runs
    assert res_flag == res_none and res_none[0]
    for a, b in zip(out_flag, out_none):
        assert np.array_equal(a, b)


def test_sweep_without_bounds_does_not_compile_the_box_qp():
    """numba prunes the box branch when lower is None: the box QP is not typed (hence not
    compiled) in that specialisation (a fresh, uncached compilation, to see its types)."""
    from numba import njit, types

    fresh = njit(error_model="numpy", nogil=True)(kernels.backward_sweep.py_func)
    N, ndx, nu = 2, 2, 1
    p = make_problem(np.random.default_rng(0), N, ndx, nu)
    empty = np.empty((0, 0))
    fresh(p.Fx, p.Fu, p.Lx, p.Lu, p.Lxx, p.Lxu, p.Luu, 0.0, False, empty, False, None, None,
          False, *outputs(p))
    (cres,) = fresh.overloads.values()
    typed = cres.type_annotation.typemap.values()
    called = {t.dispatcher.py_func.__name__ for t in typed if isinstance(t, types.Dispatcher)}
    assert "cholesky" in called and "box_qp" not in called


def test_warm_up_runs():
    kernels.warm_up()


@pytest.mark.parametrize("N, ndx, nu", [(1, 2, 1), (7, 6, 3), (20, 12, 12)])
def test_adjoint_gradient_without_constraints_matches_numpy(N, ndx, nu):
    rng = np.random.default_rng(N)
    Fx, Fu = rng.normal(size=(N, ndx, ndx)), rng.normal(size=(N, ndx, nu))
    Lx, Lu = rng.normal(size=(N + 1, ndx)), rng.normal(size=(N, nu))
    lam, expected = Lx[N], np.empty((N, nu))
    for t in range(N - 1, -1, -1):  # the adjoint recursion, written plainly
        expected[t] = Lu[t] + Fu[t].T @ lam
        lam = Lx[t] + Fx[t].T @ lam
    out, lams = np.empty((N, nu)), np.empty((N + 1, ndx))
    no_rows = np.zeros((N + 1, 0, ndx)), np.zeros((N, 0, nu)), np.zeros((N + 1, 0))
    kkt.adjoint_gradient(Fx, Fu, Lx, Lu, *no_rows, lams, out)  # as the DDP family calls it
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lams[0], lam, rtol=1e-12, atol=1e-12)
