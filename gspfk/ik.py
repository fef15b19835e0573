"""Inverse kinematics (pose -> leg lengths) and the leg Jacobian, eqs. (1)-(4).

Conventions
-----------
* A pose is ``(position_mm, rotation)``: ``position_mm`` is the platform translation x, ``(..., 3)``
  mm; ``rotation`` is a matrix ``(..., 3, 3)`` acting on column vectors or a wxyz unit quaternion
  ``(..., 4)`` (see :mod:`gspfk.rotations`). :class:`Pose` names the pair.
* The top hinge points are ``c_i = R (b_i - p) + p + x`` (eq. (4); ``p`` is the geometry's pivot,
  0 for the literal eq. (4)); the leg lengths are ``l_i = ||c_i - a_i||`` (eq. (3), the paper's
  l-bar_j) and the actuator displacements ``l_oi = l_i - l_i^home`` (eq. (2)).
* The Jacobian is taken with respect to ``(dx, dw)``, a translation in mm and a *spatial* (left)
  rotation increment in rad, ``R <- exp([dw]x) R``; with ``u_i`` the unit leg vector and
  ``r_i = R (b_i - p)``, row i is ``[u_i^T, (r_i x u_i)^T]``.

Everything is batched over any leading shape and differentiable. :func:`leg_vectors` is the one
place the leg vectors are computed; IK, the Jacobian, the FK solver and the URDF joint values all
use it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch

from .geometry import GSPGeometry
from .rotations import quaternion_to_matrix

__all__ = [
    "ORTHONORMAL_TOL",
    "QUATERNION_NORM_TOL",
    "SUPPORTED_DTYPES",
    "LegVectors",
    "UnsupportedDtypeError",
    "Pose",
    "as_rotation_matrix",
    "broadcast_shapes",
    "check_dtype",
    "check_leg_lengths",
    "check_position",
    "jacobian_from_vectors",
    "inverse_kinematics",
    "leg_displacements",
    "leg_jacobian",
    "leg_lengths_from_displacements",
    "leg_vectors",
    "top_hinge_points",
]

#: Quaternions whose norm is off 1 by more than this are refused; within it they are normalised.
QUATERNION_NORM_TOL = 1e-3
#: Rotation matrices must satisfy ``max |R^T R - I| <= max(ORTHONORMAL_TOL, 100 eps(dtype))``:
#: 1e-6 in float64, 1.2e-5 in float32 (a float32 product of three rotations is already ~1e-6 off).
ORTHONORMAL_TOL = 1e-6
#: The dtypes of leg lengths, positions and rotations the kinematics accepts (torch's ``cdist``,
#: ``linalg`` and the solvers' tolerances need them; half precision would lose the mm anyway).
SUPPORTED_DTYPES = (torch.float32, torch.float64)


class UnsupportedDtypeError(TypeError, ValueError):
    """A tensor of a dtype the kinematics does not take (an integer, float16, bfloat16, complex):
    both a ``TypeError`` and a ``ValueError``."""


class Pose(NamedTuple):
    """A platform pose: ``position_mm (..., 3)`` and ``rotation (..., 3, 3)``."""

    position_mm: torch.Tensor
    rotation: torch.Tensor


class LegVectors(NamedTuple):
    """What :func:`leg_vectors` returns, all ``(..., 6, 3)`` but ``lengths_mm (..., 6)``.

    Attributes:
        arm_mm: ``r_i = R (b_i - p)``, the rotated top hinge point about the pivot.
        leg_mm: ``c_i - a_i``, the leg from base to top hinge point.
        lengths_mm: ``||c_i - a_i||``.
    """

    arm_mm: torch.Tensor
    leg_mm: torch.Tensor
    lengths_mm: torch.Tensor


# ---------------------------------------------------------------------------- input checks
def broadcast_shapes(*shapes) -> torch.Size:
    """The broadcast of batch ``shapes`` (tuples of ints or ``torch.Size``), as ``torch.broadcast_shapes``.

    NumPy's rules on plain integers: ``torch.broadcast_shapes`` imports torch's symbolic-shape
    machinery (and sympy) on its first call, half a second that the first ``forward_kinematics`` of a
    process paid.

    Raises:
        RuntimeError: the shapes do not broadcast (as ``torch.broadcast_shapes``).
    """
    try:
        return torch.Size(np.broadcast_shapes(*(tuple(int(d) for d in s) for s in shapes)))
    except ValueError as e:
        raise RuntimeError(f"shapes {[tuple(s) for s in shapes]} do not broadcast: {e}") from None


def check_dtype(t: torch.Tensor, name: str) -> torch.Tensor:
    """Refuse a tensor whose dtype is not in :data:`SUPPORTED_DTYPES` (:class:`UnsupportedDtypeError`)."""
    if t.dtype not in SUPPORTED_DTYPES:
        raise UnsupportedDtypeError(f"{name} must have a floating dtype, float32 or float64; got {t.dtype}")
    return t


def _check_tensor(t, name: str, last: tuple[int, ...], what: str = "", positive: bool = False) -> torch.Tensor:
    if not isinstance(t, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
    if t.dim() < len(last) or tuple(t.shape[t.dim() - len(last) :]) != last:
        want = "(..., " + ", ".join(map(str, last)) + ")"
        raise ValueError(f"{name} must have shape {want}{what}, got {tuple(t.shape)}")
    check_dtype(t, name)
    if positive:
        if not bool(((t > 0) & (t < math.inf)).all()):
            if not torch.isfinite(t).all():
                raise ValueError(f"{name} contains NaN or inf values")
            raise ValueError(f"{name} must be positive (lengths, mm); found {float(t.min()):g}")
    elif not torch.isfinite(t).all():
        raise ValueError(f"{name} contains NaN or inf values")
    return t


def check_position(position_mm: torch.Tensor) -> torch.Tensor:
    """Validate a ``(..., 3)`` floating, finite position in mm; returns it unchanged."""
    return _check_tensor(position_mm, "position_mm", (3,))


def check_leg_lengths(leg_lengths_mm: torch.Tensor, name: str = "leg_lengths_mm", *, positive: bool = True):
    """Validate ``(..., 6)`` float32/float64, finite leg lengths in mm, positive unless ``positive=False``
    (displacements); returns them unchanged."""
    return _check_tensor(leg_lengths_mm, name, (6,), ": six leg lengths per pose, one per leg", positive)


def as_rotation_matrix(rotation: torch.Tensor, *, check: bool = True) -> torch.Tensor:
    """A rotation given as a matrix ``(..., 3, 3)`` or a wxyz quaternion ``(..., 4)``, as ``(..., 3, 3)``.

    Quaternions within :data:`QUATERNION_NORM_TOL` of unit norm are normalised; matrices must be
    orthonormal to :data:`ORTHONORMAL_TOL` (float64; ``100 eps`` of the dtype if larger) with
    det > 0 and are returned as given, never projected.

    Raises:
        TypeError: not a tensor, or not float32/float64 (:class:`UnsupportedDtypeError`, also a
            ``ValueError``).
        ValueError: any other shape (a ``(..., 4, 4)`` homogeneous transform is named as such),
            NaN/inf, a quaternion of the wrong norm, or a matrix that is not a rotation.
    """
    if not isinstance(rotation, torch.Tensor):
        raise TypeError(f"rotation must be a torch.Tensor, got {type(rotation).__name__}")
    check_dtype(rotation, "rotation")
    shape = tuple(rotation.shape)
    if rotation.dim() >= 2 and shape[-2:] == (3, 3):
        if check:
            _check_tensor(rotation, "rotation", (3, 3))
            eye = torch.eye(3, dtype=rotation.dtype, device=rotation.device)
            err = (rotation.transpose(-1, -2) @ rotation - eye).abs().amax(dim=(-1, -2))
            tol = max(ORTHONORMAL_TOL, 100 * torch.finfo(rotation.dtype).eps)
            if (err > tol).any():
                worst = float(err.max())
                raise ValueError(
                    f"rotation matrices must be orthonormal (max |R^T R - I| <= {tol:.1e}); found {worst:.3g}"
                )
            if (torch.linalg.det(rotation) <= 0).any():
                raise ValueError("rotation matrices must have det +1; found a reflection (det -1)")
        return rotation
    if rotation.dim() >= 1 and shape[-1] == 4:
        if rotation.dim() >= 2 and shape[-2] == 4:
            # A batch of four quaternions has this shape too; a transform is told apart by its
            # last row (0, 0, 0, 1) *and* an orthonormal upper-left block.
            last_row, block = rotation[..., 3, :], rotation[..., :3, :3]
            eye = torch.eye(3, dtype=rotation.dtype, device=rotation.device)
            if torch.equal(last_row, torch.tensor([0.0, 0, 0, 1]).to(last_row).expand_as(last_row)) and bool(
                ((block.transpose(-1, -2) @ block - eye).abs() < 1e-4).all()
            ):
                raise ValueError(
                    f"rotation of shape {shape} looks like 4x4 homogeneous transforms (last row 0 0 0 1); "
                    "pass T[..., :3, :3] as the rotation and T[..., :3, 3] as position_mm"
                )
        if check:
            _check_tensor(rotation, "rotation", (4,))
            n = rotation.norm(dim=-1)
            bad = (n - 1).abs() > QUATERNION_NORM_TOL
            if bad.any():
                raise ValueError(
                    f"rotation quaternions must have unit norm (within {QUATERNION_NORM_TOL}); "
                    f"found norm {float(n[bad].flatten()[0]):.6g}"
                )
        return quaternion_to_matrix(rotation / rotation.norm(dim=-1, keepdim=True))
    raise ValueError(f"rotation must have shape (..., 3, 3) (matrix) or (..., 4) (wxyz quaternion), got {shape}")


# ---------------------------------------------------------------------------- eqs. (1)-(4)
def leg_vectors(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> LegVectors:
    """The leg vectors of a pose, without input checks (the solver's inner loop calls it).

    Args:
        geom: the platform, already on the dtype and device of the pose.
        position_mm: ``(..., 3)``.
        rotation: ``(..., 3, 3)`` rotation matrix.

    Returns:
        :class:`LegVectors` ``(arm_mm, leg_mm, lengths_mm)``.
    """
    # einsum returns a (.., 6, 3) view with strides (18, 1, 6); made contiguous, the sums and the
    # norm over the last dim below run several times faster
    arm = torch.einsum("...ij,kj->...ki", rotation, geom.top_points_mm - geom.pivot_mm).contiguous()
    leg = arm + (geom.pivot_mm + position_mm.unsqueeze(-2)) - geom.base_points_mm
    return LegVectors(arm, leg, torch.linalg.norm(leg, dim=-1))


def _pose_inputs(geom: GSPGeometry, position_mm, rotation):
    R = as_rotation_matrix(rotation)
    x = check_position(position_mm).to(dtype=R.dtype, device=R.device)
    return geom.to(dtype=R.dtype, device=R.device), x, R


def top_hinge_points(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """The top hinge points ``c_i`` of eq. (4).

    Args:
        geom: the platform.
        position_mm: ``(..., 3)`` translation x.
        rotation: ``(..., 3, 3)`` matrix or ``(..., 4)`` wxyz quaternion.

    Returns:
        ``(..., 6, 3)`` mm, in the base frame.
    """
    g, x, R = _pose_inputs(geom, position_mm, rotation)
    v = leg_vectors(g, x, R)
    return v.leg_mm + g.base_points_mm


def inverse_kinematics(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """Leg lengths ``||c_i - a_i||`` of eq. (3) for a pose.

    Args:
        geom: the platform.
        position_mm: ``(..., 3)`` translation x of eq. (4), mm.
        rotation: ``(..., 3, 3)`` rotation matrix or ``(..., 4)`` wxyz unit quaternion.

    Returns:
        ``(..., 6)`` leg lengths in mm (broadcast over the leading shapes of both inputs), in the
        rotation's dtype. :func:`leg_displacements` gives the actuator displacements of eq. (2).
    """
    g, x, R = _pose_inputs(geom, position_mm, rotation)
    return leg_vectors(g, x, R).lengths_mm


def leg_displacements(geom: GSPGeometry, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
    """Actuator displacements ``l_oi = l_i - l_i^home`` of eq. (2): ``(..., 6)`` mm -> ``(..., 6)`` mm."""
    check_leg_lengths(leg_lengths_mm)
    return leg_lengths_mm - geom.home_leg_lengths_mm.to(leg_lengths_mm)


def leg_lengths_from_displacements(geom: GSPGeometry, displacements_mm: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`leg_displacements`: ``(..., 6)`` mm -> ``(..., 6)`` mm."""
    check_leg_lengths(displacements_mm, "displacements_mm", positive=False)
    return displacements_mm + geom.home_leg_lengths_mm.to(displacements_mm)


def jacobian_from_vectors(v: LegVectors) -> torch.Tensor:
    """``(..., 6, 6)`` leg Jacobian from :func:`leg_vectors` (rows ``[u_i^T, (r_i x u_i)^T]``)."""
    u = v.leg_mm / v.lengths_mm.unsqueeze(-1)
    return torch.cat([u, torch.linalg.cross(v.arm_mm, u, dim=-1)], dim=-1)


def leg_jacobian(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """Analytic ``d(leg lengths) / d(dx, dw)`` at a pose.

    Args:
        geom: the platform.
        position_mm: ``(..., 3)``.
        rotation: ``(..., 3, 3)`` or wxyz ``(..., 4)``.

    Returns:
        ``(..., 6, 6)``: columns 0-2 in mm per mm of translation, columns 3-5 in mm per rad of a
        spatial rotation increment ``R <- exp([dw]x) R``.
    """
    g, x, R = _pose_inputs(geom, position_mm, rotation)
    return jacobian_from_vectors(leg_vectors(g, x, R))
