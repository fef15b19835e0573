"""The Newton-Raphson / Levenberg-Marquardt loop shared by :mod:`gspfk.solver.fk` and :mod:`gspfk.modes.assembly`.

Each step solves ``J [dx; dw] = -(l(x, R) - l*)`` with the analytic Jacobian of :mod:`gspfk.ik`
and updates the pose on SO(3), ``R <- exp([dw]x) R``. Every pose stops on its own: below
``tol_mm``, after ``max_iter`` steps, or when a step is not finite or runs off.
"""

from __future__ import annotations

import torch

from ..ik import LegVectors, jacobian_from_vectors, leg_vectors
from ..rotations import so3_exp
from . import kernel as newton_kernel

__all__ = ["METHODS", "POLISH_STEPS", "newton_solve", "polish"]

#: The methods of the solver, plain Newton (damped only near singularities) and adaptive Levenberg-Marquardt.
METHODS = ("newton", "lm")


def _lm_step(Js: torch.Tensor, r: torch.Tensor, lam: torch.Tensor) -> torch.Tensor:
    """Levenberg-Marquardt step ``-(J^T J + lam diag(J^T J) + eps I)^-1 J^T r`` (Marquardt scaling)."""
    Jt = Js.transpose(-1, -2)
    JtJ = Jt @ Js
    d = JtJ.diagonal(dim1=-2, dim2=-1)
    A = JtJ + torch.diag_embed(lam[:, None] * d + 1e-12 * lam[:, None])
    return torch.linalg.solve_ex(A, -(Jt @ r.unsqueeze(-1)))[0].squeeze(-1)


#: Newton steps past ``tol_mm`` that :func:`polish` takes. The solver's policy polishes the answers
#: that its second tries or the certified modes settled (kept where they lower the residual), since
#: there a pose's error is about its residual over the Jacobian's smallest singular value; one that
#: had just met ``tol_mm`` = 1e-9 mm lay 1.4e-6 mm from its pose (one Table 1 pose in 20,000 with the
#: platform pivot, ``tests/test_fk.py``).
POLISH_STEPS = 2


def polish(g, target, x, R, err, mask) -> None:
    """:data:`POLISH_STEPS` Newton steps on the answers of ``mask`` ``(n,)`` bool, each kept where it
    lowers the residual: in place on ``x (n, 3)``, ``R (n, 3, 3)`` and ``err (n,)``, the leg residual."""
    idx = mask.to(x.device).nonzero().squeeze(-1)
    if idx.numel() == 0:
        return
    xs, Rs, es, _ = newton_solve(g, target[idx], x[idx].clone(), R[idx].clone(), tol_mm=0.0, max_iter=POLISH_STEPS)
    keep = es < err[idx]
    i = idx[keep]
    x[i], R[i], err[i] = xs[keep], Rs[keep], es[keep]


def newton_solve(
    g, target, x, R, *, tol_mm, max_iter, method="newton", det_min=1e-8, damping=1e-3, return_det=False, kernel=None
):
    """The batched solve on flat tensors, without input checks or autograd (call it under no_grad).

    Args:
        g: the platform, on the dtype and device of the poses.
        target: ``(n, 6)`` leg lengths, mm.
        x, R: ``(n, 3)``, ``(n, 3, 3)`` initial poses (updated in place where convenient).
        tol_mm, max_iter, method, det_min, damping: as :func:`gspfk.solver.fk.forward_kinematics`.
        return_det: also return ``|det|`` of the column-scaled Jacobian at each pose's last Newton
            step (NaN where no step was taken or ``method="lm"``).
        kernel: run the compiled kernel of :mod:`gspfk.newton.kernel` (the same algorithm, faster
            than these tensor operations: ``python -m benchmarks.bench_fk``). ``None``: wherever it can, i.e.
            on float64 CPU tensors with numba present (either method); ``False``: never.

    Returns:
        ``(x, R, err_mm, iterations)`` (and ``det``), flat.
    """
    if (
        kernel is not False
        and target.dtype == torch.float64
        and target.device.type == "cpu"
        and x.dtype == R.dtype == torch.float64
        and newton_kernel.enabled()
    ):
        out = newton_kernel.newton_solve_kernel(
            g, target, x, R, tol_mm=tol_mm, max_iter=max_iter, det_min=det_min, damping=damping, method=method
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
    res = v.lengths_mm - target
    # The state of every pose, one tensor each: the iterate, its residual, the leg vectors its
    # residual came from (each step's Jacobian reuses them: one leg_vectors call a step, not two),
    # and the bookkeeping. A step reads the still-active rows and writes them back once.
    state = {
        "x": x, "R": R, "res": res, "err": res.abs().amax(-1),
        "arm": v.arm_mm.clone(), "leg": v.leg_mm.clone(), "lengths": v.lengths_mm.clone(),
        "iters": torch.zeros(n, dtype=torch.long, device=dev),
        "det": torch.full((n,), float("nan"), dtype=cdtype, device=dev),
        "lam": torch.full((n,), damping, dtype=cdtype, device=dev),
    }  # fmt: skip
    state["active"] = state["err"] >= tol_mm
    for _ in range(max_iter):
        n_active = int(state["active"].sum())
        if n_active == 0:
            break
        # Gather the still-active poses only once they are a minority; for small batches and
        # early iterations masking the whole batch is cheaper than indexing.
        idx = state["active"].nonzero().squeeze(-1) if n_active < n // 2 else None
        rows = state if idx is None else {k: t[idx] for k, t in state.items()}
        new = _step(g, target if idx is None else target[idx], rows, scale, method=method, tol_mm=tol_mm,
                    det_min=det_min, damping=damping, diverged_mm=diverged_mm)  # fmt: skip
        if idx is None:
            state = new
        else:
            for k, t in new.items():
                state[k][idx] = t
    out = (state["x"], state["R"], state["err"], state["iters"])
    return out + (state["det"],) if return_det else out


def _step(g, tgt, s, scale, *, method, tol_mm, det_min, damping, diverged_mm):
    """One Newton (or LM) step of the poses in ``s`` (rows of the state, all or the active ones);
    rows that are not active come back unchanged."""
    act = s["active"]
    Js = jacobian_from_vectors(LegVectors(s["arm"], s["leg"], s["lengths"])) / scale
    ra = s["res"]
    det = s["det"]
    if method == "newton":
        LU, piv, info = torch.linalg.lu_factor_ex(Js)
        det_now = LU.diagonal(dim1=-2, dim2=-1).prod(-1).abs()
        near_sing = (info != 0) | ~(det_now > det_min)
        step = torch.linalg.lu_solve(LU, piv, -ra.unsqueeze(-1)).squeeze(-1)
        det = torch.where(act, det_now, det)
        if bool(near_sing.any()):
            lam_a = torch.where(near_sing, torch.full_like(det_now, damping), torch.zeros_like(det_now))
            step = torch.where(near_sing[:, None], _lm_step(Js, ra, lam_a), step)
    else:
        step = _lm_step(Js, ra, s["lam"])
    step = step / scale
    ok = torch.isfinite(step).all(-1)
    step = torch.where(ok[:, None], step, torch.zeros_like(step))
    x_new = s["x"] + step[:, :3]
    R_new = so3_exp(step[:, 3:]) @ s["R"]
    v_new = leg_vectors(g, x_new, R_new)
    r_new = v_new.lengths_mm - tgt
    e_new = r_new.abs().amax(-1)
    lam = s["lam"]
    if method == "lm":
        accept = ok & ((r_new * r_new).sum(-1) < (ra * ra).sum(-1))
        lam_new = torch.where(accept, (lam / 10).clamp_min(1e-12), lam * 10)
        stalled = lam_new > 1e12
        lam = torch.where(act, lam_new, lam)
    else:
        accept = ok & torch.isfinite(e_new)
        # A plain Newton iterate that has run off (legs a thousand times longer than asked
        # for) will not come back; stop it rather than let it overflow.
        stalled = ~accept | (e_new > diverged_mm)
    accept = accept & act
    a1, a2 = accept[:, None], accept[:, None, None]
    err = torch.where(accept, e_new, s["err"])
    return {
        "x": torch.where(a1, x_new, s["x"]), "R": torch.where(a2, R_new, s["R"]),
        "res": torch.where(a1, r_new, ra), "err": err,
        "arm": torch.where(a2, v_new.arm_mm, s["arm"]), "leg": torch.where(a2, v_new.leg_mm, s["leg"]),
        "lengths": torch.where(a1, v_new.lengths_mm, s["lengths"]),
        "iters": s["iters"] + act.long(), "det": det, "lam": lam,
        "active": act & (err >= tol_mm) & ~stalled,
    }  # fmt: skip
