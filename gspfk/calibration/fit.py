"""Calibration's two residuals (:func:`calibrate`: leg lengths from measured poses;
:func:`calibrate_from_fk`: poses from measured leg lengths) and what they return (:class:`Calibration`)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import torch

from ..geometry import GSPGeometry
from ..ik import as_rotation_matrix, check_leg_lengths, check_position, jacobian_from_vectors, leg_vectors
from ..platform import as_geometry
from ..rotations import so3_exp, so3_log
from ..solver.fk import forward_kinematics
from .identify import MIN_REDUNDANCY_RATIO, align_top_points, identifiability, top_turn_gauge
from .robust import LOSSES, Outlier, find_outliers, robust_fit

__all__ = ["Calibration", "calibrate", "calibrate_from_fk"]

#: The names of one measurement's residuals, for the outlier list.
LEG_COMPONENTS = tuple(f"l{i}" for i in range(1, 7))
POSE_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")


@dataclass
class Calibration:
    """What :func:`calibrate` and :func:`calibrate_from_fk` return.

    Attributes:
        geometry: the calibrated platform (hinge points; the pivot of the nominal one).
        leg_offsets_mm: ``(6,)`` estimated offsets ``o_i`` (zeros unless estimated): subtract them
            from measured leg lengths before forward kinematics with ``geometry``.
        rms: root-mean-square residual at the end, outliers included (mm; rotation rows count as mm
            through ``rotation_scale_mm``).
        iterations: Levenberg-Marquardt iterations taken (all IRLS rounds together).
        converged: the relative decrease of the cost fell below ``tol`` within ``max_iter``, the
            measurements determine every unknown (but the gauge), and some residual is redundant.
        history: the rms residual before each iteration and at the end (then after each IRLS round).
        rank: numerical rank of the residual's Jacobian at the solution.
        n_unknowns: 36, or 42 with leg offsets.
        gauge: directions no measurement can see (3 from positions only: the turn of the top
            points about the pivot; else 0). Identifiable: ``rank + gauge == n_unknowns``.
        unidentifiable: the unknowns (``PARAMETER_NAMES``) that the measurements leave
            undetermined, alone or in combination with others; empty when identifiable.
        n_residuals: scalar residuals (6 per pose for leg residuals; 3 or 6 for pose residuals).
        redundancy: ``n_residuals - rank``, the residuals left to check the fit: at 0 any noise is
            fitted exactly (rms ~ 1e-14 proves nothing); below ``MIN_REDUNDANCY_RATIO * rank`` it warns.
        noise_mm: the measurement noise the residuals imply, ``sqrt(sum w r^2 / redundancy)`` (NaN at 0).
        loss: ``"l2"``, ``"huber"`` or ``"cauchy"`` (:mod:`gspfk.calibration.robust`).
        scale_mm: the robust scale of the inliers' residuals (``1.4826 median |r|``).
        outliers: the measurements whose residuals exceed ``OUTLIER_SIGMAS`` scales, worst first.
        weights: ``(n_residuals,)`` the final IRLS weights (ones for ``"l2"``).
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
    n_residuals: int = 0
    redundancy: int = 0
    noise_mm: float = float("nan")
    loss: str = "l2"
    scale_mm: float = float("nan")
    outliers: tuple[Outlier, ...] = ()
    weights: torch.Tensor | None = None

    def corrected_leg_lengths_mm(self, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
        """Measured ``(..., 6)`` leg lengths with the estimated offsets removed, ready for FK."""
        return leg_lengths_mm - self.leg_offsets_mm.to(leg_lengths_mm)


def _geometry(theta: torch.Tensor, pivot: torch.Tensor) -> GSPGeometry:
    return GSPGeometry._unchecked(theta[:18].view(6, 3), theta[18:36].view(6, 3), pivot)


def _theta0(g0: GSPGeometry, n_offsets: int) -> torch.Tensor:
    """The unknowns at the nominal platform: base and top hinge points, then zero offsets."""
    zeros = torch.zeros(n_offsets, dtype=g0.dtype, device=g0.device)
    return torch.cat([g0.base_points_mm.reshape(-1), g0.top_points_mm.reshape(-1), zeros])


def _check_common(geom, leg_lengths_mm, max_iter, tol, damping, loss):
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
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(map(repr, LOSSES))}, got {loss!r}")


def _warn_fit(rank, free, n, align, redundancy, n_residuals, outliers, loss) -> None:
    """The warnings of a calibration that proves less than its rms suggests."""
    if free:
        warnings.warn(
            f"calibration: the Jacobian has rank {rank}, short of the {n - (3 if align else 0)} observable unknowns"
            + (" (36 or 42, less the 3 of the unobservable turn of the platform frame)" if align else "")
            + f"; not identifiable: {', '.join(free[:12])}{' ...' if len(free) > 12 else ''}. Measure more"
            " poses that vary in all six directions. The result is not converged.",
            RuntimeWarning,
            stacklevel=4,
        )
    elif redundancy < MIN_REDUNDANCY_RATIO * rank:
        warnings.warn(
            f"calibration: redundancy {redundancy} ({n_residuals} residuals less rank {rank}) for {n} unknowns: "
            + (
                "the measurements are fitted exactly whatever their noise; the result is not converged. "
                if redundancy == 0
                else "the fit absorbs much of the measurement noise. "
            )
            + f"Measure more poses, for {2 * rank} residuals or more (twice the determined unknowns).",
            RuntimeWarning,
            stacklevel=4,
        )
    if outliers:
        names = ", ".join(
            f"#{o.index} ({o.component} {o.residual_mm:+.3g} mm, {o.sigmas:.0f} scales)" for o in outliers[:5]
        )
        hint = "" if loss != "l2" else " They pull a least-squares fit: use loss='huber' or 'cauchy', or remove them."
        warnings.warn(
            f"calibration: {len(outliers)} measurement(s) stand out: {names}"
            f"{' ...' if len(outliers) > 5 else ''}.{hint}",
            RuntimeWarning,
            stacklevel=4,
        )


def _result(geom, theta, n_offsets, fit, components, loss, align=False) -> Calibration:
    _, history, it, converged, J, r, w, scale = fit
    th = theta.detach()
    n = th.numel()
    gauge = top_turn_gauge(geom.to(dtype=torch.float64), n) if align else None
    rank, free = identifiability(J, gauge)
    n_res = r.numel()
    redundancy = n_res - rank
    outliers = find_outliers(r, n_res // len(components), components, scale)
    _warn_fit(rank, free, n, align, redundancy, n_res, outliers, loss)
    noise = float((w * r.square()).sum() / redundancy) ** 0.5 if redundancy > 0 else float("nan")
    g = GSPGeometry(th[:18].view(6, 3), th[18:36].view(6, 3), geom.pivot_mm.to(th))
    if align:
        g = align_top_points(g, geom.to(dtype=th.dtype))
    offsets = th[36:] if n_offsets else torch.zeros(6, dtype=th.dtype)
    ok = converged and not free and redundancy > 0
    return Calibration(g.to(dtype=geom.dtype), offsets.to(geom.dtype), history[-1], it, ok, history, rank, n,
                       3 if align else 0, free, n_res, redundancy, noise, loss, scale, outliers, w)  # fmt: skip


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
    loss: str = "l2",
) -> Calibration:
    """Hinge points (and leg offsets) from measured poses and leg lengths (``residual = IK - legs``).

    Args:
        geom: the nominal platform (the starting point; its pivot is kept), a ``GSPGeometry`` or a
            :class:`~gspfk.platform.Platform` (its hinge points).
        position_mm: ``(N, 3)`` measured positions, mm.
        rotation: ``(N, 3, 3)`` measured rotations (or ``(N, 4)`` wxyz quaternions).
        leg_lengths_mm: ``(N, 6)`` measured leg lengths, mm.
        leg_offsets: also estimate six leg-length offsets ``o_i`` (measured = geometric + o_i).
        max_iter: Levenberg-Marquardt iterations at most (per IRLS round); tol: stop when the cost
            falls by less than this fraction; damping: initial Marquardt damping.
        loss: ``"l2"`` (least squares), or ``"huber"`` or ``"cauchy"``: robust to outlying
            measurements (:func:`gspfk.calibration.robust.robust_fit`). Whatever the loss, the
            measurements whose residuals stand out are listed (``outliers``) and warned about.

    Returns:
        :class:`Calibration`. With exact measurements of N >= 7 varied poses it recovers the true
        hinge points to ~1e-9 mm; with noise, the error falls like 1/sqrt(N).
    """
    geom = as_geometry(geom)[0]  # a Platform: its hinge points
    _check_common(geom, leg_lengths_mm, max_iter, tol, damping, loss)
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

    fit = robust_fit(residual_and_jacobian, _theta0(g0, n_off), loss=loss, max_iter=max_iter, tol=tol, damping=damping)
    return _result(geom, fit[0], n_off, fit, LEG_COMPONENTS, loss)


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
    loss: str = "l2",
) -> Calibration:
    """Hinge points (and leg offsets) from leg lengths and a few measured poses, through the
    differentiable FK (``residual = FK_theta(legs) - measured pose``).

    Args:
        geom: the nominal platform (start, pivot kept), a ``GSPGeometry`` or a ``Platform``.
        leg_lengths_mm: ``(N, 6)`` measured leg lengths, mm.
        position_mm: ``(N, 3)`` measured positions, mm.
        rotation: ``(N, 3, 3)`` measured rotations, or ``None`` when only positions are measured
            (then a common rotation of the top hinge points about the pivot is unobservable and
            fixed by :func:`~gspfk.calibration.identify.align_top_points` to the nominal platform's).
        leg_offsets: also estimate six leg-length offsets.
        rotation_scale_mm: weight of a rotation error of 1 rad against a position error of 1 mm
            (about the platform's radius: the displacement of a hinge point).
        max_iter, tol, damping, loss: as in :func:`calibrate`.

    The Jacobian of the residual is the FK solution's own derivative with respect to the hinge points
    (the implicit-function gradient of :func:`gspfk.solver.fk.forward_kinematics`: one Newton step with J held
    constant, differentiated by ``torch.func.jacrev`` and vmapped over the poses).
    """
    geom = as_geometry(geom)[0]  # a Platform: its hinge points
    _check_common(geom, leg_lengths_mm, max_iter, tol, damping, loss)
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
    fit = robust_fit(residual_and_jacobian, theta0, loss=loss, max_iter=max_iter, tol=tol, damping=damping)
    components = POSE_COMPONENTS[: 3 if R_meas is None else 6]
    return _result(geom, fit[0], n_off, fit, components, loss, align=R_meas is None)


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
