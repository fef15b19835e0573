"""Reference solutions for lesson 08 (Newton-Raphson refinement of forward kinematics)."""

from __future__ import annotations

import math

import torch

from ...geometry import GSPGeometry
from ...ik import inverse_kinematics, leg_jacobian
from ...rotations import so3_exp


def newton_step(
    geom: GSPGeometry, leg_lengths_mm: torch.Tensor, position_mm: torch.Tensor, rotation: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One Newton step on the leg residuals ``r = IK(x, R) - l``: solve ``J [dx; dw] = -r`` and
    update ``x <- x + dx``, ``R <- exp([dw]x) R``. Shapes ``(6,), (3,), (3, 3) -> (3,), (3, 3)``."""
    r = inverse_kinematics(geom, position_mm, rotation) - leg_lengths_mm  # (6,) mm
    J = leg_jacobian(geom, position_mm, rotation)  # (6, 6): columns dx (mm/mm), dw (mm/rad)
    step = torch.linalg.solve(J, -r)
    return position_mm + step[:3], so3_exp(step[3:]) @ rotation


def line_search_step(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    position_mm: torch.Tensor,
    rotation: torch.Tensor,
    c: float = 1e-4,
) -> tuple[torch.Tensor, torch.Tensor]:
    """A Newton step with Armijo backtracking on ``f = |r|^2 / 2``: the first ``alpha`` of
    1, 1/2, 1/4, ..., 2^-20 with ``f(alpha) <= (1 - 2 c alpha) f(0)`` (the Newton direction's
    directional derivative is ``-2 f(0)``); the start unchanged if none qualifies."""
    r = inverse_kinematics(geom, position_mm, rotation) - leg_lengths_mm
    f0 = 0.5 * float(r @ r)
    step = torch.linalg.solve(leg_jacobian(geom, position_mm, rotation), -r)
    alpha = 1.0
    for _ in range(21):
        x = position_mm + alpha * step[:3]
        R = so3_exp(alpha * step[3:]) @ rotation
        r_new = inverse_kinematics(geom, x, R) - leg_lengths_mm
        f = 0.5 * float(r_new @ r_new)
        if math.isfinite(f) and f <= (1.0 - 2.0 * c * alpha) * f0:
            return x, R
        alpha *= 0.5
    return position_mm, rotation


def convergence_order(errors_mm: torch.Tensor) -> float:
    """The order ``p`` of ``e_{k+1} = C e_k^p`` from the last three errors of a sequence ``(K,)``,
    ``K >= 3``: ``p = log(e_K / e_{K-1}) / log(e_{K-1} / e_{K-2})``."""
    e = torch.as_tensor(errors_mm, dtype=torch.float64)
    return float(torch.log(e[-1] / e[-2]) / torch.log(e[-2] / e[-3]))
