"""The FK solver wing: leg lengths -> pose, exact to ``tol_mm``, with every answer's standing.

* :mod:`~gspfk.solver.fk`: :func:`~gspfk.solver.fk.forward_kinematics` (the one entry point), the
  backend choice; :mod:`~gspfk.solver.trajectory`: :func:`~gspfk.solver.trajectory.solve_trajectory`;
* :mod:`~gspfk.solver.solution`: :class:`~gspfk.solver.solution.FKSolution`, the result;
* :mod:`~gspfk.solver.initial`: initial values (``init="home"``, a pose, or any ``predict`` model);
* :mod:`~gspfk.solver.policy`: the second tries and the ambiguity flag;
* :mod:`~gspfk.solver.nearby`: the local search for a second solution the flag needs;
* :mod:`~gspfk.solver.single`: :class:`~gspfk.solver.single.SinglePoseSolver`, the float64 twin for one pose
  (a controller's loop: the compiled kernel, or NumPy);
* :mod:`~gspfk.solver.one_pose`: ``forward_kinematics``' shortcut for one pose without gradient;
* :mod:`~gspfk.solver.branch`: the branch decisions (the survey, the certified check); :mod:`~gspfk.solver.cache`:
  their caches per platform and box;

It runs the batched Newton / Levenberg-Marquardt loop of :mod:`gspfk.newton.loop` (a core wing, which
the modes wing polishes with too), and may ask the certified homotopy of :mod:`gspfk.modes`.
"""

from .fk import FKSolution, forward_kinematics, initial_pose
from .nearby import nearby_modes
from .policy import SuccessMasks, success_mask
from .single import SinglePoseSolution, SinglePoseSolver
from .trajectory import solve_trajectory

__all__ = [
    "FKSolution",
    "SinglePoseSolution",
    "SinglePoseSolver",
    "SuccessMasks",
    "forward_kinematics",
    "initial_pose",
    "nearby_modes",
    "solve_trajectory",
    "success_mask",
]
