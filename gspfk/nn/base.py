r"""The one contract every pose regressor of gspfk keeps.

A :class:`PoseRegressor` maps leg lengths to a pose in three steps:

.. math::

    \text{leg lengths (mm)} \xrightarrow{\texttt{encode}} \text{network input}
    \xrightarrow{\texttt{forward}} \text{raw outputs} \xrightarrow{\texttt{decode}}
    (x_{\text{mm}}, R)

* :meth:`~PoseRegressor.encode` builds the network's own input (the graph-geometric message for
  GCT-FKP, leg displacements for an MLP), including its input scaling;
* ``forward`` is the network, raw outputs in, raw outputs out (what the losses see);
* :meth:`~PoseRegressor.decode` maps raw outputs to ``(position_mm (B, 3), rotation (B, 3, 3))``,
  including the output scaling;
* :meth:`~PoseRegressor.loss` is the training loss on raw outputs (eq. (19) by default);
* :meth:`~PoseRegressor.predict` runs the three in eval mode without gradients, in chunks, on the
  model's device and dtype, for leg lengths of any floating dtype, device and leading shape, and
  returns the pose in the caller's dtype and device.

Scaling constants are registered buffers, so they travel with the weights. The trainer, the FK
solver (``init=model``), the benchmarks and the notebooks use this contract only.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from ..data import FKDataset
from ..ik import Pose, check_leg_lengths
from ..rotations import orthonormalize
from ..solver.initial import Predictor  # noqa: F401 (the contract lives in the core, beside the solver; importable here)
from .losses import DEFAULT_BETA, pose_loss

__all__ = ["PoseRegressor", "count_parameters"]  # (Predictor: documented in gspfk.solver.initial)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


class PoseRegressor(nn.Module):
    """Base class of the pose regressors (GCT-FKP family, MLPs, ...).

    Subclasses implement :meth:`encode`, ``forward`` and :meth:`decode`, and set ``config``
    (their constructor arguments, stored in checkpoints) and ``rotation`` (the representation
    of their rotation head).
    """

    #: Poses per chunk in :meth:`predict`: on a CPU these networks are memory-bound, and a chunk whose
    #: activations stay in cache is faster than one pass over 4000 poses (benchmarks/bench_inference.py).
    inference_chunk: int = 512
    #: Poses per ONNX Runtime call on the data-parallel path (:mod:`gspfk.nn.inference`): the graph
    #: networks were fastest on 64-pose pieces on 2 cores (their activations stay in L2 cache).
    ort_chunk: int = 64
    #: How the ONNX Runtime path runs. ``True`` (default) cuts a batch into :attr:`ort_chunk`-pose pieces
    #: run on single-threaded sessions by one worker thread per torch thread; ``False`` runs each
    #: call in one session with as many intra-op threads as torch has (:mod:`gspfk.nn.inference`).
    ort_data_parallel: bool = True
    #: :meth:`predict` returns rotations orthonormal to the precision of the caller's dtype (the
    #: heads build rotations; a float32 network's are polished in float64 for float64 callers, to
    #: 1e-14 for trained heads, 1e-11 at worst for random ones; tests/test_nn.py holds every model to it), so
    #: ``gspfk.forward_kinematics`` does not project them again (``python -m benchmarks.bench_fk`` times the hybrid).
    rotations_orthonormal: bool = True
    #: How :meth:`predict` runs the network: ``"eager"`` (torch) or ``"onnxruntime"`` (an in-memory
    #: ONNX export, re-exported when the weights change; see :mod:`gspfk.nn.inference`). Shipped
    #: weights load with ``"onnxruntime"`` where it is installed; set it on your own models.
    inference_backend: str = "eager"
    rotation: str = "9d"
    config: dict

    # ------------------------------------------------------------------ the three steps
    def encode(self, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
        """``(B, 6)`` leg lengths (mm, float64 on the model's device) -> the network input, in the
        model's dtype."""
        raise NotImplementedError

    def decode(self, raw) -> Pose:
        """Raw network outputs -> :class:`~gspfk.ik.Pose` ``(position_mm (B, 3), rotation (B, 3, 3))``."""
        raise NotImplementedError

    def loss(self, raw, target: FKDataset, *, beta: float = DEFAULT_BETA) -> torch.Tensor:
        """Training loss on a batch: eq. (19) on the decoded pose unless a subclass says otherwise.

        Args:
            raw: ``forward``'s output for the batch.
            target: the batch's ground truth (on the model's device and dtype).
            beta: weight of the rotation term.
        """
        position_mm, rotation = self.decode(raw)
        return pose_loss(position_mm, rotation, target.position_mm, target.rotation, beta)

    def fit_scaling(self, train: FKDataset) -> None:
        """Fit input and output standardisation on a training split (the trainer's
        ``standardize``); models with fixed physical scaling keep theirs (the default)."""

    # ------------------------------------------------------------------ helpers
    @property
    def dtype(self) -> torch.dtype:
        """Floating dtype of the parameters."""
        return next(self.parameters()).dtype

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def predict(self, leg_lengths_mm: torch.Tensor, batch_size: int | None = None, *, geometry=None) -> Pose:
        """Poses for leg lengths, in eval mode and without gradients.

        Args:
            leg_lengths_mm: ``(..., 6)`` leg lengths, mm, any floating dtype and device.
            batch_size: poses per chunk (default :attr:`inference_chunk`).
            geometry: ignored: a one-platform model knows its platform (the grown contract of
                :class:`~gspfk.solver.initial.Predictor`; a conditioned model, :mod:`gspfk.nn.conditioned`,
                requires it).

        Returns:
            :class:`~gspfk.ik.Pose` ``(position_mm (..., 3), rotation (..., 3, 3))`` in the dtype
            and on the device of ``leg_lengths_mm``.
        """
        network = self
        if self.inference_backend == "onnxruntime":
            from .inference import onnxruntime_network  # (one way: inference does not import this module)

            network = onnxruntime_network(self)
        return self.predict_with(network, leg_lengths_mm, batch_size)

    def predict_with(
        self, network: Callable, leg_lengths_mm: torch.Tensor, batch_size: int | None = None, *, context=None
    ) -> Pose:
        """:meth:`predict` through another callable in place of the network (``network(x) -> raw
        outputs`` as ``forward``): a frozen TorchScript graph, ``torch.compile(model)``, an ONNX
        Runtime session. Encoding, chunking, decoding and the caller's dtype are :meth:`predict`'s.

        ``context``: a per-pose tensor ``(N, ...)`` for the ``N`` poses of the flattened legs, cut
        into the same chunks and passed to ``encode(legs, context)`` (the platform of a conditioned
        model, :mod:`gspfk.nn.conditioned`)."""
        check_leg_lengths(leg_lengths_mm)
        size = self.inference_chunk if batch_size is None else batch_size
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f"batch_size must be an integer >= 1, got {size!r}")
        lead, dt, dev = leg_lengths_mm.shape[:-1], leg_lengths_mm.dtype, leg_lengths_mm.device
        # Input scaling is done in float64 before the cast to the model's dtype: leg lengths of
        # ~1300 mm lose 1e-4 mm in float32 before the home length is subtracted.
        flat = leg_lengths_mm.reshape(-1, 6).to(dtype=torch.float64, device=self.device)
        was_training = self.training
        self.eval()
        try:
            with torch.no_grad():
                # (no network call on 0 poses: an ONNX Reshape cannot tell a 0-sized batch from "keep")
                chunks = flat.split(size) if len(flat) else ()
                if context is None:
                    parts = [self.decode(network(self.encode(chunk))) for chunk in chunks]
                else:
                    pieces = zip(chunks, context.to(self.device).split(size), strict=False)
                    parts = [self.decode(network(self.encode(chunk, c))) for chunk, c in pieces]
        finally:
            self.train(was_training)
        if parts:
            position_mm = torch.cat([p.position_mm for p in parts])
            rotation = torch.cat([p.rotation for p in parts])
        else:
            position_mm = flat.new_zeros(0, 3)
            rotation = flat.new_zeros(0, 3, 3)
        rotation = rotation.to(dtype=dt, device=dev)
        if torch.finfo(dt).eps < torch.finfo(self.dtype).eps:
            # a float32 network's rotations are orthonormal to ~1e-6; one polar step in the caller's
            # precision makes them rotations there (to ~1e-14), so IK's checks accept them
            rotation = orthonormalize(rotation)
        return Pose(position_mm.to(dtype=dt, device=dev).reshape(lead + (3,)), rotation.reshape(lead + (3, 3)))

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.config.items())
