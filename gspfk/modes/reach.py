r"""The constant-orientation workspace of a platform: where it reaches, where it is singular, how
many assembly modes its legs admit there (no plotting here; :mod:`gspfk.viz.workspace_plots` draws it
and writes its report).

Fix the orientation :math:`R` (Euler XYZ angles, :mod:`gspfk.rotations`) and lay a grid of
positions :math:`x` with one step :math:`h` on all three axes, home (:math:`x = 0`) on a node. At
every node, inverse kinematics gives the legs (eqs. (3)-(4))

.. math:: l_i(x) = \lVert R (b_i - p) + p + x - a_i \rVert ,

and the pose is **reachable** when it respects the platform's limits
(:func:`gspfk.platform.limit_margins`): every :math:`l_i` within its stroke and every leg within its
joints' cones. The reachable volume is :math:`h^3` times the number of reachable nodes, a node at
an end of an axis counting half (so that the full grid's volume is that of its box).

**The singular surface.** With :math:`u_i` the unit leg vectors, :math:`r_i = R (b_i - p)` and
:math:`\rho` the platform's radius (:attr:`~gspfk.geometry.GSPGeometry.platform_radius_mm`), the
rows of the *scaled* Jacobian are

.. math:: \hat J_i = \left[\, u_i^\top ,\; (r_i \times u_i)^\top / \rho \,\right] ,

dimensionless, and the same for a platform scaled by any factor (:math:`r_i` and :math:`\rho` scale
together), so one threshold serves every size and unit. :math:`\det \hat J` is normalised by its sign
at home (+1 on the home side). A node is **singular** where :math:`|\det \hat J|` is below
``det_tol`` or where the sign flips towards a neighbour (the node of the pair nearer to zero is
marked): the surface :math:`\det J = 0` passes within one step of it. The **condition number**
:math:`\kappa(\hat J) = \sigma_{\max} / \sigma_{\min}` says how much leg errors are amplified in the
pose; its worst value over the reachable nodes is reported.

**The largest singularity-free box about home.** Starting from the home node, each of the six faces
of an axis-aligned box of nodes is pushed out by one step in turn, as long as every node added is
reachable and not singular, until no face can move (the box may be asymmetric). Its bounds and what
stopped each face (``"singular"``, ``"limits"``, ``"edge"`` of the grid) are reported.

**Mode counts (certified).** At home and at the reachable nodes nearest to a coarse subgrid
(``mode_grid`` per axis) of the reachable set's bounding box,
:func:`~gspfk.modes.assembly.assembly_modes` finds every real FK solution of each node's legs by
parameter homotopy. Where ``complete`` is True the homotopy found all the platform's complex
solutions (a numerical certificate, see :mod:`gspfk.modes.homotopy`), so the count of real modes,
and of those within the limits, is exact there; elsewhere (legs on or next to the singular surface)
it is a lower bound from the homotopy and a random search. What is certified is the count at those
nodes, not between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from ..geometry import GSPGeometry
from ..ik import jacobian_from_vectors, leg_vectors
from ..platform import Platform, as_geometry, limit_margins
from ..rotations import euler_to_matrix
from ..settings import fast_mode
from .assembly import assembly_modes

__all__ = ["DET_TOL", "WorkspaceMap", "workspace_map"]

#: Nodes whose scaled ``|det J|`` is below this are singular (at home the paper's platform has 1.27 and
#: small-hexapod.toml 3.73; the scaled Jacobian makes the value size- and unit-free).
DET_TOL = 1e-3
_FACES = ("x-", "x+", "y-", "y+", "z-", "z+")


@dataclass
class WorkspaceMap:
    """A constant-orientation workspace on a grid of ``(nx, ny, nz)`` positions.

    Attributes:
        name: the platform's name.
        orientation_deg: ``(rx, ry, rz)`` Euler XYZ, deg.
        x_mm: ``(nx,)`` grid values, one step ``step_mm`` apart.
        y_mm: ``(ny,)`` grid values.
        z_mm: ``(nz,)`` grid values.
        reachable: ``(nx, ny, nz)`` bool, within the stroke and joint limits.
        det: ``(nx, ny, nz)`` scaled ``det J``, +1 side = home's.
        singular: ``(nx, ny, nz)`` bool (``|det| < det_tol`` or a sign change to a neighbour).
        condition: ``(nx, ny, nz)`` condition number of the scaled Jacobian.
        min_margin_mm: ``(nx, ny, nz)`` the smallest stroke margin, mm (``inf`` without a stroke).
        modes: the certified mode counts on the subgrid: ``index (K, 3)`` grid indices,
            ``n_real (K,)``, ``n_feasible (K,)`` (within the limits), ``complete (K,)``.
        summary: plain numbers (see :func:`workspace_map`).
    """

    name: str
    orientation_deg: tuple[float, float, float]
    step_mm: float
    x_mm: torch.Tensor
    y_mm: torch.Tensor
    z_mm: torch.Tensor
    reachable: torch.Tensor
    det: torch.Tensor
    singular: torch.Tensor
    condition: torch.Tensor
    min_margin_mm: torch.Tensor
    modes: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)

    @property
    def home_index(self) -> tuple[int, int, int]:
        return tuple(int(torch.argmin(v.abs())) for v in (self.x_mm, self.y_mm, self.z_mm))


def _rotation(orientation) -> tuple[torch.Tensor, tuple[float, float, float]]:
    if orientation is None:
        return torch.eye(3, dtype=torch.float64), (0.0, 0.0, 0.0)
    try:
        deg = tuple(float(v) for v in orientation)
    except (TypeError, ValueError):
        deg = ()
    if len(deg) != 3 or not all(math.isfinite(v) and abs(v) < 90 for v in deg):
        raise ValueError(
            f"orientation must be None (identity) or 3 Euler XYZ angles in (-90, 90) deg, got {orientation!r}"
        )
    return euler_to_matrix(torch.deg2rad(torch.tensor(deg, dtype=torch.float64))), deg


def _domain(geom: GSPGeometry, box, limits, R, bounds_mm):
    """``[(lo, hi)] * 3`` mm: the given bounds, else where the stroke allows (the box about each
    ball ``|x - (a_i - R (b_i - p) - p)| <= max_i``, intersected), else the workspace's positions."""
    if bounds_mm is not None:
        try:
            out = [(float(lo), float(hi)) for lo, hi in bounds_mm]
        except (TypeError, ValueError):
            out = []
        if len(out) != 3 or not all(math.isfinite(a) and math.isfinite(b) and a <= 0 <= b and a < b for a, b in out):
            raise ValueError(f"bounds_mm must be 3 pairs (lo, hi) mm with lo <= 0 <= hi, lo < hi, got {bounds_mm!r}")
        return out
    if limits is not None and limits.leg_max_mm:
        g = geom.to(dtype=torch.float64)
        centres = g.base_points_mm - (g.top_points_mm - g.pivot_mm) @ R.T - g.pivot_mm
        reach = torch.tensor(limits.leg_max_mm, dtype=torch.float64)[:, None]
        lo, hi = (centres - reach).amax(0), (centres + reach).amin(0)
        return [(min(float(a), 0.0), max(float(b), 0.0)) for a, b in zip(lo, hi, strict=True)]
    return [box.x_mm, box.y_mm, box.z_mm]


def _grid(dom, n: int) -> list[torch.Tensor]:
    """Nodes ``k h`` (home on a node) within ``dom``, ``h`` so that the longest axis has ``n``."""
    step = max(hi - lo for lo, hi in dom) / (n - 1)
    out = []
    for lo, hi in dom:
        k0, k1 = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
        out.append(torch.arange(k0, k1 + 1, dtype=torch.float64) * step)
    return out


def _tighten(g: GSPGeometry, limits, R: torch.Tensor, dom, n: int):
    """The bounding box of the reachable nodes of a coarse ``n``-grid over ``dom``, one coarse step
    wider (within ``dom``): the stroke's balls also hold the mirror pose below the base and much
    that the joints forbid, where a fine grid would spend its nodes for nothing."""
    axes = _grid(dom, n)
    X = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1)
    with torch.no_grad():
        ok = limit_margins(limits, g, X, R.expand(*X.shape[:-1], 3, 3)).feasible
    if not bool(ok.any()):
        return dom
    h = max(hi - lo for lo, hi in dom) / (n - 1)
    idx = ok.nonzero()
    out = []
    for d, (lo, hi) in enumerate(dom):
        a, b = float(axes[d][idx[:, d].min()]) - h, float(axes[d][idx[:, d].max()]) + h
        out.append((min(max(a, lo), 0.0), max(min(b, hi), 0.0)))
    return out


def _singular(det: torch.Tensor, det_tol: float) -> torch.Tensor:
    """Nodes with ``|det| < det_tol``, and of each pair of neighbours whose signs differ, the one nearer 0."""
    out = det.abs() < det_tol
    for d in range(3):
        a, b = det.narrow(d, 0, det.shape[d] - 1), det.narrow(d, 1, det.shape[d] - 1)
        flip = (a.sign() * b.sign()) < 0
        first = flip & (a.abs() <= b.abs())
        out.narrow(d, 0, det.shape[d] - 1).logical_or_(first)
        out.narrow(d, 1, det.shape[d] - 1).logical_or_(flip & ~first)
    return out


def _grow_box(free: torch.Tensor, reachable: torch.Tensor, home) -> tuple[list[int], list[int], dict]:
    """Grow a box of ``free`` nodes about ``home`` one face at a time; ``(lo idx, hi idx, stopped by)``."""
    lo, hi = list(home), list(home)
    stopped: dict[str, str] = {}
    if not bool(free[home]):
        return lo, hi, dict.fromkeys(_FACES, "singular" if bool(reachable[home]) else "limits")
    while len(stopped) < 6:
        for f, face in enumerate(_FACES):
            if face in stopped:
                continue
            d, up = f // 2, f % 2 == 1
            k = hi[d] + 1 if up else lo[d] - 1
            if not 0 <= k < free.shape[d]:
                stopped[face] = "edge"
                continue
            sl = [slice(lo[i], hi[i] + 1) for i in range(3)]
            sl[d] = slice(k, k + 1)
            if bool(free[tuple(sl)].all()):
                (hi if up else lo)[d] = k
            else:
                stopped[face] = "limits" if not bool(reachable[tuple(sl)].all()) else "singular"
    return lo, hi, stopped


def _mode_counts(platform, legs, reachable, home, n_per_axis: int, n_starts: int) -> dict:
    """Certified real-mode counts at home and at up to ``n_per_axis**3 - 1`` reachable nodes spread
    over the reachable set: for each node of an evenly spaced ``n_per_axis`` subgrid of the reachable
    nodes' bounding box, the reachable node nearest to it (a subgrid node can fall outside a curved
    reachable set, where counting would be meaningless)."""
    where = reachable.nonzero()
    if not len(where):
        none = torch.zeros(0, dtype=torch.long)
        return {"index": where, "n_real": none, "n_feasible": none, "complete": torch.zeros(0, dtype=torch.bool)}
    lo, hi = where.amin(0).tolist(), where.amax(0).tolist()
    picks = [torch.linspace(a, b, n_per_axis).round().long().unique() for a, b in zip(lo, hi, strict=True)]
    targets = torch.cartesian_prod(*picks).reshape(-1, 3)
    nearest = torch.cdist(targets.double(), where.double()).argmin(1)
    idx = where[nearest]
    if bool(reachable[home]):
        idx = torch.cat([torch.tensor([home]), idx])
    idx = torch.unique(idx, dim=0)
    modes = assembly_modes(platform, legs[idx[:, 0], idx[:, 1], idx[:, 2]], n_starts=n_starts)
    return {
        "index": idx,
        "n_real": torch.tensor([len(m) for m in modes]),
        "n_feasible": torch.tensor([int(m.feasible.sum()) for m in modes]),
        "complete": torch.tensor([bool(m.complete) for m in modes]),
    }


def _scaled_jacobian(g: GSPGeometry, X: torch.Tensor, R: torch.Tensor):
    """``(legs (..., 6) mm, det (...), cond (...))`` of the scaled Jacobian at poses ``(X, R)``, det
    signed so that home's is positive."""
    with torch.no_grad():
        v = leg_vectors(g, X, R)
        J = jacobian_from_vectors(v)
        J[..., 3:] /= g.platform_radius_mm
        J0 = jacobian_from_vectors(leg_vectors(g, X.new_zeros(3), torch.eye(3, dtype=X.dtype)))
        J0[..., 3:] /= g.platform_radius_mm
        home_sign = -1.0 if float(torch.linalg.det(J0)) < 0 else 1.0
        return v.lengths_mm, torch.linalg.det(J) * home_sign, torch.linalg.cond(J)


def _platform_of(geom_or_platform) -> Platform:
    if isinstance(geom_or_platform, Platform):
        return geom_or_platform
    g, _, _ = as_geometry(geom_or_platform)
    if not isinstance(g, GSPGeometry):
        raise TypeError(f"platform must be a gspfk.Platform or a GSPGeometry, got {type(geom_or_platform).__name__}")
    return Platform("geometry", g)


def workspace_map(
    platform,
    orientation=None,
    *,
    resolution: int | None = None,
    bounds_mm=None,
    det_tol: float = DET_TOL,
    mode_grid: int | None = None,
    n_starts: int = 200,
) -> WorkspaceMap:
    """The constant-orientation reachable workspace, its singular surface and certified mode counts.

    Args:
        platform: a :class:`~gspfk.platform.Platform` (its limits and workspace apply) or a
            :class:`~gspfk.geometry.GSPGeometry` (no limits, the Table 1 box).
        orientation: ``None`` (identity) or ``(rx, ry, rz)`` Euler XYZ, deg.
        resolution: grid nodes along the longest axis of the domain (>= 3; 31, or 15 in fast mode).
        bounds_mm: ``((lo, hi),) * 3`` mm of the grid; by default the positions the stroke allows
            (the intersection of the boxes about the six balls ``l_i <= max``) or, without a
            stroke, the platform's workspace box.
        det_tol: nodes with a scaled ``|det J|`` below it are singular (:data:`DET_TOL`).
        mode_grid: nodes per axis of the mode-count subgrid (5, or 3 in fast mode); 0 skips it.
        n_starts: random-search starts for any leg set the homotopy cannot certify.

    Returns:
        :class:`WorkspaceMap`; its ``summary`` holds the grid, the reachable volume (mm^3 and litres),
        the singular share, the largest singularity-free box about home (bounds, volume, what
        stopped each face), the worst and median condition number over the reachable nodes, and the
        mode counts (range, how many nodes were certified).
    """
    p = _platform_of(platform)
    g, box, limits = p.geometry.to(dtype=torch.float64, device="cpu"), p.workspace, p.limits
    R, deg = _rotation(orientation)
    n = (15 if fast_mode() else 31) if resolution is None else resolution
    m = (3 if fast_mode() else 5) if mode_grid is None else mode_grid
    if not (isinstance(n, int) and n >= 3) or not (isinstance(m, int) and m >= 0):
        raise ValueError(
            f"resolution must be an integer >= 3 and mode_grid one >= 0, got {resolution!r}, {mode_grid!r}"
        )
    if not (isinstance(det_tol, (int, float)) and math.isfinite(det_tol) and det_tol >= 0):
        raise ValueError(f"det_tol must be a finite number >= 0, got {det_tol!r}")
    dom = _domain(g, box, limits, R, bounds_mm)
    if bounds_mm is None and limits is not None:
        dom = _tighten(g, limits, R, dom, max(9, n // 2))
    axes = _grid(dom, n)
    X = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1)  # (nx, ny, nz, 3)
    step = float(axes[0][1] - axes[0][0]) if len(axes[0]) > 1 else max(hi - lo for lo, hi in dom) / (n - 1)
    Rb = R.expand(*X.shape[:-1], 3, 3)
    legs, det, cond = _scaled_jacobian(g, X, Rb)
    with torch.no_grad():
        margins = limit_margins(limits, g, X, Rb)
    wm = WorkspaceMap(p.name, deg, step, *axes, margins.feasible, det, _singular(det, det_tol), cond,
                      torch.minimum(margins.leg_min_mm, margins.leg_max_mm).amin(-1))  # fmt: skip
    wm.modes = _mode_counts(p, legs, wm.reachable, wm.home_index, m, n_starts) if m else {}
    wm.summary = _summary(wm, dom, det_tol)
    return wm


def _node_volume_mm3(wm: WorkspaceMap) -> torch.Tensor:
    """``(nx, ny, nz)``: each node's share of the grid's box (its cell, halved at each end of an axis),
    so that a full grid's volume is the box's."""
    w = []
    for v in (wm.x_mm, wm.y_mm, wm.z_mm):
        a = torch.ones(len(v), dtype=torch.float64)
        a[0] = a[-1] = 0.5
        w.append(a)
    return w[0][:, None, None] * w[1][None, :, None] * w[2][None, None, :] * wm.step_mm**3


def _summary(wm: WorkspaceMap, dom, det_tol: float) -> dict:
    h = wm.step_mm
    reach = wm.reachable
    volume = float(_node_volume_mm3(wm)[reach].sum())
    free = reach & ~wm.singular
    home = wm.home_index
    lo, hi, stopped = _grow_box(free, reach, home)
    vals = (wm.x_mm, wm.y_mm, wm.z_mm)
    box = {k: [float(vals[d][lo[d]]), float(vals[d][hi[d]])] for d, k in enumerate(("x_mm", "y_mm", "z_mm"))}
    box_volume = math.prod(b - a for a, b in box.values())
    cond = wm.condition[reach]
    finite = cond[torch.isfinite(cond)]
    worst = float(cond.max()) if cond.numel() else math.nan
    at = None
    if cond.numel():
        k = torch.nonzero(reach & (wm.condition == cond.max()))[0]
        at = [float(vals[d][int(k[d])]) for d in range(3)]
    modes = wm.modes
    out = {
        "platform": wm.name,
        "orientation_deg": list(wm.orientation_deg),
        "grid": {"step_mm": h, "shape": list(reach.shape), "bounds_mm": [list(b) for b in dom]},
        "reachable_nodes": int(reach.sum()),
        "reachable_volume_mm3": volume,
        "reachable_volume_l": volume / 1e6,
        "singular_nodes": int(wm.singular.sum()),
        "singular_reachable_share": float((wm.singular & reach).sum()) / max(1, int(reach.sum())),
        "det_tol": det_tol,
        "home_det": float(wm.det[home]),
        "singularity_free_box": {"bounds_mm": box, "volume_mm3": box_volume, "stopped_by": stopped},
        "condition_worst": worst,
        "condition_worst_at_mm": at,
        "condition_median": float(finite.median()) if finite.numel() else math.nan,
    }
    if modes:
        n_real, n_feas, ok = modes["n_real"], modes["n_feasible"], modes["complete"]
        out["modes"] = {
            "nodes": int(len(n_real)),
            "certified": int(ok.sum()),
            "n_real_range": [int(n_real.min()), int(n_real.max())] if len(n_real) else None,
            "n_feasible_range": [int(n_feas.min()), int(n_feas.max())] if len(n_feas) else None,
            "certified_means": "the homotopy found every complex solution at these nodes (numerical certificate), "
            "so their counts are exact; nothing is claimed between nodes",
        }
    return out
