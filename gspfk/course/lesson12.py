"""Exercises of lesson 12: your platform (the stroke a box of positions needs, the safe radius of a
pose under stroke and joint limits, the mirror mode of a platform whose base and top planes are tilted)."""

from __future__ import annotations

import math

import torch

from ..data import make_dataset
from ..geometry import GSPGeometry
from ..ik import inverse_kinematics
from ..platform import Limits, Platform, limit_margins
from ..platforms.file import load_platform
from ..rotations import euler_to_matrix, so3_exp
from ..solver.fk import forward_kinematics
from ..workspace import WorkspaceBox
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson12 as solutions

__all__ = ["check_mirror_mode", "check_safe_radius", "check_stroke_for_box", "random_ring_platform"]

_F64 = torch.float64


def _uniform(g: torch.Generator, lo: float, hi: float, *shape) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(*shape, generator=g, dtype=_F64)


def _ring_angles(g: torch.Generator, gap_deg: float) -> list[float]:
    """Six angles in pairs about three centres 120 deg apart, jittered (no symmetry left)."""
    centres = torch.tensor([0.0, 120.0, 240.0], dtype=_F64) + _uniform(g, -180, 180, 1)
    half = gap_deg / 2 + _uniform(g, -4, 4, 3)
    pairs = torch.stack([centres - half, centres + half], -1).flatten()
    return (pairs + _uniform(g, -3, 3, 6)).tolist()


def random_ring_platform(g: torch.Generator, *, joints: bool = True) -> Platform:
    """A random hexapod from two rings (radius 150-700 mm, height 0.6-1.2 of the base radius,
    the pivot anywhere near the top ring), with a stroke about its home legs and, with ``joints``,
    joint axes along the home legs turned by up to 5 deg and cone limits of 14-30 deg."""
    rb = float(_uniform(g, 150, 700, 1))
    geom = GSPGeometry.from_rings(
        rb, _ring_angles(g, float(_uniform(g, 15, 40, 1))), rb * float(_uniform(g, 0.45, 0.8, 1)),
        _ring_angles(g, float(_uniform(g, 70, 100, 1))), rb * float(_uniform(g, 0.6, 1.2, 1)),
        pivot=(torch.tensor([0.0, 0.0, 1.0], dtype=_F64) * rb * _uniform(g, 0.5, 1.3, 1)
               + rb * _uniform(g, -0.1, 0.1, 3)).tolist(),
    )  # fmt: skip
    home = geom.home_leg_lengths_mm
    stroke = float(home.mean()) * _uniform(g, 0.12, 0.3, 2, 6)
    limits = dict(leg_min_mm=(home - stroke[0]).tolist(), leg_max_mm=(home + stroke[1]).tolist())
    if joints:
        legs = geom.top_points_mm - geom.base_points_mm
        tilt = so3_exp(torch.randn(2, 6, 3, generator=g, dtype=_F64) * math.radians(5.0) / math.sqrt(3))
        axes = torch.einsum("kiab,ib->kia", tilt, legs / legs.norm(dim=-1, keepdim=True))
        limits.update(base_max_deg=_uniform(g, 14, 30, 6).tolist(), top_max_deg=_uniform(g, 14, 30, 6).tolist(),
                      base_axes=axes[0].tolist(), top_axes=axes[1].tolist())  # fmt: skip
    return Platform("random-rings", geom, WorkspaceBox(), Limits(**limits))


# ---------------------------------------------------------------------------- Exercise 1: stroke
def _stroke_cases(g: torch.Generator) -> list[Case]:
    """Random ring platforms at random orientations (up to 20 deg), boxes about home of 10-40% of
    the base radius, and the shipped small hexapod at home orientation."""
    cases = []
    small = load_platform("small-hexapod").geometry
    lo, hi = torch.tensor([-25.0, -30.0, -25.0], dtype=_F64), torch.tensor([30.0, 30.0, 35.0], dtype=_F64)
    cases.append(Case((small, torch.eye(3, dtype=_F64), lo, hi)))
    for _ in range(5):
        geom = random_ring_platform(g, joints=False).geometry
        size = float(geom.base_points_mm.norm(dim=-1).mean())
        R = euler_to_matrix(torch.deg2rad(_uniform(g, -20, 20, 3)))
        lo, hi = -size * _uniform(g, 0.1, 0.4, 3), size * _uniform(g, 0.1, 0.4, 3)
        cases.append(Case((geom, R, lo, hi)))
    return cases


def _corners(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    pick = torch.tensor([[(k >> d) & 1 for d in range(3)] for k in range(8)], dtype=torch.bool)
    return torch.where(pick, hi.to(_F64), lo.to(_F64))


def _ik_at_corners(geometry, rotation, lower_mm, upper_mm):
    corners = _corners(lower_mm, upper_mm)
    legs = inverse_kinematics(geometry, corners, rotation.to(_F64).expand(8, 3, 3))
    return legs.amin(0), legs.amax(0)


def _stroke_no_pivot(geometry, rotation, lower_mm, upper_mm):
    g = geometry.to(dtype=_F64)
    moved = GSPGeometry(g.base_points_mm, g.top_points_mm, torch.zeros(3, dtype=_F64))
    return solutions.stroke_for_box(moved, rotation, lower_mm, upper_mm)


check_stroke_for_box = register(
    Exercise(
        "stroke_for_box",
        "the stroke each leg needs to reach a whole box of positions at one orientation",
        solutions.stroke_for_box,
        _stroke_cases,
        compare=allclose(atol=1e-8, rtol=1e-10),
        mistakes=[
            Mistake(
                "corners_only",
                "your longest legs are right, your shortest are not: a leg's length is a distance to a point "
                "(section 3). Where does a box come closest to a point that lies outside it?",
                _ik_at_corners,
                recipe="the shortest length of leg i is the distance from c_i to the box: clamp c_i into "
                "[lower, upper] axis by axis and measure from there; only the longest is at a corner.",
            ),
            Mistake(
                "no_pivot",
                "right for a platform that turns about the base origin only: reread eq. (4) with the pivot, "
                "c_i = a_i - R (b_i - p) - p.",
                _stroke_no_pivot,
            ),
            Mistake(
                "transposed",
                "your centres c_i use R^T: the top point turns as R (b_i - p), with R acting on column vectors.",
                lambda geometry, R, lo, hi: solutions.stroke_for_box(geometry, R.transpose(-1, -2), lo, hi),
            ),
        ],
        forbidden=(_ik_at_corners,),
        idea="reread section 3: at a fixed orientation leg i's length is the distance from x to one point c_i. "
        "Ask where that distance is smallest and largest over a box, exactly (no sampling).",
        recipe="c_i = a_i - R (b_i - p) - p. Shortest: |clamp(c_i, lower, upper) - c_i|. Longest: per axis take "
        "max(|lower - c_i|, |upper - c_i|) and the norm of those three numbers (a convex function peaks at a corner).",
    )
)


# ---------------------------------------------------------------------------- Exercise 2: safe radius
def _feasible_poses(platform: Platform, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    size = float(platform.geometry.base_points_mm.norm(dim=-1).mean())
    box = WorkspaceBox.from_bounds(
        {**{k: [-0.15 * size, 0.15 * size] for k in ("x_mm", "y_mm", "z_mm")},
         **{k: [-8.0, 8.0] for k in ("rx_deg", "ry_deg", "rz_deg")}}
    )  # fmt: skip
    d = make_dataset(platform.geometry, n, seed=seed, box=box, keep=lambda x, R: platform.margins(x, R).feasible)
    return d.position_mm, d.rotation


def _radius_cases(g: torch.Generator) -> list[Case]:
    """Three random ring platforms with stroke and joint limits (the joints bind for most poses), the
    small hexapod, and 150 feasible poses of each."""
    platforms = [load_platform("small-hexapod")] + [random_ring_platform(g) for _ in range(3)]
    cases = []
    for p in platforms:
        x, R = _feasible_poses(p, 150, int(torch.randint(0, 2**30, (1,), generator=g)))
        cases.append(Case((p, x, R)))
    return cases


def _stroke_margin_call(platform, position_mm, rotation):
    m = limit_margins(platform, None, position_mm, rotation)
    return torch.minimum(m.leg_min_mm, m.leg_max_mm).amin(-1)


def _all_margins_min(platform, position_mm, rotation):
    return torch.stack(list(limit_margins(platform, None, position_mm, rotation)), -1).amin(dim=(-1, -2))


def _radius_variant(platform, position_mm, rotation, *, turn_top: bool = True, arc: bool = False):
    """The safe radius as a typical slip computes it: the top axes not turned by R, or the arc
    ``|v| (alpha - beta)`` instead of the chord ``|v| sin(alpha - beta)``."""
    g, lim = platform.geometry.to(dtype=_F64), platform.limits
    v = position_mm[:, None, :] + (g.top_points_mm - g.pivot_mm) @ rotation.transpose(-1, -2) + g.pivot_mm
    v = v - g.base_points_mm
    length = v.norm(dim=-1)
    parts = [length - torch.tensor(lim.leg_min_mm, dtype=_F64), torch.tensor(lim.leg_max_mm, dtype=_F64) - length]
    for axes, max_deg, turned in ((lim.base_axes, lim.base_max_deg, False), (lim.top_axes, lim.top_max_deg, turn_top)):
        n = torch.tensor(axes, dtype=_F64)
        n = n / n.norm(dim=-1, keepdim=True)
        n = n @ rotation.transpose(-1, -2) if turned else n.expand_as(v)
        beta = torch.atan2(torch.linalg.cross(v, n, dim=-1).norm(dim=-1), (v * n).sum(-1))
        gap = torch.deg2rad(torch.tensor(max_deg, dtype=_F64)) - beta
        parts.append(length * (gap if arc else torch.sin(gap)))
    return torch.stack(parts, -1).amin(dim=(-1, -2))


check_safe_radius = register(
    Exercise(
        "safe_radius",
        "the safe radius of a pose: the largest ball of positions about it inside the stroke and joint limits",
        solutions.safe_radius_mm,
        _radius_cases,
        compare=allclose(atol=1e-7, rtol=1e-9),
        mistakes=[
            Mistake(
                "degrees_as_mm",
                "a joint margin is an angle: a radius in mm needs the distance from the pose to the cone's surface, "
                "not the angle left to it (section 3 has the cone and its apex).",
                _all_margins_min,
                recipe="for a leg vector v at the angle beta to a cone's axis, the nearest point of the cone's "
                "surface is |v| sin(alpha - beta) away.",
            ),
            Mistake(
                "arc_length",
                "|v| (alpha - beta) is the length of an arc about the apex, not the shortest way out of the "
                "cone: the nearest point of the cone's surface lies along a straight line.",
                lambda p, x, R: _radius_variant(p, x, R, arc=True),
                recipe="drop a perpendicular from the point onto the cone's generating line: |v| sin(alpha - beta).",
            ),
            Mistake(
                "top_axes_fixed",
                "the top joint's axis turns with the platform (the platform file's convention): at a fixed "
                "orientation R its cone's axis is R m_i, not m_i.",
                lambda p, x, R: _radius_variant(p, x, R, turn_top=False),
            ),
        ],
        forbidden=(_stroke_margin_call,),
        idea="reread section 3: at a fixed orientation every limit of leg i is a set of positions x around one "
        "apex c_i (a shell for the stroke, a cone for each joint). The largest ball about a point inside an "
        "intersection of sets reaches the nearest boundary of any one of them.",
        recipe="v_i = x + R (b_i - p) + p - a_i. Per leg: |v| - l_min, l_max - |v|, and for each joint "
        "|v| sin(alpha - beta), beta the angle from v to the axis (the base axis n_i, the top axis R m_i). "
        "The radius is the smallest of these 24 numbers.",
    )
)


# ---------------------------------------------------------------------------- Exercise 3: mirror mode
def _tilted(points: torch.Tensor, g: torch.Generator, tilt_deg: float, shift_mm: torch.Tensor) -> torch.Tensor:
    centre = points.mean(0)
    Q = so3_exp(torch.randn(3, generator=g, dtype=_F64) * math.radians(tilt_deg) / math.sqrt(3))
    return (points - centre) @ Q.T + centre + shift_mm


def _mirror_cases(g: torch.Generator) -> list[Case]:
    """The small hexapod (base on z = 0, pivot on the top plane: the lesson's case), then ring
    platforms whose base plane is raised and tilted, whose top plane is tilted, and whose pivot lies
    off the top plane; 40 poses each, about home."""
    small = load_platform("small-hexapod").geometry
    cases = []
    for k in range(4):
        if k == 0:
            geom = small
        else:
            rings = random_ring_platform(g, joints=False).geometry
            size = float(rings.base_points_mm.norm(dim=-1).mean())
            base = _tilted(rings.base_points_mm, g, 15.0, torch.tensor([0.0, 0.0, 1.0], dtype=_F64) * 0.3 * size)
            top = _tilted(rings.top_points_mm, g, 15.0, 0.05 * size * torch.randn(3, generator=g, dtype=_F64))
            pivot = rings.pivot_mm + 0.2 * size * torch.randn(3, generator=g, dtype=_F64)
            geom = GSPGeometry(base, top, pivot)
        size = float(geom.base_points_mm.norm(dim=-1).mean())
        x = 0.1 * size * torch.randn(40, 3, generator=g, dtype=_F64)
        R = so3_exp(torch.randn(40, 3, generator=g, dtype=_F64) * math.radians(12.0) / math.sqrt(3))
        cases.append(Case((geom, x, R)))
    return cases


def _z_mirror(geometry, position_mm, rotation):
    Z = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=_F64))
    p = geometry.pivot_mm.to(_F64)
    return (p + position_mm) @ Z - p, Z @ rotation @ Z


def _reflections(geometry):
    g = geometry.to(dtype=_F64)
    a0, nb = solutions._plane(g.base_points_mm)
    q, nt = solutions._plane(g.top_points_mm)
    eye = torch.eye(3, dtype=_F64)
    return g, a0, nb, q, eye - 2 * torch.outer(nb, nb), eye - 2 * torch.outer(nt, nt)


def _no_offset_term(geometry, position_mm, rotation):
    g, a0, nb, _, Sb, St = _reflections(geometry)
    p = g.pivot_mm
    return (p + position_mm) @ Sb.T + 2 * nb * (nb @ a0) - p, Sb @ rotation @ St


def _through_origin(geometry, position_mm, rotation):
    g, _, _, q, Sb, St = _reflections(geometry)
    p = g.pivot_mm
    eye = torch.eye(3, dtype=_F64)
    return (rotation @ ((eye - St) @ (q - p))) @ Sb.T + (p + position_mm) @ Sb.T - p, Sb @ rotation @ St


def _mirror_not_rotation(geometry, position_mm, rotation):
    x, _ = solutions.mirror_mode(geometry, position_mm, rotation)
    _, _, _, _, Sb, _ = _reflections(geometry)
    return x, Sb @ rotation


def _same_pose_call(geometry, position_mm, rotation):
    """The one-line package answer: FK of the pose's own legs, started at the pose (the pose itself)."""
    legs = inverse_kinematics(geometry, position_mm, rotation)
    sol = forward_kinematics(geometry, legs, (position_mm, rotation), box=None, tol_mm=1e-10)
    return sol.position_mm, sol.rotation


check_mirror_mode = register(
    Exercise(
        "mirror_mode",
        "the mirror assembly mode of a platform with a raised, tilted base plane and a tilted top plane",
        solutions.mirror_mode,
        _mirror_cases,
        compare=allclose(atol=1e-7, rtol=1e-9),
        mistakes=[
            Mistake(
                "z_mirror",
                "that is the mirror of section 4's platform, whose base lies on z = 0 and whose pivot lies on the "
                "top plane. Here neither holds: find each plane from its six points.",
                _z_mirror,
                recipe="fit the base plane (a point a0, a unit normal n_b: the centroid and the last right "
                "singular vector of the centred points) and the top plane (q, n_t) the same way.",
            ),
            Mistake(
                "mirror_not_rotation",
                "your rotation has det = -1: a reflection of the top hinge points alone is not a motion of the "
                "platform. Undo it inside the platform's frame with the top plane's own reflection.",
                _mirror_not_rotation,
            ),
            Mistake(
                "no_offset_term",
                "right where the pivot lies on the top plane only. Write the mirrored top points "
                "S(R (b_i - p) + p + x) and split b_i - p into (b_i - q) + (q - p): the second part "
                "does not lie in the top plane.",
                _no_offset_term,
            ),
            Mistake(
                "through_origin",
                "your reflection goes through a plane through the origin: the base plane is raised, so the "
                "reflection through it has a constant part (it must leave every point of the base plane in place).",
                _through_origin,
            ),
        ],
        forbidden=(_same_pose_call,),
        idea="reread section 4: reflecting the top hinge points through the base plane keeps every leg length, "
        "because the reflection fixes each a_i. Ask which rotation and position put the platform's own hinge "
        "points on those mirrored points.",
        recipe="S(y) = S_b y + 2 n_b (n_b . a0) with S_b = I - 2 n_b n_b^T; S_t = I - 2 n_t n_t^T for the top "
        "plane (point q). Then R' = S_b R S_t and x' = S_b R (I - S_t)(q - p) + S(p + x) - p.",
    )
)
