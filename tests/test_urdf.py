from pathlib import Path

import pytest
import pytorch_kinematics as pk
import torch

import gspfk
from gspfk.urdf import leg_joint_names, leg_joint_values, make_urdf

URDF = Path(__file__).resolve().parents[1] / "urdf" / "gsp_6ucu.urdf"


def test_committed_urdf_matches_geometry():
    assert URDF.read_text() == make_urdf(gspfk.GSPGeometry.paper()), "run python urdf/generate_urdf.py"


@pytest.mark.parametrize("pivot", ["base", "platform"])
def test_leg_chains_close_on_ik_hinge_points(pivot):
    geom = gspfk.GSPGeometry.paper(pivot=pivot)
    text = make_urdf(geom).encode()
    x, _, R = gspfk.sample_poses(32, generator=torch.Generator().manual_seed(7))
    q = leg_joint_values(geom, x, R)  # (32, 6, 6)
    c = gspfk.top_hinge_points(geom, x, R)
    legs = gspfk.inverse_kinematics(geom, x, R)
    torch.testing.assert_close(q[..., 2] * 1000, legs, rtol=1e-05, atol=1e-08)
    for i in range(1, 7):
        chain = pk.build_serial_chain_from_urdf(text, f"leg{i}_top", "base_link").to(dtype=torch.float64)
        assert chain.get_joint_parameter_names() == leg_joint_names(i)
        T = chain.forward_kinematics(q[:, i - 1]).get_matrix()
        # pytorch-kinematics parses URDF origins in float32: about 1e-5 mm of rounding
        torch.testing.assert_close(
            T[:, :3, 3] * 1000, c[:, i - 1], atol=0.0001, rtol=1e-05, msg=f"leg {i} misses its hinge point"
        )
        torch.testing.assert_close(
            T[:, :3, :3], R, atol=1e-09, rtol=1e-05, msg=f"leg {i} end frame is not the platform's"
        )


def test_platform_frame():
    geom = gspfk.GSPGeometry.paper()
    x, _, R = gspfk.sample_poses(4, generator=torch.Generator().manual_seed(8))
    chain = pk.build_serial_chain_from_urdf(URDF.read_bytes(), "platform", "base_link").to(dtype=torch.float64)
    T = chain.forward_kinematics(leg_joint_values(geom, x, R)[:, 0]).get_matrix()
    # with the literal eq. (4) the platform frame is T = [R x; 0 1] and b_i are its coordinates
    assert torch.allclose(T[:, :3, 3] * 1000, x, atol=1e-4) and torch.allclose(T[:, :3, :3], R, atol=1e-9)
