"""Families of 6-6 platforms around the paper's: seeded samplers for learning FK across geometries.

Two regimes (issue "one network for any platform"):

* ``"calibration"``: a built copy of the paper's platform. Every one of the 36 hinge coordinates of
  Table 2 (with the A_5y erratum) is off by an independent N(0, sigma^2), sigma = 2 mm by default:
  the errors lesson 10 calibrates away.
* ``"design"``: a new design in the paper's family. The base radius, the top radius and the height
  are each scaled by a factor uniform in [0.8, 1.2], and every hinge point then moves in its own
  plane by N(0, 10 mm) in x and y, so base and top stay planar (the z coordinates keep their plane).

A platform is *reachable* when it can visit the whole workspace box without passing through the
base or collapsing a leg, and FK over the box is about as well posed as on the paper's platform.
The check poses are the 8 sign patterns of the three box angles at the box centre and at each of
the 8 position corners (72 corners) plus seeded random poses of the box. At every check pose every
top hinge point must stay above the base plane (z > 0) and every leg longer than ``min_leg_ratio``
of its home length. On the random poses, the 99th percentile of the leg Jacobian's condition number
(rotation columns scaled by the platform radius) must be at most ``max_condition``. The percentile,
not the maximum, because the Table 1 box itself crosses the singular surface det J = 0 near its
corners: the paper's platform has a corner whose condition number is 2.5e5, while on 20,000 random
Table 1 poses its median is 6.6 and its 99.9th percentile 20. :func:`sample_platforms` draws until
it has ``n`` reachable platforms and says how many it rejected.

Conventions as in :mod:`gspfk.geometry`: millimetres, points as rows, the pivot at the base origin
unless the nominal geometry says otherwise.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import torch

from ..data import check_seed, sample_poses
from ..geometry import GSPGeometry
from ..ik import inverse_kinematics, leg_jacobian, top_hinge_points
from ..rotations import euler_to_matrix
from ..workspace import TABLE1_BOX, WorkspaceBox

__all__ = [
    "REGIMES",
    "PlatformDataset",
    "PlatformSample",
    "check_pose_set",
    "dietmaier_1998",
    "is_reachable",
    "make_platform_dataset",
    "perturb_platform",
    "reachability",
    "sample_platforms",
]

#: The regimes of :func:`sample_platforms` and their default spreads.
REGIMES = {
    "calibration": {"hinge_sigma_mm": 2.0},
    "design": {"scale_range": (0.8, 1.2), "scatter_mm": 10.0},
}


class PlatformSample(NamedTuple):
    """What :func:`sample_platforms` returns: the reachable platforms and how many were rejected."""

    platforms: list[GSPGeometry]
    n_rejected: int


def _check_regime(regime: str, overrides: dict) -> dict:
    if regime not in REGIMES:
        raise ValueError(f"regime must be one of {sorted(REGIMES)}, got {regime!r}")
    settings = {**REGIMES[regime], **overrides}
    unknown = set(settings) - set(REGIMES[regime])
    if unknown:
        raise ValueError(f"regime {regime!r} takes {sorted(REGIMES[regime])}, not {sorted(unknown)}")
    if regime == "calibration":
        s = float(settings["hinge_sigma_mm"])
        if not (math.isfinite(s) and s >= 0):
            raise ValueError(f"hinge_sigma_mm must be finite and >= 0, got {s}")
    else:
        lo, hi = (float(v) for v in settings["scale_range"])
        sc = float(settings["scatter_mm"])
        if not (0 < lo <= hi and math.isfinite(hi) and math.isfinite(sc) and sc >= 0):
            raise ValueError(f"design needs 0 < scale_range[0] <= scale_range[1] and scatter_mm >= 0, got {settings}")
    return settings


def perturb_platform(
    nominal: GSPGeometry, regime: str, generator: torch.Generator | None = None, **overrides
) -> GSPGeometry:
    """One platform of ``regime`` around ``nominal`` (no reachability check; see the module docstring).

    Args:
        nominal: the platform the family is built around (usually :meth:`gspfk.geometry.GSPGeometry.paper`).
        regime: ``"calibration"`` or ``"design"``.
        generator: the ``torch.Generator`` to draw from (seed it for reproducible platforms).
        **overrides: ``hinge_sigma_mm`` (calibration) or ``scale_range``, ``scatter_mm`` (design).
    """
    settings = _check_regime(regime, overrides)
    a = nominal.base_points_mm.to(torch.float64)
    b = nominal.top_points_mm.to(torch.float64)
    if regime == "calibration":
        noise = torch.randn(2, 6, 3, generator=generator, dtype=torch.float64) * settings["hinge_sigma_mm"]
        a, b = a + noise[0], b + noise[1]
    else:
        lo, hi = settings["scale_range"]
        s_base, s_top, s_height = (lo + (hi - lo) * torch.rand(3, generator=generator, dtype=torch.float64)).tolist()
        scatter = torch.randn(2, 6, 2, generator=generator, dtype=torch.float64) * settings["scatter_mm"]
        a = torch.cat([a[:, :2] * s_base + scatter[0], a[:, 2:]], dim=1)
        b = torch.cat([b[:, :2] * s_top + scatter[1], b[:, 2:] * s_height], dim=1)
    pivot = None if nominal.pivot_name == "base" else nominal.pivot_mm.to(torch.float64)
    return GSPGeometry(a, b, pivot_mm=pivot).to(dtype=nominal.dtype)


def check_pose_set(
    n_random: int = 256, box: WorkspaceBox = TABLE1_BOX, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The poses a reachability check visits: the box's 72 corners, then ``n_random`` seeded poses.

    The corners are the 8 sign patterns of the three angles at the box centre and at each of the
    8 position corners. Returns ``(position_mm (n, 3), rotation (n, 3, 3), is_corner (n,))``, float64.
    """
    signs = torch.tensor(list(itertools.product((-1.0, 1.0), repeat=3)), dtype=torch.float64)
    pos_corners = torch.cat([torch.zeros(1, 3, dtype=torch.float64), signs * box.position_range_mm])
    R_corners = euler_to_matrix(signs * math.radians(box.angle_range_deg))
    pos = pos_corners.repeat_interleave(len(R_corners), dim=0)
    R = R_corners.repeat(len(pos_corners), 1, 1)
    rnd = sample_poses(
        n_random,
        generator=generator,
        position_range_mm=box.position_range_mm,
        angle_range_deg=box.angle_range_deg,
    )
    is_corner = torch.cat([torch.ones(len(pos), dtype=torch.bool), torch.zeros(n_random, dtype=torch.bool)])
    return torch.cat([pos, rnd.position_mm]), torch.cat([R, rnd.rotation]), is_corner


def reachability(
    geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor, is_corner: torch.Tensor | None = None
) -> dict[str, float]:
    """The numbers a reachability check looks at, over the given poses (from :func:`check_pose_set`).

    Returns:
        ``{"min_top_z_mm", "min_leg_ratio", "condition_p99"}``: the lowest top hinge point and the
        shortest leg as a fraction of its home length over all poses, and the 99th percentile, over
        the poses that are not corners, of the leg Jacobian's condition number with its rotation
        columns scaled by the platform radius (dimensionless).
    """
    g = geom.to(dtype=torch.float64)
    c = top_hinge_points(g, position_mm, rotation)
    legs = inverse_kinematics(g, position_mm, rotation)
    inner = slice(None) if is_corner is None else ~is_corner
    J = leg_jacobian(g, position_mm[inner], rotation[inner])
    J = torch.cat([J[..., :3], J[..., 3:] / g.platform_radius_mm], dim=-1)
    return {
        "min_top_z_mm": float(c[..., 2].min()),
        "min_leg_ratio": float((legs / g.home_leg_lengths_mm).min()),
        "condition_p99": float(torch.linalg.cond(J).quantile(0.99)),
    }


def is_reachable(
    geom: GSPGeometry,
    poses: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
    *,
    max_condition: float = 1e3,
    min_leg_ratio: float = 0.15,
) -> bool:
    """True when ``geom`` passes the reachability check of the module docstring on ``poses``
    (default :func:`check_pose_set` with seed 0)."""
    if poses is None:
        poses = check_pose_set(generator=torch.Generator().manual_seed(0))
    r = reachability(geom, *poses)
    return r["min_top_z_mm"] > 0 and r["min_leg_ratio"] >= min_leg_ratio and r["condition_p99"] <= max_condition


def sample_platforms(
    n: int,
    regime: str = "calibration",
    *,
    generator: torch.Generator | None = None,
    nominal: GSPGeometry | None = None,
    box: WorkspaceBox = TABLE1_BOX,
    max_condition: float = 1e3,
    min_leg_ratio: float = 0.15,
    max_tries: int | None = None,
    **overrides,
) -> PlatformSample:
    """``n`` reachable platforms of ``regime`` around ``nominal`` (default the paper's).

    Args:
        n: how many platforms, >= 0.
        regime: ``"calibration"`` or ``"design"`` (see the module docstring).
        generator: the ``torch.Generator`` to draw from; the same seed gives the same platforms.
        nominal: the centre of the family (default :meth:`gspfk.geometry.GSPGeometry.paper`).
        box: the workspace every platform must reach.
        max_condition, min_leg_ratio: the reachability bounds of the module docstring.
        max_tries: draws allowed before giving up (default ``10 * n + 10``).
        **overrides: the regime's spreads (``hinge_sigma_mm``; ``scale_range``, ``scatter_mm``).

    Returns:
        :class:`PlatformSample` ``(platforms, n_rejected)``.

    Raises:
        ValueError: bad arguments.
        RuntimeError: fewer than ``n`` reachable platforms in ``max_tries`` draws.
    """
    if not (isinstance(n, int) and n >= 0):
        raise ValueError(f"n must be an integer >= 0, got {n!r}")
    _check_regime(regime, overrides)
    max_tries = 10 * n + 10 if max_tries is None else int(max_tries)
    nominal = GSPGeometry.paper() if nominal is None else nominal
    poses = check_pose_set(box=box, generator=torch.Generator().manual_seed(0))
    out, tries = [], 0
    while len(out) < n:
        if tries >= max_tries:
            raise RuntimeError(
                f"only {len(out)} of {n} {regime} platforms were reachable in {tries} draws: "
                "loosen the regime's spread or the reachability bounds"
            )
        tries += 1
        geom = perturb_platform(nominal, regime, generator, **overrides)
        if is_reachable(geom, poses, max_condition=max_condition, min_leg_ratio=min_leg_ratio):
            out.append(geom)
    return PlatformSample(out, tries - len(out))


class PlatformDataset(NamedTuple):
    """Poses on many platforms: what a network conditioned on the geometry learns from.

    Attributes:
        base_points_mm: ``(P, 6, 3)`` the platforms' base hinge points.
        top_points_mm: ``(P, 6, 3)`` their top hinge points at home.
        platform_index: ``(N,)`` int64, which platform each pose belongs to.
        leg_lengths_mm: ``(N, 6)``.
        position_mm: ``(N, 3)``.
        rotation: ``(N, 3, 3)``.
    """

    base_points_mm: torch.Tensor
    top_points_mm: torch.Tensor
    platform_index: torch.Tensor
    leg_lengths_mm: torch.Tensor
    position_mm: torch.Tensor
    rotation: torch.Tensor

    def geometry(self, i: int) -> GSPGeometry:
        """Platform ``i`` as a :class:`~gspfk.geometry.GSPGeometry` (pivot at the base origin)."""
        return GSPGeometry(self.base_points_mm[i], self.top_points_mm[i])

    def hinge_points_mm(self) -> torch.Tensor:
        """``(N, 12, 3)`` each pose's platform, base then top hinge points."""
        pts = torch.cat([self.base_points_mm, self.top_points_mm], dim=1)
        return pts[self.platform_index]


def make_platform_dataset(
    platforms: list[GSPGeometry], n_poses_each: int, *, seed: int = 0, box: WorkspaceBox = TABLE1_BOX
) -> PlatformDataset:
    """``n_poses_each`` poses of ``box`` on each platform, their legs by IK; float64, seeded.

    Every platform gets its own poses (one generator seeded with ``seed`` draws them in order), so
    a dataset never pairs two platforms with the same pose by construction.
    """
    if not platforms:
        raise ValueError("make_platform_dataset needs at least one platform")
    if not (isinstance(n_poses_each, int) and n_poses_each >= 1):
        raise ValueError(f"n_poses_each must be an integer >= 1, got {n_poses_each!r}")
    if any(g.pivot_name != "base" for g in platforms):
        raise ValueError("make_platform_dataset takes platforms that rotate about the base origin (eq. (4))")
    gen = torch.Generator().manual_seed(check_seed(seed))
    legs, pos, rot = [], [], []
    for geom in platforms:
        s = sample_poses(
            n_poses_each, generator=gen, position_range_mm=box.position_range_mm, angle_range_deg=box.angle_range_deg
        )
        legs.append(inverse_kinematics(geom.to(dtype=torch.float64), s.position_mm, s.rotation))
        pos.append(s.position_mm)
        rot.append(s.rotation)
    index = torch.arange(len(platforms)).repeat_interleave(n_poses_each)
    base = torch.stack([g.base_points_mm.to(torch.float64) for g in platforms])
    top = torch.stack([g.top_points_mm.to(torch.float64) for g in platforms])
    return PlatformDataset(base, top, index, torch.cat(legs), torch.cat(pos), torch.cat(rot))


def dietmaier_1998() -> tuple[GSPGeometry, torch.Tensor]:
    """Dietmaier's platform and six legs whose forward kinematics has 40 real solutions.

    P. Dietmaier, "The Stewart-Gough platform of general geometry can have 40 real postures",
    *Advances in Robot Kinematics: Analysis and Control*, 1998: the general 6-6 platform has 40
    complex assembly modes (Raghavan 1993; Husty 1996), and this example shows all 40 can be real.
    The coordinates (dimensionless there, scaled here to millimetres by 1000) are those of the test
    data of Martyushev's fkSGP solver (``python/test1_fkSGP.py``). Base and platform hinge 1 both
    sit at their frames' origins, so the top points are stored 500 mm up, with the pivot there: the
    same poses, shifted, with the platform above the base at the identity.

    Returns:
        ``(geometry, leg_lengths_mm (6,))``, float64.
    """
    base = [[0, 0, 0], [1.107915, 0, 0], [0.549094, 0.756063, 0], [0.735077, -0.223935, 0.525991],
            [0.514188, -0.526063, -0.368418], [0.590473, 0.094733, -0.205018]]  # fmt: skip
    top = [[0, 0, 0], [0.542805, 0, 0], [0.956919, -0.528915, 0], [0.665885, -0.353482, 1.402538],
           [0.478359, 1.158742, 0.107672], [-0.137087, -0.235121, 0.353913]]  # fmt: skip
    legs = [1, 0.645275, 1.086284, 1.503439, 1.281933, 0.771071]
    lift = torch.tensor([0.0, 0.0, 500.0], dtype=torch.float64)
    base_mm = torch.tensor(base, dtype=torch.float64) * 1000
    top_mm = torch.tensor(top, dtype=torch.float64) * 1000 + lift
    return GSPGeometry(base_mm, top_mm, pivot_mm=lift), torch.tensor(legs, dtype=torch.float64) * 1000
