"""Exact FK along a trajectory: each step warm-started from the solution of the step before."""

from __future__ import annotations

from dataclasses import fields

import torch

from ..geometry import GSPGeometry
from ..ik import check_leg_lengths
from .fk import forward_kinematics
from .solution import FKSolution

__all__ = ["solve_trajectory"]


def solve_trajectory(geom: GSPGeometry, leg_lengths_mm: torch.Tensor, init="home", **kwargs) -> FKSolution:
    """Warm-started FK along a trajectory.

    Args:
        geom: the platform.
        leg_lengths_mm: ``(T, ..., 6)`` leg lengths, one set per time step, mm.
        init: initial values of step 0 (as :func:`~gspfk.solver.fk.forward_kinematics`); step t starts from the
            solution of step t - 1.
        kwargs: passed to :func:`~gspfk.solver.fk.forward_kinematics` (``tol_mm``, ``max_iter``, ``method``, ...).

    Returns:
        :class:`~gspfk.solver.solution.FKSolution` of shape ``(T, ...)``.
    """
    check_leg_lengths(leg_lengths_mm)
    if leg_lengths_mm.dim() < 2:
        raise ValueError(f"leg_lengths_mm must have shape (T, ..., 6), got {tuple(leg_lengths_mm.shape)}")
    if leg_lengths_mm.shape[0] == 0:
        raise ValueError("leg_lengths_mm has no time steps (shape (0, ..., 6)): give at least one set of legs")
    sols = []
    prev = init
    for t in range(leg_lengths_mm.shape[0]):
        sol = forward_kinematics(geom, leg_lengths_mm[t], prev, **kwargs)
        sols.append(sol)
        prev = (sol.position_mm, sol.rotation)
    out = {f.name: [getattr(s, f.name) for s in sols] for f in fields(FKSolution)}
    margins = out.pop("limit_margins")
    sol = FKSolution(**{k: torch.stack(v) for k, v in out.items()})
    if margins[0] is not None:
        sol.limit_margins = type(margins[0])(*(torch.stack(m) for m in zip(*margins, strict=True)))
    return sol
