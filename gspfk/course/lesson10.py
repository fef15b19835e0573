"""Exercises of lesson 10: calibration (the damped step of a weighted cost, the gauge of a height
gauge, the leg offsets of a known platform from a few positions)."""

from __future__ import annotations

import warnings

import torch

from ..calibration import calibrate_from_fk, perturbed_geometry
from ..data import make_dataset
from ..geometry import GSPGeometry
from ..ik import leg_jacobian, leg_vectors
from ..newton.loop import _lm_step
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson10 as solutions

__all__ = ["check_height_gauge", "check_offsets_from_positions", "check_weighted_lm_step"]


# ---------------------------------------------------------------------------- exercise 1
def _lm_cases(g: torch.Generator) -> list[Case]:
    """A square system first, then tall least-squares problems with columns of very different
    scales (mm against offsets) and weights spread over two decades."""
    cases = []
    for m, n, lam in [(6, 6, 1e-2), (40, 7, 1e-3), (120, 12, 1.0), (60, 42, 10.0)]:
        J = torch.randn(m, n, generator=g, dtype=torch.float64)
        J = J * torch.logspace(-1, 1, n, dtype=torch.float64)  # unequal column scales
        r = torch.randn(m, generator=g, dtype=torch.float64)
        w = torch.exp(1.2 * torch.randn(m, generator=g, dtype=torch.float64))  # positive weights
        cases.append(Case((J, r, w, lam)))
    return cases


def _with_weights(J, r, w, lam, *, power=1.0, identity=False):
    A = J.T @ (w[:, None] ** power * J)
    D = torch.eye(len(A), dtype=A.dtype) if identity else torch.diag(A.diagonal())
    return torch.linalg.solve(A + lam * D, -(J.T @ (w**power * r)))


def _package_lm_step(J, r, w, lam):
    """The package's own (unweighted) damped step of the FK solver, called in one line."""
    return _lm_step(J[None], r[None], torch.tensor([lam], dtype=J.dtype))[0]


check_weighted_lm_step = register(
    Exercise(
        "weighted_lm_step",
        "the Levenberg-Marquardt step of a weighted least-squares cost",
        solutions.weighted_lm_step,
        _lm_cases,
        compare=allclose(atol=1e-9, rtol=1e-7),
        mistakes=[
            Mistake(
                "unweighted",
                "the weights change the cost, so they change the normal equations: redo the derivation "
                "of 'Least squares, Gauss-Newton and Levenberg-Marquardt' for the cost 1/2 sum_j w_j r_j^2.",
                lambda J, r, w, lam: _with_weights(J, r, w, lam, power=0.0),
                recipe="W = diag(w): the linearised cost is 1/2 (r + J d)^T W (r + J d); its gradient is "
                "J^T W (r + J d).",
            ),
            Mistake(
                "squared_weights",
                "each weight multiplies a squared residual once: scaling the rows of J and r by w counts it twice.",
                lambda J, r, w, lam: _with_weights(J, r, w, lam, power=2.0),
                recipe="scale the rows by sqrt(w_j), not w_j, or use J^T W J and J^T W r directly.",
            ),
            Mistake(
                "root_weights",
                "scaling the rows of J and r by sqrt(w) is right, but then J^T J and J^T r of the scaled "
                "problem each hold w once, not sqrt(w).",
                lambda J, r, w, lam: _with_weights(J, r, w, lam, power=0.5),
            ),
            Mistake(
                "identity_damping",
                "that is Levenberg's lam I; reread why Marquardt damps with the diagonal of the matrix "
                "itself (the paragraph after the damped equations of 'Least squares, Gauss-Newton and "
                "Levenberg-Marquardt').",
                lambda J, r, w, lam: _with_weights(J, r, w, lam, identity=True),
            ),
            Mistake(
                "wrong_sign",
                "the step must go downhill: at d = 0 the gradient of the cost is J^T W r.",
                lambda J, r, w, lam: -solutions.weighted_lm_step(J, r, w, lam),
            ),
            Mistake(
                "undamped",
                "lam is missing: the damping belongs in the matrix of the normal equations.",
                lambda J, r, w, lam: _with_weights(J, r, w, 0.0),
            ),
        ],
        idea="reread 'Least squares, Gauss-Newton and Levenberg-Marquardt': linearise the "
        "residual, minimise the weighted quadratic model exactly, then damp the matrix you get as "
        "Marquardt does.",
        recipe="W = diag(w); A = J^T W J (n x n); solve (A + lam diag(A)) d = -J^T W r.",
        forbidden=(_package_lm_step,),
    )
)


# ---------------------------------------------------------------------------- exercise 2
N_GAUGE_POSES = 48


def _gauge_cases(g: torch.Generator) -> list[Case]:
    """Built copies of the paper's platform (2 mm hinge errors), about the base origin and about a
    point near the top (where a turn about the origin is not a turn about the pivot)."""
    nominal = GSPGeometry.paper()
    cases = []
    for pivot in ("base", "top"):
        built = perturbed_geometry(nominal, 2.0, generator=g)
        if pivot == "top":
            shift = torch.tensor([0.0, 0.0, 800.0], dtype=torch.float64)
            built = built.with_pivot(shift + 30.0 * torch.randn(3, generator=g, dtype=torch.float64))
        cases.append(Case((built,)))
    return cases


def height_jacobian(geom: GSPGeometry, n_poses: int = N_GAUGE_POSES, seed: int = 5) -> torch.Tensor:
    """``(n_poses, 42)``: the derivative of the FK height in ``theta = (a, b, o)`` at Table 1 poses
    of ``geom``, by the implicit-function theorem, ``d pose / d theta = -J^-1 d g / d theta`` with
    ``g = IK_theta(pose) + o - readings`` (``dl_i/da_i = -u_i``, ``dl_i/db_i = R^T u_i``)."""
    d = make_dataset(geom, n_poses, seed=seed)
    v = leg_vectors(geom, d.position_mm, d.rotation)
    u = v.leg_mm / v.lengths_mm[..., None]  # (N, 6, 3)
    n, legs = n_poses, torch.arange(6)
    G = torch.zeros(n, 6, 12, 3, dtype=torch.float64)
    G[:, legs, legs] = -u
    G[:, legs, legs + 6] = torch.einsum("nki,nij->nkj", u, d.rotation)
    G = torch.cat([G.reshape(n, 6, 36), torch.eye(6, dtype=torch.float64).expand(n, 6, 6)], dim=-1)
    dpose = -torch.linalg.solve(leg_jacobian(geom, d.position_mm, d.rotation), G)  # (N, 6, 42)
    return dpose[:, 2, :]


def _orthonormal(V: torch.Tensor) -> tuple[torch.Tensor, int]:
    """An orthonormal basis of the span of ``V``'s columns (each scaled to unit length) and its rank."""
    V = V / V.norm(dim=0).clamp_min(1e-300)
    U, s, _ = torch.linalg.svd(V, full_matrices=False)
    rank = int((s > 1e-8 * s[0]).sum()) if len(s) and float(s[0]) > 0 else 0
    return U[:, :rank], rank


def _gauge_compare(got, want, case: Case) -> str | None:
    """Right when ``got`` spans the same subspace as ``want`` (any basis, scale or order); the
    message reads the property on the case's platform: independent directions, none visible."""
    try:
        V = torch.as_tensor(got, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError):
        return f"expected a (42, k) tensor of directions as columns, got {type(got).__name__}"
    if V.ndim != 2 or V.shape[0] != 42 or V.shape[1] < 1:
        return f"expected a (42, k) tensor (one direction of theta per column), got shape {tuple(V.shape)}"
    Qg, rank_g = _orthonormal(V)
    Qw, rank_w = _orthonormal(torch.as_tensor(want, dtype=torch.float64))
    if rank_g == rank_w == V.shape[1] and float((Qg @ Qg.T - Qw @ Qw.T).abs().max()) < 1e-6:
        return None
    if rank_g < V.shape[1]:
        return f"your {V.shape[1]} directions are not independent (rank {rank_g})"
    (geom,) = case.args
    J = height_jacobian(geom)
    seen = (J @ Qg).norm(dim=0) / torch.linalg.matrix_norm(J, ord=2)
    if float(seen.max()) > 1e-7:
        return f"a combination of your directions changes the heights (relative size {float(seen.max()):.1e})"
    return f"all {rank_g} of your directions are invisible to heights, but they are not all the invisible ones"


def _turns(geom, about_origin=False):
    arm = geom.top_points_mm - (0.0 if about_origin else geom.pivot_mm)
    e = torch.eye(3, dtype=torch.float64)
    z = torch.zeros(18, dtype=torch.float64)
    cols = [
        torch.cat([z, torch.linalg.cross(e[k].expand(6, 3), arm).flatten(), torch.zeros(6).double()]) for k in range(3)
    ]
    return torch.stack(cols, dim=1)


def _base_motion(geom, shifts=(0, 1), turns=(2,)):
    e = torch.eye(3, dtype=torch.float64)
    z24 = torch.zeros(24, dtype=torch.float64)
    cols = [torch.cat([e[k].expand(6, 3).flatten(), z24]) for k in shifts]
    cols += [torch.cat([torch.linalg.cross(e[k].expand(6, 3), geom.base_points_mm).flatten(), z24]) for k in turns]
    return torch.stack(cols, dim=1)


def _about_origin(geom):
    return torch.cat([_turns(geom, about_origin=True), _base_motion(geom)], dim=1)


check_height_gauge = register(
    Exercise(
        "height_gauge",
        "the gauge of a calibration from heights: every invisible motion of the hinge points",
        solutions.height_gauge,
        _gauge_cases,
        compare=_gauge_compare,
        compare_case=True,
        mistakes=[
            Mistake(
                "platform_turns_only",
                "those are the gauge of a position tracker; a height gauge measures less, so more motions "
                "hide from it. Which moves of the base leave every height the same?",
                lambda geom: _turns(geom),
            ),
            Mistake(
                "whole_base_motion",
                "not every rigid motion of the base is invisible: a vertical shift or a tilt of the base "
                "changes the heights measured in its frame.",
                lambda geom: torch.cat([_turns(geom), _base_motion(geom, (0, 1, 2), (0, 1, 2))], dim=1),
            ),
            Mistake(
                "vertical_shift",
                "a vertical shift of the base moves the platform up with it: the tracker sees that. Which "
                "motion of the base turns the platform without changing any height?",
                lambda geom: torch.cat([_turns(geom), _base_motion(geom, (0, 1, 2), ())], dim=1),
            ),
            Mistake(
                "turn_about_origin",
                "the platform frame turns about the pivot p, geom.pivot_mm, which is not always the origin: "
                "reread 'Identifiability and gauge freedom': b_i -> Q(b_i - p) + p.",
                _about_origin,
            ),
        ],
        idea="reread 'Identifiability and gauge freedom': a gauge is a motion of theta that some "
        "change of the unmeasured pose undoes. With heights only, x and y are unmeasured as well as R: "
        "look for motions of the base that a change of the pose can follow.",
        recipe="three columns turn the top points about the pivot (omega x (b_i - p)); then motions of "
        "the base a_i that keep every z: the shifts along x and y, and the turn about the z axis "
        "(e_z x a_i); the offsets take no part. Or compute the height Jacobian by autograd "
        "(fk_positions' z column) and take its null space from the SVD.",
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _offset_cases(g: torch.Generator) -> list[Case]:
    """A calibrated platform (known hinge points, 2 mm from the drawing), new actuators with 1 mm
    zero errors, and 3 or 4 positions measured exactly."""
    nominal = GSPGeometry.paper()
    cases = []
    for n_poses in (3, 4):
        geom = perturbed_geometry(nominal, 2.0, generator=g)
        offsets = torch.randn(6, generator=g, dtype=torch.float64)
        d = make_dataset(geom, n_poses, seed=int(torch.randint(0, 2**30, (1,), generator=g)))
        cases.append(Case((geom, d.leg_lengths_mm + offsets, d.position_mm)))
    return cases


def _full_calibration(geom, leg_readings_mm, position_mm):
    """The package's calibration from positions, all 42 unknowns, in one line."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return calibrate_from_fk(geom, leg_readings_mm, position_mm, None, leg_offsets=True).leg_offsets_mm


def _on_the_drawing(geom, leg_readings_mm, position_mm):
    nominal = GSPGeometry.paper().with_pivot(geom.pivot_mm)
    return solutions.offsets_from_positions(nominal, leg_readings_mm, position_mm)


check_offsets_from_positions = register(
    Exercise(
        "offsets_from_positions",
        "the leg offsets of a known platform from a few measured positions",
        solutions.offsets_from_positions,
        _offset_cases,
        compare=allclose(atol=1e-6, rtol=1e-6),
        mistakes=[
            Mistake(
                "offset_sign",
                "readings = true lengths + offsets: FK of (readings - o) must land on the measured positions.",
                lambda geom, legs, x: -solutions.offsets_from_positions(geom, legs, x),
            ),
            Mistake(
                "paper_platform",
                "the platform's hinge points are known and given (geom): the drawing's would push the hinge "
                "errors into the offsets.",
                _on_the_drawing,
            ),
        ],
        idea="reread 'Positions only, through the differentiable FK': the same FK residual, "
        "FK(readings - o) - positions, but now with 6 unknowns; its Jacobian is the derivative of the FK "
        "solution in the legs.",
        recipe="start at o = 0 and repeat: solve FK of readings - o on geom (box=None); r = positions - "
        "measured, (3N,); dr/do = -(J^-1)[:3] per pose (J = gspfk.leg_jacobian at the solution), stacked "
        "(3N, 6), or autograd through gspfk.forward_kinematics; take the Gauss-Newton step (your "
        "my_weighted_lm_step with unit weights and a tiny lam); stop when the step is below 1e-10 mm.",
        forbidden=(_full_calibration,),
    )
)
