"""Exercises of lesson 04: yaw-pitch-roll angles from a matrix (another Euler order, with its
gimbal lock), the 6D map in Zhou et al.'s column convention (the warm-up), and the chordal mean of
rotations (the Procrustes argument of eq. (16) applied to a new cost)."""

from __future__ import annotations

import math

import torch

from .. import rotations as rot
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson04 as solutions

__all__ = ["check_chordal_mean", "check_six_d_columns_to_matrix", "check_zyx_from_matrix"]

_F64 = torch.float64


def _normalise(v):
    return v / torch.linalg.norm(v, dim=-1, keepdim=True)


def _axis_rotation(angle: torch.Tensor, axis: int) -> torch.Tensor:
    """``(...,) -> (..., 3, 3)``: the turn by ``angle`` about coordinate axis ``axis`` (0, 1, 2)."""
    w = torch.zeros(angle.shape + (3,), dtype=angle.dtype)
    w[..., axis] = angle
    return rot.so3_exp(w)


def zyx_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """``(..., 3) -> (..., 3, 3)``: ``Rz(psi) Ry(theta) Rx(phi)`` for ``angles = (psi, theta, phi)``."""
    return _axis_rotation(angles[..., 0], 2) @ _axis_rotation(angles[..., 1], 1) @ _axis_rotation(angles[..., 2], 0)


# ---------------------------------------------------------------------------- Exercise 1: ZYX
def _lock_rotations(g: torch.Generator, n: int, sign: float) -> torch.Tensor:
    """Rotations at the lock theta = sign * 90 deg, written entry by entry (the entries that vanish
    are exactly zero or carry rounding-size noise, as a computed matrix would)."""
    d = (torch.rand(n, generator=g, dtype=_F64) * 2 - 1) * math.pi  # phi - psi (sign > 0) or phi + psi
    s, c = torch.sin(d), torch.cos(d)
    z = torch.zeros(n, dtype=_F64)
    if sign > 0:  # Rz(psi) Ry(pi/2) Rx(phi), phi - psi = d
        rows = [[z, s, c], [z, c, -s], [z - 1, z, z]]
    else:  # Rz(psi) Ry(-pi/2) Rx(phi), phi + psi = d
        rows = [[z, -s, -c], [z, c, -s], [z + 1, z, z]]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def _zyx_cases(g: torch.Generator) -> list[Case]:
    generic = rot.so3_exp(torch.randn(64, 3, generator=g, dtype=_F64) * 2.0)
    box = torch.deg2rad((torch.rand(32, 3, generator=g, dtype=_F64) * 2 - 1) * 30.0)  # the Table 1 box
    near = torch.randn(16, 3, generator=g, dtype=_F64)
    gap = 10.0 ** -(3.0 + 3.0 * torch.rand(16, generator=g, dtype=_F64))  # 1e-6 .. 1e-3 rad from the lock
    near[:, 1] = torch.where(near[:, 1] > 0, 1.0, -1.0) * (math.pi / 2 - gap)
    lock = torch.cat([_lock_rotations(g, 6, 1.0), _lock_rotations(g, 6, -1.0)])
    noisy_lock = lock + 4e-16 * torch.randn(lock.shape, generator=g, dtype=_F64)  # |R[2, 0]| may pass 1
    return [
        Case((generic,)),
        Case((zyx_to_matrix(box),)),
        Case((zyx_to_matrix(near),)),
        Case((lock,)),
        Case((noisy_lock,)),
    ]


def _zyx_compare(got, want) -> str | None:
    """Graded by what the angles mean: they must rebuild the same rotation, pitch in [-90, 90] deg."""
    if not isinstance(got, torch.Tensor):
        return f"expected a tensor of angles, got {type(got).__name__}"
    if got.shape != want.shape:
        return f"shape {tuple(got.shape)} where {tuple(want.shape)} was expected"
    got = got.to(_F64)
    if torch.allclose(got, want.to(_F64), atol=1e-12, rtol=0.0):
        return None
    if bool((got[..., 1].abs() > math.pi / 2 + 1e-9).any()):
        return "a pitch angle outside [-pi/2, pi/2]: the convention puts theta there"
    err = float((zyx_to_matrix(got) - zyx_to_matrix(want)).abs().max())
    if err > 1e-9:
        return f"Rz(psi) Ry(theta) Rx(phi) of your angles is off the given rotation by {err:.2g} (tolerance 1e-9)"
    return None


def _naive_zyx(R):
    # the three atan2 formulas with no special case at the lock
    cos_theta = torch.hypot(R[..., 0, 0], R[..., 1, 0])
    return torch.stack(
        [
            torch.atan2(R[..., 1, 0], R[..., 0, 0]),
            torch.atan2(-R[..., 2, 0], cos_theta),
            torch.atan2(R[..., 2, 1], R[..., 2, 2]),
        ],
        -1,
    )


check_zyx_from_matrix = register(
    Exercise(
        "zyx_from_matrix",
        "yaw-pitch-roll (ZYX) angles from a rotation matrix, gimbal lock included",
        solutions.zyx_from_matrix,
        _zyx_cases,
        compare=_zyx_compare,
        mistakes=[
            Mistake(
                "xyz_convention",
                "those are the angles of the lesson's XYZ convention, R = Rx Ry Rz (gspfk's matrix_to_euler): "
                "this exercise multiplies in the other order, R = Rz(psi) Ry(theta) Rx(phi). Multiply that "
                "product out first, as section 2 does for XYZ.",
                rot.matrix_to_euler,
                recipe="In Rz(psi) Ry(theta) Rx(phi) the first column is (cos psi cos theta, sin psi cos theta, "
                "-sin theta) and the last row is (-sin theta, cos theta sin phi, cos theta cos phi): read psi, "
                "theta and phi off those five entries with atan2.",
            ),
            Mistake(
                "reversed_order",
                "right angles, wrong order: return (psi, theta, phi), the angle of the leftmost factor Rz first.",
                lambda R: solutions.zyx_from_matrix(R).flip(-1),
            ),
            Mistake(
                "transposed",
                "your angles rebuild R^T, not R: check which index of R[i, j] is the row when you read "
                "the entries off the multiplied-out product.",
                lambda R: solutions.zyx_from_matrix(R.transpose(-1, -2)),
            ),
            Mistake(
                "degrees",
                "return radians.",
                lambda R: torch.rad2deg(solutions.zyx_from_matrix(R)),
            ),
            Mistake(
                "no_lock_branch",
                "right away from the lock, wrong at it: reread the gimbal-lock paragraph of section 2. At "
                "theta = +-90 deg the entries you read psi and phi from are zero (or rounding noise), and "
                "only one combination of psi and phi is defined.",
                _naive_zyx,
                recipe="When cos theta = hypot(R[0, 0], R[1, 0]) is below about 1e-9, set phi = 0 and read psi "
                "from the top-left 2x2 block: psi = atan2(-R[0, 1], R[1, 1]). Keep theta = atan2(-R[2, 0], "
                "cos theta), which is +-pi/2 there.",
            ),
        ],
        forbidden=(rot.matrix_to_euler,),
        idea="reread section 2: multiply Rz(psi) Ry(theta) Rx(phi) out (as the lesson does for Rx Ry Rz), find "
        "the entries that hold one angle each, and think about what happens to them at theta = +-90 deg.",
        recipe="theta = atan2(-R[2, 0], hypot(R[0, 0], R[1, 0])); psi = atan2(R[1, 0], R[0, 0]); phi = "
        "atan2(R[2, 1], R[2, 2]); where the hypot is below ~1e-9 use phi = 0 and psi = atan2(-R[0, 1], R[1, 1]). "
        "atan2 instead of asin: rounding can push |R[2, 0]| just past 1.",
    )
)


# ---------------------------------------------------------------------------- Exercise 2: 6D, columns
def _six_d_cases(g: torch.Generator) -> list[Case]:
    return [
        Case((torch.randn(64, 3, 2, generator=g, dtype=_F64) * 3.0,)),
        Case((torch.randn(3, 2, generator=g, dtype=_F64),)),  # one pair, no batch
        Case((torch.randn(2, 5, 3, 2, generator=g, dtype=_F64),)),  # two batch axes
    ]


def _columns(R):
    return R.transpose(-1, -2)


def _rows_convention(a):
    # gspfk's (pytorch3d's) row convention applied to the same two vectors
    return solutions.six_d_columns_to_matrix(a).transpose(-1, -2)


def _unnormalised_first(a):
    a1, a2 = a[..., :, 0], a[..., :, 1]
    b2 = _normalise(a2 - (a1 * a2).sum(-1, keepdim=True) * a1)
    return torch.stack([a1, b2, torch.linalg.cross(a1, b2, dim=-1)], dim=-1)


def _no_projection(a):
    b1, b2 = _normalise(a[..., :, 0]), _normalise(a[..., :, 1])
    return torch.stack([b1, b2, torch.linalg.cross(b1, b2, dim=-1)], dim=-1)


def _left_handed(a):
    R = solutions.six_d_columns_to_matrix(a)
    return torch.stack([R[..., :, 0], R[..., :, 1], -R[..., :, 2]], dim=-1)


def _row_major_read(a):
    # the (3, 2) block read as six numbers in memory order, then the package's map
    return _columns(rot.rotation_6d_to_matrix(a.reshape(a.shape[:-2] + (6,))))


check_six_d_columns_to_matrix = register(
    Exercise(
        "six_d_columns_to_matrix",
        "warm-up: the 6D map in Zhou et al.'s column convention",
        solutions.six_d_columns_to_matrix,
        _six_d_cases,
        compare=allclose(atol=1e-10),
        mistakes=[
            Mistake(
                "rows_not_columns",
                "those are gspfk's rows: in Zhou et al.'s convention b1, b2, b3 are the columns of R.",
                _rows_convention,
                recipe="Build b1, b2, b3 as in section 4, then stack them along the last axis (dim=-1).",
            ),
            Mistake(
                "first_vector_not_normalised",
                "normalise the first vector too (section 4's b1 = a1 / |a1|): "
                "without it the columns are not unit vectors.",
                _unnormalised_first,
            ),
            Mistake(
                "no_projection",
                "b2 must be orthogonal to b1: reread the Gram-Schmidt step of section 4.",
                _no_projection,
                recipe="b2 = normalise(a2 - (b1 . a2) b1).",
            ),
            Mistake(
                "left_handed",
                "det R = -1 here: b3 = b1 x b2, in that order, completes a right-handed frame.",
                _left_handed,
            ),
            Mistake(
                "read_in_memory_order",
                "a[..., :, 0] is the first column of the (3, 2) block; reading its six numbers in memory "
                "order mixes the two vectors.",
                _row_major_read,
                recipe="a1 = a[..., :, 0] and a2 = a[..., :, 1].",
            ),
        ],
        forbidden=(rot.rotation_6d_to_matrix,),
        idea="reread section 4 (the Gram-Schmidt equations): the same map, with the inputs and the outputs "
        "as columns instead of rows.",
        recipe="a1, a2 = a[..., :, 0], a[..., :, 1]; b1 = a1/|a1|; b2 = normalise(a2 - (b1 . a2) b1); "
        "b3 = b1 x b2; torch.stack([b1, b2, b3], dim=-1).",
    )
)


# ---------------------------------------------------------------------------- Exercise 3: chordal mean
def _spread_sets(g: torch.Generator, n_sets: int, n: int, want_negative: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Sets of ``n`` spread-out rotations whose weighted sum M has det M < 0 (``want_negative``) or
    > 0, with a unique nearest rotation: a clear gap between the singular values that decide it."""
    R_out, w_out = [], []
    while len(R_out) < n_sets:
        R = rot.so3_exp(torch.randn(256, n, 3, generator=g, dtype=_F64) * 3.0)
        w = 0.1 + torch.rand(256, n, generator=g, dtype=_F64)
        M = (w[..., None, None] * R).sum(1)
        S = torch.linalg.svdvals(M)
        if want_negative:
            ok = (torch.linalg.det(M) < 0) & (S[:, 1] - S[:, 2] > 0.05 * S[:, 0])
        else:
            ok = (torch.linalg.det(M) > 0) & (S[:, 2] > 0.05 * S[:, 0])
        R_out += list(R[ok])
        w_out += list(w[ok])
    return torch.stack(R_out[:n_sets]), torch.stack(w_out[:n_sets])


def _mean_cases(g: torch.Generator) -> list[Case]:
    centre = rot.so3_exp(torch.randn(16, 1, 3, generator=g, dtype=_F64) * 2.0)
    cluster = centre @ rot.so3_exp(0.3 * torch.randn(16, 5, 3, generator=g, dtype=_F64))
    w_cluster = 0.1 + torch.rand(16, 5, generator=g, dtype=_F64)
    neg = _spread_sets(g, 24, 4, True)
    pos = _spread_sets(g, 24, 6, False)
    return [Case((cluster, w_cluster)), Case(neg), Case(pos)]


def _weighted_sum(R, w):
    return (w[..., None, None] * R).sum(-3)


def _polar(M):
    U, _, Vh = torch.linalg.svd(M)
    return U @ Vh


def _quaternion_mean(R, w):
    q = rot.matrix_to_quaternion(R)  # w >= 0 for each, no sign alignment
    return rot.quaternion_to_matrix(_normalise((w[..., None] * q).sum(-2)))


def _euler_mean(R, w):
    e = rot.matrix_to_euler(R)
    return rot.euler_to_matrix((w[..., None] * e).sum(-2) / w.sum(-1, keepdim=True))


check_chordal_mean = register(
    Exercise(
        "chordal_mean",
        "the weighted chordal mean of rotations",
        solutions.chordal_mean,
        _mean_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "no_det_correction",
                "right where the rotations are clustered, a reflection (det = -1) where they are spread out: "
                "reread the determinant step of section 5's derivation. The sum of spread rotations can "
                "have a negative determinant.",
                lambda R, w: _polar(_weighted_sum(R, w)),
                recipe="Keep the correction of eq. (16): U diag(1, 1, det(U V^T)) V^T of the weighted sum.",
            ),
            Mistake(
                "unweighted",
                "every rotation counts with its weight w_i in the cost, and so in the matrix you project.",
                lambda R, w: solutions.chordal_mean(R, torch.ones_like(w)),
            ),
            Mistake(
                "no_projection",
                "the weighted average of rotation matrices is not a rotation: the mean must lie in SO(3).",
                lambda R, w: _weighted_sum(R, w) / w.sum(-1)[..., None, None],
            ),
            Mistake(
                "gram_schmidt",
                "Gram-Schmidt on two rows of the average is a rotation, but not the nearest one: the cost "
                "weighs all nine entries (section 5's picture).",
                lambda R, w: rot.rotation_6d_to_matrix(_weighted_sum(R, w)[..., :2, :].reshape(R.shape[:-3] + (6,))),
            ),
            Mistake(
                "quaternion_average",
                "an average of quaternions is another mean (and q and -q are the same rotation, so it "
                "depends on signs): this exercise's cost is the chordal one, sum_i w_i ||R - R_i||_F^2.",
                _quaternion_mean,
            ),
            Mistake(
                "euler_average",
                "averaging Euler angles is not averaging rotations (section 2: the angles are a chart with "
                "cuts, not a vector space).",
                _euler_mean,
            ),
        ],
        idea="expand each ||R - R_i||_F^2 as the derivation of section 5 expands ||R - M||_F^2: the cost "
        "becomes a constant minus a trace that is linear in R, and the rest of that derivation applies.",
        recipe="sum_i w_i ||R - R_i||^2 = 6 sum_i w_i - 2 tr(R^T M) with M = sum_i w_i R_i, so the mean is the "
        "nearest rotation to M: U diag(1, 1, det(U V^T)) V^T from the SVD M = U S V^T.",
    )
)
