"""``gspfk modes`` (every assembly mode of six leg lengths) and ``gspfk platform check|list`` (a
platform file validated and summarised), and the ``--platform FILE`` option every command shares."""

from __future__ import annotations

import json
import math

from .common import out

__all__ = ["add", "platform_from", "platform_option"]


def platform_option(parser) -> None:
    """Add ``--platform FILE`` (a platform file, or a shipped name; the paper's platform without it)."""
    parser.add_argument(
        "--platform",
        metavar="FILE",
        help="a platform file (TOML, see gspfk.platform) or a shipped name (paper, small-hexapod); "
        "default: the paper's platform (Table 2, Table 1 box, no limits)",
    )


def platform_from(args):
    """The :class:`~gspfk.platform.Platform` of ``--platform`` (``Platform.paper()`` without it); a bad
    file raises ``PlatformFileError``, a ``ValueError``: one line and exit status 2."""
    from ..platform import Platform
    from ..platforms.file import load_platform

    return Platform.paper() if getattr(args, "platform", None) is None else load_platform(args.platform)


def add(sub) -> None:
    _add_modes(sub)
    _add_platform(sub)


def _pose_json(position_mm, rotation) -> dict:
    from ..rotations import matrix_to_quaternion

    return {"position_mm": position_mm.tolist(), "quaternion_wxyz": matrix_to_quaternion(rotation).tolist()}


def _modes(args) -> int:
    import torch

    from ..modes.assembly import assembly_modes

    platform = platform_from(args)
    legs = torch.tensor(args.legs, dtype=torch.float64)
    m = assembly_modes(platform, legs, method=args.method, generator=torch.Generator().manual_seed(args.seed))
    modes = []
    for i in range(len(m)):
        mode = {**_pose_json(m.position_mm[i], m.rotation[i]), "det_sign": int(m.det_sign[i])}
        mode |= {"in_box": bool(m.in_box[i]), "feasible": bool(m.feasible[i]), "residual_mm": float(m.residual_mm[i])}
        if m.limit_margins is not None:
            lm = m.limit_margins
            mode["min_margin"] = {f: float(t[i].min()) for f, t in zip(lm._fields, lm, strict=True)}
        modes.append(mode)
    result = {"platform": platform.name, "complete": m.complete, "n_complex": m.n_complex, "n_real": len(m)}
    result |= {"n_in_box": int(m.in_box.sum()), "n_feasible_in_box": int((m.in_box & m.feasible).sum())}
    out(json.dumps({**result, "modes": modes}, indent=2))
    return 0 if len(m) else 1


def _add_modes(sub) -> None:
    s = sub.add_parser(
        "modes",
        help="every assembly mode (real FK solution) of six leg lengths, certified by homotopy",
        description="Every real FK solution of six leg lengths in mm, as JSON: for each mode the position (mm), "
        "the wxyz quaternion, det_sign (+1 on the home pose's side of det J = 0), in_box (the platform's "
        "workspace), feasible (its stroke and joint limits); complete says whether the homotopy certified "
        "that none is missing. Example: gspfk modes 1306.7 1306.7 1306.7 1306.7 1306.7 1306.7",
    )
    s.add_argument("legs", type=float, nargs=6, metavar="L_MM", help="the six leg lengths, mm")
    platform_option(s)
    s.add_argument("--method", default="homotopy", choices=["homotopy", "search"])
    s.add_argument("--seed", type=int, default=0, help="seed of the search's starts (0)")
    s.set_defaults(func=_modes)


def _summary(platform) -> dict:
    import torch

    from ..data import sample_poses
    from ..ik import jacobian_from_vectors, leg_vectors

    g = platform.geometry
    z, eye = torch.zeros(3, dtype=torch.float64), torch.eye(3, dtype=torch.float64)
    J = jacobian_from_vectors(leg_vectors(g, z, eye))
    scale = torch.cat([torch.ones(3, dtype=torch.float64), (1 / g.platform_radius_mm).expand(3)])
    lim = platform.limits
    s = {
        "name": platform.name,
        "home_leg_lengths_mm": g.home_leg_lengths_mm.tolist(),
        "pivot_mm": g.pivot_mm.tolist(),
        "platform_radius_mm": float(g.platform_radius_mm),
        "home_det_sign": 1 if float(torch.linalg.det(J)) >= 0 else -1,
        "home_condition_number": float(torch.linalg.cond(J * scale)),
        "workspace": {k: list(v) for k, v in platform.workspace.as_dict().items()},
        "limits": None if lim is None else {k: v for k, v in vars(lim).items() if "axes" not in k},
    }
    if lim is not None:
        # the fraction of the box the limits allow, from seeded poses (an estimate, not a bound)
        p = sample_poses(4096, generator=torch.Generator().manual_seed(0), box=platform.workspace)
        m = platform.margins(p.position_mm, p.rotation)
        s["feasible_fraction_of_box"] = float(m.feasible.double().mean())
        home = platform.margins(z, eye)
        s["home_min_margin"] = {f: float(t.min()) for f, t in zip(home._fields, home, strict=True)}
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in s.items()}


def _platform(args) -> int:
    from ..platforms.file import load_platform, shipped_platforms

    if args.action == "list":
        out(json.dumps({name: str(path) for name, path in shipped_platforms().items()}, indent=2))
        return 0
    if args.file is None:
        raise ValueError("platform check needs a FILE (a platform file or a shipped name)")
    platform = load_platform(args.file)
    summary = {"ok": True, **_summary(platform)}
    if args.survey:
        summary["branch_survey"] = _survey(platform)
    out(json.dumps(summary, indent=2))
    return 0


def _survey(platform) -> dict:
    """The branch survey of exact FK on the platform's box (:func:`gspfk.solver.branch.branch_survey`)."""
    import torch

    from ..solver.branch import branch_survey

    return branch_survey(platform.geometry.to(dtype=torch.float64), platform.workspace)._asdict()


def _add_platform(sub) -> None:
    s = sub.add_parser(
        "platform",
        help="check a platform file (or list the shipped ones)",
        description="check FILE: validate a platform file (TOML; the format is in gspfk.platform's docstring) and "
        "print a summary as JSON (home legs, det J sign and condition number at home, workspace, limits, the "
        "fraction of the box the limits allow). A bad file is one line on stderr and exit status 2. "
        "list: the shipped platform files. Example: gspfk platform check small-hexapod",
    )
    s.add_argument("action", choices=["check", "list"])
    s.add_argument("file", nargs="?", metavar="FILE", help="the platform file (or a shipped name)")
    s.add_argument("--survey", action="store_true",
                   help="check: also run exact FK's branch survey of the box (a second or so): its |det J| "
                   "threshold (below it an answer is decided by the certified modes; a large one makes FK "
                   "slow), n_across, the surveyed leg sets with a mode pair across the box's boundary "
                   "(which raise it), and search_outside, whether an uncertain answer just outside the box "
                   "takes the cheap local search before the certified modes")  # fmt: skip
    s.set_defaults(func=_platform)
