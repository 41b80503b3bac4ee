"""Compiled kernels of :class:`analysis.fit.Solver` (numba): the objective of equation 3 with its
gradient and exact Hessian, and the vectorised Levenberg–Marquardt iteration.

They are the fast twins of :meth:`analysis.fit.Solver.evaluate_reference` and
:meth:`analysis.fit.Solver.lm_reference`, the plain NumPy versions, and compute the same
numbers the same way: every value of the reference is formed here by the same operations in
the same order (``np.where`` branches as ``if``, sums over the levels in NumPy's order,
:func:`pairwise_sum`), and each damped Newton system is solved by LAPACK's ``dgesv``, as
``numpy.linalg.solve`` does (NumPy calls its own OpenBLAS, the kernels SciPy's, both 0.3.30
today); a singular system anywhere in an iteration sends every row of it to the diagonal
step, as the reference's batched solve (which raises for the whole batch) does.  The one
function the kernels leave to NumPy is tanh (in the logistic ``expit`` that maps γ and λ):
NumPy has its own vectorised tanh, which differs from the C library's in the last bit, so
the caller computes it with NumPy (:func:`tanh_arguments`, and ``np.tanh`` between the two
halves of an iteration).  exp, log, log1p and expm1 are the C library's in both (the width
prior's cos and sin too: the reference takes them from ``math``, row by row).

So on x86-64 with AVX2, glibc, NumPy 2.3 and SciPy 1.17 wheels the kernels equal the
reference bit for bit; where NumPy brings its own exp or log (its AVX-512 loops) or the two
OpenBLAS builds differ, the last bits may differ, and an iteration whose stopping test sits
on the edge may stop one step earlier or later.  ``tests/analysis_tests/test_fit_kernels.py``
holds them equal bit for bit on either machine: where NumPy's exp and log are its own, it
runs the reference on the C library's.

Why faster: the reference spends its time in NumPy's per-call overhead (a point fit's 32
starts are arrays of 32 rows) and in values it computes and then masks away (``np.where``)
or computes twice (the gradient's ratios again in the Hessian); here each row's levels are
one loop, a masked value is not computed, and the gradient and Hessian of a trial point are
only formed when the point is accepted and its row goes on (what the reference computes for
a rejected step or a row that stops is never read).  Numba compiles them once
(``cache=True``, into ``__pycache__``).
"""
from __future__ import annotations

import math

import llvmlite.binding as llvm
import numpy as np
from numba import njit, types
from numba.extending import get_cython_function_address

#: The families of :data:`experiment.psychometric.FAMILIES` as the kernels number them.
FAMILY_CODES = {"weibull": 0, "gumbel": 1, "logistic": 2}
_LOG2 = 0.693147180559945309417232121458176568    # NPY_LOGE2: numpy's logaddexp(x, x) = x + log 2

# LAPACK's dgesv (SciPy's Cython export), called by name so that the compiled kernels can be cached.
llvm.add_symbol("analysis_fit_kernels_dgesv", get_cython_function_address("scipy.linalg.cython_lapack", "dgesv"))
_INTP, _DBLP = types.CPointer(types.intc), types.CPointer(types.float64)
_dgesv = types.ExternalFunction("analysis_fit_kernels_dgesv",
                                types.void(_INTP, _INTP, _DBLP, _INTP, _INTP, _DBLP, _INTP, _INTP))

# Slots of a row's state (_row_obj fills it, _row_grad reads it).
_LG, _DG, _LL, _DL, _LC, _EU, _EMU, _EV, _EMV, _GP1, _GP2, _GP3, _HP1, _HP2, _HP3, _B = range(16)
# Rows of the per-level buffer: w, z, log F, log S, log f, log ψ, log(1 − ψ), then the summed terms.
_W, _Z, _LF, _LS, _LFD, _LPSI, _LQ = range(7)
_NLEVEL = 7
_NBUF = _NLEVEL + 25


@njit(cache=True, fastmath=False, error_model="numpy")
def logaddexp(x, y):
    """``numpy.logaddexp`` of two floats by NumPy's own formula (``npy_logaddexp``).

    Where one argument is more than 60 above the other and at least 1e-6 in size the result is
    that argument, as the formula gives it: the term it adds, log1p(exp(−60)) < 1e-26, is below
    half its last bit, so the sum rounds back to it; exp and log1p are not called."""
    if x == y:
        return x + _LOG2
    d = x - y
    if d > 0:
        if d > 60.0 and abs(x) >= 1e-6:
            return x
        return x + math.log1p(math.exp(-d))
    if d <= 0:
        if d < -60.0 and abs(y) >= 1e-6:
            return y
        return y + math.log1p(math.exp(d))
    return d


@njit(cache=True, fastmath=False, error_model="numpy")
def _log_expit_pair(u):
    """(log expit(u), log expit(−u)) = (−logaddexp(0, −u), −logaddexp(0, u)) as :func:`logaddexp` forms
    them; both branches of both take log1p(exp(−|u|)), computed once here."""
    if u == 0.0:
        return -(0.0 + _LOG2), -(0.0 + _LOG2)
    if u > 0:
        t = math.log1p(math.exp(-u))
        return -(0.0 + t), -(u + t)
    if u < 0:
        t = math.log1p(math.exp(u))
        return -(-u + t), -(0.0 + t)
    return -logaddexp(0.0, -u), -logaddexp(0.0, u)       # NaN


@njit(cache=True, fastmath=False, error_model="numpy")
def pairwise_sum(a, n):
    """``numpy.sum`` of the first ``n`` entries of ``a`` in NumPy's order: its pairwise sum, a plain
    loop below 8 entries and eight running sums up to 128 (a fit never has more levels)."""
    if n < 8:
        s = -0.0
        for i in range(n):
            s += a[i]
        return s
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    m = n - n % 8
    while i < m:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        s += a[i]
        i += 1
    return s


@njit(cache=True, fastmath=False, error_model="numpy")
def _tanh_args(theta, r, T, a):
    """The arguments of tanh in expit(u) and expit(v) of ``theta[r]``, into ``T[a]``.  expit(−u) needs
    tanh(−u/2) = −tanh(u/2): 0.5·(−u) is −(0.5·u) exactly, and NumPy's tanh is exactly odd."""
    T[a, 0] = 0.5 * theta[r, 2]
    T[a, 1] = 0.5 * theta[r, 3]


@njit(cache=True, fastmath=False, error_model="numpy")
def _fill_tanh_args(theta, T):
    for r in range(theta.shape[0]):
        _tanh_args(theta, r, T, r)


def tanh_arguments(theta):
    """NumPy's tanh of the arguments that expit needs for each row of ``theta`` (B, 4): (B, 2)."""
    T = np.empty((len(theta), 2))
    _fill_tanh_args(theta, T)
    return np.tanh(T, out=T)


@njit(cache=True, fastmath=False, error_model="numpy")
def _rate(free, t, ep, em, log_max, log_fixed, a1, b1, ab2):
    """γ (or λ) of a row from its logit ``t`` (``ep``, ``em``: expit(t), expit(−t)), as the reference
    forms them: (log γ, γ, dγ/dt, its prior's log density, that prior's gradient and curvature); a
    fixed rate is ``log_fixed`` with no derivative and no prior."""
    if not free:
        return log_fixed, math.exp(log_fixed), 0.0, 0.0, 0.0, 0.0
    le, lem = _log_expit_pair(t)
    lr = log_max + le
    er = math.exp(lr)
    return lr, er, er * em, a1 * le + b1 * lem, a1 * em - b1 * ep, ab2 * ep * em


@njit(cache=True, fastmath=False, error_model="numpy")
def _row_obj(ci, c, xs, lx, th, Tr, Kr, Nr, rs, buf):
    """The objective (−log posterior, before the reference turns a non-finite one into +inf) of one
    row ``th``; leaves what the gradient needs in ``rs`` and ``buf``.

    ``ci`` = (family code, γ free, λ free, slope prior, width prior); ``c`` the constants of
    :meth:`analysis.fit.Solver.kernel_constants`; ``Tr`` the row's tanh values.
    """
    fam, gfree, lfree, slope = ci[0], ci[1], ci[2], ci[3]
    t0, t1, u, v = th[0], th[1], th[2], th[3]
    L = xs.shape[0]
    e_u = 0.5 * (1.0 + Tr[0])
    e_mu = 0.5 * (1.0 + -Tr[0])
    e_v = 0.5 * (1.0 + Tr[1])
    e_mv = 0.5 * (1.0 + -Tr[1])
    lp = 0.0
    gp1 = hp1 = 0.0
    lg, eg, dg, lpg, gp2, hp2 = _rate(gfree, u, e_u, e_mu, c[0], c[1], c[4], c[5], c[6])
    if gfree:
        lp = lp + lpg
    ll, el, dl, lpl, gp3, hp3 = _rate(lfree, v, e_v, e_mv, c[2], c[3], c[7], c[8], c[9])
    if lfree:
        lp = lp + lpl
    if slope:
        d = (t1 - c[10]) / c[11]
        lp = lp + -0.5 * d * d
        gp1 = -d / c[11]
        hp1 = c[12]
    if ci[4]:                            # the width prior (Solver._width_prior)
        w = c[14] * math.exp(c[13] * t1)
        if w > c[15]:
            phi = c[16] * (w - c[15])
            cp = math.cos(phi)
            if cp <= 0.0:
                lp = lp + -math.inf
            else:
                tn = math.sin(phi) / cp
                d1 = c[16] * c[13] * w
                d2 = c[16] * w
                lp = lp + 2.0 * math.log(cp)
                gp1 = gp1 + -2.0 * tn * d1
                hp1 = hp1 + (2.0 * d1 * d1 / (cp * cp) + 2.0 * tn * d2)
    lc = math.log1p(-(eg + el))
    b = math.exp(t1)
    sums = buf[_NLEVEL]
    for l in range(L):
        if fam == 0:
            w = b * (lx[l] - t0)
        else:
            w = (xs[l] - t0) / b
        z = 0.0
        if fam == 2:
            logF = -logaddexp(0.0, -w)
            logS = -logaddexp(0.0, w)
            logf = logF + logS
        else:
            z = math.exp(700.0 if w > 700.0 else w)
            logS = -z
            if z < 1e-3:
                logF = w - 0.5 * z + z * z / 24.0
            elif z > 60.0:               # expm1(−z) is −1 and its log 0: what the reference computes
                logF = 0.0
            else:
                logF = math.log(-math.expm1(-z))
            logf = w - z
        logpsi = logaddexp(lg, lc + logF)
        logq = logaddexp(ll, lc + logS)
        Kl = Kr[l]
        Ml = Nr[l] - Kl
        a1 = Kl * logpsi if Kl > 0 else 0.0
        a2 = Ml * logq if Ml > 0 else 0.0
        sums[l] = a1 + a2
        buf[_W, l] = w
        buf[_Z, l] = z
        buf[_LF, l] = logF
        buf[_LS, l] = logS
        buf[_LFD, l] = logf
        buf[_LPSI, l] = logpsi
        buf[_LQ, l] = logq
    rs[_LG], rs[_DG], rs[_LL], rs[_DL], rs[_LC] = lg, dg, ll, dl, lc
    rs[_EU], rs[_EMU], rs[_EV], rs[_EMV] = e_u, e_mu, e_v, e_mv
    rs[_GP1], rs[_GP2], rs[_GP3], rs[_HP1], rs[_HP2], rs[_HP3], rs[_B] = gp1, gp2, gp3, hp1, hp2, hp3, b
    return -(pairwise_sum(sums, L) + lp)


@njit(cache=True, fastmath=False, error_model="numpy")
def _row_grad(ci, xs, xpos, Kr, Nr, rs, buf, need_h, g, H):
    """Gradient (into ``g``, before the reference's cleaning) and, with ``need_h``, the cleaned Hessian
    (into ``H``) of the row that :func:`_row_obj` has just evaluated."""
    fam, gfree, lfree = ci[0], ci[1], ci[2]
    L = xs.shape[0]
    dg, dl, lc, b = rs[_DG], rs[_DL], rs[_LC], rs[_B]
    guu = dg * (rs[_EMU] - rs[_EU]) if gfree else 0.0
    lvv = dl * (rs[_EMV] - rs[_EV]) if lfree else 0.0
    s = _NLEVEL + 1                 # buf[s + 0..3]: the gradient's terms; buf[s + 4 ..]: the Hessian's
    for l in range(L):
        w, z, logF, logS, logf = buf[_W, l], buf[_Z, l], buf[_LF, l], buf[_LS, l], buf[_LFD, l]
        logpsi, logq = buf[_LPSI, l], buf[_LQ, l]
        if fam == 0:
            dw0 = -b
            dw1 = w if xpos[l] else 0.0
        else:
            dw0 = -1.0 / b
            dw1 = -w
        Kl = Kr[l]
        Ml = Nr[l] - Kl
        kp = Kl > 0
        mp = Ml > 0
        Ap = Sp = Fp = Aq = Sq = Fq = 0.0
        if kp:
            Ap = math.exp(lc + logf - logpsi)
            Sp = math.exp(logS - logpsi)
            Fp = math.exp(logF - logpsi)
        if mp:
            Aq = math.exp(lc + logf - logq)
            Sq = math.exp(logS - logq)
            Fq = math.exp(logF - logq)
        aw = (Kl * Ap if kp else 0.0) - (Ml * Aq if mp else 0.0)
        ag = (Kl * Sp if kp else 0.0) - (Ml * Sq if mp else 0.0)
        al = -(Kl * Fp if kp else 0.0) + (Ml * Fq if mp else 0.0)
        buf[s, l] = aw * dw0
        buf[s + 1, l] = aw * dw1
        buf[s + 2, l] = ag * dg
        buf[s + 3, l] = al * dl
        if not need_h:
            continue
        if fam == 0:
            w01 = -b if xpos[l] else 0.0
            w11 = w if xpos[l] else 0.0
        else:
            w01 = 1.0 / b
            w11 = w
        if fam == 2:
            h = math.exp(logS) - math.exp(logF)
        else:
            h = 1.0 - z                  # the reference's 1 − exp(min(w, 700)), z itself
        # the ψ term (sign +1, weights K) into buf[s+4 : s+14], the 1 − ψ term (sign −1, weights M) after it
        for term in range(2):
            o = s + 4 + 10 * term
            if term == 0:
                ok, wt, sign, A, Sd, Fd, logd = kp, Kl, 1.0, Ap, Sp, Fp, logpsi
            else:
                ok, wt, sign, A, Sd, Fd, logd = mp, Ml, -1.0, Aq, Sq, Fq, logq
            if not ok:
                for q in range(10):
                    buf[o + q, l] = 0.0
                continue
            f0 = math.exp(logf - logd)
            Ah = A * h
            g0 = A * dw0
            g1 = A * dw1
            g2 = Sd * dg
            g3 = -Fd * dl
            # (i, j), i <= j, in the order 00 01 02 03 11 12 13 22 23 33; the reference's P has no (2, 3)
            buf[o, l] = wt * (sign * (Ah * dw0 * dw0) - g0 * g0)
            buf[o + 1, l] = wt * (sign * (Ah * dw0 * dw1 + A * w01) - g0 * g1)
            buf[o + 2, l] = wt * (sign * (-dg * f0 * dw0) - g0 * g2)
            buf[o + 3, l] = wt * (sign * (-dl * f0 * dw0) - g0 * g3)
            buf[o + 4, l] = wt * (sign * (Ah * dw1 * dw1 + A * w11) - g1 * g1)
            buf[o + 5, l] = wt * (sign * (-dg * f0 * dw1) - g1 * g2)
            buf[o + 6, l] = wt * (sign * (-dl * f0 * dw1) - g1 * g3)
            buf[o + 7, l] = wt * (sign * (Sd * guu) - g2 * g2)
            buf[o + 8, l] = wt * (sign * 0.0 - g2 * g3)
            buf[o + 9, l] = wt * (sign * (-Fd * lvv) - g3 * g3)
    g[0] = -(pairwise_sum(buf[s], L) + 0.0)
    g[1] = -(pairwise_sum(buf[s + 1], L) + rs[_GP1])
    g[2] = -(pairwise_sum(buf[s + 2], L) + rs[_GP2]) if gfree else 0.0
    g[3] = -(pairwise_sum(buf[s + 3], L) + rs[_GP3]) if lfree else 0.0
    if not need_h:
        return
    for j in range(4):
        if not math.isfinite(g[j]):
            g[j] = 0.0
    q = 0
    for i in range(4):
        for j in range(i, 4):
            t = (0.0 - pairwise_sum(buf[s + 4 + q], L)) - pairwise_sum(buf[s + 14 + q], L)
            H[i, j] = t
            H[j, i] = t
            q += 1
    hp = (0.0, rs[_HP1], rs[_HP2], rs[_HP3])
    for i in range(4):
        for j in range(4):
            x = H[i, j] + hp[i] * (1.0 if i == j else 0.0)
            H[i, j] = x if math.isfinite(x) else 0.0


@njit(cache=True, fastmath=False, error_model="numpy")
def evaluate(ci, c, xs, lx, xpos, theta, K, N, T, need_h, obj, g, H):
    """:meth:`analysis.fit.Solver.evaluate_reference` for every row of ``theta`` (B, 4) with counts
    K, N (B, L) and the tanh values ``T`` of :func:`tanh_arguments`: into ``obj`` (B,), ``g`` (B, 4)
    and, with ``need_h``, ``H`` (B, 4, 4) (then, as there, a non-finite objective is +inf and a
    non-finite gradient or Hessian entry 0)."""
    buf = np.empty((_NBUF, xs.shape[0]))
    rs = np.empty(16)
    for r in range(theta.shape[0]):
        o = _row_obj(ci, c, xs, lx, theta[r], T[r], K[r], N[r], rs, buf)
        _row_grad(ci, xs, xpos, K[r], N[r], rs, buf, need_h, g[r], H[r])
        obj[r] = o if (math.isfinite(o) or not need_h) else math.inf


@njit(cache=True, fastmath=False, error_model="numpy")
def objective(ci, c, xs, lx, theta, K, N, T, obj):
    """The objective alone (:meth:`analysis.fit.Solver.objective`) of every row, into ``obj``."""
    buf = np.empty((_NBUF, xs.shape[0]))
    rs = np.empty(16)
    for r in range(theta.shape[0]):
        obj[r] = _row_obj(ci, c, xs, lx, theta[r], T[r], K[r], N[r], rs, buf)


@njit(cache=True, fastmath=False, error_model="numpy")
def lm_prepare(theta, g, H, mu, done, lo, hi, free, idx, gg, step, new, T):
    """The first half of an iteration of :meth:`analysis.fit.Solver.lm_reference`: for the rows not
    ``done`` (their numbers into ``idx``), the projected gradient ``gg``, the damped Newton ``step`` and
    the clipped ``new`` point, whose tanh arguments go into ``T``; returns how many rows."""
    n = 0
    for r in range(theta.shape[0]):
        if not done[r]:
            idx[n] = r
            n += 1
    ints = np.empty(4, np.intc)                 # n, nrhs, leading dimension, info of dgesv
    ipiv = np.empty(4, np.intc)
    A = np.empty(16)                            # column-major, as LAPACK takes it
    x = np.empty(4)
    keep = np.empty(4)
    diag = np.empty((n, 4))
    singular = False
    for a in range(n):
        r = idx[a]
        m = mu[r]
        for j in range(4):
            gj = g[r, j]
            tj = theta[r, j]
            blocked = (not free[j]) or (tj <= lo[j] and gj > 0) or (tj >= hi[j] and gj < 0)
            gg[a, j] = 0.0 if blocked else gj
            keep[j] = 0.0 if blocked else 1.0
        for i in range(4):
            for j in range(4):
                eye = 1.0 if i == j else 0.0
                A[j * 4 + i] = H[r, i, j] * keep[i] * keep[j] + eye * (1 - keep[i])
        for i in range(4):
            md = m * max(abs(A[i * 4 + i]), 1.0)
            for j in range(4):
                A[j * 4 + i] = A[j * 4 + i] + md * (1.0 if i == j else 0.0)
            diag[a, i] = A[i * 4 + i]
        if singular:
            continue
        for i in range(4):
            x[i] = gg[a, i]
        ints[0], ints[1], ints[2], ints[3] = 4, 1, 4, 0
        _dgesv(ints[0:].ctypes, ints[1:].ctypes, A.ctypes, ints[2:].ctypes, ipiv.ctypes, x.ctypes,
               ints[2:].ctypes, ints[3:].ctypes)
        if ints[3] != 0:
            singular = True
        for j in range(4):
            step[a, j] = -x[j]
    for a in range(n):
        r = idx[a]
        for j in range(4):
            if singular:                        # numpy.linalg.solve raised for the batch
                step[a, j] = -gg[a, j] / max(diag[a, j], 1e-12)
            v = theta[r, j] + step[a, j]
            if v < lo[j]:
                v = lo[j]
            if v > hi[j]:
                v = hi[j]
            new[a, j] = v
        _tanh_args(new, a, T, a)
    return n


@njit(cache=True, fastmath=False, error_model="numpy")
def lm_accept(ci, c, xs, lx, xpos, K, N, n, idx, gg, step, new, T, theta, obj, g, H, mu, done, conv, tol):
    """The second half of an iteration of :meth:`analysis.fit.Solver.lm_reference`: evaluate the ``n``
    new points (``T``: their tanh values), keep those that do not raise the objective, adapt the damping
    and mark the rows that converged, stalled or stopped; the gradient and Hessian are formed only for
    a kept point whose row goes on."""
    buf = np.empty((_NBUF, xs.shape[0]))
    rs = np.empty(16)
    prod = np.empty(4)
    for a in range(n):
        r = idx[a]
        nobj = _row_obj(ci, c, xs, lx, new[a], T[a], K[r], N[r], rs, buf)
        if not math.isfinite(nobj):
            nobj = math.inf
        better = math.isfinite(nobj) and nobj <= obj[r]
        gain = obj[r] - nobj
        m = mu[r]
        mu[r] = max(m / 5.0, 1e-9) if better else m * 8.0
        gmax = 0.0
        for j in range(4):
            prod[j] = gg[a, j] * step[a, j]
            gmax = max(gmax, abs(gg[a, j]))
        dec = -pairwise_sum(prod, 4)
        small = better and (gain < tol * (1 + abs(nobj))) and (dec < 1e-8)
        flat = gmax < 1e-9
        stuck = m > 1e10
        fin = small or flat or stuck
        if better:
            for j in range(4):
                theta[r, j] = new[a, j]
            obj[r] = nobj
            if not fin:
                _row_grad(ci, xs, xpos, K[r], N[r], rs, buf, True, g[r], H[r])
        if fin:
            conv[r] = small or flat
            done[r] = True


__all__ = ["FAMILY_CODES", "logaddexp", "pairwise_sum", "tanh_arguments", "evaluate", "objective", "lm_prepare",
           "lm_accept"]
