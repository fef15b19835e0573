"""Exercises of lesson 04: the 6D-to-matrix map (Zhou et al.), the SVD projection of eq. (16) and
the geodesic angle of eq. (21)."""

from __future__ import annotations

import math

import torch

from ..rotations import so3_exp
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson04 as solutions

__all__ = ["check_geodesic_angle", "check_six_d_to_matrix", "check_svd_projection"]


def _normalise(v):
    return v / torch.linalg.norm(v, dim=-1, keepdim=True)


# ---------------------------------------------------------------------------- Exercise: 6D
def _six_d_cases(g: torch.Generator) -> list[Case]:
    cases = [Case((torch.randn(64, 6, generator=g, dtype=torch.float64) * 3.0,))]
    cases.append(Case((torch.randn(6, generator=g, dtype=torch.float64),)))  # one vector, no batch
    return cases


def _unnormalised_first(d6):
    a1, a2 = d6[..., :3], d6[..., 3:]
    b2 = _normalise(a2 - (a1 * a2).sum(-1, keepdim=True) * a1)
    return torch.stack([a1, b2, torch.linalg.cross(a1, b2, dim=-1)], dim=-2)


def _no_projection(d6):
    b1, b2 = _normalise(d6[..., :3]), _normalise(d6[..., 3:])
    return torch.stack([b1, b2, torch.linalg.cross(b1, b2, dim=-1)], dim=-2)


def _left_handed(d6):
    R = solutions.six_d_to_matrix(d6)
    return torch.stack([R[..., 0, :], R[..., 1, :], -R[..., 2, :]], dim=-2)


check_six_d_to_matrix = register(
    Exercise(
        "six_d_to_matrix",
        "the 6D-to-matrix map (Gram-Schmidt, Zhou et al.)",
        solutions.six_d_to_matrix,
        _six_d_cases,
        compare=allclose(atol=1e-10),
        mistakes=[
            Mistake(
                "columns_not_rows",
                "gspfk (like pytorch3d) puts b1, b2, b3 in the *rows*; you returned them as columns (R^T).",
                lambda d6: solutions.six_d_to_matrix(d6).transpose(-1, -2),
            ),
            Mistake(
                "first_vector_not_normalised",
                "normalise the first vector too: b1 = a1 / |a1|. Without it the rows are not unit vectors.",
                _unnormalised_first,
            ),
            Mistake(
                "no_projection",
                "b2 must be orthogonal to b1: subtract (b1 . a2) b1 from a2 before normalising.",
                _no_projection,
            ),
            Mistake(
                "left_handed",
                "b3 = b1 x b2 (in that order); b2 x b1 gives det = -1, a reflection.",
                _left_handed,
            ),
        ],
        hint="b1 = a1/|a1|; b2 = normalise(a2 - (b1.a2) b1); b3 = b1 x b2; stack as rows (dim=-2).",
    )
)


# ---------------------------------------------------------------------------- Exercise: eq. (16)
def _svd_cases(g: torch.Generator) -> list[Case]:
    noisy = torch.eye(3, dtype=torch.float64).reshape(9) + 0.3 * torch.randn(32, 9, generator=g, dtype=torch.float64)
    return [
        Case((torch.randn(64, 9, generator=g, dtype=torch.float64),)),  # about half have det(M) < 0
        Case((noisy,)),
    ]


def _gram_schmidt(m):
    M = m.reshape(m.shape[:-1] + (3, 3))
    return solutions.six_d_to_matrix(torch.cat([M[..., 0, :], M[..., 1, :]], dim=-1))


def _no_det(m):
    U, _, Vh = torch.linalg.svd(m.reshape(m.shape[:-1] + (3, 3)))
    return U @ Vh


check_svd_projection = register(
    Exercise(
        "svd_projection",
        "the SVD projection onto SO(3) of eq. (16)",
        solutions.svd_projection,
        _svd_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "no_det_correction",
                "U V^T is orthogonal but has det = -1 where det(M) < 0, a reflection: eq. (16) puts "
                "det(U V^T) in the last entry of Sigma' = diag(1, 1, det(U V^T)).",
                _no_det,
            ),
            Mistake(
                "transposed",
                "M(q) is the row-major reshape m.reshape(3, 3), and the result is U Sigma' V^T (torch's "
                "svd returns V^T as its third output): yours is the transpose.",
                lambda m: solutions.svd_projection(m).transpose(-1, -2),
            ),
            Mistake(
                "gram_schmidt",
                "that is Gram-Schmidt on the first two rows (the 6D map); eq. (16) takes the SVD of all "
                "nine entries, which gives the nearest rotation in Frobenius norm.",
                _gram_schmidt,
            ),
        ],
        hint="U, S, Vh = torch.linalg.svd(M); d = det(U @ Vh); return U @ diag(1, 1, d) @ Vh.",
    )
)


# ---------------------------------------------------------------------------- Exercise: eq. (21)
class _Loose:
    """A mistake's output compared loosely: its rounding noise differs from the learner's."""

    def __init__(self, value: torch.Tensor, atol: float):
        self.value, self.atol = value, atol


_STRICT = allclose(atol=1e-12, rtol=1e-8)


def _angle_compare(got, want):
    if isinstance(want, _Loose):
        return allclose(atol=want.atol, rtol=0.0)(got, want.value)
    return _STRICT(got, want)


def _angle_cases(g: torch.Generator) -> list[Case]:
    def pairs(angles_rad):
        n = angles_rad.shape[0]
        R1 = so3_exp(torch.randn(n, 3, generator=g, dtype=torch.float64))
        axes = _normalise(torch.randn(n, 3, generator=g, dtype=torch.float64))
        return Case((R1, R1 @ so3_exp(axes * angles_rad[:, None])))

    moderate = torch.rand(16, generator=g, dtype=torch.float64) * 3.0 + 0.05
    tiny = 10.0 ** -(5.0 + 4.0 * torch.rand(8, generator=g, dtype=torch.float64))  # 1e-9 .. 1e-5 rad
    near_pi = math.pi - 10.0 ** -(5.0 + 2.0 * torch.rand(4, generator=g, dtype=torch.float64))
    return [pairs(moderate), pairs(torch.cat([tiny, torch.zeros(2, dtype=torch.float64)])), pairs(near_pi)]


def _acos(R1, R2):
    cos = 0.5 * ((R1.transpose(-1, -2) @ R2).diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0)
    return _Loose(torch.acos(cos.clamp(-1.0, 1.0)), atol=5e-8)


def _imprecise_near_pi(R1, R2):
    # what a log- or quaternion-based angle does: right to ~1e-5 rad, but only where the angles are near pi
    ref = solutions.geodesic_angle(R1, R2)
    return _Loose(ref if bool((ref > 3.0).all()) else torch.full_like(ref, math.nan), atol=1e-4)


check_geodesic_angle = register(
    Exercise(
        "geodesic_angle",
        "the geodesic angle between two rotations (eq. (21)), in radians",
        solutions.geodesic_angle,
        _angle_cases,
        compare=_angle_compare,
        mistakes=[
            Mistake(
                "degrees",
                "return radians: the checker compares with the angle in rad (degrees are for reports).",
                lambda R1, R2: solutions.geodesic_angle(R1, R2) * (180.0 / math.pi),
            ),
            Mistake(
                "frobenius_norm",
                "||R1 - R2||_F is the chordal distance of eq. (18), 2 sqrt(2) sin(theta / 2), not the angle theta.",
                lambda R1, R2: torch.linalg.norm(R1 - R2, dim=(-2, -1)),
            ),
            Mistake(
                "log_frobenius_norm",
                "||Log(R1^T R2)||_F of the 3x3 skew matrix is sqrt(2) theta: eq. (21) means the angle theta.",
                lambda R1, R2: math.sqrt(2.0) * solutions.geodesic_angle(R1, R2),
            ),
            Mistake(
                "acos_loses_precision",
                "acos((tr M - 1) / 2) is right in exact arithmetic but loses precision near 0 and pi, where "
                "acos is flat: a rounding error of 1e-16 in the cosine becomes 1e-8 rad. Use atan2(sin, cos) "
                "with sin = |vee(M - M^T)| / 2.",
                _acos,
            ),
            Mistake(
                "imprecise_near_pi",
                "close, but off by more than 1e-8 near pi: the norm of so3_log(M) (gspfk's goes through a "
                "quaternion there) or a quaternion's 2 acos(w) keep only about 1e-6 rad. Use atan2(sin, cos) "
                "with sin = |vee(M - M^T)| / 2.",
                _imprecise_near_pi,
            ),
        ],
        hint="M = R1^T R2; cos = (tr M - 1)/2; sin = |vee(M - M^T)|/2; theta = atan2(sin, cos) (acos can "
        "also give NaN when rounding pushes the cosine past 1).",
    )
)
