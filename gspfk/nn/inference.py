"""A frozen, CPU-optimised snapshot of a trained model for batched inference.

``freeze_for_inference(model)`` traces the eval-mode network on one chunk, freezes it (weights become
constants) and lets ``torch.jit.optimize_for_inference`` fuse it (oneDNN on CPUs): about 20% faster
than eager for GCT-FKP at batch 4000 on 2 CPU cores (``python -m benchmarks.bench_models``). The
result keeps the model contract (``predict``) and is a **snapshot**: weights changed afterwards are
not seen; freeze again after training or loading.
"""

from __future__ import annotations

import warnings

import torch

from ..ik import Pose
from .base import PoseRegressor

__all__ = ["FrozenModel", "freeze_for_inference"]


class FrozenModel:
    """``predict`` of a :class:`~gspfk.nn.base.PoseRegressor` through a frozen TorchScript network."""

    def __init__(self, model: PoseRegressor, scripted, chunk: int):
        self.model, self.scripted, self.chunk = model, scripted, chunk

    def predict(self, leg_lengths_mm: torch.Tensor, batch_size: int | None = None) -> Pose:
        """As :meth:`gspfk.nn.base.PoseRegressor.predict`, in chunks of ``chunk`` poses by default."""
        return self.model._predict(leg_lengths_mm, batch_size or self.chunk, self.scripted)

    def __repr__(self) -> str:
        return f"FrozenModel({type(self.model).__name__}, chunk={self.chunk})"


def freeze_for_inference(model: PoseRegressor, chunk: int | None = None) -> FrozenModel:
    """Freeze ``model`` (put in eval mode) for CPU batch inference.

    Args:
        model: a :class:`~gspfk.nn.base.PoseRegressor`.
        chunk: poses per call of the frozen graph (default: the model's ``inference_chunk``;
            cache-sized chunks are fastest on a CPU).

    Returns:
        :class:`FrozenModel` with ``predict(leg_lengths_mm) -> (position_mm, rotation)``.
    """
    chunk = chunk or model.inference_chunk
    model.eval()
    geom = model.geometry.to(device=model.device)
    example = model.encode(geom.home_leg_lengths_mm.expand(chunk, 6))
    with torch.no_grad(), warnings.catch_warnings():
        # TorchScript is in maintenance mode upstream; its deprecation warnings are not actionable here.
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(model, example, check_trace=False)
        scripted = torch.jit.optimize_for_inference(torch.jit.freeze(traced))
    return FrozenModel(model, scripted, chunk)
