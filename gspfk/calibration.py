"""Kinematic calibration through the differentiable kinematics: hinge points (and leg-length offsets)
that best explain measurements.

A built platform differs from its drawing by a few mm in every hinge point, and each actuator's
zero may be off. Both bias forward kinematics by mm. Calibration estimates the 36 hinge coordinates
(``theta = [a_1..a_6, b_1..b_6]``, base frame, home pose) and optionally six offsets ``o_i`` with

    measured leg length  l_i = || x + R (b_i - p) + p - a_i || + o_i

from measurements, by Levenberg-Marquardt (damped Gauss-Newton) on one of two residuals:

* ``residual="legs"`` (:func:`calibrate`): measured poses ``(x_k, R_k)`` and leg lengths ``l_k``;
  the residual is ``IK_theta(x_k, R_k) + o - l_k`` (mm). Its Jacobian comes from autograd through
  :func:`gspfk.ik.leg_vectors` (``torch.func.jacrev``, vmapped over the poses).
* ``residual="pose"`` (:func:`calibrate_from_fk`): leg lengths and a few measured poses, perhaps
  positions only (a laser tracker on one point). The residual is the pose error of
  ``FK_theta(l_k)`` against the measurement: position (mm) and, where rotations are measured, the
  rotation error ``log(R_meas^T R)`` times ``rotation_scale_mm``. Its Jacobian comes from autograd
  through :func:`gspfk.solver.fk.forward_kinematics`, whose implicit-function gradient reaches the hinge
  points: the differentiable FK at work.

Identifiability: the base frame is the frame the poses are measured in, so all 36 coordinates
(and the offsets) are observable from poses that vary in all six directions. From positions only,
a common turn of the top points about the pivot is not (a *gauge*: 3 directions, fixed by
:func:`align_top_points`). Too few poses, repeated poses or pure translations leave more
directions undetermined: a zero residual then proves nothing. Each calibration therefore compares
the numerical rank of its Jacobian at the solution with the number of unknowns less the gauge; a
shortfall is reported (``Calibration.rank``, ``unidentifiable``), warned about, and the result is
not ``converged``. The pivot ``p`` is a convention, not a physical point: it is kept fixed.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import torch

from .geometry import GSPGeometry
from .ik import as_rotation_matrix, check_leg_lengths, check_position, jacobian_from_vectors, leg_vectors
from .platform import as_geometry
from .rotations import so3_exp, so3_log
from .solver.fk import forward_kinematics

__all__ = [
    "Calibration",
    "align_top_points",
    "calibrate",
    "calibrate_from_fk",
    "hinge_error_mm",
    "perturbed_geometry",
]

#: The unknowns, in order: base hinge points, top hinge points (mm), leg offsets (mm).
PARAMETER_NAMES = tuple(f"{p}{i}.{c}" for p in "AB" for i in range(1, 7) for c in "xyz") + tuple(
    f"o{i}" for i in range(1, 7)
)
#: A singular value of the Jacobian below this fraction of the largest counts as zero: good
#: calibrations sit above 1e-4, undetermined directions near 1e-16.
RANK_RTOL = 1e-8


@dataclass
class Calibration:
    """What :func:`calibrate` and :func:`calibrate_from_fk` return.

    Attributes:
        geometry: the calibrated platform (hinge points; the pivot of the nominal one).
        leg_offsets_mm: ``(6,)`` estimated offsets ``o_i`` (zeros unless estimated): subtract them
            from measured leg lengths before forward kinematics with ``geometry``.
        rms: root-mean-square residual at the end (mm; rotation rows count as mm through
            ``rotation_scale_mm``).
        iterations: Levenberg-Marquardt iterations taken.
        converged: the relative decrease of the cost fell below ``tol`` within ``max_iter``, *and*
            the measurements determine every unknown (but the gauge).
        history: the rms residual before each iteration and at the end.
        rank: numerical rank of the residual's Jacobian at the solution.
        n_unknowns: 36, or 42 with leg offsets.
        gauge: directions no measurement can see (3 from positions only: the turn of the top
            points about the pivot; else 0). Identifiable: ``rank + gauge == n_unknowns``.
        unidentifiable: the unknowns (``PARAMETER_NAMES``) that the measurements leave
            undetermined, alone or in combination with others; empty when identifiable.
    """

    geometry: GSPGeometry
    leg_offsets_mm: torch.Tensor
    rms: float
    iterations: int
    converged: bool
    history: list[float] = field(default_factory=list)
    rank: int | None = None
    n_unknowns: int | None = None
    gauge: int = 0
    unidentifiable: tuple[str, ...] = ()

    def corrected_leg_lengths_mm(self, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
        """Measured ``(..., 6)`` leg lengths with the estimated offsets removed, ready for FK."""
        return leg_lengths_mm - self.leg_offsets_mm.to(leg_lengths_mm)


def hinge_error_mm(a: GSPGeometry, b: GSPGeometry, *, align_top: bool = False) -> torch.Tensor:
    """``(12,)`` Euclidean distance between corresponding hinge points of two platforms, mm
    (A_1..A_6, then B_1..B_6). ``align_top``: first turn ``a``'s top points about the pivot onto
    ``b``'s (:func:`align_top_points`), the comparison for a calibration from positions only."""
    if align_top:
        a = align_top_points(a, b)
    return torch.linalg.norm(a.points_mm - b.points_mm.to(a.points_mm), dim=-1)


def _geometry(theta: torch.Tensor, pivot: torch.Tensor) -> GSPGeometry:
    return GSPGeometry._unchecked(theta[:18].view(6, 3), theta[18:36].view(6, 3), pivot)


def _theta0(g0: GSPGeometry, n_offsets: int) -> torch.Tensor:
    """The unknowns at the nominal platform: base and top hinge points, then zero offsets."""
    zeros = torch.zeros(n_offsets, dtype=g0.dtype, device=g0.device)
    return torch.cat([g0.base_points_mm.reshape(-1), g0.top_points_mm.reshape(-1), zeros])


def _check_common(geom, leg_lengths_mm, max_iter, tol, damping):
    if not isinstance(geom, GSPGeometry):
        raise TypeError(f"geom must be a GSPGeometry, got {type(geom).__name__}")
    check_leg_lengths(leg_lengths_mm)
    if leg_lengths_mm.dim() != 2:
        raise ValueError(f"leg_lengths_mm must have shape (N, 6), got {tuple(leg_lengths_mm.shape)}")
    if leg_lengths_mm.shape[0] == 0:
        raise ValueError("calibration needs measured poses: leg_lengths_mm has shape (0, 6)")
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    if not tol > 0:
        raise ValueError(f"tol must be positive, got {tol}")
    if not damping > 0:
        raise ValueError(f"damping must be positive, got {damping}")


def _levenberg_marquardt(residual_and_jacobian, theta, *, max_iter, tol, damping):
    """Minimise ``|r(theta)|^2`` by Levenberg-Marquardt with Marquardt's diagonal scaling: a step is
    kept only if it lowers the cost; the damping shrinks after a kept step and grows otherwise."""
    r, J = residual_and_jacobian(theta)
    cost = float(r @ r)
    history = [(cost / r.numel()) ** 0.5]
    lam, converged, it = damping, False, 0
    if J is None:
        raise ValueError("the residual cannot be evaluated at the nominal platform")
    for it in range(1, max_iter + 1):  # noqa: B007  (the count is returned)
        JtJ, Jtr = J.T @ J, J.T @ r
        diag = JtJ.diagonal().clamp_min(1e-12)
        for _ in range(20):
            step = torch.linalg.solve(JtJ + lam * torch.diag(diag), -Jtr)
            r_new, J_new = residual_and_jacobian(theta + step)
            cost_new = float(r_new @ r_new) if torch.isfinite(r_new).all() else float("inf")
            if cost_new <= cost:
                break
            lam *= 10.0
        else:
            break  # no step lowers the cost: at a minimum to machine precision
        decrease = (cost - cost_new) / max(cost, 1e-300)
        theta, r, J, cost = theta + step, r_new, J_new, cost_new
        lam = max(lam / 10.0, 1e-12)
        history.append((cost / r.numel()) ** 0.5)
        if decrease < tol:
            converged = True
            break
    return theta, history, it, converged, J


def _top_turn_gauge(g0: GSPGeometry, n: int) -> torch.Tensor:
    """``(n, 3)`` orthonormal: the unknowns' change when the top points turn about the pivot."""
    arm = (g0.top_points_mm - g0.pivot_mm).double()
    G = torch.zeros(n, 3, dtype=torch.float64)
    for k in range(3):
        w = torch.zeros(3, dtype=torch.float64)
        w[k] = 1.0
        G[18:36, k] = torch.linalg.cross(w.expand(6, 3), arm).reshape(-1)
    return torch.linalg.qr(G)[0]


def _identifiability(J: torch.Tensor, gauge: torch.Tensor | None) -> tuple[int, tuple[str, ...]]:
    """``(rank of J, unknowns in the null space of J that the gauge does not explain)``."""
    J = J.detach().double()
    n = J.shape[1]
    s = torch.linalg.svdvals(J)
    rank = int((s > RANK_RTOL * s[0]).sum()) if s.numel() and s[0] > 0 else 0
    # the gauge fixed by rows of its own: what stays free is undetermined by the measurements
    A = J if gauge is None else torch.cat([J, float(s[0]) * gauge.T])
    _, sa, Vh = torch.linalg.svd(A, full_matrices=True)
    free = Vh[int((sa > RANK_RTOL * sa[0]).sum()) :]
    weight = free.norm(dim=0) if free.shape[0] else torch.zeros(n, dtype=torch.float64)
    return rank, tuple(PARAMETER_NAMES[j] for j in range(n) if weight[j] > 1e-6)


def align_top_points(geom: GSPGeometry, reference: GSPGeometry) -> GSPGeometry:
    """``geom`` with its top hinge points turned about the pivot to best match ``reference``'s (Kabsch).

    Turning every top point about the pivot by one rotation Q changes the platform frame, not the
    platform: the same legs give the same positions (and rotations R Q^T). Positions alone cannot
    see Q, so :func:`calibrate_from_fk` without rotations returns the representative nearest the
    nominal platform."""
    p = geom.pivot_mm
    P = geom.top_points_mm - p
    Qn = reference.top_points_mm.to(P) - p
    U, _, Vh = torch.linalg.svd(P.T @ Qn)
    D = torch.ones(3, dtype=P.dtype)
    D[2] = torch.sign(torch.linalg.det(Vh.T @ U.T))
    Q = Vh.T @ torch.diag(D) @ U.T
    return GSPGeometry(geom.base_points_mm, P @ Q.T + p, p)


def perturbed_geometry(geom: GSPGeometry, sigma_mm: float, generator: torch.Generator | None = None) -> GSPGeometry:
    """A built platform: every hinge coordinate of ``geom`` off by ``N(0, sigma_mm^2)`` (manufacturing
    and assembly error), float64."""
    g = geom.to(dtype=torch.float64)
    noise = torch.randn(2, 6, 3, generator=generator, dtype=torch.float64) * sigma_mm
    return GSPGeometry(g.base_points_mm + noise[0], g.top_points_mm + noise[1], g.pivot_mm)


def _result(geom, theta, n_offsets, history, it, converged, J, align=False) -> Calibration:
    th = theta.detach()
    n = th.numel()
    gauge = _top_turn_gauge(geom.to(dtype=torch.float64), n) if align else None
    rank, free = _identifiability(J, gauge)
    if free:
        warnings.warn(
            f"calibration: the Jacobian has rank {rank}, short of the {n - (3 if align else 0)} observable unknowns"
            + (" (36 or 42, less the 3 of the unobservable turn of the platform frame)" if align else "")
            + f"; not identifiable: {', '.join(free[:12])}{' ...' if len(free) > 12 else ''}. Measure more"
            " poses that vary in all six directions. The result is not converged.",
            RuntimeWarning,
            stacklevel=3,
        )
    g = GSPGeometry(th[:18].view(6, 3), th[18:36].view(6, 3), geom.pivot_mm.to(th))
    if align:
        g = align_top_points(g, geom.to(dtype=th.dtype))
    offsets = th[36:] if n_offsets else torch.zeros(6, dtype=th.dtype)
    return Calibration(g.to(dtype=geom.dtype), offsets.to(geom.dtype), history[-1], it, converged and not free,
                       history, rank, n, 3 if align else 0, free)  # fmt: skip


def calibrate(
    geom: GSPGeometry,
    position_mm: torch.Tensor,
    rotation: torch.Tensor,
    leg_lengths_mm: torch.Tensor,
    *,
    leg_offsets: bool = False,
    max_iter: int = 50,
    tol: float = 1e-12,
    damping: float = 1e-3,
) -> Calibration:
    """Hinge points (and leg offsets) from measured poses and leg lengths (``residual = IK - legs``).

    Args:
        geom: the nominal platform (the starting point; its pivot is kept), a ``GSPGeometry`` or a
            :class:`~gspfk.platform.Platform` (its hinge points).
        position_mm: ``(N, 3)`` measured positions, mm.
        rotation: ``(N, 3, 3)`` measured rotations (or ``(N, 4)`` wxyz quaternions).
        leg_lengths_mm: ``(N, 6)`` measured leg lengths, mm.
        leg_offsets: also estimate six leg-length offsets ``o_i`` (measured = geometric + o_i).
        max_iter: Levenberg-Marquardt iterations at most; tol: stop when the cost falls by less
            than this fraction; damping: initial Marquardt damping.

    Returns:
        :class:`Calibration`. With exact measurements of N >= 7 varied poses it recovers the true
        hinge points to ~1e-9 mm; with noise, the error falls like 1/sqrt(N).
    """
    geom = as_geometry(geom)[0]  # a Platform: its hinge points
    _check_common(geom, leg_lengths_mm, max_iter, tol, damping)
    R = as_rotation_matrix(rotation).to(torch.float64)
    x = check_position(position_mm).to(torch.float64)
    legs = leg_lengths_mm.to(torch.float64)
    if x.shape[:-1] != legs.shape[:-1] or R.shape[:-2] != legs.shape[:-1]:
        raise ValueError(
            f"position_mm {tuple(x.shape)}, rotation {tuple(R.shape)} and leg_lengths_mm {tuple(legs.shape)} "
            "must describe the same N poses"
        )
    g0 = geom.to(dtype=torch.float64, device=legs.device)
    pivot = g0.pivot_mm
    n_off = 6 if leg_offsets else 0

    def one_pose(theta, xk, Rk):
        lengths = leg_vectors(_geometry(theta, pivot), xk, Rk).lengths_mm
        return lengths + theta[36:] if n_off else lengths

    jac = torch.func.vmap(torch.func.jacrev(one_pose), in_dims=(None, 0, 0))

    def residual_and_jacobian(theta):
        r = torch.func.vmap(one_pose, in_dims=(None, 0, 0))(theta, x, R) - legs
        return r.reshape(-1), jac(theta, x, R).reshape(-1, theta.numel())

    theta, history, it, converged, J = _levenberg_marquardt(
        residual_and_jacobian, _theta0(g0, n_off), max_iter=max_iter, tol=tol, damping=damping
    )
    return _result(geom, theta, n_off, history, it, converged, J)


def _fk_problem(geom, legs, x_meas, R_meas, n_off, rotation_scale_mm):
    """The FK-residual problem: ``(theta0, residual_and_jacobian, residual)``."""
    g0 = geom.to(dtype=torch.float64, device=legs.device)
    pivot = g0.pivot_mm

    def pose_error(x, R, xm, Rm):
        # batched (N poses) or one pose inside vmap alike
        parts = [x - xm]
        if R_meas is not None:
            parts.append(so3_log(Rm.transpose(-1, -2) @ R, below_pi=True) * rotation_scale_mm)
        return torch.cat(parts, dim=-1)

    def newton_step(theta, xk, Rk, lk, xm, Rm):
        # forward_kinematics' own derivative: one Newton step from the solution with J held
        # constant has the solution as its value and d pose / d theta = -J^{-1} dl/dtheta (the
        # implicit-function theorem) as its derivative; here vmapped per pose, one Jacobian each
        v = leg_vectors(_geometry(theta, pivot), xk, Rk)
        r = v.lengths_mm - (lk - theta[36:] if n_off else lk)
        step = torch.linalg.solve(jacobian_from_vectors(v).detach(), -r)
        return pose_error(xk + step[:3], so3_exp(step[3:]) @ Rk, xm, Rm)

    jac = torch.func.vmap(torch.func.jacrev(newton_step), in_dims=(None, 0, 0, 0, 0, 0 if R_meas is not None else None))
    start = "home" if R_meas is None else (x_meas, R_meas)

    def solve(theta):
        # box=None: calibration poses may lie anywhere. A measured pose fixes the branch, so the solve
        # starts there; with positions only, from home (which reaches the whole Table 1 box).
        return forward_kinematics(
            _geometry(theta, pivot), legs - theta[36:] if n_off else legs, start, box=None, tol_mm=1e-11
        )

    def residual(theta):
        """The residual through forward_kinematics, differentiable by autograd (for tests)."""
        sol = solve(theta)
        return pose_error(sol.position_mm, sol.rotation, x_meas, R_meas).reshape(-1)

    def residual_and_jacobian(theta):
        sol = solve(theta)
        if not bool(sol.converged.all()):
            return torch.full((1,), float("inf"), dtype=theta.dtype), None
        r = pose_error(sol.position_mm, sol.rotation, x_meas, R_meas)
        Rm = R_meas if R_meas is not None else torch.eye(3, dtype=theta.dtype)
        J = jac(theta, sol.position_mm, sol.rotation, legs, x_meas, Rm)
        return r.reshape(-1), J.reshape(-1, theta.numel())

    return _theta0(g0, n_off), residual_and_jacobian, residual


def calibrate_from_fk(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    position_mm: torch.Tensor,
    rotation: torch.Tensor | None = None,
    *,
    leg_offsets: bool = False,
    rotation_scale_mm: float = 1000.0,
    max_iter: int = 30,
    tol: float = 1e-10,
    damping: float = 1e-3,
) -> Calibration:
    """Hinge points (and leg offsets) from leg lengths and a few measured poses, through the
    differentiable FK (``residual = FK_theta(legs) - measured pose``).

    Args:
        geom: the nominal platform (start, pivot kept), a ``GSPGeometry`` or a ``Platform``.
        leg_lengths_mm: ``(N, 6)`` measured leg lengths, mm.
        position_mm: ``(N, 3)`` measured positions, mm.
        rotation: ``(N, 3, 3)`` measured rotations, or ``None`` when only positions are measured
            (then a common rotation of the top hinge points about the pivot is unobservable and
            fixed by :func:`align_top_points` to the nominal platform's).
        leg_offsets: also estimate six leg-length offsets.
        rotation_scale_mm: weight of a rotation error of 1 rad against a position error of 1 mm
            (about the platform's radius: the displacement of a hinge point).
        max_iter, tol, damping: as in :func:`calibrate`.

    The Jacobian of the residual is the FK solution's own derivative with respect to the hinge points
    (the implicit-function gradient of :func:`gspfk.solver.fk.forward_kinematics`: one Newton step with J held
    constant, differentiated by ``torch.func.jacrev`` and vmapped over the poses).
    """
    geom = as_geometry(geom)[0]  # a Platform: its hinge points
    _check_common(geom, leg_lengths_mm, max_iter, tol, damping)
    legs = leg_lengths_mm.to(torch.float64)
    x_meas = check_position(position_mm).to(torch.float64)
    R_meas = None if rotation is None else as_rotation_matrix(rotation).to(torch.float64)
    if x_meas.shape[:-1] != legs.shape[:-1] or (R_meas is not None and R_meas.shape[:-2] != legs.shape[:-1]):
        raise ValueError("leg_lengths_mm, position_mm and rotation must describe the same N poses")
    if not rotation_scale_mm > 0:
        raise ValueError(f"rotation_scale_mm must be positive, got {rotation_scale_mm}")
    n_off = 6 if leg_offsets else 0
    _check_start_solves(geom, legs, x_meas, R_meas)
    theta0, residual_and_jacobian, _ = _fk_problem(geom, legs, x_meas, R_meas, n_off, rotation_scale_mm)
    theta, history, it, converged, J = _levenberg_marquardt(
        residual_and_jacobian, theta0, max_iter=max_iter, tol=tol, damping=damping
    )
    return _result(geom, theta, n_off, history, it, converged, J, align=R_meas is None)


def _check_start_solves(geom, legs, x_meas, R_meas) -> None:
    """The FK residual needs a solution at the nominal platform for every pose: name those without."""
    start = "home" if R_meas is None else (x_meas, R_meas)
    sol = forward_kinematics(geom.to(dtype=torch.float64), legs, start, box=None, tol_mm=1e-11)
    bad = (~sol.converged).nonzero().squeeze(-1).tolist()
    if bad:
        raise ValueError(
            f"forward kinematics of the nominal platform does not converge for {len(bad)} of {legs.shape[0]} "
            f"poses (indices {bad[:10]}{' ...' if len(bad) > 10 else ''}): their leg lengths are unreachable or "
            "too far from the start; remove them, or measure rotations too (the solve then starts there)"
        )
