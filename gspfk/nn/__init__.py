"""Network modules: the model contract (:class:`~gspfk.nn.base.PoseRegressor`), graph layers (eqs. (7)-(15)) and
models (GCT-FKP, variants, MLP baselines)."""

from .base import PoseRegressor, count_parameters
from .inference import FrozenModel, freeze_for_inference, onnxruntime_available, onnxruntime_network
from .layers import ChebGAC, ChebGConv, GraAttention, GraphNet, LAMGConv, MultiHeadAttention, ResSemGConv, SemGConv
from .models import GCTFKP, MODEL_NAMES, TINY_KWARGS, MLPBaseline, build_model, model_family

__all__ = [
    "GCTFKP",
    "MODEL_NAMES",
    "TINY_KWARGS",
    "ChebGAC",
    "ChebGConv",
    "FrozenModel",
    "GraAttention",
    "GraphNet",
    "LAMGConv",
    "MLPBaseline",
    "MultiHeadAttention",
    "PoseRegressor",
    "ResSemGConv",
    "SemGConv",
    "build_model",
    "count_parameters",
    "freeze_for_inference",
    "model_family",
    "onnxruntime_available",
    "onnxruntime_network",
]
