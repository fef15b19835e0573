"""Kinematic calibration through the differentiable kinematics: hinge points (and leg-length offsets)
that best explain measurements.

A built platform differs from its drawing by a few mm in every hinge point, and each actuator's
zero may be off. Both bias forward kinematics by mm. Calibration estimates the 36 hinge coordinates
(``theta = [a_1..a_6, b_1..b_6]``, base frame, home pose) and optionally six offsets ``o_i`` with

    measured leg length  l_i = || x + R (b_i - p) + p - a_i || + o_i

from measurements, by Levenberg-Marquardt (damped Gauss-Newton) on one of two residuals:

* ``residual="legs"`` (:func:`~gspfk.calibration.fit.calibrate`): measured poses ``(x_k, R_k)`` and leg lengths ``l_k``;
  the residual is ``IK_theta(x_k, R_k) + o - l_k`` (mm). Its Jacobian comes from autograd through
  :func:`gspfk.ik.leg_vectors` (``torch.func.jacrev``, vmapped over the poses).
* ``residual="pose"`` (:func:`~gspfk.calibration.fit.calibrate_from_fk`): leg lengths and a few measured poses, perhaps
  positions only (a laser tracker on one point). The residual is the pose error of
  ``FK_theta(l_k)`` against the measurement: position (mm) and, where rotations are measured, the
  rotation error ``log(R_meas^T R)`` times ``rotation_scale_mm``. Its Jacobian comes from autograd
  through :func:`gspfk.solver.fk.forward_kinematics`, whose implicit-function gradient reaches the hinge
  points: the differentiable FK at work.

Identifiability: the base frame is the frame the poses are measured in, so all 36 coordinates
(and the offsets) are observable from poses that vary in all six directions. From positions only,
a common turn of the top points about the pivot is not (a *gauge*: 3 directions, fixed by
:func:`~gspfk.calibration.identify.align_top_points`). Too few poses, repeated poses or pure translations leave more
directions undetermined: a zero residual then proves nothing. Each calibration therefore compares
the numerical rank of its Jacobian at the solution with the number of unknowns less the gauge; a
shortfall is reported (``Calibration.rank``, ``unidentifiable``), warned about, and the result is
not ``converged``. The pivot ``p`` is a convention, not a physical point: it is kept fixed.

Redundancy: the residuals beyond the rank, ``n_residuals - rank``, are what checks the fit. With
none (36 residuals for 36 unknowns) any noise is fitted exactly and an rms of 1e-14 proves nothing;
the result is then not ``converged``, and below ``MIN_REDUNDANCY_RATIO`` residuals per determined
unknown a warning says so (``Calibration.redundancy``, ``noise_mm``).

Outliers: one gross error pulls least squares by tens of mm. ``loss="huber"`` or ``"cauchy"``
(:mod:`gspfk.calibration.robust`) makes the fit robust by iteratively reweighted least squares;
whatever the loss, the measurements whose residuals stand out are named (``Calibration.outliers``).

The wing's modules: :mod:`~gspfk.calibration.fit` (the two residuals), :mod:`~gspfk.calibration.robust`
(Levenberg-Marquardt, IRLS, outliers), :mod:`~gspfk.calibration.identify` (rank, gauge, redundancy)
and :mod:`~gspfk.calibration.measurements` (the CSV file of measurements).
"""

from .fit import Calibration, calibrate, calibrate_from_fk
from .identify import (
    MIN_REDUNDANCY_RATIO,
    PARAMETER_NAMES,
    RANK_RTOL,
    align_top_points,
    hinge_error_mm,
    perturbed_geometry,
)
from .measurements import Measurements, MeasurementsFileError, read_measurements, write_measurements
from .robust import LOSSES, OUTLIER_SIGMAS, Outlier

__all__ = [
    "LOSSES",
    "MIN_REDUNDANCY_RATIO",
    "OUTLIER_SIGMAS",
    "PARAMETER_NAMES",
    "RANK_RTOL",
    "Calibration",
    "Measurements",
    "MeasurementsFileError",
    "Outlier",
    "align_top_points",
    "calibrate",
    "calibrate_from_fk",
    "hinge_error_mm",
    "perturbed_geometry",
    "read_measurements",
    "write_measurements",
]
