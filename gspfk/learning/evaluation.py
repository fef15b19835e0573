"""Evaluation of a trained one-platform model: :func:`evaluate` (importable from
:mod:`gspfk.learning.train` too), on its own test split or on fresh poses of the platform it learned.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from ..data import MAX_POSES, DatasetSpec, check_seed, load_or_make_dataset, make_dataset
from ..geometry import GSPGeometry
from ..platform import Platform
from .checkpoint import CheckpointMismatchError, load_checkpoint, load_weights
from .metrics import pose_metrics

__all__ = ["evaluate"]


def evaluate(checkpoint, n_test: int | None = None, seed: int | None = None, cache_dir=None, platform=None) -> dict:
    """Table 3 / Table 4 metrics (:func:`gspfk.learning.metrics.pose_metrics`) of a checkpoint or weights.

    Args:
        checkpoint: path of a ``checkpoint.pt`` (or a run directory holding one), or of a
            ``.safetensors`` weights file (shipped or :func:`gspfk.learning.weights.save_pretrained`'s), which
            has no test split: ``seed`` is then required.
        n_test: number of test poses (default: the whole test split, or 10,000 fresh poses).
        seed: if given, evaluate on ``n_test`` fresh poses drawn with this seed instead of the
            checkpoint's own test split: poses of the platform the model learned (its workspace, within
            its limits; Table 1 for the paper's), or of ``platform``.
        cache_dir: dataset cache directory.
        platform: a :class:`~gspfk.platform.Platform` to draw the fresh poses from; its hinge points
            must be the model's (a ``ValueError`` otherwise: the model knows one platform).

    Returns:
        The metrics dict plus ``model``, ``epoch`` (``None`` for weights files) and ``platform`` (its name).
    """
    if n_test is not None and not (isinstance(n_test, int) and 1 <= n_test <= MAX_POSES):
        raise ValueError(f"n_test must be an integer in [1, {MAX_POSES:,}] (gspfk.data.MAX_POSES), got {n_test!r}")
    seed = None if seed is None else check_seed(seed)
    path = Path(os.fspath(checkpoint))
    if path.is_dir() and (path / "checkpoint.pt").is_file():
        path = path / "checkpoint.pt"
    if path.suffix == ".safetensors":
        if seed is None:
            raise ValueError(f"{path} holds weights without a test split: give a seed for fresh test poses")
        model = load_weights(path)
        name, epoch, config = model.registry_name, None, model.pretrained_info.get("train_config", {})
    else:
        model, ckpt = load_checkpoint(path)
        name, epoch, config = ckpt["train_config"]["model"], ckpt["epoch"], ckpt["train_config"]
    trained = _trained_platform(path, model.geometry, config)
    if platform is not None:
        _check_same_geometry(path, model.geometry, platform)
        if seed is None and (platform.workspace, platform.limits) != (trained.workspace, trained.limits):
            raise ValueError(f"{path}: its test split is not of {platform.name!r}'s box and limits: give a seed")
    platform = trained if platform is None else platform
    if seed is not None:
        test = make_dataset(platform, n_test or 10_000, seed=seed)
    else:
        _, test = load_or_make_dataset(DatasetSpec(**ckpt["dataset_spec"]), cache_dir)
        if n_test is not None:
            test = test[:n_test]
    position_mm, rotation = model.predict(test.leg_lengths_mm, batch_size=4000)
    m = pose_metrics(position_mm, rotation, test.position_mm, test.rotation)
    return {**m, "model": name, "epoch": epoch, "platform": platform.name}


def _trained_platform(path, geom: GSPGeometry, config: dict) -> Platform:
    """The platform a model learned: its training configuration's, or the paper's box on its geometry."""
    from ..platform import platform_from_dict

    if isinstance(config, dict) and config.get("platform") is not None:
        try:
            return platform_from_dict(config["platform"])
        except ValueError as e:
            raise CheckpointMismatchError(f"{path}: its training platform cannot be read ({e})") from None
    paper = geom.pivot_name != "custom" and geom == GSPGeometry.paper(pivot=geom.pivot_name)
    return Platform("paper" if paper else "model", geom)  # (Table 1, no limits: the poses it was trained on)


def _check_same_geometry(path, geom: GSPGeometry, platform) -> None:
    if not isinstance(platform, Platform):
        raise TypeError(f"platform must be a gspfk.platform.Platform or None, got {type(platform).__name__}")
    g = platform.geometry.to(dtype=torch.float64)
    a = torch.cat([g.base_points_mm, g.top_points_mm, g.pivot_mm[None]])
    b = torch.cat([geom.base_points_mm, geom.top_points_mm, geom.pivot_mm[None]]).to(torch.float64)
    off = float((a - b).abs().max())
    if off > 1e-6:
        raise ValueError(
            f"{path} learned another platform than {platform.name!r} (hinge points or pivot {off:.4g} mm apart): "
            "a one-platform model answers for its own platform only; train one with --platform"
        )
