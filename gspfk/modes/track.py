"""Path tracking for the 6-6 FK in Study coordinates (the kernel of :mod:`gspfk.modes.homotopy`).

The polynomial system
---------------------
A pose is a point ``(e, g)`` of complex projective 7-space: ``e`` a quaternion for the rotation
(``R v = e v e* / (e . e)``) and ``g`` a quaternion with ``x = 2 vec(g e*) / (e . e)``; ``x`` is a
vector exactly when Study's quadric ``e . g = 0`` holds. With ``a_i`` the base and ``b_i`` the top
hinge point of leg ``i`` (pure quaternions, top points relative to the pivot), the leg
``|R b_i + x - a_i| = L_i`` becomes, after multiplying by ``e . e``::

    |e b_i - a_i e + 2 g|^2 = L_i^2 (e . e)

homogeneous of degree 2 in ``(e, g)`` (Husty 1996's kinematic-mapping form of the problem). Writing
``d = b - a`` and ``m = a + b``, ``u = e b - a e`` has scalar part ``-d . e_v`` and vector part
``e_0 d + e_v x m``: linear in ``e`` and in the parameters. Six leg equations, the Study quadric
and a random complex affine chart ``c . e = 1`` (which puts the spurious component ``e = 0``,
where every leg equation reduces to ``g . g = 0``, at infinity) form a square system of 8 equations
in 8 unknowns with 40 isolated solutions for generic parameters: the 40 complex assembly modes of
Raghavan (1993) and Husty (1996). ``.`` is the bilinear (not Hermitian) product throughout.

The tracker
-----------
Coefficient-parameter continuation (Morgan & Sommese 1989; Sommese & Wampler, *The numerical
solution of systems of polynomials*, 2005): the parameters ``P = (d_i, m_i, L_i^2)`` (``(6, 7)``
complex) move from a start ``P0``, whose 40 solutions are known, to a target ``P1`` along
``P(tau) = P0 + tau (P1 - P0)`` with ``tau(t) = t / (t + gamma (1 - t))`` for a random unit complex
``gamma`` (the gamma trick: the arc misses the finitely many parameters where paths meet, with
probability one). Each path is followed from ``t = 0`` to ``1`` by a fourth-order Runge-Kutta
predictor on ``dz/dt = -J^-1 dH/dt`` and a Newton corrector, with the step doubled after two
accepted steps and halved after a rejected one; the endpoint is polished by Newton at ``t = 1``.
Work a path saves (22 factorizations a path on Table 1 legs against 28): the velocity where a
step starts comes from the corrector's last factors; a rejected step keeps it; the corrector stops
one iteration early where Newton's quadratic model predicts the next step below tolerance; the
endpoint's pivot ratio is the polish's last. 10-14% less time a path, single-threaded.

Everything runs path by path in one compiled loop (numba; large batches in chunks on
``torch.get_num_threads()`` threads, the loop releasing the GIL; plain Python without numba, far
slower). Conventions: complex128, lengths in units of the geometry's scale (the
caller scales, :mod:`gspfk.modes.homotopy`), ``z = (e_0..e_3, g_0..g_3)``.
"""

from __future__ import annotations

import functools
import importlib.util

import numpy as np

from ..newton.first_call import announced
from ..newton.workers import kernel_workers, run_chunks
from ..settings import numba_disabled

__all__ = ["AVAILABLE", "STATUS", "track"]

AVAILABLE = importlib.util.find_spec("numba") is not None
#: path status codes returned by :func:`track`
STATUS = {0: "ok", 1: "step size underflow", 2: "diverged", 3: "too many steps", 4: "not finite"}


def _eval(z, P, patch, F, J):
    """The system ``F (8,)`` and its Jacobian ``J (8, 8)`` at ``z`` for parameters ``P (6, 7)``."""
    e0, e1, e2, e3 = z[0], z[1], z[2], z[3]
    g0, g1, g2, g3 = z[4], z[5], z[6], z[7]
    ee = e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3
    for i in range(6):
        d0, d1, d2, m0, m1, m2, s = P[i, 0], P[i, 1], P[i, 2], P[i, 3], P[i, 4], P[i, 5], P[i, 6]
        w0 = -(d0 * e1 + d1 * e2 + d2 * e3) + 2 * g0
        w1 = e0 * d0 + (e2 * m2 - e3 * m1) + 2 * g1
        w2 = e0 * d1 + (e3 * m0 - e1 * m2) + 2 * g2
        w3 = e0 * d2 + (e1 * m1 - e2 * m0) + 2 * g3
        F[i] = w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3 - s * ee
        # d/de (w . w) = 2 U^T w with U^T w = (d . w_v, -w_0 d + m x w_v)
        J[i, 0] = 2 * (d0 * w1 + d1 * w2 + d2 * w3) - 2 * s * e0
        J[i, 1] = 2 * (-w0 * d0 + (m1 * w3 - m2 * w2)) - 2 * s * e1
        J[i, 2] = 2 * (-w0 * d1 + (m2 * w1 - m0 * w3)) - 2 * s * e2
        J[i, 3] = 2 * (-w0 * d2 + (m0 * w2 - m1 * w1)) - 2 * s * e3
        J[i, 4], J[i, 5], J[i, 6], J[i, 7] = 4 * w0, 4 * w1, 4 * w2, 4 * w3
    F[6] = e0 * g0 + e1 * g1 + e2 * g2 + e3 * g3
    F[7] = patch[0] * e0 + patch[1] * e1 + patch[2] * e2 + patch[3] * e3 - 1.0
    for k in range(4):
        J[6, k], J[6, 4 + k] = z[4 + k], z[k]
        J[7, k], J[7, 4 + k] = patch[k], 0.0


def _w_and_dw(z, P, dP, i):
    """``w_i = u_i + 2 g`` and its derivative along ``dP`` (``g`` does not move with the parameters)."""
    e0, e1, e2, e3 = z[0], z[1], z[2], z[3]
    d0, d1, d2, m0, m1, m2 = P[i, 0], P[i, 1], P[i, 2], P[i, 3], P[i, 4], P[i, 5]
    w0 = -(d0 * e1 + d1 * e2 + d2 * e3) + 2 * z[4]
    w1 = e0 * d0 + (e2 * m2 - e3 * m1) + 2 * z[5]
    w2 = e0 * d1 + (e3 * m0 - e1 * m2) + 2 * z[6]
    w3 = e0 * d2 + (e1 * m1 - e2 * m0) + 2 * z[7]
    d0, d1, d2, m0, m1, m2 = dP[i, 0], dP[i, 1], dP[i, 2], dP[i, 3], dP[i, 4], dP[i, 5]
    v0 = -(d0 * e1 + d1 * e2 + d2 * e3)
    v1 = e0 * d0 + (e2 * m2 - e3 * m1)
    v2 = e0 * d1 + (e3 * m0 - e1 * m2)
    v3 = e0 * d2 + (e1 * m1 - e2 * m0)
    return w0 * v0 + w1 * v1 + w2 * v2 + w3 * v3


def _solve8(A, b, out, piv):
    """Solve ``A out = b`` (8x8 complex) by Gaussian elimination with partial pivoting, in place on
    ``A`` and ``b``, keeping the factors for :func:`_lu_solve8` (the multipliers below the diagonal,
    ``piv[k]`` the row swapped with row ``k``). Returns the smallest pivot modulus over the largest
    (0 where singular, ``out`` then untouched). One pass for factors and ``b``: 20% faster than
    factoring first and substituting after."""
    big, small = 0.0, np.inf
    for k in range(8):
        # |re| + |im| for the pivot choice: as good as the modulus, without a hypot per entry
        p, best = k, abs(A[k, k].real) + abs(A[k, k].imag)
        for i in range(k + 1, 8):
            v = abs(A[i, k].real) + abs(A[i, k].imag)
            if v > best:
                p, best = i, v
        if best == 0.0 or best != best:
            return 0.0
        big, small = max(big, best), min(small, best)
        piv[k] = p
        if p != k:
            # columns k.. only: the multipliers of earlier columns stay with the elimination step that
            # made them, so _lu_solve8 replays the elimination on another b in the order it happened
            for j in range(k, 8):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            b[k], b[p] = b[p], b[k]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, 8):
            f = A[i, k] * inv
            A[i, k] = f
            if f != 0.0:
                for j in range(k + 1, 8):
                    A[i, j] -= f * A[k, j]
                b[i] -= f * b[k]
    _back8(A, b, out)
    return small / big


def _back8(A, b, out):
    """Back substitution with the upper triangle of ``A``."""
    for i in range(7, -1, -1):
        s = b[i]
        for j in range(i + 1, 8):
            s -= A[i, j] * out[j]
        out[i] = s / A[i, i]


def _lu_solve8(A, piv, b, out):
    """Solve ``A out = b`` with the factors :func:`_solve8` left in ``A`` and ``piv`` (``b`` is overwritten)."""
    for k in range(8):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
        for i in range(k + 1, 8):
            b[i] -= A[i, k] * b[k]
    _back8(A, b, out)


def _params(P0, dP, gamma, t, P):
    """``P = P0 + tau(t) dP`` in place; returns ``dtau/dt``."""
    den = t + gamma * (1.0 - t)
    tau = t / den
    for i in range(6):
        for k in range(7):
            P[i, k] = P0[i, k] + tau * dP[i, k]
    return gamma / (den * den)


def _rhs(z, P, dP, dtau, rhs):
    """``-dH/dt`` at ``z`` into ``rhs`` (``J dz/dt = rhs``)."""
    ee = z[0] * z[0] + z[1] * z[1] + z[2] * z[2] + z[3] * z[3]
    for i in range(6):
        # where only the legs move (every leg set of a platform), w_i does not move with t
        moves = False
        for k in range(6):
            if dP[i, k] != 0.0:
                moves = True
        dw = _w_and_dw(z, P, dP, i) if moves else 0.0
        rhs[i] = -dtau * (2 * dw - dP[i, 6] * ee)
    rhs[6] = 0.0
    rhs[7] = 0.0


def _velocity(z, t, P0, dP, gamma, patch, P, F, J, piv, rhs, v):
    """``dz/dt`` at ``(z, t)`` into ``v``; returns the pivot ratio of ``J`` (0 where singular)."""
    dtau = _params(P0, dP, gamma, t, P)
    _eval(z, P, patch, F, J)
    _rhs(z, P, dP, dtau, rhs)
    return _solve8(J, rhs, v, piv)


def _norm(z):
    """max over the 8 entries of ``max(|re|, |im|)``."""
    s = 0.0
    for k in range(8):
        s = max(s, abs(z[k].real), abs(z[k].imag))
    return s


def _newton(z, P, patch, F, J, piv, dz, max_iter, tol, extrapolate):
    """Newton on ``F(., P) = 0`` from ``z`` (in place). Returns ``(converged, first step, last step,
    pivot ratio)``; converged means a step below ``tol (1 + |z|)`` with quadratic-looking contraction,
    or (``extrapolate``) a next step predicted below it from the last two by Newton's quadratic
    model (``|dz_k|^3 / |dz_(k-1)|^2``): the test the next iteration would make, without its
    factorization (so never on the last iteration allowed). ``J`` keeps the factors of the last Jacobian."""
    first, last, ratio = np.inf, np.inf, 0.0
    for it in range(max_iter):
        _eval(z, P, patch, F, J)
        for k in range(8):
            F[k] = -F[k]
        ratio = _solve8(J, F, dz, piv)
        if ratio == 0.0:
            return False, first, last, 0.0
        step = _norm(dz)
        predicted = np.inf
        if it == 0:
            first = step
        elif step > 0.5 * last:
            return False, first, step, ratio
        elif extrapolate and it < max_iter - 1:
            predicted = step * (step / last) ** 2
        last = step
        for k in range(8):
            z[k] += dz[k]
        bound = tol * (1.0 + _norm(z))
        if step <= bound or predicted <= bound:
            return True, first, last, ratio
    return False, first, last, ratio


def _rk4(z, t, h, k1, P0, dP, gamma, patch, P, F, J, piv, rhs, k2, k3, k4, zt, out):
    """One fourth-order Runge-Kutta step of ``dz/dt`` from ``(z, t)`` over ``h`` into ``out``, given
    ``k1 = dz/dt (z, t)``; returns False where a Jacobian on the way is singular."""
    for k in range(8):
        zt[k] = z[k] + 0.5 * h * k1[k]
    if _velocity(zt, t + 0.5 * h, P0, dP, gamma, patch, P, F, J, piv, rhs, k2) == 0.0:
        return False
    for k in range(8):
        zt[k] = z[k] + 0.5 * h * k2[k]
    if _velocity(zt, t + 0.5 * h, P0, dP, gamma, patch, P, F, J, piv, rhs, k3) == 0.0:
        return False
    for k in range(8):
        zt[k] = z[k] + h * k3[k]
    if _velocity(zt, t + h, P0, dP, gamma, patch, P, F, J, piv, rhs, k4) == 0.0:
        return False
    for k in range(8):
        out[k] = z[k] + h / 6.0 * (k1[k] + 2 * k2[k] + 2 * k3[k] + k4[k])
    return True


def _track_one(z, P0, dP, gamma, patch, opts, P, F, J, piv, rhs, k1, k2, k3, k4, zt, zp):
    """Follow one path from ``t = 0`` to ``1`` (``z`` in place). Returns ``(status, steps)``.

    ``k1`` (the velocity where a step starts) is factored once per accepted point: after a rejected
    step it is unchanged, and after an accepted one it comes from the corrector's last factors (the
    Jacobian one converged Newton step away, a change far below what the corrector absorbs) by one
    substitution."""
    h, h_min, max_steps, tol_c, max_corr, h_max = opts[0], opts[1], int(opts[2]), opts[3], opts[4], opts[5]
    extrapolate = opts[6] != 0.0
    t, steps, good = 0.0, 0, 0
    if _velocity(z, t, P0, dP, gamma, patch, P, F, J, piv, rhs, k1) == 0.0:
        return 1, 0
    while t < 1.0:
        if steps >= max_steps:
            return 3, steps
        steps += 1
        h = min(h, 1.0 - t)
        t1 = 1.0 if h >= 1.0 - t else t + h
        ok = _rk4(z, t, h, k1, P0, dP, gamma, patch, P, F, J, piv, rhs, k2, k3, k4, zt, zp)
        if ok:
            dtau = _params(P0, dP, gamma, t1, P)
            ok, first, _, _ = _newton(zp, P, patch, F, J, piv, zt, 3, tol_c, extrapolate)
            ok = ok and first <= max_corr * (1.0 + _norm(z))
        if ok:
            for k in range(8):
                z[k] = zp[k]
            t = t1
            good += 1
            if good >= 2:
                h, good = min(2.0 * h, h_max), 0
            if _norm(z) > 1e8:
                return 2, steps
            if t < 1.0:
                _rhs(z, P, dP, dtau, rhs)
                _lu_solve8(J, piv, rhs, k1)
        else:
            h, good = 0.5 * h, 0
            if h < h_min:
                return 1, steps
    return 0, steps


def _kernel(Z, P0s, P1s, i0, i1, gammas, patch, opts, status, steps, resid, ratio):
    n = Z.shape[0]
    for p in range(n):
        P, dP, J = np.empty((6, 7), np.complex128), np.empty((6, 7), np.complex128), np.empty((8, 8), np.complex128)
        piv, work = np.empty(8, np.int64), np.empty((8, 8), np.complex128)
        F, rhs, zt, zp, k1, k2, k3, k4 = work[0], work[1], work[2], work[3], work[4], work[5], work[6], work[7]
        z = Z[p]
        for i in range(6):
            for k in range(7):
                dP[i, k] = P1s[i1[p], i, k] - P0s[i0[p], i, k]
        st, ns = _track_one(z, P0s[i0[p]], dP, gammas[p], patch, opts, P, F, J, piv, rhs, k1, k2, k3, k4, zt, zp)
        # polish at t = 1 and measure: residual of the system and the Jacobian's pivot ratio (the
        # polish's last one, one tiny step from the endpoint, where it ran)
        for i in range(6):
            for k in range(7):
                P[i, k] = P1s[i1[p], i, k]
        rt = 0.0
        if st == 0:
            rt = _newton(z, P, patch, F, J, piv, zt, 4, 1e-15, False)[3]
        _eval(z, P, patch, F, J)
        r = _norm(F)
        if st != 0:
            rt = _solve8(J, F, zt, piv)
        ratio[p] = rt
        resid[p] = r
        if st == 0 and not (r == r and _norm(z) == _norm(z)):
            st = 4
        status[p], steps[p] = st, ns


@functools.cache
def _compiled():
    """The kernel, compiled on first use; numba's disk cache keeps it for later processes, which load
    it much faster (both: ``first_call_s`` of ``python -m benchmarks.bench_modes``)."""
    import numba

    g = globals()
    try:
        numba.njit(cache=True)(_norm)
        cache = True
    except RuntimeError:
        cache = False
    opts = dict(cache=cache, nogil=True, error_model="numpy")
    names = "_eval _w_and_dw _back8 _lu_solve8 _solve8 _params _rhs _velocity _norm _newton _rk4 _track_one"
    for name in names.split():
        g[name] = numba.njit(**opts)(g[name])
    return announced(numba.njit(**opts)(_kernel), "the path tracker of assembly_modes")


#: paths a worker thread gets at least (a path costs ~50-80 us; waking a pool thread, a few)
PATHS_PER_WORKER = 16


def _enabled() -> bool:
    return AVAILABLE and not numba_disabled()


def track(Z, P0s, P1s, i0, i1, gammas, patch, *, h0=0.5, h_min=1e-9, max_steps=2000, tol=1e-8, max_corr=0.1,
          h_max=1.0, extrapolate=True):  # fmt: skip
    """Track paths ``p`` from the solutions ``Z[p]`` of ``P0s[i0[p]]`` to solutions of ``P1s[i1[p]]``.

    Args:
        Z: ``(N, 8)`` complex128 start solutions ``(e, g)`` on the chart ``patch . e = 1``; not modified.
        P0s, P1s: ``(K0, 6, 7)``, ``(K1, 6, 7)`` complex128 parameters ``(d_i, m_i, L_i^2)`` per leg.
        i0, i1: ``(N,)`` int64, each path's start and target parameter rows.
        gammas: ``(N,)`` complex128, each path's gamma.
        patch: ``(4,)`` complex128 chart ``c``.
        h0, h_min, max_steps: first step, smallest step before a path is given up, step cap (in ``t``).
            The first step is half the path and the largest (``h_max``) the whole of it: most
            paths take 3-4 steps, against 5.7 from ``h0=0.1, h_max=0.5`` (1.4-1.8x faster,
            every Table 1 leg set of 10,000 still certified, and more design-family sets
            certified, 1799 of 1800 against 1565 in ``bench_modes``; the corrector's guard
            ``max_corr`` rejects the steps that would jump paths).
        tol: corrector tolerance (relative step); max_corr: largest first corrector step accepted
            (relative), the guard against jumping to another path.
        extrapolate: let the corrector stop where the next step is predicted below ``tol`` (see
            ``_newton``); False makes it take that step.

    Returns:
        ``(Z1 (N, 8), status (N,) int64 (see STATUS), steps (N,) int64, residual (N,) max |F| at the
        endpoint, pivot ratio (N,) of the endpoint's Jacobian: small or 0 where it is singular)``.
    """
    Z1 = np.array(Z, dtype=np.complex128, order="C")
    n = Z1.shape[0]
    status, steps = np.zeros(n, np.int64), np.zeros(n, np.int64)
    resid, ratio = np.zeros(n), np.zeros(n)
    opts = np.array([h0, h_min, max_steps, tol, max_corr, h_max, float(extrapolate)], dtype=np.float64)
    kernel = _compiled() if _enabled() else _kernel
    arrays = [np.ascontiguousarray(a, t) for a, t in ((P0s, np.complex128), (P1s, np.complex128), (i0, np.int64),
                                                      (i1, np.int64), (gammas, np.complex128))]  # fmt: skip
    patch = np.ascontiguousarray(patch, np.complex128)
    P0s, P1s, i0, i1, gammas = arrays

    def run(lo, hi):
        kernel(Z1[lo:hi], P0s, P1s, i0[lo:hi], i1[lo:hi], gammas[lo:hi], patch, opts, status[lo:hi], steps[lo:hi],
               resid[lo:hi], ratio[lo:hi])  # fmt: skip

    # the compiled loop releases the GIL: batches run in chunks on the Newton kernel's worker threads
    # (gspfk.newton.workers.kernel_workers; one thread for a few paths)
    workers = kernel_workers(n, PATHS_PER_WORKER) if _enabled() else 1
    if workers <= 1:
        run(0, n)
    else:
        bounds = np.linspace(0, n, 4 * workers + 1).astype(int)
        run_chunks(run, bounds, workers)
    return Z1, status, steps, resid, ratio
