import math

import numpy as np
import pytest
import torch

import gspfk
from gspfk import rotations
from gspfk.geometry import GSPGeometry


def _poses(n, seed=0, dtype=torch.float64):
    return gspfk.sample_poses(n, generator=torch.Generator().manual_seed(seed), dtype=dtype)


def _numpy_ik(base, top, pivot, x, R):
    """Independent per-pose reference: plain numpy, explicit homogeneous transform of eq. (4)."""
    out = []
    for k in range(x.shape[0]):
        T = np.eye(4)
        T[:3, :3] = R[k]
        T[:3, 3] = x[k] + pivot - R[k] @ pivot
        legs = []
        for i in range(6):
            c = (T @ np.append(top[i], 1.0))[:3]
            legs.append(math.dist(c, base[i]))
        out.append(legs)
    return np.array(out)


@pytest.mark.parametrize("pivot", ["base", "platform"])
def test_ik_against_independent_numpy(pivot):
    geom = GSPGeometry.paper(pivot=pivot)
    x, _, R = _poses(64, seed=1)
    ref = _numpy_ik(
        *(t.numpy() for t in (geom.base_points_mm, geom.top_points_mm, geom.pivot_mm)), x.numpy(), R.numpy()
    )
    got = gspfk.inverse_kinematics(geom, x, R)
    np.testing.assert_allclose(got.numpy(), ref, rtol=0, atol=1e-9)


def test_ik_home_pose_and_quaternion_input():
    geom = GSPGeometry.paper()
    home = gspfk.inverse_kinematics(geom, torch.zeros(3, dtype=torch.float64), torch.eye(3, dtype=torch.float64))
    torch.testing.assert_close(home, geom.home_leg_lengths_mm)
    x, _, R = _poses(16, seed=2)
    q = rotations.matrix_to_quaternion(R)
    torch.testing.assert_close(
        gspfk.inverse_kinematics(geom, x, q), gspfk.inverse_kinematics(geom, x, R), rtol=0, atol=1e-9
    )
    disp = gspfk.leg_displacements(geom, gspfk.inverse_kinematics(geom, x, R))
    torch.testing.assert_close(gspfk.leg_lengths_from_displacements(geom, disp), gspfk.inverse_kinematics(geom, x, R))


def test_pivot_matters_and_literal_eq4():
    x, _, R = _poses(8, seed=3)
    base, plat = GSPGeometry.paper(), GSPGeometry.paper(pivot="platform")
    c = gspfk.top_hinge_points(base, x, R)
    torch.testing.assert_close(c, torch.einsum("nij,kj->nki", R, base.top_points_mm) + x[:, None])
    assert not torch.allclose(gspfk.inverse_kinematics(base, x, R), gspfk.inverse_kinematics(plat, x, R))


def test_ik_batch_equals_loop_and_leading_shapes():
    geom = GSPGeometry.paper()
    x, _, R = _poses(12, seed=4)
    batch = gspfk.inverse_kinematics(geom, x.reshape(3, 4, 3), R.reshape(3, 4, 3, 3))
    assert batch.shape == (3, 4, 6)
    loop = torch.stack([gspfk.inverse_kinematics(geom, x[i], R[i]) for i in range(12)])
    torch.testing.assert_close(batch.reshape(12, 6), loop, rtol=0, atol=1e-10)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ik_dtypes_and_autograd(dtype):
    geom = GSPGeometry.paper()
    x, _, R = _poses(5, seed=5, dtype=dtype)
    x = x.requires_grad_()
    legs = gspfk.inverse_kinematics(geom, x, R)
    assert legs.dtype == dtype
    legs.sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()


def test_ik_bad_input():
    geom = GSPGeometry.paper()
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        gspfk.inverse_kinematics(geom, torch.zeros(4), torch.eye(3))
    with pytest.raises(ValueError, match="rotation must have shape"):
        gspfk.inverse_kinematics(geom, torch.zeros(3), torch.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        gspfk.inverse_kinematics(geom, torch.tensor([0.0, float("nan"), 0.0]), torch.eye(3))
    with pytest.raises(ValueError, match="unit norm"):
        gspfk.inverse_kinematics(geom, torch.zeros(3), torch.tensor([2.0, 0, 0, 0]))
    with pytest.raises(ValueError, match="orthonormal"):
        gspfk.inverse_kinematics(geom, torch.zeros(3), 2 * torch.eye(3))
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        gspfk.graph_geometric_message(geom, torch.zeros(5))


def test_rotation_inputs_are_checked():
    geom = GSPGeometry.paper()
    x = torch.zeros(3, dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64)
    T[:3, 3] = torch.tensor([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="homogeneous transform"):
        gspfk.inverse_kinematics(geom, x, T)
    near = torch.eye(3, dtype=torch.float64)
    near[0, 1] = 1e-4  # 1e-4 from orthonormal: refused (it would give FK a non-rotation)
    with pytest.raises(ValueError, match="orthonormal"):
        gspfk.inverse_kinematics(geom, x, near)
    with pytest.raises(ValueError, match="det"):
        gspfk.inverse_kinematics(geom, x, torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)))
    with pytest.raises(TypeError, match="floating"):
        gspfk.inverse_kinematics(geom, x, torch.eye(3, dtype=torch.long))
    with pytest.raises(TypeError, match="floating"):
        gspfk.inverse_kinematics(geom, torch.zeros(3, dtype=torch.long), torch.eye(3))
    # four quaternions in a (4, 4) tensor are still quaternions
    q = rotations.matrix_to_quaternion(_poses(4, seed=9).rotation)
    assert gspfk.inverse_kinematics(geom, x, q).shape == (4, 6)
    # float32 rotations built from float32 angles pass (their error is ~1e-7)
    R32 = _poses(64, seed=10, dtype=torch.float32).rotation
    assert gspfk.inverse_kinematics(geom, torch.zeros(3), R32).dtype == torch.float32


def test_ik_gradcheck_float64():
    geom = GSPGeometry.paper()
    x, _, R = _poses(3, seed=11)
    w = rotations.so3_log(R).requires_grad_()
    x = x.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda x, w: gspfk.inverse_kinematics(geom, x, rotations.so3_exp(w)), (x, w))


@pytest.mark.parametrize("pivot", ["base", "platform"])
def test_leg_jacobian_matches_autograd(pivot):
    geom = GSPGeometry.paper(pivot=pivot)
    x, _, R = _poses(6, seed=6)
    J = gspfk.leg_jacobian(geom, x, R)
    for k in range(6):

        def f(d, k=k):
            return gspfk.inverse_kinematics(geom, x[k] + d[:3], rotations.so3_exp(d[3:]) @ R[k])

        Jk = torch.autograd.functional.jacobian(f, torch.zeros(6, dtype=torch.float64))
        torch.testing.assert_close(J[k], Jk, rtol=0, atol=1e-9)
