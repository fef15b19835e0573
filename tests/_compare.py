"""Comparing two solvers that should agree, within rounding rather than bit for bit.

Two implementations of the same Newton loop (the compiled kernel and the torch loop, or one
solve on one thread and on two) perform the same operations in a different order on some
machines, so their residuals differ in the last bits. Where a residual lands within rounding of
``tol_mm`` one of them may stop an iteration earlier than the other: at 9.9999e-10 against a
tolerance of 1e-9, say. Such a pose is no disagreement, and a test must not fail on it.
"""

import torch

#: A residual this close to ``tol_mm`` (relatively) counts as "within rounding of the tolerance":
#: the residuals of two orderings of the same float64 arithmetic differ by ~1e-13 mm on
#: 1000 mm legs, far less than this band at the tolerances the tests use (>= 1e-9 mm).
BORDERLINE_REL = 1e-2


def borderline(residual_mm: torch.Tensor, tol_mm: float) -> torch.Tensor:
    """Poses whose final residual lies within rounding of the stopping tolerance."""
    r = residual_mm.double()
    return (r - tol_mm).abs() <= BORDERLINE_REL * tol_mm


def assert_same_stops(it_a, it_b, res_a, res_b, tol_mm: float, *, max_borderline: int = 3):
    """Iteration counts equal except where one run stopped one step early with a residual within
    rounding of ``tol_mm`` (and the other then went one step further); a few such poses at most."""
    it_a, it_b = it_a.long(), it_b.long()
    differ = it_a != it_b
    early_a, early_b = differ & (it_a < it_b), differ & (it_b < it_a)
    explained = (early_a & borderline(res_a, tol_mm)) | (early_b & borderline(res_b, tol_mm))
    explained &= (it_a - it_b).abs() == 1
    bad = differ & ~explained
    assert not bool(bad.any()), (
        f"{int(bad.sum())} poses stop at different iterations without a residual at the tolerance: "
        f"first {bad.nonzero()[:5].flatten().tolist()}, iterations {it_a[bad][:5].tolist()} vs {it_b[bad][:5].tolist()}"
    )
    assert int(differ.sum()) <= max_borderline, f"{int(differ.sum())} borderline poses: more than rounding explains"


def assert_same_converged(res_a, res_b, tol_mm: float):
    """The same poses reach ``tol_mm`` in both runs, a borderline residual excepted."""
    ca, cb = res_a < tol_mm, res_b < tol_mm
    differ = ca != cb
    explained = borderline(res_a, tol_mm) | borderline(res_b, tol_mm)
    assert not bool((differ & ~explained).any()), f"{int((differ & ~explained).sum())} poses converge in one run only"
