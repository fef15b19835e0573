"""URDF of the 6-UCU platform, generated from a :class:`~gspfk.geometry.GSPGeometry`.

A URDF is a tree, so the closed chains of the GSP are cut open: the base link carries six serial
legs, each **U - C - U**:

* ``leg{i}_u1`` (revolute, x) and ``leg{i}_u2`` (revolute, y) at A_i: the base universal joint;
  afterwards the leg axis is the local z axis;
* ``leg{i}_slide`` (prismatic, z; value = the full leg length l_i in m) and ``leg{i}_roll``
  (revolute, z): the cylindrical joint;
* ``leg{i}_u3`` (revolute, x) and ``leg{i}_u4`` (revolute, y) at B_i: the top universal joint,
  ending in link ``leg{i}_top`` whose frame is the platform's orientation at the hinge point c_i.

A :class:`~gspfk.platform.Platform`'s stroke and joint-angle limits become joint limits
(:func:`make_urdf`); its visuals are sized to the platform.

The platform link hangs off leg 1 by a fixed joint (frame origin ``x + p - R p``, so that the top
hinge points have their Table 2 coordinates b_i in it). :func:`leg_joint_values` computes, from a
pose, the joint values that close every loop; the tests check with pytorch-kinematics that each
chain then ends exactly at ``c_i = R (b_i - p) + p + x`` with orientation ``R``.

URDF lengths are metres; everything else in gspfk is millimetres.
"""

from __future__ import annotations

import math

import torch

from .geometry import GSPGeometry
from .ik import as_rotation_matrix, check_position, leg_vectors
from .platform import Platform, as_geometry

__all__ = ["JOINTS_PER_LEG", "leg_joint_names", "leg_joint_values", "make_urdf"]

#: The six movable joints of each leg, in chain order.
JOINTS_PER_LEG = ("u1", "u2", "slide", "roll", "u3", "u4")
_AXES = {"u1": "1 0 0", "u2": "0 1 0", "slide": "0 0 1", "roll": "0 0 1", "u3": "1 0 0", "u4": "0 1 0"}


def leg_joint_names(i: int) -> list[str]:
    """Movable joint names of leg ``i`` (1-based), in chain order."""
    return [f"leg{i}_{j}" for j in JOINTS_PER_LEG]


def _f(v: float) -> str:
    return f"{v:.6f}".rstrip("0").rstrip(".") if v != 0 else "0"


def _slide_limits_m(home_m: list[float], limits) -> list[tuple[float, float]]:
    """The prismatic joints' range (full leg length, m): the stroke, or half to twice home."""
    if limits is not None and limits.leg_min_mm and limits.leg_max_mm:
        return [(lo / 1000, hi / 1000) for lo, hi in zip(limits.leg_min_mm, limits.leg_max_mm, strict=True)]
    return [(round(0.5 * min(home_m), 3), round(2.0 * max(home_m), 3))] * 6


def _hinge_limits_rad(limits, side: str) -> list[float]:
    """Per leg, the bound of both hinges of a U joint: the cone's half-angle where the joint's axis
    is +z (the box |u1|, |u2| <= theta holds the cone; limit_margins checks the cone itself), else 90 deg."""
    if limits is None or not getattr(limits, f"{side}_max_deg"):
        return [math.pi / 2] * 6
    axes, max_deg = getattr(limits, f"{side}_axes"), getattr(limits, f"{side}_max_deg")
    return [math.radians(d) if axes[i] == (0.0, 0.0, 1.0) else math.pi / 2 for i, d in enumerate(max_deg)]


def _joint_xml(i: int, jn: str, parent: str, child: str, a, slide_m, hinge_rad) -> list[str]:
    origin = f'<origin xyz="{_f(a[0])} {_f(a[1])} {_f(a[2])}"/>' if jn == "u1" else '<origin xyz="0 0 0"/>'
    if jn == "slide":
        lo, hi = _f(slide_m[0]), _f(slide_m[1])
        kind, limit = "prismatic", f'<limit lower="{lo}" upper="{hi}" effort="1000" velocity="1"/>'
    else:
        lim = math.pi if jn == "roll" else hinge_rad[0 if jn in ("u1", "u2") else 1]
        kind, limit = "revolute", f'<limit lower="{_f(-lim)}" upper="{_f(lim)}" effort="100" velocity="3"/>'
    return [
        f'  <joint name="leg{i}_{jn}" type="{kind}">',
        f'    <parent link="{parent}"/><child link="{child}"/>{origin}<axis xyz="{_AXES[jn]}"/>{limit}',
        "  </joint>",
    ]


def _disk(xyz, radius_m: float, thickness_m: float, material: str) -> str:
    xyz, radius_m, thickness_m = [round(v, 3) for v in xyz], round(radius_m, 3), round(thickness_m, 3)
    return (
        f'    <visual><origin xyz="{" ".join(_f(v) for v in xyz)}"/><geometry><cylinder radius="{_f(radius_m)}" '
        f'length="{_f(thickness_m)}"/></geometry><material name="{material}"/></visual>'
    )


def make_urdf(geom, name: str | None = None, leg_radius_m: float | None = None) -> str:
    """The URDF text of a platform (deterministic: same platform, same bytes).

    Args:
        geom: a :class:`~gspfk.geometry.GSPGeometry` or a :class:`~gspfk.platform.Platform`. A
            platform's stroke becomes the prismatic joints' range (else half to twice the home
            length), and a joint-angle limit about +z bounds both hinges of that U joint (the
            smallest box of hinge angles that holds the cone); other axes leave them at +-90 deg.
        name: the robot's name (default the platform's, or ``gsp_6ucu``).
        leg_radius_m: the legs' visual radius; by default 1.34 % of the platform's size (20 mm on
            the paper's). The base and top disks are sized to their hinge circles.
    """
    g, _, limits = as_geometry(geom)
    if not isinstance(g, GSPGeometry):
        raise TypeError(f"geom must be a GSPGeometry or a gspfk.Platform, got {type(geom).__name__}")
    if name is None:
        name = geom.name if isinstance(geom, Platform) else "gsp_6ucu"
    name = "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name))
    A = (g.base_points_mm.double().cpu() / 1000).tolist()
    B = (g.top_points_mm.double().cpu() / 1000).tolist()
    home = (g.home_leg_lengths_mm.double().cpu() / 1000).tolist()
    P = g.points_mm.double().cpu() / 1000
    size = float((P - P.mean(0)).norm(dim=-1).max())
    r_leg = round(0.0134 * size, 3) if leg_radius_m is None else float(leg_radius_m)  # visuals: mm suffice
    slide = _slide_limits_m(home, limits)
    hinges = list(zip(_hinge_limits_rad(limits, "base"), _hinge_limits_rad(limits, "top"), strict=True))
    ca, cb = [sum(p[k] for p in A) / 6 for k in range(3)], [sum(p[k] for p in B) / 6 for k in range(3)]
    ra = max(math.dist(p[:2], ca[:2]) for p in A)
    rb = max(math.dist(p[:2], cb[:2]) for p in B)
    out = [
        '<?xml version="1.0"?>',
        "<!-- Generated by gspfk.urdf.make_urdf (urdf/generate_urdf.py); do not edit by hand. -->",
        f'<robot name="{name}">',
        '  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>',
        '  <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>',
        '  <link name="base_link">',
        _disk((ca[0], ca[1], min(p[2] for p in A) - 0.0067 * size), 1.05 * ra, 0.0134 * size, "grey"),
        "  </link>",
    ]
    for i in range(1, 7):
        parent = "base_link"
        links = [f"leg{i}_ux", f"leg{i}_lower", f"leg{i}_upper", f"leg{i}_rolled", f"leg{i}_tx", f"leg{i}_top"]
        for jn, child in zip(JOINTS_PER_LEG, links, strict=True):
            out += _joint_xml(i, jn, parent, child, A[i - 1], slide[i - 1], hinges[i - 1])
            out.append(f'  <link name="{child}">{_leg_visual(child, 0.55 * home[i - 1], r_leg)}</link>')
            parent = child
    b1 = B[0]
    out += [
        '  <joint name="platform_mount" type="fixed">',
        f'    <parent link="leg1_top"/><child link="platform"/><origin xyz="{_f(-b1[0])} {_f(-b1[1])} {_f(-b1[2])}"/>',
        "  </joint>",
        '  <link name="platform">',
        _disk(cb, 1.05 * rb, 0.0134 * size, "blue"),
        "  </link>",
        "</robot>",
        "",
    ]
    return "\n".join(out)


def _leg_visual(child: str, h: float, r_leg: float) -> str:
    if child.endswith("_lower"):  # cylinder barrel, from A_i up along the leg axis
        return (
            f'<visual><origin xyz="0 0 {_f(h / 2)}"/><geometry><cylinder radius="{_f(r_leg)}" '
            f'length="{_f(h)}"/></geometry><material name="grey"/></visual>'
        )
    if child.endswith("_upper"):  # piston rod, ending at B_i
        return (
            f'<visual><origin xyz="0 0 {_f(-h / 2)}"/><geometry><cylinder radius="{_f(0.6 * r_leg)}" '
            f'length="{_f(h)}"/></geometry><material name="blue"/></visual>'
        )
    return ""


def leg_joint_values(geom, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """Joint values of the six open chains that close every loop at pose ``(x, R)`` (``geom``: a
    :class:`~gspfk.geometry.GSPGeometry` or a :class:`~gspfk.platform.Platform`).

    Returns:
        ``(..., 6, 6)``: per leg (rows 1..6), the values of :data:`JOINTS_PER_LEG` (rad; the
        slide in **metres**, the full leg length). The roll of each cylinder is chosen 0 where the
        top U joint alone can match R, otherwise it takes the ZXY Euler angle that makes
        ``Rx(u1) Ry(u2) Rz(roll) Rx(u3) Ry(u4) = R``.
    """
    import pytorch_kinematics.transforms as pkt

    R = as_rotation_matrix(rotation)
    x = check_position(position_mm).to(R.dtype)
    g = as_geometry(geom)[0].to(dtype=R.dtype, device=R.device)
    _, d, length = leg_vectors(g, x, R)  # c_i - a_i, (..., 6, 3)
    u = d / length.unsqueeze(-1)
    # Rx(t1) Ry(t2) e_z = (sin t2, -sin t1 cos t2, cos t1 cos t2)
    t2 = torch.asin(u[..., 0].clamp(-1, 1))
    t1 = torch.atan2(-u[..., 1], u[..., 2])
    zeros = torch.zeros_like(t1)
    R_leg = pkt.euler_angles_to_matrix(torch.stack([t1, t2, zeros], -1), "XYZ")
    M = R_leg.transpose(-1, -2) @ R.unsqueeze(-3)
    roll, t3, t4 = pkt.matrix_to_euler_angles(M, "ZXY").unbind(-1)
    return torch.stack([t1, t2, length / 1000.0, roll, t3, t4], dim=-1)
