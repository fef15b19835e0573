"""Reference solutions for lesson 10 (calibration: a weighted damped step, the gauge of a height
gauge, leg offsets from a few positions)."""

from __future__ import annotations

import torch

from ...geometry import GSPGeometry
from ...ik import leg_jacobian
from ...solver.fk import forward_kinematics


def weighted_lm_step(J: torch.Tensor, r: torch.Tensor, w: torch.Tensor, lam: float) -> torch.Tensor:
    """The Levenberg-Marquardt step (Marquardt's scaling) for the weighted cost
    ``1/2 sum_j w_j r_j^2``: ``(J^T W J + lam diag(J^T W J)) d = -J^T W r`` with ``W = diag(w)``.
    Shapes ``(m, n), (m,), (m,), float -> (n,)``."""
    A = J.T @ (w[:, None] * J)
    return torch.linalg.solve(A + lam * torch.diag(A.diagonal()), -(J.T @ (w * r)))


def height_gauge(geom: GSPGeometry) -> torch.Tensor:
    """A basis ``(42, 6)`` of the motions of ``theta = (a_1..a_6, b_1..b_6, o_1..o_6)`` that change
    no measured height (z of the position) to first order at any pose: the turn of the top points
    about the pivot (3), a horizontal shift of the base (2) and a turn of the base about the
    vertical axis (1)."""
    arm = geom.top_points_mm - geom.pivot_mm
    e = torch.eye(3, dtype=torch.float64)
    zeros18 = torch.zeros(18, dtype=torch.float64)
    cols = [torch.cat([zeros18, torch.linalg.cross(e[k].expand(6, 3), arm).flatten()]) for k in range(3)]
    cols += [torch.cat([e[k].expand(6, 3).flatten(), zeros18]) for k in range(2)]
    cols.append(torch.cat([torch.linalg.cross(e[2].expand(6, 3), geom.base_points_mm).flatten(), zeros18]))
    basis = torch.stack(cols, dim=1)  # (36, 6): the offsets take no part
    return torch.cat([basis, torch.zeros(6, 6, dtype=torch.float64)])


def offsets_from_positions(
    geom: GSPGeometry, leg_readings_mm: torch.Tensor, position_mm: torch.Tensor, max_iter: int = 20
) -> torch.Tensor:
    """The six leg offsets ``(6,)`` mm (readings = true lengths + offsets) of a platform whose hinge
    points ``geom`` are known, from readings ``(N, 6)`` and measured positions ``(N, 3)`` only:
    Gauss-Newton on the FK residual ``FK(readings - o) - positions`` in the 6 unknowns ``o``, with
    ``d x / d o = -(J^-1)[:3]`` from the leg Jacobian at each solution."""
    o = torch.zeros(6, dtype=torch.float64)
    for _ in range(max_iter):
        sol = forward_kinematics(geom, leg_readings_mm - o, tol_mm=1e-12, box=None)
        r = (sol.position_mm - position_mm).flatten()  # (3N,)
        J = leg_jacobian(geom, sol.position_mm, sol.rotation)  # (N, 6, 6)
        dx_do = -torch.linalg.inv(J)[:, :3, :].reshape(-1, 6)  # (3N, 6)
        step = torch.linalg.lstsq(dx_do, -r[:, None]).solution[:, 0]
        o = o + step
        if float(step.abs().max()) < 1e-12:
            break
    return o
