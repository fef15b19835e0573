"""The Newton wing (core): the batched Newton / Levenberg-Marquardt loop on SE(3) that every
solver of the package shares.

* :mod:`~gspfk.newton.loop`: :func:`newton_solve`, in torch (any dtype and device, autograd-free);
* :mod:`~gspfk.newton.kernel`: the same loop as one compiled numba kernel over poses (float64 CPU),
  and the one-pose step the NumPy twin uses;
* :mod:`~gspfk.newton.lanes`: plain Newton on 32 poses at once, vectorized, ahead of that kernel;
* :mod:`~gspfk.newton.lean`: one pose in one compiled call (checks, Newton, box tests, ``|det J|``),
  the lean path of ``SinglePoseSolver`` and ``forward_kinematics``' one-pose shortcut;
* :mod:`~gspfk.newton.workers`: the thread pool the GIL-free kernels run their chunks on;
* :mod:`~gspfk.newton.first_call`: the one-line notice while a kernel compiles on first use.

It sits in the core, below the ``modes/`` wing (which polishes its homotopy's solutions with it) and
the ``solver/`` wing (exact FK, which may ask the certified modes whether an answer is ambiguous).
"""

from .loop import METHODS, newton_solve

__all__ = ["METHODS", "newton_solve"]
