"""Exercises of lesson 01: geometry, poses and quaternion inverse kinematics (eqs. (1)-(4)).

Exercise 1 is a warm-up (the IK of the lesson, with quaternions that are not unit); exercises 2
and 3 are problems: the pose from six measured hinge points with a pivot, and a rotation given in
another convention (yaw-pitch-roll) turned into the XYZ angles of Table 1.
"""

from __future__ import annotations

import math

import torch

from ..geometry import GSPGeometry
from ..ik import inverse_kinematics
from ..rotations import euler_to_matrix, matrix_to_euler, quaternion_to_matrix
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson01 as solutions

__all__ = ["check_leg_lengths", "check_pose_from_hinge_points", "check_ypr_deg_to_xyz_deg"]


def _rand(g: torch.Generator, *shape: int, half_width: float = 1.0) -> torch.Tensor:
    return (2 * torch.rand(*shape, generator=g, dtype=torch.float64) - 1) * half_width


# ---------------------------------------------------------------------------- 1. leg lengths (warm-up)
def _ik_cases(g: torch.Generator) -> list[Case]:
    geom = GSPGeometry.paper()
    cases = []
    for _ in range(5):
        x = _rand(g, 3, half_width=50.0)
        q = torch.randn(4, generator=g, dtype=torch.float64) * torch.tensor([0.1, 0.25, 0.25, 0.25]).double()
        q[0] += 1.0
        q = q * (0.5 + torch.rand((), generator=g, dtype=torch.float64))  # not unit: eq. (1) says S^3
        cases.append(Case((geom.base_points_mm.clone(), geom.top_points_mm.clone(), x, q)))
    return cases


def _unnormalised(a, b, x, q):
    R = quaternion_to_matrix(q / q.norm()) * q.norm() ** 2  # the w^2 + x^2 - y^2 - z^2 form, |q| != 1
    return (b @ R.T + x - a).norm(dim=-1)


def inverse_kinematics_call(base_points_mm, top_points_mm, position_mm, quaternion):
    """The one-line package call (it refuses quaternions that are not unit)."""
    return inverse_kinematics(GSPGeometry(base_points_mm, top_points_mm), position_mm, quaternion)


check_leg_lengths = register(
    Exercise(
        "leg_lengths",
        "warm-up: leg lengths from a pose, eqs. (3)-(4)",
        solutions.leg_lengths,
        _ik_cases,
        compare=allclose(atol=1e-6),
        mistakes=[
            Mistake(
                "sign_error_eq4",
                "your legs are those of a platform moved the opposite way: reread the sign of x in eq. (4).",
                lambda a, b, x, q: (b @ quaternion_to_matrix(q / q.norm()).T - x - a).norm(dim=-1),
                recipe="c_i = R b_i + x: add the translation.",
            ),
            Mistake(
                "transposed_rotation",
                "your legs are those of the inverse rotation: points are rows here, and eq. (4) acts on columns.",
                lambda a, b, x, q: (b @ quaternion_to_matrix(q / q.norm()) + x - a).norm(dim=-1),
                recipe="with rows b_i^T, c_i^T = b_i^T R^T: multiply the rows by R.T.",
            ),
            Mistake(
                "unnormalised_quaternion",
                "the checker's quaternions are not unit: reread eq. (1), where q lives, and what R(q) assumes.",
                _unnormalised,
                recipe="divide q by its norm before building R(q).",
            ),
            Mistake(
                "displacement_not_length",
                "you returned the displacement of eq. (2); the exercise asks for the length of eq. (3).",
                lambda a, b, x, q: solutions.leg_lengths(a, b, x, q) - (b - a).norm(dim=-1),
            ),
        ],
        forbidden=(inverse_kinematics_call,),
        idea="reread the IK recipe of the section on eqs. (2)-(3): eq. (4) for the c_i, then eq. (3).",
        recipe="R(q / |q|) from the matrix of q v q*, c_i = R b_i + x for all rows at once, then ||c_i - a_i||.",
    )
)


# ---------------------------------------------------------------------------- 2. pose from hinge points
def _pose_cases(g: torch.Generator) -> list[Case]:
    paper = GSPGeometry.paper()
    cases = []
    for k in range(6):
        top = paper.top_points_mm + _rand(g, 6, 3, half_width=40.0)
        if k < 4:
            top[:, 2] = paper.top_points_mm[:, 2]  # a flat top plate, like Table 2's
        pivot = [torch.zeros(3, dtype=torch.float64), top.mean(0), _rand(g, 3, half_width=600.0)][k % 3]
        x, R = _rand(g, 3, half_width=50.0), euler_to_matrix(_rand(g, 3, half_width=math.radians(30.0)))
        current = (top - pivot) @ R.T + pivot + x
        cases.append(Case((top, current, pivot)))
    return cases


def _with_rotation(b, c, p, R):
    return c.mean(0) - p - R @ (b.mean(0) - p), R


def _kabsch_no_reflection_check(b, c, p):
    U, _, Vh = torch.linalg.svd((b - b.mean(0)).T @ (c - c.mean(0)))
    return _with_rotation(b, c, p, Vh.T @ U.T)


check_pose_from_hinge_points = register(
    Exercise(
        "pose_from_hinge_points",
        "the pose (x, R) from six measured hinge points, with a pivot",
        solutions.pose_from_hinge_points,
        _pose_cases,
        compare=allclose(atol=1e-8),
        mistakes=[
            Mistake(
                "pivot_ignored",
                "your x is right only when the pivot is the base origin: reread eq. (4) with a pivot, in the "
                "section 'The homogeneous transform of eq. (4)'.",
                lambda b, c, p: _with_rotation(b, c, torch.zeros_like(p), solutions.pose_from_hinge_points(b, c, p)[1]),
                recipe="from c_i = R(b_i - p) + p + x, average over i: x = mean(c) - p - R (mean(b) - p).",
            ),
            Mistake(
                "centroid_shift",
                "x is not how far the centroid moved: a rotation about the pivot moves the centroid too.",
                lambda b, c, p: (c.mean(0) - b.mean(0), solutions.pose_from_hinge_points(b, c, p)[1]),
                recipe="average c_i = R(b_i - p) + p + x over i and solve for x.",
            ),
            Mistake(
                "inverse_rotation",
                "your R takes the measured points back home (R^T): the pose's R takes b_i - p to c_i - p - x.",
                lambda b, c, p: _with_rotation(b, c, p, solutions.pose_from_hinge_points(b, c, p)[1].T),
                recipe="with frames F_b, F_c (columns) built the same way from both point sets, R = F_c F_b^T.",
            ),
            Mistake(
                "reflection",
                "your R has det R = -1, a mirror, not a rotation: the hinge points of a flat plate lie in one "
                "plane, and a plane cannot tell a rotation from its mirror image.",
                _kabsch_no_reflection_check,
                recipe="if det R < 0, flip the sign of the singular vector of the smallest singular value "
                "(or build R from two difference vectors and their cross product).",
            ),
            Mistake(
                "absolute_position",
                "that is where the centroid is, not the pose's translation x: at home x = 0.",
                lambda b, c, p: (c.mean(0), solutions.pose_from_hinge_points(b, c, p)[1]),
            ),
        ],
        idea="reread eq. (4) with a pivot (section 'The homogeneous transform of eq. (4)'): differences "
        "c_i - c_j do not contain x, so they fix R; "
        "then the points fix x.",
        recipe="build an orthonormal frame F (columns) from two difference vectors of the b_i (Gram-Schmidt, "
        "then a cross product), the same from the c_i; R = F_c F_b^T; x = mean(c) - p - R (mean(b) - p).",
    )
)


# ---------------------------------------------------------------------------- 3. yaw-pitch-roll to XYZ
def _ypr_cases(g: torch.Generator) -> list[Case]:
    many = _rand(g, 8, 3, half_width=30.0)
    wide = _rand(g, 4, 3, half_width=45.0)
    return [Case((many,)), Case((_rand(g, 3, half_width=30.0),)), Case((wide,))]


def _deg(e_rad):
    return e_rad * (180 / math.pi)


def xyz_angles_call(ypr_deg):
    """The package's XYZ angles of the matrix built from the same numbers: the input back."""
    return _deg(matrix_to_euler(euler_to_matrix(ypr_deg * (math.pi / 180))))


check_ypr_deg_to_xyz_deg = register(
    Exercise(
        "ypr_deg_to_xyz_deg",
        "yaw-pitch-roll (Rz Ry Rx) angles to the XYZ angles of Table 1",
        solutions.ypr_deg_to_xyz_deg,
        _ypr_cases,
        compare=allclose(atol=1e-7),
        mistakes=[
            Mistake(
                "reversed_order",
                "(roll, pitch, yaw) names the rotation Rx Ry Rz only when the rotations commute: the figures of the "
                "section on XYZ Euler angles show how far apart the two orders are at these angles.",
                lambda e: e.flip(-1),
                recipe="build R = Rz(yaw) Ry(pitch) Rx(roll), then read r_y, r_x, r_z off R = Rx Ry Rz.",
            ),
            Mistake(
                "inverse_rotation",
                "your angles describe R^T: check which entries of Rx Ry Rz hold sin r_x and sin r_z.",
                lambda e: _deg(matrix_to_euler(_ypr_matrix(e).transpose(-1, -2))),
                recipe="R[0, 2] = sin r_y, R[1, 2] = -sin r_x cos r_y, R[2, 2] = cos r_x cos r_y, "
                "R[0, 1] = -cos r_y sin r_z, R[0, 0] = cos r_y cos r_z.",
            ),
            Mistake(
                "radians",
                "the answer is wanted in degrees, like the input.",
                lambda e: solutions.ypr_deg_to_xyz_deg(e) * (math.pi / 180),
            ),
        ],
        forbidden=(xyz_angles_call,),
        idea="the angles name a matrix only with their order (section on XYZ Euler angles): build the rotation "
        "the yaw-pitch-roll angles mean, then find the XYZ angles of that same matrix.",
        recipe="R = Rz(yaw) Ry(pitch) Rx(roll) with angles in radians; r_y = asin R[0, 2], "
        "r_x = atan2(-R[1, 2], R[2, 2]), r_z = atan2(-R[0, 1], R[0, 0]); back to degrees.",
    )
)


def _ypr_matrix(e_deg):
    yaw, pitch, roll = (e_deg * (math.pi / 180)).unbind(-1)
    zeros = torch.zeros_like(yaw)
    rz = euler_to_matrix(torch.stack([zeros, zeros, yaw], -1))
    ry = euler_to_matrix(torch.stack([zeros, pitch, zeros], -1))
    rx = euler_to_matrix(torch.stack([roll, zeros, zeros], -1))
    return rz @ ry @ rx
