"""A frozen, CPU-optimised snapshot of a trained model for batched inference.

``freeze_for_inference(model)`` traces the eval-mode network on one chunk, freezes it (weights become
constants) and lets ``torch.jit.optimize_for_inference`` fuse it (oneDNN on CPUs): about 25% faster
than eager for GCT-FKP at batch 4000 on 2 CPU cores (``benchmarks/bench_models.py``). The result is a
**snapshot**: weights changed afterwards are not seen; freeze again after training or loading.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

__all__ = ["FrozenInference", "freeze_for_inference"]


class FrozenInference:
    """Callable ``X -> model(X)`` on chunks of ``chunk`` poses through a frozen TorchScript graph."""

    def __init__(self, scripted, chunk: int, multi_output: bool):
        self.scripted, self.chunk, self.multi_output = scripted, chunk, multi_output

    @torch.no_grad()
    def __call__(self, X: torch.Tensor):
        outs = [self.scripted(x) for x in X.split(self.chunk)]
        if self.multi_output:
            return tuple(torch.cat([o[i] for o in outs]) for i in range(len(outs[0])))
        return torch.cat(outs)

    def __repr__(self) -> str:
        return f"FrozenInference(chunk={self.chunk})"


def freeze_for_inference(model: nn.Module, example: torch.Tensor, chunk: int = 512) -> FrozenInference:
    """Freeze ``model`` (put in eval mode) for inputs shaped like ``example`` (any batch size).

    Args:
        model: a :mod:`gspfk.nn` model.
        example: one input batch (a message ``(B, 12, 3)`` for GCT-FKP, displacements ``(B, 6)`` for
            an MLP); its batch size does not matter.
        chunk: poses per call of the frozen graph (cache-sized chunks are fastest on a CPU).
    """
    model.eval()
    ex = example[:chunk]
    with torch.no_grad(), warnings.catch_warnings():
        # TorchScript is in maintenance mode upstream; its deprecation warnings are not actionable here.
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(model, ex, check_trace=False)
        scripted = torch.jit.optimize_for_inference(torch.jit.freeze(traced))
        out = model(ex)
    return FrozenInference(scripted, chunk, isinstance(out, tuple))
