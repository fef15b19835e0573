"""Reference solutions for lesson 04 (rotation representations, eqs. (16), (18) and (21)).

Never imported by a lesson: the checkers in :mod:`gspfk.course.lesson04` grade against these.
"""

from __future__ import annotations

import torch


def zyx_from_matrix(R: torch.Tensor) -> torch.Tensor:
    """Yaw-pitch-roll angles ``(psi, theta, phi)`` with ``R = Rz(psi) Ry(theta) Rx(phi)``,
    ``theta`` in ``[-pi/2, pi/2]``. ``(..., 3, 3) -> (..., 3)`` radians.

    Multiplied out, the first column of R is ``cos(theta) (cos psi, sin psi, 0) + (0, 0, -sin theta)``
    and its last row is ``(-sin theta, cos theta sin phi, cos theta cos phi)``. At the lock
    (``cos theta = 0``) those entries are rounding noise and only ``phi -/+ psi`` is defined: put
    ``phi = 0`` and read ``psi`` from the 2x2 block ``R[0:2, 0:2]`` that remains a rotation by ``psi``.
    """
    cos_theta = torch.hypot(R[..., 0, 0], R[..., 1, 0])
    theta = torch.atan2(-R[..., 2, 0], cos_theta)  # atan2, not asin: no NaN where |R[2, 0]| > 1 by rounding
    psi = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    phi = torch.atan2(R[..., 2, 1], R[..., 2, 2])
    lock = cos_theta < 1e-9  # below this the entries above are noise
    psi = torch.where(lock, torch.atan2(-R[..., 0, 1], R[..., 1, 1]), psi)
    phi = torch.where(lock, torch.zeros_like(phi), phi)
    return torch.stack([psi, theta, phi], dim=-1)


def six_d_columns_to_matrix(a: torch.Tensor) -> torch.Tensor:
    """Zhou et al.'s own convention of the 6D map: ``a (..., 3, 2)`` holds the raw vectors as its
    two *columns* ``a1 = a[..., :, 0]``, ``a2 = a[..., :, 1]``; the result ``(..., 3, 3)`` has the
    *columns* ``b1, b2, b3 = b1 x b2`` (Gram-Schmidt)."""
    a1, a2 = a[..., :, 0], a[..., :, 1]
    b1 = a1 / torch.linalg.norm(a1, dim=-1, keepdim=True)
    u2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1  # remove the part of a2 along b1
    b2 = u2 / torch.linalg.norm(u2, dim=-1, keepdim=True)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)  # as columns


def chordal_mean(rotations: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """The weighted chordal L2 mean ``argmin_R sum_i w_i ||R - R_i||_F^2`` over SO(3).
    ``(B, N, 3, 3), (B, N) -> (B, 3, 3)``.

    ``||R - R_i||_F^2 = 6 - 2 tr(R^T R_i)``, so the cost is a constant minus ``2 tr(R^T M)`` with
    ``M = sum_i w_i R_i``: the Procrustes problem of eq. (16), whose answer is the SVD projection of
    M with the determinant correction (det M < 0 happens when the rotations are spread out).
    """
    M = (weights[..., None, None] * rotations).sum(dim=-3)
    U, _, Vh = torch.linalg.svd(M)
    d = torch.linalg.det(U @ Vh)  # -1 where det M < 0: U V^T would be a reflection
    ones = torch.ones_like(d)
    return U @ torch.diag_embed(torch.stack([ones, ones, d], dim=-1)) @ Vh
