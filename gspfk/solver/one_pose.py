"""``forward_kinematics``' shortcut for one pose without gradient (:func:`solve_one_pose`).

The compiled kernel of :mod:`gspfk.newton.kernel` where numba is on, the NumPy twin of
:mod:`gspfk.solver.single` elsewhere; it hands every pose that needs the batched policy (not
converged, far outside the box, near the singular surface) back to the batched solver. An answer
just outside the workspace (in the grown box) whose branch is certain is the batched policy's
answer too (:mod:`gspfk.solver.policy` keeps it, marked outside): the shortcut returns it, marked
``in_workspace`` False, so that a controller loop whose poses leave the box pays no more there. The NumPy
copies of a geometry are cached per geometry object, in this module (never on the object), and
rebuilt when its tensors change in place.
"""

from __future__ import annotations

import math
import weakref

import numpy as np
import torch

from ..geometry import GSPGeometry
from ..newton import kernel as newton_kernel
from ..newton import lean
from ..workspace import WorkspaceBox, pose_coordinates
from . import branch
from .single import SinglePoseSolution, SinglePoseSolver, _feasible, _legs_array

__all__ = ["solve_one_pose"]


_CACHE: dict = {}


def _per_geometry(geom: GSPGeometry, kind: str, make):
    """``make()`` once per geometry object and ``kind``, kept in this module (never written onto the
    user's object) while the object lives, and remade when its tensors change (storage or version)."""
    key = tuple((t.data_ptr(), t._version) for t in (geom.base_points_mm, geom.top_points_mm, geom.pivot_mm))
    slot = (id(geom), kind)
    entry = _CACHE.get(slot)
    if entry is not None and entry[0]() is geom and entry[1] == key:
        return entry[2]
    value = make()
    # the weak reference drops the entry with the geometry (ids are reused after that)
    ref = weakref.ref(geom, lambda _, slot=slot, cache=_CACHE: cache.pop(slot, None))
    _CACHE[slot] = (ref, key, value)
    return value


def solve_one_pose(geom: GSPGeometry, leg_lengths_mm: torch.Tensor, x0, R0, *, tol_mm: float, max_iter: int,
                   box: WorkspaceBox | None, limits=None, det_min: float = 1e-8, damping: float = 1e-3,
                   across_boundary: bool = True):  # fmt: skip
    """One pose without autograd through the compiled kernel (or this twin without numba).

    Args:
        geom: the platform; leg_lengths_mm: ``(6,)`` tensor (float32 or float64, CPU).
        x0, R0: ``(3,)`` and ``(3, 3)`` start tensors, or ``None`` for home.
        tol_mm, max_iter, box, det_min, damping, across_boundary: as
            :func:`gspfk.solver.fk.forward_kinematics` (``max_iter >= 1``).
        limits: :class:`gspfk.platform.Limits` or ``None``.

    Returns:
        :class:`~gspfk.solver.single.SinglePoseSolution`, or ``None`` where the batched solver must decide: not
        converged, far outside the workspace (beyond the grown box), or a branch that is not certain
        (:mod:`gspfk.solver.branch`). An answer just outside the workspace with a certain branch
        comes back marked ``in_workspace`` False, as the batched policy leaves it.
    """
    rot_tol = 1e-6 if R0 is None or R0.dtype == torch.float64 else 100 * 2.0**-23  # (as_rotation_matrix: 100 eps)
    if newton_kernel.enabled() and limits is None:
        sol = _lean(geom, leg_lengths_mm, x0, R0, rot_tol, box, tol_mm, max_iter, det_min, damping, across_boundary)
        if sol is not False:
            return sol
    legs = _legs_array(leg_lengths_mm)
    x_np = x0.detach().double().numpy() if x0 is not None else None
    R_np = R0.detach().double().numpy() if R0 is not None else None
    if newton_kernel.enabled():
        x_np, R_np = SinglePoseSolver._check_start(x_np, R_np, rot_tol)  # (copies: the kernel writes into them)
        kg = _kernel_geometry(_cached(geom, box), geom)
        err, iterations, det = lean.solve_one(
            kg, legs, x_np, R_np, tol_mm=tol_mm, max_iter=max_iter, det_min=det_min, damping=damping
        )
        sol = SinglePoseSolution(x_np, R_np, err < tol_mm, iterations, err)
    else:
        solver = _per_geometry(geom, "numpy", lambda: SinglePoseSolver(geom, box=None))
        x_np, R_np = solver._check_start(x_np, R_np, rot_tol)
        sol, det = solver._iterate(legs, x_np, R_np, tol_mm, max_iter, x0 is None and R0 is None, det_min, damping)
    if not sol.converged:
        return None
    sol.in_workspace = _feasible(geom, limits, sol.position_mm, sol.rotation)
    if box is not None:
        coordinates = pose_coordinates(sol.position_mm, sol.rotation)  # (once, for both boxes)
        if not branch.grown_box(box).contains_coordinates(coordinates):
            return None
        if math.isnan(det):  # no step taken
            det = _per_geometry(geom, "numpy", lambda: SinglePoseSolver(geom, box=None)).scaled_abs_det(
                sol.position_mm, sol.rotation
            )
        # |det| at the last Newton iterate (tol_mm from the solution at most): the batched path
        # decides every pose whose branch is not certain
        if not det >= _certain_above(_cached(geom, box), geom, box, across_boundary):
            return None
        sol.in_box = box.contains_coordinates(coordinates)
        sol.in_workspace = sol.in_box and sol.in_workspace
    return sol


def _lean(geom, leg_lengths_mm, x0, R0, rot_tol, box, tol_mm, max_iter, det_min, damping, across=True):
    """:func:`solve_one_pose` in one compiled call (:mod:`gspfk.newton.lean`): its answer, ``None``
    (the batched solver decides), or ``False`` for input the kernel refuses (the NumPy checks of
    the full path then raise the error that names it)."""
    legs = leg_lengths_mm.detach()
    legs = (legs if legs.dtype == torch.float64 else legs.double()).numpy()
    if x0 is None:
        x, R = np.zeros(3), _EYE.copy()
    else:  # (copies: the kernel writes the answer into them)
        x, R = (t.detach().to(torch.float64, copy=True).contiguous().numpy() for t in (x0, R0))
    entry = _cached(geom, box)
    settings = np.array([tol_mm, max_iter, det_min, damping], dtype=np.float64)
    code, err, iterations, det = lean.solve_lean(_kernel_geometry(entry, geom), np.ascontiguousarray(legs), x, R,
                                                 settings, branch.kernel_edges(box), check_start=x0 is not None,
                                                 rot_tol=rot_tol)  # fmt: skip
    if code == lean.BAD_INPUT:
        return False
    if not code & lean.CONVERGED:
        return None
    sol = SinglePoseSolution(x, R, True, iterations, err)
    if box is None:
        return sol
    # |det| at the last Newton iterate (tol_mm from the solution at most): the batched path decides
    # every pose whose branch is not certain, and every answer beyond the grown box
    if not (code & lean.NEAR and det >= _certain_above(entry, geom, box, across)):
        return None
    sol.in_box = sol.in_workspace = bool(code & lean.IN_BOX)
    return sol


_EYE = np.eye(3)


def _cached(geom: GSPGeometry, box: WorkspaceBox | None) -> list:
    """``[kernel geometry, branch survey of box]`` of ``geom``, each made on first use: one cache
    entry per geometry and box, for both kernel paths."""
    return _per_geometry(geom, ("kernel", box), lambda: [None, None])


def _kernel_geometry(entry: list, geom: GSPGeometry) -> newton_kernel.KernelGeometry:
    if entry[0] is None:
        entry[0] = newton_kernel.KernelGeometry(geom)
    return entry[0]


def _certain_above(entry: list, geom: GSPGeometry, box: WorkspaceBox, across: bool) -> float:
    """The ``|det J|`` above which the shortcut keeps an answer's branch: the top of the local
    search's band (:data:`gspfk.solver.branch.LOCAL_SEARCH_BAND` times the survey's threshold);
    below it the batched policy decides."""
    if entry[1] is None:
        entry[1] = branch.branch_survey(geom, box)
    return branch.LOCAL_SEARCH_BAND * entry[1].threshold(across)
