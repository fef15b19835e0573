"""gspfk: differentiable kinematics and learned forward kinematics of the 6-UCU Gough-Stewart platform.

Layers, each importing only the ones below it (``tests/test_layering.py`` checks every import,
including those inside functions):

* core (torch, pytorch-kinematics, NumPy only): :mod:`~gspfk.geometry`, :mod:`~gspfk.rotations`,
  :mod:`~gspfk.ik` (pose -> legs), :mod:`~gspfk.workspace`, :mod:`~gspfk.newton.loop`,
  :mod:`~gspfk.modes.assembly`, :mod:`~gspfk.solver.fk`, :mod:`~gspfk.solver.initial`, :mod:`~gspfk.solver.policy` and
  :mod:`~gspfk.solver.single` (legs -> pose),
  :mod:`~gspfk.calibration` (hinge points from measurements),
  :mod:`~gspfk.graph` (prism graph, eq. (6) message), :mod:`~gspfk.data`, :mod:`~gspfk.settings`;
* learning: :mod:`~gspfk.nn`, :mod:`~gspfk.nn.losses`, :mod:`~gspfk.learning.metrics`, :mod:`~gspfk.learning.train`;
* top: :mod:`~gspfk.paper`, :mod:`~gspfk.learning.weights`, :mod:`~gspfk.viz`, :mod:`~gspfk.urdf`,
  :mod:`~gspfk.cli`.

``import gspfk`` loads the core only; :func:`load_model` pulls in the learning stack when called.
"""

from . import graph, platforms, rotations
from .calibration import Calibration, calibrate, calibrate_from_fk
from .data import DatasetSpec, FKDataset, load_or_make_dataset, make_dataset
from .geometry import GSPGeometry, convert_pivot
from .graph import graph_geometric_message
from .ik import (
    Pose,
    inverse_kinematics,
    leg_displacements,
    leg_jacobian,
    leg_lengths_from_displacements,
    top_hinge_points,
)
from .modes.assembly import AssemblyModes, assembly_modes
from .platform import LimitMargins, Limits, Platform, as_geometry, limit_margins
from .platforms.file import PlatformFileError, load_platform
from .sampling import PoseSample, sample_poses
from .settings import FAST
from .solver.fk import FKSolution, forward_kinematics, initial_pose
from .solver.policy import (  # (documented in gspfk.learning.metrics; core, so no learning stack)
    SuccessMasks,
    success_mask,
)
from .solver.single import SinglePoseSolution, SinglePoseSolver
from .solver.trajectory import solve_trajectory
from .version import __version__
from .workspace import TABLE1_BOX, WorkspaceBox

__all__ = [
    "Calibration",
    "calibrate",
    "calibrate_from_fk",
    "FAST",
    "TABLE1_BOX",
    "AssemblyModes",
    "WorkspaceBox",
    "assembly_modes",
    "convert_pivot",
    "DatasetSpec",
    "FKDataset",
    "FKSolution",
    "GSPGeometry",
    "LimitMargins",
    "Limits",
    "Platform",
    "PlatformFileError",
    "as_geometry",
    "limit_margins",
    "load_platform",
    "Pose",
    "PoseSample",
    "SinglePoseSolution",
    "SinglePoseSolver",
    "SuccessMasks",
    "__version__",
    "forward_kinematics",
    "graph",
    "graph_geometric_message",
    "initial_pose",
    "inverse_kinematics",
    "leg_displacements",
    "leg_jacobian",
    "leg_lengths_from_displacements",
    "load_model",
    "load_pretrained",
    "load_or_make_dataset",
    "make_dataset",
    "platforms",
    "rotations",
    "sample_poses",
    "solve_trajectory",
    "success_mask",
    "top_hinge_points",
]


def __getattr__(name: str):
    # the shipped weights live in the top layer; reading them loads the learning stack, on demand
    if name == "PRETRAINED":
        from .learning.weights import PRETRAINED

        return PRETRAINED
    raise AttributeError(f"module 'gspfk' has no attribute {name!r}")


def load_pretrained(name: str = "best", **kwargs):
    """Shipped trained weights by name (``"best"``: the most accurate).

    See :func:`gspfk.learning.weights.load_pretrained`.
    """
    from .learning.weights import load_pretrained as _load

    return _load(name, **kwargs)


def load_model(path, **kwargs):
    """A trained model from a checkpoint written by ``gspfk train``; see :func:`gspfk.learning.weights.load_model`.

    The result has ``predict(leg_lengths_mm) -> (position_mm, rotation)``, so it can be passed to
    :func:`gspfk.solver.fk.forward_kinematics` as ``init``.
    """
    from .learning.weights import load_model as _load

    return _load(path, **kwargs)
