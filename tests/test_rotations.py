import math

import pytest
import pytorch_kinematics.transforms as pkt
import torch

from gspfk import rotations as rot


def _R(n, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 4, generator=g, dtype=torch.float64)
    return pkt.quaternion_to_matrix(q / q.norm(dim=-1, keepdim=True)).to(dtype)


@pytest.mark.parametrize("name", list(rot.REPRESENTATIONS))
def test_heads_give_rotations(name):
    raw = torch.randn(64, rot.representation_dim(name), generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    R = rot.representation_to_matrix(name, raw)
    eye = torch.eye(3, dtype=torch.float64)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye.expand_as(R), atol=1e-10, rtol=1e-05)
    torch.testing.assert_close(torch.det(R), torch.ones(64, dtype=torch.float64), atol=1e-10, rtol=1e-05)


def test_round_trips():
    R = _R(50)
    torch.testing.assert_close(
        rot.rotation_quaternion_to_matrix(3.0 * rot.matrix_to_quaternion(R)), R, atol=1e-10, rtol=1e-05
    )
    torch.testing.assert_close(rot.rotation_6d_to_matrix(pkt.matrix_to_rotation_6d(R)), R, atol=1e-10, rtol=1e-05)
    torch.testing.assert_close(rot.rotation_9d_to_matrix(R.reshape(-1, 9)), R, atol=1e-10, rtol=1e-05)
    e = (torch.rand(50, 3, dtype=torch.float64) - 0.5) * 2  # |ry| < 1 rad: inside the Euler chart
    torch.testing.assert_close(rot.matrix_to_euler(rot.euler_to_matrix(e)), e, atol=1e-10, rtol=1e-05)
    # 10D: A = I - q q^T has q as the eigenvector of its smallest eigenvalue
    q = rot.matrix_to_quaternion(R)
    A = torch.eye(4, dtype=torch.float64) - q[:, :, None] * q[:, None, :]
    i, j = torch.triu_indices(4, 4)
    torch.testing.assert_close(rot.rotation_10d_to_matrix(A[:, i, j]), R, atol=1e-09, rtol=1e-05)
    w = torch.randn(20, 3, dtype=torch.float64)
    w = w / w.norm(dim=-1, keepdim=True) * torch.rand(20, 1, dtype=torch.float64) * 3.0
    torch.testing.assert_close(rot.so3_log(rot.so3_exp(w)), w, atol=1e-09, rtol=1e-05)


def test_euler_convention_is_xyz_intrinsic():
    e = torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64)
    Rx = pkt.axis_and_angle_to_matrix_33(torch.tensor([1.0, 0, 0], dtype=torch.float64), e[0:1])[0]
    Ry = pkt.axis_and_angle_to_matrix_33(torch.tensor([0, 1.0, 0], dtype=torch.float64), e[1:2])[0]
    Rz = pkt.axis_and_angle_to_matrix_33(torch.tensor([0, 0, 1.0], dtype=torch.float64), e[2:3])[0]
    torch.testing.assert_close(rot.euler_to_matrix(e), Rx @ Ry @ Rz, atol=1e-12, rtol=1e-05)


def test_svd_head_fixes_reflections():
    M = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)).reshape(1, 9)
    assert torch.det(rot.rotation_9d_to_matrix(M)) > 0


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_geodesic_angle_exact(dtype):
    R = _R(10, dtype=dtype)
    assert torch.all(rot.geodesic_angle(R, R) == 0)  # pytorch-kinematics' so3_relative_angle: 0.405 deg
    axis = torch.nn.functional.normalize(torch.randn(10, 3, dtype=torch.float64), dim=-1)
    # float32 cannot resolve angles below ~1e-7 rad relative to an arbitrary R; float64 down to 1e-6 deg
    degs = [1e-2, 1.0, 30.0, 90.0, 179.0, 179.999] + ([1e-6, 1e-4] if dtype == torch.float64 else [])
    for deg in degs:
        th = math.radians(deg)
        dR = rot.so3_exp(axis * th).to(dtype)
        got = rot.geodesic_angle(R, R @ dR).double()
        rtol = 1e-6 if dtype == torch.float64 else 2e-3
        atol = 0 if dtype == torch.float64 else 2e-6
        torch.testing.assert_close(got, torch.full_like(got, th), rtol=rtol, atol=atol, msg=deg)
    half = rot.so3_exp(axis * math.pi)
    torch.testing.assert_close(
        rot.geodesic_angle(torch.eye(3, dtype=torch.float64).expand(10, 3, 3), half),
        torch.full((10,), math.pi, dtype=torch.float64),
        rtol=1e-05,
        atol=1e-08,
    )


def test_geodesic_angle_gradient_finite_at_zero():
    R = _R(4)
    w = torch.zeros(4, 3, dtype=torch.float64, requires_grad=True)
    rot.geodesic_angle(R, rot.so3_exp(w) @ R).sum().backward()
    assert torch.isfinite(w.grad).all()
    w2 = torch.full((4, 3), 1e-3, dtype=torch.float64, requires_grad=True)
    rot.geodesic_angle(R, rot.so3_exp(w2) @ R).sum().backward()
    torch.testing.assert_close(
        w2.grad, torch.full((4, 3), 1 / math.sqrt(3), dtype=torch.float64), atol=1e-06, rtol=1e-05
    )


def test_shape_errors_name_the_shape():
    with pytest.raises(ValueError, match=r"\(\.\.\., 9\).*\(4, 8\)"):
        rot.rotation_9d_to_matrix(torch.zeros(4, 8))
    with pytest.raises(ValueError, match="unknown rotation representation"):
        rot.representation_dim("7d")


@pytest.mark.parametrize("name", list(rot.REPRESENTATIONS))
def test_rotation_heads_gradcheck_float64(name):
    raw = torch.randn(3, rot.representation_dim(name), dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    raw.requires_grad_()
    assert torch.autograd.gradcheck(lambda r: rot.representation_to_matrix(name, r), (raw,))


@pytest.mark.parametrize("eps", [1e-3, 1e-6, 1e-9])
def test_so3_log_near_pi(eps):
    axis = torch.tensor([0.36, -0.48, 0.8], dtype=torch.float64)
    axis = axis / axis.norm()
    w = (math.pi - eps) * axis
    got = rot.so3_log(rot.so3_exp(w))
    # the axis-angle vector at pi - eps is unique; the log must recover it, not its antipode
    torch.testing.assert_close(got, w, rtol=0, atol=1e-6)
    torch.testing.assert_close(rot.so3_exp(got), rot.so3_exp(w), rtol=0, atol=1e-12)
