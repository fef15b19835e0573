"""The platforms wing: other hexapods than the paper's.

* :mod:`~gspfk.platforms.family`: seeded families of platforms (the calibration and design
  regimes), Dietmaier's 40-real-mode platform, reachability, pose sets per platform;
* :mod:`~gspfk.platforms.data`: train/validation/test splits over many platforms, cached on disk;
* :mod:`~gspfk.platforms.file`: reading platform files (:func:`~gspfk.platforms.file.load_platform`); the shipped ones
  are in ``platforms/files/`` (``paper.toml``, ``small-hexapod.toml``).

A core wing: it imports the core primitives only, so the solver can take its platforms.
"""

from .data import PlatformSplits, PlatformSplitSpec, load_or_make_platform_splits, make_platform_splits
from .family import (
    REGIMES,
    PlatformDataset,
    PlatformSample,
    check_pose_set,
    dietmaier_1998,
    is_reachable,
    make_platform_dataset,
    perturb_platform,
    reachability,
    sample_platforms,
)
from .file import PlatformFileError, load_platform, shipped_platforms

__all__ = [
    "REGIMES",
    "PlatformDataset",
    "PlatformFileError",
    "PlatformSample",
    "PlatformSplitSpec",
    "PlatformSplits",
    "check_pose_set",
    "dietmaier_1998",
    "is_reachable",
    "load_platform",
    "load_or_make_platform_splits",
    "make_platform_dataset",
    "make_platform_splits",
    "perturb_platform",
    "reachability",
    "sample_platforms",
    "shipped_platforms",
]
