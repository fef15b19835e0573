"""Figures and a report of a constant-orientation workspace (:func:`gspfk.modes.reach.workspace_map`).

:func:`plot_workspace_map` draws two sections through home (the horizontal plane ``z = 0`` and the
vertical plane ``y = 0``): the reachable nodes coloured by the scaled ``det J`` (diverging about 0,
so that the singular surface ``det J = 0`` is where the colour turns), the singular nodes as crosses,
the largest singularity-free box as a dashed rectangle and home as a star. :func:`write_workspace_report`
writes those figures, the condition-number sections and ``summary.json`` to a folder (``gspfk
workspace --out DIR``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from ..files import atomic_write
from ..modes.reach import WorkspaceMap, workspace_map

__all__ = ["SECTIONS", "plot_workspace_map", "write_workspace_report"]

#: The sections drawn, name -> (horizontal axis, vertical axis, axis held at home).
SECTIONS = {"xy": (0, 1, 2), "xz": (0, 2, 1)}
_AXES = ("x_mm", "y_mm", "z_mm")


def _check_map(wm) -> WorkspaceMap:
    if not isinstance(wm, WorkspaceMap):
        raise TypeError(f"wm must be a gspfk.modes.WorkspaceMap (from workspace_map), got {type(wm).__name__}")
    return wm


def _section(wm: WorkspaceMap, values: torch.Tensor, held: int) -> torch.Tensor:
    """``values`` on the grid plane through home normal to axis ``held``, ``(n_first, n_second)``."""
    return values.select(held, wm.home_index[held])


def plot_workspace_map(wm, quantity: str = "det", axes=None):
    """Two sections through home of a :class:`~gspfk.modes.reach.WorkspaceMap`.

    Args:
        wm: the map.
        quantity: ``"det"`` (scaled ``det J``, diverging colours centred on 0) or ``"condition"``
            (``log10`` of the scaled Jacobian's condition number).
        axes: two matplotlib axes, or ``None`` for a new ``(1, 2)`` figure.

    Returns:
        the figure. Unreachable nodes are left blank; each title gives the held coordinate.
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.patches import Rectangle

    wm = _check_map(wm)
    if quantity not in ("det", "condition"):
        raise ValueError(f"quantity must be 'det' or 'condition', got {quantity!r}")
    if axes is None:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    else:
        fig = axes[0].figure
    grid = (wm.x_mm, wm.y_mm, wm.z_mm)
    raw = wm.det if quantity == "det" else torch.log10(wm.condition)
    shown = torch.where(wm.reachable, raw, torch.full_like(raw, math.nan))
    finite = shown[torch.isfinite(shown)]
    if quantity == "det":
        lim = float(finite.abs().max()) if finite.numel() else 1.0
        norm, cmap, label = TwoSlopeNorm(0.0, -lim, lim), "RdBu", r"scaled $\det \hat J$ (+ = home's side)"
    else:
        lo, hi = (float(finite.min()), float(finite.max())) if finite.numel() else (0.0, 1.0)
        norm, cmap, label = plt.Normalize(lo, max(hi, lo + 1e-9)), "viridis", r"$\log_{10} \kappa(\hat J)$"
    box = wm.summary.get("singularity_free_box", {}).get("bounds_mm")
    image = None
    for ax, (name, (a, b, held)) in zip(axes, SECTIONS.items(), strict=True):
        ga, gb = grid[a], grid[b]
        h = wm.step_mm
        extent = (float(ga[0]) - h / 2, float(ga[-1]) + h / 2, float(gb[0]) - h / 2, float(gb[-1]) + h / 2)
        image = ax.imshow(_section(wm, shown, held).T.numpy(), origin="lower", extent=extent, cmap=cmap, norm=norm)
        sing = _section(wm, wm.singular & wm.reachable, held).nonzero()
        if len(sing):
            ax.plot(ga[sing[:, 0]].numpy(), gb[sing[:, 1]].numpy(), "kx", ms=4, label="singular")
        if box:
            (a0, a1), (b0, b1) = box[_AXES[a]], box[_AXES[b]]
            ax.add_patch(Rectangle((a0, b0), a1 - a0, b1 - b0, fill=False, ls="--", lw=1.5, ec="k",
                                   label="singularity-free box"))  # fmt: skip
        ax.plot([0.0], [0.0], "*", color="gold", mec="k", ms=12, label="home")
        ax.set_xlabel(f"{'xyz'[a]} (mm)")
        ax.set_ylabel(f"{'xyz'[b]} (mm)")
        ax.set_aspect("equal")
        ax.set_title(f"{wm.name}: {name} section, {'xyz'[held]} = {float(grid[held][wm.home_index[held]]):.0f} mm")
        ax.legend(loc="upper right", fontsize=7)
    fig.colorbar(image, ax=list(axes), label=label, shrink=0.9)
    return fig


def write_workspace_report(platform, out_dir, orientation=None, **kwargs) -> dict:
    """Map a platform's workspace and write ``det.png``, ``condition.png`` and ``summary.json`` to
    ``out_dir`` (created if missing).

    Args:
        platform: a :class:`~gspfk.platform.Platform` or a :class:`~gspfk.geometry.GSPGeometry`.
        out_dir: the folder.
        orientation: ``None`` or ``(rx, ry, rz)`` Euler XYZ, deg.
        **kwargs: passed to :func:`~gspfk.modes.reach.workspace_map` (``resolution``, ``bounds_mm``,
            ``det_tol``, ``mode_grid``, ``n_starts``).

    Returns:
        the summary (also in ``summary.json``), with ``files`` listing what was written.
    """
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"out_dir {out} exists and is not a folder: pass a folder path")
    out.mkdir(parents=True, exist_ok=True)
    wm = workspace_map(platform, orientation, **kwargs)
    files = []
    for quantity in ("det", "condition"):
        fig = plot_workspace_map(wm, quantity)
        path = out / f"{quantity}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path.name)
    summary = dict(wm.summary)
    summary["files"] = [*files, "summary.json"]
    summary = _plain(summary)
    atomic_write(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def _plain(v):
    """``v`` with every NaN or infinite float replaced by ``None``: ``summary.json`` is strict JSON."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return None if isinstance(v, float) and not math.isfinite(v) else v
