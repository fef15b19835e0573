"""The local mode search of exact FK: other solutions with the same legs near a given one.

Near the singular surface det J = 0 a second solution with the same legs can hide a few mm away,
along the direction in which the Jacobian is nearly singular. :func:`nearby_modes` searches only
there, which is what :func:`~gspfk.solver.fk.forward_kinematics` needs to decide whether an answer is
*ambiguous*; every assembly mode of a set of legs is :func:`gspfk.modes.assembly.assembly_modes`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..geometry import GSPGeometry
from ..ik import jacobian_from_vectors, leg_vectors
from ..newton import kernel as newton_kernel
from ..newton.lean import box_edges
from ..newton.loop import newton_solve
from ..workspace import WorkspaceBox

__all__ = ["STEP_FRACTIONS", "nearby_modes", "pose_distance"]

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
    if n == 0:
        return torch.zeros(0, dtype=torch.bool), x.clone(), R.clone()
    radius = float(g.platform_radius_mm)
    # defaults in the platform's own scale: the same search in mm and in m
    steps = np.array([f * radius for f in STEP_FRACTIONS] if steps_mm is None else steps_mm, dtype=np.float64)
    tol_mm = 1e-9 * float(legs.abs().max()) if tol_mm is None else tol_mm
    distinct_mm = 1e-5 * radius if distinct_mm is None else distinct_mm
    # (NumPy for the directions and the distances: a few dozen answers, where a torch operation costs
    # more than its work)
    scale = np.array([1.0, 1.0, 1.0, radius, radius, radius])
    xn, Rn = x.numpy(), R.numpy()
    with torch.no_grad():
        Js = jacobian_from_vectors(leg_vectors(g, x, R)).numpy() / scale
    dirs = np.linalg.svd(Js)[2][:, 6 - n_directions :, :]  # (n, d, 6): the weakest directions, scaled coordinates
    offsets = np.concatenate([steps, -steps])  # (2S,)
    d = (offsets[None, None, :, None] * dirs[:, :, None, :]).reshape(n, -1, 6) / scale  # (n, k, 6)
    k = d.shape[1]
    xs = torch.from_numpy((xn[:, None] + d[..., :3]).reshape(-1, 3))
    Rs = torch.from_numpy((_so3_exp(d[..., 3:].reshape(-1, 3)).reshape(n, k, 3, 3) @ Rn[:, None]).reshape(-1, 3, 3))
    target = legs[:, None].expand(n, k, 6).reshape(-1, 6)
    kw = dict(tol_mm=tol_mm, max_iter=max_iter, method=method, det_min=1e-8, damping=1e-3)
    with torch.no_grad():
        if newton_kernel.enabled():  # (the box test in the kernel's own pass)
            edges = None if box is None else box_edges(box, box)
            xs, Rs, err, _, _, *flags = newton_kernel.newton_solve_kernel(g, target, xs, Rs, edges=edges, **kw)
            inside = (flags[0] & newton_kernel.IN_BOX) != 0 if flags else True
        else:
            xs, Rs, err, _ = newton_solve(g, target, xs, Rs, **kw)
            inside = box.contains(xs, Rs) if box is not None else True
    other = ((err < tol_mm) & inside).numpy().reshape(n, k)
    xs, Rs = xs.numpy().reshape(n, k, 3), Rs.numpy().reshape(n, k, 3, 3)
    dist = pose_distance(radius, xs, Rs, xn[:, None], Rn[:, None])
    other &= dist > distinct_mm
    found = other.any(-1)
    j = np.where(other, dist, math.inf).argmin(-1)
    sel = np.arange(n)
    ox = np.where(found[:, None], xs[sel, j], xn)
    oR = np.where(found[:, None, None], Rs[sel, j], Rn)
    return torch.from_numpy(found), torch.from_numpy(ox), torch.from_numpy(oR)


def pose_distance(radius_mm: float, x1, R1, x2, R2) -> np.ndarray:
    """Pose distance in the platform's scale: max(position, ``radius_mm`` x rotation angle), NumPy.

    The angle of ``M = R1^T R2`` as :func:`gspfk.rotations.geodesic_angle` takes it, ``atan2(|vee(M -
    M^T)| / 2, (tr M - 1) / 2)``, with ``tr M`` the sum of ``R1 * R2`` and ``vee(M - M^T)`` the sum of
    the cross products of the rows of ``R2`` and ``R1`` (each row pair adds ``v u^T - u v^T``; written
    out by columns: ``np.cross`` costs more than its work on a few hundred rows)."""
    v = cross3(R2, R1).sum(-2)
    s = 0.5 * np.sqrt((v * v).sum(-1))
    c = 0.5 * ((R1 * R2).sum((-1, -2)) - 1.0)
    dx = x1 - x2
    return np.maximum(np.sqrt((dx * dx).sum(-1)), radius_mm * np.arctan2(s, c))


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (size 3), written out by columns: ``np.cross`` costs more than
    its work on the few hundred rows of the solver's NumPy steps."""
    return a[..., _I1] * b[..., _I2] - a[..., _I2] * b[..., _I1]


_I1, _I2 = np.array([1, 2, 0]), np.array([2, 0, 1])


def _so3_exp(w: np.ndarray) -> np.ndarray:
    """``(m, 3) -> (m, 3, 3)``: :func:`gspfk.rotations.so3_exp`'s formula in NumPy (the starts of a
    few dozen answers, where each torch operation costs more than its work)."""
    th2 = (w * w).sum(-1)
    small = th2 < 1e-8
    th2_s = np.where(small, 1.0, th2)
    th_s = np.sqrt(th2_s)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(th_s) / th_s)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(th_s)) / th2_s)
    out = b[:, None, None] * (w[:, :, None] * w[:, None, :])
    out[:, _DIAG, _DIAG] += (1.0 - b * th2)[:, None]
    aw = a[:, None] * w
    out[:, 0, 1] -= aw[:, 2]
    out[:, 0, 2] += aw[:, 1]
    out[:, 1, 0] += aw[:, 2]
    out[:, 1, 2] -= aw[:, 0]
    out[:, 2, 0] -= aw[:, 1]
    out[:, 2, 1] += aw[:, 0]
    return out


_DIAG = np.arange(3)
