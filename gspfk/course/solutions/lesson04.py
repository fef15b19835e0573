"""Reference solutions for lesson 04 (rotation representations, eqs. (16), (18) and (21))."""

from __future__ import annotations

import torch


def six_d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """Zhou et al.'s 6D representation: Gram-Schmidt on ``a1 = d6[..., :3]``, ``a2 = d6[..., 3:]``.
    ``(..., 6) -> (..., 3, 3)`` whose **rows** are ``b1, b2, b3 = b1 x b2`` (gspfk's and pytorch3d's
    convention)."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / torch.linalg.norm(a1, dim=-1, keepdim=True)
    u2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1  # remove the part of a2 along b1
    b2 = u2 / torch.linalg.norm(u2, dim=-1, keepdim=True)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-2)


def svd_projection(m: torch.Tensor) -> torch.Tensor:
    """Eq. (16): the rotation nearest (Frobenius) to ``M = m.reshape(3, 3)`` (row-major),
    ``U diag(1, 1, det(U V^T)) V^T``. ``(..., 9) -> (..., 3, 3)``, always det = +1."""
    M = m.reshape(m.shape[:-1] + (3, 3))
    U, _, Vh = torch.linalg.svd(M)
    d = torch.linalg.det(U @ Vh)  # +1, or -1 where U V^T would be a reflection
    S = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    return U @ S @ Vh


def geodesic_angle(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """The angle of ``R1^T R2`` in radians, ``(..., 3, 3), (..., 3, 3) -> (...,)`` (eq. (21)):
    ``atan2(sin, cos)`` with ``sin = |vee(M - M^T)| / 2`` and ``cos = (tr M - 1) / 2``, accurate
    near 0 and near pi where ``acos`` of the cosine is not."""
    M = R1.transpose(-1, -2) @ R2
    A = M - M.transpose(-1, -2)  # 2 sin(theta) [u]x
    sin = 0.5 * torch.stack([A[..., 2, 1], A[..., 0, 2], A[..., 1, 0]], dim=-1).norm(dim=-1)
    cos = 0.5 * (M.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0)
    return torch.atan2(sin, cos)
