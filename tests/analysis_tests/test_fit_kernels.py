"""analysis.fit_kernels: the compiled objective, gradient, Hessian and LM iteration equal the NumPy
reference of analysis.fit.Solver (evaluate_reference, lm_reference) bit for bit; the run's speed is
bench/analyze.py's."""
import math
import types

import numpy as np
import pytest

from experiment.psychometric import FAMILIES

from analysis import fit as P
from analysis import fit_kernels as FK
from analysis.bootstrap import extra_starts, refit
from analysis.fit import FitOptions, Solver, fit

LEVELS0 = np.array([0, 3, 6, 9, 12, 15, 18], float)


def _libm_numpy() -> bool:
    """Whether NumPy's exp and log here are the C library's, as the kernels' are (not so where NumPy
    brings its own AVX-512 loops)."""
    x = np.random.default_rng(0).normal(0, 20, 2000)
    return all(np.exp(x) == [math.exp(v) for v in x]) and all(np.log(np.abs(x)) == [math.log(abs(v)) for v in x])


def _libm(f, edge):
    """A NumPy-like function that applies the C library's ``f`` element by element; ``edge(v)`` gives
    the value where ``math`` raises (log 0, exp overflow), as the kernels' ``math`` calls give it."""
    def g(x):
        a = np.asarray(x, float)
        out = np.empty(a.shape)
        for i, v in enumerate(a.flat):
            try:
                out.flat[i] = f(v)
            except (ValueError, OverflowError):
                out.flat[i] = edge(v)
        return out
    return g


_LOG_EDGE = lambda v: -math.inf if v == 0 else math.nan         # noqa: E731
#: NumPy with the C library's exp, log, log1p and expm1: what the reference computes under it is what
#: the kernels compute on any machine, so an iteration that sits on the edge of its stopping test does
#: not stop one step apart (NumPy's AVX-512 exp and log differ from glibc's in the last bit).
LIBM_NP = types.ModuleType("numpy_with_libm")
LIBM_NP.__dict__.update(np.__dict__)
LIBM_NP.exp = _libm(math.exp, lambda v: math.inf)
LIBM_NP.expm1 = _libm(math.expm1, lambda v: math.inf)
LIBM_NP.log = _libm(math.log, _LOG_EDGE)
LIBM_NP.log1p = _libm(math.log1p, lambda v: _LOG_EDGE(v + 1.0))


@pytest.fixture(autouse=True)
def _reference_on_libm(monkeypatch):
    """Where NumPy's exp and log are not the C library's, the reference (and the Solver around the
    kernels) runs on :data:`LIBM_NP`, so that the two must still agree bit for bit."""
    if not _libm_numpy():
        monkeypatch.setattr(P, "np", LIBM_NP)


def assert_same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.array_equal(a, b, equal_nan=True), np.nanmax(np.abs(a - b))


def _problem(family, options, L, seed, B=60):
    """A solver, counts (B, L) with 11 trials a level, and points from its starts, spread and some far out."""
    rng = np.random.default_rng(seed)
    x = LEVELS0 if L == 7 else np.arange(L) * 2.0 + (0 if family == "weibull" else -3.0)
    x = x if family == "weibull" else x - 2.0
    m = Solver(x, FitOptions(family=family, **options))
    N = np.full((B, L), 11.0)
    K = np.minimum(rng.integers(0, 12, (B, L)), N).astype(float)
    K[0] = 0.0                                      # every answer "no": one term of each level is masked
    th = m.starts(K[1], N[1])
    th = th[rng.integers(0, len(th), B)] + rng.normal(0, 1.0, (B, 4))
    th[:6] *= 25.0                                 # far in the tails: overflow and underflow paths
    return m, np.clip(th, m.lo - 3, m.hi + 3), K, N


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("options", [{}, {"gamma": 0.0}, {"lam": 0.02, "slope_prior": None},
                                     {"gamma_prior": (1, 1), "lam_prior": (1, 1)}, {"width_prior": None},
                                     {"width_prior": (0.5, 2.0), "slope_prior": None}])
@pytest.mark.parametrize("L", [7, 10])             # 10 levels: NumPy's pairwise sum runs eight sums
def test_objective_gradient_hessian_and_iteration_equal_the_reference(family, options, L):
    m, th, K, N = _problem(family, options, L, seed=L)
    obj, g, H = m.evaluate(th, K, N)
    r_obj, r_g, r_H = m.evaluate_reference(th, K, N)
    for a, b in ((obj, r_obj), (g, r_g), (H, r_H)):
        assert_same(a, b)
    obj, g, H = m.evaluate(th, K, N, need_fisher=False)     # the objective as it is: NaN or inf kept
    r_obj, r_g, _ = m.evaluate_reference(th, K, N, need_fisher=False)
    assert H is None
    assert_same(obj, r_obj)
    assert_same(g, r_g)
    assert_same(m.objective(th, K, N), r_obj)
    with np.errstate(invalid="ignore"):                     # the reference subtracts inf from inf
        ref_lm = m.lm_reference(th, K, N)
    for a, b in zip(m.lm(th, K, N), ref_lm):
        assert_same(a, b)


def test_a_bootstrap_refit_equals_the_reference_and_refits_each_data_set_once():
    x, n = LEVELS0[1:], np.full(6, 11.0)
    f = fit(x, [1, 2, 5, 8, 10, 11], n)
    rng = np.random.default_rng(2)
    K = rng.binomial(11, f.psi(x), (150, 6)).astype(float)
    K[100:] = K[:50]                                # 50 data sets drawn twice
    m = Solver(f.x, f.options)
    ex = extra_starts(m, f)
    th, obj, conv = refit(m, f.theta, K, f.n, ex)
    starts = np.concatenate([np.broadcast_to(s, (150, 4)) for s in (f.theta, *ex)])
    rt, ro, rc = m.lm_reference(starts, np.tile(K, (4, 1)), np.broadcast_to(f.n, (600, 6)))
    best = np.argmin(ro.reshape(4, 150), axis=0)
    pick = best * 150 + np.arange(150)
    done = rc[pick]                                 # rows the polish leaves alone
    assert done.mean() > 0.9
    assert_same(th[done], rt[pick][done])
    assert_same(obj[done], ro[pick][done])
    assert np.array_equal(th[100:], th[:50]) and np.array_equal(conv[100:], conv[:50])


def test_a_singular_system_sends_the_whole_iteration_to_the_diagonal_step():
    """numpy.linalg.solve raises for a batch with one singular matrix, and the reference then takes
    −g / diag(A) for every row; the kernel does the same, and otherwise takes LAPACK's solution."""
    m = Solver(LEVELS0, FitOptions())
    rng = np.random.default_rng(3)
    theta = np.clip(rng.normal(0, 1, (3, 4)), m.lo, m.hi)
    g = rng.normal(0, 1, (3, 4))
    H = np.stack([np.eye(4) * 5 + 0.1, np.eye(4) * 3, -2.0 * np.eye(4)])
    mu = np.array([1e-3, 1e-3, 1.0])                # row 2: A = H + 1·max(|H_ii|, 1)·I = 0
    out = [np.empty((3, 4)) for _ in range(3)]
    idx = np.empty(3, np.int64)
    for rows in (2, 3):
        done = np.arange(3) >= rows
        n = FK.lm_prepare(theta, g, H, mu, done, m.lo, m.hi, m.free, idx, *out, np.empty((3, 2)))
        gg, step = out[0][:n], out[1][:n]
        A = H[:n] + (mu[:n, None] * np.maximum(np.abs(np.einsum("bii->bi", H[:n])), 1.0))[:, :, None] * np.eye(4)
        if rows == 2:
            assert np.array_equal(step, -np.linalg.solve(A, gg[:, :, None])[:, :, 0])
        else:
            with pytest.raises(np.linalg.LinAlgError):
                np.linalg.solve(A, gg[:, :, None])
            assert np.array_equal(step, -gg / np.maximum(np.einsum("bii->bi", A), 1e-12))


def test_helpers_follow_numpy():
    rng = np.random.default_rng(4)
    for n in range(1, 20):
        a = rng.normal(0, 1, n) * 10.0 ** rng.integers(-8, 8, n)
        assert FK.pairwise_sum(a, n) == np.sum(a)
    x = np.concatenate([rng.normal(0, 30, 400), [0.0, -0.0, 1e-7, -1e-7, 80.0, -80.0, np.inf, -np.inf]])
    y = np.concatenate([rng.normal(0, 30, 400), [0.0, 1e-9, -90.0, 90.0, -1e-9, 1e-9, 0.0, 3.0]])
    assert np.array_equal([FK.logaddexp(a, b) for a, b in zip(x, y)], np.logaddexp(x, y))
