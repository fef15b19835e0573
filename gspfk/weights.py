"""Loaders that turn weights on disk into models with the ``predict`` contract (top layer).

``gspfk.fk`` takes any object with ``predict(leg_lengths_mm) -> (position_mm, rotation)`` as its
initial value and never reads files; this module is where a path becomes such an object.
"""

from __future__ import annotations

import os

from .nn.base import PoseRegressor
from .train import load_checkpoint

__all__ = ["load_model"]


def load_model(path: str | os.PathLike, *, device="cpu", model: str | None = None) -> PoseRegressor:
    """A trained model from a checkpoint written by ``gspfk train`` (no code is unpickled).

    Args:
        path: the ``checkpoint.pt`` file (or a run directory holding one).
        device: where to put the weights.
        model: if given, the model name the checkpoint must hold.

    Returns:
        The model in eval mode, a :class:`~gspfk.nn.base.PoseRegressor`.

    Raises:
        FileNotFoundError: no such file.
        gspfk.train.CheckpointMismatchError: unreadable or not a gspfk checkpoint.
    """
    p = os.fspath(path)
    if os.path.isdir(p) and os.path.isfile(os.path.join(p, "checkpoint.pt")):
        p = os.path.join(p, "checkpoint.pt")
    net, _ = load_checkpoint(p, model=model, map_location=device)
    return net
