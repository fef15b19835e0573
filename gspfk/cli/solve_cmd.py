"""``gspfk solve``: forward kinematics of six leg lengths."""

from __future__ import annotations

import json
import sys

from .common import count, number, out
from .platform_cmds import platform_from, platform_option

__all__ = ["add"]


def add(sub) -> None:
    _add_solve(sub)


def _solve(args) -> int:
    import torch

    from ..platform import Platform, limit_margins
    from ..rotations import matrix_to_quaternion
    from ..solver.fk import forward_kinematics

    if args.platform is not None and args.pivot is not None:
        raise ValueError("--pivot is the paper's platform's; a platform file sets its own pivot (give one of the two)")
    platform = platform_from(args)
    if args.pivot == "platform":
        platform = Platform(platform.name, platform.geometry.with_pivot(platform.geometry.top_points_mm.mean(0)))
    legs = torch.tensor(args.legs, dtype=torch.float64)
    init = args.init
    if init not in ("home", "randn"):
        from ..learning.weights import load_model

        init = load_model(init)
    generator = torch.Generator().manual_seed(args.seed) if args.init == "randn" else None
    sol = forward_kinematics(platform, legs, init, tol_mm=args.tol_mm, max_iter=args.max_iter, generator=generator,
                             across_boundary=not args.no_across_boundary)  # fmt: skip
    result = {
        "converged": bool(sol.converged),
        "ambiguous": bool(sol.ambiguous),
        "iterations": int(sol.iterations),
        "residual_mm": float(sol.residual_mm),
        "position_mm": sol.position_mm.tolist(),
        "quaternion_wxyz": matrix_to_quaternion(sol.rotation).tolist(),
        "in_box": bool(platform.workspace.contains(sol.position_mm, sol.rotation)),
        "feasible": bool(limit_margins(platform, None, sol.position_mm, sol.rotation).feasible),
        "in_workspace": bool(sol.in_workspace),
        "second_tries": bool(sol.second_tries),
    }
    out(json.dumps(result, indent=2))
    if not sol.converged:
        print(
            f"gspfk solve: no pose reproduces these legs to {args.tol_mm} mm (unreachable, or not found in "
            f"{args.max_iter} iterations); the last iterate is {sol.residual_mm:.3g} mm off",
            file=sys.stderr,
        )
    elif sol.ambiguous:
        print(f"gspfk solve: ambiguous: another pose with the same legs lies in or just outside {platform.name}'s "
              "workspace box", file=sys.stderr)  # fmt: skip
    elif not result["feasible"]:
        print(f"gspfk solve: the pose is outside {platform.name}'s stroke or joint limits", file=sys.stderr)
    return 0 if sol.converged else 1


def _add_solve(sub) -> None:
    s = sub.add_parser(
        "solve",
        help="forward kinematics of six leg lengths (mm)",
        description="Forward kinematics of six leg lengths in mm; prints the pose as JSON (position mm, wxyz "
        "quaternion), whether it lies in the platform's workspace box and within its limits (in_workspace: both), "
        "and whether it took second tries or a certified check of its branch (second_tries). "
        "Example: gspfk solve 1306.7 1306.7 1306.7 1306.7 1306.7 1306.7",
    )
    s.add_argument("legs", type=float, nargs=6, metavar="L_MM", help="the six leg lengths, mm")
    s.add_argument(
        "--init",
        default="home",
        help="initial value: home (default), randn, a shipped name (best, resmlp-fast, ...), a checkpoint.pt or a "
        ".safetensors file",
    )
    s.add_argument("--seed", type=int, default=0, help="seed of the randn initial value (0)")
    s.add_argument(
        "--tol-mm", type=number(0, strict=True), default=1e-4, help="precision on the max leg residual, mm (1e-4)"
    )
    s.add_argument("--max-iter", type=count(1), default=50, help="Newton iteration cap (50)")
    s.add_argument(
        "--pivot",
        choices=["base", "platform"],
        help="the paper's platform rotating about the base origin (base, the default) or the top centroid",
    )
    s.add_argument(
        "--no-across-boundary",
        action="store_true",
        help="the branch threshold of mode pairs inside the box only (forward_kinematics(across_boundary=False)): "
        "faster on a platform whose pairs across the box's boundary make most answers pay a certified check, "
        "where an answer just outside the box may sit on the wrong one of such a pair unflagged",
    )
    platform_option(s)
    s.set_defaults(func=_solve)
