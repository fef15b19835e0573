"""Forward kinematics with initial values from anywhere: home pose, the paper's ``torch.randn``,
a trained network or checkpoint (section 4.4(b), "learned initial value + Newton-Raphson"), an
explicit pose, or the previous pose of a trajectory (warm start).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import torch

from .geometry import GSPGeometry
from .kinematics import FKSolution, _check_legs, solve_forward_kinematics
from .rotations import euler_to_matrix, geodesic_angle

__all__ = ["forward_kinematics", "initial_poses", "newton_study", "solve_trajectory", "success_mask"]


def initial_poses(init, geom: GSPGeometry, leg_lengths_mm: torch.Tensor, *, generator=None):
    """Initial ``(position_mm (..., 3), rotation (..., 3, 3))`` for :func:`forward_kinematics`.

    ``init`` is one of:
      * ``"home"``: x = 0, R = I;
      * ``"randn"``: the paper's random initial value, ``torch.randn`` for the position (mm) and for
        XYZ Euler angles (rad), i.e. about 1 mm and 1 rad off the origin;
      * a ``(position_mm, rotation)`` pair (rotation as matrix or wxyz quaternion);
      * a trained model (anything with ``predict(leg_lengths_mm)``, e.g. :mod:`gspfk.nn` models);
      * the path of a checkpoint written by ``gspfk train``.
    """
    _check_legs(leg_lengths_mm)
    batch = leg_lengths_mm.shape[:-1]
    dt, dev = leg_lengths_mm.dtype, leg_lengths_mm.device
    if isinstance(init, str) and init == "home":
        return torch.zeros(batch + (3,), dtype=dt, device=dev), torch.eye(3, dtype=dt, device=dev).expand(
            batch + (3, 3)
        )
    if isinstance(init, str) and init == "randn":
        pos = torch.randn(batch + (3,), generator=generator, dtype=torch.float64).to(dt)
        eul = torch.randn(batch + (3,), generator=generator, dtype=torch.float64)
        return pos.to(dev), euler_to_matrix(eul).to(dtype=dt, device=dev)
    if isinstance(init, (str, os.PathLike)):
        path = Path(init)
        if not path.exists():
            raise ValueError(
                "init must be 'home', 'randn', a (position, rotation) pair, a model or a checkpoint path; "
                f"{init!r} is none of these"
            )
        from .train import load_checkpoint  # learning stack only when a checkpoint is asked for

        model, _ = load_checkpoint(path)
        return initial_poses(model, geom, leg_lengths_mm)
    if isinstance(init, (tuple, list)) and len(init) == 2:
        return init[0], init[1]
    if hasattr(init, "predict"):
        from .train import predict

        p, R = predict(init, leg_lengths_mm.reshape(-1, 6))
        return p.reshape(batch + (3,)).to(dtype=dt, device=dev), R.reshape(batch + (3, 3)).to(dtype=dt, device=dev)
    raise TypeError(f"unsupported init of type {type(init).__name__}")


def forward_kinematics(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    init="home",
    tol: float = 1e-4,
    max_iter: int = 50,
    *,
    method: str = "newton",
    generator: torch.Generator | None = None,
    **solver_kwargs,
) -> FKSolution:
    """Solve the FKP: the pose whose leg lengths are ``leg_lengths_mm`` ``(..., 6)``.

    Newton-Raphson from the initial values ``init`` (see :func:`initial_poses`) to ``tol`` mm on the
    max leg residual; see :func:`gspfk.kinematics.solve_forward_kinematics` for the solver, the
    damping and the fields of the returned :class:`FKSolution`. Check ``sol.converged``: a pose
    that did not converge is returned as the last iterate, flagged ``False``.
    """
    x0, R0 = initial_poses(init, geom, leg_lengths_mm, generator=generator)
    return solve_forward_kinematics(
        geom, leg_lengths_mm, x0, R0, tol=tol, max_iter=max_iter, method=method, **solver_kwargs
    )


def solve_trajectory(geom: GSPGeometry, leg_lengths_mm: torch.Tensor, init="home", **kwargs) -> FKSolution:
    """Warm-started FK along a trajectory: ``(T, ..., 6)`` leg lengths; step t starts from the
    solution of step t - 1 (step 0 from ``init``). Returns an :class:`FKSolution` of shape ``(T, ...)``."""
    _check_legs(leg_lengths_mm)
    sols = []
    prev = init
    for t in range(leg_lengths_mm.shape[0]):
        sol = forward_kinematics(geom, leg_lengths_mm[t], prev, **kwargs)
        sols.append(sol)
        prev = (sol.position_mm, sol.rotation)
    return FKSolution(*(torch.stack([getattr(s, f) for s in sols]) for f in FKSolution.__dataclass_fields__))


def success_mask(
    sol: FKSolution, gt_position_mm, gt_rotation, pos_tol_mm: float = 1.0, rot_tol_deg: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(success, other_branch)`` masks: converged *and* within ``pos_tol_mm`` / ``rot_tol_deg`` of
    the ground truth (Table 5's "<1 mm and <1 deg"), and converged to another assembly mode."""
    near = (torch.linalg.norm(sol.position_mm.double() - gt_position_mm.double(), dim=-1) < pos_tol_mm) & (
        geodesic_angle(sol.rotation.double(), gt_rotation.double()) < math.radians(rot_tol_deg)
    )
    return sol.converged & near, sol.converged & ~near


def newton_study(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    gt_position_mm: torch.Tensor,
    gt_rotation: torch.Tensor,
    inits: dict,
    tols=(1e-1, 1e-2, 1e-3, 1e-4),
    max_iter: int = 50,
    method: str = "newton",
    seed: int = 0,
) -> list[dict]:
    """Fig. 8 / Table 4: for every initialiser and precision level, success rate (converged and
    within 1 mm / 1 deg of the ground truth), converged-elsewhere rate (another assembly mode), mean
    iterations, the batched solve time, and the E-trans / E-rot of the initial values. ``inits`` maps a name to anything
    :func:`initial_poses` takes; the initial values are computed once per initialiser (the
    network time is reported separately as ``init_s``)."""
    import time

    rows = []
    for name, init in inits.items():
        t0 = time.perf_counter()
        x0, R0 = initial_poses(init, geom, leg_lengths_mm, generator=torch.Generator().manual_seed(seed))
        init_s = time.perf_counter() - t0
        # E-trans / E-rot of the initial values themselves (eqs. 20-21), before any Newton step
        e_trans = float(torch.linalg.norm(x0.double() - gt_position_mm.double(), dim=-1).mean())
        e_rot = math.degrees(float(geodesic_angle(R0.double(), gt_rotation.double()).mean()))
        for tol in tols:
            t0 = time.perf_counter()
            sol = solve_forward_kinematics(geom, leg_lengths_mm, x0, R0, tol=tol, max_iter=max_iter, method=method)
            solve_s = time.perf_counter() - t0
            ok, branch = success_mask(sol, gt_position_mm, gt_rotation)
            rows.append(
                {
                    "init": name,
                    "tol_mm": tol,
                    "success_pct": 100 * float(ok.double().mean()),
                    "other_branch_pct": 100 * float(branch.double().mean()),
                    "not_converged_pct": 100 * float((~sol.converged).double().mean()),
                    "mean_iterations": float(sol.iterations.double().mean()),
                    "solve_s": solve_s,
                    "init_s": init_s,
                    "init_e_trans_mm": e_trans,
                    "init_e_rot_deg": e_rot,
                    "n": int(ok.numel()),
                }
            )
    return rows
