"""Exercises of lesson 01: geometry and quaternion inverse kinematics (eqs. (1)-(4))."""

from __future__ import annotations

import math

import pytorch_kinematics.transforms as pkt
import torch

from ..geometry import GSPGeometry
from ..rotations import euler_to_matrix, quaternion_to_matrix
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson01 as solutions

__all__ = [
    "check_euler_xyz_deg_to_matrix",
    "check_hinge_points_about_pivot",
    "check_leg_lengths",
    "check_wxyz_quaternion_to_matrix",
]


def _ik_cases(g: torch.Generator) -> list[Case]:
    geom = GSPGeometry.paper()
    cases = []
    for _ in range(5):
        x = (torch.rand(3, generator=g, dtype=torch.float64) - 0.5) * 100.0
        q = torch.randn(4, generator=g, dtype=torch.float64) * torch.tensor([0.1, 0.25, 0.25, 0.25]).double()
        q[0] += 1.0
        q = q * (0.5 + torch.rand((), generator=g, dtype=torch.float64))  # not unit: eq. (1) says S^3
        cases.append(Case((geom.base_points_mm.clone(), geom.top_points_mm.clone(), x, q)))
    return cases


def _unnormalised(a, b, x, q):
    R = quaternion_to_matrix(q / q.norm()) * q.norm() ** 2  # the textbook formula without 1/|q|^2
    return (b @ R.T + x - a).norm(dim=-1)


check_leg_lengths = register(
    Exercise(
        "leg_lengths",
        "leg lengths from a pose, eqs. (3)-(4)",
        solutions.leg_lengths,
        _ik_cases,
        compare=allclose(atol=1e-6),
        mistakes=[
            Mistake(
                "sign_error_eq4",
                "c_i = R b_i + x: the translation is added, not subtracted (eq. (4)).",
                lambda a, b, x, q: (b @ quaternion_to_matrix(q / q.norm()).T - x - a).norm(dim=-1),
            ),
            Mistake(
                "transposed_rotation",
                "you rotated by R^T: with column vectors c_i = R b_i, so rows of points multiply R^T.",
                lambda a, b, x, q: (b @ quaternion_to_matrix(q / q.norm()) + x - a).norm(dim=-1),
            ),
            Mistake(
                "unnormalised_quaternion",
                "normalise q first: eq. (1) puts q on the unit sphere, and the cases here are not unit.",
                _unnormalised,
            ),
            Mistake(
                "displacement_not_length",
                "eq. (3) asks for the length l_i; you returned the displacement l_i - l_i(home) of eq. (2).",
                lambda a, b, x, q: solutions.leg_lengths(a, b, x, q) - (b - a).norm(dim=-1),
            ),
        ],
        hint="build R(q) from the unit quaternion, place c_i = R b_i + x, then take ||c_i - a_i||.",
    )
)


# ---------------------------------------------------------------------------- the quaternion map
def _quaternion_cases(g: torch.Generator) -> list[Case]:
    q = torch.randn(8, 4, generator=g, dtype=torch.float64)
    q = q * (0.3 + 2 * torch.rand(8, 1, generator=g, dtype=torch.float64))  # norms far from 1
    one = torch.randn(4, generator=g, dtype=torch.float64) * 3.0
    return [Case((q,)), Case((one,))]


def _unit(q):
    return q / q.norm(dim=-1, keepdim=True)


def _textbook_unnormalised(q):
    # the 1 - 2(y^2 + z^2) form of R(q) fed a quaternion that is not on S^3
    w, x, y, z = q.unbind(-1)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


check_wxyz_quaternion_to_matrix = register(
    Exercise(
        "wxyz_quaternion_to_matrix",
        "the rotation matrix R(q) of a wxyz quaternion, eq. (4)",
        solutions.wxyz_quaternion_to_matrix,
        _quaternion_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "unnormalised_quaternion",
                "divide q by its norm first: the formula for R(q) assumes |q| = 1 (eq. (1) puts q on S^3), "
                "and these quaternions are not unit.",
                _textbook_unnormalised,
            ),
            Mistake(
                "homogeneous_form_unnormalised",
                "the w^2 + x^2 - y^2 - z^2 form of R(q) equals |q|^2 R(q/|q|): normalise q first.",
                lambda q: quaternion_to_matrix(_unit(q)) * (q * q).sum(-1)[..., None, None],
            ),
            Mistake(
                "conjugate_or_transposed",
                "you built R(q)^T = R(q*), the inverse rotation: check the signs of the w terms off the "
                "diagonal (R[1, 0] = 2(xy + wz)).",
                lambda q: quaternion_to_matrix(_unit(q)).transpose(-1, -2),
            ),
            Mistake(
                "xyzw_order",
                "gspfk's quaternions are wxyz (scalar first), as in pytorch-kinematics; you read q as xyzw "
                "(scipy's and roma's order).",
                lambda q: quaternion_to_matrix(_unit(q[..., [3, 0, 1, 2]])),
            ),
        ],
        hint="expand q v q* for a pure quaternion v = (0, v) and read off the matrix; work on (..., 4).",
    )
)


# ---------------------------------------------------------------------------- XYZ Euler angles
def _euler_cases(g: torch.Generator) -> list[Case]:
    many = (2 * torch.rand(8, 3, generator=g, dtype=torch.float64) - 1) * 30.0  # the Table 1 box
    one = (2 * torch.rand(3, generator=g, dtype=torch.float64) - 1) * 30.0
    return [Case((many,)), Case((one,))]


check_euler_xyz_deg_to_matrix = register(
    Exercise(
        "euler_xyz_deg_to_matrix",
        "XYZ Euler angles of Table 1 (degrees) to R = Rx Ry Rz",
        solutions.euler_xyz_deg_to_matrix,
        _euler_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "degrees_as_radians",
                "the angles are in degrees (Table 1's +-30); convert them to radians before cos and sin.",
                lambda e: euler_to_matrix(e),
            ),
            Mistake(
                "zyx_order",
                "you multiplied Rz Ry Rx (the ZYX / roll-pitch-yaw order); gspfk's XYZ convention is "
                "R = Rx Ry Rz, the x rotation leftmost.",
                lambda e: pkt.euler_angles_to_matrix(torch.deg2rad(e).flip(-1), "ZYX"),
            ),
            Mistake(
                "transposed",
                "you built R^T: each elementary rotation has -sin above the diagonal for Rx and Rz, and "
                "+sin at [0, 2] for Ry.",
                lambda e: euler_to_matrix(torch.deg2rad(e)).transpose(-1, -2),
            ),
        ],
        hint="build Rx, Ry and Rz from the angles in radians and multiply them in the order Rx @ Ry @ Rz.",
    )
)


# ---------------------------------------------------------------------------- the pivot
def _pivot_cases(g: torch.Generator) -> list[Case]:
    geom = GSPGeometry.paper()
    top = geom.top_points_mm
    cases = []
    for k in range(4):
        pivot = top.mean(0) if k == 0 else (torch.rand(3, generator=g, dtype=torch.float64) - 0.5) * 1000.0
        x = (2 * torch.rand(3, generator=g, dtype=torch.float64) - 1) * 50.0
        e = (2 * torch.rand(3, generator=g, dtype=torch.float64) - 1) * math.radians(30.0)
        cases.append(Case((top.clone(), pivot, x, euler_to_matrix(e))))
    return cases


check_hinge_points_about_pivot = register(
    Exercise(
        "hinge_points_about_pivot",
        "top hinge points of a pose that turns about a pivot p",
        solutions.hinge_points_about_pivot,
        _pivot_cases,
        compare=allclose(atol=1e-8),
        mistakes=[
            Mistake(
                "pivot_ignored",
                "that is the literal eq. (4), a rotation about the base origin O_A: move the pivot to the "
                "origin first (b_i - p), rotate, then move it back.",
                lambda b, p, x, R: b @ R.T + x,
            ),
            Mistake(
                "pivot_not_added_back",
                "after rotating b_i - p, add p back: at x = 0 and R = I the points must stay where they are.",
                lambda b, p, x, R: (b - p) @ R.T + x,
            ),
            Mistake(
                "transposed_rotation",
                "with points as rows, c_i^T = (b_i - p)^T R^T: multiply the rows by R.T, not by R.",
                lambda b, p, x, R: (b - p) @ R + p + x,
            ),
        ],
        hint="c_i = R (b_i - p) + p + x, for all six rows at once; check it leaves the points alone at home.",
    )
)
