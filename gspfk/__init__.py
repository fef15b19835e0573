"""gspfk: differentiable kinematics and learned forward kinematics of the 6-UCU Gough-Stewart platform.

The core (``geometry``, ``rotations``, ``kinematics``, ``graph``, ``data``) depends on torch and
pytorch-kinematics only. ``nn``, ``losses``, ``metrics``, ``train`` and ``refine`` build the learning
stack on it; ``viz`` (matplotlib, meshcat) and ``cli`` sit on top and are imported lazily.
"""

__version__ = "0.1.0"

from . import graph, rotations  # noqa: E402
from .data import DatasetSpec, FKDataset, graph_geometric_message, load_or_make_dataset, make_dataset, sample_poses
from .geometry import GSPGeometry
from .kinematics import (
    FKSolution,
    SinglePoseSolver,
    inverse_kinematics,
    leg_displacements,
    leg_jacobian,
    leg_lengths_from_displacements,
    solve_forward_kinematics,
    top_hinge_points,
)
from .refine import forward_kinematics, initial_poses, solve_trajectory, success_mask  # noqa: E402

__all__ = [
    "DatasetSpec",
    "FKDataset",
    "FKSolution",
    "SinglePoseSolver",
    "forward_kinematics",
    "initial_poses",
    "solve_trajectory",
    "success_mask",
    "GSPGeometry",
    "graph",
    "graph_geometric_message",
    "inverse_kinematics",
    "leg_displacements",
    "leg_jacobian",
    "leg_lengths_from_displacements",
    "load_or_make_dataset",
    "make_dataset",
    "rotations",
    "sample_poses",
    "solve_forward_kinematics",
    "top_hinge_points",
]
