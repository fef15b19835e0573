"""The file formats of trained models, in one place (learning layer).

* **Resume state** ``checkpoint.pt`` (``CHECKPOINT_FORMAT``), written by :func:`gspfk.learning.train.train`
  every epoch: model, optimiser, schedule and weight-average state, history, and the model, dataset
  and training configuration. Read with ``torch.load(weights_only=True)``: tensors and plain
  containers only, so a crafted file cannot run code.
* **Weights** ``NAME.safetensors`` (tensors only) beside ``NAME.json`` (``PRETRAINED_FORMAT``):
  the shipped weights and :func:`gspfk.learning.weights.save_pretrained`. The JSON follows
  :data:`METADATA_SCHEMA` (model name, constructor arguments, geometry, dtype and the sha256 of the
  ``.safetensors`` file) plus whatever the maker records (command, wall time, machine, metrics,
  per-epoch ``history``). It is validated before anything is built, the checksum is checked before
  the tensors are read, and the model's tensor shapes are compared with the file's on torch's
  ``meta`` device, so a wrong description never allocates the model it describes.

Every failure is a :class:`CheckpointMismatchError` (a ``ValueError``) naming the file.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import warnings
from pathlib import Path
from typing import NamedTuple

import torch

from ..files import atomic_write
from ..geometry import GSPGeometry
from ..nn.base import PoseRegressor
from ..nn.models import MODEL_NAMES, build_model
from .integrity import (
    GEOMETRY_KEY,
    MAX_METADATA_BYTES,
    check_safetensors_size,
    file_sha256,
    geometry_sha256,
    regular_file,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "HISTORY_KEYS",
    "METADATA_SCHEMA",
    "RECORD_SCHEMA",
    "PRETRAINED_FORMAT",
    "CheckpointMismatchError",
    "LoadedCheckpoint",
    "file_sha256",
    "geometry_sha256",
    "load_checkpoint",
    "load_weights",
    "read_checkpoint",
    "save_weights",
    "write_metrics_csv",
    "validate_metadata",
    "write_checkpoint",
]

CHECKPOINT_FORMAT = "gspfk-checkpoint-v1"
PRETRAINED_FORMAT = "gspfk-pretrained-v1"
#: The floating dtypes weights may be stored and loaded in.
WEIGHT_DTYPES = ("float32", "float64")

#: The keys every weights JSON must hold, with their types (other keys are the maker's record).
METADATA_SCHEMA = {
    "format": str,  # PRETRAINED_FORMAT
    "model": str,  # a name of gspfk.nn.models.MODEL_NAMES
    "model_kwargs": dict,  # constructor arguments: JSON scalars only
    "geometry": dict,  # GSPGeometry.as_dict()
    "dtype": str,  # one of WEIGHT_DTYPES
    "sha256": str,  # of the .safetensors file beside it
}

#: Keys a maker may record beside the schema (``tools/make_pretrained.py`` writes all of them for
#: the shipped weights), with their types; checked where present.
RECORD_SCHEMA = {
    "command": str,  # how the weights were made
    "train_config": dict,  # gspfk.learning.config.TrainConfig.as_dict()
    "train_wall_s": (int, float),
    "epochs": int,
    "machine": dict,  # gspfk.settings.machine()
    "metrics": dict,  # the Table 3 row on fresh poses (gspfk.paper.table3_row)
    "tails": dict,  # error percentiles and where the worst poses lie
    "test_poses": dict,  # n, seed and protocol of "metrics"
    "history": list,  # per-epoch rows reduced to HISTORY_KEYS: the training curves
}

#: The per-epoch columns a weights JSON keeps in ``history`` (Fig. 7 on a time axis, in an installed
#: package without the run's log).
HISTORY_KEYS = (
    "epoch", "wall_s", "train_loss", "trans_median_mm", "trans_acc_0.5mm", "trans_acc_1mm",
    "rot_median_deg", "rot_acc_0.5deg", "rot_acc_1deg",
)  # fmt: skip


class CheckpointMismatchError(ValueError):
    """A checkpoint or weights file does not belong to the model or training run asked for, or
    cannot be read as one."""


class LoadedCheckpoint(NamedTuple):
    """What :func:`load_checkpoint` returns: the model (eval mode) and the checkpoint's dict."""

    model: PoseRegressor
    checkpoint: dict


def config_diff(a: dict, b: dict, ignore=()) -> list[str]:
    """``"key: a != b"`` for every key whose values differ (keys in ``ignore`` aside)."""
    keys = sorted(set(a) | set(b))
    return [f"{k}: {a.get(k)!r} != {b.get(k)!r}" for k in keys if k not in ignore and a.get(k) != b.get(k)]


# ---------------------------------------------------------------------------- resume state (.pt)
def read_checkpoint(path) -> dict:
    """``torch.load`` with ``weights_only=True``, every failure turned into
    :class:`CheckpointMismatchError` naming the path (and never torch's advice to unpickle code)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    if not path.is_file():
        raise CheckpointMismatchError(f"{path} is not a file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated, empty, text, or a pickle that asks for code
        raise CheckpointMismatchError(f"{path} cannot be read as a gspfk checkpoint ({_first_line(e)})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointMismatchError(f"{path} is not a gspfk checkpoint (format {CHECKPOINT_FORMAT})")
    return ckpt


def _first_line(e: Exception) -> str:
    """The first line of an exception's message, without torch's advice
    to switch weights-only loading off (which would run any code the file holds)."""
    lines = [ln.strip() for ln in str(e).strip().splitlines() if ln.strip()]
    lines = [ln for ln in lines if "weights_only" not in ln and "arbitrary code" not in ln]
    return lines[0] if lines else type(e).__name__


def write_metrics_csv(path: Path, history: list[dict]) -> None:
    """A run's log, one row per history entry (columns of the last row), written atomically;
    nothing for an empty history."""
    if not history:
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(history[-1].keys()))
    w.writeheader()
    w.writerows(history)
    atomic_write(Path(path), buf.getvalue())


def write_checkpoint(path: Path, blob: dict) -> None:
    """Write a resume state atomically (readers never see half a file)."""
    atomic_write(Path(path), lambda f: torch.save({"format": CHECKPOINT_FORMAT, **blob}, f))


def load_checkpoint(path, model: str | None = None, map_location="cpu", **model_overrides) -> LoadedCheckpoint:
    """Load a checkpoint written by :func:`gspfk.learning.train.train`; returns :class:`LoadedCheckpoint`
    ``(model, checkpoint)``. Loading never unpickles code (``weights_only=True``).

    Args:
        path: the ``checkpoint.pt`` file.
        model: if given, the model name the checkpoint must hold.
        map_location: device for the weights.
        model_overrides: constructor arguments the checkpoint's model config must agree with.

    Raises:
        FileNotFoundError: no such file.
        CheckpointMismatchError: unreadable, not a gspfk checkpoint, another model, or weights that do not fit.
    """
    path = Path(path)
    ckpt = read_checkpoint(path)
    try:
        cfg = ckpt["train_config"]
        name, saved_kwargs, geometry = cfg["model"], cfg["model_kwargs"], ckpt["geometry"]
        state = ckpt["state_dict"]
    except (KeyError, TypeError) as e:
        raise CheckpointMismatchError(f"{path}: checkpoint lacks {e}") from None
    if model is not None and name != model:
        raise CheckpointMismatchError(f"{path} holds model {name!r}, not {model!r}")
    kwargs = {**saved_kwargs, **model_overrides}
    diffs = config_diff(saved_kwargs, kwargs)
    if diffs:
        raise CheckpointMismatchError(f"{path}: model configuration differs: " + "; ".join(diffs))
    net = _build_checked(path, name, geometry, kwargs, state)
    net.to(map_location).eval()
    return LoadedCheckpoint(net, ckpt)


# ---------------------------------------------------------------------------- weights (safetensors + JSON)
def _json_scalar(v) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    return v is None or isinstance(v, (bool, int, str))


def validate_metadata(info, source) -> dict:
    """Check a weights JSON against :data:`METADATA_SCHEMA` (before anything is built).

    Raises:
        CheckpointMismatchError: naming ``source`` and the first key that is missing or wrong.
    """
    if not isinstance(info, dict):
        raise CheckpointMismatchError(f"{source}: a model description is a JSON object, not {type(info).__name__}")
    if info.get("format") != PRETRAINED_FORMAT:
        raise CheckpointMismatchError(f"{source} is not a gspfk model description ({PRETRAINED_FORMAT})")
    for key, typ in METADATA_SCHEMA.items():
        if not isinstance(info.get(key), typ):
            got = "missing" if key not in info else f"{type(info[key]).__name__} {info[key]!r:.40}"
            raise CheckpointMismatchError(f"{source}: {key!r} must be a {typ.__name__} ({got})")
    if info["model"] not in MODEL_NAMES:
        raise CheckpointMismatchError(f"{source}: unknown model {info['model']!r}; gspfk knows {MODEL_NAMES}")
    if info["dtype"] not in WEIGHT_DTYPES:
        raise CheckpointMismatchError(f"{source}: dtype must be one of {WEIGHT_DTYPES}, not {info['dtype']!r}")
    bad = {k: v for k, v in info["model_kwargs"].items() if not _json_scalar(v)}
    if bad:
        raise CheckpointMismatchError(f"{source}: model_kwargs must be finite JSON scalars, got {bad!r:.80}")
    if len(info["sha256"]) != 64 or any(c not in "0123456789abcdef" for c in info["sha256"]):
        raise CheckpointMismatchError(f"{source}: sha256 must be 64 lowercase hex digits")
    if GEOMETRY_KEY in info and info[GEOMETRY_KEY] != geometry_sha256(info["geometry"]):
        raise CheckpointMismatchError(
            f"{source}: the geometry does not match its {GEOMETRY_KEY} (edited or damaged): restore the file"
        )
    for key, typ in RECORD_SCHEMA.items():
        if key in info and (isinstance(info[key], bool) or not isinstance(info[key], typ)):
            raise CheckpointMismatchError(f"{source}: {key!r} must be a {typ}, not {type(info[key]).__name__}")
    if "history" in info and not all(isinstance(r, dict) for r in info["history"]):
        raise CheckpointMismatchError(f"{source}: 'history' must be a list of per-epoch objects")
    return info


def save_weights(model: PoseRegressor, stem, *, name: str, meta: dict | None = None) -> Path:
    """Write ``model`` as ``stem.safetensors`` + ``stem.json`` (atomically; the JSON carries the
    file's sha256). ``meta``: anything to record beside it (its keys may not shadow the schema's)."""
    from safetensors.torch import save

    stem = Path(os.fspath(stem))
    stem.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()}
    weights, meta_path = stem.with_suffix(".safetensors"), stem.with_suffix(".json")
    atomic_write(weights, save(tensors))
    info = {
        **(meta or {}),
        "format": PRETRAINED_FORMAT,
        "model": name,
        "model_kwargs": dict(model.config),
        "geometry": model.geometry.as_dict(),
        GEOMETRY_KEY: geometry_sha256(model.geometry.as_dict()),
        # the parameters' dtype (a state dict may begin with an integer buffer)
        "dtype": str(next(model.parameters()).dtype).replace("torch.", ""),
        "sha256": file_sha256(weights),
    }
    validate_metadata(info, meta_path)
    atomic_write(meta_path, json.dumps(info, indent=1) + "\n")
    for p in (weights, meta_path):
        p.chmod(0o644)  # package data: readable by every user of an install
    return weights


def read_metadata(weights) -> dict:
    """The validated JSON beside a ``.safetensors`` file (a regular file of at most
    :data:`MAX_METADATA_BYTES`, its geometry checked against its digest)."""
    meta_path = Path(weights).with_suffix(".json")
    try:
        regular_file(meta_path, MAX_METADATA_BYTES, "model description", CheckpointMismatchError)
        with meta_path.open("rb") as f:
            info = json.loads(f.read(MAX_METADATA_BYTES + 1))
    except (OSError, ValueError) as e:
        if isinstance(e, CheckpointMismatchError):
            raise
        raise CheckpointMismatchError(f"{meta_path}: cannot read the model description ({e})") from None
    info = validate_metadata(info, meta_path)
    if GEOMETRY_KEY not in info:
        warnings.warn(
            f"{meta_path} has no {GEOMETRY_KEY} (written by an older gspfk): its geometry is not checked; "
            "save the model again to add it",
            stacklevel=3,
        )
    return info


def load_weights(weights, device="cpu") -> PoseRegressor:
    """A model from ``NAME.safetensors`` + ``NAME.json``, in eval mode: the description validated,
    the checksum checked, the shapes compared before the model is built, every weight finite.
    ``model.registry_name`` is its model name, ``model.pretrained_info`` the JSON."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    weights = Path(weights)
    if not weights.exists():
        raise FileNotFoundError(f"no weights at {weights}")
    info = read_metadata(weights)
    check_safetensors_size(weights, CheckpointMismatchError)  # (before hashing: a 3 GB file is refused unread)
    if file_sha256(weights) != info["sha256"]:
        raise CheckpointMismatchError(
            f"{weights}: checksum mismatch (sha256 differs from its JSON): the file is damaged or not the one described"
        )
    try:
        state = load_file(str(weights), device="cpu")
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointMismatchError(f"{weights} cannot be read as safetensors ({e})") from None
    net = _build_checked(weights, info["model"], info["geometry"], info["model_kwargs"], state)
    net.registry_name = info["model"]
    net.pretrained_info = info
    return net.to(dtype=getattr(torch, info["dtype"]), device=device).eval()


class _parameters_on_meta:
    """Inside, every parameter a module registers moves to torch's ``meta`` device (shape, no
    memory; buffers, built from the geometry, stay real): a described model's shapes, at no cost."""

    def __enter__(self):
        self.register = register = torch.nn.Module.register_parameter

        def on_meta(module, name, param):
            if param is not None:
                param = torch.nn.Parameter(param.to("meta"), requires_grad=param.requires_grad)
            register(module, name, param)

        torch.nn.Module.register_parameter = on_meta

    def __exit__(self, *exc):
        torch.nn.Module.register_parameter = self.register


def _build_checked(source, name: str, geometry: dict, kwargs: dict, state: dict) -> PoseRegressor:
    """``build_model(name, geometry, **kwargs)`` loaded with ``state``, after its tensor names and
    shapes have been compared on the ``meta`` device (no memory) and every weight checked finite."""
    try:
        geom = GSPGeometry.from_dict(geometry)
        with _parameters_on_meta():
            shapes = {k: tuple(v.shape) for k, v in build_model(name, geom, **kwargs).state_dict().items()}
    except (KeyError, RuntimeError, ValueError, TypeError, IndexError) as e:
        raise CheckpointMismatchError(f"{source}: weights do not fit model {name!r}: {e}") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointMismatchError(f"{source}: the weights are not a dict of tensors")
    diffs = (
        sorted(set(shapes) ^ set(state))[:3]
        or [f"{k} {tuple(state[k].shape)} != {s}" for k, s in shapes.items() if tuple(state[k].shape) != s][:3]
    )
    if diffs:
        raise CheckpointMismatchError(f"{source}: weights do not fit model {name!r}: {'; '.join(diffs)}")
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise CheckpointMismatchError(f"{source}: weights hold NaN or infinite values ({', '.join(bad[:3])})")
    try:
        net = build_model(name, geom, **kwargs)
        net.load_state_dict(state)
    except (RuntimeError, ValueError, TypeError) as e:
        raise CheckpointMismatchError(f"{source}: weights do not fit model {name!r}: {e}") from None
    return net
