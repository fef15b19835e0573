"""``gspfk reproduce``: the paper's tables and figures beside ours."""

from __future__ import annotations

from .common import folder, threads_option

__all__ = ["add"]


def add(sub) -> None:
    _add_reproduce(sub)


def _reproduce(args) -> int:
    from ..report.reproduce import reproduce

    reproduce(args.out, args.preset, progress=not args.quiet, threads=args.threads)
    return 0


def _add_reproduce(sub) -> None:
    r = sub.add_parser(
        "reproduce",
        help="the paper's Tables 3-7 and Figs. 6-8 beside ours, in DIR/report.md and report.html (resumable)",
        description="Tables 3-7 and Figs. 6-8 of the paper, ours beside theirs. The cpu preset takes "
        "minutes on 2 CPU cores (shipped weights, plus short equal-step runs for Tables 6-7; the report's "
        "header gives the time); an interrupted run resumes from DIR. Example: gspfk reproduce --out results",
    )
    r.add_argument(
        "--out",
        required=True,
        type=folder,
        help="output directory: report.md, report.html, fig6-8.png, steps/, runs/",
    )
    r.add_argument(
        "--preset",
        default="cpu",
        choices=["cpu", "fast", "paper"],
        help="cpu (default, minutes on 2 cores), fast (tiny models, for tests), paper (the paper's scale: a GPU job)",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    threads_option(r)
    r.set_defaults(func=_reproduce)
