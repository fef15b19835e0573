"""The initial values of :func:`gspfk.solver.fk.forward_kinematics`: one contract, ``init``.

* ``"home"``: x = 0, R = I;
* ``"randn"``: the paper's random initial value, ``torch.randn`` for the position (mm) and for XYZ
  Euler angles (rad), i.e. about 1 mm and 1 rad off the origin;
* a ``(position_mm, rotation)`` pair, broadcastable to the batch (rotation as matrix or wxyz);
* any object with ``predict(leg_lengths_mm) -> (position_mm, rotation)`` (a :class:`Predictor`):
  a trained model of :mod:`gspfk.nn` (the paper's "learned initial value + Newton-Raphson",
  section 4.4(b)), or your own. A model conditioned on the platform (``needs_geometry = True``, as
  :mod:`gspfk.nn.conditioned`'s) is called as ``predict(leg_lengths_mm, geometry=geom)`` with the
  solver's platform, so the hybrid works on any platform the model knows. What ``predict``
  returns is checked (float32/float64 tensors, ``(..., 3)`` and
  ``(..., 3, 3)`` for the batch, finite), and its rotations are projected onto SO(3) (SVD) in the
  dtype of the leg lengths, unless the model sets ``rotations_orthonormal = True``: a promise
  that is checked too. A broken contract is a ``ValueError`` naming the model's type. Weights on
  disk become such an object through ``gspfk.load_model(path)``; the core never imports the
  learning stack.
"""

from __future__ import annotations

import os
import warnings
from typing import Protocol, runtime_checkable

import torch

from ..geometry import GSPGeometry
from ..ik import ORTHONORMAL_TOL, SUPPORTED_DTYPES, Pose, broadcast_shapes, check_leg_lengths
from ..rotations import euler_to_matrix, orthonormalize

__all__ = ["Predictor", "initial_pose"]


@runtime_checkable
class Predictor(Protocol):
    """The one model contract: anything with ``predict(leg_lengths_mm) -> (position_mm, rotation)``
    (a :class:`~gspfk.nn.base.PoseRegressor`, a :class:`~gspfk.nn.inference.FrozenModel`, or your own
    object) is an initial value for ``gspfk.forward_kinematics(..., init=model)``.

    ``predict`` takes ``(..., 6)`` leg lengths in mm and returns ``(position_mm (..., 3), rotation
    (..., 3, 3))``, in the dtype and on the device of the input. The contract grows without breaking:
    a model with ``needs_geometry = True`` is conditioned on the platform and is called as
    ``predict(leg_lengths_mm, geometry=geom)``; every other model is called with the legs alone. An
    object with ``rotations_orthonormal = True`` promises rotation matrices orthonormal to the
    precision of that dtype, so the solver does not project them again.
    """

    def predict(self, leg_lengths_mm: torch.Tensor) -> Pose: ...


def initial_pose(init, geom: GSPGeometry, leg_lengths_mm: torch.Tensor, *, generator=None) -> Pose:
    """Initial values for :func:`gspfk.solver.fk.forward_kinematics`, by the contract of the module docstring.

    Args:
        init: ``"home"``, ``"randn"``, a ``(position_mm, rotation)`` pair or an object with ``predict``.
        geom: the platform.
        leg_lengths_mm: ``(..., 6)`` target leg lengths, mm.
        generator: the ``torch.Generator`` of ``"randn"``.

    Returns:
        :class:`~gspfk.ik.Pose` ``(position_mm (..., 3), rotation (..., 3, 3) or (..., 4))``.

    Raises:
        TypeError: an ``init`` that is none of these (a path names ``gspfk.load_model``).
        ValueError: what a ``predict`` returned breaks its contract (named with the model's type).
    """
    check_leg_lengths(leg_lengths_mm)
    batch = leg_lengths_mm.shape[:-1]
    dt, dev = leg_lengths_mm.dtype, leg_lengths_mm.device
    if isinstance(init, str) and init == "home":
        eye = torch.eye(3, dtype=dt, device=dev).expand(batch + (3, 3))
        return Pose(torch.zeros(batch + (3,), dtype=dt, device=dev), eye)
    if isinstance(init, str) and init == "randn":
        pos = torch.randn(batch + (3,), generator=generator, dtype=torch.float64)
        eul = torch.randn(batch + (3,), generator=generator, dtype=torch.float64)
        return Pose(pos.to(dtype=dt, device=dev), euler_to_matrix(eul).to(dtype=dt, device=dev))
    if isinstance(init, (tuple, list)) and len(init) == 2:
        return Pose(init[0], init[1])
    if hasattr(init, "predict"):
        return _learned_start(init, leg_lengths_mm, geom)
    if isinstance(init, (str, os.PathLike)):
        raise TypeError(
            f"init={init!r}: initial values are 'home', 'randn', a (position_mm, rotation) pair or an object "
            "with predict(leg_lengths_mm); turn weights on disk into a model with gspfk.load_model(path)"
        )
    raise TypeError(f"unsupported init of type {type(init).__name__}; see gspfk.solver.fk.initial_pose")


def _check_prediction(name: str, what: str, t, tail: tuple, batch) -> None:
    if not isinstance(t, torch.Tensor):
        raise ValueError(f"{name}.predict returned {what} as a {type(t).__name__}; expected a tensor")
    if t.dtype not in SUPPORTED_DTYPES:
        raise ValueError(f"{name}.predict returned {what} as {t.dtype}; expected float32 or float64")
    ok = t.dim() >= len(tail) and tuple(t.shape[t.dim() - len(tail) :]) == tail
    try:
        ok = ok and broadcast_shapes(t.shape[: t.dim() - len(tail)], batch) == batch
    except RuntimeError:
        ok = False
    if not ok:
        raise ValueError(f"{name}.predict returned {what} of shape {tuple(t.shape)} for legs {tuple(batch) + (6,)}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name}.predict returned non-finite {what} (NaN or inf)")


def _learned_start(model, leg_lengths_mm: torch.Tensor, geom: GSPGeometry) -> Pose:
    """``model.predict(legs)`` (with ``geometry=geom`` for a conditioned model), checked against
    the contract, rotations made rotations."""
    name, batch = type(model).__name__, leg_lengths_mm.shape[:-1]
    dt, dev = leg_lengths_mm.dtype, leg_lengths_mm.device
    if getattr(model, "needs_geometry", False) is True:
        with warnings.catch_warnings():  # (the hybrid is exact or flagged: a model off its family only starts it)
            warnings.filterwarnings("ignore", message=r".*off the family it was trained on")
            out = model.predict(leg_lengths_mm, geometry=geom)
    else:
        out = model.predict(leg_lengths_mm)
    if not (isinstance(out, (tuple, list)) and len(out) == 2):
        raise ValueError(f"{name}.predict must return (position_mm, rotation), got a {type(out).__name__}")
    position_mm, rotation = out
    _check_prediction(name, "position_mm", position_mm, (3,), batch)
    _check_prediction(name, "rotation", rotation, (3, 3), batch)
    # A float32 network's rotations are ~1e-6 off orthonormal, and Newton's left-multiplied
    # updates would keep that error: project them onto SO(3) in the caller's dtype, unless the
    # model promises that its predict already did (gspfk's models: ``rotations_orthonormal``),
    # a promise that is checked.
    if getattr(model, "rotations_orthonormal", False) is True:
        eye = torch.eye(3, dtype=rotation.dtype, device=rotation.device)
        err = float((rotation.transpose(-1, -2) @ rotation - eye).abs().amax()) if rotation.numel() else 0.0
        tol = 10 * max(ORTHONORMAL_TOL, 100 * torch.finfo(rotation.dtype).eps)
        if not err <= tol or bool((torch.linalg.det(rotation) <= 0).any()):
            raise ValueError(
                f"{name} promises rotations_orthonormal=True, but its predict returned matrices up to {err:.3g} "
                f"off orthonormal (tolerance {tol:.1e}) or with det <= 0"
            )
    done = getattr(model, "rotations_orthonormal", False) is True and rotation.dtype == dt
    rotation = rotation.to(dtype=dt, device=dev).expand(batch + (3, 3))
    if not done:
        rotation = orthonormalize(rotation)
    return Pose(position_mm.to(dtype=dt, device=dev), rotation)
