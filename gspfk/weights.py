"""Loaders that turn weights on disk into models with the ``predict`` contract (top layer).

``gspfk.fk`` takes any object with ``predict(leg_lengths_mm) -> (position_mm, rotation)`` as its
initial value and never reads files; this module is where a path becomes such an object.

* :func:`load_model`: a checkpoint written by ``gspfk train`` (``torch.load(weights_only=True)``).
* :func:`save_pretrained` / :func:`load_pretrained`: shipped weights, a ``NAME.safetensors`` file
  (tensors only) beside a ``NAME.json`` file (model name, constructor arguments, geometry, and how
  the weights were made: command, wall time, machine, metrics). Neither format can carry code.
  :data:`PRETRAINED` lists the weights inside the package (``gspfk/pretrained/``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from .data import atomic_write
from .geometry import GSPGeometry
from .nn.base import PoseRegressor
from .nn.inference import onnxruntime_available
from .nn.models import build_model
from .train import CheckpointMismatchError, load_checkpoint

__all__ = ["PRETRAINED", "PRETRAINED_DIR", "load_model", "load_pretrained", "save_pretrained"]

PRETRAINED_FORMAT = "gspfk-pretrained-v1"
#: Where the shipped weights live (inside the package, so an install carries them).
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"


def _shipped() -> dict[str, dict]:
    out = {}
    for meta in sorted(PRETRAINED_DIR.glob("*.json")):
        try:
            out[meta.stem] = json.loads(meta.read_text())
        except (OSError, ValueError):
            continue
    return out


#: name -> metadata (model, command, wall time, machine, metrics) of every shipped set of weights.
PRETRAINED: dict[str, dict] = _shipped()


def load_model(path: str | os.PathLike, *, device="cpu", model: str | None = None) -> PoseRegressor:
    """A trained model from a checkpoint written by ``gspfk train`` (no code is unpickled).

    Args:
        path: the ``checkpoint.pt`` file (or a run directory holding one), or a ``.safetensors``
            file written by :func:`save_pretrained`.
        device: where to put the weights.
        model: if given, the model name the checkpoint must hold.

    Returns:
        The model in eval mode, a :class:`~gspfk.nn.base.PoseRegressor`.

    Raises:
        FileNotFoundError: no such file.
        gspfk.train.CheckpointMismatchError: unreadable or not a gspfk checkpoint.
    """
    p = Path(os.fspath(path))
    if p.is_dir() and (p / "checkpoint.pt").is_file():
        p = p / "checkpoint.pt"
    if p.suffix == ".safetensors":
        net = _load_safetensors(p, device)
        if model is not None and net.registry_name != model:
            raise CheckpointMismatchError(f"{p} holds model {net.registry_name!r}, not {model!r}")
        return net
    net, _ = load_checkpoint(p, model=model, map_location=device)
    return net


def save_pretrained(model: PoseRegressor, path: str | os.PathLike, *, name: str, meta: dict | None = None) -> Path:
    """Write ``model`` as ``path.safetensors`` + ``path.json`` (atomically).

    Args:
        model: a model built by :func:`gspfk.nn.models.build_model`.
        path: the file stem (``.../gct-fkp`` writes ``gct-fkp.safetensors`` and ``gct-fkp.json``).
        name: the model's registry name (``"gct-fkp"``, ``"resmlp"``, ...).
        meta: anything to record beside it (command, wall time, machine, metrics).

    Returns:
        The path of the ``.safetensors`` file.
    """
    from safetensors.torch import save_file

    stem = Path(os.fspath(path))
    stem.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()}
    info = {
        "format": PRETRAINED_FORMAT,
        "model": name,
        "model_kwargs": dict(model.config),
        "geometry": model.geometry.as_dict(),
        # the parameters' dtype (a state dict may begin with an integer buffer)
        "dtype": str(next(model.parameters()).dtype).replace("torch.", ""),
        **(meta or {}),
    }
    weights = stem.with_suffix(".safetensors")
    atomic_write(weights, lambda p: save_file(tensors, str(p)))
    atomic_write(stem.with_suffix(".json"), lambda p: p.write_text(json.dumps(info, indent=1) + "\n"))
    for p in (weights, stem.with_suffix(".json")):
        p.chmod(0o644)  # package data: readable by every user of an install
    return weights


def _load_safetensors(weights: Path, device) -> PoseRegressor:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    meta_path = weights.with_suffix(".json")
    if not weights.is_file():
        raise FileNotFoundError(f"no weights at {weights}")
    try:
        info = json.loads(meta_path.read_text())
    except (OSError, ValueError) as e:
        raise CheckpointMismatchError(f"{meta_path}: cannot read the model description ({e})") from None
    if info.get("format") != PRETRAINED_FORMAT:
        raise CheckpointMismatchError(f"{meta_path} is not a gspfk model description ({PRETRAINED_FORMAT})")
    try:
        state = load_file(str(weights), device="cpu")
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointMismatchError(f"{weights} cannot be read as safetensors ({e})") from None
    try:
        net = build_model(info["model"], GSPGeometry.from_dict(info["geometry"]), **info.get("model_kwargs", {}))
        net.load_state_dict(state)
    except (KeyError, RuntimeError, ValueError, TypeError) as e:
        raise CheckpointMismatchError(f"{weights}: weights do not fit model {info.get('model')!r}: {e}") from None
    net.registry_name = info["model"]
    net.pretrained_info = info
    return net.to(dtype=getattr(torch, info.get("dtype", "float32")), device=device).eval()


def load_pretrained(name: str = "best", *, device="cpu") -> PoseRegressor:
    """Shipped trained weights by name (see :data:`PRETRAINED`).

    Args:
        name: a key of :data:`PRETRAINED`, or ``"best"``: the most accurate shipped model (smallest
            translation median on fresh Table 1 poses, as recorded in its metadata).
        device: where to put the weights.

    Returns:
        The model in eval mode, with ``predict(leg_lengths_mm) -> (position_mm, rotation)``; its
        metadata is ``model.pretrained_info``, its name in :data:`PRETRAINED` ``model.pretrained_name``.
    """
    if not PRETRAINED:
        raise FileNotFoundError(f"no shipped weights in {PRETRAINED_DIR}")
    if name == "best":
        name = min(PRETRAINED, key=lambda k: PRETRAINED[k].get("metrics", {}).get("trans_median_mm", float("inf")))
    if name not in PRETRAINED:
        raise KeyError(f"no shipped weights named {name!r}; choose from {sorted(PRETRAINED)} or 'best'")
    net = _load_safetensors(PRETRAINED_DIR / f"{name}.safetensors", device)
    net.pretrained_name = name  # ("best" resolved)
    if onnxruntime_available() and net.device.type == "cpu":
        net.inference_backend = "onnxruntime"  # fixed weights: one export serves every predict
    return net
