"""Exercises of lesson 10: calibration (the Levenberg-Marquardt step, what a tracker can identify,
a calibration from positions only)."""

from __future__ import annotations

import numbers

import torch

from ..calibration import calibrate_from_fk, perturbed_geometry
from ..data import make_dataset
from ..geometry import GSPGeometry
from ..ik import inverse_kinematics
from ..solver.fk import forward_kinematics
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson10 as solutions

__all__ = ["check_fit_from_positions", "check_identifiable_from_heights", "check_lm_step"]


# ---------------------------------------------------------------------------- exercise 1
def _lm_cases(g: torch.Generator) -> list[Case]:
    """A square system first (where J J^T has the right shape and the wrong value), then tall
    least-squares problems with columns of very different scales (mm against offsets)."""
    cases = []
    for m, n, lam in [(6, 6, 1e-2), (40, 7, 1e-3), (120, 12, 1.0), (60, 42, 10.0)]:
        J = torch.randn(m, n, generator=g, dtype=torch.float64)
        J = J * torch.logspace(-1, 1, n, dtype=torch.float64)  # unequal column scales
        r = torch.randn(m, generator=g, dtype=torch.float64)
        cases.append(Case((J, r, lam)))
    return cases


def _jjt(J, r, lam):
    A = J @ J.T
    return torch.linalg.solve(A + lam * torch.diag(A.diagonal()), -(J.T @ r))


def _identity_damping(J, r, lam):
    JtJ = J.T @ J
    return torch.linalg.solve(JtJ + lam * torch.eye(JtJ.shape[0], dtype=J.dtype), -(J.T @ r))


def _wrong_sign(J, r, lam):
    return -solutions.lm_step(J, r, lam)


def _undamped(J, r, lam):
    return torch.linalg.lstsq(J, -r).solution


check_lm_step = register(
    Exercise(
        "lm_step",
        "the Levenberg-Marquardt step from the damped normal equations",
        solutions.lm_step,
        _lm_cases,
        compare=allclose(atol=1e-9, rtol=1e-7),
        mistakes=[
            Mistake(
                "jjt_normal_equations",
                "the normal equations use J^T J (n x n, one row and column per parameter), not J J^T.",
                _jjt,
            ),
            Mistake(
                "identity_damping",
                "that is Levenberg's lam I; Marquardt's scaling damps with lam diag(J^T J), which does not "
                "depend on the units of each parameter.",
                _identity_damping,
            ),
            Mistake("wrong_sign", "the step solves (...) d = -J^T r: it goes downhill.", _wrong_sign),
            Mistake("undamped", "you ignored lam: the damping term belongs in the matrix.", _undamped),
        ],
        hint="A = J^T J; solve (A + lam diag(A)) d = -J^T r (torch.diag(A.diagonal())).",
    )
)


# ---------------------------------------------------------------------------- exercise 2
def _same_count(got, want) -> str | None:
    if isinstance(got, bool) or not isinstance(got, (numbers.Integral, torch.Tensor)):
        return f"expected a whole number (int), got {type(got).__name__}"
    if isinstance(got, torch.Tensor) and (got.numel() != 1 or got.is_floating_point()):
        return "expected a single whole number"
    return None if int(got) == want else f"{int(got)} is not the number of identifiable combinations"


check_identifiable_from_heights = register(
    Exercise(
        "identifiable_from_heights",
        "how many parameter combinations a height-only tracker identifies",
        solutions.identifiable_from_heights,
        kind="value",
        compare=_same_count,
        mistakes=[
            Mistake(
                "no_gauge",
                "not every parameter is seen: a motion of the hinge points that changes no measurement "
                "is a null direction of the Jacobian.",
                lambda: 42,
            ),
            Mistake(
                "platform_turn_only",
                "the turn of the platform frame (3) is one gauge; with heights only, moves of the base "
                "that keep every height (horizontal shifts, turns about the vertical) are invisible too.",
                lambda: 39,
            ),
            Mistake(
                "without_offsets",
                "the six leg offsets are unknowns too: 36 hinge coordinates + 6 offsets = 42 before gauges.",
                lambda: 33,
            ),
        ],
        hint="compute the rank of d(heights)/d(theta) with torch.autograd.functional.jacobian through "
        "gspfk.forward_kinematics, or count the invisible motions.",
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _fit_cases(g: torch.Generator) -> list[Case]:
    """A built platform (2 mm hinge errors, 1 mm offsets) measured exactly at 30 Table 1 poses."""
    nominal = GSPGeometry.paper()
    true = perturbed_geometry(nominal, 2.0, generator=g)
    offsets = torch.randn(6, generator=g, dtype=torch.float64)
    seed = int(torch.randint(0, 2**30, (1,), generator=g))
    d = make_dataset(nominal, 30, seed=seed)
    legs = inverse_kinematics(true, d.position_mm, d.rotation) + offsets
    return [Case((nominal, legs, d.position_mm))]


def _fk_agreement(tol_mm: float = 0.01, n_fresh: int = 200):
    """Compare two calibrations by what matters: FK positions on fresh poses (the turn of the
    platform frame, invisible to positions, drops out)."""

    def compare(got, want):
        try:
            g_got, o_got = got
            o_got = torch.as_tensor(o_got, dtype=torch.float64).reshape(6)
            if not isinstance(g_got, GSPGeometry):
                return f"the first item must be a GSPGeometry, got {type(g_got).__name__}"
        except (TypeError, ValueError) as e:
            return f"expected (GSPGeometry, offsets (6,)), got {type(got).__name__}: {e}"
        g_want, o_want = want
        fresh = make_dataset(GSPGeometry.paper(), n_fresh, seed=4242)
        legs = inverse_kinematics(g_want, fresh.position_mm, fresh.rotation) + o_want
        sol = forward_kinematics(g_got, legs - o_got, tol_mm=1e-10, box=None)
        err = torch.linalg.norm(sol.position_mm - fresh.position_mm, dim=-1)
        if not bool(sol.converged.all()) or not float(err.max()) < tol_mm:
            return f"FK with your calibration misses fresh poses by up to {float(err.max()):.3g} mm"
        return None

    return compare


def _nominal(nominal, legs, position_mm):
    return nominal, torch.zeros(6, dtype=torch.float64)


def _no_offsets(nominal, legs, position_mm):
    return calibrate_from_fk(nominal, legs, position_mm, None, leg_offsets=False).geometry, torch.zeros(6)


check_fit_from_positions = register(
    Exercise(
        "fit_from_positions",
        "a calibration from leg lengths and measured positions only",
        solutions.fit_from_positions,
        _fit_cases,
        compare=_fk_agreement(),
        mistakes=[
            Mistake("nominal", "that is the drawing: fit the hinge points to the measurements.", _nominal),
            Mistake(
                "no_offsets",
                "estimate the six leg offsets too (leg_offsets=True): an actuator's zero error is not a "
                "hinge-point error.",
                _no_offsets,
            ),
        ],
        hint="gspfk.calibrate_from_fk(nominal, legs, positions, None, leg_offsets=True), or your own LM on "
        "the FK residual; return (cal.geometry, cal.leg_offsets_mm).",
    )
)
