"""Network modules: the model contract (:class:`~gspfk.nn.base.PoseRegressor`), graph layers (eqs. (7)-(15)) and
models (GCT-FKP, variants, MLP baselines)."""

from .base import PoseRegressor, Predictor, count_parameters
from .inference import FrozenModel, freeze_for_inference, onnxruntime_available, onnxruntime_network
from .layers import ChebGAC, ChebGConv, GraAttention, GraphNet, LAMGConv, MultiHeadAttention, ResSemGConv, SemGConv
from .models import (
    GCTFKP,
    MODEL_NAMES,
    REGISTRY,
    TINY_KWARGS,
    MLPBaseline,
    ModelSpec,
    build_model,
    model_family,
    model_spec,
)

__all__ = [
    "GCTFKP",
    "MODEL_NAMES",
    "REGISTRY",
    "TINY_KWARGS",
    "ChebGAC",
    "ChebGConv",
    "FrozenModel",
    "GraAttention",
    "GraphNet",
    "LAMGConv",
    "MLPBaseline",
    "ModelSpec",
    "MultiHeadAttention",
    "PoseRegressor",
    "Predictor",
    "ResSemGConv",
    "SemGConv",
    "build_model",
    "count_parameters",
    "freeze_for_inference",
    "model_family",
    "model_spec",
    "onnxruntime_available",
    "onnxruntime_network",
]
