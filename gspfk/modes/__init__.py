"""The assembly-modes wing: every real FK solution of a set of legs, certified.

* :mod:`~gspfk.modes.assembly`: :func:`assembly_modes` (certified homotopy, or a many-start search);
* :mod:`~gspfk.modes.homotopy`: parameter homotopy in Study coordinates, and its certificate;
* :mod:`~gspfk.modes.start`: the stored generic start system (``start.json``);
* :mod:`~gspfk.modes.track`: the compiled path tracker;
* :mod:`~gspfk.modes.map`: real-mode counts over a slice of the workspace.

It sits above the solver wing (it polishes with :func:`gspfk.newton.loop.newton_solve`).
"""

from .assembly import MAX_STARTS, AssemblyModes, assembly_modes
from .map import ModeCountMap, real_mode_count_map

__all__ = ["MAX_STARTS", "AssemblyModes", "ModeCountMap", "assembly_modes", "real_mode_count_map"]
