"""Reference solutions for lesson 12 (your platform: the stroke a box of positions needs, the
safe radius of a pose under stroke and joint limits, the mirror mode of a platform with tilted planes)."""

from __future__ import annotations

import torch

from ...geometry import GSPGeometry
from ...platform import Platform


def stroke_for_box(
    geometry: GSPGeometry, rotation: torch.Tensor, lower_mm: torch.Tensor, upper_mm: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The shortest and longest length each leg takes over every position ``x`` of the box
    ``lower_mm <= x <= upper_mm`` (``(3,)`` each) at the fixed orientation ``rotation`` ``(3, 3)``:
    ``(min_mm (6,), max_mm (6,))``, exact.

    At fixed R the leg vector is ``x - c_i`` with ``c_i = a_i - R (b_i - p) - p``: leg i's length is
    the distance from ``x`` to the point ``c_i``. Its minimum over a box is the distance from ``c_i``
    to the box (clamp ``c_i`` into it); its maximum, of a convex function, is at a corner: per axis
    the bound farther from ``c_i``."""
    g = geometry.to(dtype=torch.float64)
    R = rotation.to(torch.float64)
    lo, hi = lower_mm.to(torch.float64), upper_mm.to(torch.float64)
    p = g.pivot_mm
    c = g.base_points_mm - (g.top_points_mm - p) @ R.T - p  # (6, 3)
    nearest = torch.minimum(torch.maximum(c, lo), hi)
    farthest = torch.maximum((lo - c).abs(), (hi - c).abs())
    return torch.linalg.norm(nearest - c, dim=-1), torch.linalg.norm(farthest, dim=-1)


def safe_radius_mm(platform: Platform, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """The radius of the largest ball of positions about each pose, at its fixed orientation, in
    which every pose respects the platform's stroke and joint limits: ``(N, 3), (N, 3, 3) -> (N,)`` mm
    (for feasible poses).

    At fixed R each limit is a set of leg vectors ``v = x - c_i``: the stroke a spherical shell
    ``l_min <= |v| <= l_max``, each joint a cone ``angle(v, n) <= alpha`` (the base axis ``n``, or the
    top axis turned by R), all with apex ``c_i``. The distance from a point inside an intersection to
    its boundary is the smallest distance to the boundary of one of the sets: ``|v| - l_min``,
    ``l_max - |v|``, and ``|v| sin(alpha - beta)`` for a cone (``beta`` the angle of ``v`` to its axis)."""
    g, lim = platform.geometry.to(dtype=torch.float64), platform.limits
    R = rotation.to(torch.float64)
    x = position_mm.to(torch.float64)
    v = x[:, None, :] + (g.top_points_mm - g.pivot_mm) @ R.transpose(-1, -2) + g.pivot_mm - g.base_points_mm
    length = torch.linalg.norm(v, dim=-1)  # (N, 6)

    def t(vals):
        return torch.tensor(vals, dtype=torch.float64)

    parts = [length - t(lim.leg_min_mm), t(lim.leg_max_mm) - length]
    base_axes = t(lim.base_axes) / torch.linalg.norm(t(lim.base_axes), dim=-1, keepdim=True)
    top_axes = t(lim.top_axes) / torch.linalg.norm(t(lim.top_axes), dim=-1, keepdim=True)
    for axes, max_deg in (
        (base_axes.expand_as(v), lim.base_max_deg),
        (top_axes @ R.transpose(-1, -2), lim.top_max_deg),
    ):
        beta = torch.atan2(torch.linalg.cross(v, axes, dim=-1).norm(dim=-1), (v * axes).sum(-1))
        parts.append(length * torch.sin(torch.deg2rad(t(max_deg)) - beta))
    return torch.stack(parts, -1).amin(dim=(-1, -2))


def _plane(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A point on the plane of six coplanar points and its unit normal."""
    centre = points.mean(0)
    normal = torch.linalg.svd(points - centre).Vh[-1]
    return centre, normal


def mirror_mode(
    geometry: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The mirror assembly mode of poses ``(N, 3), (N, 3, 3)`` of a platform whose base points are
    coplanar and whose top points are coplanar (any planes, the pivot anywhere): the pose whose top
    hinge points are the mirror images of the given pose's through the base plane.

    With ``S(y) = S_b y + 2 n_b (n_b . a0)`` the reflection through the base plane (point ``a0``,
    normal ``n_b``, ``S_b = I - 2 n_b n_b^T``) and ``S_t = I - 2 n_t n_t^T`` the linear reflection of
    the top plane (point ``q``, normal ``n_t``, home frame): ``R' = S_b R S_t`` and
    ``x' = S_b R (I - S_t)(q - p) + S(p + x) - p``. The legs are unchanged: ``S`` fixes every ``a_i``."""
    g = geometry.to(dtype=torch.float64)
    a0, nb = _plane(g.base_points_mm)
    q, nt = _plane(g.top_points_mm)
    eye = torch.eye(3, dtype=torch.float64)
    Sb, St = eye - 2 * torch.outer(nb, nb), eye - 2 * torch.outer(nt, nt)
    R = rotation.to(torch.float64)
    x = position_mm.to(torch.float64)
    p = g.pivot_mm
    mirrored = (p + x) @ Sb.T + 2 * nb * (nb @ a0)
    x_new = (R @ ((eye - St) @ (q - p))) @ Sb.T + mirrored - p
    return x_new, Sb @ R @ St
