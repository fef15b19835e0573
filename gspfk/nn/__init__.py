"""Network modules: graph layers (eqs. (7)-(15)) and models (GCT-FKP, variants, MLP baselines)."""

from .inference import FrozenInference, freeze_for_inference
from .layers import ChebGAC, ChebGConv, GraAttention, GraphNet, LAMGConv, MultiHeadAttention, ResSemGConv, SemGConv
from .models import GCTFKP, MODEL_NAMES, PAPER_PARAMS_M, MLPBaseline, build_model, count_parameters

__all__ = [
    "GCTFKP",
    "MODEL_NAMES",
    "PAPER_PARAMS_M",
    "ChebGAC",
    "ChebGConv",
    "GraAttention",
    "GraphNet",
    "LAMGConv",
    "MLPBaseline",
    "MultiHeadAttention",
    "ResSemGConv",
    "SemGConv",
    "FrozenInference",
    "build_model",
    "freeze_for_inference",
    "count_parameters",
]
