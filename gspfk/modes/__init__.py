"""The assembly-modes wing: every real FK solution of a set of legs, certified.

* :mod:`~gspfk.modes.assembly`: :func:`~gspfk.modes.assembly.assembly_modes` (certified homotopy, or a
  many-start search);
* :mod:`~gspfk.modes.homotopy`: parameter homotopy in Study coordinates, and its certificate;
* :mod:`~gspfk.modes.real`: the homotopy's real modes of many leg sets, polished (shared with exact FK's
  certified branch decisions);
* :mod:`~gspfk.modes.mirror`: the mirror pairs of a platform with planar base and top (half the paths);
* :mod:`~gspfk.modes.start`: the stored generic start system (``start.json``);
* :mod:`~gspfk.modes.track`: the compiled path tracker;
* :mod:`~gspfk.modes.map`: real-mode counts over a slice of the workspace;
* :mod:`~gspfk.modes.reach`: :func:`~gspfk.modes.reach.workspace_map`, the constant-orientation reachable
  workspace under a platform's limits, its singular surface and certified mode counts.

It sits above the solver wing (it polishes with :func:`gspfk.newton.loop.newton_solve`).
"""

from .assembly import MAX_STARTS, AssemblyModes, assembly_modes
from .map import ModeCountMap, real_mode_count_map
from .reach import DET_TOL, WorkspaceMap, workspace_map

__all__ = [
    "DET_TOL",
    "MAX_STARTS",
    "AssemblyModes",
    "ModeCountMap",
    "WorkspaceMap",
    "assembly_modes",
    "real_mode_count_map",
    "workspace_map",
]
