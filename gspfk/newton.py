"""The Newton-Raphson / Levenberg-Marquardt loop shared by :mod:`gspfk.fk` and :mod:`gspfk.assembly`.

Each step solves ``J [dx; dw] = -(l(x, R) - l*)`` with the analytic Jacobian of :mod:`gspfk.ik`
and updates the pose on SO(3), ``R <- exp([dw]x) R``. Every pose stops on its own: below
``tol_mm``, after ``max_iter`` steps, or when a step is not finite or runs off.
"""

from __future__ import annotations

import torch

from . import newton_kernel
from .ik import LegVectors, jacobian_from_vectors, leg_vectors
from .rotations import so3_exp

__all__ = ["METHODS", "newton_solve"]

#: The methods of the solver, plain Newton (damped only near singularities) and adaptive Levenberg-Marquardt.
METHODS = ("newton", "lm")


def _lm_step(Js: torch.Tensor, r: torch.Tensor, lam: torch.Tensor) -> torch.Tensor:
    """Levenberg-Marquardt step ``-(J^T J + lam diag(J^T J) + eps I)^-1 J^T r`` (Marquardt scaling)."""
    Jt = Js.transpose(-1, -2)
    JtJ = Jt @ Js
    d = JtJ.diagonal(dim1=-2, dim2=-1)
    A = JtJ + torch.diag_embed(lam[:, None] * d + 1e-12 * lam[:, None])
    return torch.linalg.solve_ex(A, -(Jt @ r.unsqueeze(-1)))[0].squeeze(-1)


def newton_solve(
    g, target, x, R, *, tol_mm, max_iter, method="newton", det_min=1e-8, damping=1e-3, return_det=False, kernel=None
):
    """The batched solve on flat tensors, without input checks or autograd (call it under no_grad).

    Args:
        g: the platform, on the dtype and device of the poses.
        target: ``(n, 6)`` leg lengths, mm.
        x, R: ``(n, 3)``, ``(n, 3, 3)`` initial poses (updated in place where convenient).
        tol_mm, max_iter, method, det_min, damping: as :func:`gspfk.fk.forward_kinematics`.
        return_det: also return ``|det|`` of the column-scaled Jacobian at each pose's last Newton
            step (NaN where no step was taken or ``method="lm"``).
        kernel: run the compiled kernel of :mod:`gspfk.newton_kernel` (the same algorithm, 4x
            faster on 4000 poses than these tensor operations). ``None``: wherever it can, i.e.
            ``method="newton"`` on float64 CPU tensors with numba present; ``False``: never.

    Returns:
        ``(x, R, err_mm, iterations)`` (and ``det``), flat.
    """
    if (
        kernel is not False
        and method == "newton"
        and target.dtype == torch.float64
        and target.device.type == "cpu"
        and x.dtype == R.dtype == torch.float64
        and newton_kernel.enabled()
    ):
        out = newton_kernel.newton_solve_kernel(
            g, target, x, R, tol_mm=tol_mm, max_iter=max_iter, det_min=det_min, damping=damping
        )
        return out if return_det else out[:4]
    n = target.shape[0]
    cdtype, dev = target.dtype, target.device
    # Scale rotation columns by a platform radius so that the singularity test compares like with
    # like: rows of the scaled Jacobian are O(1), so |det| <= 8 (Hadamard) and a tiny |det| means
    # a near-singular configuration in any units.
    scale = torch.ones(6, dtype=cdtype, device=dev)
    scale[3:] = g.platform_radius_mm
    diverged_mm = 1e3 * float(target.abs().max().clamp_min(1.0)) if n else 1.0
    v = leg_vectors(g, x, R)
    # the leg vectors of the current iterates, kept so that each step's Jacobian reuses the ones
    # its residual was computed from (one leg_vectors call a step instead of two)
    arm, leg, lengths = v.arm_mm.clone(), v.leg_mm.clone(), v.lengths_mm.clone()
    res = lengths - target
    err = res.abs().amax(-1)
    last_det = torch.full((n,), float("nan"), dtype=cdtype, device=dev)
    iters = torch.zeros(n, dtype=torch.long, device=dev)
    active = err >= tol_mm
    lam = torch.full((n,), damping, dtype=cdtype, device=dev)
    for _ in range(max_iter):
        n_active = int(active.sum())
        if n_active == 0:
            break
        # Gather the still-active poses only once they are a minority; for small batches and
        # early iterations masking the whole batch is cheaper than indexing.
        gather = n_active < n // 2
        idx = active.nonzero().squeeze(-1) if gather else None
        xa, Ra, ra = (x[idx], R[idx], res[idx]) if gather else (x, R, res)
        tgt = target[idx] if gather else target
        va = LegVectors(arm[idx], leg[idx], lengths[idx]) if gather else LegVectors(arm, leg, lengths)
        Js = jacobian_from_vectors(va) / scale
        if method == "newton":
            LU, piv, info = torch.linalg.lu_factor_ex(Js)
            det = LU.diagonal(dim1=-2, dim2=-1).prod(-1).abs()
            near_sing = (info != 0) | ~(det > det_min)
            step = torch.linalg.lu_solve(LU, piv, -ra.unsqueeze(-1)).squeeze(-1)
            if gather:
                last_det[idx] = det
            else:
                last_det = torch.where(active, det, last_det)
            if bool(near_sing.any()):
                lam_a = torch.where(near_sing, torch.full_like(det, damping), torch.zeros_like(det))
                step = torch.where(near_sing[:, None], _lm_step(Js, ra, lam_a), step)
        else:
            lam_a = lam[idx] if gather else lam
            step = _lm_step(Js, ra, lam_a)
        step = step / scale
        ok = torch.isfinite(step).all(-1)
        step = torch.where(ok[:, None], step, torch.zeros_like(step))
        x_new = xa + step[:, :3]
        R_new = so3_exp(step[:, 3:]) @ Ra
        v_new = leg_vectors(g, x_new, R_new)
        r_new = v_new.lengths_mm - tgt
        e_new = r_new.abs().amax(-1)
        if method == "lm":
            accept = ok & ((r_new * r_new).sum(-1) < (ra * ra).sum(-1))
            lam_new = torch.where(accept, (lam_a / 10).clamp_min(1e-12), lam_a * 10)
            stalled = lam_new > 1e12
        else:
            accept = ok & torch.isfinite(e_new)
            # A plain Newton iterate that has run off (legs a thousand times longer than asked
            # for) will not come back; stop it rather than let it overflow.
            stalled = ~accept | (e_new > diverged_mm)
        act = active[idx] if gather else active
        accept = accept & act
        x_n = torch.where(accept[:, None], x_new, xa)
        R_n = torch.where(accept[:, None, None], R_new, Ra)
        r_n = torch.where(accept[:, None], r_new, ra)
        arm_n = torch.where(accept[:, None, None], v_new.arm_mm, va.arm_mm)
        leg_n = torch.where(accept[:, None, None], v_new.leg_mm, va.leg_mm)
        len_n = torch.where(accept[:, None], v_new.lengths_mm, va.lengths_mm)
        e_n = torch.where(accept, e_new, err[idx] if gather else err)
        still = act & (e_n >= tol_mm) & ~stalled
        if gather:
            x[idx], R[idx], res[idx], err[idx] = x_n, R_n, r_n, e_n
            arm[idx], leg[idx], lengths[idx] = arm_n, leg_n, len_n
            iters[idx] += 1
            active[idx] = still
            if method == "lm":
                lam[idx] = lam_new
        else:
            iters += act.long()
            x, R, res, err, active = x_n, R_n, r_n, e_n, still
            arm, leg, lengths = arm_n, leg_n, len_n
            if method == "lm":
                lam = torch.where(act, lam_new, lam)
    if return_det:
        return x, R, err, iters, last_det
    return x, R, err, iters
