"""Reference solutions for lesson 10 (calibration: hinge points and leg offsets from measurements)."""

from __future__ import annotations

import torch

from ...calibration import calibrate_from_fk
from ...data import make_dataset
from ...geometry import GSPGeometry
from ...solver.fk import forward_kinematics


def lm_step(J: torch.Tensor, r: torch.Tensor, lam: float) -> torch.Tensor:
    """The Levenberg-Marquardt step with Marquardt's scaling: ``(J^T J + lam diag(J^T J)) d = -J^T r``.
    Shapes ``(m, n), (m,), float -> (n,)``."""
    JtJ = J.T @ J
    return torch.linalg.solve(JtJ + lam * torch.diag(JtJ.diagonal()), -(J.T @ r))


def identifiable_from_heights(n_poses: int = 48, seed: int = 5) -> int:
    """The rank of the Jacobian of the measured platform *heights* (z of the position only) with
    respect to the 36 hinge coordinates and 6 leg offsets, at the nominal platform, over
    ``n_poses`` Table 1 poses: how many parameter combinations a height-only tracker identifies."""
    nominal = GSPGeometry.paper()
    legs = make_dataset(nominal, n_poses, seed=seed).leg_lengths_mm

    def heights(theta):
        g = GSPGeometry(theta[:18].view(6, 3), theta[18:36].view(6, 3), nominal.pivot_mm)
        return forward_kinematics(g, legs - theta[36:], box=None, tol_mm=1e-11).position_mm[:, 2]

    zeros = torch.zeros(6, dtype=torch.float64)
    theta0 = torch.cat([nominal.base_points_mm.flatten(), nominal.top_points_mm.flatten(), zeros])
    J = torch.autograd.functional.jacobian(heights, theta0)  # (n_poses, 42)
    s = torch.linalg.svdvals(J)
    return int((s > 1e-8 * s[0]).sum())


def fit_from_positions(
    nominal: GSPGeometry, leg_lengths_mm: torch.Tensor, position_mm: torch.Tensor
) -> tuple[GSPGeometry, torch.Tensor]:
    """Hinge points and leg offsets from measured legs ``(N, 6)`` and measured positions ``(N, 3)``
    only: ``(calibrated geometry, offsets (6,) mm)``, the offsets to subtract from measured legs."""
    cal = calibrate_from_fk(nominal, leg_lengths_mm, position_mm, None, leg_offsets=True)
    return cal.geometry, cal.leg_offsets_mm
