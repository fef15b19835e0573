"""Loaders that turn weights on disk into models with the ``predict`` contract (top layer).

``gspfk.solver.fk`` takes any object with ``predict(leg_lengths_mm) -> (position_mm, rotation)`` as its
initial value and never reads files; this module is where a name or a path becomes such an object.
The file formats themselves live in :mod:`gspfk.learning.checkpoint`:

* :func:`load_model`: a shipped name (``"best"``, ``"gct-fkp"``, ...), a checkpoint written by
  ``gspfk train`` (``torch.load(weights_only=True)``) or a ``.safetensors`` weights file.
* :func:`save_pretrained` / :func:`load_pretrained`: weights as a ``NAME.safetensors`` file (tensors
  only) beside a ``NAME.json`` file (model name, constructor arguments, geometry, dtype, the sha256 of
  the weights, and how they were made: command, wall time, machine, metrics, per-epoch history).
  Neither format can carry code. :data:`PRETRAINED` lists the weights inside the package
  (``gspfk/pretrained/``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..nn.base import PoseRegressor
from ..nn.inference import onnxruntime_available
from .checkpoint import CheckpointMismatchError, load_checkpoint, load_weights, save_weights

__all__ = [
    "ONE_PLATFORM_PRETRAINED",
    "PRETRAINED",
    "PRETRAINED_DIR",
    "load_model",
    "load_pretrained",
    "resolve_pretrained",
    "save_pretrained",
]

#: Where the shipped weights live (inside the package, so an install carries them).
PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "pretrained"


def _shipped() -> dict[str, dict]:
    out = {}
    for meta in sorted(PRETRAINED_DIR.glob("*.json")):
        try:
            out[meta.stem] = json.loads(meta.read_text())
        except (OSError, ValueError):
            continue
    return out


#: name -> metadata (model, command, wall time, machine, metrics, history) of every shipped set of weights.
PRETRAINED: dict[str, dict] = _shipped()

#: name -> metadata of the shipped models that know one platform, the paper's, and predict from
#: ``leg_lengths_mm`` alone. The others (``"conditioned": true`` in their metadata, such as
#: ``any-platform``) take the platform too.
ONE_PLATFORM_PRETRAINED: dict[str, dict] = {k: v for k, v in PRETRAINED.items() if not v.get("conditioned", False)}


def resolve_pretrained(name: str) -> str:
    """A key of :data:`PRETRAINED` for ``name``: itself, or for ``"best"`` the most accurate shipped
    model (smallest translation median on fresh Table 1 poses, as recorded in its metadata).

    Raises:
        FileNotFoundError: no weights are shipped.
        KeyError: no shipped weights of that name.
    """
    if not PRETRAINED:
        raise FileNotFoundError(f"no shipped weights in {PRETRAINED_DIR}")
    if name == "best":
        # among the one-platform models: "best" is a drop-in init=... that needs no geometry
        fixed = ONE_PLATFORM_PRETRAINED
        return min(fixed, key=lambda k: fixed[k].get("metrics", {}).get("trans_median_mm", float("inf")))
    if name not in PRETRAINED:
        raise KeyError(f"no shipped weights named {name!r}; choose from {sorted(PRETRAINED)} or 'best'")
    return name


def load_model(path: str | os.PathLike, *, device="cpu", model: str | None = None) -> PoseRegressor:
    """A trained model from a shipped name, a checkpoint or a weights file (no code is unpickled).

    Args:
        path: a name of :data:`PRETRAINED` or ``"best"`` (where no such file exists: see
            :func:`load_pretrained`), a ``checkpoint.pt`` written by ``gspfk train`` (or a run
            directory holding one), or a ``.safetensors`` file written by :func:`save_pretrained`.
        device: where to put the weights.
        model: if given, the model name the file must hold.

    Returns:
        The model in eval mode, a :class:`~gspfk.nn.base.PoseRegressor`.

    Raises:
        FileNotFoundError: no such file and no shipped weights of that name.
        gspfk.learning.checkpoint.CheckpointMismatchError: unreadable, damaged or not a gspfk model.
    """
    p = Path(os.fspath(path))
    if not p.exists() and (str(path) == "best" or str(path) in PRETRAINED):
        net = load_pretrained(str(path), device=device)
    elif p.is_dir() and (p / "checkpoint.pt").is_file():
        net = load_checkpoint(p / "checkpoint.pt", model=model, map_location=device).model
    elif p.suffix == ".safetensors":
        net = load_weights(p, device)
    elif not p.exists():
        names = f"; shipped names: {', '.join(sorted(PRETRAINED))} or best" if PRETRAINED else ""
        raise FileNotFoundError(f"no checkpoint or weights at {p}{names}")
    else:
        net = load_checkpoint(p, model=model, map_location=device).model
    if model is not None and getattr(net, "registry_name", model) != model:
        raise CheckpointMismatchError(f"{p} holds model {net.registry_name!r}, not {model!r}")
    return net


def save_pretrained(model: PoseRegressor, path: str | os.PathLike, *, name: str, meta: dict | None = None) -> Path:
    """Write ``model`` as ``path.safetensors`` + ``path.json`` (atomically; the JSON carries the
    sha256 of the weights, checked by every load).

    Args:
        model: a model built by :func:`gspfk.nn.models.build_model`.
        path: the file stem (``.../gct-fkp`` writes ``gct-fkp.safetensors`` and ``gct-fkp.json``).
        name: the model's registry name (``"gct-fkp"``, ``"resmlp"``, ...).
        meta: anything to record beside it (command, wall time, machine, metrics).

    Returns:
        The path of the ``.safetensors`` file.
    """
    return save_weights(model, path, name=name, meta=meta)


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
    name = resolve_pretrained(name)
    net = load_weights(PRETRAINED_DIR / f"{name}.safetensors", device)
    net.pretrained_name = name  # ("best" resolved)
    if onnxruntime_available() and net.device.type == "cpu":
        net.inference_backend = "onnxruntime"  # fixed weights: one export serves every predict
    return net
