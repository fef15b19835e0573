"""The local mode search of exact FK: other solutions with the same legs near a given one.

Near the singular surface det J = 0 a second solution with the same legs can hide a few mm away,
along the direction in which the Jacobian is nearly singular. :func:`nearby_modes` searches only
there, which is what :func:`~gspfk.solver.fk.forward_kinematics` needs to decide whether an answer is
*ambiguous*; every assembly mode of a set of legs is :func:`gspfk.modes.assembly.assembly_modes`.
"""

from __future__ import annotations

import math

import torch

from ..geometry import GSPGeometry
from ..ik import jacobian_from_vectors, leg_vectors
from ..newton.loop import newton_solve
from ..rotations import geodesic_angle, so3_exp
from ..workspace import WorkspaceBox

__all__ = ["STEP_FRACTIONS", "nearby_modes"]

#: Start offsets along the weak directions, as fractions of the platform radius (on the paper's
#: platform 3-100 mm). The largest finds second solutions 60-100 mm away: on platforms of the design
#: family (gspfk.platforms) two such cases were missed with offsets up to half of it.
STEP_FRACTIONS = (0.003, 0.006, 0.012, 0.024, 0.048, 0.096)


def nearby_modes(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    position_mm: torch.Tensor,
    rotation: torch.Tensor,
    *,
    box: WorkspaceBox | None = None,
    steps_mm=None,
    n_directions: int = 1,
    max_iter: int = 15,
    method: str = "newton",
    tol_mm: float | None = None,
    distinct_mm: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Other solutions near given ones, searched along the Jacobian's weakest direction.

    Near the singular surface det J = 0 two solutions with the same legs approach each other along
    the right singular vector of the smallest singular value of J (column-scaled so that rotations
    and translations compare). From each solution, Levenberg-Marquardt is started at
    ``+-s`` along that direction for every ``s`` in ``steps_mm`` (and along the two weakest
    directions), and every converged start that lands elsewhere is a second solution.

    Args:
        geom: the platform.
        leg_lengths_mm: ``(N, 6)``.
        position_mm, rotation: ``(N, 3)``, ``(N, 3, 3)``: one solution per set of legs.
        steps_mm: start offsets along the weak directions (scaled units: mm, and mm at the platform
            radius); ``None``: :data:`STEP_FRACTIONS` of the platform radius.
        tol_mm: leg residual a second solution must reach, mm; ``None``: 1e-9 of the longest leg.
        distinct_mm: a solution closer than this (position, or rotation times the platform
            radius) counts as the same one; ``None``: 1e-5 of the platform radius.

    Returns:
        ``(found (N,) bool, other_position_mm (N, 3), other_rotation (N, 3, 3))``: for each input,
        whether another solution was found, and the nearest such (the input pose where none was).
    """
    n = leg_lengths_mm.shape[0]
    g = geom.to(dtype=torch.float64, device="cpu")
    legs = leg_lengths_mm.detach().double().cpu()
    x, R = position_mm.detach().double().cpu(), rotation.detach().double().cpu()
    found = torch.zeros(n, dtype=torch.bool)
    ox, oR = x.clone(), R.clone()
    if n == 0:
        return found, ox, oR
    radius = float(g.platform_radius_mm)
    # defaults in the platform's own scale: the same search in mm and in m
    steps_mm = [f * radius for f in STEP_FRACTIONS] if steps_mm is None else steps_mm
    tol_mm = 1e-9 * float(legs.abs().max()) if tol_mm is None else tol_mm
    distinct_mm = 1e-5 * radius if distinct_mm is None else distinct_mm
    scale = torch.tensor([1.0, 1.0, 1.0, radius, radius, radius], dtype=torch.float64)
    with torch.no_grad():
        Js = jacobian_from_vectors(leg_vectors(g, x, R)) / scale
        _, _, Vh = torch.linalg.svd(Js)
        dirs = Vh[:, -n_directions:, :]  # (n, d, 6): the weakest directions, scaled coordinates
        s = torch.tensor([float(v) for v in steps_mm], dtype=torch.float64)
        offsets = torch.cat([s, -s])  # (2S,)
        d = (offsets[None, None, :, None] * dirs[:, :, None, :]).reshape(n, -1, 6) / scale  # (n, 4S, 6)
        k = d.shape[1]
        xs = (x[:, None] + d[..., :3]).reshape(-1, 3)
        Rs = (so3_exp(d[..., 3:]) @ R[:, None]).reshape(-1, 3, 3)
        target = legs[:, None].expand(n, k, 6).reshape(-1, 6)
        xs, Rs, err, _ = newton_solve(
            g, target, xs, Rs, tol_mm=tol_mm, max_iter=max_iter, method=method, det_min=1e-8, damping=1e-3
        )
        xs, Rs, err = xs.reshape(n, k, 3), Rs.reshape(n, k, 3, 3), err.reshape(n, k)
        dist = torch.maximum(
            torch.linalg.norm(xs - x[:, None], dim=-1),
            radius * geodesic_angle(Rs, R[:, None].expand(n, k, 3, 3)),
        )
        other = (err < tol_mm) & (dist > distinct_mm)
        if box is not None:
            other &= box.contains(xs, Rs)
        found = other.any(-1)
        dist = torch.where(other, dist, torch.full_like(dist, math.inf))
        j = dist.argmin(-1)
        sel = torch.arange(n)
        ox = torch.where(found[:, None], xs[sel, j], x)
        oR = torch.where(found[:, None, None], Rs[sel, j], R)
    return found, ox, oR
