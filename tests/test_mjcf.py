"""The MJCF export settles to gspfk's FK pose (issue 27): the legs of a known pose commanded from
home, the model simulated until it settles, the platform's pose against the truth to <= 0.1 mm.
Skipped where the ``sim`` extra (``mujoco``) is missing."""

import math

import pytest
import torch

import gspfk
from gspfk.mjcf import leg_controls, make_mjcf, pose_from_body, settle
from gspfk.platforms.file import load_platform
from gspfk.rotations import euler_to_matrix, geodesic_angle

mujoco = pytest.importorskip("mujoco")


def _pose(platform, seed):
    """A pose well inside the platform's workspace and limits (its box shrunk by half)."""
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([v[0] for v in platform.workspace.as_dict().values()], dtype=torch.float64)
    hi = torch.tensor([v[1] for v in platform.workspace.as_dict().values()], dtype=torch.float64)
    u = torch.rand(6, generator=g, dtype=torch.float64)
    q = 0.25 * (lo + hi) + 0.5 * (u - 0.5) * (hi - lo) * 0.5
    x, R = q[:3], euler_to_matrix(torch.deg2rad(q[3:]))
    assert bool(platform.margins(x, R).feasible)
    return x, R


@pytest.mark.parametrize("name", ["small-hexapod", "paper"])
def test_mjcf_loads_and_settles_to_the_fk_pose(name):
    platform = load_platform(name)
    model = mujoco.MjModel.from_xml_string(make_mjcf(platform))
    assert model.nu == 6 and model.neq == 6  # six servos, six closing constraints
    x, R = _pose(platform, seed=3)
    legs = gspfk.inverse_kinematics(platform.geometry, x, R)
    got_x, got_R, got_legs = settle(platform, legs)
    fk = gspfk.forward_kinematics(platform, legs, tol_mm=1e-10)
    assert bool(fk.converged) and not bool(fk.ambiguous)
    assert float((got_x - fk.position_mm).norm()) <= 0.1, (got_x, fk.position_mm)
    assert math.degrees(float(geodesic_angle(got_R, fk.rotation))) <= 0.01
    assert float((got_legs - legs).abs().max()) <= 0.1


def test_home_is_the_models_rest_pose_and_controls_are_displacements():
    platform = load_platform("small-hexapod")
    model = mujoco.MjModel.from_xml_string(make_mjcf(platform))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    x, R = pose_from_body(platform, data.xpos[body], data.xmat[body])
    assert float(x.abs().max()) < 1e-9 and torch.allclose(R, torch.eye(3, dtype=R.dtype), atol=1e-12)
    home = platform.geometry.home_leg_lengths_mm
    assert abs(leg_controls(platform, home)).max() == 0.0
    assert leg_controls(platform, home + 10.0) == pytest.approx([0.01] * 6)
